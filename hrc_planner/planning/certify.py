"""The certification gate and the protective stop.

Before a tick's command is sent, the motion it commands until the next tick plus the braking
that would follow is checked: edge by edge against the static scene (no contact, Drake's
collision checker at zero padding; on a carry the mushroom in the hand too, as its spheres; the
target's stipe may come between the open pads only on the straight approach),
and sample by sample against the operator's capsules
predicted for each time, inflated by the human's position uncertainty and by the prediction's
spread at that time. A motion is certified when it touches nothing static (or, where the arm
already touches, goes no deeper) and never brings the robot closer to the operator than
`d_stop` (or, where it already is closer, not closer than it is; at a meeting point, the
operator's partner capsules, its arms, half the `hand_allowance`, widened by the spread only:
there the robot meets the hand deliberately, power and force limited as ISO/TS 15066 has it for
intended contact, and the sensing uncertainty of separation monitoring would keep the jaws 5 cm
off a hand that holds the same mushroom), or, where the operator is
predicted to come closer whatever the arm does, when it keeps more margin than braking would
(an evasion). An uncertified command is never executed: the arm brakes along the last certified plan (a protective stop after ISO 10218-1 /
ISO/TS 15066), which was itself certified through its own braking.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from hrc_planner.planning.robot_model import SphereCapsuleDistances
from hrc_planner.planning.types import Mode

SAMPLE_S = 0.02  # spacing of the certified samples [s]
EVASION_GAIN_M = 0.002  # an evasion is certified when it keeps this much more margin than braking [m]
HELD_MODES = (Mode.DETACH, Mode.CARRY, Mode.LOWER, Mode.RELEASE)  # the target moves with the hand
AT_GRASP_MODES = (Mode.DESCEND, Mode.GRIP)  # the target's stipe between the pads
# How far the grasp frame may be off the straight approach for the target's stipe to count as
# between the pads [m]: the open jaws leave 6 mm either side of it. Farther off (a plan that left
# the line), a pad meets the stipe as anything else, and the gate refuses it (seed 12 of
# `default`, reactive: 5-12 mm off, a pad struck the stipe at 161 N).
ON_THE_LINE_M = 0.004


def BrakingTime(v: np.ndarray, a_max: np.ndarray, floor: float = 0.15) -> float:
    """Time to stop from joint velocity v [n] along the path at the joints' deceleration [s]."""
    return max(floor, 1.2 * float(np.max(np.abs(v) / np.maximum(a_max, 1e-6))))


def BrakeAlong(trajectory: Optional[PiecewisePolynomial], t: float, q: np.ndarray, v: np.ndarray,
               stop_time: float) -> PiecewisePolynomial:  # fmt: skip
    """q(t + tau) = trajectory(t + phi(tau)) with phi' falling linearly from 1 to 0 over
    `stop_time`: the same path, slowed to rest (it covers the path's next stop_time / 2 s).
    Without a trajectory, the arm holds q."""
    n = len(q)
    if trajectory is None:
        return PiecewisePolynomial.ZeroOrderHold([t, t + 1.0], np.column_stack([q, q]))
    taus = np.linspace(0.0, stop_time, 16)
    phi = taus - taus**2 / (2.0 * stop_time)
    dphi = 1.0 - taus / stop_time
    end = trajectory.end_time()
    qs, vs = [], []
    for p, dp in zip(phi, dphi):
        tp = min(t + p, end)
        qs.append(trajectory.value(tp)[:, 0])
        vs.append(trajectory.EvalDerivative(tp, 1)[:, 0] * dp if t + p < end else np.zeros(n))
    return PiecewisePolynomial.CubicHermite(t + taus, np.array(qs).T, np.array(vs).T)


@dataclass
class Verdict:
    certified: bool
    reason: str = ""  # "static", "operator" or ""
    min_operator_m: float = np.inf  # smallest predicted clearance over the window [m]


def _NoDeeper(d: np.ndarray) -> bool:
    """Signed distances [T] to the static scene along a motion: where the arm (or what it holds)
    already touches at the first sample (a tracking error), a motion that never goes deeper than
    it is now is the way out, and passes; one that starts free and touches, or goes deeper, does
    not."""
    return bool(d[0] < 0.0 and d.min() >= d[0] - 1e-4)


def MeasuredFingers(obs) -> float:
    """Each finger's measured position [m] (their mean, within the Panda's travel); open wide
    when not measured."""
    return float(np.clip(np.mean(obs.fingers), 0.0, 0.04)) if len(obs.fingers) else 0.04


