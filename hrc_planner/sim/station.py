"""`MakeHrcStation`: the whole collaborative workcell as one Drake Diagram.

```
PickingOperator -> OperatorSource --skeleton--> OperatorGeometry -> SceneGraph
                        |                 \\-> SkeletonObserver --observed_skeleton--> predictor
                        ^ mushroom_available                                              |
ShelfState ------------/ mushroom_status --------------------------------> PlannerSystem <-/
plant body_poses -> OracleGraspSource --grasp_candidates, mushroom_caps--> PlannerSystem
plant robot state ------------------------------------------------------> PlannerSystem
PlannerSystem --desired_state--> plant (implicit PD on the arm joints)
PlannerSystem --gripper_command--> ForceLimitedGripper --finger_force--> plant actuation
```

The arm's gravity is compensated (as the Panda's own controller does) by disabling gravity on
the robot model instance; the arm joints are tracked by the plant's implicit PD actuators and
the fingers by the force-limited gripper controller. Mushrooms hang on their bags by weld
constraints which `sim.run` releases when a stipe is picked.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantVectorSource, MatrixGain, Multiplexer, SharedPointerSystem, ZeroOrderHold,
)
from pydrake.systems.sensors import ApplyCameraConfig

from hrc_planner.control.contacts import RobotAndStaticBodies
from hrc_planner.control.damage import DamageMonitor
from hrc_planner.control.grip_controller import ForceLimitedGripper
from hrc_planner.control.grip_policy import EstimateMushroomMass, GripAction, GripSetpointFor, MaxCarryAcceleration
from hrc_planner.grasp.oracle import OracleGraspSource
from hrc_planner.motion.predictor import ConstantVelocityPredictor, ZeroVelocityPredictor
from hrc_planner.motion.system import MotionPredictorSystem, OraclePredictorSystem
from hrc_planner.planning.paths import PathConfig
from hrc_planner.planning.planning_model import PlanningModel
from hrc_planner.planning.system import PlannerSystem
from hrc_planner.planning.types import MushroomStatus
from hrc_planner.sim import models as M
from hrc_planner.paths import ResolveModelPath
from hrc_planner.sim.scenario import ApplyPolicy, Scenario
from hrc_planner.sim.workcell import AddWorkcell, SampleMushrooms
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21
from hrc_planner.skeleton.picking import OPERATOR_PRESETS, PickingOperator

# The slowest a carry is made for a grip that barely holds its mushroom's weight [m/s^2].
MIN_CARRY_ACCELERATION = 1.0


# The palm's centre lies this far out from the cap's face when the hand takes the cap (a hand's
# half thickness and the cupped fingers, about 2 cm) [m].
CAP_GRIP_OFFSET_M = 0.02


def OperatorGripPoint(spec, grip: str) -> np.ndarray:
    """Where the operator's hand (its palm centre) takes mushroom `spec` [3] [m]: against the
    cap's outer face ("cap": `CAP_GRIP_OFFSET_M` out from it along the stipe) or a third of the
    way out along the visible stipe ("stipe"; `operator.grip`)."""
    if grip == "cap":
        return spec.p_WCap + (0.5 * spec.cap_thickness + CAP_GRIP_OFFSET_M) * spec.stipe_axis_W
    return spec.p_WStipe(0.3)


class ShelfState(LeafSystem):
    """Which mushrooms are where: abstract state the run loop updates between steps.

    Output ports: `mushroom_status` (np.ndarray[int] [N], `MushroomStatus` values),
    `mushroom_available` (np.ndarray[bool] [N], what the operator may still reach for: on its
    bag, inside the operator's zone and, when the operator sees the robot's target, not that)
    and `robot_task` (np.ndarray[int] [2]: the mushroom the robot goes for and the one its jaws
    hold, -1 for none).

    Args:
        n: number of mushrooms.
        operator_zone: [N] bool, the mushrooms the operator picks at all (default: all).
        sees_reserved: the operator is told the robot's target (`operator.sees_robot_target`)
            and leaves it alone; false: the reserved flags do not reach the operator.
    """

    def __init__(self, n: int, operator_zone: Optional[np.ndarray] = None, sees_reserved: bool = True):
        super().__init__()
        self.n = n
        self.operator_zone = np.ones(n, dtype=bool) if operator_zone is None else np.asarray(operator_zone, bool)
        self.sees_reserved = bool(sees_reserved)
        self._status = self.DeclareAbstractState(AbstractValue.Make(np.zeros(n, dtype=int)))
        self._reserved = self.DeclareAbstractState(AbstractValue.Make(np.zeros(n, dtype=bool)))
        self._task = self.DeclareAbstractState(AbstractValue.Make(np.full(2, -1, dtype=int)))
        self.DeclareStateOutputPort("mushroom_status", self._status)
        self.DeclareStateOutputPort("robot_task", self._task)
        self.DeclareAbstractOutputPort(
            "mushroom_available", lambda: AbstractValue.Make(np.ones(n, dtype=bool)), self._CalcAvailable
        )

    def _CalcAvailable(self, context, output):
        status = context.get_abstract_state(self._status).get_value()
        reserved = context.get_abstract_state(self._reserved).get_value()
        available = (status == MushroomStatus.ON_BAG) & self.operator_zone
        output.set_value(available & ~reserved if self.sees_reserved else available)

    def status(self, context) -> np.ndarray:
        return context.get_abstract_state(self._status).get_value()

    def SetStatus(self, context, status: np.ndarray, reserved: np.ndarray, going_for: Optional[int] = None,
                  holds: Optional[int] = None) -> None:  # fmt: skip
        """Sets the mushrooms' status, the robot's target (`reserved`, [N] bool) and the robot's
        task: the mushroom it goes for and the one its jaws hold (None: none)."""
        context.get_mutable_abstract_state(self._status).set_value(np.asarray(status, dtype=int).copy())
        context.get_mutable_abstract_state(self._reserved).set_value(np.asarray(reserved, dtype=bool).copy())
        task = np.array([-1 if going_for is None else going_for, -1 if holds is None else holds], dtype=int)
        context.get_mutable_abstract_state(self._task).set_value(task)


@dataclass
class HrcStation:
    """The built diagram and handles to its parts (what `sim.run` and tests need)."""

    diagram: object
    plant: object
    scene_graph: object
    robot: object
    workcell: object
    operator: Optional[PickingOperator]
    operator_source: Optional[LeafSystem]
    operator_geometry: Optional[object]
    body_model: CapsuleBodyModel
    predictor: Optional[LeafSystem]
    planner: PlannerSystem
    shelf_state: ShelfState
    grasp_source: LeafSystem
    grasp_detector: Optional[LeafSystem]
    damage_monitor: DamageMonitor
    visualizer: Optional[MeshcatVisualizer]
    meshcat: Optional[object]
    scenario: Scenario


def _AddArmFeedforward(builder, plant, robot, scenario: Scenario, planner, nr: int):
    """Inverse dynamics of the planner's desired acceleration; returns its arm output port."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.controllers import InverseDynamics

    model = MultibodyPlant(0.0)
    arm = M.AddPanda(model, scenario.robot.base_xyz, scenario.robot.base_yaw_deg,
                     model_url=scenario.robot.model, with_pedestal=False).arm  # fmt: skip
    model.set_gravity_enabled(arm, False)
    model.Finalize()
    # The diagram keeps the model alive (the inverse dynamics only refers to it) in a system
    # without state: added as a system itself, its continuous state would be integrated with
    # the rest at every step.
    builder.AddSystem(SharedPointerSystem(model)).set_name("arm_feedforward_model")
    inverse = builder.AddSystem(InverseDynamics(model, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    inverse.set_name("arm_feedforward")
    builder.Connect(plant.get_state_output_port(robot), inverse.get_input_port_estimated_state())
    builder.Connect(planner.GetOutputPort("desired_acceleration"), inverse.get_input_port_desired_acceleration())
    arm_part = builder.AddSystem(MatrixGain(np.eye(nr)[: nr - 2]))
    builder.Connect(inverse.get_output_port_generalized_force(), arm_part.get_input_port())
    return arm_part.get_output_port()


def CrateInside(crate) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) [3]: the inside of an open crate (floor at lo z, the rim at hi z)."""
    from hrc_planner.sim.workcell import CRATE_WALL

    top, size = np.asarray(crate.xyz, dtype=float), np.asarray(crate.size, dtype=float)
    half = 0.5 * size[:2] - CRATE_WALL
    return np.array([*(top[:2] - half), top[2] - size[2] + CRATE_WALL]), np.array([*(top[:2] + half), top[2]])


def AddCamera(builder, camera) -> None:
    """The scenario's RGB-D sensor (`rgbd_sensor_<name>`), rendering when its images are pulled.

    ApplyCameraConfig also publishes the images on LCM at the camera's rate, which renders them
    whether or not anything reads them; nothing here listens to LCM, so only the sensor stays.
    """
    before = {system.get_name() for system in builder.GetSystems()}
    ApplyCameraConfig(config=camera, builder=builder)
    for system in [s for s in builder.GetSystems() if s.get_name() not in before]:
        if system.get_name() != f"rgbd_sensor_{camera.name}":
            builder.RemoveSystem(system)


def _OperatorConfig(scenario: Scenario):
    import dataclasses

    op = scenario.operator
    if op.preset not in OPERATOR_PRESETS:
        raise ValueError(f"operator.preset: unknown {op.preset!r}; one of {sorted(OPERATOR_PRESETS)}")
    base = OPERATOR_PRESETS[op.preset]
    changes = dict(
        seed=op.seed, start_xy=list(op.stand_xyz[:2]), stand_y=op.stand_xyz[1],
        walk_x_range=list(op.x_range), crate_position=list(op.crate.xyz),
    )  # fmt: skip
    if op.height is not None:
        changes.update(height=op.height, anthropometry=None)
    if op.speed is not None:
        changes["speed"] = op.speed
    if op.choice_temperature is not None:
        changes["choice_temperature"] = op.choice_temperature
    # The operator's reactions to the robot's gripper near its target.
    changes.update(
        hesitation_distance=op.hesitation_distance, reaction_time_s=op.reaction_time_s,
        reaction_time_sigma=op.reaction_time_sigma, switch_probability=op.switch_probability,
        hesitation_max_s=op.hesitation_max_s, partner_wait_s=op.partner_wait_s,
    )  # fmt: skip
    if op.arm_motion == "cmu":
        from hrc_planner.skeleton.mocap_reach import LoadCmuReachLibrary

        changes["reach_library"] = LoadCmuReachLibrary(op.ResolvedMocapRoot(), op.mocap_actions)
    return dataclasses.replace(base, **changes)


def _Subsystems(system):
    """`system` and every system inside it, depth first."""
    yield system
    for child in getattr(system, "GetSystems", lambda: [])():
        yield from _Subsystems(child)


def ReleasePythonSystems(diagram) -> int:
    """Drops what the Python-defined systems of `diagram` (any depth) hold, once it has run.

    A LeafSystem subclassed in Python is never freed (RobotLocomotion/drake#22515): its C++
    side keeps the Python object alive, and through pydrake's reference cycle between a
    DiagramBuilder and every system added to it (the `_pydrake_internal_ref_cycle_peers` of
    each), that object keeps the builder, the Diagram, its plant and SceneGraph, and whatever
    the other systems hold. A worker that runs one closed loop after another would keep every
    run's station, some hundreds of MiB a physics run. This clears the attributes of the
    Python systems and the cycle's peers of Drake's own, so the diagram goes with its last
    reference and only the empty shells stay; the diagram is unusable afterwards.
    Returns how many Python systems were cleared."""
    cleared = 0
    for system in _Subsystems(diagram):
        if not hasattr(system, "__dict__"):
            continue
        if type(system).__module__.startswith("pydrake"):
            system.__dict__.pop("_pydrake_internal_ref_cycle_peers", None)
            continue
        system.__dict__.clear()
        cleared += 1
    return cleared


def TrimHeap() -> bool:
    """Returns the C heap's free memory to the operating system (glibc's `malloc_trim`), where
    there is one: a worker that runs one closed loop after another otherwise keeps the peak of
    every run's freed camera frames, tensors and solver buffers in its RSS (10 s runs of
    `learned_grasps` in one process: 926-1077 MiB untrimmed, 554-576 MiB trimmed). True when
    trimmed."""
    trim = _MallocTrim()
    return bool(trim is not None and trim(0) >= 0)


@functools.cache
def _MallocTrim():
    """The C library's `malloc_trim`, looked up once (from the symbols already loaded into the
    process, where the interpreter's C library is), or None."""
    import ctypes

    try:
        return getattr(ctypes.CDLL(None), "malloc_trim", None)
    except OSError:  # pragma: no cover - no symbols to load
        return None


