"""The planner's task logic without a Diagram: the state machine over plain values, the
strategies by name, the settings. A stand-in core gives straight-line references and fixed
waypoints, so nothing here builds a plant or a planning model."""

import dataclasses

import numpy as np
import pytest

from hrc_planner.planning.settings import PLANNER_MODES, PlannerConfig
from hrc_planner.planning.strategies import STRATEGIES, CoPicking, Handover, Independent, MakeStrategy
from hrc_planner.planning.task import OPEN, GiveUp, PhaseReference, SetMode, StepEvading, StepTask
from hrc_planner.planning.types import Mode, MushroomStatus, Observation, PlannerState, TargetPlan
from hrc_planner.skeleton.frame import PredictedMotion

N = 7
Q_HOME = np.zeros(N)
Q_DROP = np.full(N, -0.5)
ON_BAG, TAKEN, HELD = MushroomStatus.ON_BAG, MushroomStatus.TAKEN_BY_OPERATOR, MushroomStatus.HELD_BY_ROBOT


class Line:
    """A reference through waypoints at 1 rad/s along the polyline (a TimedTrajectory stand-in)."""

    def __init__(self, waypoints):
        self.waypoints = np.asarray(waypoints, float)
        seg = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.duration = max(float(self.s[-1]), 1e-3)

    def value(self, t):
        t = float(np.clip(t, 0.0, self.s[-1]))
        return np.array([np.interp(t, self.s, self.waypoints[:, j]) for j in range(N)])

    def velocity(self, t):
        return np.zeros(N)

    def sample(self, times):
        q = np.stack([self.value(t) for t in np.atleast_1d(times)])
        return q, np.zeros_like(q)


class FakeWaypoints:
    def __init__(self):
        self.references = []
        self.paths = []
        self.q_hub = Q_DROP.copy()  # the drop over the crate

    def Height(self, q):
        """The first joint stands in for the gripper's height."""
        return float(np.asarray(q)[0])

    def TravelTime(self, q_a, q_b):
        """At 1 rad/s per joint."""
        return float(np.max(np.abs(np.asarray(q_b) - np.asarray(q_a))))

    def DropFrom(self, q):
        return self.q_hub  # one drop configuration

    def Reference(self, waypoints, slow=False):
        self.references.append((np.asarray(waypoints), slow))
        return Line(waypoints)

    def HeldReference(self, waypoints, max_acceleration):
        return self.Reference(waypoints)  # a carried mushroom: no limit without a grip model

    def DescendReference(self, waypoints):
        self.references.append((np.asarray(waypoints), "descend"))  # slow for its last stretch
        return Line(waypoints)

    def PullOutReference(self, waypoints):
        self.references.append((np.asarray(waypoints), "pull_out"))  # slow for its first stretch
        return Line(waypoints)

    def Geometries(self, mushrooms):
        return frozenset(m for m in mushrooms if m is not None)

    def Bodies(self, mushrooms):
        return frozenset(m for m in mushrooms if m is not None)

    def Path(self, q_a, q_b, *, fingers, removed=(), held=None, between=None, stats=None, via=(), held_spheres=None):
        """The straight segment (a free workspace)."""
        self.paths.append((np.asarray(q_a), np.asarray(q_b), fingers, held))
        return np.vstack([q_a, q_b])


class Chooses(Independent):
    """Independent mode that always chooses `target` with fixed waypoints."""

    def __init__(self, target=0, plan=None):
        self.target, self.plan, self.calls = target, plan, []

    def Choose(self, core, st, obs, q_cmd, *, reselect=False):
        self.calls.append(reselect)
        return None if self.plan is None else (self.target, self.plan, None)

    def GiveUp(self, core, st, obs):
        return False if obs.status[st.target] != ON_BAG else None


def Waypoint(q_pre=0.3, opening=0.03) -> TargetPlan:
    pre = np.full(N, q_pre)
    descend = np.stack([pre, pre + 0.05, pre + 0.1])
    lift = np.stack([descend[-1], descend[-1] + 0.05])
    return TargetPlan(pre, descend, lift, opening, X_WG=None, descend_s=0.1)


@dataclasses.dataclass
class FakeCore:
    settings: PlannerConfig
    strategy: object
    waypoints: FakeWaypoints = dataclasses.field(default_factory=FakeWaypoints)
    q_home: np.ndarray = dataclasses.field(default_factory=lambda: Q_HOME.copy())
    q_drop: np.ndarray = dataclasses.field(default_factory=lambda: Q_DROP.copy())
    grip_forces: list = None
    carry_forces: list = None

    def ReleasePose(self, st, obs, q_cmd):
        return None  # no crate: let go where the carry ends

    def HeldSpheres(self, obs, target, X_WGrasp=None):
        return None  # no caps observed

    def CarryAcceleration(self, target):
        return None


def Obs(t, q, status, fingers=(0.006, 0.006), prediction=None) -> Observation:
    return Observation(time=t, q=np.asarray(q, float), fingers=np.asarray(fingers), status=np.asarray(status),
                       prediction=prediction)  # fmt: skip


def Finish(st: PlannerState) -> np.ndarray:
    """Moves the progress to the reference's end (as the core does when the arm keeps up) and
    returns the commanded configuration there."""
    st.tau = st.reference.duration
    return st.reference.value(st.reference.duration)


