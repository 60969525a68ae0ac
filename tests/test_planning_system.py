"""`PlannerSystem` on constructed scenes, driven by `KinematicLoop` with fixed predicted motion."""


import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from hrc_planner.grasp.types import GraspCandidate
from hrc_planner.motion.types import PredictedMotion
from hrc_planner.planning.closed_loop import KinematicLoop
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.robot_model import SphereCapsuleDistances
from hrc_planner.planning.settings import PlannerConfig
from hrc_planner.planning.system import PlannerSystem
from hrc_planner.planning.types import Mode, MushroomStatus
from hrc_planner.sim import models as M
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21

ON_BAG = MushroomStatus.ON_BAG

Q_HOME = np.array([0.0, -0.5, 0.0, -2.2, 0.0, 1.9, 0.785])
J = {n: i for i, n in enumerate(PICKING_21)}


@pytest.fixture(scope="module")
def model():
    m = PlanningModel(
        lambda p: M.AddPanda(p).arm, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME,
        finalize_callback=M.ApplyPandaCollisionFilters,
    )  # fmt: skip
    m.SetArm(Q_HOME)
    return m


BODY = CapsuleBodyModel()


def MakePlanner(model, **settings) -> PlannerSystem:
    nr = model.plant.num_positions(model.robot)
    q_drop = Q_HOME + np.array([0.4, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0])
    return PlannerSystem(
        model, BODY, PlannerConfig(**settings), q_home=Q_HOME, X_WDrop=model.X_WG(q_drop),
        num_robot_positions=nr, finger_indices=(nr - 2, nr - 1),
    )  # fmt: skip


def Far() -> np.ndarray:
    """A skeleton [21, 3] with every joint far from the robot (5 m away)."""
    return np.tile([-5.0, -5.0, 1.0], (21, 1)) + 0.01 * np.arange(21)[:, None]


def Arm(pose: np.ndarray, elbow, wrist, hand, fingertip, shoulder) -> np.ndarray:
    pose = pose.copy()
    for name, p in (("r_elbow", elbow), ("r_wrist", wrist), ("r_hand", hand), ("r_fingertip", fingertip),
                    ("r_shoulder", shoulder)):  # fmt: skip
        pose[J[name]] = p
    return pose


def Prediction(t, pose_at, horizon_s=4.0, dt=0.04) -> PredictedMotion:
    times = t + dt * np.arange(int(round(horizon_s / dt)) + 1)
    return PredictedMotion(times, np.stack([pose_at(tk) for tk in times]), PICKING_21, model="exact")


def SphereDistance(model, q, pose) -> float:
    model.kinematics.SetArmPositions(model.plant_context, q)
    p_WS, _ = model.kinematics.Calc(model.plant_context)
    a, b, r = BODY.segments(pose)
    return float(SphereCapsuleDistances(p_WS, model.spheres.radius, a, b, r)[0].min())


def test_separation_holds_where_the_straight_path_hits_the_forearm(model):
    q_start = Q_HOME + np.array([1.3, 0.3, 0.0, 0.4, 0.0, -0.2, 0.0])
    mid = 0.5 * (q_start + Q_HOME)
    p = model.X_WG(mid).translation()
    base = model.plant.GetFrameByName("panda_link0").CalcPoseInWorld(model.plant_context).translation()
    u = p - base
    u[2] = 0.0
    u /= np.linalg.norm(u)
    # A vertical forearm where the straight joint-space path home sweeps the gripper; the
    # upper arm leaves away from the robot, the rest of the body is far away.
    pose = Arm(Far(), p - [0, 0, 0.13], p + [0, 0, 0.13], p + [0, 0, 0.17], p + [0, 0, 0.23], p - [0, 0, 0.13] + 0.28 * u)
    straight = min(SphereDistance(model, q, pose) for q in np.linspace(q_start, Q_HOME, 40))
    assert straight < 0.0  # the straight path hits the forearm

    planner = MakePlanner(model)
    loop = KinematicLoop(planner, q_start)
    loop.SetInputs(grasps=[], caps=np.zeros((0, 4)), status=np.zeros(0, int),
                   predicted=Prediction(0.0, lambda t: pose, horizon_s=20.0),
                   skeleton=SkeletonFrame(0.0, pose, PICKING_21))  # fmt: skip
    closest = np.inf
    for k in range(60):
        t = 0.1 * k
        loop.SetInputs(skeleton=SkeletonFrame(t, pose, PICKING_21))  # the tracker's frames: it stands still
        loop.Step(t)
        for tau in t + np.arange(0.0, 0.1, 0.02):
            closest = min(closest, SphereDistance(model, loop.Commanded(tau)[0], pose))
    assert closest > 0.0  # never touches the forearm
    assert closest > planner.settings.d_stop - 0.02  # and stays about d_stop or more away
    moved = np.linalg.norm(loop.Commanded(6.0)[0] - q_start)
    assert moved > 0.3  # it did head home (around the forearm), not freeze


def test_infeasible_target_is_given_up_with_a_status(model):
    planner = MakePlanner(model)
    loop = KinematicLoop(planner, Q_HOME)
    unreachable = GraspCandidate(RigidTransform([3.0, 3.0, 3.0]), 0.03, 1.0, 0)
    loop.SetInputs(grasps=[unreachable], caps=np.array([[3.0, 3.0, 3.0, 0.03]]), status=np.array([ON_BAG]))
    for k in range(3):
        plan = loop.Step(0.1 * k)
    assert 0 in loop.state.failed and loop.state.target is None
    assert plan.mode == "IDLE" and plan.status.startswith("ok")


