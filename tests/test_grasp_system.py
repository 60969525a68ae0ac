"""GraspDetectorSystem: ports, periodic update, world poses, matching to the shelf's stipes, hold and
removal of candidates."""

from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("pydrake")

from pydrake.math import RigidTransform, RotationMatrix  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U  # noqa: E402

from hrc_planner.grasp.detector import DetectorConfig, GraspDetector  # noqa: E402
from hrc_planner.grasp.grconvnet import GrConvNet, GrConvNetConfig  # noqa: E402
from hrc_planner.grasp.render import RenderConfig, RenderScene  # noqa: E402
from hrc_planner.grasp.scenes import SampleScene, SceneSamplerConfig  # noqa: E402
from hrc_planner.grasp.matching import MatchConfig, StipeGeometry  # noqa: E402
from hrc_planner.grasp.system import GraspDetectorSystem, MatchMushroomIds  # noqa: E402
from hrc_planner.grasp.types import GraspCandidate  # noqa: E402

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "weights" / "grconvnet_rgbd"


def _frame_z(axis, p):
    z = axis / np.linalg.norm(axis)
    x = np.cross(z, [1.0, 0, 0])
    x /= np.linalg.norm(x)
    return RigidTransform(RotationMatrix(np.column_stack([x, np.cross(z, x), z])), p)


def test_match_mushroom_ids_hand_computed():
    X_WMs = {3: RigidTransform([0, 0, 1.0]), 7: _frame_z(np.array([0, -1.0, 0]), [0.2, 0, 1.0])}
    grasps = [GraspCandidate(RigidTransform([0.005, 0, 1.03]), 0.02),  # 5 mm off mushroom 3's stipe
              GraspCandidate(RigidTransform([0.21, -0.03, 1.0]), 0.02),  # 1 cm off mushroom 7's
              GraspCandidate(RigidTransform([0.5, 0, 1.0]), 0.02)]  # far from both
    MatchMushroomIds(grasps, X_WMs, max_distance=0.02)
    assert [g.mushroom_id for g in grasps] == [3, 7, None]


def _view(seed=11, size=224):
    rng = np.random.default_rng(seed)
    while True:
        scene = SampleScene(rng, SceneSamplerConfig(), n_views=1)
        (v,) = RenderScene(scene, RenderConfig(size=size), rng)
        if len(v.rects) >= 3:
            return scene, v


def _images(v):
    color = ImageRgba8U(v.rgb.shape[1], v.rgb.shape[0])
    color.mutable_data[:] = np.dstack([v.rgb, np.full(v.rgb.shape[:2], 255, np.uint8)])
    depth = ImageDepth32F(v.depth.shape[1], v.depth.shape[0])
    depth.mutable_data[:, :, 0] = np.where(v.depth > 0, v.depth, np.inf)
    return color, depth


def _scene_stipes(scene):
    ms = scene.mushrooms
    return StipeGeometry(root=np.array([m.base for m in ms]), axis=np.array([m.axis for m in ms]),
                         length=np.array([m.free_stipe_length for m in ms]),
                         diameter=np.array([m.stipe_diameter for m in ms]),
                         cap=np.array([m.cap_center for m in ms]))  # fmt: skip


def _run(det, scene, v, rate_hz=2.0, t_end=0.6, with_stipes=False):
    fov = 2 * np.arctan((v.rgb.shape[0] / 2) / v.K[1, 1])
    info = CameraInfo(v.rgb.shape[1], v.rgb.shape[0], fov)
    stipes = _scene_stipes(scene) if with_stipes else None
    sys_ = GraspDetectorSystem(det, info, RigidTransform(v.X_WC), rate_hz=rate_hz, stipes=stipes,
                               match=MatchConfig(max_angle_deg=60.0, min_side_view=0.2))  # fmt: skip
    ctx = sys_.CreateDefaultContext()
    color, depth = _images(v)
    sys_.GetInputPort("color_image").FixValue(ctx, color)
    sys_.GetInputPort("depth_image").FixValue(ctx, depth)
    sim = Simulator(sys_, ctx)
    assert sys_.GetOutputPort("grasp_candidates").Eval(ctx) == []  # before the first update
    sim.AdvanceTo(t_end)
    return sys_, sys_.GetOutputPort("grasp_candidates").Eval(sim.get_context())


