"""Closed-loop runs of a scenario: the simulation, the shelf bookkeeping and the metrics.

`Simulate(scenario, ...)` builds the station, then advances the simulator in short steps; between
steps a `WorldManager` does what the multibody model does not: it releases a mushroom from its
bag when it is picked (the robot pulling on a gripped stipe, or the operator's detach), carries a
mushroom in the operator's hand and puts it in the operator's crate, decides when a released
mushroom has landed in the robot's crate (picked) or elsewhere (dropped), and records the
metrics: robot-operator separation from SceneGraph's own signed distances between the robot's
collision geometry and the operator's capsules, contacts, peak contact forces per mushroom,
cycle times and the planner's solve times.
"""

from __future__ import annotations

import gc
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from tqdm import tqdm

from hrc_planner.control.detachment import CalcGripperWrenchOnMushroom, CheckBreakaway
from hrc_planner.control.operator_contact import AssessOperatorContacts
from hrc_planner.errors import WriteBytesAtomic
from hrc_planner.planning.types import MushroomStatus
from hrc_planner.sim.scenario import Scenario
from hrc_planner.sim.station import HrcStation, MakeHrcStation, OperatorGripPoint, ReleasePythonSystems, TrimHeap
from hrc_planner.sim.conflicts import MASKING_MODES, ConflictCounter, OperatorHeadingFor, RetreatCounter, RobotCycles
from hrc_planner.sim.delays import ResponseTimeline
from hrc_planner.sim.sleeping import SettledMushrooms

# The robot's crate stays awake (sim/sleeping.py) while a finger is this near its box [m].
SETTLE_HAND_MARGIN_M = 0.05
ON_BAG, TAKEN_BY_OPERATOR, HELD_BY_ROBOT, IN_CRATE, LOST, GRIPPED_BY_OPERATOR, IN_OPERATOR_CRATE = (
    MushroomStatus.ON_BAG, MushroomStatus.TAKEN_BY_OPERATOR, MushroomStatus.HELD_BY_ROBOT,
    MushroomStatus.IN_CRATE, MushroomStatus.LOST, MushroomStatus.GRIPPED_BY_OPERATOR,
    MushroomStatus.IN_OPERATOR_CRATE,
)  # fmt: skip
# Each finger pressing a stipe with at least this force holds it (the grip policy's forces are
# 10-20 N) [N].
JAWS_HOLD_FORCE_N = 1.0


