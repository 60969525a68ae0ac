"""`PlannerSystem`: the receding-horizon planner as a Drake LeafSystem.

A periodic unrestricted update (default 10 Hz) runs the task logic (which mushroom, which
phase) and one receding-horizon QP (planning/mpc.py); the plan is kept in abstract state and the
output ports only sample it at the context time (the manipulation course's `Planner` pattern).

Task modes: IDLE -> APPROACH (to the pre-grasp) -> DESCEND (straight in along the grasp
approach axis) -> GRIP (close with the force setpoint) -> DETACH (pull out along the stipe)
-> CARRY (to the crate) -> RELEASE -> IDLE. RETREAT backs out to the pre-grasp and home when a
target is given up (the operator claims it, the gripper missed, the plan stalls).

Collaboration modes (`PlannerSettings.mode`):
- "independent": the robot picks mushrooms the operator is not heading for. The operator's
  target comes from `EstimateIntent` on the predicted hand paths (a mushroom is left to the
  operator when it is the likely target, or, as a floor, when a predicted hand comes within
  `operator_claim_radius`).
- "co_picking": the robot goes for the mushroom the operator's hand is heading for, on the
  grasp candidate whose approach side is away from the hand, timed to arrive at its grasp at
  the predicted hand arrival; it holds the stipe (GRIP) while the operator detaches it, then
  opens (RELEASE) and backs out (RETREAT).
- "handover": when the operator holds a picked mushroom and the predicted hand comes to rest,
  the robot meets the hand there at the predicted rest time, grips (GRIP), carries the mushroom
  to its crate (CARRY) and releases it.
Meeting times are kept by lowering the progress rate along the (time-optimal) reference: a
uniform time stretch from the fastest TOPP-RA arrival to the meeting time. Near the meeting
point the hand and forearm capsules are kept `hand_allowance` away instead of `d_safe` (the
rest of the body keeps `d_safe`).

Safety: the progress rate is also scaled by ISO/TS 15066 speed and separation monitoring
(`SeparationMonitor`: protective distance from the operator's predicted speed, the robot's
speed toward the operator, reaction and braking). When the measured clearance to the operator
drops below `d_stop` the task pauses and the arm evades (the QP tracks its own position while
the separation constraints push it away from the operator's predicted capsules); the task
resumes with hysteresis. When the QP fails, or no operator prediction exists yet, the arm
brakes to a stop and holds (HOLD). A prediction with NaN joints is replaced by the last valid
one, widened; without any valid one the arm holds.
"""

from __future__ import annotations

import copy
import enum
import logging
import time
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from hrc_planner.grasp.types import GraspCandidate
from hrc_planner.motion.types import PredictedMotion
from hrc_planner.planning.intent import EstimateIntent, IntentConfig
from hrc_planner.planning.mpc import MpcConfig, MpcProblem, OperatorPrediction, SolveMpc
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.rendezvous import (
    HandRest,
    JointSpeeds,
    MeetingRate,
    OrderGraspsAwayFrom,
    ReachArrival,
)
from hrc_planner.planning.robot_model import SphereCapsuleDistances
from hrc_planner.planning.safety import SafetyDecision, SeparationConfig, SeparationMonitor
from hrc_planner.planning.timing import TimeParameterizePath, TimedTrajectory, TimingConfig
from hrc_planner.planning.types import Intent, Plan
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import SkeletonFrame

_log = logging.getLogger(__name__)

# Mushroom status codes carried on the `mushroom_status` input.
ON_BAG, TAKEN_BY_OPERATOR, HELD_BY_ROBOT, IN_CRATE, LOST = 0, 1, 2, 3, 4


PLANNER_MODES = ("independent", "co_picking", "handover")


class Mode(enum.Enum):
    IDLE = 0
    APPROACH = 1
    DESCEND = 2
    GRIP = 3
    DETACH = 4
    CARRY = 5
    RELEASE = 6
    RETREAT = 7
    HOLD = 8  # reported in Plan.mode while braking; the task mode is kept


@dataclass
class PlannerSettings:
    """Planner settings (the scenario's `planner` block maps onto these)."""

    rate_hz: float = 10.0
    knots: int = 8
    horizon_s: float = 0.8
    d_safe: float = 0.12
    d_stop: float = 0.06
    static_margin: float = 0.005
    operator_claim_radius: float = 0.20
    velocity_scale: float = 0.6
    acceleration_scale: float = 0.5
    pregrasp_distance: float = 0.09
    lift_distance: float = 0.05
    grip_force_n: float = 15.0
    grip_time_s: float = 0.4
    release_time_s: float = 0.5
    timing_backend: str = "toppra"
    stall_timeout_s: float = 2.5  # a target is given up when the plan stops progressing
    enabled: bool = True  # false: the arm stays at home and picks nothing
    relink_s: float = 0.6  # a reference the plan lags this long is re-timed from the arm [s]
    mode: str = "independent"  # one of PLANNER_MODES
    intent: IntentConfig = field(default_factory=IntentConfig)
    # The operator's target: the most likely one once its probability reaches this.
    intent_probability: float = 0.6
    # Speed and separation monitoring. The capsules already cover the body (no intrusion
    # distance); the reaction time is one planner tick; braking along the path at 2 m/s^2.
    separation: SeparationConfig = field(
        default_factory=lambda: SeparationConfig(
            reaction_time=0.1, deceleration=2.0, intrusion_distance=0.0,
            human_uncertainty=0.02, robot_uncertainty=0.005,
        )
    )  # fmt: skip
    hand_allowance: float = 0.03  # clearance from hand and forearm at the meeting point [m]
    meeting_min_rate: float = 0.15  # slowest progress rate used to wait for a meeting time
    co_grip_timeout_s: float = 5.0  # co-picking: let go when the operator has not detached by then
    handover_standoff: float = 0.10  # grasp frame in front of the resting hand [m]
    # Independent mode: mushrooms within this distance of any predicted operator joint are left.
    operator_keepout: float = 0.0  # 0 disables the keep-out
    # Independent mode: give a target up (not only skip it when choosing) when the operator's
    # intent is on it. Off by default: the operator already leaves the robot's target alone.
    claim_by_intent: bool = False
    co_picking_reach_radius: float = 0.08  # a predicted hand path this close to a mushroom reaches it [m]
    handover_rest_tolerance: float = 0.01  # a predicted hand within this of its end is at rest [m]

    def __post_init__(self):
        if self.mode not in PLANNER_MODES:
            raise ValueError(f"PlannerSettings.mode must be one of {PLANNER_MODES}, got {self.mode!r}")
        if not (0.0 < self.intent_probability <= 1.0):
            raise ValueError(f"PlannerSettings.intent_probability must be in (0, 1], got {self.intent_probability}")
        if not (0.0 < self.hand_allowance <= self.d_safe):
            raise ValueError(f"PlannerSettings.hand_allowance must be in (0, d_safe], got {self.hand_allowance}")
        if not (0.0 < self.meeting_min_rate <= 1.0):
            raise ValueError(f"PlannerSettings.meeting_min_rate must be in (0, 1], got {self.meeting_min_rate}")


