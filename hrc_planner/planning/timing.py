"""Time-optimal parameterisation of a joint-space path with TOPP-RA.

A geometric path q(s) is fitted through joint waypoints (a natural C2 cubic spline over the
cumulative joint-space chord length s), then the fastest
traversal s(t) under joint velocity and acceleration limits (and optionally a Cartesian speed
cap on one frame) is found by reachability analysis (Pham & Pham, IEEE T-RO 2018).

Two interchangeable backends solve the same problem on the same path and grid:

- ``"drake"``: ``pydrake.multibody.optimization.Toppra``; the Cartesian cap is Drake's exact
  ``AddFrameTranslationalSpeedLimit``.
- ``"toppra"``: the ``toppra`` package (seidel LP solver). Its Cartesian cap is encoded exactly at
  every grid point by a varying per-joint velocity bound (``JointVelocityConstraintVarying``):
  with J_v the frame's translational Jacobian and q' = dq/ds, the bound
  ``min(v_i, cap |q'_i| / |J_v q'|)`` on joint i limits s_dot to ``cap / |J_v q'|``.

Both return a ``TimedTrajectory`` that wraps a Drake ``PathParameterizedTrajectory`` q(s(t)) on
t in [0, duration] s, ready for a trajectory output port.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads the field types.

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.interpolate import CubicSpline
from pydrake.multibody.optimization import CalcGridPointsOptions, Toppra
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, RevoluteJoint, SpatialInertia
from pydrake.trajectories import (
    PathParameterizedTrajectory,
    PiecewisePolynomial,
    Trajectory,
)

# Franka Panda arm, datasheet values (joints 1..7).
PANDA_VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s
PANDA_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)  # rad/s^2

_BACKENDS = ("drake", "toppra")


@dataclass
class TimingConfig:
    """Limits and discretisation of the time parameterisation.

    Attributes:
        velocity_limits: [n] symmetric joint speed limits, rad/s (or m/s for prismatic joints).
            Default: the Panda arm.
        acceleration_limits: [n] symmetric joint acceleration limits, rad/s^2 (or m/s^2).
        velocity_scale: factor in (0, 1] applied to every velocity limit.
        acceleration_scale: factor in (0, 1] applied to every acceleration limit.
        grid_points: minimum number of TOPP-RA grid points along the path (>= 2); more points
            are added where the path curves (Drake's ``CalcGridPoints``).
        max_grid_error: the grid's allowed interpolation error max|q''| ds^2 / 2, rad.
        max_segment_length: the largest grid spacing along the path parameter, rad.
        cartesian_speed_limit: optional cap on the translational speed of ``cartesian_frame``
            in world, m/s (requires a plant). None: no cap.
        cartesian_acceleration_limit: optional cap on each component of the translational
            acceleration of ``cartesian_frame`` in world, m/s^2 (requires a plant and the drake
            backend; enforced at the grid points). None: no cap.
        cartesian_frame: name of the capped frame in the plant (e.g. the tool frame).
        backend: "drake" (pydrake Toppra) or "toppra" (the toppra package).
        check_samples: samples per grid segment at which the joint limits are verified after
            the solve (TOPP-RA enforces them at grid points only), >= 1.
        max_refinements: re-solves with the grid split (into 4) at segments that violate a
            joint limit by more than ``refine_tolerance``; 0: none.
        refine_tolerance: relative violation that triggers a refinement (e.g. 0.01 = 1 %).
            Whatever violation remains after the refinements is removed by slowing the whole
            trajectory uniformly (s_dot / k), so the joint limits hold on the check samples
            (and the Cartesian cap on 3 samples per segment).
    """

    velocity_limits: list[float] = field(default_factory=lambda: list(PANDA_VELOCITY_LIMITS))
    acceleration_limits: list[float] = field(
        default_factory=lambda: list(PANDA_ACCELERATION_LIMITS)
    )
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    grid_points: int = 100
    max_grid_error: float = 1e-3
    max_segment_length: float = 0.1
    cartesian_speed_limit: Optional[float] = None
    cartesian_acceleration_limit: Optional[float] = None
    cartesian_frame: str = "panda_hand"
    backend: str = "drake"
    check_samples: int = 8
    max_refinements: int = 1
    refine_tolerance: float = 0.01

    def __post_init__(self):
        for name in ("velocity_limits", "acceleration_limits"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim != 1 or v.size == 0:
                raise ValueError(f"TimingConfig.{name} must be a non-empty [n] list, got {v.shape}")
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"TimingConfig.{name} must be finite and > 0, got {v.tolist()}")
            setattr(self, name, [float(x) for x in v])
        if len(self.velocity_limits) != len(self.acceleration_limits):
            raise ValueError(
                "TimingConfig.acceleration_limits must have as many entries as velocity_limits "
                f"({len(self.acceleration_limits)} != {len(self.velocity_limits)})"
            )
        for name in ("velocity_scale", "acceleration_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 < v <= 1.0):
                raise ValueError(f"TimingConfig.{name} must be in (0, 1], got {v}")
        if int(self.grid_points) != self.grid_points or self.grid_points < 2:
            raise ValueError(f"TimingConfig.grid_points must be an integer >= 2, got {self.grid_points}")
        for name in ("max_grid_error", "max_segment_length"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TimingConfig.{name} must be finite and > 0, got {v}")
        for name in ("cartesian_speed_limit", "cartesian_acceleration_limit"):
            c = getattr(self, name)
            if c is not None and not (math.isfinite(c) and c > 0):
                raise ValueError(f"TimingConfig.{name} must be > 0 or None, got {c}")
        for name, low in (("check_samples", 1), ("max_refinements", 0)):
            v = getattr(self, name)
            if int(v) != v or v < low:
                raise ValueError(f"TimingConfig.{name} must be an integer >= {low}, got {v}")
        if not (math.isfinite(self.refine_tolerance) and self.refine_tolerance >= 0):
            raise ValueError(f"TimingConfig.refine_tolerance must be >= 0, got {self.refine_tolerance}")
        if self.backend not in _BACKENDS:
            raise ValueError(f"TimingConfig.backend must be one of {_BACKENDS}, got {self.backend!r}")

    @property
    def num_joints(self) -> int:
        return len(self.velocity_limits)

    def scaled_velocity_limits(self) -> np.ndarray:
        """[n] velocity limits after ``velocity_scale``."""
        return self.velocity_scale * np.asarray(self.velocity_limits)

    def scaled_acceleration_limits(self) -> np.ndarray:
        """[n] acceleration limits after ``acceleration_scale``."""
        return self.acceleration_scale * np.asarray(self.acceleration_limits)


def MakeTimingConfig(
    plant: MultibodyPlant, *, missing_acceleration_limit: float = 1.0, **kwargs
) -> TimingConfig:
    """A TimingConfig with the joint limits of a robot plant.

    Velocity limits are the plant's (URDF ``velocity``); acceleration limits are the plant's
    (URDF ``drake:acceleration``) where finite, else ``missing_acceleration_limit``.

    Args:
        plant: a finalised robot plant (no floating bodies); n = plant.num_velocities().
        missing_acceleration_limit: used for joints without a finite acceleration limit,
            rad/s^2 or m/s^2.
        **kwargs: the other TimingConfig fields.

    Raises:
        ValueError: a joint without a finite velocity limit, or a bad field.
    """
    v = np.minimum(-plant.GetVelocityLowerLimits(), plant.GetVelocityUpperLimits())
    a = np.minimum(-plant.GetAccelerationLowerLimits(), plant.GetAccelerationUpperLimits())
    if not np.all(np.isfinite(v)):
        raise ValueError("MakeTimingConfig: the plant has joints without a finite velocity limit")
    a = np.where(np.isfinite(a), a, missing_acceleration_limit)
    return TimingConfig(velocity_limits=v.tolist(), acceleration_limits=a.tolist(), **kwargs)


@dataclass(frozen=True)
class TimedTrajectory:
    """A time-parameterised joint trajectory q(t), t in [0, duration] seconds.

    Outside [0, duration] the trajectory holds its end points at rest (value clamped, velocity
    and acceleration zero).

    Attributes:
        trajectory: the Drake trajectory q(t) [n x 1] (a ``PathParameterizedTrajectory``, or a
            constant ``PiecewisePolynomial``, defined for all t, for a hold), for output ports.
        duration: traversal time, s (0 for a hold).
        path: the geometric path q(s) [n x 1], s in [0, path_length]; None for a hold.
        time_scaling: s(t) [1 x 1] (piecewise quadratic); None for a hold.
        backend: which solver produced it ("drake", "toppra", or "hold").
        solve_time_s: wall time of fitting plus solving, s.
        time_stretch: the uniform slow-down k >= 1 applied after the solve to remove the
            remaining between-grid-point limit violation (1: none).
        refinements: how many refined re-solves were made.
    """

    trajectory: Trajectory
    duration: float
    path: Optional[Trajectory]
    time_scaling: Optional[Trajectory]
    backend: str
    solve_time_s: float = 0.0
    time_stretch: float = 1.0
    refinements: int = 0

    @property
    def num_joints(self) -> int:
        return self.trajectory.rows()

    def _s(self, times: np.ndarray):
        """Path position, velocity and acceleration [T] at times [T] (clamped to the span)."""
        t = np.clip(times, 0.0, self.duration)
        inside = (times >= 0.0) & (times <= self.duration)
        s = self.time_scaling.vector_values(t)[0]
        sd = np.where(inside, self._sd.vector_values(t)[0], 0.0)
        sdd = np.where(inside, self._sdd.vector_values(t)[0], 0.0)
        return s, sd, sdd

    def value(self, t: float) -> np.ndarray:
        """Joint positions [n] at time t (s)."""
        return self.sample_positions(np.array([float(t)]))[0]

    def velocity(self, t: float) -> np.ndarray:
        """Joint velocities [n] at time t (s)."""
        return self.sample(np.array([float(t)]))[1][0]

    def acceleration(self, t: float) -> np.ndarray:
        """Joint accelerations [n] at time t (s)."""
        return self.sample_acceleration(np.array([float(t)]))[0]

    def sample_positions(self, times) -> np.ndarray:
        """Joint positions [T, n] at times [T] (s)."""
        times = _Times(times)
        if self.path is None:
            return np.tile(self.trajectory.value(0.0)[:, 0], (times.size, 1))
        s, _, _ = self._s(times)
        return self.path.vector_values(s).T

    def sample(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities at times [T] (s).

        Returns:
            q [T, n] and qd [T, n] (rad, rad/s).
        """
        times = _Times(times)
        if self.path is None:
            q = self.sample_positions(times)
            return q, np.zeros_like(q)
        s, sd, _ = self._s(times)
        q = self.path.vector_values(s).T
        qs = self._path_d1.vector_values(s).T
        return q, qs * sd[:, None]

    def sample_acceleration(self, times) -> np.ndarray:
        """Joint accelerations [T, n] at times [T] (s): q'' = q_s s_ddot + q_ss s_dot^2."""
        times = _Times(times)
        if self.path is None:
            return np.zeros((times.size, self.num_joints))
        s, sd, sdd = self._s(times)
        qs = self._path_d1.vector_values(s).T
        qss = self._path_d2.vector_values(s).T
        return qs * sdd[:, None] + qss * (sd**2)[:, None]

    @functools.cached_property
    def _sd(self) -> Trajectory:
        return self.time_scaling.MakeDerivative(1)

    @functools.cached_property
    def _sdd(self) -> Trajectory:
        return self.time_scaling.MakeDerivative(2)

    @functools.cached_property
    def _path_d1(self) -> Trajectory:
        return self.path.MakeDerivative(1)

    @functools.cached_property
    def _path_d2(self) -> Trajectory:
        return self.path.MakeDerivative(2)


def _Times(times) -> np.ndarray:
    t = np.atleast_1d(np.asarray(times, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError(f"sample times must be a finite [T] array, got {t!r}")
    return t


def _HoldTrajectory(q: np.ndarray, solve_time_s: float) -> TimedTrajectory:
    const = PiecewisePolynomial(q.reshape(-1, 1))
    return TimedTrajectory(const, 0.0, None, None, "hold", solve_time_s)


@functools.lru_cache(maxsize=16)
def _MakeJointOnlyPlant(n: int) -> MultibodyPlant:
    """A plant of n independent revolute joints, so Drake's Toppra can enforce joint limits
    without a robot model (joint velocity/acceleration limits do not depend on the model)."""
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia.SolidSphereWithMass(1.0, 0.1)
    for i in range(n):
        body = plant.AddRigidBody(f"body{i}", inertia)
        plant.AddJoint(RevoluteJoint(f"joint{i}", plant.world_frame(), body.body_frame(), [0, 0, 1]))
    plant.Finalize()
    return plant


def _KeptWaypoints(waypoints: np.ndarray) -> np.ndarray:
    """Mask [K] of the waypoints a path keeps: consecutive repeats merged into the first."""
    d = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    scale = max(1.0, float(np.max(np.abs(waypoints))))
    return np.concatenate([[True], d > 1e-9 * scale])


def FitJointPath(waypoints: np.ndarray) -> tuple[Optional[PiecewisePolynomial], np.ndarray]:
    """Fits the geometric path through joint waypoints.

    Consecutive repeated waypoints are merged. The path parameter s is the cumulative
    joint-space chord length (rad), so s in [0, L]; the path is the natural C2 cubic spline
    (d2q/ds2 = 0 at both ends; two waypoints give the straight segment). The robot starts and
    ends at rest through the path velocity s_dot = 0 at both ends, not through dq/ds = 0, which
    would make the TOPP-RA discretisation slow near the ends.

    Args:
        waypoints: [K, n] joint positions, finite.

    Returns:
        (path q(s) [n x 1] or None when all waypoints coincide, knots s_k [K'] of the kept
        waypoints).
    """
    wp = waypoints[_KeptWaypoints(waypoints)]
    if wp.shape[0] < 2:
        return None, np.zeros(1)
    knots = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    spline = CubicSpline(knots, wp, bc_type="natural")
    path = PiecewisePolynomial.CubicHermite(knots, wp.T, spline(knots, 1).T)
    return path, knots


def SampleJointPath(waypoints: np.ndarray, step: float) -> np.ndarray:
    """Configurations [M, n] along the path `FitJointPath` fits through the waypoints, at most
    `step` apart in its parameter (joint-space chord length), both ends included; the first
    waypoint alone when all coincide."""
    waypoints = np.atleast_2d(np.asarray(waypoints, dtype=float))
    path, knots = FitJointPath(waypoints)
    if path is None:
        return waypoints[:1]
    s = np.linspace(0.0, knots[-1], max(2, int(np.ceil(knots[-1] / step)) + 1))
    return np.asarray(path.vector_values(s)).T


def _GridPoints(path: PiecewisePolynomial, config: TimingConfig) -> np.ndarray:
    options = CalcGridPointsOptions(
        max_err=config.max_grid_error,
        max_iter=20,
        max_seg_length=config.max_segment_length,
        min_points=int(config.grid_points),
    )
    return np.asarray(Toppra.CalcGridPoints(path, options)).ravel()


def _ScalingFromGrid(ss: np.ndarray, sd: np.ndarray) -> PiecewisePolynomial:
    """s(t) from path velocities sd [N+1] at grid points ss [N+1], with constant path
    acceleration on each segment (the TOPP-RA discretisation): dt = 2 ds / (sd_i + sd_i+1);
    a cubic Hermite through (t_i, s_i, sd_i) reproduces that quadratic exactly."""
    denom = sd[:-1] + sd[1:]
    if np.any(denom <= 0) or not np.all(np.isfinite(sd)):
        raise RuntimeError("TOPP-RA returned a zero path velocity inside the path")
    t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(ss) / denom)])
    return PiecewisePolynomial.CubicHermite(t, ss.reshape(1, -1), sd.reshape(1, -1))


