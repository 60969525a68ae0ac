"""The interaction delay and the single picking cycle as the robot's response to the operator.

Pure functions of a run's timelines (no Drake): the operator's reaches, the intervals in which
the robot is free, the robot's arrivals at a pre-configured grasp and its completed picks.
Definitions (docs/metrics.md, "Response to the operator"):

- A reach is *eligible* when the robot can respond to it: the robot is free at the reach's
  onset (it holds nothing and is in none of the grasp-to-crate modes, `BUSY_MODES`) and the
  reach is `reachable` (co-picking / hand-over: the operator's target or meeting point has a
  reachable grasp; independent: some other mushroom the robot can reach is still on the bags).
- The robot's *response* to a reach is its first arrival at a pre-configured grasp (pre-grasp
  pose, grasp angle and jaw opening set: the planner enters DESCEND) at or after the onset whose
  target matches the collaboration: the operator's target (`"same"`: co-picking, hand-over),
  another mushroom (`"other"`: independent picking on a shared shelf) or any (`"any"`).
- *Interaction delay* of an eligible reach: response time - onset, where the response comes by
  the reach's deadline (its own, e.g. the operator's detach in co-picking, else onset +
  `window_s`, and never later than onset + `window_s`); a reach with no response by then is
  *censored* and counts as `window_s`. A reach whose deadline falls after the run's end with no
  response yet is *unresolved* and left out, so the delay does not depend on the run's length.
- *Single picking cycle* of an eligible, responded reach: the time from its onset until the
  responding mushroom lies in the robot's crate (the first such pick after the response); a
  response whose pick is never completed gives no cycle (`cycles_incomplete`).

Means are over the eligible, resolved reaches (delay) and over the completed cycles (cycle).
`ResponseTimeline` collects the timelines as the run loop samples them (`hrc_planner.sim.run`)
and gives a run's `ResponseMetrics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

# Planner modes from the pre-configured grasp to the release: the robot is committed to a pick.
BUSY_MODES = ("DESCEND", "GRIP", "DETACH", "CARRY", "LOWER", "RELEASE")
RESPONSE_RULES = ("same", "other", "any")
DEFAULT_WINDOW_S = 10.0


@dataclass(frozen=True)
class Reach:
    """One operator reach.

    Attributes:
        onset: the reach's start, the operator's intent onset [s].
        target: the mushroom id it is heading for.
        reachable: the robot could respond (module docstring).
        deadline: the latest time a response still counts [s] (None: onset + window).
    """

    onset: float
    target: int
    reachable: bool = True
    deadline: Optional[float] = None


@dataclass(frozen=True)
class Preconfigured:
    """The robot arrives at a pre-configured grasp at `time` [s] for mushroom `target`."""

    time: float
    target: int


@dataclass(frozen=True)
class Pick:
    """A robot pick completed: mushroom `target` lies in the robot's crate at `time` [s]."""

    time: float
    target: int


@dataclass
class ReachOutcome:
    """What became of one reach: `status` one of "responded", "censored", "busy",
    "unreachable", "unresolved"; `delay` [s] for responded and censored reaches; `cycle` [s]
    for a responded reach whose pick was completed."""

    reach: Reach
    status: str
    delay: Optional[float] = None
    cycle: Optional[float] = None


@dataclass
class ResponseMetrics:
    """The response measures of one run (module docstring).

    Attributes:
        interaction_delay_s: mean delay over eligible, resolved reaches (None without one).
        interaction_delays: eligible, resolved reaches (responded + censored).
        responded, censored: of those, answered by the deadline / not.
        response_rate: responded / interaction_delays (None without one).
        single_cycle_s: mean single picking cycle (None without one); single_cycles: how many.
        cycles_incomplete: responded reaches whose pick was not completed.
        busy, unreachable, unresolved: reaches left out, by reason.
        outcomes: per reach, in onset order.
    """

    interaction_delay_s: Optional[float]
    interaction_delays: int
    responded: int
    censored: int
    response_rate: Optional[float]
    single_cycle_s: Optional[float]
    single_cycles: int
    cycles_incomplete: int
    busy: int
    unreachable: int
    unresolved: int
    window_s: float
    outcomes: list = field(default_factory=list)

    def Summary(self) -> dict:
        """The scalar fields (for a run's metrics)."""
        return {k: v for k, v in self.__dict__.items() if k != "outcomes"}


def _Time(value, what: str) -> float:
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"{what} must be finite and >= 0, got {value!r}")
    return t