def test_a_pick_goes_through_every_phase_with_the_preset_grip():
    plan = Waypoint()
    core = FakeCore(PlannerConfig(grip_time_s=0.4, release_time_s=0.5), Chooses(0, plan), grip_forces=[17.0])
    st, t, status = PlannerState(), 0.0, [ON_BAG]
    q = Q_HOME.copy()
    StepTask(core, st, Obs(t, q, status), q)
    assert st.mode == Mode.APPROACH and st.target == 0
    assert st.gripper == (0.0, 0.08, 0.0)  # wide open where it starts (by the crate, say)
    np.testing.assert_allclose(st.reference.value(st.reference.duration), plan.q_pre)
    st.tau = 0.6 * st.reference.duration
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(0.5, q, status), q)
    assert st.mode == Mode.APPROACH and st.gripper == (0.0, 0.03, 0.0)  # pre-set before it arrives
    q = Finish(st)
    StepTask(core, st, Obs(1.0, q, status), q)
    assert st.mode == Mode.DESCEND and core.waypoints.references[-1][1] == "descend"  # slow at the stipe
    q = Finish(st)
    StepTask(core, st, Obs(2.0, q, status), q)
    assert st.mode == Mode.GRIP and st.gripper == (1.0, 0.03, 17.0)
    StepTask(core, st, Obs(2.2, q, status), q)
    assert st.mode == Mode.GRIP  # closing for grip_time_s
    StepTask(core, st, Obs(2.45, q, status), q)
    assert st.mode == Mode.DETACH and st.detach_request == 0
    q = Finish(st)
    StepTask(core, st, Obs(3.0, q, [HELD]), q)
    assert st.mode == Mode.CARRY and st.detach_request == 0
    np.testing.assert_allclose(st.reference.value(st.reference.duration), Q_DROP)
    q = Finish(st)
    StepTask(core, st, Obs(5.0, q, [HELD]), q)
    # Let go as wide as the jaws came in around the stipe, no wider (in a crate).
    assert st.mode == Mode.RELEASE and st.gripper == (0.0, 0.03, 0.0) and st.detach_request is None
    StepTask(core, st, Obs(5.6, q, [HELD]), q)
    assert st.mode == Mode.IDLE and st.target is None and st.target_plan is None
    assert st.gripper == (0.0, 0.03, 0.0)  # and kept so out of the crate
    # The next target's jaws open wider: not by the crate, but on the way; its path is checked
    # at the wider jaws.
    core.strategy.target, core.strategy.plan = 1, Waypoint(q_pre=0.2, opening=0.05)
    StepTask(core, st, Obs(5.7, q, [MushroomStatus.IN_CRATE, ON_BAG]), q)
    assert st.mode == Mode.APPROACH and st.target == 1 and st.gripper == (0.0, 0.03, 0.0)
    assert core.waypoints.paths[-1][2] == pytest.approx(0.025)
    st.tau = 0.6 * st.reference.duration
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(6.0, q, [MushroomStatus.IN_CRATE, ON_BAG]), q)
    assert st.gripper == (0.0, 0.05, 0.0)


def test_once_the_stipe_is_off_the_grip_eases_to_the_carry_force():
    plan = Waypoint()
    core = FakeCore(PlannerConfig(grip_time_s=0.4), Chooses(0, plan), grip_forces=[9.0], carry_forces=[2.5])
    q = plan.descend[-1]
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=plan, mode_start=0.0, gripper=(1.0, 0.03, 9.0))
    StepTask(core, st, Obs(0.45, q, [ON_BAG]), q)
    assert st.mode == Mode.DETACH and st.gripper == (1.0, 0.03, 9.0)  # pulling: the full grip
    StepTask(core, st, Obs(0.5, q, [ON_BAG]), q)
    assert st.gripper[2] == 9.0  # still on its bag
    StepTask(core, st, Obs(0.6, q, [HELD]), q)
    assert st.mode == Mode.DETACH and st.gripper == (1.0, 0.03, 2.5)  # off: what the carry needs
    q = Finish(st)
    StepTask(core, st, Obs(0.9, q, [HELD]), q)
    assert st.mode == Mode.CARRY and st.gripper == (1.0, 0.03, 2.5)
    # Never firmer than the grip it had (a carry force above the pull's is not applied).
    core.carry_forces = [20.0]
    st2 = PlannerState(mode=Mode.CARRY, target=0, target_plan=plan, mode_start=0.0, gripper=(1.0, 0.03, 9.0))
    StepTask(core, st2, Obs(1.0, q, [HELD]), q)
    assert st2.gripper[2] == 9.0


def test_the_pull_out_is_straight_along_the_stipe_then_up_and_out_as_two_legs():
    """The pull-out's first stretch (along the stipe, where it breaks away) is a slow straight leg
    of its own ending at the first lift pose; then a free-space leg up and out; only after both
    does the carry start (one spline through both bent the first stretch off its line)."""
    pre = np.full(N, 0.3)
    grasp = pre + 0.1
    lift = np.stack([grasp, grasp + 0.02, grasp + 0.08])
    plan = TargetPlan(pre, np.stack([pre, grasp]), lift, 0.03, X_WG=None, descend_s=0.1)
    core = FakeCore(PlannerConfig(grip_time_s=0.4), Chooses(0, plan))
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=plan, mode_start=0.0, gripper=(1.0, 0.03, 9.0))
    q = grasp.copy()
    StepTask(core, st, Obs(0.45, q, [ON_BAG]), q)
    assert st.mode == Mode.DETACH
    waypoints, kind = core.waypoints.references[-1]
    assert kind == "pull_out" and len(waypoints) == 2  # slow, straight
    np.testing.assert_allclose(waypoints[-1], lift[1])
    q = Finish(st)
    StepTask(core, st, Obs(0.8, q, [HELD]), q)
    assert st.mode == Mode.DETACH  # the first leg done: on, up and out
    waypoints, kind = core.waypoints.references[-1]
    assert kind is False and len(waypoints) == 2  # at the free-space speeds
    np.testing.assert_allclose(waypoints[0], lift[1])
    np.testing.assert_allclose(waypoints[-1], lift[2])
    q = Finish(st)
    StepTask(core, st, Obs(1.0, q, [HELD]), q)
    assert st.mode == Mode.CARRY


