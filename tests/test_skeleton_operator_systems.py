import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hrc_planner.sim.operator import (
    AddOperatorGeometry,
    OperatorSource,
    OperatorStatus,
    SkeletonObserver,
    SkeletonObserverConfig,
)
from hrc_planner.skeleton.body import CapsuleBodyModel
from hrc_planner.skeleton.frame import SkeletonFrame
from hrc_planner.skeleton.joints import PICKING_21
from hrc_planner.skeleton.picking import OperatorConfig, PickingOperator, default_picking_layout

# A box the standing operator's torso penetrates, and one in front of the shelf it never touches.
PENETRATED = (np.array([0.05, -0.50, 1.10]), np.array([0.10, 0.10, 0.10]))  # centre, half size
NEARBY = (np.array([0.05, -1.10, 1.00]), np.array([0.10, 0.10, 0.30]))


def sd_box(p, centre, half):
    """Signed distance [K] of points p [K, 3] to an axis-aligned box."""
    q = np.abs(p - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def capsule_box_distance(a, b, r, centre, half):
    s = np.linspace(0.0, 1.0, 4001)[:, None]
    return sd_box(a + s * (b - a), centre, half).min() - r


def build(seed=0, observer=None):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=2e-3)
    boxes = {}
    for name, (centre, half) in (("penetrated", PENETRATED), ("nearby", NEARBY)):
        boxes[name] = plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform(centre), Box(*(2 * half)), name, CoulombFriction(0.5, 0.5)
        )
    # A free body falling onto a floor so the plant computes contact every step.
    ball = plant.AddRigidBody("ball", SpatialInertia(0.1, np.zeros(3), UnitInertia.SolidBox(0.05, 0.05, 0.05)))
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Box(0.05, 0.05, 0.05), "ball", CoulombFriction(0.5, 0.5))
    plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([2.0, 2.0, -0.05]), Box(1, 1, 0.1), "floor", CoulombFriction(0.5, 0.5)
    )
    plant.Finalize()
    targets, approach = default_picking_layout(seed=0)
    op = PickingOperator(OperatorConfig(seed=seed), targets, approach)
    source = builder.AddSystem(OperatorSource(op))
    body = CapsuleBodyModel(op.anthropometry)
    geometry = AddOperatorGeometry(scene_graph, plant, body, builder=builder)
    builder.Connect(source.GetOutputPort("skeleton"), geometry.GetInputPort("skeleton"))
    obs = builder.AddSystem(SkeletonObserver(observer))
    builder.Connect(source.GetOutputPort("skeleton"), obs.GetInputPort("skeleton"))
    diagram = builder.Build()
    return diagram, plant, scene_graph, source, geometry, obs, body, boxes


