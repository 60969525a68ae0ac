"""The mushroom damage model and its Drake wrapper, `DamageMonitor`.

A mushroom is damaged (bruised) when the peak normal contact force on it, or the peak contact
pressure on its surface, exceeds a bruising threshold. Bruising of mushroom tissue starts in
the surface hyphae under compression and slip-shear and shows as enzymic browning (Burton 2004;
McGarry & Burton 1994); there is no single published bruising threshold for shiitake, so the
defaults below are chosen within the reported orders of magnitude (see control/README.md):

- `bruise_pressure_pa` = 0.25 MPa. Compressive stiffness of fresh mushroom tissue is of the order
  of 0.1-1 MPa (McGarry & Burton 1994, Mycol. Res. 98:241, Agaricus bisporus); visible bruising
  follows local stresses of a fraction of the tissue modulus. Chosen inside 0.1-0.5 MPa.
- `bruise_force_n` = 25 N: grippers designed for shiitake stipes hold them with a few to a few
  tens of newtons without damage (Li et al. 2024, Machines 12:241, who size the grip force from
  the stipe's compressive stress relaxation). Chosen inside 15-40 N.

The pure part (`DamageModel`, no Drake) accumulates, per mushroom, the peak normal force, the
peak pressure and the impulse from per-step samples, and keeps the drop and operator-contact
records. `CalcMushroomContactLoads` turns Drake's `ContactResults` (point pairs and hydroelastic
contact surfaces) into those per-step samples. `DamageMonitor` is the LeafSystem that does this
at every plant step and exposes a `ContactReport` (control.types).

The model also records why a mushroom was damaged: each step's loads are split by their source
(control.contacts: `grip`, `collision`, `landing`, `pile`), and for every cause the first time its
load alone crossed a bruising threshold is kept; a damaged mushroom's causes are listed in that
order, the first being the one that bruised it. Given the robot's and the static bodies, the
monitor also counts contact episodes of the robot with the shelf, bags, crates and pedestal, and
with mushrooms other than its grip target.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads DamageConfig's field types.

import dataclasses as dc
import math
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

from hrc_planner.control.contacts import (
    DAMAGE_CAUSES,
    ContactClassifier,
    Episodes,
    EpisodeStep,
    MushroomLoadsByCause,
)
from hrc_planner.control.contacts import SurfaceLoads as _SurfaceLoads
from hrc_planner.control.types import ContactReport, OperatorContact


@dc.dataclass
class DamageConfig:
    """Bruising thresholds of the damage model (a scenario block: `damage:`).

    Attributes:
        bruise_force_n: total normal contact force on one mushroom beyond which it is damaged [N].
        bruise_pressure_pa: contact pressure beyond which it is damaged [Pa].
        min_force_n: contacts below this total normal force are ignored (numerical noise) [N].
        landing_window_s: for this long after a mushroom is let go (released by the robot,
            dropped, placed by the operator), its contacts count as its landing [s].
        episode_debounce_s: a robot contact pair absent for longer than this ends its episode [s].
    """

    bruise_force_n: float = 25.0
    bruise_pressure_pa: float = 2.5e5
    min_force_n: float = 1e-3
    landing_window_s: float = 1.0
    episode_debounce_s: float = 0.1

    def __post_init__(self) -> None:
        self.validate("damage")

    def validate(self, key: str = "damage") -> None:
        """Raises ValueError naming `key`.field for an out-of-range value."""
        for name in ("bruise_force_n", "bruise_pressure_pa"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{key}.{name} must be a finite number > 0, got {v}")
        for name in ("min_force_n", "landing_window_s", "episode_debounce_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{key}.{name} must be a finite number >= 0, got {v}")


@dc.dataclass(frozen=True)
class DamageState:
    """What the damage model has accumulated (arrays [N], mushroom id order; [N, C] per cause,
    C = len(DAMAGE_CAUSES)).

    Attributes (beyond the peaks, impulse, touched and dropped flags):
        cause_peak_force_n, cause_peak_pressure_pa: [N, C] the peaks by cause.
        cause_first_t: [N, C] when that cause's load first crossed a threshold [s] (inf: never).
        released_t: [N] when each mushroom was last let go [s] (inf: never).
        grip_target: [N] bool, the mushrooms the fingers may hold now (target or held).
        episodes: the robot's contact episodes (None without robot bodies).
    """

    time: float
    peak_force_n: np.ndarray
    peak_pressure_pa: np.ndarray
    impulse_ns: np.ndarray
    touched: np.ndarray
    dropped: np.ndarray
    operator_contacts: tuple = ()
    cause_peak_force_n: Optional[np.ndarray] = None
    cause_peak_pressure_pa: Optional[np.ndarray] = None
    cause_first_t: Optional[np.ndarray] = None
    released_t: Optional[np.ndarray] = None
    grip_target: Optional[np.ndarray] = None
    episodes: Optional[Episodes] = None

    def __deepcopy__(self, memo) -> "DamageState":
        # Immutable: the model's methods return new states and never write into an old one's
        # arrays, so the copies Drake makes of abstract state (two per update) can share it.
        return self

    def replace(self, **changes) -> "DamageState":
        """dc.replace without its per-field __init__ (the monitor makes one per plant step)."""
        new = object.__new__(DamageState)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new


class DamageModel:
    """Peak force, peak pressure, impulse, damage and drops of `n` mushrooms (pure, no Drake).

    The state is an immutable `DamageState`; every method returns a new one, so a Drake
    abstract state can hold it safely.
    """

    def __init__(self, config: DamageConfig, n: int):
        if n < 0:
            raise ValueError(f"number of mushrooms must be >= 0, got {n}")
        self.config, self.n = config, int(n)

    def Initial(self, episodes: Optional[Episodes] = None) -> DamageState:
        z = np.zeros(self.n)
        f = np.zeros(self.n, dtype=bool)
        zc = np.zeros((self.n, len(DAMAGE_CAUSES)))
        return DamageState(
            0.0, z, z.copy(), z.copy(), f, f.copy(), (), zc, zc.copy(), np.full(zc.shape, np.inf),
            np.full(self.n, np.inf), f.copy(), episodes,
        )  # fmt: skip

    def _Check(self, name: str, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},), got {x.shape}")
        if not np.all(np.isfinite(x)) or np.any(x < 0):
            raise ValueError(f"{name} must be finite and >= 0, got {x}")
        return x

    def Accumulate(self, state: DamageState, time: float, force_n, pressure_pa, dt: float,
                   total_force_n=None) -> DamageState:  # fmt: skip
        """Adds one step's samples.

        Args:
            time: the step's time [s].
            force_n: the largest normal force of any single contact on each mushroom this step
                [N] [N] (in a two-pad grip, the squeeze force).
            pressure_pa: largest contact pressure on each mushroom this step [Pa] [N].
            dt: the step's duration, for the impulse [s].
            total_force_n: sum of the normal forces of all its contacts [N] [N], for the
                impulse (default: force_n).
        """
        if not dt >= 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        force = self._Check("force_n", force_n)
        pressure = self._Check("pressure_pa", pressure_pa)
        total = force if total_force_n is None else self._Check("total_force_n", total_force_n)
        on = force > self.config.min_force_n
        force, pressure, total = (np.where(on, x, 0.0) for x in (force, pressure, total))
        return dc.replace(
            state, time=float(time),
            peak_force_n=np.maximum(state.peak_force_n, force),
            peak_pressure_pa=np.maximum(state.peak_pressure_pa, pressure),
            impulse_ns=state.impulse_ns + total * dt, touched=state.touched | on,
        )  # fmt: skip

    def AccumulateCauses(self, state: DamageState, time: float, force_n, pressure_pa) -> DamageState:
        """Adds one step's loads by cause ([N, C] each, `MushroomLoadsByCause`): the peaks by
        cause, and the first time each cause's load alone crossed a bruising threshold."""
        c = self.config
        force = np.asarray(force_n, dtype=float)
        pressure = np.asarray(pressure_pa, dtype=float)
        on = force > c.min_force_n
        force, pressure = np.where(on, force, 0.0), np.where(on, pressure, 0.0)
        over = (force > c.bruise_force_n) | (pressure > c.bruise_pressure_pa)
        first = state.cause_first_t
        if over.any():
            first = np.where(over & np.isinf(first), float(time), first)
        return dc.replace(
            state, cause_peak_force_n=np.maximum(state.cause_peak_force_n, force),
            cause_peak_pressure_pa=np.maximum(state.cause_peak_pressure_pa, pressure), cause_first_t=first,
        )  # fmt: skip

    def AccumulateStep(self, state: DamageState, time: float, loads: dict, totals: dict,
                       dt: float) -> DamageState:  # fmt: skip
        """Adds one step's sparse loads (`control.contacts.MushroomLoadsByCause`): what
        `Accumulate` and `AccumulateCauses` do together with the totals over causes, touching
        only the mushrooms in contact (the monitor's per-step path)."""
        c = self.config
        live = [(m, k, f, p) for (m, k), (f, p) in loads.items() if f > c.min_force_n]
        if not live:
            return state if state.time == time else state.replace(time=float(time))
        peak_f, peak_p = state.peak_force_n.copy(), state.peak_pressure_pa.copy()
        cause_f, cause_p = state.cause_peak_force_n.copy(), state.cause_peak_pressure_pa.copy()
        first, touched, impulse = state.cause_first_t, state.touched, state.impulse_ns.copy()
        first_copied = touched_copied = False
        on = set()
        for m, k, f, p in live:
            on.add(m)
            cause_f[m, k] = max(cause_f[m, k], f)
            cause_p[m, k] = max(cause_p[m, k], p)
            peak_f[m] = max(peak_f[m], f)
            peak_p[m] = max(peak_p[m], p)
            if (f > c.bruise_force_n or p > c.bruise_pressure_pa) and first[m, k] == np.inf:
                if not first_copied:
                    first, first_copied = first.copy(), True
                first[m, k] = float(time)
        for m in on:
            impulse[m] += totals.get(m, 0.0) * dt
            if not touched[m]:
                if not touched_copied:
                    touched, touched_copied = touched.copy(), True
                touched[m] = True
        return state.replace(
            time=float(time), peak_force_n=peak_f, peak_pressure_pa=peak_p, impulse_ns=impulse, touched=touched,
            cause_peak_force_n=cause_f, cause_peak_pressure_pa=cause_p, cause_first_t=first,
        )  # fmt: skip

    def DamageCauses(self, state: DamageState) -> tuple[tuple[str, ...], ...]:
        """Per mushroom, the causes whose load crossed a threshold, the first one first (ties:
        the larger peak force first); () for an undamaged mushroom."""
        out = []
        for first, peak in zip(state.cause_first_t, state.cause_peak_force_n):
            hit = [k for k in np.flatnonzero(np.isfinite(first))]
            hit.sort(key=lambda k: (first[k], -peak[k]))
            out.append(tuple(DAMAGE_CAUSES[k] for k in hit))
        return tuple(out)

    def MarkDropped(self, state: DamageState, i: int) -> DamageState:
        """Records that mushroom `i` fell while handled."""
        self._Index(i)
        dropped = state.dropped.copy()
        dropped[i] = True
        return dc.replace(state, dropped=dropped)

    def MarkReleased(self, state: DamageState, i: int, time: float) -> DamageState:
        """Records that mushroom `i` was let go at `time` (its landing starts)."""
        self._Index(i)
        released = state.released_t.copy()
        released[i] = float(time)
        return dc.replace(state, released_t=released)

    def SetGripTargets(self, state: DamageState, targets) -> DamageState:
        """Sets the mushrooms the fingers may hold ([N] bool: the target, a held mushroom)."""
        t = np.asarray(targets, dtype=bool)
        if t.shape != (self.n,):
            raise ValueError(f"grip targets must have shape ({self.n},), got {t.shape}")
        return dc.replace(state, grip_target=t.copy())

    def _Index(self, i: int) -> None:
        if not 0 <= i < self.n:
            raise IndexError(f"mushroom id {i} out of range [0, {self.n})")

    def AddOperatorContact(self, state: DamageState, contact: OperatorContact) -> DamageState:
        return dc.replace(state, operator_contacts=state.operator_contacts + (contact,))

    def Damaged(self, state: DamageState) -> np.ndarray:
        """[N] bool: peak force or peak pressure beyond its threshold."""
        c = self.config
        return (state.peak_force_n > c.bruise_force_n) | (state.peak_pressure_pa > c.bruise_pressure_pa)

    def Report(self, state: DamageState) -> ContactReport:
        ep = state.episodes
        return ContactReport(
            time=state.time, peak_force_n=state.peak_force_n.copy(),
            peak_pressure_pa=state.peak_pressure_pa.copy(), impulse_ns=state.impulse_ns.copy(),
            damaged=self.Damaged(state), dropped=state.dropped.copy(),
            handled=state.touched | state.dropped, operator_contacts=tuple(state.operator_contacts),
            damage_causes=self.DamageCauses(state),
            peak_force_by_cause_n={
                name: float(state.cause_peak_force_n[:, k].max(initial=0.0)) for k, name in enumerate(DAMAGE_CAUSES)
            },
            robot_static_contacts=ep.robot_static if ep else 0,
            robot_static_peak_force_n=ep.robot_static_peak_force_n if ep else 0.0,
            nontarget_mushroom_contacts=ep.nontarget if ep else 0,
            nontarget_mushroom_peak_force_n=ep.nontarget_peak_force_n if ep else 0.0,
            contact_episodes=ep.started if ep else (),
        )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# From Drake's contact results to per-mushroom loads


