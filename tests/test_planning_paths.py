"""The collision-free path layer, the certification gate and the low release, on constructed
scenes: the Panda with a board across its way, or a crate."""

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import SpatialInertia

from hrc_planner.planning.certify import BrakeAlong, Certify
from hrc_planner.planning.closed_loop import KinematicLoop
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.settings import PlannerConfig
from hrc_planner.planning.system import PlannerSystem
from hrc_planner.planning.timing import FitJointPath
from hrc_planner.planning.types import Mode, MushroomStatus, Observation, PlannerState
from hrc_planner.sim import models as M
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import PredictedMotion, SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21

Q_HOME = np.array([0.0, -0.8, 0.0, -2.5, 0.0, 2.1, 0.785])
Q_A = Q_HOME + np.array([0.9, 0.5, 0.0, 0.6, 0.0, -0.2, 0.0])
Q_B = Q_HOME + np.array([-0.9, 0.5, 0.0, 0.6, 0.0, -0.2, 0.0])


def _BoxModel(X_WB: RigidTransform, size, path_config=None) -> PlanningModel:
    def add(plant):
        arm = M.AddPanda(plant).arm
        inst = plant.AddModelInstance("board")
        body = plant.AddRigidBody("board", inst, SpatialInertia.SolidBoxWithMass(1.0, *size))
        plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WB)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Box(*size), "board", CoulombFriction(0.5, 0.5))
        return arm

    return PlanningModel(add, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME, finalize_callback=M.ApplyPandaCollisionFilters,
                         path_config=path_config)  # fmt: skip


def test_the_checks_give_the_same_answers_on_two_threads():
    """Edge and batched checks on two threads (`PathConfig.threads`) answer as on one."""
    from hrc_planner.planning.paths import PathConfig

    X = RigidTransform([0.45, 0.0, 0.35])
    one, two = _BoxModel(X, (0.3, 0.6, 0.02)), _BoxModel(X, (0.3, 0.6, 0.02), PathConfig(threads=2))
    assert two.static.parallelism.num_threads() == 2
    rng = np.random.default_rng(3)
    qs = [Q_HOME + rng.normal(0.0, 0.6, 7) for _ in range(41)]
    edges = [(one.static.EdgeFree(a, b, 0.02), two.static.EdgeFree(a, b, 0.02)) for a, b in zip(qs[:-1], qs[1:])]
    assert all(x == y for x, y in edges) and 0 < sum(x for x, _ in edges) < len(edges)  # some free, some not
    polylines = [(one.static.PolylineFree(np.stack(qs[k:k + 3]), 0.02), two.static.PolylineFree(np.stack(qs[k:k + 3]), 0.02))
                 for k in range(0, 30, 3)]  # fmt: skip
    assert all(x == y for x, y in polylines)


@pytest.fixture(scope="module")
def free_model():
    return PlanningModel(lambda p: M.AddPanda(p).arm, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME,
                         finalize_callback=M.ApplyPandaCollisionFilters)  # fmt: skip


@pytest.fixture(scope="module")
def board_model(free_model):
    """A board straight across the gripper's straight joint-space sweep from Q_A to Q_B."""
    p_mid = free_model.X_WG(0.5 * (Q_A + Q_B)).translation()
    return _BoxModel(RigidTransform(p_mid), (0.04, 0.14, 0.30))


def test_the_path_goes_around_a_board_and_every_edge_is_free(board_model):
    m = board_model
    assert m.contact.ConfigFree(Q_A, 0.04) and m.contact.ConfigFree(Q_B, 0.04)
    assert not m.contact.EdgeFree(Q_A, Q_B, 0.04)  # the straight joint-space path crosses the board
    result = m.paths.Plan(Q_A, Q_B, fingers=0.04)
    assert result.method == "rrt_connect" and result.waypoints is not None
    np.testing.assert_allclose(result.waypoints[0], Q_A)
    np.testing.assert_allclose(result.waypoints[-1], Q_B)
    # Independently of the checker: the spline the timing follows, sampled every 2 mm of joint
    # path, keeps the padding from the board by SceneGraph's signed distances.
    path, knots = FitJointPath(result.waypoints)
    s = np.linspace(0.0, knots[-1], int(knots[-1] / 0.002) + 2)
    d = [m.MinDistance(path.value(x)[:, 0], max_distance=0.2) for x in s]
    assert min(d) > 0.0
    assert min(d) >= m.path_config.padding - 0.003  # the padding, up to the edge step's sag


def test_a_blocked_edge_detours_through_the_nearest_free_via(board_model):
    """Two via configurations whose edges clear the board: the shorter detour is taken, and a via
    whose edges are blocked is never used."""
    from hrc_planner.planning.paths import PathPlanner

    m = board_model
    above = Q_HOME + np.array([0.0, -0.3, 0.0, 0.9, 0.0, -0.6, 0.0])  # the arm raised over the board
    far = above + np.array([0.0, -0.2, 0.0, 0.4, 0.0, -0.2, 0.0])  # raised further: a longer detour
    blocked = 0.5 * (Q_A + Q_B)
    for v in (above, far):
        assert m.static.EdgeFree(Q_A, v, 0.04) and m.static.EdgeFree(v, Q_B, 0.04)
    planner = PathPlanner(m.static, m.q_lower, m.q_upper, m.path_config, via=[blocked, far, above])
    result = planner.Plan(Q_A, Q_B, fingers=0.04)
    assert result.method == "via" and result.waypoints is not None
    # The waypoints pass through `above` (densified polyline Q_A -> above -> Q_B).
    assert min(np.abs(result.waypoints - above).max(axis=1)) < 1e-9
    assert all(np.abs(result.waypoints - blocked).max(axis=1) > 1e-3)


