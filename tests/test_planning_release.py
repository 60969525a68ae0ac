"""Where the robot lets a carried mushroom go in its crate (planning/release.py)."""

import numpy as np
import pytest

from hrc_planner.planning.release import ReleaseSpots

CRATE_LO = np.array([1.058, -0.552, 0.438])  # the workcell's crate inside, 284 x 204 mm
CRATE_HI = np.array([1.342, -0.348, 0.55])


def _Footprint(x, y, half=0.03):
    return np.array([x - half, y - half]), np.array([x + half, y + half])


def test_an_empty_crate_takes_the_mushroom_where_it_is_on_the_floor():
    lo, hi = _Footprint(1.20, -0.45)
    best = ReleaseSpots(lo, hi, CRATE_LO, CRATE_HI, [])[0]
    np.testing.assert_allclose(best.shift, 0.0, atol=1e-9)
    assert best.ground_z == pytest.approx(CRATE_LO[2])


def test_a_mushroom_under_the_hand_moves_the_release_beside_it_onto_the_floor():
    # A cap of radius 30 mm lies at the crate's centre, its top 60 mm above the floor. Over it,
    # the ground is its top; the best spot is the nearest one whose footprint clears its disc.
    lo, hi = _Footprint(1.20, -0.45)
    cap = [1.20, -0.45, CRATE_LO[2] + 0.03, 0.03]
    spots = ReleaseSpots(lo, hi, CRATE_LO, CRATE_HI, [cap])
    best = spots[0]
    assert best.ground_z == pytest.approx(CRATE_LO[2])
    # Its footprint (half-width 30 mm) no longer meets the disc (radius 30 mm).
    centre = np.array([1.20, -0.45]) + best.shift
    nearest = np.clip(cap[:2], centre - 0.03, centre + 0.03)
    assert np.linalg.norm(nearest - cap[:2]) > cap[3]
    # Inside the walls with the margin.
    assert np.all(centre - 0.03 >= CRATE_LO[:2] + 0.025 - 1e-9) and np.all(centre + 0.03 <= CRATE_HI[:2] - 0.025 + 1e-9)
    # The spot over the cap is among the candidates, ranked after every floor spot.
    over = [s for s in spots if np.linalg.norm(s.shift) < 1e-9]
    assert over and over[0].ground_z == pytest.approx(cap[2] + cap[3])
    floors = [k for k, s in enumerate(spots) if s.ground_z == pytest.approx(CRATE_LO[2])]
    assert max(floors) < next(k for k, s in enumerate(spots) if s is over[0])


def test_a_full_floor_gives_the_lowest_top_and_a_footprint_wider_than_the_crate_none():
    lo, hi = _Footprint(1.20, -0.45)
    xs, ys = np.linspace(1.08, 1.32, 5), np.linspace(-0.53, -0.37, 3)
    caps = [[x, y, CRATE_LO[2] + 0.03 + 0.01 * (x > 1.30), 0.035] for x in xs for y in ys]
    best = ReleaseSpots(lo, hi, CRATE_LO, CRATE_HI, caps)[0]
    assert best.ground_z == pytest.approx(CRATE_LO[2] + 0.065)  # on the pile, not on the higher row
    assert ReleaseSpots(*_Footprint(1.20, -0.45, half=0.12), CRATE_LO, CRATE_HI, []) == []