def test_a_phase_ending_before_the_next_tick_hands_over_on_this_one():
    """A reference with less than a tick left: the next phase starts on this tick (not the next),
    its reference the old one's rest joined to one planned from the old one's end; for the
    approach (to the descend), the descend (to the grip: the jaws start closing) and the pull-out
    (up and out, then the carry). The release waits for the arm at rest."""
    pre = np.full(N, 0.3)
    grasp = pre + 0.1
    lift = np.stack([grasp, grasp + 0.02, grasp + 0.08])
    plan = TargetPlan(pre, np.stack([pre, grasp]), lift, 0.03, X_WG=None, descend_s=0.1)
    core = FakeCore(PlannerConfig(rate_hz=10.0), Chooses(0, plan))
    st = PlannerState(mode=Mode.APPROACH, target=0, target_plan=plan, gripper=(0.0, 0.03, 0.0))
    st.reference = Line([plan.q_pre - 0.2, plan.q_pre])
    st.tau = st.reference.duration - 0.06  # 0.06 s left, a tick is 0.1 s
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(1.0, q, [ON_BAG]), q)
    assert st.mode == Mode.DESCEND and st.tau == 0.0
    np.testing.assert_allclose(st.reference.value(0.0), q)  # the approach's rest first
    np.testing.assert_allclose(st.reference.value(0.06), plan.q_pre, atol=1e-9)
    np.testing.assert_allclose(st.reference.value(st.reference.duration), plan.descend[-1])
    np.testing.assert_allclose(core.waypoints.references[-1][0][0], plan.q_pre)  # planned from its end
    # The descend's last stretch: the jaws start closing on this tick (the pads meet the stipe
    # after the arm has stopped), the arm runs on to the grasp, and the grip's time counts from here.
    st.tau = st.reference.duration - 0.06
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(1.5, q, [ON_BAG]), q)
    assert st.mode == Mode.GRIP and st.gripper[0] == 1.0 and st.leg is None
    np.testing.assert_allclose(st.reference.value(st.tau), q)  # the descend's own rest
    np.testing.assert_allclose(st.reference.value(st.reference.duration), grasp)
    q = Finish(st)
    StepTask(core, st, Obs(1.6, q, [ON_BAG]), q)
    assert st.mode == Mode.GRIP
    # The pull-out's legs and the carry after it: each joined on the tick the last one ends.
    StepTask(core, st, Obs(1.5 + core.settings.grip_time_s, q, [ON_BAG]), q)
    assert st.mode == Mode.DETACH
    st.tau = st.reference.duration - 0.05
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(2.3, q, [HELD]), q)
    assert st.mode == Mode.DETACH and st.pulled  # up and out, from the end of the first leg
    np.testing.assert_allclose(core.waypoints.references[-1][0][0], lift[1])
    np.testing.assert_allclose(st.reference.value(st.reference.duration), lift[2])
    st.tau = st.reference.duration - 0.05
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(2.5, q, [HELD]), q)
    assert st.mode == Mode.CARRY
    np.testing.assert_allclose(st.reference.value(0.0), q)
    np.testing.assert_allclose(core.waypoints.paths[-1][0], plan.lift[-1])  # the carry planned from there
    np.testing.assert_allclose(st.reference.value(st.reference.duration), Q_DROP)
    # Not yet ending: nothing changes.
    st.tau = 0.0
    StepTask(core, st, Obs(2.6, q, [HELD]), q)
    assert st.mode == Mode.CARRY
    # Ending, with no lowering to join (let go where it is): the jaws open only at rest.
    st.tau = st.reference.duration - 0.05
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(3.0, q, [HELD]), q)
    assert st.mode == Mode.CARRY
    q = Finish(st)
    StepTask(core, st, Obs(3.1, q, [HELD]), q)
    assert st.mode == Mode.RELEASE
    # Over a crate the lowering is joined on, planned from the carry's end.
    q_over, q_low = Q_DROP.copy(), Q_DROP - 0.1
    ends = []

    class OverTheCrate(FakeCore):
        def ReleasePose(self, st, obs, q_cmd):
            ends.append(np.array(q_cmd))
            return q_over, q_low, ()

    core = OverTheCrate(PlannerConfig(rate_hz=10.0), Chooses(0, plan))
    st, q = _CarryEndsOverTheCrate(core, plan)
    assert st.mode == Mode.LOWER and st.gripper[0] == 1.0
    np.testing.assert_allclose(ends[-1], Q_DROP)
    np.testing.assert_allclose(st.reference.value(0.0), q)
    np.testing.assert_allclose(st.reference.value(st.reference.duration), q_low)


