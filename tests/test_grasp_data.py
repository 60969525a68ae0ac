"""Cornell reader/writer, the rectangle metric, the input pipeline and post-processing."""

import numpy as np
import pytest
import torch

from hrc_planner.grasp.cornell import (
    CornellFormatError, default_data_dir, find_samples, read_rectangles, write_rectangles, write_sample,
)
from hrc_planner.grasp.dataset import (
    crop_transform, draw_targets, flip_horizontal, inpaint_depth, make_input, prepare_frame, split_indices,
)
from hrc_planner.grasp.post_process import PostProcessConfig, detect_rectangles, find_peaks, lift_grasp
from hrc_planner.grasp.rectangles import GraspRectangle, angle_difference, grasp_is_correct, wrap_angle

CORNELL = default_data_dir() / "cornell_grasp_unlabelled_samples"


def test_rectangle_corners_roundtrip():
    r = GraspRectangle((50, 40), np.deg2rad(30), 20, 10)
    c = r.corners
    assert np.allclose(c[1] - c[0], 20 * np.array([np.cos(np.pi / 6), -np.sin(np.pi / 6)]))
    r2 = GraspRectangle.from_corners(c)
    assert np.allclose([*r2.center, r2.angle, r2.opening, r2.jaw], [50, 40, np.pi / 6, 20, 10])


def test_iou_hand_computed():
    a = GraspRectangle((0, 0), 0.0, 4, 2)  # x in [-2, 2], y in [-1, 1], area 8
    b = GraspRectangle((2, 0), 0.0, 4, 2)  # overlap x in [0, 2]: area 4 -> IoU 4 / 12
    assert a.iou(b) == pytest.approx(1 / 3, rel=1e-5)
    c = GraspRectangle((0, 0), np.pi / 2, 4, 2)  # rotated 90°: overlap 2 x 2 = 4 -> 4 / 12
    assert a.iou(c) == pytest.approx(1 / 3, rel=1e-5)
    assert a.iou(GraspRectangle((10, 0), 0, 4, 2)) == 0.0


def test_metric_angle_wrap_and_thresholds():
    truth = [GraspRectangle((0, 0), np.deg2rad(89), 20, 10)]
    # -89° is 2° from 89° modulo 180°: correct.
    assert grasp_is_correct(GraspRectangle((0, 0), np.deg2rad(-89), 20, 10), truth)
    assert angle_difference(np.deg2rad(89), np.deg2rad(-89)) == pytest.approx(np.deg2rad(2))
    assert wrap_angle(np.deg2rad(180 + 10)) == pytest.approx(np.deg2rad(10))
    # 31° off: wrong despite full overlap of centres.
    assert not grasp_is_correct(GraspRectangle((0, 0), np.deg2rad(89 - 31), 20, 10), truth)
    # IoU exactly 1/3 passes 25 %; a shift to IoU 0.2 fails.
    t0 = [GraspRectangle((0, 0), 0.0, 4, 2)]
    assert grasp_is_correct(GraspRectangle((2, 0), 0.0, 4, 2), t0)
    shifted = GraspRectangle((4 * (1 - 2 * 0.2 / 1.2), 0), 0.0, 4, 2)  # overlap 4-x; IoU 0.2
    assert shifted.iou(t0[0]) == pytest.approx(0.2, rel=1e-4)
    assert not grasp_is_correct(shifted, t0)


def test_reader_writer_roundtrip_and_errors(tmp_path):
    rects = [GraspRectangle((30, 40), 0.3, 20, 8), GraspRectangle((10, 12), -1.2, 15, 6)]
    write_rectangles(tmp_path / "a.txt", rects)
    back = read_rectangles(tmp_path / "a.txt")
    assert back.shape == (2, 4, 2) and np.allclose(back, [r.corners for r in rects], atol=0.01)
    (tmp_path / "odd.txt").write_text("1 2\n3 4\n5 6\n7 8\n9 10\n")
    with pytest.raises(CornellFormatError, match=r"odd.txt:5: 5 corners"):
        read_rectangles(tmp_path / "odd.txt")
    (tmp_path / "nan.txt").write_text("1 2\n3 4\n5 6\n7 8\n1 2\nNaN 4\n5 6\n7 8\n")
    with pytest.raises(CornellFormatError, match=r"nan.txt:6: non-finite"):
        read_rectangles(tmp_path / "nan.txt")
    assert read_rectangles(tmp_path / "nan.txt", skip_invalid=True).shape == (1, 4, 2)
    (tmp_path / "bad.txt").write_text("1 2\n3 x\n")
    with pytest.raises(CornellFormatError, match=r"bad.txt:2: expected"):
        read_rectangles(tmp_path / "bad.txt")
    rgb, depth = np.zeros((16, 16, 3), np.uint8), np.full((16, 16), 0.5, np.float32)
    write_sample(tmp_path, 7, rgb, depth, rects)
    (s,) = find_samples(tmp_path)
    assert s.index == 7 and s.load_depth().dtype == np.float32 and len(s.load_rectangles()) == 2
    (tmp_path / "pcd0007d.tiff").unlink()
    with pytest.raises(CornellFormatError, match="pcd0007r.png: missing depth pair"):
        find_samples(tmp_path)


