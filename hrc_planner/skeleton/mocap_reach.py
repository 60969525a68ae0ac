"""Reach profiles from real motion capture, for retargeting onto the picking operator.

An arm extension in a mocap clip (the hand moving away from its shoulder, from a local minimum
of the shoulder-hand distance to the next maximum) is reduced to a profile that no longer
depends on the subject's size or the clip's placement: at normalised time u in [0, 1], the
hand's progress along the chord from its start to its end point, and its offsets across the
chord (toward "up" and sideways), all as fractions of the chord's length; and the extension's
duration. `PickingOperator` lays such a profile onto its own reach from the hand's start to the
pre-grip point on the shelf: the start and end points stay the picking task's, while the speed
profile, the path's curvature and the timing come from the real motion.

The CMU benchmark clips (`<root>/{train,test}/<action>/<action>_<N>.txt`) are read with
`hrc_planner.skeleton.cmu`; `ExtractReaches` takes any [T, J, 3] positions.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy.signal import find_peaks, savgol_filter

from hrc_planner.skeleton.cmu import CMU_38, CMU_ROW_HZ, expmap_fk, read_expmap_file

# Actions of the CMU benchmark with arm extensions (signalling, passing, throwing, kicking).
DEFAULT_REACH_ACTIONS: tuple[str, ...] = ("basketball", "basketball_signal", "directing_traffic", "soccer")
PROFILE_SAMPLES = 41


def MinimumJerkProgress(u: np.ndarray) -> np.ndarray:
    """The rest-to-rest minimum-jerk progress 10u^3 - 15u^4 + 6u^5 on u in [0, 1]."""
    u = np.asarray(u, dtype=float)
    return u**3 * (10 - 15 * u + 6 * u**2)


@dataclass(frozen=True)
class ReachLibrary:
    """Reach profiles.

    Attributes:
        profiles: [M, S, 3] per reach and normalised time u = linspace(0, 1, S): progress along
            the chord, offset toward up, offset sideways, as fractions of the chord length
            (progress 0 at u=0 and 1 at u=1, offsets 0 at both ends).
        durations: [M] reach durations [s].
        chord_lengths: [M] hand travel from start to end [m].
        sources: [M] "file:row" of each reach's start.
    """

    profiles: np.ndarray
    durations: np.ndarray
    chord_lengths: np.ndarray
    sources: tuple[str, ...]

    def __post_init__(self):
        p = np.asarray(self.profiles, dtype=float)
        if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] < 3:
            raise ValueError(f"ReachLibrary.profiles must be [M, S>=3, 3], got {p.shape}")
        m = p.shape[0]
        if np.shape(self.durations) != (m,) or np.shape(self.chord_lengths) != (m,) or len(self.sources) != m:
            raise ValueError("ReachLibrary: durations, chord_lengths and sources need one entry per profile")
        if not (np.isfinite(p).all() and np.all(np.asarray(self.durations) > 0)):
            raise ValueError("ReachLibrary: profiles must be finite and durations positive")

    def __len__(self) -> int:
        return int(self.profiles.shape[0])

    def Offset(self, k: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The residual of profile k from minimum-jerk progress, and its derivative in u.

        Returns:
            (r [T, 3], dr/du [T, 3]) in (chord, up, side) fractions of the chord length; zero
            at u = 0 and u = 1.
        """
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        grid = np.linspace(0.0, 1.0, self.profiles.shape[1])
        prof = self.profiles[k]
        slope = np.gradient(prof, grid, axis=0)
        r = np.stack([np.interp(u, grid, prof[:, i]) for i in range(3)], axis=-1)
        dr = np.stack([np.interp(u, grid, slope[:, i]) for i in range(3)], axis=-1)
        r[..., 0] -= MinimumJerkProgress(u)
        dr[..., 0] -= 30 * u**2 * (1 - u) ** 2
        return r, dr


