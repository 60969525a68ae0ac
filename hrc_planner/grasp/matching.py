"""Detector grasps -> grasps on known mushrooms: matching, validation and the 3-D frame.

The learned detector (GR-ConvNet) gives, per grasp, a pixel, a jaw angle in the image plane,
an opening and a quality; `lift_grasp` turns it into a frame whose +z is the camera ray
through the pixel, whose +y is the image jaw axis and whose origin is the visible surface
pushed one stipe radius along the ray. This module decides which mushroom a grasp belongs to,
from the grasp's own 3-D position against the scene the planner knows (the shelf's stipes as
laid out, and the tracked cap centres of the `mushroom_caps` signal), never through the
simulator's body poses. It then

- validates the network's output: the point lies within `max_distance` of a stipe axis (and is
  moved along it into `grip_band` of the visible stipe, the upper middle: the pads close
  there whatever height the network chose), the image jaw axis crosses the stipe's
  image direction within `max_angle_deg` (divided by the sine of the angle between the camera
  ray and the stipe: a foreshortened stipe's image has a less defined direction; at most 90
  degrees), the stipe is not seen end-on, the point is within
  the arm's reach and the robot's workspace, and the mushroom is still on its bag;
- completes the 3-D frame in the `GraspCandidate` convention (hrc_planner.grasp.types): one
  image gives only an in-plane jaw angle, which says that the jaws close across the stipe but
  not from which side about the stipe they come (every roll about the stipe projects to jaws
  across it). The stipe axis is therefore taken from the matched mushroom's geometry: x_G along
  the stipe toward the cap, z_G the network's approach (the camera ray) made perpendicular to
  the stipe, y_G = z_G x x_G (across the stipe). The origin is the network's point moved onto
  the stipe axis (its position along the stipe is the network's, within the grip band). With
  `rolls_deg` beyond 0 the same grasp is also offered turned about the stipe by those angles
  (the unobservable roll, completed from the geometry), after the reference approach and at a
  slightly lower quality, for the planner to try in that order; the reference is the
  network's approach, or with `roll_reference` "below" the approach straight up at the stipe,
  or with "both" the network's rolls first and then those from below. The opening is the
  network's, widened where it would not clear the known stipe diameter plus `min_clearance`.

So the network chooses where (which mushroom, how far along its stipe), from which side (its
approach first) and whether the jaw angle fits; the scene's geometry validates and completes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Optional, Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from hrc_planner.grasp.types import GraspCandidate

# What the offered rolls about the stipe turn from (`MatchConfig.roll_reference`).
ROLL_REFERENCES = ("camera", "below", "both")
# Why a detector grasp got no mushroom (`MatchGrasps`' reasons), in the order they are checked.
REASONS = ("matched", "no_stipe", "gone", "band", "angle", "end_on", "reach")


@dataclass
class StipeGeometry:
    """The shelf's stipes as laid out (the planner's static scene), one row per mushroom id.

    Attributes:
        root: [M, 3] stipe axis point at the bag surface [m].
        axis: [M, 3] unit stipe axis, from the bag toward the cap.
        length: [M] visible stipe length, bag surface to gills [m].
        diameter: [M] stipe diameter [m].
        cap: [M, 3] cap centre as laid out [m] (a tracked cap away from it: the mushroom moved).
    """

    root: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    diameter: np.ndarray
    cap: np.ndarray

    @staticmethod
    def FromSpecs(specs: Sequence) -> "StipeGeometry":
        """From hrc_planner.mushroom.MushroomSpec's (ids 0..M-1 in order)."""
        return StipeGeometry(
            root=np.array([s.p_WStipe(0.0) for s in specs]).reshape(-1, 3),
            axis=np.array([s.stipe_axis_W for s in specs]).reshape(-1, 3),
            length=np.array([s.stipe_length for s in specs], float),
            diameter=np.array([s.stipe_diameter for s in specs], float),
            cap=np.array([s.p_WCap for s in specs]).reshape(-1, 3),
        )

    def __len__(self) -> int:
        return len(self.length)


