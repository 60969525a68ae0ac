"""The interaction delay and the single picking cycle as responses, on constructed timelines
with hand-computed values."""

import math

import pytest

from hrc_planner.sim.delays import FreeIntervals, Pick, Preconfigured, Reach, ResponseDelays

FREE = [(0.0, 3.0), (8.0, 12.0), (20.0, 60.0)]
ARRIVALS = [Preconfigured(3.0, 1), Preconfigured(12.0, 2), Preconfigured(25.0, 5), Preconfigured(27.0, 3)]
PICKS = [Pick(7.5, 1), Pick(19.0, 2), Pick(30.0, 3)]  # mushroom 5 is never completed
REACHES = [
    Reach(1.0, 4),  # free; answered by mushroom 1 at 3.0 (delay 2.0), in the crate at 7.5 (cycle 6.5)
    Reach(5.0, 6),  # the robot is carrying: busy
    Reach(9.0, 2),  # free; 12.0 is its own target; the next other arrival (25.0) is past 9 + 10: censored
    Reach(10.0, 7, reachable=False),  # nothing the robot could do
    Reach(22.0, 5),  # answered by mushroom 3 at 27.0 (delay 5.0), in the crate at 30.0 (cycle 8.0)
    Reach(21.0, 3),  # answered by mushroom 5 at 25.0 (delay 4.0), never in the crate
    Reach(55.0, 9),  # no answer and its window ends after the run: unresolved
]


def test_independent_picking_by_hand():
    m = ResponseDelays(REACHES, FREE, ARRIVALS, PICKS, 60.0, rule="other", window_s=10.0)
    assert m.interaction_delay_s == pytest.approx((2.0 + 10.0 + 4.0 + 5.0) / 4)
    assert (m.interaction_delays, m.responded, m.censored) == (4, 3, 1)
    assert m.response_rate == pytest.approx(0.75)
    assert m.single_cycle_s == pytest.approx((6.5 + 8.0) / 2) and m.single_cycles == 2 and m.cycles_incomplete == 1
    assert (m.busy, m.unreachable, m.unresolved) == (1, 1, 1)
    assert [o.status for o in m.outcomes] == ["responded", "busy", "censored", "unreachable", "responded",
                                              "responded", "unresolved"]  # fmt: skip
    assert [o.reach.onset for o in m.outcomes] == sorted(r.onset for r in REACHES)
    assert set(m.Summary()) == set(m.__dict__) - {"outcomes"}


def test_any_rule_counts_the_reach_target_too():
    m = ResponseDelays(REACHES, FREE, ARRIVALS, PICKS, 60.0, rule="any", window_s=10.0)
    by_onset = {o.reach.onset: o for o in m.outcomes}
    assert by_onset[9.0].delay == pytest.approx(3.0) and by_onset[9.0].cycle == pytest.approx(10.0)
    assert by_onset[22.0].delay == pytest.approx(3.0)  # mushroom 5 at 25.0, never completed
    assert by_onset[22.0].cycle is None


def test_co_picking_needs_the_same_target_by_its_deadline():
    reaches = [Reach(1.0, 4, deadline=2.5), Reach(10.0, 2, deadline=14.0), Reach(30.0, 3, deadline=50.0)]
    arrivals = [Preconfigured(2.0, 9), Preconfigured(3.0, 4), Preconfigured(12.0, 2), Preconfigured(45.0, 3)]
    picks = [Pick(18.0, 2)]
    m = ResponseDelays(reaches, [(0.0, 60.0)], arrivals, picks, 60.0, rule="same", window_s=10.0)
    # 1.0: its target arrives at 3.0, after the operator's detach at 2.5: censored (10 s).
    # 10.0: its target at 12.0: delay 2, in the crate at 18.0: cycle 8.
    # 30.0: its target at 45.0 is before the deadline but past the 10-s window: censored.
    assert [o.status for o in m.outcomes] == ["censored", "responded", "censored"]
    assert m.interaction_delay_s == pytest.approx((10.0 + 2.0 + 10.0) / 3)
    assert m.single_cycle_s == pytest.approx(8.0)


