"""Time-optimal parameterisation (hrc_planner.planning.timing)."""

import logging

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from hrc_planner.planning.timing import (
    JoinedReference,
    MakeTimingConfig,
    PANDA_ACCELERATION_LIMITS,
    PANDA_VELOCITY_LIMITS,
    TimedTrajectory,
    TimeParameterizePath,
    TimingConfig,
)

BACKENDS = ("drake", "toppra")
# Panda arm + the two finger joints (Franka hand: 0.2 m/s per finger).
PANDA9_V = list(PANDA_VELOCITY_LIMITS) + [0.2, 0.2]
PANDA9_A = list(PANDA_ACCELERATION_LIMITS) + [1.0, 1.0]


def _BangBangTime(distance, v, a):
    """Rest-to-rest minimum time of a 1-DOF move under |v| <= v, |a| <= a (hand-derived)."""
    if distance >= v * v / a:  # trapezoid: accelerate to v, cruise, brake
        return distance / v + v / a
    return 2.0 * np.sqrt(distance / a)  # triangle: never reaches v


def _DenseRatios(tt: TimedTrajectory, config: TimingConfig, samples=20001):
    t = np.linspace(0.0, tt.duration, samples)
    q, qd = tt.sample(t)
    qdd = tt.sample_acceleration(t)
    return (
        q,
        qd,
        np.max(np.abs(qd) / config.scaled_velocity_limits()),
        np.max(np.abs(qdd) / config.scaled_acceleration_limits()),
    )


def _RandomWaypoints(seed, k=6, n=7):
    return np.random.default_rng(seed).uniform(-2.0, 2.0, (k, n))


@pytest.fixture(scope="module")
def panda():
    """The workcell's Panda (arm + fingers, 9 positions, models/panda), welded to world."""
    logging.getLogger("drake").setLevel(logging.ERROR)
    from hrc_planner.sim.models import AddPanda

    plant = MultibodyPlant(0.0)
    AddPanda(plant, (0.0, 0.0, 0.0), 0.0, with_pedestal=False)
    plant.Finalize()
    return plant


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("velocity_limits", dict(velocity_limits=[1.0, -1.0], acceleration_limits=[1.0, 1.0])),
        ("velocity_limits", dict(velocity_limits=[1.0, np.nan], acceleration_limits=[1.0, 1.0])),
        ("acceleration_limits", dict(velocity_limits=[1.0, 1.0], acceleration_limits=[1.0])),
        ("acceleration_limits", dict(velocity_limits=[1.0], acceleration_limits=[0.0])),
        ("velocity_scale", dict(velocity_scale=0.0)),
        ("acceleration_scale", dict(acceleration_scale=1.5)),
        ("grid_points", dict(grid_points=1)),
        ("cartesian_speed_limit", dict(cartesian_speed_limit=-0.1)),
        ("cartesian_acceleration_limit", dict(cartesian_acceleration_limit=0.0)),
        ("backend", dict(backend="ruckig")),
    ],
)
def test_config_rejects_bad_values(field, kwargs):
    with pytest.raises(ValueError, match=field):
        TimingConfig(**kwargs)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("distance", [1.0, 0.2])  # trapezoid (1.0 >= v^2/a = 0.4) and triangle
