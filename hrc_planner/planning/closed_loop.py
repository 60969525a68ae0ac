"""A kinematic closed loop around `PlannerSystem`: no physics, the arm follows the plan exactly.

Each tick the robot state fed to the planner is the commanded trajectory (position and
velocity) at that time, and the fingers sit where the gripper command puts them (closed on a
stipe of `stipe_width` when they close on something, fully closed otherwise). Used by the
planner tests and `bench/planner.py`; the physics closed loop is `hrc_planner.sim.run`.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from hrc_planner.planning.system import PlannerState, PlannerSystem
from hrc_planner.planning.types import Plan


class KinematicLoop:
    """Steps one `PlannerSystem` through its own context.

    Args:
        planner: the planner (its inputs are fixed on a context of its own).
        q0: [n] initial arm configuration [rad].
        holds_something: callable() -> bool, whether closing fingers close on an object
            (None: always).
        stipe_width: jaw gap when closed on an object [m].
    """

    def __init__(
        self,
        planner: PlannerSystem,
        q0: np.ndarray,
        *,
        holds_something: Optional[Callable[[], bool]] = None,
        stipe_width: float = 0.012,
    ):
        self.planner = planner
        self.context = planner.CreateDefaultContext()
        self.q0 = np.asarray(q0, dtype=float)
        self.holds_something = holds_something or (lambda: True)
        self.stipe_width = stipe_width
        self._SetRobot(self.q0, np.zeros(planner.n), (0.04, 0.04))

    def _SetRobot(self, q_arm, v_arm, fingers) -> None:
        p = self.planner
        q = np.zeros(p.nr)
        v = np.zeros(p.nr)
        q[: p.n], v[: p.n] = q_arm, v_arm
        q[list(p.finger_indices)] = fingers
        p.GetInputPort("robot_state").FixValue(self.context, np.concatenate([q, v]))

    def SetInputs(self, *, predicted=None, skeleton=None, grasps=None, caps=None, status=None) -> None:
        """Fixes the given input ports (the others keep their values)."""
        p, c = self.planner, self.context
        for name, value in (
            ("predicted_motion", predicted), ("operator_skeleton", skeleton),
            ("grasp_candidates", grasps), ("mushroom_caps", caps), ("mushroom_status", status),
        ):  # fmt: skip
            if value is not None:
                p.GetInputPort(name).FixValue(c, value)

    @property
    def state(self) -> PlannerState:
        return self.context.get_abstract_state(0).get_value()

    def Commanded(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Commanded arm position and velocity [n] at time t (the initial pose before any plan)."""
        traj = self.state.trajectory
        if traj is None:
            return self.q0.copy(), np.zeros(self.planner.n)
        q = traj.value(t)[:, 0]
        v = traj.EvalDerivative(t, 1)[:, 0] if t < traj.end_time() else np.zeros(self.planner.n)
        return q, v

    def Step(self, t: float) -> Optional[Plan]:
        """Runs the planner tick at time t [s] with the arm where the last plan put it."""
        q, v = self.Commanded(t)
        close, opening, _ = self.state.gripper
        if close > 0.5:
            w = self.stipe_width if self.holds_something() else 0.0
            fingers = (0.5 * w, 0.5 * w)
        else:
            fingers = (0.5 * opening, 0.5 * opening)
        self._SetRobot(q, v, fingers)
        self.context.SetTime(float(t))
        self.planner.Tick(self.context)
        return self.state.plan
