"""Drake checks of the contact stage: squeeze force tracking, drops, damage, breakaway."""

import importlib.util

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed

from hrc_planner import MODELS_DIR
from hrc_planner.control import trials
from hrc_planner.control.damage import DamageConfig
from hrc_planner.control.trials import RunSqueeze, RunTrial, SampleTrialMushrooms, TrialConfig
from hrc_planner.sim.scenario import LoadScenario
from hrc_planner.sim.workcell import MushroomSpec

HEAVY_CAP = MushroomSpec(
    id=0, bag=0, R_WM=trials.R_WM_HORIZONTAL, p_WM=np.zeros(3), cap_diameter=0.08,
    cap_thickness=0.03, stipe_diameter=0.016, stipe_length=0.03,
)  # fmt: skip


def test_trial_pads_are_the_panda_pads():
    spec = importlib.util.spec_from_file_location("make_urdf", MODELS_DIR / "panda" / "make_urdf.py")
    make_urdf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_urdf)
    assert trials.PAD_MODULUS == make_urdf.PAD_HYDROELASTIC_MODULUS
    assert trials.PAD_DISSIPATION == make_urdf.PAD_DISSIPATION
    assert trials.PAD_MU == make_urdf.PAD_MU
    assert trials.PAD_THICKNESS == make_urdf.PAD_THICKNESS
    assert trials.PAD_ALONG_STIPE == make_urdf.PAD_X
    assert trials.PAD_ALONG_APPROACH == pytest.approx(make_urdf.PAD_Z[1] - make_urdf.PAD_Z[0])


def test_squeeze_force_follows_the_command_up_to_the_limit():
    limit = 20.0
    spec = SampleTrialMushrooms(1, seed=3)[0]
    for command in (4.0, 12.0, 35.0):
        t, force = RunSqueeze(TrialConfig(grip_force_n=command, grip_force_limit_n=limit), spec, duration=0.45)
        expected = min(command, limit)
        # Drake's contact force settles at the command, or at the limit when the command is higher...
        assert force[-5:].mean() == pytest.approx(expected, rel=0.01), (command, force[-5:])
        # ...and never goes beyond either on the way (no impact overshoot).
        assert force.max() <= expected * 1.01 + 0.05, (command, force.max())
        assert force[0] == 0.0  # open at the start: no contact yet


def test_weak_grip_drops_a_heavy_cap_and_strong_grip_damages_it():
    scenario = LoadScenario()
    damage = yaml_load_typed(schema=DamageConfig, data="{bruise_force_n: 25.0, bruise_pressure_pa: 2.5e5}")
    strong = scenario.controller.grip_force_limit_n
    assert strong > damage.bruise_force_n  # the default limit is above the bruising force
    weak = RunTrial(TrialConfig(grip_force_limit_n=2.0, damage=damage), HEAVY_CAP)
    assert weak.dropped and not weak.damaged
    assert weak.peak_force_n < damage.bruise_force_n
    firm = RunTrial(TrialConfig(grip_force_limit_n=strong, damage=damage), HEAVY_CAP)
    assert firm.detached and firm.detach_reason == "pull"
    assert firm.damaged and firm.peak_force_n > damage.bruise_force_n
    assert firm.peak_force_n <= strong * 1.02
    # The pressure field's peak is at least the squeeze spread over the whole pad face.
    assert firm.peak_pressure_pa >= firm.peak_force_n / (trials.PAD_ALONG_STIPE * trials.PAD_ALONG_APPROACH)
    # The same strong grip with a higher threshold leaves it sound: the threshold decides.
    lenient = DamageConfig(bruise_force_n=strong * 1.5, bruise_pressure_pa=1e7)
    assert not RunTrial(TrialConfig(grip_force_limit_n=strong, damage=lenient), HEAVY_CAP).damaged


