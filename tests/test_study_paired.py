"""Paired statistics of the study report (each policy against reactive, paired by seed) and the
shared-shelf measures of `sweep --json`, against hand-computed values."""

import json
import math

import pytest

from hrc_planner.cli import main
from hrc_planner.study.report import PairedDifference, PairedStatistics, WriteReport
from hrc_planner.study.sweep import SUMMARY_METRICS, Summarise, SweepStore

# Student-t quantiles t(0.975, df), from tables.
T975 = {3: 3.182446, 4: 2.776445}


def _record(policy, seed, vary=(), **metrics):
    spec = {"policy": policy, "seed": seed, "duration": 60.0, "vary": [list(kv) for kv in vary],
            "scenario_file": "", "scenario_name": "shared_shelf", "scenario_text": "{}"}  # fmt: skip
    run_id = f"{policy}-s{seed}" + "".join(f"-{k}={v}" for k, v in vary)
    return {"run_id": run_id, "spec": spec, "metrics": metrics}


def test_paired_difference_all_positive_by_hand():
    # d = 1..5: mean 3, sd sqrt(2.5); W- = 0 so the exact two-sided p = 2 / 2^5.
    e = PairedDifference([2.0, 4.0, 6.0, 8.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    half = T975[4] * math.sqrt(2.5) / math.sqrt(5)
    assert e["n"] == 5 and e["diff"] == pytest.approx(3.0)
    assert e["ci95"] == pytest.approx([3.0 - half, 3.0 + half], rel=1e-6)
    assert e["p"] == pytest.approx(2 / 32)
    # t = 3 / (sqrt(2.5) / sqrt(5)) = 4.2426, df 4: two-sided p = 0.013236
    assert e["p_t"] == pytest.approx(0.013236, abs=2e-6)


def test_paired_difference_mixed_signs_by_hand():
    # d = [2, -1, 3, 4]: ranks 2, 1, 3, 4; W- = 1, W+ = 9; P(W <= 1) = 2 / 16, two-sided 0.25.
    e = PairedDifference([3.0, 1.0, 5.0, 4.0], [1.0, 2.0, 2.0, 0.0])
    sd = math.sqrt(14.0 / 3.0)
    assert e["diff"] == pytest.approx(2.0) and e["n"] == 4
    assert e["ci95"] == pytest.approx([2.0 - T975[3] * sd / 2, 2.0 + T975[3] * sd / 2], rel=1e-6)
    assert e["p"] == pytest.approx(0.25)


def test_paired_difference_degenerate_cases():
    assert PairedDifference([], []) == {"diff": None, "ci95": None, "p": None, "p_t": None, "n": 0}
    one = PairedDifference([2.0], [1.5])
    assert one["diff"] == 0.5 and one["ci95"] is None and one["p"] is None and one["n"] == 1
    same = PairedDifference([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert same["diff"] == 0.0 and same["ci95"] == [0.0, 0.0] and same["p"] == 1.0 and same["p_t"] is None
    with pytest.raises(ValueError, match="equal-length"):
        PairedDifference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        PairedDifference([1.0, float("nan")], [1.0, 2.0])


def _Folder(tmp_path):
    """reactive, astgcn, oracle and manual over seeds 0-4; oracle lacks seed 4 and has a null
    delay on seed 3; manual has no delay; one variation with two seeds."""
    reactive = [3.0, 4.0, 5.0, 6.0, 7.0]
    records = []
    for s in range(5):
        records.append(_record("reactive", s, interaction_delay_s=reactive[s], conflicts=4, damage_rate=0.0))
        records.append(_record("astgcn", s, interaction_delay_s=reactive[s] - (s + 1), conflicts=4 - s % 2, damage_rate=0.0))
        records.append(_record("manual", s, interaction_delay_s=None, damage_rate=0.0))
        if s < 4:
            records.append(_record("oracle", s, interaction_delay_s=None if s == 3 else reactive[s] + [2, -1, 3][s],
                                   conflicts=3, damage_rate=0.0))  # fmt: skip
    for s in range(2):
        records.append(_record("reactive", s, [("operator.speed", 1.2)], interaction_delay_s=10.0))
        records.append(_record("astgcn", s, [("operator.speed", 1.2)], interaction_delay_s=10.0 - 2 * s))
    store = SweepStore(tmp_path)
    for r in records:
        store.Write(r)
    return records


def test_paired_statistics_on_a_constructed_sweep(tmp_path):
    records = _Folder(tmp_path)
    paired = PairedStatistics(records)
    delay = paired["interaction_delay_s"]
    assert "reactive" not in delay and "reactive|operator.speed=1.2" not in delay
    a = delay["astgcn"]  # d = -1..-5
    half = T975[4] * math.sqrt(2.5) / math.sqrt(5)
    assert a["n"] == 5 and a["diff"] == pytest.approx(-3.0) and a["p"] == pytest.approx(0.0625)
    assert a["ci95"] == pytest.approx([-3.0 - half, -3.0 + half], rel=1e-6)
    o = delay["oracle"]  # seeds 0-2 only (seed 3 null, seed 4 missing): d = [2, -1, 3]
    sd = math.sqrt(((2 - 4 / 3) ** 2 + (-1 - 4 / 3) ** 2 + (3 - 4 / 3) ** 2) / 2)
    assert o["n"] == 3 and o["diff"] == pytest.approx(4 / 3)
    assert o["ci95"][1] - o["diff"] == pytest.approx(4.302653 * sd / math.sqrt(3), rel=1e-6)
    # d = [2, -1, 3]: ranks 2, 1, 3; W- = 1: P(W <= 1) = 2 / 8, two-sided 0.5
    assert o["p"] == pytest.approx(0.5)
    assert delay["manual"] == {"diff": None, "ci95": None, "p": None, "p_t": None, "n": 0}
    v = delay["astgcn|operator.speed=1.2"]  # paired within the variation only: d = [0, -2]
    assert v["n"] == 2 and v["diff"] == pytest.approx(-1.0)
    c = paired["conflicts"]["astgcn"]  # d = [0, -1, 0, -1, 0]: two non-zero, both negative
    assert c["diff"] == pytest.approx(-0.4) and c["p"] == pytest.approx(0.5)
    assert paired["damage_rate"]["astgcn"]["p"] == 1.0
    assert "robot_retreats" not in paired and "throughput_per_min" not in paired  # never recorded


def test_report_json_keeps_its_keys_and_adds_paired(tmp_path, capsys):
    _Folder(tmp_path)
    out = WriteReport(tmp_path)
    assert {"runs", "report", "plots", "groups", "paired"} <= set(out)
    assert out["groups"]["astgcn"]["interaction_delay_s"]["n"] == 5
    assert any(p.endswith("paired_interaction_delay_s.png") for p in out["plots"])
    text = (tmp_path / "report.md").read_text()
    assert "Paired by seed, against reactive" in text and "-3 [" in text and "p=0.0625, n=5" in text
    with pytest.raises(SystemExit) as code:
        main(["report", str(tmp_path), "--json"])
    assert code.value.code == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["paired"]["interaction_delay_s"]["astgcn"]["diff"] == pytest.approx(-3.0)
    assert set(last["paired"]["interaction_delay_s"]["astgcn"]) == {"diff", "ci95", "p", "p_t", "n"}


def test_paired_statistics_errors_and_no_baseline():
    assert PairedStatistics([_record("astgcn", 0, interaction_delay_s=1.0)]) == {}
    with pytest.raises(ValueError, match="more than one run of seed"):
        PairedStatistics([_record("reactive", 0, x=1.0), _record("reactive", 0, x=2.0)])
    with pytest.raises(ValueError, match="run astgcn-s0: interaction_delay_s is not a number"):
        PairedStatistics([_record("reactive", 0, interaction_delay_s=1.0), _record("astgcn", 0, interaction_delay_s="fast")])


def test_report_without_reactive_says_so(tmp_path):
    store = SweepStore(tmp_path)
    store.Write(_record("astgcn", 0, interaction_delay_s=1.0))
    out = WriteReport(tmp_path)
    assert out["paired"] == {} and "No `reactive` runs to pair with." in (tmp_path / "report.md").read_text()


def test_sweep_summary_adds_the_shared_shelf_measures():
    records = [
        _record("reactive", 0, conflicts=3, robot_retreats=1, operator_hesitation_s=2.0, throughput_per_min=4.0),
        _record("reactive", 1, conflicts=5, robot_retreats=3, operator_hesitation_s=None, throughput_per_min=6.0),
        _record("manual", 0, throughput_per_min=3.0),  # an older run: no such metrics
    ]
    s = Summarise(records)
    r, m = s["policies"]["reactive"], s["policies"]["manual"]
    assert set(r) == set(SUMMARY_METRICS) and {"throughput_per_min", "cycle_time_s", "interaction_delay_s"} <= set(r)
    assert (r["conflicts"], r["robot_retreats"], r["operator_hesitation_s"]) == (4.0, 2.0, 2.0)
    assert r["throughput_per_min"] == 5.0
    assert (m["conflicts"], m["robot_retreats"], m["operator_hesitation_s"]) == (None, None, None)
