"""The planner against operator reaches, in a kinematic closed loop, and a from-scratch baseline.

    .venv/bin/python bench/planner.py [--scenes 200] [--seed 0] [--baseline-scenes 4]

Each scene is seeded: a picking operator (its own seed, anthropometry of the default preset)
reaches for a mushroom of the default workcell; the robot starts halfway between its home pose and
the pre-grasp of a random reachable mushroom (perturbed by up to 0.1 rad per joint; a start that
touches the shelf, a bag or a mushroom is drawn again). Even scenes
run the planner in "co_picking" mode against a synthetic minimum-jerk reach of the right hand
(`MinimumJerkReach`: a random reachable mushroom, random start 1-2 s and duration 1.2-2.2 s,
the hand ending on the far side of the stipe from the robot's best grasp; the operator detaches
the mushroom 1 s after arriving). Odd scenes run "independent" mode against the picking
operator of the default preset (`PickingOperator`, own seed), which walks from the far end of
its walk range (ending 0.64 m from the robot's base) and picks any mushroom; the robot picks
another. The planner is driven by
`KinematicLoop` (the arm follows the commanded plan exactly, no physics), with the operator's
TRUE future as its prediction (exact prediction), and the separation is measured against the
operator's TRUE motion every 20 ms with the robot's collision spheres.

After them, `--handover-scenes` run the planner in "handover" mode (their own random stream):
the operator holds a mushroom it has picked and offers it (`HandOffer`: the right hand moves
with minimum jerk from beside its body to a point at the robot's reach, random start 1-2 s and
duration 0.9-1.6 s, and holds it there).

Metrics: success (co-picking: the robot grips the operator's target before it is detached;
independent: the robot grips a mushroom the operator does not take; hand-over: the robot grips
the offered mushroom with the hand held out, within 2 cm of where it stops), contact-free rate,
minimum separation, meeting-time error (the gripper reaching its grasp vs, co-picking, the
operator's grip event or, hand-over, the hand settling within 1 cm of where it stops), and
replanning and path-planning times. The baseline (`planning/kto_baseline.py`,
Drake's KinematicTrajectoryOptimization solved from scratch) replans the same first approach of
the first `--baseline-scenes` co-picking scenes at a few ticks. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
from typing import Optional

import numpy as np

from hrc_planner.errors import JsonText

# Draws of the robot's start per scene until one is free of the static scene.
START_DRAWS = 50
# A hand-over: the offering hand has settled within OFFER_SETTLED_M of its end (the meeting time
# the error is measured against); a grip counts while the hand is within OFFER_HELD_M of it.
OFFER_SETTLED_M, OFFER_HELD_M = 0.01, 0.02


class _OneHandOperator:
    """A synthetic operator whose right hand makes one minimum-jerk move from `hand_start` to
    `hand_end`, starting at `reach_start_time` and taking `duration`, and stays; the arm chain
    moves rigidly with the hand, the shoulder and the trunk stand behind it (along `zh`, the
    horizontal direction from the hand to the body). Same interface as `PickingOperator` where
    the bench uses it (`update`, `pose`, `poses`, `current_target`, `reach_start_time`); it
    reports `events` [(kind, time, mushroom)] as their times pass."""

    def __init__(self, target: int, hand_start, hand_end, zh, reach_start_time: float, duration: float, events):
        import collections

        from hrc_planner.skeleton.joints import PICKING_21

        Event = collections.namedtuple("Event", "kind time mushroom_id")
        self.current_target = target
        self.hand_start, self.hand_end = np.asarray(hand_start, float), np.asarray(hand_end, float)
        self.reach_start_time, self.duration = float(reach_start_time), float(duration)
        self.t_arrive = self.reach_start_time + self.duration
        zh = np.asarray(zh, float)
        up = np.array([0.0, 0.0, 1.0])
        h = self.hand_end
        S = h + 0.45 * zh + 0.05 * up
        J = {n: i for i, n in enumerate(PICKING_21)}
        base = np.zeros((len(PICKING_21), 3))
        trunk = S + 0.18 * zh
        for name, dz in (("pelvis", -0.55), ("spine", -0.35), ("chest", -0.12), ("neck", 0.05), ("head", 0.22)):
            base[J[name]] = trunk + dz * up
        base[J["r_shoulder"]] = S
        base[J["l_shoulder"]] = S + 0.36 * zh
        for i, name in enumerate(("l_elbow", "l_wrist", "l_hand", "l_fingertip")):
            base[J[name]] = base[J["l_shoulder"]] - (0.28 + 0.09 * i) * up
        for side in ("l", "r"):
            base[J[f"{side}_hip"]] = base[J["pelvis"]] + (0.1 if side == "l" else -0.1) * zh
            base[J[f"{side}_knee"]] = base[J[f"{side}_hip"]] - 0.45 * up
            base[J[f"{side}_ankle"]] = base[J[f"{side}_hip"]] - 0.85 * up
        self._base, self._J, self._up, self._zh = base, J, up, zh
        self._events = [Event(kind, float(t), m) for kind, t, m in events]
        self._t = -np.inf

    def _hand(self, t):
        s = np.clip((t - self.reach_start_time) / self.duration, 0.0, 1.0)
        return self.hand_start + (10 * s**3 - 15 * s**4 + 6 * s**5) * (self.hand_end - self.hand_start)

    def pose(self, t):
        P = self._base.copy()
        h, J, up = self._hand(t), self._J, self._up
        P[J["r_hand"]] = h
        P[J["r_wrist"]] = h - 0.05 * up
        P[J["r_fingertip"]] = h + 0.05 * up
        # The elbow below the hand and behind it, away from the robot (along the approach's
        # horizontal direction: with a grasp from below, along z it would sit at the stipe).
        P[J["r_elbow"]] = h - 0.28 * up + 0.12 * self._zh
        return P

    def poses(self, times):
        return np.stack([self.pose(t) for t in np.asarray(times, float)])

    def update(self, t, available):
        out = [e for e in self._events if self._t < e.time <= t]
        self._t = t
        return out


class MinimumJerkReach(_OneHandOperator):
    """The co-picking scenes' operator: the right hand reaches to the far side of a mushroom's
    stipe (seen from the robot's grasp), grips it at `t_arrive`, detaches it `hold_s` later."""

    def __init__(self, target: int, p_grasp, z_grasp, rng, hold_s: float = 1.0):
        z = np.asarray(z_grasp, float)
        zh = np.array([z[0], z[1], 0.0]) / max(np.linalg.norm(z[:2]), 1e-9)
        up = np.array([0.0, 0.0, 1.0])
        hand_end = np.asarray(p_grasp, float) + 0.14 * z
        hand_start = hand_end + rng.uniform(0.2, 0.3) * zh - rng.uniform(0.25, 0.4) * up
        t0, duration = float(rng.uniform(1.0, 2.0)), float(rng.uniform(1.2, 2.2))
        t_arrive = t0 + duration
        super().__init__(target, hand_start, hand_end, zh, t0, duration,
                         [("grip", t_arrive, target), ("detach", t_arrive + hold_s, target)])  # fmt: skip
        self.t_detach = t_arrive + hold_s


class HandOffer(_OneHandOperator):
    """The hand-over scenes' operator: it holds mushroom `target` (picked before the scene: the
    scene starts with it taken by the operator) and offers it to the robot, the right hand moving from beside
    its body to a point in the aisle between them, at the robot's reach (0.6-0.66 m from the
    robot's base toward the operator's side, up to 0.1 m toward the shelf, 0.1-0.3 m above the
    base, the body facing the robot within 20 degrees), arriving at `t_arrive` and holding
    it there. (Nearer the base the gripper, level, cannot come at the hand.)"""

    def __init__(self, target: int, p_base, rng):
        yaw = np.pi + rng.uniform(-0.35, 0.35)  # from the robot's base toward the operator
        zh = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        hand_end = (np.asarray(p_base, float) + rng.uniform(0.6, 0.66) * zh + [0.0, rng.uniform(0.0, 0.1), 0.0]
                    + rng.uniform(0.1, 0.3) * up)  # fmt: skip
        hand_start = hand_end + rng.uniform(0.2, 0.3) * zh - rng.uniform(0.2, 0.35) * up
        t0, duration = float(rng.uniform(1.0, 2.0)), float(rng.uniform(0.9, 1.6))
        # The hand has settled where it stays within OFFER_SETTLED_M of its end: the planner's
        # own test of a hand at rest (`handover_rest_tolerance`).
        fine = np.linspace(0.0, 1.0, 2001)
        left = np.linalg.norm(hand_end - hand_start) * (1.0 - (10 * fine**3 - 15 * fine**4 + 6 * fine**5))
        t_settled = t0 + duration * float(fine[np.argmax(left <= OFFER_SETTLED_M)])
        super().__init__(target, hand_start, hand_end, zh, t0, duration, [("offer", t_settled, target)])
        self.t_settled = t_settled

    def Offered(self, t: float) -> bool:
        """The hand is within OFFER_HELD_M of where it holds the mushroom out."""
        return bool(np.linalg.norm(self._hand(t) - self.hand_end) <= OFFER_HELD_M)


def _Percentile(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


@dataclasses.dataclass
class Bench:
    """The workcell every scene runs in (`MakeBench`): the default scenario's station, the two
    planners (co-picking, independent), the grasps and caps, the picking operator's settings and
    the mushrooms the robot can grasp from home."""

    scenario: object
    station: object
    grasps: object
    caps: object
    n_mush: int
    planners: dict
    op_cfg: object
    horizon: np.ndarray
    reachable: list
    target: object  # mushroom index -> the robot's best grasp plan from home (IK, cached)


def MakeBench(horizon_s: float = 4.0) -> Bench:
    """Builds the scenes' workcell (`horizon_s`: the exact prediction's horizon)."""
    from hrc_planner.planning.system import PlannerSystem
    from hrc_planner.sim.scenario import LoadScenario
    from hrc_planner.sim.station import MakeHrcStation

    scenario = LoadScenario()
    station = MakeHrcStation(scenario)
    base = station.planner
    core = base.core
    model, body = core.model, core.view.body
    context = station.diagram.CreateDefaultContext()
    gs = station.grasp_source
    grasps = gs.GetOutputPort("grasp_candidates").Eval(gs.GetMyContextFromRoot(context))
    caps = gs.GetOutputPort("mushroom_caps").Eval(gs.GetMyContextFromRoot(context))
    n_mush = len(caps)
    X_WDrop = model.X_WG(core.q_drop)
    planners = {}
    for mode in ("co_picking", "independent", "handover"):
        planners[mode] = PlannerSystem(
            # The synthetic hand stops 0.14 m beyond the grasp: it reaches within 0.16 m.
            model, body, dataclasses.replace(base.settings, mode=mode, co_picking_reach_radius=0.16),
            q_home=core.q_home,
            X_WDrop=X_WDrop, num_robot_positions=base.nr, finger_indices=base.finger_indices,
            mushroom_geometries=[sorted(g) for g in core.waypoints.mushroom_geometries],
        )  # fmt: skip
    op0 = station.operator
    # The operator's walk ends 0.64 m from the robot's base: standing closer, its upper arm
    # sweeps the robot's shoulder links, which no arm motion can clear.
    # It starts at the far end of its walk range, so the reach is seen (exact prediction) about
    # as early as the robot needs to be under way.
    x_min = op0.config.walk_x_range[0]
    op_cfg = dataclasses.replace(op0.config, walk_x_range=[x_min, 0.1], start_xy=[x_min, op0.config.start_xy[1]])
    pc = scenario.predictor
    horizon = pc.frame_dt * np.arange(1, int(round(horizon_s / pc.frame_dt)) + 1)
    # Co-picking scenes use mushrooms the robot can grasp (from its home pose).
    ik_cache: dict = {}  # the IK of the robot's best grasp per mushroom, from home

    def target(m):
        return core.waypoints.ForMushroom(m, grasps, core.q_home, cache=ik_cache)[0]

    reachable = [m for m in range(n_mush) if target(m) is not None]
    if not reachable:
        raise SystemExit("no mushroom of the default workcell is reachable by the robot")
    return Bench(scenario, station, grasps, caps, n_mush, planners, op_cfg, horizon, reachable, target)


def RunScene(
    bench: Bench,
    scene: int,
    rng: np.random.Generator,
    *,
    max_episode_s: float = 8.0,
    lead_s: float = 3.0,
    baseline_cases: Optional[list] = None,
    baseline_scenes: int = 0,
    mode: Optional[str] = None,
) -> dict:
    """Runs scene `scene` (`mode`, or by default even: co-picking, odd: independent), drawing its operator and start
    from `rng`. Returns its result (mode, success, contact_free, min_sep, meet_err,
    static_contacts, protective_stops) plus the scene's `replan_ms`, `path_ms` and `tick_ms`
    lists and its `trace`; appends baseline problems to `baseline_cases` (the first
    `baseline_scenes` co-picking scenes, 3 each in all)."""
    from hrc_planner.motion.types import PredictedMotion
    from hrc_planner.planning.certify import AT_GRASP_MODES, HELD_MODES
    from hrc_planner.planning.closed_loop import KinematicLoop
    from hrc_planner.planning.robot_model import SphereCapsuleDistances
    from hrc_planner.planning.types import Mode, MushroomStatus
    from hrc_planner.skeleton.frame import SkeletonFrame
    from hrc_planner.skeleton.joints import PICKING_21
    from hrc_planner.skeleton.picking import PickingOperator

    base = bench.station.planner
    core = base.core
    model, body = core.model, core.view.body
    ON_BAG, TAKEN_BY_OPERATOR = MushroomStatus.ON_BAG, MushroomStatus.TAKEN_BY_OPERATOR
    grasps, caps, n_mush, horizon = bench.grasps, bench.caps, bench.n_mush, bench.horizon
    reachable, target, op0 = bench.reachable, bench.target, bench.station.operator
    kin, kctx = model.kinematics, model.plant_context
    replan_ms, path_ms, tick_ms = [], [], []
    mode = mode or ("co_picking" if scene % 2 == 0 else "independent")
    planner = bench.planners[mode]
    available = np.ones(n_mush, bool)
    if mode == "co_picking":
        m = reachable[int(rng.integers(len(reachable)))]
        X = target(m).X_WG
        op = MinimumJerkReach(m, X.translation(), X.rotation().col(2), rng)
    elif mode == "handover":
        op = HandOffer(int(rng.integers(n_mush)), model.p_WBase, rng)
    else:
        op = PickingOperator(bench.op_cfg, op0.targets, op0.approach_dirs, seed=int(rng.integers(1 << 30)))
    op.update(0.0, available)
    t_reach = op.reach_start_time if op.reach_start_time is not None else 0.0
    t0 = round(max(0.0, t_reach - lead_s), 1)
    # The robot waits between home and the pre-grasp of a random reachable mushroom.
    ready = target(reachable[int(rng.integers(len(reachable)))]).q_pre
    for _ in range(START_DRAWS):  # a start touching the scene is no scene: drawn again
        q0 = 0.5 * (core.q_home + ready) + rng.uniform(-0.1, 0.1, base.n)
        if model.contact.ConfigFree(q0, 0.04):
            break
    status = np.full(n_mush, ON_BAG)
    if mode == "handover":
        status[op.current_target] = TAKEN_BY_OPERATOR  # in the operator's hand
    loop = KinematicLoop(planner, q0)
    loop.SetInputs(grasps=grasps, caps=caps, status=status)
    op_target = op.current_target
    t_grip_op = None
    gripped_at, arrived_at, robot_target = None, None, None
    min_sep = np.inf
    static_contacts, was_touching, path_queries = 0, False, 0
    contact_at = []  # "time:mode" where each static contact episode began
    trace = []
    n_ticks = int(round(max_episode_s * base.settings.rate_hz))
    tick = 1.0 / base.settings.rate_hz
    for k in range(n_ticks):
        t = t0 + k * tick
        for e in op.update(t, status == ON_BAG if mode == "independent" else available & (status == ON_BAG)):
            if e.kind in ("grip", "offer") and t_grip_op is None:
                t_grip_op = e.time
                op_target = e.mushroom_id
            if e.kind == "detach" and status[e.mushroom_id] == ON_BAG:
                status[e.mushroom_id] = TAKEN_BY_OPERATOR
        times = t + horizon
        loop.SetInputs(
            predicted=PredictedMotion(times, op.poses(times), PICKING_21, model="oracle"),
            skeleton=SkeletonFrame(t, op.pose(t), PICKING_21), status=status.copy(),
        )  # fmt: skip
        tick0 = time.perf_counter()
        plan = loop.Step(t)
        tick_ms.append(1e3 * (time.perf_counter() - tick0))
        if loop.state.diagnostics.solve_ms > 0.0:  # the tick solved the QP (not a hold)
            replan_ms.append(loop.state.diagnostics.solve_ms)
        st = loop.state
        trace.append(f"{t:.1f}:{plan.mode[:2]}{'' if st.target is None else st.target}"
                     f"{'' if plan.status == 'ok' else '(' + plan.status[:12] + ')'}"
                     f"{'' if st.intent.target_id is None else '/i' + str(st.intent.target_id)}"
                     + (f"[{st.tau:.2f}/{st.reference.duration:.2f} r{st.rate:.2f} m{st.meeting_time or 0:.2f}]"
                        if st.reference is not None else ""))  # fmt: skip
        if (baseline_cases is not None and len(baseline_cases) < baseline_scenes * 3 and mode == "co_picking"
                and st.mode == Mode.APPROACH):  # fmt: skip
            if scene // 2 < baseline_scenes and st.target_plan is not None:
                baseline_cases.append((loop.Commanded(t)[0], st.target_plan.q_pre, times, op.poses(times)))
        if st.mode == Mode.GRIP and gripped_at is None:
            gripped_at, robot_target = t, st.target
        d = st.diagnostics
        if d.path_queries > path_queries:  # this tick planned a path (in free space)
            path_ms.append(d.path_ms)
            path_queries = d.path_queries
        # Contacts with the static scene (shelf, bags, crates, mushrooms on the bags) along the
        # commanded motion, the target between the pads and a held mushroom excepted.
        held = [st.target] if st.target is not None and st.mode in HELD_MODES else []
        between = [st.target] if st.target is not None and st.mode in AT_GRASP_MODES else []
        removed = [m for m in range(n_mush) if status[m] != ON_BAG]
        touching = False
        with model.contact.Ignoring(core.waypoints.Bodies(removed + held), core.waypoints.Bodies(between)):
            for tau in t + np.arange(0.0, tick, 0.02):
                touching |= not model.contact.ConfigFree(loop.Commanded(tau)[0], 0.5 * min(st.gripper[1], 0.08))
        if touching and not was_touching:
            static_contacts += 1
            contact_at.append(f"{t:.1f}:{plan.mode}")
        was_touching = touching
        # True separation and arrival along the committed plan until the next tick.
        for tau in t + np.arange(0.0, tick, 0.02):
            q = loop.Commanded(tau)[0]
            kin.SetArmPositions(kctx, q)
            p_WS, _ = kin.Calc(kctx)
            a, b, r = body.segments(op.pose(tau))
            min_sep = min(min_sep, float(SphereCapsuleDistances(p_WS, model.spheres.radius, a, b, r)[0].min()))
            if arrived_at is None and st.target_plan is not None and st.mode in (Mode.DESCEND, Mode.GRIP):
                grasp = model.X_WG(st.target_plan.descend[-1]).translation()  # as the IK reached it
                if np.linalg.norm(model.X_WG(q).translation() - grasp) < 0.001:
                    arrived_at = tau
        done_co = mode == "co_picking" and gripped_at is not None and status[robot_target] != ON_BAG
        if done_co or (mode != "co_picking" and gripped_at is not None):
            break
        if mode == "co_picking" and t_grip_op is not None and status[op_target] != ON_BAG and gripped_at is None:
            break  # the operator detached it before the robot held it
    if mode == "co_picking":
        success = gripped_at is not None and robot_target == op_target
    elif mode == "handover":  # gripped the offered mushroom with the hand held out
        success = gripped_at is not None and robot_target == op_target and op.Offered(gripped_at)
    else:
        success = gripped_at is not None and robot_target != op.current_target
    meet_err = None
    if mode != "independent" and success and arrived_at is not None and t_grip_op is not None:
        meet_err = abs(arrived_at - t_grip_op)
    summary = (f"scene {scene} {mode} op_target={op_target} t_grip_op={t_grip_op} robot={robot_target} "
               f"gripped={gripped_at} arrived={arrived_at} sep={min_sep:.3f} static={static_contacts}"
               f"{'@' + ','.join(contact_at) if contact_at else ''} | " + " ".join(trace))  # fmt: skip
    return dict(scene=scene, mode=mode, success=success, contact_free=min_sep > 0.0, min_sep=min_sep,
                meet_err=meet_err, static_contacts=static_contacts,
                protective_stops=loop.state.diagnostics.protective_stops,
                replan_ms=replan_ms, path_ms=path_ms, tick_ms=tick_ms, trace=summary)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--handover-scenes", type=int, default=50, help="hand-over scenes after --scenes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline-scenes", type=int, default=4)
    parser.add_argument("--max-episode-s", type=float, default=8.0)
    parser.add_argument("--horizon-s", type=float, default=4.0, help="exact prediction horizon [s]")
    parser.add_argument("--lead-s", type=float, default=3.0, help="episode start before the reach [s]")
    parser.add_argument("--verbose", action="store_true", help="print one line per scene")
    args = parser.parse_args()
    if args.scenes < 1 or args.handover_scenes < 0:
        parser.error("--scenes must be >= 1 and --handover-scenes >= 0")

    from tqdm import tqdm

    from hrc_planner.planning.kto_baseline import KtoBaselineConfig, SolveKtoBaseline

    bench = MakeBench(args.horizon_s)
    base = bench.station.planner
    model, body = base.core.model, base.core.view.body
    rng = np.random.default_rng(args.seed)

    results = []
    replan_ms = []  # the receding-horizon QP of each tick
    path_ms = []  # the ticks that planned a collision-free path
    tick_ms = []  # the whole tick (intent, monitor, task logic, IK of a new target, QP)
    baseline_ms = []
    baseline_cases = []
    wall0 = time.perf_counter()
    # The hand-over scenes draw from a stream of their own: the first --scenes stay as they were.
    handover_rng = np.random.default_rng([args.seed, 1])
    for scene in tqdm(range(args.scenes + args.handover_scenes), desc="scenes"):
        handover = scene >= args.scenes
        result = RunScene(bench, scene, handover_rng if handover else rng, max_episode_s=args.max_episode_s,
                          lead_s=args.lead_s, baseline_cases=baseline_cases, baseline_scenes=args.baseline_scenes,
                          mode="handover" if handover else None)  # fmt: skip
        replan_ms += result.pop("replan_ms")
        path_ms += result.pop("path_ms")
        tick_ms += result.pop("tick_ms")
        trace = result.pop("trace")
        if args.verbose:
            tqdm.write(trace)
        results.append(result)

    # The baseline: a full trajectory optimisation from scratch on the same problems.
    cfg = KtoBaselineConfig(d_safe=base.settings.d_safe)
    baseline_ok = 0
    for q_start, q_goal, times, poses in tqdm(baseline_cases, desc="baseline"):
        a, b, r = body.segments(poses)
        res = SolveKtoBaseline(model, q_start, q_goal, times, a, b, r, cfg)
        baseline_ms.append(res.solve_ms)
        baseline_ok += res.success
    wall = time.perf_counter() - wall0

    def rate(key, sel=lambda r: True):
        xs = [r[key] for r in results if sel(r)]
        return float(np.mean(xs)) if xs else float("nan")

    def meeting(mode):
        return [r["meet_err"] * 1e3 for r in results if r["meet_err"] is not None and r["mode"] == mode]

    def of(mode):
        return lambda r: r["mode"] == mode

    meet, meet_handover = meeting("co_picking"), meeting("handover")
    rows = [
        ("scenes (co-picking / independent / hand-over)",
         f"{len(results)} ({sum(map(of('co_picking'), results))} / {sum(map(of('independent'), results))} / "
         f"{sum(map(of('handover'), results))})"),
        ("success rate (all / co-picking / independent / hand-over)",
         f"{rate('success'):.3f} / {rate('success', of('co_picking')):.3f} / "
         f"{rate('success', of('independent')):.3f} / {rate('success', of('handover')):.3f}"),
        ("contact-free rate (true motion)", f"{rate('contact_free'):.3f}"),
        ("min separation [m]", f"{min(r['min_sep'] for r in results):.3f}"),
        ("meeting-time error p50 / p90 [ms] (n): co-picking",
         f"{_Percentile(meet, 50):.0f} / {_Percentile(meet, 90):.0f} ({len(meet)})"),
        ("  hand-over", f"{_Percentile(meet_handover, 50):.0f} / {_Percentile(meet_handover, 90):.0f} ({len(meet_handover)})"),
        ("static contacts (episodes) / protective stops", f"{sum(r['static_contacts'] for r in results)} / "
                                                          f"{sum(r['protective_stops'] for r in results)}"),
        ("path planning p50 / p99 [ms] (queries)",
         f"{_Percentile(path_ms, 50):.1f} / {_Percentile(path_ms, 99):.1f} ({len(path_ms)})"),
        ("replan p50 / p99 [ms] (ticks)", f"{_Percentile(replan_ms, 50):.1f} / {_Percentile(replan_ms, 99):.1f} ({len(replan_ms)})"),
        ("whole tick p50 / p99 [ms] (incl. IK of new targets)", f"{_Percentile(tick_ms, 50):.1f} / {_Percentile(tick_ms, 99):.1f}"),
        ("baseline replan p50 [ms] (solves, ok)", f"{_Percentile(baseline_ms, 50):.0f} ({len(baseline_ms)}, {baseline_ok})"),
        ("wall [s]", f"{wall:.0f}"),
        ("load average (1 min)", f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"),
    ]  # fmt: skip
    width = max(len(k) for k, _ in rows)
    print(f"hrc_planner planner bench, seed {args.seed}, {platform.processor() or platform.machine()}")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    print(JsonText({
        "scenes": len(results), "success_rate": rate("success"), "contact_free_rate": rate("contact_free"),
        "min_separation_m": min(r["min_sep"] for r in results),
        "meeting_time_error_ms_p50": _Percentile(meet, 50), "meeting_time_error_ms_p90": _Percentile(meet, 90),
        "co_picking_success_rate": rate("success", of("co_picking")),
        "independent_success_rate": rate("success", of("independent")),
        "handover_scenes": sum(map(of("handover"), results)), "handover_success_rate": rate("success", of("handover")),
        "handover_meeting_time_error_ms_p50": _Percentile(meet_handover, 50),
        "handover_meeting_time_error_ms_p90": _Percentile(meet_handover, 90), "replan_ms_p50": _Percentile(replan_ms, 50),
        "replan_ms_p99": _Percentile(replan_ms, 99), "baseline_replan_ms_p50": _Percentile(baseline_ms, 50),
        "robot_static_contacts": sum(r["static_contacts"] for r in results),
        "protective_stops": sum(r["protective_stops"] for r in results),
        "path_ms_p50": _Percentile(path_ms, 50), "path_ms_p99": _Percentile(path_ms, 99), "path_queries": len(path_ms),
        "static_contact_scenes": [r["scene"] for r in results if r["static_contacts"]],
    }))  # fmt: skip


if __name__ == "__main__":
    main()
