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


def test_a_mushrooms_grasp_plan_does_not_depend_on_where_the_last_query_left_the_fingers():
    """Every clearance of a grasp plan is judged with the jaws at the grasp's opening: a query
    that left the planning model's fingers closed or wide open changes nothing. (Seed 14's
    mushroom 3 grows by a bag: with the jaws at its opening the finger bodies are 3.6 mm from the
    bag at the grasp, with them closed 2.5 mm, wide open over 1 cm; it was plannable or not by
    the planner's history.)"""
    import numpy as np

    from hrc_planner.sim.scenario import SeedScenario

    station = MakeHrcStation(SeedScenario(LoadScenario(), 14))
    core = station.planner.core
    wp, model = core.waypoints, core.model
    context = station.diagram.CreateDefaultContext()
    source = station.grasp_source
    grasps = source.GetOutputPort("grasp_candidates").Eval(source.GetMyContextFromRoot(context))
    mushrooms = sorted({g.mushroom_id for g in grasps if g.mushroom_id is not None})
    assert 3 in mushrooms
    found = 0
    for m in mushrooms:
        plans = []
        for fingers in (0.0, 0.04):
            model.SetArm(wp.q_hub, fingers=fingers)
            plans.append(wp.ForMushroom(m, grasps, wp.q_hub, cache={})[0])
        assert (plans[0] is None) == (plans[1] is None), m
        if plans[0] is not None:
            found += 1
            np.testing.assert_allclose(plans[0].descend, plans[1].descend, atol=1e-9)
            np.testing.assert_allclose(plans[0].lift, plans[1].lift, atol=1e-9)
    assert found == len(mushrooms)  # mushroom 3 too: the jaws keep AT_STIPE_MARGIN from its bag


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
