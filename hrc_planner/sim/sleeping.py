"""Settled mushrooms in the crates out of the contact solve until something comes in.

A mushroom at rest in a crate is still a free body with its contacts on the crate's floor and on
its neighbours: SAP solves them every plant step although nothing moves (by the end of a 60 s
`default` run some ten mushrooms lie in the two crates, and their contacts make the later plant
steps the dearest). `SettledMushrooms` decides which of them sleep: a mushroom in a crate whose
speed stays under `SleepConfig.speed_mps` and spin under `spin_radps` for `after_s` has its free
joint locked (Drake removes a locked joint's velocities from the solve, and with them the
contacts between it and the anchored crate); every sleeper in a crate wakes (unlocked, at rest
where it lay) as soon as something may touch it: another mushroom comes into that crate, or the
crate is marked awake by the caller (the robot's hand in or over it, a mushroom in the hand on
its way there). The landing and settling of every mushroom, and whatever the hand does in the
crate, are simulated with all of them free, as without sleeping. The run loop
(`sim.run.WorldManager`) applies the decisions to the plant's Context; this core holds no Drake
object, so the rule is tested on its own.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads the field types.

from dataclasses import dataclass
from typing import Callable, Iterable, Optional

import numpy as np


@dataclass
class SleepConfig:
    """When a mushroom lying in a crate goes out of the contact solve.

    Attributes:
        enabled: let settled mushrooms sleep (false: every free body is solved at every step).
        speed_mps: the largest speed [m/s] of its body origin that counts as at rest.
        spin_radps: the largest angular speed [rad/s] that counts as at rest.
        after_s: how long it must stay at rest before it sleeps [s].
    """

    enabled: bool = True
    speed_mps: float = 2e-3
    spin_radps: float = 0.05
    after_s: float = 0.5

    def validate(self, key: str = "sleep") -> None:
        """Raises ValueError naming `key`.field for an out-of-range value."""
        for name in ("speed_mps", "spin_radps", "after_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{key}.{name} must be a finite number > 0, got {v}")


class SettledMushrooms:
    """Which mushrooms in the crates sleep (module docstring).

    Args:
        n: the number of mushrooms.
        config: the thresholds.
    """

    def __init__(self, n: int, config: Optional[SleepConfig] = None):
        self.config = config or SleepConfig()
        self.asleep = np.zeros(n, dtype=bool)
        self.calm_s = np.zeros(n)
        self._count: dict[int, int] = {}

    def Step(self, dt: float, crate_of: np.ndarray, awake_crates: Iterable[int],
             motion: Callable[[int], tuple[float, float]]) -> tuple[list[int], list[int]]:  # fmt: skip
        """One run-loop step of `dt` [s]: (the mushrooms to lock, the mushrooms to unlock).

        Args:
            crate_of: [n] int, the crate each mushroom lies in (-1: in none).
            awake_crates: crates something may reach into now; their mushrooms stay awake.
            motion: (speed [m/s], spin [rad/s]) of mushroom i now (asked only of awake ones
                that lie in a crate).
        """
        crate_of = np.asarray(crate_of, dtype=int)
        awake = set(int(c) for c in awake_crates)
        for c in set(crate_of[crate_of >= 0].tolist()) | set(self._count):
            count = int(np.sum(crate_of == c))
            if self._count.get(c) != count:  # something came in (or left): everything wakes there
                awake.add(c)
                self._count[c] = count
        wake = [int(i) for i in np.flatnonzero(self.asleep) if crate_of[i] < 0 or crate_of[i] in awake]
        lock = []
        if self.config.enabled:
            for i in np.flatnonzero(crate_of >= 0):
                i = int(i)
                if crate_of[i] in awake:
                    self.calm_s[i] = 0.0
                    continue
                if self.asleep[i]:
                    continue
                speed, spin = motion(i)
                if speed < self.config.speed_mps and spin < self.config.spin_radps:
                    self.calm_s[i] += dt
                    if self.calm_s[i] >= self.config.after_s - 1e-9:
                        lock.append(i)
                else:
                    self.calm_s[i] = 0.0
        self.asleep[wake] = False
        self.calm_s[wake] = 0.0
        self.asleep[lock] = True
        return lock, wake
