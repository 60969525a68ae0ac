"""The prediction's spread: a calibrated per-horizon, per-joint residual model.

For a predictor, the residual of joint j at lead time t_h is the distance between its predicted
and its true position, r[h, j] = |x_pred - x_true|. A `SpreadModel` holds, per lead time and
joint, the 1-sigma radius `sigma[h, j]` [m] of an isotropic 3-D Gaussian whose 90 % ball has the
radius of the residual's empirical 90 % quantile on held-out calibration windows:

    sigma[h, j] = q90(r[:, h, j]) / Z90,   Z90 = sqrt(chi2_3.ppf(0.9)) = 2.500

so that the *nominal 90 % band* of a prediction, the ball of radius Z90 * sigma about it, holds
the true position 90 % of the time on the calibration data (a split-conformal bound per horizon
and joint; the Gaussian only names the scale). `sigma` is made non-decreasing along the horizon
(a running maximum), so a later lead time never claims less uncertainty than an earlier one.

A model is a small JSON file (`spread.json`) beside the predictor's weights, or under
`models/weights/<predictor name>/` for the parameter-free baselines; `bench/calibration.py`
estimates it and reports the coverage on other held-out operators.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from hrc_planner.errors import InputError, JsonText, WriteTextAtomic
from hrc_planner.paths import WEIGHTS_DIR

QUANTILE = 0.9
# sqrt of the 90 % quantile of chi-square with 3 degrees of freedom: the radius, in sigmas, of
# the 90 % ball of an isotropic 3-D Gaussian.
Z90 = math.sqrt(6.251388631170325)
SPREAD_FILE = "spread.json"


@dataclass
class SpreadModel:
    """Per-horizon, per-joint 1-sigma radius of a predictor's residual.

    Attributes:
        predictor: the predictor's name (as `PredictedMotion.model`).
        lead_times: [H] lead times [s] after the last observation, increasing, > 0.
        sigma: [H, J] 1-sigma radius [m], finite, >= 0, non-decreasing along H.
        joint_names: the J joint names.
        quantile, z: the calibrated quantile and its radius in sigmas (QUANTILE, Z90).
        calibration: what it was estimated on (free-form, written to the file).
    """

    predictor: str
    lead_times: np.ndarray
    sigma: np.ndarray
    joint_names: tuple[str, ...]
    quantile: float = QUANTILE
    z: float = Z90
    calibration: dict = field(default_factory=dict)

    def __post_init__(self):
        self.lead_times = np.asarray(self.lead_times, dtype=float)
        self.sigma = np.asarray(self.sigma, dtype=float)
        self.joint_names = tuple(self.joint_names)
        h = self.lead_times.shape
        if self.lead_times.ndim != 1 or not h[0]:
            raise ValueError(f"SpreadModel.lead_times must be [H] with H >= 1, got {self.lead_times.shape}")
        if np.any(~np.isfinite(self.lead_times)) or self.lead_times[0] <= 0 or np.any(np.diff(self.lead_times) <= 0):
            raise ValueError("SpreadModel.lead_times must be finite, > 0 and strictly increasing")
        if self.sigma.shape != (h[0], len(self.joint_names)):
            raise ValueError(f"SpreadModel.sigma must be [H={h[0]}, J={len(self.joint_names)}], got {self.sigma.shape}")
        if np.any(~np.isfinite(self.sigma)) or np.any(self.sigma < 0):
            raise ValueError("SpreadModel.sigma must be finite and >= 0")
        if np.any(np.diff(self.sigma, axis=0) < -1e-12):
            raise ValueError("SpreadModel.sigma must not decrease along the horizon")
        if not (0 < self.quantile < 1 and self.z > 0):
            raise ValueError("SpreadModel.quantile must be in (0, 1) and z > 0")

    def At(self, lead_times, joint_names=None) -> np.ndarray:
        """[H', J'] sigma at `lead_times` [H'] (s after the last observation) for `joint_names`
        (default: the model's own order). Linear in lead time from 0 at 0 to the first
        calibrated lead; beyond the last one, the last row grows in proportion to lead time.

        Raises:
            ValueError for a negative or non-finite lead time, or a joint the model lacks.
        """
        t = np.asarray(lead_times, dtype=float)
        if t.ndim != 1 or np.any(~np.isfinite(t)) or np.any(t < 0):
            raise ValueError(f"lead_times must be [H] finite and >= 0, got {lead_times!r}")
        names = self.joint_names if joint_names is None else tuple(joint_names)
        missing = [n for n in names if n not in self.joint_names]
        if missing:
            raise ValueError(f"the {self.predictor} spread model has no joint(s) {missing}")
        cols = [self.joint_names.index(n) for n in names]
        s = self.sigma[:, cols]
        lt = np.concatenate([[0.0], self.lead_times])
        rows = np.concatenate([np.zeros((1, len(cols))), s])
        out = np.stack([np.interp(t, lt, rows[:, k]) for k in range(len(cols))], axis=1)
        beyond = t > lt[-1]
        out[beyond] = s[-1][None] * (t[beyond] / lt[-1])[:, None]
        return out

    # -- file ------------------------------------------------------------------------------
    def ToDict(self) -> dict:
        return {
            "predictor": self.predictor,
            "quantity": "sigma: 1-sigma radius [m] of an isotropic 3-D Gaussian whose "
            f"{self.quantile:.0%} ball (radius z * sigma) matches the held-out residual's {self.quantile:.0%} quantile",
            "quantile": self.quantile,
            "z": self.z,
            "lead_times_s": [round(float(x), 6) for x in self.lead_times],
            "joint_names": list(self.joint_names),
            "sigma_m": [[round(float(x), 6) for x in row] for row in self.sigma],
            "calibration": self.calibration,
        }

    def Save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        WriteTextAtomic(path, JsonText(self.ToDict(), indent=1) + "\n")
        return path


def LoadSpreadModel(path: str | Path) -> SpreadModel:
    """A `SpreadModel` from its JSON file.

    Raises:
        InputError naming the file when it is missing, not JSON, or malformed.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such spread file") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: not a spread JSON file ({err})") from None
    try:
        return SpreadModel(
            predictor=str(d["predictor"]), lead_times=d["lead_times_s"], sigma=d["sigma_m"],
            joint_names=tuple(d["joint_names"]), quantile=float(d.get("quantile", QUANTILE)),
            z=float(d.get("z", Z90)), calibration=d.get("calibration", {}),
        )  # fmt: skip
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{path}: malformed spread model ({type(err).__name__}: {err})") from None


def ShippedSpreadModel(predictor) -> Optional[SpreadModel]:
    """The calibrated spread shipped for `predictor`: `spread.json` in its weights folder (a
    learnt predictor's `weights`), else `models/weights/<name>/spread.json`; None when there is
    none. A file calibrated for another horizon spacing is still usable (`At` interpolates)."""
    weights = getattr(predictor, "weights", None)
    candidates = ([Path(weights) / SPREAD_FILE] if weights is not None and Path(weights).is_dir() else [])
    candidates.append(WEIGHTS_DIR / str(predictor.name) / SPREAD_FILE)
    for path in candidates:
        if path.is_file():
            model = LoadSpreadModel(path)
            if model.predictor != predictor.name:
                raise InputError(f"{path}: spread calibrated for {model.predictor!r}, not {predictor.name!r}")
            return model
    return None


# -- calibration ---------------------------------------------------------------------------
def Residuals(predicted: np.ndarray, true: np.ndarray) -> np.ndarray:
    """[N, H, J] distances between predicted and true positions, both [N, H, J, 3] (metres).

    Raises:
        ValueError on mismatched shapes or a non-finite position.
    """
    p, y = np.asarray(predicted, dtype=float), np.asarray(true, dtype=float)
    if p.shape != y.shape or p.ndim != 4 or p.shape[-1] != 3:
        raise ValueError(f"predicted {p.shape} and true {y.shape} must both be [N, H, J, 3]")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(y))):
        raise ValueError("predicted and true positions must be finite")
    return np.linalg.norm(p - y, axis=-1)


