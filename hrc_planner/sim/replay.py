"""Meshcat overlays of what the planner sees and intends, recorded into the replay.

- the operator's predicted hand path (small spheres at the predicted times),
- the planned gripper path (the QP's knots through forward kinematics),
- the target's grasp frames (triads).
Overlays are transforms of pre-made objects, so they animate in a recorded replay; in a recording
they are sampled every `OVERLAY_RECORD_PERIOD_S` (the planner's replanning period).

`CompactReplayHtml` makes the saved page light (below).
"""

from __future__ import annotations

import base64
import re

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform

PREDICTED_POINTS = 10
PLAN_POINTS = 9
HIDDEN = RigidTransform([0.0, 0.0, -10.0])
OVERLAY_RECORD_PERIOD_S = 0.1


class ReplayOverlay:
    def __init__(self, station, meshcat):
        self.st = station
        self.meshcat = meshcat
        for k in range(PREDICTED_POINTS):
            meshcat.SetObject(f"/overlay/predicted_hand/{k}", Sphere(0.012), Rgba(0.9, 0.2, 0.2, 0.8))
        for k in range(PLAN_POINTS):
            meshcat.SetObject(f"/overlay/plan/{k}", Sphere(0.01), Rgba(0.2, 0.4, 0.95, 0.8))
        self._triad("/overlay/grasp")

    def _triad(self, path: str, length: float = 0.05, radius: float = 0.003) -> None:
        from pydrake.geometry import Cylinder

        for axis, color in enumerate([Rgba(1, 0, 0, 1), Rgba(0, 1, 0, 1), Rgba(0, 0, 1, 1)]):
            X = RigidTransform()
            if axis == 0:
                from pydrake.math import RotationMatrix

                X = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [length / 2, 0, 0])
            elif axis == 1:
                from pydrake.math import RotationMatrix

                X = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [0, length / 2, 0])
            else:
                X = RigidTransform([0, 0, length / 2])
            self.meshcat.SetObject(f"{path}/{'xyz'[axis]}", Cylinder(radius, length), color)
            self.meshcat.SetTransform(f"{path}/{'xyz'[axis]}", X)

    def Update(self, root_context, t: float, recording: bool) -> None:
        when = t if recording else None
        st = self.st
        if st.predictor is not None:
            pred = st.predictor.GetOutputPort("predicted_motion").Eval(st.predictor.GetMyContextFromRoot(root_context))
            names = pred.joint_names
            hand = pred.joints[:, names.index("r_hand"), :] if "r_hand" in names else np.zeros((0, 3))
            idx = np.linspace(0, len(hand) - 1, PREDICTED_POINTS).astype(int) if len(hand) else []
            for k in range(PREDICTED_POINTS):
                ok = len(hand) and np.all(np.isfinite(hand[idx[k]]))
                X = RigidTransform(hand[idx[k]]) if ok else HIDDEN
                self.meshcat.SetTransform(f"/overlay/predicted_hand/{k}", X, when)
        planner_ctx = st.planner.GetMyContextFromRoot(root_context)
        plan = st.planner.GetOutputPort("plan").Eval(planner_ctx)
        path = plan.ee_path if plan.ee_path is not None else np.zeros((0, 3))
        for k in range(PLAN_POINTS):
            X = RigidTransform(path[k]) if k < len(path) else HIDDEN
            self.meshcat.SetTransform(f"/overlay/plan/{k}", X, when)
        X_grasp = HIDDEN
        if plan.target_id is not None:
            grasps = st.grasp_source.GetOutputPort("grasp_candidates").Eval(
                st.grasp_source.GetMyContextFromRoot(root_context)
            )
            mine = [g for g in grasps if g.mushroom_id == plan.target_id]
            if mine:
                X_grasp = mine[0].X_WG
        self.meshcat.SetTransform("/overlay/grasp", X_grasp, when)


# ---------------------------------------------------------------------------------------------
# A lighter replay: Meshcat records every dynamic frame at every publish (30 Hz), most of them
# standing still (shelf, crates, the mushrooms on their bags) or moving smoothly, as lists of
# {time, value} maps of doubles. The saved page keeps only the keyframes that linear
# interpolation (spherical for rotations) cannot replace within a tolerance, as flat float32
# arrays (three.js reads a track's `times` and `values` directly). The page's messages are
# msgpack, read and written with the `msgpack` package (a dependency of ray).

REPLAY_POSITION_TOLERANCE_M = 1e-3
REPLAY_ANGLE_TOLERANCE_RAD = np.radians(0.5)
_DATA_URI = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")
_FLOAT32_ARRAY = 23  # meshcat's msgpack extension type of a little-endian Float32Array