def test_a_search_path_faster_than_the_via_detour_is_taken_and_the_detour_is_kept_without_searches(board_model):
    """The via detour competes with the searches by the joint travel at the speed limits: a
    roundabout via loses to a search's path, and with no searches it is the path."""
    import dataclasses

    from hrc_planner.planning.paths import PathPlanner

    m = board_model
    # Over the board, the wrist turned 2 rad out and back: free, but slow.
    roundabout = Q_HOME + np.array([0.0, -0.3, 0.0, 0.9, 0.0, -0.6, 2.0])
    assert m.static.EdgeFree(Q_A, roundabout, 0.04) and m.static.EdgeFree(roundabout, Q_B, 0.04)
    speeds = m.v_max
    planner = PathPlanner(m.static, m.q_lower, m.q_upper, m.path_config, via=[roundabout], speeds=speeds)
    result = planner.Plan(Q_A, Q_B, fingers=0.04)
    assert result.method == "rrt_connect" and result.waypoints is not None
    via_time = planner.TravelTime(np.stack([Q_A, roundabout, Q_B]))
    assert planner.TravelTime(result.waypoints) < via_time
    # TravelTime: each segment at its slowest joint's pace.
    assert via_time == pytest.approx(np.max(np.abs(roundabout - Q_A) / speeds) + np.max(np.abs(Q_B - roundabout) / speeds))
    only_via = PathPlanner(m.static, m.q_lower, m.q_upper, dataclasses.replace(m.path_config, searches=0),
                           via=[roundabout], speeds=speeds)  # fmt: skip
    assert only_via.Plan(Q_A, Q_B, fingers=0.04).method == "via"


def test_a_query_via_near_the_straight_edge_is_taken_without_searching(board_model, monkeypatch):
    """A target's own via (`Plan(via=...)`) joins the planner's; a detour within VIA_GOOD_ENOUGH
    of the straight edge's travel time is the path and no search runs; a slower one is only a
    candidate beside the searches' paths."""
    from hrc_planner.planning.paths import VIA_GOOD_ENOUGH, PathPlanner

    m = board_model
    above = Q_HOME + np.array([0.0, -0.3, 0.0, 0.9, 0.0, -0.6, 0.0])
    planner = PathPlanner(m.static, m.q_lower, m.q_upper, m.path_config, speeds=m.v_max)
    straight = planner.TravelTime(np.stack([Q_A, Q_B]))
    assert planner.TravelTime(np.stack([Q_A, above, Q_B])) <= VIA_GOOD_ENOUGH * straight
    searches = []
    real = PathPlanner._Rrt
    monkeypatch.setattr(PathPlanner, "_Rrt", lambda self, *a: searches.append(1) or real(self, *a))
    result = planner.Plan(Q_A, Q_B, fingers=0.04, via=[None, above])
    assert result.method == "via" and not searches
    assert min(np.abs(result.waypoints - above).max(axis=1)) < 1e-9
    # The wrist turned 2 rad out and back on the way: slower than the bound allows, so searched.
    roundabout = above + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
    assert planner.TravelTime(np.stack([Q_A, roundabout, Q_B])) > VIA_GOOD_ENOUGH * straight
    planner.Plan(Q_A, Q_B, fingers=0.04, via=[roundabout])
    assert len(searches) == m.path_config.searches


def test_an_unreachable_goal_gives_no_path(board_model):
    m = board_model
    inside = None
    for q in np.linspace(Q_A, Q_B, 41):  # a configuration in the board
        if not m.contact.ConfigFree(q, 0.04):
            inside = q
            break
    result = m.paths.Plan(Q_A, inside, fingers=0.04)
    assert result.waypoints is None and result.method == "goal_in_collision"


BODY = CapsuleBodyModel()


def _Planner(model, **settings) -> PlannerSystem:
    nr = model.plant.num_positions(model.robot)
    return PlannerSystem(
        model, BODY, PlannerConfig(**settings), q_home=Q_HOME, X_WDrop=model.X_WG(Q_HOME),
        num_robot_positions=nr, finger_indices=(nr - 2, nr - 1),
    )  # fmt: skip


def _Operator(hand_at) -> np.ndarray:
    """A compact stand-in body [21, 3]: every joint within 5 cm of `hand_at`."""
    offsets = 0.05 * np.sin(np.arange(21)[:, None] * np.array([1.0, 2.0, 3.0]))
    return np.asarray(hand_at) + offsets


def _Predicted(t, centre_at) -> PredictedMotion:
    times = t + 0.04 * np.arange(26)
    return PredictedMotion(times, np.stack([_Operator(centre_at(tk)) for tk in times]), PICKING_21)


