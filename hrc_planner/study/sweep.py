"""Seeded sweeps of closed-loop runs: policies x seeds x scenario variations.

A sweep is a grid of `RunSpec`s. Each run builds its scenario (the scenario file, the sweep's
`scenario_text`, the variation's values, the seed, the policy), simulates it without a viewer
and returns one record: the spec and the run's `RunMetrics`. Runs execute in a local process
pool or on Ray (the executors of `hrc_planner.tuning.executors`); the parent writes each
record as it arrives to `<out>/runs/<run_id>.json` (atomically) and refreshes
`<out>/results.csv`, so a sweep that is interrupted and started again runs only the missing
runs. `Summarise` gives the per-policy means the `sweep --json` line reports.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import os
import re
import time
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence

import numpy as np
import yaml

# The per-policy means of `hrc-planner sweep --json`, and the run metric each comes from.
SUMMARY_METRICS: dict[str, str] = {
    "throughput_per_min": "throughput_per_min",
    "cycle_time_s": "mushroom_cycle_time_s",
    "interaction_delay_s": "interaction_delay_s",
    "damage_rate": "damage_rate",
    "drop_rate": "drop_rate",
    "min_separation_m": "min_separation_m",
    "safety_stops": "safety_stops",
}
# Metrics that depend on the machine's speed, not on the run's outcome.
TIMING_METRICS = ("replan_ms_p50", "replan_ms_p99", "replan_ms_total", "task_ms_total", "real_time_factor", "wall_s")


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        policy: one of hrc_planner.sim.scenario.POLICIES.
        seed: seed of the mushrooms, the operator and the noise.
        duration: simulated seconds.
        vary: (dotted scenario key, value) pairs of the variation, e.g. (("operator.speed", 1.2),).
        scenario_file, scenario_name, scenario_text: the base scenario.
    """

    policy: str
    seed: int
    duration: float
    vary: tuple = ()
    scenario_file: str = ""
    scenario_name: Optional[str] = None
    scenario_text: str = "{}"

    @property
    def run_id(self) -> str:
        parts = [self.policy, f"s{self.seed}"] + [f"{k}={_Fmt(v)}" for k, v in self.vary]
        return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "-".join(parts))

    @property
    def variation(self) -> str:
        """"key=value,..." of the variation ("" for none)."""
        return VariationLabel(self.vary)

    def Overlay(self) -> str:
        """The YAML layered over the scenario: the sweep's text, then the variation."""
        base = yaml.safe_load(self.scenario_text) or {}
        if not isinstance(base, dict):
            raise ValueError(f"scenario_text must be a YAML mapping, got {self.scenario_text!r}")
        for key, value in self.vary:
            node = base
            *path, leaf = key.split(".")
            for p in path:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ValueError(f"--vary {key}: {p} is not a block of the scenario")
            node[leaf] = value
        return yaml.safe_dump(base, default_flow_style=True)

    def Scenario(self):
        from hrc_planner.sim.scenario import ApplyPolicy, LoadScenario, SeedScenario

        sc = LoadScenario(
            filename=self.scenario_file or None, scenario_name=self.scenario_name, scenario_text=self.Overlay()
        )  # fmt: skip
        return ApplyPolicy(SeedScenario(sc, self.seed), self.policy)


def _Fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def VariationLabel(vary) -> str:
    """"key=value,..." of (key, value) pairs, as in a spec or a stored record ("" for none)."""
    return ",".join(f"{k}={_Fmt(v)}" for k, v in vary)


def ParseVary(items: Sequence[str]) -> list[tuple[str, list]]:
    """["operator.speed=0.8,1.2", ...] -> [("operator.speed", [0.8, 1.2]), ...] (YAML values)."""
    out = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ValueError(f"--vary expects KEY=V1,V2,..., got {item!r}")
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", key):
            raise ValueError(f"--vary: {key!r} is not a dotted scenario key")
        out.append((key, [yaml.safe_load(v.strip()) for v in values.split(",")]))
    return out


def MakeGrid(
    policies: Sequence[str],
    seeds: Iterable[int],
    duration: float,
    vary: Sequence[tuple[str, list]] = (),
    *,
    scenario_file: str = "",
    scenario_name: Optional[str] = None,
    scenario_text: str = "{}",
) -> list[RunSpec]:
    """Every combination of policy, variation and seed, in that order."""
    from hrc_planner.sim.scenario import POLICIES

    bad = [p for p in policies if p not in POLICIES]
    if bad or not policies:
        raise ValueError(f"unknown policies {bad}; choose from {list(POLICIES)}")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be > 0, got {duration}")
    seeds = list(seeds)
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    keys = [k for k, _ in vary]
    combos = list(itertools.product(*[vals for _, vals in vary])) if vary else [()]
    return [
        RunSpec(p, int(s), float(duration), tuple(zip(keys, combo)), str(scenario_file), scenario_name, scenario_text)
        for p in policies for combo in combos for s in seeds
    ]  # fmt: skip