def test_full_frame_input_is_normalised_locally():
    """A frame twice the crop's size, its left half a near surface with a 2 cm bump and its right
    half far background: with the window, the bump reads as on a 224 px crop of the near half
    alone, whatever the background's distance; the frame's mean would shift it by the background."""
    depth = np.full((224, 896), 0.5, np.float32)
    depth[100:124, 100:124] -= 0.02  # a stipe-sized bump
    rgb = np.full((224, 896, 3), 128, np.uint8)
    crop = make_input(rgb[:, :224], depth[:, :224], "rgbd")[3]
    for background in (1.0, 2.5):
        depth[:, 448:] = background
        local = make_input(rgb, depth, "rgbd", window=224)[3]
        # The bump against its surroundings, as on the crop (within the box filter's edge effects).
        assert local[112, 112] - local[112, 30] == pytest.approx(crop[112, 112] - crop[112, 30], abs=1e-6)
        assert abs(local[112, 112] - crop[112, 112]) < 2e-3
        whole = make_input(rgb, depth, "rgbd")[3]
        assert whole[112, 112] - crop[112, 112] < -0.2  # the background pulls the frame's mean
    assert np.allclose(make_input(rgb, depth, "rgbd", window=224)[:3], 0.0)  # a uniform colour
    with pytest.raises(ValueError, match="window"):
        make_input(rgb, depth, "rgbd", window=0)


def test_targets_and_flip():
    r = GraspRectangle((16, 16), np.deg2rad(30), 12, 6)
    y = draw_targets([r], 32, 100.0)
    assert y[0, 16, 16] == 1 and y[0, 0, 0] == 0
    assert y[1, 16, 16] == pytest.approx(np.cos(np.deg2rad(60)))
    assert y[3, 16, 16] == pytest.approx(0.12)
    _, yf = flip_horizontal(np.zeros((1, 32, 32), np.float32), y)
    assert yf[2, 16, 15] == pytest.approx(-np.sin(np.deg2rad(60)))


def test_splits():
    ids = np.repeat(np.arange(10), 3)
    tr, te = split_indices(ids, "object", 0.2, 0)
    assert set(ids[tr]).isdisjoint(ids[te]) and len(te) == 6
    tr, te = split_indices(ids, "image", 0.2, 0)
    assert len(te) == 6 and len(np.intersect1d(tr, te)) == 0


def test_peaks_nms_and_rectangles():
    q = np.zeros((64, 64), np.float32)
    q[20, 20], q[22, 22], q[50, 40] = 1.0, 0.9, 0.7
    pk = find_peaks(q, 5, 5, 0.1)
    assert pk.tolist() == [[20, 20], [50, 40]]  # (22, 22) suppressed by (20, 20)
    q[1, 30] = 2.0  # best peak, but on the border
    assert find_peaks(q, 5, 5, 0.1, border=4).tolist() == [[20, 20], [50, 40]]
    assert find_peaks(q, 1, 5, 0.1).tolist() == [[1, 30]]
    q[1, 30] = 0.0
    cfg = PostProcessConfig(quality_sigma=0, angle_sigma=0, width_sigma=0)
    rects = detect_rectangles(q, np.full_like(q, 0.4), np.full_like(q, 0.3), cfg)
    assert [r.center for r in rects] == [(20.0, 20.0), (40.0, 50.0)]
    assert rects[0].opening == pytest.approx(30.0) and rects[0].angle == pytest.approx(0.4)


def test_lift_hand_computed():
    from pydrake.math import RigidTransform, RollPitchYaw

    K = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])
    depth = np.full((64, 64), 0.5, np.float32)
    X_WC = RigidTransform(RollPitchYaw(0.3, -0.2, 0.5), [0.1, -0.4, 1.0])
    rect = GraspRectangle((32, 32), 0.0, 6.0, 3.0)  # centre on the optical axis, opening along +x_C
    X_WG, opening = lift_grasp(rect, depth, K, X_WC, PostProcessConfig(opening_margin=0.01))
    assert opening == pytest.approx(0.03)  # 6 px at 0.5 m, f = 100 px
    X_CG = X_WC.inverse() @ X_WG
    assert np.allclose(X_CG.translation(), [0, 0, 0.5 + 0.01])  # surface + stipe radius
    R = X_CG.rotation().matrix()
    assert np.allclose(R[:, 2], [0, 0, 1]) and np.allclose(R[:, 1], [1, 0, 0])
    assert np.linalg.det(R) == pytest.approx(1.0)
    depth[:] = np.nan
    assert lift_grasp(rect, depth, K, X_WC, PostProcessConfig()) is None


@pytest.mark.skipif(not CORNELL.exists(), reason="real Cornell samples not present")
def test_real_cornell_frames_through_pipeline():
    from hrc_planner.grasp.grconvnet import GrConvNet, GrConvNetConfig

    samples = find_samples(CORNELL, require_labels=False)
    assert [s.index for s in samples] == [100, 101] and all(s.pos_path is None for s in samples)
    with pytest.raises(CornellFormatError, match="missing label file"):
        find_samples(CORNELL)
    torch.manual_seed(0)
    net = GrConvNet(GrConvNetConfig(width=8, n_residual=1)).eval()
    for s in samples:
        rgb, depth = s.load_rgb(), s.load_depth()
        assert rgb.shape == (480, 640, 3) and depth.shape == (480, 640)
        assert 0.03 < np.nanmedian(depth) < 2.1  # metres
        holed = depth.copy()
        holed[200:210, 300:310] = np.nan
        assert np.isfinite(inpaint_depth(holed)).all()
        x, t, _ = prepare_frame(rgb, holed, "rgbd", 224, crop=300)
        assert x.shape == (4, 224, 224) and np.isfinite(x).all() and abs(x[3].mean()) < 1e-4
        maps = {k: v[0].numpy() for k, v in net.predict(torch.from_numpy(x)[None]).items()}
        rects = detect_rectangles(**maps, cfg=PostProcessConfig(min_quality=0.0, top_k=3))
        assert 1 <= len(rects) <= 3
        img_rects = [t.to_image(r) for r in rects]
        assert all(170 <= r.center[0] <= 470 and 90 <= r.center[1] <= 390 for r in img_rects)
    assert crop_transform((480, 640), 224, 300).scale == pytest.approx(224 / 300)
