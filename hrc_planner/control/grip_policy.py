"""Grip-force setpoints pre-configured from the grasp width and the action.

Before the pads touch, the planner knows the stipe's diameter (the grasp width) and what the
grip is for. The setpoint is the force the two pads must press with so that friction carries
the load of that action, times a safety factor, and never more than the hard limit:

- mass: estimated from the stipe diameter, with the cap and stipe sizes growing with it as in
  `MushroomsConfig` (a 10 mm stipe carries a 30 mm cap, a 20 mm stipe an 80 mm cap);
- PLACE (lift, carry, place): the weight plus the carry acceleration, F = s m (g + a) / (2 mu),
  and the cap's tipping moment about the pads' axis, F = s m (g + a) h / (2 mu r_t), whichever
  is larger (the weight tips the cap whenever the stipe is not vertical: sized for the
  acceleration alone, a 2 N carry grip let a horizontally pulled stipe turn down in the pads,
  and the cap struck the crate's wall, 29-56 N);
- HOLD_FOR_CUT (the operator cuts the stipe): F = s (m g + F_cut) / (2 mu);
- TWIST (the robot twists the stipe off): the breakaway torque through pad friction at the
  stipe radius, F = s T_b / (2 mu d / 2), and the breakaway pull F = s F_b / (2 mu);
- PULL (the robot pulls the stipe off along its axis, then carries it): the breakaway pull
  F = s F_b / (2 mu), and at least what PLACE needs for the carry that follows.

mu is the pad-stipe friction coefficient (the plant combines the pads' dynamic 0.8 and the
tissue's 0.5 into 2 mu1 mu2 / (mu1 + mu2) = 0.62; see control/README.md for the sources).
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads GripPolicyConfig's types.

import dataclasses as dc
import enum
import math
from typing import Optional

import numpy as np

from hrc_planner.control.detachment import BreakawayConfig
from hrc_planner.mushroom import CalcShiitakeMassProperties, MushroomSpec, MushroomsConfig, ShiitakeMaterial

GRAVITY = 9.81  # [m/s^2]


class GripAction(enum.Enum):
    HOLD_FOR_CUT = "hold_for_cut"
    TWIST = "twist"
    PULL = "pull"
    PLACE = "place"


@dc.dataclass
class GripPolicyConfig:
    """Settings of the grip-force policy (a scenario block: `grip_policy:`).

    Attributes:
        friction: pad-stipe Coulomb friction coefficient used for sizing (dynamic, conservative).
        safety_factor: grip force / the force friction needs (human precision grips keep
            about 1.4-2 times the slip force; Johansson & Westling 1984). 1.4: the pull-off
            grip (9.3 N) presses a 10 mm stipe, the thinnest, to 224 kPa in the pad trials
            (the closed loop's highest on seed 13: 223 kPa), under the 250 kPa bruising pressure
            (at 1.6, 10.7 N: 239 kPa, and 244 kPa in the closed loop), and still pulls every
            trial stipe off (so does 8 N; control/README.md).
        carry_acceleration: the hand's acceleration while carrying [m/s^2], which the grip is
            sized for (the closed loop's carries, timed at 85 % of the joint speeds when it was sized, reached
            6-13 m/s^2; the planner slows a carry to what its grip holds).
        cut_force_n: lateral force of the operator's knife on the stipe while cutting [N].
        torsion_radius: effective radius of the pad patch's torsional friction [m] (2/3 of the
            pad's half-length along the stipe, 6 mm, for a uniformly pressed patch).
        min_force_n: never grip softer than this [N].
        opening_margin: pre-grasp opening beyond the stipe diameter [m].
    """

    friction: float = 0.6
    safety_factor: float = 1.4
    carry_acceleration: float = 8.0
    cut_force_n: float = 3.0
    torsion_radius: float = 0.004
    min_force_n: float = 2.0
    opening_margin: float = 0.012

    def __post_init__(self) -> None:
        self.validate("grip_policy")

    def validate(self, key: str = "grip_policy") -> None:
        if not 0 < self.friction <= 2:
            raise ValueError(f"{key}.friction must be in (0, 2], got {self.friction}")
        if not self.safety_factor >= 1:
            raise ValueError(f"{key}.safety_factor must be >= 1, got {self.safety_factor}")
        for name in ("carry_acceleration", "cut_force_n", "min_force_n"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{key}.{name} must be finite and >= 0, got {v}")
        if not self.torsion_radius > 0:
            raise ValueError(f"{key}.torsion_radius must be > 0, got {self.torsion_radius}")
        if not 0 <= self.opening_margin <= 0.04:
            raise ValueError(f"{key}.opening_margin must be in [0, 0.04] m, got {self.opening_margin}")


@dc.dataclass(frozen=True)
class GripSetpoint:
    """The pre-configured grip.

    Attributes:
        force_n: the commanded grip force (clamped) [N].
        required_n: what the action needs, before clamping [N].
        limited: the hard limit cut the setpoint below `required_n`.
        opening_m: pre-grasp jaw opening [m].
        mass_kg: the mushroom mass used [kg].
    """

    force_n: float
    required_n: float
    limited: bool
    opening_m: float
    mass_kg: float


def EstimateMushroomMass(stipe_diameter: float, mushrooms=None, material=None) -> tuple[float, float]:
    """Mass [kg] and the cap's centre height above the grip point [m] of a shiitake whose
    stipe is `stipe_diameter` [m], with its other sizes interpolated in the `MushroomsConfig`
    ranges (cap thickness 0.35 of its diameter, the grip at 0.62 of the visible stipe)."""
    if not (math.isfinite(stipe_diameter) and stipe_diameter > 0):
        raise ValueError(f"stipe_diameter must be > 0, got {stipe_diameter}")
    cfg = mushrooms or MushroomsConfig()
    lo, hi = cfg.stipe_diameter
    u = float(np.clip((stipe_diameter - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else 0.5
    cap = cfg.cap_diameter[0] + u * (cfg.cap_diameter[1] - cfg.cap_diameter[0])
    length = cfg.stipe_length[0] + u * (cfg.stipe_length[1] - cfg.stipe_length[0])
    spec = MushroomSpec(id=0, bag=0, R_WM=np.eye(3), p_WM=np.zeros(3), cap_diameter=cap,
                        cap_thickness=0.35 * cap, stipe_diameter=stipe_diameter, stipe_length=length)  # fmt: skip
    m, _, _, _ = CalcShiitakeMassProperties(spec, material or ShiitakeMaterial())
    lever = spec.z_cap - (spec.embed + 0.62 * spec.stipe_length)
    return m, lever


def RequiredGripForce(action: GripAction, stipe_diameter: float, mass_kg: float, lever_m: float,
                      config: GripPolicyConfig, breakaway: Optional[BreakawayConfig] = None) -> float:  # fmt: skip
    """The unclamped grip force an action needs [N] (module docstring); TWIST sizes the grip for
    the stipe's breakaway thresholds (the scenario's `breakaway:` block)."""
    c = config
    b = breakaway or BreakawayConfig()
    two_mu = 2.0 * c.friction
    load = mass_kg * (GRAVITY + c.carry_acceleration)
    if action is GripAction.PLACE:
        f = max(load / two_mu, load * lever_m / (two_mu * c.torsion_radius))
    elif action is GripAction.HOLD_FOR_CUT:
        f = (mass_kg * GRAVITY + c.cut_force_n) / two_mu
    elif action is GripAction.PULL:
        f = max(b.pull_force_n / two_mu, load / two_mu, load * lever_m / (two_mu * c.torsion_radius))
    elif action is GripAction.TWIST:
        f = max(b.twist_torque_nm / (two_mu * 0.5 * stipe_diameter), b.pull_force_n / two_mu)
    else:
        raise ValueError(f"unknown grip action {action!r}")
    return c.safety_factor * f


def GripSetpointFor(action, stipe_diameter: float, force_limit_n: float,
                    config: Optional[GripPolicyConfig] = None, *, mass_kg: Optional[float] = None,
                    lever_m: Optional[float] = None,
                    breakaway: Optional[BreakawayConfig] = None) -> GripSetpoint:  # fmt: skip
    """The grip for `action` on a stipe of `stipe_diameter` [m], clamped to [min_force_n,
    force_limit_n] [N]. `mass_kg` and `lever_m` override the estimate from the diameter."""
    config = config or GripPolicyConfig()
    action = GripAction(action) if not isinstance(action, GripAction) else action
    if not force_limit_n > 0:
        raise ValueError(f"force_limit_n must be > 0, got {force_limit_n}")
    m_est, lever_est = EstimateMushroomMass(stipe_diameter)
    m = m_est if mass_kg is None else float(mass_kg)
    lever = lever_est if lever_m is None else float(lever_m)
    need = RequiredGripForce(action, stipe_diameter, m, lever, config, breakaway)
    force = float(np.clip(max(need, config.min_force_n), 0.0, force_limit_n))
    return GripSetpoint(force_n=force, required_n=float(need), limited=bool(need > force_limit_n),
                        opening_m=stipe_diameter + config.opening_margin, mass_kg=m)  # fmt: skip


def MaxCarryAcceleration(grip_force_n: float, mass_kg: float, lever_m: float,
                         config: Optional[GripPolicyConfig] = None) -> float:  # fmt: skip
    """The inverse of the PLACE rule: the largest carry acceleration a grip of `grip_force_n`
    holds with the safety factor [m/s^2] (0 when it cannot even hold the weight)."""
    c = config or GripPolicyConfig()
    cap = 2.0 * c.friction * grip_force_n / c.safety_factor
    a_weight = cap / mass_kg - GRAVITY
    a_tip = cap * c.torsion_radius / (mass_kg * max(lever_m, 1e-6)) - GRAVITY
    return max(0.0, min(a_weight, a_tip))