def _CarryEndsOverTheCrate(core, plan):
    """A carry holding the target, one tick before its reference ends at Q_DROP, stepped once:
    (its state, the commanded arm of that tick)."""
    st = PlannerState(mode=Mode.CARRY, target=0, target_plan=plan, gripper=(1.0, 0.03, 9.0))
    st.reference = Line([Q_DROP + 0.2, Q_DROP])
    st.tau = st.reference.duration - 0.05
    q = st.reference.value(st.tau)
    StepTask(core, st, Obs(4.0, q, [HELD]), q)
    return st, q


def test_a_lowering_that_must_pass_over_its_spot_first_goes_there_then_down():
    """`ReleasePose` gives a way down via the pose over its spot (the straight line would pass
    the carried mushroom over the pile): LOWER goes there first, then down; re-timed on its way
    down from there, it goes straight on down."""
    plan = Waypoint()
    q_over, q_low = Q_DROP + np.r_[0.0, 0.05, np.zeros(N - 2)], Q_DROP - np.r_[0.1, np.zeros(N - 1)]

    class OverThePile(FakeCore):
        def ReleasePose(self, st, obs, q_cmd):
            return q_over, q_low, (q_over,)

    core = OverThePile(PlannerConfig(rate_hz=10.0), Chooses(0, plan))
    st, _ = _CarryEndsOverTheCrate(core, plan)
    assert st.mode == Mode.LOWER
    waypoints, _ = core.waypoints.references[-1]
    np.testing.assert_allclose(waypoints, np.stack([Q_DROP, q_over, q_low]))  # joined at the carry's end
    low = 0.5 * (q_over + q_low)  # halfway down from the spot: straight on down
    np.testing.assert_allclose(PhaseReference(core, st, low).value(0.0), low)
    np.testing.assert_allclose(core.waypoints.references[-1][0], np.stack([low, q_low]))


def test_closing_on_nothing_gives_the_target_up_and_marks_it_failed():
    core = FakeCore(PlannerConfig(), Chooses(0, Waypoint()))
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=Waypoint(), mode_start=0.0)
    q = Waypoint().descend[-1]
    StepTask(core, st, Obs(0.5, q, [ON_BAG], fingers=(0.0, 0.0)), q)
    assert st.mode == Mode.RETREAT and 0 in st.failed and st.target is None
    assert st.gripper == (0.0, 0.08, 0.0)


def test_a_stalled_approach_is_given_up():
    core = FakeCore(PlannerConfig(stall_timeout_s=2.5), Chooses(0, Waypoint()))
    st = PlannerState()
    q = Q_HOME.copy()
    StepTask(core, st, Obs(0.0, q, [ON_BAG]), q)
    assert st.mode == Mode.APPROACH
    StepTask(core, st, Obs(2.0, q, [ON_BAG]), q)  # no progress, not yet stalled
    assert st.mode == Mode.APPROACH
    StepTask(core, st, Obs(2.6, q, [ON_BAG]), q)
    assert st.mode == Mode.RETREAT and 0 in st.failed
    # From an approach the arm may reselect at once (with reselect=True: no failure marking).
    StepTask(core, st, Obs(2.7, q, [ON_BAG]), q)
    assert core.strategy.calls[-1] is True


@pytest.mark.parametrize("mode", [Mode.DESCEND, Mode.GRIP, Mode.DETACH])
def test_a_stand_off_at_the_grasp_opens_the_jaws_and_gives_the_target_up(mode):
    """The operator stays within the evasion distance of an arm that cannot move aside (jaws at a
    stipe on its bag): after stall_timeout_s the target is given up, the jaws open first."""
    core = FakeCore(PlannerConfig(stall_timeout_s=2.5, release_time_s=0.4), Chooses(0, Waypoint()))
    st = PlannerState(mode=mode, target=0, target_plan=Waypoint(), mode_start=0.0, gripper=(1.0, 0.03, 12.0))
    st.evading = True
    StepEvading(core, st, 10.0, was_evading=False)  # the evasion begins
    assert st.evade_since == 10.0
    for t in (10.1, 11.5, 12.5):
        StepEvading(core, st, t, was_evading=True)
        assert st.mode == mode and st.target == 0 and st.gripper[0] == 1.0  # waits, still holding on
    StepEvading(core, st, 12.6, was_evading=True)
    assert st.mode == Mode.RETREAT and st.target is None and 0 in st.failed and st.gripper == OPEN
    if mode in (Mode.GRIP, Mode.DETACH):  # open before the arm moves; the way out is kept
        assert st.open_until == pytest.approx(13.0) and st.target_plan is not None


@pytest.mark.parametrize("mode", [Mode.CARRY, Mode.LOWER, Mode.APPROACH])
def test_a_long_evasion_never_lets_a_held_mushroom_go(mode):
    core = FakeCore(PlannerConfig(stall_timeout_s=2.5), Chooses(0, Waypoint()))
    st = PlannerState(mode=mode, target=0, target_plan=Waypoint(), gripper=(1.0, 0.03, 8.0), evading=True)
    StepEvading(core, st, 0.0, was_evading=False)
    StepEvading(core, st, 30.0, was_evading=True)
    assert st.mode == mode and st.target == 0 and st.gripper == (1.0, 0.03, 8.0)


def test_the_operator_taking_the_target_sends_the_robot_back():
    core = FakeCore(PlannerConfig(), Chooses(0, Waypoint()))
    st = PlannerState()
    q = Q_HOME.copy()
    StepTask(core, st, Obs(0.0, q, [ON_BAG]), q)
    StepTask(core, st, Obs(0.5, q, [TAKEN]), q)
    assert st.mode == Mode.RETREAT and 0 not in st.failed  # given up, not failed



