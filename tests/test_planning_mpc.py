"""The receding-horizon QP on constructed scenes, without a Diagram."""

import numpy as np
import pytest

from hrc_planner.planning.mpc import MpcConfig, MpcProblem, OperatorPrediction, SolveMpc
from hrc_planner.planning.robot_model import (
    MakeCollisionSpheres,
    SphereCapsuleDistances,
    SphereKinematics,
)
from hrc_planner.sim import models as M


@pytest.fixture(scope="module")
def arm():
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    panda = M.AddPanda(plant, (0.0, 0.0, 0.0), 0.0, with_pedestal=False)
    plant.Finalize()
    diagram = builder.Build()
    context = plant.CreateDefaultContext()
    q_idx = np.array([plant.GetJointByName(j).position_start() for j in M.PANDA_ARM_JOINTS])
    spheres = MakeCollisionSpheres(plant, scene_graph, panda.arm)
    return plant, context, SphereKinematics(plant, spheres, q_idx), diagram


def test_sphere_capsule_distance_hand_computed():
    p = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 0.0]])
    r_s = np.array([0.1, 0.2])
    a = np.array([[-1.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0]])
    d, n = SphereCapsuleDistances(p, r_s, a, b, np.array([0.05]))
    # Above the segment's middle: 1 - 0.1 - 0.05; beyond its end: 1 - 0.2 - 0.05.
    np.testing.assert_allclose(d[:, 0], [0.85, 0.75])
    np.testing.assert_allclose(n[0, 0], [0, 0, 1])
    np.testing.assert_allclose(n[1, 0], [1, 0, 0])


def test_spheres_cover_the_collision_geometry(arm):
    plant, context, kin, _ = arm
    p_WS, J = kin.Calc(context)
    assert p_WS.shape == (len(kin.spheres), 3) and J.shape == (len(kin.spheres), 3, 7)
    # Jacobians against finite differences.
    q0 = plant.GetPositions(context).copy()
    dq = np.zeros_like(q0)
    dq[1] = 1e-6
    plant.SetPositions(context, q0 + dq)
    p2, _ = kin.Calc(context)
    plant.SetPositions(context, q0)
    np.testing.assert_allclose((p2 - p_WS) / 1e-6, J[:, :, 1], atol=1e-4)


def _Problem(kin, context, q_start, q_goal, capsule, K=8):
    ref = np.linspace(q_start, q_goal, K + 1)
    a = np.repeat(capsule[0][None, None], K + 1, 0)
    b = np.repeat(capsule[1][None, None], K + 1, 0)
    return MpcProblem(
        q0=q_start, v0=np.zeros(7), q_ref=ref, q_guess=ref.copy(),
        operator=OperatorPrediction(a, b, np.array([capsule[2]])),
    )  # fmt: skip


def test_separation_holds_where_the_straight_path_hits_the_forearm(arm):
    plant, context, kin, _ = arm
    q_start = np.array([-0.8, 0.3, 0.0, -1.8, 0.0, 2.0, 0.8])
    q_goal = np.array([0.8, 0.3, 0.0, -1.8, 0.0, 2.0, 0.8])
    # A forearm capsule standing where the straight joint-space path sweeps the hand.
    kin.SetArmPositions(context, 0.5 * (q_start + q_goal))
    p_WS, _ = kin.Calc(context)
    hand = p_WS[np.argmax(p_WS[:, 0])]
    capsule = (hand + [0.0, 0.0, -0.15], hand + [0.0, 0.0, 0.15], 0.04)
    config = MpcConfig(knots=8, dt=0.15, q_lower=np.full(7, -3.0), q_upper=np.full(7, 3.0),
                       v_max=np.full(7, 2.0), a_max=np.full(7, 10.0), d_safe=0.10)  # fmt: skip

    def min_distance(qs):
        out = []
        for q in qs:
            kin.SetArmPositions(context, q)
            p, _ = kin.Calc(context)
            d, _ = SphereCapsuleDistances(p, kin.spheres.radius, np.array([capsule[0]]),
                                          np.array([capsule[1]]), np.array([capsule[2]]))  # fmt: skip
            out.append(d.min())
        return np.array(out)

    straight = np.linspace(q_start, q_goal, 9)
    assert min_distance(straight).min() < 0.0  # the straight path would hit the forearm
    problem = _Problem(kin, context, q_start, q_goal, capsule)
    # Sequential convexification, as the receding horizon does tick after tick.
    for _ in range(6):
        result = SolveMpc(problem, config, kin, context)
        problem.q_guess = result.q
    assert result.success, result.status
    assert min_distance(result.q[1:]).min() > config.d_safe - 0.02


def test_nan_state_gives_a_status_not_an_exception(arm):
    plant, context, kin, _ = arm
    q = np.zeros(7)
    problem = MpcProblem(q0=q * np.nan, v0=q, q_ref=np.zeros((9, 7)), q_guess=np.zeros((9, 7)))
    result = SolveMpc(problem, MpcConfig(), kin, context)
    assert not result.success and result.status == "nan_state"
    np.testing.assert_array_equal(result.q.shape, (9, 7))


def test_limits_respected(arm):
    plant, context, kin, _ = arm
    config = MpcConfig(knots=6, dt=0.1, q_lower=np.full(7, -1.0), q_upper=np.full(7, 1.0),
                       v_max=np.full(7, 0.5), a_max=np.full(7, 4.0))  # fmt: skip
    ref = np.tile(np.full(7, 2.0), (7, 1))  # beyond the limits and too far for one horizon
    problem = MpcProblem(q0=np.zeros(7), v0=np.zeros(7), q_ref=ref, q_guess=np.zeros((7, 7)))
    result = SolveMpc(problem, config, kin, context)
    assert result.success
    v = np.diff(result.q, axis=0) / config.dt
    a = np.diff(result.q, 2, axis=0) / config.dt**2
    assert np.all(np.abs(v) <= 0.5 + 1e-3) and np.all(np.abs(a) <= 4.0 + 1e-2)
    assert np.all(result.q <= 1.0 + 1e-4)
    # Timed twice: wall and the thread's CPU time, which cannot exceed the wall time by more
    # than the clocks' resolution.
    assert result.solve_ms > 0.0 and 0.0 < result.solve_cpu_ms <= result.solve_ms + 1.0
