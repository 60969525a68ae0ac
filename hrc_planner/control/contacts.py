"""Who touches whom: Drake's contact results classified by body, per plant step.

Each body of the plant is of one kind: a robot finger, another robot body, a static body (the
shelf with its bags, the crates, the pedestal), a mushroom, or other (not classified). For one
plant step, `ContactClassifier.Extract` turns `ContactResults` (point pairs and hydroelastic
contact surfaces) into one row per contact: the two bodies' kinds and indices (within their
kind), the contact's normal force and peak pressure. The pure functions below work on those
rows. A step holds a few to a few tens of contacts, and the monitor runs at every plant step
(500 Hz), so they loop over the rows in plain Python and return sparse results: on such sizes
that is several times cheaper than numpy's per-call overhead.

- `MushroomLoadsByCause`: per mushroom and per damage cause, the largest single-contact force
  and the largest pressure of the step. The cause of a load on mushroom i:
  `grip`: a finger on i while i is a grip target (the planner's target, or held by the robot);
  `collision`: any other robot body on i, or a finger on a non-target; also a not yet released
  mushroom pressed against anything else (the robot pushed it there);
  `landing`: i was let go (robot release, drop, operator place) at most `landing_window_s`
  ago, or i (not yet released) is hit by a landing mushroom;
  `pile`: i was let go longer ago and lies pressed against others or the crate.
- `EpisodeStep`: contact episodes of (robot body, other body) pairs: an episode starts when a
  pair appears and ends once it has been absent for `debounce_s`.
"""

from __future__ import annotations

import dataclasses as dc
import math
from typing import Optional, Sequence

import numpy as np

DAMAGE_CAUSES = ("grip", "collision", "landing", "pile")
GRIP, COLLISION, LANDING, PILE = range(len(DAMAGE_CAUSES))
# Body kinds.
OTHER, FINGER, ROBOT, STATIC, MUSHROOM = range(5)
_ROBOT_KINDS = (FINGER, ROBOT)

Row = tuple  # (kind_a, index_a, kind_b, index_b, force_n, pressure_pa)


@dc.dataclass(frozen=True)
class StepContacts:
    """The contacts of one plant step: rows (kind_a, index_a, kind_b, index_b, force_n,
    pressure_pa), one per contact.

    kind_*: FINGER, ROBOT, STATIC, MUSHROOM or OTHER; index_*: the body's index within its
    kind (robot bodies, fingers included, 0..R-1; static bodies 0..S-1; mushroom ids 0..N-1);
    force_n: the contact's normal force [N]; pressure_pa: its peak pressure [Pa] (0 for point
    contacts).
    """

    rows: tuple = ()

    @staticmethod
    def FromRows(rows: Sequence[Row]) -> "StepContacts":
        return StepContacts(tuple((int(a), int(i), int(b), int(j), float(f), float(p)) for a, i, b, j, f, p in rows))

    def __len__(self) -> int:
        return len(self.rows)

    def WithRobot(self) -> "StepContacts":
        """Only the rows with a robot body (a finger or another) on one side."""
        return StepContacts(tuple(r for r in self.rows if r[0] in _ROBOT_KINDS or r[2] in _ROBOT_KINDS))


def _MushroomSides(c: StepContacts):
    """(mushroom id, the other side's kind, its index, force, pressure) for every mushroom side."""
    for ka, ia, kb, ib, f, p in c.rows:
        if ka == MUSHROOM:
            yield ia, kb, ib, f, p
        if kb == MUSHROOM:
            yield ib, ka, ia, f, p


def MushroomLoadsByCause(
    c: StepContacts, time: float, grip_target: Sequence[bool], released_t: Sequence[float],
    landing_window_s: float,
) -> tuple[dict, dict]:  # fmt: skip
    """Per mushroom and cause, the step's largest single-contact force and pressure.

    Args:
        c: the step's contacts.
        time: the step's time [s].
        grip_target: [N] bool, the mushrooms the fingers may hold (target or held).
        released_t: [N] when each was last let go [s] (inf: never).
        landing_window_s: how long after being let go a contact counts as its landing [s].
    Returns:
        loads: {(mushroom id, cause index): [force_n, pressure_pa]} (cause indices into
        DAMAGE_CAUSES); totals: {mushroom id: the sum of its contacts' normal forces [N]}.
    """
    loads: dict = {}
    totals: dict = {}
    for m, kind, other, f, p in _MushroomSides(c):
        if kind in _ROBOT_KINDS:
            cause = GRIP if kind == FINGER and grip_target[m] else COLLISION
        else:
            released = math.isfinite(released_t[m])
            if released and time - released_t[m] <= landing_window_s:
                cause = LANDING
            elif released:
                cause = PILE
            elif kind == MUSHROOM and math.isfinite(released_t[other]) and time - released_t[other] <= landing_window_s:
                cause = LANDING  # hit by a landing mushroom
            else:
                cause = COLLISION
        entry = loads.get((m, cause))
        if entry is None:
            loads[(m, cause)] = [f, p]
        else:
            entry[0], entry[1] = max(entry[0], f), max(entry[1], p)
        totals[m] = totals.get(m, 0.0) + f
    return loads, totals


