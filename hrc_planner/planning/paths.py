"""Collision-free joint paths against the static scene, and the checks that certify motions.

The static scene is the planning model (shelf, bags, crates, pedestal, the mushrooms still on
their bags, the robot itself), checked by Drake's `SceneGraphCollisionChecker` (configuration
and edge checks with padding). A path between two configurations is the straight joint-space
segment when that edge is free, else the fastest (by the joint travel at the speed limits) of the
shortest detour through one of the via configurations (home, the hub over the crate) whose two
edges are free and of `searches` runs of OMPL's RRTConnect (with Drake's edge check as OMPL's
motion validator), each shortened by OMPL's path simplifier (by step counts, not time). Either
way the path that is returned is the one the
time parameterisation will follow: the natural cubic spline through its waypoints
(planning/timing.py `FitJointPath`), sampled at the checker's edge step and every consecutive
pair edge-checked; where the spline leaves free space the polyline is densified and checked
again.

Geometries that leave the scene (a picked mushroom) and the target between the pads are given
to each query as bodies to ignore, checked by a clone of the checker that filters them (the
checker's own filters never change), so no query changes what the next one sees. A carried
mushroom (`HeldShape`) is added to the checker as spheres on the hand for the query, so every
check of the query (Drake's, in C++) includes it, and taken off after.
"""

from __future__ import annotations

import contextlib
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import numpy as np
from pydrake.common import Parallelism
from pydrake.multibody.tree import BodyIndex

from hrc_planner.planning.timing import SampleJointPath


# A via detour whose travel time (at the speed limits) is within this factor of the straight
# edge's is kept without searching for another path.
VIA_GOOD_ENOUGH = 1.3


@dataclass
class PathConfig:
    """Settings of the path layer.

    Attributes:
        padding: clearance kept from the static scene by planned paths [m].
        edge_step: joint-space step of the edge checks [rad].
        search_edge_step: the coarser step of a search's own edge checks [rad]: its path is
            checked again at `edge_step` (and refused where that fails).
        max_edge_checks: RRTConnect's budget per query, in edge checks (deterministic).
        time_limit_s: a backstop on one query's wall time [s], far beyond what the budget costs
            (4000 checks at 5-15 ms each here): a search ended by the clock depends on the
            machine's load, one ended by its budget does not.
        densify: the largest joint-space spacing of the returned waypoints [rad].
        seed: OMPL's random seed (fixed: the same query gives the same path).
        searches: RRTConnect searches per query whose straight edge is blocked; the fastest of
            their paths and the via detour (by the joint travel at the speed limits) is kept.
        threads: threads of the checker's edge checks and batched configuration checks
            (Drake's Parallelism; the same answers with any number).
    """

    padding: float = 0.005
    edge_step: float = 0.01
    search_edge_step: float = 0.03
    max_edge_checks: int = 4000
    time_limit_s: float = 600.0
    densify: float = 0.08
    seed: int = 1
    searches: int = 2
    threads: int = 1


@dataclass(frozen=True)
class HeldShape:
    """A carried object as spheres fixed to a robot body of the checker's plant.

    Attributes:
        body: the body (a RigidBody of the checker's plant, e.g. the hand).
        spheres: (centre in the body's frame p_BS [3], radius [m]) pairs.
        margin: the clearance the spheres keep from the scene [m]. A checker keeps its robot-
            environment padding from every robot geometry, so each sphere is added with radius
            r + margin - padding (at least 0: then it keeps more than `margin`).
    """

    body: object
    spheres: tuple
    margin: float = 0.0


@dataclass
class PathResult:
    """A planned path: waypoints [M, n] (None when no path was found), how, and its cost [ms]."""

    waypoints: Optional[np.ndarray]
    method: str  # "straight", "via", "rrt_connect", "start_in_collision", "goal_in_collision", "failed"
    ms: float