def Calibrate(residuals: np.ndarray, lead_times, joint_names, predictor: str, *, quantile: float = QUANTILE,
              calibration: dict | None = None) -> SpreadModel:  # fmt: skip
    """The `SpreadModel` of residual radii [N, H, J] (module docstring): the per-(h, j)
    empirical `quantile` (the next-higher order statistic, the split-conformal choice) over Z
    for that quantile, then a running maximum along H."""
    r = np.asarray(residuals, dtype=float)
    if r.ndim != 3 or r.shape[0] < 1:
        raise ValueError(f"residuals must be [N >= 1, H, J], got {r.shape}")
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError("residuals must be finite distances >= 0")
    if not 0 < quantile < 1:
        raise ValueError("quantile must be in (0, 1)")
    from scipy.stats import chi2

    z = math.sqrt(float(chi2.ppf(quantile, 3)))
    n = r.shape[0]
    level = min(1.0, math.ceil((n + 1) * quantile) / n)
    q = np.quantile(r, level, axis=0, method="higher")  # [H, J]
    sigma = np.maximum.accumulate(q / z, axis=0)
    info = {"windows": int(n), **(calibration or {})}
    return SpreadModel(predictor, lead_times, sigma, joint_names, quantile, z, info)


def Coverage(residuals: np.ndarray, sigma: np.ndarray, z: float = Z90) -> np.ndarray:
    """[H] share of residual radii [N, H, J] inside the nominal band (radius z * sigma [H, J]),
    over windows and joints."""
    r = np.asarray(residuals, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if r.ndim != 3 or s.shape != r.shape[1:]:
        raise ValueError(f"residuals [N, H, J] {r.shape} and sigma [H, J] {s.shape} do not match")
    return (r <= z * s[None]).mean(axis=(0, 2))