@dataclass
class RunMetrics:
    """What one closed-loop run measured (the keys of `hrc-planner simulate --json`)."""

    duration_s: float = 0.0
    picked_robot: int = 0
    picked_operator: int = 0
    dropped: int = 0
    cycle_time_s: Optional[float] = None  # mean robot cycle: mushroom first targeted -> let go in the crate
    min_separation_m: Optional[float] = None  # robot geometry to operator capsules
    robot_operator_contacts: int = 0  # contact episodes (separation <= 0)
    peak_force_n: float = 0.0  # largest single contact force on any mushroom [N]
    peak_force_per_mushroom_n: list = field(default_factory=list)
    peak_pressure_per_mushroom_pa: list = field(default_factory=list)
    damage_rate: Optional[float] = None  # damaged / handled mushrooms
    drop_rate: Optional[float] = None  # dropped / handled mushrooms
    damaged: int = 0
    iso_limit_exceeded: bool = False  # any robot-operator contact beyond its ISO/TS 15066 limit
    operator_contact_peak_force_n: float = 0.0
    replan_ms_p50: Optional[float] = None
    replan_ms_p99: Optional[float] = None
    # The same ticks' CPU time in the planner's thread: their cost without the waits for a core
    # (beside other jobs a tick's wall time also counts the time it was not running).
    replan_cpu_ms_p50: Optional[float] = None
    replan_cpu_ms_p99: Optional[float] = None
    replans: int = 0
    replan_ms_total: float = 0.0  # wall time spent in the planner's QP ticks
    task_ms_total: float = 0.0  # wall time spent in per-target IK (grasp waypoints)
    planner_holds: int = 0  # ticks on which the planner fell back to holding
    real_time_factor: float = 0.0
    wall_s: float = 0.0
    replay: Optional[str] = None
    replay_bytes: Optional[int] = None  # size of the HTML replay [bytes], or None
    seed: int = 0
    # The collaboration study's measures (docs/metrics.md).
    policy: str = ""
    throughput_per_min: float = 0.0  # mushrooms in either crate per minute (operator + robot)
    mushroom_cycle_time_s: Optional[float] = None  # mean over every completed pick, both agents
    operator_cycle_time_s: Optional[float] = None  # mean operator cycle: reach start -> placed
    # The robot's response to the operator's reaches (hrc_planner.sim.delays, docs/metrics.md
    # "Response to the operator"): the mean delay from a reach the robot can respond to until
    # it is at a fitting pre-configured grasp (censored at the window); None without robot.
    interaction_delay_s: Optional[float] = None
    interaction_delays: int = 0  # reaches that gave an interaction delay (eligible, resolved)
    response_rate: Optional[float] = None  # of those, the share answered by their deadline
    single_cycle_s: Optional[float] = None  # mean reach onset -> the responding pick let go in the crate
    single_cycles: int = 0
    reaches_busy: int = 0  # reaches left out: the robot was busy at the onset
    reaches_unreachable: int = 0  # ... it had nothing it could do
    reaches_unresolved: int = 0  # ... their deadline lies after the run's end
    # The shared shelf (docs/metrics.md).
    conflicts: int = 0  # episodes of the robot's target = the mushroom the operator heads for
    robot_retreats: int = 0  # targets the planner gave up before holding them (-> RETREAT)
    operator_hesitation_s: float = 0.0  # time the operator stood waiting for the robot [s]
    operator_switches: int = 0  # targets the operator switched away from (the robot in the way)
    # Co-picking (docs/metrics.md): mushrooms the operator twisted off while the robot's jaws
    # held the stipe, and the operator's time waiting, cap gripped, for the jaws.
    co_picks: int = 0
    operator_partner_wait_s: float = 0.0
    robot_idle_s: float = 0.0  # time the robot waited (IDLE or HOLD) [s]
    safety_stops: int = 0  # protective stops: episodes of evasion or separation-monitor stops
    # Collision-free, gentle handling (docs/metrics.md).
    robot_static_contacts: int = 0  # contact episodes of robot geometry with shelf, bags, crates, pedestal
    robot_static_peak_force_n: float = 0.0
    nontarget_mushroom_contacts: int = 0  # episodes of robot geometry on a mushroom but its target
    nontarget_mushroom_peak_force_n: float = 0.0
    # The first of those episodes, in time order: {"t", "robot_body", "other" ("static" or
    # "mushroom"), "other_body", "force_n"} (hrc_planner.control.contacts.EPISODE_LOG_SIZE).
    contact_episodes: list = field(default_factory=list)
    margin_violations: int = 0  # run-loop steps with the clearance to the operator below d_stop
    protective_stops: int = 0  # the planner's certification-gate stops (its diagnostics)
    damage_causes: list = field(default_factory=list)  # per mushroom: "grip", "collision", "landing", "pile"
    peak_force_by_cause_n: dict = field(default_factory=dict)  # largest contact force of each cause [N]
    # False when the run was stopped early (`Simulate(stop=...)`): duration_s is then the time
    # reached, and every other metric covers that time only.
    complete: bool = True


