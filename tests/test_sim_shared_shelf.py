"""The shared shelf: an operator who is not told the robot's target and hesitates or switches
near the robot's gripper, the scenario that sets it up, and the run metrics of the conflicts."""

import json
import math
from dataclasses import asdict

import numpy as np
import pytest

from hrc_planner.skeleton.picking import OperatorConfig, PickingOperator, default_picking_layout
from hrc_planner.sim.conflicts import ConflictCounter, OperatorHeadingFor, RetreatCounter
from hrc_planner.sim.delays import ResponseTimeline

DT = 1.0 / 60.0
FAR = np.array([5.0, 5.0, 5.0])  # a gripper nowhere near the shelf


@pytest.fixture(scope="module")
def layout():
    return default_picking_layout(seed=0)


def _Reaching(cfg, layout):
    """An operator well into its first reach (the gripper far), and the time."""
    op = PickingOperator(cfg, *layout)
    available = np.ones(len(layout[0]), dtype=bool)
    t = 0.0
    while op.phase != "reach":
        op.update(t, available, FAR)
        t += DT
    return op, available, t


def _Run(op, available, t, gripper, seconds):
    events = []
    for _ in range(int(round(seconds / DT))):
        events += op.update(t, available, gripper)
        t += DT
    return events, t


def test_hesitates_in_a_constructed_conflict_then_resumes_the_same_mushroom(layout):
    cfg = OperatorConfig(seed=3, hesitation_distance=0.15, switch_probability=0.0, hesitation_max_s=5.0)
    op, available, t = _Reaching(cfg, layout)
    target = op.current_target
    gripper = layout[0][target] + [0.0, -0.05, 0.0]  # the robot's gripper 5 cm from its grip point
    events, t = _Run(op, available, t, gripper, 1.5)
    kinds = [(e.kind, e.mushroom_id) for e in events]
    assert ("hesitate", target) in kinds and op.hesitating == target and op.phase == "hesitate"
    stop = next(e.time for e in events if e.kind == "hesitate")
    # It reacted after a reaction time within the drawn bounds, and stands still while it waits.
    assert 0.1 <= stop - (t - 1.5) <= 1.5
    held = op.pose(t)[op.joint_names.index("r_hand")]
    np.testing.assert_allclose(op.pose(t - 0.3)[op.joint_names.index("r_hand")], held, atol=1e-6)
    assert np.linalg.norm(held - layout[0][target]) > 0.02  # stopped short of the grip
    waited = op.hesitation_s
    assert waited == pytest.approx(t - DT - stop, abs=1e-9) and waited > 0.3
    # The gripper leaves: one reaction time later it reaches for the same mushroom again.
    events, t = _Run(op, available, t, FAR, 2.0)
    kinds = [(e.kind, e.mushroom_id) for e in events]
    assert ("resume", target) in kinds and ("reach_start", target) in kinds
    assert op.hesitating is None and op.current_target == target and op.switches == 0
    assert op.hesitation_s > waited  # the reaction to its leaving is waited too
    resume = next(e.time for e in events if e.kind == "resume")
    assert op.hesitation_s == pytest.approx(resume - stop)


def test_an_arm_across_the_way_blocks_the_reach(layout):
    """Not the gripper at the mushroom: a robot point halfway along the rest of the reach."""
    cfg = OperatorConfig(seed=3, hesitation_distance=0.1, switch_probability=0.0)
    op, available, t = _Reaching(cfg, layout)
    target = op.current_target
    hand = op.pose(t)[op.joint_names.index("r_hand")]
    across = 0.5 * (hand + layout[0][target])
    assert np.linalg.norm(across - layout[0][target]) > 0.1  # far from the mushroom itself
    points = np.stack([FAR, across, [np.nan, 0.0, 0.0]])  # a non-finite point is ignored
    events, t = _Run(op, available, t, points, 1.5)
    assert ("hesitate", target) in [(e.kind, e.mushroom_id) for e in events]