class StaticChecker:
    """Configuration and edge checks of the arm against the static scene.

    Bodies a query leaves out (`Ignoring`) are left out by a clone of the checker whose filters
    hold them, not by changing the checker's own filters: a filter change costs Drake a few
    milliseconds per body pair, and each planner tick asks for several such sets (the picked
    mushrooms; the target out of the fingers' checks or out of every check). The last
    `VARIANTS` sets are kept, each in its own clone, so a set that comes back costs nothing.

    Args:
        checker: Drake's SceneGraphCollisionChecker over the planning model's RobotDiagram (its
            filters are never changed here).
        q_indices: [n] the arm joints' positions in the plant's position vector.
        finger_indices: the finger joints' positions (set from the `fingers` argument).
        finger_bodies: the finger bodies (the target is ignored against these only).
    """

    VARIANTS = 4

    def __init__(self, checker, q_indices: np.ndarray, finger_indices: Sequence[int], finger_bodies: Sequence,
                 threads: int = 1):  # fmt: skip
        self.checker = checker
        self.parallelism = Parallelism(max(int(threads), 1))
        self.q_indices = np.asarray(q_indices, int)
        self.finger_indices = np.asarray(finger_indices, int)
        self.finger_bodies = [b.index() for b in finger_bodies]
        plant = checker.plant()
        self.robot_bodies = [b for b in range(plant.num_bodies()) if checker.IsPartOfRobot(BodyIndex(b))]
        self.q_full = plant.GetPositions(plant.CreateDefaultContext()).copy()
        # A copy: the binding returns the checker's own matrix.
        self._filters = np.array(checker.GetFilteredCollisionMatrix(), copy=True)
        self._active = checker  # the checker the checks use: this one or a variant
        self._ignored: tuple[frozenset, frozenset] = (frozenset(), frozenset())
        self._variants: OrderedDict = OrderedDict()  # (bodies, between) -> a clone, oldest first

    def Full(self, q_arm: np.ndarray, fingers: float) -> np.ndarray:
        q = self.q_full.copy()
        q[self.q_indices] = q_arm
        q[self.finger_indices] = fingers
        return q

    def FiltersWith(self, bodies: Iterable = (), between_fingers: Iterable = ()) -> np.ndarray:
        """The checker's filter matrix with `bodies` filtered against every robot body and
        `between_fingers` against the fingers (pairs the checker never checks stay as they are)."""
        m = self._filters.copy()
        for rows, cols in ((self.robot_bodies, bodies), (self.finger_bodies, between_fingers)):
            for r in rows:
                for b in cols:
                    if m[r, b] == 0:
                        m[r, b] = m[b, r] = 1
        return m

    def _Variant(self, key: tuple[frozenset, frozenset]):
        if key in self._variants:
            self._variants.move_to_end(key)
            return self._variants[key]
        if len(self._variants) < self.VARIANTS:
            variant = self.checker.Clone()
        else:
            _, variant = self._variants.popitem(last=False)
        variant.SetCollisionFilterMatrix(self.FiltersWith(*key))
        self._variants[key] = variant
        return variant

    @contextlib.contextmanager
    def Ignoring(self, bodies: Iterable = (), between_fingers: Iterable = ()):
        """Leaves `bodies` out of every check (a picked mushroom), and `between_fingers` out of
        the checks against the fingers only (the target's stipe between the pads), for the
        checks inside the block; nested blocks add to what the outer one leaves out."""
        bodies = frozenset(int(b) for b in bodies) | self._ignored[0]
        between = frozenset(int(b) for b in between_fingers) | self._ignored[1]
        saved = self._active, self._ignored
        key = (bodies, between)
        try:
            if key != self._ignored:
                self._active = self._Variant(key) if (bodies or between) else self.checker
                self._ignored = key
            yield
        finally:
            self._active, self._ignored = saved

    HELD_GROUP = "held"

    @contextlib.contextmanager
    def Holding(self, held: Optional[HeldShape]):
        """Adds a carried object (which the checker's scene does not hold) to the checker that
        is active at the block's start (after `Ignoring`: its bodies are left out against the
        object too), for the checks inside the block; None adds nothing. It is Drake's own
        geometry, so the configuration and edge checks include it (a check of the object in
        Python at every configuration cost a third of a carry's path query)."""
        if held is None:
            yield
            return
        from pydrake.geometry import Sphere

        checker = self._active
        padding = checker.MaybeGetUniformRobotEnvironmentPadding()
        padding = checker.GetLargestPadding() if padding is None else padding
        shapes = [(held.body, Sphere(max(float(radius) + float(held.margin) - padding, 0.0)), np.asarray(p_BS, float))
                  for p_BS, radius in held.spheres]  # fmt: skip
        with self._Added(self.HELD_GROUP, shapes):
            yield

    KEEP_OUT_GROUP = "keep_out"

    @contextlib.contextmanager
    def KeepingOut(self, boxes: Sequence = ()):
        """Adds world-fixed boxes ((lo, hi) corners [3] each) to the checker that is active at the
        block's start, for the checks inside the block: a volume the scene does not model but
        paths must stay out of (the robot's crate's inside, where the mushrooms it let go lie)."""
        from pydrake.geometry import Box

        world = self._active.plant().world_body()
        corners = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in boxes]
        with self._Added(self.KEEP_OUT_GROUP, [(world, Box(*(hi - lo)), 0.5 * (lo + hi)) for lo, hi in corners]):
            yield

    @contextlib.contextmanager
    def _Added(self, prefix: str, shapes: Sequence):
        """(body, shape, p_BS [3]) added to the active checker for the block, in a group of their
        own (nested blocks get theirs) that is removed after."""
        if not len(shapes):
            yield
            return
        from pydrake.math import RigidTransform

        checker = self._active
        group = f"{prefix}{len(checker.GetAllAddedCollisionShapes())}"
        try:
            for body, shape, p_BS in shapes:
                checker.AddCollisionShapeToBody(group, body, shape, RigidTransform(p_BS))
            yield
        finally:
            checker.RemoveAllAddedCollisionShapes(group)

    def InBoxes(self, q_arm, fingers: float, boxes: Sequence = (), ignore: Iterable = ()) -> bool:
        """The configuration touches one of the world boxes (`KeepingOut`) but not the scene
        (`ignore`: bodies left out): it is inside a volume the paths keep out of."""
        if not len(boxes):
            return False
        with self.Ignoring(ignore):
            if not self.ConfigFree(q_arm, fingers):
                return False
            with self.KeepingOut(boxes):
                return not self.ConfigFree(q_arm, fingers)

    @contextlib.contextmanager
    def CoarseEdges(self, step: float):
        """Within the block, `EdgeFree` checks at `step` (at least the checker's own step)."""
        checker = self._active
        fine = checker.edge_step_size()
        checker.set_edge_step_size(max(float(step), fine))
        try:
            yield
        finally:
            checker.set_edge_step_size(fine)

    def ConfigFree(self, q_arm, fingers: float) -> bool:
        return bool(self._active.CheckConfigCollisionFree(self.Full(q_arm, fingers)))

    def EdgeFree(self, q_a, q_b, fingers: float) -> bool:
        a, b = self.Full(q_a, fingers), self.Full(q_b, fingers)
        if self.parallelism.num_threads() > 1:
            return bool(self._active.CheckEdgeCollisionFreeParallel(a, b, self.parallelism))
        return bool(self._active.CheckEdgeCollisionFree(a, b))

    def PolylineFree(self, waypoints: np.ndarray, fingers: float) -> bool:
        """Every edge of the polyline [M, n] is free: the configurations the checker's edge
        checks would test (each edge at the edge step, ends included), in one batched call."""
        waypoints = np.atleast_2d(np.asarray(waypoints, float))
        points = Densify(waypoints, self.checker.edge_step_size()) if len(waypoints) > 1 else waypoints
        free = self._active.CheckConfigsCollisionFree([self.Full(q, fingers) for q in points], self.parallelism)
        return bool(all(free))

    def SplineFree(self, waypoints: np.ndarray, fingers: float) -> bool:
        """The natural cubic spline through the waypoints (what the time parameterisation
        follows), sampled at the edge step, is free edge by edge."""
        samples = SampleJointPath(waypoints, self.checker.edge_step_size())
        if len(samples) < 2:
            return self.ConfigFree(samples[0], fingers)
        return self.PolylineFree(samples, fingers)


