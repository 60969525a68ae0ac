"""Squeeze-lift-carry trials of one gripper and one shiitake, in Drake.

A trial builds a small Diagram: a two-finger parallel gripper (the Panda hand's pads:
hydroelastic boxes, `pad_modulus_pa`, Hunt-Crossley dissipation, rubber friction) on an x-z
gantry tracked by the plant's PD actuators, and a shiitake from `MakeShiitakeSdf`, its stipe
horizontal (as on a bag's side) and held to a substrate block by a weld constraint; the jaws
close horizontally across the stipe, so friction carries the weight and the cap's moment. The gripper squeezes the stipe
(`ForceLimitedGripper`), pulls it along its axis until the breakaway rule
(`control.detachment`) releases the weld, and lifts it away with an acceleration the
grip-policy rule allows for the commanded force (a stronger grip may carry faster). A
`DamageMonitor` scores the contacts.

Outcome: `detached` (the pull broke the stipe off before the pads slipped along it), `dropped`
(the mushroom left the pads during the pull or the carry), `damaged` (the damage model's
thresholds), the peak squeeze force and pressure, and the cycle time from the start of the
squeeze to the end of the carry.

`RunTrial(config, spec)` runs one; `SweepGripLimit(...)` runs a grid of force limits and pad
moduli over a set of mushrooms and returns per-setting rates (the trade-off notebook).
"""

from __future__ import annotations

import dataclasses as dc
import math
import time as _time
from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import LeafSystem

from hrc_planner.control.damage import DamageConfig, DamageMonitor
from hrc_planner.control.detachment import BreakawayConfig, CalcGripperWrenchOnMushroom, CheckBreakaway
from hrc_planner.control.grip_policy import EstimateMushroomMass, GripPolicyConfig, MaxCarryAcceleration
from hrc_planner.mushroom import MakeShiitakeSdf, MushroomSpec, MushroomsConfig, ShiitakeMaterial

# The Panda hand's pads (models/panda/make_urdf.py: PAD_*; a test checks they agree).
PAD_MODULUS = 1.0e6  # [Pa]
PAD_DISSIPATION = 5.0  # [s/m]
PAD_MU = (1.0, 0.8)  # static, dynamic
PAD_THICKNESS = 0.005  # [m]
PAD_ALONG_STIPE = 0.012  # [m]
PAD_ALONG_APPROACH = 0.022  # [m]
FINGER_MASS = 0.05  # finger with its pad [kg]
SUBSTRATE_SIZE = (0.04, 0.08, 0.08)  # block the stipe roots in; its face at M's z = embed [m]
# Trial mushrooms: stipe (M's z) along world +x, M's x up, M's y = z x x = -y.
R_WM_HORIZONTAL = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


