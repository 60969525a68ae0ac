"""Real-time factor, replanning times and the wall-time split of the default closed-loop scenario.

    .venv/bin/python bench/simulate.py [--duration 60] [--scenario systems/shiitake_bench.yaml]
                                       [--repeats 1] [--profile OUT.pstats]

Each run times every Python callback that the diagram's LeafSystems declare (updates and output
ports, exclusive of the callbacks they trigger) and the run loop's own work between steps, so
the wall time splits into:

- `plant_s`: the rest of `Simulator.AdvanceTo`: the MultibodyPlant's contact solve, SceneGraph's
  queries and Drake's other C++ systems (inverse dynamics, holds, gains);
- `planner_s`: the `PlannerSystem` callbacks (its QP ticks, waypoints and path planning);
- `python_systems_s`: the other Python systems (operator, observer, predictor, grasp source,
  gripper, damage monitor, shelf state), per system in `python_systems`;
- `run_loop_s`: the run loop between steps (`WorldManager.Step`: shelf bookkeeping, metrics,
  separation), `overlay_s`: the replay overlays (with `--meshcat`), `other_s` the rest (Python
  glue, the progress bar).

Runs of `--repeats` are separate processes (the path planner's random stream is per process);
the summary gives each run and the median real-time factor. `--profile` writes a cProfile of
the (first) run and prints its top functions by exclusive time; a profiled run is slower.
Prints a table and ends with one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import CpuName  # noqa: E402

DECLARATIONS = (
    # (LeafSystem method, index of its Python callback among the positional arguments)
    ("DeclarePeriodicUnrestrictedUpdateEvent", 2), ("DeclarePeriodicDiscreteUpdateEvent", 2),
    ("DeclarePeriodicPublishEvent", 2), ("DeclareInitializationUnrestrictedUpdateEvent", 0),
    ("DeclareInitializationDiscreteUpdateEvent", 0), ("DeclareVectorOutputPort", 2),
    ("DeclareAbstractOutputPort", 2), ("DeclareForcedPublishEvent", 0),
)  # fmt: skip


LOOP_KEYS = ("advance", "run_loop", "overlay")  # the clock's keys that are not system classes


class CallbackClock:
    """Exclusive wall time of the Python callbacks that LeafSystems declare, by system class,
    and of named parts of the run loop (`LOOP_KEYS`).

    `Install()` wraps LeafSystem's declaration methods, so it must run before the diagram is
    built; a callback evaluated inside another (an input port pulled in an update) is charged to
    its own class, not to the caller's.
    """

    def __init__(self):
        self.seconds = defaultdict(float)
        self.calls = defaultdict(int)
        self._stack = []  # [key, start, children's time]

    def Time(self, key: str, fn):
        clock = self

        def timed(*args, **kwargs):
            clock._stack.append([key, time.perf_counter(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                _, t0, children = clock._stack.pop()
                elapsed = time.perf_counter() - t0
                clock.seconds[key] += elapsed - children
                clock.calls[key] += 1
                if clock._stack:
                    clock._stack[-1][2] += elapsed

        return timed

    def Install(self) -> None:
        import pydrake.all  # noqa: F401  (every binding registered before LeafSystem is patched)
        from pydrake.systems.framework import LeafSystem

        for name, position in DECLARATIONS:
            original = getattr(LeafSystem, name)

            def declare(system, *args, _original=original, _position=position, **kwargs):
                args = list(args)
                key = type(system).__name__
                if len(args) > _position and callable(args[_position]):
                    args[_position] = self.Time(key, args[_position])
                for k in ("update", "calc", "publish"):
                    if k in kwargs and callable(kwargs[k]):
                        kwargs[k] = self.Time(key, kwargs[k])
                return _original(system, *args, **kwargs)

            setattr(LeafSystem, name, declare)

    def Wrap(self, cls, method: str, key: str) -> None:
        """Times `cls.method` under `key` (exclusive of the callbacks it triggers)."""
        setattr(cls, method, self.Time(key, getattr(cls, method)))


def RunOnce(args) -> dict:
    """One closed-loop run in this process; its figures and wall-time split."""
    clock = CallbackClock()
    clock.Install()
    from pydrake.systems.analysis import Simulator

    from hrc_planner.sim.replay import ReplayOverlay
    from hrc_planner.sim.run import Simulate, WorldManager
    from hrc_planner.sim.scenario import LoadScenario

    clock.Wrap(Simulator, "AdvanceTo", "advance")
    clock.Wrap(WorldManager, "Step", "run_loop")
    clock.Wrap(ReplayOverlay, "Update", "overlay")
    # The split per 10 simulated seconds (the plant's share grows as the crates fill).
    segments, timed_step = [], WorldManager.Step

    def step_and_mark(world, t):
        timed_step(world, t)
        if t >= 10.0 * (len(segments) + 1) - 1e-9:
            segments.append({k: round(v, 3) for k, v in clock.seconds.items()})

    WorldManager.Step = step_and_mark
    scenario = LoadScenario(filename=args.scenario, scenario_text=args.scenario_text)
    meshcat = record = None
    if args.meshcat:
        from hrc_planner.sim.commands import StartLocalMeshcat

        meshcat, record = StartLocalMeshcat(), Path(args.meshcat)
    profiler = None
    if args.profile:
        import cProfile

        profiler = cProfile.Profile()
        profiler.enable()
    cpu0 = time.process_time()
    metrics = Simulate(scenario, duration=args.duration, progress=False, meshcat=meshcat, record_html=record)
    cpu = time.process_time() - cpu0
    if profiler is not None:
        profiler.disable()
        profiler.dump_stats(args.profile)

    sec = clock.seconds
    systems = {k: round(v, 3) for k, v in sorted(sec.items(), key=lambda kv: -kv[1]) if k not in LOOP_KEYS}
    planner_s = sec.get("PlannerSystem", 0.0)
    python_s = sum(v for k, v in systems.items() if k != "PlannerSystem")
    plant_s, run_loop_s, overlay_s = sec["advance"], sec["run_loop"], sec["overlay"]
    other_s = metrics.wall_s - plant_s - planner_s - python_s - run_loop_s - overlay_s
    return {
        "duration_s": metrics.duration_s, "wall_s": metrics.wall_s, "cpu_s": cpu,
        "real_time_factor": metrics.real_time_factor, "real_time_factor_cpu": metrics.duration_s / cpu,
        "plant_s": plant_s, "planner_s": planner_s, "python_systems_s": python_s,
        "run_loop_s": run_loop_s, "overlay_s": overlay_s, "other_s": other_s,
        "python_systems": systems, "callback_calls": dict(clock.calls),
        "plant_s_per_10s": _Differences([seg.get("advance", 0.0) for seg in segments]),
        "planner_s_per_10s": _Differences([seg.get("PlannerSystem", 0.0) for seg in segments]),
        "damage_monitor_s_per_10s": _Differences([seg.get("DamageMonitor", 0.0) for seg in segments]),
        "replan_ms_p50": metrics.replan_ms_p50, "replan_ms_p99": metrics.replan_ms_p99,
        "replans": metrics.replans, "replan_ms_total": metrics.replan_ms_total,
        "task_ms_total": metrics.task_ms_total, "picked_robot": metrics.picked_robot,
        "picked_operator": metrics.picked_operator, "dropped": metrics.dropped,
        "min_separation_m": metrics.min_separation_m, "peak_force_n": metrics.peak_force_n,
        "damaged": metrics.damaged, "damage_rate": metrics.damage_rate,
        "robot_operator_contacts": metrics.robot_operator_contacts,
        "replay_bytes": metrics.replay_bytes, "load_average": os.getloadavg()[0],
    }  # fmt: skip


def _Differences(cumulative: list) -> list:
    return [round(b - a, 3) for a, b in zip([0.0] + cumulative[:-1], cumulative)]


def PrintProfile(path: str, top: int = 25) -> None:
    import pstats

    stats = pstats.Stats(path)
    total = sum(v[2] for v in stats.stats.values())
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    print(f"  cProfile, top {top} by exclusive time (of {total:.1f} s profiled):")
    for (file, line, fn), (_, ncalls, tottime, cumtime, _) in rows:
        where = f"{Path(file).name}:{line}" if line else file
        print(f"    {tottime:8.2f} s  {100 * tottime / total:5.1f} %  {cumtime:8.2f} s cum  {ncalls:9d}  {fn} ({where})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--scenario-text", default="{}")
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=1, help="runs, each in a process of its own")
    parser.add_argument("--profile", default=None, help="write a cProfile of the first run here")
    parser.add_argument("--meshcat", default=None, help="record the run's replay to this HTML file")
    parser.add_argument("--single", action="store_true", help=argparse.SUPPRESS)  # one run, JSON only
    args = parser.parse_args()

    if args.single:
        print(json.dumps(RunOnce(args)))
        return
    runs = []
    for k in range(args.repeats):
        cmd = [sys.executable, __file__, "--single", "--duration", str(args.duration),
               "--scenario-text", args.scenario_text]  # fmt: skip
        if args.scenario:
            cmd += ["--scenario", args.scenario]
        if args.profile and k == 0:
            cmd += ["--profile", args.profile]
        if args.meshcat and k == 0:
            cmd += ["--meshcat", args.meshcat]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            sys.stderr.write(out.stderr[-4000:])
            raise SystemExit(out.returncode)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    timed = [r for k, r in enumerate(runs) if not (args.profile and k == 0)] or runs
    median = statistics.median(r["real_time_factor"] for r in timed)
    first = timed[0]
    wall = first["wall_s"]
    rows = [
        ("simulated [s]", f"{first['duration_s']:.1f}"),
        ("real-time factor, per run", " ".join(f"{r['real_time_factor']:.3f}" for r in runs)),
        ("real-time factor, median", f"{median:.3f}" + (" (profiled run left out)" if args.profile else "")),
        ("wall [s]", f"{wall:.1f}"),
        ("  plant (C++: contact, SceneGraph)", f"{first['plant_s']:.1f}  ({first['plant_s'] / wall:.0%})"),
        ("  planner", f"{first['planner_s']:.1f}  ({first['planner_s'] / wall:.0%})"),
        ("  other Python systems", f"{first['python_systems_s']:.1f}  ({first['python_systems_s'] / wall:.0%})"),
        ("  run loop", f"{first['run_loop_s']:.1f}  ({first['run_loop_s'] / wall:.0%})"),
        ("  overlay", f"{first['overlay_s']:.1f}"),
        ("  other", f"{first['other_s']:.1f}  ({first['other_s'] / wall:.0%})"),
        ("replan p50 / p99 [ms]", f"{first['replan_ms_p50']:.1f} / {first['replan_ms_p99']:.1f}"),
        ("picked robot / operator", f"{first['picked_robot']} / {first['picked_operator']}"),
        ("load average (1 min)", f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"),
    ]
    width = max(len(k) for k, _ in rows)
    print(f"hrc_planner closed loop, {CpuName()}")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")
    print("  Python systems [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in first["python_systems"].items()))
    print("  per 10 simulated s [s]: plant " + " ".join(f"{v:.1f}" for v in first["plant_s_per_10s"])
          + "; planner " + " ".join(f"{v:.1f}" for v in first["planner_s_per_10s"])
          + "; damage monitor " + " ".join(f"{v:.1f}" for v in first["damage_monitor_s_per_10s"]))
    if args.profile:
        PrintProfile(args.profile)
    summary = dict(first)
    summary.update(real_time_factor=median, real_time_factors=[r["real_time_factor"] for r in runs],
                   runs=len(runs), cpus=os.cpu_count(), cpu=CpuName())  # fmt: skip
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