def test_nan_state_brakes_and_holds(model):
    planner = MakePlanner(model)
    loop = KinematicLoop(planner, Q_HOME)
    loop.SetInputs(grasps=[], caps=np.zeros((0, 4)), status=np.zeros(0, int))
    loop.Step(0.0)
    x = np.full(2 * planner.nr, np.nan)
    planner.GetInputPort("robot_state").FixValue(loop.context, x)
    loop.state.trajectory = None  # no commanded state to fall back on
    loop.context.SetTime(0.1)
    planner.Tick(loop.context)
    plan = loop.state.plan
    assert plan.mode == "HOLD" and plan.status == "nan_state"


@pytest.mark.parametrize("bad", ["nan", "missing"])
def test_unusable_prediction_uses_the_last_valid_one_widened_then_holds(model, bad):
    planner = MakePlanner(model)
    loop = KinematicLoop(planner, Q_HOME)
    pose = Far()
    loop.SetInputs(grasps=[], caps=np.zeros((0, 4)), status=np.zeros(0, int),
                   skeleton=SkeletonFrame(0.0, pose, PICKING_21))  # fmt: skip

    def Bad(t):
        p = Prediction(t, lambda _: pose, horizon_s=1.0)
        if bad == "nan":
            joints = p.joints.copy()
            joints[:, J["r_hand"]] = np.nan
            return PredictedMotion(p.times, joints, PICKING_21)
        keep = [n for n in PICKING_21 if n != "r_hand"]
        return PredictedMotion(p.times, p.joints[:, [J[n] for n in keep]], tuple(keep))

    # Without any valid prediction the arm holds.
    loop.SetInputs(predicted=Bad(0.0))
    assert loop.Step(0.0).status == "no_prediction" and loop.state.plan.mode == "HOLD"
    # A valid one, then unusable ones: the last valid prediction stands in, widened...
    loop.SetInputs(predicted=Prediction(0.1, lambda _: pose, horizon_s=1.0))
    loop.Step(0.1)
    valid = loop.state.last_prediction
    loop.SetInputs(predicted=Bad(0.2))
    plan = loop.Step(0.2)
    assert plan.status != "no_prediction" and loop.state.last_prediction is valid
    times = 0.3 + planner.dt * np.arange(planner.settings.knots + 1)
    widened = planner.core.view.Predicted(Bad(0.3), loop.state.last_prediction, times).capsules
    radius = np.atleast_2d(widened.radius)  # [K+1, C]
    np.testing.assert_array_less(np.broadcast_to(BODY.radii + 0.049, radius.shape), radius)
    # ... until it is too old: then the arm holds.
    loop.SetInputs(predicted=Bad(0.8))
    assert loop.Step(0.8).status == "no_prediction"


def _CoPickingScene(model):
    """Two mushrooms in front of the robot; the operator's right hand reaches for mushroom 1's
    far side (a minimum-jerk reach ending at T_ARRIVE) and holds there."""
    q_a = Q_HOME + np.array([-0.35, 0.45, 0.0, 0.55, 0.0, -0.25, 0.0])
    q_b = Q_HOME + np.array([0.35, 0.45, 0.0, 0.55, 0.0, -0.25, 0.0])
    X_a, X_b = model.X_WG(q_a), model.X_WG(q_b)
    grasps = [GraspCandidate(X_a, 0.03, 0.9, 0), GraspCandidate(X_b, 0.03, 0.9, 1)]
    caps = np.array([[*X_a.translation(), 0.03], [*X_b.translation(), 0.03]])
    p, z = X_b.translation(), X_b.rotation().col(2)
    hand_end = p + 0.14 * z  # beyond the stipe, seen from the gripper
    start = hand_end + np.array([0.0, 0.0, -0.35]) + 0.25 * z
    t0, T = 1.0, 2.2

    def pose_at(t):
        s = np.clip((t - t0) / T, 0.0, 1.0)
        h = start + (10 * s**3 - 15 * s**4 + 6 * s**5) * (hand_end - start)
        return Arm(Far(), h - [0, 0, 0.30] + 0.15 * z, h - [0, 0, 0.05], h, h + [0, 0, 0.05], h - [0, 0, 0.3] + 0.4 * z)

    return grasps, caps, pose_at, t0 + T, X_b


