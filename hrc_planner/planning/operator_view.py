"""The planner's view of the operator: capsules predicted for the knot times, the measured
capsules now, the clearance to them and the separation monitor's verdict.

Pure functions of their inputs (the planning model's scratch context is the only thing they
set, and every query sets it first).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from hrc_planner.planning.mpc import OperatorPrediction
from hrc_planner.planning.robot_model import SphereCapsuleDistances
from hrc_planner.planning.safety import SafetyDecision, SeparationMonitor
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import PredictedMotion, SkeletonFrame

HANDS = ("r_hand", "l_hand")
UNKNOWN = "unknown"  # an operator is there, but no usable prediction


@dataclass
class PredictedCapsules:
    """The operator's capsules at the knot times and the prediction they come from.

    Attributes:
        capsules: the capsules, or None without an operator, or UNKNOWN when the prediction
            is unusable and no recent valid one stands in.
        prediction: the (reordered, possibly stood-in) prediction, or None.
        last_valid: the newest valid prediction (kept in the planner state).
    """

    capsules: Union[OperatorPrediction, str, None]
    prediction: Optional[PredictedMotion]
    last_valid: Optional[PredictedMotion]


class OperatorView:
    """The operator's capsule body as the planner sees it.

    Args:
        body: the capsule body model (its joint order is the planner's).
        max_prediction_age_s: how long the last valid prediction stands in for an unusable one.
    """

    def __init__(self, body: CapsuleBodyModel, max_prediction_age_s: float = 0.5, spread_sigmas: float = 1.0,
                 spread_window_s: float = 0.4):  # fmt: skip
        self.body = body
        self.max_prediction_age_s = max_prediction_age_s
        self.spread_sigmas = float(spread_sigmas)
        self.spread_window_s = float(spread_window_s)
        # Each capsule's two end joints, in the body model's joint order.
        index = {n: i for i, n in enumerate(body.joint_names)}
        self._ends = (np.array([index[c.joint_a] for c in body.capsules], int),
                      np.array([index[c.joint_b] for c in body.capsules], int))  # fmt: skip
        # The operator's partner capsules at a meeting point: hands and forearms.
        self.hand_capsules = np.array(
            [i for i, c in enumerate(body.names) if c.endswith(("_hand", "_forearm", "_upper_arm"))], int
        )

    def BodyJoints(self, names, joints) -> Optional[np.ndarray]:
        """`joints` [..., J', 3] reordered to the body model's joints, or None when some are
        missing from `names`."""
        names = tuple(names)
        if names == self.body.joint_names:
            return joints
        index = {n: i for i, n in enumerate(names)}
        if not all(n in index for n in self.body.joint_names):
            return None
        return joints[..., [index[n] for n in self.body.joint_names], :]

    def Predicted(
        self, prediction: Optional[PredictedMotion], last_valid: Optional[PredictedMotion], times: np.ndarray
    ) -> PredictedCapsules:
        """Capsules at `times` [K+1]. An unusable prediction (NaN or missing joints) is replaced
        by the last valid one, widened by 5 cm plus 0.5 m/s times its age, while that is at most
        `max_prediction_age_s` old; the spread, where given, widens each capsule at each time by
        its own value then (`SpreadAt`), up to `spread_window_s` ahead and by that value beyond:
        the radius is [K+1, C]."""
        if prediction is None:  # no operator in this workcell
            return PredictedCapsules(None, None, last_valid)
        t = float(times[0])
        pred = prediction
        joints = self.BodyJoints(pred.joint_names, pred.joints)
        widen = 0.0
        if joints is None or not np.all(np.isfinite(joints)) or not np.all(np.isfinite(pred.times)):
            if last_valid is None or t - last_valid.times[0] > self.max_prediction_age_s:
                return PredictedCapsules(UNKNOWN, None, last_valid)
            pred, widen = last_valid, 0.05 + 0.5 * max(0.0, t - float(last_valid.times[0]))
        else:
            if joints is not pred.joints:
                pred = PredictedMotion(pred.times, joints, self.body.joint_names, pred.spread, pred.model)
            last_valid = pred
        poses = np.stack([pred.all_at(tk) for tk in times])  # [K+1, J, 3]
        a, b, r = self.body.segments(poses)
        # The spread as far ahead as the gate certifies (a tick and the braking), held beyond:
        # the plan's later knots are replanned at every tick before they are reached.
        spread_times = np.minimum(times, t + self.spread_window_s)
        radius = r[None] + widen + self.SpreadAt(pred, spread_times)  # [K+1, C]
        return PredictedCapsules(OperatorPrediction(a, b, radius), pred, last_valid)

    def SpreadAt(self, prediction: Optional[PredictedMotion], times: np.ndarray) -> np.ndarray:
        """[T, C] how much each capsule is widened at `times` [T] for the prediction's error: its
        two end joints' larger spread (linear in time between the prediction's samples, held
        beyond them), times `spread_sigmas`; zeros without a spread."""
        times = np.asarray(times, dtype=float)
        out = np.zeros((len(times), len(self.body.capsules)))
        if prediction is None or prediction.spread is None or self.spread_sigmas <= 0:
            return out
        spread = self.BodyJoints(prediction.joint_names, np.asarray(prediction.spread)[..., None])
        if spread is None:
            return out
        spread = np.nan_to_num(spread[..., 0], nan=0.0)  # [H, J]
        per_joint = np.stack([np.interp(times, prediction.times, spread[:, j]) for j in range(spread.shape[1])], 1)
        return self.spread_sigmas * np.maximum(per_joint[:, self._ends[0]], per_joint[:, self._ends[1]])

    def Current(self, skeleton: Optional[SkeletonFrame], fallback: Optional[OperatorPrediction]):
        """The operator's measured capsules (a, b [C, 3], r [C]), or the predicted ones for now
        when the observation is incomplete; None without an operator."""
        if skeleton is None:
            return None
        joints = self.BodyJoints(skeleton.joint_names, skeleton.joints) if skeleton.joints.ndim == 2 else None
        if joints is not None and np.all(np.isfinite(joints)):
            return self.body.segments(joints)
        if fallback is not None:
            return fallback.a[0], fallback.b[0], np.atleast_2d(fallback.radius)[0]
        return None

    def PartnerMask(self, n_capsules: int, meeting: bool) -> np.ndarray:
        """[C] bool: the capsules that are a partner at the meeting point (hands, forearms)."""
        mask = np.zeros(n_capsules, bool)
        if meeting and self.hand_capsules.size:
            mask[self.hand_capsules[self.hand_capsules < n_capsules]] = True
        return mask

    def MarginOffsets(self, n_capsules: int, meeting: bool, margin: float, allowance: float) -> np.ndarray:
        """[C] offsets added to the capsule radii so that a constraint d >= margin keeps the
        hand capsules `allowance` away instead (zero for the rest of the body)."""
        return np.where(self.PartnerMask(n_capsules, meeting), allowance - margin, 0.0)

    def MeasuredSpeeds(self, skeleton: Optional[SkeletonFrame], previous: Optional[SkeletonFrame]) -> Optional[np.ndarray]:
        """[J] joint speeds [m/s] from two observed frames (NaN where a joint is occluded in
        either), or None without two frames at different times."""
        if skeleton is None or previous is None or not skeleton.time > previous.time:
            return None
        a = self.BodyJoints(skeleton.joint_names, skeleton.joints)
        b = self.BodyJoints(previous.joint_names, previous.joints)
        if a is None or b is None:
            return None
        return np.linalg.norm(a - b, axis=1) / (skeleton.time - previous.time)

    def Clearance(
        self, model, monitor: SeparationMonitor, q: np.ndarray, qd: np.ndarray, current,
        speeds: Optional[np.ndarray], *, meeting: bool, d_stop: float, hand_allowance: float,
    ) -> tuple[float, SafetyDecision]:  # fmt: skip
        """Measured clearance above the stop distance [m], and the separation monitor's verdict.

        The clearance is the robot spheres' distance to the operator's capsules less `d_stop`
        (less `hand_allowance / 2` for the hands at a meeting point). The monitor gets the
        clearance to the rest of the body, the robot's speed toward the nearest capsule (per
        sphere, along the normal, at joint velocity `qd`) and the operator's measured speed at
        that capsule's joints (`speeds` [J], from the observed skeleton); where none is measured
        the monitor assumes ISO 13855's 1.6 m/s (its `human_speed`).
        """
        if current is None:
            return np.inf, monitor.Evaluate(np.inf, 0.0, 0.0)
        a, b, r = current
        model.SetArm(q)
        p_WS, J = model.kinematics.Calc(model.plant_context)
        d, nrm = SphereCapsuleDistances(p_WS, model.spheres.radius, a, b, r)  # [S, C]
        partner = self.PartnerMask(d.shape[1], meeting)
        clearance = float(d[:, ~partner].min()) - d_stop if (~partner).any() else np.inf
        if partner.any():
            clearance = min(clearance, float(d[:, partner].min()) - 0.5 * hand_allowance)
        if not (~partner).any():
            return clearance, monitor.Evaluate(np.inf, 0.0, 0.0)
        body = np.flatnonzero(~partner)
        dm = d[:, body]
        v_S = J @ qd  # [S, 3]
        c = np.argmin(dm, axis=1)
        toward = -np.einsum("sj,sj->s", nrm[np.arange(len(c)), body[c]], v_S)
        robot_speed = float(max(0.0, toward.max()))
        human_speed = None
        if speeds is not None:
            nearest = self.body.capsules[int(body[np.unravel_index(np.argmin(dm), dm.shape)[1]])]
            names = self.body.joint_names
            v = [speeds[names.index(n)] for n in (nearest.joint_a, nearest.joint_b) if n in names]
            v = [x for x in v if np.isfinite(x)]
            if len(v) == 2:  # both ends seen
                human_speed = float(max(v))
        separation = max(float(dm.min()) - d_stop, 0.0)
        return clearance, monitor.Evaluate(separation, robot_speed, human_speed)


def HandPath(prediction: PredictedMotion, hand: str) -> np.ndarray:
    """[H, 3] predicted positions of `hand`."""
    return prediction.joints[:, prediction.joint_names.index(hand)]


def HandPaths(prediction: Optional[PredictedMotion]) -> np.ndarray:
    """All predicted hand positions [M, 3] (both hands, NaN rows dropped)."""
    if prediction is None:
        return np.zeros((0, 3))
    paths = [HandPath(prediction, h) for h in HANDS if h in prediction.joint_names]
    if not paths:
        return np.zeros((0, 3))
    x = np.concatenate(paths)
    return x[np.all(np.isfinite(x), axis=1)]


def InKeepout(prediction: Optional[PredictedMotion], p: np.ndarray, keepout: float) -> bool:
    """Whether a finite predicted operator joint comes within `keepout` of p (never when the
    keep-out is 0)."""
    if keepout <= 0 or prediction is None:
        return False
    x = prediction.joints.reshape(-1, 3)
    x = x[np.all(np.isfinite(x), axis=1)]
    return bool(len(x) and np.min(np.linalg.norm(x - p, axis=1)) < keepout)
