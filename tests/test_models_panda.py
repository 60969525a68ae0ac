"""The Panda model (models/panda): kinematics against Franka's DH table, limits, geometry."""

import importlib.util
import math

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.multibody.parsing import LoadModelDirectives, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from hrc_planner import MODELS_DIR
from hrc_planner.sim.models import (
    PANDA_ARM_JOINTS,
    PANDA_FINGER_JOINTS,
    PANDA_NEVER_CLOSE,
    PANDA_NEVER_CLOSE_M,
    PANDA_Q_READY,
    PANDA_URL,
    AddPanda,
    MakeParser,
)

# Franka Emika's published values (modified DH: a_{i-1}, d_i, alpha_{i-1}), joint limits.
DH = [  # a, d, alpha
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
FLANGE_D = 0.107
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
QD_MAX = [2.1750] * 4 + [2.6100] * 3
QDD_MAX = [15, 7.5, 10, 12.5, 15, 20, 20]
TAU_MAX = [87] * 4 + [12] * 3


def _DhForward(q):
    """Flange pose from the modified DH table (independent of the URDF) [4, 4]."""
    T = np.eye(4)
    for (a, d, alpha), theta in list(zip(DH, q)) + [((0.0, FLANGE_D, 0.0), 0.0)]:
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        T = T @ np.array([
            [ct, -st, 0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0, 0, 0, 1],
        ])  # fmt: skip
    return T


def _Arm():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    parser = MakeParser(plant)
    (arm,) = parser.AddModelsFromUrl(PANDA_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return plant, scene_graph, diagram, context, arm


@pytest.fixture(scope="module")
def arm():
    return _Arm()


def test_urdf_is_the_generator_output():
    spec = importlib.util.spec_from_file_location("make_urdf", MODELS_DIR / "panda" / "make_urdf.py")
    make_urdf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_urdf)
    assert (MODELS_DIR / "panda" / "panda_arm_hand.urdf").read_text() == make_urdf.MakeUrdf()


def test_joints_and_limits_match_the_datasheet(arm):
    plant, *_ = arm
    assert plant.num_positions() == 9 and plant.num_actuators() == 9
    for i, name in enumerate(PANDA_ARM_JOINTS):
        j = plant.GetJointByName(name)
        assert j.position_lower_limits()[0] == pytest.approx(Q_MIN[i])
        assert j.position_upper_limits()[0] == pytest.approx(Q_MAX[i])
        assert j.velocity_upper_limits()[0] == pytest.approx(QD_MAX[i])
        assert j.acceleration_upper_limits()[0] == pytest.approx(QDD_MAX[i])
        actuator = plant.GetJointActuatorByName(f"{name}_motor")
        assert actuator.effort_limit() == pytest.approx(TAU_MAX[i])
    for name in PANDA_FINGER_JOINTS:
        j = plant.GetJointByName(name)
        assert (j.position_lower_limits()[0], j.position_upper_limits()[0]) == (0.0, 0.04)
    # Link masses sum to the Panda's ~18 kg with the hand.
    total = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(arm[4]))
    assert 17.0 < total < 19.5


def test_forward_kinematics_matches_dh_table(arm):
    plant, _, diagram, context, _ = arm
    pc = plant.GetMyContextFromRoot(context)
    rng = np.random.default_rng(3)
    qs = [np.zeros(7), np.array(PANDA_Q_READY)] + [rng.uniform(Q_MIN, Q_MAX) for _ in range(20)]
    for q in qs:
        plant.SetPositions(pc, np.concatenate([q, [0.02, 0.02]]))
        X = plant.GetFrameByName("panda_link8").CalcPoseInWorld(pc).GetAsMatrix4()
        np.testing.assert_allclose(X, _DhForward(q), atol=1e-9)
    # The well-known flange position of the ready pose, pointing down.
    plant.SetPositions(pc, np.concatenate([PANDA_Q_READY, [0.04, 0.04]]))
    X = plant.GetFrameByName("panda_link8").CalcPoseInWorld(pc)
    np.testing.assert_allclose(X.translation(), [0.3070, 0.0, 0.5903], atol=5e-4)
    np.testing.assert_allclose(X.rotation().col(2), [0, 0, -1], atol=1e-6)


def _FingerPads(plant, scene_graph, context):
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    pads = {}
    for side in ("left", "right"):
        body = plant.GetBodyByName(f"panda_{side}finger")
        (pad,) = [g for g in plant.GetCollisionGeometriesForBody(body) if inspector.GetName(g).endswith("_pad")]
        pads[side] = (pad, query.GetPoseInWorld(pad), inspector.GetShape(pad))
    return query, inspector, pads


