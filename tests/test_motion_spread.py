"""The prediction's spread: the calibrated residual model, the shipped files, the predictor
system's output and the capsules the planner widens by it."""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hrc_planner.errors import InputError
from hrc_planner.motion.predictor import ConstantVelocityPredictor, ZeroVelocityPredictor
from hrc_planner.motion.spread import Z90, Calibrate, Coverage, LoadSpreadModel, Residuals, ShippedSpreadModel, SpreadModel
from hrc_planner.motion.system import MotionPredictorSystem, OraclePredictorSystem
from hrc_planner.skeleton.frame import PredictedMotion, SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21


def _Model(sigma=((0.01, 0.02), (0.03, 0.04)), lead=(0.1, 0.2)):
    return SpreadModel("p", lead, sigma, ("a", "b"))


def test_z90_is_the_chi3_quantile():
    from scipy.stats import chi2

    assert Z90 == pytest.approx(np.sqrt(chi2.ppf(0.9, 3)))
    assert Z90 == pytest.approx(2.5003, abs=1e-4)


def test_calibrate_hand_computed():
    # 10 windows, 2 lead times, 1 joint: radii 1..10 and 10..1 reversed at h=1 (same set).
    r = np.stack([np.arange(1.0, 11.0), np.arange(10.0, 0.0, -1.0) * 0.5], axis=1)[:, :, None]
    m = Calibrate(r, [0.04, 0.08], ("j",), "p")
    # level = ceil(11 * 0.9) / 10 = 1.0: the largest radius; then the running maximum.
    np.testing.assert_allclose(m.sigma[:, 0], [10.0 / Z90, 10.0 / Z90])
    r2 = np.arange(1.0, 101.0)[:, None, None]  # 100 windows: level ceil(101 * .9) / 100 = 0.91
    m2 = Calibrate(r2, [0.04], ("j",), "p")
    assert m2.sigma[0, 0] == pytest.approx(np.quantile(r2[:, 0, 0], 0.91, method="higher") / Z90)
    assert m2.calibration["windows"] == 100


def test_calibrated_band_covers_ninety_percent_of_fresh_gaussian_residuals():
    rng = np.random.default_rng(0)
    scale = np.array([[0.01, 0.05], [0.02, 0.08], [0.04, 0.1]])  # [H, J] per-axis sigma
    def radii(n):
        return np.linalg.norm(rng.normal(size=(n, 3, 2, 3)) * scale[None, :, :, None], axis=-1)

    m = Calibrate(radii(20000), [0.04, 0.08, 0.12], ("a", "b"), "p")
    np.testing.assert_allclose(m.sigma, scale, rtol=0.05)  # a Gaussian's sigma is recovered
    cov = Coverage(radii(20000), m.sigma, m.z)
    assert cov.shape == (3,) and np.all(np.abs(cov - 0.9) < 0.01)


def test_coverage_hand_computed():
    r = np.array([[[0.1, 0.3]], [[0.2, 0.6]]])  # [N=2, H=1, J=2]
    cov = Coverage(r, np.array([[0.2, 0.2]]) / Z90)
    assert cov.tolist() == [0.5]


def test_residuals_and_calibration_errors():
    with pytest.raises(ValueError, match="must both be"):
        Residuals(np.zeros((2, 3, 4, 3)), np.zeros((2, 3, 4, 2)))
    with pytest.raises(ValueError, match="finite"):
        Residuals(np.full((1, 1, 1, 3), np.nan), np.zeros((1, 1, 1, 3)))
    with pytest.raises(ValueError, match="residuals must be"):
        Calibrate(np.zeros((0, 2, 1)), [0.04, 0.08], ("j",), "p")
    with pytest.raises(ValueError, match="finite distances"):
        Calibrate(-np.ones((3, 1, 1)), [0.04], ("j",), "p")
    with pytest.raises(ValueError, match="Coverage|do not match"):
        Coverage(np.zeros((2, 3, 4)), np.zeros((3, 5)))


