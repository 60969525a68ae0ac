"""`MotionPredictorSystem`: any `MotionPredictor` as a Drake LeafSystem.

A periodic update at the predictor rate (25 Hz by default) pushes the observed skeleton into
a ring buffer sampled every `frame_dt`, runs the predictor and stores the `PredictedMotion` in
abstract state; the output port only returns that state. The prediction carries the predictor's
calibrated spread (`hrc_planner/motion/spread.py`): per lead time and joint, the 1-sigma radius
of its held-out residual.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from hrc_planner.motion.predictor import MotionPredictor, ZeroVelocityPredictor
from hrc_planner.motion.spread import ShippedSpreadModel, SpreadModel
from hrc_planner.motion.types import PredictedMotion
from hrc_planner.skeleton.frame import SkeletonFrame


class MotionPredictorSystem(LeafSystem):
    """Observed skeleton in, predicted joint trajectory out.

    Input port `observed_skeleton`: abstract `SkeletonFrame` (NaN where occluded).
    Output port `predicted_motion`: abstract `PredictedMotion` with absolute times
    t + frame_dt * (1..horizon) from the last update time t.

    Args:
        predictor: a `MotionPredictor` (history, horizon, frame_dt, predict()).
        joint_names: the skeleton's joint names.
        rate_hz: update rate; the ring buffer is sampled at 1 / predictor.frame_dt, so the
            rate should divide evenly (25 Hz for 40 ms frames).
        spread: the `SpreadModel` whose [horizon, J] sigma every prediction carries as its
            `spread`; "auto" (the default): the one shipped for the predictor
            (`ShippedSpreadModel`) where it covers these joint names, else none (and, while
            the history is not yet full and the latest observation is held, the one shipped
            for zero_velocity); None: none.
    Raises:
        ValueError when a given spread model lacks one of the joint names.
    """

    def __init__(self, predictor: MotionPredictor, joint_names: tuple[str, ...], rate_hz: float = 25.0,
                 spread: SpreadModel | str | None = "auto"):  # fmt: skip
        super().__init__()
        if rate_hz <= 0:
            raise ValueError("rate_hz must be > 0")
        self.predictor = predictor
        self.joint_names = tuple(joint_names)
        J = len(self.joint_names)
        self.period = 1.0 / rate_hz
        self.spread = self._Spread(spread, predictor)
        self._hold_spread = self.spread
        if isinstance(spread, str) and self.spread is not None:
            hold = ZeroVelocityPredictor(predictor.horizon, predictor.frame_dt, predictor.history)
            self._hold_spread = self._Spread(spread, hold)
            if self._hold_spread is None:
                self._hold_spread = self.spread
        self._input = self.DeclareAbstractInputPort(
            "observed_skeleton", AbstractValue.Make(SkeletonFrame())
        )
        empty = PredictedMotion(
            times=np.zeros(1), joints=np.full((1, J, 3), np.nan), joint_names=self.joint_names,
            model=predictor.name,
        )  # fmt: skip
        # State: ring buffer [history, J, 3] (NaN until filled), its last sample time, output.
        self._buffer = self.DeclareAbstractState(
            AbstractValue.Make(np.full((predictor.history, J, 3), np.nan))
        )
        self._last = self.DeclareAbstractState(AbstractValue.Make(-np.inf))
        self._prediction = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._Update)
        self.DeclareStateOutputPort("predicted_motion", self._prediction)

    def _Spread(self, spread, predictor) -> np.ndarray | None:
        """[horizon, J] sigma of a spread model at the predictor's lead times, or None."""
        if isinstance(spread, str):
            if spread != "auto":
                raise ValueError(f"spread must be a SpreadModel, 'auto' or None, got {spread!r}")
            spread = ShippedSpreadModel(predictor)
            if spread is None or not set(self.joint_names) <= set(spread.joint_names):
                return None
        elif spread is not None and not isinstance(spread, SpreadModel):
            raise ValueError(f"spread must be a SpreadModel, 'auto' or None, got {type(spread).__name__}")
        if spread is None:
            return None
        lead = predictor.frame_dt * np.arange(1, predictor.horizon + 1)
        return spread.At(lead, self.joint_names)

    def _Update(self, context, state):
        frame: SkeletonFrame = self._input.Eval(context)
        t = context.get_time()
        if frame.joints.shape != (len(self.joint_names), 3):
            raise ValueError(
                f"MotionPredictorSystem expected {len(self.joint_names)} joints, "
                f"got {frame.joints.shape}"
            )
        buf = context.get_abstract_state(self._buffer).get_value()
        last = context.get_abstract_state(self._last).get_value()
        dt = self.predictor.frame_dt
        if t - last >= dt - 1e-9:
            buf = np.concatenate([buf[1:], frame.joints[None]], axis=0)
            state.get_mutable_abstract_state(self._buffer).set_value(buf)
            state.get_mutable_abstract_state(self._last).set_value(t)
        if np.isnan(buf[0]).all():  # not enough history yet: hold the latest observation
            latest = np.where(np.isnan(buf[-1]), np.nan, buf[-1])
            joints = np.repeat(latest[None], self.predictor.horizon, 0)
            spread = self._hold_spread
        else:
            joints = self.predictor.predict(buf)
            spread = self.spread
        times = t + dt * np.arange(1, self.predictor.horizon + 1)
        state.get_mutable_abstract_state(self._prediction).set_value(
            PredictedMotion(times, joints, self.joint_names, spread=spread, model=self.predictor.name)
        )


class OraclePredictorSystem(LeafSystem):
    """The true future of the operator as the 'prediction' (an upper bound for the study); its
    spread is zero (it makes no error).

    Input ports (only with `future` None):
        operator_plan: abstract, an object whose `poses(times [H])` gives [H, J, 3] the true
            joint positions at those times (the simulated operator as it is at the update, e.g.
            `OperatorSource`'s `operator_plan` output).

    Args:
        future: callable(times [H]) -> [H, J, 3], the true joint positions at those times; None
            reads them from the `operator_plan` input.
        joint_names: the skeleton's joint names.
        horizon, frame_dt, rate_hz: as for MotionPredictorSystem.
    """

    def __init__(self, future: Optional[Callable[[np.ndarray], np.ndarray]], joint_names, horizon=25,
                 frame_dt=0.04, rate_hz=25.0):  # fmt: skip
        super().__init__()
        self.future = future
        self._plan = None
        if future is None:
            self._plan = self.DeclareAbstractInputPort("operator_plan", AbstractValue.Make(object()))
        self.joint_names = tuple(joint_names)
        self.horizon, self.frame_dt = horizon, frame_dt
        J = len(self.joint_names)
        empty = PredictedMotion(np.zeros(1), np.zeros((1, J, 3)), self.joint_names, model="oracle")
        self._prediction = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._Update)
        self.DeclareStateOutputPort("predicted_motion", self._prediction)

    def _Update(self, context, state):
        times = context.get_time() + self.frame_dt * np.arange(1, self.horizon + 1)
        spread = np.zeros((self.horizon, len(self.joint_names)))
        future = self.future if self._plan is None else self._plan.Eval(context).poses
        state.get_mutable_abstract_state(self._prediction).set_value(
            PredictedMotion(times, future(times), self.joint_names, spread=spread, model="oracle")
        )
