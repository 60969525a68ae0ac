"""Values produced by the control stage: what the contacts did to the mushrooms and the operator."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class OperatorContact:
    """One robot-operator contact, assessed against the ISO/TS 15066 limits of its body region.

    Attributes:
        time: simulated time of the contact [s].
        region: ISO/TS 15066 body region (one of `hrc_planner.skeleton.body.ISO_TS_15066_REGIONS`).
        capsule: name of the operator capsule touched ("" when unknown).
        penetration_m: robot-operator penetration depth (minus the signed distance) [m].
        relative_speed_mps: approach speed of the robot toward the body [m/s].
        force_n: the larger of the quasi-static and the transient contact force [N].
        pressure_pa: force_n over the assumed contact area [Pa].
        transient: whether the transient (impact) force is the larger one.
        force_limit_n, pressure_limit_pa: the region's limits for that kind of contact.
        exceeded: force or pressure beyond its limit.
    """

    time: float
    region: str
    capsule: str
    penetration_m: float
    relative_speed_mps: float
    force_n: float
    pressure_pa: float
    transient: bool
    force_limit_n: float
    pressure_limit_pa: float
    exceeded: bool


@dataclass(frozen=True)
class ContactReport:
    """What the contacts did during a run (damage monitor -> metrics).

    Per mushroom (arrays [N], in mushroom id order):
        peak_force_n: largest normal force of a single contact on the mushroom (in a two-pad
            grip, the squeeze force) at any plant step [N].
        peak_pressure_pa: largest contact pressure (hydroelastic field value) [Pa].
        impulse_ns: time integral of the sum of its contacts' normal forces [N s].
        damaged: peak force or peak pressure beyond its bruising threshold.
        dropped: fell while handled (set by the run loop).
        handled: touched by any contact, or dropped (the denominator of the rates).

        damage_causes: per mushroom, the causes (control.contacts.DAMAGE_CAUSES: "grip",
            "collision", "landing", "pile") whose load alone crossed a bruising threshold, the
            first one (the one that bruised it) first; () when not damaged.

    Attributes:
        time: simulated time of the report [s].
        operator_contacts: every assessed robot-operator contact, in time order.
        peak_force_by_cause_n: cause -> the largest single-contact force of that cause on any
            mushroom [N].
        robot_static_contacts, robot_static_peak_force_n: contact episodes of robot bodies with
            the shelf, bags, crates or pedestal, and their largest contact force [N].
        nontarget_mushroom_contacts, nontarget_mushroom_peak_force_n: the same for robot bodies
            on mushrooms other than the grip target (the planner's target or a held mushroom).
        contact_episodes: the first of those episodes (static and mushroom), in time order:
            (start time [s], robot BodyIndex, ("static" | "mushroom", BodyIndex), force [N]) as
            ints (the damage monitor's output; `DamageModel.Report` alone gives the per-kind
            indices of `Episodes.started`).
    """

    time: float
    peak_force_n: np.ndarray
    peak_pressure_pa: np.ndarray
    impulse_ns: np.ndarray
    damaged: np.ndarray
    dropped: np.ndarray
    handled: np.ndarray
    operator_contacts: tuple[OperatorContact, ...] = field(default_factory=tuple)
    damage_causes: tuple[tuple[str, ...], ...] = ()
    peak_force_by_cause_n: dict = field(default_factory=dict)
    robot_static_contacts: int = 0
    robot_static_peak_force_n: float = 0.0
    nontarget_mushroom_contacts: int = 0
    nontarget_mushroom_peak_force_n: float = 0.0
    contact_episodes: tuple = ()

    @property
    def num_mushrooms(self) -> int:
        return int(self.peak_force_n.shape[0])

    @property
    def num_handled(self) -> int:
        return int(np.count_nonzero(self.handled))

    @property
    def damage_rate(self) -> Optional[float]:
        """Damaged / handled mushrooms, or None when none was handled."""
        n = self.num_handled
        return float(np.count_nonzero(self.damaged & self.handled)) / n if n else None

    @property
    def drop_rate(self) -> Optional[float]:
        """Dropped / handled mushrooms, or None when none was handled."""
        n = self.num_handled
        return float(np.count_nonzero(self.dropped & self.handled)) / n if n else None

    @property
    def iso_limit_exceeded(self) -> bool:
        """Whether any robot-operator contact exceeded its body region's limit."""
        return any(c.exceeded for c in self.operator_contacts)

    def PeakForceDistribution(self, percentiles=(50, 90, 100)) -> dict[str, float]:
        """Percentiles of the handled mushrooms' peak forces [N] (keys "p50", ...); {} if none."""
        f = self.peak_force_n[self.handled]
        if f.size == 0:
            return {}
        return {f"p{p:g}": float(np.percentile(f, p)) for p in percentiles}