_UNBOUNDED = 1e6  # an angular acceleration no path reaches [rad/s^2]


def _SolveDrake(path, grid, config, vmax, amax, plant, frame) -> np.ndarray:
    """Path velocities s_dot [N+1] at the grid points, by Drake's Toppra."""
    toppra = Toppra(path, plant, grid)
    toppra.AddJointVelocityLimit(-vmax, vmax)
    toppra.AddJointAccelerationLimit(-amax, amax)
    if config.cartesian_speed_limit is not None:
        toppra.AddFrameTranslationalSpeedLimit(frame, config.cartesian_speed_limit)
    if config.cartesian_acceleration_limit is not None:
        a = float(config.cartesian_acceleration_limit)
        bound = np.array([_UNBOUNDED] * 3 + [a] * 3)
        toppra.AddFrameAccelerationLimit(frame, -bound, bound)
    s_t = toppra.SolvePathParameterization()
    if s_t is None:
        raise RuntimeError("Drake Toppra found no feasible path parameterisation")
    # Drake's s(t) is piecewise quadratic with a break at every grid point.
    times = np.asarray(s_t.get_segment_times())
    sd = s_t.MakeDerivative(1).vector_values(times)[0]
    return np.maximum(sd, 0.0)


def _SolveToppraPackage(knots, waypoints, grid, config, vmax, amax, plant, context, frame, scales=None):
    """Path velocities s_dot [N+1] at the grid points, by the toppra package. `scales` [K-1]
    (per kept-waypoint segment) multiply the velocity limits there; at a knot the smaller of
    its two segments' holds."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta_path = ta.SplineInterpolator(knots, waypoints, bc_type="natural")
    constraints = [
        constraint.JointVelocityConstraint(vmax),
        constraint.JointAccelerationConstraint(
            amax, discretization_scheme=constraint.DiscretizationType.Interpolation
        ),
    ]
    varying = scales is not None and bool(np.any(np.asarray(scales) < 1.0))
    if frame is not None or varying:
        cap = config.cartesian_speed_limit
        world = None if plant is None else plant.world_frame()

        def vlim_func(s):
            bound = vmax.copy()
            if varying:
                tol = 1e-9 * max(1.0, float(knots[-1]))
                lo = int(np.clip(np.searchsorted(knots, s - tol, side="right") - 1, 0, len(scales) - 1))
                hi = int(np.clip(np.searchsorted(knots, s + tol, side="right") - 1, 0, len(scales) - 1))
                bound = bound * float(min(scales[lo], scales[hi]))
            if frame is not None:
                plant.SetPositions(context, ta_path(s))
                qs = ta_path(s, 1)
                J = plant.CalcJacobianTranslationalVelocity(
                    context, JacobianWrtVariable.kQDot, frame, np.zeros(3), world, world
                )
                speed = float(np.linalg.norm(J @ qs))  # frame speed per unit s_dot, m
                active = np.abs(qs) > 1e-9 * max(1e-12, float(np.max(np.abs(qs))))
                if speed > 0:
                    bound[active] = np.minimum(bound[active], cap * np.abs(qs[active]) / speed)
            return np.column_stack([-bound, bound])

        constraints.append(constraint.JointVelocityConstraintVarying(vlim_func))
    instance = algo.TOPPRA(constraints, ta_path, gridpoints=grid, solver_wrapper="seidel")
    _, sd, _ = instance.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise RuntimeError("toppra found no feasible path parameterisation")
    return np.maximum(np.asarray(sd, dtype=float), 0.0)


def _SegmentStretch(path_d1, path_d2, ss, sd, vmax, amax, m) -> np.ndarray:
    """Per grid segment [N], the slow-down k = max(|qd|/v, sqrt(|qdd|/a)) over m + 1 samples
    evenly spaced in time, ends included (constant path acceleration u_i on segment i)."""
    ds = np.diff(ss)
    u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)  # [N]
    dt = 2.0 * ds / (sd[:-1] + sd[1:])
    frac = np.arange(m + 1) / m  # [m+1], both ends and m-1 interior times of a segment
    tau = dt[:, None] * frac[None, :]  # [N, m+1]
    s = np.minimum(ss[:-1, None] + sd[:-1, None] * tau + 0.5 * u[:, None] * tau**2, ss[-1])
    sdot = sd[:-1, None] + u[:, None] * tau
    s_flat = s.ravel()
    qs = path_d1.vector_values(s_flat).T  # [N (m+1), n]
    qss = path_d2.vector_values(s_flat).T
    sdot_f = sdot.ravel()[:, None]
    qd = np.abs(qs * sdot_f) / vmax
    qdd = np.abs(qs * np.repeat(u, m + 1)[:, None] + qss * sdot_f**2) / amax
    ratio = np.maximum(qd.max(axis=1), np.sqrt(qdd.max(axis=1)))
    return ratio.reshape(-1, m + 1).max(axis=1)


def _SegmentFrameStretch(path, path_d1, ss, sd, plant, context, frame, cap, m) -> np.ndarray:
    """Per grid segment [N], the slow-down k = |v_frame| / cap over m + 1 samples evenly
    spaced in time (frame speed |J_v(q) q_s| s_dot, linear in s_dot)."""
    ds = np.diff(ss)
    u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)
    dt = 2.0 * ds / (sd[:-1] + sd[1:])
    tau = dt[:, None] * (np.arange(m + 1) / m)[None, :]
    s = np.minimum(ss[:-1, None] + sd[:-1, None] * tau + 0.5 * u[:, None] * tau**2, ss[-1]).ravel()
    sdot = (sd[:-1, None] + u[:, None] * tau).ravel()
    q = path.vector_values(s).T
    qs = path_d1.vector_values(s).T
    world = plant.world_frame()
    speed = np.empty(s.size)
    for i in range(s.size):
        plant.SetPositions(context, q[i])
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kQDot, frame, np.zeros(3), world, world
        )
        speed[i] = np.linalg.norm(J @ qs[i]) * sdot[i]
    return (speed / cap).reshape(-1, m + 1).max(axis=1)


def _RefineGrid(ss: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Splits the flagged segments of grid ss [N+1] into four."""
    extra = [ss[:-1][bad] + f * np.diff(ss)[bad] for f in (0.25, 0.5, 0.75)]
    return np.sort(np.concatenate([ss, *extra]))