def test_co_picking_meets_the_operators_target_at_the_predicted_arrival(model):
    grasps, caps, pose_at, t_arrive, X_b = _CoPickingScene(model)
    planner = MakePlanner(model, mode="co_picking", co_picking_reach_radius=0.16)
    loop = KinematicLoop(planner, Q_HOME)
    loop.SetInputs(grasps=grasps, caps=caps, status=np.array([ON_BAG, ON_BAG]))
    arrived, targets = None, set()
    for k in range(60):
        t = 0.1 * k
        loop.SetInputs(predicted=Prediction(t, pose_at), skeleton=SkeletonFrame(t, pose_at(t), PICKING_21))
        loop.Step(t)
        if loop.state.target is not None:
            targets.add(loop.state.target)
        grasp = None
        if loop.state.target_plan is not None:  # the grasp as the planner's IK reached it
            grasp = model.X_WG(loop.state.target_plan.descend[-1]).translation()
            assert np.linalg.norm(grasp - X_b.translation()) < 0.004  # the IK box: 2 mm per axis
        for tau in t + np.arange(0.0, 0.1, 0.01):
            q = loop.Commanded(tau)[0]
            if arrived is None and grasp is not None and np.linalg.norm(model.X_WG(q).translation() - grasp) < 0.001:
                arrived = tau
            assert SphereDistance(model, q, pose_at(tau)) > 0.0
        if loop.state.mode == Mode.GRIP:
            break
    assert targets == {1}  # the operator's target, never the other one
    assert loop.state.mode == Mode.GRIP  # holds the stipe for the operator
    assert arrived is not None and abs(arrived - t_arrive) < 0.15


def test_co_picking_grasp_side_is_away_from_the_arm():
    from hrc_planner.planning.rendezvous import OrderGraspsAwayFrom

    R = RotationMatrix.MakeFromOneVector([1.0, 0.0, 0.0], 2)  # approach along +x
    near = GraspCandidate(RigidTransform(R, [0.0, 0.0, 0.0]), 0.03, 1.0, 0)  # gripper at -x
    far = GraspCandidate(RigidTransform(RotationMatrix.MakeFromOneVector([-1.0, 0.0, 0.0], 2), [0.0, 0.0, 0.0]),
                         0.03, 0.5, 0)  # fmt: skip
    # The arm comes from -x: the gripper goes on the +x side even with lower quality.
    assert OrderGraspsAwayFrom([near, far], np.array([-0.3, 0.0, 0.0]))[0] is far
    assert OrderGraspsAwayFrom([near, far], None)[0] is near


def test_settings_reject_unknown_mode(model):
    with pytest.raises(ValueError, match="planner.mode"):
        PlannerConfig(mode="dance").validate()
    with pytest.raises(ValueError, match="planner.hand_allowance"):
        PlannerConfig(hand_allowance=0.5).validate()
    with pytest.raises(ValueError, match="planner.mode"):
        MakePlanner(model, mode="dance")  # the planner validates what it is given



def test_state_lives_in_the_context(model):
    """Two contexts of one planner, stepped in turns, plan exactly as one alone; a tick leaves
    the state it started from as it was."""
    q_start = Q_HOME + np.array([0.6, 0.2, 0.0, 0.3, 0.0, -0.1, 0.0])
    planner = MakePlanner(model)
    inputs = dict(grasps=[], caps=np.zeros((0, 4)), status=np.zeros(0, int),
                  predicted=Prediction(0.0, lambda t: Far(), horizon_s=20.0),
                  skeleton=SkeletonFrame(0.0, Far(), PICKING_21))  # fmt: skip

    def Loop():
        loop = KinematicLoop(planner, q_start)
        loop.SetInputs(**inputs)
        return loop

    alone = Loop()
    reference = [alone.Step(0.1 * k).q.copy() for k in range(8)]
    a, b = Loop(), Loop()
    for k in range(8):
        before = a.state
        tau, plan = before.tau, before.plan
        qa = a.Step(0.1 * k).q
        assert before.tau == tau and before.plan is plan  # not changed in place
        qb = b.Step(0.1 * k).q
        np.testing.assert_array_equal(qa, reference[k])
        np.testing.assert_array_equal(qb, reference[k])
    assert a.state.diagnostics.qp_ticks == 8 and a.state.diagnostics.solve_ms_total > 0.0


def test_the_grasp_branch_with_the_shortest_round_trip_is_kept_whichever_half_of_the_jaws_is_given(model):
    """The jaws are symmetric: a grasp and the same grasp turned half a turn about its approach
    axis are one grasp. Of the IK branches (both halves, from every seed), the one with the
    shortest hub -> pre-grasp -> pull-out -> hub travel is kept, so the plan does not depend
    on which half the detector reports, and no branch it tried is shorter."""
    planner = MakePlanner(model)
    wp = planner.core.waypoints
    R = RotationMatrix.MakeFromOneVector([0.0, 1.0, -0.3], 2)
    X = RigidTransform(R, model.X_WG(Q_HOME).translation() + [0.1, 0.25, -0.15])
    half_turn = RigidTransform(RotationMatrix.MakeZRotation(np.pi))
    plans = []
    for X_WG in (X, X @ half_turn):
        plan, _ = wp.ForMushroom(0, [GraspCandidate(X_WG, 0.03, 1.0, 0)], Q_HOME)
        assert plan is not None
        plans.append(plan)
        for flip in (RigidTransform(), half_turn):
            for seed in (Q_HOME, wp.q_hub):
                other = wp.Grasp(X_WG @ flip, 0.03, [seed], target=0)
                if other is not None:
                    assert wp.RoundTrip(plan) <= wp.RoundTrip(other) + 0.01  # IK tolerances
    assert wp.RoundTrip(plans[0]) == pytest.approx(wp.RoundTrip(plans[1]), abs=0.05)
    # Independently: the lower bound is the slowest joint's travel at its speed limit.
    q_a, q_b = Q_HOME, Q_HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.61])
    assert wp.TravelTime(q_a, q_b) == pytest.approx(2.61 / model.v_max[6])


