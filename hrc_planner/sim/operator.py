"""Drake systems that put the picking operator into the workcell simulation.

- `OperatorSource`: runs a `PickingOperator` at a periodic update; outputs its true skeleton
  and its status (target, phase, events, hesitation), and answers oracle queries of its future
  poses. It sees the robot (`robot_points`: its gripper and arm) and reacts to it in the way
  of its reach.
- `FramePositions`: frames' positions in world from the plant's body poses (the robot's
  gripper and arm, as the operator sees them).
- `SkeletonObserver`: the robot's view of the skeleton: sampled, noisy, with occluded joints.
- `AddOperatorGeometry` / `OperatorGeometry`: the operator's capsules in SceneGraph, posed
  from the skeleton, visible to illustration, perception and proximity queries but filtered
  from the MultibodyPlant's contact computation.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Capsule,
    CollisionFilterDeclaration,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    GeometrySet,
    MakePhongIllustrationProperties,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21
from hrc_planner.skeleton.picking import OperatorConfig, OperatorEvent, PickingOperator

SKIN_RGBA = (0.87, 0.68, 0.56, 1.0)


@dataclass
class OperatorStatus:
    """What the simulator and the metrics read about the operator.

    Attributes:
        time: time of the operator's last update [s].
        phase: current phase (one of hrc_planner.skeleton.picking.PHASES).
        current_target: mushroom of the current cycle, or None.
        holding: mushroom in the operator's hand, or None.
        reach_start_time: start of the current cycle's reach [s] (may be ahead), or None.
        events: every event so far, in time order.
        hesitating: the mushroom the operator waits for (the robot in the way), or None.
        hesitation_s: total time spent hesitating so far [s].
        switches: targets switched away from because the robot was in the way.
        partner_wait_s: total time spent waiting, cap gripped, for the robot's jaws (co-picking) [s].
    """

    time: float = 0.0
    phase: str = "idle"
    current_target: Optional[int] = None
    holding: Optional[int] = None
    reach_start_time: Optional[float] = None
    events: tuple[OperatorEvent, ...] = ()
    hesitating: Optional[int] = None
    hesitation_s: float = 0.0
    switches: int = 0
    partner_wait_s: float = 0.0


@dataclass(frozen=True)
class _PoseKnots:
    """Poses [2, 21, 3] at the last update time and one period later (times [2])."""

    times: np.ndarray
    poses: np.ndarray


class OperatorSource(LeafSystem):
    """Runs a picking operator inside a Diagram.

    The operator (plan, events, random state) lives in abstract state, so a Simulator run from
    a given Context is reproducible; the constructor's operator is copied, never mutated.

    Input ports:
        mushroom_available: abstract np.ndarray[bool] [N]; unconnected means all available.
        robot_points: abstract np.ndarray [K, 3], points on the robot (gripper, arm) in world
            [m]; unconnected means no robot in view (the operator reacts to it only with
            `hesitation_distance` > 0).
        robot_task: abstract np.ndarray[int] [2], the mushroom the robot goes for and the one
            its jaws hold (-1: none); unconnected means none (the operator waits for the robot
            only with `partner_wait_s` > 0).
    Output ports:
        skeleton: abstract `SkeletonFrame`, the true pose at the context time (exact at each
            update, linearly interpolated within a period: sub-millimetre at 60 Hz), or with
            `interpolate=False` the pose of the last update, held (stale by up to one period,
            but cached between updates, so SceneGraph poses are recomputed only at updates).
        operator_status: abstract `OperatorStatus`.
        operator_plan: abstract `PickingOperator`, the operator as of its last update (its
            committed plan: what an oracle predictor reads; do not mutate it).

    Args:
        operator: the operator at its start (its last update time is the start time), or an
            `OperatorConfig`, then with `targets` and `approach_dirs` ([N, 3] each) and `seed`.
        update_period: period of the state-machine update [s].
        interpolate: see the `skeleton` output.
    """

    def __init__(self, operator, targets=None, approach_dirs=None, seed=None, update_period: float = 1.0 / 60.0,
                 interpolate: bool = True):  # fmt: skip
        super().__init__()
        if isinstance(operator, OperatorConfig):
            if targets is None or approach_dirs is None:
                raise ValueError("OperatorSource from an OperatorConfig needs targets and approach_dirs")
            operator = PickingOperator(operator, targets, approach_dirs, seed=seed)
        elif not isinstance(operator, PickingOperator):
            raise ValueError(f"OperatorSource needs a PickingOperator or an OperatorConfig, got {type(operator)}")
        if not (np.isfinite(update_period) and update_period > 0):
            raise ValueError(f"OperatorSource.update_period must be positive, got {update_period}")
        self._n = operator.targets.shape[0]
        self._period = float(update_period)
        self._interpolate = bool(interpolate)
        op = copy.deepcopy(operator)
        op.history_s = min(op.history_s, 2.0)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(op))
        t0 = op.time
        knots = _PoseKnots(np.array([t0, t0 + self._period]), op.poses([t0, t0 + self._period]))
        self._knots_index = self.DeclareAbstractState(AbstractValue.Make(knots))
        self._available = self.DeclareAbstractInputPort(
            "mushroom_available", AbstractValue.Make(np.ones(self._n, dtype=bool))
        )
        self._robot = self.DeclareAbstractInputPort("robot_points", AbstractValue.Make(np.zeros((0, 3))))
        self._task = self.DeclareAbstractInputPort("robot_task", AbstractValue.Make(np.full(2, -1, dtype=int)))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(update_period, 0.0, self._Update)
        state_ticket = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            "skeleton",
            lambda: AbstractValue.Make(SkeletonFrame(0.0, np.zeros((21, 3)), PICKING_21)),
            self.CalcSkeleton,
            prerequisites_of_calc={self.abstract_state_ticket(self._knots_index)}
            | ({self.time_ticket()} if self._interpolate else set()),
        )
        self.DeclareAbstractOutputPort(
            "operator_status",
            lambda: AbstractValue.Make(OperatorStatus()),
            self.CalcStatus,
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            # (allocated empty: a closure over `op` would outlive the run, see
            # `sim.station.ReleasePythonSystems`)
            "operator_plan", lambda: AbstractValue.Make(None), self.CalcPlan, prerequisites_of_calc=state_ticket
        )

    def CalcPlan(self, context, output):
        output.set_value(self.operator(context))

    def operator(self, context) -> PickingOperator:
        """The operator held in `context` (read only: mutate a copy)."""
        return context.get_abstract_state(self._state_index).get_value()

    def _Available(self, context) -> np.ndarray:
        if not self._available.HasValue(context):
            return np.ones(self._n, dtype=bool)
        available = np.asarray(self._available.Eval(context))
        if available.shape != (self._n,):
            raise ValueError(f"OperatorSource.mushroom_available must be [N={self._n}], got {available.shape}")
        return available.astype(bool)

    def _Update(self, context, state):
        op = copy.deepcopy(self.operator(context))
        t = context.get_time()
        robot = self._robot.Eval(context) if self._robot.HasValue(context) else None
        partner = None
        if self._task.HasValue(context):
            going_for, holds = (int(x) for x in np.asarray(self._task.Eval(context)).reshape(2))
            partner = (None if going_for < 0 else going_for, None if holds < 0 else holds)
        op.update(t, self._Available(context), robot, partner)
        times = np.array([t, t + self._period])
        state.get_mutable_abstract_state(self._state_index).set_value(op)
        state.get_mutable_abstract_state(self._knots_index).set_value(_PoseKnots(times, op.poses(times)))

    def CalcSkeleton(self, context, output):
        knots = context.get_abstract_state(self._knots_index).get_value()
        if not self._interpolate:
            output.set_value(SkeletonFrame(float(knots.times[0]), knots.poses[0], PICKING_21))
            return
        t = context.get_time()
        if knots.times[0] <= t <= knots.times[1]:
            w = (t - knots.times[0]) / (knots.times[1] - knots.times[0])
            joints = (1.0 - w) * knots.poses[0] + w * knots.poses[1]
        else:
            joints = self.operator(context).pose(t)
        output.set_value(SkeletonFrame(t, joints, PICKING_21))

    def CalcStatus(self, context, output):
        op = self.operator(context)
        output.set_value(OperatorStatus(op.time, op.phase, op.current_target, op.holding,
                                        op.reach_start_time, tuple(op.events), op.hesitating,
                                        op.hesitation_s, op.switches, op.partner_wait_s))  # fmt: skip

    def FuturePoses(self, context, times) -> np.ndarray:
        """[H, 21, 3] true poses at times [H] [s] along the operator's committed plan (oracle)."""
        return self.operator(context).poses(np.asarray(times, dtype=float))