def test_certify_refuses_standing_in_the_way_and_allows_an_evasion(free_model):
    from pydrake.trajectories import PiecewisePolynomial

    planner = _Planner(free_model)
    p_G = free_model.X_WG(Q_HOME).translation()
    away = p_G + np.array([0.0, -1.2, 0.0])
    # Predicted to sweep through the gripper within 0.3 s.
    pred = _Predicted(0.0, lambda tk: away + min(1.0, tk / 0.3) * (p_G - away))
    still = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([Q_HOME, Q_HOME]))
    st = PlannerState(prediction=pred, trajectory=still)
    obs = Observation(time=0.0, q=Q_HOME, fingers=np.array([0.04, 0.04]))
    verdict = Certify(planner.core, st, obs, still, 0.0, 0.4, meeting=False)
    assert not verdict.certified and verdict.reason == "operator"
    # Moving out of the hand's way keeps clearly more margin than standing: certified.
    q_away = Q_HOME + np.array([-1.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    evade = PiecewisePolynomial.FirstOrderHold([0.0, 0.4], np.column_stack([Q_HOME, q_away]))
    assert Certify(planner.core, st, obs, evade, 0.0, 0.4, meeting=False).certified


def test_certify_at_a_meeting_keeps_half_the_hand_allowance_from_the_hand(free_model):
    """At a meeting point the partner capsules (the arms) are kept `hand_allowance` / 2 away,
    not inflated by the sensing uncertainty; elsewhere the hand keeps d_stop plus it."""
    from pydrake.trajectories import PiecewisePolynomial
    from scipy.optimize import brentq

    from hrc_planner.planning.robot_model import SphereCapsuleDistances

    planner = _Planner(free_model, hand_allowance=0.02)
    core, m = planner.core, free_model
    m.kinematics.SetArmPositions(m.plant_context, Q_HOME)
    p_WS, _ = m.kinematics.Calc(m.plant_context)
    p_G = m.X_WG(Q_HOME).translation()
    names = ("r_wrist", "r_hand", "r_fingertip")
    arm = [PICKING_21.index(n) for n in names]

    def body(y):
        """Far in front of the gripper (+y, away from the arm) but for the right hand, held out
        toward it with its fingertip at `y` in front of the grasp frame."""
        joints = np.tile(p_G + np.array([0.0, 2.0, 0.0]), (21, 1))
        joints[arm] = p_G + np.array([[0.0, y + 0.15, 0.0], [0.0, y + 0.05, 0.0], [0.0, y, 0.0]])
        return joints

    def hand_gap(y):
        a, b, r = core.view.body.segments(body(y))
        return SphereCapsuleDistances(p_WS, m.spheres.radius, a, b, r)[0].min()

    # The arm moves in to Q_HOME over 0.3 s, from a few centimetres farther back.
    q_back = Q_HOME + np.array([0.0, -0.08, 0.0, -0.08, 0.0, 0.0, 0.0])
    assert m.X_WG(q_back).translation()[1] < p_G[1] - 0.01
    move = PiecewisePolynomial.FirstOrderHold([0.0, 0.3], np.column_stack([q_back, Q_HOME]))
    obs = Observation(time=0.0, q=q_back, fingers=np.array([0.04, 0.04]))
    for gap, ok in ((0.015, True), (0.004, False)):
        y = brentq(lambda yy, g=gap: hand_gap(yy) - g, 0.0, 0.5, xtol=1e-5)
        pred = PredictedMotion(0.04 * np.arange(26), np.repeat(body(y)[None], 26, 0), PICKING_21)
        st = PlannerState(prediction=pred, trajectory=move)
        assert Certify(core, st, obs, move, 0.0, 0.3, meeting=True).certified == ok, gap
        # Not meeting: the hand is kept d_stop and the uncertainty away like the rest of the body.
        assert not Certify(core, st, obs, move, 0.0, 0.3, meeting=False).certified


def test_an_uncertified_command_brakes_along_the_last_plan_and_is_counted(free_model, monkeypatch):
    """Whatever the gate refuses is never sent: the arm brakes along its last certified plan to
    rest, the stop is counted once however many ticks it lasts, and certified commands resume."""
    import hrc_planner.planning.core as core_module
    from hrc_planner.planning.certify import Verdict

    planner = _Planner(free_model)
    q_start = Q_HOME + np.array([0.5, 0.2, 0.0, 0.3, 0.0, 0.0, 0.0])
    loop = KinematicLoop(planner, q_start)
    far = free_model.X_WG(Q_HOME).translation() + np.array([0.0, -1.5, 0.0])
    loop.SetInputs(grasps=[], caps=np.zeros((0, 4)), status=np.zeros(0, int))
    refuse = {"now": False}
    real = core_module.Certify
    monkeypatch.setattr(core_module, "Certify",
                        lambda *a, **k: Verdict(False, "operator") if refuse["now"] else real(*a, **k))  # fmt: skip
    statuses = []
    for k in range(12):
        t = 0.1 * k
        refuse["now"] = 3 <= k < 7
        loop.SetInputs(predicted=_Predicted(t, lambda tk: far), skeleton=SkeletonFrame(t, _Operator(far), PICKING_21))
        before = loop.state.trajectory
        plan = loop.Step(t)
        statuses.append(plan.status)
        if refuse["now"]:
            q_now = before.value(t)[:, 0]
            # Braking along the plan it had: the commanded position stays on that plan's path.
            np.testing.assert_allclose(loop.Commanded(t)[0], q_now, atol=1e-9)
    assert all(s.startswith("ok") for s in statuses[:3]) and all(s.startswith("ok") for s in statuses[7:])
    assert statuses[3:7] == ["protective_stop_operator"] * 4
    d = loop.state.diagnostics
    assert d.protective_stops == 1 and d.certified  # that it brakes to rest: the next test


def test_brake_along_keeps_to_the_path_and_ends_at_rest():
    from pydrake.trajectories import PiecewisePolynomial

    traj = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([Q_A, Q_B]))
    v = (Q_B - Q_A)
    brake = BrakeAlong(traj, 0.2, traj.value(0.2)[:, 0], v, stop_time=0.4)
    for tau in np.linspace(0.2, 0.6, 9):
        q = brake.value(tau)[:, 0]
        u = np.dot(q - Q_A, v) / np.dot(v, v)
        np.testing.assert_allclose(q, Q_A + u * v, atol=1e-9)  # on the old path
    np.testing.assert_allclose(brake.value(0.6)[:, 0], traj.value(0.4)[:, 0], atol=1e-9)  # half the time's path
    np.testing.assert_allclose(brake.EvalDerivative(0.6, 1)[:, 0], 0.0, atol=1e-9)


def test_certify_rejects_a_motion_through_the_board(board_model):
    from pydrake.trajectories import PiecewisePolynomial

    planner = _Planner(board_model)
    st = PlannerState()
    obs = Observation(time=0.0, q=Q_A, fingers=np.array([0.04, 0.04]))
    through = PiecewisePolynomial.FirstOrderHold([0.0, 0.5], np.column_stack([Q_A, Q_B]))
    verdict = Certify(planner.core, st, obs, through, 0.0, 0.5, meeting=False)
    assert not verdict.certified and verdict.reason == "static"
    still = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([Q_A, Q_A]))
    assert Certify(planner.core, st, obs, still, 0.0, 0.5, meeting=False).certified
    # Already touching the board (a tracking error): the way out passes, going deeper does not.
    line = np.linspace(Q_A, Q_B, 201)
    first_in = next(k for k, q in enumerate(line) if board_model.MinDistance(q) < -0.002)
    q_in = line[first_in]
    out = PiecewisePolynomial.FirstOrderHold([0.0, 0.5], np.column_stack([q_in, Q_A]))
    deeper = PiecewisePolynomial.FirstOrderHold([0.0, 0.5], np.column_stack([q_in, line[first_in + 15]]))
    assert Certify(planner.core, st, obs, out, 0.0, 0.5, meeting=False).certified
    assert not Certify(planner.core, st, obs, deeper, 0.0, 0.5, meeting=False).certified


def _CrateModel(xyz):
    from hrc_planner.sim.scenario import CrateConfig
    from hrc_planner.sim.workcell import MakeCrateSdf

    crate = CrateConfig(xyz=list(xyz), size=[0.30, 0.22, 0.12])

    def add(plant):
        arm = M.AddPanda(plant).arm
        (inst,) = M.MakeParser(plant).AddModelsFromString(MakeCrateSdf(crate), "sdf")
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("crate", inst), RigidTransform(crate.xyz))
        return arm

    return PlanningModel(add, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME, finalize_callback=M.ApplyPandaCollisionFilters), crate


@pytest.fixture(scope="module")
def crate_model():
    return _CrateModel([0.75, 0.0, 0.45])