def CalcMushroomContactLoads(
    contact_results,
    n: int,
    body_to_mushroom: dict,
    geometry_to_mushroom: dict,
    source_bodies: Optional[set] = None,
    source_geometries: Optional[set] = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-mushroom normal forces and peak pressure of one plant step.

    Args:
        contact_results: the plant's ContactResults.
        n: number of mushrooms.
        body_to_mushroom: BodyIndex -> mushroom id (for point contacts).
        geometry_to_mushroom: GeometryId -> mushroom id (for hydroelastic surfaces).
        source_bodies, source_geometries: when given, only contacts whose other body/geometry is
            in these sets count (e.g. the gripper's fingers).
    Returns:
        force_n [n]: the largest normal force of a single contact on each mushroom [N];
        pressure_pa [n]: the largest contact pressure on it [Pa] (hydroelastic contacts only:
        point contacts carry no pressure field); total_n [n]: the sum of its contacts' normal
        forces [N].
    """
    force = np.zeros(n)
    pressure = np.zeros(n)
    total = np.zeros(n)
    for k in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(k)
        a, b = info.bodyA_index(), info.bodyB_index()
        f = abs(float(np.asarray(info.contact_force()) @ np.asarray(info.point_pair().nhat_BA_W)))
        for mine, other in ((a, b), (b, a)):
            if mine in body_to_mushroom and (source_bodies is None or other in source_bodies):
                i = body_to_mushroom[mine]
                force[i] = max(force[i], f)
                total[i] += f
    for k in range(contact_results.num_hydroelastic_contacts()):
        info = contact_results.hydroelastic_contact_info(k)
        surface = info.contact_surface()
        m, nn = surface.id_M(), surface.id_N()
        hits = [
            (geometry_to_mushroom[mine], other)
            for mine, other in ((m, nn), (nn, m))
            if mine in geometry_to_mushroom
        ]
        hits = [(i, o) for i, o in hits if source_geometries is None or o in source_geometries]
        if not hits:
            continue
        fn, p = _SurfaceLoads(surface, np.asarray(info.F_Ac_W().translational()))
        for i, _ in hits:
            force[i] = max(force[i], fn)
            total[i] += fn
            pressure[i] = max(pressure[i], p)
    return force, pressure, total


def MushroomContactMaps(plant, mushroom_bodies: Sequence) -> tuple[dict, dict]:
    """(BodyIndex -> id, GeometryId -> id) for the mushrooms' bodies (BodyIndex list, id order)."""
    bodies, geometries = {}, {}
    for i, b in enumerate(mushroom_bodies):
        bodies[b] = i
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
            geometries[g] = i
    return bodies, geometries


# ---------------------------------------------------------------------------------------------
# The Drake wrapper


class DamageMonitor(LeafSystem):
    """Scores mushroom damage from the plant's contact results at every plant step.

    A periodic unrestricted update at `period` (the plant's time step by default) reads
    `contact_results`, maps each contact to a mushroom through its body index (point pairs) or
    geometry id (hydroelastic surfaces), and accumulates a `DamageModel` state. The run loop
    adds what the plant does not know: `MarkDropped` and `RecordOperatorContact`.

    Args:
        plant: the finalised MultibodyPlant.
        mushroom_bodies: each mushroom's BodyIndex, in id order (`Workcell.mushroom_bodies`).
        config: the bruising thresholds.
        source_bodies: when given (BodyIndex list, e.g. the finger bodies), only contacts with
            these bodies count, and they count as fingers; by default every contact on a
            mushroom counts (a drop into a crate bruises too).
        period: update period [s]; default `plant.time_step()`.
        robot_bodies, finger_bodies, static_bodies: the robot's bodies (fingers included), its
            fingers, and the static bodies (shelf with bags, crates, pedestal), BodyIndex lists
            (`control.contacts.RobotAndStaticBodies`): they classify the contacts by cause and
            give the robot's contact episodes.
        grip_targets: [N] bool, the initial grip targets (default none; the run loop sets them
            with `SetGripTargets`).

    Input port: `contact_results` (ContactResults).
    Output port: `contact_report` (ContactReport).
    """

    def __init__(self, plant, mushroom_bodies: Sequence, config: Optional[DamageConfig] = None, *,
                 source_bodies: Optional[Sequence] = None, period: Optional[float] = None,
                 robot_bodies: Sequence = (), finger_bodies: Sequence = (), static_bodies: Sequence = (),
                 grip_targets: Optional[Sequence[bool]] = None):  # fmt: skip
        super().__init__()
        self.config = config or DamageConfig()
        self.model = DamageModel(self.config, len(mushroom_bodies))
        self.period = float(period if period is not None else plant.time_step())
        if not self.period > 0:
            raise ValueError("DamageMonitor needs period > 0 (or a discrete plant)")
        self._only_robot = source_bodies is not None
        if self._only_robot:
            robot_bodies = finger_bodies = list(source_bodies)
            static_bodies = ()
        self.classifier = ContactClassifier(plant, list(mushroom_bodies), robot_bodies, finger_bodies, static_bodies)
        cl = self.classifier
        episodes = Episodes() if cl.num_robot else None
        initial = self.model.Initial(episodes)
        if grip_targets is not None:
            initial = self.model.SetGripTargets(initial, grip_targets)
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._Update)
        self.DeclareAbstractOutputPort(
            "contact_report", lambda: AbstractValue.Make(self.model.Report(self.model.Initial())),
            self.CalcContactReport,
        )  # fmt: skip

    def _Update(self, context, state) -> None:
        contacts = self.classifier.Extract(self._contacts.Eval(context))
        if self._only_robot:
            contacts = contacts.WithRobot()
        old = context.get_abstract_state(self._state).get_value()
        t, cfg = context.get_time(), self.config
        if not contacts.rows:
            new = old.replace(time=float(t))
        else:
            grip = old.grip_target.tolist()  # plain lists: cheap per-row lookups
            loads, totals = MushroomLoadsByCause(contacts, t, grip, old.released_t.tolist(), cfg.landing_window_s)
            new = self.model.AccumulateStep(old, t, loads, totals, self.period)
            if new.episodes is not None:
                episodes = EpisodeStep(new.episodes, contacts, t, grip, cfg.episode_debounce_s, cfg.min_force_n)
                if episodes is not new.episodes:
                    new = new.replace(episodes=episodes)
        state.get_mutable_abstract_state(self._state).set_value(new)

    def CalcContactReport(self, context, output) -> None:
        report = self.model.Report(context.get_abstract_state(self._state).get_value())
        if report.contact_episodes:
            report = dc.replace(report, contact_episodes=self.classifier.EpisodeBodies(report.contact_episodes))
        output.set_value(report)

    def damage_state(self, context) -> DamageState:
        return context.get_abstract_state(self._state).get_value()

    def MarkDropped(self, context, i: int) -> None:
        """Records a drop of mushroom `i` (the run loop decides drops); `context` is this system's."""
        new = self.model.MarkDropped(self.damage_state(context), i)
        context.get_mutable_abstract_state(self._state).set_value(new)

    def MarkReleased(self, context, i: int, time: float) -> None:
        """Records that mushroom `i` was let go at `time` (robot release, operator place)."""
        new = self.model.MarkReleased(self.damage_state(context), i, time)
        context.get_mutable_abstract_state(self._state).set_value(new)

    def SetGripTargets(self, context, targets) -> None:
        """Sets the mushrooms the fingers may hold ([N] bool: the planner's target and any
        mushroom the robot holds); finger contacts with others count as collisions."""
        state = self.damage_state(context)
        targets = np.asarray(targets, dtype=bool)
        if not np.array_equal(targets, state.grip_target):
            context.get_mutable_abstract_state(self._state).set_value(self.model.SetGripTargets(state, targets))

    def RecordOperatorContact(self, context, contact: OperatorContact) -> None:
        """Adds an assessed robot-operator contact (see control.operator_contact)."""
        new = self.model.AddOperatorContact(self.damage_state(context), contact)
        context.get_mutable_abstract_state(self._state).set_value(new)