def RunOne(spec: RunSpec) -> tuple[dict, float]:
    """Simulates one run: (record, wall seconds)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.perf_counter()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    from hrc_planner.sim.run import Simulate

    metrics = Simulate(spec.Scenario(), duration=spec.duration, progress=False)
    record = {
        "run_id": spec.run_id,
        "spec": dataclasses.asdict(spec),
        "metrics": dataclasses.asdict(metrics),
    }
    return record, time.perf_counter() - t0


def _Worker(fn, params, seed):
    return fn(params)


class SweepStore:
    """The sweep's folder: `runs/<run_id>.json` per finished run, `results.csv`, `sweep.json`."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.runs_dir = self.out / "runs"

    def Done(self) -> set[str]:
        if not self.runs_dir.is_dir():
            return set()
        return {p.stem for p in self.runs_dir.glob("*.json")}

    def Write(self, record: dict) -> Path:
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        path = self.runs_dir / f"{record['run_id']}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, indent=1))
        os.replace(tmp, path)  # a killed sweep leaves no half-written run
        return path

    def Records(self) -> list[dict]:
        if not self.runs_dir.is_dir():
            return []
        out = []
        for p in sorted(self.runs_dir.glob("*.json")):
            try:
                out.append(json.loads(p.read_text()))
            except json.JSONDecodeError as e:
                raise ValueError(f"{p}: not a run record ({e})") from None
        return out

    def WriteCsv(self, records: Optional[list[dict]] = None) -> Path:
        """One row per run: its spec and every scalar metric."""
        records = self.Records() if records is None else records
        rows = [FlatRecord(r) for r in records]
        columns: list[str] = []
        for row in rows:
            columns += [c for c in row if c not in columns]
        path = self.out / "results.csv"
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, path)
        return path


def FlatRecord(record: dict) -> dict:
    spec = record["spec"]
    row = {"run_id": record["run_id"], "policy": spec["policy"], "seed": spec["seed"], "duration": spec["duration"],
           "variation": VariationLabel(spec.get("vary", ()))}  # fmt: skip
    for k, v in record["metrics"].items():
        if isinstance(v, (int, float, str, bool)) or v is None:
            row[k] = v
    return row


def RunSweep(
    specs: Sequence[RunSpec],
    out: str | Path,
    *,
    executor: str = "process",
    workers: int = 2,
    ray_address: Optional[str] = None,
    progress: bool = True,
    on_record: Optional[Callable[[dict], None]] = None,
) -> list[dict]:
    """Runs the specs not yet in `out` and returns every record of the grid.

    Args:
        executor: "process" (local pool), "ray" or "sequential".
        workers: parallel runs (local pool size, or CPUs of a local Ray instance).
        ray_address: a Ray cluster to join (with executor "ray").
        on_record: called with each new record after it is written.
    """
    from tqdm import tqdm

    from hrc_planner.tuning.executors import make_executor

    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise ValueError("the sweep's grid has duplicate runs")
    store = SweepStore(out)
    store.out.mkdir(parents=True, exist_ok=True)
    (store.out / "sweep.json").write_text(json.dumps({"runs": [dataclasses.asdict(s) for s in specs]}, indent=1))
    done = store.Done()
    for s in specs:  # a folder resumes the same sweep only
        if s.run_id in done:
            stored = json.loads((store.runs_dir / f"{s.run_id}.json").read_text())["spec"]
            if stored != json.loads(json.dumps(dataclasses.asdict(s))):
                raise ValueError(
                    f"{store.runs_dir / (s.run_id + '.json')} was run with a different spec "
                    f"({stored}); use another --out folder"
                )
    todo = [s for s in specs if s.run_id not in done]
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", disable=not progress)
    if todo:
        tasks = [(RunOne, s, s.seed) for s in todo]
        with make_executor(executor, workers=workers, address=ray_address, worker=_Worker) as ex:
            for _, (record, _seconds) in ex.run(tasks):
                store.Write(record)
                store.WriteCsv()
                if on_record is not None:
                    on_record(record)
                bar.update(1)
    bar.close()
    store.WriteCsv()
    wanted = set(ids)
    return [r for r in store.Records() if r["run_id"] in wanted]


def _Mean(values) -> Optional[float]:
    v = [float(x) for x in values if x is not None and np.isfinite(float(x))]
    return float(np.mean(v)) if v else None


def Summarise(records: Sequence[dict]) -> dict:
    """`{"runs": N, "policies": {policy: {metric: mean over runs}}}` (None where no run has
    the metric), plus `"variations"` keyed "policy|key=value,..." when the grid varies."""
    groups: dict[str, list[dict]] = {}
    by_variation: dict[str, list[dict]] = {}
    for r in records:
        spec = r["spec"]
        groups.setdefault(spec["policy"], []).append(r["metrics"])
        variation = VariationLabel(spec.get("vary", ()))
        if variation:
            by_variation.setdefault(f"{spec['policy']}|{variation}", []).append(r["metrics"])

    def means(ms):
        return {key: _Mean(m.get(src) for m in ms) for key, src in SUMMARY_METRICS.items()}

    out = {"runs": len(records), "policies": {p: means(ms) for p, ms in groups.items()}}
    if by_variation:
        out["variations"] = {k: means(ms) for k, ms in by_variation.items()}
    return out