@pytest.mark.parametrize("mode", ["DETACH", "CARRY"])
def test_the_arm_keeps_to_its_pull_out_with_the_stipe_between_the_pads(model, mode):
    """An operator's hand right beside the arm: carrying, the QP swerves away from it; pulling a
    stipe out (pads closed on it, the stipe still on its bag) it keeps to the straight pull-out
    (a swerve would squeeze the stipe against one pad), and the gate alone decides."""
    from hrc_planner.planning.timing import TimeParameterizePath
    from hrc_planner.planning.types import PlannerState

    planner = MakePlanner(model)
    core = planner.core
    q0 = Q_HOME.copy()
    q1 = Q_HOME + np.array([0.0, 0.08, 0.0, 0.1, 0.0, 0.0, 0.0])
    reference = TimeParameterizePath(np.stack([q0, q1]), core.waypoints.slow_timing)
    p_G = model.X_WG(q0).translation()
    hand = p_G + np.array([0.0, 0.0, 0.10])  # 10 cm above the gripper: inside d_safe
    pose = Arm(Far(), hand + [0.2, 0, 0.1], hand + [0.05, 0, 0], hand, hand - [0.05, 0, 0], hand + [0.4, 0, 0.2])
    times = core.dt * np.arange(core.settings.knots + 1)
    capsules = core.view.Predicted(Prediction(0.0, lambda _: pose), None, times).capsules
    st = PlannerState(mode=Mode[mode], reference=reference, target=0)
    result = core._SolveQp(st, q0, np.zeros(7), times, 1.0, capsules)
    q_ref = reference.sample_positions(core.dt * np.arange(core.settings.knots + 1))
    # The tracking itself is not exact (the acceleration penalty, a start at rest): a few mrad.
    deviation = float(np.abs(result.q - q_ref).max())
    if mode == "DETACH":
        assert deviation < 0.005, deviation
    else:
        assert deviation > 0.03, deviation  # pushed away from the hand


def test_the_straight_approach_is_slow_only_where_the_stipe_comes_between_the_pads(model):
    """A grasp's straight approach runs at free-space speed to the last `STIPE_SEGMENT_FRACTION`
    of the stand-off and at the slow speed from there; the pull-out is slow while the stipe
    breaks away (its first segment) and fast after. Both are shorter than at the slow speed
    throughout."""
    from hrc_planner.planning.waypoints import STIPE_SEGMENT_FRACTION

    wp = MakePlanner(model).core.waypoints
    R = RotationMatrix.MakeFromOneVector([0.0, 1.0, -0.3], 2)
    X = RigidTransform(R, model.X_WG(Q_HOME).translation() + [0.1, 0.25, -0.15])
    plan, _ = wp.ForMushroom(0, [GraspCandidate(X, 0.03, 1.0, 0)], Q_HOME)
    assert plan is not None
    slow = wp.slow_timing.scaled_velocity_limits()

    def speeds(reference, keep):
        """Largest joint speed / slow limit over the samples whose gripper position passes `keep`."""
        t = np.linspace(0.0, reference.duration, 400)
        q, qd = reference.sample(t)
        inside = np.array([keep(model.X_WG(qk).translation()) for qk in q])
        ratio = np.max(np.abs(qd) / slow, axis=1)
        return ratio[inside].max(), ratio[~inside].max()

    descend = wp.DescendReference(plan.descend)
    p_grasp = X.translation()
    stretch = STIPE_SEGMENT_FRACTION * wp.settings.pregrasp_distance
    near, far = speeds(descend, lambda p: np.linalg.norm(p - p_grasp) < stretch - 0.002)
    assert near <= 1.02 and far > 1.2, (near, far)  # short moves: the accelerations cap the rest
    assert descend.duration < 0.8 * wp.Reference(plan.descend, slow=True).duration
    assert plan.descend_s == pytest.approx(descend.duration)
    pull = wp.PullOutReference(plan.lift)
    p_mid = model.X_WG(plan.lift[1]).translation()
    first, rest = speeds(pull, lambda p: np.linalg.norm(p - p_grasp) < np.linalg.norm(p_mid - p_grasp) - 0.002)
    assert first <= 1.02 and rest > 1.2, (first, rest)