def test_it_does_not_walk_into_the_robot(layout):
    """A robot point where the operator's own elbow will be 0.9 s into its walk, away from the
    way from its hand to the mushroom: it stops before it gets there."""
    cfg = OperatorConfig(seed=3, hesitation_distance=0.1, switch_probability=0.0)
    op = PickingOperator(cfg, *layout)
    available = np.ones(len(layout[0]), dtype=bool)
    op.update(0.0, available, FAR)
    assert op.phase == "walk"
    elbow = op.joint_names.index("r_elbow")
    point = op.poses([0.9])[0, elbow] + [0.0, -0.05, 0.0]
    events, t = _Run(op, available, 0.0, point, 1.0)
    assert ("hesitate", op.current_target) in [(e.kind, e.mushroom_id) for e in events]
    stop = next(e.time for e in events if e.kind == "hesitate")
    closest = min(np.linalg.norm(op.pose(s)[elbow] - point) for s in np.arange(0.0, t, DT))
    assert stop < 0.9 and closest > 0.05


def test_a_switch_leaves_the_blocked_mushroom_at_once(layout):
    cfg = OperatorConfig(seed=3, hesitation_distance=0.15, switch_probability=1.0)
    op, available, t = _Reaching(cfg, layout)
    target = op.current_target
    events, t = _Run(op, available, t, layout[0][target], 1.5)
    assert [e.kind for e in events if e.mushroom_id == target] == ["switch"]
    assert op.switches >= 1 and op.hesitation_s == 0.0
    assert op.current_target != target  # another mushroom, or none while the robot is in the way


def test_a_long_wait_ends_in_a_switch(layout):
    cfg = OperatorConfig(seed=3, hesitation_distance=0.15, switch_probability=0.0, hesitation_max_s=1.0)
    op, available, t = _Reaching(cfg, layout)
    target = op.current_target
    events, t = _Run(op, available, t, layout[0][target], 3.0)
    kinds = [e.kind for e in events if e.mushroom_id == target]
    assert kinds == ["hesitate", "switch"]
    stop, switch = (e.time for e in events if e.mushroom_id == target)
    assert switch - stop == pytest.approx(1.0, abs=DT + 1e-9)
    assert op.hesitation_s == pytest.approx(switch - stop) and op.current_target != target


def test_reactions_are_seeded_and_deterministic(layout):
    def events(seed):
        cfg = OperatorConfig(seed=seed, hesitation_distance=0.15, switch_probability=0.5)
        op, available, t = _Reaching(cfg, layout)
        gripper = layout[0][op.current_target]
        out, _ = _Run(op, available, t, gripper, 4.0)
        return [(round(e.time, 9), e.kind, e.mushroom_id) for e in out], op.hesitation_s

    assert events(3) == events(3)
    firsts = {tuple(e for e in events(s)[0] if e[1] in ("hesitate", "switch"))[:1] for s in range(6)}
    assert len({f[0][1] for f in firsts if f}) == 2  # both reactions occur across seeds
    times = {f[0][0] for f in firsts if f}
    assert len(times) > 1  # and the reaction times differ


def test_without_hesitation_distance_the_gripper_changes_nothing(layout):
    cfg = OperatorConfig(seed=3)
    a, b = PickingOperator(cfg, *layout), PickingOperator(cfg, *layout)
    available = np.ones(len(layout[0]), dtype=bool)
    ea, eb = [], []
    for k in range(int(6.0 / DT)):
        ea += a.update(k * DT, available)
        eb += b.update(k * DT, available, layout[0][3])
    assert ea == eb and b.hesitation_s == 0.0 and b.switches == 0