def DenseLoads(loads: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """`MushroomLoadsByCause`'s loads as arrays force_n [n, C], pressure_pa [n, C]."""
    force, pressure = np.zeros((n, len(DAMAGE_CAUSES))), np.zeros((n, len(DAMAGE_CAUSES)))
    for (m, cause), (f, p) in loads.items():
        force[m, cause], pressure[m, cause] = f, p
    return force, pressure


@dc.dataclass(frozen=True)
class Episodes:
    """Contact episodes of robot bodies with static bodies and with non-target mushrooms.

    Attributes:
        last_seen: {(robot index, ("static" | "mushroom", index)): the last time in contact [s]}.
        robot_static, nontarget: the episode counts.
        robot_static_peak_force_n, nontarget_peak_force_n: their largest contact forces [N].
        started: the first `EPISODE_LOG_SIZE` episodes, (start time [s], robot index,
            ("static" | "mushroom", index), force at the start [N]), in time order, the indices
            per kind as the rows give them (`ContactClassifier.EpisodeBodies` makes them
            BodyIndex): which parts touched what, and when.
    """

    last_seen: dict = dc.field(default_factory=dict)
    robot_static: int = 0
    robot_static_peak_force_n: float = 0.0
    nontarget: int = 0
    nontarget_peak_force_n: float = 0.0
    started: tuple = ()


EPISODE_LOG_SIZE = 20

def EpisodeStep(state: Episodes, c: StepContacts, time: float, grip_target: Sequence[bool],
                debounce_s: float, min_force_n: float = 0.0) -> Episodes:  # fmt: skip
    """Adds one step's robot-static and robot-nontarget-mushroom contacts.

    A pair (robot body, static body or mushroom) starts an episode when it is in contact and
    was last in contact more than `debounce_s` ago (or never). A mushroom that is a grip target
    this step (`grip_target`) does not count as a non-target; contacts of `min_force_n` or less
    are ignored.
    """
    seen: dict = {}  # pair -> the step's largest force
    for ka, ia, kb, ib, f, _ in c.rows:
        if f <= min_force_n:
            continue
        for kr, ir, ko, io in ((ka, ia, kb, ib), (kb, ib, ka, ia)):
            if kr not in _ROBOT_KINDS:
                continue
            if ko == STATIC:
                key = (ir, ("static", io))
            elif ko == MUSHROOM and not grip_target[io]:
                key = (ir, ("mushroom", io))
            else:
                continue
            seen[key] = max(seen.get(key, 0.0), f)
    if not seen:
        return state
    last = dict(state.last_seen)
    started = list(state.started)
    n_static = n_mush = 0
    peak_static, peak_mush = state.robot_static_peak_force_n, state.nontarget_peak_force_n
    for key, f in seen.items():
        new = time - last.get(key, -math.inf) > debounce_s
        last[key] = time
        if new and len(started) < EPISODE_LOG_SIZE:
            started.append((float(time), int(key[0]), key[1], float(f)))
        if key[1][0] == "static":
            n_static += new
            peak_static = max(peak_static, f)
        else:
            n_mush += new
            peak_mush = max(peak_mush, f)
    return Episodes(last, state.robot_static + n_static, peak_static, state.nontarget + n_mush, peak_mush,
                    tuple(started))


def CountEpisodes(times: Sequence[float], active: Sequence[bool], debounce_s: float) -> int:
    """Episodes in a sampled on/off signal: an episode starts at an `on` sample more than
    `debounce_s` after the previous `on` sample (or at the first one)."""
    count, last = 0, -np.inf
    for t, on in zip(times, active):
        if on:
            count += t - last > debounce_s
            last = t
    return int(count)


# ---------------------------------------------------------------------------------------------
# From Drake's ContactResults


def SurfaceLoads(surface, F_W: np.ndarray) -> tuple[float, float]:
    """Normal force [N] and peak pressure [Pa] of one hydroelastic contact surface.

    The normal force is the component of the contact force along the area-weighted mean face
    normal; the peak pressure is the largest value of the pressure field at the surface's
    vertices."""
    # One binding call per face and vertex, the arithmetic in numpy: the monitor runs this on
    # every surface of every plant step.
    faces = range(surface.num_faces())
    areas = np.fromiter(map(surface.area, faces), dtype=float, count=len(faces))
    n = areas @ np.array(list(map(surface.face_normal, faces))).reshape(-1, 3)
    norm = np.linalg.norm(n)
    normal_force = abs(float(F_W @ (n / norm))) if norm > 0 else float(np.linalg.norm(F_W))
    field = surface.tri_e_MN() if surface.is_triangle() else surface.poly_e_MN()
    pressure = max(map(field.EvaluateAtVertex, range(surface.num_vertices())), default=0.0)
    return normal_force, max(float(pressure), 0.0)


class ContactClassifier:
    """Maps a plant's bodies and collision geometries to kinds, and extracts a step's contacts.

    Args:
        plant: the finalised MultibodyPlant.
        mushroom_bodies: each mushroom's BodyIndex, in id order.
        robot_bodies: the robot's BodyIndex list (fingers included).
        finger_bodies: the finger bodies among them.
        static_bodies: the shelf's, crates' and pedestal's bodies.
    """

    def __init__(self, plant, mushroom_bodies: Sequence, robot_bodies: Sequence = (),
                 finger_bodies: Sequence = (), static_bodies: Sequence = ()):  # fmt: skip
        nb = plant.num_bodies()
        self.kind = np.full(nb, OTHER, dtype=int)
        self.index = np.zeros(nb, dtype=int)
        robot = list(dict.fromkeys(int(b) for b in robot_bodies))
        robot += [int(b) for b in finger_bodies if int(b) not in robot]
        for k, b in enumerate(robot):
            self.kind[b], self.index[b] = ROBOT, k
        for b in finger_bodies:
            self.kind[int(b)] = FINGER
        for k, b in enumerate(static_bodies):
            self.kind[int(b)], self.index[int(b)] = STATIC, k
        for k, b in enumerate(mushroom_bodies):
            self.kind[int(b)], self.index[int(b)] = MUSHROOM, k
        self.num_robot, self.num_static, self.num_mushrooms = len(robot), len(static_bodies), len(mushroom_bodies)
        # The BodyIndex (int) of each kind's per-kind index, as the rows give it.
        self.bodies = {ROBOT: robot, STATIC: [int(b) for b in static_bodies],
                       MUSHROOM: [int(b) for b in mushroom_bodies]}  # fmt: skip
        self._kind, self._index = self.kind.tolist(), self.index.tolist()  # plain lists: cheap lookups
        # GeometryId -> BodyIndex for hydroelastic surfaces (only the classified bodies).
        self._geometry_body = {
            g: int(b)
            for b in np.flatnonzero(self.kind != OTHER)
            for g in plant.GetCollisionGeometriesForBody(plant.get_body(_BodyIndex(int(b))))
        }

    def EpisodeBodies(self, started) -> tuple:
        """`Episodes.started` with the per-kind indices as BodyIndex ints."""
        other = {"static": self.bodies[STATIC], "mushroom": self.bodies[MUSHROOM]}
        return tuple((t, self.bodies[ROBOT][r], (kind, other[kind][o]), f) for t, r, (kind, o), f in started)

    def Extract(self, contact_results) -> StepContacts:
        """The step's contacts on a mushroom, or between a robot body and a static body (one row
        per point pair or hydroelastic surface)."""
        rows = []
        kind, index = self._kind, self._index
        for k in range(contact_results.num_point_pair_contacts()):
            info = contact_results.point_pair_contact_info(k)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            ka, kb = kind[a], kind[b]
            if ka != MUSHROOM and kb != MUSHROOM and not _RobotStatic(ka, kb):
                continue
            f = abs(float(np.asarray(info.contact_force()) @ np.asarray(info.point_pair().nhat_BA_W)))
            rows.append((ka, index[a], kb, index[b], f, 0.0))
        for k in range(contact_results.num_hydroelastic_contacts()):
            info = contact_results.hydroelastic_contact_info(k)
            surface = info.contact_surface()
            a = self._geometry_body.get(surface.id_M())
            b = self._geometry_body.get(surface.id_N())
            ka = OTHER if a is None else kind[a]
            kb = OTHER if b is None else kind[b]
            if ka != MUSHROOM and kb != MUSHROOM and not _RobotStatic(ka, kb):
                continue
            fn, p = SurfaceLoads(surface, np.asarray(info.F_Ac_W().translational()))
            rows.append((ka, 0 if a is None else index[a], kb, 0 if b is None else index[b], fn, p))
        return StepContacts(tuple(rows))


def _RobotStatic(ka: int, kb: int) -> bool:
    return (ka in _ROBOT_KINDS and kb == STATIC) or (kb in _ROBOT_KINDS and ka == STATIC)


def _BodyIndex(i: int):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(i)


def RobotAndStaticBodies(plant, robot_instance, static_instances: Sequence,
                         finger_names: Optional[Sequence[str]] = None) -> tuple[list, list, list]:  # fmt: skip
    """(robot bodies, finger bodies, static bodies) as BodyIndex lists, from model instances."""
    from hrc_planner.robot import PANDA_FINGER_BODIES

    robot = list(plant.GetBodyIndices(robot_instance))
    fingers = [plant.GetBodyByName(n, robot_instance).index() for n in (finger_names or PANDA_FINGER_BODIES)]
    static = [b for inst in static_instances if inst is not None for b in plant.GetBodyIndices(inst)]
    return robot, fingers, static