def test_one_joint_straight_path_is_bang_bang(backend, distance):
    config = TimingConfig([2.0], [10.0], backend=backend)
    tt = TimeParameterizePath([[0.3], [0.3 + distance]], config)
    expected = _BangBangTime(distance, 2.0, 10.0)  # 0.7 s and 0.2828 s
    assert tt.duration == pytest.approx(expected, rel=5e-3)
    _, _, v_ratio, a_ratio = _DenseRatios(tt, config)
    assert v_ratio <= 1.01 and a_ratio <= 1.01
    # The trapezoid reaches the speed limit; the triangle peaks at sqrt(a d) = sqrt(2) < 2.
    peak = np.max(np.abs(tt.sample(np.linspace(0, tt.duration, 2001))[1]))
    assert peak == pytest.approx(min(2.0, np.sqrt(10.0 * distance)), rel=1e-2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_scale_factors_scale_the_limits(backend):
    config = TimingConfig([2.0], [10.0], velocity_scale=0.5, acceleration_scale=0.25, backend=backend)
    tt = TimeParameterizePath([[0.0], [-1.0]], config)
    assert tt.duration == pytest.approx(_BangBangTime(1.0, 1.0, 2.5), rel=5e-3)  # 1.4 s


def test_segment_scales_slow_the_flagged_segment_only():
    """1 rad at 2 rad/s, then 0.2 rad at a quarter of it (10 rad/s^2): accelerate 0.2 s, cruise
    0.6125 rad, brake to 0.5 rad/s over 0.1875 rad (0.15 s) before the knot, 0.1875 rad at
    0.5 rad/s, brake to rest over 0.0125 rad (0.05 s): 1.08125 s."""
    config = TimingConfig([2.0], [10.0], backend="toppra")
    waypoints = [[0.0], [1.0], [1.2]]
    tt = TimeParameterizePath(waypoints, config, segment_scales=[1.0, 0.25])
    assert tt.duration == pytest.approx(0.2 + 0.30625 + 0.15 + 0.375 + 0.05, rel=1e-2)
    q, qd = tt.sample(np.linspace(0.0, tt.duration, 4001))
    assert np.max(np.abs(qd[q[:, 0] >= 1.0 + 1e-9, 0])) <= 0.5 * 1.01  # slow past the knot
    assert np.max(np.abs(qd[:, 0])) == pytest.approx(2.0, rel=1e-2)  # full speed before it
    _, _, v_ratio, a_ratio = _DenseRatios(tt, config)
    assert v_ratio <= 1.01 and a_ratio <= 1.01
    # All ones: the plain solve; a repeated waypoint merges its segment's factor.
    plain = TimeParameterizePath(waypoints, config).duration
    assert TimeParameterizePath(waypoints, config, segment_scales=[1.0, 1.0]).duration == pytest.approx(plain, rel=1e-3)
    merged = TimeParameterizePath([[0.0], [1.0], [1.0], [1.2]], config, segment_scales=[1.0, 0.25, 0.25])
    assert merged.duration == pytest.approx(tt.duration, rel=1e-3)
    # Drake's Toppra has no varying limit: the smallest factor on the whole path.
    drake = TimeParameterizePath(waypoints, TimingConfig([2.0], [10.0], backend="drake"), segment_scales=[1.0, 0.25])
    assert drake.duration == pytest.approx(_BangBangTime(1.2, 0.5, 10.0), rel=5e-3)  # 2.45 s
    for bad in ([1.0], [1.0, 0.0], [1.0, 1.5], [1.0, float("nan")]):
        with pytest.raises(ValueError, match="segment_scales"):
            TimeParameterizePath(waypoints, config, segment_scales=bad)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", [0, 1, 3])
def test_random_panda_paths_respect_limits_and_endpoints(backend, seed):
    wp = _RandomWaypoints(seed)
    config = TimingConfig(backend=backend)
    tt = TimeParameterizePath(wp, config)
    q, qd, v_ratio, a_ratio = _DenseRatios(tt, config)
    assert v_ratio <= 1.01, v_ratio
    assert a_ratio <= 1.01, a_ratio
    # At least one limit is active somewhere (time-optimal, not merely feasible).
    assert max(v_ratio, a_ratio) > 0.99
    np.testing.assert_allclose(q[0], wp[0], atol=1e-9)
    np.testing.assert_allclose(q[-1], wp[-1], atol=1e-9)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
    # The path passes through every interior waypoint.
    for w in wp[1:-1]:
        assert np.min(np.linalg.norm(q - w, axis=1)) < 2e-3
    # The Drake trajectory behind the output port is the same q(t).
    for t in (0.0, 0.37 * tt.duration, tt.duration):
        np.testing.assert_allclose(tt.trajectory.value(t)[:, 0], tt.value(t), atol=1e-9)
    np.testing.assert_allclose(tt.velocity(0.5 * tt.duration), tt.sample([0.5 * tt.duration])[1][0])


def _ReachWaypoints(seed, k=8, n=7):
    """A replanning-sized path: a random walk of +-0.25 rad steps (sharp turns)."""
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(-0.25, 0.25, (k, n)), axis=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_between_grid_violations_are_refined_or_stretched_away(backend):
    wp = _ReachWaypoints(0)
    coarse = dict(grid_points=20, max_segment_length=1.0, max_grid_error=0.1, backend=backend)
    # check_samples=1 checks at grid points only, where TOPP-RA enforced the limits.
    raw = TimeParameterizePath(wp, TimingConfig(**coarse, check_samples=1, max_refinements=0))
    _, _, v_raw, a_raw = _DenseRatios(raw, TimingConfig(**coarse))
    assert max(v_raw, a_raw) > 1.2  # a coarse grid alone overshoots between grid points
    for fields in (dict(max_refinements=0), dict(max_refinements=2)):
        config = TimingConfig(**coarse, **fields)
        tt = TimeParameterizePath(wp, config)
        _, _, v_ratio, a_ratio = _DenseRatios(tt, config)
        assert v_ratio <= 1.01 and a_ratio <= 1.01
        assert tt.refinements == fields["max_refinements"] or tt.time_stretch == 1.0
    # Stretching alone costs time; refinement recovers most of it (fine grid as reference).
    fine = TimeParameterizePath(wp, TimingConfig(grid_points=2000, backend=backend)).duration
    stretched = TimeParameterizePath(wp, TimingConfig(**coarse, max_refinements=0))
    refined = TimeParameterizePath(wp, TimingConfig(**coarse, max_refinements=3))
    assert stretched.time_stretch > 1.0
    assert fine <= refined.duration * 1.005 and refined.duration <= stretched.duration
    # (the rest of a coarse grid stays conservative under the Interpolation discretisation)
    assert refined.duration == pytest.approx(fine, rel=0.05)
    assert refined.duration < 0.9 * stretched.duration


@pytest.mark.parametrize("seed", [0, 2])
def test_backends_agree_on_duration(seed):
    wp = _RandomWaypoints(seed, k=8)
    d = {b: TimeParameterizePath(wp, TimingConfig(backend=b)).duration for b in BACKENDS}
    assert d["toppra"] == pytest.approx(d["drake"], rel=0.02)


def test_outside_the_span_the_trajectory_holds_at_rest():
    wp = _RandomWaypoints(4, k=3)
    tt = TimeParameterizePath(wp, TimingConfig())
    np.testing.assert_allclose(tt.value(-1.0), wp[0], atol=1e-9)
    np.testing.assert_allclose(tt.value(tt.duration + 5.0), wp[-1], atol=1e-9)
    np.testing.assert_array_equal(tt.velocity(tt.duration + 5.0), 0.0)
    np.testing.assert_array_equal(tt.acceleration(-1.0), 0.0)
    with pytest.raises(ValueError, match="sample times"):
        tt.sample([0.0, np.nan])


def test_a_joined_reference_runs_the_first_to_its_end_then_the_second():
    """From `offset` the first reference's rest, then the second from where the first ends: the
    positions those of each at the shifted times, at rest at the split, one sample call the
    same as one at a time; a second that starts elsewhere is refused."""
    wp = _RandomWaypoints(5, k=3)
    first = TimeParameterizePath(wp, TimingConfig())
    second = TimeParameterizePath(np.vstack([wp[-1], wp[-1] + 0.3]), TimingConfig())
    offset = 0.7 * first.duration
    joined = JoinedReference(first, offset, second)
    split = first.duration - offset
    assert joined.duration == pytest.approx(split + second.duration)
    np.testing.assert_allclose(joined.value(0.0), first.value(offset), atol=1e-12)
    np.testing.assert_allclose(joined.value(0.5 * split), first.value(offset + 0.5 * split), atol=1e-12)
    np.testing.assert_allclose(joined.value(split), wp[-1], atol=1e-9)
    np.testing.assert_allclose(joined.velocity(split - 1e-9), 0.0, atol=1e-4)
    np.testing.assert_allclose(joined.value(split + 0.5 * second.duration), second.value(0.5 * second.duration))
    np.testing.assert_allclose(joined.value(joined.duration + 1.0), wp[-1] + 0.3, atol=1e-9)
    times = np.linspace(-0.1, joined.duration + 0.1, 23)
    q, qd = joined.sample(times)
    np.testing.assert_allclose(q, np.stack([joined.value(t) for t in times]))
    np.testing.assert_allclose(qd, np.stack([joined.velocity(t) for t in times]))
    np.testing.assert_allclose(joined.sample_positions(times), q)
    with pytest.raises(ValueError, match="starts"):
        JoinedReference(first, offset, TimeParameterizePath(np.vstack([wp[0], wp[1]]), TimingConfig()))
    with pytest.raises(ValueError, match="offset"):
        JoinedReference(first, first.duration + 1.0, second)


def test_config_loads_from_yaml():
    from pydrake.common.yaml import yaml_load_typed

    config = yaml_load_typed(
        schema=TimingConfig,
        data="{velocity_limits: [1.0, 2.0], acceleration_limits: [3.0, 4.0], "
        "cartesian_speed_limit: 0.25, backend: toppra}",
    )
    assert config.num_joints == 2 and config.cartesian_speed_limit == 0.25
    assert config.backend == "toppra"


def test_make_timing_config_reads_plant_limits(panda):
    config = MakeTimingConfig(panda, missing_acceleration_limit=2.0, velocity_scale=0.5)
    np.testing.assert_allclose(config.velocity_limits[:7], PANDA_VELOCITY_LIMITS)
    assert config.num_joints == panda.num_positions() and config.velocity_scale == 0.5
    assert all(np.isfinite(config.acceleration_limits))


@pytest.mark.parametrize("waypoints", [np.full((1, 7), 0.3), np.full((4, 7), -0.2)])
def test_degenerate_input_gives_a_hold(waypoints):
    tt = TimeParameterizePath(waypoints, TimingConfig())
    assert tt.duration == 0.0 and tt.backend == "hold"
    q, qd = tt.sample([0.0, 0.5, 2.0])
    np.testing.assert_array_equal(q, np.tile(waypoints[0], (3, 1)))
    np.testing.assert_array_equal(qd, 0.0)
    np.testing.assert_array_equal(tt.trajectory.value(1.0)[:, 0], waypoints[0])


def test_repeated_waypoints_are_merged():
    wp = _RandomWaypoints(5, k=3)
    tt = TimeParameterizePath(np.repeat(wp, 2, axis=0), TimingConfig())
    assert tt.duration == pytest.approx(TimeParameterizePath(wp, TimingConfig()).duration, rel=1e-9)


def test_bad_input_raises_clear_errors(panda):
    config = TimingConfig()
    wp = _RandomWaypoints(0, k=3)
    bad = wp.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        TimeParameterizePath(bad, config)
    with pytest.raises(ValueError, match="waypoints must be"):
        TimeParameterizePath(wp[:, :6], config)
    with pytest.raises(ValueError, match="needs a plant"):
        TimeParameterizePath(wp, TimingConfig(cartesian_speed_limit=0.3))
    with pytest.raises(ValueError, match="positions"):
        TimeParameterizePath(wp, config, plant=panda)  # 7 waypoint joints, 9 plant positions
    cfg9 = TimingConfig(PANDA9_V, PANDA9_A, cartesian_speed_limit=0.3, cartesian_frame="no_such_frame")
    with pytest.raises(ValueError, match="cartesian_frame"):
        TimeParameterizePath(np.zeros((2, 9)), cfg9, plant=panda)


def _PandaWaypoints(plant, seed, k=5):
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    return np.random.default_rng(seed).uniform(lo, hi, (k, plant.num_positions()))


def _PandaReach(plant, seed, k=8):
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    mid = 0.5 * (lo + hi)
    steps = np.random.default_rng(seed).uniform(-0.25, 0.25, (k, plant.num_positions()))
    steps[:, 7:] = 0.0  # fingers hold
    return np.clip(mid + np.cumsum(steps, axis=0), lo, hi)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind", ["wide", "reach"])
def test_cartesian_speed_cap_is_respected(panda, backend, kind):
    cap = 0.5 if kind == "wide" else 0.25
    wp = _PandaWaypoints(panda, seed=1) if kind == "wide" else _PandaReach(panda, seed=3)
    capped_cfg = TimingConfig(PANDA9_V, PANDA9_A, cartesian_speed_limit=cap, backend=backend)
    capped = TimeParameterizePath(wp, capped_cfg, plant=panda)
    free = TimeParameterizePath(wp, TimingConfig(PANDA9_V, PANDA9_A, backend=backend), plant=panda)
    assert capped.duration > free.duration

    # Frame speed by finite differences of the hand position along densely sampled q(t).
    context = panda.CreateDefaultContext()
    frame = panda.GetFrameByName("panda_hand")
    t = np.linspace(0.0, capped.duration, 6001)
    q, _ = capped.sample(t)
    p = np.empty((t.size, 3))
    for i, qi in enumerate(q):
        panda.SetPositions(context, qi)
        p[i] = frame.CalcPoseInWorld(context).translation()
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= 1.01 * cap
    assert speed.max() >= 0.95 * cap  # the cap is active, not merely satisfied
    # The uncapped path is faster than the cap somewhere (so the check above means something).
    q_free, _ = free.sample(np.linspace(0.0, free.duration, 3001))
    p_free = []
    for qi in q_free:
        panda.SetPositions(context, qi)
        p_free.append(frame.CalcPoseInWorld(context).translation())
    free_speed = np.linalg.norm(np.diff(p_free, axis=0), axis=1) / (free.duration / 3000)
    assert free_speed.max() > 1.5 * cap
    _, _, v_ratio, a_ratio = _DenseRatios(capped, capped_cfg)
    assert v_ratio <= 1.01 and a_ratio <= 1.01


def test_cartesian_acceleration_cap_is_respected(panda):
    cap = 2.0
    wp = _PandaReach(panda, seed=3)
    capped = TimeParameterizePath(
        wp, TimingConfig(PANDA9_V, PANDA9_A, cartesian_acceleration_limit=cap), plant=panda
    )
    free = TimeParameterizePath(wp, TimingConfig(PANDA9_V, PANDA9_A), plant=panda)
    context = panda.CreateDefaultContext()
    frame = panda.GetFrameByName("panda_hand")

    def peak(timed, step=0.002):  # per component, second differences of the hand's positions
        p = []
        for q in timed.sample_positions(np.arange(0.0, timed.duration, step)):
            panda.SetPositions(context, q)
            p.append(frame.CalcPoseInWorld(context).translation())
        return np.abs(np.diff(p, 2, axis=0)).max() / step**2

    assert peak(free) > 2.0 * cap and capped.duration > free.duration
    assert 0.9 * cap <= peak(capped) <= 1.05 * cap  # active, and held between the grid points
    with pytest.raises(ValueError, match="drake backend"):
        TimeParameterizePath(wp, TimingConfig(PANDA9_V, PANDA9_A, cartesian_acceleration_limit=cap,
                                              backend="toppra"), plant=panda)  # fmt: skip
    with pytest.raises(ValueError, match="needs a plant"):
        TimeParameterizePath(wp, TimingConfig(PANDA9_V, PANDA9_A, cartesian_acceleration_limit=cap))


def test_cartesian_cap_backends_agree(panda):
    wp = _PandaWaypoints(panda, seed=2, k=4)
    d = [
        TimeParameterizePath(
            wp, TimingConfig(PANDA9_V, PANDA9_A, cartesian_speed_limit=0.4, backend=b), plant=panda
        ).duration
        for b in BACKENDS
    ]
    assert d[1] == pytest.approx(d[0], rel=0.02)