@dataclass
class MatchConfig:
    """Attributes:
        max_distance: most distance of the lifted grasp point from a stipe axis [m].
        grip_band: the positions along the visible stipe the jaws take it at, fractions from
            the bag (0) to the gills (1): the upper middle.
        clamp_to_band: a grasp on a stipe outside `grip_band` is moved along its stipe into
            the band (the network found the stipe and its jaw angle; where along the stipe
            the pads close is the geometry's choice); False: it is refused ("band").
        max_angle_deg: most angle between the network's jaw axis and the normal of the
            stipe's image direction (both in the image plane) for a stipe seen from the side
            [deg]; for one seen at an angle v to its axis, max_angle_deg / sin(v) (at most 90).
        min_side_view: least sine of the angle between the camera ray and the stipe (an
            end-on stipe gives no jaw angle to check).
        min_clearance: least opening beyond the stipe diameter [m].
        max_opening: the gripper's widest opening [m].
        cap_tolerance: a tracked cap farther than this from where it was laid out means the
            mushroom left its bag [m].
        reach_origin: the arm's shoulder in world [m] (None: no reach check).
        max_reach: most distance from `reach_origin` to a grasp [m].
        workspace: [M] bool, the mushrooms the robot works on (None: all).
        rolls_deg: rotations of the completed frame about the stipe [deg], the reference
            approach (0) first; each further one lowers the quality by `roll_quality_step`.
        roll_reference: the approach the rolls turn from: "camera" (the network's, along
            the camera ray), "below" (straight up at the stipe, as the oracle's first; a
            stipe seen from below that only a grasp from directly below reaches between its
            neighbours is missed by turns of the camera's approach), or "both" (the camera's
            rolls, then those from below); a stipe standing vertical has no approach from
            below (the camera's only).
        roll_quality_step: quality given up per further roll.
    """

    max_distance: float = 0.02
    grip_band: tuple[float, float] = (0.4, 0.85)
    clamp_to_band: bool = True
    max_angle_deg: float = 35.0
    min_side_view: float = 0.35
    min_clearance: float = 0.008
    max_opening: float = 0.08
    cap_tolerance: float = 0.01
    reach_origin: Optional[Sequence[float]] = None
    max_reach: float = 0.82
    workspace: Optional[Sequence[bool]] = field(default=None)
    rolls_deg: tuple[float, ...] = (0.0,)
    roll_quality_step: float = 0.01
    roll_reference: str = "camera"

    def __post_init__(self):
        lo, hi = self.grip_band
        if not 0.0 <= lo < hi <= 1.0:
            raise ValueError(f"grip_band must be 0 <= lo < hi <= 1, got {self.grip_band}")
        if self.max_distance <= 0 or self.max_reach <= 0 or self.cap_tolerance <= 0:
            raise ValueError("max_distance, max_reach and cap_tolerance must be > 0")
        if not 0.0 < self.max_angle_deg <= 90.0 or not 0.0 <= self.min_side_view < 1.0:
            raise ValueError("need 0 < max_angle_deg <= 90 and 0 <= min_side_view < 1")
        self.rolls_deg = tuple(float(r) for r in self.rolls_deg)
        if not self.rolls_deg or self.rolls_deg[0] != 0.0 or self.roll_quality_step < 0:
            raise ValueError("rolls_deg must start with 0 (the reference approach); roll_quality_step >= 0")
        if self.roll_reference not in ROLL_REFERENCES:
            raise ValueError(f"roll_reference must be one of {ROLL_REFERENCES}, got {self.roll_reference!r}")


def Present(stipes: StipeGeometry, caps: Optional[np.ndarray] = None, status=None,
            cap_tolerance: float = 0.01) -> np.ndarray:  # fmt: skip
    """[M] bool: the mushrooms still on their bags, by the tracked caps ([N, 4] centre and
    radius, rows = ids) near their laid-out place and, when given, `status` (0 or 5 = on the
    bag, hrc_planner.planning.types.ON_ITS_BAG: free, or the operator's hand on it)."""
    n = len(stipes)
    present = np.ones(n, bool)
    if caps is not None:
        caps = np.asarray(caps, float).reshape(-1, 4)
        k = min(n, len(caps))
        present[k:] = False
        present[:k] &= np.linalg.norm(caps[:k, :3] - stipes.cap[:k], axis=1) <= cap_tolerance
    if status is not None:
        status = np.asarray(status).reshape(-1)
        k = min(n, len(status))
        present[k:] = False
        present[:k] &= np.isin(status[:k], (0, 5))
    return present