@pytest.fixture(scope="module")
def crate_core(crate_model):
    """A planner core over the crate (its drop pose 12 cm above the crate's middle, the jaws along
    world y), the crate's inside lo, hi."""
    from pydrake.math import RotationMatrix

    from hrc_planner.sim.station import CrateInside

    model, crate = crate_model
    lo, hi = CrateInside(crate)
    nr = model.plant.num_positions(model.robot)
    X_drop = RigidTransform(RotationMatrix.MakeXRotation(np.pi), np.asarray(crate.xyz) + [0, 0, 0.12])
    planner = PlannerSystem(model, BODY, PlannerConfig(), q_home=Q_HOME, X_WDrop=X_drop, num_robot_positions=nr,
                            finger_indices=(nr - 2, nr - 1), crate_box=(lo, hi))  # fmt: skip
    return planner.core, lo, hi


def _Released(core, held, lying, target_plan=None):
    """Where `core` lets `held` [4] go over `lying` [[4], ...]: the carried mushroom's lowest point
    at the release [m] and (q_over, q_low)."""
    model, q_above = core.model, core.q_drop
    caps = np.array([held, *lying])
    status = np.array([MushroomStatus.HELD_BY_ROBOT] + [MushroomStatus.IN_CRATE] * len(lying))
    obs = Observation(time=0.0, q=q_above, fingers=np.array([0.006, 0.006]), caps=caps, status=status,
                      tops=np.zeros(0))  # fmt: skip
    release = core.ReleasePose(PlannerState(mode=Mode.CARRY, target=0, target_plan=target_plan), obs, q_above)
    assert release is not None
    drop = model.X_WG(q_above).translation()[2] - model.X_WG(release[1]).translation()[2]
    return held[2] - held[3] - drop, release[:2]


def test_the_release_lowers_the_mushroom_to_within_2_cm_of_the_floor_or_the_pile(crate_model, crate_core):
    """Into an empty crate, and into one with a mushroom in its middle (set down beside it, on the
    floor: let go over it, it would roll off it), within 2 cm of the floor; into a crate whose
    floor is covered, within 2 cm of the pile's top."""
    from hrc_planner.planning.crate import LYING_RADII

    model, crate = crate_model
    core, lo, hi = crate_core
    q_above = core.q_drop
    p_G = model.X_WG(q_above).translation()
    held = np.array([*(p_G + [0.03, 0.0, -0.03]), 0.025])  # its cap beside and below the pads
    r = 0.02
    middle = [np.array([crate.xyz[0], crate.xyz[1], lo[2] + 0.05 - r, r])]  # its cap's top 5 cm up
    covered = [np.array([x, y, lo[2] + 0.05 - r, r]) for x in np.arange(lo[0], hi[0] + 0.05, 0.05)
               for y in np.arange(lo[1], hi[1] + 0.05, 0.05)]  # fmt: skip
    for lying, floor in (([], lo[2]), (middle, lo[2]), (covered, lo[2] + 0.05)):
        lowest, (q_over, q_low) = _Released(core, held, lying)
        p_over = model.X_WG(q_over).translation()
        np.testing.assert_allclose(p_over[2], p_G[2], atol=0.003)  # over the crate at the carry's height
        # Then straight down (each IK solution within its 2 mm position tolerance).
        np.testing.assert_allclose(model.X_WG(q_low).translation()[:2], p_over[:2], atol=0.0045)
        p_low = model.X_WG(q_low).translation()
        assert 0.0 <= lowest - floor <= 0.02, (len(lying), lowest - floor)
        # The carried mushroom's footprint (cap disc, pads, the stipe beyond) moved over the
        # crate's inside, clear of its walls, and, where it lands on the floor, of the others.
        cap_low = held[:2] + (p_low[:2] - p_G[:2])
        outline = np.array([cap_low - held[3], cap_low + held[3], p_low[:2], 2 * p_low[:2] - cap_low])
        assert np.all(outline >= lo[:2]) and np.all(outline <= hi[:2])
        if floor == lo[2]:
            for other in lying:
                nearest = np.clip(other[:2], outline.min(axis=0), outline.max(axis=0))
                assert np.linalg.norm(nearest - other[:2]) >= LYING_RADII * other[3]


def test_the_way_down_keeps_the_carried_mushroom_clear_of_the_pile(crate_model, crate_core):
    """A way down that sweeps the carried mushroom sideways low over a mushroom lying in the
    crate (its stipe standing up) is refused, the same way over a flat one passes, and so does
    the way across at the carry's height and straight down; `ReleasePose` then goes over its
    spot first, and its way down keeps clear."""
    from pydrake.math import RotationMatrix

    from hrc_planner.planning.release import CratePile, Pile, PileRoute
    from hrc_planner.robot import PANDA_TCP_FRAME

    model, crate = crate_model
    core, lo, hi = crate_core
    rim = crate.xyz[2]
    R = RotationMatrix.MakeXRotation(np.pi)
    x0, y0 = crate.xyz[0], crate.xyz[1]

    def ik(x, z):
        q, ok = model.SolveIK(RigidTransform(R, [x, y0, z]), core.q_drop, position_tolerance=0.002)
        assert ok
        return q

    q_start, q_over, q_low = ik(x0 - 0.07, rim + 0.07), ik(x0 + 0.07, rim + 0.07), ik(x0 + 0.07, lo[2] + 0.07)
    cap_G = np.array([0.0, 0.0, 0.03])  # the cap 3 cm below the pads (the grasp frame's z points down)
    tip_G = model.plant.GetFrameByName(PANDA_TCP_FRAME, model.robot).CalcPose(model.plant_context, model.G).translation()

    def pile(top):
        return CratePile(np.array([[x0, y0, top, 0.025]]), cap_G, 0.025, tip_G, 0.012)

    straight = np.stack([q_start, q_low])
    mid = model.X_WG(0.5 * (q_start + q_low)).translation()
    assert abs(mid[0] - x0) < 0.03 and mid[2] < rim + 0.02  # the straight line passes low over the middle
    assert not PileRoute(model, pile(rim - 0.01), straight)
    assert PileRoute(model, pile(lo[2] + 0.005), straight)
    assert PileRoute(model, pile(rim - 0.01), np.stack([q_start, q_over, q_low]))
    # ReleasePose with a tall mushroom lying under the carried one's way: whatever it chooses,
    # its way down (via its spot, where it needs to) keeps clear of it.
    held = np.array([*model.X_WG(q_start).translation() + [0.0, 0.0, -0.03], 0.025])
    caps = np.array([held, [x0 + 0.02, y0, rim - 0.04, 0.025]])
    status = np.array([MushroomStatus.HELD_BY_ROBOT, MushroomStatus.IN_CRATE])
    obs = Observation(time=0.0, q=q_start, fingers=np.array([0.006, 0.006]), caps=caps, status=status,
                      tops=np.array([np.nan, rim - 0.005]))  # fmt: skip
    st = PlannerState(mode=Mode.CARRY, target=0)
    release = core.ReleasePose(st, obs, q_start)
    assert release is not None
    q_over, q_low, via = release
    assert len(Pile(core, st, obs).lying) == 1
    assert PileRoute(model, Pile(core, st, obs), np.stack([q_start, *via, q_low]))