def _Intervals(free: Sequence, run_end: float) -> list[tuple[float, float]]:
    out = []
    for k, iv in enumerate(free):
        try:
            a, b = iv
        except (TypeError, ValueError):
            raise ValueError(f"free[{k}] must be a (start, end) pair, got {iv!r}") from None
        a, b = _Time(a, f"free[{k}] start"), _Time(b, f"free[{k}] end")
        if b < a:
            raise ValueError(f"free[{k}] ends before it starts ({a} > {b})")
        if b > run_end + 1e-9:
            raise ValueError(f"free[{k}] ends after the run ({b} > run_end {run_end})")
        out.append((a, b))
    out.sort()
    for (a0, b0), (a1, b1) in zip(out, out[1:]):
        if a1 < b0 - 1e-9:
            raise ValueError(f"free intervals overlap: ({a0}, {b0}) and ({a1}, {b1})")
    return out


def _Check(items, cls, name: str, run_end: float) -> list:
    out = []
    for k, x in enumerate(items):
        if not isinstance(x, cls):
            raise ValueError(f"{name}[{k}] must be a {cls.__name__}, got {type(x).__name__}")
        t = _Time(x.onset if cls is Reach else x.time, f"{name}[{k}] time")
        if t > run_end + 1e-9:
            raise ValueError(f"{name}[{k}] at {t} s is after the run's end ({run_end} s)")
        if isinstance(x.target, bool) or not isinstance(x.target, int):
            raise ValueError(f"{name}[{k}].target must be a mushroom id (int), got {x.target!r}")
        if cls is Reach and x.deadline is not None and _Time(x.deadline, f"{name}[{k}].deadline") < t:
            raise ValueError(f"{name}[{k}].deadline {x.deadline} is before its onset {t}")
        out.append(x)
    return out


def _FreeAt(intervals, t: float) -> bool:
    """t within a free interval [start, end)."""
    return any(a <= t < b for a, b in intervals)


def ResponseDelays(
    reaches: Sequence[Reach],
    free: Sequence[tuple[float, float]],
    preconfigured: Sequence[Preconfigured],
    picks: Sequence[Pick],
    run_end: float,
    *,
    rule: str = "other",
    window_s: float = DEFAULT_WINDOW_S,
) -> ResponseMetrics:
    """The interaction delay and the single picking cycle of a run (module docstring).

    Args:
        reaches: the operator's reaches.
        free: [start, end) intervals in which the robot is free (see `FreeIntervals`).
        preconfigured: the robot's arrivals at a pre-configured grasp.
        picks: the robot's completed picks.
        run_end: the run's simulated end [s].
        rule: which arrival answers a reach: "same" (its target), "other" (another mushroom)
            or "any".
        window_s: the longest delay counted; a later or missing response counts as this.
    Raises:
        ValueError naming the offending entry for malformed input.
    """
    run_end = _Time(run_end, "run_end")
    if rule not in RESPONSE_RULES:
        raise ValueError(f"rule must be one of {RESPONSE_RULES}, got {rule!r}")
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s must be > 0, got {window_s!r}")
    intervals = _Intervals(free, run_end)
    reaches = sorted(_Check(reaches, Reach, "reaches", run_end), key=lambda r: r.onset)
    arrivals = sorted(_Check(preconfigured, Preconfigured, "preconfigured", run_end), key=lambda p: p.time)
    done = sorted(_Check(picks, Pick, "picks", run_end), key=lambda p: p.time)

    outcomes = []
    for r in reaches:
        if not _FreeAt(intervals, r.onset):
            outcomes.append(ReachOutcome(r, "busy"))
            continue
        if not r.reachable:
            outcomes.append(ReachOutcome(r, "unreachable"))
            continue
        deadline = r.onset + window_s if r.deadline is None else min(float(r.deadline), r.onset + window_s)
        answer = next((a for a in arrivals if a.time >= r.onset and (
            rule == "any" or (a.target == r.target) == (rule == "same"))), None)  # fmt: skip
        if answer is not None and answer.time <= deadline:
            crate = next((p.time for p in done if p.target == answer.target and p.time >= answer.time), None)
            cycle = crate - r.onset if crate is not None else None
            outcomes.append(ReachOutcome(r, "responded", answer.time - r.onset, cycle))
        elif deadline > run_end:
            outcomes.append(ReachOutcome(r, "unresolved"))
        else:
            outcomes.append(ReachOutcome(r, "censored", window_s))
    delays = [o.delay for o in outcomes if o.delay is not None]
    cycles = [o.cycle for o in outcomes if o.cycle is not None]
    responded = sum(o.status == "responded" for o in outcomes)
    return ResponseMetrics(
        interaction_delay_s=sum(delays) / len(delays) if delays else None,
        interaction_delays=len(delays),
        responded=responded,
        censored=sum(o.status == "censored" for o in outcomes),
        response_rate=responded / len(delays) if delays else None,
        single_cycle_s=sum(cycles) / len(cycles) if cycles else None,
        single_cycles=len(cycles),
        cycles_incomplete=responded - len(cycles),
        busy=sum(o.status == "busy" for o in outcomes),
        unreachable=sum(o.status == "unreachable" for o in outcomes),
        unresolved=sum(o.status == "unresolved" for o in outcomes),
        window_s=float(window_s),
        outcomes=outcomes,
    )


