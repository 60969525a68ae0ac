"""Pure rendezvous helpers: meeting rates, rest and arrival times of predicted hand paths."""

import numpy as np
import pytest

from hrc_planner.planning.kto_baseline import KtoBaselineConfig
from hrc_planner.planning.rendezvous import HandRest, JointSpeeds, MeetingRate, ReachArrival


def test_meeting_rate_stretches_only_when_the_meeting_is_later():
    assert MeetingRate(1.0, 2.0) == pytest.approx(0.5)
    assert MeetingRate(1.0, 0.5) == 1.0  # cannot be earlier than the fastest arrival
    assert MeetingRate(1.0, None) == 1.0 and MeetingRate(1.0, float("nan")) == 1.0
    assert MeetingRate(0.1, 100.0, min_rate=0.2) == 0.2
    with pytest.raises(ValueError):
        MeetingRate(-1.0, 2.0)
    with pytest.raises(ValueError):
        MeetingRate(1.0, 2.0, min_rate=0.0)


def _MinJerk(t, t0, T, a, b):
    s = np.clip((t - t0) / T, 0.0, 1.0)[:, None]
    return a + (10 * s**3 - 15 * s**4 + 6 * s**5) * (b - a)


def test_reach_arrival_and_rest_of_a_minimum_jerk_reach():
    t = np.arange(0.0, 4.0, 0.04)
    a, b = np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.1, 0.2])
    x = _MinJerk(t, 0.5, 2.0, a, b)
    arrival = ReachArrival(t, x, b, radius=0.05)
    assert arrival == pytest.approx(2.5, abs=0.06)  # a little early: the hand slows to rest
    assert ReachArrival(t, x, b + [0.5, 0, 0], radius=0.05) is None  # never gets there
    t_rest, p = HandRest(t, x, tolerance=0.01)
    assert p == pytest.approx(b) and 2.0 < t_rest <= 2.5
    x[10:20] = np.nan  # occluded samples are skipped
    assert ReachArrival(t, x, b, radius=0.05) == pytest.approx(arrival)
    assert HandRest(t, np.full_like(x, np.nan)) == (None, None)
    with pytest.raises(ValueError):
        ReachArrival(t, x[:-1], b, radius=0.05)


def test_joint_speeds_from_the_first_two_samples():
    joints = np.zeros((3, 2, 3))
    joints[1, 0] = [0.1, 0.0, 0.0]
    joints[1, 1] = np.nan
    v = JointSpeeds([0.0, 0.1, 0.2], joints)
    assert v[0] == pytest.approx(1.0) and np.isnan(v[1])


def test_baseline_config_is_validated():
    with pytest.raises(ValueError):
        KtoBaselineConfig(num_control_points=3)
    with pytest.raises(ValueError):
        KtoBaselineConfig(velocity_scale=0.0)
