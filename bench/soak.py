"""A soak: many seeded runs in long-lived workers, checked for crashes, contacts, incomplete
metrics and memory growth.

    OMP_NUM_THREADS=1 .venv/bin/python bench/soak.py --out runs/soak

reproduces the whole soak (the defaults: a smaller grid of 10 physics runs and 40 scenes on a
local Ray instance, then 200 closed-loop physics runs of 10 s and 800 scenes of
`bench/planner.py`'s kinematic loop on a process pool of `--workers 1`); `--physics N --kinematic N --workers W
--backend pool|ray --duration S --seed-start S --ray-physics N --ray-kinematic N` change it.

Physics run i simulates scenario x policy number i of `PHYSICS_GRID` (cycled: `default` with
every policy, `co_picking` and `handover` with each policy that moves the robot,
`learned_grasps` with two) for `--duration` s, seed `--seed-start + i`, through the sweep's
`RunOne` (`hrc_planner.study.sweep`). Kinematic run j is scene `--seed-start + j` of
`bench/planner.py` (`RunScene`; even scenes co-picking, odd ones independent), drawn from its
own generator seeded with the scene number. The two kinds are interleaved, so a soak stopped
early has both.

Every run's result is one file, `<out>/runs/<run_id>.json`, written atomically: its spec, its
metrics, the worker that ran it (id, pid, its run count and RSS after the run) and, for a run
that failed, `"ok": false` and the traceback. Run the same command again and only the missing
runs run (`--retry-failed` runs the failed ones again); a run id whose stored spec differs is
refused, and so is a second soak in a folder one is running in (`--summary-only` prints the
summary of the runs recorded so far and runs nothing). A worker that dies mid-run (a segfault)
leaves its run's spec in `<out>/running/`; the run is recorded as failed and fresh workers take
the rest. A worker whose RSS after a run exceeds `--max-rss-mib` (6000) is replaced too, to
spare the machine; its records keep the growth. A run still going after `--run-timeout-s`
(1800) is stopped (SIGALRM in the worker) and recorded as failed.

The checks per run: crash (an exception, or the worker died), robot-operator contacts (the
physics run's `robot_operator_contacts`; a kinematic scene counts 1 when its true separation
reached 0), and complete metrics (none of `REQUIRED` None or NaN, `complete` true). The
summary, printed as the last stdout line and written to `<out>/summary.json`, is one JSON
object: `runs`, `crashes`, `robot_operator_contacts`, `incomplete_metrics`, `rss_growth` (the
longest-lived worker's RSS growth between its runs 100 and 1,000, relative; with fewer runs
between its 10 % and 100 % points, as `rss_growth_basis` says) and `wall_s` (the parts' wall
time, summed), plus counts per kind and backend, the worker's RSS at each tenth of its runs,
the mean RSS step of a run of each kind, and the names of the failed, incomplete and contact
runs.

Workers are long-lived (that is what the RSS check is for), so, unlike a sweep's runs, a run's
collision-free paths depend on the runs before it in its worker (OMPL is seeded once per
process): a soak's figures are not reproducible run by run, its checks are.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib.util
import json
import math
import os
import sys
import time
import traceback
import uuid
from pathlib import Path
from typing import Optional, Sequence

# Scenario x policy of the physics runs, cycled.
PHYSICS_GRID = (
    [("default", p) for p in ("manual", "reactive", "constant_velocity", "astgcn", "oracle")]
    + [(s, p) for s in ("co_picking", "handover") for p in ("reactive", "constant_velocity", "astgcn", "oracle")]
    + [("learned_grasps", p) for p in ("reactive", "astgcn")]
)  # fmt: skip
# Metrics that every run of a kind must give (not None, not NaN).
REQUIRED = {
    "physics": ("duration_s", "picked_robot", "picked_operator", "dropped", "min_separation_m",
                "robot_operator_contacts", "peak_force_n", "throughput_per_min", "safety_stops",
                "robot_static_contacts", "margin_violations", "protective_stops", "real_time_factor", "complete"),
    "kinematic": ("success", "min_separation_m", "robot_operator_contacts", "static_contacts", "protective_stops",
                  "ticks", "replan_ms_p50", "complete"),
}  # fmt: skip
# Physics runs with the planner on also give its solve times.
REQUIRED_WITH_PLANNER = ("replan_ms_p50", "replan_ms_p99")


@dataclasses.dataclass(frozen=True)
class SoakSpec:
    """One run of the soak.

    Attributes:
        kind: "physics" (a closed loop of `scenario` with `policy`, `duration` s) or
            "kinematic" (scene `seed` of bench/planner.py).
        index: its number among the runs of its kind and grid.
        seed: the run's seed (the scene number for a kinematic run).
        grid: "main", or "ray" for the smaller grid run on Ray.
    """

    kind: str
    index: int
    seed: int
    scenario: str = "default"
    policy: str = ""
    duration: float = 0.0
    grid: str = "main"

    @property
    def run_id(self) -> str:
        prefix = "" if self.grid == "main" else f"{self.grid}-"
        if self.kind == "physics":
            return f"{prefix}phys-{self.index:04d}-{self.scenario}-{self.policy}-s{self.seed}"
        return f"{prefix}kin-{self.index:04d}-s{self.seed}"


def MakeSpecs(physics: int, kinematic: int, *, duration: float = 10.0, seed_start: int = 0, grid: str = "main"):
    """`physics` physics runs and `kinematic` kinematic scenes, interleaved evenly."""
    runs = []
    for i in range(physics):
        scenario, policy = PHYSICS_GRID[i % len(PHYSICS_GRID)]
        spec = SoakSpec("physics", i, seed_start + i, scenario, policy, float(duration), grid)
        runs.append(((i + 0.5) / physics, 0, spec))
    for j in range(kinematic):
        runs.append(((j + 0.5) / kinematic, 1, SoakSpec("kinematic", j, seed_start + j, grid=grid)))
    return [spec for _, _, spec in sorted(runs, key=lambda r: r[:2])]


# ---------------------------------------------------------------------------------------------
# In the worker


def _WorkerState():
    """This process's worker state (its id, run count, the kinematic bench once built), kept in
    sys.modules: the worker function may arrive by value (Ray) or by reference (the pool)."""
    import types

    state = sys.modules.get("_hrc_soak_worker")
    if state is None:
        state = types.ModuleType("_hrc_soak_worker")
        state.id = f"{os.uname().nodename}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        state.runs = 0
        state.bench = None
        state.planner = None
        sys.modules["_hrc_soak_worker"] = state
    return state


def RssBytes() -> int:
    """This process's resident set size (psutil, else /proc/self/status)."""
    try:
        import psutil

        return int(psutil.Process().memory_info().rss)
    except ImportError:  # pragma: no cover - psutil comes with the test extras
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
        return 0


