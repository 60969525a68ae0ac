"""Conflicts over a mushroom, the robot's retreats and its cycles, counted from a run's sampled
timelines.

Pure bookkeeping (no Drake), fed by the run loop (`hrc_planner.sim.run.WorldManager`) once per
step with what the planner's plan and the operator's status report (docs/metrics.md):

- A *conflict* is an episode in which the robot's target (`Plan.target_id`) is the mushroom the
  operator is heading for (its current target while it walks to it, reaches for it, hesitates
  over it, grips or twists it: until it is pulled off). An episode over the same mushroom that
  starts again within `debounce_s` of its end is the same episode.
- A *retreat* is a target the planner gives up before it holds it: its target changes away from
  a mushroom (to none or another) while the planner's task mode with that mushroom was one of
  `COMMITTED_MODES` (the task machine then backs out: RETREAT). The reported modes HOLD and
  EVADE mask the task mode (braking, evading), so the last other mode is the one that counts.
  After the pick (CARRY, LOWER, RELEASE) the target ends without a retreat.
- A robot *cycle* (`RobotCycles`) runs from the step the mushroom first becomes the planner's
  target since the robot's last pick to the release of the jaws in the crate. A mushroom given
  up and gone for again after another pick starts its cycle at the second try: no two cycles
  overlap (a revisit counted from its first try held the other pick's cycle too).
"""

from __future__ import annotations

from typing import Optional

# The operator's phases in which it is heading for (or has not yet pulled off) its target.
OPERATOR_HEADING_PHASES = ("walk", "reach", "hesitate", "grip", "twist")
# The planner's task modes in which a target is worked on but not yet held.
COMMITTED_MODES = ("APPROACH", "DESCEND", "GRIP", "DETACH")
# Reported modes that hide the task mode (braking along the last plan, evading the operator).
MASKING_MODES = ("HOLD", "EVADE")
DEFAULT_DEBOUNCE_S = 0.5


def OperatorHeadingFor(phase: str, target: Optional[int]) -> Optional[int]:
    """The mushroom the operator is heading for, from its status (phase, current target)."""
    return target if target is not None and phase in OPERATOR_HEADING_PHASES else None


class ConflictCounter:
    """Counts conflict episodes (module docstring).

    Args:
        debounce_s: a conflict over the same mushroom resumed within this time of its end is
            the same episode [s].
    """

    def __init__(self, debounce_s: float = DEFAULT_DEBOUNCE_S):
        if not debounce_s >= 0:
            raise ValueError(f"debounce_s must be >= 0, got {debounce_s!r}")
        self.debounce_s = float(debounce_s)
        self.conflicts = 0
        self._on: Optional[int] = None  # the mushroom of the episode under way
        self._last: Optional[tuple[int, float]] = None  # (mushroom, end) of the last episode

    def Step(self, t: float, robot_target: Optional[int], operator_target: Optional[int]) -> None:
        """One sample at time t [s]: the robot's and the operator's targets (None for none)."""
        shared = robot_target if robot_target is not None and robot_target == operator_target else None
        if shared is not None and self._on != shared:
            resumed = self._last is not None and self._last[0] == shared and t - self._last[1] <= self.debounce_s
            if not resumed:
                self.conflicts += 1
        if self._on is not None and shared != self._on:
            self._last = (self._on, t)
        self._on = shared


class RetreatCounter:
    """Counts the targets the planner gives up (module docstring)."""

    def __init__(self):
        self.retreats = 0
        self._target: Optional[int] = None
        self._mode: Optional[str] = None  # the last task mode seen with `_target`

    def Step(self, mode: str, target: Optional[int]) -> None:
        """One sample: the plan's reported mode and target."""
        if target != self._target:
            if self._target is not None and self._mode in COMMITTED_MODES:
                self.retreats += 1
            self._target, self._mode = target, None
        if mode not in MASKING_MODES:
            self._mode = mode


class RobotCycles:
    """The robot's cycle times (module docstring)."""

    def __init__(self):
        self.targeted_at: dict[int, float] = {}  # first went for, since the last pick [s]
        self.cycle_times: list[float] = []

    def Target(self, t: float, target: Optional[int]) -> None:
        """The planner's target at time t [s] (None: none)."""
        if target is not None:
            self.targeted_at.setdefault(target, t)

    def Pick(self, released_t: float, mushroom: int) -> None:
        """`mushroom` lies in the robot's crate, let go at `released_t` [s]: its cycle ends there,
        and the tries before it at other mushrooms are forgotten."""
        if mushroom in self.targeted_at:
            self.cycle_times.append(released_t - self.targeted_at[mushroom])
        self.targeted_at = {m: t0 for m, t0 in self.targeted_at.items() if t0 >= released_t and m != mushroom}
