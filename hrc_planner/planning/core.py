"""`PlannerCore`: one planner tick as a function of (state, observation), without a Diagram.

Each tick:
1. the operator view: capsules predicted for the knot times (a NaN prediction is replaced by
   the last valid one, widened; without one the arm brakes and holds), the operator's intent;
2. safety: the measured clearance to the operator's current capsules. Within 3 cm of `d_stop`
   the task pauses and the arm evades (the QP below pushes it away from the predicted capsules while
   holding its place otherwise); it resumes with hysteresis. Above it, speed and separation
   monitoring after ISO/TS 15066 scales the progress rate along the reference;
3. the task state machine and the collaboration strategy (planning/task.py, strategies.py);
4. one receding-horizon QP along the phase's reference (planning/mpc.py); meeting times are
   kept by lowering the progress rate (a uniform time stretch from the fastest TOPP-RA
   arrival to the meeting time); near a meeting point the hand and forearm capsules are kept
   `hand_allowance` away instead of `d_safe`. A failed solve brakes and holds (HOLD).

`Step` returns a new `PlannerState`; the one it is given is left as it was.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Optional, Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial

from hrc_planner.planning.certify import AT_GRASP_MODES, HELD_MODES, BrakeAlong, BrakingTime, Certify, MeasuredFingers
from hrc_planner.planning import release
from hrc_planner.planning.mpc import MpcConfig, MpcProblem, OperatorPrediction, SolveMpc
from hrc_planner.planning.operator_view import UNKNOWN, OperatorView
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.rendezvous import MeetingRate
from hrc_planner.planning.safety import SeparationMonitor
from hrc_planner.planning.settings import PlannerConfig
from hrc_planner.planning.strategies import MakeStrategy, OperatorIntent, Rescan, Retry
from hrc_planner.planning.task import PhaseReference, Reroute, StepEvading, StepTask
from hrc_planner.planning.types import ON_ITS_BAG, Mode, Observation, Plan, PlannerState
from hrc_planner.planning.waypoints import HeldSpheres, Waypoints
from hrc_planner.skeleton.body import CapsuleBodyModel

# Modes in which the target's own geometry is out of the static scene (between the pads, or in the hand).
_HOLDING = AT_GRASP_MODES + HELD_MODES
# The arm evades when the measured clearance above `d_stop` falls below EVADE_ENTER_M, and
# resumes its task once it is above EVADE_EXIT_M [m].
EVADE_ENTER_M = 0.03
EVADE_EXIT_M = 0.06
# Modes whose straight reference the arm keeps to exactly (no evasion sideways): the pads
# around a stipe (DESCEND, GRIP, DETACH) or a mushroom lowered into the crate (LOWER, RELEASE);
# a meeting with the operator's hand (co-picking's DESCEND) keeps its hand rows.
_ON_THE_PATH = (Mode.DESCEND, Mode.GRIP, Mode.DETACH, Mode.LOWER, Mode.RELEASE)

# A plan the gate refuses for a static contact is solved again this many times, its distances
# linearised at the refused plan (a second step of sequential convex programming).
STATIC_RELINEARIZATIONS = 1

# IK starts searched for the arm's configuration over the crate: home turned about the base to
# this many angles, and this many seeded random configurations.
DROP_IK_TURNS = 8
DROP_IK_SEEDS = 4
# The planned paths' keep-out over the robot crate's inside reaches this far above its rim [m].
CRATE_KEEP_OUT_M = 0.01


def DropConfiguration(model: PlanningModel, X_WDrop: RigidTransform, q_home: np.ndarray, *, margin: float,
                      seeds: int = DROP_IK_SEEDS) -> np.ndarray:  # fmt: skip
    """The arm configuration at the drop pose over the crate, where the arm waits between picks
    (the first of `DropConfigurations`)."""
    return DropConfigurations(model, X_WDrop, q_home, margin=margin, seeds=seeds)[0]


def DropConfigurations(model: PlanningModel, X_WDrop: RigidTransform, q_home: np.ndarray, *, margin: float,
                       seeds: int = DROP_IK_SEEDS) -> list[np.ndarray]:  # fmt: skip
    """The arm configurations at the drop pose over the crate: first the one the arm waits at
    between picks, then, where the IK has one, the best with the wrist (the last joint) turned
    the other way, by more than a quarter turn (the pose turned half a turn about the approach
    axis): a carry whose grasp has the wrist turned that way goes there instead, a second or
    more of wrist travel less.

    The IK has many solutions there (the elbow up or down, the wrist turned either way), and the
    one nearest the seed in joint space may be a second or more of wrist travel from the shelf
    each way. Of the solutions from `q_home` turned about the base to `DROP_IK_TURNS`
    angles and from `seeds` seeded random configurations, for
    the drop pose and for it turned half a turn about the approach axis (the jaws are symmetric,
    and so is the crate's footprint), the one at least `margin` from the scene with the shortest
    travel time to `q_home` at the joints' speed limits (to 10 ms; then the nearest in joint
    space) is kept: home faces the shelf, where every carry comes from and every approach goes
    to. Failing that, the drop pose at any yaw.

    Raises:
        ValueError: the drop pose is out of the arm's reach.
    """
    q_home = np.asarray(q_home, dtype=float)
    starts = []
    for angle in np.linspace(-np.pi, np.pi, DROP_IK_TURNS, endpoint=False):  # home turned about the base
        q = q_home.copy()
        q[0] = np.clip(angle, model.q_lower[0], model.q_upper[0])
        starts.append(q)
    rng = np.random.default_rng(0)  # the same candidates every time: the hub is part of the scenario
    starts += [rng.uniform(model.q_lower, model.q_upper) for _ in range(seeds)]
    v = np.maximum(model.v_max, 1e-6)
    found = []
    for turn in (0.0, np.pi):
        X = X_WDrop @ RigidTransform(RotationMatrix.MakeZRotation(turn))
        for q0 in starts:
            q, ok = model.SolveIK(X, q0, angle_tolerance=0.1)
            if not ok or model.MinDistance(q) < margin:
                continue
            # The travel time, then the joint-space distance (of solutions equally far in time).
            found.append(((round(float(np.max(np.abs(q - q_home) / v)), 2), float(np.linalg.norm(q - q_home))), q))
    if not found:
        best, ok = model.SolveIK(X_WDrop, q_home, free_yaw=True, angle_tolerance=0.3)
        if not ok:
            raise ValueError("the crate drop pose is not reachable by the arm")
        return [best]
    found.sort(key=lambda kq: kq[0])
    best = found[0][1]
    turned = [q for _, q in found if abs(q[-1] - best[-1]) > 0.5 * np.pi]
    return [best] + turned[:1]


class PlannerCore:
    """The receding-horizon rendezvous/picking planner's logic.

    Args:
        model: the planner's own model of the robot and the static scene.
        body_model: the operator's capsule body.
        settings: the planner settings (validated here).
        q_home: [n] home configuration of the arm.
        X_WDrop: gripper pose over the crate where the robot lets go.
        mushroom_geometries: per mushroom, its geometry ids in the planning model.
        grip_forces: per mushroom, the grip-force setpoint pre-set before contact [N] (else
            `settings.grip_force_n`).
        carry_forces: per mushroom, the grip once its stipe has come off, for the carry and the
            lowering into the crate [N] (else the grip force is kept): the pull-off needs
            several times the squeeze that carrying needs, and a held stipe kept at the pull's
            squeeze is pressed harder the longer it is carried (pad pressure, control/README.md).
        crate_box: (lo, hi) [3] the robot crate's inside (floor at lo z), where a carried
            mushroom is lowered before it is let go; None: let go at the drop pose.
        carry_accelerations: per mushroom, the largest acceleration of the hand its carry grip
            holds [m/s^2] (`control.grip_policy.MaxCarryAcceleration`); the carry and the
            lowering are slowed to it. None: not limited.
    Raises:
        ValueError: a setting out of range, or the drop pose out of the arm's reach.
    """

    def __init__(
        self,
        model: PlanningModel,
        body_model: CapsuleBodyModel,
        settings: PlannerConfig,
        *,
        q_home: np.ndarray,
        X_WDrop: RigidTransform,
        mushroom_geometries: Optional[Sequence] = None,
        grip_forces: Optional[Sequence[float]] = None,
        carry_forces: Optional[Sequence[float]] = None,
        crate_box: Optional[tuple] = None,
        carry_accelerations: Optional[Sequence[float]] = None,
    ):
        settings.validate("planner")
        self.crate_box = None if crate_box is None else tuple(np.asarray(x, dtype=float) for x in crate_box)
        self.model = model
        self.settings = s = settings
        self.n = model.num_arm_joints
        self.q_home = np.asarray(q_home, dtype=float)
        self.dt = s.dt
        self.mpc = MpcConfig(
            knots=s.knots, dt=self.dt, q_lower=model.q_lower, q_upper=model.q_upper,
            v_max=model.v_max * s.velocity_scale, a_max=model.a_max * s.acceleration_scale,
            d_safe=s.d_safe, static_margin=s.static_margin,
        )  # fmt: skip
        self._mpc_on_path = dataclasses.replace(self.mpc, static_margin=0.0)
        self.view = OperatorView(body_model, s.max_prediction_age_s, s.spread_sigmas, s.spread_window_s)
        self.monitor = SeparationMonitor(s.separation)
        self.strategy = MakeStrategy(s.mode)
        self.grip_forces = None if grip_forces is None else [float(f) for f in grip_forces]
        self.carry_forces = None if carry_forces is None else [float(f) for f in carry_forces]
        self.carry_accelerations = None if carry_accelerations is None else [float(a) for a in carry_accelerations]
        for name, forces in (("grip_forces", self.grip_forces), ("carry_forces", self.carry_forces),
                             ("carry_accelerations", self.carry_accelerations)):  # fmt: skip
            if forces is not None and not all(np.isfinite(f) and f > 0 for f in forces):
                raise ValueError(f"{name} must be finite and > 0, got {forces}")
        drops = DropConfigurations(model, X_WDrop, self.q_home, margin=2.0 * s.static_margin)
        self.q_drop = drops[0]
        # The planned paths keep out of the crate's inside (and a little above its rim), where
        # the mushrooms let go lie, which the planning scene does not hold.
        keep_out = [] if self.crate_box is None else [(self.crate_box[0], self.crate_box[1] + [0.0, 0.0, CRATE_KEEP_OUT_M])]
        self.waypoints = Waypoints(model, s, self.q_home, mushroom_geometries, q_hub=self.q_drop, drops=drops[1:],
                                   keep_out=keep_out)  # fmt: skip

    # ------------------------------------------------------------------ state
    def Initialize(self, q: np.ndarray) -> PlannerState:
        """The state at the start: IDLE, holding the measured arm configuration q [n]."""
        st = PlannerState()
        q = np.asarray(q, dtype=float)
        st.trajectory = PiecewisePolynomial.ZeroOrderHold([0.0, 1.0], np.column_stack([q, q]))
        return st

    def Commanded(self, st: PlannerState, t: float, q_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commanded arm position and velocity [n] at t (the measured position, at rest,
        before any plan)."""
        if st.trajectory is None:
            return np.array(q_meas, dtype=float), np.zeros(self.n)
        q = st.trajectory.value(t)[:, 0]
        v = st.trajectory.EvalDerivative(t, 1)[:, 0] if t < st.trajectory.end_time() else np.zeros(self.n)
        return q, v

    def _Copy(self, previous: PlannerState) -> PlannerState:
        st = copy.copy(previous)
        st.ik_cache = dict(previous.ik_cache)
        st.diagnostics = dataclasses.replace(previous.diagnostics, ticks=previous.diagnostics.ticks + 1, task_ms=0.0,
                                             path_ms=0.0)
        return st

    def CarryAcceleration(self, target: Optional[int]) -> Optional[float]:
        """The hand's acceleration limit while `target` is carried [m/s^2], or None."""
        if self.carry_accelerations is None or target is None or not 0 <= target < len(self.carry_accelerations):
            return None
        return self.carry_accelerations[target]

    def HeldSpheres(self, obs: Observation, target: int, X_WGrasp: Optional[RigidTransform] = None) -> Optional[tuple]:
        """The held mushroom as spheres in the grasp frame (waypoints.HeldSpheres) from its cap as
        measured now, at the measured arm configuration; None when the observation has no caps."""
        if target >= len(obs.caps) or not np.all(np.isfinite(obs.caps[target])):
            return None
        geometries = self.waypoints.mushroom_geometries
        return HeldSpheres(self.model, geometries[target] if target < len(geometries) else (), obs.caps[target],
                           np.asarray(obs.q, dtype=float), X_WGrasp)  # fmt: skip

    def ReleasePose(self, st: PlannerState, obs: Observation, q_cmd: np.ndarray) -> Optional[tuple]:
        """(q_over, q_low, via): the release pose in the crate for a carry ending at `q_cmd`, and
        the way down to it (planning/release.py), or None."""
        return release.ReleasePose(self, st, obs, q_cmd)

    def ClearOfPile(self, st: PlannerState, obs: Observation, waypoints: np.ndarray) -> bool:
        """Whether the spline through `waypoints` [K, n] keeps the carried mushroom and the
        fingertips clear of the mushrooms lying in the crate (planning/release.py)."""
        return release.PileRoute(self.model, release.Pile(self, st, obs), waypoints)

    # ------------------------------------------------------------------ tick
    def Step(self, previous: PlannerState, obs: Observation) -> PlannerState:
        """One planner tick at `obs.time`: the new state (plan, trajectory, gripper command,
        detach request and diagnostics)."""
        s, t = self.settings, float(obs.time)
        st = self._Copy(previous)
        st.diagnostics.time = t
        q_cmd, v_cmd = self.Commanded(st, t, obs.q)
        if not (np.all(np.isfinite(q_cmd)) and np.all(np.isfinite(v_cmd))):
            return self._Hold(st, t, q_cmd, v_cmd, "nan_state")  # nothing to plan from
        times = t + self.dt * np.arange(s.knots + 1)
        view = self.view.Predicted(obs.prediction, st.last_prediction, times)
        st.last_prediction, st.prediction = view.last_valid, view.prediction
        operator = view.capsules
        if operator is UNKNOWN:  # an operator is there but its prediction is unusable: stop
            return self._Hold(st, t, q_cmd, v_cmd, "no_prediction")
        st.intent, st.intent_hand = OperatorIntent(obs, st.prediction, s.intent)

        current = self.view.Current(obs.skeleton, operator)
        qd = st.reference.velocity(st.tau) if st.reference is not None and not st.evading else v_cmd
        speeds = self.view.MeasuredSpeeds(obs.skeleton, st.last_skeleton)
        if obs.skeleton is not None and (st.last_skeleton is None or obs.skeleton.time > st.last_skeleton.time):
            st.last_skeleton = obs.skeleton
        clearance, st.safety = self.view.Clearance(
            self.model, self.monitor, obs.q, qd, current, speeds,
            meeting=self.strategy.IsMeeting(st), d_stop=s.d_stop, hand_allowance=s.hand_allowance,
        )  # fmt: skip
        was_evading = st.evading
        # The task pauses and the arm moves away before the stop distance is reached (the
        # operator keeps coming while the arm accelerates), and resumes with hysteresis.
        # At a meeting point the hand is meant to come close (its clearance is to the allowance).
        enter = 0.0 if self.strategy.IsMeeting(st) else EVADE_ENTER_M
        st.evading = clearance < (EVADE_EXIT_M if st.evading else enter)
        if was_evading and not st.evading:
            st.reference = None  # resume the phase from where the evasion left the arm

        if st.evading:
            StepEvading(self, st, t, was_evading)
        else:
            StepTask(self, st, obs, q_cmd)
        Rescan(st, frozenset(m for m, x in enumerate(obs.status) if x not in ON_ITS_BAG), obs.caps)
        Retry(st, t, s.max_attempts)
        meeting = self.strategy.IsMeeting(st)
        if meeting and operator is not None:
            offsets = self.view.MarginOffsets(np.shape(operator.radius)[-1], True, s.d_safe, s.hand_allowance)
            operator = OperatorPrediction(operator.a, operator.b, operator.radius + offsets)

        rate = self._Rate(st, t)
        st.rate = rate
        st.diagnostics.speed_scale = 1.0 if st.safety is None else st.safety.speed_scale
        d = st.diagnostics
        d.qp_ticks += 1
        q_guess, solve_ms, cpu_ms = None, 0.0, 0.0
        fingers = MeasuredFingers(obs)  # the QP's static rows and the gate at the same fingers
        for _ in range(1 + STATIC_RELINEARIZATIONS):
            result = self._SolveQp(st, q_cmd, v_cmd, times, rate, operator, q_guess, fingers)
            solve_ms += result.solve_ms
            cpu_ms += result.solve_cpu_ms
            if result.status.startswith("solver") or result.status == "nan_state":
                break
            # A plan whose operator slack is not ~0 is the QP's best effort to move away
            # ("separation_violated"); like every plan it is executed only when certified.
            candidate = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
                times, result.q.T, v_cmd, np.zeros(self.n)
            )
            tick = 1.0 / s.rate_hz
            window = tick + BrakingTime(candidate.EvalDerivative(t + tick, 1)[:, 0], self.mpc.a_max)
            verdict = Certify(self, st, obs, candidate, t, window, meeting=meeting, fingers=fingers)
            if verdict.certified or verdict.reason != "static":
                break
            # The static rows are linearised at the previous plan; where the new plan moved
            # far from it they were inexact: once more, linearised at the new plan.
            q_guess = result.q
        d.solve_ms, d.solve_ms_total, d.solve_cpu_ms = solve_ms, d.solve_ms_total + solve_ms, cpu_ms
        if result.status.startswith("solver") or result.status == "nan_state":
            return self._Hold(st, t, q_cmd, v_cmd, result.status, solve_ms)
        if not verdict.certified:
            if verdict.reason == "static":
                Reroute(st, q_cmd)
            return self._ProtectiveStop(st, t, q_cmd, v_cmd, verdict.reason, solve_ms)
        st.diagnostics.certified = True
        st.trajectory = candidate
        self._Advance(st, t, q_cmd, rate)
        meeting_time = None
        if st.mode in (Mode.APPROACH, Mode.DESCEND) and st.reference is not None:
            meeting_time = t + self._Remaining(st) / max(rate, 1e-3)
        status_text = result.status
        if result.status == "ok" and st.safety is not None and st.safety.reason in ("scaled", "too_close"):
            status_text = f"ok_ssm_{st.safety.reason}"
        st.plan = Plan(
            times=times, q=result.q, v0=v_cmd, target_id=st.target,
            mode="EVADE" if st.evading else st.mode.name, status=status_text,
            meeting_time=meeting_time, solve_ms=solve_ms,
            ee_path=np.array([self.model.X_WG(qk).translation() for qk in result.q]),
        )  # fmt: skip
        return self._Report(st)

    def _Remaining(self, st: PlannerState) -> float:
        """Reference time left to the grasp [s] (in meeting modes, the descend's included)."""
        remaining = max(st.reference.duration - st.tau, 0.0)
        if st.mode == Mode.APPROACH and st.target_plan is not None and self.strategy.meets_operator:
            remaining += st.target_plan.descend_s
        return remaining

    def _Rate(self, st: PlannerState, t: float) -> float:
        """Progress rate along the reference: the meeting time stretches it, the separation
        monitor slows it."""
        rate = 1.0
        if st.reference is not None and not st.evading:
            if st.meeting_time is not None and st.mode in (Mode.APPROACH, Mode.DESCEND):
                rate = MeetingRate(self._Remaining(st), st.meeting_time - t, min_rate=self.settings.meeting_min_rate)
            if st.safety is not None:
                rate *= st.safety.speed_scale
        return rate

    def _SolveQp(self, st: PlannerState, q_cmd, v_cmd, times, rate, operator, q_guess=None, fingers=None):
        """The tick's QP; its distances linearised at `q_guess` [K+1, n] (default: the last plan),
        with the fingers at `fingers` [m] each (None: as the model last had them)."""
        K = self.settings.knots
        if st.evading or st.reference is None:
            q_ref = np.repeat(q_cmd[None], K + 1, 0)
        else:
            q_ref = st.reference.sample_positions(st.tau + rate * self.dt * np.arange(K + 1))
        if q_guess is not None:
            q_guess = np.asarray(q_guess, dtype=float)
        elif st.trajectory is not None:
            q_guess = np.stack([st.trajectory.value(tk)[:, 0] for tk in times])
        else:
            q_guess = np.repeat(q_cmd[None], K + 1, 0)
        held = [st.target] if st.target is not None and st.mode in _HOLDING else []
        ignore = self.waypoints.Geometries([*held, *st.removed])
        keep_to_path = st.mode in _ON_THE_PATH and not self.strategy.IsMeeting(st)
        config = self.mpc
        if keep_to_path or times[0] < st.open_until:
            # A stipe between the pads, or a mushroom lowered into the crate: a sideways evasion
            # would push it against a pad, a neighbour or a wall. The plan keeps to its straight
            # reference; where the operator is in its way the gate refuses it and the arm
            # brakes along it. The straight lines were edge-checked against the scene itself,
            # some within the static margin of a bag or a board (a grasp by its bag): rows that
            # kept the margin there pushed the hand sideways, a pad into the stipe (90 N, seed
            # 12). They keep the arm out of contact; the gate still checks every command.
            operator = None
            config = self._mpc_on_path
        problem = MpcProblem(
            q0=q_cmd, v0=v_cmd, q_ref=q_ref, q_guess=q_guess, operator=operator,
            static=lambda q: self.model.StaticLinearization(
                q, max_distance=self.mpc.static_margin + self.mpc.static_activation, ignore_geometries=ignore,
                fingers=fingers,
            ),
        )  # fmt: skip
        return SolveMpc(problem, config, self.model.kinematics, self.model.plant_context)

    def _Advance(self, st: PlannerState, t: float, q_cmd, rate: float) -> None:
        """Progress: advance along the reference only while the plan keeps up with it."""
        s = self.settings
        if st.reference is None or st.evading:
            return
        tick = 1.0 / s.rate_hz
        lag = np.linalg.norm(st.trajectory.value(t + tick)[:, 0] - st.reference.value(st.tau + rate * tick))
        if lag < 0.15:
            tau = min(st.tau + rate * tick, st.reference.duration)
            end = st.reference.value(st.reference.duration)
            if (not self.strategy.meets_operator or tau > st.tau + 1e-9
                    or np.linalg.norm(st.trajectory.value(t + tick)[:, 0] - end) < 0.01):  # fmt: skip
                st.last_progress = t
            st.tau = tau
            st.lag_since = None
        else:
            # Held back (a slowed stretch, an obstacle): after `relink_s`, the phase's
            # reference is re-timed from where the arm is; a blocked arm still stalls.
            st.lag_since = t if st.lag_since is None else st.lag_since
            if t - st.lag_since >= s.relink_s:
                st.reference, st.tau, st.lag_since = PhaseReference(self, st, q_cmd), 0.0, None
        if st.safety is not None and st.safety.stop:
            st.last_progress = t  # waiting for the operator is not a stall

    def _ProtectiveStop(self, st: PlannerState, t, q_cmd, v_cmd, reason: str, solve_ms: float) -> PlannerState:
        """An uncertified command: brake along the last certified plan; counted once per stop."""
        d = st.diagnostics
        if d.certified:
            d.protective_stops += 1
        d.certified = False
        return self._Hold(st, t, q_cmd, v_cmd, f"protective_stop_{reason}", solve_ms)

    def _Hold(self, st: PlannerState, t, q_cmd, v_cmd, status: str, solve_ms: float = 0.0) -> PlannerState:
        """Brakes to a stop along the last (certified) plan and holds there."""
        st.trajectory = BrakeAlong(st.trajectory, t, q_cmd, v_cmd, BrakingTime(v_cmd, self.mpc.a_max))
        q_stop = st.trajectory.value(st.trajectory.end_time())[:, 0]
        K = self.settings.knots
        st.plan = Plan(
            times=t + self.dt * np.arange(K + 1), q=np.repeat(q_stop[None], K + 1, 0), v0=v_cmd,
            target_id=st.target, mode=Mode.HOLD.name, status=status, solve_ms=solve_ms,
        )  # fmt: skip
        return self._Report(st)

    @staticmethod
    def _Report(st: PlannerState) -> PlannerState:
        d = st.diagnostics
        d.task_ms_total += d.task_ms
        d.mode, d.status = st.plan.mode, st.plan.status
        return st