def test_paths_keep_out_of_a_keep_out_box_unless_they_start_inside_it(crate_core):
    """A world box the scene does not hold (over the crate's inside, where mushrooms let go lie):
    the straight edge through it is refused and the path goes around, every sample of its spline
    clear of the box; a path that starts inside it (the arm still in the crate) ignores it."""
    from hrc_planner.planning.timing import SampleJointPath

    core, _, _ = crate_core
    wp, model = core.waypoints, core.model
    q_a, q_b = core.q_drop, Q_HOME
    p_mid = model.X_WG(0.5 * (q_a + q_b)).translation()
    saved = wp.keep_out
    try:
        wp.keep_out = [(p_mid - 0.04, p_mid + 0.04)]
        contact = model.contact
        assert not contact.InBoxes(q_a, 0.04, wp.keep_out) and not contact.InBoxes(q_b, 0.04, wp.keep_out)
        assert contact.InBoxes(0.5 * (q_a + q_b), 0.04, wp.keep_out)
        path = wp.Path(q_a, q_b, fingers=0.04)
        assert path is not None and len(path) > 2  # not the straight edge
        with contact.KeepingOut(wp.keep_out):
            assert all(contact.ConfigFree(q, 0.04) for q in SampleJointPath(path, 0.01))
        # From inside the box: planned as without it (it would start in collision).
        inside = 0.5 * (q_a + q_b)
        out = wp.Path(inside, q_b, fingers=0.04)
        assert out is not None
        np.testing.assert_allclose(out[0], inside)
    finally:
        wp.keep_out = saved
    # The checker is as it was: no shape left behind.
    assert not model.contact.InBoxes(0.5 * (q_a + q_b), 0.04, wp.keep_out)
    assert model.static.ConfigFree(0.5 * (q_a + q_b), 0.04)


def test_jaws_opened_only_as_wide_as_they_came_in_fit_a_gap_on_the_floor_wide_open_ones_do_not(crate_core):
    """Rows of mushrooms lying across the crate leave a 7 cm wide strip of floor free along its
    middle (each kept out of a disc of 1.25 cap radii, measured from the footprint's box). The
    jaws move along world y: wide open (8 cm) they reach 5.2 cm to each side and fit it nowhere,
    so the mushroom is set down on a row; opened to the 3 cm they came in around the stipe
    (2.7 cm to each side with the fingers) they fit the strip, and it goes down to the floor."""
    from hrc_planner.planning.types import TargetPlan

    core, lo, hi = crate_core
    p_G = core.model.X_WG(core.q_drop).translation()
    held = np.array([*(p_G + [0.03, 0.0, -0.03]), 0.025])
    r, mid_y = 0.02, 0.5 * (lo[1] + hi[1])
    rows = [np.array([x, mid_y + side * (0.035 + 1.25 * r), lo[2] + 0.05 - r, r])
            for x in np.arange(lo[0], hi[0] + 1e-9, 0.02) for side in (-1.0, 1.0)]  # fmt: skip
    q = core.q_drop
    plan = TargetPlan(q, np.stack([q, q]), np.stack([q, q]), 0.03, X_WG=None, descend_s=0.1)
    wide, _ = _Released(core, held, rows)
    narrow, (q_over, _) = _Released(core, held, rows, target_plan=plan)
    assert 0.0 <= wide - (lo[2] + 0.05) <= 0.02  # on the rows' tops
    assert 0.0 <= narrow - lo[2] <= 0.02  # on the floor
    assert abs(core.model.X_WG(q_over).translation()[1] - mid_y) < 0.008  # over the strip


def test_release_spots_are_over_the_floor_where_it_is_free_else_over_the_lowest_pile():
    """By hand: a 0.30 x 0.20 m crate, a 0.10 x 0.06 m footprint."""
    from hrc_planner.planning.crate import LYING_RADII, ReleaseSpots

    lo, hi = np.array([0.0, 0.0, 0.1]), np.array([0.3, 0.2, 0.3])
    footprint = np.array([[1.0, 1.0], [1.1, 1.06]])  # far away, where the hand is now
    (shift, floor), *_ = ReleaseSpots(footprint, lo, hi, np.zeros((0, 4)))
    # Empty: a corner (the spot that leaves the most room), the footprint 1 cm inside the walls
    # (its half sizes 5 and 3 cm).
    np.testing.assert_allclose(np.abs(footprint.mean(axis=0) + shift - [0.15, 0.10]), [0.09, 0.06])
    assert floor == 0.1
    one = np.array([[0.15, 0.10, 0.16, 0.02]])  # in the middle, its top 6 cm above the floor
    spots = ReleaseSpots(footprint, lo, hi, one)
    shift, floor = spots[0]
    box = footprint + shift
    assert floor == 0.1 and np.all(box >= lo[:2] - 1e-12) and np.all(box <= hi[:2] + 1e-12)
    nearest = np.clip(one[0, :2], box.min(axis=0), box.max(axis=0))
    assert np.linalg.norm(nearest - one[0, :2]) >= LYING_RADII * 0.02
    assert spots[-1][1] == pytest.approx(0.16)  # the worst spot is on it
    # The best few, and the middle (here on the mushroom: the last resort) after them.
    few = ReleaseSpots(footprint, lo, hi, one, best=3)
    assert len(few) == 4 and all(np.allclose(a[0], b[0]) for a, b in zip(few[:3], spots[:3]))
    np.testing.assert_allclose(footprint.mean(axis=0) + few[-1][0], [0.15, 0.10])
    assert few[-1][1] == pytest.approx(0.16)
    # The middle among the best already (a footprint wider than the crate: the one spot): not twice.
    assert len(ReleaseSpots(np.array([[1.0, 1.0], [1.31, 1.21]]), lo, hi, np.zeros((0, 4)), best=3)) == 1
    # Two piles that cover the floor between them: the lower one.
    piles = np.array([[x, y, 0.18 if x < 0.15 else 0.14, 0.02] for x in np.arange(0.0, 0.31, 0.03)
                      for y in np.arange(0.0, 0.21, 0.03)])  # fmt: skip
    shift, floor = ReleaseSpots(footprint, lo, hi, piles)[0]
    assert floor == pytest.approx(0.14) and np.all(footprint[:, 0] + shift[0] >= 0.15 - 1e-9)