def TimeParameterizePath(
    waypoints,
    config: TimingConfig,
    *,
    plant: Optional[MultibodyPlant] = None,
    plant_context=None,
    segment_scales=None,
) -> TimedTrajectory:
    """Fits a smooth path through joint waypoints and times it time-optimally.

    Args:
        waypoints: [K, n] joint positions (rad), K >= 1, n == config.num_joints.
        config: limits, grid and backend.
        plant: the robot's MultibodyPlant, with exactly n positions in waypoint order and no
            floating bodies; required only for ``config.cartesian_speed_limit`` and
            ``config.cartesian_acceleration_limit``.
        plant_context: a context of ``plant`` that positions are written into to evaluate
            the Cartesian cap (a fresh default context when None; Drake's Toppra keeps its
            own for the solve).
        segment_scales: optional [K-1] factors in (0, 1] on the velocity limits between
            waypoints k and k+1 (fast in free space, slow for the last centimetres at a stipe).
            The toppra backend enforces them along the path (at a waypoint the smaller of its
            two segments' holds); Drake's Toppra has no varying joint limit, so that backend
            uses the smallest factor on the whole path. The verification after the solve uses
            the unscaled limits: the factors are a choice, not the arm's limits.

    Returns:
        The TimedTrajectory. A single waypoint, or waypoints that all coincide, give a
        zero-length hold (duration 0) at that configuration.

    Raises:
        ValueError: wrong shapes, non-finite waypoints, a Cartesian cap without a plant, a
            plant with a different number of positions, or an unknown frame.
        RuntimeError: the solver found no feasible parameterisation.
    """
    t_start = time.perf_counter()
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim == 1:
        wp = wp.reshape(1, -1)
    n = config.num_joints
    if wp.ndim != 2 or wp.shape[0] < 1 or wp.shape[1] != n:
        raise ValueError(f"waypoints must be [K >= 1, n={n}], got {np.shape(waypoints)}")
    if not np.all(np.isfinite(wp)):
        raise ValueError("waypoints contain NaN or inf")
    scales = None
    if segment_scales is not None:
        scales = np.asarray(segment_scales, dtype=float).ravel()
        if scales.size != max(wp.shape[0] - 1, 0) or not np.all((scales > 0) & (scales <= 1)):
            raise ValueError(f"segment_scales must be [K-1={wp.shape[0] - 1}] in (0, 1], got {np.asarray(segment_scales).tolist()}")

    frame = None
    capped = [name for name in ("cartesian_speed_limit", "cartesian_acceleration_limit")
              if getattr(config, name) is not None]  # fmt: skip
    if config.cartesian_acceleration_limit is not None and config.backend != "drake":
        raise ValueError("TimingConfig.cartesian_acceleration_limit needs the drake backend")
    if capped:
        if plant is None:
            raise ValueError(f"TimingConfig.{capped[0]} needs a plant")
        if not plant.HasFrameNamed(config.cartesian_frame):
            raise ValueError(f"TimingConfig.cartesian_frame {config.cartesian_frame!r} is not in the plant")
        frame = plant.GetFrameByName(config.cartesian_frame)
    if plant is not None and plant.num_positions() != n:
        raise ValueError(
            f"plant has {plant.num_positions()} positions but the waypoints have n={n}"
        )

    path, knots = FitJointPath(wp)
    if path is None:
        return _HoldTrajectory(wp[0], time.perf_counter() - t_start)

    grid = _GridPoints(path, config)
    vmax = config.scaled_velocity_limits()
    knot_scales = None
    if scales is not None and scales.size:
        # Per kept segment: the smallest factor of the given segments it merges.
        idx = np.flatnonzero(_KeptWaypoints(wp))
        knot_scales = np.array([scales[a:b].min() for a, b in zip(idx[:-1], idx[1:])])
        # Its boundaries in the grid, so the change of limit falls on a grid point.
        grid = np.union1d(grid, knots)
    amax = config.scaled_acceleration_limits()
    path_d1, path_d2 = path.MakeDerivative(1), path.MakeDerivative(2)
    check_context, speed_frame = None, frame if config.cartesian_speed_limit is not None else None
    if frame is not None:
        check_context = plant_context if plant_context is not None else plant.CreateDefaultContext()
    if config.backend == "drake":
        toppra_plant = plant if plant is not None else _MakeJointOnlyPlant(n)
        v_drake = vmax if knot_scales is None else vmax * float(knot_scales.min())
    else:
        wp_kept = np.asarray(path.vector_values(knots)).T

    refinements = 0
    while True:
        if config.backend == "drake":
            sd = _SolveDrake(path, grid, config, v_drake, amax, toppra_plant, frame)
        else:
            sd = _SolveToppraPackage(
                knots, wp_kept, grid, config, vmax, amax, plant, check_context, speed_frame, knot_scales
            )
        if np.any(sd[:-1] + sd[1:] <= 0):
            raise RuntimeError("TOPP-RA returned a zero path velocity inside the path")
        stretch = _SegmentStretch(path_d1, path_d2, grid, sd, vmax, amax, int(config.check_samples))
        if speed_frame is not None:  # the frame speed is first order in s_dot: 2 samples per segment
            cap = config.cartesian_speed_limit
            stretch = np.maximum(
                stretch,
                _SegmentFrameStretch(path, path_d1, grid, sd, plant, check_context, frame, cap, 2),
            )
        bad = stretch > 1.0 + config.refine_tolerance
        if refinements >= config.max_refinements or not np.any(bad):
            break
        grid = _RefineGrid(grid, bad)
        refinements += 1
    k = max(1.0, float(stretch.max()))
    s_t = _ScalingFromGrid(grid, sd / k)
    traj = PathParameterizedTrajectory(path, s_t)
    duration = float(s_t.end_time() - s_t.start_time())
    return TimedTrajectory(
        traj, duration, path, s_t, config.backend, time.perf_counter() - t_start, k, refinements
    )


