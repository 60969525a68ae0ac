"""Contacts classified by body: the damage causes, the robot's contact episodes."""

import numpy as np
import pytest

from hrc_planner.control.contacts import (
    COLLISION,
    DAMAGE_CAUSES,
    FINGER,
    GRIP,
    LANDING,
    MUSHROOM,
    PILE,
    ROBOT,
    STATIC,
    CountEpisodes,
    DenseLoads,
    Episodes,
    EpisodeStep,
    MushroomLoadsByCause,
    StepContacts,
)
from hrc_planner.control.damage import DamageConfig, DamageModel

INF = np.inf


def test_loads_by_cause_follow_the_other_body_and_the_release():
    # Mushrooms 0..4: 0 the target, 1 on its bag, 2 released 0.2 s ago, 3 released 5 s ago.
    rows = [
        (FINGER, 0, MUSHROOM, 0, 12.0, 1e5),  # finger on the target: grip
        (MUSHROOM, 1, FINGER, 1, 7.0, 0.0),  # finger on a non-target: collision
        (ROBOT, 3, MUSHROOM, 0, 3.0, 0.0),  # a link on the target: collision
        (MUSHROOM, 2, STATIC, 1, 30.0, 0.0),  # just let go, on the crate: landing
        (MUSHROOM, 2, MUSHROOM, 3, 9.0, 2e5),  # the landing one on one lying there: landing / pile
        (STATIC, 1, MUSHROOM, 3, 4.0, 0.0),  # the one lying there on the floor: pile
        (MUSHROOM, 4, MUSHROOM, 2, 5.0, 0.0),  # a bag mushroom hit by the landing one: landing
    ]
    c = StepContacts.FromRows(rows)
    grip = np.array([True, False, False, False, False])
    released = np.array([INF, INF, 9.8, 5.0, INF])
    loads, totals = MushroomLoadsByCause(c, 10.0, grip, released, landing_window_s=1.0)
    f, p = DenseLoads(loads, 5)
    total = [totals.get(i, 0.0) for i in range(5)]
    assert f.shape == (5, len(DAMAGE_CAUSES))
    assert f[0, GRIP] == 12.0 and p[0, GRIP] == 1e5 and f[0, COLLISION] == 3.0
    assert f[1, COLLISION] == 7.0 and f[1].sum() == 7.0
    assert f[2, LANDING] == 30.0 and f[2, PILE] == 0.0 and p[2, LANDING] == 2e5
    assert f[3, PILE] == 9.0 and p[3, PILE] == 2e5 and f[3, LANDING] == 0.0
    assert f[4, LANDING] == 5.0
    np.testing.assert_allclose(total, [15.0, 7.0, 44.0, 13.0, 5.0])


def test_a_not_released_mushroom_pushed_into_the_shelf_is_a_collision():
    c = StepContacts.FromRows([(MUSHROOM, 0, STATIC, 0, 40.0, 0.0)])
    loads, _ = MushroomLoadsByCause(c, 1.0, np.array([True]), np.array([INF]), 1.0)
    assert loads == {(0, COLLISION): [40.0, 0.0]}


def test_damage_causes_in_the_order_they_bruised():
    model = DamageModel(DamageConfig(bruise_force_n=20.0, bruise_pressure_pa=1e5), 3)
    s = model.Initial()
    z = np.zeros((3, len(DAMAGE_CAUSES)))
    f1, p1 = z.copy(), z.copy()
    f1[0, GRIP] = 15.0  # under both thresholds
    f1[1, LANDING], p1[1, LANDING] = 1.0, 2e5  # the pressure over its threshold
    s = model.AccumulateCauses(s, 0.1, f1, p1)
    f2 = z.copy()
    f2[0, COLLISION] = 30.0
    f2[0, GRIP] = 25.0
    f2[1, PILE] = 50.0
    s = model.AccumulateCauses(s, 0.2, f2, z)
    assert model.DamageCauses(s) == (("collision", "grip"), ("landing", "pile"), ())
    assert s.cause_peak_force_n[0, COLLISION] == 30.0