def test_disabled_planner_stays_idle():
    core = FakeCore(PlannerConfig(enabled=False), Chooses(0, Waypoint()))
    st = PlannerState()
    StepTask(core, st, Obs(0.0, Q_HOME, [ON_BAG]), Q_HOME)
    assert st.mode == Mode.IDLE and core.strategy.calls == []


def test_co_picking_holds_the_stipe_until_the_operator_detaches_it():
    core = FakeCore(PlannerConfig(co_grip_timeout_s=5.0), CoPicking())
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=Waypoint(), mode_start=0.0)
    q = Waypoint().descend[-1]
    StepTask(core, st, Obs(1.0, q, [ON_BAG]), q)
    assert st.mode == Mode.GRIP and st.detach_request is None  # no pulling: the operator cuts
    StepTask(core, st, Obs(1.05, q, [MushroomStatus.GRIPPED_BY_OPERATOR]), q)
    assert st.mode == Mode.GRIP  # the operator's hand on the cap: held on, it twists it off
    StepTask(core, st, Obs(1.1, q, [TAKEN]), q)
    assert st.mode == Mode.RELEASE
    StepTask(core, st, Obs(1.7, q, [TAKEN]), q)
    assert st.mode == Mode.RETREAT and st.target_plan is not None  # backs out along the approach
    # RETREAT from the grasp goes back along the descend, then to the hub over the crate.
    waypoints, _ = core.waypoints.references[-1]
    np.testing.assert_allclose(waypoints[-1], Q_DROP)
    np.testing.assert_allclose(waypoints[1], Waypoint().descend[-2])


def test_handover_carries_after_the_grip_without_a_detach():
    core = FakeCore(PlannerConfig(), Handover())
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=Waypoint(), mode_start=0.0)
    q = Waypoint().descend[-1]
    StepTask(core, st, Obs(0.5, q, [TAKEN]), q)
    assert st.mode == Mode.CARRY and st.detach_request is None


def test_meeting_modes_end_a_phase_only_at_the_meeting_pose():
    st = PlannerState(mode=Mode.APPROACH, target=0, target_plan=Waypoint(), reference=Line([Q_HOME, Waypoint().q_pre]))
    st.tau = st.reference.duration
    short = Waypoint().q_pre - 0.01  # the arm held short of the reference's end (0.026 rad)
    independent = FakeCore(PlannerConfig(), Chooses(0, Waypoint()))
    # independent: the next phase starts from where the arm is, near the reference's end
    st_i = dataclasses.replace(st)
    StepTask(independent, st_i, Obs(1.0, short, [ON_BAG]), short)
    assert st_i.mode == Mode.DESCEND
    st_c = dataclasses.replace(st)
    StepTask(FakeCore(PlannerConfig(), CoPicking()), st_c, Obs(1.0, short, [ON_BAG]), short)
    assert st_c.mode == Mode.APPROACH
    # held further short (0.13 rad), independent waits too (`PRE_GRASP_TOLERANCE_RAD`)
    far = Waypoint().q_pre - 0.05
    st_f = dataclasses.replace(st)
    StepTask(independent, st_f, Obs(1.0, far, [ON_BAG]), far)
    assert st_f.mode == Mode.APPROACH


def test_phase_references_from_the_commanded_state():
    core = FakeCore(PlannerConfig(), Chooses())
    tp = Waypoint()
    q = np.full(N, 0.1)
    for mode, end, slow in ((Mode.APPROACH, tp.q_pre, False), (Mode.DESCEND, tp.descend[-1], "descend"),
                            (Mode.DETACH, tp.lift[-1], "pull_out"), (Mode.CARRY, Q_DROP, False)):  # fmt: skip
        ref = PhaseReference(core, PlannerState(mode=mode, target=0, target_plan=tp), q)
        np.testing.assert_allclose(ref.value(0.0), q)
        np.testing.assert_allclose(ref.value(ref.duration), end)
        assert core.waypoints.references[-1][1] == slow
    assert PhaseReference(core, PlannerState(mode=Mode.GRIP, target=0, target_plan=tp), q) is None
    assert PhaseReference(core, PlannerState(mode=Mode.IDLE), Q_DROP) is None  # at the hub: wait
    # Elsewhere, IDLE goes to the hub (over the crate, away from the operator's reach).
    far = np.full(N, 1.0)  # 1.5 rad from the hub: beyond PARK_TOLERANCE_S at the fake's 1 rad/s
    ref = PhaseReference(core, PlannerState(mode=Mode.IDLE), far)
    np.testing.assert_allclose(ref.value(ref.duration), Q_DROP)


def test_strategies_by_name():
    assert tuple(STRATEGIES) == PLANNER_MODES
    for name in PLANNER_MODES:
        assert MakeStrategy(name).name == name
    with pytest.raises(ValueError, match="planner.mode"):
        MakeStrategy("dance")
    assert not Independent().IsMeeting(PlannerState(mode=Mode.DESCEND))
    retreat = PlannerState(mode=Mode.RETREAT)
    assert CoPicking().IsMeeting(retreat) and not Handover().IsMeeting(retreat)
    # The retreat from a target given up backs away from a bystander, not a partner.
    st = PlannerState(mode=Mode.APPROACH, target=0)
    GiveUp(st, 1.0, PlannerConfig(), 0, failed=False)
    assert st.mode == Mode.RETREAT and st.gave_up and not CoPicking().IsMeeting(st)
    SetMode(st, Mode.APPROACH, 2.0)
    assert not st.gave_up and CoPicking().IsMeeting(st)