def MakeHrcStation(
    scenario: Scenario,
    meshcat=None,
    *,
    prebuild_callback: Optional[Callable[[DiagramBuilder, dict], None]] = None,
) -> HrcStation:
    """Builds the collaborative workcell Diagram of `scenario`.

    Args:
        scenario: a validated Scenario.
        meshcat: a Meshcat instance to visualise in, or None.
        prebuild_callback: called with (builder, parts) before the diagram is built, to add
            and connect more systems.
    """
    scenario = ApplyPolicy(scenario)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    parser = M.MakeParser(plant)
    panda = M.AddPanda(
        plant, scenario.robot.base_xyz, scenario.robot.base_yaw_deg, parser=parser,
        model_url=scenario.robot.model,
    )  # fmt: skip
    robot = panda.arm
    crates = {"robot_crate": scenario.crate, "operator_crate": scenario.operator.crate}
    specs = SampleMushrooms(scenario.shelf, scenario.mushrooms)
    workcell = AddWorkcell(
        plant, scenario.shelf, specs, crates, scene_graph=scene_graph, parser=parser
    )
    plant.set_gravity_enabled(robot, False)
    ctrl = scenario.controller
    arm_joints = [plant.GetJointByName(j, robot) for j in M.PANDA_ARM_JOINTS]
    for joint, kp in zip(arm_joints, ctrl.kp):
        actuator = plant.GetJointActuatorByName(f"{joint.name()}_motor", robot)
        # Critical damping for the link's reflected inertia (about 0.1-0.5 kg m^2).
        kd = 2.0 * ctrl.damping_ratio * np.sqrt(kp * 0.3)
        actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))
    for name in M.PANDA_FINGER_JOINTS:
        plant.GetJointActuatorByName(f"{name}_motor", robot).set_effort_limit(ctrl.grip_force_limit_n)
    # The Franka Hand drives both fingers from one motor: they move symmetrically, so a held
    # stipe stays centred between the pads.
    plant.AddCouplerConstraint(
        plant.GetJointByName(M.PANDA_FINGER_JOINTS[0], robot),
        plant.GetJointByName(M.PANDA_FINGER_JOINTS[1], robot), gear_ratio=1.0, offset=0.0,
    )  # fmt: skip
    plant.Finalize()
    M.ApplyPandaCollisionFilters(plant, scene_graph, robot)
    q_home = np.asarray(scenario.robot.q_home, dtype=float)
    for joint, q in zip(arm_joints, q_home):
        joint.set_default_positions([q])

    # The operator.
    operator = source = geometry = None
    op_cfg = _OperatorConfig(scenario)
    body_model = CapsuleBodyModel(op_cfg.anthropometry)
    n_mush = len(specs)
    x_min = -np.inf if scenario.operator.zone_x_min is None else scenario.operator.zone_x_min
    zone = np.array([x_min <= spec.p_WCap[0] <= scenario.operator.zone_x_max for spec in specs])
    shelf_state = builder.AddSystem(ShelfState(n_mush, zone, scenario.operator.sees_robot_target))
    shelf_state.set_name("shelf_state")
    if scenario.operator.enabled:
        from hrc_planner.sim.operator import (
            AddOperatorGeometry,
            FramePositions,
            OperatorSource,
            SkeletonObserver,
            SkeletonObserverConfig,
        )

        grip_points = np.array([OperatorGripPoint(s, scenario.operator.grip) for s in specs])
        outward = np.array([s.stipe_axis_W for s in specs])
        # Keep a short history: the operator's state is copied at every update.
        operator = PickingOperator(op_cfg, grip_points, outward, seed=scenario.operator.seed, history_s=2.0)
        source = builder.AddSystem(OperatorSource(operator))
        source.set_name("operator")
        builder.Connect(shelf_state.GetOutputPort("mushroom_available"), source.GetInputPort("mushroom_available"))
        if op_cfg.hesitation_distance > 0:  # the operator sees the robot's arm and gripper
            frames = [plant.GetFrameByName(f"panda_link{k}", robot) for k in range(3, 8)]
            frames += [plant.GetFrameByName(M.PANDA_HAND_LINK, robot), plant.GetFrameByName(M.PANDA_GRASP_FRAME, robot)]
            robot_points = builder.AddSystem(FramePositions(plant, frames))
            robot_points.set_name("robot_points")
            builder.Connect(plant.get_body_poses_output_port(), robot_points.GetInputPort("body_poses"))
            builder.Connect(robot_points.GetOutputPort("positions"), source.GetInputPort("robot_points"))
        if op_cfg.partner_wait_s > 0:  # co-picking: the operator sees what the robot goes for and holds
            builder.Connect(shelf_state.GetOutputPort("robot_task"), source.GetInputPort("robot_task"))
        # Sample the skeleton at the operator's update rate (as a motion tracker would), so the
        # plant's per-step geometry queries do not re-evaluate the operator's motion.
        skeleton_hold = builder.AddSystem(
            ZeroOrderHold(1.0 / 60.0, AbstractValue.Make(SkeletonFrame(0.0, np.zeros((21, 3)), PICKING_21)))
        )
        skeleton_hold.set_name("skeleton_sampler")
        builder.Connect(source.GetOutputPort("skeleton"), skeleton_hold.get_input_port())
        skeleton = skeleton_hold.get_output_port()
        geometry = AddOperatorGeometry(scene_graph, plant, body_model, builder=builder)
        builder.Connect(skeleton, geometry.GetInputPort("skeleton"))
        observer = builder.AddSystem(
            SkeletonObserver(
                SkeletonObserverConfig(
                    rate_hz=scenario.operator.observe_rate_hz, noise_std=scenario.operator.noise_std,
                    occlusion_probability=scenario.operator.occlusion_probability,
                    seed=scenario.random_seed + 17,
                ),
                joint_names=PICKING_21,
            )
        )  # fmt: skip
        builder.Connect(skeleton, observer.GetInputPort("skeleton"))
        observed = observer.GetOutputPort("observed_skeleton")

    # The predictor.
    pc = scenario.predictor
    predictor = None
    if operator is not None:
        if pc.kind == "oracle":
            # The operator as the simulation runs it (its state in the source's context).
            predictor = builder.AddSystem(OraclePredictorSystem(None, PICKING_21, pc.horizon, pc.frame_dt, pc.rate_hz))
            builder.Connect(source.GetOutputPort("operator_plan"), predictor.GetInputPort("operator_plan"))
        else:
            if pc.kind == "constant_velocity":
                model = ConstantVelocityPredictor(pc.horizon, pc.frame_dt, pc.history)
            elif pc.kind == "zero_velocity":
                model = ZeroVelocityPredictor(pc.horizon, pc.frame_dt, pc.history)
            else:  # "astgcn"
                from hrc_planner.motion.predictor_torch import LoadHumanMotionPredictor

                model = LoadHumanMotionPredictor(
                    ResolveModelPath(pc.weights), horizon=pc.horizon, frame_dt=pc.frame_dt
                )  # fmt: skip
            predictor = builder.AddSystem(MotionPredictorSystem(model, PICKING_21, pc.rate_hz))
            builder.Connect(observed, predictor.GetInputPort("observed_skeleton"))
        predictor.set_name("predictor")

    # Grasp candidates.
    gc = scenario.grasp
    grasp_source = builder.AddSystem(
        OracleGraspSource(
            specs, workcell.mushroom_bodies, grip_fraction=gc.grip_fraction,
            opening_margin=gc.opening_margin,
            workspace=[
                scenario.robot.zone_x_min is None or spec.p_WCap[0] >= scenario.robot.zone_x_min
                for spec in specs
            ],
        )
    )  # fmt: skip
    grasp_source.set_name("oracle_grasps")
    builder.Connect(plant.get_body_poses_output_port(), grasp_source.GetInputPort("body_poses"))

    # When the scenario asks for it, the learned detector reads the RGB-D camera in place of the
    # oracle's grasps. The detector matches its grasps to the mushrooms by their 3-D positions
    # against the shelf's stipes as laid out and the oracle's tracked cap centres (as a tracker
    # of the shelf would give them) and the shelf status; never through the plant's body poses.
    # The camera is added only then: its render engine re-poses the scene at every plant step
    # (a fifth of the plant's time) even when no image is rendered.
    detector = None
    if gc.kind == "grconvnet":
        AddCamera(builder, scenario.camera)
        from hrc_planner.grasp.matching import StipeGeometry
        from hrc_planner.grasp.system import MakeGraspDetectorSystem

        sensor = builder.GetSubsystemByName(f"rgbd_sensor_{scenario.camera.name}")
        color_camera, _ = scenario.camera.MakeCameras()
        detector = builder.AddSystem(
            MakeGraspDetectorSystem(
                gc, color_camera.core().intrinsics(), stipes=StipeGeometry.FromSpecs(specs),
                workspace=grasp_source.workspace,
                # The Panda's shoulder (joint 2) is 0.333 m above its base.
                reach_origin=np.asarray(scenario.robot.base_xyz, float) + [0.0, 0.0, 0.333],
            )
        )  # fmt: skip
        detector.set_name("grasp_detector")
        builder.Connect(sensor.GetOutputPort("color_image"), detector.GetInputPort("color_image"))
        builder.Connect(sensor.GetOutputPort("depth_image_32f"), detector.GetInputPort("depth_image"))
        builder.Connect(sensor.GetOutputPort("body_pose_in_world"), detector.GetInputPort("camera_pose"))
        builder.Connect(grasp_source.GetOutputPort("mushroom_caps"), detector.GetInputPort("mushroom_caps"))
        builder.Connect(shelf_state.GetOutputPort("mushroom_status"), detector.GetInputPort("mushroom_status"))

    # The planner and its own model of the robot and the static scene.
    def add_planning_models(p):
        pparser = M.MakeParser(p)
        inst = M.AddPanda(
            p, scenario.robot.base_xyz, scenario.robot.base_yaw_deg, parser=pparser,
            model_url=scenario.robot.model,
        ).arm  # fmt: skip
        # The mushrooms are part of the planner's static scene while they hang on the bags.
        AddWorkcell(p, scenario.shelf, specs, crates, parser=pparser, mount="weld")
        return inst

    planning_model = PlanningModel(
        add_planning_models, M.PANDA_ARM_JOINTS, M.PANDA_GRASP_FRAME,
        finalize_callback=M.ApplyPandaCollisionFilters, path_config=PathConfig(threads=scenario.planner.collision_threads),
    )  # fmt: skip
    planning_model.SetArm(q_home)
    mushroom_geometries = [planning_model.BodyGeometries(spec.name) for spec in specs]
    crate_top = np.asarray(scenario.crate.xyz, dtype=float)
    # Pointing down, the hand's long (jaw) axis along the crate's longer side, so it fits in.
    long_side = 0.0 if scenario.crate.size[0] >= scenario.crate.size[1] else np.pi / 2
    R_WDrop = RotationMatrix.MakeZRotation(np.pi / 2 + long_side) @ RotationMatrix.MakeXRotation(np.pi)
    X_WDrop = RigidTransform(R_WDrop, crate_top + [0, 0, 0.12])
    nr = plant.num_positions(robot)
    # Indices of the finger joints within the robot instance's position vector.
    instance_q = list(plant.GetPositionsFromArray(robot, np.arange(plant.num_positions())).astype(int))
    finger_idx = tuple(
        instance_q.index(plant.GetJointByName(j, robot).position_start()) for j in M.PANDA_FINGER_JOINTS
    )
    carry_forces = [
        # Once it is off the bag: what the carry and the lowering need.
        GripSetpointFor(GripAction.PLACE, spec.stipe_diameter, ctrl.grip_force_limit_n, scenario.grip_policy).force_n
        for spec in specs
    ]
    planner = builder.AddSystem(
        PlannerSystem(
            planning_model, body_model, scenario.planner, q_home=q_home, X_WDrop=X_WDrop,
            crate_box=CrateInside(scenario.crate),
            num_robot_positions=nr, finger_indices=finger_idx, mushroom_geometries=mushroom_geometries,
            grip_forces=[
                # The planner pulls the stipe off along its axis (DETACH), then carries it.
                GripSetpointFor(GripAction.PULL, spec.stipe_diameter, ctrl.grip_force_limit_n,
                                scenario.grip_policy, breakaway=scenario.breakaway).force_n
                for spec in specs
            ],
            carry_forces=carry_forces,
            # The hand accelerates no harder than that grip holds (the mushroom's mass and lever
            # estimated from its stipe, as the grip is sized).
            carry_accelerations=[
                max(MIN_CARRY_ACCELERATION, MaxCarryAcceleration(f, *EstimateMushroomMass(spec.stipe_diameter),
                                                                 scenario.grip_policy))
                for f, spec in zip(carry_forces, specs)
            ],  # fmt: skip
        )
    )  # fmt: skip
    planner.set_name("planner")
    if scenario.robot.start == "crate":  # the arm starts where it waits between picks
        for joint, q in zip(arm_joints, planner.core.q_drop):
            joint.set_default_positions([q])
    builder.Connect(plant.get_state_output_port(robot), planner.GetInputPort("robot_state"))
    if predictor is not None:
        builder.Connect(predictor.GetOutputPort("predicted_motion"), planner.GetInputPort("predicted_motion"))
        builder.Connect(observed, planner.GetInputPort("operator_skeleton"))
    grasps = grasp_source if detector is None else detector
    builder.Connect(grasps.GetOutputPort("grasp_candidates"), planner.GetInputPort("grasp_candidates"))
    builder.Connect(grasp_source.GetOutputPort("mushroom_caps"), planner.GetInputPort("mushroom_caps"))
    builder.Connect(grasp_source.GetOutputPort("mushroom_tops"), planner.GetInputPort("mushroom_tops"))
    builder.Connect(shelf_state.GetOutputPort("mushroom_status"), planner.GetInputPort("mushroom_status"))
    builder.Connect(planner.GetOutputPort("desired_state"), plant.get_desired_state_input_port(robot))

    # Gripper: finger state out of the robot state, finger forces into the actuation port.
    select = np.zeros((4, 2 * nr))
    for row, col in enumerate([finger_idx[0], finger_idx[1], nr + finger_idx[0], nr + finger_idx[1]]):
        select[row, col] = 1.0
    finger_select = builder.AddSystem(MatrixGain(select))
    builder.Connect(plant.get_state_output_port(robot), finger_select.get_input_port())
    gripper = builder.AddSystem(
        ForceLimitedGripper(
            ctrl.grip_force_limit_n, period=plant.time_step(), kp=ctrl.finger_kp, kd=ctrl.finger_kd,
            closing_speed=ctrl.closing_speed, opening_speed=ctrl.opening_speed,
            finger_mass=min(plant.GetBodyByName(b, robot).default_mass() for b in ("panda_leftfinger", "panda_rightfinger")),
        )
    )  # fmt: skip
    gripper.set_name("gripper")
    builder.Connect(planner.GetOutputPort("gripper_command"), gripper.GetInputPort("command"))
    builder.Connect(finger_select.get_output_port(), gripper.GetInputPort("finger_state"))
    # The arm's feed-forward: inverse dynamics of the planned acceleration on a robot-only model
    # (gravity off, as in the plant), added to the plant's PD torques, so the arm follows the
    # certified plan closely also when it moves fast.
    if ctrl.feedforward:
        arm_ff = _AddArmFeedforward(builder, plant, robot, scenario, planner, nr)
    else:
        arm_ff = builder.AddSystem(ConstantVectorSource(np.zeros(nr - 2))).get_output_port()
    actuation = builder.AddSystem(Multiplexer([nr - 2, 2]))
    builder.Connect(arm_ff, actuation.get_input_port(0))
    builder.Connect(gripper.GetOutputPort("finger_force"), actuation.get_input_port(1))
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port(robot))

    # Damage: every plant step, the contacts on each mushroom against the bruising thresholds.
    # The robot's, fingers' and static bodies classify each contact by cause (control.contacts).
    robot_bodies, finger_bodies, static_bodies = RobotAndStaticBodies(
        plant, robot, [workcell.shelf, *workcell.crates.values(), panda.pedestal]
    )
    damage = builder.AddSystem(
        DamageMonitor(plant, workcell.mushroom_bodies, scenario.damage, robot_bodies=robot_bodies,
                      finger_bodies=finger_bodies, static_bodies=static_bodies)  # fmt: skip
    )
    damage.set_name("damage_monitor")
    builder.Connect(plant.get_contact_results_output_port(), damage.GetInputPort("contact_results"))

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, publish_period=scenario.visualization.publish_period),
        )  # fmt: skip

    parts = dict(plant=plant, scene_graph=scene_graph, planner=planner, predictor=predictor,
                 operator=source, grasp_source=grasp_source, shelf_state=shelf_state,
                 damage_monitor=damage)  # fmt: skip
    if prebuild_callback is not None:
        prebuild_callback(builder, parts)
    diagram = builder.Build()
    diagram.set_name("hrc_station")
    return HrcStation(
        diagram=diagram, plant=plant, scene_graph=scene_graph, robot=robot, workcell=workcell,
        operator=operator, operator_source=source, operator_geometry=geometry,
        body_model=body_model, predictor=predictor, planner=planner, shelf_state=shelf_state,
        grasp_source=grasp_source, grasp_detector=detector, damage_monitor=damage, visualizer=visualizer, meshcat=meshcat, scenario=scenario,
    )  # fmt: skip