@pytest.mark.parametrize("q_finger", [0.0, 0.012, 0.04])
def test_grasp_frame_sits_between_the_pads(arm, q_finger):
    plant, scene_graph, _, context, _ = arm
    pc = plant.GetMyContextFromRoot(context)
    plant.SetPositions(pc, np.concatenate([PANDA_Q_READY, [q_finger, q_finger]]))
    X_WG = plant.GetFrameByName("panda_grasp").CalcPoseInWorld(pc)
    _, _, pads = _FingerPads(plant, scene_graph, context)
    p_G = {s: X_WG.inverse().multiply(X.translation()) for s, (_, X, _) in pads.items()}
    thickness = pads["left"][2].depth()  # box y size
    # Pads face each other across G's y axis; their inner faces are 2 q apart; G centred.
    np.testing.assert_allclose(p_G["left"], [0, q_finger + thickness / 2, 0], atol=1e-9)
    np.testing.assert_allclose(p_G["right"], [0, -q_finger - thickness / 2, 0], atol=1e-9)
    # The approach axis +z_G leaves the hand through the fingertips (panda_tcp beyond G).
    X_GT = X_WG.inverse() @ plant.GetFrameByName("panda_tcp").CalcPoseInWorld(pc)
    assert X_GT.translation()[2] > 0.005
    np.testing.assert_allclose(X_GT.translation()[:2], 0, atol=1e-12)


def test_pads_are_compliant_hydroelastic(arm):
    plant, scene_graph, _, context, _ = arm
    _, inspector, pads = _FingerPads(plant, scene_graph, context)
    for pad, _, _ in pads.values():
        props = inspector.GetProximityProperties(pad)
        assert props.HasProperty("hydroelastic", "hydroelastic_modulus")
        assert 1e5 <= props.GetProperty("hydroelastic", "hydroelastic_modulus") <= 1e7
        assert props.GetProperty("material", "coulomb_friction").static_friction() >= 0.5


def test_collision_geometry_covers_the_chain_and_is_free_at_ready(arm):
    plant, scene_graph, _, context, _ = arm
    pc = plant.GetMyContextFromRoot(context)
    rng = np.random.default_rng(0)
    for q in [np.array(PANDA_Q_READY)] + [rng.uniform(Q_MIN, Q_MAX) for _ in range(5)]:
        plant.SetPositions(pc, np.concatenate([q, [0.04, 0.04]]))
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        # Every joint origin lies inside the arm's collision geometry.
        for i in range(1, 8):
            p = plant.GetFrameByName(f"panda_link{i}").CalcPoseInWorld(pc).translation()
            assert min(d.distance for d in query.ComputeSignedDistanceToPoint(p)) < 0, (i, q)
    plant.SetPositions(pc, np.concatenate([PANDA_Q_READY, [0.04, 0.04]]))
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    assert query.ComputePointPairPenetration() == []


def _BoundingRadius(shape) -> float:
    """Radius of a ball about the shape's frame origin that holds the shape [m]."""
    name = type(shape).__name__
    if name == "Sphere":
        return shape.radius()
    if name == "Capsule":
        return shape.length() / 2 + shape.radius()
    if name == "Cylinder":
        return math.hypot(shape.length() / 2, shape.radius())
    if name == "Box":
        return 0.5 * math.sqrt(shape.width() ** 2 + shape.depth() ** 2 + shape.height() ** 2)
    raise AssertionError(f"no bound for {name}")