@dataclass
class TargetPlan:
    """Joint-space waypoints for one mushroom, found by IK once."""

    q_pre: np.ndarray
    descend: np.ndarray  # [M, n] pre-grasp -> grasp
    lift: np.ndarray  # [L, n] grasp -> pulled out
    opening: float
    X_WG: RigidTransform
    descend_s: float = 0.0  # duration of the descend reference at full rate [s]


@dataclass
class PlannerState:
    mode: Mode = Mode.IDLE
    evading: bool = False  # the operator is closer than d_stop: task paused, arm evades
    target: Optional[int] = None
    mode_start: float = 0.0
    reference: Optional[TimedTrajectory] = None
    tau: float = 0.0  # progress along the reference [s]
    plan: Optional[Plan] = None
    trajectory: Optional[PiecewisePolynomial] = None
    gripper: tuple = (0.0, 0.08, 0.0)  # (close, opening [m], force [N])
    detach_request: Optional[int] = None
    failed: frozenset = frozenset()
    last_progress: float = 0.0  # time the reference progress last advanced [s]
    last_prediction: Optional[PredictedMotion] = None
    target_plan: Optional[TargetPlan] = None
    intent: Intent = field(default_factory=Intent)  # the operator's target this tick
    intent_hand: Optional[str] = None  # the joint name of the hand the intent is from
    meeting_time: Optional[float] = None  # co-picking / hand-over: when the hand arrives [s]
    rate: float = 1.0  # progress rate along the reference this tick (dtau/dt)
    safety: Optional[SafetyDecision] = None
    reselect: bool = False  # RETREAT may switch straight to a new target
    lag_since: Optional[float] = None  # since when the plan has lagged its reference [s]


