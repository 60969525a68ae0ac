"""`PlannerConfig`: the planner's settings, and the scenario's `planner:` block as it is.

Every field can be set from a scenario YAML (`planner: {d_safe: 0.15, separation:
{deceleration: 3.0}}`); `validate(key)` checks them once and names the dotted key of the first
bad value. The QP's and the time parameterisation's own configs are derived from these by the
planner core (planning/core.py); nothing is copied by hand.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads the field types.

import dataclasses as dc
import math

from hrc_planner.planning.intent import IntentConfig
from hrc_planner.planning.safety import SeparationConfig

# The collaboration strategies (planning/strategies.py registers one class per name).
PLANNER_MODES = ("independent", "co_picking", "handover")
TIMING_BACKENDS = ("toppra", "drake")


def _DefaultSeparation() -> SeparationConfig:
    # The capsules already cover the body (no intrusion distance); the reaction time is one
    # planner tick; braking along the path at 2 m/s^2.
    return SeparationConfig(
        reaction_time=0.1, deceleration=2.0, intrusion_distance=0.0, human_uncertainty=0.02,
        robot_uncertainty=0.005,
    )  # fmt: skip


@dc.dataclass
class PlannerConfig:
    """Receding-horizon planner settings (the scenario's `planner:` block).

    Attributes:
        mode: the collaboration strategy, one of PLANNER_MODES.
        enabled: false: the arm stays at home and picks nothing (the manual policy).
        rate_hz: planner ticks per second.
        knots, horizon_s: QP knots over the horizon [s].
        d_safe: robot-operator clearance kept at every knot time [m].
        d_stop: below this measured clearance the task pauses and the arm evades [m].
        static_margin: clearance from shelf, bags, crates and mushrooms [m].
        velocity_scale, acceleration_scale: fractions of the joint limits used by the QP and
            by the free-space time parameterisation (at the stipe it uses 0.25 and 0.6 of these).
        timing_backend: TOPP-RA backend, "toppra" (package) or "drake".
        collision_threads: threads of the path layer's collision checks (paths.PathConfig
            threads): the same paths with any number, sooner with more cores.
        pregrasp_distance: approach stand-off along the grasp approach axis [m].
        lift_distance: pull-out distance along the stipe axis after gripping [m].
        grip_force_n: grip setpoint used when the workcell gives none per mushroom [N].
        grip_time_s: time the gripper closes before pulling [s].
        release_time_s: time the gripper opens over the crate [s].
        stall_timeout_s: a target is given up when the plan stops progressing this long [s].
        relink_s: a reference the plan lags this long is re-timed from the arm [s].
        retry_after_s: a target given up (blocked, a stand-off, an empty grip) is tried again
            after this long, the operator and the arm having moved on [s].
        max_attempts: a mushroom is given up for good after this many tries (>= 1).
        max_prediction_age_s: an unusable (NaN) prediction is replaced by the last valid one,
            widened, for at most this long; then the arm holds [s].
        operator_claim_radius: independent mode: mushrooms within this distance of a predicted
            hand are left to the operator [m].
        operator_keepout: independent mode: mushrooms within this distance of any predicted
            operator joint are left (0 disables the keep-out) [m].
        claim_by_intent: independent mode: give a target up (not only skip it when choosing)
            when the operator's intent is on it.
        intent: the goal-inference model (planning/intent.py).
        intent_probability: the operator's target is the most likely one once its probability
            reaches this.
        separation: speed and separation monitoring after ISO/TS 15066 (planning/safety.py).
        hand_allowance: clearance from hand and forearm at a meeting point [m].
        meeting_min_rate: slowest progress rate used to wait for a meeting time.
        co_grip_timeout_s: co-picking: let go when the operator has not detached by then [s].
        co_picking_reach_radius: a predicted hand path this close to a mushroom reaches it [m].
        co_picking_lead_s: co-picking: the operator's target is taken from its intent only
            when the hand is predicted there within this time (a hand carried along by walking
            points at far mushrooms it reaches much later, or never) [s].
        co_picking_retry_s: co-picking: a mushroom no clean meeting was found for (the
            operator's body in the way as predicted then) is tried again after this long [s].
        handover_standoff: grasp frame in front of the resting hand [m].
        handover_rest_tolerance: a predicted hand within this of its end is at rest [m].
        release_clearance: the carried mushroom's lowest point is lowered to this height above
            the crate's floor or the mushrooms already in it before the gripper opens [m].
        spread_sigmas: the operator's capsules are widened, in the QP and the certification
            gate, by this many times the prediction's spread (1-sigma per axis, per joint and
            time) at each knot or sample time; 0 ignores the spread.
        spread_window_s: the QP's capsules carry the spread this far ahead (about a tick and
            the braking the gate certifies) and that value beyond [s].
    """

    mode: str = "independent"
    enabled: bool = True
    rate_hz: float = 10.0
    knots: int = 8
    horizon_s: float = 0.8
    d_safe: float = 0.12
    d_stop: float = 0.06
    static_margin: float = 0.005
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    timing_backend: str = "toppra"
    collision_threads: int = 1
    pregrasp_distance: float = 0.09
    lift_distance: float = 0.05
    grip_force_n: float = 15.0
    grip_time_s: float = 0.3
    release_time_s: float = 0.3
    stall_timeout_s: float = 2.5
    relink_s: float = 0.6
    retry_after_s: float = 6.0
    max_attempts: int = 3
    max_prediction_age_s: float = 0.5
    operator_claim_radius: float = 0.20
    operator_keepout: float = 0.0
    claim_by_intent: bool = False
    intent: IntentConfig = dc.field(default_factory=IntentConfig)
    intent_probability: float = 0.6
    separation: SeparationConfig = dc.field(default_factory=_DefaultSeparation)
    hand_allowance: float = 0.03
    meeting_min_rate: float = 0.15
    co_grip_timeout_s: float = 5.0
    co_picking_reach_radius: float = 0.08
    co_picking_lead_s: float = 2.5
    co_picking_retry_s: float = 0.5
    handover_standoff: float = 0.10
    handover_rest_tolerance: float = 0.01
    release_clearance: float = 0.012
    spread_sigmas: float = 1.0
    spread_window_s: float = 0.4

    @property
    def dt(self) -> float:
        """Knot spacing [s]."""
        return self.horizon_s / self.knots

    def validate(self, key: str = "planner") -> None:
        """Raises ValueError naming `key`.field for the first setting out of range."""

        def check(cond: bool, name: str, msg: str) -> None:
            if not cond:
                raise ValueError(f"{key}.{name}: {msg}")

        for f in dc.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float):
                check(math.isfinite(v), f.name, f"must be finite, got {v}")
        check(self.mode in PLANNER_MODES, "mode", f"must be one of {PLANNER_MODES}")
        check(self.rate_hz >= 1, "rate_hz", "must be >= 1 Hz")
        check(3 <= self.knots <= 40, "knots", "must be in [3, 40]")
        check(self.horizon_s > 0, "horizon_s", "must be > 0")
        check(0 < self.d_stop < self.d_safe, "d_stop", "must be in (0, d_safe)")
        check(self.static_margin >= 0, "static_margin", "must be >= 0")
        check(1 <= self.collision_threads <= 64, "collision_threads", "must be in [1, 64]")
        check(0 < self.velocity_scale <= 1, "velocity_scale", "in (0, 1]")
        check(0 < self.acceleration_scale <= 1, "acceleration_scale", "in (0, 1]")
        check(self.timing_backend in TIMING_BACKENDS, "timing_backend", f"one of {TIMING_BACKENDS}")
        for name in ("pregrasp_distance", "lift_distance", "grip_force_n", "grip_time_s",
                     "release_time_s", "stall_timeout_s", "relink_s", "retry_after_s", "co_grip_timeout_s",
                     "co_picking_reach_radius", "co_picking_lead_s", "co_picking_retry_s", "handover_standoff", "handover_rest_tolerance",
                     "release_clearance"):  # fmt: skip
            check(getattr(self, name) > 0, name, "must be > 0")
        for name in ("max_prediction_age_s", "operator_claim_radius", "operator_keepout", "spread_sigmas",
                     "spread_window_s"):
            check(getattr(self, name) >= 0, name, "must be >= 0")
        check(isinstance(self.max_attempts, int) and self.max_attempts >= 1, "max_attempts", "must be an integer >= 1")
        check(0.0 < self.intent_probability <= 1.0, "intent_probability", "must be in (0, 1]")
        check(0.0 < self.hand_allowance <= self.d_safe, "hand_allowance", "must be in (0, d_safe]")
        check(0.0 < self.meeting_min_rate <= 1.0, "meeting_min_rate", "must be in (0, 1]")
        for name, cls in (("intent", IntentConfig), ("separation", SeparationConfig)):
            try:
                getattr(self, name).__post_init__()  # the block's own checks
            except ValueError as e:
                text = str(e)
                if text.startswith(cls.__name__ + "."):  # "SeparationConfig.deceleration must ..."
                    field, _, rest = text[len(cls.__name__) + 1:].partition(" ")
                    raise ValueError(f"{key}.{name}.{field}: {rest}") from None
                raise ValueError(f"{key}.{name}: {text}") from None