def FreeIntervals(times: Sequence[float], modes: Sequence[str], holding: Sequence[bool], run_end: float) -> list[tuple[float, float]]:
    """[start, end) intervals in which the robot is free, from a sampled mode timeline.

    Args:
        times: sample times [s], strictly increasing; each sample holds until the next one
            (the last until `run_end`).
        modes: the planner's reported mode at each sample (`Plan.mode`, e.g. "APPROACH").
        holding: whether a mushroom is in the robot's hand at each sample.
        run_end: the run's end [s].
    Free: holding nothing and not in a `BUSY_MODES` mode.
    """
    run_end = _Time(run_end, "run_end")
    if not (len(times) == len(modes) == len(holding)):
        raise ValueError(f"times, modes and holding differ in length ({len(times)}, {len(modes)}, {len(holding)})")
    ts = [_Time(t, f"times[{k}]") for k, t in enumerate(times)]
    if any(b <= a for a, b in zip(ts, ts[1:])):
        raise ValueError("times must be strictly increasing")
    if ts and ts[-1] > run_end:
        raise ValueError(f"times run past run_end ({ts[-1]} > {run_end})")
    out: list[tuple[float, float]] = []
    start = None
    for k, (t, m, h) in enumerate(zip(ts, modes, holding)):
        if not isinstance(m, str):
            raise ValueError(f"modes[{k}] must be a mode name, got {m!r}")
        is_free = m not in BUSY_MODES and not bool(h)
        if is_free and start is None:
            start = t
        elif not is_free and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, run_end))
    return out


# Which arrival answers a reach, per collaboration (`planner.mode`).
RULE_BY_PLANNER_MODE = {"independent": "other", "co_picking": "same", "handover": "same"}


class ResponseTimeline:
    """Records a run's timelines as the run loop samples them, for `ResponseDelays`.

    The run loop (`hrc_planner.sim.run.WorldManager.Step`) calls `Sample` every step with the
    planner's task mode and whether the robot holds a mushroom, `Arrival` when the planner
    enters DESCEND (a pre-configured grasp) with its target, `Pick` when a robot-held mushroom
    is let go in the crate, `Reach` at each operator reach onset and `Detach` when the operator
    pulls a mushroom off. `Metrics` then gives the response measures.

    Args:
        planner_mode: the collaboration (`planner.mode`): its rule (`RULE_BY_PLANNER_MODE`),
            and in co-picking a reach's deadline is the operator's detach of its target.
        window_s: the longest delay counted.
    """

    def __init__(self, planner_mode: str = "independent", window_s: float = DEFAULT_WINDOW_S):
        if planner_mode not in RULE_BY_PLANNER_MODE:
            raise ValueError(f"planner_mode must be one of {sorted(RULE_BY_PLANNER_MODE)}, got {planner_mode!r}")
        self.planner_mode = planner_mode
        self.rule = RULE_BY_PLANNER_MODE[planner_mode]
        self.window_s = window_s
        self.times: list[float] = []
        self.modes: list[str] = []
        self.holding: list[bool] = []
        self.arrivals: list[Preconfigured] = []
        self.picks: list[Pick] = []
        self._reaches: list[tuple[float, int, bool]] = []
        self._detaches: dict[int, list[float]] = {}

    def Sample(self, t: float, mode: str, holding: bool) -> None:
        if self.times and t <= self.times[-1]:
            return  # one sample per time
        self.times.append(float(t))
        self.modes.append(str(mode))
        self.holding.append(bool(holding))

    def Arrival(self, t: float, target: int) -> None:
        self.arrivals.append(Preconfigured(float(t), int(target)))

    def Pick(self, t: float, target: int) -> None:
        self.picks.append(Pick(float(t), int(target)))

    def Reach(self, onset: float, target: int, reachable: bool) -> None:
        self._reaches.append((float(onset), int(target), bool(reachable)))

    def Detach(self, t: float, target: int) -> None:
        self._detaches.setdefault(int(target), []).append(float(t))

    def Reaches(self) -> list[Reach]:
        """The reaches, with their deadlines (co-picking: the operator's detach of the target)."""
        out = []
        for onset, target, reachable in self._reaches:
            deadline = None
            if self.planner_mode == "co_picking":
                deadline = next((d for d in sorted(self._detaches.get(target, [])) if d >= onset), None)
            out.append(Reach(onset, target, reachable, deadline))
        return out

    def Metrics(self, run_end: float) -> ResponseMetrics:
        free = FreeIntervals(self.times, self.modes, self.holding, run_end)
        return ResponseDelays(self.Reaches(), free, self.arrivals, self.picks, run_end, rule=self.rule,
                              window_s=self.window_s)  # fmt: skip