class FramePositions(LeafSystem):
    """The positions in world of frames of a MultibodyPlant.

    Input ports:
        body_poses: the plant's `get_body_poses_output_port()` (abstract, one RigidTransform
            per body).
    Output ports:
        positions: abstract np.ndarray [K, 3], p_WF of each frame [m].

    Args:
        plant: the finalized plant; frames: K of its frames (e.g. the robot's links and its
            gripper's grasp frame).
    """

    def __init__(self, plant, frames):
        super().__init__()
        frames = list(frames)
        if not frames:
            raise ValueError("FramePositions needs at least one frame")
        self._bodies = [int(f.body().index()) for f in frames]
        self._p_BF = [f.GetFixedPoseInBodyFrame().translation().copy() for f in frames]
        self._poses = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareAbstractOutputPort(
            "positions", lambda n=len(frames): AbstractValue.Make(np.zeros((n, 3))), self.CalcPositions,
            prerequisites_of_calc={self._poses.ticket()},
        )  # fmt: skip

    def CalcPositions(self, context, output):
        poses = self._poses.Eval(context)
        output.set_value(np.array([poses[b].multiply(p) for b, p in zip(self._bodies, self._p_BF)]))


@dataclass
class SkeletonObserverConfig:
    """The robot's skeleton tracker.

    Attributes:
        rate_hz: sampling rate [Hz]; the last sample holds in between.
        noise_std: 1-sigma Gaussian position noise per coordinate [m].
        occlusion_probability: chance that a joint is missing (NaN) in a sample, in [0, 1).
        seed: seed of the noise and occlusion (sample k draws from (seed, k)).
    """

    rate_hz: float = 25.0
    noise_std: float = 0.005
    occlusion_probability: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"SkeletonObserverConfig.rate_hz must be positive, got {self.rate_hz}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"SkeletonObserverConfig.noise_std must be >= 0, got {self.noise_std}")
        if not 0 <= self.occlusion_probability < 1:
            raise ValueError(
                f"SkeletonObserverConfig.occlusion_probability must be in [0, 1), got {self.occlusion_probability}"
            )


