"""Where in the crate a carried mushroom is set down: plain geometry, no Drake.

A mushroom let go over another one lands on it and may roll off it to the floor: a fall of a
mushroom's height, not of the release clearance (`default` seed 6: 26-27 N on landing, the
floor's force after a roll off the one below). The footprint of the carried mushroom (its cap's
disc, the pads and the stipe beyond them, seen from above) is therefore placed over the lowest
part of the crate's inside: over the floor where a spot is free, else over the lowest of the
mushrooms already there. Over the floor, the spot that leaves the most room for the next one
comes first (the most free spots left for a footprint of its size), the nearest to where the
hand is among equals. Filled from the middle out, the fifth mushroom of `default` reactive seed
1 found no free floor (four caps about the middle left gaps at both ends too narrow for its
footprint), was let go over them, rolled off and struck the floor at 29 N. Placing random caps
(radius 2-4 cm, the workcell's footprint and crate, 150 crates) one after another, on average
4.2 found the floor from the middle out, 4.4 nearest first, 6.0 from the corners in (the
footprint moved 9.7 cm on average), 6.4 by the room left (8.0 cm).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

# Spots tried per axis over the crate's inside.
GRID = 11
# The footprint keeps this far inside the crate's walls where it fits [m] (the hand's padding).
WALL_MARGIN = 0.01
# A mushroom lying in the crate is kept out of a disc of this many cap radii about its cap's
# centre (its cap, lying or standing, and a margin; the stipe under or beside the cap is short).
LYING_RADII = 1.25


def ReleaseSpots(footprint: np.ndarray, lo: np.ndarray, hi: np.ndarray, lying: np.ndarray,
                 best: Optional[int] = None, cap: Optional[np.ndarray] = None) -> list[tuple[np.ndarray, float]]:  # fmt: skip
    """Places for the footprint in the crate, best first.

    Args:
        footprint: [P, 2] points of the carried mushroom's outline from above, where it is now [m].
        lo, hi: [>=3] the crate's inside (floor at lo z) [m].
        lying: [M, 4] the mushrooms in the crate: cap centre x, y, their top z, cap radius [m].
        best: only the best this many, and the spot at the crate's middle (the most room for the
            hand, the last resort) after them where it is not among them; None: all.
        cap: [3] the carried cap's centre x, y (where it is now) and radius [m], for the room a
            spot leaves (default: the footprint's middle, half its smaller side).
    Returns:
        [(shift [2] that moves the footprint there, the floor z under it [m]), ...] by the floor's
        height; over the floor, the spot that leaves the most free floor spots for another
        footprint of this size first (with the mushroom lying there); then the nearest to where
        the footprint is. Every spot keeps the footprint `WALL_MARGIN` inside the crate's walls
        where it fits (else the one spot at the centre).
    """
    footprint = np.asarray(footprint, dtype=float)[:, :2]
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    lying = np.asarray(lying, dtype=float).reshape(-1, 4)
    half = 0.5 * (footprint.max(axis=0) - footprint.min(axis=0))
    centre = 0.5 * (footprint.max(axis=0) + footprint.min(axis=0))
    cap = np.array([*centre, float(np.min(half))]) if cap is None else np.asarray(cap, dtype=float)
    middle = 0.5 * (lo[:2] + hi[:2])
    axes = []
    for i in range(2):
        a, b = lo[i] + half[i], hi[i] - half[i]
        if b - a > 2.0 * WALL_MARGIN:
            a, b = a + WALL_MARGIN, b - WALL_MARGIN
        axes.append(np.linspace(a, b, GRID) if a < b else np.array([middle[i]]))
    centres = np.array([[x, y] for x in axes[0] for y in axes[1]])
    floors = np.full(len(centres), float(lo[2]))
    for px, py, top, r in lying:
        # The disc overlaps the footprint's box where its centre is within its radius of it.
        hit = _Overlaps(centres, half, np.array([px, py]), LYING_RADII * r)
        floors[hit] = np.maximum(floors[hit], float(top))
    on_floor = floors <= lo[2]
    room = np.zeros(len(centres), dtype=int)
    for j in np.flatnonzero(on_floor):
        # The mushroom let go here lies about where its cap is now, moved with the footprint.
        placed = cap[:2] + centres[j] - centre
        room[j] = int(np.sum(on_floor & ~_Overlaps(centres, half, placed, LYING_RADII * cap[2])))
    shift = np.linalg.norm(centres - centre, axis=1)
    order = sorted(range(len(centres)), key=lambda k: (round(floors[k], 4), -room[k], round(shift[k], 6)))
    spots = [(centres[k] - centre, float(floors[k]), k) for k in order]
    if best is not None:
        central = int(np.argmin(np.linalg.norm(centres - middle, axis=1)))
        spots = spots[:best] + ([s for s in spots if s[2] == central] if all(s[2] != central for s in spots[:best]) else [])
    return [(moved, floor) for moved, floor, _ in spots]


def _Overlaps(centres: np.ndarray, half: np.ndarray, point: np.ndarray, radius: float) -> np.ndarray:
    """[S] whether boxes (centres [S, 2], half sizes [2]) come within `radius` of `point` [2]."""
    nearest = np.clip(point[None], centres - half, centres + half)
    return np.linalg.norm(nearest - point, axis=1) < radius
