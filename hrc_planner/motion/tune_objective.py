"""The hyper-parameter tuning objective of CSO-ASTGCN: validation MPJPE of a short training run."""

from __future__ import annotations

import math
import pathlib
import tempfile

from hrc_planner.motion.astgcn import ASTGCN, ASTGCNConfig
from hrc_planner.motion.train import DataConfig, OptimConfig, TrainConfig, build_dataset, load_train_config, train, val_score

DEFAULT_STEPS = 300
_TRAIN_KEYS = {"lr", "batch_size", "weight_decay"}
_MODEL_KEYS = {"layers", "dropout", "channels", "reduce_dim", "attn_reduction", "temporal_kernel"}
REPO = pathlib.Path(__file__).resolve().parents[2]


_DATASETS: dict[str, object] = {}


def _dataset(data: DataConfig):
    """The windows of `data`, built once per process (each worker keeps its own)."""
    key = repr(data)
    if key not in _DATASETS:
        _DATASETS.clear()
        _DATASETS[key] = build_dataset(data)
    return _DATASETS[key]


def _n_params(model_config: dict) -> int:
    cfg = ASTGCNConfig(**{k: v for k, v in model_config.items()})
    return sum(p.numel() for p in ASTGCN(cfg).parameters())


def astgcn_objective(
    params: dict,
    *,
    seed: int,
    data_root: pathlib.Path | None = None,
    max_steps: int | None = None,
    base_config: str | pathlib.Path | None = None,
    max_params: int | None = None,
) -> float:
    """Validation MPJPE of CSO-ASTGCN trained briefly with `params`.

    Args:
        params: "lr", "batch_size", "layers", "dropout" and optionally "channels",
            "reduce_dim", "attn_reduction", "temporal_kernel", "weight_decay", "steps".
        seed: training seed.
        data_root: folder holding `cmu_mocap_convseq2seq` (default: the project data root).
        max_steps: the training steps (default 300); with params["steps"], the cap on them.
        base_config: a training YAML (relative paths from the repository) whose model,
            augmentation, loss and occlusion settings the run starts from; None: 32 x 4
            channels and the plain training defaults.
        max_params: a configuration with more parameters scores inf, untrained.
    Returns:
        The mean over the six horizons (80-1000 ms) of the action-averaged MPJPE on the CMU
        validation split (whole held-out training files, every 5th window of the benchmark's
        frames), in the benchmark's units ("mm"). Lower is better.
    """
    import torch

    unknown = set(params) - _TRAIN_KEYS - _MODEL_KEYS - {"steps"}
    if unknown:
        raise ValueError(f"astgcn_objective: unknown parameter(s) {sorted(unknown)}")
    if "steps" in params:
        steps = int(params["steps"]) if max_steps is None else min(int(params["steps"]), int(max_steps))
    else:
        steps = DEFAULT_STEPS if max_steps is None else int(max_steps)
    root = str(pathlib.Path(data_root) / "cmu_mocap_convseq2seq") if data_root is not None else None
    if base_config is not None:
        path = pathlib.Path(base_config)
        base = load_train_config(path if path.is_absolute() else REPO / path)
    else:
        base = TrainConfig(name="astgcn_tune", model="astgcn", model_config={"channels": 32, "layers": 4})
    data = DataConfig(**{**vars(base.data), "kind": "cmu", "root": root})
    model_config = dict(base.model_config)
    model_config.update({k: (float(v) if k == "dropout" else int(v)) for k, v in params.items() if k in _MODEL_KEYS})
    ds = _dataset(data)
    if max_params is not None:
        from hrc_planner.skeleton.joints import adjacency

        full = dict(model_config, n_joints=len(ds.joint_names), adjacency=adjacency(ds.parents).tolist())
        if _n_params(full) > max_params:
            return math.inf
    optim = OptimConfig(
        lr=float(params.get("lr", 2e-3)),
        batch_size=int(params.get("batch_size", 32)),
        weight_decay=float(params.get("weight_decay", base.optim.weight_decay if base_config else 1e-5)),
        steps=max(steps, 1),
        warmup_steps=min(50, max(steps // 10, 1)),
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with tempfile.TemporaryDirectory(prefix="astgcn_tune_") as out:
            cfg = TrainConfig(
                name="astgcn_tune", model="astgcn", model_config=model_config, data=data, optim=optim, seed=seed,
                out_dir=out, checkpoint_every=10**9, eval_every=10**9, mask_prob=base.mask_prob,
                mask_fraction=base.mask_fraction, augment=base.augment, loss=base.loss,
            )  # fmt: skip
            res = train(cfg, ds, progress=False)
    finally:
        torch.set_num_threads(threads)
    return val_score(res["val"]["average"])