def MatchGrasps(grasps: Sequence[GraspCandidate], stipes: StipeGeometry, cfg: MatchConfig = MatchConfig(),
                present: Optional[np.ndarray] = None) -> tuple[list[GraspCandidate], list[str]]:  # fmt: skip
    """Matches detector grasps (frames as `lift_grasp` gives them) to mushrooms.

    Args:
        grasps: the detector's candidates in world, +z along the camera ray.
        stipes: the scene's stipes.
        cfg: thresholds.
        present: [M] bool, the mushrooms still on their bags (`Present`; None: all).
    Returns:
        (candidates, reasons): per input grasp, in order, its candidates (matched: one per
        roll, frame completed, `mushroom_id` set; else the detector's frame with `mushroom_id`
        None) and the reason (one of REASONS), one reason per input grasp.
    """
    out, reasons = [], []
    if len(stipes) == 0:
        return [replace(g, mushroom_id=None) for g in grasps], ["no_stipe"] * len(grasps)
    present = np.ones(len(stipes), bool) if present is None else np.asarray(present, bool)
    work = np.ones(len(stipes), bool) if cfg.workspace is None else np.asarray(cfg.workspace, bool)
    lo, hi = cfg.grip_band
    max_angle = np.deg2rad(cfg.max_angle_deg)
    for g in grasps:
        p = g.X_WG.translation()
        R = g.X_WG.rotation().matrix()
        # Distance from each stipe's visible segment (bag surface to gills).
        s = np.einsum("mk,mk->m", p - stipes.root, stipes.axis)
        s_c = np.clip(s, 0.0, stipes.length)
        d = np.linalg.norm(p - (stipes.root + s_c[:, None] * stipes.axis), axis=1)
        d[~work] = np.inf
        j = int(np.argmin(d))
        reason = "matched"
        if not d[j] < cfg.max_distance:
            reason = "no_stipe"
        elif not present[j]:
            reason = "gone"
        elif not lo <= s[j] / stipes.length[j] <= hi:
            if cfg.clamp_to_band:
                s[j] = float(np.clip(s[j], lo * stipes.length[j], hi * stipes.length[j]))
            else:
                reason = "band"
        a, z_cam = stipes.axis[j], R[:, 2]
        a_img = a - np.dot(a, z_cam) * z_cam  # the stipe's direction in the image plane
        if reason == "matched" and np.linalg.norm(a_img) < cfg.min_side_view:
            reason = "end_on"
        side = float(np.linalg.norm(a_img))  # the sine of the view angle: 1 seen from the side
        # The jaw angle is checked against the stipe's image direction, the less strictly the
        # more the stipe is foreshortened (its image shorter, its direction less defined).
        if reason == "matched" and abs(np.dot(R[:, 0], a_img / side)) < np.cos(min(max_angle / side, 0.5 * np.pi)):
            reason = "angle"  # the network's jaws do not close across the stipe
        p_G = stipes.root[j] + s[j] * a
        if reason == "matched" and cfg.reach_origin is not None:
            if np.linalg.norm(p_G - np.asarray(cfg.reach_origin, float)) > cfg.max_reach:
                reason = "reach"
        reasons.append(reason)
        if reason != "matched":
            out.append(replace(g, mushroom_id=None))
            continue
        z_camera = z_cam - np.dot(z_cam, a) * a
        references = []
        if cfg.roll_reference in ("camera", "both"):
            references.append(z_camera / np.linalg.norm(z_camera))
        up = np.array([0.0, 0.0, 1.0]) - a[2] * a
        if cfg.roll_reference in ("below", "both") and np.linalg.norm(up) > 0.2:
            references.append(up / np.linalg.norm(up))
        if not references:  # "below" for a stipe standing vertical
            references.append(z_camera / np.linalg.norm(z_camera))
        opening = float(np.clip(g.opening, stipes.diameter[j] + cfg.min_clearance, cfg.max_opening))
        k = 0
        for z_0 in references:
            for roll in np.deg2rad(cfg.rolls_deg):
                z_G = np.cos(roll) * z_0 + np.sin(roll) * np.cross(a, z_0)
                X_WG = RigidTransform(RotationMatrix(np.column_stack([a, np.cross(z_G, a), z_G])), p_G)
                quality = max(float(g.quality) - k * cfg.roll_quality_step, 0.0)
                out.append(GraspCandidate(X_WG, opening, quality, j))
                k += 1
    return out, reasons
