"""The default scenario's closed loop, pinned: a short run by default, the 60 s run and the bench
scripts behind the `slow` marker (`make test-slow`).

Each closed loop runs in a process of its own (as `simulate` does): the path planner's random
stream is per process, so a run is reproducible from a fresh process.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _LastJson(cmd: list[str], timeout: float) -> dict:
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _Simulate(tmp_path, duration: float, seed: int = 0) -> dict:
    return _LastJson([sys.executable, "-m", "hrc_planner.cli", "simulate", "--duration", str(duration), "--seed",
                      str(seed), "--meshcat", "off", "--json", "--out", str(tmp_path / "run")], 1800)  # fmt: skip


def test_default_seed0_short_run_is_pinned(tmp_path):
    """15 s of `default`, seed 0: who picked what, and that the robot touched nothing static.
    A change here is a change of the closed loop's behaviour and must be deliberate."""
    m = _Simulate(tmp_path, 15.0)
    assert (m["picked_robot"], m["picked_operator"], m["dropped"]) == PINNED_15S
    assert m["robot_operator_contacts"] == 0 and m["robot_static_contacts"] == 0
    assert m["replans"] == 149 and m["complete"] is True


PINNED_15S = (2, 2, 0)


@pytest.mark.slow
def test_default_seed0_60s(tmp_path):
    m = _Simulate(tmp_path, 60.0)
    assert m["picked_robot"] >= 3 and m["robot_operator_contacts"] == 0
    assert m["min_separation_m"] >= 0.06


@pytest.mark.slow
def test_bench_planner_smoke():
    summary = _LastJson([sys.executable, "bench/planner.py", "--scenes", "2", "--handover-scenes", "1",
                         "--baseline-scenes", "0"], 900)  # fmt: skip
    assert summary["scenes"] == 3 and summary["handover_scenes"] == 1 and 0.0 <= summary["success_rate"] <= 1.0
    assert summary["path_queries"] >= 1 and summary["path_ms_p50"] > 0.0


@pytest.mark.slow
def test_bench_simulate_smoke():
    summary = _LastJson([sys.executable, "bench/simulate.py", "--duration", "2"], 600)
    assert summary["real_time_factor"] > 0.0


@pytest.mark.slow
def test_co_picking_with_the_true_future_holds_a_stipe_for_the_operator(tmp_path):
    """`co_picking`, seed 0, 60 s, with the oracle predictor: the robot holds the stipe of a
    mushroom the operator twists off, without touching the operator or damaging a mushroom."""
    m = _LastJson([sys.executable, "-m", "hrc_planner.cli", "simulate", "--scenario-name", "co_picking",
                   "--policy", "oracle", "--seed", "0", "--duration", "60", "--meshcat", "off", "--json",
                   "--out", str(tmp_path / "run")], 1800)  # fmt: skip
    assert m["co_picks"] >= 1 and m["operator_partner_wait_s"] > 0.0
    assert m["robot_operator_contacts"] == 0 and m["damage_rate"] == 0.0 and m["robot_static_contacts"] == 0
