"""`GraspDetectorSystem`: GR-ConvNet grasp detection as a Drake LeafSystem.

Inputs (as the scenario's RgbdSensor and the station provide them):
    color_image: ImageRgba8U; depth_image: ImageDepth32F [m];
    camera_pose (optional): RigidTransform X_WC, else the X_WC given at construction;
    mushroom_caps (optional): [N, 4] tracked cap centres and radii in world (the planner's
        `mushroom_caps`); a cap away from where the shelf's layout put it: that mushroom has
        left its bag;
    mushroom_status (optional): [N] int, `MushroomStatus` (0 = on its bag).
Output:
    grasp_candidates: list[GraspCandidate] in world, best first.

Detection runs in a periodic unrestricted update at `rate_hz`. Given the shelf's stipes
(`StipeGeometry`), each detection is matched to the mushrooms by its own 3-D position, validated
and completed to the GraspCandidate convention (hrc_planner.grasp.matching); the matched
candidates are held in abstract state per mushroom (a mushroom not seen in one frame, e.g. behind
the arm, keeps its last candidates for `hold_s`). The output reads that state and drops, at once,
the candidates of mushrooms no longer on their bags. Without stipes the detector's candidates
are passed on unmatched (`mushroom_id` None).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U

from hrc_planner.grasp.detector import GraspDetector
from hrc_planner.grasp.dataset import NoValidDepth
from hrc_planner.grasp.matching import REASONS, MatchConfig, MatchGrasps, Present, StipeGeometry
from hrc_planner.grasp.types import GraspCandidate


def MatchMushroomIds(grasps: list[GraspCandidate], X_WMs, max_distance: float = 0.03,
                     max_stipe_length: float = 0.08) -> list[GraspCandidate]:
    """Sets each grasp's mushroom_id to the mushroom whose stipe segment (M's z axis from 0 to
    `max_stipe_length` [m]) passes nearest its origin, when nearer than `max_distance` [m]; the
    frames are left as they are (an offline check of a detector; the loop uses `MatchGrasps`)."""
    items = list(X_WMs.items()) if isinstance(X_WMs, dict) else list(enumerate(X_WMs))
    if not items or not grasps:
        return grasps
    ids = np.array([i for i, _ in items])
    o = np.array([X.translation() for _, X in items])  # [M, 3]
    a = np.array([X.rotation().matrix()[:, 2] for _, X in items])  # [M, 3]
    p = np.array([g.X_WG.translation() for g in grasps])  # [G, 3]
    s = np.clip(np.einsum("gmk,mk->gm", p[:, None] - o[None], a), 0.0, max_stipe_length)
    d = np.linalg.norm(p[:, None] - (o[None] + s[..., None] * a[None]), axis=2)  # [G, M]
    best = d.argmin(axis=1)
    for k, (g, j) in enumerate(zip(grasps, best)):
        g.mushroom_id = int(ids[j]) if d[k, j] < max_distance else None
    return grasps


class GraspDetectorSystem(LeafSystem):
    """Args:
        detector: a GraspDetector (e.g. GraspDetector.from_pretrained(weights)).
        camera_info: the sensor's CameraInfo (intrinsics, image size).
        X_WC: camera pose in world; used while the camera_pose input is unconnected.
        rate_hz: detection rate [Hz].
        crop: square crop [px] of the camera image before resizing (None: the shorter side).
        full_frame: run the network on the whole frame at the camera's resolution instead.
        stipes: the shelf's stipes (StipeGeometry) to match against; None: no matching.
        match: the matching thresholds (MatchConfig).
        hold_s: how long a mushroom's candidates outlive the last frame that showed it [s].
    """

    def __init__(self, detector: GraspDetector, camera_info: CameraInfo, X_WC: RigidTransform | None = None,
                 rate_hz: float = 2.0, crop: int | None = None, *, full_frame: bool = False,
                 stipes: StipeGeometry | None = None, match: MatchConfig | None = None, hold_s: float = 0.0):
        super().__init__()
        if rate_hz <= 0:
            raise ValueError("rate_hz must be > 0")
        if hold_s < 0:
            raise ValueError("hold_s must be >= 0")
        self._detector, self._crop, self._full = detector, crop, full_frame
        self.stipes, self.match, self.hold_s = stipes, match or MatchConfig(), hold_s
        self._K = np.asarray(camera_info.intrinsic_matrix())
        self._size = (camera_info.height(), camera_info.width())
        self._X_WC = X_WC
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._pose = self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        self._caps = self.DeclareAbstractInputPort("mushroom_caps", AbstractValue.Make(np.zeros((0, 4))))
        self._status = self.DeclareAbstractInputPort("mushroom_status", AbstractValue.Make(np.zeros(0, dtype=int)))
        # (time seen [s], candidate) per held candidate, and the last frame's reason counts.
        self._state = self.DeclareAbstractState(AbstractValue.Make([]))
        self._stats = self.DeclareAbstractState(AbstractValue.Make({}))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self.Update)
        self.DeclareAbstractOutputPort("grasp_candidates", lambda: AbstractValue.Make([]),
                                       self.CalcGraspCandidates,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state),
                                                              self.input_port_ticket(self._caps.get_index()),
                                                              self.input_port_ticket(self._status.get_index())})

    def CalcDetections(self, context) -> list[GraspCandidate]:
        """Runs the detector on the current inputs -> candidates in world (unmatched)."""
        color = self._color.Eval(context)
        depth = self._depth.Eval(context)
        if (color.height(), color.width()) != self._size or (depth.height(), depth.width()) != self._size:
            raise ValueError(f"images must be {self._size[1]}x{self._size[0]} as in camera_info")
        rgb = np.array(color.data, copy=False)[:, :, :3]
        d = np.array(depth.data, copy=True)[:, :, 0]
        d[~np.isfinite(d)] = 0.0
        if self._pose.HasValue(context):
            X_WC = self._pose.Eval(context)
        elif self._X_WC is not None:
            X_WC = self._X_WC
        else:
            raise RuntimeError("GraspDetectorSystem needs X_WC at construction or the camera_pose input")
        try:
            grasps, _ = self._detector.detect_grasps(np.ascontiguousarray(rgb), d, self._K, X_WC, self._crop,
                                                     full_frame=self._full)
        except NoValidDepth:
            # No valid depth at all (the view blocked, or everything beyond the far plane): no
            # detections this frame; the candidates held from earlier frames age as usual.
            return []
        return grasps

    def Present(self, context) -> np.ndarray:
        """[M] bool: the mushrooms on their bags by the caps and status inputs (all without)."""
        caps = self._caps.Eval(context) if self._caps.HasValue(context) else None
        status = self._status.Eval(context) if self._status.HasValue(context) else None
        return Present(self.stipes, caps, status, self.match.cap_tolerance)

    def CalcMatched(self, context) -> tuple[list[GraspCandidate], dict]:
        """This frame's detections matched to the mushrooms on their bags -> (matched
        candidates, count per reason); without stipes every detection, unmatched."""
        grasps = self.CalcDetections(context)
        if self.stipes is None:
            return grasps, {"unmatched": len(grasps)}
        out, reasons = MatchGrasps(grasps, self.stipes, self.match, self.Present(context))
        stats = {r: reasons.count(r) for r in REASONS if r in reasons}
        return [g for g in out if g.mushroom_id is not None], stats

    def Update(self, context, state) -> None:
        t = context.get_time()
        fresh, stats = self.CalcMatched(context)
        seen = {g.mushroom_id for g in fresh}
        held = [(t0, g) for t0, g in context.get_abstract_state(int(self._state)).get_value()
                if g.mushroom_id is not None and g.mushroom_id not in seen and t - t0 <= self.hold_s]
        state.get_mutable_abstract_state(int(self._state)).set_value(held + [(t, g) for g in fresh])
        state.get_mutable_abstract_state(int(self._stats)).set_value(stats)

    def LastStats(self, context) -> dict:
        """Count per reason (hrc_planner.grasp.matching.REASONS) over the last frame's detections."""
        return dict(context.get_abstract_state(int(self._stats)).get_value())

    def CalcGraspCandidates(self, context, output) -> None:
        held = [g for _, g in context.get_abstract_state(int(self._state)).get_value()]
        if self.stipes is not None and held:
            present = self.Present(context)
            held = [g for g in held if present[g.mushroom_id]]
        output.set_value(sorted(held, key=lambda g: -g.quality))


