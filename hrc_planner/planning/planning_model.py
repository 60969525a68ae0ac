"""The planner's own model of the robot and the static scene.

The planner must evaluate kinematics and distances at configurations the robot is not in, so
it keeps a separate, continuous-time MultibodyPlant + SceneGraph with the arm and the static
scene (shelf, bags, pedestal, crates, and the mushrooms welded where they grow: a query leaves
out those picked) but no operator: it moves, and enters the QP as analytic capsules instead.
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.common import Parallelism
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, PrismaticJoint, RevoluteJoint
from pydrake.solvers import IpoptSolver, SnoptSolver, Solve, SolverOptions
from pydrake.planning import RobotDiagramBuilder, SceneGraphCollisionChecker

from hrc_planner.planning.paths import PathConfig, PathPlanner, StaticChecker
from hrc_planner.planning.robot_model import MakeCollisionSpheres, SphereKinematics
from hrc_planner.robot import PANDA_BASE_LINK, PANDA_FINGER_BODIES, PANDA_FINGER_JOINTS


def _JointPose(joint) -> RigidTransform:
    """The pose of a one-position joint's child frame in its parent frame at its default position."""
    q = float(joint.default_positions()[0])
    if isinstance(joint, PrismaticJoint):
        return RigidTransform(np.asarray(joint.translation_axis()) * q)
    if isinstance(joint, RevoluteJoint):
        return RigidTransform(RotationMatrix(AngleAxis(q, np.asarray(joint.revolute_axis()))), np.zeros(3))
    raise ValueError(f"cannot weld joint {joint.name()!r} of type {joint.type_name()}")