def test_does_not_choose_the_mushroom_at_the_gripper(layout):
    cfg = OperatorConfig(seed=3, hesitation_distance=0.15)
    free = PickingOperator(cfg, *layout)
    available = np.ones(len(layout[0]), dtype=bool)
    free.update(0.0, available, FAR)
    first = free.current_target
    blocked = PickingOperator(cfg, *layout)
    blocked.update(0.0, available, layout[0][first])
    assert blocked.current_target is not None and blocked.current_target != first
    with pytest.raises(ValueError, match="robot must be \\[K, 3\\] points"):
        blocked.update(0.1, available, [1.0, 2.0])


@pytest.mark.parametrize(
    "field, value",
    [("hesitation_distance", -0.1), ("reaction_time_s", 0.0), ("reaction_time_sigma", 2.0),
     ("switch_probability", 1.5), ("hesitation_max_s", 0.0)],
)  # fmt: skip
def test_operator_config_rejects_bad_reaction_values(field, value):
    with pytest.raises(ValueError, match=f"OperatorConfig.{field}"):
        OperatorConfig(**{field: value})


# ---------------------------------------------------------------------------------------------
# The Drake side: the operator source sees the gripper, the shelf state hides or shows the
# robot's target.


def test_operator_source_hesitates_at_a_fixed_gripper(layout):
    from pydrake.systems.analysis import Simulator

    from hrc_planner.sim.operator import OperatorSource

    cfg = OperatorConfig(seed=3, hesitation_distance=0.15, switch_probability=0.0, hesitation_max_s=5.0)
    op, _, t0 = _Reaching(cfg, layout)
    source = OperatorSource(op)
    context = source.CreateDefaultContext()
    context.SetTime(t0)
    source.GetInputPort("robot_points").FixValue(context, layout[0][op.current_target][None, :])
    simulator = Simulator(source, context)
    simulator.Initialize()
    simulator.AdvanceTo(t0 + 1.5)
    status = source.GetOutputPort("operator_status").Eval(context)
    assert status.hesitating == op.current_target and status.phase == "hesitate"
    assert status.hesitation_s > 0.3 and any(e.kind == "hesitate" for e in status.events)
    # Unconnected, the operator sees no robot.
    context = source.CreateDefaultContext()
    context.SetTime(t0)
    simulator = Simulator(source, context)
    simulator.Initialize()
    simulator.AdvanceTo(t0 + 1.5)
    assert source.GetOutputPort("operator_status").Eval(context).hesitation_s == 0.0


@pytest.mark.parametrize("sees", [True, False])
def test_sees_robot_target_decides_whether_the_operator_may_pick_it(layout, sees):
    from hrc_planner.sim.station import ShelfState

    n = len(layout[0])
    shelf = ShelfState(n, sees_reserved=sees)
    context = shelf.CreateDefaultContext()
    op = PickingOperator(OperatorConfig(seed=3), *layout)
    op.update(0.0, np.ones(n, dtype=bool))
    robot_target = op.current_target  # the robot goes for the operator's mushroom
    reserved = np.zeros(n, dtype=bool)
    reserved[robot_target] = True
    shelf.SetStatus(context, np.zeros(n, dtype=int), reserved)
    available = shelf.GetOutputPort("mushroom_available").Eval(context)
    assert available[robot_target] == (not sees) and available.sum() == n - sees
    op.update(0.5, available)
    assert (op.current_target == robot_target) == (not sees)


def test_shelf_state_gives_the_robot_task_to_the_operator():
    from hrc_planner.sim.station import ShelfState

    shelf = ShelfState(4)
    context = shelf.CreateDefaultContext()
    np.testing.assert_array_equal(shelf.GetOutputPort("robot_task").Eval(context), [-1, -1])
    shelf.SetStatus(context, np.zeros(4, dtype=int), np.zeros(4, dtype=bool), going_for=2, holds=None)
    np.testing.assert_array_equal(shelf.GetOutputPort("robot_task").Eval(context), [2, -1])
    shelf.SetStatus(context, np.zeros(4, dtype=int), np.zeros(4, dtype=bool), going_for=2, holds=2)
    np.testing.assert_array_equal(shelf.GetOutputPort("robot_task").Eval(context), [2, 2])