def _OneMushroomModel(stipe_length: float, bag: bool = False):
    """The arm and one shiitake (60 mm cap) welded in front of it, stipe toward the arm's base,
    its grip point (62 % up the stipe) in easy reach; with `bag`, a block of bag (20 x 40 x 40
    mm) behind it, its face at the stipe's root."""
    import dataclasses

    from pydrake.geometry import Box
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import SpatialInertia

    from hrc_planner.mushroom import MakeShiitakeSdf, MushroomSpec

    probe = PlanningModel(lambda p: M.AddPanda(p).arm, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME,
                          finalize_callback=M.ApplyPandaCollisionFilters)  # fmt: skip
    p_grip = probe.X_WG(Q_HOME).translation() + [0.15, 0.0, -0.1]
    spec = MushroomSpec(id=0, bag=0, R_WM=RotationMatrix.MakeYRotation(-np.pi / 2).matrix(), p_WM=np.zeros(3),
                        cap_diameter=0.06, cap_thickness=0.02, stipe_diameter=0.012, stipe_length=stipe_length)  # fmt: skip
    spec = dataclasses.replace(spec, p_WM=p_grip - (spec.p_WStipe(0.62) - spec.p_WM))

    def add(plant):
        parser = M.MakeParser(plant)
        arm = M.AddPanda(plant, parser=parser).arm
        (instance,) = parser.AddModelsFromString(MakeShiitakeSdf(spec), "sdf")
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName("shiitake", instance).body_frame(), spec.X_WM())
        if bag:
            block = plant.AddRigidBody("bag", plant.AddModelInstance("bag"), SpatialInertia.SolidBoxWithMass(1.0, 0.02, 0.04, 0.04))
            plant.RegisterCollisionGeometry(block, RigidTransform(), Box(0.02, 0.04, 0.04), "bag", CoulombFriction(0.5, 0.5))
            plant.WeldFrames(plant.world_frame(), block.body_frame(), RigidTransform(spec.p_WStipe(0.0) - 0.01 * spec.stipe_axis_W))
        return arm

    model = PlanningModel(add, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME, finalize_callback=M.ApplyPandaCollisionFilters)
    return model, spec


def test_a_grasp_low_on_its_stipe_slides_up_clear_of_the_bag(monkeypatch):
    """Where the hand at a grasp point low on the stipe comes closer to the bag than the static
    margin (a detector's point a few millimetres low), the grasp point slides up the stipe,
    toward the cap, by `GRASP_UP_SLIDES_M` (and no other way); without the slides no plan."""
    from hrc_planner.planning import waypoints as W

    model, spec = _OneMushroomModel(0.045, bag=True)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [model.BodyGeometries(spec.name)])
    X = spec.X_WG(0.2)  # 9 mm up the stipe
    grasp = GraspCandidate(X, 0.024, 1.0, 0)

    def plan():
        # The IK's distance checks take the fingers as last set: as the grasp opens them.
        model.MinDistance(Q_HOME, fingers=0.5 * grasp.opening)
        return wp.ForMushroom(0, [grasp], Q_HOME)[0]

    tp = plan()
    assert tp is not None
    moved = tp.X_WG.translation() - X.translation()
    up = float(np.dot(moved, spec.stipe_axis_W))
    assert any(up == pytest.approx(d, abs=1e-9) for d in W.GRASP_UP_SLIDES_M), up
    assert np.linalg.norm(moved - up * spec.stipe_axis_W) < 1e-9
    clearance = model.MinDistance(tp.descend[-1], ignore_geometries=wp.Geometries([0]), fingers=0.5 * grasp.opening)
    assert clearance >= PlannerConfig().static_margin - 2e-4
    # Higher up the same stipe, nothing to slide for.
    high = GraspCandidate(spec.X_WG(0.62), 0.024, 1.0, 0)
    model.MinDistance(Q_HOME, fingers=0.012)
    tp_high = wp.ForMushroom(0, [high], Q_HOME)[0]
    assert tp_high is not None and np.allclose(tp_high.X_WG.translation(), high.X_WG.translation())
    monkeypatch.setattr(W, "GRASP_UP_SLIDES_M", ())
    assert plan() is None


@pytest.mark.parametrize("stipe_length, slide", [(0.02, 0.004), (0.045, 0.0)])
def test_the_pads_keep_clear_of_the_targets_cap_by_sliding_down_its_stipe(stipe_length, slide, monkeypatch):
    """The edge checks let the fingers touch the target (its stipe goes between the pads). On a
    short stipe, the pads at the grip point reach up under the cap: the grasp point slides down
    the stipe until the whole straight approach keeps `TARGET_MARGIN` from the cap (and all but
    the pads from the stipe); on a long stipe it stays where the grasp source put it."""
    from hrc_planner.planning import waypoints as W
    from hrc_planner.planning.timing import FitJointPath

    model, spec = _OneMushroomModel(stipe_length)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [model.BodyGeometries(spec.name)])
    assert wp.cap_geometries[0] and wp.stipe_geometries[0] and len(wp.pad_geometries) == 2
    X = spec.X_WG(0.62)
    plan, _ = wp.ForMushroom(0, [GraspCandidate(X, 0.024, 1.0, 0)], Q_HOME)
    assert plan is not None
    moved = X.translation() - plan.X_WG.translation()
    assert np.dot(moved, spec.stipe_axis_W) == pytest.approx(slide, abs=1e-9)  # down the stipe, no other way
    assert np.linalg.norm(moved - slide * spec.stipe_axis_W) < 1e-9
    path, knots = FitJointPath(plan.descend)
    fingers = 0.5 * plan.opening
    for s in np.linspace(0.0, knots[-1], 40):
        q = path.value(s)[:, 0]
        assert min(model.DistancesTo(q, wp.cap_geometries[0], fingers=fingers).values(), default=1.0) >= W.TARGET_MARGIN - 5e-4
    if slide > 0:
        # At the grip point itself the straight approach comes closer to the cap than the margin.
        monkeypatch.setattr(W, "GRASP_SLIDES_M", (0.0,))
        assert wp.ForMushroom(0, [GraspCandidate(X, 0.024, 1.0, 0)], Q_HOME)[0] is None


