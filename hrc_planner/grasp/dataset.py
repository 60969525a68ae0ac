"""Network input pipeline and training targets, shared by real Cornell frames and rendered sets.

Images are cropped to a square around a centre and resized to `size`; depth holes (NaN, <= 0)
are in-painted; RGB is scaled to [0, 1] minus its mean, depth to clip(d - mean, -1, 1) [m] (a
full camera frame: minus the local mean over a window of the crops' size, `make_input`).
Targets follow GG-CNN/GR-ConvNet: quality 1 on the middle third of each rectangle's opening,
cos 2θ, sin 2θ and opening / width_scale there, 0 elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hrc_planner.grasp.cornell import CornellSample
from hrc_planner.grasp.rectangles import GraspRectangle


@dataclass
class CropTransform:
    """Maps original pixels p to network pixels q = (p - offset) * scale (x, y)."""

    offset: tuple[float, float]
    scale: float

    def to_network(self, r: GraspRectangle) -> GraspRectangle:
        c = (np.asarray(r.center) - self.offset) * self.scale
        return GraspRectangle(tuple(c), r.angle, r.opening * self.scale, r.jaw * self.scale, r.quality)

    def to_image(self, r: GraspRectangle) -> GraspRectangle:
        c = np.asarray(r.center) / self.scale + self.offset
        return GraspRectangle(tuple(c), r.angle, r.opening / self.scale, r.jaw / self.scale, r.quality)


def crop_transform(shape: tuple[int, int], size: int, crop: int | None = None) -> CropTransform:
    """Centred square crop of side `crop` (default: the shorter image side) resized to `size`."""
    h, w = shape
    crop = min(h, w) if crop is None else crop
    if crop > min(h, w) or crop < 8:
        raise ValueError(f"crop {crop} does not fit an image of {w}x{h}")
    return CropTransform(((w - crop) / 2.0, (h - crop) / 2.0), size / crop)


def _crop_resize(img: np.ndarray, t: CropTransform, size: int, interp: int) -> np.ndarray:
    x0, y0 = int(round(t.offset[0])), int(round(t.offset[1]))
    crop = int(round(size / t.scale))
    patch = img[y0 : y0 + crop, x0 : x0 + crop]
    return patch if crop == size else cv2.resize(patch, (size, size), interpolation=interp)


class NoValidDepth(ValueError):
    """A depth image without one valid (finite, positive) pixel."""


def inpaint_depth(depth: np.ndarray) -> np.ndarray:
    """[H, W] depth [m] with NaN/inf/<= 0 holes filled by Navier-Stokes in-painting."""
    d = np.array(depth, dtype=np.float32)
    hole = ~np.isfinite(d) | (d <= 0)
    if not hole.any():
        return d
    if hole.all():
        raise NoValidDepth("depth image has no valid pixel")
    d[hole] = 0
    scale = float(np.abs(d).max())
    pad = cv2.copyMakeBorder(d / scale, 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    mask = cv2.copyMakeBorder(hole.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    filled = cv2.inpaint(pad, mask, 1, cv2.INPAINT_NS)[1:-1, 1:-1] * scale
    out = np.where(hole, filled, d).astype(np.float32)
    return out


def _Mean(x: np.ndarray, window: int | None):
    """The image's mean (window None), or each pixel's mean over the `window` x `window` square
    around it (a box filter, the borders reflected)."""
    if window is None:
        return x.mean()
    return cv2.blur(x, (window, window), borderType=cv2.BORDER_REFLECT)


def make_input(rgb: np.ndarray, depth: np.ndarray, mode: str, window: int | None = None) -> np.ndarray:
    """rgb [H, W, 3] uint8, depth [H, W] float [m] (no holes) -> network input [C, H, W] float32.

    Each channel less its mean over the image, or, with `window` [px], less its local mean over
    the window around each pixel: a frame larger than the training crops is then normalised as
    each of those crops was (by its own mean), whatever lies far from a pixel (the far
    background, the robot's pedestal) in the same frame."""
    if window is not None and window < 1:
        raise ValueError(f"window must be >= 1 px, got {window}")
    chans = []
    if mode in ("rgbd", "rgb"):
        x = rgb.astype(np.float32) / 255.0
        chans.extend(np.moveaxis(x - _Mean(x, window), -1, 0))
    if mode in ("rgbd", "depth"):
        d = depth.astype(np.float32)
        chans.append(np.clip(d - _Mean(d, window), -1.0, 1.0))
    if not chans:
        raise ValueError(f"unknown input mode {mode!r}")
    return np.stack(chans).astype(np.float32)


def prepare_frame(rgb, depth, mode: str, size: int, crop: int | None = None):
    """Full pipeline of one frame: -> (input [C, size, size], CropTransform, in-painted depth [H, W])."""
    if rgb.shape[:2] != depth.shape:
        raise ValueError(f"RGB {rgb.shape[:2]} and depth {depth.shape} sizes differ")
    d_full = inpaint_depth(depth)
    t = crop_transform(depth.shape, size, crop)
    x = make_input(
        _crop_resize(rgb, t, size, cv2.INTER_AREA), _crop_resize(d_full, t, size, cv2.INTER_NEAREST), mode
    )
    return x, t, d_full


def draw_targets(rects: list[GraspRectangle], size: int, width_scale: float) -> np.ndarray:
    """Target maps [4, size, size] float32: quality, cos 2θ, sin 2θ, opening / width_scale."""
    maps = np.zeros((4, size, size), np.float32)
    for r in rects:
        compact = GraspRectangle(r.center, r.angle, r.opening / 3.0, r.jaw)
        mask = np.zeros((size, size), np.uint8)
        cv2.fillConvexPoly(mask, np.round(compact.corners).astype(np.int32), 1)
        m = mask.astype(bool)
        maps[:, m] = np.array(
            [1.0, np.cos(2 * r.angle), np.sin(2 * r.angle), r.opening / width_scale], np.float32
        )[:, None]
    return maps


def flip_horizontal(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror input [C, S, S] and targets [4, S, S] left-right (θ -> -θ, so sin 2θ changes sign)."""
    x, y = x[:, :, ::-1].copy(), y[:, :, ::-1].copy()
    y[2] *= -1.0
    return x, y


class GraspDataset:
    """In-memory inputs and targets of Cornell-layout samples, for torch DataLoader-free training.

    Attributes:
        x: [N, C, S, S] float32 inputs; y: [N, 4, S, S] float32 targets;
        rects: per sample the ground-truth rectangles in network pixels;
        object_ids: [N] object (cluster) id per sample; mushroom_ids: per sample, per rectangle.
    """

    def __init__(self, samples: list[CornellSample], mode: str, size: int, width_scale: float,
                 crop: int | None = None):
        if not samples:
            raise ValueError("no samples")
        xs, ys, self.rects, self.object_ids, self.mushroom_ids, self.samples = [], [], [], [], [], samples
        for s in samples:
            x, t, _ = prepare_frame(s.load_rgb(), s.load_depth(), mode, size, crop)
            rects = [t.to_network(r) for r in s.load_rectangles()]
            xs.append(x)
            ys.append(draw_targets(rects, size, width_scale))
            self.rects.append(rects)
            self.object_ids.append(int(s.meta.get("object_id", s.index)))
            self.mushroom_ids.append(list(s.meta.get("rect_mushroom_ids", [s.index] * len(rects))))
        self.x, self.y = np.stack(xs), np.stack(ys)
        self.object_ids = np.asarray(self.object_ids)

    def __len__(self) -> int:
        return len(self.x)


def split_indices(object_ids: np.ndarray, kind: str, test_fraction: float, seed: int):
    """(train, test) index arrays: "image" splits images at random, "object" splits whole
    objects (all views of one rendered cluster go to the same side)."""
    rng = np.random.default_rng(seed)
    n = len(object_ids)
    if kind == "image":
        perm = rng.permutation(n)
        k = max(1, int(round(test_fraction * n)))
        return np.sort(perm[k:]), np.sort(perm[:k])
    if kind == "object":
        objs = rng.permutation(np.unique(object_ids))
        k = max(1, int(round(test_fraction * len(objs))))
        test = np.isin(object_ids, objs[:k])
        return np.flatnonzero(~test), np.flatnonzero(test)
    raise ValueError(f"split must be 'image' or 'object', got {kind!r}")
