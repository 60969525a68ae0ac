"""Calibrates each workcell predictor's spread on held-out operators and reports its coverage.

    OMP_NUM_THREADS=1 .venv/bin/python bench/calibration.py [--write] [--sequences 2] [--duration 60]

For each predictor the workcell uses (`zero_velocity`, `constant_velocity`, the learnt
`astgcn_picking`), the residual radius |predicted - true| of every joint at every lead time
(40 ms .. 1 s) is measured on windows of the synthetic picking operators (PICKING_21, 25 fps,
10 observed + 25 predicted frames; the observed frames with the workcell's observation noise,
`--noise-std`, 5 mm per coordinate by default), half along minimum-jerk reaches and half along
real CMU arm extensions (`hrc_planner/motion/picking_data.py`).

- Calibration: operators the predictor never saw in training (the baselines: every preset but
  the evaluation operator; astgcn_picking: its card's test operator, `ambidextrous`), CMU
  extensions of the benchmark's *training* clips (the picking model never saw any CMU reach).
  `hrc_planner.motion.spread.Calibrate` turns the residuals into the per-(lead time, joint)
  sigma (the 90 % residual quantile / 2.500).
- Evaluation: the workcell's operator (`medium`, held out from everything above), on other
  shelf layouts (another seed) and along the CMU extensions of the *held-out* clips. Coverage:
  the share of true joint positions inside the nominal 90 % band (the ball of radius
  2.500 sigma about the prediction), per lead time, over windows and joints (and its range
  over the joints).

`--write` stores each model as `spread.json` (astgcn_picking: in its weights folder; the
baselines: `models/weights/<name>/spread.json`). The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _machine import CpuName  # noqa: E402

REPORT_MS = (40, 80, 160, 320, 400, 560, 800, 1000)
BASELINE_CALIBRATION = ("tall_fast", "short_careful", "left_handed", "ambidextrous")


def Windows(operators, kinds, n: int, duration: float, seed: int, stride: int, reach_root):
    """(inputs [N, 10, 21, 3], targets [N, 25, 21, 3]) in metres, over operators x reach kinds."""
    from hrc_planner.motion.data import windows_from_sequences
    from hrc_planner.motion.picking_data import PICKING_PROTOCOL, picking_sequences

    proto = dataclasses.replace(PICKING_PROTOCOL, input_n=10, output_n=25, stride=stride)
    xs, ys = [], []
    for op in operators:
        for kind in kinds:
            w = windows_from_sequences(picking_sequences(op, n, duration, seed, kind, reach_root), proto, op)
            xs.append(w.inputs / 1000.0)
            ys.append(w.targets / 1000.0)
    return np.concatenate(xs).astype(float), np.concatenate(ys).astype(float)


def Predict(predictor, inputs: np.ndarray, batch: int = 256) -> np.ndarray:
    """[N, history, J, 3] -> [N, horizon, J, 3] through the closed loop's predictor object (a
    learnt one batched through its forecaster, with the same unit conversion)."""
    forecaster = getattr(predictor, "forecaster", None)
    if forecaster is None:
        return np.stack([predictor.predict(x) for x in inputs])
    import torch

    k = predictor._to_model
    out = []
    with torch.inference_mode():
        for i in range(0, len(inputs), batch):
            t = torch.from_numpy((inputs[i : i + batch] * k).astype(np.float32))
            out.append(forecaster(t).numpy().astype(float) / k)
    return np.concatenate(out)


def Predictors(names):
    from hrc_planner.motion.predictor import ConstantVelocityPredictor, ZeroVelocityPredictor
    from hrc_planner.motion.predictor_torch import DEFAULT_WEIGHTS, HumanMotionPredictor

    out = {}
    for name in names:
        if name == "zero_velocity":
            out[name] = ZeroVelocityPredictor(25, 0.04, 10)
        elif name == "constant_velocity":
            out[name] = ConstantVelocityPredictor(25, 0.04, 10)
        elif name == "astgcn_picking":
            out[name] = HumanMotionPredictor(DEFAULT_WEIGHTS)
        else:
            raise SystemExit(f"--predictors: unknown predictor {name!r} (zero_velocity, constant_velocity, astgcn_picking)")
    return out


def CalibrationOperators(name: str, predictor, evaluation: str) -> tuple[str, ...]:
    if name == "astgcn_picking":
        data = predictor.forecaster.metadata.get("data", {})
        ops = tuple(o for o in data.get("test_operators", ()) if o not in data.get("train_operators", ()))
    else:
        ops = BASELINE_CALIBRATION
    ops = tuple(o for o in ops if o != evaluation)
    if not ops:
        raise SystemExit(f"{name}: no held-out calibration operator besides {evaluation!r}")
    return ops


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--predictors", default="zero_velocity,constant_velocity,astgcn_picking")
    ap.add_argument("--eval-operator", default="medium")
    ap.add_argument("--sequences", type=int, default=2, help="sequences per operator and reach kind")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per sequence")
    ap.add_argument("--seed", type=int, default=7, help="calibration layouts; evaluation uses seed + 100")
    ap.add_argument("--stride", type=int, default=2, help="frames between window starts")
    ap.add_argument("--noise-std", type=float, default=0.005, help="observation noise per coordinate [m]")
    ap.add_argument("--reach-root", default=None, help="CMU benchmark folder (default: the data root's)")
    ap.add_argument("--write", action="store_true", help="write the spread.json files")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from hrc_planner.motion.spread import Calibrate, Coverage, Residuals
    from hrc_planner.paths import WEIGHTS_DIR
    from hrc_planner.skeleton.joints import PICKING_21

    t0 = time.time()
    rng = np.random.default_rng(args.seed)
    lead = 0.04 * np.arange(1, 26)
    cols = [int(round(ms / 40.0)) - 1 for ms in REPORT_MS]
    ev = {}
    for kind, reaches in (("synthetic", "none"), ("cmu", "held_out")):
        x, y = Windows([args.eval_operator], [reaches], args.sequences, args.duration, args.seed + 100, args.stride, args.reach_root)
        ev[kind] = (x + rng.normal(0.0, args.noise_std, x.shape), y)
    result = {}
    print(f"coverage of the nominal 90 % band, evaluation operator {args.eval_operator!r} (held out)")
    print(f"{'predictor':18s} {'set':9s} " + " ".join(f"{ms:>5d}" for ms in REPORT_MS) + "   min   max  sigma_max[m]")
    for name, predictor in Predictors(args.predictors.split(",")).items():
        ops = CalibrationOperators(name, predictor, args.eval_operator)
        x, y = Windows(ops, ["none", "train"], args.sequences, args.duration, args.seed, args.stride, args.reach_root)
        x = x + rng.normal(0.0, args.noise_std, x.shape)
        cal = Residuals(Predict(predictor, x), y)
        model = Calibrate(cal, lead, PICKING_21, predictor.name, calibration={
            "operators": list(ops), "reaches": "minimum-jerk and CMU arm extensions of the benchmark's training clips",
            "sequences_per_operator_and_reach_kind": args.sequences, "duration_s": args.duration,
            "seed": args.seed, "stride": args.stride, "observation_noise_std_m": args.noise_std,
            "script": "bench/calibration.py",
        })  # fmt: skip
        res = {"calibration_operators": list(ops), "calibration_windows": int(cal.shape[0]), "coverage": {}}
        pooled = []
        for kind, (xe, ye) in ev.items():
            r = Residuals(Predict(predictor, xe), ye)
            pooled.append(r)
            res["coverage"][kind] = Coverage(r, model.sigma, model.z).tolist()
        pooled = np.concatenate(pooled)
        res["coverage"]["pooled"] = Coverage(pooled, model.sigma, model.z).tolist()
        per_joint = (pooled <= model.z * model.sigma[None]).mean(axis=0)  # [H, J]
        res["coverage_pooled_joint_min"] = per_joint.min(axis=1).tolist()
        res["coverage_pooled_joint_max"] = per_joint.max(axis=1).tolist()
        res["coverage_pooled_joint_min_at_1s"] = PICKING_21[int(per_joint[-1].argmin())]
        res["coverage"]["calibration"] = Coverage(cal, model.sigma, model.z).tolist()
        res["evaluation_windows"] = int(len(pooled))
        pc = np.array(res["coverage"]["pooled"])
        res["pooled_within_85_95"] = bool(np.all((pc >= 0.85) & (pc <= 0.95)))
        res["sigma_max_m"] = float(model.sigma.max())
        res["sigma_right_hand_m"] = {ms: float(model.sigma[c, PICKING_21.index("r_hand")]) for ms, c in zip(REPORT_MS, cols)}
        for kind in ("calibration", "synthetic", "cmu", "pooled"):
            c = np.array(res["coverage"][kind])
            print(f"{name:18s} {kind:9s} " + " ".join(f"{100 * c[k]:5.1f}" for k in cols)
                  + f" {100 * c.min():5.1f} {100 * c.max():5.1f}  {model.sigma.max():.3f}")  # fmt: skip
        for label, key in (("joint min", "coverage_pooled_joint_min"), ("joint max", "coverage_pooled_joint_max")):
            c = np.array(res[key])
            print(f"{name:18s} {label:9s} " + " ".join(f"{100 * c[k]:5.1f}" for k in cols))
        if args.write:
            weights = getattr(predictor, "weights", None)
            folder = Path(weights) if weights is not None else WEIGHTS_DIR / predictor.name
            res["written"] = str(model.Save(folder / "spread.json").relative_to(ROOT))
        result[name] = res
    out = {
        "bench": "calibration", "quantile": 0.9, "band": "ball of radius 2.500 sigma",
        "lead_times_ms": [int(round(1000 * t)) for t in lead], "evaluation_operator": args.eval_operator,
        "predictors": result, "wall_s": round(time.time() - t0, 1), "cpu": CpuName(),
        "python": platform.python_version(), "omp_threads": os.environ.get("OMP_NUM_THREADS"),
    }  # fmt: skip
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
