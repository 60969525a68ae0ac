"""Collaboration strategies: which mushroom the robot goes for, and when it gives it up.

One small class per `planner.mode`, chosen by name (`MakeStrategy`):

- `independent`: the robot picks mushrooms the operator is not heading for. The operator's
  target comes from `EstimateIntent` on the predicted hand paths (a mushroom is left to the
  operator when it is the likely target, or, as a floor, when a predicted hand comes within
  `operator_claim_radius`).
- `co_picking`: the robot goes for the mushroom the operator's hand is heading for, on the
  grasp candidate whose approach side is away from the hand, timed to arrive at its grasp at
  the predicted hand arrival; it holds the stipe (GRIP) while the operator detaches it, then
  opens (RELEASE) and backs out (RETREAT).
- `handover`: when the operator holds a picked mushroom and the predicted hand comes to rest,
  the robot meets the hand there at the predicted rest time, grips (GRIP), carries the mushroom
  to its crate (CARRY) and releases it.

A strategy reads the planner core (`core.model`, `core.view`, `core.waypoints`,
`core.settings`) and the tick's `Observation`; what it changes is the `PlannerState` it is
given (the core passes the tick's own copy).
"""

from __future__ import annotations

import logging
from typing import Optional

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from hrc_planner.planning.intent import EstimateIntent
from hrc_planner.planning.operator_view import HANDS, HandPath, HandPaths, InKeepout
from hrc_planner.planning.rendezvous import HandRest, ReachArrival
from hrc_planner.planning.robot_model import SphereCapsuleDistances
from hrc_planner.planning.settings import PLANNER_MODES
from hrc_planner.planning.types import ON_ITS_BAG, Intent, Mode, MushroomStatus, Observation, PlannerState, TargetPlan

_log = logging.getLogger(__name__)
ON_BAG, TAKEN = MushroomStatus.ON_BAG, MushroomStatus.TAKEN_BY_OPERATOR
SHOULDER_OF = {"r_hand": "r_shoulder", "l_hand": "l_shoulder"}
# A hand at rest this far from its shoulder (horizontally) holds something out: an arm hanging
# or bent at the body keeps the hand within about 0.3 m of the shoulder [m].
HANDOVER_HELD_OUT_M = 0.35

# (mushroom, waypoints, meeting time or None): what a strategy starts a pick with.
Choice = tuple


def GraspPoints(grasps, status=None, on_bag=(ON_BAG,)) -> dict:
    """mushroom id -> [k, 3] grasp positions of its candidates (when `status` is given, of
    those whose status is in `on_bag`: free on their bags by default)."""
    points: dict[int, list] = {}
    for g in grasps:
        m = g.mushroom_id
        if m is None or (status is not None and (m >= len(status) or status[m] not in on_bag)):
            continue
        points.setdefault(m, []).append(g.X_WG.translation())
    return {m: np.array(p) for m, p in points.items()}


def HandSpeed(prediction, hand: str, window: float) -> float:
    """Mean speed [m/s] of a predicted hand over the first `window` seconds of its path (0
    without two valid samples in it)."""
    t = np.asarray(prediction.times, dtype=float)
    x = HandPath(prediction, hand)
    ok = np.all(np.isfinite(x), axis=1) & np.isfinite(t)
    t, x = t[ok], x[ok]
    if t.size < 2:
        return 0.0
    k = int(np.clip(np.searchsorted(t, t[0] + window, side="left"), 1, t.size - 1))
    return float(np.linalg.norm(x[k] - x[0]) / (t[k] - t[0]))


def OperatorIntent(obs: Observation, prediction, config) -> tuple[Intent, Optional[str]]:
    """Where the operator's hands are heading (EstimateIntent over the mushrooms on their bags,
    at their grasp points), the more confident hand; and that hand's joint name."""
    if prediction is None:
        return Intent(), None
    points = GraspPoints(obs.grasps)
    ids, targets = [], []
    for m in range(len(obs.status)):
        if obs.status[m] not in ON_ITS_BAG:  # a hand on a cap is at its target
            continue
        if m in points:
            targets.append(points[m].mean(axis=0))
        elif m < len(obs.caps):
            targets.append(obs.caps[m, :3])
        else:
            continue
        ids.append(m)
    best, hand = Intent(), None
    if not ids:
        return best, hand
    for h in HANDS:
        if h not in prediction.joint_names:
            continue
        if config.min_hand_speed > 0 and HandSpeed(prediction, h, config.velocity_window) < config.min_hand_speed:
            continue  # a hand at rest heads nowhere
        try:
            it = EstimateIntent(prediction.times, HandPath(prediction, h), np.array(targets), target_ids=ids,
                                config=config)  # fmt: skip
        except ValueError as e:  # a malformed prediction: no intent this tick
            _log.debug("intent: %s", e)
            continue
        if it.target_id is None:
            continue
        if best.target_id is None or it.probabilities[it.target_id] > best.probabilities[best.target_id]:
            best, hand = it, h
    return best, hand


