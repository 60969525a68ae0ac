"""Which target (mushroom) the operator's hand is heading to, and when it gets there.

Goal inference after the noisy-rational model of goal-directed motion (Dragan & Srinivasa,
"A policy-blending formalism for shared control", IJRR 2013; Ziebart et al. 2009): with
Euclidean path cost, the log-likelihood that a path segment aims at goal g grows with the
distance it closes toward g, ``|x_0 - g| - |x(t) - g|``. For each target i the predicted hand
path gives three pieces of evidence:

- progress p_i = d_0,i - d_min,i >= 0: how much of the distance to the target the path closes,
  up to its closest approach d_min,i (m);
- heading h_i = max(0, cos angle(v_0, g_i - x_0)) * min(1, |v_0| / heading_speed): whether the
  current hand velocity points at the target, scored as a von Mises likelihood of the heading
  angle with concentration kappa (angular spread about 1/sqrt(kappa) rad), gated by speed so
  that a still hand gives no heading evidence;
- capture c_i = exp(-d_min,i^2 / (2 r_c^2)): whether the path gets within the capture radius.

``score_i = p_i / progress_scale + kappa h_i + w_c c_i`` and ``P_i = softmax(score / temperature)``.
A hand that stands still or moves away from every target (from outside their capture radii)
closes no distance, has no heading toward any and captures none, so all scores are equal and
the distribution is exactly uniform; no target and no arrival time are reported then.

The expected arrival time is the first time the predicted path comes within
``arrival_tolerance`` of its closest approach to the most likely target, when that approach is
within the capture radius; otherwise the remaining distance over the current approach speed at
the end of the path, or None when the hand is not approaching the target.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads the field types.

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from hrc_planner.planning.types import Intent


@dataclass
class IntentConfig:
    """Parameters of the goal-inference model.

    Attributes:
        progress_scale: distance closed toward a target that multiplies its odds by e, m.
        heading_concentration: von Mises concentration kappa of the heading angle toward the
            target (dimensionless; 30 ~ 10 degrees spread): neighbouring mushrooms 10 cm apart
            seen from 0.5 m (11 degrees) differ by kappa (1 - cos 11 deg) = 0.55 in score.
        heading_speed: hand speed at which the heading counts fully, m/s (below it, linearly less).
        capture_radius: a path within this distance of a target reaches it, m.
        capture_weight: weight of reaching a target's capture radius (dimensionless).
        temperature: softmax temperature (> 0; larger: flatter distribution).
        arrival_tolerance: the arrival is the first time the path is within this distance of
            its closest approach, m (so a hand that rests on the target arrives when it stops,
            not at the end of the horizon). A minimum-jerk reach of length D and duration T
            comes within tol of its end T (tol / 10 D)^(1/3) early: 58 ms for 1 mm, 0.5 m, 1 s.
        velocity_window: time span of samples used to estimate the hand velocity, s.
        min_approach_speed: below this approach speed the hand is not arriving, m/s.
        min_probability: the most likely target is reported only from this probability on.
        min_hand_speed: of the operator's two hands, one moving slower than this over the first
            `velocity_window` of its predicted path gives no intent (`strategies.OperatorIntent`):
            a hanging hand, extrapolated from noisy observations, heads nowhere in particular
            but can score a confident heading. 0 asks every hand, m/s.
    """

    progress_scale: float = 0.05
    heading_concentration: float = 30.0
    heading_speed: float = 0.1
    capture_radius: float = 0.05
    capture_weight: float = 2.0
    temperature: float = 1.0
    arrival_tolerance: float = 0.001
    velocity_window: float = 0.1
    min_approach_speed: float = 0.02
    min_probability: float = 0.0
    min_hand_speed: float = 0.0

    def __post_init__(self):
        positive = (
            "progress_scale",
            "heading_speed",
            "capture_radius",
            "temperature",
            "velocity_window",
        )
        nonnegative = (
            "heading_concentration",
            "capture_weight",
            "arrival_tolerance",
            "min_approach_speed",
            "min_hand_speed",
        )
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"IntentConfig.{name} must be finite and > 0, got {v}")
        for name in nonnegative:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"IntentConfig.{name} must be finite and >= 0, got {v}")
        if not (0.0 <= self.min_probability <= 1.0):
            raise ValueError(f"IntentConfig.min_probability must be in [0, 1], got {self.min_probability}")


def _WindowVelocity(t: np.ndarray, x: np.ndarray, window: float, at_end: bool) -> np.ndarray:
    """Mean velocity [3] over the first (or last) `window` seconds of samples t [K], x [K, 3]."""
    if t.size < 2:
        return np.zeros(3)
    if at_end:
        i0 = int(np.searchsorted(t, t[-1] - window, side="right")) - 1
        i0 = min(max(i0, 0), t.size - 2)
        return (x[-1] - x[i0]) / (t[-1] - t[i0])
    i1 = int(np.searchsorted(t, t[0] + window, side="left"))
    i1 = min(max(i1, 1), t.size - 1)
    return (x[i1] - x[0]) / (t[i1] - t[0])


def _SegmentDistances(x: np.ndarray, g: np.ndarray):
    """Distances [N, K-1] from targets g [N, 3] to the path segments x[k] -> x[k+1], and the
    segment fraction u [N, K-1] of each closest point."""
    a, d = x[:-1], np.diff(x, axis=0)  # [K-1, 3]
    dd = np.einsum("kj,kj->k", d, d)
    rel = g[:, None, :] - a[None, :, :]  # [N, K-1, 3]
    u = np.einsum("nkj,kj->nk", rel, d) / np.where(dd > 0, dd, 1.0)
    u = np.clip(np.where(dd > 0, u, 0.0), 0.0, 1.0)
    closest = a[None] + u[..., None] * d[None]
    return np.linalg.norm(closest - g[:, None, :], axis=2), u


def _FirstTimeWithin(t, x, g, radius) -> Optional[float]:
    """First time the piecewise-linear path (t [K], x [K, 3]) comes within `radius` of g [3]."""
    dist = np.linalg.norm(x - g, axis=1)
    if dist[0] <= radius:
        return float(t[0])
    for k in range(t.size - 1):  # the first segment that ends inside, or dips inside
        a, d = x[k] - g, x[k + 1] - x[k]
        # |a + u d|^2 = r^2  ->  (d.d) u^2 + 2 (a.d) u + (a.a - r^2) = 0, smallest u in [0, 1]
        A, B, C = d @ d, 2.0 * (a @ d), a @ a - radius * radius
        if A <= 0:
            continue
        disc = B * B - 4 * A * C
        if disc < 0:
            continue
        u = (-B - math.sqrt(disc)) / (2 * A)
        if 0.0 <= u <= 1.0:
            return float(t[k] + u * (t[k + 1] - t[k]))
    return None


def EstimateIntent(
    hand_times,
    hand_positions,
    targets,
    *,
    target_ids,
    config: Optional[IntentConfig] = None,
) -> Intent:
    """Probability over targets that the hand is heading to, and its expected arrival time.

    Args:
        hand_times: [H] absolute times of the hand samples, s, increasing; the first valid
            sample is taken as the present (a predicted path starts now).
        hand_positions: [H, 3] hand positions in world, m; rows with NaN are ignored
            (occluded or missing prediction).
        targets: [N, 3] target positions in world, m, finite.
        target_ids: [N] integer ids of the targets (mushroom ids).
        config: model parameters (defaults when None).

    Returns:
        Intent with a probability per id (summing to 1), the expected absolute arrival time at
        the most likely target or None, and that target's id or None. No valid hand sample, or
        no targets, give a uniform (or empty) distribution, no target and no arrival time.

    Raises:
        ValueError: wrong shapes, non-finite targets or times, repeated ids, or times that
            do not increase.
    """
    config = config or IntentConfig()
    t = np.asarray(hand_times, dtype=float).reshape(-1)
    x = np.asarray(hand_positions, dtype=float)
    g = np.asarray(targets, dtype=float)
    ids = [int(i) for i in np.asarray(target_ids).reshape(-1)]
    if x.shape != (t.size, 3):
        raise ValueError(f"hand_positions must be [H={t.size}, 3], got {x.shape}")
    if g.ndim != 2 or g.shape[1] != 3:
        raise ValueError(f"targets must be [N, 3], got {g.shape}")
    if len(ids) != g.shape[0]:
        raise ValueError(f"target_ids must have N={g.shape[0]} entries, got {len(ids)}")
    if len(set(ids)) != len(ids):
        raise ValueError("target_ids must be unique")
    if not np.all(np.isfinite(g)):
        raise ValueError("targets contain NaN or inf")
    if not np.all(np.isfinite(t)):
        raise ValueError("hand_times contain NaN or inf")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("hand_times must be strictly increasing")
    n = len(ids)
    if n == 0:
        return Intent({}, None, None)

    valid = np.all(np.isfinite(x), axis=1)
    t, x = t[valid], x[valid]
    if t.size == 0:
        return Intent({i: 1.0 / n for i in ids}, None, None)

    d0 = np.linalg.norm(g - x[0], axis=1)  # [N]
    if t.size >= 2:
        seg_dist, seg_u = _SegmentDistances(x, g)  # [N, K-1]
        k_min = np.argmin(seg_dist, axis=1)
        d_min = seg_dist[np.arange(n), k_min]
    else:
        d_min = d0.copy()
    progress = np.maximum(d0 - d_min, 0.0)

    v0 = _WindowVelocity(t, x, config.velocity_window, at_end=False)
    speed0 = float(np.linalg.norm(v0))
    to_target = g - x[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (to_target @ v0) / (d0 * speed0)
    cos = np.where((d0 > 0) & (speed0 > 0), cos, 0.0)
    heading = np.maximum(cos, 0.0) * min(1.0, speed0 / config.heading_speed)
    capture = np.exp(-0.5 * (d_min / config.capture_radius) ** 2)

    score = (
        progress / config.progress_scale
        + config.heading_concentration * heading
        + config.capture_weight * capture
    ) / config.temperature
    score -= score.max()
    p = np.exp(score)
    p /= p.sum()
    probabilities = {i: float(pi) for i, pi in zip(ids, p)}

    best = int(np.argmax(p))
    if np.ptp(score) < 1e-12 or p[best] < config.min_probability:
        return Intent(probabilities, None, None)  # no evidence for any target

    arrival = None
    if d_min[best] <= config.capture_radius:
        arrival = _FirstTimeWithin(t, x, g[best], d_min[best] + config.arrival_tolerance)
    else:
        v_end = _WindowVelocity(t, x, config.velocity_window, at_end=True)
        to_best = g[best] - x[-1]
        d_end = float(np.linalg.norm(to_best))
        approach = float(v_end @ to_best) / d_end if d_end > 0 else 0.0
        if approach >= config.min_approach_speed and approach > 0:
            arrival = float(t[-1] + d_end / approach)
    return Intent(probabilities, arrival, ids[best])