def test_a_plan_stages_its_paths_away_from_the_shelf():
    """A target's plan carries via configurations for the free-space paths: the pre-grasp and the
    pull-out's end moved back along the approach axis or straight up by `STAGE_DISTANCES_M`,
    the hand's orientation kept, each clear of the scene; a path offered them keeps its ends."""
    from hrc_planner.planning import waypoints as W

    model, spec = _OneMushroomModel(0.045)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [model.BodyGeometries(spec.name)])
    plan, _ = wp.ForMushroom(0, [GraspCandidate(spec.X_WG(0.62), 0.024, 1.0, 0)], Q_HOME)
    assert plan is not None and len(plan.stages_in) >= 2 and len(plan.stages_out) >= 2
    allowed = [(d, k) for d in W.STAGE_DISTANCES_M for k in ("back", "up")]
    for stages, q in ((plan.stages_in, plan.q_pre), (plan.stages_out, plan.lift[-1])):
        X = model.X_WG(q)
        for stage in stages:
            X_stage = model.X_WG(stage)
            moved = X_stage.translation() - X.translation()
            # Back along the approach axis or up, by one of the distances (the IK's 5 mm box).
            found = [
                (d, k) for d, k in allowed
                if np.linalg.norm(moved - d * (-X.rotation().col(2) if k == "back" else np.array([0, 0, 1.0]))) < 0.009
            ]  # fmt: skip
            assert found, moved
            assert np.dot(X.rotation().col(2), X_stage.rotation().col(2)) > np.cos(0.11)
            assert model.MinDistance(stage, ignore_geometries=wp.Geometries([0])) >= 2 * PlannerConfig().static_margin
    path = wp.Path(wp.q_hub, plan.q_pre, fingers=0.5 * plan.opening, via=plan.stages_in)
    assert path is not None
    np.testing.assert_allclose(path[[0, -1]], [wp.q_hub, plan.q_pre])


def test_a_grasp_off_the_stipes_centre_that_would_drive_a_pad_into_it_is_refused():
    """The open jaws (the stipe's 12 mm and 12 mm margin) come over the stipe with 6 mm to each
    pad; a grasp 7 mm off the stipe's axis along the closing direction would drive a pad into
    the stipe on the way in, and is refused (3 mm off it is taken)."""
    from hrc_planner.planning import waypoints as W

    model, spec = _OneMushroomModel(0.045)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [model.BodyGeometries(spec.name)])
    X = spec.X_WG(0.62)
    for offset, found in ((0.003, True), (0.007, False)):
        X_off = RigidTransform(X.rotation(), X.translation() + offset * X.rotation().col(1))
        plan, _ = wp.ForMushroom(0, [GraspCandidate(X_off, 0.024, 1.0, 0)], Q_HOME)
        assert (plan is not None) == found, offset


