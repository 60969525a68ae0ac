"""The operator's picking motion: a seeded state machine that walks, reaches, grips, twists and
pulls a mushroom off its bag, carries it to the crate, places it and returns (pure numpy).

The same `PickingOperator` drives the simulated operator tick by tick (`update`, `pose`) and
generates the synthetic picking dataset offline (`generate_picking_sequence`, 21 joints, 60 fps).

Motion model (world W: z up, metres; the shelf front is the plane y = 0, the operator at y < 0):
- Every degree of freedom is a chain of quintic polynomials in time, continuous in position,
  velocity and acceleration across phases and re-targeting: root (pelvis x, y), heading yaw,
  trunk lean / twist / side bend, gait arc length, and the active hand's grip point and
  pointing direction in the body frame B (origin on the floor under the pelvis, x forward,
  z up). A reach is a minimum-jerk (5th-order) path to a pre-grip point, then on to the grip.
- Reach durations follow Fitts' law, T = (a + b log2(1 + D / W)) / speed.
- The skeleton is posed from these by forward kinematics with constant bone lengths and an
  analytic two-bone arm IK (shoulder to wrist, elbow swivel); the other arm hangs and swings.
- Randomness (target choice, timing, path via-points, stand and drop positions) comes only from
  the seed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields, replace
from typing import Any, Optional

import numpy as np

from hrc_planner.skeleton.body import Anthropometry
from hrc_planner.skeleton.joints import PICKING_21
from hrc_planner.skeleton.mocap_reach import ChordFrame
from hrc_planner.skeleton.picking_body import (  # noqa: F401  (the channel layout, shared)
    _CHANNELS, _GAIT, _HAND, _HDIR, _J, _KNEE0, _NCH, _REST_DIR, _ROOT, _TRUNK, _YAW, PickingBody,
    SegmentArrays, _rot, _two_bone_ik, _unit,
)

PHASES: tuple[str, ...] = ("idle", "walk", "reach", "grip", "twist", "carry", "place", "return", "hesitate")
# "hesitate", "resume" and "switch": the operator's reactions to the robot in the way of its
# reach (`PickingOperator`, "Near the robot"); "partner_wait" and "partner_go": its wait, with
# the cap gripped, for the robot's jaws on the stipe ("Co-picking").
EVENT_KINDS: tuple[str, ...] = ("reach_start", "grip", "detach", "place", "hesitate", "resume", "switch",
                                "partner_wait", "partner_go")  # fmt: skip
# Bounds of a drawn reaction time [s]: no faster than a simple reaction, no slower than a
# distracted one.
REACTION_TIME_BOUNDS_S = (0.1, 1.5)
# How far ahead the operator looks along its own planned motion for the robot in the way [s],
# and the upper-body joints (with the midpoints of the upper arms and forearms) it checks.
LOOKAHEAD_S = (0.25, 0.5, 0.75, 1.0)
BACK_OFF_M = 0.3  # the step away from a robot beside it when it has nothing to pick [m]
_BODY_JOINTS = [PICKING_21.index(n) for n in ("pelvis", "spine", "chest", "neck", "head", "l_shoulder", "l_elbow",
                "l_wrist", "l_hand", "r_shoulder", "r_elbow", "r_wrist", "r_hand")]  # fmt: skip
_ARM_BONES = [(PICKING_21.index(a), PICKING_21.index(b)) for a, b in (
    ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"))]  # fmt: skip



# ---------------------------------------------------------------------------------------------
# Polynomials


def quintic_coefficients(p0, v0, a0, p1, v1, a1, T: float) -> np.ndarray:
    """Coefficients [6, D] of the quintic p(tau) = sum_k c_k tau^k, tau in [0, T] [s], meeting
    position, velocity and acceleration (each [D]) at both ends."""
    p0, v0, a0, p1, v1, a1 = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (p0, v0, a0, p1, v1, a1))
    if not T > 0:
        raise ValueError(f"quintic duration T must be positive, got {T}")
    h = p1 - p0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5])


def minimum_jerk(p0, p1, T: float, t) -> np.ndarray:
    """Minimum-jerk point-to-point path (Flash & Hogan 1985), at rest at both ends.

    Args:
        p0, p1: [D] start and end positions [m]; T: duration [s]; t: [K] times in [0, T] [s].
    Returns:
        [K, D] positions p0 + (p1 - p0) (10 s^3 - 15 s^4 + 6 s^5), s = t / T.
    """
    s = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)[..., None]
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    return p0 + (p1 - p0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def _powers(tau: np.ndarray, order: int) -> np.ndarray:
    """[K, 6] d^order/dtau^order of (1, tau, ..., tau^5)."""
    k = np.arange(6)
    coef = np.ones(6)
    for i in range(order):
        coef = coef * (k - i)
    e = np.maximum(k - order, 0)
    return coef * tau[:, None] ** e


# ---------------------------------------------------------------------------------------------
# Rotations (batched)


def _n_steps(move, yaw, step_length):
    """Steps for a walk `move` [2] (world) at heading yaw; 0 for a shuffle under 3 cm. Also the
    walking direction in the body frame [2]."""
    dist = float(np.linalg.norm(move))
    if dist <= 0.03:
        return 0, np.array([1.0, 0.0])
    d = np.asarray(move) / dist
    c, s = np.cos(yaw), np.sin(yaw)
    d_B = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    step_max = step_length[0] * d_B[0] ** 2 + step_length[1] * d_B[1] ** 2
    return max(1, int(np.ceil(dist / step_max))), d_B


# ---------------------------------------------------------------------------------------------
# Configuration


@dataclass
class OperatorConfig:
    """One operator: body, speed, style and workcell placement.

    Attributes:
        name: label (e.g. the dataset's subject id).
        height: body height [m]; the anthropometry is derived from it unless given.
        anthropometry: explicit body dimensions (their height must equal `height`).
        handedness: "right", "left" or "both" (the arm on the target's side).
        speed: speed factor (1 = nominal) dividing every duration.
        fitts_a, fitts_b, fitts_width: reach duration T = (a + b log2(1 + D/W)) / speed,
            a [s], b [s/bit], W [m].
        timing_jitter: log-normal sigma of every duration.
        path_jitter: via-point offset of a reach, as a fraction of its distance (1-sigma).
        position_jitter: 1-sigma noise of the stand and drop positions [m].
        pregrip_distance: pre-grip point's distance from the grip point [m].
        grip_dwell_s, twist_s, place_dwell_s: dwell times [s].
        twist_angle: wrist rotation about the stipe before pulling [rad].
        pull_distance: pull-back along the stipe that detaches the mushroom [m].
        start_xy: pelvis position at t = 0 [m]; stand_y: pelvis y in front of the shelf [m].
        walk_x_range: [min, max] pelvis x along the shelf [m].
        facing_yaw: heading that faces the shelf [rad] (pi/2: +y).
        walking_speed: peak walking speed [m/s]; turn_rate: peak turning rate [rad/s].
        step_tolerance: lateral offset from the ideal stand tolerated before stepping [m].
        crate_position: top centre of the crate [m]; crate_stand_offset: stand distance
            from the crate along +x [m]; drop_height: release height above the crate top [m].
        elbow_swivel: elbow pole angle outward from straight down [rad].
        lean_max: maximum forward trunk lean [rad]; lean_extra: lean added beyond the
            minimum that reaches [rad]; twist_gain, max_twist: trunk rotation toward the target.
        reach_fraction: fraction of full arm length the operator reaches to.
        reach_library: real reach profiles (a `ReachLibrary`); each reach to the pre-grip
            point takes one (its progress, path offsets and duration, the duration kept
            within 0.7-1.5 times Fitts' law), in place of the minimum-jerk reach.
        choice_temperature: randomness of the target choice [m of walking/reach cost].
        idle_s: re-check period when nothing is reachable [s].
        hesitation_distance: the robot (its gripper or arm) within this distance of the rest of
            the operator's reach (before the grip) makes it react ("Near the robot" in
            `PickingOperator`); 0 ignores the robot [m].
        reaction_time_s, reaction_time_sigma: median [s] and log-sd of the log-normal reaction
            time drawn per reaction (kept within REACTION_TIME_BOUNDS_S).
        switch_probability: chance that a reaction is a switch to another mushroom (else the
            operator hesitates: stops and waits).
        hesitation_max_s: the longest wait; still blocked then, the operator switches [s].
        partner_wait_s: co-picking (`PickingOperator`, "Co-picking"): with its target's cap
            gripped, the operator waits this long at most for the robot's jaws on the stipe
            before it twists and pulls; 0: it never waits for the robot [s].
        seed: seed of all randomness.
    """

    name: str = "operator"
    height: float = 1.75
    anthropometry: Optional[Anthropometry] = None
    handedness: str = "right"
    speed: float = 1.0
    fitts_a: float = 0.25
    fitts_b: float = 0.12
    fitts_width: float = 0.03
    timing_jitter: float = 0.08
    path_jitter: float = 0.08
    position_jitter: float = 0.01
    pregrip_distance: float = 0.06
    grip_dwell_s: float = 0.35
    twist_s: float = 0.35
    twist_angle: float = 0.5
    pull_distance: float = 0.03
    place_dwell_s: float = 0.25
    start_xy: list[float] = field(default_factory=lambda: [0.05, -0.50])
    stand_y: float = -0.50
    walk_x_range: list[float] = field(default_factory=lambda: [-0.40, 0.55])
    facing_yaw: float = float(np.pi / 2)
    walking_speed: float = 1.0
    turn_rate: float = 2.5
    step_tolerance: float = 0.15
    crate_position: list[float] = field(default_factory=lambda: [-0.55, -0.45, 0.55])
    crate_stand_offset: float = 0.30
    drop_height: float = 0.25
    elbow_swivel: float = 0.35
    lean_max: float = 0.8
    lean_extra: float = 0.05
    twist_gain: float = 0.5
    max_twist: float = 0.6
    reach_fraction: float = 0.92
    choice_temperature: float = 0.1
    idle_s: float = 0.5
    hesitation_distance: float = 0.0
    reaction_time_s: float = 0.35
    reaction_time_sigma: float = 0.25
    switch_probability: float = 0.5
    hesitation_max_s: float = 2.0
    partner_wait_s: float = 0.0
    seed: int = 0
    # Reach profiles from real motion capture (hrc_planner.skeleton.mocap_reach.ReachLibrary):
    # when given, each reach to the pre-grip point follows one of them (drawn per cycle).
    reach_library: Optional[Any] = None

    def __post_init__(self):
        if self.anthropometry is not None and abs(self.anthropometry.height - self.height) > 1e-9:
            raise ValueError(
                f"OperatorConfig.height {self.height} differs from anthropometry.height {self.anthropometry.height}"
            )
        if not (np.isfinite(self.height) and 1.0 < self.height < 2.3):
            raise ValueError(f"OperatorConfig.height must be in (1.0, 2.3) m, got {self.height}")
        if self.handedness not in ("right", "left", "both"):
            raise ValueError(f"OperatorConfig.handedness must be right, left or both, got {self.handedness!r}")
        positive = ("speed", "fitts_a", "fitts_b", "fitts_width", "pregrip_distance", "twist_s",
                    "walking_speed", "turn_rate", "lean_max", "idle_s", "crate_stand_offset")  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"OperatorConfig.{name} must be positive, got {v}")
        nonneg = ("timing_jitter", "path_jitter", "position_jitter", "grip_dwell_s", "twist_angle",
                  "pull_distance", "place_dwell_s", "step_tolerance", "drop_height", "elbow_swivel",
                  "lean_extra", "twist_gain", "max_twist", "choice_temperature", "partner_wait_s")  # fmt: skip
        for name in nonneg:
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"OperatorConfig.{name} must be >= 0, got {v}")
        if self.speed > 5:
            raise ValueError(f"OperatorConfig.speed must be at most 5, got {self.speed}")
        if not (np.isfinite(self.hesitation_distance) and 0 <= self.hesitation_distance <= 1.0):
            raise ValueError(f"OperatorConfig.hesitation_distance must be in [0, 1] m, got {self.hesitation_distance}")
        lo, hi = REACTION_TIME_BOUNDS_S
        if not (np.isfinite(self.reaction_time_s) and lo <= self.reaction_time_s <= hi):
            raise ValueError(f"OperatorConfig.reaction_time_s must be in [{lo}, {hi}] s, got {self.reaction_time_s}")
        if not (np.isfinite(self.reaction_time_sigma) and 0 <= self.reaction_time_sigma <= 1.0):
            raise ValueError(f"OperatorConfig.reaction_time_sigma must be in [0, 1], got {self.reaction_time_sigma}")
        if not (np.isfinite(self.switch_probability) and 0 <= self.switch_probability <= 1):
            raise ValueError(f"OperatorConfig.switch_probability must be in [0, 1], got {self.switch_probability}")
        if not (np.isfinite(self.hesitation_max_s) and self.hesitation_max_s > 0):
            raise ValueError(f"OperatorConfig.hesitation_max_s must be positive, got {self.hesitation_max_s}")
        if not 0.3 < self.reach_fraction < 1.0:
            raise ValueError(f"OperatorConfig.reach_fraction must be in (0.3, 1), got {self.reach_fraction}")
        for name, n in (("start_xy", 2), ("walk_x_range", 2), ("crate_position", 3)):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (n,) or not np.isfinite(v).all():
                raise ValueError(f"OperatorConfig.{name} must be {n} finite numbers, got {getattr(self, name)}")
            setattr(self, name, [float(x) for x in v])
        if not self.walk_x_range[0] < self.walk_x_range[1]:
            raise ValueError(f"OperatorConfig.walk_x_range must be [min, max], got {self.walk_x_range}")
        if not (np.isfinite(self.stand_y) and np.isfinite(self.facing_yaw)):
            raise ValueError("OperatorConfig.stand_y and facing_yaw must be finite")
        if not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"OperatorConfig.seed must be an integer, got {self.seed!r}")


    @property
    def body(self) -> Anthropometry:
        """The operator's body dimensions."""
        return self.anthropometry if self.anthropometry is not None else Anthropometry(height=self.height)


OPERATOR_PRESETS: dict[str, OperatorConfig] = {
    "medium": OperatorConfig(name="medium", height=1.75, speed=1.0, handedness="right", seed=1),
    "tall_fast": OperatorConfig(
        name="tall_fast", height=1.90, speed=1.25, handedness="right", elbow_swivel=0.5,
        lean_extra=0.0, step_tolerance=0.25, timing_jitter=0.06, seed=2),
    "short_careful": OperatorConfig(
        name="short_careful", height=1.60, speed=0.8, handedness="right", pregrip_distance=0.09,
        grip_dwell_s=0.5, twist_angle=0.7, lean_extra=0.12, step_tolerance=0.08, seed=3),
    "left_handed": OperatorConfig(
        name="left_handed", height=1.70, speed=1.05, handedness="left", elbow_swivel=0.25,
        path_jitter=0.12, walking_speed=1.2, seed=4),
    "ambidextrous": OperatorConfig(
        name="ambidextrous", height=1.82, speed=0.9, handedness="both", twist_angle=0.35,
        timing_jitter=0.12, path_jitter=0.1, step_tolerance=0.3, walking_speed=0.8,
        choice_temperature=0.03, seed=5),
}  # fmt: skip


def operator_config(preset: str = "medium", **overrides) -> OperatorConfig:
    """A copy of `OPERATOR_PRESETS[preset]` with fields overridden (validated), e.g.
    `operator_config("tall_fast", seed=3, walk_x_range=[-0.4, 0.5])`."""
    if preset not in OPERATOR_PRESETS:
        raise ValueError(f"unknown operator preset {preset!r}; choose one of {sorted(OPERATOR_PRESETS)}")
    names = {f.name for f in fields(OperatorConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown OperatorConfig fields {unknown}")
    return replace(OPERATOR_PRESETS[preset], **overrides)


# ---------------------------------------------------------------------------------------------
# Plan pieces


@dataclass(frozen=True)
class OperatorEvent:
    """A picking event: kind in EVENT_KINDS, at `time` [s], on mushroom `mushroom_id`."""

    time: float
    kind: str
    mushroom_id: int


@dataclass(frozen=True)
class _Segment:
    t0: float
    t1: float
    coef: np.ndarray  # [6, _NCH] in tau = t - t0
    phase: str
    target: Optional[int]
    arm_right: bool
    rest: bool  # the active arm hangs (hand channels unused)
    # Stepping: arc length at the start, step length (0: no steps), number of steps, path
    # direction in world [2], leading foot, initial ankle offsets from the hips in B and lift,
    # fading out over the first 0.4 s (re-planning mid-step) [2, 3].
    gait_s0: float = 0.0
    gait_step: float = 0.0
    gait_n: float = 0.0
    gait_dir: tuple = (1.0, 0.0)
    lead_left: bool = True
    foot0: tuple = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # A reach following a mocap profile: its index in the reach library and the [3, 3] rows
    # chord, up and side scaled by the chord length, in B (-1: none).
    mocap: int = -1
    mocap_axes: tuple = ((0.0,) * 3,) * 3
    mocap_T: float = 1.0  # the reach's full duration (kept when the segment is truncated) [s]


class _Builder:
    """Appends quintic segments continuing from a motion state (x, v, a)."""

    def __init__(self, t: float, x, v, a, arm_right: bool, rest: bool, step_length, foot0=None):
        self.t, self.x, self.v, self.a = t, x.copy(), v.copy(), a.copy()
        self.arm_right, self.rest = arm_right, rest
        self.step_length = step_length  # (forward, sideways) [m]
        self.foot0 = foot0
        self.segments: list[_Segment] = []
        self.events: list[OperatorEvent] = []

    def add(self, phase, T, target, end=None, v1=None, bump=None, rest=None, mocap=None):
        if rest is not None:
            self.rest = rest
        x1 = self.x.copy()
        for k, val in (end or {}).items():
            x1[_CHANNELS[k]] = val
        move = x1[_ROOT] - self.x[_ROOT]
        dist = float(np.linalg.norm(move))
        x1[_GAIT] = self.x[_GAIT] + dist
        gait = {}
        n, d_B = _n_steps(move, self.x[_YAW], self.step_length)
        if n:
            d = move / dist
            gait = dict(gait_s0=float(self.x[_GAIT]), gait_step=dist / n, gait_n=float(n),
                        gait_dir=(float(d[0]), float(d[1])), lead_left=bool(d_B[1] >= 0))  # fmt: skip
        if self.foot0 is not None:
            gait["foot0"] = tuple(map(tuple, np.asarray(self.foot0, dtype=float)))
            self.foot0 = None
        vv1 = np.zeros(_NCH)
        for k, val in (v1 or {}).items():
            vv1[_CHANNELS[k]] = val
        coef = quintic_coefficients(self.x, self.v, self.a, x1, vv1, np.zeros(_NCH), T)
        if bump is not None:  # 16 s^2 (1 - s)^2 offset of the hand, zero at both ends
            coef[2, _HAND] += 16 * bump / T**2
            coef[3, _HAND] += -32 * bump / T**3
            coef[4, _HAND] += 16 * bump / T**4
        if mocap is not None:  # (profile index, [3, 3] scaled chord frame)
            gait["mocap"], gait["mocap_axes"] = int(mocap[0]), tuple(map(tuple, np.asarray(mocap[1], dtype=float)))
            gait["mocap_T"] = float(T)
        self.segments.append(_Segment(self.t, self.t + T, coef, phase, target, self.arm_right, self.rest, **gait))
        self.t += T
        self.x, self.v, self.a = x1, vv1, np.zeros(_NCH)

    def event(self, kind, mushroom_id):
        self.events.append(OperatorEvent(float(self.t), kind, int(mushroom_id)))


# ---------------------------------------------------------------------------------------------
# The operator


def _ToBodyFrame(p_W, root, yaw, direction=False) -> np.ndarray:
    """A world point (or, with `direction`, a direction) in the body frame B at root [2], yaw."""
    R = _rot(2, np.array(yaw))
    p = np.asarray(p_W, dtype=float)
    if not direction:
        p = p - np.array([root[0], root[1], 0.0])
    return R.T @ p


def _FromBodyFrame(p_B, root, yaw) -> np.ndarray:
    """A body-frame point in world."""
    return _rot(2, np.array(yaw)) @ p_B + np.array([root[0], root[1], 0.0])


class _Timeline:
    """The committed plan as arrays: segment start times, durations, polynomial coefficients and
    per-segment flags, evaluated at any times (`eval`)."""

    def __init__(self, segments):
        self.segments = segments
        self.t0s = np.array([s.t0 for s in self.segments])
        self.durs = np.array([s.t1 - s.t0 for s in self.segments])
        self.coefs = np.stack([s.coef for s in self.segments])
        self.arm_right_arr = np.array([s.arm_right for s in self.segments])
        self.rest_arr = np.array([s.rest for s in self.segments])
        self.gait_arr = np.array([(s.gait_s0, s.gait_step, s.gait_n, *s.gait_dir) for s in self.segments])
        self.lead_left_arr = np.array([s.lead_left for s in self.segments])
        self.foot0_arr = np.array([s.foot0 for s in self.segments], dtype=float)
        self.mocap_arr = np.array([s.mocap for s in self.segments], dtype=int)
        self.mocap_axes_arr = np.array([s.mocap_axes for s in self.segments], dtype=float)
        self.mocap_T_arr = np.array([s.mocap_T for s in self.segments], dtype=float)
        self.arrays = SegmentArrays(self.t0s, self.durs, self.gait_arr, self.lead_left_arr, self.foot0_arr,
                                     self.arm_right_arr, self.rest_arr)  # fmt: skip

    def index(self, t) -> np.ndarray:
        idx = np.searchsorted(self.t0s, t, side="right") - 1
        return np.clip(idx, 0, len(self.segments) - 1)

    def eval(self, times, need_acc=True, lib=None):
        """Motion states x, v, a [T, 13] at times [T] and their segment indices [T]."""
        idx = self.index(times)
        tau = np.clip(times - self.t0s[idx], 0.0, self.durs[idx])
        C = self.coefs[idx]
        x = np.einsum("tk,tkd->td", _powers(tau, 0), C)
        v = np.einsum("tk,tkd->td", _powers(tau, 1), C)
        a = np.einsum("tk,tkd->td", _powers(tau, 2), C) if need_acc else None
        # Past a segment's end the state holds (velocity zero only at the plan end).
        past = times > self.t0s[idx] + self.durs[idx]
        mocap = self.mocap_arr[idx] >= 0
        if lib is not None and mocap.any():  # the real profile's residual from minimum jerk
            for k in np.unique(self.mocap_arr[idx][mocap]):
                sel = np.flatnonzero(mocap & (self.mocap_arr[idx] == k))
                dur = self.mocap_T_arr[idx[sel]]  # of the whole reach, also when truncated
                u = tau[sel] / np.maximum(dur, 1e-9)
                r, dr = lib.Offset(int(k), u)
                F = self.mocap_axes_arr[idx[sel]]  # [n, 3, 3]
                x[sel, _HAND] += np.einsum("ni,nij->nj", r, F)
                v[sel, _HAND] += np.einsum("ni,nij->nj", dr, F) / np.maximum(dur, 1e-9)[:, None]
        v[past] = 0.0
        if a is not None:
            a[past] = 0.0
        return x, v, a, idx


class _NearRobot:
    """The operator near the robot (`PickingOperator`, "Near the robot"): what blocks a
    mushroom, the reaction time, hesitating, switching and stepping back. A part of
    `PickingOperator`, on its plan and state."""

    def _Interrupt(self, t) -> list[OperatorEvent]:
        """Cuts the plan at t, keeping the reach starts already passed (returned, recorded)."""
        keep = [e for e in self._pending if e.kind == "reach_start" and e.time <= t]
        self.events += keep
        self._pending = []
        self._truncate(t)
        return keep

    def _ReactionTime(self) -> float:
        cfg = self.config
        self._n_reactions += 1
        rng = np.random.default_rng((self._seed, 1, self._n_reactions))
        rt = cfg.reaction_time_s * float(np.exp(cfg.reaction_time_sigma * rng.standard_normal()))
        return float(np.clip(rt, *REACTION_TIME_BOUNDS_S))

    def _Switches(self) -> bool:
        rng = np.random.default_rng((self._seed, 2, self._n_reactions))
        return bool(rng.random() < self.config.switch_probability)

    def _Blocked(self, hand: np.ndarray) -> np.ndarray:
        """[N] bool: a robot point within `hesitation_distance` of the segment from `hand` [3]
        to each mushroom's grip point."""
        ab = self.targets - hand  # [N, 3]
        ap = self._robot - hand  # [K, 3]
        s = np.clip((ab @ ap.T) / np.maximum(np.sum(ab * ab, axis=1), 1e-12)[:, None], 0.0, 1.0)  # [N, K]
        d = np.linalg.norm(ap[None, :, :] - s[..., None] * ab[:, None, :], axis=-1)  # [N, K]
        return d.min(axis=1) < self.config.hesitation_distance

    def _Near(self, i: int) -> bool:
        """Whether the target i is blocked (class docstring): the way from the hand to it, or the
        operator's own planned motion over the look-ahead."""
        if self._Blocked(self._hand)[i]:
            return True
        poses = self.poses(self._t_now + np.asarray(LOOKAHEAD_S))
        body = np.concatenate([poses[:, _BODY_JOINTS].reshape(-1, 3),
                               0.5 * (poses[:, [a for a, _ in _ARM_BONES]] + poses[:, [b for _, b in _ARM_BONES]]).reshape(-1, 3)])  # fmt: skip
        d = np.linalg.norm(body[:, None, :] - self._robot[None, :, :], axis=-1)
        return bool(d.min() < self.config.hesitation_distance)

    def _EndHesitation(self, t: float) -> None:
        if self._hesitation is not None:
            self._hesitation_done_s += max(t - self._hesitation[1], 0.0)
        self._hesitation, self._clear_at, self._notice = None, None, None

    def _React(self, t: float, available) -> list[OperatorEvent]:
        """The reactions to the robot in the way to the target (class docstring); returns events."""
        cfg = self.config
        if self._hesitation is not None:
            i, since = self._hesitation
            if self._Near(i):
                self._clear_at = None
                if t - since < cfg.hesitation_max_s:
                    return []
                return self._Switch(t, i, available)  # waited long enough: another one
            if self._clear_at is None:
                self._clear_at = t + self._ReactionTime()
            if t < self._clear_at:
                return []
            self._EndHesitation(t)
            out = self._Interrupt(t)
            e = OperatorEvent(t, "resume", i)
            self.events.append(e)
            self._plan_cycle(t, available, prefer=i)
            return out + [e]
        i = self._target
        gripping = any(e.kind == "grip" and e.time <= t for e in self._pending)
        if i is None or self._gripped or gripping or self.phase_at(t) not in ("walk", "reach"):
            self._notice = None
            return []
        if self._notice is None or self._notice[1] != i:
            self._notice = (t + self._ReactionTime(), i) if self._Near(i) else None
            return []
        if t < self._notice[0]:
            return []
        self._notice = None
        if not self._Near(i):  # gone by the time the operator reacts
            return []
        if self._Switches():
            return self._Switch(t, i, available)
        return self._Hesitate(t, i)

    def _Switch(self, t: float, i: int, available) -> list[OperatorEvent]:
        self._EndHesitation(t)
        out = self._Interrupt(t)
        e = OperatorEvent(t, "switch", i)
        self.events.append(e)
        self.switches += 1
        self._plan_cycle(t, available)  # i is blocked: it is left out
        return out + [e]

    def _Hesitate(self, t: float, i: int) -> list[OperatorEvent]:
        """Stops where it is (body and hand brought to rest) and waits for mushroom i."""
        out = self._Interrupt(t)
        x, v, a, arm_right, rest = self._state(t)
        b = _Builder(t, x, v, a, arm_right, rest, self._step_length, self._Feet(x, self.pose(t)))
        T = 0.25 / self.config.speed
        end = {k: x[_CHANNELS[k]] + 0.5 * T * v[_CHANNELS[k]] for k in ("root", "yaw", "trunk", "hand", "hdir")}
        b.add("hesitate", T, i, end=end)
        b.add("hesitate", self.config.hesitation_max_s + self.config.idle_s, i)
        reach_start = self.body.reach_start_time
        self._commit(b, i, reach_start if reach_start is not None and reach_start <= t else None)
        self._hesitation, self._clear_at = (i, t), None
        e = OperatorEvent(t, "hesitate", i)
        self.events.append(e)
        return out + [e]

    def _BackOff(self, root: np.ndarray, pose: np.ndarray) -> Optional[np.ndarray]:
        """Where to step to [2] when a robot point is within `hesitation_distance` of the upper
        body of `pose` [21, 3] (a step of BACK_OFF_M away from it, back from the shelf and
        along it within the walking range), or None when none is that near."""
        if self._robot is None:
            return None
        body = pose[_BODY_JOINTS]
        d = np.linalg.norm(body[:, None, :] - self._robot[None, :, :], axis=-1)
        if d.min() >= self.config.hesitation_distance:
            return None
        k = np.unravel_index(np.argmin(d), d.shape)[1]
        away = pose[_J["chest"], :2] - self._robot[k, :2]  # from the nearest robot point to the trunk
        away = away / max(np.linalg.norm(away), 1e-9) + np.array([0.0, -0.5])  # and back from the shelf
        step = root + BACK_OFF_M * away / np.linalg.norm(away)
        lo, hi = self.config.walk_x_range
        step = np.array([np.clip(step[0], lo, hi), np.clip(step[1], self.config.stand_y - BACK_OFF_M, root[1])])
        return step if np.linalg.norm(step - root) > 0.03 else None

    def _Feet(self, x: np.ndarray, pose: np.ndarray) -> list:
        """Where the feet of `pose` [21, 3] are relative to the hips, in B at motion state x
        (non-zero when re-planning mid-step)."""
        c, s = np.cos(x[_YAW]), np.sin(x[_YAW])
        R2 = np.array([[c, s], [-s, c]])
        return [
            np.append(R2 @ (pose[_J[f"{k}_ankle"], :2] - pose[_J[f"{k}_hip"], :2]),
                      pose[_J[f"{k}_ankle"], 2] - self.anthropometry.ankle_height)
            for k in ("l", "r")
        ]  # fmt: skip


class _Partner:
    """Co-picking (`PickingOperator`, "Co-picking"): the wait, with the cap gripped, for the
    robot's jaws on the stipe. A part of `PickingOperator`, on its plan and state."""

    def _PartnerStep(self, t: float, partner) -> list[OperatorEvent]:
        """Starts, ends or goes on with the wait at time t; `partner` is (the mushroom the robot
        is going for, the mushroom its jaws hold), either None. Returns the events."""
        cfg = self.config
        if cfg.partner_wait_s <= 0 or partner is None:
            return []
        coming, holds = partner
        if self._wait is None:
            i = self._target
            if (i is None or not self._gripped or self._holding != i or self.phase_at(t) != "grip" or coming != i
                    or holds == i):  # fmt: skip
                return []
            # Hold the grip (the plan cut at t, the pull-off left out) until the robot holds it.
            self._Interrupt(t)
            x, v, a, arm_right, rest = self._state(t)
            b = _Builder(t, x, v, a, arm_right, rest, self._step_length)
            b.add("grip", cfg.partner_wait_s + cfg.idle_s, i)
            self._Recommit(b, i)
            self._wait = (i, t, None)
            e = OperatorEvent(t, "partner_wait", i)
            self.events.append(e)
            return [e]
        i, since, go = self._wait
        if go is None:
            if holds == i:  # noticed after a reaction time
                go = t + self._ReactionTime()
            elif coming != i or t - since >= cfg.partner_wait_s:  # the robot gave up, or too long
                go = t
            self._wait = (i, since, go)
        if go is None or t < go:
            return []
        self._partner_wait_done_s += t - since
        self._wait = None
        self._Interrupt(t)
        x, v, a, arm_right, rest = self._state(t)
        b = _Builder(t, x, v, a, arm_right, rest, self._step_length)
        self._rng = np.random.default_rng((self._seed, self._n_plans, 3))
        self._plan_pull_off(b, i)
        self._Recommit(b, i)
        e = OperatorEvent(t, "partner_go", i)
        self.events.append(e)
        return [e]

    def _Recommit(self, b: _Builder, i: int) -> None:
        """Commits a re-plan of the current cycle after its grip (still gripped)."""
        self._commit(b, i, self.body.reach_start_time)
        self._gripped = True


class _CyclePlanner:
    """The next pick cycle of the operator (`PickingOperator`, "Choice" and the motion):
    the choice, where to stand, the walk, reach, grip, pull-off, carry and drop, as plan
    segments. A part of `PickingOperator`, on its plan and state."""

    def _jit(self, T):
        return T * float(np.exp(self.config.timing_jitter * self._rng.standard_normal()))

    def _fitts(self, D):
        cfg = self.config
        return (cfg.fitts_a + cfg.fitts_b * np.log2(1.0 + D / cfg.fitts_width)) / cfg.speed

    def _move_time(self, move, yaw, dyaw=0.0):
        """Duration [s] of a walk `move` [2] from heading yaw, turning by dyaw [rad]."""
        cfg = self.config
        n, _ = _n_steps(move, yaw, self._step_length)
        dist = float(np.linalg.norm(move))
        T = max(0.4, 0.4 * (n + 1) if n else 0.0, 1.875 * dist / cfg.walking_speed, 1.875 * abs(dyaw) / cfg.turn_rate)
        return T / cfg.speed

    def _grip_geometry(self, i, root, yaw, arm_right):
        """Grip point, hand direction, outward stipe direction and pre-grip point in B."""
        g = _ToBodyFrame(self.targets[i], root, yaw)
        a = _ToBodyFrame(self.approach_dirs[i], root, yaw, direction=True)
        z = np.zeros(1)
        *_, sl, sr = self.body.trunk(z, z, z, self.body.z_pelvis)
        # Fingers wrap the stipe pointing mostly down, square to the stipe, tilted along the reach.
        f = _unit(g - (sr if arm_right else sl)[0], np.array([1.0, 0.0, 0.0]))
        down = np.array([0.0, 0.0, -1.0])
        hd = 0.8 * _unit(down - np.dot(down, a) * a, -a) + 0.2 * _unit(f - np.dot(f, a) * a, down)
        hd = _unit(hd - np.dot(hd, a) * a, down)
        pre = g + self.config.pregrip_distance * _unit(a - hd, a)
        return g, hd, a, pre

    def _stand_for(self, i, arm_right, root_now):
        """(stand xy [2], posture [3]) for picking mushroom i with the given arm, or None."""
        cfg = self.config
        yaw = cfg.facing_yaw
        sign = -1.0 if arm_right else 1.0
        off_W = _rot(2, np.array(yaw)) @ np.array([0.0, sign * 0.5 * self.anthropometry.shoulder_width, 0.0])
        ideal_x = self.targets[i, 0] - 0.7 * off_W[0]
        lo, hi = cfg.walk_x_range
        options = []
        if abs(ideal_x - root_now[0]) < cfg.step_tolerance and abs(root_now[1] - cfg.stand_y) < 0.05:
            options.append(np.array(root_now, dtype=float))
        options.append(np.array([np.clip(ideal_x, lo, hi), cfg.stand_y]))
        for stand in options:
            g, hd, _, _ = self._grip_geometry(i, stand, yaw, arm_right)
            posture = self.body.solve_posture(g, hd, arm_right)
            if posture is not None:
                return stand, posture
        return None

    def _choose(self, available, root_now, hand_W, arm_fixed, prefer=None):
        cfg = self.config
        arms = [arm_fixed] if arm_fixed is not None else (
            [True, False] if cfg.handedness == "both" else [cfg.handedness == "right"])  # fmt: skip
        available = np.asarray(available, dtype=bool).copy()
        if self._robot is not None:  # not where the robot is in the way
            available &= ~self._Blocked(hand_W)
        if prefer is not None and available[prefer]:  # resuming: the same mushroom, if it can
            only = np.zeros_like(available)
            only[prefer] = True
            best = self._choose(only, root_now, hand_W, arm_fixed)
            if best is not None:
                return best
        best, best_cost = None, np.inf
        for i in np.nonzero(available)[0]:
            for arm_right in arms:
                plan = self._stand_for(int(i), arm_right, root_now)
                if plan is None:
                    continue
                stand, _ = plan
                cost = np.linalg.norm(stand - root_now) + 0.5 * np.linalg.norm(self.targets[i] - hand_W)
                cost += cfg.choice_temperature * self._rng.gumbel()
                if cost < best_cost:
                    best, best_cost = (int(i), arm_right), cost
        return best

    def _plan_cycle(self, t, available, prefer=None):
        cfg = self.config
        self._n_plans += 1
        self._rng = np.random.default_rng((self._seed, self._n_plans))
        x, v, a, arm_right, rest = self._state(t)
        root_now = x[_ROOT].copy()
        pose = self.pose(t)
        hand_W = pose[_J["r_hand" if arm_right else "l_hand"]]
        foot0 = self._Feet(x, pose)
        choice = self._choose(available, root_now, hand_W, None if rest else arm_right, prefer)
        b = _Builder(t, x, v, a, arm_right, rest, self._step_length, foot0)
        if choice is None:  # nothing to pick: stand (lowering a raised hand) and look again
            end, T = {"yaw": x[_YAW]}, cfg.idle_s
            away = self._BackOff(root_now, pose)
            if away is not None:  # the robot beside it: a step away first
                end["root"] = away
                T = max(T, self._move_time(away - root_now, x[_YAW]))
            if not rest:
                hB, dB = self.body.rest_hand_B(arm_right)
                end.update(hand=hB, hdir=dB, trunk=np.zeros(3))
                T = max(T, self._fitts(np.linalg.norm(hB - x[_HAND])))
            b.add("idle", T, None, end=end)
            if not rest:
                b.add("idle", 1e-3, None, rest=True)
            self._commit(b, None)
            return
        i, arm_right = choice
        stand, _ = self._stand_for(i, arm_right, root_now)
        jitter = cfg.position_jitter * self._rng.standard_normal(2)
        if self._stand_for_xy(i, arm_right, stand + jitter) is not None:
            stand = stand + jitter
        posture = self._stand_for_xy(i, arm_right, stand)
        yaw = cfg.facing_yaw + 2 * np.pi * np.round((x[_YAW] - cfg.facing_yaw) / (2 * np.pi))
        g, hd, ap, pre = self._grip_geometry(i, stand, yaw, arm_right)
        b.arm_right = arm_right
        # Walk to the stand (a raised hand goes back to hanging meanwhile); with no walk the
        # reach continues smoothly from the current motion (re-targeting mid-reach).
        dist = float(np.linalg.norm(stand - root_now))
        if dist > 1e-3 or abs(yaw - x[_YAW]) > 1e-3:
            end = {"root": stand, "yaw": yaw, "trunk": np.zeros(3)}
            T = self._move_time(stand - root_now, x[_YAW], yaw - x[_YAW])
            if not rest:
                hB, dB = self.body.rest_hand_B(arm_right)
                end["hand"], end["hdir"] = hB, dB
                T = max(T, self._fitts(np.linalg.norm(hB - x[_HAND])))
            b.add("walk", self._jit(T), i, end=end)
        if b.rest:  # the hand starts from its hanging pose
            hB, dB = self.body.rest_hand_B(arm_right)
            b.x[_HAND], b.x[_HDIR] = hB, dB
            b.v[_HAND] = b.a[_HAND] = b.v[_HDIR] = b.a[_HDIR] = 0.0
        # reach: minimum-jerk to the pre-grip point, then on to the grip point
        b.event("reach_start", i)
        reach_start = b.t
        D1 = float(np.linalg.norm(pre - b.x[_HAND]))
        T1 = self._jit(self._fitts(D1))
        T2 = self._jit(self._fitts(cfg.pregrip_distance))
        v_via = 0.8 * (g - pre) / T2
        perp = self._rng.standard_normal(3)
        u = _unit(pre - b.x[_HAND], np.array([1.0, 0.0, 0.0]))
        perp = perp - np.dot(perp, u) * u + np.array([0.0, 0.0, 0.5])
        bump = cfg.path_jitter * D1 * perp / max(np.linalg.norm(perp), 1e-9) if D1 > 1e-3 else None
        mocap = None
        lib = cfg.reach_library
        if lib is not None and len(lib) and D1 > 1e-3:
            k = int(self._rng.integers(len(lib)))
            T1 = float(np.clip(lib.durations[k] / cfg.speed, 0.7 * T1, 1.5 * T1))
            mocap, bump = (k, D1 * ChordFrame(pre - b.x[_HAND], np.array([0.0, 0.0, 1.0]))), None
        b.add("reach", T1, i, end={"hand": pre, "hdir": hd, "trunk": posture}, v1={"hand": v_via},
              bump=bump, rest=False, mocap=mocap)  # fmt: skip
        b.add("reach", T2, i, end={"hand": g})
        b.event("grip", i)
        b.add("grip", max(self._jit(cfg.grip_dwell_s), 1e-3), i)
        self._grip_at = (g, hd, ap, stand, yaw)
        self._plan_pull_off(b, i)
        self._commit(b, i, reach_start)

    def _plan_pull_off(self, b: _Builder, i: int) -> None:
        """From the grip on mushroom i on: twist, pull, carry to the crate, place and return."""
        cfg = self.config
        g, hd, ap, stand, yaw = self._grip_at
        arm_right = b.arm_right
        # twist about the stipe, then pull back along it
        ang = cfg.twist_angle * (1 if self._rng.random() < 0.5 else -1)
        c, s = np.cos(ang), np.sin(ang)
        hd_tw = hd * c + np.cross(ap, hd) * s + ap * np.dot(ap, hd) * (1 - c)
        b.add("twist", self._jit(cfg.twist_s / cfg.speed), i, end={"hdir": hd_tw})
        if cfg.pull_distance > 0:
            b.add("twist", self._jit(self._fitts(cfg.pull_distance)), i, end={"hand": g + ap * cfg.pull_distance})
        b.event("detach", i)
        # carry to the crate, release, return facing the shelf
        crate_stand, crate_yaw, drop_B, drop_dir, drop_posture = self._plan_drop(arm_right)
        crate_yaw = crate_yaw + 2 * np.pi * np.round((yaw - crate_yaw) / (2 * np.pi))
        hand_now_W = _FromBodyFrame(b.x[_HAND], stand, yaw)
        drop_W = _FromBodyFrame(drop_B, crate_stand, crate_yaw)
        T = max(self._move_time(crate_stand - stand, yaw, crate_yaw - yaw),
                self._fitts(np.linalg.norm(drop_W - hand_now_W)))  # fmt: skip
        b.add("carry", self._jit(T), i, end={"root": crate_stand, "yaw": crate_yaw,
                                             "hand": drop_B, "hdir": drop_dir, "trunk": drop_posture})  # fmt: skip
        b.event("place", i)
        b.add("place", max(self._jit(cfg.place_dwell_s), 1e-3), None)
        hB, dB = self.body.rest_hand_B(arm_right)
        back_yaw = cfg.facing_yaw + 2 * np.pi * np.round((crate_yaw - cfg.facing_yaw) / (2 * np.pi))
        T = max(self._move_time(np.zeros(2), crate_yaw, back_yaw - crate_yaw), self._fitts(np.linalg.norm(hB - drop_B)))
        b.add("return", self._jit(T), None, end={"yaw": back_yaw, "trunk": np.zeros(3), "hand": hB, "hdir": dB})
        b.add("return", 1e-3, None, rest=True)

    def _stand_for_xy(self, i, arm_right, stand):
        g, hd, _, _ = self._grip_geometry(i, stand, self.config.facing_yaw, arm_right)
        return self.body.solve_posture(g, hd, arm_right)

    def _plan_drop(self, arm_right):
        """Crate stand [2], heading, drop hand point and direction in B, trunk posture."""
        cfg = self.config
        crate = np.asarray(cfg.crate_position)
        stand = crate[:2] + np.array([cfg.crate_stand_offset, 0.0]) + cfg.position_jitter * self._rng.standard_normal(2)
        to = crate[:2] - stand
        yaw = float(np.arctan2(to[1], to[0]))
        drop_dir = np.array([0.3, 0.0, -1.0]) / np.hypot(0.3, 1.0)
        xy = crate[:2] + cfg.position_jitter * self._rng.standard_normal(2)
        candidates = [(h, f) for h in np.linspace(cfg.drop_height, cfg.drop_height + 0.4, 5) for f in (0.0, 0.3, 0.6)]
        for h, f in candidates:
            p_W = np.array([*(xy + f * (stand - xy)), crate[2] + h])
            p_B = _ToBodyFrame(p_W, stand, yaw)
            posture = self.body.solve_posture(p_B, drop_dir, arm_right)
            if posture is not None:
                return stand, yaw, p_B, drop_dir, posture
        p_B = _ToBodyFrame(np.array([*xy, crate[2] + cfg.drop_height + 0.4]), stand, yaw)
        return stand, yaw, p_B, drop_dir, np.array([cfg.lean_max, 0.0, 0.0])

    def _commit(self, b: _Builder, target, reach_start=None):
        self._segments = [s for s in self._segments if s.t1 > s.t0 or s is self._segments[-1]]
        self._segments += b.segments
        self._tl = _Timeline(self._segments)
        self._pending = list(b.events)
        self._target = target
        self._gripped = False
        self.body.reach_start_time = reach_start


class PickingOperator(_NearRobot, _Partner, _CyclePlanner):
    """A picking operator advanced by the simulator (or offline) through `update`.

    Choice: at the end of each cycle the operator picks, among the available mushrooms it can
    reach, the one of least cost: walking distance to its stand + half the hand's distance to
    it, plus `choice_temperature` times a seeded Gumbel draw (its own preference: nearest,
    varied per seed and cycle).

    Near the robot (with `hesitation_distance` d > 0 and points on the robot, its gripper and
    arm, given to `update`), the operator behaves as a person working beside a robot. A
    mushroom is *blocked* when a robot point lies within d of the rest of the reach to it: the
    segment from the operator's active hand to the mushroom's grip point (so the gripper at
    the mushroom, or the arm across the way to it). Its target is also blocked when its own
    planned motion toward it (upper body and arms, `LOOKAHEAD_S` ahead) comes within d of a
    robot point: it does not walk or reach into the robot.
    - It does not choose a blocked mushroom.
    - While walking to or reaching for its target (before the grip), when the target becomes
      blocked, it notices it after a reaction time (log-normal, median `reaction_time_s`,
      log-sd `reaction_time_sigma`, drawn per reaction); if the target is still blocked then,
      it reacts: with `switch_probability` it *switches* (a new choice from where it is, the
      blocked mushrooms left out), else it *hesitates*: it stops where it is (hand and body
      brought to rest) and waits.
    - Hesitating, it resumes the reach to the same mushroom one reaction time after the way
      has cleared (a new reach, `reach_start`), or switches after waiting `hesitation_max_s`
      with the way still blocked; it also ends when the mushroom is taken.
    - With nothing it may choose and the robot within d of its upper body, it steps
      `BACK_OFF_M` away from the robot (and back from the shelf) before it looks again.
    Reaction times: human simple reaction times are about 0.2-0.25 s and choice reaction times
    about 0.3-0.5 s (literature values: Luce, "Response Times", 1986; Hick, Q. J. Exp. Psychol.
    4:11-26, 1952); noticing a robot and deciding to wait or switch is a choice, hence the
    default median of 0.35 s with a log-sd of 0.25 (90 % of draws in 0.23-0.53 s).
    Each reaction draws from its own seeded stream (seed, reaction number), so a run is
    reproducible. Events "hesitate" (at the stop), "resume" and "switch" mark the reactions;
    `hesitation_s` totals the time spent stopped, `switches` counts the switches.

    Co-picking (with `partner_wait_s` > 0 and the robot's task given to `update` as
    `partner`): the robot holds the stipe while the operator twists the cap off. Having
    gripped the cap of its target while the robot is going for the same mushroom, the
    operator holds still (event "partner_wait") until the robot's jaws hold the stipe, and
    twists and pulls one reaction time after it sees them close (event "partner_go"); it goes
    on alone when the robot gives the mushroom up or after `partner_wait_s`. `partner_wait_s`
    totals the time it waited. (As in a hand-over between people, where the giver lets go
    only once the receiver's grip takes the load: Chan, Parker, Van der Loos and Croft,
    "Grip forces and load forces in handovers", HRI 2012.)

    Args:
        config: the operator.
        targets: [N, 3] mushroom grip points in world [m].
        approach_dirs: [N, 3] outward stipe directions (from the bag toward the cap), any norm.
        seed: seed of all randomness (default `config.seed`).
        start_time: time of the initial standing pose [s].
        history_s: how far back `pose` stays valid after updates [s] (inf keeps all).
    """

    def __init__(self, config: OperatorConfig, targets, approach_dirs, seed: Optional[int] = None,
                 start_time: float = 0.0, history_s: float = 30.0):  # fmt: skip
        targets = np.asarray(targets, dtype=float)
        approach_dirs = np.asarray(approach_dirs, dtype=float)
        if targets.ndim != 2 or targets.shape[1] != 3 or approach_dirs.shape != targets.shape:
            raise ValueError(
                f"targets and approach_dirs must both be [N, 3], got {targets.shape}, {approach_dirs.shape}"
            )
        if not (np.isfinite(targets).all() and np.isfinite(approach_dirs).all()):
            raise ValueError("targets and approach_dirs must be finite")
        n = np.linalg.norm(approach_dirs, axis=1)
        if np.any(n < 1e-9):
            raise ValueError(f"approach_dirs {np.nonzero(n < 1e-9)[0].tolist()} have zero length")
        self.config = config
        self.anthropometry: Anthropometry = config.body
        self.targets = targets.copy()
        self.approach_dirs = approach_dirs / n[:, None]
        self.joint_names = PICKING_21
        self.history_s = float(history_s)
        # Each plan draws from its own stream (seed, plan number): copies need no random state.
        self._seed = int(config.seed if seed is None else seed)
        self._n_plans = 0
        self._rng = np.random.default_rng((self._seed, 0))
        A = self.anthropometry
        self.body = PickingBody(config)  # the skeleton's forward kinematics
        self._step_length = (0.30 * A.height, 0.7 * A.hip_width)
        x0 = np.zeros(_NCH)
        x0[_ROOT] = config.start_xy
        x0[_YAW] = config.facing_yaw
        arm_right = config.handedness != "left"
        x0[_HAND], x0[_HDIR] = self.body.rest_hand_B(arm_right)
        t0 = float(start_time)
        self._segments = [_Segment(t0, t0, quintic_coefficients(x0, 0 * x0, 0 * x0, x0, 0 * x0, 0 * x0, 1.0),
                                   "idle", None, arm_right, True)]  # fmt: skip
        self._tl = _Timeline(self._segments)
        self._pending: list[OperatorEvent] = []
        self.events: list[OperatorEvent] = []
        self._t = t0
        self._target: Optional[int] = None
        self._gripped = False
        self._holding: Optional[int] = None
        self.body.reach_start_time: Optional[float] = None
        # Near the robot (class docstring): the robot's points and the active hand last seen,
        # a pending reaction (time it takes effect, target), a hesitation (target, start), when
        # the waiting operator sees the way clear (resume time), and the totals.
        self._robot: Optional[np.ndarray] = None
        self._hand: Optional[np.ndarray] = None
        self._t_now = t0
        self._notice: Optional[tuple[float, int]] = None
        self._hesitation: Optional[tuple[int, float]] = None
        self._clear_at: Optional[float] = None
        self._n_reactions = 0
        self._hesitation_done_s = 0.0
        self.switches = 0
        # Co-picking: the grip geometry of the cycle (grip point, hand direction, stipe axis,
        # stand, heading), a wait under way (target, start, when it goes on) and the total.
        self._grip_at: Optional[tuple] = None
        self._wait: Optional[tuple[int, float, Optional[float]]] = None
        self._partner_wait_done_s = 0.0

    # ----- public state -----
    @property
    def time(self) -> float:
        """Time of the last update [s]."""
        return self._t

    @property
    def current_target(self) -> Optional[int]:
        """The mushroom of the current cycle (until it is placed), or None."""
        return self._target

    @property
    def holding(self) -> Optional[int]:
        """The mushroom in the operator's hand (from grip to place), or None."""
        return self._holding

    @property
    def reach_start_time(self) -> Optional[float]:
        """Start time [s] of the current cycle's reach (may lie in the future), or None."""
        return self.body.reach_start_time

    @property
    def phase(self) -> str:
        """Phase (one of PHASES) at the last update time."""
        return self.phase_at(self._t)

    @property
    def plan_end_time(self) -> float:
        """End of the committed plan [s]; `pose` holds the final pose beyond it."""
        return self._segments[-1].t1

    @property
    def active_arm(self) -> str:
        """"right" or "left": the arm of the current cycle."""
        return "right" if self._segments[self._tl.index(self._t)].arm_right else "left"

    @property
    def hesitating(self) -> Optional[int]:
        """The mushroom the operator is waiting for (hesitating), or None."""
        return None if self._hesitation is None else self._hesitation[0]

    @property
    def hesitation_s(self) -> float:
        """Total time spent hesitating up to the last update [s] (a wait under way included)."""
        ongoing = 0.0 if self._hesitation is None else self._t - self._hesitation[1]
        return self._hesitation_done_s + max(ongoing, 0.0)

    @property
    def partner_wait_s(self) -> float:
        """Total time spent waiting for the robot's jaws (co-picking) up to the last update [s]."""
        ongoing = 0.0 if self._wait is None else self._t - self._wait[1]
        return self._partner_wait_done_s + max(ongoing, 0.0)

    def phase_at(self, t: float) -> str:
        return self._segments[self._tl.index(t)].phase

    def target_at(self, t: float) -> Optional[int]:
        return self._segments[self._tl.index(t)].target

    def pose(self, t: float) -> np.ndarray:
        """[21, 3] joint positions in world (PICKING_21 order) [m] at time t [s]."""
        return self.poses(np.array([t], dtype=float))[0]

    def poses(self, times) -> np.ndarray:
        """[H, 21, 3] joint positions along the committed plan at times [H] [s].

        Valid from `history_s` before the last update on; past the plan end the final pose
        holds (the next target is chosen only when the current cycle ends).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        if not np.isfinite(times).all():
            raise ValueError("PickingOperator.poses got non-finite times")
        if times.size and times.min() < self._segments[0].t0 - 1e-9 and len(self._segments) > 1:
            raise ValueError(
                f"PickingOperator.poses: time {times.min():.3f} s is before the kept history "
                f"(from {self._segments[0].t0:.3f} s)"
            )
        x, _, _, idx = self._tl.eval(times, need_acc=False, lib=self.config.reach_library)
        return self.body.compose(x, idx, times, self._tl.arrays)

    # ----- the simulator tick -----
    def update(self, t: float, available, robot=None, partner=None) -> list[OperatorEvent]:
        """Advance the state machine to time t [s].

        Args:
            t: current time [s], not before the last update.
            available: [N] bool, the mushrooms still on the shelf and free to pick.
            robot: [K, 3] points on the robot (its gripper and arm) in world [m], or [3] (the
                gripper), or None (no robot in view); used only with `hesitation_distance` > 0
                (class docstring, "Near the robot"); non-finite rows are ignored.
            partner: (the mushroom the robot is going for, the mushroom its jaws hold), each
                an id or None; used only with `partner_wait_s` > 0 ("Co-picking").
        Returns:
            The events whose time lies in (last update, t], in time order.
        """
        t = float(t)
        if not np.isfinite(t) or t < self._t - 1e-12:
            raise ValueError(f"PickingOperator.update: time {t} is before the last update {self._t}")
        available = np.asarray(available)
        if available.shape != (self.targets.shape[0],):
            raise ValueError(f"available must be [N={self.targets.shape[0]}] bool, got {available.shape}")
        available = available.astype(bool)
        self._robot = self._hand = None
        if robot is not None and self.config.hesitation_distance > 0:
            points = np.asarray(robot, dtype=float)
            points = points.reshape(1, -1) if points.ndim == 1 else points
            if points.ndim != 2 or points.shape[1] != 3:
                raise ValueError(f"robot must be [K, 3] points (or a [3] point), got shape {np.shape(robot)}")
            points = points[np.isfinite(points).all(axis=1)]
            if len(points):
                self._robot, self._t_now = points, t
                self._hand = self.pose(t)[_J["r_hand" if self._state(t)[3] else "l_hand"]]
        out: list[OperatorEvent] = []
        if self._target is not None and not self._gripped and not available[self._target]:
            # The target was taken before the grip: keep what already happened, re-plan from t.
            self._EndHesitation(t)
            out += self._Interrupt(t)
            self._plan_cycle(t, available)
        elif self._robot is not None:
            out += self._React(t, available)
        while True:
            while self._pending and self._pending[0].time <= t:
                e = self._pending.pop(0)
                self._apply(e)
                out.append(e)
            t_end = self._segments[-1].t1
            if t_end > t or self._pending:
                break
            self._target, self._gripped, self.body.reach_start_time = None, False, None
            self._EndHesitation(t_end)
            self._plan_cycle(t_end, available)
        out += self._PartnerStep(t, partner)
        self._t = t
        self._prune()
        return out

    # ----- internals: evaluation -----
    def _state(self, t):
        x, v, a, idx = self._tl.eval(np.array([t]), lib=self.config.reach_library)
        s = self._segments[int(idx[0])]
        return x[0], v[0], a[0], s.arm_right, s.rest

    def _truncate(self, t):
        i = int(self._tl.index(t))
        last = self._segments[i]
        self._segments = self._segments[:i] + [replace(last, t1=max(min(last.t1, t), last.t0))]
        self._tl = _Timeline(self._segments)

    def _prune(self):
        if not np.isfinite(self.history_s):
            return
        keep = [s for s in self._segments if s.t1 >= self._t - self.history_s]
        if len(keep) < len(self._segments):
            self._segments = keep or self._segments[-1:]
            self._tl = _Timeline(self._segments)

    def _apply(self, e: OperatorEvent):
        self.events.append(e)
        if e.kind == "grip":
            self._gripped, self._holding = True, e.mushroom_id
        elif e.kind == "place":
            self._holding, self._target = None, None

    def copy(self) -> "PickingOperator":
        """An independent copy (plan, events and random state)."""
        return copy.deepcopy(self)

    def __deepcopy__(self, memo):
        # Plan segments, events, config and the stacked arrays are never modified in place,
        # so copies share them; the random stream is re-created at every plan.
        new = copy.copy(self)
        new._segments = list(self._segments)
        new._pending = list(self._pending)
        new.events = list(self.events)
        return new


# ---------------------------------------------------------------------------------------------
# Offline: the synthetic picking dataset


@dataclass
class PickingSequence:
    """One operator's generated picking motion (synthetic).

    Attributes:
        joints: [T, 21, 3] PICKING_21 joint positions in world [m].
        times: [T] sample times [s] (1 / fps apart).
        phases: [T] phase label per frame (one of PHASES).
        target_ids: [T] mushroom of the current cycle per frame, -1 for none.
        events: the picking events in time order.
        fps: frame rate [Hz]; operator: the operator's name; joint_names: PICKING_21.
    """

    joints: np.ndarray
    times: np.ndarray
    phases: np.ndarray
    target_ids: np.ndarray
    events: list
    fps: float
    operator: str
    joint_names: tuple[str, ...] = PICKING_21


def generate_picking_sequence(config: OperatorConfig, targets, approach_dirs, duration_s: float,
                              fps: float = 60.0, seed: Optional[int] = None,
                              regrow_s: float = 20.0) -> PickingSequence:  # fmt: skip
    """Run a `PickingOperator` for `duration_s` [s] at `fps` [Hz]; a picked mushroom regrows
    `regrow_s` [s] after it is detached, so the operator never runs out."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    op = PickingOperator(config, targets, approach_dirs, seed=seed, history_s=np.inf)
    n = op.targets.shape[0]
    times = np.arange(int(round(duration_s * fps))) / fps
    available = np.ones(n, dtype=bool)
    regrow_at = np.full(n, np.inf)
    events = []
    for t in times:
        back = regrow_at <= t
        available[back], regrow_at[back] = True, np.inf
        for e in op.update(t, available):
            events.append(e)
            if e.kind == "detach":
                available[e.mushroom_id], regrow_at[e.mushroom_id] = False, t + regrow_s
    idx = op._tl.index(times)
    phases = np.array([op._segments[i].phase for i in idx])
    target_ids = np.array([-1 if op._segments[i].target is None else op._segments[i].target for i in idx])
    return PickingSequence(op.poses(times), times, phases, target_ids, events, float(fps), config.name)


def default_picking_layout(seed: int = 0, n_mushrooms: int = 16, bag_x=(-0.45, -0.15, 0.15, 0.45, 0.75, 1.05),
                           board_z=(0.80, 1.20), bag_radius: float = 0.10, bag_front_y: float = 0.02,
                           bag_height: float = 0.33) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """A plausible shelf of shiitake grip points: upright cylindrical bags on two boards, fruit on
    the bags' front sides, stipes from near-horizontal to 45 deg up, 2-5 cm long, gripped at
    60 % of the stipe from the bag.

    Returns:
        targets: [N, 3] grip points in world [m]; approach_dirs: [N, 3] unit outward stipe
        directions.
    """
    rng = np.random.default_rng(seed)
    bags = np.array([(x, z) for z in board_z for x in bag_x])
    if n_mushrooms < 1:
        raise ValueError(f"n_mushrooms must be positive, got {n_mushrooms}")
    which = rng.permutation(np.resize(np.arange(len(bags)), n_mushrooms))
    az = rng.uniform(-np.radians(50), np.radians(50), n_mushrooms)  # about -y around the bag axis
    elev = rng.uniform(np.radians(5), np.radians(45), n_mushrooms)
    height = rng.uniform(0.06, bag_height - 0.03, n_mushrooms)
    length = rng.uniform(0.02, 0.05, n_mushrooms)
    radial = np.stack([np.sin(az), -np.cos(az), np.zeros(n_mushrooms)], axis=1)
    centre = np.stack([bags[which, 0], np.full(n_mushrooms, bag_front_y + bag_radius), bags[which, 1]], axis=1)
    base = centre + bag_radius * radial
    base[:, 2] += height
    approach = np.cos(elev)[:, None] * radial + np.sin(elev)[:, None] * np.array([0.0, 0.0, 1.0])
    return base + 0.6 * length[:, None] * approach, approach