def test_system_ports_and_update():
    torch.manual_seed(0)
    net = GrConvNet(GrConvNetConfig(width=8, n_residual=1)).eval()
    det = GraspDetector(net, DetectorConfig(model=net.config, engine="fused", input_size=224))
    det.config.post_process.min_quality = 0.0
    scene, v = _view()
    sys_, grasps = _run(det, scene, v)
    assert {sys_.get_input_port(i).get_name() for i in range(sys_.num_input_ports())} == {
        "color_image", "depth_image", "camera_pose", "mushroom_caps", "mushroom_status"}
    assert 1 <= len(grasps) <= det.config.post_process.top_k
    for g in grasps:
        assert isinstance(g, GraspCandidate) and g.opening > 0
        R = g.X_WG.rotation().matrix()
        ray = g.X_WG.translation() - v.X_WC[:3, 3]
        assert np.dot(R[:, 2], ray / np.linalg.norm(ray)) > 0.999  # approach along the camera ray
    with pytest.raises(ValueError):
        GraspDetectorSystem(det, CameraInfo(224, 224, 0.8), rate_hz=0)
    # A frame without one valid depth pixel (the view blocked) gives no detections, no error.
    ctx = sys_.CreateDefaultContext()
    color, depth = _images(v)
    blank = ImageDepth32F(depth.width(), depth.height())
    blank.mutable_data[:] = np.inf
    sys_.GetInputPort("color_image").FixValue(ctx, color)
    sys_.GetInputPort("depth_image").FixValue(ctx, blank)
    assert sys_.CalcDetections(ctx) == []


@pytest.mark.skipif(not (SHIPPED / "model.safetensors").exists(), reason="shipped weights not present")
def test_shipped_detector_finds_stipes_in_world():
    det = GraspDetector.from_pretrained(SHIPPED)
    hits, matched = 0, 0
    for seed in (21, 22, 23):
        scene, v = _view(seed)
        _, grasps = _run(det, scene, v)
        assert grasps, "no grasp found"
        pts = np.array(v.grasp_points_W)
        hits += np.min(np.linalg.norm(pts - grasps[0].X_WG.translation(), axis=1)) < 0.02
        _, on = _run(det, scene, v, with_stipes=True)
        for g in on:  # matched: on the stipe's axis, in the upper middle, x along it
            m = scene.mushrooms[g.mushroom_id]
            s = np.dot(g.X_WG.translation() - m.base, m.axis)
            assert 0.4 * m.free_stipe_length - 1e-9 <= s <= 0.85 * m.free_stipe_length + 1e-9
            assert np.dot(g.X_WG.rotation().col(0), m.axis) == pytest.approx(1.0)
        matched += bool(on)
    assert hits >= 2 and matched >= 2


class _FixedDetector:
    """Stands in for GraspDetector: returns fixed world grasps and records what it was given."""

    def __init__(self, grasps):
        self.grasps, self.calls = grasps, []

    def detect_grasps(self, rgb, depth, K, X_WC, crop=None, full_frame=False):
        self.calls.append((rgb.shape, depth.shape, X_WC.translation().copy()))
        return [GraspCandidate(g.X_WG, g.opening, g.quality) for g in self.grasps], []


def _line_stipes():
    """Mushroom 0: a stipe along +z from (0, 0, 1), 4 cm long; mushroom 1: 20 cm to the side."""
    root = np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]])
    return StipeGeometry(root=root, axis=np.tile([0.0, 0.0, 1.0], (2, 1)), length=np.array([0.04, 0.04]),
                         diameter=np.array([0.012, 0.012]), cap=root + [0.0, 0.0, 0.05])  # fmt: skip


def _ray_grasp(p, quality=0.9):
    """A detector grasp at p seen from -y: +z along +y, jaws (+y_G) along +x, x_G = y x z = +z."""
    R = np.column_stack([[0.0, 0, 1], [1.0, 0, 0], [0.0, 1, 0]])
    return GraspCandidate(RigidTransform(RotationMatrix(R), p), 0.02, quality)


