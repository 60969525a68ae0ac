"""Sweeps: grids, records, summaries, executors and resuming."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hrc_planner.sim.scenario import ApplyPolicy, LoadScenario, ScenarioError
from hrc_planner.study.report import MeanCI, ReportTable, WriteReport
from hrc_planner.study.sweep import (
    TIMING_METRICS,
    MakeGrid,
    ParseVary,
    RunSpec,
    RunSweep,
    Summarise,
    SweepStore,
)

REPO = Path(__file__).resolve().parents[1]


def test_parse_vary_and_grid():
    vary = ParseVary(["operator.speed=0.8,1.2", "operator.arm_motion=synthetic"])
    assert vary == [("operator.speed", [0.8, 1.2]), ("operator.arm_motion", ["synthetic"])]
    grid = MakeGrid(["manual", "oracle"], range(3), 5.0, vary)
    assert len(grid) == 2 * 2 * 3
    assert len({s.run_id for s in grid}) == len(grid)
    assert grid[0].run_id == "manual-s0-operator.speed=0.8-operator.arm_motion=synthetic"
    for bad in (["speed"], ["operator.speed="], ["not a key=1"]):
        with pytest.raises(ValueError):
            ParseVary(bad)
    with pytest.raises(ValueError, match="unknown policies"):
        MakeGrid(["telepathy"], range(1), 5.0)
    with pytest.raises(ValueError):
        MakeGrid(["manual"], [], 5.0)
    with pytest.raises(ValueError):
        MakeGrid(["manual"], [0], 0.0)


def test_spec_builds_its_scenario():
    spec = RunSpec("reactive", 7, 3.0, (("operator.speed", 1.2), ("planner.d_safe", 0.15)),
                   scenario_text="{operator: {noise_std: 0.0}}")  # fmt: skip
    sc = spec.Scenario()
    assert sc.policy == "reactive" and sc.predictor.kind == "zero_velocity"
    assert sc.operator.speed == 1.2 and sc.operator.noise_std == 0.0 and sc.planner.d_safe == 0.15
    assert sc.random_seed == 7 and sc.mushrooms.seed == 7 and sc.operator.seed == 8
    with pytest.raises(ScenarioError, match="operator.not_a_field"):
        RunSpec("manual", 0, 1.0, (("operator.not_a_field", 1),)).Scenario()


def test_policies_set_the_predictor_and_planner():
    base = LoadScenario()
    manual = ApplyPolicy(base, "manual")
    assert not manual.planner.enabled and manual.operator.zone_x_max == float("inf")
    assert base.planner.enabled  # a copy
    assert ApplyPolicy(base, "astgcn").predictor.weights.endswith("astgcn_picking")
    assert ApplyPolicy(base, "oracle").predictor.kind == "oracle"
    assert ApplyPolicy(base, "constant_velocity").predictor.kind == "constant_velocity"
    sc = LoadScenario(scenario_text="{policy: reactive}")
    assert sc.predictor.kind == "zero_velocity"
    with pytest.raises(ScenarioError, match="policy"):
        LoadScenario(scenario_text="{policy: psychic}")


def test_mean_ci_against_hand_values():
    mean, half, n = MeanCI([1.0, 2.0, 3.0, None, float("nan")])
    # s = 1, t(0.975, 2) = 4.302653
    assert (mean, n) == (2.0, 3) and half == pytest.approx(4.302653 / np.sqrt(3), rel=1e-6)
    assert MeanCI([5.0]) == (5.0, None, 1)
    assert MeanCI([None]) == (None, None, 0)


def _record(policy, seed, **metrics):
    return {"run_id": f"{policy}-s{seed}", "spec": {"policy": policy, "seed": seed, "duration": 10.0, "vary": []},
            "metrics": metrics}  # fmt: skip


def test_summary_and_report(tmp_path):
    records = [
        _record("manual", 0, throughput_per_min=4.0, interaction_delay_s=None, damage_rate=0.0, safety_stops=0),
        _record("manual", 1, throughput_per_min=6.0, interaction_delay_s=None, damage_rate=0.5, safety_stops=0),
        _record("oracle", 0, throughput_per_min=9.0, interaction_delay_s=1.0, damage_rate=0.25, safety_stops=2),
    ]
    s = Summarise(records)
    assert s["runs"] == 3
    assert s["policies"]["manual"]["throughput_per_min"] == 5.0
    assert s["policies"]["manual"]["interaction_delay_s"] is None
    assert s["policies"]["oracle"]["safety_stops"] == 2.0
    table, groups = ReportTable(records)
    half = 12.706205 * np.std([4.0, 6.0], ddof=1) / np.sqrt(2)
    assert f"5.00 ± {half:.2f}" in table
    assert groups["manual"]["throughput_per_min"]["ci95"] == pytest.approx(half)
    store = SweepStore(tmp_path)
    for r in records:
        store.Write(r)
    out = WriteReport(tmp_path)
    assert out["runs"] == 3 and (tmp_path / "report.md").read_text().count("| manual |") == 1
    assert any(p.endswith("throughput_per_min.png") for p in out["plots"])
    assert all(Path(p).stat().st_size > 5000 for p in out["plots"])
    with pytest.raises(ValueError, match="no run records"):
        WriteReport(tmp_path / "empty")


def _outcomes(records):
    return {r["run_id"]: {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS} for r in records}


def test_tiny_sweep_pool_and_ray_agree(tmp_path):
    grid = MakeGrid(["manual", "constant_velocity"], range(2), 2.0)
    pool = RunSweep(grid, tmp_path / "pool", executor="process", workers=2, progress=False)
    ray = RunSweep(grid, tmp_path / "ray", executor="ray", workers=2, progress=False)
    assert len(pool) == len(ray) == 4
    a, b = _outcomes(pool), _outcomes(ray)
    assert a == b
    manual = [r["metrics"] for r in pool if r["spec"]["policy"] == "manual"]
    assert all(m["picked_robot"] == 0 and m["interaction_delay_s"] is None for m in manual)
    assert all(m["robot_idle_s"] == pytest.approx(2.0, abs=0.05) for m in manual)
    # seeds change the workcell: the two seeds' runs differ
    cv = [r["metrics"] for r in pool if r["spec"]["policy"] == "constant_velocity"]
    assert cv[0]["min_separation_m"] != cv[1]["min_separation_m"]
    rows = (tmp_path / "pool" / "results.csv").read_text().splitlines()
    assert len(rows) == 5 and "throughput_per_min" in rows[0]


def test_killed_sweep_resumes_only_missing_runs(tmp_path):
    out = tmp_path / "sweep"
    args = [sys.executable, "-m", "hrc_planner.cli", "sweep", "--policies", "manual,reactive", "--seeds", "2",
            "--duration", "2", "--workers", "1", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    deadline = time.time() + 240
    while time.time() < deadline and len(SweepStore(out).Done()) < 1 and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    first = SweepStore(out).Done()
    assert 1 <= len(first) < 4, "the sweep should have been killed midway"
    before = {i: (out / "runs" / f"{i}.json").read_text() for i in first}
    # the same command again finishes the grid; the runs already written are not run again
    done = subprocess.run(args + ["--json"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["runs"] == 4 and set(summary["policies"]) == {"manual", "reactive"}
    assert set(summary["policies"]["reactive"]) == {
        "throughput_per_min", "cycle_time_s", "interaction_delay_s", "damage_rate", "drop_rate",
        "min_separation_m", "safety_stops", "conflicts", "robot_retreats", "operator_hesitation_s",
        "co_picks", "operator_partner_wait_s",
    }  # fmt: skip
    assert SweepStore(out).Done() == {s.run_id for s in MakeGrid(["manual", "reactive"], range(2), 2.0)}
    for i, text in before.items():  # kept as they were (a rerun would rewrite wall_s at least)
        assert (out / "runs" / f"{i}.json").read_text() == text
    new = []
    records = RunSweep(MakeGrid(["manual", "reactive"], range(2), 2.0), out, executor="sequential",
                       progress=False, on_record=lambda r: new.append(r["run_id"]))  # fmt: skip
    assert new == [] and len(records) == 4
    with pytest.raises(ValueError, match="different spec"):  # same ids, other duration
        RunSweep(MakeGrid(["manual"], range(1), 3.0), out, executor="sequential", progress=False)


def test_every_policy_builds_and_predicts():
    """Each policy's workcell builds, and its predictor gives a finite prediction."""
    from hrc_planner.motion.system import MotionPredictorSystem
    from hrc_planner.sim.scenario import POLICIES
    from hrc_planner.sim.station import MakeHrcStation

    kinds = {}
    for policy in POLICIES:
        st = MakeHrcStation(ApplyPolicy(LoadScenario(), policy))
        assert st.planner.settings.enabled == (policy != "manual")
        kinds[policy] = st.scenario.predictor.kind
        if policy == "astgcn":
            from pydrake.systems.analysis import Simulator

            assert isinstance(st.predictor, MotionPredictorSystem)
            assert type(st.predictor.predictor).__name__ == "HumanMotionPredictor"
            sim = Simulator(st.diagram)
            sim.AdvanceTo(0.6)  # past the observer's history
            pred = st.predictor.GetOutputPort("predicted_motion").Eval(
                st.predictor.GetMyContextFromRoot(sim.get_context())
            )  # fmt: skip
            assert pred.joints.shape[1] == 21 and np.isfinite(pred.joints).all()
            assert pred.times[0] > 0.0
    assert kinds["reactive"] == "zero_velocity" and kinds["astgcn"] == "astgcn"
