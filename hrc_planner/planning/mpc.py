"""The receding-horizon step: a convexified trajectory QP solved each planner tick.

Decision variables are the arm configurations q_1..q_K at the knot times t_k = t_0 + k dt
(q_0 is the currently commanded state, so consecutive plans join without a jump). The QP

    min  sum_k |q_k - r_k|^2_W  +  w_a sum_k |q_{k+1} - 2 q_k + q_{k-1}|^2  +  rho sum slack
    s.t. joint position limits,  |q_k - q_{k-1}| <= v_max dt,  |q_{k+1} - 2q_k + q_{k-1}| <= a_max dt^2,
         d_i(qbar_k) + grad d_i(qbar_k) . (q_k - qbar_k) >= margin_i - slack_i   (every close pair i)

tracks a time-parameterised reference r(t) while keeping, at every knot time, the robot's
collision spheres at least `d_safe` from the operator capsules *predicted for that same time*,
and the robot's collision geometry `static_margin` from the shelf, bags, crate and itself
(SceneGraph closest points of a planning model). Distances are linearised about `qbar`, the
previous plan (warm start), and the program is solved by Clarabel (interior point; OSQP by
`MpcConfig.solver`) through MathematicalProgram.
The operator rows have slack (the QP finds the nearest safe command; a plan whose slack is not
~0 is reported as "separation_violated"); the static rows are hard (`static_hard`), so a plan
that cannot keep the static margin is an infeasible solve and the caller brakes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from hrc_planner.planning.robot_model import SphereCapsuleDistances, SphereKinematics


@dataclass
class MpcConfig:
    """Weights and limits of the receding-horizon QP (arm joints only)."""

    knots: int = 8
    dt: float = 0.1  # knot spacing [s]
    q_lower: np.ndarray = field(default_factory=lambda: np.full(7, -np.inf))
    q_upper: np.ndarray = field(default_factory=lambda: np.full(7, np.inf))
    v_max: np.ndarray = field(default_factory=lambda: np.full(7, 1.0))
    a_max: np.ndarray = field(default_factory=lambda: np.full(7, 5.0))
    w_track: float = 1.0
    w_terminal: float = 5.0
    w_accel: float = 0.05
    slack_weight: float = 1e3
    pairs_per_capsule: int = 6  # closest robot spheres constrained per capsule and knot
    d_safe: float = 0.12  # robot-operator [m]
    static_margin: float = 0.01  # robot-static scene [m]
    activation: float = 0.15  # operator pairs further than d_safe + activation are left out [m]
    static_activation: float = 0.05  # static pairs further than margin + this are left out [m]
    slack_tolerance: float = 2e-3  # [m]
    # The static-scene rows are hard (no slack): a plan that cannot keep the margin is no plan.
    # The operator rows keep their slack, so the QP finds the nearest safe command.
    static_hard: bool = True
    # "osqp" (ADMM: fast where it converges in few iterations) or "clarabel" (interior point:
    # a near-constant iteration count, also where the operator rows need slack).
    solver: str = "clarabel"

    def __post_init__(self):
        for name in ("q_lower", "q_upper", "v_max", "a_max"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        if self.knots < 2:
            raise ValueError("MpcConfig.knots must be >= 2")
        if self.dt <= 0:
            raise ValueError("MpcConfig.dt must be > 0")
        if np.any(self.v_max <= 0) or np.any(self.a_max <= 0):
            raise ValueError("MpcConfig.v_max and a_max must be > 0")
        if self.solver not in ("osqp", "clarabel"):
            raise ValueError(f"MpcConfig.solver must be 'osqp' or 'clarabel', got {self.solver!r}")


@dataclass
class OperatorPrediction:
    """Operator capsules at the knot times: a, b [K+1, C, 3], radius [C], or [K+1, C] where it
    changes with time (widened by the prediction's spread)."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray


@dataclass
class MpcProblem:
    q0: np.ndarray  # [n] commanded configuration at t_0
    v0: np.ndarray  # [n] commanded velocity at t_0
    q_ref: np.ndarray  # [K+1, n] reference at the knot times
    q_guess: np.ndarray  # [K+1, n] linearisation points (previous plan)
    operator: Optional[OperatorPrediction] = None
    # Optional static-scene linearisation: q [n] -> (d [m], grad [m, n]) of the pairs closer
    # than margin + static_activation.
    static: Optional[Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]] = None