class WorldManager:
    """Shelf bookkeeping and metrics between simulator steps (see the module docstring)."""

    def __init__(self, station: HrcStation, simulator: Simulator):
        self.st = station
        self.sim = simulator
        plant = station.plant
        root = simulator.get_mutable_context()
        self.root = root
        self.plant_context = plant.GetMyMutableContextFromRoot(root)
        self.sg_context = station.scene_graph.GetMyMutableContextFromRoot(root)
        self._filters = {}  # mushroom -> transient collision filter id
        self.shelf_context = station.shelf_state.GetMyMutableContextFromRoot(root)
        self.planner_context = station.planner.GetMyContextFromRoot(root)
        wc = station.workcell
        self.n = len(wc.mushrooms)
        self.status = np.full(self.n, ON_BAG, dtype=int)
        self.bodies = [plant.get_body(b) for b in wc.mushroom_bodies]
        # The mushrooms on their bags held by locked joints (out of the contact solve) until
        # picked, in place of their weld constraints.
        wc.Anchor(plant, self.plant_context)
        self.picked_robot = self.picked_operator = self.dropped = 0
        self.cycles = RobotCycles()
        self.last_target: Optional[int] = None
        self.released_at: dict[int, float] = {}
        self.operator_holding: Optional[int] = None
        self.n_events = 0
        self.solve_ms: list[float] = []  # the planner's QP wall time, per tick seen
        self.solve_cpu_ms: list[float] = []  # ... and its CPU time in the planner's thread
        self._qp_ticks = 0
        self.diagnostics = None  # the planner's diagnostics at the last step
        self.min_separation = np.inf
        self.contacts = 0
        self._in_contact = False
        self.holds = 0
        self.step = 0.02
        self.robot_idle_s = 0.0
        self.safety_stops = 0
        self._stopped = False
        # The timelines of the response measures, the conflicts and the retreats; the task mode
        # is the plan's mode with HOLD and EVADE (which interrupt it) left out.
        self.response = ResponseTimeline(station.scenario.planner.mode)
        self.conflict_counter = ConflictCounter()
        self.retreat_counter = RetreatCounter()
        self._task_mode = "HOLD"
        self.robot_workspace = np.asarray(station.grasp_source.workspace, dtype=bool)
        self.operator_status = None
        self._operator_reach: dict[int, float] = {}
        self.operator_cycle_times: list[float] = []
        self._last_capsule_d = None
        self.damage_context = station.damage_monitor.GetMyMutableContextFromRoot(root)
        self.finger_bodies = [
            plant.GetBodyByName(n, station.robot).index() for n in ("panda_leftfinger", "panda_rightfinger")
        ]
        # Robot collision geometry against the operator's capsules, for the separation metric:
        # spheres exactly and in closed form, other shapes through SceneGraph pair queries.
        self.sphere_bodies, self.sphere_p_BS, self.sphere_r, self.pairs = [], [], [], []
        if station.operator_geometry is not None:
            from pydrake.geometry import Sphere

            inspector = station.scene_graph.model_inspector()
            for b in plant.GetBodyIndices(station.robot):
                body = plant.get_body(b)
                for g in plant.GetCollisionGeometriesForBody(body):
                    shape = inspector.GetShape(g)
                    if isinstance(shape, Sphere):
                        self.sphere_bodies.append(body)
                        self.sphere_p_BS.append(inspector.GetPoseInFrame(g).translation())
                        self.sphere_r.append(shape.radius())
                    else:
                        self.pairs += [(g, o) for o in station.operator_geometry.geometry_ids]
            self.sphere_p_BS = np.array(self.sphere_p_BS).reshape(-1, 3)
            self.sphere_r = np.array(self.sphere_r)
        crate = station.scenario.crate
        self.crate_lo = np.asarray(crate.xyz) - [0.5 * crate.size[0], 0.5 * crate.size[1], crate.size[2]]
        self.crate_hi = np.asarray(crate.xyz) + [0.5 * crate.size[0], 0.5 * crate.size[1], 0.05]
        self.op_crate = station.scenario.operator.crate
        self.d_stop = station.scenario.planner.d_stop
        self.margin_violations = 0
        self.co_picks = 0
        self.jaws_hold: Optional[int] = None  # the mushroom both fingers press, at the last step
        # Mushrooms at rest in the crates sleep (locked free joints) until something comes in.
        self.settled = SettledMushrooms(self.n, station.scenario.sleep) if wc.free_joints else None
        self.finger_body_objects = [plant.get_body(b) for b in self.finger_bodies]

    # ------------------------------------------------------------------
    def _Release(self, i: int) -> None:
        self.st.workcell.Release(self.st.plant, self.plant_context, i)

    def _SetCollisions(self, i: int, enabled: bool) -> None:
        """Turns mushroom i's collisions off (while the operator carries it) or back on."""
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        manager = self.st.scene_graph.collision_filter_manager(self.sg_context)
        if not enabled:
            plant = self.st.plant
            mine = plant.GetCollisionGeometriesForBody(self.bodies[i])
            everything = self.st.scene_graph.model_inspector().GetAllGeometryIds()
            self._filters[i] = manager.ApplyTransient(
                CollisionFilterDeclaration().ExcludeBetween(GeometrySet(mine), GeometrySet(everything))
            )
        elif i in self._filters:
            manager.RemoveDeclaration(self._filters.pop(i))

    def _JawsHold(self, results, i: Optional[int]) -> bool:
        """Whether both fingers press mushroom i with at least JAWS_HOLD_FORCE_N."""
        if i is None:
            return False
        st = self.st
        inspector = st.scene_graph.model_inspector()
        spec = st.workcell.mushrooms[i]
        p = spec.p_WM + spec.embed * spec.stipe_axis_W
        return all(
            np.linalg.norm(CalcGripperWrenchOnMushroom(results, st.plant, inspector, self.bodies[i].index(), [f], p)[0])
            >= JAWS_HOLD_FORCE_N
            for f in self.finger_bodies
        )

    def _SetBodyPose(self, i: int, X_WB: RigidTransform) -> None:
        plant = self.st.plant
        plant.SetFreeBodyPose(self.plant_context, self.bodies[i], X_WB)
        plant.SetFreeBodySpatialVelocity(self.plant_context, self.bodies[i], SpatialVelocity.Zero())

    def Step(self, t: float) -> None:
        st = self.st
        plant = st.plant
        results = plant.get_contact_results_output_port().Eval(self.plant_context)
        # The planner pulls on a gripped stipe; it comes off past the breakaway force or torque.
        detach = st.planner.GetOutputPort("detach_request").Eval(self.planner_context)
        if detach is not None and self.status[detach] == ON_BAG:
            spec = st.workcell.mushrooms[detach]
            force, torque = CalcGripperWrenchOnMushroom(
                results, plant, st.scene_graph.model_inspector(), self.bodies[detach].index(),
                self.finger_bodies, spec.p_WM + spec.embed * spec.stipe_axis_W,
            )  # fmt: skip
            if CheckBreakaway(force, torque, spec.stipe_axis_W, st.scenario.breakaway).detached:
                self._Release(detach)
                self.status[detach] = HELD_BY_ROBOT
        plan = st.planner.GetOutputPort("plan").Eval(self.planner_context)
        diag = st.planner.GetOutputPort("diagnostics").Eval(self.planner_context)
        if diag.qp_ticks > self._qp_ticks:  # a QP tick since the last step (the planner is slower)
            self.solve_ms.append(diag.solve_ms)
            self.solve_cpu_ms.append(diag.solve_cpu_ms)
            self._qp_ticks = diag.qp_ticks
        self.diagnostics = diag
        if plan.target_id != self.last_target:
            self.cycles.Target(t, plan.target_id)
        self.last_target = plan.target_id
        if plan.mode in ("IDLE", "HOLD"):
            self.robot_idle_s += self.step
        stopped = plan.mode == "EVADE" or plan.status == "ok_ssm_too_close"
        if stopped and not self._stopped:
            self.safety_stops += 1
        self._stopped = stopped
        last_task_mode = self._task_mode
        if plan.mode not in MASKING_MODES:
            self._task_mode = plan.mode
        if self._task_mode == "DESCEND" and last_task_mode != "DESCEND" and plan.target_id is not None:
            self.response.Arrival(t, plan.target_id)  # at a pre-configured grasp
        self.retreat_counter.Step(plan.mode, plan.target_id)
        # (In any mode: a protective stop, HOLD, keeps the jaws where they are.)
        self.jaws_hold = plan.target_id if self._JawsHold(results, plan.target_id) else None
        # Robot-held mushrooms: released in the crate, or dropped.
        for i in np.flatnonzero(self.status == HELD_BY_ROBOT):
            if (plan.mode in ("RELEASE", "IDLE") or plan.target_id != i) and i not in self.released_at:
                self.released_at[i] = t
                st.damage_monitor.MarkReleased(self.damage_context, int(i), t)
            if i in self.released_at and t - self.released_at[i] > 0.6:
                p = plant.EvalBodyPoseInWorld(self.plant_context, self.bodies[i]).translation()
                if np.all(p >= self.crate_lo) and np.all(p <= self.crate_hi):
                    self.status[i] = IN_CRATE
                    self.picked_robot += 1
                    self.cycles.Pick(self.released_at[i], int(i))  # where the jaws let go in the crate
                    self.response.Pick(self.released_at[i], int(i))
                else:
                    self.status[i] = LOST
                    self.dropped += 1
                    st.damage_monitor.MarkDropped(self.damage_context, i)
        self.response.Sample(t, self._task_mode, bool(np.any(self.status == HELD_BY_ROBOT)))
        # The operator's events.
        heading_for = None
        if st.operator_source is not None:
            source_ctx = st.operator_source.GetMyContextFromRoot(self.root)
            status = st.operator_source.GetOutputPort("operator_status").Eval(source_ctx)
            self.operator_status = status
            heading_for = OperatorHeadingFor(status.phase, status.current_target)
            for e in status.events[self.n_events:]:
                i = e.mushroom_id
                if e.kind == "reach_start":
                    self.response.Reach(e.time, i, self._Reachable(i))
                    self._operator_reach.setdefault(i, e.time)
                if e.kind == "detach":
                    self.response.Detach(e.time, i)
                if e.kind == "grip" and self.status[i] == ON_BAG:
                    self.status[i] = GRIPPED_BY_OPERATOR  # the hand on its cap, still on its bag
                elif e.kind == "detach" and self.status[i] == GRIPPED_BY_OPERATOR:
                    self.co_picks += self.jaws_hold == i  # twisted off with the stipe in the jaws
                    self.status[i] = TAKEN_BY_OPERATOR
                    self._Release(i)
                    self.operator_holding = i
                    self._SetCollisions(i, False)  # carried kinematically: it must not push
                elif e.kind == "place" and self.operator_holding == i:
                    self.operator_holding = None
                    self.status[i] = IN_OPERATOR_CRATE  # out of the hand: nothing to hand over
                    self._SetCollisions(i, True)
                    self.picked_operator += 1
                    if i in self._operator_reach:
                        self.operator_cycle_times.append(e.time - self._operator_reach[i])
                    self._PlaceInOperatorCrate(i, t)
            self.n_events = len(status.events)
            if self.operator_holding is not None:
                frame = st.operator_source.GetOutputPort("skeleton").Eval(source_ctx)
                hands = [frame.joint("r_hand"), frame.joint("l_hand")]
                spec = st.workcell.mushrooms[self.operator_holding]
                grip = OperatorGripPoint(spec, st.scenario.operator.grip)
                X = plant.EvalBodyPoseInWorld(self.plant_context, self.bodies[self.operator_holding])
                hand = min(hands, key=lambda h: np.linalg.norm(h - X.translation()))
                self._SetBodyPose(
                    self.operator_holding,
                    RigidTransform(X.rotation(), hand - X.rotation().multiply(spec.X_WM().inverse().multiply(grip))),
                )
        self.conflict_counter.Step(t, plan.target_id, heading_for)
        # Robot-operator separation, and the force of any contact on the operator's body region.
        if st.operator_geometry is not None:
            per_capsule = self._Separation()
            d = float(per_capsule.min())
            self.min_separation = min(self.min_separation, d)
            geometry = st.operator_geometry
            for contact in AssessOperatorContacts(
                t, per_capsule, self._last_capsule_d, self.step, geometry.regions,
                geometry.capsule_names, st.scenario.operator_contact,
            ):  # fmt: skip
                st.damage_monitor.RecordOperatorContact(self.damage_context, contact)
            self._last_capsule_d = per_capsule
            self.margin_violations += d < self.d_stop
            touching = d <= 0.0
            if touching and not self._in_contact:
                self.contacts += 1
            self._in_contact = touching
        # Publish the shelf state to the operator and the planner. The robot's target is
        # reserved: an operator told it (`operator.sees_robot_target`) leaves it alone.
        reserved = np.zeros(self.n, dtype=bool)
        if plan.target_id is not None:
            reserved[plan.target_id] = True
        st.shelf_state.SetStatus(self.shelf_context, self.status, reserved, plan.target_id, self.jaws_hold)
        # The fingers may hold the target and what the robot holds; on others they collide.
        st.damage_monitor.SetGripTargets(self.damage_context, reserved | (self.status == HELD_BY_ROBOT))
        if plan.mode == "HOLD":
            self.holds += 1
        if self.settled is not None:
            self._Settle()

    def _Settle(self) -> None:
        """Locks the mushrooms that came to rest in a crate, and wakes a crate's sleepers when
        another mushroom comes in or when the robot holds one or has its hand in or over its
        crate (sim/sleeping.py)."""
        plant, ctx = self.st.plant, self.plant_context
        crate_of = np.full(self.n, -1, dtype=int)
        crate_of[self.status == IN_CRATE] = 0
        crate_of[self.status == IN_OPERATOR_CRATE] = 1
        awake = set()
        margin = SETTLE_HAND_MARGIN_M
        fingers = [plant.EvalBodyPoseInWorld(ctx, b).translation() for b in self.finger_body_objects]
        if np.any(self.status == HELD_BY_ROBOT) or any(
            np.all(p >= self.crate_lo - margin) and np.all(p <= self.crate_hi + margin) for p in fingers
        ):  # fmt: skip
            awake.add(0)

        def motion(i: int) -> tuple[float, float]:
            V = plant.EvalBodySpatialVelocityInWorld(ctx, self.bodies[i])
            return float(np.linalg.norm(V.translational())), float(np.linalg.norm(V.rotational()))

        lock, wake = self.settled.Step(self.step, crate_of, awake, motion)
        joints = self.st.workcell.free_joints
        for i in lock:
            joints[i].Lock(ctx)
        for i in wake:
            joints[i].Unlock(ctx)

    def _Reachable(self, target: int) -> bool:
        """Whether the robot could respond to a reach for `target` now: in independent picking
        some other mushroom in its workspace is still on the bags, in the meeting modes the
        target is (hrc_planner.sim.delays)."""
        on_bag = (self.status == ON_BAG) & self.robot_workspace
        if self.response.rule == "same":
            return bool(on_bag[target])
        return bool(np.delete(on_bag, target).any())

    def _PlaceInOperatorCrate(self, i: int, t: float) -> None:
        """Sets mushroom i down in the operator's crate, at rest and lying as a shiitake lies on a
        floor, 3 mm above the floor or the mushrooms already there (sim.placing)."""
        from pydrake.math import RotationMatrix

        from hrc_planner.sim.placing import InCrate, PlaceInCrate, RestingOrientation

        plant, wc = self.st.plant, self.st.workcell
        poses = [plant.EvalBodyPoseInWorld(self.plant_context, b) for b in self.bodies]
        others = [
            (wc.mushrooms[j], X.rotation().matrix(), X.translation())
            for j, X in enumerate(poses)
            if j != i and InCrate(self.op_crate, X.translation())
        ]
        R = RotationMatrix(RestingOrientation(wc.mushrooms[i], poses[i].rotation().matrix()))
        rng = np.random.default_rng(i)
        preferred = np.asarray(self.op_crate.xyz[:2]) + rng.uniform([-0.08, -0.05], [0.08, 0.05])
        place = PlaceInCrate(wc.mushrooms[i], R.matrix(), self.op_crate, others, preferred_xy=preferred)
        self._SetBodyPose(i, RigidTransform(R, place.p_WM))
        self.st.damage_monitor.MarkReleased(self.damage_context, i, t)

    def _Separation(self) -> np.ndarray:
        """Per operator capsule, the smallest signed distance to the robot's geometry [C] [m]."""
        from hrc_planner.planning.robot_model import SphereCapsuleDistances

        st, plant = self.st, self.st.plant
        ids = st.operator_geometry.geometry_ids
        d = np.full(len(ids), np.inf)
        if len(self.sphere_r):
            p_WS = np.array([
                plant.EvalBodyPoseInWorld(self.plant_context, b).multiply(p)
                for b, p in zip(self.sphere_bodies, self.sphere_p_BS)
            ])  # fmt: skip
            geometry_ctx = st.operator_geometry.GetMyContextFromRoot(self.root)
            frame = st.operator_geometry.GetInputPort("skeleton").Eval(geometry_ctx)
            a, b, r = st.body_model.segments(frame.joints)
            d = SphereCapsuleDistances(p_WS, self.sphere_r, a, b, r)[0].min(axis=0)
        if self.pairs:
            query = st.scene_graph.get_query_output_port().Eval(self.sg_context)
            column = {g: k for k, g in enumerate(ids)}
            for g_robot, g_op in self.pairs:
                k = column[g_op]
                d[k] = min(d[k], query.ComputeSignedDistancePairClosestPoints(g_robot, g_op).distance)
        return d


