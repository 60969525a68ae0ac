"""bench/soak.py: a tiny soak on the process pool (a failing run recorded and named, the others
run, a rerun skips what is done) and the summary's checks on synthetic records."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def soak(monkeypatch):
    # On sys.path (not loaded from its file): the pool's spawned workers import it by name.
    monkeypatch.syspath_prepend(str(REPO / "bench"))
    import soak

    return soak


def test_tiny_soak_records_a_failure_names_it_and_resumes(soak, tmp_path):
    specs = soak.MakeSpecs(1, 2, duration=1.0)
    bad = soak.SoakSpec("physics", 1, 1, "no_such_scenario", "reactive", 1.0)
    specs.insert(1, bad)
    assert [s.kind for s in specs] == ["kinematic", "physics", "physics", "kinematic"]

    assert soak.RunSoak(specs, tmp_path, backend="pool", workers=1) == 4
    summary = soak.Summarise(soak.SoakStore(tmp_path), specs)
    assert summary["runs"] == 4 and summary["crashes"] == 1
    assert [f["run_id"] for f in summary["failed"]] == [bad.run_id]
    assert summary["robot_operator_contacts"] == 0 and summary["incomplete_metrics"] == 0
    assert summary["by_kind"]["kinematic"]["runs"] == 2 and summary["by_kind"]["physics"]["crashes"] == 1
    assert math.isfinite(summary["rss_growth"]) and "10 %" in summary["rss_growth_basis"]
    assert summary["wall_s"] > 0.0

    records = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json")}
    assert set(records) == {s.run_id for s in specs}
    failed = records[bad.run_id]
    assert failed["ok"] is False and failed["spec"] == dataclasses.asdict(bad)
    assert "Traceback" in failed["traceback"] and "no_such_scenario" in failed["traceback"]
    good = [records[s.run_id] for s in specs if s is not bad]
    assert all(r["ok"] and r["metrics"]["complete"] is True for r in good)
    assert good[1]["metrics"]["duration_s"] == 1.0 and good[0]["metrics"]["ticks"] > 0
    # One long-lived worker ran them all, in order, and measured its memory after each.
    assert len({r["worker"]["id"] for r in records.values()}) == 1
    assert sorted(r["worker"]["run"] for r in records.values()) == [1, 2, 3, 4]
    assert all(r["worker"]["rss_bytes"] > 0 for r in records.values())
    assert not list((tmp_path / "running").glob("*"))

    # Resumed: nothing runs again, no record is rewritten.
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")}
    assert soak.RunSoak(specs, tmp_path, backend="pool", workers=1) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == mtimes

    # The command line over the same folder: its grid is done, it prints and writes the summary.
    cmd = [sys.executable, "bench/soak.py", "--out", str(tmp_path), "--physics", "1", "--kinematic", "2",
           "--duration", "1", "--ray-physics", "0", "--ray-kinematic", "0"]  # fmt: skip
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    line = json.loads(out.stdout.strip().splitlines()[-1])
    assert line == json.loads((tmp_path / "summary.json").read_text())
    assert {"runs", "crashes", "robot_operator_contacts", "incomplete_metrics", "rss_growth", "wall_s"} <= set(line)
    assert line["runs"] == 3 and line["crashes"] == 0 and line["parts"] == 1
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == mtimes

    # A changed spec under a finished run's id is refused.
    changed = [dataclasses.replace(s, duration=2.0) if s.kind == "physics" else s for s in specs]
    with pytest.raises(SystemExit, match="different spec"):
        soak.RunSoak(changed, tmp_path)


def _Record(soak, kind, run, rss, worker="w", **metrics):
    spec = soak.SoakSpec(kind, run, run, policy="reactive", duration=1.0)
    full = {k: 1.0 for k in soak.REQUIRED[kind] + soak.REQUIRED_WITH_PLANNER} | {"complete": True} | metrics
    return {"run_id": spec.run_id, "spec": dataclasses.asdict(spec), "ok": True, "metrics": full,
            "worker": {"id": worker, "run": run, "rss_bytes": rss}}  # fmt: skip


def test_summary_checks_on_synthetic_records(soak):
    # 1,000 runs in one worker: runs 100 and 1,000 compared, not the warm-up before.
    records = [_Record(soak, "kinematic", k, 100 if k < 100 else (200 if k < 1000 else 210)) for k in range(1, 1001)]
    records += [_Record(soak, "kinematic", k, 10, worker="short") for k in range(1, 20)]
    growth, basis = soak._RssGrowth(records)
    assert growth == pytest.approx(0.05) and "run 100 " in basis and "run 1000 " in basis
    # Fewer runs: the 10 % and 100 % points.
    growth, basis = soak._RssGrowth([_Record(soak, "physics", k, 100 + k) for k in range(1, 51)])
    assert growth == pytest.approx((150 - 105) / 105) and "10 %" in basis

    # Where it grows: per kind, the mean step over a run, a worker's first run of each kind left out.
    steps = [("physics", 300), ("physics", 420), ("kinematic", 430), ("kinematic", 430), ("physics", 530)]
    mixed = [_Record(soak, kind, k, mib * 2**20) for k, (kind, mib) in enumerate(steps, 1)]
    assert soak._RssStepByKind(mixed) == {"physics": 110.0, "kinematic": 0.0}

    assert soak._Missing(_Record(soak, "physics", 1, 1)) == []
    assert soak._Missing(_Record(soak, "physics", 1, 1, min_separation_m=float("nan"))) == ["min_separation_m"]
    assert soak._Missing(_Record(soak, "physics", 1, 1, complete=False)) == ["complete"]
    assert soak._Missing(_Record(soak, "kinematic", 1, 1, replan_ms_p50=None)) == ["replan_ms_p50"]


def test_a_folder_takes_one_soak_at_a_time(soak, tmp_path):
    import fcntl

    with (tmp_path / ".lock").open("w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SystemExit, match="another soak is running"):
            soak.RunSoak(soak.MakeSpecs(0, 1), tmp_path)
    assert not (tmp_path / "runs").exists()


def test_workers_over_the_rss_limit_are_replaced(soak, tmp_path):
    # Runs of an unknown kind fail at once, in the worker, without loading the simulation.
    specs = [soak.SoakSpec("no_such_kind", k, k) for k in range(3)]
    assert soak.RunSoak(specs, tmp_path, backend="pool", workers=1, max_rss_mib=1.0) == 3
    records = [json.loads((tmp_path / "runs" / f"{s.run_id}.json").read_text()) for s in specs]
    assert all(not r["ok"] and "unknown run kind 'no_such_kind'" in r["traceback"] for r in records)
    assert len({r["worker"]["id"] for r in records}) == 3 and {r["worker"]["run"] for r in records} == {1}
    summary = soak.Summarise(soak.SoakStore(tmp_path), specs)
    assert summary["crashes"] == 3 and summary["workers"] == 3


def test_a_run_past_its_timeout_is_stopped_and_recorded(soak, tmp_path):
    # Building the kinematic bench alone takes seconds.
    spec = soak.SoakSpec("kinematic", 0, 0)
    assert soak.RunSoak([spec], tmp_path, backend="pool", workers=1, run_timeout_s=0.5) == 1
    record = json.loads((tmp_path / "runs" / f"{spec.run_id}.json").read_text())
    assert record["ok"] is False and "TimeoutError: the run exceeded" in record["traceback"]
    assert record["wall_s"] < 30.0
