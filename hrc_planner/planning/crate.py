"""Where in the crate a carried mushroom is set down: plain geometry, no Drake.

A mushroom let go over another one lands on it and may roll off it to the floor: a fall of a
mushroom's height, not of the release clearance (`default` seed 6: 26-27 N on landing, the
floor's force after a roll off the one below). The footprint of the carried mushroom (its cap's
disc, the pads and the stipe beyond them, seen from above) is therefore placed over the lowest
part of the crate's inside: over the floor where a spot is free, else over the lowest of the
mushrooms already there; among equals the farthest from the crate's middle, so the crate fills
from its corners in and keeps the room in its middle for the mushrooms that come later. Filled
from the middle out, the fifth mushroom of `default` reactive seed 1 found no free floor (four
caps about the middle left gaps at both ends too narrow for its footprint), was let go over
them, rolled off and struck the floor at 29 N; placing random caps (radius 2-4 cm, the workcell's
footprint, 300 crates) one after another, 4.2 of them found the floor on average from the middle
out, 6.0 from the corners in.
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
                 best: Optional[int] = None) -> list[tuple[np.ndarray, float]]:  # fmt: skip
    """Places for the footprint in the crate, best first.

    Args:
        footprint: [P, 2] points of the carried mushroom's outline from above, where it is now [m].
        lo, hi: [>=3] the crate's inside (floor at lo z) [m].
        lying: [M, 4] the mushrooms in the crate: cap centre x, y, their top z, cap radius [m].
        best: only the best this many, and the spot at the crate's middle (the most room for the
            hand, the last resort) after them where it is not among them; None: all.
    Returns:
        [(shift [2] that moves the footprint there, the floor z under it [m]), ...] by the floor's
        height, then the farthest from the crate's centre first; every spot keeps the footprint
        `WALL_MARGIN` inside the crate's walls where it fits (else the one spot at the centre).
    """
    footprint = np.asarray(footprint, dtype=float)[:, :2]
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    lying = np.asarray(lying, dtype=float).reshape(-1, 4)
    half = 0.5 * (footprint.max(axis=0) - footprint.min(axis=0))
    centre = 0.5 * (footprint.max(axis=0) + footprint.min(axis=0))
    middle = 0.5 * (lo[:2] + hi[:2])
    axes = []
    for i in range(2):
        a, b = lo[i] + half[i], hi[i] - half[i]
        if b - a > 2.0 * WALL_MARGIN:
            a, b = a + WALL_MARGIN, b - WALL_MARGIN
        axes.append(np.linspace(a, b, GRID) if a < b else np.array([middle[i]]))
    spots = []
    for x in axes[0]:
        for y in axes[1]:
            c = np.array([x, y])
            floor = float(lo[2])
            for px, py, top, r in lying:
                # The disc overlaps the footprint's box where its centre is within its radius of it.
                nearest = np.clip([px, py], c - half, c + half)
                if np.linalg.norm(nearest - [px, py]) < LYING_RADII * r:
                    floor = max(floor, float(top))
            spots.append((floor, float(np.linalg.norm(c - middle)), c - centre))
    spots.sort(key=lambda s: (round(s[0], 4), -round(s[1], 6)))
    if best is not None:
        central = min(spots, key=lambda s: s[1])
        spots = spots[:best] + ([central] if all(s is not central for s in spots[:best]) else [])
    return [(shift, floor) for floor, _, shift in spots]