def test_each_mushroom_goes_where_it_leaves_the_most_room_so_six_find_the_crate_floor():
    """The workcell's crate inside (0.284 x 0.204 m) and six carried mushrooms one after another,
    each footprint a 3 cm cap beside the pads, the jaws open 3 cm and the stipe beyond: every one
    goes onto the floor, clear of those before. From the middle out (on a 7 x 7 grid) the fifth
    found none."""
    from hrc_planner.planning.crate import LYING_RADII, ReleaseSpots

    lo, hi = np.array([1.058, -0.552, 0.438]), np.array([1.342, -0.348, 0.55])
    g, r = np.array([1.2, -0.45]), 0.03
    cap = g + [0.025, 0.0]
    footprint = np.array([cap + [dx, dy] for dx in (-r, r) for dy in (-r, r)]
                         + [g + [0.0, 0.027], g - [0.0, 0.027], g, 2 * g - cap])  # fmt: skip
    lying = np.zeros((0, 4))
    for _ in range(6):
        shift, floor = ReleaseSpots(footprint, lo, hi, lying)[0]
        assert floor == lo[2]
        box = footprint + shift
        for px, py, _, rr in lying:
            nearest = np.clip([px, py], box.min(axis=0), box.max(axis=0))
            assert np.linalg.norm(nearest - [px, py]) >= LYING_RADII * rr
        lying = np.vstack([lying, [*(cap + shift), lo[2] + 0.05, r]])


def test_distances_are_at_the_fingers_asked_for_not_the_last_ones_set(free_model):
    """A small block where the open left finger is and the closed one is not: `MinDistance` and
    `StaticLinearization` give the distances of the fingers they are asked for, whatever a query
    set before (the gate's no-deeper rule and the QP's rows read them at the measured fingers)."""
    X_WG = free_model.X_WG(Q_HOME)
    m = _BoxModel(RigidTransform(X_WG.rotation(), X_WG @ np.array([0.0, 0.055, -0.01])), (0.01, 0.01, 0.01))
    d_open, d_closed = m.MinDistance(Q_HOME, fingers=0.04), m.MinDistance(Q_HOME, fingers=0.0)
    assert d_open < 0.0 < d_closed  # the open finger in the block, the closed one clear of it
    m.SetArm(Q_HOME, 0.0)
    assert m.MinDistance(Q_HOME, fingers=0.04) == pytest.approx(d_open)
    m.SetArm(Q_HOME, 0.04)
    assert m.MinDistance(Q_HOME, fingers=0.0) == pytest.approx(d_closed)
    m.SetArm(Q_HOME, 0.0)
    d, _ = m.StaticLinearization(Q_HOME, max_distance=0.1, fingers=0.04)
    assert d.min() == pytest.approx(d_open)


def test_static_linearization_gradients_match_finite_differences(board_model):
    """The distance rows' gradients (one spatial Jacobian per body, moved to each witness point)
    against central differences of the signed distances themselves, pair by pair."""
    m = board_model
    q = 0.5 * (Q_A + Q_B) + np.array([0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # near the board, clear of it
    d, G = m.StaticLinearization(q, max_distance=0.3)
    assert d.size >= 3 and G.shape == (d.size, 7)
    h = 1e-6
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        d_plus, _ = m.StaticLinearization(q + e, max_distance=0.3)
        d_minus, _ = m.StaticLinearization(q - e, max_distance=0.3)
        assert d_plus.shape == d.shape and d_minus.shape == d.shape  # the same pairs, in order
        np.testing.assert_allclose(G[:, j], (d_plus - d_minus) / (2 * h), atol=2e-4)


def test_the_batched_polyline_check_agrees_with_the_edge_checks(board_model):
    """PolylineFree (one batched configuration check) against Drake's edge check per segment,
    on random polylines around the board: free exactly when every edge is."""
    contact = board_model.contact
    rng = np.random.default_rng(3)
    verdicts = []
    for _ in range(30):
        waypoints = np.stack([Q_A + (Q_B - Q_A) * x for x in np.sort(rng.uniform(0, 1, 3))])
        waypoints = waypoints + rng.normal(0.0, 0.15, waypoints.shape)
        edges = all(contact.EdgeFree(a, b, 0.04) for a, b in zip(waypoints[:-1], waypoints[1:]))
        assert contact.PolylineFree(waypoints, 0.04) == edges
        verdicts.append(edges)
    assert any(verdicts) and not all(verdicts)  # both outcomes were tested
    assert contact.PolylineFree(Q_A[None], 0.04) == contact.ConfigFree(Q_A, 0.04)


def test_a_search_checks_its_edges_coarsely_and_its_path_again_finely(board_model, monkeypatch):
    static, planner = board_model.static, board_model.paths
    fine = static.checker.edge_step_size()
    with static.CoarseEdges(0.2):
        assert static.checker.edge_step_size() == pytest.approx(0.2)
    with pytest.raises(RuntimeError), static.CoarseEdges(0.2):
        raise RuntimeError("the step comes back all the same")
    assert static.checker.edge_step_size() == pytest.approx(fine)
    with static.CoarseEdges(0.1 * fine):  # never finer than the checker's own
        assert static.checker.edge_step_size() == pytest.approx(fine)
    # The search's edges at its coarse step; the path it found once more at the fine one, and
    # refused where that check fails.
    edge_steps, path_steps = [], []
    edge_free, polyline_free = static.EdgeFree, static.PolylineFree

    def EdgeFree(*args):
        edge_steps.append(static.checker.edge_step_size())
        return edge_free(*args)

    def Refused(*args):
        path_steps.append(static.checker.edge_step_size())
        return False

    monkeypatch.setattr(static, "EdgeFree", EdgeFree)
    monkeypatch.setattr(static, "PolylineFree", Refused)
    assert planner._Rrt(Q_A, Q_B, 0.04) is None
    assert edge_steps and edge_steps == pytest.approx([planner.config.search_edge_step] * len(edge_steps))
    assert path_steps == [pytest.approx(fine)]
    monkeypatch.setattr(static, "PolylineFree", polyline_free)
    path = planner._Rrt(Q_A, Q_B, 0.04)
    assert path is not None and static.PolylineFree(path, 0.04)


def test_a_start_inside_the_padding_gets_out_around_the_board(board_model):
    """The arm inside the padding (not touching) with the straight way blocked: the padded
    planner refuses the start, the waypoints layer plans against the scene itself."""
    from hrc_planner.planning.waypoints import Waypoints

    m = board_model
    pad = m.path_config.padding
    start = None
    for q in np.linspace(Q_A, 0.5 * (Q_A + Q_B), 400):  # toward the board, until inside the padding
        d = m.MinDistance(q, max_distance=0.2)
        if 0.0 < d < 0.6 * pad:
            start = q
            break
    assert start is not None
    assert m.paths.Plan(start, Q_B, fingers=0.04).method == "start_in_collision"
    wp = Waypoints(m, PlannerConfig(), Q_HOME, None, q_hub=Q_HOME)
    path = wp.Path(start, Q_B, fingers=0.04)
    assert path is not None and len(path) > 2  # not the straight edge (it crosses the board)
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], Q_B)
    assert m.contact.SplineFree(path, 0.04)  # every edge of what will be followed touches nothing


