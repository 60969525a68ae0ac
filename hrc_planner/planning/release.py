"""Where and how the carried mushroom goes down into the crate, clear of the mushrooms there.

`ReleasePose` chooses the release pose (over the lowest part of the crate, planning/crate.py)
and the straight way down to it. The mushrooms already lying in the crate are not in the
planning scene (they move as they land), so the way down is checked against them here
(`ClearOfPile`): wherever the carried mushroom's footprint (its cap's disc, its stipe beyond the
pads) or the fingertips pass over one of them (its disc of `LYING_RADII` cap radii about its cap
centre, as `ReleaseSpots` keeps the footprint off it), it must stay above that one's top by half
the release clearance. The way down shifts
the footprint over the chosen spot as it goes; a shift over the pile that the check refuses
goes over the spot at the carry's height first and straight down from there (`PileRoute`).
Without it, `learned_grasps` seed 0 (60 s) swept the carried stipe sideways, 6 cm, across the
upturned stipe of a mushroom in the crate on its way down (123 N on it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from pydrake.math import RigidTransform

from hrc_planner.planning.crate import LYING_RADII, ReleaseSpots
from hrc_planner.planning.task import CLOSED_FINGER, ReleaseOpening
from hrc_planner.planning.timing import SampleJointPath
from hrc_planner.planning.types import MushroomStatus, Observation, PlannerState
from hrc_planner.robot import PANDA_TCP_FRAME

# Places in the crate tried for a release, best first (planning/crate.py).
RELEASE_SPOTS = 5
# The outer face of each finger beyond its position, along the jaws [m] (the jaws opened wide,
# 8 cm, reach 5.2 cm from the grasp frame to each side).
FINGER_OUTER_M = 0.012
# The joint-space step at which a way down is checked against the pile [rad].
PILE_STEP_RAD = 0.01


@dataclass(frozen=True)
class CratePile:
    """The mushrooms lying in the crate and the carried one, for the way down.

    Attributes:
        lying: [M, 4] cap centre x, y, top z, cap radius of each mushroom in the crate [m].
        cap_G: [3] the carried cap's centre in the grasp frame [m]; cap_radius its radius.
        tip_G: [3] the fingertips' centre (the TCP frame) in the grasp frame [m].
        clearance: the release clearance [m] (the pile check keeps half of it).
    """

    lying: np.ndarray
    cap_G: np.ndarray
    cap_radius: float
    tip_G: np.ndarray
    clearance: float


def Pile(core, st: PlannerState, obs: Observation) -> Optional[CratePile]:
    """The crate's pile and the carried mushroom as measured now; None without a target's cap."""
    if core.crate_box is None or st.target is None or st.target >= len(obs.caps):
        return None
    lo, hi = core.crate_box
    lying = []
    for m in np.flatnonzero(np.asarray(obs.status) == MushroomStatus.IN_CRATE):
        if m < len(obs.caps) and np.all(obs.caps[m, :2] >= lo[:2]) and np.all(obs.caps[m, :2] <= hi[:2]):
            top = obs.tops[m] if m < len(obs.tops) else obs.caps[m, 2] + obs.caps[m, 3]
            lying.append([obs.caps[m, 0], obs.caps[m, 1], float(top), obs.caps[m, 3]])
    cap = np.array(obs.caps[st.target], dtype=float)
    if not np.all(np.isfinite(cap)):
        return None
    model = core.model
    X_now = model.X_WG(np.asarray(obs.q, dtype=float))
    tcp = model.plant.GetFrameByName(PANDA_TCP_FRAME, model.robot)
    tip_G = tcp.CalcPose(model.plant_context, model.G).translation()
    return CratePile(np.array(lying, dtype=float).reshape(-1, 4), X_now.inverse().multiply(cap[:3]), float(cap[3]),
                     np.asarray(tip_G, dtype=float), float(core.settings.release_clearance))  # fmt: skip


def ClearOfPile(model, pile: CratePile, configurations: Sequence[np.ndarray]) -> bool:
    """Whether the carried mushroom and the fingertips, at each arm configuration, stay above
    every lying mushroom they pass over by half the release clearance (module docstring)."""
    if not len(pile.lying):
        return True
    centres, radii, tops = pile.lying[:, :2], LYING_RADII * pile.lying[:, 3], pile.lying[:, 2]
    keep = 0.5 * pile.clearance
    for q in configurations:
        X = model.X_WG(q)
        cap = X.multiply(pile.cap_G)
        # The footprint `ReleaseSpots` places: the cap's disc, the stipe's end beyond the pads
        # and the fingertips (between the pads) as points, so a spot it chose passes.
        parts = ((cap, pile.cap_radius, cap[2] - pile.cap_radius),
                 (end := X.multiply(-pile.cap_G), 0.0, end[2]),
                 (tip := X.multiply(pile.tip_G), 0.0, tip[2]))  # fmt: skip
        for p, r, low in parts:
            over = np.linalg.norm(centres - p[:2], axis=1) < radii + r
            if np.any(over & (low < tops + keep)):
                return False
    return True


def PileRoute(model, pile: Optional[CratePile], waypoints: np.ndarray) -> bool:
    """Whether the natural spline through `waypoints` [K, n] (what the timing follows) keeps
    clear of the pile (`ClearOfPile`, sampled every `PILE_STEP_RAD`)."""
    return pile is None or ClearOfPile(model, pile, SampleJointPath(np.asarray(waypoints, dtype=float), PILE_STEP_RAD))


def ReleasePose(core, st: PlannerState, obs: Observation, q_cmd: np.ndarray) -> Optional[tuple]:
    """(q_over, q_low, via) : over the crate at `q_cmd`'s height (the carry's end), and straight
    below it the arm configuration at which the carried mushroom's lowest point (its cap centre
    less its radius, from `obs.caps`) is `release_clearance` above the crate's floor or the
    mushrooms already in the crate under it (their tops from `obs.tops`; cap centre plus radius
    where not measured); `via` the configurations [V, n] the way down passes first (none: in one
    straight joint-space line from `q_cmd`; `q_over`: over the spot first, where the straight
    line's shift would pass over the pile). The carried mushroom's footprint goes over the
    lowest part of the crate (planning/crate.py: the floor where a spot is free, where it leaves
    the most room for the next one); of the `RELEASE_SPOTS` best spots and the crate's middle,
    and the depths the hand fits to there, the one that leaves the shortest fall and that the
    arm reaches down clear of the pile and, the jaws open to `task.ReleaseOpening`, straight up.
    None when it is there already, no crate is known, or no way down is free."""
    pile = Pile(core, st, obs)
    if pile is None:
        return None
    model, settings = core.model, core.settings
    lo, hi = core.crate_box
    # The cap as measured (the arm at obs.q), where the hand takes it at q_cmd (the carry's
    # end, which the arm may not have reached yet).
    X = model.X_WG(q_cmd)
    cap = np.array([*X.multiply(pile.cap_G), pile.cap_radius])
    # The fingertips stay clear of the floor and the pile too (they may reach lower than the cap).
    tip_z = float(X.multiply(pile.tip_G)[2])
    # The carried mushroom is not in the planning scene: its footprint (the cap's disc and
    # the stipe out to as far beyond the pads as the cap is) goes inside the crate's walls.
    # As deep as the hand fits: the full drop, else less (the padded check, as the QP's
    # static rows keep that margin from the crate's walls).
    g = X.translation()
    base = g + (g - cap[:3])
    corners = [cap[:2] + [dx, dy] for dx in (-cap[3], cap[3]) for dy in (-cap[3], cap[3])]
    # And the jaws, which open there (they move along the grasp frame's y).
    fingers = 0.5 * ReleaseOpening(st)
    jaws = [g[:2] + sign * (fingers + FINGER_OUTER_M) * X.rotation().col(1)[:2] for sign in (-1.0, 1.0)]
    points = np.array(corners + jaws + [g[:2], base[:2]])
    static, wp = model.static, core.waypoints
    lowest = float(cap[2] - cap[3])
    options = []  # (the fall left after the release [m], shift, drop)
    for shift, floor in ReleaseSpots(points, lo, hi, pile.lying, best=RELEASE_SPOTS, cap=cap[[0, 1, 3]]):
        drop = min(lowest - (floor + settings.release_clearance), tip_z - (floor + 2.0 * settings.release_clearance))
        if drop <= 0.005 and not options:
            return None  # low enough over the best spot already: let go here
        options += [(lowest - fraction * drop - floor, shift, fraction * drop) for fraction in (1.0, 0.8, 0.6, 0.4, 0.2)
                    if fraction * drop > 0.005]  # fmt: skip
    over = {}
    for _, shift, drop in sorted(options, key=lambda o: o[0]):
        key = tuple(np.round(shift, 6))
        if key not in over:
            over[key] = model.SolveIK(RigidTransform(X.rotation(), g + [shift[0], shift[1], 0.0]), q_cmd,
                                      position_tolerance=0.002, angle_tolerance=0.05)  # fmt: skip
        q_over, ok = over[key]
        if not ok:
            continue
        X_low = RigidTransform(X.rotation(), g + [shift[0], shift[1], -drop])
        q_low, ok = model.SolveIK(X_low, q_over, position_tolerance=0.002, angle_tolerance=0.05)
        if not ok:
            continue
        with static.Ignoring(wp.Bodies([*st.removed, st.target])):
            # Down in one straight joint-space line (its footprint shift on the way: a stop at
            # q_over, a centimetre off, made a spline that bends back on itself, 0.1 s slower)
            # where that passes clear of the pile, else over the spot first; the jaws closed on
            # the stipe; and, opened by the release, back up to q_over (jaws that opened against
            # a wall held the arm there for 50 s).
            if not static.SplineFree(np.stack([q_low, q_over]), fingers):
                continue
            for via in ((), (q_over,)):
                down = np.stack([q_cmd, *via, q_low])
                if static.SplineFree(down, CLOSED_FINGER) and PileRoute(model, pile, down):
                    return q_over, q_low, tuple(via)
    return None