class SkeletonObserver(LeafSystem):
    """Samples the true skeleton with noise and occlusion and holds it between samples.

    Input ports:
        skeleton: abstract `SkeletonFrame` (true).
    Output ports:
        observed_skeleton: abstract `SkeletonFrame` with its sample time; NaN rows occluded.
    """

    def __init__(self, config: Optional[SkeletonObserverConfig] = None, joint_names=PICKING_21):
        super().__init__()
        self.config = config if config is not None else SkeletonObserverConfig()
        self._names = tuple(joint_names)
        self._skeleton = self.DeclareAbstractInputPort(
            "skeleton", AbstractValue.Make(SkeletonFrame(0.0, np.zeros((len(self._names), 3)), self._names))
        )
        empty = SkeletonFrame(0.0, np.full((len(self._names), 3), np.nan), self._names)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(empty))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / self.config.rate_hz, 0.0, self._Sample)
        self.DeclareAbstractOutputPort(
            "observed_skeleton",
            lambda: AbstractValue.Make(empty),
            self.CalcObserved,
            prerequisites_of_calc={self.abstract_state_ticket(self._state_index)},
        )

    def Observe(self, frame: SkeletonFrame, t: float) -> SkeletonFrame:
        """The noisy, occluded observation of `frame` for the sample at time t [s]."""
        cfg = self.config
        k = int(round(t * cfg.rate_hz))
        rng = np.random.default_rng((cfg.seed, max(k, 0)))
        joints = frame.joints + cfg.noise_std * rng.standard_normal(frame.joints.shape)
        joints[rng.random(joints.shape[0]) < cfg.occlusion_probability] = np.nan
        return SkeletonFrame(t, joints, frame.joint_names)

    def _Sample(self, context, state):
        frame = self._skeleton.Eval(context)
        state.get_mutable_abstract_state(self._state_index).set_value(self.Observe(frame, context.get_time()))

    def CalcObserved(self, context, output):
        output.set_value(context.get_abstract_state(self._state_index).get_value())