def MakeGraspDetectorSystem(grasp_config, camera_info: CameraInfo, X_WC: RigidTransform | None = None,
                            crop: int | None = None, *, stipes: StipeGeometry | None = None,
                            workspace=None, reach_origin=None):
    """A GraspDetectorSystem from the scenario's grasp-source block (`GraspSourceConfig`:
    kind == "grconvnet", weights, rate_hz, full_frame, top_k, min_quality, grip_band,
    match_distance, max_angle_deg, rolls_deg, roll_reference, opening_margin, max_reach, hold_s); see GraspDetectorSystem
    and MatchConfig for the other arguments. The jaw opening is the network's (stipe diameter +
    the margin of its training data, in its config.json), widened to the matched stipe's
    diameter + `opening_margin` where narrower."""
    if getattr(grasp_config, "kind", "grconvnet") != "grconvnet":
        raise ValueError(f"grasp source kind {grasp_config.kind!r} is not the learned detector")
    from hrc_planner.paths import ResolveModelPath  # package://hrc_planner/... or repo-relative

    weights = str(ResolveModelPath(str(grasp_config.weights)))
    overrides = {k: getattr(grasp_config, k) for k in ("top_k", "min_quality") if getattr(grasp_config, k, None)}
    det = GraspDetector.from_pretrained(weights, **overrides)
    g = grasp_config
    match = MatchConfig(
        max_distance=getattr(g, "match_distance", 0.02), grip_band=tuple(getattr(g, "grip_band", (0.4, 0.85))),
        max_angle_deg=getattr(g, "max_angle_deg", 35.0), min_clearance=getattr(g, "opening_margin", 0.008),
        max_reach=getattr(g, "max_reach", 0.82), reach_origin=reach_origin, workspace=workspace,
        rolls_deg=tuple(getattr(g, "rolls_deg", (0.0,))), roll_reference=getattr(g, "roll_reference", "camera"),
    )  # fmt: skip
    return GraspDetectorSystem(det, camera_info, X_WC, rate_hz=g.rate_hz, crop=crop,
                               full_frame=getattr(g, "full_frame", False), stipes=stipes, match=match,
                               hold_s=getattr(g, "hold_s", 0.0))