def _SegmentFits(times, values, a: int, e: int, quaternion: bool, tol: float) -> bool:
    """Whether the samples strictly between a and e lie within `tol` of the interpolation
    between samples a and e (metres, or radians for quaternions)."""
    if e - a < 2:
        return True
    w = ((times[a + 1:e] - times[a]) / (times[e] - times[a]))[:, None]
    v0, v1, inner = values[a], values[e], values[a + 1:e]
    if quaternion:
        v1 = v1 if v0 @ v1 >= 0 else -v1
        q = (1.0 - w) * v0 + w * v1
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        cos_half = np.clip(np.abs(np.sum(q * inner, axis=1)), 0.0, 1.0)
        return float(2.0 * np.arccos(cos_half.min())) <= tol
    return float(np.linalg.norm((1.0 - w) * v0 + w * v1 - inner, axis=1).max()) <= tol


def ReduceKeyframes(times, values, quaternion: bool, tol: float) -> np.ndarray:
    """Indices of the keyframes to keep (the first and the last among them) so that every
    dropped sample lies within `tol` of the interpolation between its kept neighbours.

    Greedy: from each kept keyframe the segment is grown as far as it fits (doubling, then
    bisecting), and the end of the longest fitting segment found is kept.

    Args:
        times: [K] increasing; values: [K, D] (D = 4, x y z w, for quaternions).
        quaternion: interpolate as rotations (normalised linear, close to slerp at these steps).
        tol: metres (positions) or radians (rotations).
    """
    times, values = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
    n = len(times)
    if n <= 2:
        return np.arange(n)
    keep, a = [0], 0
    while a < n - 1:
        good, step = a + 1, 1
        while good + step < n and _SegmentFits(times, values, a, good + step, quaternion, tol):
            good += step
            step *= 2
        lo, hi = good, min(good + step, n)  # fits at lo; not at hi (or past the end)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if _SegmentFits(times, values, a, mid, quaternion, tol):
                lo = mid
            else:
                hi = mid
        keep.append(lo)
        a = lo
    return np.asarray(keep)


def _CompactTrack(track: dict, position_tol: float, angle_tol: float) -> dict:
    import msgpack

    keys = track.get("keys")
    kind = str(track.get("type", "")).lower()
    if not keys or kind not in ("vector3", "quaternion"):
        return track
    times = np.array([k["time"] for k in keys], dtype=float)
    values = np.array([k["value"] for k in keys], dtype=float)
    quaternion = kind == "quaternion"
    kept = ReduceKeyframes(times, values, quaternion, angle_tol if quaternion else position_tol)
    out = {k: v for k, v in track.items() if k != "keys"}
    out["times"] = msgpack.ExtType(_FLOAT32_ARRAY, times[kept].astype("<f4").tobytes())
    out["values"] = msgpack.ExtType(_FLOAT32_ARRAY, values[kept].astype("<f4").tobytes())
    return out


def CompactReplayHtml(html: str, position_tolerance: float = REPLAY_POSITION_TOLERANCE_M,
                      angle_tolerance: float = REPLAY_ANGLE_TOLERANCE_RAD) -> str:  # fmt: skip
    """`Meshcat.StaticHtml()` with its animation's keyframes reduced (see above): every pose
    the replay shows is within `position_tolerance` [m] and `angle_tolerance` [rad] of the
    recorded one. The rest of the page is unchanged."""
    import msgpack

    def compact(match: re.Match) -> str:
        data = base64.b64decode(match.group(1))
        try:
            message = msgpack.unpackb(data, raw=False, strict_map_key=False)
        except ValueError:
            return match.group(0)
        if not (isinstance(message, dict) and message.get("type") == "set_animation"):
            return match.group(0)
        for animation in message.get("animations", []):
            clip = animation["clip"]
            clip["tracks"] = [_CompactTrack(t, position_tolerance, angle_tolerance) for t in clip["tracks"]]
        packed = msgpack.packb(message, use_bin_type=True)
        return match.group(0)[: match.start(1) - match.start(0)] + base64.b64encode(packed).decode("ascii")

    return _DATA_URI.sub(compact, html)


def ReplayAnimationBytes(html: str) -> int:
    """Characters of the page's animation message (base64): the part that grows with the run."""
    import msgpack

    total = 0
    for match in _DATA_URI.finditer(html):
        try:
            message = msgpack.unpackb(base64.b64decode(match.group(1)), raw=False, strict_map_key=False)
        except ValueError:
            continue
        if isinstance(message, dict) and message.get("type") == "set_animation":
            total += len(match.group(1))
    return total