@pytest.mark.parametrize("links,joints", PANDA_NEVER_CLOSE, ids=lambda x: "-".join(x))
def test_never_close_link_pairs_stay_apart_over_their_joints_range(arm, links, joints):
    # The arm fixture applies none of the filters: every pair of the two links is queried. Over
    # a grid of the joints between them (the relative pose depends on no other), the distance
    # less what the links can move within a grid cell (lever x half a step per joint) stays
    # above PANDA_NEVER_CLOSE_M: no configuration in the joints' range brings them closer.
    plant, scene_graph, _, context, _ = arm
    pc = plant.GetMyContextFromRoot(context)
    sg = scene_graph.GetMyContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    body_a, body_b = (plant.GetBodyByName(n) for n in links)
    ga, gb = (plant.GetCollisionGeometriesForBody(b) for b in (body_a, body_b))
    idx = [PANDA_ARM_JOINTS.index(j) for j in joints]
    rng = np.random.default_rng(1)
    q_fingers = [0.04, 0.04]

    def X_AB(q):
        plant.SetPositions(pc, np.concatenate([q, q_fingers]))
        return plant.CalcRelativeTransform(pc, body_a.body_frame(), body_b.body_frame())

    for _ in range(3):  # the other joints do not move B relative to A
        q, other = rng.uniform(Q_MIN, Q_MAX), rng.uniform(Q_MIN, Q_MAX)
        other[idx] = q[idx]
        assert np.allclose(X_AB(q).GetAsMatrix4(), X_AB(other).GetAsMatrix4(), atol=1e-12)
    step = math.radians(2.0)
    ranges = [np.arange(Q_MIN[i], Q_MAX[i] + step / 2, step) for i in idx]
    grids = np.meshgrid(*ranges, indexing="ij")
    radius = {g: _BoundingRadius(inspector.GetShape(g)) for g in gb}
    axes = [plant.GetJointByName(j).frame_on_child() for j in joints]
    q = np.array(PANDA_Q_READY, dtype=float)
    closest = np.inf
    for values in zip(*(g.ravel() for g in grids)):
        q[idx] = values
        plant.SetPositions(pc, np.concatenate([q, q_fingers]))
        query = scene_graph.get_query_output_port().Eval(sg)
        closest = min(closest, min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a in ga for b in gb))
    # Joint k's lever: B's furthest point from its axis, over the joints after k (the ones
    # before it do not change it).
    lever = np.zeros(len(joints))
    for k, frame in enumerate(axes):
        for values in (zip(*np.meshgrid(*ranges[k + 1:], indexing="ij")) if k + 1 < len(idx) else [()]):
            q[idx[k + 1:]] = values
            plant.SetPositions(pc, np.concatenate([q, q_fingers]))
            X_JB = plant.CalcRelativeTransform(pc, frame, body_b.body_frame())
            for g in gb:
                lever[k] = max(lever[k], np.linalg.norm(X_JB @ inspector.GetPoseInFrame(g).translation()) + radius[g])
    bound = float(np.sum(lever) * step / 2)
    assert closest - bound >= PANDA_NEVER_CLOSE_M, (links, closest, bound)


def test_add_panda_welds_base_on_pedestal_facing_the_shelf():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    panda = AddPanda(plant, base_xyz=(0.75, -0.5, 0.75), base_yaw_deg=90.0)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    X_WB = plant.GetFrameByName("panda_link0").CalcPoseInWorld(context)
    np.testing.assert_allclose(X_WB.translation(), [0.75, -0.5, 0.75], atol=1e-12)
    np.testing.assert_allclose(X_WB.rotation().col(0), [0, 1, 0], atol=1e-12)  # toward +y
    # The ready pose puts the hand in front of the base, toward the shelf, pointing down.
    X_WG = plant.GetFrameByName("panda_grasp").CalcPoseInWorld(context)
    assert X_WG.translation()[1] > -0.5 + 0.25 and X_WG.rotation().col(2)[2] < -0.99
    pedestal = plant.GetBodyByName("pedestal", panda.pedestal)
    geometry = plant.GetCollisionGeometriesForBody(pedestal)
    assert len(geometry) == 1
    with pytest.raises(ValueError, match="base_xyz"):
        AddPanda(MultibodyPlant(0.001), base_xyz=(0.0, 0.0))


def test_scene_directives_parse_offline():
    for name in ("panda/scene.dmd.yaml", "workcell/scene.dmd.yaml"):
        plant = MultibodyPlant(0.001)
        scene_graph = SceneGraph()  # kept alive while the plant uses it
        plant.RegisterAsSourceForSceneGraph(scene_graph)
        directives = LoadModelDirectives(str(MODELS_DIR / name))
        ProcessModelDirectives(directives, plant, MakeParser(plant))
        plant.Finalize()
        assert plant.num_positions() == 9, name
        context = scene_graph.CreateDefaultContext()
        scene_graph.get_source_pose_port(plant.get_source_id()).FixValue(
            context, plant.get_geometry_pose_output_port().Eval(plant.CreateDefaultContext())
        )
        # The arm in its ready pose touches nothing (anchored pairs are filtered by Drake).
        query = scene_graph.get_query_output_port().Eval(context)
        assert query.ComputePointPairPenetration() == [], name


def test_configure_parser_names_a_missing_models_folder(tmp_path, monkeypatch):
    import hrc_planner.sim.models as models

    monkeypatch.setattr(models, "MODELS_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="package.xml"):
        models.MakeParser(MultibodyPlant(0.001))
