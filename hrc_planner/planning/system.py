"""`PlannerSystem`: the planner core (planning/core.py) as a Drake LeafSystem.

The adapter only: it declares the ports, reads them into an `Observation`, and runs one
periodic unrestricted update (default 10 Hz) that calls `PlannerCore.Step`. Every mutable thing
lives in the Context's abstract state (`PlannerState`: task mode, target, references, plan,
IK cache, diagnostics); the output ports only sample it at the context time (the manipulation
course's `Planner` pattern), so a second Context or a re-initialised Simulator starts afresh.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from hrc_planner.planning.core import PlannerCore
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.settings import PlannerConfig
from hrc_planner.planning.types import Diagnostics, Mode, MushroomStatus, Observation, Plan, PlannerState
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import PredictedMotion, SkeletonFrame

__all__ = ["PlannerSystem", "PlannerConfig", "PlannerState", "Mode", "MushroomStatus", "Diagnostics"]


class PlannerSystem(LeafSystem):
    """Receding-horizon rendezvous/picking planner.

    Input ports:
        robot_state: [q (n_r), v (n_r)] of the robot model instance (arm first, then fingers).
        predicted_motion: abstract `PredictedMotion` of the operator (unconnected: no operator).
        operator_skeleton: abstract `SkeletonFrame` (observed; NaN where occluded).
        grasp_candidates: abstract list[`GraspCandidate`].
        mushroom_caps: [N, 4] cap centres (x, y, z) and radii in world.
        mushroom_status: abstract np.ndarray[int] [N] (`MushroomStatus` values).
    Output ports:
        desired_state: [q_d, v_d] for the robot model instance (fingers hold).
        desired_acceleration: [n_r] the plan's arm acceleration (fingers 0), for feed-forward.
        gripper_command: [close (0/1), opening (m), force (N)].
        plan: abstract `Plan`.
        detach_request: abstract Optional[int], the mushroom the gripper is pulling off.
        diagnostics: abstract `Diagnostics` (ticks, solve and IK times, status).

    Args:
        model, body_model, settings, q_home, X_WDrop, mushroom_geometries, grip_forces,
            carry_forces, crate_box, carry_accelerations: those of `PlannerCore`.
        num_robot_positions: n_r, positions of the robot model instance.
        finger_indices: the two finger positions within the robot instance's positions.
    """

    def __init__(
        self,
        model: PlanningModel,
        body_model: CapsuleBodyModel,
        settings: PlannerConfig,
        *,
        q_home: np.ndarray,
        X_WDrop: RigidTransform,
        num_robot_positions: int,
        finger_indices: tuple[int, int],
        mushroom_geometries: Optional[Sequence] = None,
        grip_forces: Optional[Sequence[float]] = None,
        carry_forces: Optional[Sequence[float]] = None,
        crate_box: Optional[tuple] = None,
        carry_accelerations: Optional[Sequence[float]] = None,
    ):
        super().__init__()
        self.core = PlannerCore(
            model, body_model, settings, q_home=q_home, X_WDrop=X_WDrop,
            mushroom_geometries=mushroom_geometries, grip_forces=grip_forces, carry_forces=carry_forces,
            crate_box=crate_box, carry_accelerations=carry_accelerations,
        )  # fmt: skip
        self.settings = settings
        self.n = self.core.n
        self.nr = num_robot_positions
        self.finger_indices = tuple(finger_indices)
        self.dt = self.core.dt

        self.robot_state = self.DeclareVectorInputPort("robot_state", 2 * num_robot_positions)
        self.predicted = self.DeclareAbstractInputPort(
            "predicted_motion", AbstractValue.Make(PredictedMotion(np.zeros(1), np.zeros((1, 1, 3)), ("x",)))
        )
        self.skeleton = self.DeclareAbstractInputPort("operator_skeleton", AbstractValue.Make(SkeletonFrame()))
        self.grasps = self.DeclareAbstractInputPort("grasp_candidates", AbstractValue.Make([]))
        self.caps = self.DeclareAbstractInputPort("mushroom_caps", AbstractValue.Make(np.zeros((0, 4))))
        self.status = self.DeclareAbstractInputPort("mushroom_status", AbstractValue.Make(np.zeros(0, int)))
        self.tops = self.DeclareAbstractInputPort("mushroom_tops", AbstractValue.Make(np.zeros(0)))
        self._state = self.DeclareAbstractState(AbstractValue.Make(PlannerState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / settings.rate_hz, 0.0, self._Update)
        self.DeclareVectorOutputPort("desired_state", 2 * num_robot_positions, self._CalcDesiredState)
        self.DeclareVectorOutputPort(
            "desired_acceleration", num_robot_positions, self._CalcDesiredAcceleration,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._state)},
        )  # fmt: skip
        self.DeclareVectorOutputPort("gripper_command", 3, self._CalcGripper)
        self.DeclareAbstractOutputPort(
            "plan", lambda: AbstractValue.Make(Plan(np.zeros(1), np.zeros((1, self.n)), np.zeros(self.n))),
            self._CalcPlan,
        )
        self.DeclareAbstractOutputPort("detach_request", lambda: AbstractValue.Make(None), self._CalcDetach)
        self.DeclareAbstractOutputPort("diagnostics", lambda: AbstractValue.Make(Diagnostics()), self._CalcDiagnostics)

    # ------------------------------------------------------------------ state
    def state(self, context) -> PlannerState:
        """The planner state held in `context` (read only: a tick replaces it)."""
        return context.get_abstract_state(self._state).get_value()

    def Observe(self, context) -> Observation:
        """The tick's observation from the input ports."""
        x = self.robot_state.Eval(context)
        return Observation(
            time=context.get_time(), q=x[: self.n], fingers=x[list(self.finger_indices)],
            prediction=self.predicted.Eval(context) if self.predicted.HasValue(context) else None,
            skeleton=self.skeleton.Eval(context) if self.skeleton.HasValue(context) else None,
            grasps=self.grasps.Eval(context), caps=self.caps.Eval(context), status=self.status.Eval(context),
            tops=self.tops.Eval(context) if self.tops.HasValue(context) else np.zeros(0),
        )  # fmt: skip

    def Tick(self, context) -> None:
        """Runs one planner update on `context` in place, at `context.get_time()` (for
        kinematic closed loops and tests that drive the planner without a Simulator; the
        periodic event runs the same update)."""
        self._Update(context, context.get_mutable_state())

    def _Initialize(self, context, state):
        q = self.robot_state.Eval(context)[: self.n]
        state.get_mutable_abstract_state(self._state).set_value(self.core.Initialize(q))

    def _Update(self, context, state):
        st = self.core.Step(self.state(context), self.Observe(context))
        state.get_mutable_abstract_state(self._state).set_value(st)

    # ------------------------------------------------------------------ outputs
    def _CalcDesiredState(self, context, output):
        st = self.state(context)
        x = self.robot_state.Eval(context)
        q_d, v_d = x[: self.nr].copy(), np.zeros(self.nr)
        if st.trajectory is not None:
            t = context.get_time()
            q_d[: self.n] = st.trajectory.value(t)[:, 0]
            if t < st.trajectory.end_time():
                v_d[: self.n] = st.trajectory.EvalDerivative(t, 1)[:, 0]
        output.SetFromVector(np.concatenate([q_d, v_d]))

    def _CalcDesiredAcceleration(self, context, output):
        st = self.state(context)
        a = np.zeros(self.nr)
        t = context.get_time()
        if st.trajectory is not None and t < st.trajectory.end_time():
            a[: self.n] = st.trajectory.EvalDerivative(t, 2)[:, 0]
        output.SetFromVector(a)

    def _CalcGripper(self, context, output):
        output.SetFromVector(np.asarray(self.state(context).gripper))

    def _CalcPlan(self, context, output):
        st = self.state(context)
        if st.plan is not None:
            output.set_value(st.plan)

    def _CalcDetach(self, context, output):
        output.set_value(self.state(context).detach_request)

    def _CalcDiagnostics(self, context, output):
        output.set_value(self.state(context).diagnostics)