def _BenchPlanner(state):
    """bench/planner.py, loaded from its file (bench/ is no package)."""
    if state.planner is None:
        from hrc_planner.paths import REPO_DIR

        spec = importlib.util.spec_from_file_location("_hrc_bench_planner", Path(REPO_DIR) / "bench" / "planner.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # its dataclasses look their module up there
        spec.loader.exec_module(module)
        state.planner = module
    return state.planner


def _RunPhysics(spec: SoakSpec) -> dict:
    from hrc_planner.study.sweep import RunOne, RunSpec

    record, _ = RunOne(RunSpec(spec.policy, spec.seed, spec.duration, scenario_name=spec.scenario))
    return record["metrics"]


def _RunKinematic(spec: SoakSpec, state) -> dict:
    import numpy as np

    planner = _BenchPlanner(state)
    if state.bench is None:
        state.bench = planner.MakeBench()
    r = planner.RunScene(state.bench, spec.seed, np.random.default_rng(spec.seed))
    replan = r["replan_ms"]
    return {
        "mode": r["mode"], "success": bool(r["success"]), "contact_free": bool(r["contact_free"]),
        "min_separation_m": float(r["min_sep"]), "robot_operator_contacts": int(not r["contact_free"]),
        "meeting_time_error_s": r["meet_err"], "static_contacts": int(r["static_contacts"]),
        "protective_stops": int(r["protective_stops"]), "ticks": len(r["tick_ms"]),
        "replan_ms_p50": float(np.percentile(replan, 50)) if replan else None,
        "replan_ms_p99": float(np.percentile(replan, 99)) if replan else None,
        "path_queries": len(r["path_ms"]), "complete": True,  # a scene that returns ran to its end
    }  # fmt: skip


ALARM_REPEAT_S = 0.05  # SIGALRM's period once a run is past its timeout [s]


def _RunTimedOut(signum, frame):
    raise TimeoutError("the run exceeded its --run-timeout-s")


def _Worker(fn, params: dict, seed: int):
    """Runs one soak run (`params`: a SoakSpec's fields, `running`, the folder for the marker
    of the run in progress, and `timeout_s`, after which the run is stopped by SIGALRM, or None);
    never raises for the run's own errors: the record says."""
    import signal
    import threading

    state = _WorkerState()
    params = dict(params)
    running = Path(params.pop("running"))
    timeout_s = params.pop("timeout_s", None)
    alarm = timeout_s is not None and threading.current_thread() is threading.main_thread()
    spec = SoakSpec(**params)
    marker = running / f"{state.id}.json"
    marker.write_text(json.dumps({"run_id": spec.run_id, "spec": dataclasses.asdict(spec)}))
    t0 = time.perf_counter()
    metrics, error = None, None
    try:
        try:
            if alarm:
                # Past the timeout SIGALRM comes every 50 ms: one that lands in a callback from
                # C++ (OMPL's termination test, a collision query) is swallowed there, the next
                # one in Python ends the run.
                signal.signal(signal.SIGALRM, _RunTimedOut)
                signal.setitimer(signal.ITIMER_REAL, max(float(timeout_s), 1e-3), ALARM_REPEAT_S)
            if spec.kind == "physics":
                metrics = _RunPhysics(spec)
            elif spec.kind == "kinematic":
                metrics = _RunKinematic(spec, state)
            else:
                raise ValueError(f"unknown run kind {spec.kind!r}")
        finally:
            if alarm:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
    except Exception:  # the run's own error, or the timeout (also one pending as the timer stopped)
        error = traceback.format_exc()
    wall = time.perf_counter() - t0
    # Every kind of run ends as `Simulate` ends a physics run: collected, the freed C heap handed
    # back, so that the RSS after a run is what the worker holds, not what the allocator kept.
    gc.collect()
    from hrc_planner.sim.station import TrimHeap

    TrimHeap()
    state.runs += 1
    record = {
        "run_id": spec.run_id, "spec": dataclasses.asdict(spec), "ok": error is None, "metrics": metrics,
        "traceback": error, "wall_s": wall, "finished_at": time.time(),
        "worker": {"id": state.id, "pid": os.getpid(), "run": state.runs, "rss_bytes": RssBytes()},
    }  # fmt: skip
    marker.unlink(missing_ok=True)
    return record, wall


# ---------------------------------------------------------------------------------------------
# In the parent


class SoakStore:
    """The soak's folder: runs/<run_id>.json, running/ (markers), parts.jsonl, summary.json."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.runs_dir = self.out / "runs"
        self.running_dir = self.out / "running"

    def Records(self) -> dict[str, dict]:
        out = {}
        if self.runs_dir.is_dir():
            for p in sorted(self.runs_dir.glob("*.json")):
                try:
                    out[p.stem] = json.loads(p.read_text())
                except (json.JSONDecodeError, UnicodeDecodeError) as e:
                    raise SystemExit(f"error: {p}: not a soak record ({e}); delete it to run it again") from None
        return out

    def Write(self, record: dict) -> None:
        from hrc_planner.errors import WriteJsonAtomic

        self.runs_dir.mkdir(parents=True, exist_ok=True)
        WriteJsonAtomic(self.runs_dir / f"{record['run_id']}.json", record, indent=1)

    def Parts(self) -> list[dict]:
        path = self.out / "parts.jsonl"
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def StartPart(self, note: dict) -> int:
        """Appends the part's line to parts.jsonl: its start, `note`, and the checkout's commit
        and changed files (the workers import the working tree)."""
        part = len(self.Parts())
        with (self.out / "parts.jsonl").open("a") as f:
            f.write(json.dumps({"part": part, "started_at": time.time(), **note, **_Checkout()}) + "\n")
        return part


def _Checkout() -> dict:
    """The checkout's commit and the files changed in its working tree (empty where git fails)."""
    import subprocess

    from hrc_planner.paths import REPO_DIR

    def git(*args):
        out = subprocess.run(["git", *args], cwd=REPO_DIR, capture_output=True, text=True, timeout=30)
        return out.stdout if out.returncode == 0 else ""

    try:
        changed = [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines()]
        return {"commit": git("rev-parse", "HEAD").strip(), "changed_files": changed}
    except (OSError, subprocess.SubprocessError):
        return {"commit": "", "changed_files": []}


def _Missing(record: dict) -> list[str]:
    """The required metrics the record lacks (None or NaN), and "complete" when it is false."""
    m = record.get("metrics") or {}
    spec = record["spec"]
    keys = list(REQUIRED[spec["kind"]])
    if spec["kind"] == "physics" and spec["policy"] != "manual":
        keys += REQUIRED_WITH_PLANNER
    bad = []
    for k in keys:
        v = m.get(k)
        if v is None or (isinstance(v, float) and not math.isfinite(v)) or (k == "complete" and v is not True):
            bad.append(k)
    return bad


def _CheckSpecs(store: SoakStore, specs: Sequence[SoakSpec], records: dict) -> None:
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise SystemExit("error: the soak's grid has duplicate runs")
    for s in specs:
        old = records.get(s.run_id)
        if old is not None and old["spec"] != dataclasses.asdict(s):
            raise SystemExit(f"error: {store.runs_dir / (s.run_id + '.json')} was run with a different spec "
                             f"({old['spec']}); use another --out folder")  # fmt: skip


def _RecordDead(store: SoakStore, backend: str, part: int, why: str) -> list[str]:
    """Records the runs whose workers died mid-run (their markers) as failed."""
    dead = []
    for p in sorted(store.running_dir.glob("*.json")) if store.running_dir.is_dir() else []:
        marker = json.loads(p.read_text())
        store.Write({
            "run_id": marker["run_id"], "spec": marker["spec"], "ok": False, "metrics": None,
            "traceback": f"the worker {p.stem} died during the run: {why}", "wall_s": None,
            "finished_at": time.time(), "worker": {"id": p.stem}, "backend": backend, "part": part,
        })  # fmt: skip
        p.unlink()
        dead.append(marker["run_id"])
    return dead


def RunSoak(
    specs: Sequence[SoakSpec],
    out: str | Path,
    *,
    backend: str = "pool",
    workers: int = 1,
    retry_failed: bool = False,
    max_rss_mib: Optional[float] = None,
    run_timeout_s: Optional[float] = None,
    log=None,
) -> int:
    """Runs the specs not yet recorded in `out` on `backend` ("pool", "ray" or "sequential")
    and returns how many ran. Runs are handed to the workers `workers` at a time; when a worker's
    RSS after a run exceeds `max_rss_mib`, the workers are replaced by fresh ones (a guard for
    the machine, not a fix: the records keep the growth). A run still running after
    `run_timeout_s` is stopped and recorded as failed."""
    import fcntl

    from hrc_planner.tuning.executors import make_executor

    store = SoakStore(out)
    store.out.mkdir(parents=True, exist_ok=True)
    lock = (store.out / ".lock").open("w")  # held until this returns (closed with the process)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise SystemExit(f"error: another soak is running in {store.out}") from None
    records = store.Records()
    _CheckSpecs(store, specs, records)
    todo = [s for s in specs if s.run_id not in records or (retry_failed and not records[s.run_id]["ok"])]
    if not todo:
        return 0
    store.running_dir.mkdir(parents=True, exist_ok=True)
    part = store.StartPart({"backend": backend, "workers": workers, "todo": len(todo)})
    for stale in store.running_dir.glob("*.json"):  # a stopped part's runs in progress: they run again
        stale.unlink()
    executor = {"pool": "process", "ray": "ray", "sequential": "sequential"}[backend]
    done, total = 0, len(todo)
    while todo:
        try:
            # Long-lived workers: their memory over many runs is one of the checks.
            with make_executor(executor, workers=workers, worker=_Worker, fresh_process=False) as ex:
                for i in range(0, len(todo), workers):
                    chunk = todo[i : i + workers]
                    extra = {"running": str(store.running_dir), "timeout_s": run_timeout_s}
                    tasks = [(None, {**dataclasses.asdict(s), **extra}, s.seed) for s in chunk]
                    rss_mib = 0.0
                    for _, (record, _seconds) in ex.run(tasks):
                        record.update(backend=backend, part=part)
                        store.Write(record)
                        done += 1
                        w = record["worker"]
                        rss_mib = max(rss_mib, w["rss_bytes"] / 2**20)
                        if log is not None:
                            log(f"[{done}/{total}] {record['run_id']} {'ok' if record['ok'] else 'FAILED'} "
                                f"{record['wall_s']:.1f} s, worker run {w['run']}, rss {w['rss_bytes'] / 2**20:.0f} MiB")  # fmt: skip
                    if max_rss_mib is not None and rss_mib > max_rss_mib:
                        if log is not None:
                            log(
                                f"a worker's RSS is {rss_mib:.0f} MiB (over --max-rss-mib {max_rss_mib:g}): fresh workers"
                            )
                        break
        except Exception as e:  # a worker died (BrokenProcessPool, Ray's worker errors)
            dead = _RecordDead(store, backend, part, f"{type(e).__name__}: {e}")
            if not dead:
                raise
            if log is not None:
                log(f"worker died ({type(e).__name__}); recorded {dead} as failed, restarting the workers")
        records = store.Records()
        todo = [s for s in todo if s.run_id not in records or (retry_failed and records[s.run_id].get("part") != part)]
    lock.close()
    return done


def _LongestWorker(records: Sequence[dict]) -> tuple[Optional[str], dict[int, int]]:
    """(id, {its run count: RSS bytes after that run}) of the worker that ran the most runs."""
    by_worker: dict[str, dict[int, int]] = {}
    for r in records:
        w = r.get("worker") or {}
        if w.get("rss_bytes"):
            by_worker.setdefault(w["id"], {})[int(w["run"])] = int(w["rss_bytes"])
    if not by_worker:
        return None, {}
    return max(by_worker.items(), key=lambda kv: (max(kv[1]), kv[0]))


def _RssStepByKind(records: Sequence[dict]) -> dict[str, Optional[float]]:
    """Per run kind, the mean RSS change over one run of that kind [MiB] (every worker; a
    worker's first run of each kind, its warm-up, left out): where the growth comes from."""
    by_worker: dict[str, dict[int, tuple[str, int]]] = {}
    for r in records:
        w = r.get("worker") or {}
        if w.get("rss_bytes"):
            by_worker.setdefault(w["id"], {})[int(w["run"])] = (r["spec"]["kind"], int(w["rss_bytes"]))
    steps: dict[str, list[float]] = {}
    for runs in by_worker.values():
        seen = set()
        for k in sorted(runs):
            kind, rss = runs[k]
            if kind in seen and k - 1 in runs:
                steps.setdefault(kind, []).append((rss - runs[k - 1][1]) / 2**20)
            seen.add(kind)
    return {kind: round(sum(v) / len(v), 2) if v else None for kind, v in sorted(steps.items())}


def _RssGrowth(records: Sequence[dict]) -> tuple[Optional[float], str]:
    """The RSS growth of the longest-lived worker: between its runs 100 and 1,000, or with
    fewer runs between its 10 % and 100 % points."""
    wid, rss = _LongestWorker(records)
    if not rss:
        return None, "no worker recorded its RSS"
    n = max(rss)
    if n >= 1000:
        a, b = 100, 1000
        note = ""
    else:
        a, b = max(1, math.ceil(0.1 * n)), n
        note = f" (fewer than 1,000 runs in one worker: its 10 % and 100 % points, of {n} runs)"
    if a not in rss or b not in rss or a == b:
        return None, f"worker {wid}: too few runs recorded ({sorted(rss)[:5]}...)"
    mib = {k: f"{v / 2**20:.0f} MiB" for k, v in rss.items()}
    return (rss[b] - rss[a]) / rss[a], f"worker {wid}: RSS after its run {a} ({mib[a]}) and run {b} ({mib[b]}){note}"


def Summarise(store: SoakStore, specs: Sequence[SoakSpec]) -> dict:
    """The soak's summary over the recorded runs of `specs`."""
    records = store.Records()
    recs = [records[s.run_id] for s in specs if s.run_id in records]
    failed = [r for r in recs if not r["ok"]]
    incomplete = {r["run_id"]: _Missing(r) for r in recs if r["ok"] and _Missing(r)}
    contacts = {r["run_id"]: int(r["metrics"]["robot_operator_contacts"] or 0)
                for r in recs if r["ok"] and (r["metrics"].get("robot_operator_contacts") or 0) > 0}  # fmt: skip
    growth, basis = _RssGrowth(recs)
    _, rss = _LongestWorker(recs)
    # The longest-lived worker's RSS after its first run and at each tenth of its runs [MiB].
    n = max(rss, default=1)
    rss_points = {k: round(v / 2**20) for k, v in sorted(rss.items()) if k == 1 or k * 10 // n != (k - 1) * 10 // n}
    parts = store.Parts()
    wall = 0.0
    for p in parts:
        ends = [r["finished_at"] for r in records.values() if r.get("part") == p["part"] and r.get("finished_at")]
        wall += max(ends) - p["started_at"] if ends else 0.0

    def counts(sel):
        rs = [r for r in recs if sel(r)]
        ok = [r for r in rs if r["ok"]]
        seps = [r["metrics"]["min_separation_m"] for r in ok if r["metrics"].get("min_separation_m") is not None]
        return {
            "runs": len(rs), "crashes": len(rs) - len(ok),
            "robot_operator_contacts": sum(int(r["metrics"].get("robot_operator_contacts") or 0) for r in ok),
            "incomplete_metrics": sum(r["run_id"] in incomplete for r in ok),
            "robot_static_contacts": sum(int(r["metrics"].get("robot_static_contacts",
                                                              r["metrics"].get("static_contacts")) or 0) for r in ok),
            "min_separation_m": min(seps) if seps else None,
            "run_wall_s": round(sum(r["wall_s"] or 0.0 for r in rs), 1),
        }  # fmt: skip

    by_kind = {k: counts(lambda r, k=k: r["spec"]["kind"] == k) for k in ("physics", "kinematic")}
    backends = sorted({r.get("backend", "?") for r in recs})
    combos: dict[tuple, int] = {}
    for r in recs:
        if r["spec"]["kind"] == "physics":
            key = (r["spec"]["scenario"], r["spec"]["policy"])
            combos[key] = combos.get(key, 0) + 1
    kin_ok = [r for r in recs if r["ok"] and r["spec"]["kind"] == "kinematic"]
    return {
        "runs": len(recs),
        "crashes": len(failed),
        "robot_operator_contacts": sum(contacts.values()),
        "incomplete_metrics": len(incomplete),
        "rss_growth": growth,
        "wall_s": round(wall, 1),
        "planned": len(specs),
        "rss_growth_basis": basis,
        "rss_mib_by_run": rss_points,
        "rss_step_mib_by_kind": _RssStepByKind(recs),
        "runs_per_min": round(60.0 * len(recs) / wall, 2) if wall > 0 else None,
        "by_kind": by_kind,
        "by_backend": {b: counts(lambda r, b=b: r.get("backend", "?") == b) for b in backends},
        "physics_by_scenario_policy": {f"{s}/{p}": n for (s, p), n in sorted(combos.items())},
        "kinematic_success_rate": (sum(r["metrics"]["success"] for r in kin_ok) / len(kin_ok)) if kin_ok else None,
        "failed": [{"run_id": r["run_id"], "error": (r["traceback"] or "").strip().splitlines()[-1:]} for r in failed],
        "incomplete": incomplete,
        "contact_runs": contacts,
        "parts": len(parts),
        "workers": len({(r.get("worker") or {}).get("id") for r in recs}),
    }


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the soak's folder (resumable)")
    parser.add_argument("--physics", type=int, default=200, help="closed-loop physics runs")
    parser.add_argument("--kinematic", type=int, default=800, help="kinematic-loop scenes of bench/planner.py")
    parser.add_argument("--workers", type=int, default=1, help="long-lived workers (pool processes, Ray CPUs)")
    parser.add_argument("--backend", choices=("pool", "ray"), default="pool", help="where the main grid runs")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds of a physics run")
    parser.add_argument("--seed-start", type=int, default=0)
    parser.add_argument("--ray-physics", type=int, default=10, help="physics runs of the smaller grid on Ray")
    parser.add_argument("--ray-kinematic", type=int, default=40, help="kinematic scenes of the smaller grid on Ray")
    parser.add_argument("--retry-failed", action="store_true", help="run the recorded failures again")
    parser.add_argument("--summary-only", action="store_true", help="print the summary so far; run nothing")
    parser.add_argument("--max-rss-mib", type=float, default=6000.0,
                        help="replace the workers when one's RSS exceeds this after a run (0: never)")  # fmt: skip
    parser.add_argument("--run-timeout-s", type=float, default=1800.0,
                        help="stop a run (recorded as failed) after this many wall seconds (0: never)")  # fmt: skip
    args = parser.parse_args(argv)
    for flag in ("physics", "kinematic", "ray_physics", "ray_kinematic"):
        if getattr(args, flag) < 0:
            parser.error(f"--{flag.replace('_', '-')} must be >= 0")
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    if not (args.duration > 0 and math.isfinite(args.duration)):
        parser.error("--duration must be > 0")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    kw = dict(duration=args.duration, seed_start=args.seed_start)
    main_grid = MakeSpecs(args.physics, args.kinematic, **kw)
    ray_grid = MakeSpecs(args.ray_physics, args.ray_kinematic, grid="ray", **kw)
    store = SoakStore(args.out)
    store.out.mkdir(parents=True, exist_ok=True)
    for grid, backend in ((ray_grid, "ray"), (main_grid, args.backend)):  # the smaller grid first
        if grid and not args.summary_only:
            RunSoak(grid, store.out, backend=backend, workers=args.workers, retry_failed=args.retry_failed,
                    max_rss_mib=args.max_rss_mib or None, run_timeout_s=args.run_timeout_s or None, log=log)  # fmt: skip
    summary = Summarise(store, main_grid + ray_grid)
    from hrc_planner.errors import JsonText, WriteJsonAtomic

    if not args.summary_only:
        WriteJsonAtomic(store.out / "summary.json", summary)
    print(JsonText(summary))
    return summary


if __name__ == "__main__":
    main()
