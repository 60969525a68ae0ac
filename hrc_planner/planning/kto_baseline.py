"""The from-scratch baseline: a full B-spline trajectory optimisation per replanning tick.

Drake's `KinematicTrajectoryOptimization` (a B-spline q(s), s in [0, 1], and a free duration
T) from the current configuration to a goal, at rest at both ends, minimising T and the path
length, under joint position and velocity limits, a minimum distance to the static scene
(SceneGraph, `MinimumDistanceLowerBoundConstraint`) and, at `num_samples` sampled path
parameters s_i, a minimum distance `d_safe` between the robot's collision spheres and the
operator's capsules predicted for the time t_0 + s_i T. It is solved with SNOPT from a
straight-line initial guess every time (no warm start), which is what the receding-horizon QP
(`planning/mpc.py`) is compared with in `bench/planner.py`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.inverse_kinematics import MinimumDistanceLowerBoundConstraint
from pydrake.planning import KinematicTrajectoryOptimization
from pydrake.solvers import SnoptSolver, SolverOptions

from hrc_planner.planning.robot_model import SphereCapsuleDistances


@dataclass
class KtoBaselineConfig:
    """Settings of the baseline optimisation.

    Attributes:
        num_control_points: B-spline control points (order 4).
        num_samples: interior path parameters with distance constraints.
        d_safe: robot-operator clearance at the sampled times [m].
        static_margin: robot-scene clearance [m].
        velocity_scale: fraction of the joint velocity limits.
        max_duration: upper bound on T [s].
        major_iterations: SNOPT major iteration limit.
    """

    num_control_points: int = 10
    num_samples: int = 10
    d_safe: float = 0.12
    static_margin: float = 0.005
    velocity_scale: float = 0.6
    max_duration: float = 6.0
    major_iterations: int = 300

    def __post_init__(self):
        if self.num_control_points < 5:
            raise ValueError("KtoBaselineConfig.num_control_points must be >= 5")
        if self.num_samples < 1:
            raise ValueError("KtoBaselineConfig.num_samples must be >= 1")
        if not (0 < self.velocity_scale <= 1):
            raise ValueError("KtoBaselineConfig.velocity_scale must be in (0, 1]")


@dataclass
class KtoBaselineResult:
    """success; q [M, n] arm path samples at `times` [M] (relative, s); solve wall time [ms]."""

    success: bool
    status: str
    times: np.ndarray
    q: np.ndarray
    solve_ms: float


def SolveKtoBaseline(model, q_start, q_goal, times, a, b, radius, config: KtoBaselineConfig) -> KtoBaselineResult:
    """One from-scratch trajectory optimisation; never raises for a failed solve.

    Args:
        model: the `PlanningModel` (robot + static scene).
        q_start, q_goal: [n] arm configurations [rad].
        times: [H] absolute times of the operator prediction [s]; times[0] is now.
        a, b: [H, C, 3] predicted capsule axis end points [m]; radius: [C] [m].
        config: the optimisation's settings.
    """
    start = time.perf_counter()
    plant, ctx = model.plant, model.plant_context
    idx = model.q_indices
    nq, n = plant.num_positions(), len(idx)
    q_full = plant.GetPositions(ctx).copy()
    q0, q1 = q_full.copy(), q_full.copy()
    q0[idx], q1[idx] = q_start, q_goal
    kto = KinematicTrajectoryOptimization(nq, config.num_control_points, spline_order=4)
    prog = kto.get_mutable_prog()
    kto.AddDurationCost(1.0)
    kto.AddPathLengthCost(1.0)
    lower, upper = plant.GetPositionLowerLimits().copy(), plant.GetPositionUpperLimits().copy()
    others = np.setdiff1d(np.arange(nq), idx)
    lower[others] = upper[others] = q_full[others]  # the fingers stay where they are
    kto.AddPositionBounds(lower, upper)
    vmax = np.full(nq, 1e-6)
    vmax[idx] = model.v_max * config.velocity_scale
    kto.AddVelocityBounds(-vmax, vmax)
    kto.AddDurationConstraint(0.2, config.max_duration)
    kto.AddPathPositionConstraint(q0, q0, 0.0)
    kto.AddPathPositionConstraint(q1, q1, 1.0)
    kto.AddPathVelocityConstraint(np.zeros(nq), np.zeros(nq), 0.0)
    kto.AddPathVelocityConstraint(np.zeros(nq), np.zeros(nq), 1.0)
    samples = np.linspace(0.0, 1.0, config.num_samples + 2)[1:-1]
    static = MinimumDistanceLowerBoundConstraint(plant, config.static_margin, ctx, None, 0.05)
    for s in samples:
        kto.AddPathPositionConstraint(static, s)

    # Operator distances at t_0 + s T: one scalar (the smallest sphere-capsule distance) per s.
    basis = kto.basis()
    cps = kto.control_points()  # [nq, N] decision variables
    N = cps.shape[1]
    t_pred = np.asarray(times, dtype=float) - float(times[0])
    a, b = np.asarray(a, float), np.asarray(b, float)
    radius = np.asarray(radius, float)
    kin = model.kinematics

    def capsules_at(t):
        k = np.interp(t, t_pred, np.arange(len(t_pred)))
        i = int(min(np.floor(k), len(t_pred) - 2)) if len(t_pred) > 1 else 0
        w = k - i
        j = min(i + 1, len(t_pred) - 1)
        return (1 - w) * a[i] + w * a[j], (1 - w) * b[i] + w * b[j]

    for s in samples:
        B = np.array([basis.EvaluateBasisFunctionI(j, s) for j in range(N)])  # [N]

        def value_and_gradient(x, s=s, B=B):
            P = x[:-1].reshape(n, N)
            T = x[-1]
            q = P @ B
            kin.SetArmPositions(ctx, q)
            p_WS, J = kin.Calc(ctx)
            ca, cb = capsules_at(s * T)
            d, nrm = SphereCapsuleDistances(p_WS, kin.spheres.radius, ca, cb, radius)
            si, ci = np.unravel_index(np.argmin(d), d.shape)
            dq = nrm[si, ci] @ J[si]  # [n]
            # d/dT by a finite difference of the capsule motion.
            h = 1e-3
            ca2, cb2 = capsules_at(s * (T + h))
            d2, _ = SphereCapsuleDistances(p_WS[si : si + 1], kin.spheres.radius[si : si + 1], ca2, cb2, radius)
            dT = (d2.min() - d[si, ci]) / h
            grad = np.concatenate([np.outer(dq, B).reshape(-1), [dT]])
            return np.array([d[si, ci]]), grad[None, :]

        def constraint(x, f=value_and_gradient):
            if x.dtype == object:
                xv = ExtractValue(x).reshape(-1)
                val, grad = f(xv)
                return InitializeAutoDiff(val, grad @ ExtractGradient(x)).reshape(-1)
            return f(np.asarray(x, dtype=float))[0]

        vars_ = np.concatenate([cps[idx, :].reshape(-1), [kto.duration()]])
        prog.AddConstraint(constraint, [config.d_safe], [np.inf], vars_)

    # Straight-line initial guess (from scratch), duration from the largest joint move.
    T0 = float(np.clip(2.0 * np.max(np.abs(q_goal - q_start) / vmax[idx]), 0.5, config.max_duration))
    guess = np.linspace(q0, q1, N).T
    prog.SetInitialGuess(cps, guess)
    prog.SetInitialGuess(kto.duration(), T0)
    solver = SnoptSolver()
    options = SolverOptions()
    options.SetOption(solver.solver_id(), "Major iterations limit", config.major_iterations)
    result = solver.Solve(prog, None, options)
    solve_ms = 1e3 * (time.perf_counter() - start)
    traj = kto.ReconstructTrajectory(result)
    ts = np.linspace(traj.start_time(), traj.end_time(), 30)
    q = np.array([traj.value(t)[idx, 0] for t in ts])
    return KtoBaselineResult(bool(result.is_success()), result.get_solution_result().name, ts, q, solve_ms)