def test_independent_of_the_run_length():
    base = REACHES[:-1]
    short = ResponseDelays(base, FREE, ARRIVALS, PICKS, 60.0, window_s=10.0)
    # The same run going on for another minute: the robot has nothing left to pick (idle and
    # free), the operator keeps reaching for its own mushrooms.
    later = [Reach(70.0 + 5 * k, 20 + k, reachable=False) for k in range(8)]
    free = FREE[:-1] + [(20.0, 120.0)]
    long = ResponseDelays(base + later, free, ARRIVALS, PICKS, 120.0, window_s=10.0)
    assert long.interaction_delay_s == short.interaction_delay_s == pytest.approx(5.25)
    assert long.single_cycle_s == short.single_cycle_s
    assert long.unreachable == short.unreachable + len(later)
    # A reach left unresolved at the run's end is censored once the run goes on past its window.
    cut = ResponseDelays(REACHES, FREE, ARRIVALS, PICKS, 60.0, window_s=10.0)
    on = ResponseDelays(REACHES, free, ARRIVALS, PICKS, 120.0, window_s=10.0)
    assert (cut.unresolved, on.unresolved, on.censored) == (1, 0, cut.censored + 1)


def test_free_intervals_from_a_mode_timeline():
    times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    modes = ["IDLE", "APPROACH", "DESCEND", "CARRY", "HOLD", "RETREAT", "APPROACH"]
    holding = [False, False, False, True, True, False, False]
    assert FreeIntervals(times, modes, holding, 8.0) == [(0.0, 2.0), (5.0, 8.0)]
    assert FreeIntervals([], [], [], 3.0) == []
    assert FreeIntervals([0.0, 1.0], ["GRIP", "EVADE"], [False, False], 2.0) == [(1.0, 2.0)]
    with pytest.raises(ValueError, match="differ in length"):
        FreeIntervals([0.0], ["IDLE", "IDLE"], [False], 1.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        FreeIntervals([0.0, 0.0], ["IDLE", "IDLE"], [False, False], 1.0)
    with pytest.raises(ValueError, match="past run_end"):
        FreeIntervals([0.0, 2.0], ["IDLE", "IDLE"], [False, False], 1.0)
    with pytest.raises(ValueError, match=r"modes\[0\] must be a mode name"):
        FreeIntervals([0.0], [3], [False], 1.0)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"free": [(0.0, 5.0), (4.0, 8.0)]}, "overlap"),
        ({"free": [(5.0, 4.0)]}, r"free\[0\] ends before it starts"),
        ({"free": [(0.0, 70.0)]}, "ends after the run"),
        ({"free": [(0.0,)]}, r"free\[0\] must be a \(start, end\) pair"),
        ({"reaches": [Reach(math.nan, 1)]}, r"reaches\[0\] time must be finite"),
        ({"reaches": [Reach(61.0, 1)]}, r"reaches\[0\] at 61.0 s is after the run's end"),
        ({"reaches": [Reach(5.0, 1, deadline=4.0)]}, "deadline 4.0 is before its onset"),
        ({"reaches": [(1.0, 2)]}, r"reaches\[0\] must be a Reach"),
        ({"preconfigured": [Preconfigured(1.0, "m1")]}, r"preconfigured\[0\].target must be a mushroom id"),
        ({"picks": [Pick(-1.0, 1)]}, r"picks\[0\] time must be finite and >= 0"),
        ({"rule": "nearest"}, "rule must be one of"),
        ({"window_s": 0.0}, "window_s must be > 0"),
        ({"run_end": "soon"}, "run_end must be a number"),
    ],
)
def test_malformed_timelines_are_named(kwargs, words):
    args = {"reaches": REACHES, "free": FREE, "preconfigured": ARRIVALS, "picks": PICKS, "run_end": 60.0, **kwargs}
    with pytest.raises(ValueError, match=words):
        ResponseDelays(**args)
