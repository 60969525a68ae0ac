"""Seeded sweeps of closed-loop runs: policies x seeds x scenario variations.

A sweep is a grid of `RunSpec`s. Each run builds its scenario (the scenario file, the sweep's
`scenario_text`, the variation's values, the seed, the policy), simulates it without a viewer
and returns one record: the spec and the run's `RunMetrics`. Runs execute in a local process
pool or on Ray (the executors of `hrc_planner.tuning.executors`); the parent writes each
record as it arrives to `<out>/runs/<run_id>.json` (atomically) and refreshes
`<out>/results.csv`, so a sweep that is interrupted and started again runs only the missing
runs. `Summarise` gives the per-policy means the `sweep --json` line reports.

A sweep folder is bound to what makes its runs comparable (`SweepBinding`: the scenario file
and name, a hash of the file's text, the sweep's scenario_text and the duration). `<out>/sweep.json`
records that binding and the union of every grid run into the folder: a rerun with more seeds,
policies or variations extends the folder, while one that changes the binding is refused before
anything is written.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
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

from hrc_planner.errors import FileFormatError, InputError, JsonText, WriteJsonAtomic

# The per-policy means of `hrc-planner sweep --json`, and the run metric each comes from.
SUMMARY_METRICS: dict[str, str] = {
    "throughput_per_min": "throughput_per_min",
    "cycle_time_s": "mushroom_cycle_time_s",
    "interaction_delay_s": "interaction_delay_s",
    "damage_rate": "damage_rate",
    "drop_rate": "drop_rate",
    "min_separation_m": "min_separation_m",
    "safety_stops": "safety_stops",
    # The shared shelf's conflict measures (null in runs that do not record them).
    "conflicts": "conflicts",
    "robot_retreats": "robot_retreats",
    "operator_hesitation_s": "operator_hesitation_s",
    # Co-picking (0 in runs of the other modes).
    "co_picks": "co_picks",
    "operator_partner_wait_s": "operator_partner_wait_s",
}
# Metrics that depend on the machine's speed, not on the run's outcome.
TIMING_METRICS = ("replan_ms_p50", "replan_ms_p99", "replan_cpu_ms_p50", "replan_cpu_ms_p99", "replan_ms_total",
                  "task_ms_total", "real_time_factor", "wall_s")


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
        tmp.write_text(JsonText(record, indent=1))  # strict JSON: undefined metrics are null
        os.replace(tmp, path)  # a killed sweep leaves no half-written run
        return path

    def Read(self, path: Path) -> dict:
        """One run record, checked.

        Raises:
            FileFormatError naming the file when it is not a run record (e.g. truncated).
        """
        try:
            record = json.loads(Path(path).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise FileFormatError(f"{path}: not a run record ({e}); delete it to run it again") from None
        spec = record.get("spec") if isinstance(record, dict) else None
        if not (isinstance(spec, dict) and isinstance(record.get("metrics"), dict) and "run_id" in record
                and all(k in spec for k in ("policy", "seed", "duration"))):  # fmt: skip
            raise FileFormatError(f"{path}: not a run record (needs run_id, spec and metrics); delete it to run it again")
        return record

    def Records(self) -> list[dict]:
        if not self.runs_dir.is_dir():
            return []
        return [self.Read(p) for p in sorted(self.runs_dir.glob("*.json"))]

    def Manifest(self) -> Optional[dict]:
        """The parsed `sweep.json`, or None when there is none."""
        path = self.out / "sweep.json"
        if not path.exists():
            return None
        try:
            manifest = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise FileFormatError(f"{path}: not a sweep manifest ({e})") from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("runs", []), list):
            raise FileFormatError(f"{path}: not a sweep manifest")
        return manifest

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


# The flag that sets each part of a sweep's binding, for the messages.
_BINDING_FLAGS = {
    "scenario_file": "--scenario", "scenario_name": "--scenario-name", "scenario_sha256": "scenario file text",
    "scenario_text": "--scenario-text", "duration": "--duration",
}  # fmt: skip


def SweepBinding(spec: RunSpec) -> dict:
    """What makes the runs of a sweep folder comparable: the scenario file (and a hash of its
    text), the scenario's name, the sweep's scenario_text and the simulated duration."""
    from hrc_planner.paths import SYSTEMS_DIR

    path = Path(spec.scenario_file) if spec.scenario_file else SYSTEMS_DIR / "shiitake_bench.yaml"
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as e:
        raise InputError(f"--scenario {path}: cannot read it ({e.strerror or e})") from None
    return {
        "scenario_file": spec.scenario_file, "scenario_name": spec.scenario_name,
        "scenario_sha256": digest, "scenario_text": spec.scenario_text, "duration": spec.duration,
    }  # fmt: skip


def _StoredBinding(store: SweepStore, manifest: Optional[dict]) -> dict:
    """The binding of the sweep already in the folder ({} for an empty folder); for a folder
    written before sweep.json held one, the fields its run records give."""
    if manifest is not None and isinstance(manifest.get("binding"), dict):
        return manifest["binding"]
    for p in sorted(store.runs_dir.glob("*.json")) if store.runs_dir.is_dir() else []:
        spec = store.Read(p)["spec"]
        return {k: spec.get(k) for k in ("scenario_file", "scenario_name", "scenario_text", "duration")}
    return {}


def CheckBinding(store: SweepStore, specs: Sequence[RunSpec]) -> tuple[dict, Optional[dict]]:
    """(the grid's binding, the folder's manifest); raises InputError, before anything is
    written, when the folder holds a sweep with another binding or a run of the same id with
    another spec."""
    bindings = {json.dumps(SweepBinding(s), sort_keys=True) for s in specs}
    if len(bindings) != 1:
        raise ValueError("a sweep's runs must share the scenario and the duration")
    binding = json.loads(bindings.pop())
    manifest = store.Manifest()
    stored = _StoredBinding(store, manifest)
    for key, old in stored.items():
        if key in binding and binding[key] != old:
            new = binding[key]
            raise InputError(
                f"{store.out}: its runs were made with a different spec ({_BINDING_FLAGS.get(key, key)}: "
                f"{old!r}, not {new!r}); use another --out folder"
            )
    stored_specs = {r["run_id"]: r["spec"] for r in store.Records()}  # every run file checked
    for s in specs:
        if s.run_id in stored_specs:
            stored_spec = stored_specs[s.run_id]
            if stored_spec != json.loads(json.dumps(dataclasses.asdict(s))):
                path = store.runs_dir / f"{s.run_id}.json"
                raise InputError(f"{path} was run with a different spec ({stored_spec}); use another --out folder")
    return binding, manifest


def _Manifest(binding: dict, manifest: Optional[dict], specs: Sequence[RunSpec]) -> dict:
    """sweep.json: the binding and the union of the runs of every grid run into the folder."""
    runs = {}
    for r in (manifest or {}).get("runs", []):
        if isinstance(r, dict) and "policy" in r and "seed" in r:
            runs[RunSpec(**{k: (tuple(tuple(kv) for kv in v) if k == "vary" else v) for k, v in r.items()
                            if k in RunSpec.__dataclass_fields__}).run_id] = r  # fmt: skip
    for s in specs:
        runs[s.run_id] = json.loads(json.dumps(dataclasses.asdict(s)))
    rows = list(runs.values())
    return {
        "binding": binding,
        "policies": sorted({r["policy"] for r in rows}),
        "seeds": sorted({r["seed"] for r in rows}),
        "variations": sorted({VariationLabel(r.get("vary", ())) for r in rows}),
        "runs": rows,
    }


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

    The folder may hold runs of an earlier grid with the same binding (`SweepBinding`); they
    are kept, and sweep.json records the union. A folder bound otherwise is refused
    (InputError) before anything is written.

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
    binding, manifest = CheckBinding(store, specs)  # refuses before anything is written
    store.out.mkdir(parents=True, exist_ok=True)
    WriteJsonAtomic(store.out / "sweep.json", _Manifest(binding, manifest, specs), indent=1)
    done = store.Done()
    todo = [s for s in specs if s.run_id not in done]
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", disable=not progress)
    if todo:
        tasks = [(RunOne, s, s.seed) for s in todo]
        # Each run in a process of its own: the path planner's random stream is per process.
        with make_executor(executor, workers=workers, address=ray_address, worker=_Worker, fresh_process=True) as ex:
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
