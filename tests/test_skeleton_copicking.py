"""The operator's co-picking wait (PickingOperator, "Co-picking"), pure numpy."""

import numpy as np
import pytest

from hrc_planner.skeleton.joints import PICKING_21
from hrc_planner.skeleton.picking import OperatorConfig, PickingOperator, default_picking_layout

DT = 1.0 / 60.0


def run(partner_for, wait_s=2.0, duration=6.0, seed=3):
    """Steps an operator at 60 Hz; partner_for(t, target, grip_time) gives the robot's task.
    Returns the operator, its events and the first cycle's target and grip time."""
    targets, approach = default_picking_layout(seed=0)
    op = PickingOperator(OperatorConfig(seed=seed, partner_wait_s=wait_s), targets, approach)
    available = np.ones(len(targets), bool)
    grip = {}
    for t in np.arange(DT, duration, DT):
        partner = partner_for(t, op.current_target, grip.get("t"))
        for e in op.update(t, available, partner=partner):
            if e.kind == "grip" and "t" not in grip:
                grip.update(t=e.time, m=e.mushroom_id)
    return op, [(e.kind, e.mushroom_id, e.time) for e in op.events], grip


def first(events, kind):
    return next(t for k, _, t in events if k == kind)


def test_without_a_robot_going_for_its_target_the_operator_does_not_wait():
    _, alone, _ = run(lambda t, m, tg: None)
    _, elsewhere, _ = run(lambda t, m, tg: (None if m is None else m + 1, None))
    _, no_wait, _ = run(lambda t, m, tg: (m, None), wait_s=0.0)
    assert alone == elsewhere == no_wait
    assert not any(k.startswith("partner") for k, _, _ in alone)


def test_the_operator_waits_for_the_jaws_at_most_partner_wait_s():
    op, events, grip = run(lambda t, m, tg: (m, None), wait_s=2.0)
    _, alone, _ = run(lambda t, m, tg: None)
    assert first(events, "partner_wait") == pytest.approx(grip["t"], abs=DT + 1e-9)
    assert first(events, "partner_go") == pytest.approx(grip["t"] + 2.0, abs=2 * DT + 1e-9)  # on updates
    # The pull-off follows the wait, which takes the grip's dwell (0.35 s, jittered) in: detached
    # 1.5-2 s later than alone.
    assert 1.5 < first(events, "detach") - first(alone, "detach") < 2.0 + 2 * DT
    assert op.partner_wait_s == pytest.approx(2.0, abs=DT + 1e-9)


def test_the_hand_holds_still_on_the_cap_while_waiting():
    op, events, grip = run(lambda t, m, tg: (m, None), wait_s=2.0, duration=3.0)
    hand = PICKING_21.index("r_hand" if op.active_arm == "right" else "l_hand")
    t_wait = first(events, "partner_wait")
    poses = op.poses(np.linspace(t_wait + 0.05, 2.9, 20))
    assert np.ptp(poses[:, hand], axis=0).max() < 1e-3


def test_the_operator_twists_one_reaction_time_after_the_jaws_close():
    def partner(t, m, tg):
        holds = m if tg is not None and t >= tg + 0.5 else None
        return (m, holds)

    op, events, grip = run(partner, wait_s=3.0)
    go = first(events, "partner_go") - grip["t"]
    assert 0.5 + 0.1 - DT <= go <= 0.5 + 1.5 + DT  # a reaction time in its bounds after the jaws close
    assert op.partner_wait_s == pytest.approx(go, abs=DT + 1e-9)
    assert first(events, "detach") > first(events, "partner_go")


def test_the_operator_goes_on_alone_when_the_robot_gives_up():
    def partner(t, m, tg):
        return (m if tg is None or t < tg + 0.8 else None, None)

    _, events, grip = run(partner, wait_s=3.0)
    assert first(events, "partner_go") - grip["t"] == pytest.approx(0.8, abs=2 * DT + 1e-9)


def test_partner_wait_is_validated():
    with pytest.raises(ValueError, match="partner_wait_s"):
        OperatorConfig(partner_wait_s=-1.0)