@dc.dataclass
class TrialConfig:
    """One squeeze-lift-carry trial.

    Attributes:
        grip_force_n: commanded grip (squeeze) force [N]; None: grip at the hard limit.
        grip_force_limit_n: the gripper's hard force limit [N].
        pad_modulus_pa: hydroelastic modulus of the pads [Pa] (pad compliance).
        time_step: plant time step [s] (SAP).
        open_time, squeeze_time: before closing, and from closing to the pull [s].
        pull_distance, pull_time: pull-out along the stipe [m], [s].
        carry_distance: sideways carry [m].
        carry_acceleration_range: the carry's peak acceleration is the grip policy's limit for
            the force, clipped to this range [m/s^2].
        settle_time: holding still after the carry [s].
        drop_distance: the mushroom is lost (slipped out of the grasp: it falls, or the pads slide
            along the stipe onto the gills) when its grip point is this far from the pads' centre [m].
        check_period: how often the breakaway rule and the drop test run [s].
    """

    grip_force_n: Optional[float] = None
    grip_force_limit_n: float = 30.0
    pad_modulus_pa: float = PAD_MODULUS
    time_step: float = 2e-3
    open_time: float = 0.05
    squeeze_time: float = 0.4
    pull_distance: float = 0.03
    pull_time: float = 0.35
    carry_distance: float = 0.25
    carry_acceleration_range: tuple = (0.5, 8.0)
    settle_time: float = 0.25
    drop_distance: float = 0.006
    check_period: float = 0.01
    damage: DamageConfig = dc.field(default_factory=DamageConfig)
    breakaway: BreakawayConfig = dc.field(default_factory=BreakawayConfig)
    policy: GripPolicyConfig = dc.field(default_factory=GripPolicyConfig)
    material: ShiitakeMaterial = dc.field(default_factory=ShiitakeMaterial)

    def __post_init__(self) -> None:
        if not self.grip_force_limit_n > 0:
            raise ValueError(f"grip_force_limit_n must be > 0, got {self.grip_force_limit_n}")
        if self.grip_force_n is not None and not self.grip_force_n > 0:
            raise ValueError(f"grip_force_n must be > 0 or None, got {self.grip_force_n}")
        if not self.pad_modulus_pa > 0:
            raise ValueError(f"pad_modulus_pa must be > 0, got {self.pad_modulus_pa}")
        for name in ("time_step", "squeeze_time", "pull_time", "check_period"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("open_time", "pull_distance", "carry_distance", "settle_time"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        lo, hi = self.carry_acceleration_range
        if not 0 < lo <= hi:
            raise ValueError(f"carry_acceleration_range must be 0 < lo <= hi, got {self.carry_acceleration_range}")
        if not self.check_period >= self.time_step:
            raise ValueError("check_period must be >= time_step")

    @property
    def commanded_force_n(self) -> float:
        """What the gripper is told to squeeze with [N] (before its own clamp at the limit)."""
        return self.grip_force_limit_n if self.grip_force_n is None else self.grip_force_n


@dc.dataclass(frozen=True)
class TrialResult:
    """Outcome of one trial (see the module docstring). Forces [N], pressure [Pa], times [s]."""

    detached: bool
    dropped: bool
    damaged: bool
    detach_reason: str
    peak_force_n: float
    peak_pressure_pa: float
    squeeze_force_n: float  # mean squeeze over the last 0.1 s of the squeeze phase
    carry_acceleration: float
    cycle_time_s: float
    mass_kg: float
    wall_s: float


def MinJerk(s: float) -> tuple[float, float]:
    """Position and velocity fraction of a minimum-jerk move at normalised time s in [0, 1]
    (velocity per unit duration); peak acceleration is 10 / sqrt(3) = 5.77 x distance / T^2."""
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


MIN_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)


@dc.dataclass(frozen=True)
class TrialSchedule:
    """The gantry and gripper commands of a trial as functions of time (pure).

    Phases: open [0, t_close), squeeze [t_close, t_pull), pull along the stipe (+x)
    [t_pull, t_carry), carry (a lift along +z) [t_carry, t_end_carry), settle.
    """

    x0: float
    z0: float
    opening: float
    force_n: float
    t_close: float
    t_pull: float
    pull_time: float
    pull_distance: float
    carry_time: float
    carry_distance: float
    settle_time: float

    @property
    def t_carry(self) -> float:
        return self.t_pull + self.pull_time

    @property
    def t_end_carry(self) -> float:
        return self.t_carry + self.carry_time

    @property
    def t_end(self) -> float:
        return self.t_end_carry + self.settle_time

    def DesiredState(self, t: float) -> np.ndarray:
        """[x, z, vx, vz] of the gantry [m], [m/s]: the pull along +x (the stipe), the carry
        (a lift) along +z."""
        sx, vx = MinJerk((t - self.t_pull) / self.pull_time)
        vx = vx / self.pull_time if self.t_pull <= t <= self.t_carry else 0.0
        sz, vz = 0.0, 0.0
        if self.carry_time > 0:
            sz, vz = MinJerk((t - self.t_carry) / self.carry_time)
            vz = vz / self.carry_time if self.t_carry <= t <= self.t_end_carry else 0.0
        return np.array([self.x0 + sx * self.pull_distance, self.z0 + sz * self.carry_distance,
                         vx * self.pull_distance, vz * self.carry_distance])  # fmt: skip

    def GripperCommand(self, t: float) -> np.ndarray:
        """[close, opening, force]."""
        return np.array([1.0 if t >= self.t_close else 0.0, self.opening, self.force_n])


def SampleTrialMushrooms(n: int, seed: int = 0, mushrooms=None) -> list[MushroomSpec]:
    """`n` shiitake with sizes drawn as `SampleMushrooms` draws them (the stipe's diameter and
    length follow the cap's diameter), each rooted at the origin with its stipe horizontal along
    world +x (M's +x up, as on a bag's side at zero elevation)."""

    cfg = mushrooms or MushroomsConfig()
    rng = np.random.default_rng(seed)
    lerp = lambda r, u: float(r[0] + u * (r[1] - r[0]))  # noqa: E731
    out = []
    for i in range(n):
        size = float(rng.uniform())
        follow = lambda size=size: float(np.clip(size + rng.normal(0.0, 0.2), 0.0, 1.0))  # noqa: E731
        cap = lerp(cfg.cap_diameter, size)
        out.append(MushroomSpec(
            id=i, bag=0, R_WM=R_WM_HORIZONTAL.copy(), p_WM=np.zeros(3), cap_diameter=cap,
            cap_thickness=cap * float(rng.uniform(0.30, 0.40)),
            stipe_diameter=lerp(cfg.stipe_diameter, follow()), stipe_length=lerp(cfg.stipe_length, follow()),
        ))  # fmt: skip
    return out


def _GripperParts(plant, pad_modulus: float, effort_limit: float):
    """Adds the gantry (x, z), the hand and two fingers with pads; returns their instances and bodies."""
    from pydrake.geometry import AddCompliantHydroelasticProperties, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import PdControllerGains, PrismaticJoint, SpatialInertia

    gantry = plant.AddModelInstance("trial_gantry")
    fingers = plant.AddModelInstance("trial_fingers")
    carriage = plant.AddRigidBody("carriage", gantry, SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05))
    hand = plant.AddRigidBody("hand", gantry, SpatialInertia.SolidBoxWithMass(0.5, 0.05, 0.05, 0.05))
    jx = plant.AddJoint(PrismaticJoint("gantry_x", plant.world_frame(), carriage.body_frame(), [1, 0, 0]))
    jz = plant.AddJoint(PrismaticJoint("gantry_z", carriage.body_frame(), hand.body_frame(), [0, 0, 1]))
    for j, m in ((jx, 1.5), (jz, 0.6)):
        act = plant.AddJointActuator(f"{j.name()}_motor", j)
        kp = 4000.0
        act.set_controller_gains(PdControllerGains(p=kp, d=2.0 * math.sqrt(kp * m)))
    props = ProximityProperties()
    AddCompliantHydroelasticProperties(0.005, pad_modulus, props)
    props.AddProperty("material", "hunt_crossley_dissipation", PAD_DISSIPATION)
    props.AddProperty("material", "coulomb_friction", CoulombFriction(*PAD_MU))
    pad = Box(PAD_ALONG_STIPE, PAD_THICKNESS, PAD_ALONG_APPROACH)  # stipe along x, approach along z
    finger_bodies, finger_joints = [], []
    for name, sign in (("left", 1.0), ("right", -1.0)):
        body = plant.AddRigidBody(f"{name}_finger", fingers, SpatialInertia.SolidBoxWithMass(
            FINGER_MASS, PAD_ALONG_STIPE, 0.012, PAD_ALONG_APPROACH))  # fmt: skip
        joint = plant.AddJoint(PrismaticJoint(f"{name}_finger_joint", hand.body_frame(), body.body_frame(),
                                              [0, sign, 0], 0.0, 0.04))  # fmt: skip
        plant.AddJointActuator(f"{name}_finger_motor", joint).set_effort_limit(effort_limit)
        X_FP = RigidTransform([0, sign * 0.5 * PAD_THICKNESS, 0])
        plant.RegisterCollisionGeometry(body, X_FP, pad, f"{name}_pad", props)
        plant.RegisterVisualGeometry(body, X_FP, pad, f"{name}_pad_visual", [0.15, 0.35, 0.75, 1.0])
        finger_bodies.append(body)
        finger_joints.append(joint)
    plant.set_gravity_enabled(gantry, False)
    plant.set_gravity_enabled(fingers, False)
    return gantry, fingers, (jx, jz), finger_joints, finger_bodies


