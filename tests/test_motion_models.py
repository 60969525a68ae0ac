"""Motion networks: shapes, ablations, weights round trip, a tiny training run, resume."""

import numpy as np
import pytest
import torch

from hrc_planner.motion.astgcn import ASTGCN, ASTGCNConfig
from hrc_planner.motion.data import make_protocol, windows_from_sequences
from hrc_planner.motion.evaluate import evaluate_windows
from hrc_planner.motion.forecaster import MODELS, Forecaster, make_model_config
from hrc_planner.motion.train import DataConfig, MotionDataset, OptimConfig, TrainConfig, train
from hrc_planner.skeleton.joints import PICKING_21_PARENTS, adjacency


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _n(m):
    return sum(p.numel() for p in m.parameters())


def test_paper_settings_size():
    n = _n(ASTGCN(ASTGCNConfig()))
    assert 0.2e6 < n < 0.3e6  # about 0.24 M at the paper's settings


@pytest.mark.parametrize("name", [m for m in MODELS])
def test_shapes_and_start_near_last_pose(name):
    torch.manual_seed(0)
    f = Forecaster(name, make_model_config(name, n_joints=5, input_n=10, output_n=25)).eval()
    x = torch.randn(3, 10, 5, 3)
    y = f(x)
    assert y.shape == (3, 25, 5, 3)
    if name != "stsgcn" and name != "constant-velocity":  # zero-initialised output layers
        torch.testing.assert_close(y, x[:, -1:].expand_as(y), atol=1e-4, rtol=0)


def test_ablations_remove_their_parts():
    full = ASTGCN(ASTGCNConfig.ablation("E", channels=16, layers=2))
    parts = {k: ASTGCN(ASTGCNConfig.ablation(k, channels=16, layers=2)) for k in "ABCD"}
    assert parts["A"].units[0].spatial is None and full.units[0].spatial is not None
    assert parts["B"].units[0].temporal is None
    assert parts["C"].units[0].spatial.static is None and parts["C"].units[0].temporal.static is None
    assert parts["D"].units[0].spatial.enhance is None
    for m in parts.values():
        assert _n(m) < _n(full)
        assert m(torch.randn(2, 10, 25, 3)).shape == (2, 25, 25, 3)
    with pytest.raises(ValueError):
        ASTGCNConfig.ablation("F")
    with pytest.raises(ValueError):
        ASTGCNConfig(use_asfgc=False, use_dtgc=False)


def test_linear_skip_starts_at_the_last_pose_and_can_extrapolate_at_constant_velocity():
    torch.manual_seed(0)
    m = ASTGCN(ASTGCNConfig(n_joints=5, channels=8, layers=1, linear_skip=True)).eval()
    t = torch.arange(10.0)[None, :, None, None]
    v = torch.randn(2, 1, 5, 3)
    x = torch.randn(2, 1, 5, 3) + t * v  # each joint moving at its own constant velocity
    with torch.no_grad():
        torch.testing.assert_close(m(x), x[:, -1:].expand(2, 25, 5, 3), atol=1e-4, rtol=0)  # zero at the start
        w = torch.zeros(25, 10)
        w[:, 8] = -torch.arange(1.0, 26.0)  # x_{T-2} - x_last = -v: out_k = x_last + k v
        m.skip.weight.copy_(w)
        expected = x[:, -1:] + torch.arange(1.0, 26.0)[None, :, None, None] * v
        torch.testing.assert_close(m(x), expected, atol=1e-3, rtol=1e-4)
    assert _n(m) - _n(ASTGCN(ASTGCNConfig(n_joints=5, channels=8, layers=1))) == 250


def test_static_prior_is_the_skeleton():
    adj = adjacency(PICKING_21_PARENTS)
    m = ASTGCN(ASTGCNConfig(n_joints=21, channels=8, layers=1, adjacency=adj.tolist()))
    d = adj.sum(1)
    expected = adj / np.sqrt(d[:, None] * d[None, :])
    np.testing.assert_allclose(m.units[0].spatial.static[0].detach().numpy(), expected, atol=1e-6)


