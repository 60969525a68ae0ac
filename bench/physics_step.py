"""The control package's physics trials at several plant time steps, against the 2 ms reference.

    .venv/bin/python bench/physics_step.py [--steps 0.002,0.003,0.004] [--mushrooms 6]

For each time step: the squeeze (steady squeeze force of a closed gripper on an attached
stipe, per commanded force), the squeeze-pull-carry trials (`RunTrial` on seeded mushrooms:
breakaway, drop, damage, peak force and pressure) and the trade-off sweep's figures (drop and
damage rates over grip-force limits, `SweepGripLimit`). Each figure is compared with the first
(smallest) step: `max_rel_diff` is the largest relative difference of any continuous figure,
`outcome_changes` the trials whose detached / dropped / damaged outcome differs. A larger step
is necessary, not sufficient, for the closed loop: its figures must also hold in the closed
loop's own damage and force figures.

Measured (4 mushrooms, this machine): 3 and 4 ms give the 2 ms figures within 0.3 % and 0.6 %
with the same outcomes; 5, 6 and 8 ms change the pressures by 7-10 % and the trade-off's damage
rates by 0.5-1.0. The trials squeeze at the gripper's force limit, where its finger PD saturates;
in the closed loop the squeeze is below the limit and the explicit finger PD runs at the plant
step (stable for kp h^2 / m < 1 and kd h / m < 1: 0.4 and 0.6 at 2 ms, 1.6 and 1.2 at 4 ms), so
the closed loop stays at 2 ms: 60 s of `default`, seed 0, at 4 ms put 24-34 N on the gripped
mushrooms (18-21 N at 2 ms) and damaged 5 of 14 (none at 2 ms); at 3 ms the robot picked none.

Prints a table and ends with one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import time

import numpy as np

from hrc_planner.control.trials import RunSqueeze, SampleTrialMushrooms, SweepGripLimit, TrialConfig

SQUEEZE_COMMANDS_N = (8.0, 15.0, 25.0)
SWEEP_LIMITS_N = (6.0, 12.0, 20.0, 30.0)


def Figures(step: float, specs) -> dict:
    t0 = time.perf_counter()
    base = TrialConfig(time_step=step, check_period=max(0.01, step))
    squeeze = []
    for command in SQUEEZE_COMMANDS_N:
        _, force = RunSqueeze(dc.replace(base, grip_force_n=command), specs[0], duration=0.45)
        squeeze.append(float(np.mean(force[-10:])))
    # The default trials (squeeze at the gripper's limit) are the sweep's point at that limit.
    limits = sorted(set(SWEEP_LIMITS_N) | {base.grip_force_limit_n})
    points = SweepGripLimit(limits, [base.pad_modulus_pa], specs, base)
    trials = points[limits.index(base.grip_force_limit_n)].results
    return {
        "time_step": step,
        "squeeze_n": squeeze,
        "trial_peak_force_n": [r.peak_force_n for r in trials],
        "trial_peak_pressure_pa": [r.peak_pressure_pa for r in trials],
        "trial_squeeze_n": [r.squeeze_force_n for r in trials],
        "outcomes": [(r.detached, r.dropped, r.damaged) for r in trials],
        "sweep_drop_rate": [p.drop_rate for p in points],
        "sweep_damage_rate": [p.damage_rate for p in points],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def Compare(ref: dict, other: dict) -> dict:
    rel = {}
    for key in ("squeeze_n", "trial_peak_force_n", "trial_peak_pressure_pa", "trial_squeeze_n"):
        a, b = np.asarray(ref[key], float), np.asarray(other[key], float)
        rel[key] = float(np.max(np.abs(b - a) / np.maximum(np.abs(a), 1e-9)))
    rates = max(
        float(np.max(np.abs(np.subtract(other[k], ref[k])))) for k in ("sweep_drop_rate", "sweep_damage_rate")
    )
    changes = sum(x != y for x, y in zip(ref["outcomes"], other["outcomes"]))
    return {"rel_diff": rel, "max_rel_diff": max(rel.values()), "sweep_rate_diff": rates, "outcome_changes": changes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", default="0.002,0.003,0.004")
    ap.add_argument("--mushrooms", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    steps = sorted(float(s) for s in args.steps.split(","))
    specs = SampleTrialMushrooms(args.mushrooms, seed=args.seed)
    runs = [Figures(step, specs) for step in steps]
    rows = []
    print(f"{'step [ms]':>9} {'squeeze [N]':>24} {'max rel diff':>12} {'sweep rate diff':>15} {'outcomes changed':>16} {'wall [s]':>8}")
    for run in runs:
        cmp = Compare(runs[0], run)
        rows.append({"time_step": run["time_step"], **cmp, "wall_s": run["wall_s"]})
        print(f"{1e3 * run['time_step']:9.1f} {str(np.round(run['squeeze_n'], 2)):>24} {cmp['max_rel_diff']:12.3f} "
              f"{cmp['sweep_rate_diff']:15.3f} {cmp['outcome_changes']:16d} {run['wall_s']:8.1f}")  # fmt: skip
    print(json.dumps({"reference_step": steps[0], "mushrooms": args.mushrooms, "steps": rows, "runs": runs}))


if __name__ == "__main__":
    main()
