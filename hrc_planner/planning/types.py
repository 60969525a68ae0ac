"""The planning stage's values: the operator's intent, the robot's plan, and the planner core's
observation, state and diagnostics (plain dataclasses, no Diagram)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial

from hrc_planner.planning.safety import SafetyDecision
from hrc_planner.planning.timing import JoinedReference, TimedTrajectory
from hrc_planner.skeleton.frame import PredictedMotion, SkeletonFrame


@dataclass
class Intent:
    """Where the operator's hand is heading.

    Attributes:
        probabilities: mushroom id -> probability that the hand is heading to it.
        expected_arrival_time: absolute time the hand is expected at the most likely target
            [s], or None when it is not approaching any.
        target_id: the most likely target, or None.
    """

    probabilities: dict[int, float] = field(default_factory=dict)
    expected_arrival_time: Optional[float] = None
    target_id: Optional[int] = None


@dataclass
class Plan:
    """The planner's current plan.

    Attributes:
        times: knot times [K+1] (absolute, s).
        q: arm joint knots [K+1, n] (rad); the commanded trajectory interpolates them.
        v0: commanded joint velocity at times[0] [n].
        target_id: the mushroom being worked on, or None.
        mode: the planner's task mode name (e.g. "APPROACH", "HOLD").
        status: "ok", or why the planner fell back (e.g. "separation_violated").
        meeting_time: planned time the gripper reaches the grasp [s], or None.
        solve_ms: wall time of this tick's solve.
        ee_path: [K+1, 3] planned gripper-frame positions in world (for Meshcat).
    """

    times: np.ndarray
    q: np.ndarray
    v0: np.ndarray
    target_id: Optional[int] = None
    mode: str = "IDLE"
    status: str = "ok"
    meeting_time: Optional[float] = None
    solve_ms: float = 0.0
    ee_path: Optional[np.ndarray] = None


class MushroomStatus(enum.IntEnum):
    """Where a mushroom is (the `mushroom_status` values the planner reads).

    ON_BAG: on its bag, free; GRIPPED_BY_OPERATOR: on its bag, the operator's hand on its cap
    (from the operator's grip until it comes off); TAKEN_BY_OPERATOR: off its bag, in the
    operator's hand; IN_OPERATOR_CRATE: placed by the operator in its crate; HELD_BY_ROBOT: off
    its bag, in the jaws; IN_CRATE: in the robot's crate; LOST: dropped elsewhere.
    """

    ON_BAG = 0
    TAKEN_BY_OPERATOR = 1
    HELD_BY_ROBOT = 2
    IN_CRATE = 3
    LOST = 4
    GRIPPED_BY_OPERATOR = 5
    IN_OPERATOR_CRATE = 6


# Still on their bags (in the scene and the grasp detector's view), gripped or not.
ON_ITS_BAG = (MushroomStatus.ON_BAG, MushroomStatus.GRIPPED_BY_OPERATOR)


class Mode(enum.Enum):
    """The planner's task modes (HOLD is reported in `Plan.mode` while braking; the task mode
    is kept). IDLE -> APPROACH -> DESCEND -> GRIP -> DETACH -> CARRY -> LOWER -> RELEASE."""

    IDLE = 0
    APPROACH = 1
    DESCEND = 2
    GRIP = 3
    DETACH = 4
    CARRY = 5
    RELEASE = 6
    RETREAT = 7
    HOLD = 8
    LOWER = 9  # into the crate, down to just above its floor or the mushrooms already there


@dataclass
class TargetPlan:
    """Joint-space waypoints for one grasp, found by IK once.

    Attributes:
        q_pre: [n] the pre-grasp configuration.
        descend: [M, n] pre-grasp -> grasp, straight along the grasp's approach axis.
        lift: [L, n] grasp -> pulled out.
        opening: jaw opening before the grasp [m].
        X_WG: the grasp frame.
        descend_s: duration of the descend reference at full rate [s].
        stages_in, stages_out: ([n], ...): the arm moved away from the shelf from the
            pre-grasp, and from the pull-out's end (back along the approach axis, or up), its
            hand's orientation kept: via configurations offered to the free-space paths to and
            from the shelf.
    """

    q_pre: np.ndarray
    descend: np.ndarray
    lift: np.ndarray
    opening: float
    X_WG: RigidTransform
    descend_s: float = 0.0
    stages_in: tuple = ()
    stages_out: tuple = ()


@dataclass
class Observation:
    """What the planner sees on one tick.

    Attributes:
        time: [s].
        q: [n] measured arm joint positions [rad].
        fingers: [2] measured finger positions [m].
        prediction: the operator's predicted motion, or None when the workcell has no operator.
        skeleton: the operator's observed skeleton (NaN where occluded), or None.
        grasps: grasp candidates (`GraspCandidate`).
        caps: [N, 4] cap centres and radii in world.
        status: [N] `MushroomStatus` values.
        tops: [N] each mushroom's highest point in world z [m] (as a depth view of the crate
            sees a pile); empty when not measured (then cap centre plus radius stands in).
    """

    time: float
    q: np.ndarray
    fingers: np.ndarray
    prediction: Optional[PredictedMotion] = None
    skeleton: Optional[SkeletonFrame] = None
    grasps: list = field(default_factory=list)
    caps: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    tops: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class Diagnostics:
    """The planner's own accounting, updated each tick (the `diagnostics` output port).

    Attributes:
        ticks: planner ticks so far; qp_ticks: those that solved the QP (not a hold for want
            of a prediction).
        time: the last tick's time [s].
        mode: the last plan's mode name; status: its status.
        solve_ms: the last tick's QP wall time; solve_ms_total over every tick; solve_cpu_ms:
            the last tick's QP CPU time in the planner's thread (wall time less the waits for a
            core on a loaded machine).
        task_ms: the last tick's wall time in per-target IK; task_ms_total over every tick.
        speed_scale: the separation monitor's speed scale on the last tick.
        path_queries, path_failures: collision-free path queries so far, and those that found
            no path; path_ms: the last tick's path-planning wall time; path_ms_total.
        protective_stops: protective stops so far (an uncertified command braked along the last
            certified plan); certified: whether the last tick's command was certified.
    """

    ticks: int = 0
    qp_ticks: int = 0
    time: float = 0.0
    mode: str = "IDLE"
    status: str = ""
    solve_ms: float = 0.0
    solve_ms_total: float = 0.0
    solve_cpu_ms: float = 0.0
    task_ms: float = 0.0
    task_ms_total: float = 0.0
    speed_scale: float = 1.0
    path_queries: int = 0
    path_failures: int = 0
    path_ms: float = 0.0
    path_ms_total: float = 0.0
    protective_stops: int = 0
    certified: bool = True


@dataclass
class PlannerState:
    """Everything the planner carries from one tick to the next (the Context's abstract state).

    A tick works on a copy; the containers held here (`ik_cache`) are copied before they are
    changed, so a state already in a Context never changes.
    """

    mode: Mode = Mode.IDLE
    evading: bool = False  # the operator is closer than d_stop: task paused, arm evades
    evade_since: float = 0.0  # when the current evasion began [s]
    target: Optional[int] = None
    mode_start: float = 0.0
    reference: Optional[TimedTrajectory | JoinedReference] = None
    tau: float = 0.0  # progress along the reference [s]
    plan: Optional[Plan] = None
    trajectory: Optional[PiecewisePolynomial] = None
    gripper: tuple = (0.0, 0.08, 0.0)  # (close, opening [m], force [N])
    detach_request: Optional[int] = None
    failed: frozenset = frozenset()
    # Of `failed`, those given up for want of a clean grasp or path: the scene changes as
    # mushrooms leave it (free space only grows), so they are tried again once a neighbour has
    # left (strategies.Rescan).
    unplannable: frozenset = frozenset()
    # Until when mushrooms are left alone [id -> s]: given up (in `failed`, tried again then,
    # see strategies.Retry), or, co-picking, no meeting could be planned with the operator as
    # predicted then (the operator moves on).
    retry_at: dict = field(default_factory=dict)
    attempts: dict = field(default_factory=dict)  # how often each mushroom was given up [id -> n]
    last_progress: float = 0.0  # time the reference progress last advanced [s]
    last_prediction: Optional[PredictedMotion] = None  # the newest valid prediction
    last_skeleton: Optional[SkeletonFrame] = None  # the operator's last observed frame
    # The prediction this tick's decisions use (the valid one, or the stand-in), or None.
    prediction: Optional[PredictedMotion] = None
    target_plan: Optional[TargetPlan] = None
    intent: Intent = field(default_factory=Intent)  # the operator's target this tick
    intent_hand: Optional[str] = None  # the joint name of the hand the intent is from
    meeting_time: Optional[float] = None  # co-picking / hand-over: when the hand arrives [s]
    rate: float = 1.0  # progress rate along the reference this tick (dtau/dt)
    safety: Optional[SafetyDecision] = None
    reselect: bool = False  # RETREAT may switch straight to a new target
    # The target was given up (a conflict, a failed grip): the retreat that follows backs away
    # from a bystander, not from a partner at a meeting point.
    gave_up: bool = False
    lag_since: Optional[float] = None  # since when the plan has lagged its reference [s]
    # The carried mushroom as spheres in the grasp frame ((centre [3], radius [m]), ...: its cap
    # and its stipe), measured when its stipe came off; the carry's paths and the certification
    # gate keep it clear of the scene.
    held_spheres: Optional[tuple] = None
    lower_to: Optional[np.ndarray] = None  # LOWER's end: the release pose in the crate [n]
    lower_via: tuple = ()  # the configurations [n] LOWER passes first (over the spot, clear of the pile)
    exit_via: Optional[np.ndarray] = None  # leave the crate straight up to here first [n]
    # The reference when it is only its phase's first leg, which ends at rest (planning/task.py):
    # out of the crate to `exit_via`, or the pull-out's stretch along the stipe.
    leg: Optional[TimedTrajectory | JoinedReference] = None
    pulled: bool = False  # DETACH: the stretch along the stipe is done
    # A target given up with the pads on its stipe: the jaws open first, the arm holds until then [s].
    open_until: float = -np.inf
    # Mushrooms out of the planning scene (no longer on their bags) [ids].
    removed: frozenset = frozenset()
    # IK waypoints per (mushroom, approach side), found once.
    ik_cache: dict = field(default_factory=dict)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