class FakeModel:
    p_WBase = np.array([0.0, 0.0, 0.0])


def test_independent_leaves_the_mushroom_a_predicted_hand_comes_near():
    from hrc_planner.grasp.types import GraspCandidate
    from pydrake.math import RigidTransform

    caps = np.array([[0.3, 0.0, 0.0, 0.03], [0.5, 0.0, 0.0, 0.03]])
    grasps = [GraspCandidate(RigidTransform(c[:3]), 0.03, 1.0, i) for i, c in enumerate(caps)]
    names = ("r_hand", "l_hand")
    times = np.array([0.0, 0.5, 1.0])
    hand_near_0 = np.stack([np.stack([[0.3, 0.3, 0.0], [5.0, 5.0, 5.0]])] * 2 + [np.stack([[0.3, 0.1, 0.0], [5, 5, 5]])])
    core = FakeCore(PlannerConfig(operator_claim_radius=0.2), Independent())
    core.model = FakeModel()
    obs = Observation(time=0.0, q=Q_HOME, fingers=np.zeros(2), grasps=grasps, caps=caps, status=np.array([ON_BAG, ON_BAG]))
    st = PlannerState(prediction=PredictedMotion(times, hand_near_0, names))
    assert Independent().Nearest(core, st, obs) == 1  # 0 is nearer the base but the hand gets there
    st = PlannerState(prediction=None)
    assert Independent().Nearest(core, st, obs) == 0
    st = PlannerState(prediction=None, failed=frozenset({0}))
    assert Independent().Nearest(core, st, obs) == 1
    assert Independent().Claimed(core, PlannerState(prediction=PredictedMotion(times, hand_near_0, names)), 0, caps)