def test_masked_input_path_with_nan_joints():
    torch.manual_seed(0)
    f = Forecaster("astgcn", make_model_config("astgcn", n_joints=21, channels=8, layers=1), center="last_root").eval()
    x = torch.randn(4, 10, 21, 3)
    x[0, :, 3] = float("nan")  # never seen
    x[1, 5:, :6] = float("nan")  # hidden in the last frames
    x[2, :, 0] = float("nan")  # the root itself
    x[3, 2] = float("nan")  # a whole frame
    y = f(x)
    assert torch.isfinite(y).all()


def _tiny_dataset(n_joints=4):
    rng = np.random.default_rng(0)
    t = np.arange(400) / 25.0
    seqs = []
    for _ in range(3):
        phase = rng.uniform(0, 6, size=(n_joints, 3))
        freq = rng.uniform(0.5, 1.5, size=(n_joints, 3))
        seqs.append((100 * np.sin(2 * np.pi * freq * t[:, None, None] + phase)).astype(np.float32))
    p = make_protocol("all", units="mm", subsample=0)
    w = windows_from_sequences(seqs[:2], p)
    v = windows_from_sequences([seqs[2][::7]], p)
    parents = (-1,) + tuple(range(n_joints - 1))
    return MotionDataset(w, {"held_out": v}, p, tuple(f"j{i}" for i in range(n_joints)), parents)


def _cfg(tmp_path, steps, name="astgcn", lr=3e-3, **kw):
    mc = {"channels": 8, "layers": 1, "reduce_dim": 4} if name == "astgcn" else {}
    return TrainConfig(
        name="tiny", model=name, model_config=mc, data=DataConfig(), out_dir=str(tmp_path),
        optim=OptimConfig(lr=lr, batch_size=16, steps=steps, warmup_steps=5), checkpoint_every=10,
        eval_every=1000, **kw,
    )  # fmt: skip


def test_tiny_training_loss_falls_and_weights_round_trip(tmp_path):
    ds = _tiny_dataset()
    res = train(_cfg(tmp_path / "a", 80, mask_prob=0.5, lr=1e-2), ds, progress=False)
    f = Forecaster.load(res["weights"])
    p = ds.protocol
    before = evaluate_windows(Forecaster("zero-velocity", make_model_config("zero-velocity", n_joints=4)), {"t": ds.train}, p)
    after = evaluate_windows(f, {"t": ds.train}, p)  # the untrained model predicts the last pose
    assert after["average"]["1000"] < 0.8 * before["average"]["1000"]
    x = torch.as_tensor(ds.val["held_out"].inputs[:5])
    y = f(x)
    assert not torch.allclose(y, x[:, -1:].expand_as(y), atol=1.0)  # the model learnt to move
    assert f.metadata["seed"] == 0 and f.metadata["train_config"]["model"] == "astgcn"
    y2 = Forecaster.load(tmp_path / "a" / "weights" / "model.safetensors")(x)
    torch.testing.assert_close(y, y2)


def test_resume_matches_an_uninterrupted_run(tmp_path):
    ds = _tiny_dataset()
    train(_cfg(tmp_path / "full", 20, name="simlpe"), ds, progress=False)
    train(_cfg(tmp_path / "cut", 20, name="simlpe"), ds, progress=False, stop_at=10)
    res = train(_cfg(tmp_path / "cut", 20, name="simlpe"), ds, progress=False)  # resumes at step 10
    assert res["steps"] == 20
    a = Forecaster.load(tmp_path / "full" / "weights").state_dict()
    b = Forecaster.load(tmp_path / "cut" / "weights").state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-5, rtol=1e-4)


def test_config_validation():
    with pytest.raises(ValueError):
        TrainConfig(model="zero-velocity")
    with pytest.raises(ValueError):
        TrainConfig(model="simlpe", ablation="A")
    with pytest.raises(ValueError):
        OptimConfig(lr=0)
    with pytest.raises(ValueError):
        make_model_config("astgcn", width=3)
