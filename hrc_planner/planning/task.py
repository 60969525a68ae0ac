"""The task state machine: IDLE -> APPROACH -> DESCEND -> GRIP -> DETACH -> CARRY -> RELEASE.

APPROACH goes to the pre-grasp, DESCEND straight in along the grasp's approach axis, GRIP
closes with the force setpoint, DETACH pulls out along the stipe, CARRY goes to the crate,
RELEASE opens; the phase after it leaves the crate straight up the way LOWER came down (a
leg of its own, finished even where the phase changes during it). The carry goes on down to
the release pose without a stop over the crate where the one spline through both is free and
quicker (`LoweredCarry`); else LOWER goes down from the carry's end. RETREAT backs out to the
pre-grasp and to the hub over the crate when a target is given up (the operator claims it,
the gripper missed, the plan stalls); IDLE without a target waits at the hub, on the robot's
side of the workcell, away from the operator's reach. The collaboration strategy
(planning/strategies.py) picks the target and decides the mode-specific transitions.

`StepTask` changes the `PlannerState` it is given (the tick's own copy) and nothing else.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from hrc_planner.planning.timing import JoinedReference, TimedTrajectory
from hrc_planner.planning.types import Mode, MushroomStatus, Observation, PlannerState

OPEN = (0.0, 0.08, 0.0)  # gripper command: open wide, no force
LOWER_TIMEOUT_S = 3.0  # a lowering held short this long lets go where it is [s]
CLOSED_FINGER = 0.006  # each finger's position closed on a stipe, for the carry path's checks [m]
LOWER_GAIN_S = 0.05  # a carry goes on into the crate without its stop where that is this much quicker [s]
PARK_TOLERANCE_S = 0.5  # IDLE waits where it is when the hub is this close (travel time) [s]
# Tick times are sums of the tick period: a timed phase ends on the tick its time is up, not one
# later for rounding (0.7 - 0.4 is 0.29999999999999993 in floating point).
TIME_TOLERANCE_S = 1e-6
# The straight approach starts only with the commanded arm this near its reference [rad]
# (0.003-0.015 at the approach's end on `default` seed 0): a plan 0.14 rad behind its reference
# there (seed 13) that went on into the joined straight line cut the corner from where it was,
# the hand across a neighbour's cap (167 N) to the stipe.
PRE_GRASP_TOLERANCE_RAD = 0.05
# Phases that move through free space: their reference is a planned path.
_MOVING = (Mode.APPROACH, Mode.CARRY, Mode.RETREAT)
# Phases with the jaws at a stipe still on its bag.
_AT_GRASP = (Mode.DESCEND, Mode.GRIP, Mode.DETACH)
# The phases that may follow a release in the crate, which start with the exit leg.
_AFTER_RELEASE = (Mode.APPROACH, Mode.RETREAT, Mode.IDLE)
# Free-space phases, whose paths the path layer plans (and plans again after a static stop).
_FREE_SPACE = (Mode.APPROACH, Mode.CARRY, Mode.RETREAT, Mode.IDLE)
# Phases without a reference of their own: the arm holds where the last phase left it.
_HOLDS_STILL = (Mode.GRIP, Mode.RELEASE)
# A reference that starts this far from the commanded arm [rad] was not planned from there.
REROUTE_FROM_RAD = 0.01


def PlanOpening(tp) -> float:
    """The jaws' opening around the stipe of a target plan, at most the gripper's widest [m]
    (the widest without a plan)."""
    return OPEN[1] if tp is None else float(min(tp.opening, OPEN[1]))


def ReleaseOpening(st: PlannerState) -> float:
    """How wide the jaws open to let the target go [m]: as wide as they came in around its stipe
    (the target plan's opening), which frees it, and no wider (jaws opened wide in a crate
    reach over the mushrooms already there, and need a free spot twice the size). They stay at
    that width out of the crate and until the next approach pre-sets its own."""
    return PlanOpening(st.target_plan)


def Released(st: PlannerState) -> tuple:
    """The gripper command that lets the target go (`ReleaseOpening`, no force)."""
    return (0.0, ReleaseOpening(st), 0.0)


def Unforced(st: PlannerState) -> tuple:
    """The gripper command open at its present width, no force (between picks)."""
    return (0.0, max(float(st.gripper[1]), 0.0) if st.gripper[0] < 0.5 else OPEN[1], 0.0)


def SetMode(st: PlannerState, mode: Mode, t: float) -> None:
    """Enters `mode`; its reference is built from the commanded state by `PhaseReference`."""
    st.mode, st.mode_start, st.reference, st.tau = mode, t, None, 0.0
    st.last_progress = t
    if mode != Mode.RETREAT:
        st.gave_up = False  # `GiveUp` sets it for the retreat it starts


def LoweredCarry(core, st: PlannerState, obs: Observation, waypoints: np.ndarray,
                 reference: TimedTrajectory) -> Optional[TimedTrajectory]:
    """The carry (`reference`, its path `waypoints` [M, n] to the drop pose) on down to the
    release pose (`ReleasePose` from the path's end) without the stop over the crate, where
    that is quicker than the carry and LOWER's straight line down after it: the natural spline
    through the path and the release pose, with the drop pose left out (the corner cut) or
    kept, when it is free of the static scene with the carried mushroom on the hand (no
    margin; the way down as `ReleasePose` checks it) and of the mushrooms in the crate. Both are timed with the carry's hand
    acceleration limit: a turn from across to down at the corner must slow down anyway, and a
    spline that swings wide can take longer than the stop. Sets `st.exit_via` and
    `st.lower_to` for the quicker one (CARRY ends at the release pose); None: the carry ends
    over the crate and LOWER goes down from there (also where the way down must go over its spot
    first, clear of the mushrooms in the crate: planning/release.py)."""
    release = core.ReleasePose(st, obs, waypoints[-1])
    if release is None or len(release[2]):
        return None
    wp, static, limit = core.waypoints, core.model.static, core.CarryAcceleration(st.target)
    best = reference.duration + wp.HeldReference(np.stack([waypoints[-1], release[1]]), limit).duration
    held = wp.CarriedShape(st.held_spheres, 0.0) if st.held_spheres else None
    chosen = None
    with static.Ignoring(wp.Bodies([*st.removed, st.target])), static.Holding(held):
        for joined in (np.vstack([waypoints[:-1], release[1]]), np.vstack([waypoints, release[1]])):
            if (static.SplineFree(joined, CLOSED_FINGER) and core.ClearOfPile(st, obs, joined)
                    and (timed := wp.HeldReference(joined, limit)).duration < best - LOWER_GAIN_S):  # fmt: skip
                best, chosen = timed.duration, timed
    if chosen is not None:
        st.exit_via, st.lower_to, st.lower_via = release
    return chosen


def _GoingDown(core, q: np.ndarray, q_over: np.ndarray) -> bool:
    """Whether the grasp frame at q is over the crate and a centimetre below q_over's height."""
    lo, hi = core.crate_box
    p = core.model.X_WG(q).translation()
    return bool(np.all(p[:2] >= lo[:2]) and np.all(p[:2] <= hi[:2]) and p[2] < core.waypoints.Height(q_over) - 0.01)


def PhaseReference(core, st: PlannerState, q_cmd: np.ndarray, obs: Optional[Observation] = None) -> Optional[TimedTrajectory]:
    """The reference of the current phase, from the commanded configuration: a collision-free
    path (planning/paths.py) in free space, the IK's straight lines at the grasp. None when the
    phase holds still (GRIP, RELEASE, IDLE by the hub) or when no free path was found. With
    `obs` (the tick's observation) a carry goes on down into the crate (`LoweredCarry`)."""
    tp, wp = st.target_plan, core.waypoints
    # Between picks the arm waits at its hub over the crate, out of the operator's way.
    park = wp.q_hub
    open_fingers = 0.5 * min(st.gripper[1], 0.08)
    if st.exit_via is not None and st.mode in _AFTER_RELEASE:
        # Out of the crate the way it came in, straight up, as a leg of its own that ends at
        # rest: a spline through it and the path beyond would swing sideways through the
        # mushrooms lying there, which no check sees (`StepTask` plans on from its end).
        st.leg = wp.Reference(np.vstack([q_cmd, st.exit_via]))
        return st.leg

    def path(q_goal, **kwargs) -> Optional[np.ndarray]:
        return wp.Path(q_cmd, q_goal, removed=st.removed, stats=st.diagnostics, **kwargs)

    if st.mode == Mode.APPROACH and tp is not None:
        # The jaws widen to the grasp's opening on the way (StepTask): checked at the wider.
        waypoints = path(tp.q_pre, fingers=max(open_fingers, 0.5 * PlanOpening(tp)), via=tp.stages_in)
        return None if waypoints is None else wp.Reference(waypoints)
    if st.mode == Mode.DESCEND and tp is not None:
        return wp.DescendReference(np.vstack([q_cmd, tp.descend[1:]]))
    if st.mode == Mode.DETACH and tp is not None:
        # Straight along the stipe while it breaks away, slowly, as a leg of its own; then up and
        # out. One spline through both bent the first stretch back along the approach axis
        # (`default` seed 17: 16 mm back, 12 mm toward the bag, the stipe dragged 10 mm along the
        # pads to their ends, and worked out of them in the carry).
        if st.pulled:
            return wp.Reference(np.vstack([q_cmd, tp.lift[2:]]))
        if len(tp.lift) > 2:
            st.leg = wp.PullOutReference(np.vstack([q_cmd, tp.lift[1]]))
            return st.leg
        return wp.PullOutReference(np.vstack([q_cmd, tp.lift[1:]]))
    if st.mode == Mode.CARRY:
        # Nothing lowered yet (a carry planned again drops what an earlier plan of it chose).
        st.exit_via, st.lower_to, st.lower_via = None, None, ()
        # To the drop pose with the wrist turned the way it is (the jaws and the crate are symmetric).
        waypoints = path(wp.DropFrom(q_cmd), fingers=CLOSED_FINGER, held=st.target, via=() if tp is None else tp.stages_out,
                         held_spheres=st.held_spheres)  # fmt: skip
        if waypoints is None:
            return None
        reference = wp.HeldReference(waypoints, core.CarryAcceleration(st.target))
        lowered = None if obs is None else LoweredCarry(core, st, obs, waypoints, reference)
        return reference if lowered is None else lowered
    if st.mode == Mode.LOWER and st.lower_to is not None:
        # At free-space speed, straight down (a re-timing on the way down too), or over the spot
        # first where the straight line passes over the pile (until the hand is on its way down
        # from there): the way down was checked against the crate and the pile, and the
        # mushroom is still in the hand (TOPP-RA brings it to rest at the release height).
        via = [q for q in st.lower_via if wp.Height(q_cmd) > wp.Height(q) - 0.01]
        return wp.HeldReference(np.vstack([q_cmd, *via, st.lower_to]), core.CarryAcceleration(st.target))
    if st.mode == Mode.IDLE and wp.TravelTime(q_cmd, park) <= PARK_TOLERANCE_S:
        return None  # near the hub already (out of the crate after a release): wait there
    if st.mode in (Mode.RETREAT, Mode.IDLE):
        out = [q_cmd]
        if tp is not None and st.mode == Mode.RETREAT:
            # Out the way it came in: back along the pull-out and the approach.
            if np.linalg.norm(q_cmd - tp.descend[-1]) < 0.05:
                out = [q_cmd, *tp.descend[::-1][1:]]
            elif len(tp.lift) > 1 and np.linalg.norm(q_cmd - tp.lift[-1]) < 0.05:
                out = [q_cmd, *tp.lift[::-1][1:], *tp.descend[::-1][1:]]
        rest = wp.Path(out[-1], park, fingers=open_fingers, removed=st.removed, stats=st.diagnostics)
        if rest is None:
            return None
        return wp.Reference(np.vstack([*out[:-1], rest]))
    return None


def Reroute(st: PlannerState, q_cmd: np.ndarray) -> None:
    """After a command refused for the static scene in a free-space phase: the phase's path is
    planned again from where the arm is (by the next task step).

    The QP keeps to the planned path only through its reference: an arm pushed off it (an
    operator predicted in its way) heads back in a straight joint-space line, which the gate
    refuses where it crosses the scene, every tick the same, until the stall timeout gives the
    target up (`default` seed 0: 0.55 rad off the pre-grasp, the way back through the target's
    cap). A reference already planned from here is kept: not the way back is blocked then."""
    if st.evading or st.reference is None or st.mode not in _FREE_SPACE:
        return
    if st.tau > 1e-9 or np.linalg.norm(st.reference.value(0.0) - q_cmd) > REROUTE_FROM_RAD:
        st.reference, st.tau, st.lag_since = None, 0.0, None


def GiveUp(st: PlannerState, t: float, s, target: Optional[int], failed: bool, keep_plan: bool = False) -> None:
    """Gives the target up and backs out (RETREAT); `s` the PlannerConfig."""
    # From APPROACH the arm is clear of the bags: it may head for another target at once.
    st.reselect = st.mode == Mode.APPROACH
    if st.mode in (Mode.GRIP, Mode.DETACH):
        # The pads are on a stipe still on its bag: open before the arm moves, then back
        # out along the pull-out and the approach (the target plan is kept for that).
        st.open_until = t + s.release_time_s
        keep_plan = True
    if failed and target is not None:
        st.failed = st.failed | {target}
        st.attempts = {**st.attempts, target: st.attempts.get(target, 0) + 1}
        st.retry_at = {**st.retry_at, target: t + s.retry_after_s}
    st.target, st.held_spheres = None, None
    if not keep_plan:
        st.target_plan = None
    st.meeting_time = None
    st.gripper = OPEN
    st.gave_up = True
    SetMode(st, Mode.RETREAT, t)


def StepEvading(core, st: PlannerState, t: float, was_evading: bool) -> None:
    """The task while the arm evades the operator: paused, but for a stand-off at the grasp.

    With the jaws at a stipe still on its bag (DESCEND, GRIP, DETACH) the arm cannot move aside
    (the plan keeps to its straight line) and brakes where it is; an operator who stays that
    close, waiting for the arm to leave, would wait for ever. An evasion there longer than
    `stall_timeout_s` gives the target up: the jaws open, and the arm backs out once the operator
    lets it. A held mushroom (CARRY, LOWER) is never let go for it."""
    if not was_evading:
        st.evade_since = t
    if st.mode in _AT_GRASP and st.target is not None and t - st.evade_since > core.settings.stall_timeout_s:
        GiveUp(st, t, core.settings, st.target, failed=True)


def StepTask(core, st: PlannerState, obs: Observation, q_cmd: np.ndarray) -> None:
    """Picks the target and moves between phases (module docstring)."""
    s, strategy = core.settings, core.strategy
    t, status = obs.time, obs.status
    target = st.target
    tp = st.target_plan if target is not None else None
    done = st.reference is not None and st.tau >= st.reference.duration - 1e-6
    # Ends before the next tick: where the next phase starts from rest at this one's end (free
    # space, the grasp's approach, the pull-out's legs), it is joined on at once, not a tick
    # later (`JoinedReference`; 0.05 s on average at each of these ends, measured on `default`).
    # Meeting modes wait for the meeting pose.
    ending = done or (
        st.reference is not None and not strategy.meets_operator
        and st.reference.duration - st.tau <= 1.0 / s.rate_hz + TIME_TOLERANCE_S
    )  # fmt: skip
    join = None  # (reference, tau): the rest the next phase's reference is joined to

    def hand_over():
        nonlocal join
        if not done:
            join = (st.reference, st.tau)

    # The commanded arm is at the reference's end (not held short by a constraint). Independent
    # mode starts the next phase from wherever the reference's end left the arm (the next
    # reference starts from there); meeting modes must be at the meeting pose.
    at_end = done and (
        not strategy.meets_operator or np.linalg.norm(q_cmd - st.reference.value(st.reference.duration)) < 0.01
    )
    error = np.linalg.norm(obs.q - q_cmd)
    if ending and st.leg is not None and st.reference is st.leg:
        # A phase's first leg done (`PhaseReference`): the pull-out along the stipe, up and out
        # from there; or out of the crate, whichever of the phases after a release started the
        # leg (one entered during it finishes it first), the phase's own reference from here.
        if st.mode == Mode.DETACH:
            st.pulled = True
        else:
            st.exit_via = None
        hand_over()
        st.leg, st.reference, done, ending, at_end = None, None, False, False, False
    stalled = (st.reference is not None or st.mode in _MOVING) and t - st.last_progress > s.stall_timeout_s

    def give_up(failed: bool, keep_plan: bool = False):
        GiveUp(st, t, s, target, failed, keep_plan)

    def start(choice):
        m, plan, meeting = choice
        st.target, st.target_plan, st.meeting_time = m, plan, meeting
        st.reselect = False
        # The jaws are pre-set for the grasp on the way, not here: by the crate they would close
        # on the mushroom just let go.
        st.gripper = Unforced(st)
        SetMode(st, Mode.APPROACH, t)

    if st.mode == Mode.APPROACH and tp is not None and st.reference is not None and st.tau >= 0.5 * st.reference.duration:
        st.gripper = (0.0, PlanOpening(tp), 0.0)  # pre-configured before the arm arrives
    keep_plan = None
    if st.mode in (Mode.APPROACH, Mode.DESCEND):
        keep_plan = strategy.GiveUp(core, st, obs)
    if st.mode == Mode.IDLE:
        st.gripper = Unforced(st)
        st.target_plan, st.meeting_time = None, None
        if s.enabled:  # else the operator works alone
            choice = strategy.Choose(core, st, obs, q_cmd)
            if choice is not None:
                start(choice)
    elif keep_plan is not None:
        give_up(failed=False, keep_plan=keep_plan)  # the operator has it, or the hand left
    elif st.mode in (Mode.APPROACH, Mode.DESCEND, Mode.DETACH) and stalled:
        give_up(failed=True)  # blocked
    elif (st.mode == Mode.APPROACH and tp is not None and (at_end or (ending and not done)) and error < 0.01
          and np.linalg.norm(q_cmd - st.reference.value(st.tau)) < PRE_GRASP_TOLERANCE_RAD):  # fmt: skip
        hand_over()
        SetMode(st, Mode.DESCEND, t)
    elif st.mode == Mode.DESCEND and (at_end or (ending and not done)) and error < 0.004:
        # The jaws start closing for the last stretch (under a tick, slow, along the stipe's
        # normal): at the Franka Hand's 0.05 m/s the pads, 6 mm off the stipe, meet it after the
        # arm has stopped, and the squeeze builds within `grip_time_s` of this tick as before.
        force = core.grip_forces[target] if core.grip_forces is not None else s.grip_force_n
        st.gripper = (1.0, tp.opening, force)
        hand_over()
        SetMode(st, Mode.GRIP, t)
    elif st.mode == Mode.GRIP and (let_go := strategy.HoldsForOperator(core, st, obs)) is not None:
        if let_go:
            st.gripper = Released(st)
            SetMode(st, Mode.RELEASE, t)
    elif st.mode == Mode.GRIP and t - st.mode_start >= s.grip_time_s - TIME_TOLERANCE_S:
        if obs.fingers.sum() < 0.002:  # closed on nothing
            give_up(failed=True)
        else:
            if strategy.after_grip == Mode.DETACH:
                st.detach_request = target
            st.pulled, st.leg = False, None
            SetMode(st, strategy.after_grip, t)
    elif st.mode == Mode.DETACH and ending and status[target] == MushroomStatus.HELD_BY_ROBOT:
        st.held_spheres = core.HeldSpheres(obs, target, None if tp is None else tp.X_WG)
        hand_over()
        SetMode(st, Mode.CARRY, t)
    elif st.mode == Mode.DETACH and done:  # pulled out to the end without the stipe breaking away
        give_up(failed=True)  # let go
    elif st.mode == Mode.CARRY and st.lower_to is not None and st.reference is not None:
        if done or _GoingDown(core, q_cmd, st.exit_via):
            # On the way down into the crate (`LoweredCarry`): LOWER from here, along the same
            # reference (no stop), kept to its line, and released at its end as ever.
            st.mode, st.mode_start = Mode.LOWER, t
    elif st.mode == Mode.CARRY and ending and error < 0.02:
        release = core.ReleasePose(st, obs, q_cmd if done else st.reference.value(st.reference.duration))
        if release is not None:
            # Over the crate, down, and after the release straight up again the same way.
            st.exit_via, st.lower_to, st.lower_via = release
            hand_over()
            SetMode(st, Mode.LOWER, t)
        elif done:  # already low enough (or no crate known): let go here, at rest
            st.gripper = Released(st)
            SetMode(st, Mode.RELEASE, t)
    elif st.mode == Mode.LOWER and (
        (done and error < 0.01 and np.linalg.norm(q_cmd - st.lower_to) < 0.01) or t - st.mode_start > LOWER_TIMEOUT_S
    ):  # at the release pose (or held short of it too long: let go where it is)
        st.gripper = Released(st)
        SetMode(st, Mode.RELEASE, t)
    elif st.mode == Mode.RELEASE and t - st.mode_start >= s.release_time_s - TIME_TOLERANCE_S:
        st.target, st.meeting_time, st.held_spheres = None, None, None
        if strategy.after_release == Mode.IDLE:
            st.target_plan = None
        SetMode(st, strategy.after_release, t)  # RETREAT backs out along the approach, then home
    elif st.mode == Mode.RETREAT and done:
        st.target_plan = None
        SetMode(st, Mode.IDLE, t)
    elif st.mode == Mode.RETREAT and st.reselect and strategy.reselect_on_retreat:
        choice = strategy.Choose(core, st, obs, q_cmd, reselect=True)
        if choice is not None:
            start(choice)
    if (st.mode in (Mode.DETACH, Mode.CARRY, Mode.LOWER) and target is not None and core.carry_forces is not None
            and target < len(status) and status[target] == MushroomStatus.HELD_BY_ROBOT and st.gripper[0] > 0.5):  # fmt: skip
        # Off its bag: squeeze only as hard as the carry needs. Kept at the pull-off's grip,
        # the pad pressure on a held stipe keeps rising while it swings in the hand.
        close, opening, force = st.gripper
        st.gripper = (close, opening, min(force, core.carry_forces[target]))
    if st.mode not in (Mode.DETACH, Mode.CARRY) or strategy.after_grip != Mode.DETACH:
        st.detach_request = None
    if strategy.meets_operator and st.mode in (Mode.APPROACH, Mode.DESCEND):
        strategy.RefreshMeeting(core, st, obs, st.prediction)
    if st.reference is None and t >= st.open_until:
        st.tau = 0.0
        if join is not None:
            # From the end of the last reference, after its rest (`JoinedReference`).
            first, tau = join
            reference = PhaseReference(core, st, first.value(first.duration), obs)
            if reference is not None:
                st.reference = JoinedReference(first, tau, reference)
                if st.leg is not None and st.leg is reference:
                    st.leg = st.reference
            else:
                # The phase holds still (the grip: the arm's last stretch before it closes on
                # the stipe), or no way on was found from there: to the old one's end, and in the
                # latter case (a leg) planned again from where it ends.
                st.reference, st.tau = first, tau
                st.leg = None if st.mode in _HOLDS_STILL else first
        else:
            st.reference = PhaseReference(core, st, q_cmd, obs)
        if st.reference is not None:
            st.last_progress = t
        elif st.mode == Mode.APPROACH:
            give_up(failed=True)  # no free path to the pre-grasp: another target
            st.reference = PhaseReference(core, st, q_cmd)
        # Else (CARRY, RETREAT without a free path) the arm holds and plans again next tick,
        # until the stall timeout gives the target up.
