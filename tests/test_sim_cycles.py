"""The robot's cycle times from constructed timelines (hrc_planner.sim.conflicts.RobotCycles)."""

import pytest

from hrc_planner.sim.conflicts import RobotCycles


def test_a_cycle_runs_from_the_first_choice_of_its_mushroom_to_the_release():
    c = RobotCycles()
    for t, target in ((0.0, None), (0.5, 3), (1.0, 3), (2.0, None)):
        c.Target(t, target)
    c.Pick(4.5, 3)
    assert c.cycle_times == [pytest.approx(4.0)]


def test_a_mushroom_given_up_and_gone_for_again_after_another_pick_starts_at_the_second_try():
    c = RobotCycles()
    c.Target(0.0, 1)  # given up (the operator claimed it) ...
    c.Target(2.0, 2)
    c.Pick(6.0, 2)  # ... another picked: 4 s
    c.Target(6.5, 1)  # and back to the first: counted from here, not from 0 s
    c.Pick(10.0, 1)
    assert c.cycle_times == [pytest.approx(4.0), pytest.approx(3.5)]
    assert sum(c.cycle_times) <= 10.0  # no two cycles overlap


def test_a_mushroom_gone_for_again_with_no_pick_between_keeps_its_first_start():
    c = RobotCycles()
    c.Target(0.0, 1)
    c.Target(1.0, 2)  # tried another, gave it up too
    c.Target(2.0, 1)
    c.Pick(5.0, 1)
    assert c.cycle_times == [pytest.approx(5.0)]
    c.Target(5.5, 2)  # the one tried before that pick starts afresh
    c.Pick(9.0, 2)
    assert c.cycle_times[-1] == pytest.approx(3.5)


def test_the_next_target_chosen_before_the_pick_is_counted_keeps_its_start():
    """The pick is counted 0.6 s after the release; the next target may be chosen in between."""
    c = RobotCycles()
    c.Target(0.0, 1)
    c.Target(4.2, 2)  # chosen just after the release at 4.0 s
    c.Pick(4.0, 1)  # counted at 4.6 s, the release at 4.0 s
    c.Pick(8.0, 2)
    assert c.cycle_times == [pytest.approx(4.0), pytest.approx(3.8)]
