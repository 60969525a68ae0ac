"""IK waypoints of a grasp (pre-grasp, straight approach, pull-out) and the phase references.

`Waypoints` solves the IK of one grasp frame against the planning scene; `ForMushroom` tries a
mushroom's grasp candidates in order and caches the result in a dict the caller keeps (the
planner keeps it in its state). Mushrooms that left their bags are passed as `removed`: their
geometries are left out of every query, so the planning model itself is never changed.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Callable, Optional, Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from hrc_planner.planning.paths import HeldShape, PathPlanner
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.rendezvous import OrderGraspsAwayFrom
from hrc_planner.planning.settings import PlannerConfig
from hrc_planner.planning.timing import (
    SampleJointPath,
    StretchTime,
    TimedTrajectory,
    TimeParameterizePath,
    TimingConfig,
)
from hrc_planner.planning.types import TargetPlan

_log = logging.getLogger(__name__)
# The straight approach's last stretch, as a fraction of the stand-off (27 mm of 90): where the
# stipe comes between the open pads, at the slow speed; the rest of it at free-space speed.
STIPE_SEGMENT_FRACTION = 0.3
# The hand's clearance to the target's cap (and, but for the pads, its stipe) on the straight
# approach [m]: the IK's position tolerance (2 mm) and a millimetre more.
TARGET_MARGIN = 0.003
# The open pads' clearance to the target's stipe on the straight approach [m] (a centred grasp
# leaves half the jaw's opening margin, 6 mm, on each side).
PAD_MARGIN = 0.001
# How far a grasp point may slide down its stipe, away from the cap, to give the pads that
# clearance [m]. Stipes are 20-50 mm long, the point 62 % up: a slide that brings the pads to
# the bag is refused by the edge checks like any other contact.
GRASP_SLIDES_M = (0.0, 0.004, 0.008)
# How far a grasp point may slide up its stipe, toward the cap, where the hand at the grasp
# grazes the scene (closer than the static margin: the pads by the bag at a point low on the
# stipe, a few millimetres of a detector's error along it) [m].
GRASP_UP_SLIDES_M = (0.002, 0.004)
# How far from the pre-grasp and from the pull-out's end, back along the approach axis or up,
# the paths to and from the shelf may pass (via configurations) [m]: the straight joint-space
# edge from the crate to a pre-grasp between the boards sweeps the hand through the bags, and a
# search's path around them took 1.5-2 times the straight edge's travel time.
STAGE_DISTANCES_M = (0.06, 0.12, 0.2, 0.3)
# The spacing of the samples that measure a carried mushroom's acceleration in the hand [s].
HAND_ACCELERATION_STEP_S = 0.01
# A carry's reference is timed again with lower joint accelerations this many times at most
# before what is left of its excess hand acceleration is removed uniformly.
HELD_REFINEMENTS = 2
# The per-component cap on the hand's acceleration a carry's timing starts from, as a multiple of
# the limit on its norm: three components at the cap make a norm sqrt(3) times it, one alone
# the cap; it comes down by the excess measured on the samples (`WithinHandAcceleration`).
HAND_CAP_START = 1.4
# What a grasp candidate's quality is worth against travel when the candidates of one mushroom
# are ranked [s per unit of quality]: a grasp 0.1 less likely to hold is taken for 0.1 s less.
QUALITY_SECONDS = 1.0


def HeldSpheres(model: PlanningModel, geometries, cap: np.ndarray, q: np.ndarray,
                X_WGrasp: Optional[RigidTransform] = None) -> tuple:  # fmt: skip
    """A held mushroom as spheres fixed in the grasp frame, ((centre [3], radius [m]), ...).

    Its cap (`cap`: centre [3] and radius in world, measured with the arm at `q`), and its stipe:
    the planning scene's cylinder among `geometries` where it grew, expressed in the grasp frame
    it was gripped in (`X_WGrasp`), moved by the cap's slip in the hand since: spheres of the
    stipe's radius a radius apart from its base, beyond the pads, up to under the cap. Without
    `X_WGrasp` or a cylinder, the cap alone."""
    cap = np.asarray(cap, dtype=float)
    p_cap = model.X_WG(q).inverse().multiply(cap[:3])
    spheres = [(p_cap, float(cap[3]))]
    stipe = model.StipeAxis(geometries) if X_WGrasp is not None else None
    if stipe is None:
        return tuple(spheres)
    top, base, radius = stipe  # the stipe's top is the cap's centre
    X_GW = X_WGrasp.inverse()
    base_G = X_GW.multiply(base) + (p_cap - X_GW.multiply(top))
    length = float(np.linalg.norm(base_G - p_cap))
    for s_k in np.arange(length, 0.0, -max(radius, 1e-3)):
        p = p_cap + (base_G - p_cap) * (s_k / max(length, 1e-9))
        if s_k + radius > cap[3]:  # not inside the cap's sphere
            spheres.append((p, radius))
    return tuple(spheres)


def MakeTimings(model: PlanningModel, settings: PlannerConfig) -> tuple[TimingConfig, TimingConfig]:
    """The TOPP-RA configs of the free-space phases and of the slow stretches at a stipe.

    Free space at the joints' speed and acceleration limits (the Panda's own): the separation
    monitor slows the progress near the operator and the certification gate checks each command,
    so the reference need not. At 85 % of the speeds and 90 % of the accelerations (a margin for
    the QP to catch up after a slowed tick) the robot cycle of `default` (60 s, reactive) was
    5.25 / 4.74 / 5.70 s on seeds 4 / 12 / 14, at the limits 4.98 / 4.63 / 5.26 s, with the
    clearance to the operator unchanged (0.18 / 0.17-0.29 / 0.18 m; seed 3: 0.11 m, where an
    earlier planner without the gate's present checks came to 0.033 m at the limits). The
    stretches at the stipe (the last part of the straight approach, the break-away) at 25 % of
    the speeds, 60 % of the accelerations (a pad that meets a stipe off its grasp point meets it
    slowly)."""
    s = settings

    def timing(velocity_fraction: float, acceleration_fraction: float) -> TimingConfig:
        return TimingConfig(
            velocity_limits=list(model.v_max), acceleration_limits=list(model.a_max),
            velocity_scale=velocity_fraction * s.velocity_scale,
            acceleration_scale=acceleration_fraction * s.acceleration_scale,
            backend=s.timing_backend, grid_points=60,
        )  # fmt: skip

    return timing(1.0, 1.0), timing(0.25, 0.6)


def WithinHandAcceleration(waypoints: np.ndarray, reference: TimedTrajectory, timing: TimingConfig,
                           peak_of: Callable[[TimedTrajectory], float], limit: float,
                           plant=None, frame: Optional[str] = None) -> TimedTrajectory:  # fmt: skip
    """`reference` (the waypoints timed with `timing`) slowed so that its hand acceleration
    (`peak_of`, m/s^2) is at most `limit`: the fastest of slowed uniformly (`StretchTime`:
    speeds / k, accelerations / k^2), timed again with the joints' acceleration limits lowered
    by the excess (the speeds kept where the path is straight) and, given `plant` (a kinematic
    plant of the arm alone with the hand's `frame`), timed again with each component of the
    hand's acceleration capped by Drake's TOPP-RA (slowed only where the hand turns or speeds
    up). Each lowers its limit by the excess up to `HELD_REFINEMENTS` times and what is left
    is removed uniformly, so the limit holds on the samples."""
    limit = max(limit, 1e-3)
    peak = peak_of(reference)
    if peak <= limit:
        return reference
    best = StretchTime(reference, float(np.sqrt(peak / limit)))

    def joints(fraction):
        scale = timing.acceleration_scale * min(1.0, fraction)
        return TimeParameterizePath(waypoints, dataclasses.replace(timing, acceleration_scale=scale))

    def hand(fraction):
        capped = dataclasses.replace(timing, cartesian_acceleration_limit=limit * fraction, cartesian_frame=frame,
                                     backend="drake")  # fmt: skip
        return TimeParameterizePath(waypoints, capped, plant=plant)

    for make, fraction in [(joints, 0.97 * limit / peak)] + ([(hand, HAND_CAP_START)] if plant is not None else []):
        for _ in range(HELD_REFINEMENTS):
            try:
                slowed = make(fraction)
            except RuntimeError:  # no parameterisation found under this cap: the others stand
                slowed, excess = best, 1.0
                break
            excess = peak_of(slowed) / limit
            if excess <= 1.0:
                break
            fraction *= 0.97 / excess
        if excess > 1.0:
            slowed = StretchTime(slowed, float(np.sqrt(excess)))
        best = slowed if slowed.duration < best.duration else best
    return best


def _Union(per_mushroom: Sequence[frozenset], mushrooms) -> frozenset:
    """The union of `per_mushroom[m]` over the ids in `mushrooms` (None and unknown ids skipped)."""
    out = frozenset()
    for m in mushrooms:
        if m is not None and 0 <= m < len(per_mushroom):
            out = out | per_mushroom[m]
    return out


def _SlideAlongStipe(at: Callable, why: Optional[str]):
    """The plan of the first slide that works, `at(slide)` -> (plan, why not) with `slide` [m]
    along the stipe toward the cap: down the stipe by `GRASP_SLIDES_M` where the cap was in the
    way (`why` "cap"), up it by `GRASP_UP_SLIDES_M` where the hand grazed the scene
    ("grazing"), for as long as that stays the reason; else None."""
    slides = {"cap": [-d for d in GRASP_SLIDES_M if d > 0], "grazing": list(GRASP_UP_SLIDES_M)}.get(why, [])
    for slide in slides:
        plan, again = at(slide)
        if plan is not None or again != why:  # blocked otherwise: sliding further will not help
            return plan
    return None


def _Distinct(configurations, tolerance: float = 1e-3) -> list:
    """The configurations [n] in order, each once."""
    out = []
    for q in configurations:
        q = np.asarray(q, dtype=float)
        if all(np.max(np.abs(q - p)) > tolerance for p in out):
            out.append(q)
    return out


class Waypoints:
    """IK waypoints and timed references over the planner's own model.

    Args:
        model: the planning model (robot + static scene, mushrooms on their bags).
        settings: the planner settings (margins, distances, timing).
        q_home: [n] the arm's home configuration.
        mushroom_geometries: per mushroom, its geometry ids in the planning model.
        q_hub: [n] where the arm comes from and returns to between picks (the drop pose over
            the crate); the IK branch of each grasp is chosen for the shortest round trip from
            it (default: q_home).
        drops: [n] each: other configurations at the drop pose (the wrist turned the other
            way); a carry ends at whichever of them and the hub is quickest to reach.
        keep_out: world boxes ((lo, hi) [3] each) the planned paths stay out of, which the
            planning scene does not hold: the robot crate's inside, where the mushrooms it let
            go lie (a path from inside one, the arm still in the crate, ignores it).
    """

    def __init__(self, model: PlanningModel, settings: PlannerConfig, q_home: np.ndarray,
                 mushroom_geometries: Optional[Sequence] = None, q_hub: Optional[np.ndarray] = None,
                 drops: Sequence[np.ndarray] = (), keep_out: Sequence = ()):  # fmt: skip
        self.model = model
        self.keep_out = [tuple(np.asarray(x, dtype=float) for x in box) for box in keep_out]
        self.settings = settings
        self.q_home = np.asarray(q_home, dtype=float)
        # Where the arm comes from and goes back to between picks (the crate's drop pose).
        self.q_hub = self.q_home if q_hub is None else np.asarray(q_hub, dtype=float)
        self.drops = [self.q_hub] + [np.asarray(q, dtype=float) for q in drops]
        self.mushroom_geometries = [frozenset(g) for g in (mushroom_geometries or [])]
        self.mushroom_bodies = [model.BodiesOf(g) for g in self.mushroom_geometries]
        # The edge checks let the fingers touch the target (its stipe goes between the pads);
        # the approach is checked again at the geometries: nothing of the hand may touch its
        # cap, and only the pads its stipe (models/shiitake: geometries `cap`, `stipe`).
        self.cap_geometries = [model.GeometriesNamed("::cap", g) for g in self.mushroom_geometries]
        self.stipe_geometries = [model.GeometriesNamed("::stipe", g) for g in self.mushroom_geometries]
        self.pad_geometries = model.GeometriesNamed("finger_pad")
        self.timing, self.slow_timing = MakeTimings(model, settings)
        if settings.timing_backend == "toppra":
            # Loaded with the planner, not at the first reference of a run: importing toppra
            # (it loads matplotlib) takes seconds.
            import toppra  # noqa: F401
        # Collision-free paths; a blocked straight edge takes the faster of a detour through home or
        # the hub and the searches' paths (planning/paths.py).
        self.paths = PathPlanner(model.static, model.q_lower, model.q_upper, model.path_config,
                                 via=_Distinct([self.q_home, self.q_hub]), speeds=model.v_max)  # fmt: skip
        # From a start inside the padding (the pull-out's end by a neighbour, a grasp by a bag):
        # the same planner against the scene itself (no padding).
        self.unpadded_paths = PathPlanner(model.contact, model.q_lower, model.q_upper, model.path_config,
                                          via=_Distinct([self.q_home, self.q_hub]), speeds=model.v_max)  # fmt: skip

    def Height(self, q: np.ndarray) -> float:
        """The gripper frame's height at arm configuration q [m]."""
        return float(self.model.X_WG(q).translation()[2])

    def Bodies(self, mushrooms) -> frozenset:
        """The planning-model bodies of the given mushroom ids."""
        return _Union(self.mushroom_bodies, mushrooms)

    def CarriedShape(self, held_spheres, margin: float) -> HeldShape:
        """The carried mushroom (`held_spheres`: (centre in the grasp frame [3], radius [m])
        pairs) as spheres on the hand body, to keep `margin` from the scene."""
        G = self.model.G
        X_BG = G.GetFixedPoseInBodyFrame()
        spheres = tuple((X_BG.multiply(np.asarray(p, dtype=float)), float(r)) for p, r in held_spheres)
        return HeldShape(G.body(), spheres, float(margin))

    def Path(self, q_a, q_b, *, fingers: float, removed=(), held=None, between=None, stats=None, via=(),
             held_spheres=None):  # fmt: skip
        """A collision-free path [M, n] from q_a to q_b (planning/paths.py), or None.

        Args:
            fingers: each finger's position [m] along the path.
            removed: mushrooms out of the scene; held: the mushroom in the hand (ignored);
                between: the target whose stipe may be between the pads.
            stats: a `Diagnostics` whose path counters are updated.
            via: this query's via configurations [n] (a target's `stages_in`/`stages_out`;
                None entries skipped).
            held_spheres: the carried mushroom ((centre in the grasp frame [3], radius [m]),
                ...: its cap and stipe), which the planning scene holds where it grew, not in
                the hand: kept the paths' padding from the scene (from the scene itself when
                the path starts inside the padding). Where no path keeps it clear (still among
                its neighbours at the start) the path is planned for the arm alone, as without it.
        """
        ignore = self.Bodies([*removed, held])
        between_fingers = self.Bodies([between])
        keep_out = () if self.model.contact.InBoxes(q_a, fingers, self.keep_out, ignore) else self.keep_out
        tries = [None]
        if held_spheres:
            padding = self.model.path_config.padding
            tries = [self.CarriedShape(held_spheres, padding), self.CarriedShape(held_spheres, 0.0), None]
        ms = 0.0
        for shape in tries:
            result = self.paths.Plan(q_a, q_b, fingers=fingers, ignore=ignore, between_fingers=between_fingers,
                                     via=via, held=shape, keep_out=keep_out)  # fmt: skip
            if result.waypoints is None and result.method == "start_in_collision":
                # Inside the padding (at a grasp, by a bag): a path planned against the scene
                # itself, the straight edge first when that touches nothing (the QP's hard
                # static rows keep the margin again once out). Without this a carry could wait
                # for as long as the neighbour stays on its bag (19 s, seed 8).
                unpadded = self.unpadded_paths.Plan(q_a, q_b, fingers=fingers, ignore=ignore, between_fingers=between_fingers,
                                                    via=via, held=shape, keep_out=keep_out)  # fmt: skip
                result.ms += unpadded.ms
                if unpadded.waypoints is not None:
                    result.waypoints, result.method = unpadded.waypoints, f"{unpadded.method}_from_padding"
            ms += result.ms
            if result.waypoints is not None:
                break
            _log.debug("path with the carried mushroom %s: %s", "kept clear" if shape is not None else "ignored", result.method)
        result.ms = ms
        if stats is not None:
            stats.path_queries += 1
            stats.path_ms += result.ms
            stats.path_ms_total += result.ms
            stats.path_failures += int(result.waypoints is None)
        return result.waypoints

    def Reference(self, waypoints: np.ndarray, slow: bool = False, slow_segments=None) -> TimedTrajectory:
        """The waypoints [K, n] timed by TOPP-RA: at the free-space limits, or all at the slow ones
        (`slow`), or at the free-space limits but for the segments flagged in `slow_segments`
        [K-1], which keep the slow speed (the acceleration limit stays the free-space one)."""
        if slow_segments is None:
            return TimeParameterizePath(waypoints, self.slow_timing if slow else self.timing)
        ratio = min(1.0, self.slow_timing.velocity_scale / self.timing.velocity_scale)
        scales = [ratio if flag else 1.0 for flag in slow_segments]
        return TimeParameterizePath(waypoints, self.timing, segment_scales=scales)

    def HandAcceleration(self, reference: TimedTrajectory, step: float = HAND_ACCELERATION_STEP_S) -> float:
        """The grasp frame's peak translational acceleration along `reference` [m/s^2] (second
        differences of its positions `step` apart)."""
        if reference.path is None or reference.duration < 2.0 * step:
            return 0.0
        times = np.arange(0.0, reference.duration + step, step)
        p = np.array([self.model.X_WG(q).translation() for q in reference.sample_positions(times)])
        return float(np.max(np.linalg.norm(np.diff(p, 2, axis=0), axis=1)) / step**2)

    def HeldReference(self, waypoints: np.ndarray, max_acceleration: Optional[float]) -> TimedTrajectory:
        """The free-space reference of a carried mushroom, slowed where the hand would accelerate
        harder than the carry grip holds (`max_acceleration` [m/s^2], None: no limit): the
        mushroom would slip or turn in the pads (`WithinHandAcceleration`)."""
        reference = self.Reference(waypoints)
        if max_acceleration is None:
            return reference
        return WithinHandAcceleration(waypoints, reference, self.timing, self.HandAcceleration, float(max_acceleration),
                                      self.model.TimingPlant(), self.model.G.name())  # fmt: skip

    def DescendReference(self, waypoints: np.ndarray) -> TimedTrajectory:
        """The straight approach [K, n] (pre-grasp ... grasp): at the free-space limits but for its
        last segment, the last `STIPE_SEGMENT_FRACTION` of the stand-off, where the stipe comes
        between the pads, at the slow speed."""
        if len(waypoints) < 2:
            return self.Reference(waypoints, slow=True)
        return self.Reference(waypoints, slow_segments=[False] * (len(waypoints) - 2) + [True])

    def PullOutReference(self, waypoints: np.ndarray) -> TimedTrajectory:
        """The pull-out [K, n] (grasp, along the stipe, up and out): its first segment, in which the
        stipe breaks away from its bag, at the slow speed, the rest at the free-space limits."""
        if len(waypoints) < 2:
            return self.Reference(waypoints, slow=True)
        return self.Reference(waypoints, slow_segments=[True] + [False] * (len(waypoints) - 2))

    def Geometries(self, mushrooms) -> frozenset:
        """The planning-model geometries of the given mushroom ids."""
        return _Union(self.mushroom_geometries, mushrooms)

    def _EdgesFree(self, descend, lift, opening, target, removed) -> bool:
        """The straight approach (the target's stipe allowed between the pads) and the pull-out
        (the target in the hand) touch nothing, edge by edge along what will be followed: the
        approach's spline, the pull-out's straight legs (planning/task.py)."""
        contact = self.model.contact
        fingers = 0.5 * min(opening, 0.08)
        with contact.Ignoring(self.Bodies(removed), self.Bodies([target])):
            if not contact.SplineFree(descend, fingers):
                return False
        with contact.Ignoring(self.Bodies([*removed, target])):
            return len(lift) < 2 or contact.PolylineFree(lift, fingers)

    def _ClearOfTarget(self, descend: np.ndarray, opening: float, target: Optional[int]) -> bool:
        """Along the straight approach's spline, jaws open at `opening`, the hand keeps
        `TARGET_MARGIN` from the target's cap and, but for the pads, from its stipe; the open pads
        keep `PAD_MARGIN` from the stipe (it comes between them, touching neither)."""
        if target is None or not 0 <= target < len(self.cap_geometries):
            return True
        cap, stipe = self.cap_geometries[target], self.stipe_geometries[target]
        if not cap and not stipe:
            return True
        fingers, pads = 0.5 * min(opening, 0.08), self.pad_geometries
        for q in SampleJointPath(descend, 0.01):
            # One distance query per configuration for both parts of the target.
            for (g, other), d in self.model.DistancesTo(q, cap | stipe, fingers=fingers, max_distance=TARGET_MARGIN).items():
                if d < (PAD_MARGIN if (g in pads and other in stipe) else TARGET_MARGIN):
                    return False
        return True

    def Grasp(
        self, X_WG: RigidTransform, opening: float, seeds, *, target: Optional[int] = None,
        removed=(), free_yaw=False, with_lift=True, pull_out=None,
    ) -> Optional[TargetPlan]:  # fmt: skip
        """IK waypoints (pre-grasp, straight approach along z_G, pull-out) for one grasp frame.

        `pull_out` [3] is the unit pull-out direction (default x_G, along the stipe toward the
        cap); `free_yaw` lets the gripper roll about z_G; `target` is the mushroom grasped (left
        out of the distance checks, and allowed between the pads in the edge checks), `removed`
        those picked already.

        IK runs without collision constraints (fast); each solution is then checked against
        the planning scene, and re-solved once with a minimum-distance constraint when it
        grazes the scene. Where only the target's own cap is in the way (the pads reach up
        under it), the grasp point slides down the stipe by `GRASP_SLIDES_M`; where the hand at
        the grasp point grazes the scene, up by `GRASP_UP_SLIDES_M`. None when blocked.
        """
        out = X_WG.rotation().col(0) if pull_out is None else np.asarray(pull_out, dtype=float)

        def at(slide: float):
            X = RigidTransform(X_WG.rotation(), X_WG.translation() + slide * out)
            return self._GraspAt(X, opening, seeds, target=target, removed=removed, free_yaw=free_yaw,
                                 with_lift=with_lift, pull_out=pull_out)  # fmt: skip

        plan, why = at(0.0)
        return plan if plan is not None else _SlideAlongStipe(at, why)

    def _GraspAt(self, X_WG, opening, seeds, *, target, removed, free_yaw, with_lift, pull_out):
        """`Grasp` at exactly X_WG: (the plan or None, why not: "cap" where only the target's
        clearance failed, "grazing" where the hand at the grasp kept under the static margin)."""
        s = self.settings
        model = self.model
        extra = dict(free_yaw=True, angle_tolerance=0.05) if free_yaw else {}
        ignore = self.Geometries([target, *removed])

        grazed = []  # the grasp's solves that reached it but not the margin

        def solve(X, seed, margin=s.static_margin, **kwargs):
            kwargs = {**kwargs, **extra} if free_yaw else kwargs
            q, ok = model.SolveIK(X, seed, **kwargs)
            if not ok:
                return q, False
            d = model.MinDistance(q, ignore_geometries=ignore)
            if d >= margin:
                return q, True
            if d < -0.03:
                return q, False
            q, ok = model.SolveIK(X, q, min_distance=margin, ignore_geometries=ignore, **kwargs)
            d_new = model.MinDistance(q, ignore_geometries=ignore)
            grazed.append(d >= 0.0 or d_new >= 0.0)
            return q, ok and d_new >= margin - 1e-4

        R, p, z = X_WG.rotation(), X_WG.translation(), X_WG.rotation().col(2)
        q_grasp = None
        for seed in seeds:
            q, ok = solve(X_WG, seed, position_tolerance=0.002)
            if ok:
                q_grasp = q
                break
        if q_grasp is None:
            return None, "grazing" if any(grazed) else None
        # Back out along the approach axis; twice the static margin away from the stipe.
        descend = []
        for f in (1.0, 0.6, STIPE_SEGMENT_FRACTION, 0.0):
            X = RigidTransform(R, p - f * s.pregrasp_distance * z)
            q, ok = solve(
                X, descend[-1] if descend else q_grasp, s.static_margin * (2.0 if f > 0.5 else 1.0),
                position_tolerance=0.002,
            )  # fmt: skip
            if not ok:
                return None, None
            descend.append(q)
        lift = [descend[-1]]
        if with_lift:
            out = R.col(0) if pull_out is None else np.asarray(pull_out, dtype=float)
            # First straight along the stipe with the hand's orientation held (the stipe breaks
            # away in the first millimetres of the pull: a sideways or turning pull while it is
            # still on its bag would press it into one pad), then up and out with the stipe free.
            for offset, tolerance in ((0.5 * s.lift_distance * out, 0.02),
                                      (s.lift_distance * out + np.array([0.0, 0.0, 0.03]), 0.15)):  # fmt: skip
                q, ok = solve(RigidTransform(R, p + offset), lift[-1], angle_tolerance=tolerance)
                if not ok:
                    return None, None
                lift.append(q)
        descend = np.array(descend)
        if not self._EdgesFree(descend, np.array(lift), opening, target, removed):
            return None, None
        if not self._ClearOfTarget(descend, opening, target):
            return None, "cap"
        descend_s = self.DescendReference(descend).duration
        return TargetPlan(descend[0], descend, np.array(lift), opening, X_WG, descend_s), None

    def _ByTravel(self, candidates: list) -> list:
        """Grasp candidates, the quickest first: by the estimated round trip from the hub (the
        travel time to the pre-grasp's IK, solved from the hub without the scene, either half of
        the jaws, and back from there to the nearer drop configuration) plus `QUALITY_SECONDS`
        per unit of quality below the best candidate's.
        A candidate whose IK fails goes last (by quality). The detector's or oracle's order
        alone took one wrist turned 2 rad round where another grasp of the same stipe needed
        none (a round trip of 3.0 s against 1.4 s)."""
        best = max(g.quality for g in candidates)
        half_turn = RigidTransform(RotationMatrix.MakeZRotation(np.pi))

        def key(g):
            R, p = g.X_WG.rotation(), g.X_WG.translation()
            estimate = np.inf
            for flip in (RigidTransform(), half_turn):
                X = RigidTransform(R, p - self.settings.pregrasp_distance * R.col(2)) @ flip
                q, ok = self.model.SolveIK(X, self.q_hub, position_tolerance=0.005, angle_tolerance=0.1)
                if ok:
                    estimate = min(estimate, self.TravelTime(self.q_hub, q) + self.ReturnTime(q))
            return (estimate + QUALITY_SECONDS * (best - g.quality), -g.quality)

        return sorted(candidates, key=key)

    def _Stages(self, q: np.ndarray, ignore) -> tuple:
        """The arm at q moved away from the shelf, its hand's orientation kept: back along the
        approach axis and straight up, by each of `STAGE_DISTANCES_M`; the IK solutions that
        keep twice the static margin from the scene."""
        X = self.model.X_WG(q)
        out = []
        for direction in (-X.rotation().col(2), np.array([0.0, 0.0, 1.0])):
            for distance in STAGE_DISTANCES_M:
                X_stage = RigidTransform(X.rotation(), X.translation() + distance * direction)
                q_stage, ok = self.model.SolveIK(X_stage, q, position_tolerance=0.005, angle_tolerance=0.1)
                if ok and self.model.MinDistance(q_stage, ignore_geometries=ignore) >= 2.0 * self.settings.static_margin:
                    out.append(q_stage)
        return tuple(out)

    def _Staged(self, plan: TargetPlan, target: int, removed) -> TargetPlan:
        """`plan` with its via configurations away from the shelf (`TargetPlan.stages_in`,
        `stages_out`)."""
        ignore = self.Geometries([target, *removed])
        return dataclasses.replace(plan, stages_in=self._Stages(plan.q_pre, ignore),
                                   stages_out=self._Stages(plan.lift[-1], ignore))  # fmt: skip

    def TravelTime(self, q_a: np.ndarray, q_b: np.ndarray) -> float:
        """A lower bound on the time from q_a to q_b at the joints' speed limits [s]."""
        v = np.maximum(self.model.v_max * self.settings.velocity_scale, 1e-6)
        return float(np.max(np.abs(np.asarray(q_b) - np.asarray(q_a)) / v))

    def DropFrom(self, q: np.ndarray) -> np.ndarray:
        """The drop configuration (`drops`, the hub first) quickest to reach from q at the joints'
        speed limits; the hub where none is quicker by more than a tick's worth (0.1 s)."""
        times = [self.TravelTime(q, d) for d in self.drops]
        best = int(np.argmin(times))
        return self.drops[best] if times[best] < times[0] - 0.1 else self.q_hub

    def RoundTrip(self, plan: TargetPlan) -> float:
        """Travel time hub -> pre-grasp plus pull-out end -> drop pose (`DropFrom`), and the
        straight approach [s]."""
        return self.TravelTime(self.q_hub, plan.q_pre) + self.ReturnTime(plan.lift[-1]) + plan.descend_s

    def ReturnTime(self, q: np.ndarray) -> float:
        """Travel time from q to the drop configuration a carry from there ends at [s]."""
        return self.TravelTime(q, self.DropFrom(q))

    def ForMushroom(
        self, mushroom: int, grasps: list, q_seed: np.ndarray, *, cache: Optional[dict] = None,
        removed: frozenset = frozenset(), away_from=None, accept: Optional[Callable] = None,
    ) -> tuple[Optional[TargetPlan], float]:  # fmt: skip
        """IK waypoints of the first grasp candidate on `mushroom` the arm can do cleanly, and
        the wall time spent solving [ms] (0 when cached).

        Candidates are tried by quality, or, with `away_from` (the operator's arm [3]), on the
        side away from the arm first; of the first candidate the arm can do, the IK branch (jaw
        flip, seed) with the shortest `RoundTrip` is kept. `accept(plan) -> bool` may reject a
        plan (then the next candidate is tried). Results without `accept` are stored in `cache` per mushroom and
        side (the caller's dict, changed in place).
        """
        candidates = [g for g in grasps if g.mushroom_id == mushroom]
        ordered = OrderGraspsAwayFrom(candidates, away_from)
        key = (mushroom, None)
        if away_from is not None and ordered:
            key = (mushroom, tuple(np.round(ordered[0].X_WG.rotation().col(2), 1)))
        if accept is None and cache is not None and key in cache:
            return cache[key], 0.0
        start = time.perf_counter()
        if away_from is None and len(ordered) > 1:
            ordered = self._ByTravel(ordered)  # its IK only for a plan not cached
        plan = None
        seeds = _Distinct([self.q_hub, q_seed, self.q_home])
        for g in ordered:
            # Both halves of the symmetric jaws, each from every seed: the IK branch with the
            # shortest round trip hub -> pre-grasp, pull-out -> hub (a wrist turned half a turn
            # costs a second of travel each way).
            options = []
            for flip in (False, True):
                X_WG = g.X_WG
                if flip:  # the jaws are symmetric: the same grasp turned half a turn about z
                    X_WG = X_WG @ RigidTransform(RotationMatrix.MakeZRotation(np.pi))
                for seed in seeds:
                    # The pull-out is along the stipe toward the cap (x_G before any flip).
                    option = self.Grasp(X_WG, g.opening, [seed], target=mushroom, removed=removed,
                                        pull_out=g.X_WG.rotation().col(0))  # fmt: skip
                    if option is not None and accept is not None and not accept(option):
                        _log.debug("mushroom %d grasp q=%.2f flip=%s: rejected", mushroom, g.quality, flip)
                        option = None
                    if option is not None:
                        options.append(option)
            if options:
                plan = self._Staged(min(options, key=self.RoundTrip), mushroom, removed)
                break
            _log.debug("mushroom %d grasp q=%.2f: blocked", mushroom, g.quality)
        if accept is None and cache is not None:
            cache[key] = plan
        return plan, 1e3 * (time.perf_counter() - start)