def test_the_search_starts_from_a_start_a_hair_past_a_joint_limit(board_model):
    """A measured start just outside the limits (tracking error) still gets its path around the
    board, beginning at the start itself (the search tree grows from it clipped)."""
    from hrc_planner.planning.paths import PathPlanner

    m = board_model
    upper = m.q_upper.copy()
    upper[0] = Q_A[0] - 1e-4  # the start is 0.1 mrad past joint 1's upper limit
    planner = PathPlanner(m.static, m.q_lower, upper, m.path_config)
    result = planner.Plan(Q_A, Q_B, fingers=0.04)
    assert result.method == "rrt_connect" and result.waypoints is not None
    np.testing.assert_allclose(result.waypoints[0], Q_A)
    np.testing.assert_allclose(result.waypoints[-1], Q_B)


@pytest.mark.parametrize("where", ["in_front", "behind"])
def test_the_arm_waits_over_the_crate_in_the_configuration_nearest_home(crate_model, where):
    """Of the drop pose's IK solutions, the one the arm waits in between picks is the nearest to
    home in travel time: at the drop pose (either half turn of the symmetric jaws), clear of the
    crate, and no farther from home than the IK solved from home. With the crate behind the
    robot, the IK from home finds nothing or a wrist turned far round; the search finds one at
    least 0.2 s nearer."""
    from pydrake.math import RotationMatrix

    from hrc_planner.planning.core import DropConfiguration

    model, crate = crate_model if where == "in_front" else _CrateModel([0.0, -0.6, 0.45])
    X_drop = RigidTransform(RotationMatrix.MakeXRotation(np.pi), np.asarray(crate.xyz) + [0, 0, 0.12])
    q = DropConfiguration(model, X_drop, Q_HOME, margin=0.01)
    X = model.X_WG(q)
    assert np.all(np.abs(X.translation() - X_drop.translation()) <= 0.003 + 1e-6)  # the IK's tolerance box
    assert np.dot(X.rotation().col(2), X_drop.rotation().col(2)) > np.cos(0.11)  # pointing down
    jaw = abs(np.dot(X.rotation().col(1), X_drop.rotation().col(1)))  # the jaw axis either way round
    assert jaw > np.cos(0.11)
    assert model.MinDistance(q) >= 0.01

    def travel(x):
        return float(np.max(np.abs(x - Q_HOME) / model.v_max))

    q_near, ok = model.SolveIK(X_drop, Q_HOME, angle_tolerance=0.1)
    if where == "in_front":
        assert ok and travel(q) <= travel(q_near) + 0.01
    else:
        assert not ok or travel(q) < travel(q_near) - 0.2


def test_a_carry_ends_at_the_drop_configuration_with_the_wrist_turned_its_way(crate_model):
    """The drop pose has a second configuration with the wrist (the last joint) turned the
    other way (the jaws and the crate are symmetric): at the same pose, clear of the crate. A
    carry from a grasp whose wrist is turned that way ends there (`DropFrom`), by the travel
    time at the speed limits; from the hub's side it ends at the hub."""
    from pydrake.math import RotationMatrix

    from hrc_planner.planning.core import DropConfigurations
    from hrc_planner.planning.settings import PlannerConfig
    from hrc_planner.planning.waypoints import Waypoints

    model, crate = crate_model
    X_drop = RigidTransform(RotationMatrix.MakeXRotation(np.pi), np.asarray(crate.xyz) + [0, 0, 0.12])
    drops = DropConfigurations(model, X_drop, Q_HOME, margin=0.01)
    assert len(drops) == 2
    hub, turned = drops
    assert abs(turned[-1] - hub[-1]) > 0.5 * np.pi
    for q in drops:
        X = model.X_WG(q)
        assert np.all(np.abs(X.translation() - X_drop.translation()) <= 0.003 + 1e-6)
        assert np.dot(X.rotation().col(2), X_drop.rotation().col(2)) > np.cos(0.11)  # pointing down
        assert model.MinDistance(q) >= 0.01
    wp = Waypoints(model, PlannerConfig(), Q_HOME, q_hub=hub, drops=[turned])
    near_turned = turned + np.array([0.3, -0.2, 0.1, 0.2, 0.0, 0.1, 0.2])
    assert wp.TravelTime(near_turned, turned) < wp.TravelTime(near_turned, hub) - 0.1
    assert np.array_equal(wp.DropFrom(near_turned), turned)
    assert np.array_equal(wp.DropFrom(hub + 0.1), hub)
    assert wp.ReturnTime(near_turned) == pytest.approx(wp.TravelTime(near_turned, turned))


def test_a_carried_cap_is_kept_clear_of_the_scene(board_model):
    """The planning scene does not hold a carried mushroom. Around the board, the arm's own path
    would sweep a cap held in front of the jaws through it; given the cap (`held_spheres`), every
    configuration of the path keeps it the padding clear (checked here by SceneGraph's
    point distances along the spline the timing follows); a path without it is kept when no
    path can (the cap in the board at the start)."""
    from hrc_planner.planning.waypoints import Waypoints

    m = board_model
    wp = Waypoints(m, PlannerConfig(), Q_HOME)
    cap = (np.array([0.0, 0.0, 0.08]), 0.04)  # 8 cm ahead of the grasp frame, 4 cm radius
    arm_only = wp.Path(Q_A, Q_B, fingers=0.0)
    assert arm_only is not None

    def clearance(waypoints):
        path, knots = FitJointPath(waypoints)
        return min(m.PointClearance(path.value(x)[:, 0], cap[0], max_distance=0.2) for x in np.linspace(0, knots[-1], 200))

    assert clearance(arm_only) < cap[1]  # the arm alone would sweep the cap through the board
    carried = wp.Path(Q_A, Q_B, fingers=0.0, held_spheres=[cap])
    assert carried is not None
    np.testing.assert_allclose(carried[[0, -1]], [Q_A, Q_B])
    assert clearance(carried) >= cap[1] + m.path_config.padding - 0.003  # the padding, up to the edge step's sag
    # The cap was the query's alone: no checker keeps it (the next query's arm is empty-handed).
    for checker in [m.static.checker, m.contact.checker, *m.static._variants.values(), *m.contact._variants.values()]:
        assert not checker.GetAllAddedCollisionShapes()
    assert wp.Path(Q_A, Q_B, fingers=0.0).tolist() == arm_only.tolist()
    # A cap in the board where the carry starts: the arm's own path.
    inside = None
    for q in arm_only:
        if m.contact.ConfigFree(q, 0.0) and m.PointClearance(q, cap[0]) < cap[1] - 0.005:
            inside = q
            break
    assert inside is not None
    assert wp.Path(inside, Q_B, fingers=0.0, held_spheres=[cap]) is not None