def test_the_sparse_step_equals_the_dense_updates():
    rng = np.random.default_rng(1)
    cfg = DamageConfig(bruise_force_n=20.0, bruise_pressure_pa=1e5, min_force_n=0.5)
    model = DamageModel(cfg, 6)
    sparse = dense = model.Initial()
    released = np.array([INF, 0.0, 0.5, INF, 3.0, INF])
    grip = np.array([True, False, False, False, False, False])
    kinds = [FINGER, ROBOT, STATIC, MUSHROOM]
    for step in range(40):
        t = 0.05 * step
        rows = [(MUSHROOM, int(rng.integers(6)), int(rng.choice(kinds)), int(rng.integers(3)),
                 float(rng.exponential(8.0)), float(rng.exponential(4e4))) for _ in range(int(rng.integers(0, 6)))]  # fmt: skip
        loads, totals = MushroomLoadsByCause(StepContacts.FromRows(rows), t, grip, released, 1.0)
        sparse = model.AccumulateStep(sparse, t, loads, totals, 0.002)
        f, p = DenseLoads(loads, 6)
        dense = model.AccumulateCauses(dense, t, f, p)
        pressure = np.where(f > cfg.min_force_n, p, 0.0).max(axis=1)
        dense = model.Accumulate(dense, t, f.max(axis=1), pressure, 0.002, [totals.get(i, 0.0) for i in range(6)])
    for name in ("peak_force_n", "peak_pressure_pa", "impulse_ns", "touched", "cause_peak_force_n",
                 "cause_peak_pressure_pa", "cause_first_t"):  # fmt: skip
        np.testing.assert_allclose(getattr(sparse, name), getattr(dense, name), err_msg=name)
    assert model.DamageCauses(sparse) == model.DamageCauses(dense)
    assert (np.array([bool(c) for c in model.DamageCauses(sparse)]) == model.Damaged(sparse)).all()


def test_episodes_start_on_appearance_and_end_after_the_debounce():
    # Robot bodies 0..1, static bodies 0..1, mushrooms 0..1 (mushroom 0 the target).
    state = Episodes()
    target = np.array([True, False])
    steps = {
        0.00: [(ROBOT, 0, STATIC, 1, 5.0, 0.0)],
        0.02: [(ROBOT, 0, STATIC, 1, 8.0, 0.0), (FINGER, 1, MUSHROOM, 0, 10.0, 0.0)],
        0.04: [],
        0.08: [(STATIC, 1, ROBOT, 0, 2.0, 0.0)],  # back within the debounce: the same episode
        0.30: [(ROBOT, 0, STATIC, 1, 3.0, 0.0), (ROBOT, 1, STATIC, 1, 1.0, 0.0)],  # two new ones
        0.32: [(MUSHROOM, 1, FINGER, 1, 6.0, 0.0)],  # a non-target
        0.34: [(MUSHROOM, 1, FINGER, 1, 6.5, 0.0), (ROBOT, 0, MUSHROOM, 1, 1.0, 0.0)],
        0.60: [(MUSHROOM, 1, FINGER, 1, 4.0, 0.0)],
    }
    for t, rows in steps.items():
        state = EpisodeStep(state, StepContacts.FromRows(rows), t, target, 0.1)
    assert state.robot_static == 3 and state.robot_static_peak_force_n == 8.0
    assert state.nontarget == 3 and state.nontarget_peak_force_n == 6.5
    # Each episode's start is logged once, in time order, with its bodies and starting force.
    assert state.started == (
        (0.0, 0, ("static", 1), 5.0), (0.3, 0, ("static", 1), 3.0), (0.3, 1, ("static", 1), 1.0),
        (0.32, 1, ("mushroom", 1), 6.0), (0.34, 0, ("mushroom", 1), 1.0), (0.6, 1, ("mushroom", 1), 4.0),
    )  # fmt: skip
    # The pure counter on a sampled signal agrees.
    times = [0.0, 0.02, 0.04, 0.08, 0.30, 0.32]
    assert CountEpisodes(times, [True, True, False, True, True, False], 0.1) == 2


def test_damage_config_new_fields_validate():
    with pytest.raises(ValueError, match="damage.landing_window_s"):
        DamageConfig(landing_window_s=-1.0)
    with pytest.raises(ValueError, match="damage.episode_debounce_s"):
        DamageConfig(episode_debounce_s=float("nan"))


# ---------------------------------------------------------------------------------------------
# Constructed collisions in Drake


