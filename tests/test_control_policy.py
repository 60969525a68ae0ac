"""Grip-force setpoints and the breakaway rule (pure)."""

import math

import numpy as np
import pytest

from hrc_planner.control.detachment import BreakawayConfig, CheckBreakaway
from hrc_planner.control.grip_policy import (
    GRAVITY,
    EstimateMushroomMass,
    GripAction,
    GripPolicyConfig,
    GripSetpointFor,
    MaxCarryAcceleration,
    RequiredGripForce,
)
from hrc_planner.mushroom import CalcShiitakeMassProperties, MushroomSpec, ShiitakeMaterial


def test_mass_estimate_matches_the_workcell_mass_model():
    # A 15 mm stipe is the middle of the default ranges: cap 55 mm, stipe length 37.5 mm.
    m, lever = EstimateMushroomMass(0.015)
    spec = MushroomSpec(id=0, bag=0, R_WM=np.eye(3), p_WM=np.zeros(3), cap_diameter=0.055,
                        cap_thickness=0.35 * 0.055, stipe_diameter=0.015, stipe_length=0.0375)
    assert m == pytest.approx(CalcShiitakeMassProperties(spec, ShiitakeMaterial())[0])
    assert lever == pytest.approx(spec.z_cap - spec.embed - 0.62 * 0.0375)
    assert EstimateMushroomMass(0.020)[0] > m > EstimateMushroomMass(0.010)[0]


def test_required_forces_by_hand():
    c = GripPolicyConfig(friction=0.5, safety_factor=2.0, carry_acceleration=3.0, cut_force_n=4.0,
                         torsion_radius=0.004)
    b = BreakawayConfig(pull_force_n=8.0, twist_torque_nm=0.06)
    m, lever, d = 0.05, 0.02, 0.016
    # place: max(m (g + a) / (2 mu), m (g + a) h / (2 mu r_t)) x s
    place = 2.0 * max(0.05 * (GRAVITY + 3.0) / 1.0, 0.05 * (GRAVITY + 3.0) * 0.02 / (1.0 * 0.004))
    assert place == pytest.approx(2.0 * 0.05 * 12.81 * 5.0)  # the tipping moment: 6.405 N
    assert RequiredGripForce(GripAction.PLACE, d, m, lever, c) == pytest.approx(place)
    assert RequiredGripForce(GripAction.HOLD_FOR_CUT, d, m, lever, c) == pytest.approx(2.0 * (0.05 * GRAVITY + 4.0))
    # twist: max(T / (2 mu d/2), F / (2 mu)) x s = max(0.06 / 0.008, 8) x 2
    assert RequiredGripForce(GripAction.TWIST, d, m, lever, c, b) == pytest.approx(2.0 * max(0.06 / 0.008, 8.0))
    # pull: max(F / (2 mu), the place rule) x s
    assert RequiredGripForce(GripAction.PULL, d, m, lever, c, b) == pytest.approx(max(2.0 * 8.0, place))
    # The breakaway thresholds come from the breakaway block alone.
    stronger = BreakawayConfig(pull_force_n=8.0, twist_torque_nm=0.12)
    assert RequiredGripForce(GripAction.TWIST, d, m, lever, c, stronger) == pytest.approx(2.0 * 0.12 / 0.008)
    # MaxCarryAcceleration inverts the place rule.
    f = RequiredGripForce(GripAction.PLACE, d, m, lever, c)
    assert MaxCarryAcceleration(f, m, lever, c) == pytest.approx(3.0)


def test_setpoint_is_clamped_by_the_hard_limit():
    free = GripSetpointFor(GripAction.TWIST, 0.012, 100.0)
    assert not free.limited and free.force_n == pytest.approx(free.required_n)
    capped = GripSetpointFor("twist", 0.012, 5.0)
    assert capped.limited and capped.force_n == 5.0 and capped.required_n == free.required_n
    assert capped.opening_m == pytest.approx(0.012 + GripPolicyConfig().opening_margin)
    # A thin stipe needs more squeeze to transmit the same breakaway torque.
    assert GripSetpointFor("twist", 0.010, 100.0).force_n > GripSetpointFor("twist", 0.020, 100.0).force_n
    # Never below the minimum.
    tiny = GripSetpointFor("place", 0.010, 30.0, mass_kg=1e-4, lever_m=1e-4)
    assert tiny.force_n == GripPolicyConfig().min_force_n
    with pytest.raises(ValueError):
        GripSetpointFor("squash", 0.015, 30.0)
    with pytest.raises(ValueError, match="grip_policy.safety_factor"):
        GripPolicyConfig(safety_factor=0.5)


def test_breakaway_rule():
    cfg = BreakawayConfig(pull_force_n=8.0, twist_torque_nm=0.06)
    a = np.array([0.0, -math.sqrt(0.5), math.sqrt(0.5)])
    hold = CheckBreakaway(7.9 * a + [1.0, 0, 0], 0.05 * a + [0.3, 0, 0], a, cfg)
    assert not hold.detached and hold.reason == "" and hold.pull_n == pytest.approx(7.9)
    pull = CheckBreakaway(8.1 * a, [0, 0, 0], a, cfg)
    assert pull.detached and pull.reason == "pull"
    assert not CheckBreakaway(-20.0 * a, [0, 0, 0], a, cfg).detached  # pushing into the bag
    twist = CheckBreakaway([0, 0, 0], -0.07 * a, 2.0 * a, cfg)  # either sense, any axis length
    assert twist.detached and twist.reason == "twist" and twist.twist_nm == pytest.approx(0.07)
    assert CheckBreakaway([0, 0, 0], [0, 0, 0], a, cfg, cut=True).reason == "cut"
    with pytest.raises(ValueError):
        CheckBreakaway([0, 0, 0], [0, 0, 0], [0, 0, 0], cfg)
    with pytest.raises(ValueError, match="breakaway.pull_force_n"):
        BreakawayConfig(pull_force_n=-1.0)