# A mushroom that leaves the shelf frees the space of the grasps within this distance [m] (the
# hand and its straight approach and pull-out reach about 0.15 m from the stipe).
RESCAN_RADIUS_M = 0.2


def MarkUnplannable(st: PlannerState, m: int) -> None:
    """Gives `m` up for want of a clean grasp or free path in today's scene (see `Rescan`)."""
    st.failed = st.failed | {m}
    st.unplannable = st.unplannable | {m}


def Rescan(st: PlannerState, removed: frozenset, caps=None) -> None:
    """Records the mushrooms out of the scene. Where one more has left it, the space it took is
    free: the mushrooms given up as unplannable within `RESCAN_RADIUS_M` of it (by their caps
    [N, >=3], all of them when None) are tried again, and their cached IK results dropped (the
    plans found stay valid: free space only grew). A grasp's waypoints are blocked only near the
    mushroom, so one that left far away cannot have been in the way."""
    new = removed - st.removed
    if not new:
        return
    st.removed = st.removed | new
    if not st.unplannable:
        return
    retry = set(st.unplannable)
    if caps is not None:
        caps = np.asarray(caps, dtype=float)

        def near(a: int, b: int) -> bool:
            return a < len(caps) and b < len(caps) and np.linalg.norm(caps[a, :3] - caps[b, :3]) <= RESCAN_RADIUS_M

        retry = {m for m in retry if any(near(m, r) for r in new)}
    if retry:
        st.failed = st.failed - retry
        st.unplannable = st.unplannable - retry
        st.ik_cache = {k: v for k, v in st.ik_cache.items() if not (v is None and k[0] in retry)}


def Retry(st: PlannerState, t: float, max_attempts: int) -> None:
    """Takes back into the choice the mushrooms given up (blocked, a stand-off at the grasp, an
    empty grip) whose wait (`retry_at`) is over, unless they were tried `max_attempts` times; those
    given up as unplannable wait for the scene to change instead (`Rescan`)."""
    due = {m for m in st.failed - st.unplannable
           if st.retry_at.get(m, np.inf) <= t and st.attempts.get(m, 0) < max_attempts}  # fmt: skip
    if due:
        st.failed = st.failed - due


def OperatorTarget(st: PlannerState, intent_probability: float) -> Optional[int]:
    """The mushroom the operator is heading for: the intent's most likely target when it is
    confident enough and the hand is predicted to arrive there (a hand carried along by
    walking gives probabilities but no arrival)."""
    it = st.intent
    if it.target_id is None or it.expected_arrival_time is None:
        return None
    if it.probabilities.get(it.target_id, 0.0) < intent_probability:
        return None
    return it.target_id


class Strategy:
    """The interface, with the independent behaviour where a strategy does not change it.

    Attributes:
        name: the `planner.mode` it implements.
        meets_operator: phases end only at the meeting pose, a meeting time stretches the
            approach and the descend together, and the meeting time is refreshed every tick.
        partner_modes: task modes in which the operator's hand is a partner at the meeting
            point (kept `hand_allowance` away instead of `d_safe`).
        after_grip: the mode after a successful grip (DETACH pulls the stipe off).
        after_release: the mode after the gripper opened over the crate.
        reselect_on_retreat: a retreat from an approach may switch straight to a new target.
    """

    name = ""
    meets_operator = False
    partner_modes: frozenset = frozenset()
    after_grip = Mode.DETACH
    after_release = Mode.IDLE
    reselect_on_retreat = False

    def Choose(self, core, st: PlannerState, obs: Observation, q_cmd, *, reselect: bool = False) -> Optional[Choice]:
        """What to go for from IDLE (or, with `reselect`, straight from a retreat)."""
        raise NotImplementedError

    def GiveUp(self, core, st: PlannerState, obs: Observation) -> Optional[bool]:
        """In APPROACH or DESCEND: None to go on, else whether to keep the waypoints (True) as
        the target is given up."""
        return None

    def HoldsForOperator(self, core, st: PlannerState, obs: Observation) -> Optional[bool]:
        """In GRIP: None when the strategy does not hold the stipe for the operator; else
        whether to let go now."""
        return None

    def RefreshMeeting(self, core, st: PlannerState, obs: Observation, prediction) -> None:
        """Updates the meeting time from this tick's prediction (receding horizon)."""

    def IsMeeting(self, st: PlannerState) -> bool:
        """Whether the operator's hand is a partner now: a partner mode, and not the retreat
        from a target given up (the operator took it, or the grip failed), which backs away
        from a bystander at the full margins."""
        if st.mode == Mode.RETREAT and st.gave_up:
            return False
        return st.mode in self.partner_modes