class PlanningModel:
    """Robot + static scene for IK, sphere kinematics and linearised static distances.

    Args:
        add_models: called with the unfinalised plant; adds the robot and the static scene
            and returns the robot's model instance.
        arm_joints: names of the arm joints the planner moves (in order).
        grasp_frame: name of the gripper frame G.
        finalize_callback: called with (plant, scene_graph, robot) after Finalize (e.g. to
            add collision filters).
        base_frame: name of the robot's base frame (welded to the world).

    The model itself never changes after construction: geometries that leave the scene (a
    picked mushroom) are passed to each query as `ignore_geometries`. Its context is scratch
    space that every query sets before it reads.
    """

    def __init__(
        self,
        add_models: Callable,
        arm_joints: Sequence[str],
        grasp_frame: str,
        finalize_callback: Callable | None = None,
        base_frame: str = PANDA_BASE_LINK,
        finger_joints: Sequence[str] = PANDA_FINGER_JOINTS,
        finger_bodies: Sequence[str] = PANDA_FINGER_BODIES,
        path_config: PathConfig | None = None,
    ):
        builder = RobotDiagramBuilder(time_step=0.0)
        plant, scene_graph = builder.plant(), builder.scene_graph()
        self._add_models, self._timing_plant = add_models, None
        self.robot = add_models(plant)
        plant.Finalize()
        if finalize_callback is not None:
            finalize_callback(plant, scene_graph, self.robot)
        self.path_config = path_config or PathConfig()
        # Drake's collision checker owns the RobotDiagram; the model's own context is separate.
        checker = SceneGraphCollisionChecker(
            model=builder.Build(), robot_model_instances=[self.robot],
            edge_step_size=self.path_config.edge_step, env_collision_padding=self.path_config.padding,
            self_collision_padding=0.0, implicit_context_parallelism=Parallelism(max(self.path_config.threads, 1)),
        )  # fmt: skip
        self.diagram = checker.model()
        plant, scene_graph = self.diagram.plant(), self.diagram.scene_graph()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.sg_context = scene_graph.GetMyMutableContextFromRoot(self.context)
        self.arm_joints = [plant.GetJointByName(j, self.robot) for j in arm_joints]
        self.q_indices = np.array([j.position_start() for j in self.arm_joints])
        self.q_lower = np.array([j.position_lower_limits()[0] for j in self.arm_joints])
        self.q_upper = np.array([j.position_upper_limits()[0] for j in self.arm_joints])
        self.v_max = np.array([j.velocity_upper_limits()[0] for j in self.arm_joints])
        self.a_max = np.array([j.acceleration_upper_limits()[0] for j in self.arm_joints])
        self.G = plant.GetFrameByName(grasp_frame, self.robot)
        # The base is welded: its position does not depend on the arm.
        self.p_WBase = plant.GetFrameByName(base_frame, self.robot).CalcPoseInWorld(self.plant_context).translation()
        fingers_q = [plant.GetJointByName(j, self.robot).position_start() for j in finger_joints]
        fingers_b = [plant.GetBodyByName(b, self.robot) for b in finger_bodies]
        self._finger_q = np.array(fingers_q, dtype=int)
        # Paths keep the padding from the static scene; certified motions must not touch it.
        self.static = StaticChecker(checker, self.q_indices, fingers_q, fingers_b, self.path_config.threads)
        contact = checker.Clone()
        contact.SetPaddingAllRobotEnvironmentPairs(0.0)
        self.contact = StaticChecker(contact, self.q_indices, fingers_q, fingers_b, self.path_config.threads)
        self.paths = PathPlanner(self.static, self.q_lower, self.q_upper, self.path_config)
        self.spheres = MakeCollisionSpheres(plant, scene_graph, self.robot)
        self.kinematics = SphereKinematics(plant, self.spheres, self.q_indices)
        inspector = scene_graph.model_inspector()
        self._robot_bodies = {plant.get_body(b).index() for b in plant.GetBodyIndices(self.robot)}
        self._geom_body = {}
        for gid in inspector.GetAllGeometryIds():
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            if body is not None:
                self._geom_body[gid] = (body, inspector.GetPoseInFrame(gid))
        # Per robot geometry its row in the stacked poses R_BG [G, 3, 3], p_BG [G, 3] and its
        # body's row in `_robot_body_list`, for the distance rows' gradients.
        robot_geoms = [
            (gid, body, X) for gid, (body, X) in self._geom_body.items() if body.index() in self._robot_bodies
        ]
        self._robot_body_list = list({int(b.index()): b for _, b, _ in robot_geoms}.values())
        body_row = {int(b.index()): k for k, b in enumerate(self._robot_body_list)}
        self._robot_geom = {gid: (k, body_row[int(b.index())]) for k, (gid, b, _) in enumerate(robot_geoms)}
        self._R_BG = np.array([X.rotation().matrix() for _, _, X in robot_geoms]).reshape(-1, 3, 3)
        self._p_BG = np.array([X.translation() for _, _, X in robot_geoms]).reshape(-1, 3)

    def BodiesOf(self, geometry_ids) -> frozenset:
        """Body indices (ints) of the given geometries."""
        return frozenset(int(self._geom_body[g][0].index()) for g in geometry_ids if g in self._geom_body)

    def BodyGeometries(self, model_instance_name: str) -> list:
        """Collision geometry ids of every body of the named model instance."""
        plant = self.plant
        inst = plant.GetModelInstanceByName(model_instance_name)
        return [g for b in plant.GetBodyIndices(inst) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]

    @property
    def num_arm_joints(self) -> int:
        return len(self.arm_joints)

    def SetArm(self, q_arm: np.ndarray, fingers: float | None = None) -> None:
        """Writes the arm's configuration (and, given, each finger's position [m]) into the
        model's context."""
        q = self.plant.GetPositions(self.plant_context).copy()
        q[self.q_indices] = q_arm
        if fingers is not None:
            q[self._finger_q] = fingers
        self.plant.SetPositions(self.plant_context, q)

    def TimingPlant(self) -> Optional[MultibodyPlant]:
        """A kinematic plant whose positions are the arm joints alone, in order, with the grasp
        frame: for time parameterisations that limit the hand's motion (Drake's Toppra needs
        a plant with the path's positions). The robot's other joints (the fingers) are welded
        where they are by default; None where the scene has other positions (free bodies)."""
        if self._timing_plant is None:
            builder = RobotDiagramBuilder(time_step=0.0)
            plant = builder.plant()
            robot = self._add_models(plant)
            arm = {j.name() for j in self.arm_joints}
            for index in list(plant.GetJointActuatorIndices()):  # (by instance only once finalised)
                actuator = plant.get_joint_actuator(index)
                if actuator.model_instance() == robot and actuator.joint().name() not in arm:
                    plant.RemoveJointActuator(actuator)
            for index in list(plant.GetJointIndices(robot)):
                joint = plant.get_joint(index)
                if joint.num_positions() == 1 and joint.name() not in arm:
                    weld = joint.frame_on_parent(), joint.frame_on_child(), _JointPose(joint)
                    plant.RemoveJoint(joint)
                    plant.WeldFrames(*weld)
            plant.Finalize()
            order = [plant.GetJointByName(j.name(), robot).position_start() for j in self.arm_joints]
            ok = plant.num_positions() == len(order) and order == list(range(len(order)))
            self._timing_plant = (builder, plant) if ok else False
        return self._timing_plant[1] if self._timing_plant else None

    def X_WG(self, q_arm: np.ndarray) -> RigidTransform:
        self.SetArm(q_arm)
        return self.G.CalcPoseInWorld(self.plant_context)

    def StaticLinearization(
        self,
        q_arm: np.ndarray,
        *,
        max_distance: float = 0.25,
        ignore_geometries: frozenset = frozenset(),
        fingers: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances of robot-scene and robot-robot pairs and their gradients.

        Args:
            max_distance: pairs further apart are left out [m].
            ignore_geometries: leave out pairs with these geometries (the grasped mushroom).
            fingers: each finger's position [m]; None keeps the model's last.
        Returns:
            d [m] and grad [m, n_arm]: d_i(q) ~ d_i + grad_i . (q - q_arm).
        """
        return self._Pairs(q_arm, max_distance, ignore_geometries, want_gradient=True, fingers=fingers)

    def _Pairs(self, q_arm, max_distance, ignore_geometries, want_gradient, fingers=None):
        plant, ctx = self.plant, self.plant_context
        self.SetArm(q_arm, fingers)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        world = plant.world_frame()
        ds = []
        # The gradients: the velocity of a point P on body B is v_Bo + w_B x r_BoP, so
        # n . J_v(P) = n . J_v(Bo) + (r_BoP x n) . J_w(B): one spatial Jacobian per body, the
        # witness points moved to the world in one batch.
        rows, geoms, bodies, points, normals, signs = [], [], [], [], [], []  # per robot side of a pair
        robot = self._robot_geom
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            id_a, id_b = pair.id_A, pair.id_B
            if id_a in ignore_geometries or id_b in ignore_geometries:
                continue
            a_robot, b_robot = id_a in robot, id_b in robot
            if not (a_robot or b_robot):
                continue
            ds.append(pair.distance)
            if not want_gradient:
                continue
            i = len(ds) - 1
            for on_robot, gid, p, sign in ((a_robot, id_a, pair.p_ACa, 1.0), (b_robot, id_b, pair.p_BCb, -1.0)):
                if on_robot:
                    rows.append(i)
                    geoms.append(robot[gid][0])
                    bodies.append(robot[gid][1])
                    points.append(p)
                    normals.append(pair.nhat_BA_W)
                    signs.append(sign)
        n = len(self.q_indices)
        if not ds:
            return np.zeros(0), np.zeros((0, n))
        if not want_gradient:
            return np.asarray(ds), np.zeros((0, n))
        geoms, bodies = np.asarray(geoms, dtype=int), np.asarray(bodies, dtype=int)
        used = np.unique(bodies)
        R_WB = np.zeros((len(self._robot_body_list), 3, 3))
        J = np.zeros((len(self._robot_body_list), 6, n))
        for k in used:
            body = self._robot_body_list[k]
            J[k] = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kQDot, body.body_frame(), np.zeros(3),
                                                     world, world)[:, self.q_indices]  # fmt: skip
            R_WB[k] = plant.EvalBodyPoseInWorld(ctx, body).rotation().matrix()
        # Body origin -> witness point, in world.
        r_B = np.einsum("sij,sj->si", self._R_BG[geoms], np.asarray(points)) + self._p_BG[geoms]
        r = np.einsum("sij,sj->si", R_WB[bodies], r_B)
        nhat = np.asarray(normals)
        cross = np.stack([r[:, 1] * nhat[:, 2] - r[:, 2] * nhat[:, 1],
                          r[:, 2] * nhat[:, 0] - r[:, 0] * nhat[:, 2],
                          r[:, 0] * nhat[:, 1] - r[:, 1] * nhat[:, 0]], axis=1)  # fmt: skip
        g = np.einsum("si,sij->sj", nhat, J[bodies, 3:]) + np.einsum("si,sij->sj", cross, J[bodies, :3])
        grads = np.zeros((len(ds), n))
        np.add.at(grads, np.asarray(rows, dtype=int), np.asarray(signs)[:, None] * g)
        return np.asarray(ds), grads

    def MinDistance(self, q_arm: np.ndarray, *, ignore_geometries=frozenset(), max_distance=0.1,
                    fingers: float | None = None) -> float:  # fmt: skip
        """Smallest signed distance of any robot-scene or robot-robot pair at q_arm (fingers at
        `fingers` [m] each, if given; else as last set) [m]."""
        d, _ = self._Pairs(q_arm, max_distance, frozenset(ignore_geometries), want_gradient=False, fingers=fingers)
        return float(d.min()) if d.size else max_distance

    def DistancesTo(self, q_arm: np.ndarray, geometries, *, fingers: float | None = None,
                    max_distance: float = 0.05) -> dict:  # fmt: skip
        """{(robot geometry, scene geometry of `geometries`): signed distance} at q_arm (fingers
        at `fingers` [m] each, if given) [m], for the pairs closer than `max_distance`."""
        self.SetArm(q_arm, fingers)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        robot, out = self._robot_geom, {}
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            a, b = pair.id_A, pair.id_B
            if a in geometries and b in robot:
                a, b = b, a
            if a in robot and b in geometries:
                out[(a, b)] = pair.distance
        return out

    def PointClearance(self, q_arm: np.ndarray, p_GP: np.ndarray, *, ignore_geometries=frozenset(),
                       max_distance: float = 0.1) -> float:  # fmt: skip
        """The signed distance from the point P fixed in the grasp frame (`p_GP` [3], e.g. a
        carried cap's centre) at arm configuration q_arm to the nearest scene geometry that is
        not the robot's nor in `ignore_geometries` [m], or `max_distance` when none is closer."""
        return self.PointsClearance(q_arm, [(p_GP, 0.0)], ignore_geometries=ignore_geometries, max_distance=max_distance)

    def PointsClearance(self, q_arm: np.ndarray, spheres, *, ignore_geometries=frozenset(),
                        max_distance: float = 0.1) -> float:  # fmt: skip
        """The smallest clearance of spheres fixed in the grasp frame (`spheres`: (centre p_GP
        [3], radius [m]) pairs, e.g. a carried mushroom's) to the scene, as `PointClearance`
        less each radius [m] (`max_distance` less the radius where nothing is nearer)."""
        self.SetArm(q_arm)
        X_WG = self.G.CalcPoseInWorld(self.plant_context)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        best = np.inf
        for p_GP, radius in spheres:
            d_min = max_distance
            for d in query.ComputeSignedDistanceToPoint(X_WG.multiply(np.asarray(p_GP, dtype=float)), max_distance):
                if d.id_G not in self._robot_geom and d.id_G not in ignore_geometries:
                    d_min = min(d_min, d.distance)
            best = min(best, d_min - float(radius))
        return float(best)

    def StipeAxis(self, geometries) -> Optional[tuple]:
        """(top [3], base [3], radius [m]) in world of the first cylinder among `geometries` (a
        mushroom's stipe, welded where it grows; the end nearer the other geometries' centre, its
        cap, is the top), or None."""
        inspector = self.scene_graph.model_inspector()
        cylinder, others = None, []
        for g in geometries:
            body, X_BG = self._geom_body.get(g, (None, None))
            if body is None:
                continue
            X_WGeom = body.EvalPoseInWorld(self.plant_context).multiply(X_BG)
            shape = inspector.GetShape(g)
            if cylinder is None and isinstance(shape, Cylinder):
                cylinder = (X_WGeom, shape)
            else:
                others.append(X_WGeom.translation())
        if cylinder is None:
            return None
        X, shape = cylinder
        half = 0.5 * shape.length() * X.rotation().col(2)
        a, b = X.translation() + half, X.translation() - half
        if others and np.linalg.norm(b - np.mean(others, axis=0)) < np.linalg.norm(a - np.mean(others, axis=0)):
            a, b = b, a
        return a, b, float(shape.radius())

    def GeometriesNamed(self, suffix: str, geometries=None) -> frozenset:
        """Of `geometries` (default: the robot's), those whose name ends with `suffix`."""
        inspector = self.scene_graph.model_inspector()
        pool = self._robot_geom if geometries is None else geometries
        return frozenset(g for g in pool if inspector.GetName(g).endswith(suffix))

    def SolveIK(
        self,
        X_WG: RigidTransform,
        q_seed: np.ndarray,
        *,
        position_tolerance: float = 0.003,
        angle_tolerance: float = 0.05,
        free_yaw: bool = False,
        min_distance: float | None = None,
        ignore_geometries=(),
    ) -> tuple[np.ndarray, bool]:
        """Arm configuration placing G at X_WG, near q_seed, collision-free with the scene.

        Args:
            free_yaw: allow any rotation about G's approach axis (z).
            min_distance: minimum signed distance between all non-filtered geometry pairs, or
                None to skip the collision constraint.
            ignore_geometries: geometries left out of the collision constraint for this solve
                (the mushroom being grasped, those picked already).
        Returns:
            (q_arm [n], success).
        """
        plant = self.plant
        ik = InverseKinematics(plant, self.plant_context, with_joint_limits=True)
        q_var = ik.q()
        p = X_WG.translation()
        tol = np.full(3, position_tolerance)
        ik.AddPositionConstraint(self.G, np.zeros(3), plant.world_frame(), p - tol, p + tol)
        if free_yaw:
            ik.AddAngleBetweenVectorsConstraint(
                plant.world_frame(), X_WG.rotation().col(2), self.G, [0, 0, 1], 0.0, angle_tolerance
            )
        else:
            ik.AddOrientationConstraint(
                plant.world_frame(), X_WG.rotation(), self.G, RotationMatrix(), angle_tolerance
            )
        if min_distance is not None:
            ik.AddMinimumDistanceLowerBoundConstraint(min_distance, 0.05)
        prog = ik.get_mutable_prog()
        q_full_seed = plant.GetPositions(self.plant_context).copy()
        q_full_seed[self.q_indices] = q_seed
        # Fingers and any other joints stay where they are.
        others = np.setdiff1d(np.arange(plant.num_positions()), self.q_indices)
        for i in others:
            prog.AddBoundingBoxConstraint(q_full_seed[i], q_full_seed[i], q_var[i])
        prog.AddQuadraticErrorCost(np.eye(len(self.q_indices)), q_seed, q_var[self.q_indices])
        prog.SetInitialGuess(q_var, q_full_seed)
        manager = self.scene_graph.collision_filter_manager(self.sg_context)
        transient = None
        if ignore_geometries and min_distance is not None:
            from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

            everything = self.scene_graph.model_inspector().GetAllGeometryIds()
            transient = manager.ApplyTransient(
                CollisionFilterDeclaration().ExcludeBetween(
                    GeometrySet(list(ignore_geometries)), GeometrySet(everything)
                )
            )
        options = SolverOptions()
        snopt = SnoptSolver()
        # Bounded effort: a seed near a solution converges in a few dozen iterations.
        options.SetOption(snopt.solver_id(), "Major iterations limit", 150)
        options.SetOption(IpoptSolver().solver_id(), "max_iter", 150)
        try:
            result = Solve(prog, None, options)
        finally:
            if transient is not None:
                manager.RemoveDeclaration(transient)
        q = result.GetSolution(q_var)[self.q_indices]
        return q, bool(result.is_success())
