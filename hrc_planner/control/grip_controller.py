"""A force-limited gripper controller that closes at a bounded speed.

The contact force must follow the commanded grip force. Pushing each finger with the full grip
force from the open position would let it hit the stipe fast, and the impact would spike the
contact force beyond the limit. So while closing, each finger tracks a
reference that moves inward at `closing_speed` (the Franka Hand's is 0.05 m/s per finger) with
a PD law whose output saturates at the grip force: in free motion the finger follows the
reference; at contact the reference runs on into the stipe, the PD force rises at about
kp x closing_speed [N/s] while the finger is almost still, and the squeeze settles at
min(grip force, force_limit) with no impact overshoot. The output never exceeds that value in
the closing direction, nor `force_limit` in either direction.

Told to open (close = 0), the reference moves from where the fingers are toward the set opening
at `opening_speed` (the hand's speed again), outward or, pre-setting a narrower jaw, inward. A
step to the open width would throw the fingers open at over 1.5 m/s (30 N on 15 g), and the
pads leaving a held stipe that fast kick it: a mushroom let go over the crate left the hand at
1.1 m/s and was bruised where it landed.

The reference is discrete state, updated every `period` (the plant's time step), and the PD
force is computed from the state at the start of each plant step: an explicit loop, stable at
that period for the finger's mass m only when a + 2 b < 4 with a = kp period^2 / m and
b = kd period / m (the discrete loop's eigenvalues inside the unit circle). Given `finger_mass`,
the gains are checked with a margin (a + 2 b <= 3): beyond it the open fingers oscillate (the
Panda hand's 15 g fingers at kp 5000 N/m, kd 15 N s/m and 2 ms: a + 2 b = 5.3, +-2 mm at about
2 m/s around the set opening, enough for an open pad to strike the stipe on the way in). The
defaults suit 2 ms and 50 g fingers (the control trials'); the workcell sets its own
(`controller.finger_kp`, `finger_kd`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def ExplicitStability(kp: float, kd: float, period: float, mass: float) -> float:
    """a + 2 b (module docstring) of the finger loop: below 4 it is stable."""
    if not mass > 0:
        raise ValueError(f"finger mass must be > 0, got {mass}")
    return kp * period**2 / mass + 2.0 * kd * period / mass


class ForceLimitedGripper(LeafSystem):
    """Finger forces from a gripper command, never beyond a hard force limit.

    Args:
        force_limit: hard limit on each finger's force [N].
        period: reference update period [s] (the plant's time step).
        kp, kd: finger PD gains [N/m], [N s/m] (opening and closing).
        closing_speed: speed of the closing reference [m/s].
        opening_speed: speed of the reference toward the set opening when not closing [m/s].
        finger_mass: each finger's mass [kg]; given, the gains are checked for the period.

    Input ports:
        command: [close (0/1), opening (m), force (N)].
        finger_state: [q1, q2, v1, v2] of the two finger joints (q = half opening each).
    Output port:
        finger_force: [f1, f2] generalized forces on the finger joints (+ opens) [N].
    """

    def __init__(self, force_limit: float, period: float = 2e-3, kp: float = 5000.0, kd: float = 15.0,
                 closing_speed: float = 0.05, finger_mass: float | None = None,
                 opening_speed: float = 0.05):  # fmt: skip
        super().__init__()
        if not force_limit > 0:
            raise ValueError(f"force_limit must be > 0, got {force_limit}")
        if not (period > 0 and closing_speed > 0 and opening_speed > 0 and kp > 0 and kd >= 0):
            raise ValueError("ForceLimitedGripper: period, closing_speed, opening_speed, kp must be > 0 and kd >= 0")
        if finger_mass is not None:
            margin = ExplicitStability(kp, kd, period, finger_mass)
            if margin > 3.0:
                raise ValueError(
                    f"ForceLimitedGripper: kp={kp} N/m, kd={kd} N s/m are unstable at a {period * 1e3:g} ms step "
                    f"for {finger_mass * 1e3:g} g fingers (kp h^2/m + 2 kd h/m = {margin:.2f}, must be <= 3)"
                )  # fmt: skip
        self.force_limit, self.kp, self.kd = float(force_limit), kp, kd
        self.period, self.closing_speed, self.opening_speed = period, closing_speed, opening_speed
        self._command = self.DeclareVectorInputPort("command", 3)
        self._fingers = self.DeclareVectorInputPort("finger_state", 4)
        # [q_ref1, q_ref2, closing (0/1)]; NaN: from the measured fingers
        self._ref = self.DeclareDiscreteState(BasicVector([np.nan, np.nan, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._UpdateReference)
        self.DeclareVectorOutputPort("finger_force", 2, self.CalcFingerForce)

    def _UpdateReference(self, context, discrete_state) -> None:
        close, opening, _ = self._command.Eval(context)
        q = self._fingers.Eval(context)[:2]
        ref = context.get_discrete_state(self._ref).get_value()
        if close >= 0.5:
            start = ref[:2] if ref[2] >= 0.5 and np.all(np.isfinite(ref[:2])) else q
            # The reference may run past fully closed, so that the squeeze on a thin stipe
            # still reaches the grip force.
            new = np.maximum(start - self.closing_speed * self.period, -self.force_limit / self.kp - 0.01)
            discrete_state.get_mutable_vector(self._ref).SetFromVector([new[0], new[1], 1.0])
        else:
            start = ref[:2] if ref[2] < 0.5 and np.all(np.isfinite(ref[:2])) else q
            step = self.opening_speed * self.period
            new = start + np.clip(0.5 * opening - start, -step, step)
            discrete_state.get_mutable_vector(self._ref).SetFromVector([new[0], new[1], 0.0])

    def CalcFingerForce(self, context, output) -> None:
        close, opening, force = self._command.Eval(context)
        x = self._fingers.Eval(context)
        q, v = x[:2], x[2:]
        ref = context.get_discrete_state(self._ref).get_value()
        closing = close >= 0.5
        # The reference of the present direction; until it has one, the fingers hold still.
        ramped = np.all(np.isfinite(ref[:2])) and (ref[2] >= 0.5) == closing
        target = ref[:2] if ramped else q
        f = self.kp * (target - q) - self.kd * v
        squeeze = min(abs(force), self.force_limit)
        lower = -squeeze if closing else -self.force_limit
        output.SetFromVector(np.clip(f, lower, self.force_limit))