def Simulate(
    scenario: Scenario,
    *,
    duration: Optional[float] = None,
    meshcat=None,
    record_html: Optional[Path] = None,
    progress: bool = True,
    step: float = 0.02,
    stop: Optional[Callable[[], bool]] = None,
) -> RunMetrics:
    """Runs the closed loop of `scenario` and returns its metrics.

    Args:
        scenario: a validated Scenario.
        duration: simulated seconds (default: scenario.simulation_duration).
        meshcat: a Meshcat to show the run in (live), or None.
        record_html: when given (needs `meshcat`), the run is recorded and saved there as a
            self-contained HTML replay (its keyframes reduced by `sim.replay.CompactReplayHtml`;
            the overlays sampled every `OVERLAY_RECORD_PERIOD_S`).
        progress: show a progress bar on stderr.
        step: the world manager's period [s].
        stop: asked between steps; when it returns True the run ends there, and its metrics
            (marked complete false) cover the time reached.
    """
    duration = scenario.simulation_duration if duration is None else float(duration)
    station = MakeHrcStation(scenario, meshcat)
    try:
        return _RunStation(station, scenario, duration, meshcat, record_html, progress, step, stop)
    finally:
        # A worker runs many of these: what the Python systems hold goes with the run, and the
        # heap it freed goes back to the operating system.
        ReleasePythonSystems(station.diagram)
        del station
        gc.collect()
        TrimHeap()