class Independent(Strategy):
    name = "independent"
    reselect_on_retreat = True

    def Choose(self, core, st, obs, q_cmd, *, reselect=False):
        m = self.Nearest(core, st, obs)
        if m is None:
            return None
        plan, ms = core.waypoints.ForMushroom(m, obs.grasps, q_cmd, cache=st.ik_cache, removed=st.removed)
        st.diagnostics.task_ms += ms
        if plan is None:
            if not reselect:  # a retreat leaves it to the next IDLE to give the mushroom up
                MarkUnplannable(st, m)
            return None
        return m, plan, None

    def Nearest(self, core, st, obs) -> Optional[int]:
        """The nearest free mushroom the operator is not heading for."""
        s = core.settings
        status, caps, pred = obs.status, obs.caps, st.prediction
        hands = HandPaths(pred)
        base = core.model.p_WBase
        operator_target = OperatorTarget(st, s.intent_probability)
        best, best_score = None, np.inf
        for m in sorted({g.mushroom_id for g in obs.grasps if g.mushroom_id is not None}):
            if m >= len(status) or m >= len(caps) or status[m] != ON_BAG or m in st.failed:
                continue
            if m == operator_target:
                continue
            p = caps[m, :3]
            d_hand = np.min(np.linalg.norm(hands - p, axis=1)) if len(hands) else np.inf
            if d_hand < s.operator_claim_radius:
                continue
            if InKeepout(pred, p, s.operator_keepout):
                continue  # the operator's body works there: the arm could not get in
            score = np.linalg.norm(p - base) - 0.3 * min(d_hand, 0.8)
            if score < best_score:
                best, best_score = m, score
        return best

    def GiveUp(self, core, st, obs):
        target = st.target
        if obs.status[target] != ON_BAG or self.Claimed(core, st, target, obs.caps):
            return False  # the operator has it
        return None

    def Claimed(self, core, st, target: int, caps) -> bool:
        """The operator is heading for `target` (intent, with `claim_by_intent`), a predicted
        hand comes within the claim radius of it (the floor), or the operator's predicted body
        comes within `operator_keepout` of it (the arm could not get in)."""
        s = core.settings
        pred = st.prediction
        if s.claim_by_intent and OperatorTarget(st, s.intent_probability) == target:
            return True
        if target >= len(caps) or pred is None:
            return False
        p = caps[target, :3]
        hands = HandPaths(pred)
        if len(hands) and np.min(np.linalg.norm(hands - p, axis=1)) < s.operator_claim_radius:
            return True
        return InKeepout(pred, p, s.operator_keepout)