def ChordFrame(chord: np.ndarray, up: np.ndarray) -> np.ndarray:
    """[3, 3] rows: the unit chord, the unit up direction across it, and chord x up."""
    c = np.asarray(chord, dtype=float)
    n = np.linalg.norm(c)
    if n < 1e-9:
        raise ValueError("ChordFrame: zero-length chord")
    c = c / n
    e1 = np.asarray(up, dtype=float) - np.dot(up, c) * c
    if np.linalg.norm(e1) < 1e-6:  # straight up or down: any perpendicular
        e1 = np.cross(c, [1.0, 0.0, 0.0] if abs(c[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 = e1 / np.linalg.norm(e1)
    return np.stack([c, e1, np.cross(c, e1)])


def ExtractReaches(
    xyz: np.ndarray,
    hz: float,
    *,
    shoulder: int,
    hand: int,
    up: np.ndarray,
    min_rise: float = 0.25,
    min_chord: float = 0.15,
    duration_range: tuple[float, float] = (0.3, 2.0),
    samples: int = PROFILE_SAMPLES,
    source: str = "",
) -> list[tuple[np.ndarray, float, float, str]]:
    """Arm extensions in one clip.

    Args:
        xyz: [T, J, 3] joint positions [m].
        hz: frame rate [1/s].
        shoulder, hand: joint indices.
        up: the clip's up direction [3].
        min_rise: least increase of the shoulder-hand distance, as a fraction of its largest
            value in the clip (the arm's reach).
        min_chord: least hand travel [m].
        duration_range: accepted durations [s].
    Returns:
        (profile [samples, 3], duration [s], chord length [m], source) per extension.
    """
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise ValueError(f"xyz must be [T, J, 3], got {xyz.shape}")
    if xyz.shape[0] < 9 or not np.isfinite(xyz[:, [shoulder, hand]]).all():
        return []
    # Savitzky-Golay over about 0.1 s: an odd window no longer than the clip.
    n = xyz.shape[0]
    window = min(int(round(0.1 * hz)) | 1, n if n % 2 else n - 1)
    hand_path = savgol_filter(xyz[:, hand], window, 3, axis=0) if window >= 5 else xyz[:, hand]
    rel = hand_path - xyz[:, shoulder]
    ext = np.linalg.norm(rel, axis=1)
    reach = float(ext.max())
    if reach < 1e-6:
        return []
    prominence = min_rise * reach
    maxima, _ = find_peaks(ext, prominence=prominence)
    minima, _ = find_peaks(-ext, prominence=prominence)
    minima = np.concatenate([[0], minima])
    out = []
    u = np.linspace(0.0, 1.0, samples)
    for i1 in maxima:
        before = minima[minima < i1]
        if not len(before):
            continue
        i0 = int(before[-1])
        # Onset and end: where the distance leaves the minimum's and enters the maximum's
        # plateau (2 % of the rise), so dwell at either end is not part of the reach.
        rise = ext[i1] - ext[i0]
        span = np.arange(i0, i1 + 1)
        i0 = int(span[ext[span] <= ext[i0] + 0.02 * rise][-1])
        span = np.arange(i0, i1 + 1)
        i1 = int(span[ext[span] >= ext[i1] - 0.02 * rise][0])
        T = (i1 - i0) / hz
        if not (duration_range[0] <= T <= duration_range[1]) or rise < prominence:
            continue
        chord = hand_path[i1] - hand_path[i0]
        D = float(np.linalg.norm(chord))
        if D < min_chord:
            continue
        F = ChordFrame(chord, up)
        seg = hand_path[i0 : i1 + 1] - hand_path[i0]
        grid = np.linspace(0.0, 1.0, len(seg))
        prof = np.stack([np.interp(u, grid, seg @ F[i]) for i in range(3)], axis=-1) / D
        if prof[:, 0].min() < -0.15 or prof[:, 0].max() > 1.25 or np.abs(prof[:, 1:]).max() > 0.6:
            continue  # not a reach toward its end point (a swing or a circle)
        prof[0], prof[-1] = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)
        out.append((prof, T, D, f"{source}:{i0}"))
    return out


@functools.lru_cache(maxsize=4)
def _LoadCmu(root: str, actions: tuple[str, ...], split: str) -> ReachLibrary:
    base = Path(root) / split
    if not base.is_dir():
        raise FileNotFoundError(f"CMU mocap folder not found: {base}")
    found = []
    names = list(CMU_38)
    for action in actions:
        folder = base / action
        if not folder.is_dir():
            raise FileNotFoundError(f"CMU mocap action folder not found: {folder}")
        for path in sorted(folder.glob("*.txt")):
            xyz = expmap_fk(read_expmap_file(path), units="m")  # [T, 38, 3], y up
            up = np.mean(xyz[:, names.index("head")] - xyz[:, names.index("root")], axis=0)
            for side in ("r", "l"):
                found += ExtractReaches(
                    xyz, CMU_ROW_HZ, shoulder=names.index(f"{side}_shoulder"), hand=names.index(f"{side}_hand"),
                    up=up, source=f"{action}/{path.name}/{side}",
                )  # fmt: skip
    if not found:
        raise ValueError(f"no arm extensions found in {base} for actions {list(actions)}")
    return ReachLibrary(
        np.stack([f[0] for f in found]), np.array([f[1] for f in found]), np.array([f[2] for f in found]),
        tuple(f[3] for f in found),
    )  # fmt: skip


def LoadCmuReachLibrary(
    root: str | Path, actions: Optional[Sequence[str]] = None, split: str = "train"
) -> ReachLibrary:
    """Arm extensions of the CMU benchmark clips under `root`/`split`/<action>/ (cached)."""
    return _LoadCmu(str(Path(root).resolve()), tuple(actions or DEFAULT_REACH_ACTIONS), split)