def test_capsules_in_scene_graph_follow_the_skeleton():
    diagram, plant, scene_graph, source, geometry, obs, body, boxes = build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, plant.GetBodyByName("ball"), RigidTransform([2.0, 2.0, 0.2]))
    simulator = Simulator(diagram, context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    assert len(geometry.geometry_ids) == len(body.capsules) == 9
    for gid in geometry.geometry_ids:
        assert inspector.GetProximityProperties(gid) is not None
        assert inspector.GetIllustrationProperties(gid) is not None
        assert inspector.GetPerceptionProperties(gid) is not None
    min_penetration = np.inf
    for t in (0.0, 0.5, 1.2, 2.0):
        simulator.AdvanceTo(t)  # the plant steps with a capsule inside the box: must not throw
        frame = source.GetOutputPort("skeleton").Eval(source.GetMyContextFromRoot(context))
        assert isinstance(frame, SkeletonFrame) and frame.time == pytest.approx(t)
        query = scene_graph.get_query_output_port().Eval(sg_context)
        X_WC = body.X_WC(frame.joints)
        for i, gid in enumerate(geometry.geometry_ids):
            X = query.GetPoseInWorld(gid).GetAsMatrix4()
            np.testing.assert_allclose(X, X_WC[i], atol=1e-9)
        a, b, r = body.segments(frame.joints)
        for name, (centre, half) in (("penetrated", PENETRATED), ("nearby", NEARBY)):
            for i, gid in enumerate(geometry.geometry_ids):
                pair = query.ComputeSignedDistancePairClosestPoints(gid, boxes[name])
                want = capsule_box_distance(a[i], b[i], r[i], centre, half)
                if want > 0:  # separated: the signed distance is exact
                    assert pair.distance == pytest.approx(want, abs=1e-4)
                else:
                    assert pair.distance < 0
                    min_penetration = min(min_penetration, pair.distance)
        # the plant never sees the operator
        contacts = plant.get_contact_results_output_port().Eval(plant.GetMyContextFromRoot(context))
        for k in range(contacts.num_point_pair_contacts()):
            info = contacts.point_pair_contact_info(k).point_pair()
            assert info.id_A not in geometry.geometry_ids and info.id_B not in geometry.geometry_ids
    assert min_penetration < -0.01  # a capsule really was inside the box


def test_capsules_move_when_the_skeleton_moves():
    diagram, plant, scene_graph, source, geometry, obs, body, boxes = build()
    context = diagram.CreateDefaultContext()
    g_context = geometry.GetMyMutableContextFromRoot(context)
    q = source.operator(source.GetMyContextFromRoot(context)).pose(0.0)
    shift = np.array([0.2, 0.0, 0.0])
    poses = []
    for joints in (q, q + shift):
        geometry.GetInputPort("skeleton").FixValue(g_context, SkeletonFrame(0.0, joints, PICKING_21))
        fpv = geometry.GetOutputPort("geometry_pose").Eval(g_context)
        poses.append(np.array([fpv.value(f).translation() for f in geometry.frame_ids]))
    np.testing.assert_allclose(poses[1] - poses[0], np.broadcast_to(shift, poses[0].shape), atol=1e-12)
    bad = q.copy()
    bad[PICKING_21.index("l_wrist")] = np.nan
    geometry.GetInputPort("skeleton").FixValue(g_context, SkeletonFrame(0.0, bad, PICKING_21))
    with pytest.raises(ValueError, match="l_wrist"):
        geometry.GetOutputPort("geometry_pose").Eval(g_context)


def test_source_is_reproducible_and_reports_events():
    results = []
    diagram, plant, scene_graph, source, geometry, obs, body, boxes = build(seed=4)
    for _ in range(2):  # two runs of the same diagram from fresh contexts
        simulator = Simulator(diagram, diagram.CreateDefaultContext())
        context = simulator.get_mutable_context()
        src_context = source.GetMyContextFromRoot(context)
        simulator.AdvanceTo(0.5)
        future = source.FuturePoses(src_context, np.array([0.8, 1.2]))
        simulator.AdvanceTo(1.2)
        now = source.GetOutputPort("skeleton").Eval(src_context).joints
        status = source.GetOutputPort("operator_status").Eval(src_context)
        results.append((future, now, status))
    (f0, n0, s0), (f1, n1, s1) = results
    np.testing.assert_array_equal(f0, f1)
    np.testing.assert_array_equal(n0, n1)
    np.testing.assert_allclose(f0[1], n0)  # the oracle's future came true
    assert isinstance(s0, OperatorStatus) and s0.events == s1.events
    assert s0.events and s0.events[0].kind == "reach_start" and s0.current_target is not None


def test_source_retargets_when_the_input_says_taken():
    diagram, plant, scene_graph, source, geometry, obs, body, boxes = build(seed=4)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    src_context = source.GetMyMutableContextFromRoot(context)
    n = source.operator(src_context).targets.shape[0]
    available = np.ones(n, dtype=bool)
    source.GetInputPort("mushroom_available").FixValue(src_context, available)
    simulator.AdvanceTo(0.2)
    first = source.GetOutputPort("operator_status").Eval(src_context).current_target
    available = available.copy()
    available[first] = False
    source.GetInputPort("mushroom_available").FixValue(src_context, available)
    simulator.AdvanceTo(0.3)
    status = source.GetOutputPort("operator_status").Eval(src_context)
    assert status.current_target is not None and status.current_target != first


def test_observer_noise_occlusion_and_hold():
    cfg = SkeletonObserverConfig(rate_hz=25.0, noise_std=0.01, occlusion_probability=0.3, seed=2)
    diagram, plant, scene_graph, source, geometry, obs, body, boxes = build(observer=cfg)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    o_context = obs.GetMyContextFromRoot(context)
    seen, errors, n_nan = [], [], 0
    for t in np.arange(0.0, 2.0, 0.01):
        simulator.AdvanceTo(t)
        frame = obs.GetOutputPort("observed_skeleton").Eval(o_context)
        assert frame.joints.shape == (21, 3)
        assert frame.time <= t + 1e-9 and t - frame.time < 0.04 + 1e-9  # held between 25 Hz samples
        seen.append(frame.time)
        truth = source.operator(source.GetMyContextFromRoot(context)).pose(frame.time)
        ok = np.isfinite(frame.joints).all(axis=1)
        n_nan += (~ok).sum()
        errors.append((frame.joints[ok] - truth[ok]).ravel())
    samples = np.unique(np.round(seen, 9))
    np.testing.assert_allclose(np.diff(samples), 0.04, atol=1e-9)
    err = np.concatenate(errors)
    assert 0.008 < err.std() < 0.012
    frac = n_nan / (len(seen) * 21)
    assert 0.2 < frac < 0.4
    with pytest.raises(ValueError, match="occlusion_probability"):
        SkeletonObserverConfig(occlusion_probability=1.0)


def test_add_operator_geometry_needs_a_finalized_plant():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    with pytest.raises(ValueError, match="Finalize"):
        AddOperatorGeometry(scene_graph, plant, CapsuleBodyModel())


def test_source_from_config_and_bad_input():
    targets, approach = default_picking_layout(seed=0)
    source = OperatorSource(OperatorConfig(seed=2), targets, approach)
    context = source.CreateDefaultContext()
    frame = source.GetOutputPort("skeleton").Eval(context)
    assert frame.joints.shape == (21, 3) and frame.joint_names == PICKING_21
    assert source.FuturePoses(context, np.array([0.0, 0.5])).shape == (2, 21, 3)
    source.GetInputPort("mushroom_available").FixValue(context, np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="mushroom_available"):
        source._Available(context)
    with pytest.raises(ValueError, match="targets and approach_dirs"):
        OperatorSource(OperatorConfig())
    with pytest.raises(ValueError, match="update_period"):
        OperatorSource(OperatorConfig(), targets, approach, update_period=0.0)


def test_held_skeleton_is_the_pose_of_the_last_update():
    targets, approach = default_picking_layout(seed=0)
    source = OperatorSource(OperatorConfig(seed=2), targets, approach, interpolate=False)
    simulator = Simulator(source)
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(1.01)  # between the updates at 60/60 s and 61/60 s
    frame = source.GetOutputPort("skeleton").Eval(context)
    op = source.operator(context)
    assert frame.time == pytest.approx(op.time) and frame.time == pytest.approx(1.0)
    np.testing.assert_allclose(frame.joints, op.pose(op.time))


def test_oracle_predictor_reads_the_operator_as_it_runs():
    # The oracle's prediction is the source's own operator (its state in the context), not the
    # operator the source was built from: after 1.5 s the operator walks and reaches, and the
    # prediction made then equals the true poses at its times.
    from hrc_planner.motion.system import OraclePredictorSystem

    builder = DiagramBuilder()
    targets, approach = default_picking_layout(seed=0)
    op = PickingOperator(OperatorConfig(seed=2), targets, approach)
    source = builder.AddSystem(OperatorSource(op))
    oracle = builder.AddSystem(OraclePredictorSystem(None, PICKING_21, horizon=10, frame_dt=0.04, rate_hz=25.0))
    builder.Connect(source.GetOutputPort("operator_plan"), oracle.GetInputPort("operator_plan"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(1.5)
    context = simulator.get_context()
    pred = oracle.GetOutputPort("predicted_motion").Eval(oracle.GetMyContextFromRoot(context))
    src_context = source.GetMyContextFromRoot(context)
    assert 1.5 - 0.04 < pred.times[0] - 0.04 <= 1.5  # made at the last 25 Hz update
    np.testing.assert_allclose(pred.joints, source.FuturePoses(src_context, pred.times), atol=1e-9)
    # The operator has moved: the prediction is not the pose it started in.
    assert np.linalg.norm(pred.joints[-1] - op.pose(0.0), axis=1).max() > 0.05