@pytest.mark.parametrize("mode, follows", [("DESCEND", True), ("CARRY", False)])
def test_on_the_straight_approach_the_static_margin_does_not_push_the_hand_sideways(model, mode, follows, monkeypatch):
    """A straight approach that closes from 6 to 2 mm on a board (inside the 5 mm static
    margin, but edge-checked free): in free space the QP's static rows hold the arm at the
    margin, off its reference; on the straight line to a stipe (DESCEND) they only keep it out
    of contact, and the arm keeps to the line (held off it, the hand stepped sideways and put a
    pad into the stipe)."""
    from hrc_planner.planning.timing import TimeParameterizePath
    from hrc_planner.planning.types import PlannerState

    planner = MakePlanner(model)
    core = planner.core
    q0 = Q_HOME.copy()
    q1 = Q_HOME + np.array([0.004, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    reference = TimeParameterizePath(np.stack([q0, q1]), core.waypoints.timing)
    gradient = np.zeros(7)
    gradient[0] = -1.0  # joint 1 brings the arm closer to the board: 6 mm at q0, 2 mm at q1

    def static(q, max_distance, ignore_geometries, fingers=None):
        return np.array([0.006 + gradient @ (q - q0)]), gradient[None, :]

    monkeypatch.setattr(model, "StaticLinearization", static)
    times = core.dt * np.arange(core.settings.knots + 1)
    st = PlannerState(mode=Mode[mode], reference=reference, target=0)
    result = core._SolveQp(st, q0, np.zeros(7), times, 1.0, None)
    q_ref = reference.sample_positions(times)
    assert q_ref[-1, 0] - q0[0] == pytest.approx(0.004)  # the reference gets there in the horizon
    closest = 0.006 - float(np.max(result.q[:, 0] - q0[0]))
    if follows:
        assert abs(closest - 0.002) < 3e-4, closest  # on the line, 2 mm from the board
    else:
        assert closest >= 0.005 - 1e-6, closest  # held at the margin


def test_the_timing_plant_moves_the_grasp_frame_as_the_model_does(model):
    plant = model.TimingPlant()
    assert plant.num_positions() == model.num_arm_joints
    context = plant.CreateDefaultContext()
    G = plant.GetFrameByName(model.G.name())
    for q in np.random.default_rng(4).uniform(model.q_lower, model.q_upper, (5, model.num_arm_joints)):
        plant.SetPositions(context, q)
        np.testing.assert_allclose(G.CalcPoseInWorld(context).GetAsMatrix4(), model.X_WG(q).GetAsMatrix4(), atol=1e-12)
    assert model.TimingPlant() is plant  # built once


def test_a_carry_is_slowed_to_what_its_grip_holds(model):
    """A carried mushroom's reference keeps the hand's acceleration within the carry grip's
    limit where the free-space timing would accelerate harder (along the same path: uniformly
    slowed, velocities / k, accelerations / k^2, or re-timed with lower joint accelerations or
    the hand's acceleration capped, whichever is fastest), left as it is where it would not."""
    from hrc_planner.planning.timing import StretchTime

    wp = MakePlanner(model).core.waypoints
    waypoints = np.stack([Q_HOME, Q_HOME + np.array([0.9, 0.3, 0.0, 0.3, 0.0, -0.3, 0.5])])
    fast = wp.Reference(waypoints)
    peak = wp.HandAcceleration(fast)
    assert peak > 4.0
    slow = wp.HeldReference(waypoints, 4.0)
    assert slow.duration > fast.duration
    assert slow.duration <= StretchTime(fast, float(np.sqrt(peak / 4.0))).duration + 1e-9
    np.testing.assert_allclose(slow.value(slow.duration), fast.value(fast.duration), atol=1e-9)
    # Independently of HandAcceleration: finite differences at 2 ms of the hand's positions.
    t = np.arange(0.0, slow.duration, 0.002)
    p = np.array([model.X_WG(q).translation() for q in slow.sample_positions(t)])
    assert np.max(np.linalg.norm(np.diff(p, 2, axis=0), axis=1)) / 0.002**2 <= 4.0 * 1.05
    assert wp.HeldReference(waypoints, peak + 1.0).duration == pytest.approx(fast.duration)
    assert wp.HeldReference(waypoints, None).duration == pytest.approx(fast.duration)
    # StretchTime by hand: k = 2 halves the velocities and quarters the accelerations.
    k2 = StretchTime(fast, 2.0)
    assert k2.duration == pytest.approx(2.0 * fast.duration)
    t0 = 0.3 * fast.duration
    np.testing.assert_allclose(k2.value(2.0 * t0), fast.value(t0), atol=1e-12)
    np.testing.assert_allclose(k2.velocity(2.0 * t0), 0.5 * fast.velocity(t0), atol=1e-9)
    np.testing.assert_allclose(k2.acceleration(2.0 * t0), 0.25 * fast.acceleration(t0), atol=1e-6)
    with pytest.raises(ValueError):
        StretchTime(fast, 0.5)


def test_a_held_mushroom_is_its_cap_and_its_stipe_out_to_the_base():
    """The carried mushroom as spheres in the grasp frame: the cap's sphere where it is measured,
    and the stipe (from the planning scene's cylinder) a radius apart out to its base; where the
    cap has slipped in the hand the stipe moves with it. The gate's and the paths' clearance of
    it (PointsClearance) is the nearest sphere's, checked against SceneGraph's distances."""
    from hrc_planner.planning import waypoints as W

    model, spec = _OneMushroomModel(0.045)
    geometries = model.BodyGeometries(spec.name)
    top, base, radius = model.StipeAxis(geometries)
    np.testing.assert_allclose(base, spec.p_WM, atol=1e-9)
    np.testing.assert_allclose(top, spec.p_WM + spec.z_cap * spec.stipe_axis_W, atol=1e-9)
    assert radius == pytest.approx(0.5 * spec.stipe_diameter)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [geometries])
    plan, _ = wp.ForMushroom(0, [GraspCandidate(spec.X_WG(0.62), 0.024, 1.0, 0)], Q_HOME)
    X, q = plan.X_WG, plan.descend[-1]  # gripped there
    X_WG = model.X_WG(q)
    cap = np.array([*top, 0.5 * spec.cap_diameter])
    for slip in (np.zeros(3), np.array([0.0, 0.004, -0.003])):
        spheres = W.HeldSpheres(model, geometries, cap + [*slip, 0.0], q, X)
        centres = np.array([X_WG.multiply(p) for p, _ in spheres])
        np.testing.assert_allclose(centres[0], top + slip, atol=1e-6)
        assert spheres[0][1] == pytest.approx(0.03)
        on_axis = centres[1:] - (base + slip)
        along = on_axis @ spec.stipe_axis_W
        np.testing.assert_allclose(on_axis - np.outer(along, spec.stipe_axis_W), 0.0, atol=2e-3)  # the IK's tolerance
        assert along[0] == pytest.approx(0.0, abs=2e-3) and np.all(np.diff(along) > 0)  # from the base up
        assert np.all(np.abs(np.diff(along)) <= radius + 1e-9)  # a radius apart: no gaps
        assert all(r == pytest.approx(radius) for _, r in spheres[1:])
        assert np.all(spec.z_cap - along + radius > 0.03 - 2e-3)  # none inside the cap's sphere
    # Without the grasp frame or a stipe, the cap alone.
    assert len(W.HeldSpheres(model, geometries, cap, q, None)) == 1
    # A sphere's clearance is its centre's signed distance less its radius: on the welded stipe's
    # axis (the IK's 3 mm off it at most) that is between -2 and -1 radii less the offset.
    d = model.PointsClearance(q, spheres[-1:], max_distance=0.2)
    assert -2 * radius - 1e-6 <= d <= -radius + 0.003
    assert model.PointsClearance(q, spheres, ignore_geometries=frozenset(geometries), max_distance=0.2) > 0.0


def test_the_gate_lets_the_stipe_between_the_pads_only_on_the_straight_approach():
    """On the straight approach the target's stipe comes between the open pads (certified); a
    motion that has left that line by more than ON_THE_LINE_M and drives a pad into the stipe is
    refused like any static contact, as is a pad that already touches it and goes deeper."""
    from types import SimpleNamespace

    from pydrake.trajectories import PiecewisePolynomial

    from hrc_planner.planning import certify as CF
    from hrc_planner.planning import waypoints as W
    from hrc_planner.planning.types import Mode, Observation, PlannerState

    model, spec = _OneMushroomModel(0.045)
    geometries = model.BodyGeometries(spec.name)
    wp = W.Waypoints(model, PlannerConfig(), Q_HOME, [geometries])
    plan, _ = wp.ForMushroom(0, [GraspCandidate(spec.X_WG(0.62), 0.024, 1.0, 0)], Q_HOME)
    core = SimpleNamespace(settings=PlannerConfig(), model=model, waypoints=wp)
    fingers = 0.5 * plan.opening
    obs = Observation(time=0.0, q=plan.descend[0], fingers=np.array([fingers, fingers]))
    st = PlannerState(mode=Mode.DESCEND, target=0, target_plan=plan)
    on_line = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([plan.descend[0], plan.descend[-1]]))
    assert CF.OnTheLine(model, plan, [on_line.value(t)[:, 0] for t in np.linspace(0, 1, 11)])
    assert CF.Certify(core, st, obs, on_line, 0.0, 1.0, meeting=False).certified
    # The same descent with the hand shifted along the jaws' closing axis: a pad into the stipe.
    X_off = RigidTransform(plan.X_WG.rotation(), plan.X_WG.translation() + 0.012 * plan.X_WG.rotation().col(1))
    q_off, ok = model.SolveIK(X_off, plan.descend[-1], ignore_geometries=frozenset(geometries))
    assert ok
    pads = {(a, b): d for (a, b), d in model.DistancesTo(q_off, geometries, fingers=fingers).items()}
    assert min(pads.values()) < 0.0  # a pad in the stipe there
    off_line = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([plan.descend[0], q_off]))
    samples = [off_line.value(t)[:, 0] for t in np.linspace(0, 1, 11)]
    assert not CF.OnTheLine(model, plan, samples)
    verdict = CF.Certify(core, st, obs, off_line, 0.0, 1.0, meeting=False)
    assert not verdict.certified and verdict.reason == "static"