@dataclass
class MpcResult:
    q: np.ndarray  # [K+1, n] planned knots (q[0] = q0)
    success: bool
    status: str
    solve_ms: float  # wall time [ms]
    min_operator_distance: float  # predicted, linearised at the solution's knots [m]
    max_slack: float
    max_static_slack: float = 0.0  # of the static-scene rows alone [m]
    solve_cpu_ms: float = 0.0  # the calling thread's CPU time [ms]: the solve's cost, whatever else runs


def _Stack(rows: list, n: int) -> np.ndarray:
    return np.vstack(rows) if rows else np.zeros((0, n))


def SolveMpc(
    problem: MpcProblem,
    config: MpcConfig,
    kinematics: Optional[SphereKinematics] = None,
    context=None,
) -> MpcResult:
    """One receding-horizon QP; never raises for an infeasible or failed solve.

    Args:
        problem: the current state, reference, warm start and obstacles.
        config: limits and weights.
        kinematics: robot sphere kinematics (needed when `problem.operator` is given).
        context: a plant context used as scratch to evaluate the kinematics at `q_guess`.
    """
    start, start_cpu = time.perf_counter(), time.thread_time()
    K, dt = config.knots, config.dt
    q0 = np.asarray(problem.q0, dtype=float)
    n = q0.shape[0]
    if problem.q_ref.shape != (K + 1, n) or problem.q_guess.shape != (K + 1, n):
        raise ValueError(f"q_ref and q_guess must be [{K + 1}, {n}]")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(problem.v0))):
        return MpcResult(np.repeat(q0[None], K + 1, 0), False, "nan_state", 0.0, np.nan, np.nan)

    # Linearised separation rows: A_k (q_k) >= lb_k - slack.
    rows_A, rows_lb, rows_k, rows_is_operator = [], [], [], []
    radius = None if problem.operator is None else np.asarray(problem.operator.radius, dtype=float)
    for k in range(1, K + 1):
        qbar = problem.q_guess[k]
        if problem.operator is not None and kinematics is not None:
            kinematics.SetArmPositions(context, qbar)
            p_WS, J = kinematics.Calc(context)
            d, nrm = SphereCapsuleDistances(
                p_WS, kinematics.spheres.radius,
                problem.operator.a[k], problem.operator.b[k], radius[k] if radius.ndim == 2 else radius,
            )  # fmt: skip
            # Per capsule, the few closest spheres within reach carry the constraint.
            order = np.argsort(d, axis=0)[: config.pairs_per_capsule]  # [P, C]
            active = [(s, c) for c in range(d.shape[1]) for s in order[:, c]
                      if d[s, c] < config.d_safe + config.activation]  # fmt: skip
            for s, c in active:
                g = nrm[s, c] @ J[s]  # [n]
                rows_A.append(g)
                rows_lb.append(config.d_safe - d[s, c] + g @ qbar)
                rows_k.append(k)
                rows_is_operator.append(True)
        if problem.static is not None:
            d, G = problem.static(qbar)
            for i in np.flatnonzero(d < config.static_margin + config.static_activation):
                # Keep the margin; a pair already inside it (tracking error, a grasp by a bag)
                # may not come closer, so the hard row stays feasible.
                margin = min(config.static_margin, float(d[i]) - 1e-4)
                rows_A.append(G[i])
                rows_lb.append(margin - d[i] + G[i] @ qbar)
                rows_k.append(k)
                rows_is_operator.append(False)

    prog = MathematicalProgram()
    q = prog.NewContinuousVariables(K, n, "q")  # q_1..q_K
    Q = [None] + [q[k] for k in range(K)]

    # Position limits.
    prog.AddBoundingBoxConstraint(
        np.tile(config.q_lower, K), np.tile(config.q_upper, K), q.reshape(-1)
    )
    # Velocity and acceleration limits as finite differences (q_{-1} from v0).
    eye = np.eye(n)
    vdt = config.v_max * dt
    adt2 = config.a_max * dt * dt
    q_prev = q0 - np.asarray(problem.v0) * dt
    for k in range(1, K + 1):
        if k == 1:
            prog.AddBoundingBoxConstraint(q0 - vdt, q0 + vdt, Q[1])
            prog.AddBoundingBoxConstraint(2 * q0 - q_prev - adt2, 2 * q0 - q_prev + adt2, Q[1])
        else:
            prog.AddLinearConstraint(np.hstack([eye, -eye]), -vdt, vdt, np.concatenate([Q[k], Q[k - 1]]))
            if k == 2:
                prog.AddLinearConstraint(
                    np.hstack([eye, -2 * eye]), -adt2 - q0, adt2 - q0, np.concatenate([Q[2], Q[1]])
                )
            else:
                prog.AddLinearConstraint(
                    np.hstack([eye, -2 * eye, eye]), -adt2, adt2, np.concatenate([Q[k], Q[k - 1], Q[k - 2]])
                )

    # Tracking and smoothness.
    for k in range(1, K + 1):
        w = config.w_terminal if k == K else config.w_track
        prog.AddQuadraticErrorCost(w * eye, problem.q_ref[k], Q[k])
    for k in range(1, K):
        # |q_{k+1} - 2 q_k + q_{k-1}|^2 with q_0 a constant.
        vars_ = np.concatenate([Q[k + 1], Q[k]] + ([Q[k - 1]] if k > 1 else []))
        A = np.hstack([eye, -2 * eye] + ([eye] if k > 1 else []))
        b = np.zeros(n) if k > 1 else q0
        prog.AddQuadraticCost(
            2 * config.w_accel * A.T @ A, 2 * config.w_accel * A.T @ b, vars_, is_convex=True
        )

    slack_vars = None
    if rows_A:
        A_all = np.vstack(rows_A)
        lb_all = np.asarray(rows_lb)
        ks = np.asarray(rows_k)
        slack_vars = prog.NewContinuousVariables(len(rows_A), "slack")
        hard = ~np.asarray(rows_is_operator, dtype=bool) if config.static_hard else np.zeros(len(rows_A), bool)
        prog.AddBoundingBoxConstraint(np.zeros(len(rows_A)), np.where(hard, 0.0, np.inf), slack_vars)
        prog.AddLinearCost(config.slack_weight * np.ones(len(rows_A)), 0.0, slack_vars)
        prog.AddQuadraticCost(
            config.slack_weight * np.eye(len(rows_A)), np.zeros(len(rows_A)), slack_vars, is_convex=True
        )
        for k in np.unique(ks):
            sel = np.flatnonzero(ks == k)
            A = np.hstack([A_all[sel], np.eye(len(sel))])
            prog.AddLinearConstraint(
                A, lb_all[sel], np.full(len(sel), np.inf), np.concatenate([Q[k], slack_vars[sel]])
            )

    prog.SetInitialGuess(q, np.clip(problem.q_guess[1:], config.q_lower, config.q_upper))
    options = SolverOptions()
    if config.solver == "clarabel":
        solver = ClarabelSolver()
        options.SetOption(solver.solver_id(), "tol_gap_abs", 1e-7)
        options.SetOption(solver.solver_id(), "tol_gap_rel", 1e-7)
        options.SetOption(solver.solver_id(), "tol_feas", 1e-7)
        options.SetOption(solver.solver_id(), "max_iter", 100)
    else:
        solver = OsqpSolver()
        options.SetOption(solver.solver_id(), "eps_abs", 1e-4)
        options.SetOption(solver.solver_id(), "eps_rel", 1e-4)
        options.SetOption(solver.solver_id(), "max_iter", 4000)
        options.SetOption(solver.solver_id(), "polishing", 1)
    result = solver.Solve(prog, None, options)
    solve_ms = 1e3 * (time.perf_counter() - start)
    cpu_ms = 1e3 * (time.thread_time() - start_cpu)
    if not result.is_success():
        return MpcResult(
            np.repeat(q0[None], K + 1, 0), False, f"solver_{result.get_solution_result().name}",
            solve_ms, np.nan, np.nan, solve_cpu_ms=cpu_ms,
        )  # fmt: skip
    q_sol = np.vstack([q0[None], result.GetSolution(q)])
    max_slack = float(result.GetSolution(slack_vars).max()) if slack_vars is not None else 0.0
    min_op = np.inf
    op = np.asarray(rows_is_operator, dtype=bool)
    if op.any():
        # Linearised operator distance at the solution: d(qbar) + g.(q - qbar) = margin + residual.
        residual = np.einsum("ij,ij->i", A_all[op], q_sol[ks[op]]) - lb_all[op]
        min_op = float(config.d_safe + residual.min())
    static_slack = 0.0
    if slack_vars is not None and (~op).any():
        static_slack = float(result.GetSolution(slack_vars)[~op].max())
    ok = max_slack <= config.slack_tolerance
    return MpcResult(q_sol, ok, "ok" if ok else "separation_violated", solve_ms, min_op, max_slack, static_slack,
                     solve_cpu_ms=cpu_ms)

