"""Where in its crate the robot lets a carried mushroom go: over the lowest ground it can find.

Pure geometry (numpy only), from what the planner observes: cap centres and radii. The carried
mushroom's footprint is an axis-aligned box in the horizontal plane (its cap's disc and the
stipe beyond the pads); a mushroom already in the crate is a ball of its cap radius about its
cap centre, so its top is at most centre + radius. Candidate spots are a lattice of shifts that
keep the footprint `margin` inside the walls; under each, the ground is the crate's floor or the
highest top of the crate's mushrooms whose disc meets the footprint. The lowest ground wins, and
among spots level to `level_tolerance`, the one nearest where the footprint is now (the shortest
move). The highest top anywhere in the crate, used for every spot, let a mushroom fall 6-15 cm to
the floor beside the pile and bruise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ReleaseSpot:
    """A shift [2] of the footprint in the horizontal plane [m], and the ground under it [m]."""

    shift: np.ndarray
    ground_z: float


def ReleaseSpots(
    footprint_lo, footprint_hi, crate_lo, crate_hi, caps_in_crate, *, margin: float = 0.025,
    grid: int = 7, level_tolerance: float = 0.005,
) -> list[ReleaseSpot]:  # fmt: skip
    """The release spots in the crate, best first (module docstring).

    Args:
        footprint_lo, footprint_hi: [2] the carried mushroom's footprint box now [m].
        crate_lo, crate_hi: [3] the crate's inside (floor at crate_lo z) [m].
        caps_in_crate: [K, 4] cap centres and radii of the mushrooms in the crate [m].
        margin: kept between the footprint and the walls [m]: room for the carried mushroom to
            swing in the eased grip while the hand moves over and down (with 1 cm a 76 mm cap
            swung onto the rim).
        grid: lattice points per axis.
        level_tolerance: grounds this close count as level [m].

    Returns an empty list when the footprint does not fit between the walls.
    """
    f_lo, f_hi = np.asarray(footprint_lo, float)[:2], np.asarray(footprint_hi, float)[:2]
    c_lo, c_hi = np.asarray(crate_lo, float), np.asarray(crate_hi, float)
    caps = np.asarray(caps_in_crate, dtype=float).reshape(-1, 4)
    axes = []
    for k in range(2):
        a, b = c_lo[k] + margin - f_lo[k], c_hi[k] - margin - f_hi[k]  # shifts that fit
        if b < a:
            return []
        axes.append(np.linspace(a, b, grid) if b - a > 1e-6 else np.array([0.5 * (a + b)]))
    X, Y = np.meshgrid(*axes, indexing="ij")
    shifts = np.column_stack([X.ravel(), Y.ravel()])  # [S, 2]
    ground = np.full(len(shifts), float(c_lo[2]))
    for cx, cy, cz, r in caps:
        lo, hi = f_lo + shifts, f_hi + shifts  # [S, 2]
        nearest = np.clip([cx, cy], lo, hi)
        meets = np.linalg.norm(nearest - [cx, cy], axis=1) <= r
        ground = np.where(meets, np.maximum(ground, cz + r), ground)
    move = np.linalg.norm(shifts, axis=1)
    order = np.lexsort((move, np.floor((ground - ground.min()) / level_tolerance)))
    return [ReleaseSpot(shift=shifts[k].copy(), ground_z=float(ground[k])) for k in order]