# ---------------------------------------------------------------------------------------------
# The scenario.


def test_shared_shelf_loads_and_shares_the_shelf():
    from hrc_planner.sim.scenario import LoadScenario
    from hrc_planner.sim.workcell import SampleMushrooms

    sc = LoadScenario(scenario_name="shared_shelf")
    default = LoadScenario(scenario_name="default")
    op = sc.operator
    assert op.sees_robot_target is False and default.operator.sees_robot_target is True
    # The zoned default's operator reacts to the robot by the same rule; where hand and gripper
    # meet by design (co-picking, hand-over) it does not.
    assert op.hesitation_distance > 0 and default.operator.hesitation_distance == op.hesitation_distance
    for name in ("co_picking", "handover"):
        assert LoadScenario(scenario_name=name).operator.hesitation_distance == 0.0
    assert op.choice_temperature > 0.1 and default.operator.choice_temperature is None
    assert sc.robot.zone_x_min is None and sc.robot.base_xyz == default.robot.base_xyz
    # The same walking range (the layout's arm gap), but no mushroom is left to the robot.
    assert op.x_range == default.operator.x_range and op.x_range[1] <= 0.15
    caps = np.array([spec.p_WCap[0] for spec in SampleMushrooms(sc.shelf, sc.mushrooms)])
    # More of the shelf than the default's zone, up to where the arm gap holds (the test below).
    assert np.sum(caps <= op.zone_x_max) > np.sum(caps <= default.operator.zone_x_max)
    # The station hands the operator's choice and reaction settings to the simulated operator.
    from hrc_planner.sim.station import _OperatorConfig

    person = _OperatorConfig(sc)
    assert (person.choice_temperature, person.hesitation_distance) == (op.choice_temperature, op.hesitation_distance)
    assert (person.reaction_time_s, person.switch_probability, person.hesitation_max_s) == (
        op.reaction_time_s, op.switch_probability, op.hesitation_max_s)  # fmt: skip


def test_co_picking_shares_its_target_and_waits_for_the_jaws():
    from hrc_planner.sim.scenario import LoadScenario
    from hrc_planner.sim.station import OperatorGripPoint, _OperatorConfig
    from hrc_planner.sim.workcell import SampleMushrooms

    sc = LoadScenario(scenario_name="co_picking")
    op = sc.operator
    # The robot goes for the operator's target on the whole shelf; the operator is not told to
    # leave it, works where both reach, waits for the jaws and takes the cap.
    assert sc.robot.zone_x_min is None and op.sees_robot_target is False
    assert op.zone_x_min is not None and op.zone_x_min < op.zone_x_max and op.grip == "cap"
    assert _OperatorConfig(sc).partner_wait_s == op.partner_wait_s > 0
    assert LoadScenario(scenario_name="default").operator.partner_wait_s == 0.0
    spec = SampleMushrooms(sc.shelf, sc.mushrooms)[0]
    # The palm is out beyond the cap's face, on the stipe's axis; the stipe grip a third out.
    beyond = np.dot(OperatorGripPoint(spec, "cap") - spec.p_WCap, spec.stipe_axis_W)
    assert beyond == pytest.approx(0.5 * spec.cap_thickness + 0.02)
    np.testing.assert_allclose(OperatorGripPoint(spec, "stipe"), spec.p_WStipe(0.3))