def Densify(waypoints: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline [M, n] with points inserted so that no segment is longer than `spacing`."""
    out = [waypoints[0]]
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.extend(a + (b - a) * (i / k) for i in range(1, k + 1))
    return np.array(out)


_SEEDED = []


def _SeedOnce(seed: int) -> None:
    """Seeds OMPL's random numbers, once per process (OMPL takes no later reseeding): a run in
    a fresh process (`simulate`, each sweep run) is reproducible; queries later in one process
    follow the one stream."""
    from ompl import util as ou

    if not _SEEDED:
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
        ou.RNG.setSeed(int(seed))
        _SEEDED.append(int(seed))


class PathPlanner:
    """Collision-free joint paths (module docstring).

    Args:
        static: the padded static checker (planned paths keep `config.padding`).
        q_lower, q_upper: [n] joint limits.
        config: the path settings.
        via: configurations [V, n] (or one [n]) for the detour: of those whose two edges are
            free, the shortest detour (by the largest joint travel) competes with the searches.
        speeds: [n] the joint speed limits that rank the candidate paths (default: all 1).
    """

    def __init__(self, static: StaticChecker, q_lower: np.ndarray, q_upper: np.ndarray, config: PathConfig,
                 via: Optional[np.ndarray] = None, speeds: Optional[np.ndarray] = None):  # fmt: skip
        self.static = static
        self.speeds = np.ones(len(q_lower)) if speeds is None else np.asarray(speeds, float)
        self.via = np.zeros((0, len(q_lower))) if via is None else np.atleast_2d(np.asarray(via, float))
        self.q_lower, self.q_upper = np.asarray(q_lower, float), np.asarray(q_upper, float)
        self.config = config

    def Plan(self, q_start, q_goal, *, fingers: float, ignore: Iterable = (), between_fingers: Iterable = (),
             via: Sequence = (), held: Optional[HeldShape] = None, keep_out: Sequence = ()) -> PathResult:  # fmt: skip
        """A collision-free path from q_start to q_goal [n] (module docstring); `via` adds this
        query's own via configurations [n] (in front of the shelf, for a target) to the
        planner's. A detour within `VIA_GOOD_ENOUGH` of the straight edge's travel time is
        taken without the searches. `held` is a carried object every check includes
        (`StaticChecker.Holding`), `keep_out` boxes it stays out of (`StaticChecker.KeepingOut`)."""
        t0 = time.perf_counter()
        q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
        st = self.static
        with st.Ignoring(ignore, between_fingers), st.Holding(held), st.KeepingOut(keep_out):
            if not st.ConfigFree(q_goal, fingers):
                return PathResult(None, "goal_in_collision", 1e3 * (time.perf_counter() - t0))
            start_free = st.ConfigFree(q_start, fingers)
            method = "straight"
            poly = np.stack([q_start, q_goal])
            if not (start_free and st.EdgeFree(q_start, q_goal, fingers)):
                if not start_free:
                    return PathResult(None, "start_in_collision", 1e3 * (time.perf_counter() - t0))
                # The detour through the nearest free via configuration, and the searches' paths:
                # the fastest first (a detour through home costs 2.6-2.8 s where a search's path
                # takes 1.6-2.5 s; a search's path can also wander, 3.1 s against 1.7 s).
                def travel(v):
                    return float(np.max(np.abs(v - q_start)) + np.max(np.abs(q_goal - v)))

                candidates = []
                vias = [np.asarray(v, float) for v in via if v is not None] + list(self.via)
                for v in sorted(vias, key=travel):
                    if st.EdgeFree(q_start, v, fingers) and st.EdgeFree(v, q_goal, fingers):
                        candidates.append((np.stack([q_start, v, q_goal]), "via"))
                        break
                bound = self.TravelTime(poly)
                searches = self.config.searches
                if candidates and self.TravelTime(candidates[0][0]) <= VIA_GOOD_ENOUGH * bound:
                    searches = 0  # a search's path could hardly be faster
                for _ in range(searches):
                    searched = self._Rrt(q_start, q_goal, fingers)
                    if searched is not None:
                        candidates.append((searched, "rrt_connect"))
                candidates.sort(key=lambda c: self.TravelTime(c[0]))
            else:
                candidates = [(poly, method)]
            for poly, method in candidates:
                for spacing in (self.config.densify, 0.5 * self.config.densify, 0.2 * self.config.densify):
                    waypoints = Densify(poly, spacing)
                    if st.SplineFree(waypoints, fingers):
                        return PathResult(waypoints, method, 1e3 * (time.perf_counter() - t0))
            return PathResult(None, "failed", 1e3 * (time.perf_counter() - t0))

    def TravelTime(self, polyline: np.ndarray) -> float:
        """The polyline's [M, n] time at the speed limits, each segment at its slowest joint's
        pace (a lower bound of the timed path's duration) [s]."""
        steps = np.abs(np.diff(np.asarray(polyline, float), axis=0)) / self.speeds
        return float(steps.max(axis=1).sum()) if len(steps) else 0.0

    def _Rrt(self, q_start, q_goal, fingers: float) -> Optional[np.ndarray]:
        from ompl import base as ob
        from ompl import geometric as og

        _SeedOnce(self.config.seed)
        n = len(q_start)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(self.q_lower[i]))
            bounds.setHigh(i, float(self.q_upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        si = ss.getSpaceInformation()
        st = self.static

        def vec(s) -> np.ndarray:
            return np.array([s[i] for i in range(n)])

        checks = [0]

        class EdgeValidator(ob.MotionValidator):
            def checkMotion(self, s1, s2, *args):
                checks[0] += 1
                return st.EdgeFree(vec(s1), vec(s2), fingers)

        validator = EdgeValidator(si)
        si.setMotionValidator(validator)
        ss.setStateValidityChecker(lambda s: st.ConfigFree(vec(s), fingers))
        # A measured start a hair past a joint limit (tracking error) is outside OMPL's bounds and
        # would end the search at once: the tree starts from it clipped to the limits.
        q_start_in, q_goal_in = (np.clip(q, self.q_lower, self.q_upper) for q in (q_start, q_goal))
        start, goal = space.allocState(), space.allocState()
        for i in range(n):
            start[i], goal[i] = float(q_start_in[i]), float(q_goal_in[i])
        ss.setStartAndGoalStates(start, goal)
        ss.setPlanner(og.RRTConnect(si))
        # Ends after a number of edge checks (the same on any machine); the time limit is only a
        # backstop for a machine far slower than this budget assumes.
        deadline = time.perf_counter() + self.config.time_limit_s
        budget = self.config.max_edge_checks
        ptc = ob.PlannerTerminationCondition(lambda: checks[0] > budget or time.perf_counter() > deadline)
        with st.CoarseEdges(self.config.search_edge_step):
            solved = ss.solve(ptc)
            if not solved or "Exact" not in str(solved):
                return None
            path = ss.getSolutionPath()
            # Shortened by step counts, not by time, so the result does not depend on the machine.
            # (Rounds of rope and single-joint shortcuts until a round gains under 1 % gave paths
            # as short as the straight edge's bound, but close along the scene: the QP's command,
            # a tick behind its reference, touched the shelf in 2 of 170 planner-bench scenes,
            # and the queries took 1.6 times as long.)
            simplifier = og.PathSimplifier(si)
            simplifier.ropeShortcutPath(path)
            simplifier.reduceVertices(path)
            simplifier.collapseCloseVertices(path)
        poly = np.stack([vec(path.getState(i)) for i in range(path.getStateCount())])
        poly[0], poly[-1] = q_start, q_goal
        return poly if st.PolylineFree(poly, fingers) else None