class CoPicking(Strategy):
    name = "co_picking"
    meets_operator = True
    partner_modes = frozenset({Mode.APPROACH, Mode.DESCEND, Mode.GRIP, Mode.RELEASE, Mode.RETREAT})
    after_release = Mode.RETREAT

    def Choose(self, core, st, obs, q_cmd, *, reselect=False):
        """(mushroom, plan, meeting time) for the operator's target, or None."""
        pred = st.prediction
        if pred is None:
            return None
        s = core.settings
        grasps, status = obs.grasps, obs.status

        def reached(m) -> bool:
            """Whether a predicted hand gets within the reach radius of m (sets the hand)."""
            points = [g.X_WG.translation() for g in grasps if g.mushroom_id == m]
            # Free, or the operator's hand already on its cap (the robot holds the stipe then).
            if m is None or m >= len(status) or status[m] not in ON_ITS_BAG or m in st.failed or not points:
                return False
            if obs.time < st.retry_at.get(m, -np.inf):
                return False
            centre = np.mean(points, axis=0)
            closest = {h: float(np.nanmin(np.linalg.norm(HandPath(pred, h) - centre, axis=1)))
                       for h in HANDS if h in pred.joint_names}  # fmt: skip
            if not closest:
                return False
            st.intent_hand = min(closest, key=closest.get)
            return closest[st.intent_hand] <= s.co_picking_reach_radius

        # The intent's confident target when a predicted hand passes within the reach radius of
        # it (`reached`; a path extrapolated past its end arrives nowhere, but passes it), unless
        # the arrival is far off (a hand carried along by walking); else a predicted hand that
        # comes to rest at a mushroom within the horizon.
        it = st.intent
        m = it.target_id if it.probabilities.get(it.target_id, 0.0) >= s.intent_probability else None
        if m is not None and it.expected_arrival_time is not None and it.expected_arrival_time - obs.time > s.co_picking_lead_s:
            m = None
        if not reached(m):
            m = self.PredictedGrip(core, pred, grasps, status)
            if not reached(m):
                return None
        meeting = self.Arrival(core, st, pred, m, grasps)
        t_meet = pred.times[-1] if meeting is None else meeting
        # Away from the operator's arm: the elbow at the meeting (the hand itself sits on the
        # stipe, about equally far from every side).
        elbow = st.intent_hand.replace("hand", "elbow")
        arm = pred.joint_at(elbow if elbow in pred.joint_names else st.intent_hand, t_meet)
        # The pre-grasp and the grasp must leave the operator's predicted body d_safe and hand
        # and forearm the allowance, at the meeting time.
        a, b, r = core.view.body.segments(pred.all_at(t_meet))
        r = r + core.view.MarginOffsets(len(r), True, s.d_safe, s.hand_allowance)
        model = core.model

        def clear_of_operator(plan: TargetPlan) -> bool:
            for q in (plan.q_pre, plan.descend[-1]):
                model.kinematics.SetArmPositions(model.plant_context, q)
                p_WS, _ = model.kinematics.Calc(model.plant_context)
                if SphereCapsuleDistances(p_WS, model.spheres.radius, a, b, r)[0].min() < s.d_safe:
                    return False
            return True

        tp, ms = core.waypoints.ForMushroom(m, grasps, q_cmd, cache=st.ik_cache, removed=st.removed,
                                            away_from=arm, accept=clear_of_operator)  # fmt: skip
        st.diagnostics.task_ms += ms
        if tp is None:  # not with the operator where it is now: later, maybe
            st.retry_at = {**st.retry_at, m: obs.time + s.co_picking_retry_s}
            return None
        return m, tp, meeting

    @staticmethod
    def PredictedGrip(core, pred, grasps, status) -> Optional[int]:
        """The mushroom of the earliest predicted reach that comes to rest at a mushroom on its
        bag, or None."""
        best = (np.inf, None)
        points = GraspPoints(grasps, status, ON_ITS_BAG)
        for h in HANDS:
            if h not in pred.joint_names:
                continue
            path = HandPath(pred, h)
            for m, p in points.items():
                t = ReachArrival(pred.times, path, p.mean(axis=0), radius=core.settings.co_picking_reach_radius)
                if t is not None and t < best[0]:
                    best = (t, m)
        return best[1]

    @staticmethod
    def Arrival(core, st, pred, m: int, grasps) -> Optional[float]:
        """When the intent hand's predicted reach arrives at mushroom m (at rest near its
        grasp points), else the intent's expected arrival time."""
        points = [g.X_WG.translation() for g in grasps if g.mushroom_id == m]
        if points and st.intent_hand in pred.joint_names:
            t = ReachArrival(pred.times, HandPath(pred, st.intent_hand), np.mean(points, axis=0),
                             radius=core.settings.co_picking_reach_radius)  # fmt: skip
            if t is not None:
                return t
        return st.intent.expected_arrival_time

    def GiveUp(self, core, st, obs):
        if obs.status[st.target] not in ON_ITS_BAG:
            return True  # the operator was quicker: back out the way it came
        return None

    def HoldsForOperator(self, core, st, obs):
        # Hold the stipe while the operator twists the cap off (it is off its bag then); then
        # let go.
        detached = obs.status[st.target] not in ON_ITS_BAG
        return bool(detached or obs.time - st.mode_start >= core.settings.co_grip_timeout_s)

    def RefreshMeeting(self, core, st, obs, prediction):
        if st.intent.target_id == st.target and prediction is not None:
            t = self.Arrival(core, st, prediction, st.target, obs.grasps)
            if t is not None:
                st.meeting_time = t