def BuildTrialDiagram(config: TrialConfig, spec: MushroomSpec, schedule: Optional[TrialSchedule] = None,
                      meshcat=None):  # fmt: skip
    """The trial's Diagram and handles (a dict): plant, scene_graph, monitor, mushroom body,
    fingers, finger joints, the weld constraint, the gripper controller."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, MeshcatVisualizer
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from hrc_planner.control.grip_controller import ForceLimitedGripper

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation="sap"), builder
    )
    gantry, fingers, gantry_joints, finger_joints, finger_bodies = _GripperParts(
        plant, config.pad_modulus_pa, config.grip_force_limit_n
    )
    (mushroom,) = Parser(plant).AddModelsFromString(MakeShiitakeSdf(spec, config.material), "sdf")
    body = plant.GetBodyByName("shiitake", mushroom)
    plant.SetDefaultFloatingBaseBodyPose(body, spec.X_WM())
    # The substrate: a body welded to the world (Drake 1.51 cannot weld-constrain to the world).
    substrate = plant.AddRigidBody("substrate", plant.AddModelInstance("trial_substrate"),
                                   SpatialInertia.SolidBoxWithMass(1.0, *SUBSTRATE_SIZE))  # fmt: skip
    X_WS = RigidTransform(spec.p_WM + (spec.embed - 0.5 * SUBSTRATE_SIZE[0]) * spec.stipe_axis_W)
    plant.WeldFrames(plant.world_frame(), substrate.body_frame(), X_WS)
    attachment = plant.AddWeldConstraint(substrate, X_WS.inverse() @ spec.X_WM(), body, RigidTransform())
    plant.Finalize()
    (jx, jz), grip = gantry_joints, spec.p_WStipe(0.62)
    jx.set_default_translation(grip[0])
    jz.set_default_translation(grip[2])
    schedule = schedule or MakeTrialSchedule(config, spec)
    for j in finger_joints:
        j.set_default_translation(0.5 * schedule.opening)

    # The pads' contacts only; the trial's mushroom is the gripper's target (its loads are "grip").
    monitor = builder.AddSystem(DamageMonitor(plant, [body.index()], config.damage, grip_targets=[True],
                                              source_bodies=[b.index() for b in finger_bodies]))  # fmt: skip
    monitor.set_name("damage_monitor")
    builder.Connect(plant.get_contact_results_output_port(), monitor.GetInputPort("contact_results"))
    gripper = builder.AddSystem(ForceLimitedGripper(config.grip_force_limit_n, period=config.time_step))
    builder.Connect(plant.get_state_output_port(fingers), gripper.GetInputPort("finger_state"))
    builder.Connect(gripper.GetOutputPort("finger_force"), plant.get_actuation_input_port(fingers))
    commander = builder.AddSystem(TrialCommander(schedule))
    builder.Connect(commander.GetOutputPort("desired_state"), plant.get_desired_state_input_port(gantry))
    builder.Connect(commander.GetOutputPort("gripper_command"), gripper.GetInputPort("command"))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuated_dofs(gantry))))
    builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(gantry))
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    sub_ids = plant.GetCollisionGeometriesForBody(substrate)
    diagram = builder.Build()
    if sub_ids:
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(
                GeometrySet(sub_ids), GeometrySet(plant.GetCollisionGeometriesForBody(body))
            )
        )
    return diagram, dict(plant=plant, scene_graph=scene_graph, monitor=monitor, body=body,
                         finger_bodies=finger_bodies, finger_joints=finger_joints, attachment=attachment,
                         gripper=gripper, schedule=schedule)  # fmt: skip


class TrialCommander(LeafSystem):
    """Samples a `TrialSchedule`: output ports `desired_state` [4] (the gantry's [x, z, vx, vz])
    and `gripper_command` [3] ([close, opening, force])."""

    def __init__(self, schedule: TrialSchedule):
        super().__init__()
        self.schedule = schedule
        self.DeclareVectorOutputPort("desired_state", 4, self.CalcDesiredState)
        self.DeclareVectorOutputPort("gripper_command", 3, self.CalcGripperCommand)

    def CalcDesiredState(self, context, output):
        output.SetFromVector(self.schedule.DesiredState(context.get_time()))

    def CalcGripperCommand(self, context, output):
        output.SetFromVector(self.schedule.GripperCommand(context.get_time()))


def MakeTrialSchedule(config: TrialConfig, spec: MushroomSpec) -> TrialSchedule:
    """The schedule of `config` for `spec`: the carry acceleration is the grip policy's limit
    for the commanded force and the mass estimated from the stipe diameter."""
    force = min(config.commanded_force_n, config.grip_force_limit_n)
    mass, lever = EstimateMushroomMass(spec.stipe_diameter)
    lo, hi = config.carry_acceleration_range
    a = float(np.clip(MaxCarryAcceleration(force, mass, lever, config.policy), lo, hi))
    carry_time = math.sqrt(MIN_JERK_PEAK_ACCELERATION * config.carry_distance / a) if config.carry_distance else 0.0
    grip = spec.p_WStipe(0.62)
    return TrialSchedule(
        x0=float(grip[0]), z0=float(grip[2]), opening=spec.stipe_diameter + config.policy.opening_margin,
        force_n=force, t_close=config.open_time, t_pull=config.open_time + config.squeeze_time,
        pull_time=config.pull_time, pull_distance=config.pull_distance, carry_time=carry_time,
        carry_distance=config.carry_distance, settle_time=config.settle_time,
    )  # fmt: skip


def RunTrial(config: TrialConfig, spec: MushroomSpec, meshcat=None) -> TrialResult:
    """Runs one squeeze-pull-carry trial (module docstring)."""
    from pydrake.systems.analysis import Simulator

    wall0 = _time.perf_counter()
    schedule = MakeTrialSchedule(config, spec)
    diagram, h = BuildTrialDiagram(config, spec, schedule, meshcat)
    plant, body, monitor = h["plant"], h["body"], h["monitor"]
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant_ctx = plant.GetMyMutableContextFromRoot(root)
    monitor_ctx = monitor.GetMyMutableContextFromRoot(root)
    inspector = h["scene_graph"].model_inspector()
    fingers = [b.index() for b in h["finger_bodies"]]
    simulator.Initialize()
    root_W = spec.p_WM + spec.embed * spec.stipe_axis_W
    p_MGrip = np.array([0.0, 0.0, spec.embed + 0.62 * spec.stipe_length])
    attached, reason, dropped = True, "", False
    squeeze = []
    t = 0.0
    while t < schedule.t_end - 1e-9:
        t = min(t + config.check_period, schedule.t_end)
        simulator.AdvanceTo(t)
        if schedule.t_pull - 0.1 <= t <= schedule.t_pull:
            squeeze.append(_CurrentSqueeze(plant, plant_ctx, body, fingers))
        if attached and t >= schedule.t_pull:
            results = plant.get_contact_results_output_port().Eval(plant_ctx)
            f, tau = CalcGripperWrenchOnMushroom(results, plant, inspector, body.index(), fingers, root_W)
            decision = CheckBreakaway(f, tau, spec.stipe_axis_W, config.breakaway)
            if decision.detached:
                plant.SetConstraintActiveStatus(plant_ctx, h["attachment"], False)
                attached, reason = False, decision.reason
        X_WB = plant.EvalBodyPoseInWorld(plant_ctx, body)
        p_WGrip = X_WB.multiply(p_MGrip)
        pads = np.mean([plant.EvalBodyPoseInWorld(plant_ctx, plant.get_body(b)).translation() for b in fingers], axis=0)
        if np.linalg.norm(p_WGrip - pads) > config.drop_distance:
            dropped = True
            break
        if attached and t >= schedule.t_carry:
            dropped = True  # the pads slid along the stipe: nothing was picked
            break
    if dropped:
        monitor.MarkDropped(monitor_ctx, 0)
    report = monitor.GetOutputPort("contact_report").Eval(monitor.GetMyContextFromRoot(root))
    mass = plant.CalcTotalMass(plant_ctx, [plant.GetModelInstanceByName(spec.name)])
    return TrialResult(
        detached=not attached, dropped=dropped, damaged=bool(report.damaged[0]), detach_reason=reason,
        peak_force_n=float(report.peak_force_n[0]), peak_pressure_pa=float(report.peak_pressure_pa[0]),
        squeeze_force_n=float(np.mean(squeeze)) if squeeze else 0.0,
        carry_acceleration=schedule.carry_distance * MIN_JERK_PEAK_ACCELERATION / schedule.carry_time**2
        if schedule.carry_time else 0.0,
        cycle_time_s=schedule.t_end_carry - schedule.t_close, mass_kg=float(mass),
        wall_s=_time.perf_counter() - wall0,
    )  # fmt: skip


def _CurrentSqueeze(plant, plant_ctx, body, fingers) -> float:
    """The current largest single-contact normal force between the pads and the mushroom [N]."""
    from hrc_planner.control.damage import CalcMushroomContactLoads, MushroomContactMaps

    bodies, geometries = MushroomContactMaps(plant, [body.index()])
    src = {g for b in fingers for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    results = plant.get_contact_results_output_port().Eval(plant_ctx)
    force, _, _ = CalcMushroomContactLoads(results, 1, bodies, geometries, set(fingers), src)
    return float(force[0])


@dc.dataclass(frozen=True)
class SweepPoint:
    """Rates over the mushrooms at one (force limit, pad modulus) setting."""

    grip_force_limit_n: float
    pad_modulus_pa: float
    damage_rate: float
    drop_rate: float
    cycle_time_s: float  # mean over the mushrooms that were carried off
    mean_peak_force_n: float
    mean_peak_pressure_pa: float
    results: tuple


def SweepGripLimit(limits: Sequence[float], pad_moduli: Sequence[float], specs: Sequence[MushroomSpec],
                   base: Optional[TrialConfig] = None, progress: bool = False) -> list[SweepPoint]:  # fmt: skip
    """Runs a trial for every force limit x pad modulus x mushroom (the gripper squeezes at the
    limit, `grip_force_n=None`) and summarises each setting."""
    base = base or TrialConfig()
    points = []
    for modulus in pad_moduli:
        for limit in limits:
            cfg = dc.replace(base, grip_force_limit_n=float(limit), grip_force_n=None, pad_modulus_pa=float(modulus))
            results = tuple(RunTrial(cfg, s) for s in specs)
            ok = [r for r in results if not r.dropped]
            points.append(SweepPoint(
                grip_force_limit_n=float(limit), pad_modulus_pa=float(modulus),
                damage_rate=float(np.mean([r.damaged for r in results])),
                drop_rate=float(np.mean([r.dropped for r in results])),
                cycle_time_s=float(np.mean([r.cycle_time_s for r in ok])) if ok else float("nan"),
                mean_peak_force_n=float(np.mean([r.peak_force_n for r in results])),
                mean_peak_pressure_pa=float(np.mean([r.peak_pressure_pa for r in results])),
                results=results,
            ))  # fmt: skip
            if progress:
                p = points[-1]
                print(f"E_pad {modulus:.2g} Pa, limit {limit:5.1f} N: damage {p.damage_rate:.2f}, "
                      f"drop {p.drop_rate:.2f}, cycle {p.cycle_time_s:.2f} s")  # fmt: skip
    return points


def BestOperatingPoint(points: Sequence[SweepPoint], drop_weight: float = 1.0, damage_weight: float = 1.0,
                       cycle_weight: float = 0.1) -> SweepPoint:  # fmt: skip
    """The setting minimising damage_weight x damage rate + drop_weight x drop rate +
    cycle_weight x cycle time [per s] (a setting that carried nothing off is never best)."""
    def cost(p):
        if not math.isfinite(p.cycle_time_s):
            return math.inf
        return damage_weight * p.damage_rate + drop_weight * p.drop_rate + cycle_weight * p.cycle_time_s

    if not points:
        raise ValueError("no sweep points")
    return min(points, key=cost)


def RunSqueeze(config: TrialConfig, spec: MushroomSpec, duration: float = 0.6,
               period: float = 0.01) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Closes the gripper on the attached stipe and holds (no pull, no carry).

    Returns:
        times [K] [s] and the measured squeeze [K] [N]: the largest single-contact normal force
        between a pad and the mushroom, from the plant's contact results.
    """
    from pydrake.systems.analysis import Simulator

    schedule = dc.replace(MakeTrialSchedule(config, spec), pull_distance=0.0, carry_distance=0.0,
                          t_pull=duration + 1.0)  # fmt: skip
    diagram, h = BuildTrialDiagram(config, spec, schedule)
    simulator = Simulator(diagram)
    plant = h["plant"]
    plant_ctx = plant.GetMyContextFromRoot(simulator.get_context())
    fingers = [b.index() for b in h["finger_bodies"]]
    times = np.arange(period, duration + 1e-9, period)
    force = np.zeros_like(times)
    for k, t in enumerate(times):
        simulator.AdvanceTo(t)
        force[k] = _CurrentSqueeze(plant, plant_ctx, h["body"], fingers)
    return times, force