def _RunStation(station, scenario: Scenario, duration: float, meshcat, record_html, progress: bool, step: float,
                stop) -> RunMetrics:  # fmt: skip
    """`Simulate`'s loop and metrics on a built station."""
    from hrc_planner.sim.replay import OVERLAY_RECORD_PERIOD_S, CompactReplayHtml, ReplayOverlay

    simulator = Simulator(station.diagram)
    simulator.set_target_realtime_rate(scenario.simulator_config.target_realtime_rate)
    simulator.Initialize()
    world = WorldManager(station, simulator)
    world.step = step
    overlay = ReplayOverlay(station, meshcat) if meshcat is not None else None
    if record_html is not None and meshcat is not None:
        station.visualizer.StartRecording(False)
    wall0 = time.perf_counter()
    t = 0.0
    bar = tqdm(total=round(duration, 3), unit="sim s", disable=not progress or duration < 3.0, mininterval=2.0,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")  # fmt: skip
    next_overlay = 0.0
    overlay_period = scenario.visualization.publish_period
    if record_html is not None:
        overlay_period = max(overlay_period, OVERLAY_RECORD_PERIOD_S)
    while t < duration - 1e-9:
        if stop is not None and stop():
            break
        t_next = min(t + step, duration)
        simulator.AdvanceTo(t_next)
        world.Step(t_next)
        if overlay is not None and t_next >= next_overlay:
            overlay.Update(simulator.get_context(), t_next, recording=record_html is not None)
            next_overlay = t_next + overlay_period
        bar.update(t_next - t)
        t = t_next
    bar.close()
    wall = time.perf_counter() - wall0
    complete = t >= duration - 1e-9
    duration = round(t, 9) if not complete else duration

    replay = replay_bytes = None
    if record_html is not None and meshcat is not None:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
        record_html = Path(record_html)
        record_html.parent.mkdir(parents=True, exist_ok=True)
        html = CompactReplayHtml(meshcat.StaticHtml()).encode("utf-8")
        WriteBytesAtomic(record_html, html)
        replay, replay_bytes = str(record_html), len(html)

    solve, solve_cpu = np.asarray(world.solve_ms), np.asarray(world.solve_cpu_ms)
    diag = world.diagnostics
    report = station.damage_monitor.GetOutputPort("contact_report").Eval(
        station.damage_monitor.GetMyContextFromRoot(simulator.get_context())
    )
    op_forces = [c.force_n for c in report.operator_contacts]
    response = world.response.Metrics(max(duration, t))  # t: the last step (duration is rounded)
    robot_on = station.scenario.planner.enabled
    op_status = world.operator_status
    cycles = world.cycles.cycle_times + world.operator_cycle_times
    return RunMetrics(
        duration_s=duration,
        picked_robot=world.picked_robot,
        picked_operator=world.picked_operator,
        dropped=world.dropped,
        cycle_time_s=float(np.mean(world.cycles.cycle_times)) if world.cycles.cycle_times else None,
        min_separation_m=float(world.min_separation) if np.isfinite(world.min_separation) else None,
        robot_operator_contacts=world.contacts,
        peak_force_n=float(np.max(report.peak_force_n)) if world.n else 0.0,
        peak_force_per_mushroom_n=[round(float(f), 3) for f in report.peak_force_n],
        peak_pressure_per_mushroom_pa=[round(float(p), 1) for p in report.peak_pressure_pa],
        damage_rate=report.damage_rate,
        drop_rate=report.drop_rate,
        damaged=int(np.sum(report.damaged)),
        iso_limit_exceeded=bool(report.iso_limit_exceeded),
        operator_contact_peak_force_n=float(max(op_forces, default=0.0)),
        replan_ms_p50=float(np.percentile(solve, 50)) if solve.size else None,
        replan_ms_p99=float(np.percentile(solve, 99)) if solve.size else None,
        replan_cpu_ms_p50=float(np.percentile(solve_cpu, 50)) if solve_cpu.size else None,
        replan_cpu_ms_p99=float(np.percentile(solve_cpu, 99)) if solve_cpu.size else None,
        replans=int(diag.qp_ticks) if diag is not None else 0,
        replan_ms_total=float(diag.solve_ms_total) if diag is not None else 0.0,
        task_ms_total=float(diag.task_ms_total) if diag is not None else 0.0,
        planner_holds=world.holds,
        real_time_factor=duration / wall if wall > 0 else 0.0,
        wall_s=wall,
        replay=replay,
        replay_bytes=replay_bytes,
        seed=scenario.random_seed,
        policy=station.scenario.policy,
        throughput_per_min=60.0 * (world.picked_robot + world.picked_operator) / duration if duration > 0 else 0.0,
        mushroom_cycle_time_s=float(np.mean(cycles)) if cycles else None,
        operator_cycle_time_s=float(np.mean(world.operator_cycle_times)) if world.operator_cycle_times else None,
        interaction_delay_s=response.interaction_delay_s if robot_on else None,
        interaction_delays=response.interaction_delays if robot_on else 0,
        response_rate=response.response_rate if robot_on else None,
        single_cycle_s=response.single_cycle_s if robot_on else None,
        single_cycles=response.single_cycles if robot_on else 0,
        reaches_busy=response.busy if robot_on else 0,
        reaches_unreachable=response.unreachable if robot_on else 0,
        reaches_unresolved=response.unresolved if robot_on else 0,
        conflicts=world.conflict_counter.conflicts,
        robot_retreats=world.retreat_counter.retreats,
        operator_hesitation_s=float(op_status.hesitation_s) if op_status is not None else 0.0,
        co_picks=world.co_picks,
        operator_partner_wait_s=float(op_status.partner_wait_s) if op_status is not None else 0.0,
        operator_switches=int(op_status.switches) if op_status is not None else 0,
        robot_idle_s=float(world.robot_idle_s),
        safety_stops=world.safety_stops,
        robot_static_contacts=report.robot_static_contacts,
        robot_static_peak_force_n=round(float(report.robot_static_peak_force_n), 3),
        nontarget_mushroom_contacts=report.nontarget_mushroom_contacts,
        nontarget_mushroom_peak_force_n=round(float(report.nontarget_mushroom_peak_force_n), 3),
        contact_episodes=_NamedEpisodes(station.plant, report.contact_episodes),
        margin_violations=int(world.margin_violations),
        protective_stops=int(getattr(diag, "protective_stops", 0)) if diag is not None else 0,
        damage_causes=[list(c) for c in report.damage_causes],
        peak_force_by_cause_n={k: round(v, 3) for k, v in report.peak_force_by_cause_n.items()},
        complete=complete,
    )


def _NamedEpisodes(plant, started) -> list:
    """The damage monitor's logged contact episodes with the bodies' names."""
    from pydrake.multibody.tree import BodyIndex

    def name(i: int) -> str:
        return plant.get_body(BodyIndex(int(i))).name()

    return [{"t": round(t, 3), "robot_body": name(r), "other": kind, "other_body": name(o), "force_n": round(f, 3)}
            for t, r, (kind, o), f in started]  # fmt: skip


def WriteRunOutputs(out_dir: Path, scenario: Scenario, metrics: RunMetrics) -> None:
    """Writes the run's config (scenario) and seed beside its metrics."""
    from pydrake.common.yaml import yaml_dump_typed

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # One named scenario ("run"), so `simulate --scenario DIR/scenario.yaml` repeats the run.
    (out_dir / "scenario.yaml").write_text(yaml_dump_typed(scenario, child_name="run"))
    (out_dir / "metrics.json").write_text(json.dumps(asdict(metrics), indent=2))