def _OpenFinger(kp: float, kd: float, mass: float = 0.015, step: float = 2e-3, duration: float = 0.8,
                start: float = 0.04, opening: float = 0.0264, window: float = 0.1):
    """Two prismatic fingers of `mass` on a 2 ms SAP plant, told by the gripper at (kp, kd) to
    move from `start` each to an `opening` (both together; 13 mm each by default, from 40 mm):
    the first finger's positions and velocities over the last `window` s."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from hrc_planner.control.grip_controller import ForceLimitedGripper

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=step, discrete_contact_approximation="sap"), builder)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    joints = []
    for i in range(2):
        body = plant.AddRigidBody(f"finger{i}", SpatialInertia.SolidBoxWithMass(mass, 0.01, 0.01, 0.02))
        joints.append(plant.AddJoint(PrismaticJoint(f"j{i}", plant.world_frame(), body.body_frame(), [0, 1, 0], 0.0, 0.04)))
        plant.AddJointActuator(f"m{i}", joints[-1])
    plant.Finalize()
    gripper = builder.AddSystem(ForceLimitedGripper(30.0, period=step, kp=kp, kd=kd))
    command = builder.AddSystem(ConstantVectorSource([0.0, opening, 0.0]))
    builder.Connect(command.get_output_port(), gripper.GetInputPort("command"))
    builder.Connect(plant.get_state_output_port(), gripper.GetInputPort("finger_state"))
    builder.Connect(gripper.GetOutputPort("finger_force"), plant.get_actuation_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetPositions(ctx, [start, start])
    q, v = [], []
    t = 0.0
    while t < duration - 1e-9:
        t += step
        sim.AdvanceTo(t)
        if t > duration - window:
            q.append(plant.GetPositions(ctx)[0])
            v.append(plant.GetVelocities(ctx)[0])
    return np.array(q), np.array(v)


def test_the_open_fingers_settle_with_the_workcell_gains_and_the_unstable_ones_are_refused():
    from hrc_planner.control.grip_controller import ExplicitStability, ForceLimitedGripper
    from hrc_planner.sim.scenario import ControllerConfig

    ctrl = ControllerConfig()
    q, v = _OpenFinger(ctrl.finger_kp, ctrl.finger_kd)
    np.testing.assert_allclose(q, 0.0132, atol=1e-4)
    assert np.abs(v).max() < 1e-3
    # The former gains (5000 N/m, 15 N s/m) on the Panda's 15 g fingers: a + 2 b = 5.33 > 4.
    assert ExplicitStability(5000.0, 15.0, 2e-3, 0.015) == pytest.approx(5000 * 4e-6 / 0.015 + 2 * 15 * 2e-3 / 0.015)
    q, v = _OpenFinger(5000.0, 15.0)
    assert np.abs(v).max() > 0.1 or np.ptp(q) > 1e-3  # it never settles
    with pytest.raises(ValueError, match="unstable at a 2 ms step"):
        ForceLimitedGripper(30.0, period=2e-3, kp=5000.0, kd=15.0, finger_mass=0.015)
    ForceLimitedGripper(30.0, period=2e-3, kp=ctrl.finger_kp, kd=ctrl.finger_kd, finger_mass=0.015)


def test_the_fingers_open_at_the_hands_speed_not_at_once():
    # From closed on a stipe (9 mm each) to wide open (40 mm each): the reference ramps at the
    # Franka Hand's 0.05 m/s, so the pads leave a held stipe slowly (a step threw them open at
    # over 1.5 m/s and kicked the mushroom out of the hand at 1.1 m/s).
    from hrc_planner.sim.scenario import ControllerConfig

    ctrl = ControllerConfig()
    q, v = _OpenFinger(ctrl.finger_kp, ctrl.finger_kd, start=0.009, opening=0.08, duration=0.9, window=0.9)
    assert np.abs(v).max() <= 1.1 * ctrl.opening_speed
    t_half = (np.argmax(q >= 0.0245) + 1) * 2e-3  # halfway, 15.5 mm out: 0.31 s at 0.05 m/s
    assert t_half == pytest.approx(0.0155 / ctrl.opening_speed, abs=0.03)
    np.testing.assert_allclose(q[-1], 0.04, atol=2e-4)  # open by 0.62 s and held there