def test_spread_model_validation():
    with pytest.raises(ValueError, match="must not decrease"):
        _Model(sigma=((0.02, 0.02), (0.01, 0.04)))
    with pytest.raises(ValueError, match="finite and >= 0"):
        _Model(sigma=((np.nan, 0.02), (0.03, 0.04)))
    with pytest.raises(ValueError, match="strictly increasing"):
        _Model(lead=(0.2, 0.1))
    with pytest.raises(ValueError, match=r"\[H=2, J=2\]"):
        _Model(sigma=((0.01,), (0.02,)))


def test_at_interpolates_and_grows_beyond_the_horizon():
    m = _Model()
    out = m.At([0.0, 0.05, 0.1, 0.15, 0.4], ("b", "a"))
    np.testing.assert_allclose(out[:, 0], [0.0, 0.01, 0.02, 0.03, 0.08])  # 0.04 * 0.4 / 0.2
    np.testing.assert_allclose(out[:, 1], [0.0, 0.005, 0.01, 0.02, 0.06])
    with pytest.raises(ValueError, match="no joint"):
        m.At([0.1], ("c",))
    with pytest.raises(ValueError, match="finite and >= 0"):
        m.At([-0.1])


def test_file_round_trip_and_clear_errors(tmp_path):
    m = _Model()
    back = LoadSpreadModel(m.Save(tmp_path / "spread.json"))
    np.testing.assert_allclose(back.sigma, m.sigma)
    assert back.joint_names == m.joint_names and back.predictor == "p"
    with pytest.raises(InputError, match="no such spread file"):
        LoadSpreadModel(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="bad.json: not a spread JSON"):
        LoadSpreadModel(bad)
    d = m.ToDict()
    d["sigma_m"] = [[0.1]]
    bad.write_text(json.dumps(d))
    with pytest.raises(InputError, match="bad.json: malformed spread model"):
        LoadSpreadModel(bad)
    del d["sigma_m"]
    bad.write_text(json.dumps(d))
    with pytest.raises(InputError, match="KeyError"):
        LoadSpreadModel(bad)


def _Predict(system, t_end=0.6):
    context = system.CreateDefaultContext()
    port = system.GetInputPort("observed_skeleton") if system.num_input_ports() else None
    simulator = Simulator(system, context)
    rng = np.random.default_rng(1)
    base = rng.normal(size=(len(PICKING_21), 3))
    t = 0.0
    while t < t_end - 1e-9:
        if port is not None:
            port.FixValue(context, SkeletonFrame(t, base + 0.1 * t, PICKING_21))
        t = round(t + 0.04, 6)
        simulator.AdvanceTo(t - 1e-6)
    return system.GetOutputPort("predicted_motion").Eval(context)


def _Learnt():
    from hrc_planner.motion.predictor_torch import HumanMotionPredictor

    return HumanMotionPredictor(num_threads=1)


WORKCELL_PREDICTORS = {
    "zero_velocity": lambda: ZeroVelocityPredictor(25, 0.04, 10),
    "constant_velocity": lambda: ConstantVelocityPredictor(25, 0.04, 10),
    "astgcn_picking": _Learnt,
}


@pytest.mark.parametrize("name", sorted(WORKCELL_PREDICTORS))
def test_every_workcell_predictor_carries_a_calibrated_spread(name):
    predictor = WORKCELL_PREDICTORS[name]()
    model = ShippedSpreadModel(predictor)
    assert model is not None and model.joint_names == PICKING_21
    pred = _Predict(MotionPredictorSystem(predictor, PICKING_21))
    s = pred.spread
    assert s is not None and s.shape == (25, len(PICKING_21)) and np.all(np.isfinite(s))
    assert np.all(s > 0) and np.all(np.diff(s, axis=0) >= 0)  # grows with the horizon
    assert np.all(s[-1] > 2 * s[0])
    assert 0.02 < s[-1, PICKING_21.index("r_hand")] < 0.5  # a plausible 1-s hand radius [m]


