"""`train-motion` and `evaluate-motion` on a tiny benchmark-style folder."""

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from hrc_planner.motion.commands import register


pytestmark = pytest.mark.usefixtures("one_torch_thread")

KEYS = ["80", "160", "320", "400", "560", "1000"]


@pytest.fixture()
def app():
    a = typer.Typer()
    register(a)
    return a


@pytest.fixture()
def bench_root(tmp_path):
    tmp_path = tmp_path / "cmu_mocap_convseq2seq"
    rng = np.random.default_rng(0)
    t = np.arange(240)[:, None] / 120.0
    for split, actions in [("train", ["wave", "kick"]), ("test", ["wave", "kick", "bow"])]:
        for a in actions:
            d = tmp_path / split / a
            d.mkdir(parents=True)
            for i in (1, 2):
                rows = np.zeros((240, 117))
                rows[:, 6:] = 0.3 * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, 111) * t + rng.uniform(0, 6, 111))
                np.savetxt(d / f"{a}_{i}.txt", rows, delimiter=",", fmt="%.6f")
    return tmp_path


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_evaluate_baseline_json(app, bench_root):
    r = CliRunner().invoke(app, ["evaluate-motion", "--data", str(bench_root), "--model", "constant-velocity", "--protocol", "ltd8", "--json"])
    assert r.exit_code == 0, r.output
    res = _last_json(r.stdout)
    assert res["protocol"] == "ltd8" and res["split"] == "test" and res["params"] == 0
    assert sorted(res["mpjpe_mm"]["per_action"]) == ["bow", "kick", "wave"]  # actions found by listing
    assert list(res["mpjpe_mm"]["average"]) == KEYS and res["ms_per_forward"] > 0
    assert res["windows"]["bow"] == 16  # 8 LTD windows per file
    r = CliRunner().invoke(app, ["evaluate-motion", "--data", str(bench_root), "--model", "zero-velocity", "--protocol", "realtime", "--split", "val", "--occlusion", "0.3", "--occlusion-mode", "frame", "--json"])
    assert r.exit_code == 0, r.output
    res = _last_json(r.stdout)
    assert res["split"] == "val" and res["units"] == "true mm" and sorted(res["mpjpe_mm"]["per_action"]) == ["kick", "wave"]


def test_train_then_evaluate_weights(app, bench_root):
    tmp_path = bench_root.parent
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        f"name: tiny\nmodel: astgcn\nmodel_config: {{channels: 8, layers: 1, reduce_dim: 4}}\n"
        f"data: {{kind: cmu, root: {bench_root}, val_stride: 3}}\n"
        f"optim: {{batch_size: 8, steps: 4, warmup_steps: 1}}\nout_dir: {tmp_path / 'run'}\n"
        "checkpoint_every: 2\neval_every: 2\nseed: 3\n"
    )
    r = CliRunner().invoke(app, ["train-motion", "--config", str(cfg), "--json"])
    assert r.exit_code == 0, r.output
    res = _last_json(r.stdout)
    assert res["steps"] == 4 and res["params"] > 0 and list(res["val_mpjpe_mm"]) == KEYS
    weights = tmp_path / "run" / "weights"
    meta = json.loads((weights / "config.json").read_text())
    assert meta["seed"] == 3 and meta["train_config"]["optim"]["steps"] == 4
    r = CliRunner().invoke(app, ["train-motion", "--config", str(cfg), "--steps", "6", "--ablation", "C", "--out", str(tmp_path / "abl"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "abl" / "weights" / "config.json").read_text())["model_config"]["use_static"] is False
    r = CliRunner().invoke(app, ["evaluate-motion", "--data", str(bench_root), "--weights", str(weights), "--protocol", "all", "--json"])
    assert r.exit_code == 0, r.output
    res = _last_json(r.stdout)
    assert res["params"] > 0 and res["model"] == "tiny"
    r = CliRunner().invoke(app, ["evaluate-motion", "--data", str(bench_root), "--weights", str(weights), "--protocol", "realtime"])
    assert r.exit_code != 0  # trained on benchmark frames: not comparable with the real-time protocol
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmodle: astgcn\n")
    r = CliRunner().invoke(app, ["train-motion", "--config", str(bad)])
    assert r.exit_code == 2 and "modle" in r.stderr and str(bad) in r.stderr  # one error line, no traceback


def test_tune_objective(bench_root):
    from hrc_planner.motion.tune_objective import astgcn_objective

    params = {"lr": 1e-3, "batch_size": 8, "layers": 1, "dropout": 0.0, "channels": 8}
    v = astgcn_objective(params, seed=0, data_root=bench_root.parent, max_steps=2)
    assert np.isfinite(v) and v > 0
    assert astgcn_objective(params, seed=0, data_root=bench_root.parent, max_steps=2) == pytest.approx(v)
    with pytest.raises(ValueError):
        astgcn_objective({"learning_rate": 1.0}, seed=0, data_root=bench_root.parent)


@pytest.mark.parametrize(("params_steps", "max_steps", "trained"), [(None, None, 300), (None, 1200, 1200), (None, 7, 7), (50, 1200, 50), (5000, 1200, 1200), (40, None, 40)])
def test_tune_objective_trains_max_steps_steps(monkeypatch, bench_root, params_steps, max_steps, trained):
    # a multi-fidelity promotion passes max_steps=1200 to configurations tuned at 300: they train 1200
    import hrc_planner.motion.tune_objective as tob

    seen = []
    monkeypatch.setattr(tob, "train", lambda cfg, ds, progress: seen.append(cfg.optim.steps) or {"val": {"average": {"80": 1.0}}})
    monkeypatch.setattr(tob, "val_score", lambda avg: 1.0)
    params = {"lr": 1e-3, "batch_size": 8, "layers": 1, "dropout": 0.0, "channels": 8}
    if params_steps is not None:
        params["steps"] = params_steps
    tob.astgcn_objective(params, seed=0, data_root=bench_root.parent, max_steps=max_steps)
    assert seen == [trained]


def test_wide_tune_objective_uses_the_long_run_practices_and_caps_parameters(bench_root):
    from hrc_planner.tuning.objectives import ASTGCN_WIDE_SPACE, make_objective

    obj = make_objective("astgcn-wide", data_root=str(bench_root.parent), max_steps=2)
    assert obj.space is ASTGCN_WIDE_SPACE and obj.max_params == 300_000
    assert {p.name for p in obj.space.params} == {"lr", "batch_size", "layers", "dropout", "channels"}
    small = {"lr": 1e-3, "batch_size": 8, "layers": 1, "dropout": 0.1, "channels": 8}
    v = obj(small, seed=0)
    assert np.isfinite(v) and v > 0
    assert obj({**small, "layers": 12, "channels": 64}, seed=0) == float("inf")  # > 0.3 M parameters, not trained