def _PushScene(push_force: float, *, as_finger: bool, with_wall: bool = False, grip_target: bool = False,
               duration: float = 0.25):  # fmt: skip
    """A shiitake welded where it grows (stipe along +x, cap centre on the x axis), a 2 cm box on a
    prismatic joint along x pushed into its cap with a constant force; optionally a static wall
    between them that the box reaches first."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from hrc_planner.control.damage import DamageMonitor
    from hrc_planner.control.trials import SampleTrialMushrooms
    from hrc_planner.mushroom import MakeShiitakeSdf

    spec = SampleTrialMushrooms(1, seed=3)[0]
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap",
                             contact_model="hydroelastic_with_fallback"), builder,
    )  # fmt: skip
    (instance,) = Parser(plant).AddModelsFromString(MakeShiitakeSdf(spec), "sdf")
    mushroom = plant.GetBodyByName("shiitake", instance)
    plant.WeldFrames(plant.world_frame(), mushroom.body_frame(), spec.X_WM())
    x_top = spec.p_WCap[0] + 0.5 * spec.cap_thickness  # the cap's top, along +x
    pusher_model = plant.AddModelInstance("pusher")
    pusher = plant.AddRigidBody("pusher", pusher_model, SpatialInertia.SolidBoxWithMass(0.2, 0.02, 0.02, 0.02))
    plant.RegisterCollisionGeometry(pusher, RigidTransform(), Box(0.02, 0.02, 0.02), "pusher", _Friction())
    x0 = x_top + (0.04 if with_wall else 0.0102)
    joint = plant.AddJoint(PrismaticJoint("slide", plant.world_frame(), pusher.body_frame(), [1, 0, 0]))
    joint.set_default_translation(x0)
    plant.AddJointActuator("push", joint)
    static = []
    if with_wall:
        wall_model = plant.AddModelInstance("wall")
        wall = plant.AddRigidBody("wall", wall_model, SpatialInertia.SolidBoxWithMass(1.0, 0.01, 0.1, 0.1))
        plant.RegisterCollisionGeometry(wall, RigidTransform(), Box(0.01, 0.1, 0.1), "wall", _Friction())
        plant.WeldFrames(plant.world_frame(), wall.body_frame(), RigidTransform([x_top + 0.02, 0.0, 0.0]))
        static = [wall.index()]
    plant.set_gravity_enabled(pusher_model, False)
    plant.Finalize()
    monitor = builder.AddSystem(DamageMonitor(
        plant, [mushroom.index()], DamageConfig(bruise_force_n=20.0), robot_bodies=[pusher.index()],
        finger_bodies=[pusher.index()] if as_finger else [], static_bodies=static,
        grip_targets=[grip_target],
    ))  # fmt: skip
    builder.Connect(plant.get_contact_results_output_port(), monitor.GetInputPort("contact_results"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant.get_actuation_input_port(pusher_model).FixValue(plant.GetMyContextFromRoot(root), [-push_force])
    simulator.AdvanceTo(duration)
    return monitor.GetOutputPort("contact_report").Eval(monitor.GetMyContextFromRoot(root))


def _Friction():
    from pydrake.geometry import ProximityProperties
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(0.5, 0.4))
    return props


def test_a_robot_body_pushed_into_a_mushroom_records_collision():
    report = _PushScene(40.0, as_finger=False)
    assert report.damaged.tolist() == [True]
    assert report.damage_causes == (("collision",),)
    assert report.peak_force_by_cause_n["collision"] > 20.0 and report.peak_force_by_cause_n["grip"] == 0.0
    assert report.nontarget_mushroom_contacts == 1 and report.robot_static_contacts == 0
    assert report.nontarget_mushroom_peak_force_n == pytest.approx(report.peak_force_n[0])


def test_a_finger_on_its_target_records_grip_and_on_another_collision():
    gripped = _PushScene(40.0, as_finger=True, grip_target=True)
    assert gripped.damage_causes == (("grip",),) and gripped.nontarget_mushroom_contacts == 0
    other = _PushScene(40.0, as_finger=True, grip_target=False)
    assert other.damage_causes == (("collision",),) and other.nontarget_mushroom_contacts == 1
    gentle = _PushScene(5.0, as_finger=True, grip_target=True)  # a step load overshoots to about 2x
    assert gentle.damage_causes == ((),) and not gentle.damaged[0] and gentle.peak_force_n[0] > 4.0


def test_a_robot_body_against_a_static_wall_is_a_static_contact_episode():
    report = _PushScene(40.0, as_finger=False, with_wall=True)
    assert report.robot_static_contacts == 1
    assert report.robot_static_peak_force_n > 36.0  # the push, and the impact on top of it
    ((t0, robot, (kind, other), force),) = report.contact_episodes  # the one episode, logged
    assert kind == "static" and robot != other and 0.0 < t0 < 0.25 and force > 0.0
    assert report.nontarget_mushroom_contacts == 0 and report.damage_causes == ((),)


def test_the_trial_mushroom_is_the_grippers_target():
    from hrc_planner.control.trials import BuildTrialDiagram, SampleTrialMushrooms, TrialConfig

    _, parts = BuildTrialDiagram(TrialConfig(), SampleTrialMushrooms(1, seed=0)[0])
    monitor = parts["monitor"]
    assert monitor.damage_state(monitor.CreateDefaultContext()).grip_target.tolist() == [True]
