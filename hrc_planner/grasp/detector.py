"""`GraspDetector`: a trained GR-ConvNet plus its input pipeline and post-processing.

Owns the network (optionally compiled for CPU inference), the input size and the
post-processing config; maps an RGB-D frame to grasp rectangles in image pixels, or to
`GraspCandidate`s in world given the camera intrinsics and pose. Weights are stored as
`config.json` + `model.safetensors` in one folder.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from hrc_planner.grasp.dataset import prepare_frame
from hrc_planner.grasp.grconvnet import GrConvNet, GrConvNetConfig, count_parameters, fuse_for_inference
from hrc_planner.grasp.post_process import PostProcessConfig, detect_rectangles, lift_grasp
from hrc_planner.grasp.rectangles import GraspRectangle

ENGINES = ("eager", "fused", "jit")


@dataclass
class DetectorConfig:
    """Attributes:
        model: the network architecture.
        input_size: side [px] of the square network input.
        width_scale: pixels per unit of the width map (as in training).
        post_process: peak finding and lifting.
        engine: "eager" (the module as trained), "fused" (BatchNorm folded into the convs),
            "jit" (fused, then traced, frozen and optimised by TorchScript).
        channels_last: run convolutions in NHWC memory layout. The default, fused + NHWC, was
            the fastest on the development CPU at equal accuracy (bench/grasp.py).
    """

    model: GrConvNetConfig = field(default_factory=GrConvNetConfig)
    input_size: int = 224
    width_scale: float = 100.0
    post_process: PostProcessConfig = field(default_factory=PostProcessConfig)
    engine: str = "fused"
    channels_last: bool = True

    def __post_init__(self):
        if isinstance(self.model, dict):
            self.model = GrConvNetConfig(**self.model)
        if isinstance(self.post_process, dict):
            self.post_process = PostProcessConfig(**self.post_process)
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")
        if self.input_size % 8 or self.input_size < 32:
            raise ValueError("input_size must be a multiple of 8 and >= 32")
        self.post_process.width_scale = self.width_scale


class GraspDetector:
    """RGB-D frame -> grasps. `net` is the trained GrConvNet (eval mode)."""

    def __init__(self, net: GrConvNet, config: DetectorConfig):
        self.config = config
        self.net = net.eval()
        self.params = count_parameters(net)
        self._runner = None  # compiled on first use

    def _compile(self):
        import copy

        cfg = self.config
        mod = copy.deepcopy(self.net) if cfg.engine == "eager" else fuse_for_inference(self.net)
        if cfg.channels_last:
            mod = mod.to(memory_format=torch.channels_last)
        if cfg.engine == "jit":
            example = torch.zeros(1, cfg.model.in_channels, cfg.input_size, cfg.input_size)
            if cfg.channels_last:
                example = example.contiguous(memory_format=torch.channels_last)
            with torch.inference_mode():
                mod = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(mod, example)))
        return mod

    def predict_maps(self, x: torch.Tensor) -> dict[str, np.ndarray]:
        """x [B, C, S, S] -> numpy maps [B, S, S]: quality [0, 1], angle [rad], width (width_scale px).

        The inference module is built on first use from the network's weights at that time.
        """
        if self._runner is None:
            with torch.no_grad():
                self._runner = self._compile()
        with torch.inference_mode():
            return self._run(x)

    def _run(self, x: torch.Tensor) -> dict[str, np.ndarray]:
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        out = self._runner(x).float()
        q, c, s, w = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
        return {"quality": torch.sigmoid(q).numpy(), "angle": (0.5 * torch.atan2(s, c)).numpy(),
                "width": w.clamp_min(0).numpy()}

    def detect(self, rgb: np.ndarray, depth: np.ndarray, crop: int | None = None, full_frame: bool = False):
        """rgb [H, W, 3] uint8, depth [H, W] [m] (NaN/0 holes) -> rectangles in image pixels, best first.

        By default the network reads a centred square crop (`crop` px, default the shorter
        side) resized to `input_size`. With `full_frame` it reads the whole frame at the
        camera's own resolution (cut to multiples of 8; the network is fully convolutional),
        for a camera whose focal length and distance show stipes at the training scale; each
        pixel is then normalised by the mean over the `input_size` square around it, as the
        training crops were by theirs (not by the whole frame's mean, which the frame's size and
        far background would shift).
        Quality is zeroed where the camera gave no depth (beyond one pixel of valid depth): a
        grasp there cannot be lifted to 3-D.
        """
        import cv2

        from hrc_planner.grasp.dataset import CropTransform, _crop_resize, inpaint_depth, make_input

        valid = (np.isfinite(depth) & (depth > 0)).astype(np.uint8)
        if full_frame:
            h, w = (depth.shape[0] // 8) * 8, (depth.shape[1] // 8) * 8
            if rgb.shape[:2] != depth.shape or min(h, w) < 32:
                raise ValueError(f"full-frame detection needs equal RGB/depth sizes >= 32 px, got "
                                 f"{rgb.shape[:2]} and {depth.shape}")
            x = make_input(rgb[:h, :w], inpaint_depth(depth[:h, :w]), self.config.model.input,
                           window=self.config.input_size)
            t, valid = CropTransform((0.0, 0.0), 1.0), valid[:h, :w]
        else:
            x, t, _ = prepare_frame(rgb, depth, self.config.model.input, self.config.input_size, crop)
            valid = _crop_resize(valid, t, self.config.input_size, cv2.INTER_NEAREST)
        maps = {k: v[0] for k, v in self.predict_maps(torch.from_numpy(x)[None]).items()}
        maps["quality"] = maps["quality"] * cv2.dilate(valid, np.ones((3, 3), np.uint8))
        return [t.to_image(r) for r in detect_rectangles(**maps, cfg=self.config.post_process)]

    def detect_grasps(self, rgb, depth, K: np.ndarray, X_WC, crop: int | None = None, full_frame: bool = False):
        """-> (list[GraspCandidate] in world, list[GraspRectangle]) for a camera with intrinsics
        K [3, 3] and pose X_WC (RigidTransform); rectangles without valid depth are dropped.
        `crop` and `full_frame` as in `detect`."""
        from hrc_planner.grasp.types import GraspCandidate

        rects, grasps = self.detect(rgb, depth, crop, full_frame), []
        for r in rects:
            lifted = lift_grasp(r, depth, K, X_WC, self.config.post_process)
            if lifted is not None:
                grasps.append(GraspCandidate(X_WG=lifted[0], opening=lifted[1], quality=r.quality))
        return grasps, rects

    def save_pretrained(self, folder: Path, card: dict | None = None) -> None:
        from safetensors.torch import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.json").write_text(json.dumps(asdict(self.config), indent=2))
        save_file({k: v.contiguous() for k, v in self.net.state_dict().items()}, str(folder / "model.safetensors"))
        if card is not None:
            (folder / "card.json").write_text(json.dumps(card, indent=2))

    @staticmethod
    def from_pretrained(path: Path, **overrides) -> "GraspDetector":
        """path: a weights folder or its model.safetensors; overrides: DetectorConfig fields
        (engine, channels_last) or post-processing fields (top_k, min_quality...)."""
        from hrc_planner.errors import LoadStateDict, ReadWeightsFolder, WeightsError

        folder, raw, tensors = ReadWeightsFolder(path)
        pp = set(PostProcessConfig.__dataclass_fields__)
        for k, v in overrides.items():
            if k in pp:
                raw.setdefault("post_process", {})[k] = v
            elif k in DetectorConfig.__dataclass_fields__:
                raw[k] = v
            else:
                raise ValueError(f"unknown detector setting {k!r}")
        try:
            cfg = DetectorConfig(**raw)
            net = GrConvNet(cfg.model)
        except (TypeError, ValueError, KeyError, AttributeError) as e:
            raise WeightsError(f"{folder / 'config.json'}: not a GR-ConvNet config ({e})") from None
        LoadStateDict(net, tensors, folder)
        return GraspDetector(net, cfg)


def draw_rectangles(rgb: np.ndarray, rects: list[GraspRectangle]) -> np.ndarray:
    """Copy of rgb [H, W, 3] with each rectangle drawn (jaws in red, opening edges in green)."""
    import cv2

    img = np.ascontiguousarray(rgb.copy())
    for r in rects:
        c = np.round(r.corners).astype(np.int32)
        cv2.line(img, tuple(c[0]), tuple(c[1]), (0, 200, 0), 1)
        cv2.line(img, tuple(c[2]), tuple(c[3]), (0, 200, 0), 1)
        cv2.line(img, tuple(c[1]), tuple(c[2]), (230, 0, 0), 2)
        cv2.line(img, tuple(c[3]), tuple(c[0]), (230, 0, 0), 2)
    return img