@pytest.mark.parametrize(
    "text, key",
    [
        ("{operator: {sees_robot_target: 1}}", "operator.sees_robot_target: expected true/false"),
        ("{operator: {sees_robot_target: maybe}}", "operator.sees_robot_target: expected true/false"),
        ("{operator: {hesitation_distance: -0.1}}", "operator.hesitation_distance: in \\[0, 1\\] m"),
        ("{operator: {hesitation_distance: .nan}}", "operator.hesitation_distance: expected a finite number"),
        ("{operator: {reaction_time_s: 0.01}}", "operator.reaction_time_s: in \\[0.1, 1.5\\] s"),
        ("{operator: {reaction_time_sigma: 3.0}}", "operator.reaction_time_sigma: in \\[0, 1\\]"),
        ("{operator: {switch_probability: 1.2}}", "operator.switch_probability: in \\[0, 1\\]"),
        ("{operator: {hesitation_max_s: 0.0}}", "operator.hesitation_max_s: must be > 0"),
        ("{operator: {partner_wait_s: -1.0}}", "operator.partner_wait_s: in \\[0, 10\\] s"),
        ("{operator: {grip: thumb}}", "operator.grip: must be 'stipe' or 'cap'"),
        ("{operator: {hesitation_max_s: soon}}", "operator.hesitation_max_s: expected a finite number"),
        ("{operator: {choice_temperature: -1.0}}", "operator.choice_temperature: in \\[0, 2\\] m"),
    ],
)
def test_bad_reaction_values_name_the_key(text, key):
    from hrc_planner.sim.scenario import LoadScenario, ScenarioError

    with pytest.raises(ScenarioError, match=r"shared_shelf\].*" + key):
        LoadScenario(scenario_name="shared_shelf", scenario_text=text)


# ---------------------------------------------------------------------------------------------
# The counters, on constructed timelines.


def test_conflict_episodes_by_hand():
    c = ConflictCounter(debounce_s=0.5)
    timeline = [  # (t, robot target, operator target)
        (0.0, None, 2), (0.1, 2, 2), (0.2, 2, 2),  # episode 1 over mushroom 2
        (0.3, 2, None), (0.5, 2, 2),  # resumed within 0.5 s: the same episode
        (0.6, 3, 2), (1.5, 2, 2),  # resumed 0.9 s later: episode 2
        (1.6, 4, 4),  # another mushroom straight away: episode 3
        (1.7, None, 4), (1.8, 5, 6),
    ]
    for t, r, o in timeline:
        c.Step(t, r, o)
    assert c.conflicts == 3
    assert OperatorHeadingFor("reach", 3) == 3 and OperatorHeadingFor("hesitate", 3) == 3
    assert OperatorHeadingFor("carry", 3) is None and OperatorHeadingFor("walk", None) is None


def test_retreats_by_hand():
    r = RetreatCounter()
    for mode, target in [
        ("IDLE", None), ("APPROACH", 1), ("RETREAT", None),  # gave 1 up: 1
        ("APPROACH", 2), ("HOLD", 2), ("HOLD", None), ("RETREAT", None),  # gave 2 up while braking: 2
        ("APPROACH", 3), ("DESCEND", 3), ("GRIP", 3), ("DETACH", 3), ("CARRY", 3), ("LOWER", 3),
        ("RELEASE", 3), ("IDLE", None),  # picked: none
        ("APPROACH", 4), ("DESCEND", 4), ("GRIP", 4), ("RELEASE", 4), ("RETREAT", None),  # co-pick done
        ("APPROACH", 5), ("EVADE", 5), ("APPROACH", 6),  # 5 given up for 6: 3
    ]:
        r.Step(mode, target)
    assert r.retreats == 3


def test_response_timeline_gives_the_response_measures():
    tl = ResponseTimeline("independent")
    modes = ["IDLE"] * 10 + ["APPROACH"] * 10 + ["DESCEND"] * 5 + ["CARRY"] * 10 + ["IDLE"] * 15
    for k, m in enumerate(modes):
        tl.Sample(0.1 * k, m, m == "CARRY")
    tl.Reach(0.5, 7, True)  # free: answered by the arrival at 2.0 at mushroom 1
    tl.Reach(2.6, 8, True)  # busy
    tl.Reach(4.0, 9, False)  # free, nothing the robot could do
    tl.Arrival(2.0, 1)
    tl.Pick(3.5, 1)
    m = tl.Metrics(5.0)
    assert m.interaction_delay_s == pytest.approx(1.5) and m.interaction_delays == 1 and m.response_rate == 1.0
    assert m.single_cycle_s == pytest.approx(3.0) and (m.busy, m.unreachable) == (1, 1)
    with pytest.raises(ValueError, match="planner_mode"):
        ResponseTimeline("solo")
    co = ResponseTimeline("co_picking")
    co.Sample(0.0, "IDLE", False)
    co.Reach(1.0, 4, True)
    co.Detach(0.5, 4)
    co.Detach(2.5, 4)
    assert co.Reaches()[0].deadline == 2.5 and co.rule == "same"
    assert co.Metrics(3.0).censored == 1  # no arrival by the operator's detach