class PlannerSystem(LeafSystem):
    """Receding-horizon rendezvous/picking planner.

    Input ports:
        robot_state: [q (n_r), v (n_r)] of the robot model instance (arm first, then fingers).
        predicted_motion: abstract `PredictedMotion` of the operator.
        operator_skeleton: abstract `SkeletonFrame` (observed; NaN where occluded).
        grasp_candidates: abstract list[`GraspCandidate`].
        mushroom_caps: [N, 4] cap centres (x, y, z) and radii in world.
        mushroom_status: abstract np.ndarray[int] [N] (ON_BAG, TAKEN_BY_OPERATOR, ...).
    Output ports:
        desired_state: [q_d, v_d] for the robot model instance (fingers hold).
        gripper_command: [close (0/1), opening (m), force (N)].
        plan: abstract `Plan`.
        detach_request: abstract Optional[int], the mushroom the gripper is pulling off.
    """

    def __init__(
        self,
        model: PlanningModel,
        body_model: CapsuleBodyModel,
        settings: PlannerSettings,
        *,
        q_home: np.ndarray,
        X_WDrop: RigidTransform,
        num_robot_positions: int,
        finger_indices: tuple[int, int],
        mushroom_geometries: Optional[list] = None,
        grip_forces: Optional[list] = None,
    ):
        super().__init__()
        self.model = model
        self.body = body_model
        self.settings = s = settings
        self.n = model.num_arm_joints
        self.nr = num_robot_positions
        self.finger_indices = finger_indices
        self.q_home = np.asarray(q_home, dtype=float)
        self.dt = s.horizon_s / s.knots
        self.mpc = MpcConfig(
            knots=s.knots, dt=self.dt, q_lower=model.q_lower, q_upper=model.q_upper,
            v_max=model.v_max * s.velocity_scale, a_max=model.a_max * s.acceleration_scale,
            d_safe=s.d_safe, static_margin=s.static_margin,
        )  # fmt: skip
        self.timing = TimingConfig(
            velocity_limits=list(model.v_max), acceleration_limits=list(model.a_max),
            velocity_scale=0.85 * s.velocity_scale, acceleration_scale=0.6 * s.acceleration_scale,
            backend=s.timing_backend, grid_points=60,
        )  # fmt: skip
        self.slow_timing = copy.copy(self.timing)
        self.slow_timing.velocity_scale = 0.25 * s.velocity_scale
        self._targets: dict[tuple, Optional[TargetPlan]] = {}  # (mushroom, side) -> plan
        self.max_prediction_age_s = 0.5  # an unusable prediction is replaced this long at most
        # Per mushroom, its geometries in the planning model (taken out once it is picked).
        self.mushroom_geometries = mushroom_geometries or []
        # Per mushroom, the grip-force setpoint pre-set before contact [N] (else grip_force_n).
        self.grip_forces = None if grip_forces is None else [float(f) for f in grip_forces]
        self._removed: set[int] = set()
        q_drop, ok = model.SolveIK(X_WDrop, self.q_home, free_yaw=True, angle_tolerance=0.3)
        if not ok:
            raise ValueError("the crate drop pose is not reachable by the arm")
        self.q_drop = q_drop
        self.monitor = SeparationMonitor(s.separation)
        # The operator's partner capsules at a meeting point: hands and forearms.
        self._hand_capsules = np.array(
            [i for i, c in enumerate(body_model.names) if c.endswith("_hand") or c.endswith("_forearm")], int
        )
        # Diagnostics, appended by the update (read by the metrics after a run).
        self.solve_ms: list[float] = []
        self.task_ms: list[float] = []
        self.statuses: list[str] = []
        self.speed_scales: list[float] = []
        self.last_result = None  # the last tick's MpcResult

        self.robot_state = self.DeclareVectorInputPort("robot_state", 2 * num_robot_positions)
        self.predicted = self.DeclareAbstractInputPort(
            "predicted_motion", AbstractValue.Make(PredictedMotion(np.zeros(1), np.zeros((1, 1, 3)), ("x",)))
        )
        self.skeleton = self.DeclareAbstractInputPort("operator_skeleton", AbstractValue.Make(SkeletonFrame()))
        self.grasps = self.DeclareAbstractInputPort("grasp_candidates", AbstractValue.Make([]))
        self.caps = self.DeclareAbstractInputPort("mushroom_caps", AbstractValue.Make(np.zeros((0, 4))))
        self.status = self.DeclareAbstractInputPort("mushroom_status", AbstractValue.Make(np.zeros(0, int)))
        self._state = self.DeclareAbstractState(AbstractValue.Make(PlannerState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / s.rate_hz, 0.0, self._Update)
        self.DeclareVectorOutputPort("desired_state", 2 * num_robot_positions, self._CalcDesiredState)
        self.DeclareVectorOutputPort("gripper_command", 3, self._CalcGripper)
        self.DeclareAbstractOutputPort(
            "plan", lambda: AbstractValue.Make(Plan(np.zeros(1), np.zeros((1, self.n)), np.zeros(self.n))),
            self._CalcPlan,
        )
        self.DeclareAbstractOutputPort(
            "detach_request", lambda: AbstractValue.Make(None), self._CalcDetach
        )

    # ------------------------------------------------------------------ outputs
    def _CalcDesiredState(self, context, output):
        st = context.get_abstract_state(self._state).get_value()
        x = self.robot_state.Eval(context)
        q_d, v_d = x[: self.nr].copy(), np.zeros(self.nr)
        if st.trajectory is not None:
            t = context.get_time()
            q_d[: self.n] = st.trajectory.value(t)[:, 0]
            if t < st.trajectory.end_time():
                v_d[: self.n] = st.trajectory.EvalDerivative(t, 1)[:, 0]
        output.SetFromVector(np.concatenate([q_d, v_d]))

    def _CalcGripper(self, context, output):
        output.SetFromVector(np.asarray(context.get_abstract_state(self._state).get_value().gripper))

    def _CalcPlan(self, context, output):
        st = context.get_abstract_state(self._state).get_value()
        if st.plan is not None:
            output.set_value(st.plan)

    def _CalcDetach(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().detach_request)

    # ------------------------------------------------------------------ helpers
    def _Commanded(self, st: PlannerState, t: float, q_meas: np.ndarray):
        if st.trajectory is None:
            return q_meas.copy(), np.zeros(self.n)
        q = st.trajectory.value(t)[:, 0]
        v = st.trajectory.EvalDerivative(t, 1)[:, 0] if t < st.trajectory.end_time() else np.zeros(self.n)
        return q, v

    def _Reference(self, waypoints: np.ndarray, slow: bool = False) -> TimedTrajectory:
        return TimeParameterizePath(waypoints, self.slow_timing if slow else self.timing)

    def _BodyJoints(self, names, joints) -> Optional[np.ndarray]:
        """`joints` [..., J', 3] reordered to the body model's joints, or None when some are
        missing from `names`."""
        names = tuple(names)
        if names == self.body.joint_names:
            return joints
        index = {n: i for i, n in enumerate(names)}
        if not all(n in index for n in self.body.joint_names):
            return None
        return joints[..., [index[n] for n in self.body.joint_names], :]

    def _OperatorCapsules(self, st: PlannerState, context, times: np.ndarray):
        """Predicted capsules at `times` [K+1] and the prediction they come from.

        Returns (None, None) when the workcell has no operator (the port is not connected), and
        ("unknown", None) when the prediction is unusable (NaN or missing joints) and the last
        valid one is missing or older than `max_prediction_age_s`. Otherwise the last valid
        prediction stands in for an unusable one, widened by 5 cm plus 0.5 m/s times its age.
        """
        if not self.predicted.HasValue(context):  # no operator in this workcell
            return None, None
        pred: PredictedMotion = self.predicted.Eval(context)
        t = float(times[0])
        joints = self._BodyJoints(pred.joint_names, pred.joints)
        widen = 0.0
        if joints is None or not np.all(np.isfinite(joints)) or not np.all(np.isfinite(pred.times)):
            last = st.last_prediction
            if last is None or t - last.times[0] > self.max_prediction_age_s:
                return "unknown", None
            pred, widen = last, 0.05 + 0.5 * max(0.0, t - float(last.times[0]))
        else:
            if joints is not pred.joints:
                pred = PredictedMotion(pred.times, joints, self.body.joint_names, pred.spread, pred.model)
            st.last_prediction = pred
        poses = np.stack([pred.all_at(tk) for tk in times])  # [K+1, J, 3]
        a, b, r = self.body.segments(poses)
        if pred.spread is not None and np.any(np.isfinite(pred.spread)):
            widen += float(np.nanmax(pred.spread))
        return OperatorPrediction(a, b, r + widen), pred

    def _CurrentCapsules(self, context, fallback: Optional[OperatorPrediction]):
        """The operator's measured capsules (a, b [C, 3], r [C]), or the predicted ones for now
        when the observation is incomplete; None without an operator."""
        if not self.skeleton.HasValue(context):
            return None
        frame: SkeletonFrame = self.skeleton.Eval(context)
        joints = self._BodyJoints(frame.joint_names, frame.joints) if frame.joints.ndim == 2 else None
        if joints is not None and np.all(np.isfinite(joints)):
            return self.body.segments(joints)
        if fallback is not None:
            return fallback.a[0], fallback.b[0], fallback.radius
        return None

    def _Meeting(self, st: PlannerState) -> bool:
        """Whether the hand is a partner at the meeting point (its allowance replaces d_safe)."""
        if self.settings.mode == "independent":
            return False
        if self.settings.mode == "co_picking":
            return st.mode in (Mode.APPROACH, Mode.DESCEND, Mode.GRIP, Mode.RELEASE, Mode.RETREAT)
        return st.mode in (Mode.APPROACH, Mode.DESCEND, Mode.GRIP)

    def _MarginOffsets(self, st: PlannerState, n_capsules: int, margin: float, allowance: float) -> np.ndarray:
        """[C] offsets added to the capsule radii so that a constraint d >= margin keeps the
        hand capsules `allowance` away instead (zero for the rest of the body)."""
        off = np.zeros(n_capsules)
        if self._Meeting(st) and self._hand_capsules.size:
            off[self._hand_capsules[self._hand_capsules < n_capsules]] = allowance - margin
        return off

    def _Clearance(self, st, q_meas, v_cmd, current, pred) -> tuple[float, SafetyDecision]:
        """Measured clearance above the stop distance [m], and the separation monitor's verdict.

        The clearance is the robot spheres' distance to the operator's capsules less `d_stop`
        (less `hand_allowance / 2` for the hands at the meeting point). The monitor gets the
        clearance to the rest of the body (the hands are partners at the meeting point, kept
        apart by the QP's allowance), the robot's speed toward the nearest capsule (per sphere,
        along the normal, at the reference's full-rate velocity, which the rate scales) and the
        predicted speed of that capsule's joints.
        """
        s = self.settings
        if current is None:
            return np.inf, self.monitor.Evaluate(np.inf, 0.0, 0.0)
        a, b, r = current
        self.model.SetArm(q_meas)
        p_WS, J = self.model.kinematics.Calc(self.model.plant_context)
        d, nrm = SphereCapsuleDistances(p_WS, self.model.spheres.radius, a, b, r)  # [S, C]
        partner = np.zeros(d.shape[1], bool)
        if self._Meeting(st):
            partner[self._hand_capsules[self._hand_capsules < d.shape[1]]] = True
        clearance = float(d[:, ~partner].min()) - s.d_stop if (~partner).any() else np.inf
        if partner.any():
            clearance = min(clearance, float(d[:, partner].min()) - 0.5 * s.hand_allowance)
        if not (~partner).any():
            return clearance, self.monitor.Evaluate(np.inf, 0.0, 0.0)
        body = np.flatnonzero(~partner)
        dm = d[:, body]
        qd = st.reference.velocity(st.tau) if st.reference is not None and not st.evading else v_cmd
        v_S = J @ qd  # [S, 3]
        c = np.argmin(dm, axis=1)
        toward = -np.einsum("sj,sj->s", nrm[np.arange(len(c)), body[c]], v_S)
        robot_speed = float(max(0.0, toward.max()))
        human_speed = None
        if isinstance(pred, PredictedMotion):
            speeds = JointSpeeds(pred.times, pred.joints)
            nearest = self.body.capsules[int(body[np.unravel_index(np.argmin(dm), dm.shape)[1]])]
            v = [speeds[pred.joint_names.index(n)] for n in (nearest.joint_a, nearest.joint_b) if n in pred.joint_names]
            v = [x for x in v if np.isfinite(x)]
            if v:
                human_speed = float(max(v))
        separation = max(float(dm.min()) - s.d_stop, 0.0)
        return clearance, self.monitor.Evaluate(separation, robot_speed, human_speed)

    def _OperatorIntent(self, pred, grasps, caps, status) -> tuple[Intent, Optional[str]]:
        """Where the operator's hands are heading (EstimateIntent over the mushrooms on their
        bags, at their grasp points), the more confident hand; and that hand's joint name."""
        if not isinstance(pred, PredictedMotion):
            return Intent(), None
        points: dict[int, list] = {}
        for g in grasps:
            if g.mushroom_id is not None:
                points.setdefault(g.mushroom_id, []).append(g.X_WG.translation())
        ids, targets = [], []
        for m in range(len(status)):
            if status[m] != ON_BAG:
                continue
            if m in points:
                targets.append(np.mean(points[m], axis=0))
            elif m < len(caps):
                targets.append(caps[m, :3])
            else:
                continue
            ids.append(m)
        best, hand = Intent(), None
        if not ids:
            return best, hand
        for h in ("r_hand", "l_hand"):
            if h not in pred.joint_names:
                continue
            try:
                it = EstimateIntent(
                    pred.times, pred.joints[:, pred.joint_names.index(h)], np.array(targets),
                    target_ids=ids, config=self.settings.intent,
                )  # fmt: skip
            except ValueError as e:  # a malformed prediction: no intent this tick
                _log.debug("intent: %s", e)
                continue
            if it.target_id is None:
                continue
            if best.target_id is None or it.probabilities[it.target_id] > best.probabilities[best.target_id]:
                best, hand = it, h
        return best, hand

    def _OperatorTarget(self, st: PlannerState) -> Optional[int]:
        """The mushroom the operator is heading for: the intent's most likely target when it is
        confident enough and the hand is predicted to arrive there (a hand carried along by
        walking gives probabilities but no arrival)."""
        it = st.intent
        if it.target_id is None or it.expected_arrival_time is None:
            return None
        if it.probabilities.get(it.target_id, 0.0) < self.settings.intent_probability:
            return None
        return it.target_id

    def _WaypointPlan(
        self, X_WG, opening, own, seeds, *, free_yaw=False, with_lift=True, pull_out=None
    ) -> Optional[TargetPlan]:
        """IK waypoints (pre-grasp, straight approach along z_G, pull-out) for one grasp frame.

        `pull_out` [3] is the unit pull-out direction (default x_G, along the stipe toward the
        cap); `free_yaw` lets the gripper roll about z_G.

        IK runs without collision constraints (fast); each solution is then checked against
        the planning scene (`own` geometries, the grasped mushroom, excepted), and re-solved
        once with a minimum-distance constraint when it grazes the scene. None when blocked.
        """
        s = self.settings
        model = self.model
        extra = dict(free_yaw=True, angle_tolerance=0.05) if free_yaw else {}

        def solve(X, seed, margin=s.static_margin, **kwargs):
            kwargs = {**kwargs, **extra} if free_yaw else kwargs
            q, ok = model.SolveIK(X, seed, **kwargs)
            if not ok:
                return q, False
            d = model.MinDistance(q, ignore_geometries=own)
            if d >= margin:
                return q, True
            if d < -0.03:
                return q, False
            q, ok = model.SolveIK(X, q, min_distance=margin, ignore_geometries=own, **kwargs)
            return q, ok and model.MinDistance(q, ignore_geometries=own) >= margin - 1e-4

        R, p, z = X_WG.rotation(), X_WG.translation(), X_WG.rotation().col(2)
        q_grasp = None
        for seed in seeds:
            q, ok = solve(X_WG, seed, position_tolerance=0.002)
            if ok:
                q_grasp = q
                break
        if q_grasp is None:
            return None
        # Back out along the approach axis; twice the static margin away from the stipe.
        descend = []
        for f in (1.0, 0.6, 0.3, 0.0):
            X = RigidTransform(R, p - f * s.pregrasp_distance * z)
            q, ok = solve(
                X, descend[-1] if descend else q_grasp, s.static_margin * (2.0 if f > 0.5 else 1.0),
                position_tolerance=0.002,
            )  # fmt: skip
            if not ok:
                return None
            descend.append(q)
        lift = [descend[-1]]
        if with_lift:
            out = R.col(0) if pull_out is None else np.asarray(pull_out, dtype=float)
            for f in (0.5, 1.0):
                X = RigidTransform(R, p + f * (s.lift_distance * out + np.array([0.0, 0.0, 0.03])))
                q, ok = solve(X, lift[-1], angle_tolerance=0.15)
                if not ok:
                    return None
                lift.append(q)
        descend = np.array(descend)
        descend_s = self._Reference(descend, slow=True).duration
        return TargetPlan(descend[0], descend, np.array(lift), opening, X_WG, descend_s)

    def _Target(
        self, mushroom: int, grasps: list, q_seed: np.ndarray, away_from=None, accept=None
    ) -> Optional[TargetPlan]:
        """IK waypoints of the first grasp candidate on `mushroom` the arm can do cleanly.

        Candidates are tried by quality, or, with `away_from` (the operator's arm [3]), on the
        side away from the arm first; `accept(plan) -> bool` may reject a plan (then the next
        candidate is tried). Results without `accept` are cached per mushroom and side.
        """
        candidates = [g for g in grasps if g.mushroom_id == mushroom]
        ordered = OrderGraspsAwayFrom(candidates, away_from)
        key = (mushroom, None)
        if away_from is not None and ordered:
            key = (mushroom, tuple(np.round(ordered[0].X_WG.rotation().col(2), 1)))
        if accept is None and key in self._targets:
            return self._targets[key]
        start = time.perf_counter()
        own = frozenset(self.mushroom_geometries[mushroom]) if mushroom < len(self.mushroom_geometries) else frozenset()
        plan = None
        for g in ordered:
            for flip in (False, True):
                X_WG = g.X_WG
                if flip:  # the jaws are symmetric: the same grasp turned half a turn about z
                    X_WG = X_WG @ RigidTransform(RotationMatrix.MakeZRotation(np.pi))
                # The pull-out is along the stipe toward the cap (x_G before any flip).
                plan = self._WaypointPlan(
                    X_WG, g.opening, own, [q_seed, self.q_home], pull_out=g.X_WG.rotation().col(0)
                )
                if plan is not None and accept is not None and not accept(plan):
                    _log.debug("mushroom %d grasp q=%.2f flip=%s: rejected", mushroom, g.quality, flip)
                    plan = None
                if plan is not None:
                    break
                _log.debug("mushroom %d grasp q=%.2f flip=%s: blocked", mushroom, g.quality, flip)
            if plan is not None:
                break
        if accept is None:
            self._targets[key] = plan
        self.task_ms.append(1e3 * (time.perf_counter() - start))
        return plan

    def _ChooseTarget(self, st, context, q_cmd, pred_motion) -> Optional[int]:
        """Independent mode: the nearest free mushroom the operator is not heading for."""
        status = self.status.Eval(context)
        grasps: list[GraspCandidate] = self.grasps.Eval(context)
        caps = self.caps.Eval(context)
        hands = self._HandPaths(pred_motion)
        X_WB = self.model.plant.GetFrameByName("panda_link0").CalcPoseInWorld(self.model.plant_context)
        candidates = sorted({g.mushroom_id for g in grasps if g.mushroom_id is not None})
        operator_target = self._OperatorTarget(st)
        best, best_score = None, np.inf
        for m in candidates:
            if m >= len(status) or m >= len(caps) or status[m] != ON_BAG or m in st.failed:
                continue
            if m == operator_target:
                continue
            p = caps[m, :3]
            d_hand = np.min(np.linalg.norm(hands - p, axis=1)) if len(hands) else np.inf
            if d_hand < self.settings.operator_claim_radius:
                continue
            if self._InKeepout(pred_motion, p):
                continue  # the operator's body works there: the arm could not get in
            score = np.linalg.norm(p - X_WB.translation()) - 0.3 * min(d_hand, 0.8)
            if score < best_score:
                best, best_score = m, score
        return best

    @staticmethod
    def _HandPaths(pred_motion) -> np.ndarray:
        """All predicted hand positions [M, 3] (both hands, NaN rows dropped)."""
        paths = []
        if isinstance(pred_motion, PredictedMotion):
            names = pred_motion.joint_names
            for h in ("r_hand", "l_hand"):
                if h in names:
                    paths.append(pred_motion.joints[:, names.index(h), :])
        if not paths:
            return np.zeros((0, 3))
        x = np.concatenate(paths)
        return x[np.all(np.isfinite(x), axis=1)]

    def _Claimed(self, st: PlannerState, target: int, pred_motion, caps) -> bool:
        """Independent mode: the operator is heading for `target` (intent), a predicted hand
        comes within the claim radius of it (the floor), or the operator's predicted body comes
        within `operator_keepout` of it (the arm could not get in)."""
        if self.settings.claim_by_intent and self._OperatorTarget(st) == target:
            return True
        if target >= len(caps) or not isinstance(pred_motion, PredictedMotion):
            return False
        p = caps[target, :3]
        hands = self._HandPaths(pred_motion)
        if len(hands) and np.min(np.linalg.norm(hands - p, axis=1)) < self.settings.operator_claim_radius:
            return True
        return self._InKeepout(pred_motion, p)

    def _InKeepout(self, pred_motion, p: np.ndarray) -> bool:
        """Whether a finite predicted operator joint comes within `operator_keepout` of p (never
        when the keep-out is 0, its default)."""
        if self.settings.operator_keepout <= 0 or not isinstance(pred_motion, PredictedMotion):
            return False
        x = pred_motion.joints.reshape(-1, 3)
        x = x[np.all(np.isfinite(x), axis=1)]
        return bool(len(x) and np.min(np.linalg.norm(x - p, axis=1)) < self.settings.operator_keepout)

    def _CoPickingTarget(self, st, grasps, status, pred, q_cmd):
        """Co-picking: (mushroom, plan, meeting time) for the operator's target, or None."""
        if not isinstance(pred, PredictedMotion):
            return None

        def reached(m) -> bool:
            """Whether a predicted hand gets within the reach radius of m (sets the hand)."""
            points = [g.X_WG.translation() for g in grasps if g.mushroom_id == m]
            if m is None or m >= len(status) or status[m] != ON_BAG or m in st.failed or not points:
                return False
            closest = {
                h: float(np.nanmin(np.linalg.norm(pred.joints[:, pred.joint_names.index(h)] - np.mean(points, axis=0), axis=1)))
                for h in ("r_hand", "l_hand") if h in pred.joint_names
            }  # fmt: skip
            if not closest:
                return False
            st.intent_hand = min(closest, key=closest.get)
            return closest[st.intent_hand] <= self.settings.co_picking_reach_radius

        # The intent's target when a predicted hand gets there (not a hand carried along by
        # walking); else a predicted hand that comes to rest at a mushroom within the horizon.
        m = self._OperatorTarget(st)
        if not reached(m):
            m, _ = self._PredictedGrip(pred, grasps, status)
            if not reached(m):
                return None
        meeting = self._CoPickingArrival(st, pred, m, grasps)
        t_meet = pred.times[-1] if meeting is None else meeting
        # Away from the operator's arm: the elbow at the meeting (the hand itself sits on the
        # stipe, about equally far from every side).
        elbow = st.intent_hand.replace("hand", "elbow")
        arm = pred.joint_at(elbow if elbow in pred.joint_names else st.intent_hand, t_meet)
        # The pre-grasp and the grasp must leave the operator's predicted body d_safe and hand
        # and forearm the allowance, at the meeting time.
        a, b, r = self.body.segments(pred.all_at(t_meet))
        r = r + self._MarginOffsets(replace(st, mode=Mode.DESCEND), len(r), self.settings.d_safe,
                                    self.settings.hand_allowance)  # fmt: skip

        def clear_of_operator(plan: TargetPlan) -> bool:
            for q in (plan.q_pre, plan.descend[-1]):
                self.model.kinematics.SetArmPositions(self.model.plant_context, q)
                p_WS, _ = self.model.kinematics.Calc(self.model.plant_context)
                if SphereCapsuleDistances(p_WS, self.model.spheres.radius, a, b, r)[0].min() < self.settings.d_safe:
                    return False
            return True

        tp = self._Target(m, grasps, q_cmd, away_from=arm, accept=clear_of_operator)
        if tp is None:
            st.failed = st.failed | {m}
            return None
        return m, tp, meeting

    def _PredictedGrip(self, pred: PredictedMotion, grasps, status) -> tuple[Optional[int], Optional[str]]:
        """(mushroom, hand) of the earliest predicted reach that comes to rest at a mushroom on
        its bag, or (None, None)."""
        points: dict[int, list] = {}
        for g in grasps:
            if g.mushroom_id is not None and g.mushroom_id < len(status) and status[g.mushroom_id] == ON_BAG:
                points.setdefault(g.mushroom_id, []).append(g.X_WG.translation())
        best = (np.inf, None, None)
        for h in ("r_hand", "l_hand"):
            if h not in pred.joint_names:
                continue
            path = pred.joints[:, pred.joint_names.index(h)]
            for m, p in points.items():
                t = ReachArrival(pred.times, path, np.mean(p, axis=0), radius=self.settings.co_picking_reach_radius)
                if t is not None and t < best[0]:
                    best = (t, m, h)
        return best[1], best[2]

    def _CoPickingArrival(self, st: PlannerState, pred: PredictedMotion, m: int, grasps) -> Optional[float]:
        """When the intent hand's predicted reach arrives at mushroom m (at rest near its
        grasp points), else the intent's expected arrival time."""
        points = [g.X_WG.translation() for g in grasps if g.mushroom_id == m]
        if points and st.intent_hand in pred.joint_names:
            t = ReachArrival(
                pred.times, pred.joints[:, pred.joint_names.index(st.intent_hand)], np.mean(points, axis=0),
                radius=self.settings.co_picking_reach_radius,
            )  # fmt: skip
            if t is not None:
                return t
        return st.intent.expected_arrival_time

    def _HandoverMeeting(self, pred, status, q_seed) -> Optional[tuple]:
        """Hand-over: (held mushroom, plan, rest time) when the operator holds a picked mushroom
        and a predicted hand comes to rest within reach, or None.

        The grasp frame is `handover_standoff` in front of the resting hand, toward the robot's
        base, with its approach axis pointing at the hand (any roll about it).
        """
        s = self.settings
        held = [m for m in range(len(status)) if status[m] == TAKEN_BY_OPERATOR]
        if not held or not isinstance(pred, PredictedMotion):
            return None
        base = self.model.plant.GetFrameByName("panda_link0").CalcPoseInWorld(self.model.plant_context).translation()
        best = None
        for h in ("r_hand", "l_hand"):
            if h not in pred.joint_names:
                continue
            x = pred.joints[:, pred.joint_names.index(h)]
            t_rest, p = HandRest(pred.times, x, tolerance=s.handover_rest_tolerance)
            if t_rest is None:
                continue
            x0 = x[np.all(np.isfinite(x), axis=1)][0]
            offered = np.linalg.norm(x0 - base) - np.linalg.norm(p - base)
            if np.linalg.norm(p - base) > 0.8 or offered < 0.05:
                continue
            if best is None or offered > best[2]:
                best = (t_rest, p, offered)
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
        q_coarse, ok = self.model.SolveIK(X_WG, q_seed, free_yaw=True, angle_tolerance=1.2)
        seeds = [q_seed, self.q_home] + ([q_coarse] if ok else [])
        tp = self._WaypointPlan(X_WG, 0.08, frozenset(), seeds, free_yaw=True, with_lift=False)
        if tp is None:
            return None
        return held[0], tp, t_rest

    def _SetMode(self, st: PlannerState, mode: Mode, t: float) -> None:
        """Enters `mode`; its reference is built from the commanded state by `_PhaseReference`."""
        st.mode, st.mode_start, st.reference, st.tau = mode, t, None, 0.0
        st.last_progress = t

    def Tick(self, context) -> None:
        """Runs one planner update on `context` in place, at `context.get_time()`.

        For kinematic closed loops and tests that drive the planner without a Simulator (the
        periodic event runs the same update).
        """
        self._Update(context, context.get_mutable_state())

    def RestoreScene(self) -> None:
        """Puts every picked mushroom back into the planning scene (a fresh planning-model
        context), for reusing one planner, and its IK cache, over several episodes."""
        m = self.model
        m.context = m.diagram.CreateDefaultContext()
        m.plant_context = m.plant.GetMyMutableContextFromRoot(m.context)
        m.sg_context = m.scene_graph.GetMyMutableContextFromRoot(m.context)
        m.SetArm(self.q_home)
        self._removed.clear()

    # ------------------------------------------------------------------ update
    def _Initialize(self, context, state):
        st = PlannerState()
        x = self.robot_state.Eval(context)
        q = x[: self.n]
        st.trajectory = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([q, q]))
        state.get_mutable_abstract_state(self._state).set_value(st)

    def _Update(self, context, state):
        t = context.get_time()
        st: PlannerState = copy.copy(context.get_abstract_state(self._state).get_value())
        x = self.robot_state.Eval(context)
        q_meas = x[: self.n]
        fingers = x[list(self.finger_indices)]
        q_cmd, v_cmd = self._Commanded(st, t, q_meas)
        s = self.settings
        K, dt = s.knots, self.dt
        times = t + dt * np.arange(K + 1)
        status = self.status.Eval(context)
        operator, pred = self._OperatorCapsules(st, context, times)
        if isinstance(operator, str):  # an operator is there but its prediction is unusable: stop
            self._Hold(st, t, q_cmd, v_cmd, "no_prediction")
            state.get_mutable_abstract_state(self._state).set_value(st)
            return
        st.intent, st.intent_hand = self._OperatorIntent(pred, self.grasps.Eval(context), self.caps.Eval(context), status)

        # Safety layer: measured clearance to the operator's current capsules. Below d_stop the
        # task pauses and the arm evades (the QP below pushes it away from the predicted
        # capsules while holding its place otherwise); it resumes with some hysteresis. Above
        # it, speed and separation monitoring scales the progress rate along the reference.
        current = self._CurrentCapsules(context, operator)
        clearance, st.safety = self._Clearance(st, q_meas, v_cmd, current, pred)
        was_evading = st.evading
        st.evading = clearance < (0.03 if st.evading else 0.0)
        if was_evading and not st.evading:
            st.reference = None  # resume the phase from where the evasion left the arm

        if not st.evading:
            self._Task(st, context, t, q_cmd, q_meas, fingers, status, pred)
        self._SyncScene(status)
        if self._Meeting(st) and operator is not None:
            operator = OperatorPrediction(
                operator.a, operator.b,
                operator.radius + self._MarginOffsets(st, len(operator.radius), s.d_safe, s.hand_allowance),
            )  # fmt: skip

        # Progress rate: the meeting time stretches the reference, the monitor slows it.
        rate = 1.0
        if st.reference is not None and not st.evading:
            remaining = max(st.reference.duration - st.tau, 0.0)
            if st.mode == Mode.APPROACH and st.target_plan is not None and s.mode != "independent":
                remaining += st.target_plan.descend_s
            if st.meeting_time is not None and st.mode in (Mode.APPROACH, Mode.DESCEND):
                rate = MeetingRate(remaining, st.meeting_time - t, min_rate=s.meeting_min_rate)
            if st.safety is not None:
                rate *= st.safety.speed_scale
        st.rate = rate
        self.speed_scales.append(1.0 if st.safety is None else st.safety.speed_scale)

        # Motion layer: one receding-horizon QP along the phase's reference.
        if st.evading or st.reference is None:
            q_ref = np.repeat(q_cmd[None], K + 1, 0)
        else:
            q_ref = st.reference.sample_positions(st.tau + rate * dt * np.arange(K + 1))
        q_guess = np.stack([st.trajectory.value(tk)[:, 0] for tk in times]) if st.trajectory is not None else (
            np.repeat(q_cmd[None], K + 1, 0)
        )  # fmt: skip
        ignore = frozenset()
        if st.target is not None and st.target < len(self.mushroom_geometries) and st.mode in (
            Mode.DESCEND, Mode.GRIP, Mode.DETACH, Mode.CARRY, Mode.RELEASE
        ):  # fmt: skip
            ignore = frozenset(self.mushroom_geometries[st.target])
        problem = MpcProblem(
            q0=q_cmd, v0=v_cmd, q_ref=q_ref, q_guess=q_guess, operator=operator,
            static=lambda q: self.model.StaticLinearization(
                q, max_distance=self.mpc.static_margin + self.mpc.static_activation,
                ignore_geometries=ignore,
            ),
        )  # fmt: skip
        result = SolveMpc(problem, self.mpc, self.model.kinematics, self.model.plant_context)
        self.last_result = result
        self.solve_ms.append(result.solve_ms)
        self.statuses.append(result.status)
        if result.status.startswith("solver") or result.status == "nan_state":
            self._Hold(st, t, q_cmd, v_cmd, result.status, result.solve_ms)
            state.get_mutable_abstract_state(self._state).set_value(st)
            return
        # A plan whose separation slack is not ~0 is still the QP's best effort to move away;
        # it is executed and reported as "separation_violated".
        st.trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            times, result.q.T, v_cmd, np.zeros(self.n)
        )
        # Progress: advance along the reference only while the plan keeps up with it.
        if st.reference is not None and not st.evading:
            tick = 1.0 / s.rate_hz
            lag = np.linalg.norm(st.trajectory.value(t + tick)[:, 0] - st.reference.value(st.tau + rate * tick))
            if lag < 0.15:
                tau = min(st.tau + rate * tick, st.reference.duration)
                end = st.reference.value(st.reference.duration)
                if (s.mode == "independent" or tau > st.tau + 1e-9
                        or np.linalg.norm(st.trajectory.value(t + tick)[:, 0] - end) < 0.01):
                    st.last_progress = t
                st.tau = tau
                st.lag_since = None
            else:
                # Held back (a slowed stretch, an obstacle): after `relink_s`, the phase's
                # reference is re-timed from where the arm is; a blocked arm still stalls.
                st.lag_since = t if st.lag_since is None else st.lag_since
                if t - st.lag_since >= s.relink_s:
                    st.reference, st.tau, st.lag_since = self._PhaseReference(st, q_cmd), 0.0, None
            if st.safety is not None and st.safety.stop:
                st.last_progress = t  # waiting for the operator is not a stall
        meeting = None
        if st.mode in (Mode.APPROACH, Mode.DESCEND) and st.reference is not None:
            remaining = st.reference.duration - st.tau
            if st.mode == Mode.APPROACH and st.target_plan is not None and s.mode != "independent":
                remaining += st.target_plan.descend_s
            meeting = t + remaining / max(rate, 1e-3)
        status_text = result.status
        if result.status == "ok" and st.safety is not None and st.safety.reason in ("scaled", "too_close"):
            status_text = f"ok_ssm_{st.safety.reason}"
        st.plan = Plan(
            times=times, q=result.q, v0=v_cmd, target_id=st.target,
            mode="EVADE" if st.evading else st.mode.name, status=status_text,
            meeting_time=meeting, solve_ms=result.solve_ms,
            ee_path=np.array([self.model.X_WG(qk).translation() for qk in result.q]),
        )  # fmt: skip
        state.get_mutable_abstract_state(self._state).set_value(st)

    def _PhaseReference(self, st: PlannerState, q_cmd: np.ndarray) -> Optional[TimedTrajectory]:
        """The reference of the current phase, from the commanded configuration."""
        tp = st.target_plan
        if st.mode == Mode.APPROACH and tp is not None:
            return self._Reference(np.vstack([q_cmd, tp.q_pre]))
        if st.mode == Mode.DESCEND and tp is not None:
            return self._Reference(np.vstack([q_cmd, tp.descend[1:]]), slow=True)
        if st.mode == Mode.DETACH and tp is not None:
            return self._Reference(np.vstack([q_cmd, tp.lift[1:]]), slow=True)
        if st.mode == Mode.CARRY:
            return self._Reference(self._ViaHomeIfBlocked(q_cmd, self.q_drop, st))
        if st.mode == Mode.RETREAT or (st.mode == Mode.IDLE and np.linalg.norm(q_cmd - self.q_home) > 1e-3):
            if tp is not None and st.mode == Mode.RETREAT and np.linalg.norm(q_cmd - tp.descend[-1]) < 0.05:
                # Out the way it came in: back along the approach axis, then home.
                return self._Reference(np.vstack([q_cmd, tp.descend[::-1][1:], self.q_home]), slow=False)
            return self._Reference(np.vstack([q_cmd, self.q_home]))
        return None  # GRIP and RELEASE hold still, IDLE waits at home

    def _ViaHomeIfBlocked(self, q_a: np.ndarray, q_b: np.ndarray, st: PlannerState) -> np.ndarray:
        """Waypoints [M, n] from q_a to q_b: straight in joint space when that path keeps the
        static margin (checked at 12 points, the held mushroom excepted), else through home."""
        ignore = frozenset()
        if st.target is not None and st.target < len(self.mushroom_geometries):
            ignore = frozenset(self.mushroom_geometries[st.target])
        for q in np.linspace(q_a, q_b, 12)[1:-1]:
            if self.model.MinDistance(q, ignore_geometries=ignore) < self.settings.static_margin:
                return np.vstack([q_a, self.q_home, q_b])
        return np.vstack([q_a, q_b])

    def _Task(self, st, context, t, q_cmd, q_meas, fingers, status, pred) -> None:
        """Task modes: picks the target and moves between phases (module docstring)."""
        s = self.settings
        grasps = self.grasps.Eval(context)
        caps = self.caps.Eval(context)
        target = st.target
        tp = st.target_plan if target is not None else None
        done = st.reference is not None and st.tau >= st.reference.duration - 1e-6
        # The commanded arm is at the reference's end (not held short by a constraint).
        # Independent mode starts the next phase from wherever the reference's end left the arm
        # (the next reference starts from there); meeting modes must be at the meeting pose.
        at_end = done and (
            s.mode == "independent" or np.linalg.norm(q_cmd - st.reference.value(st.reference.duration)) < 0.01
        )
        error = np.linalg.norm(q_meas - q_cmd)
        stalled = st.reference is not None and t - st.last_progress > s.stall_timeout_s
        mode = s.mode

        def give_up(failed: bool, keep_plan: bool = False):
            # From APPROACH the arm is clear of the bags: it may head for another target at once.
            st.reselect = st.mode == Mode.APPROACH
            if failed:
                st.failed = st.failed | {target}
            st.target = None
            if not keep_plan:
                st.target_plan = None
            st.meeting_time = None
            st.gripper = (0.0, 0.08, 0.0)
            self._SetMode(st, Mode.RETREAT, t)

        def start(m, plan, meeting):
            st.target, st.target_plan, st.meeting_time = m, plan, meeting
            st.reselect = False
            st.gripper = (0.0, min(plan.opening, 0.08), 0.0)
            self._SetMode(st, Mode.APPROACH, t)

        if st.mode == Mode.IDLE:
            st.gripper = (0.0, 0.08, 0.0)
            st.target_plan, st.meeting_time = None, None
            if not s.enabled:
                pass  # the operator works alone
            elif mode == "co_picking":
                chosen = self._CoPickingTarget(st, grasps, status, pred, q_cmd)
                if chosen is not None:
                    start(*chosen)
            elif mode == "handover":
                chosen = self._HandoverMeeting(pred, status, q_cmd)
                if chosen is not None:
                    start(*chosen)
            else:
                m = self._ChooseTarget(st, context, q_cmd, pred)
                if m is not None and (plan := self._Target(m, grasps, q_cmd)) is not None:
                    start(m, plan, None)
                elif m is not None:
                    st.failed = st.failed | {m}
        elif mode == "independent" and st.mode in (Mode.APPROACH, Mode.DESCEND) and (
            status[target] != ON_BAG or self._Claimed(st, target, pred, caps)
        ):
            give_up(failed=False)  # the operator has it
        elif mode == "co_picking" and st.mode in (Mode.APPROACH, Mode.DESCEND) and status[target] != ON_BAG:
            give_up(failed=False, keep_plan=True)  # the operator was quicker
        elif mode == "handover" and st.mode in (Mode.APPROACH, Mode.DESCEND) and (
            status[target] != TAKEN_BY_OPERATOR or not self._HandStillThere(st, pred)
        ):
            give_up(failed=False)  # the hand went elsewhere
        elif st.mode in (Mode.APPROACH, Mode.DESCEND, Mode.DETACH) and stalled:
            give_up(failed=True)  # blocked
        elif st.mode == Mode.APPROACH and at_end and error < 0.01:
            self._SetMode(st, Mode.DESCEND, t)
        elif st.mode == Mode.DESCEND and at_end and error < 0.004:
            force = self.grip_forces[target] if self.grip_forces is not None else s.grip_force_n
            st.gripper = (1.0, tp.opening, force)
            self._SetMode(st, Mode.GRIP, t)
        elif st.mode == Mode.GRIP and mode == "co_picking":
            # Hold the stipe while the operator detaches it; then let go.
            if status[target] != ON_BAG or t - st.mode_start >= s.co_grip_timeout_s:
                st.gripper = (0.0, min(tp.opening, 0.08), 0.0)
                self._SetMode(st, Mode.RELEASE, t)
        elif st.mode == Mode.GRIP and t - st.mode_start >= s.grip_time_s:
            if fingers.sum() < 0.002:  # closed on nothing
                give_up(failed=True)
            elif mode == "handover":
                self._SetMode(st, Mode.CARRY, t)
            else:
                st.detach_request = target
                self._SetMode(st, Mode.DETACH, t)
        elif st.mode == Mode.DETACH and done:
            if status[target] == HELD_BY_ROBOT:
                self._SetMode(st, Mode.CARRY, t)
            else:  # pulled out to the end without the stipe breaking away: let go
                give_up(failed=True)
        elif st.mode == Mode.CARRY and done and error < 0.02:
            st.gripper = (0.0, 0.08, 0.0)
            self._SetMode(st, Mode.RELEASE, t)
        elif st.mode == Mode.RELEASE and t - st.mode_start >= s.release_time_s:
            if mode == "co_picking":
                st.target = None
                st.meeting_time = None
                self._SetMode(st, Mode.RETREAT, t)  # back out along the approach, then home
            else:
                st.target, st.target_plan = None, None
                self._SetMode(st, Mode.IDLE, t)
        elif st.mode == Mode.RETREAT and done:
            st.target_plan = None
            self._SetMode(st, Mode.IDLE, t)
        elif st.mode == Mode.RETREAT and st.reselect and mode == "independent":
            m = self._ChooseTarget(st, context, q_cmd, pred)
            if m is not None and (plan := self._Target(m, grasps, q_cmd)) is not None:
                start(m, plan, None)
        if st.mode not in (Mode.DETACH, Mode.CARRY) or mode == "handover":
            st.detach_request = None
        if mode != "independent" and st.mode in (Mode.APPROACH, Mode.DESCEND):
            self._RefreshMeeting(st, pred, grasps)
        if st.reference is None:
            st.reference = self._PhaseReference(st, q_cmd)
            st.tau, st.last_progress = 0.0, t

    def _RefreshMeeting(self, st: PlannerState, pred, grasps) -> None:
        """Updates the meeting time from this tick's prediction (receding horizon)."""
        if self.settings.mode == "co_picking":
            if st.intent.target_id == st.target and isinstance(pred, PredictedMotion):
                t = self._CoPickingArrival(st, pred, st.target, grasps)
                if t is not None:
                    st.meeting_time = t
        elif self.settings.mode == "handover":
            rest = self._HandRestNear(st, pred)
            if rest is not None:
                st.meeting_time = rest

    def _HandRestNear(self, st: PlannerState, pred) -> Optional[float]:
        """Hand-over: the predicted rest time of the hand that rests near the planned meeting
        point, or None."""
        if st.target_plan is None or not isinstance(pred, PredictedMotion):
            return None
        s = self.settings
        X = st.target_plan.X_WG
        meet = X.translation() + s.handover_standoff * X.rotation().col(2)  # the hand
        for h in ("r_hand", "l_hand"):
            if h in pred.joint_names:
                t_rest, p = HandRest(pred.times, pred.joints[:, pred.joint_names.index(h)],
                                     tolerance=s.handover_rest_tolerance)  # fmt: skip
                if p is not None and np.linalg.norm(p - meet) < 0.08:
                    return t_rest
        return None

    def _HandStillThere(self, st: PlannerState, pred) -> bool:
        return not isinstance(pred, PredictedMotion) or self._HandRestNear(st, pred) is not None

    def _SyncScene(self, status) -> None:
        """Takes mushrooms that left their bags out of the planning model's scene."""
        for m in range(min(len(status), len(self.mushroom_geometries))):
            if status[m] != ON_BAG and m not in self._removed:
                self.model.RemoveFromScene(self.mushroom_geometries[m])
                self._removed.add(m)

    def _Hold(self, st: PlannerState, t, q_cmd, v_cmd, status: str, solve_ms: float = 0.0):
        """Brakes to a stop at the commanded configuration and holds it."""
        stop_time = max(0.15, float(np.max(np.abs(v_cmd) / np.maximum(self.mpc.a_max, 1e-6))))
        q_stop = q_cmd + 0.5 * v_cmd * stop_time
        q_stop = np.clip(q_stop, self.mpc.q_lower, self.mpc.q_upper)
        st.trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            [t, t + stop_time], np.column_stack([q_cmd, q_stop]), v_cmd, np.zeros(self.n)
        )
        K = self.settings.knots
        st.plan = Plan(
            times=t + self.dt * np.arange(K + 1), q=np.repeat(q_stop[None], K + 1, 0), v0=v_cmd,
            target_id=st.target, mode=Mode.HOLD.name, status=status, solve_ms=solve_ms,
        )  # fmt: skip
