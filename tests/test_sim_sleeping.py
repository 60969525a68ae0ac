"""Settled mushrooms in the crates sleep (locked joints, out of the contact solve) and wake when
something comes in: the rule on its own (hrc_planner.sim.sleeping), and its effect in Drake."""

import numpy as np
import pytest

from hrc_planner.sim.sleeping import SettledMushrooms, SleepConfig

DT = 0.02


def _Still(i):
    return 0.0, 0.0


def test_a_mushroom_at_rest_in_a_crate_sleeps_after_the_rest_time_not_before():
    s = SettledMushrooms(3, SleepConfig(after_s=0.1))
    crate_of = np.array([0, -1, 1])
    assert s.Step(DT, crate_of, (), _Still) == ([], [])  # the counts are new: both crates awake once
    locks = [s.Step(DT, crate_of, (), _Still)[0] for _ in range(5)]
    assert locks == [[], [], [], [], [0, 2]]  # 5 steps of 0.02 s at rest
    assert s.asleep.tolist() == [True, False, True]
    assert s.Step(DT, crate_of, (), _Still) == ([], [])  # asleep: no motion asked, nothing to do


def test_motion_restarts_the_rest_time():
    s = SettledMushrooms(1, SleepConfig(after_s=0.06, speed_mps=0.01, spin_radps=0.1))
    crate = np.array([0])
    s.Step(DT, crate, (), _Still)
    motions = [(0.0, 0.0), (0.0, 0.0), (0.02, 0.0), (0.0, 0.0), (0.0, 0.5), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]
    locked_at = [k for k, m in enumerate(motions) if s.Step(DT, crate, (), lambda i, m=m: m)[0]]
    assert locked_at == [7]  # three still steps in a row after the last motion


def test_a_new_mushroom_in_a_crate_wakes_the_sleepers_there_only():
    s = SettledMushrooms(4, SleepConfig(after_s=DT))
    crate_of = np.array([0, 0, 1, -1])
    s.Step(DT, crate_of, (), _Still)
    assert s.Step(DT, crate_of, (), _Still)[0] == [0, 1, 2]
    crate_of[3] = 0  # mushroom 3 came into crate 0
    lock, wake = s.Step(DT, crate_of, (), _Still)
    assert (lock, wake) == ([], [0, 1]) and s.asleep.tolist() == [False, False, True, False]
    assert s.Step(DT, crate_of, (), _Still)[0] == [0, 1, 3]  # settled again, all three


def test_an_awake_crate_keeps_its_mushrooms_awake_and_wakes_its_sleepers():
    s = SettledMushrooms(2, SleepConfig(after_s=DT))
    crate_of = np.array([0, 1])
    s.Step(DT, crate_of, (), _Still)
    s.Step(DT, crate_of, (), _Still)
    assert s.asleep.all()
    for _ in range(3):  # the hand over crate 0
        assert s.Step(DT, crate_of, {0}, _Still) in (([], [0]), ([], []))
        assert s.asleep.tolist() == [False, True]
    assert s.Step(DT, crate_of, (), _Still) == ([0], [])


def test_disabled_sleeps_nothing_and_a_mushroom_out_of_its_crate_wakes():
    off = SettledMushrooms(1, SleepConfig(enabled=False, after_s=DT))
    for _ in range(10):
        assert off.Step(DT, np.array([0]), (), _Still) == ([], [])
    on = SettledMushrooms(1, SleepConfig(after_s=DT))
    on.Step(DT, np.array([0]), (), _Still)
    assert on.Step(DT, np.array([0]), (), _Still)[0] == [0]
    assert on.Step(DT, np.array([-1]), (), _Still) == ([], [0])


@pytest.mark.parametrize("key", ["speed_mps", "spin_radps", "after_s"])
def test_sleep_config_rejects_non_positive_values(key):
    with pytest.raises(ValueError, match=f"sleep.{key}"):
        SleepConfig(**{key: 0.0}).validate()
    from hrc_planner.sim.scenario import LoadScenario, ScenarioError

    with pytest.raises(ScenarioError, match=f"sleep.{key}"):
        LoadScenario(scenario_text=f"{{sleep: {{{key}: -1.0}}}}")


def test_a_sleeping_mushroom_is_out_of_the_contact_solve_and_wakes_where_it_lay():
    """A mushroom dropped into a crate settles, sleeps (its joint locked: no contact of it with the
    crate in the results, its pose held), and unlocked stays where it lay, at rest."""
    from _plants import SapPlantWithCrate
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.tree import QuaternionFloatingJoint
    from pydrake.systems.analysis import Simulator

    from hrc_planner.mushroom import MakeShiitakeSdf, MushroomsConfig
    from hrc_planner.sim.placing import PlaceInCrate, RestingOrientation
    from hrc_planner.sim.workcell import CrateConfig, SampleMushrooms, ShelfConfig

    crate = CrateConfig(xyz=[0.0, 0.0, 0.55])
    spec = SampleMushrooms(ShelfConfig(), MushroomsConfig(count=1, seed=0))[0]
    builder, plant, parser, _ = SapPlantWithCrate(crate, "crate")
    (instance,) = parser.AddModelsFromString(MakeShiitakeSdf(spec), "sdf")
    body = plant.GetBodyByName("shiitake", instance)
    joint = plant.AddJoint(QuaternionFloatingJoint("free", plant.world_frame(), body.body_frame()))
    plant.Finalize()
    simulator = Simulator(builder.Build())
    pc = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    floor = crate.xyz[2] - crate.size[2]
    R = RestingOrientation(spec, spec.R_WM)  # lying on its side, 3 mm above the floor
    joint.SetPose(pc, RigidTransform(RotationMatrix(R), PlaceInCrate(spec, R, crate).p_WM))
    settled, t = SettledMushrooms(1, SleepConfig()), 0.0

    def motion(i):
        V = plant.EvalBodySpatialVelocityInWorld(pc, body)
        return float(np.linalg.norm(V.translational())), float(np.linalg.norm(V.rotational()))

    def contacts():
        results = plant.get_contact_results_output_port().Eval(pc)
        return results.num_point_pair_contacts() + results.num_hydroelastic_contacts()

    lock = []
    while not lock and t < 3.0:
        t += DT
        simulator.AdvanceTo(t)
        lock, _ = settled.Step(DT, np.array([0]), (), motion)
    assert lock == [0] and 0.5 <= t < 1.5 and contacts() > 0  # lying on the floor
    joint.Lock(pc)
    p_asleep = plant.EvalBodyPoseInWorld(pc, body).translation()
    simulator.AdvanceTo(t + 0.2)
    assert contacts() == 0  # out of the solve
    np.testing.assert_allclose(plant.EvalBodyPoseInWorld(pc, body).translation(), p_asleep, atol=1e-12)
    assert floor < p_asleep[2] < floor + 0.05
    joint.Unlock(pc)
    simulator.AdvanceTo(t + 0.7)
    assert contacts() > 0
    np.testing.assert_allclose(plant.EvalBodyPoseInWorld(pc, body).translation(), p_asleep, atol=5e-4)