# ---------------------------------------------------------------------------------------------
# A short closed loop of the shared shelf.


def test_shared_shelf_closed_loop_metrics_exist_and_agree():
    from hrc_planner.sim.run import Simulate
    from hrc_planner.sim.scenario import LoadScenario

    sc = LoadScenario(scenario_name="shared_shelf")
    m = Simulate(sc, duration=6.0, progress=False)
    d = asdict(m)
    json.dumps(d, allow_nan=False)
    for key in ("conflicts", "robot_retreats", "operator_switches", "interaction_delays", "single_cycles"):
        assert isinstance(d[key], int) and d[key] >= 0, key
    assert 0.0 <= m.operator_hesitation_s <= m.duration_s
    assert m.single_cycles <= m.interaction_delays
    if m.interaction_delays:
        assert 0.0 <= m.interaction_delay_s <= 10.0 and 0.0 <= m.response_rate <= 1.0
    else:
        assert m.interaction_delay_s is None and m.response_rate is None
    reaches = m.interaction_delays + m.reaches_busy + m.reaches_unreachable + m.reaches_unresolved
    assert reaches >= 1  # the operator reached at least once in 6 s
    assert m.robot_operator_contacts == 0 and m.min_separation_m is not None
    assert math.isfinite(m.min_separation_m) and m.min_separation_m > 0.0


@pytest.mark.parametrize("seed, beyond", [(0, True), (5, False)])  # seed 0 has caps in (0.55, 0.6]
def test_the_shared_shelf_operator_keeps_the_arm_gap_from_the_robot_fixed_links(seed, beyond):
    """As tests/test_sim_layout.py for the default: picking wherever its zone lets it (the
    robot's side included), the operator's body and arms keep ISO 13854's 120 mm arm gap from
    the robot's pedestal and shoulder (the zone's bound, `zone_x_max`, is set for this)."""
    from hrc_planner.planning.robot_model import SphereCapsuleDistances
    from hrc_planner.sim.scenario import LoadScenario, SeedScenario
    from hrc_planner.sim.station import MakeHrcStation

    sc = SeedScenario(LoadScenario(scenario_name="shared_shelf"), seed)
    st = MakeHrcStation(sc)
    # The station: the operator is not told the robot's target, and it sees the gripper.
    assert st.shelf_state.sees_reserved is False
    points = st.diagram.GetSubsystemByName("robot_points")
    context = st.diagram.CreateDefaultContext()
    seen = points.GetOutputPort("positions").Eval(points.GetMyContextFromRoot(context))
    grasp = st.plant.GetFrameByName("panda_grasp").CalcPoseInWorld(st.plant.GetMyContextFromRoot(context))
    assert seen.shape == (7, 3) and np.allclose(seen[-1], grasp.translation())
    model = st.planner.core.model
    fixed = [i for i, n in enumerate(model.spheres.body_names) if n in ("panda_link0", "panda_link1")]
    model.kinematics.SetArmPositions(model.plant_context, np.asarray(sc.robot.q_home, dtype=float))
    p_WS, r_S = model.kinematics.Calc(model.plant_context)[0][fixed], model.spheres.radius[fixed]
    operator = st.operator
    available = np.asarray(st.shelf_state.operator_zone, dtype=bool).copy()  # what it may pick
    worst, picked_right = np.inf, 0
    zoned = LoadScenario(scenario_name="default").operator.zone_x_max  # the default leaves x > this to the robot
    for t in np.arange(0.0, 60.0, 0.04):
        for e in operator.update(t, available):
            if e.kind == "grip":
                available[e.mushroom_id] = False
                picked_right += st.workcell.mushrooms[e.mushroom_id].p_WCap[0] > zoned
        a, b, r = st.body_model.segments(operator.pose(t))
        worst = min(worst, float(SphereCapsuleDistances(p_WS, r_S, a, b, r)[0].min()))
    assert worst >= 0.12, worst
    assert (picked_right >= 1) == beyond  # it also picks what the zoned default leaves to the robot