class OperatorGeometry(LeafSystem):
    """Poses the operator's capsule frames in SceneGraph from the skeleton.

    Input ports:
        skeleton: abstract `SkeletonFrame` (finite joints; the true skeleton).
    Output ports:
        geometry_pose: FramePoseVector for `scene_graph.get_source_pose_port(source_id)`.

    Attributes:
        source_id, frame_ids, geometry_ids: SceneGraph identifiers, one frame and geometry per
            capsule; capsule_names, regions: per capsule, in the body model's order.
    """

    def __init__(self, body_model: CapsuleBodyModel, source_id, frame_ids, geometry_ids):
        super().__init__()
        self.body_model = body_model
        self.source_id = source_id
        self.frame_ids = tuple(frame_ids)
        self.geometry_ids = tuple(geometry_ids)
        self.capsule_names = body_model.names
        self.regions = body_model.regions
        names = body_model.joint_names
        self._skeleton = self.DeclareAbstractInputPort(
            "skeleton", AbstractValue.Make(SkeletonFrame(0.0, np.zeros((len(names), 3)), names))
        )
        self.DeclareAbstractOutputPort(
            "geometry_pose",
            lambda: AbstractValue.Make(FramePoseVector()),
            self.CalcFramePoseOutput,
            prerequisites_of_calc={self._skeleton.ticket()},
        )

    def _Joints(self, frame: SkeletonFrame) -> np.ndarray:
        names = self.body_model.joint_names
        if tuple(frame.joint_names) == names:
            return frame.joints
        missing = [n for n in names if n not in frame.joint_names]
        if missing:
            raise ValueError(f"OperatorGeometry: skeleton lacks joints {missing}")
        return frame.joints[[frame.joint_names.index(n) for n in names]]

    def CalcFramePoseOutput(self, context, output):
        X_WC = self.body_model.X_WC(self._Joints(self._skeleton.Eval(context)))
        poses = output.get_mutable_value()
        poses.clear()
        for frame_id, X in zip(self.frame_ids, X_WC):
            poses.set_value(frame_id, RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3]))


def AddOperatorGeometry(scene_graph: SceneGraph, plant, body_model: CapsuleBodyModel, name: str = "operator",
                        *, builder=None, rgba=SKIN_RGBA, render_label: int = 100) -> OperatorGeometry:  # fmt: skip
    """Registers the operator's capsules in SceneGraph and returns the system that poses them.

    Call it after `plant.Finalize()` and after all other geometry is registered: every operator
    capsule is then excluded from collision with every other geometry (and with each other), so
    the MultibodyPlant never computes contact with geometry it does not own. Explicit pair
    queries (`QueryObject.ComputeSignedDistancePairClosestPoints`) still work across the filter.

    Args:
        scene_graph: the SceneGraph that `plant` is registered with.
        plant: the (finalized) MultibodyPlant.
        body_model: the capsules; SceneGraph lengths are `body_model.nominal_lengths()`.
        name: the geometry source name; frames and geometries are named "<name>::<capsule>".
        builder: when given, the system is added to it and its pose output connected.
        rgba: illustration and perception colour; render_label: perception label.
    """
    if plant is not None and not plant.is_finalized():
        raise ValueError("AddOperatorGeometry: call plant.Finalize() first")
    source_id = scene_graph.RegisterSource(name)
    others = scene_graph.model_inspector().GetAllGeometryIds()
    color = Rgba(*rgba)
    frame_ids, geometry_ids = [], []
    for capsule, length in zip(body_model.capsules, body_model.nominal_lengths()):
        frame_id = scene_graph.RegisterFrame(source_id, GeometryFrame(f"{name}::{capsule.name}"))
        instance = GeometryInstance(RigidTransform(), Capsule(capsule.radius, float(length)), f"{name}::{capsule.name}")
        instance.set_illustration_properties(MakePhongIllustrationProperties(color.rgba))
        perception = PerceptionProperties()
        perception.AddProperty("phong", "diffuse", color)
        perception.AddProperty("label", "id", RenderLabel(render_label))
        instance.set_perception_properties(perception)
        instance.set_proximity_properties(ProximityProperties())
        geometry_ids.append(scene_graph.RegisterGeometry(source_id, frame_id, instance))
        frame_ids.append(frame_id)
    mine = GeometrySet(geometry_ids)
    declaration = CollisionFilterDeclaration().ExcludeWithin(mine)
    if others:
        declaration = declaration.ExcludeBetween(mine, GeometrySet(others))
    scene_graph.collision_filter_manager().Apply(declaration)
    system = OperatorGeometry(body_model, source_id, frame_ids, geometry_ids)
    system.set_name(f"{name}_geometry")
    if builder is not None:
        builder.AddSystem(system)
        builder.Connect(system.get_output_port(), scene_graph.get_source_pose_port(source_id))
    return system