def _fixed_system(grasps, hold_s=0.0):
    det = _FixedDetector(grasps)
    sys_ = GraspDetectorSystem(det, CameraInfo(32, 24, 0.8), rate_hz=4.0, stipes=_line_stipes(), hold_s=hold_s)
    ctx = sys_.CreateDefaultContext()
    sys_.GetInputPort("color_image").FixValue(ctx, ImageRgba8U(32, 24))
    sys_.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(32, 24))
    sys_.GetInputPort("camera_pose").FixValue(ctx, RigidTransform([0.1, -0.5, 0.9]))
    caps = np.column_stack([_line_stipes().cap, [0.02, 0.02]])
    sys_.GetInputPort("mushroom_caps").FixValue(ctx, caps)
    return det, sys_, ctx, caps


def test_matching_rate_and_camera_pose_input():
    # 6 mm off mushroom 0's stipe axis at 62 % of it, and one far from both mushrooms.
    det, sys_, ctx, _ = _fixed_system([_ray_grasp([0.0, -0.006, 1.025]), _ray_grasp([0.5, 0.0, 1.0], 0.95)])
    sim = Simulator(sys_, ctx)
    sim.AdvanceTo(0.9)  # updates at 0, 0.25, 0.5, 0.75
    (g,) = sys_.GetOutputPort("grasp_candidates").Eval(sim.get_context())
    assert g.mushroom_id == 0 and g.quality == 0.9
    assert np.allclose(g.X_WG.translation(), [0.0, 0.0, 1.025])  # moved onto the axis
    assert np.allclose(g.X_WG.rotation().col(0), [0, 0, 1.0]) and np.allclose(g.X_WG.rotation().col(2), [0, 1.0, 0])
    assert sys_.LastStats(sim.get_context()) == {"matched": 1, "no_stipe": 1}
    assert len(det.calls) == 4 and np.allclose(det.calls[0][2], [0.1, -0.5, 0.9])
    assert det.calls[0][0] == (24, 32, 3)


def test_removed_mushroom_candidates_go_at_once():
    det, sys_, ctx, caps = _fixed_system([_ray_grasp([0.0, -0.006, 1.025]), _ray_grasp([0.2, -0.006, 1.025], 0.8)])
    sim = Simulator(sys_, ctx)
    sim.AdvanceTo(0.1)
    out = sys_.GetOutputPort("grasp_candidates")
    assert [g.mushroom_id for g in out.Eval(sim.get_context())] == [0, 1]
    picked = caps.copy()
    picked[0, :3] += [0.0, -0.1, 0.05]  # mushroom 0 pulled off its bag
    sys_.GetInputPort("mushroom_caps").FixValue(sim.get_context(), picked)
    assert [g.mushroom_id for g in out.Eval(sim.get_context())] == [1]  # before the next frame
    sys_.GetInputPort("mushroom_status").FixValue(sim.get_context(), np.array([2, 3]))
    assert out.Eval(sim.get_context()) == []
    sim.AdvanceTo(0.6)  # new frames: the detector still sees both, neither is matched
    assert out.Eval(sim.get_context()) == [] and sys_.LastStats(sim.get_context()) == {"gone": 2}


def test_unseen_mushroom_is_held_for_hold_s():
    det, sys_, ctx, _ = _fixed_system([_ray_grasp([0.0, -0.006, 1.025])], hold_s=0.6)
    sim = Simulator(sys_, ctx)
    sim.AdvanceTo(0.1)
    det.grasps = []  # the arm hides the stipe from now on
    out = sys_.GetOutputPort("grasp_candidates")
    sim.AdvanceTo(0.55)  # frames at 0.25 and 0.5 showed nothing: held
    assert [g.mushroom_id for g in out.Eval(sim.get_context())] == [0]
    sim.AdvanceTo(0.8)  # the frame at 0.75 is 0.75 s after the last sighting
    assert out.Eval(sim.get_context()) == []