def test_sweep_summary_reports_the_runs_conflict_measures():
    from hrc_planner.sim.run import RunMetrics
    from hrc_planner.study.sweep import Summarise

    records = [
        {"run_id": f"reactive-s{s}", "spec": {"policy": "reactive", "seed": s, "duration": 6.0},
         "metrics": asdict(RunMetrics(conflicts=c, robot_retreats=r, operator_hesitation_s=h))}
        for s, (c, r, h) in enumerate([(2, 1, 0.5), (4, 0, 1.5)])
    ]  # fmt: skip
    summary = Summarise(records)["policies"]["reactive"]
    assert (summary["conflicts"], summary["robot_retreats"], summary["operator_hesitation_s"]) == (3.0, 0.5, 1.0)


def test_a_run_stopped_early_gives_its_response_measures():
    """A stopped run's time is rounded; the timelines sampled up to it still fit inside it."""
    from hrc_planner.sim.run import Simulate
    from hrc_planner.sim.scenario import LoadScenario

    calls = iter(range(1000))
    m = Simulate(LoadScenario(scenario_name="shared_shelf"), duration=2.0, progress=False,
                 stop=lambda: next(calls) >= 6)  # fmt: skip
    assert m.complete is False and m.duration_s == pytest.approx(0.12)
    assert m.interaction_delays == 0 and m.conflicts == 0 and m.robot_retreats == 0


def test_a_constructed_conflict_in_the_closed_loop_is_counted():
    """Two mushrooms mid-shelf: the operator, not told the robot's target, and the robot both go
    for the same one at the start; the robot gives it up to the operator (a retreat)."""
    from hrc_planner.sim.run import Simulate
    from hrc_planner.sim.scenario import LoadScenario

    sc = LoadScenario(scenario_name="shared_shelf", scenario_text="{mushrooms: {count: 2, x_range: [0.2, 0.5]}}")
    m = Simulate(sc, duration=3.0, progress=False)
    assert m.conflicts >= 1 and m.robot_retreats >= 1
    assert m.robot_operator_contacts == 0


def test_with_everything_blocked_it_steps_away_from_the_robot(layout):
    cfg = OperatorConfig(seed=3, hesitation_distance=0.25)
    op = PickingOperator(cfg, *layout)
    nothing = np.zeros(len(layout[0]), dtype=bool)
    chest = op.pose(0.0)[op.joint_names.index("chest")]
    robot = chest + [0.15, 0.05, 0.0]  # beside its chest, on its right
    root0 = op.pose(0.0)[op.joint_names.index("pelvis")][:2]
    for k in range(int(1.5 / DT)):
        op.update(k * DT, nothing, robot)
    root = op.pose(op.time)[op.joint_names.index("pelvis")][:2]
    assert op.current_target is None and root[0] < root0[0] - 0.1 and root[1] <= root0[1]
    assert np.linalg.norm(op.pose(op.time)[op.joint_names.index("chest")] - robot) > 0.25
    # Without the robot near, it stands where it is.
    still = PickingOperator(cfg, *layout)
    for k in range(int(1.5 / DT)):
        still.update(k * DT, nothing, FAR)
    np.testing.assert_allclose(still.pose(still.time)[still.joint_names.index("pelvis")][:2], root0, atol=1e-6)
