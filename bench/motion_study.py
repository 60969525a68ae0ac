"""The CSO-ASTGCN hyper-parameter study: CSO against TPE and random search at the same budget.

Every optimiser gets `--budget` evaluations of the `astgcn-wide` objective (validation MPJPE,
mean over 80-1000 ms, of a `--steps`-step training run with the long run's practices; Table 2's
parameters plus width and depth, at most 0.3 M parameters), seed `--seed`, journalled in
`<out>/<optimizer>.jsonl` so that an interrupted study resumes where it stopped. Multi-fidelity
(`--promote K --promote-steps S2`): the K best configurations of each optimiser are trained
again for S2 steps (journalled in `<out>/<optimizer>_promoted.jsonl`), and the best of them is
the optimiser's answer. Writes `<out>/summary.json`, `<out>/best_vs_evaluations.png` and a
Markdown table on stdout; the last stdout line is one JSON object.

    OMP_NUM_THREADS=1 .venv/bin/python bench/motion_study.py --out runs/motion/study \\
        [--budget 30 --steps 300 --promote 3 --promote-steps 1200 --workers 1]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from hrc_planner.tuning import TuneConfig, tune
from hrc_planner.tuning.objectives import make_objective

OPTIMIZERS = ("cso", "tpe", "random")


def _read_journal(path: Path) -> dict[int, dict]:
    out = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            rec = json.loads(line)
            if "index" in rec:
                out[int(rec["index"])] = rec
    return out


def promote(opt: str, params: list[dict], values: list[float], k: int, steps: int, seed: int, out: Path, data_root) -> list[dict]:
    """Train the k best configurations again for `steps` steps (resumable journal)."""
    objective = make_objective("astgcn-wide", data_root=data_root, max_steps=steps)
    path = out / f"{opt}_promoted.jsonl"
    done = _read_journal(path)
    order = [int(i) for i in np.argsort(values)[:k] if math.isfinite(values[i])]
    rows = []
    for rank, i in enumerate(order):
        # records without "trained_steps" come from before the objective honoured max_steps
        # (they trained 300 steps, not `steps`): trained again
        if rank in done and done[rank]["source_index"] == i and done[rank].get("trained_steps") == steps:
            rows.append(done[rank])
            continue
        t0 = time.process_time()
        v = objective(params[i], seed=seed)
        rec = {"index": rank, "source_index": i, "params": params[i], "low_fidelity": values[i], "value": v, "steps": steps, "trained_steps": steps, "cpu_s": round(time.process_time() - t0, 1)}
        with open(path, "a") as f:
            f.write(json.dumps(rec) + "\n")
        rows.append(rec)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/motion/study"))
    ap.add_argument("--budget", type=int, default=30)
    ap.add_argument("--steps", type=int, default=300, help="training steps per evaluation (the low fidelity)")
    ap.add_argument("--population", type=int, default=6, help="CSO and random-search batch; TPE stays sequential")
    ap.add_argument("--promote", type=int, default=3)
    ap.add_argument("--promote-steps", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, help=">1: a process pool")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--optimizers", nargs="*", default=list(OPTIMIZERS))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"objective": "astgcn-wide", "budget": args.budget, "steps": args.steps, "seed": args.seed,
               "promote": args.promote, "promote_steps": args.promote_steps, "optimizers": {}}  # fmt: skip
    for opt in args.optimizers:
        pop = None if opt == "tpe" else args.population
        cfg = TuneConfig(
            objective="astgcn-wide", optimizer=opt, budget=args.budget, seed=args.seed, population=pop,
            executor="process" if args.workers > 1 else "sequential", workers=args.workers,
            journal=str(args.out / f"{opt}.jsonl"), data_root=args.data_root, max_steps=args.steps, progress=False,
        )  # fmt: skip
        t0 = time.time()
        res = tune(cfg)
        print(f"[study] {opt}: best {res.best_value:.2f} after {res.evaluations} ({res.resumed} from the journal) in {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
        promoted = promote(opt, res.params, res.values, args.promote, args.promote_steps, args.seed, args.out, args.data_root) if args.promote else []
        best = min(promoted, key=lambda r: r["value"]) if promoted else {"params": res.best_params, "value": res.best_value}
        summary["optimizers"][opt] = {
            "values": res.values, "best_so_far": res.best_so_far().tolist(), "params": res.params,
            "best_low_fidelity": res.best_value, "best_low_fidelity_params": res.best_params,
            "promoted": promoted, "best": best,
        }  # fmt: skip
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        for opt, r in summary["optimizers"].items():
            ax.plot(np.arange(1, len(r["best_so_far"]) + 1), r["best_so_far"], label=opt)
        ax.set_xlabel("evaluations")
        ax.set_ylabel(f"best validation MPJPE ({args.steps} steps)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "best_vs_evaluations.png", dpi=120)
    except ImportError:
        pass
    marks = [k for k in (5, 10, 20, 30, 50) if k <= args.budget]
    print("| optimiser | " + " | ".join(f"best after {k}" for k in marks) + f" | promoted best ({args.promote_steps} steps) | parameters |")
    print("|---|" + "---|" * (len(marks) + 2))
    for opt, r in summary["optimizers"].items():
        cells = [f"{r['best_so_far'][k - 1]:.2f}" if k <= len(r["best_so_far"]) else "-" for k in marks]
        print(f"| {opt} | " + " | ".join(cells) + f" | {r['best']['value']:.2f} | {json.dumps(r['best']['params'])} |")
    print(json.dumps({opt: {"best": r["best"]["value"], "params": r["best"]["params"]} for opt, r in summary["optimizers"].items()}))


if __name__ == "__main__":
    main()