@pytest.mark.parametrize("held_out", [True, False])
def test_a_handover_takes_a_mushroom_held_out_at_rest_not_one_held_at_the_body(model, held_out):
    """The operator holds a picked mushroom, the hand already at rest in front of the robot
    (no move toward it left to see): held out from the shoulder (an arm reaching out) it is an
    offer the robot goes for; with the shoulder just behind the hand (held at the body) not."""
    planner = MakePlanner(model, mode="handover")
    p_base = model.p_WBase
    hand = p_base + np.array([0.62, 0.0, 0.2])
    shoulder = hand + np.array([0.45 if held_out else 0.15, 0.0, 0.05])
    pose = Arm(Far(), hand + [0.25, 0.0, -0.1], hand + [0.05, 0.0, 0.0], hand, hand - [0.05, 0.0, 0.0], shoulder)
    loop = KinematicLoop(planner, Q_HOME)
    loop.SetInputs(grasps=[], caps=np.array([[*hand, 0.03]]), status=np.array([MushroomStatus.TAKEN_BY_OPERATOR]),
                   predicted=Prediction(0.0, lambda t: pose), skeleton=SkeletonFrame(0.0, pose, PICKING_21))  # fmt: skip
    for k in range(3):
        loop.Step(0.1 * k)
    if held_out:
        assert loop.state.target == 0 and loop.state.mode == Mode.APPROACH
        grasp = loop.state.target_plan.X_WG  # standoff in front of the hand, pointing at it
        np.testing.assert_allclose(grasp.translation() + planner.settings.handover_standoff * grasp.rotation().col(2),
                                   hand, atol=1e-6)  # fmt: skip
    else:
        assert loop.state.target is None and loop.state.mode == Mode.IDLE


def test_a_carry_whose_capped_timing_fails_keeps_the_other_timings(model, monkeypatch):
    import hrc_planner.planning.waypoints as W

    wp = MakePlanner(model).core.waypoints
    waypoints = np.stack([Q_HOME, Q_HOME + np.array([0.9, 0.3, 0.0, 0.3, 0.0, -0.3, 0.5])])
    expected = wp.HeldReference(waypoints, 4.0)
    timed = W.TimeParameterizePath

    def Failing(waypoints, config, **kwargs):
        if config.cartesian_acceleration_limit is not None:
            raise RuntimeError("Drake Toppra found no feasible path parameterisation")
        return timed(waypoints, config, **kwargs)

    monkeypatch.setattr(W, "TimeParameterizePath", Failing)
    slow = wp.HeldReference(waypoints, 4.0)
    assert wp.HandAcceleration(slow) <= 4.0 * 1.01
    assert slow.duration >= expected.duration - 1e-9  # no faster than with the capped timing