def StretchTime(timed: TimedTrajectory, k: float) -> TimedTrajectory:
    """`timed` traversed `k` >= 1 times slower along the same path: velocities / k,
    accelerations / k^2 (a hold, or k = 1, is returned as it is)."""
    if not (math.isfinite(k) and k >= 1.0):
        raise ValueError(f"StretchTime: k must be finite and >= 1, got {k}")
    if timed.path is None or k == 1.0:
        return timed
    s_t = timed.time_scaling.Clone()
    s_t.ScaleTime(float(k))
    return TimedTrajectory(
        PathParameterizedTrajectory(timed.path, s_t), timed.duration * k, timed.path, s_t, timed.backend,
        timed.solve_time_s, timed.time_stretch * k, timed.refinements,
    )  # fmt: skip


@dataclass(frozen=True)
class JoinedReference:
    """The rest of one reference from `offset` on, then the next, which starts where the first
    ends, at rest: t in [0, duration] seconds, the split at `first.duration - offset`.

    A phase whose reference ends before the next tick hands over to the next phase on this
    tick rather than on the next one; the arm runs the first to its end and goes straight on.
    Outside [0, duration] it holds its end points at rest, as a `TimedTrajectory` does.
    """

    first: TimedTrajectory
    offset: float
    second: TimedTrajectory

    def __post_init__(self):
        if not (math.isfinite(self.offset) and 0.0 <= self.offset <= self.first.duration + 1e-9):
            raise ValueError(f"JoinedReference: offset {self.offset} outside [0, {self.first.duration}]")
        gap = np.linalg.norm(self.first.value(self.first.duration) - self.second.value(0.0))
        if gap > 1e-6:
            raise ValueError(f"JoinedReference: the second reference starts {gap:.3g} rad from the first's end")

    @property
    def split(self) -> float:
        return max(self.first.duration - self.offset, 0.0)

    @property
    def duration(self) -> float:
        return self.split + self.second.duration

    @property
    def num_joints(self) -> int:
        return self.second.num_joints

    def value(self, t: float) -> np.ndarray:
        return self.sample_positions(np.array([float(t)]))[0]

    def velocity(self, t: float) -> np.ndarray:
        return self.sample(np.array([float(t)]))[1][0]

    def sample_positions(self, times) -> np.ndarray:
        return self.sample(times)[0]

    def sample(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities [T, n] at times [T] (s)."""
        times = _Times(times)
        early = times < self.split
        q, qd = self.second.sample(times - self.split)
        if np.any(early):
            q[early], qd[early] = self.first.sample(times[early] + self.offset)
        return q, qd
