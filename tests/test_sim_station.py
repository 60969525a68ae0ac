"""The collaborative workcell diagram: it builds, and a short closed-loop run picks."""

import pytest
from pydrake.systems.analysis import Simulator

from hrc_planner.sim.run import Simulate, WorldManager
from hrc_planner.sim.scenario import LoadScenario
from hrc_planner.sim.station import MakeHrcStation


@pytest.fixture(scope="module")
def station():
    return MakeHrcStation(LoadScenario())


def test_diagram_has_the_stages(station):
    names = {s.get_name() for s in station.diagram.GetSystems()}
    for name in ("planner", "predictor", "operator", "oracle_grasps", "gripper", "shelf_state"):
        assert name in names
    assert len(station.workcell.mushrooms) >= 8
    assert station.operator_geometry is not None and len(station.operator_geometry.geometry_ids) >= 9


def test_separation_metric_matches_scene_graph(station):
    simulator = Simulator(station.diagram)
    simulator.Initialize()
    world = WorldManager(station, simulator)
    simulator.AdvanceTo(0.3)
    query = station.scene_graph.get_query_output_port().Eval(world.sg_context)
    plant = station.plant
    robot = [g for b in plant.GetBodyIndices(station.robot) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    exact = min(
        query.ComputeSignedDistancePairClosestPoints(a, o).distance
        for a in robot for o in station.operator_geometry.geometry_ids
    )  # fmt: skip
    assert world._Separation().min() == pytest.approx(exact, abs=1e-6)


def test_short_run_picks_without_touching_the_operator():
    scenario = LoadScenario()
    metrics = Simulate(scenario, duration=12.0, progress=False)
    assert metrics.picked_robot >= 1
    assert metrics.robot_operator_contacts == 0 and metrics.min_separation_m > 0.0
    assert metrics.picked_operator >= 1  # the operator works at the same time
    assert metrics.replans >= 100 and metrics.replan_ms_p50 > 0
    assert metrics.peak_force_n > 1.0  # the gripper squeezed a stipe
    assert metrics.cycle_time_s is not None and 3.0 < metrics.cycle_time_s < 12.0


def test_no_operator_scenario_runs():
    scenario = LoadScenario(scenario_name="no_operator")
    metrics = Simulate(scenario, duration=1.0, progress=False)
    assert metrics.min_separation_m is None and metrics.robot_operator_contacts == 0