def test_a_query_that_ignores_bodies_restores_the_checkers_filters(board_model):
    """`Ignoring` leaves bodies out of the checks for one query only: afterwards the checker's
    filter matrix is what it was (the binding hands out the checker's own matrix, so a saved
    reference would have changed along with it), and the board blocks the straight edge again."""
    from pydrake.multibody.tree import BodyIndex

    contact = board_model.contact
    cc = contact.checker
    before = np.array(cc.GetFilteredCollisionMatrix(), copy=True)
    board = next(b for b in range(cc.plant().num_bodies()) if cc.plant().get_body(BodyIndex(b)).name() == "board")
    assert not contact.EdgeFree(Q_A, Q_B, 0.04)
    with contact.Ignoring([board], [board]):
        assert contact.EdgeFree(Q_A, Q_B, 0.04)  # the board left out
        with contact.Ignoring():  # a nested block keeps what the outer one leaves out
            assert contact.EdgeFree(Q_A, Q_B, 0.04)
    np.testing.assert_array_equal(cc.GetFilteredCollisionMatrix(), before)
    assert not contact.EdgeFree(Q_A, Q_B, 0.04)
    with contact.Ignoring([], [board]):  # out of the fingers' checks only: the hand still hits it
        assert not contact.EdgeFree(Q_A, Q_B, 0.04)
    for _ in range(2 * contact.VARIANTS):  # sets that come and go, past the kept clones
        with contact.Ignoring([board]):
            assert contact.EdgeFree(Q_A, Q_B, 0.04)
        with contact.Ignoring([], [board]):
            assert not contact.EdgeFree(Q_A, Q_B, 0.04)
        assert not contact.EdgeFree(Q_A, Q_B, 0.04)
    np.testing.assert_array_equal(cc.GetFilteredCollisionMatrix(), before)


def test_a_query_that_ignores_bodies_keeps_the_checkers_padding(board_model):
    """The clone that leaves bodies out pads like the checker it stands for (the planning
    checker pads, the contact checker does not): a configuration just inside the padding of the
    board is blocked for one and free for the other, with or without an unrelated body left out."""
    m = board_model
    lo, hi = 0.0, 0.5  # Q_A is clear of the board, the middle of the sweep inside it
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        d = m.MinDistance(Q_A + mid * (Q_B - Q_A), max_distance=0.05)
        lo, hi = (mid, hi) if d > 0.5 * m.path_config.padding else (lo, mid)
    q = Q_A + lo * (Q_B - Q_A)
    assert 0.0 < m.MinDistance(q, max_distance=0.05) < m.path_config.padding
    for ignore in ([], [0]):  # nothing, or the world body (no geometry here) left out
        with m.static.Ignoring(ignore), m.contact.Ignoring(ignore):
            assert not m.static.ConfigFree(q, 0.04)
            assert m.contact.ConfigFree(q, 0.04)


def test_a_carry_goes_on_down_into_the_crate_without_a_stop_where_that_is_quicker(crate_core):
    """The carry from home to the drop pose over the crate, its mushroom in the hand: joined to
    the way down (`LoweredCarry`), the reference ends at the release pose `ReleasePose` gives,
    quicker than the carry plus LOWER's straight line down by at least LOWER_GAIN_S, within the
    carry's hand acceleration limit, and every sample of it clear of the static scene; without a
    crate it is left as it is."""
    from hrc_planner.planning.task import CLOSED_FINGER, LOWER_GAIN_S, LoweredCarry

    core, lo, hi = crate_core
    wp, model = core.waypoints, core.model
    waypoints = wp.Path(Q_HOME, core.q_drop, fingers=CLOSED_FINGER)
    assert waypoints is not None
    limit = 8.0
    carry = wp.HeldReference(waypoints, limit)
    p_G = model.X_WG(Q_HOME).translation()
    held = np.array([*(p_G + [0.0, 0.0, -0.03]), 0.025])  # its cap below the pads
    obs = Observation(time=0.0, q=Q_HOME, fingers=np.array([0.006, 0.006]), caps=held[None],
                      status=np.array([MushroomStatus.HELD_BY_ROBOT]), tops=np.zeros(0))  # fmt: skip
    st = PlannerState(mode=Mode.CARRY, target=0)
    release = core.ReleasePose(PlannerState(mode=Mode.CARRY, target=0), obs, waypoints[-1])
    assert release is not None
    separate = carry.duration + wp.HeldReference(np.stack([waypoints[-1], release[1]]), limit).duration
    saved = core.carry_accelerations
    core.carry_accelerations = [limit]
    try:
        lowered = LoweredCarry(core, st, obs, waypoints, carry)
    finally:
        core.carry_accelerations = saved
    assert lowered is not None
    np.testing.assert_allclose(st.lower_to, release[1])
    np.testing.assert_allclose(st.exit_via, release[0])
    np.testing.assert_allclose(lowered.value(lowered.duration), release[1], atol=1e-9)
    assert lowered.duration <= separate - LOWER_GAIN_S, (lowered.duration, separate)
    assert wp.HandAcceleration(lowered) <= 1.05 * limit
    times = np.arange(0.0, lowered.duration, 0.01)
    assert all(model.static.ConfigFree(q, CLOSED_FINGER) for q in lowered.sample_positions(times))
    saved = core.crate_box
    core.crate_box = None
    try:
        assert LoweredCarry(core, PlannerState(mode=Mode.CARRY, target=0), obs, waypoints, carry) is None
    finally:
        core.crate_box = saved