def test_before_the_history_is_full_the_held_pose_carries_the_zero_velocity_spread():
    system = MotionPredictorSystem(ConstantVelocityPredictor(25, 0.04, 10), PICKING_21)
    early = _Predict(system, t_end=0.12)  # 3 of 10 frames: the latest observation is held
    zero = ShippedSpreadModel(ZeroVelocityPredictor(25, 0.04, 10)).At(0.04 * np.arange(1, 26), PICKING_21)
    np.testing.assert_allclose(early.spread, zero)
    np.testing.assert_allclose(_Predict(system).spread, system.spread)
    assert not np.allclose(system.spread, zero)


def test_oracle_spread_is_zero_and_other_skeletons_get_none():
    pred = _Predict(OraclePredictorSystem(lambda t: np.zeros((len(t), len(PICKING_21), 3)), PICKING_21, 25))
    assert pred.spread.shape == (25, len(PICKING_21)) and not pred.spread.any()
    names = ("a", "b")
    system = MotionPredictorSystem(ConstantVelocityPredictor(5, 0.04, 4, velocity_frames=2), names)
    assert system.spread is None  # the shipped model is for PICKING_21 only
    with pytest.raises(ValueError, match="no joint"):
        MotionPredictorSystem(ConstantVelocityPredictor(5, 0.04, 4, velocity_frames=2), ("x",), spread=_Model())
    with pytest.raises(ValueError, match="'auto' or None"):
        MotionPredictorSystem(ConstantVelocityPredictor(5, 0.04, 4, velocity_frames=2), names, spread="shipped")
    given = MotionPredictorSystem(ConstantVelocityPredictor(2, 0.1, 4, velocity_frames=2), names, spread=_Model())
    np.testing.assert_allclose(given.spread, [[0.01, 0.02], [0.03, 0.04]])


def test_spread_widens_the_capsules_the_planner_sees():
    from hrc_planner.planning.operator_view import OperatorView
    from hrc_planner.skeleton.body import CapsuleBodyModel

    view = OperatorView(CapsuleBodyModel(), spread_window_s=1.0)
    pred = _Predict(MotionPredictorSystem(ConstantVelocityPredictor(25, 0.04, 10), PICKING_21))
    bare = PredictedMotion(pred.times, pred.joints, pred.joint_names, None, pred.model)
    times = pred.times[0] + np.linspace(0.0, 0.8, 9)
    wide = view.Predicted(pred, None, times).capsules
    narrow = view.Predicted(bare, None, times).capsules
    np.testing.assert_allclose(wide.a, narrow.a)
    widen = wide.radius - narrow.radius  # [K+1, C]: per capsule, at each knot time
    # By hand: a capsule is widened by the larger spread of its two end joints at that time.
    hand = view.body.names.index("r_hand")
    wrist, tip = PICKING_21.index("r_wrist"), PICKING_21.index("r_fingertip")
    expected = [max(np.interp(tk, pred.times, pred.spread[:, wrist]), np.interp(tk, pred.times, pred.spread[:, tip]))
                for tk in times]
    np.testing.assert_allclose(widen[:, hand], expected, rtol=1e-9)
    assert np.all(np.diff(widen, axis=0) >= -1e-12)  # the further ahead, the wider
    assert widen[-1, hand] > 0.05 and widen[0, hand] < widen[-1, hand]
    # With the default window the QP's capsules carry the spread 0.4 s ahead, and that beyond.
    held = OperatorView(CapsuleBodyModel()).Predicted(pred, None, times).capsules.radius - narrow.radius
    k = int(np.searchsorted(times - times[0], 0.4 + 1e-9))
    np.testing.assert_allclose(held[:k], widen[:k])
    np.testing.assert_allclose(held[k:], np.repeat(held[k - 1:k], len(times) - k, 0))