def OnTheLine(model, plan, q: np.ndarray, tolerance: float = ON_THE_LINE_M) -> bool:
    """Whether the grasp frame stays within `tolerance` of the target's straight approach (the
    segment from the pre-grasp to the grasp, as the IK placed them) at every configuration of `q`
    [T, n]: only there are the open pads either side of the stipe, which may then come between
    them."""
    if plan is None:
        return False
    a, b = model.X_WG(plan.descend[0]).translation(), model.X_WG(plan.descend[-1]).translation()
    u = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
    for qk in q:
        g = model.X_WG(qk).translation() - a
        along = float(np.clip(np.dot(g, u), 0.0, np.linalg.norm(b - a)))
        if np.linalg.norm(g - along * u) > tolerance:
            return False
    return True


def Certify(core, st, obs, trajectory: PiecewisePolynomial, t: float, window: float, *, meeting: bool,
            fingers: Optional[float] = None) -> Verdict:  # fmt: skip
    """Checks `trajectory` over [t, t + window] (module docstring), the fingers at `fingers` [m]
    each (None: as measured, `MeasuredFingers`)."""
    s, model = core.settings, core.model
    times = t + np.linspace(0.0, window, max(2, int(np.ceil(window / SAMPLE_S)) + 1))
    q = np.stack([trajectory.value(tk)[:, 0] for tk in times])
    fingers = MeasuredFingers(obs) if fingers is None else float(fingers)
    wp = core.waypoints
    held = st.target if st.mode in HELD_MODES else None
    between = st.target if st.mode in AT_GRASP_MODES and OnTheLine(model, st.target_plan, q) else None
    with model.contact.Ignoring(wp.Bodies([*st.removed, held]), wp.Bodies([between])):
        static_free = model.contact.PolylineFree(q, fingers)
    if not static_free:
        geometries = wp.Geometries([*st.removed, held, between])
        # At the fingers the edge checks had (the model's own are whatever a query set last).
        d = [model.MinDistance(qk, ignore_geometries=geometries, max_distance=0.02, fingers=fingers) for qk in q]
        if not _NoDeeper(np.array(d)):
            return Verdict(False, "static")
    if st.mode == Mode.CARRY and held is not None and st.held_spheres:
        # The carried mushroom, which the scene holds where it grew, not in the hand: no
        # contact, or, touching already, no deeper.
        geometries = wp.Geometries([*st.removed, held])
        reach = 0.01 + max(r for _, r in st.held_spheres)
        d = np.array([model.PointsClearance(qk, st.held_spheres, ignore_geometries=geometries, max_distance=reach)
                      for qk in q])  # fmt: skip
        if d.min() < 0.0 and not _NoDeeper(d):
            return Verdict(False, "static")
    pred = st.prediction
    if pred is None:
        return Verdict(True)
    body = core.view.body
    # [T, C]: the uncertainty of the human's position, and the prediction's own error at each time.
    partner = core.view.PartnerMask(len(body.capsules), meeting)
    inflate = np.where(partner, 0.0, s.separation.human_uncertainty) + core.view.SpreadAt(pred, times)
    threshold = np.where(partner, 0.5 * s.hand_allowance, s.d_stop)
    poses = [body.segments(pred.all_at(tk)) for tk in times]

    def worst(qs) -> np.ndarray:
        """[T] the smallest predicted margin over the capsules at each sample."""
        out = []
        for qk, (a, b, r), widen in zip(qs, poses, inflate):
            model.kinematics.SetArmPositions(model.plant_context, qk)
            p_WS, _ = model.kinematics.Calc(model.plant_context)
            d = SphereCapsuleDistances(p_WS, model.spheres.radius, a, b, r + widen)[0].min(axis=0)  # [C]
            out.append(float((d - threshold).min()))
        return np.array(out)

    w = worst(q)
    # Never below the threshold, or, where already below it, never closer than now.
    if w.min() >= min(0.0, w[0]) - 1e-4:
        return Verdict(True, "", float(w.min()))
    # The operator comes closer whatever the arm does: a command that keeps more margin than the
    # protective stop would (an evasion) is the safer one, and is certified.
    q_now, v_now = q[0], trajectory.EvalDerivative(t, 1)[:, 0]
    brake = BrakeAlong(st.trajectory, t, q_now, v_now, BrakingTime(v_now, core.mpc.a_max))
    w_brake = worst(np.stack([brake.value(tk)[:, 0] for tk in times]))
    if w.min() >= w_brake.min() + EVASION_GAIN_M:
        return Verdict(True, "", float(w.min()))
    return Verdict(False, "operator", float(w.min()))