def test_settings_name_the_dotted_key_and_cover_nested_blocks():
    PlannerConfig().validate()
    for changes, key in (
        (dict(d_stop=0.2), "planner.d_stop"), (dict(knots=2), "planner.knots"),
        (dict(hand_allowance=0.5), "planner.hand_allowance"), (dict(timing_backend="x"), "planner.timing_backend"),
        (dict(stall_timeout_s=float("nan")), "planner.stall_timeout_s"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=key):
            PlannerConfig(**changes).validate()
    cfg = PlannerConfig()
    cfg.separation.deceleration = -1.0
    with pytest.raises(ValueError, match=r"planner\.separation\.deceleration"):
        cfg.validate()
    cfg = PlannerConfig()
    cfg.intent.temperature = 0.0
    with pytest.raises(ValueError, match=r"planner\.intent\.temperature"):
        cfg.validate()
    assert PlannerConfig(horizon_s=0.8, knots=8).dt == pytest.approx(0.1)


def test_a_stipe_that_does_not_come_off_is_let_go_before_the_arm_backs_out_the_way_it_came():
    """The pull-out ends with the stipe still on its bag: the jaws open while the arm holds, and
    only then does it back out along the pull-out and the approach (never sideways with the pads
    on the stipe), and the mushroom is not tried again."""
    core = FakeCore(PlannerConfig(release_time_s=0.3), Chooses(0, Waypoint()))
    tp = Waypoint()
    st = PlannerState(mode=Mode.DETACH, target=0, target_plan=tp, reference=Line(tp.lift), mode_start=0.0)
    q = Finish(st)
    StepTask(core, st, Obs(1.0, q, [ON_BAG]), q)
    assert st.mode == Mode.RETREAT and st.gripper[0] == 0.0 and 0 in st.failed
    assert st.reference is None  # holding while the jaws open
    StepTask(core, st, Obs(1.2, q, [ON_BAG]), q)
    assert st.reference is None
    StepTask(core, st, Obs(1.31, q, [ON_BAG]), q)
    waypoints, _ = core.waypoints.references[-1]
    np.testing.assert_allclose(waypoints[:4], [tp.lift[-1], tp.lift[0], tp.descend[1], tp.descend[0]])
    np.testing.assert_allclose(waypoints[-1], Q_DROP)


def test_a_mushroom_without_a_plan_is_tried_again_once_a_neighbour_leaves_the_shelf():
    from hrc_planner.grasp.types import GraspCandidate
    from hrc_planner.planning.strategies import RESCAN_RADIUS_M, Rescan
    from pydrake.math import RigidTransform

    # 0 is blocked by its neighbour 3 (0.15 m away); 2 is far from both.
    caps = np.array([[0.3, 0.0, 0.0, 0.03], [0.5, 0.0, 0.0, 0.03], [0.9, 0.0, 0.0, 0.03], [0.3, 0.15, 0.0, 0.03]])
    assert np.linalg.norm(caps[3, :3] - caps[0, :3]) < RESCAN_RADIUS_M < np.linalg.norm(caps[2, :3] - caps[0, :3])
    grasps = [GraspCandidate(RigidTransform(c[:3]), 0.03, 1.0, i) for i, c in enumerate(caps)]

    class Blocked(FakeWaypoints):
        """Mushroom 0 has a plan only once mushroom 3 is out of the scene (cached per mushroom
        and side, as `Waypoints.ForMushroom` does)."""

        def __init__(self):
            super().__init__()
            self.asked = []

        def ForMushroom(self, m, grasps, q_seed, *, cache=None, removed=frozenset(), **kwargs):
            self.asked.append(m)
            if cache is not None and (m, None) in cache:
                return cache[(m, None)], 0.0
            plan = Waypoint() if (m != 0 or 3 in removed) else None
            if cache is not None:
                cache[(m, None)] = plan
            return plan, 1.0

    core = FakeCore(PlannerConfig(operator_claim_radius=0.05), Independent(), waypoints=Blocked())
    core.model = FakeModel()
    obs = Observation(time=0.0, q=Q_HOME, fingers=np.zeros(2), grasps=grasps, caps=caps, status=np.array([ON_BAG] * 4))
    st = PlannerState(prediction=None)
    assert core.strategy.Choose(core, st, obs, Q_HOME) is None  # 0 is nearest, but blocked
    assert st.failed == {0} and st.unplannable == {0} and st.ik_cache == {(0, None): None}
    m, plan, _ = core.strategy.Choose(core, st, obs, Q_HOME)
    assert m == 3  # the next nearest
    Rescan(st, frozenset(), caps)  # nothing left the shelf
    st.failed = st.failed | {1}  # a failed grip is not forgotten
    Rescan(st, frozenset({2}), caps)  # the operator took 2, far away: 0 stays given up
    assert st.removed == {2} and st.failed == {0, 1} and (0, None) in st.ik_cache
    Rescan(st, frozenset({2, 3}), caps)  # the robot took 3, next to it
    assert st.removed == {2, 3} and st.failed == {1} and st.unplannable == frozenset() and (0, None) not in st.ik_cache
    status = np.array([ON_BAG, ON_BAG, TAKEN, TAKEN])
    m, plan, _ = core.strategy.Choose(core, st, dataclasses.replace(obs, status=status), Q_HOME)
    assert m == 0 and plan is not None and core.waypoints.asked == [0, 3, 0]


def test_a_target_given_up_is_tried_again_after_a_wait_and_at_most_max_attempts_times():
    """A stalled approach gives the target up for `retry_after_s`, not for good: the operator or
    the arm that blocked it moves on. After `max_attempts` give-ups it stays given up, and one
    given up as unplannable waits for the scene to change, not for the clock."""
    from hrc_planner.planning.strategies import Retry

    s = PlannerConfig(stall_timeout_s=2.5, retry_after_s=6.0, max_attempts=2)
    core = FakeCore(s, Chooses(0, Waypoint()))
    st = PlannerState()
    q = Q_HOME.copy()
    StepTask(core, st, Obs(0.0, q, [ON_BAG]), q)
    StepTask(core, st, Obs(2.6, q, [ON_BAG]), q)  # stalled: given up at 2.6 s
    assert st.mode == Mode.RETREAT and st.failed == {0} and st.attempts == {0: 1}
    assert st.retry_at[0] == pytest.approx(2.6 + 6.0)
    Retry(st, 8.5, s.max_attempts)
    assert st.failed == {0}  # still waiting
    Retry(st, 8.6, s.max_attempts)
    assert st.failed == frozenset()  # tried again
    st = dataclasses.replace(st, mode=Mode.APPROACH, target=0, target_plan=Waypoint(), reference=None,
                             last_progress=10.0)  # fmt: skip
    StepTask(core, st, Obs(12.6, q, [ON_BAG]), q)  # stalled again: the second and last try
    assert st.failed == {0} and st.attempts == {0: 2}
    Retry(st, 100.0, s.max_attempts)
    assert st.failed == {0}  # for good
    st = PlannerState(failed=frozenset({1}), unplannable=frozenset({1}), retry_at={1: 0.0})
    Retry(st, 100.0, s.max_attempts)
    assert st.failed == {1}  # unplannable: Rescan's to take back


def test_a_static_stop_off_the_path_plans_the_phase_again_from_the_arm():
    """An arm pushed off its approach path whose way back the gate refuses: the reference is
    dropped and the next task step plans the path from where the arm is. A path just planned
    from there is kept (re-planning it would give the same), and so is a straight line at the
    grasp, which has no other way."""
    from hrc_planner.planning.task import Reroute

    core = FakeCore(PlannerConfig(), Chooses(0, Waypoint()))
    q_off = np.full(N, 0.1)  # pushed off, partway
    st = PlannerState(mode=Mode.APPROACH, target=0, target_plan=Waypoint(), reference=Line([Q_HOME, Waypoint().q_pre]),
                      tau=0.4)  # fmt: skip
    Reroute(st, q_off)
    assert st.reference is None and st.tau == 0.0
    StepTask(core, st, Obs(1.0, q_off, [ON_BAG]), q_off)
    np.testing.assert_allclose(core.waypoints.paths[-1][0], q_off)  # planned from the arm
    assert st.reference is not None and st.mode == Mode.APPROACH
    fresh = st.reference
    Reroute(st, q_off)
    assert st.reference is fresh  # planned from here already
    st = PlannerState(mode=Mode.DESCEND, target=0, target_plan=Waypoint(), reference=Line(Waypoint().descend), tau=0.05)
    Reroute(st, q_off)
    assert st.reference is not None  # at the grasp: the straight line stays


def test_settings_reject_a_max_attempts_below_one():
    with pytest.raises(ValueError, match="planner.max_attempts"):
        PlannerConfig(max_attempts=0).validate()


def test_a_timed_phase_ends_on_the_tick_its_time_is_up_despite_rounding():
    assert 0.7 - 0.4 < 0.3  # in floating point
    core = FakeCore(PlannerConfig(grip_time_s=0.3, release_time_s=0.3), Chooses(0, Waypoint()))
    q = Waypoint().descend[-1]
    st = PlannerState(mode=Mode.GRIP, target=0, target_plan=Waypoint(), mode_start=0.4, gripper=(1.0, 0.03, 9.0))
    StepTask(core, st, Obs(0.6, q, [ON_BAG]), q)
    assert st.mode == Mode.GRIP
    StepTask(core, st, Obs(0.7, q, [ON_BAG]), q)
    assert st.mode == Mode.DETACH
    st = PlannerState(mode=Mode.RELEASE, target=0, mode_start=0.4)
    StepTask(core, st, Obs(0.7, q, [HELD]), q)
    assert st.mode == Mode.IDLE


def test_out_of_the_crate_straight_up_first_even_when_a_target_is_chosen_on_the_way():
    """After a release in the crate the arm rises straight to the pose over it (a leg of its own,
    ending there), and a target chosen halfway up does not cut the leg short: the approach's
    path starts over the crate, not among the mushrooms lying in it."""
    q_over, q_low = np.full(N, -0.5), np.full(N, -0.6)

    class OverTheCrate(FakeCore):
        def ReleasePose(self, st, obs, q_cmd):
            return q_over, q_low, ()

    strategy = Chooses(0, Waypoint())
    core = OverTheCrate(PlannerConfig(release_time_s=0.5), strategy)
    st = PlannerState(mode=Mode.CARRY, target=0, target_plan=Waypoint(), gripper=(1.0, 0.03, 10.0))
    q = Q_DROP.copy()
    st.reference, st.tau = Line([q, q]), 1e-3
    StepTask(core, st, Obs(0.0, q, [HELD]), q)
    assert st.mode == Mode.LOWER
    q = Finish(st)
    np.testing.assert_allclose(q, q_low)
    StepTask(core, st, Obs(1.0, q, [HELD]), q)
    assert st.mode == Mode.RELEASE
    strategy.plan = None  # nothing to pick yet
    StepTask(core, st, Obs(1.6, q, [MushroomStatus.IN_CRATE]), q)
    assert st.mode == Mode.IDLE
    np.testing.assert_allclose(st.reference.value(0.0), q_low)
    np.testing.assert_allclose(st.reference.value(st.reference.duration), q_over)  # straight up, alone
    n_paths = len(core.waypoints.paths)
    st.tau = 0.5 * st.reference.duration
    q = st.reference.value(st.tau)  # halfway up: a target comes free
    strategy.target, strategy.plan = 1, Waypoint(q_pre=0.3)
    status = [MushroomStatus.IN_CRATE, ON_BAG]
    StepTask(core, st, Obs(1.8, q, status), q)
    assert st.mode == Mode.APPROACH and st.target == 1
    np.testing.assert_allclose(st.reference.value(0.0), q)
    np.testing.assert_allclose(st.reference.value(st.reference.duration), q_over)  # the leg goes on
    assert len(core.waypoints.paths) == n_paths  # no path planned from inside the crate
    q = Finish(st)
    StepTask(core, st, Obs(2.0, q, status), q)
    assert st.mode == Mode.APPROACH and st.exit_via is None  # at the leg's end: still approaching
    np.testing.assert_allclose(core.waypoints.paths[-1][0], q_over)  # its path from over the crate
    np.testing.assert_allclose(st.reference.value(st.reference.duration), np.full(N, 0.3))


def test_the_straight_approach_waits_for_a_lagging_arm_at_the_pre_grasp():
    """The approach's reference at its end but the commanded arm still 0.14 rad from the
    pre-grasp (a plan behind its reference): no straight approach from there (it would cut the
    corner to the stipe); once the command is on the reference, the descend starts."""
    from hrc_planner.planning.task import PRE_GRASP_TOLERANCE_RAD

    plan = Waypoint()
    core = FakeCore(PlannerConfig(rate_hz=10.0), Chooses(0, plan))
    st = PlannerState(mode=Mode.APPROACH, target=0, target_plan=plan, gripper=(0.0, 0.03, 0.0))
    st.reference = Line([plan.q_pre - 0.3, plan.q_pre])
    Finish(st)
    lagging = plan.q_pre - 0.14 / np.sqrt(N)
    assert 0.14 - 1e-9 <= np.linalg.norm(lagging - plan.q_pre) and PRE_GRASP_TOLERANCE_RAD < 0.14
    for t in (1.0, 1.1):
        StepTask(core, st, Obs(t, lagging, [ON_BAG]), lagging)
        assert st.mode == Mode.APPROACH
    q = plan.q_pre + 0.01 / np.sqrt(N)
    StepTask(core, st, Obs(1.2, q, [ON_BAG]), q)
    assert st.mode == Mode.DESCEND


def test_a_carry_planned_again_drops_the_lowering_an_earlier_plan_chose():
    """A carry whose reference is planned again (rerouted, re-timed) with no way down joined
    on: the release pose and the way out an earlier plan of it chose are dropped, so neither
    the mid-carry switch to LOWER nor the exit after the release goes by them."""
    plan = Waypoint()
    core = FakeCore(PlannerConfig(rate_hz=10.0), Chooses(0, plan))
    st = PlannerState(mode=Mode.CARRY, target=0, target_plan=plan, gripper=(1.0, 0.03, 9.0))
    st.exit_via, st.lower_to = Q_DROP + 0.05, Q_DROP - 0.1  # from an earlier plan of this carry
    q = plan.lift[-1]
    StepTask(core, st, Obs(3.0, q, [HELD]), q)
    assert st.mode == Mode.CARRY and st.reference is not None
    assert st.exit_via is None and st.lower_to is None
    np.testing.assert_allclose(st.reference.value(st.reference.duration), Q_DROP)
