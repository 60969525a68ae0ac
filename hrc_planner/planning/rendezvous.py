"""Pure helpers of the rendezvous: meeting times, progress rates and grasp sides.

The planner follows a time-optimal (TOPP-RA) reference at a progress rate r = dtau/dt in
[0, 1]. A uniform rate is a uniform time stretch of the reference, so joint velocities scale by
r and accelerations by r^2, and a stretched reference stays within the limits TOPP-RA kept.
Two things lower the rate: a meeting time later than the fastest arrival (the robot arrives
with the hand rather than before it), and speed and separation monitoring (the robot's speed
near the operator). The functions here take plain arrays and are tested without a Diagram.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np


def MeetingRate(remaining_s: float, time_to_meeting_s: Optional[float], *, min_rate: float = 0.15) -> float:
    """Progress rate [0 < r <= 1] that makes the rest of a reference end at the meeting time.

    Args:
        remaining_s: time the reference still needs at full rate (TOPP-RA's fastest) [s], >= 0.
        time_to_meeting_s: meeting time minus now [s]; None, NaN or not later than the fastest
            arrival: full rate (the robot cannot be earlier than the fastest arrival).
        min_rate: lower bound, so that a far-off meeting time does not freeze the robot.

    Returns:
        r = clip(remaining_s / time_to_meeting_s, min_rate, 1).
    """
    if not (0.0 < min_rate <= 1.0):
        raise ValueError(f"min_rate must be in (0, 1], got {min_rate}")
    remaining_s = float(remaining_s)
    if not np.isfinite(remaining_s) or remaining_s < 0:
        raise ValueError(f"remaining_s must be finite and >= 0, got {remaining_s}")
    if time_to_meeting_s is None or not np.isfinite(time_to_meeting_s) or time_to_meeting_s <= remaining_s:
        return 1.0
    return float(np.clip(remaining_s / time_to_meeting_s, min_rate, 1.0))


def HandRest(times, positions, *, tolerance: float = 0.01) -> tuple[Optional[float], Optional[np.ndarray]]:
    """When and where a predicted hand path comes to rest.

    The rest time is the first sample from which the path stays within `tolerance` of its final
    position until the end of the horizon.

    Args:
        times: [H] increasing absolute times [s].
        positions: [H, 3] hand positions [m]; rows with NaN are ignored.
        tolerance: radius around the final position counted as at rest [m].

    Returns:
        (rest time [s], final position [3]); (None, None) without valid samples.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    x = np.asarray(positions, dtype=float)
    if x.shape != (t.size, 3):
        raise ValueError(f"positions must be [H={t.size}, 3], got {x.shape}")
    valid = np.all(np.isfinite(x), axis=1) & np.isfinite(t)
    t, x = t[valid], x[valid]
    if t.size == 0:
        return None, None
    far = np.linalg.norm(x - x[-1], axis=1) > tolerance
    if not far.any():
        return float(t[0]), x[-1].copy()
    return float(t[np.flatnonzero(far)[-1] + 1]), x[-1].copy()


def JointSpeeds(times, joints) -> np.ndarray:
    """Speeds [J] of each joint over the first two valid samples of a prediction [m/s].

    Args:
        times: [H] increasing times [s].
        joints: [H, J, 3] positions [m]; NaN samples give a NaN speed for that joint.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    x = np.asarray(joints, dtype=float)
    if t.size < 2:
        return np.zeros(x.shape[1])
    return np.linalg.norm(x[1] - x[0], axis=1) / (t[1] - t[0])


def OrderGraspsAwayFrom(grasps: Sequence, hand_position: Optional[np.ndarray], standoff: float = 0.1) -> list:
    """Grasp candidates ordered so that the gripper approaches from the side away from the hand.

    The gripper body sits behind the grasp frame along -z_G (the approach axis points into the
    stipe), so the side away from the hand is the one whose stand-off point p - standoff z_G is
    farthest from the hand. Ties are broken by quality.

    Args:
        grasps: GraspCandidate-like objects with `X_WG` and `quality`.
        hand_position: [3] the operator's hand (where it grips the stipe) [m]; None: by quality.
        standoff: distance behind the grasp frame of the point compared [m].
    """
    if hand_position is None or not np.all(np.isfinite(hand_position)):
        return sorted(grasps, key=lambda g: -g.quality)
    h = np.asarray(hand_position, dtype=float)

    def key(g):
        R, p = g.X_WG.rotation(), g.X_WG.translation()
        back = p - standoff * R.col(2)
        return (-round(float(np.linalg.norm(back - h)), 3), -g.quality)

    return sorted(grasps, key=key)


def ReachArrival(times, positions, target, *, radius: float, rest_speed: float = 0.002) -> Optional[float]:
    """When a predicted hand reach arrives at a target: the first sample within `radius` of the
    target at which the hand speed has dropped below `rest_speed` (a minimum-jerk reach ends at
    rest on what it grips).

    Args:
        times: [H] increasing absolute times [s].
        positions: [H, 3] hand positions [m]; NaN rows are ignored.
        target: [3] the target point [m].
        radius: how close to the target the hand must be [m].
        rest_speed: hand speed counted as arrived [m/s].

    Returns:
        The arrival time [s] (linearly interpolated between samples), or None.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    x = np.asarray(positions, dtype=float)
    if x.shape != (t.size, 3):
        raise ValueError(f"positions must be [H={t.size}, 3], got {x.shape}")
    valid = np.all(np.isfinite(x), axis=1)
    t, x = t[valid], x[valid]
    if t.size < 2:
        return None
    speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(t)  # [H-1], segment k
    near = np.linalg.norm(x[1:] - np.asarray(target, dtype=float), axis=1) <= radius
    hits = np.flatnonzero(near & (speed < rest_speed))
    if not hits.size:
        return None
    k = int(hits[0])
    if k == 0:
        return float(t[0])
    # Interpolate where the speed crosses rest_speed between segments k-1 and k.
    s0, s1 = speed[k - 1], speed[k]
    w = 1.0 if s0 <= s1 else float(np.clip((s0 - rest_speed) / (s0 - s1), 0.0, 1.0))
    return float(0.5 * (t[k - 1] + t[k]) + w * 0.5 * (t[k + 1] - t[k - 1]))