class Handover(Strategy):
    name = "handover"
    meets_operator = True
    partner_modes = frozenset({Mode.APPROACH, Mode.DESCEND, Mode.GRIP})
    after_grip = Mode.CARRY

    def Choose(self, core, st, obs, q_cmd, *, reselect=False):
        """(held mushroom, plan, rest time) when the operator holds a picked mushroom and a
        predicted hand comes to rest within reach, moved toward the robot or held out from the
        shoulder (`HANDOVER_HELD_OUT_M`: a hand already at rest offers too), or None.

        The grasp frame is `handover_standoff` in front of the resting hand, toward the robot's
        base, with its approach axis pointing at the hand (any roll about it).
        """
        s = core.settings
        pred = st.prediction
        held = [m for m in range(len(obs.status)) if obs.status[m] == TAKEN]
        if not held or pred is None:
            return None
        base = core.model.p_WBase
        best = None
        for h in HANDS:
            if h not in pred.joint_names:
                continue
            x = HandPath(pred, h)
            t_rest, p = HandRest(pred.times, x, tolerance=s.handover_rest_tolerance)
            if t_rest is None:
                continue
            x0 = x[np.all(np.isfinite(x), axis=1)][0]
            offered = np.linalg.norm(x0 - base) - np.linalg.norm(p - base)  # moved toward the robot
            held_out = 0.0  # the hand at rest held out from its shoulder [m] (0 where not seen)
            if SHOULDER_OF[h] in pred.joint_names:
                k = int(np.argmin(np.abs(np.asarray(pred.times) - t_rest)))
                shoulder = pred.joints[k, pred.joint_names.index(SHOULDER_OF[h])]
                held_out = float(np.nan_to_num(np.linalg.norm((p - shoulder)[:2])))
            if np.linalg.norm(p - base) > 0.8 or (offered < 0.05 and held_out < HANDOVER_HELD_OUT_M):
                continue
            if best is None or max(offered, held_out) > best[2]:
                best = (t_rest, p, max(offered, held_out))
        if best is None:
            return None
        t_rest, p, _ = best
        u = base - p
        u[2] = 0.0
        if np.linalg.norm(u) < 1e-6:
            return None
        u /= np.linalg.norm(u)
        X_WG = RigidTransform(RotationMatrix.MakeFromOneVector(-u, 2), p + s.handover_standoff * u)
        # A coarse solve (approach axis within about 70 degrees) seeds the exact one: a sideways
        # approach is far from the seeds' downward-pointing gripper.
        q_coarse, ok = core.model.SolveIK(X_WG, q_cmd, free_yaw=True, angle_tolerance=1.2)
        seeds = [q_cmd, core.q_home] + ([q_coarse] if ok else [])
        tp = core.waypoints.Grasp(X_WG, 0.08, seeds, removed=st.removed, free_yaw=True, with_lift=False)
        if tp is None:
            return None
        return held[0], tp, t_rest

    def GiveUp(self, core, st, obs):
        if obs.status[st.target] != TAKEN or not self.HandStillThere(core, st):
            return False  # the hand went elsewhere
        return None

    def RefreshMeeting(self, core, st, obs, prediction):
        rest = self.HandRestNear(core, st, prediction)
        if rest is not None:
            st.meeting_time = rest

    @staticmethod
    def HandRestNear(core, st, pred) -> Optional[float]:
        """The predicted rest time of the hand that rests near the planned meeting point, or None."""
        if st.target_plan is None or pred is None:
            return None
        s = core.settings
        X = st.target_plan.X_WG
        meet = X.translation() + s.handover_standoff * X.rotation().col(2)  # the hand
        for h in HANDS:
            if h in pred.joint_names:
                t_rest, p = HandRest(pred.times, HandPath(pred, h), tolerance=s.handover_rest_tolerance)
                if p is not None and np.linalg.norm(p - meet) < 0.08:
                    return t_rest
        return None

    def HandStillThere(self, core, st) -> bool:
        pred = st.prediction
        return pred is None or self.HandRestNear(core, st, pred) is not None


STRATEGIES = {cls.name: cls for cls in (Independent, CoPicking, Handover)}
assert tuple(STRATEGIES) == PLANNER_MODES


def MakeStrategy(mode: str) -> Strategy:
    """The strategy registered for `planner.mode`."""
    if mode not in STRATEGIES:
        raise ValueError(f"planner.mode: unknown {mode!r}; one of {PLANNER_MODES}")
    return STRATEGIES[mode]()


