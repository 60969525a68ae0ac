"""The scenario: one complete collaborative workcell, loaded from YAML into typed dataclasses.

A scenario file (`systems/*.yaml`) holds one or more named scenarios (YAML anchors let them
share blocks). `LoadScenario` reads one, optionally layers a YAML text over it (Drake's
`--scenario_text` manner), and validates the result: an unknown key, a value of the wrong type,
a missing model file or an out-of-range setting is a `ScenarioError` naming the file, the
scenario and the dotted key.
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads the field types.

import copy
import dataclasses as dc
import math
import typing
from pathlib import Path
from typing import Optional, Union

import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig

from hrc_planner.errors import Excerpt, InputError
from hrc_planner.paths import SYSTEMS_DIR, DefaultDataRoot, ResolveModelPath  # noqa: F401
from hrc_planner.control.damage import DamageConfig
from hrc_planner.control.detachment import BreakawayConfig
from hrc_planner.control.grip_policy import GripPolicyConfig
from hrc_planner.control.operator_contact import OperatorContactConfig
from hrc_planner.mushroom import MushroomsConfig
from hrc_planner.sim.sleeping import SleepConfig
from hrc_planner.sim.workcell import CrateConfig, ShelfConfig  # noqa: F401  (scenario blocks)
from hrc_planner.planning.settings import PLANNER_MODES, PlannerConfig  # noqa: F401

DEFAULT_SCENARIO_FILE = SYSTEMS_DIR / "shiitake_bench.yaml"


class ScenarioError(InputError):
    """A scenario file or value is malformed; the message names the file and the key."""


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ScenarioError(f"{key}: {msg}")


@dc.dataclass
class RobotConfig:
    """The arm and its pedestal."""

    model: str = "package://hrc_planner/panda/panda_arm_hand.urdf"
    base_xyz: list[float] = dc.field(default_factory=lambda: [0.75, -0.50, 0.75])
    base_yaw_deg: float = 90.0  # about world z; 90 faces the arm's +x toward the shelf (+y)
    # Home configuration of the 7 arm joints [rad]; the fingers start open.
    # (The hand 5 cm back from the bags' front, clear of the shelf by more than the paths'
    # padding.)
    q_home: list[float] = dc.field(
        default_factory=lambda: [0.0, -0.8, 0.0, -2.5, 0.0, 2.1, 0.785]
    )
    # Where the arm is at the start: "crate" (over its crate, where it waits between picks, out
    # of the operator's reach) or "home" (q_home, in front of the shelf).
    start: str = "crate"

    # The robot works on mushrooms whose cap lies at x >= this; with the operator's
    # `zone_x_max` it sets the shared zone [m]. None: the whole shelf.
    zone_x_min: Optional[float] = 0.45

    def validate(self, key: str) -> None:
        _check(len(self.base_xyz) == 3, f"{key}.base_xyz", "needs 3 numbers")
        _check(len(self.q_home) == 7, f"{key}.q_home", "needs the 7 arm joint angles")
        _check(self.start in ("crate", "home"), f"{key}.start", "must be 'crate' or 'home'")


ARM_MOTIONS = ("synthetic", "cmu")


@dc.dataclass
class OperatorConfig:
    """The human operator: who, how they move, and how the robot observes them."""

    enabled: bool = True
    preset: str = "medium"  # one of hrc_planner.skeleton.picking.OPERATOR_PRESETS
    height: Optional[float] = None  # overrides the preset's body height [m]
    speed: Optional[float] = None  # overrides the preset's speed factor
    # Overrides the preset's choice randomness: the operator chooses the mushroom of least
    # walking + reach cost plus this times a seeded Gumbel draw [m]; 0 is always the nearest.
    choice_temperature: Optional[float] = None
    seed: int = 1
    stand_xyz: list[float] = dc.field(default_factory=lambda: [0.05, -0.50, 0.0])
    # Walking range of the pelvis along the shelf; it keeps the operator's body 0.6 m from the
    # robot's base, while the arms still reach into the shared zone. At 0.30 the right elbow,
    # held out beside the body, came within 5 cm of the robot's fixed shoulder (link 1, which
    # cannot move away); at 0.15 the body keeps ISO 13854's 120 mm gap for the arm from it
    # (tests/test_sim_layout.py).
    x_range: list[float] = dc.field(default_factory=lambda: [-0.45, 0.15])
    # The operator leaves mushrooms whose cap lies beyond this x to the robot; the zone between
    # the robot's reach (x > ~0.4) and this bound is shared [m].
    zone_x_max: float = 0.55
    # ... and leaves out those whose cap lies below this x (co-picking keeps the operator to
    # mushrooms the robot reaches too); None: no lower bound [m].
    zone_x_min: Optional[float] = None
    # The operator is told the robot's target and leaves it alone (true); false: it is told
    # nothing and may go for the mushroom the robot is going for (the shared shelf).
    sees_robot_target: bool = True
    # A person beside a robot (hrc_planner.skeleton.picking.PickingOperator, "Near the
    # robot"): the robot's gripper or arm within `hesitation_distance` of the way from the
    # operator's hand to the mushroom it is heading for makes it hesitate (stop and wait, at
    # most `hesitation_max_s`) or, with `switch_probability`, switch to another one, after a
    # reaction time drawn per reaction
    # (log-normal: median `reaction_time_s`, log-sd `reaction_time_sigma`; literature choice
    # reaction times are about 0.3-0.5 s). 0 m: the operator ignores the robot.
    hesitation_distance: float = 0.0  # [m]
    reaction_time_s: float = 0.35  # [s]
    reaction_time_sigma: float = 0.25
    switch_probability: float = 0.5
    hesitation_max_s: float = 2.0  # [s]
    # Co-picking: with the cap of its target gripped while the robot goes for the same
    # mushroom, the operator waits at most this long for the robot's jaws on the stipe before it
    # twists the cap off (hrc_planner.skeleton.picking.PickingOperator, "Co-picking"); 0: it
    # never waits for the robot [s].
    partner_wait_s: float = 0.0
    # Where the operator's hand takes a mushroom: "stipe" (a third of the way out from the bag)
    # or "cap" (the palm against the cap's outer face, fingers over its rim, as when the robot
    # holds the stipe: co-picking).
    grip: str = "stipe"
    crate: CrateConfig = dc.field(
        default_factory=lambda: CrateConfig(xyz=[-0.55, -0.45, 0.55])
    )
    # Observation of the skeleton by the robot's tracker.
    observe_rate_hz: float = 25.0
    noise_std: float = 0.005  # [m]
    occlusion_probability: float = 0.0  # per joint and frame
    # How the arm reaches: "synthetic" (minimum jerk with a jittered via point) or "cmu" (the
    # speed profile, path and timing of real arm extensions from the CMU mocap clips under
    # `mocap_root`, retargeted onto the operator's reach to the shelf).
    arm_motion: str = "synthetic"
    # The CMU benchmark folder (with train/<action>/); "" is <data root>/cmu_mocap_convseq2seq
    # (data root: $HRC_DATA_DIR, else ../shared/data beside the repository).
    mocap_root: str = ""
    mocap_actions: list[str] = dc.field(
        default_factory=lambda: ["basketball", "basketball_signal", "directing_traffic", "soccer"]
    )

    def ResolvedMocapRoot(self) -> Path:
        if self.mocap_root:
            return Path(self.mocap_root).expanduser()
        return DefaultDataRoot() / "cmu_mocap_convseq2seq"

    def validate(self, key: str) -> None:
        _check(self.height is None or 1.4 <= self.height <= 2.1, f"{key}.height", "in [1.4, 2.1] m")
        _check(self.speed is None or 0.3 <= self.speed <= 3.0, f"{key}.speed", "in [0.3, 3]")
        _check(len(self.stand_xyz) == 3, f"{key}.stand_xyz", "needs 3 numbers")
        _check(
            len(self.x_range) == 2 and self.x_range[0] < self.x_range[1],
            f"{key}.x_range",
            "must be [min, max]",
        )
        _check(self.observe_rate_hz > 0, f"{key}.observe_rate_hz", "must be > 0")
        _check(self.noise_std >= 0, f"{key}.noise_std", "must be >= 0")
        _check(
            0 <= self.occlusion_probability < 1, f"{key}.occlusion_probability", "in [0, 1)"
        )
        _check(self.choice_temperature is None or 0 <= self.choice_temperature <= 2.0, f"{key}.choice_temperature",
               "in [0, 2] m")  # fmt: skip
        _check(isinstance(self.sees_robot_target, bool), f"{key}.sees_robot_target", "must be true or false")
        _check(0 <= self.hesitation_distance <= 1.0, f"{key}.hesitation_distance", "in [0, 1] m (0: no hesitation)")
        _check(0.1 <= self.reaction_time_s <= 1.5, f"{key}.reaction_time_s", "in [0.1, 1.5] s")
        _check(0 <= self.reaction_time_sigma <= 1.0, f"{key}.reaction_time_sigma", "in [0, 1] (log-sd)")
        _check(0 <= self.switch_probability <= 1, f"{key}.switch_probability", "in [0, 1]")
        _check(self.hesitation_max_s > 0, f"{key}.hesitation_max_s", "must be > 0 s")
        _check(0 <= self.partner_wait_s <= 10.0, f"{key}.partner_wait_s", "in [0, 10] s (0: no wait)")
        _check(self.grip in ("stipe", "cap"), f"{key}.grip", "must be 'stipe' or 'cap'")
        _check(self.arm_motion in ARM_MOTIONS, f"{key}.arm_motion", f"must be one of {ARM_MOTIONS}")
        if self.arm_motion == "cmu":
            root = self.ResolvedMocapRoot()
            _check((root / "train").is_dir(), f"{key}.mocap_root", f"no train/ folder under {root}")
            for action in self.mocap_actions:
                _check((root / "train" / action).is_dir(), f"{key}.mocap_actions", f"no clips for {action!r} in {root}/train")
        self.crate.validate(f"{key}.crate")


PREDICTOR_KINDS = ("constant_velocity", "zero_velocity", "oracle", "astgcn")


@dc.dataclass
class PredictorConfig:
    """Which operator-motion predictor feeds the planner."""

    kind: str = "constant_velocity"
    rate_hz: float = 25.0
    frame_dt: float = 0.04  # spacing of observed and predicted frames [s]
    history: int = 10  # observed frames
    horizon: int = 25  # predicted frames (25 x 40 ms = 1 s)
    weights: str = ""  # model folder of a learned predictor (package://hrc_planner/... or a path)

    def validate(self, key: str) -> None:
        _check(self.kind in PREDICTOR_KINDS, f"{key}.kind", f"must be one of {PREDICTOR_KINDS}")
        _check(self.rate_hz > 0, f"{key}.rate_hz", "must be > 0")
        _check(self.frame_dt > 0, f"{key}.frame_dt", "must be > 0")
        _check(self.history >= 2 and self.horizon >= 1, f"{key}.history", "history>=2, horizon>=1")
        _check(self.kind != "astgcn" or bool(self.weights), f"{key}.weights", "required for astgcn")


GRASP_KINDS = ("oracle", "grconvnet")


@dc.dataclass
class GraspSourceConfig:
    """Where grasp candidates come from."""

    kind: str = "oracle"
    rate_hz: float = 2.0
    weights: str = ""  # detector model folder (package://hrc_planner/... or a path)
    opening_margin: float = 0.012  # jaw opening beyond the stipe diameter [m]
    # Grip point along the stipe, as the fraction of its length from the base (upper-middle).
    grip_fraction: float = 0.62
    # The learned detector only (kind grconvnet; hrc_planner.grasp.matching):
    full_frame: bool = False  # the network reads the whole camera frame at its resolution
    top_k: int = 30  # most detections per frame
    min_quality: float = 0.2  # least detection quality
    # Accepted grasp points along the visible stipe (fractions from the bag), and the most
    # distance of a detection from a stipe axis [m] and angle of its jaws off the stipe [deg].
    grip_band: list[float] = dc.field(default_factory=lambda: [0.4, 0.85])
    match_distance: float = 0.02
    max_angle_deg: float = 35.0
    # Turns of a detected grasp about its stipe offered after the network's own approach (0)
    # [deg]: one view does not show the roll about the stipe (hrc_planner.grasp.matching).
    rolls_deg: list[float] = dc.field(default_factory=lambda: [0.0])
    # What the rolls turn from: "camera" (the network's approach), "below" (straight up at the
    # stipe) or "both" (the camera's, then from below).
    roll_reference: str = "camera"
    max_reach: float = 0.82  # most distance from the arm's shoulder to a grasp [m]
    hold_s: float = 3.0  # a mushroom's candidates outlive the last frame that showed it [s]

    def validate(self, key: str) -> None:
        _check(self.kind in GRASP_KINDS, f"{key}.kind", f"must be one of {GRASP_KINDS}")
        _check(self.rate_hz > 0, f"{key}.rate_hz", "must be > 0")
        _check(self.kind != "grconvnet" or bool(self.weights), f"{key}.weights", "required")
        _check(0 <= self.opening_margin <= 0.04, f"{key}.opening_margin", "in [0, 0.04] m")
        _check(0.3 <= self.grip_fraction <= 0.85, f"{key}.grip_fraction", "in [0.3, 0.85]")
        _check(self.top_k >= 1, f"{key}.top_k", "must be >= 1")
        _check(0 <= self.min_quality <= 1, f"{key}.min_quality", "in [0, 1]")
        _check(len(self.grip_band) == 2 and 0 <= self.grip_band[0] < self.grip_band[1] <= 1,
               f"{key}.grip_band", "[lo, hi] with 0 <= lo < hi <= 1")  # fmt: skip
        _check(0 < self.match_distance <= 0.05, f"{key}.match_distance", "in (0, 0.05] m")
        _check(0 < self.max_angle_deg <= 90, f"{key}.max_angle_deg", "in (0, 90]")
        _check(0 < self.max_reach <= 1.2, f"{key}.max_reach", "in (0, 1.2] m")
        _check(self.hold_s >= 0, f"{key}.hold_s", "must be >= 0")
        _check(bool(self.rolls_deg) and self.rolls_deg[0] == 0 and all(abs(r) <= 180 for r in self.rolls_deg),
               f"{key}.rolls_deg", "must start with 0 (the reference approach), each within +-180")  # fmt: skip
        _check(self.roll_reference in ("camera", "below", "both"), f"{key}.roll_reference",
               "must be camera, below or both")  # fmt: skip


@dc.dataclass
class ControllerConfig:
    """Joint tracking (implicit PD in the plant) and the force-limited gripper."""

    kp: list[float] = dc.field(default_factory=lambda: [800, 800, 600, 600, 250, 200, 100])
    damping_ratio: float = 1.0
    # Hard limit on the commanded finger force [N]; the grip policy sets each mushroom's
    # setpoint below it (`grip_policy:`), the planner's `grip_force_n` where it has none.
    grip_force_limit_n: float = 30.0
    # Finger PD gains on the (ramped) finger reference [N/m], [N s/m]: an explicit loop at the
    # plant step, stable for the Panda's 15 g fingers at 2 ms (control/grip_controller.py;
    # the station checks them for the plant's step and the fingers' mass).
    finger_kp: float = 2000.0
    finger_kd: float = 6.0
    closing_speed: float = 0.05  # speed of the closing reference [m/s]
    opening_speed: float = 0.05  # speed of the reference toward the set opening [m/s] (a step kicks a held stipe)
    # Inverse-dynamics feed-forward of the planned arm acceleration, added to the PD torques.
    feedforward: bool = True

    def validate(self, key: str) -> None:
        _check(len(self.kp) == 7 and min(self.kp) > 0, f"{key}.kp", "needs 7 gains > 0")
        _check(self.damping_ratio > 0, f"{key}.damping_ratio", "must be > 0")
        _check(self.grip_force_limit_n > 0, f"{key}.grip_force_limit_n", "must be > 0")


@dc.dataclass
class VisualizationConfig:
    publish_period: float = 1.0 / 30.0  # Meshcat frame period [s]
    show_contact_forces: bool = False


@dc.dataclass
class Scenario:
    """A complete collaborative workcell."""

    random_seed: int = 0
    simulation_duration: float = 60.0  # [s]
    # The collaboration policy (one of POLICIES), which sets the predictor and planner blocks
    # (see ApplyPolicy); "" keeps those blocks as written.
    policy: str = ""
    plant_config: MultibodyPlantConfig = dc.field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=0.002, discrete_contact_approximation="sap"
        )
    )
    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(target_realtime_rate=0.0, publish_every_time_step=False)
    )
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    shelf: ShelfConfig = dc.field(default_factory=ShelfConfig)
    mushrooms: MushroomsConfig = dc.field(default_factory=MushroomsConfig)
    crate: CrateConfig = dc.field(default_factory=CrateConfig)
    operator: OperatorConfig = dc.field(default_factory=OperatorConfig)
    camera: CameraConfig = dc.field(default_factory=CameraConfig)
    predictor: PredictorConfig = dc.field(default_factory=PredictorConfig)
    grasp: GraspSourceConfig = dc.field(default_factory=GraspSourceConfig)
    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    damage: DamageConfig = dc.field(default_factory=DamageConfig)
    breakaway: BreakawayConfig = dc.field(default_factory=BreakawayConfig)
    grip_policy: GripPolicyConfig = dc.field(default_factory=GripPolicyConfig)
    operator_contact: OperatorContactConfig = dc.field(default_factory=OperatorContactConfig)
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)
    # Mushrooms at rest in the crates out of the contact solve until something comes in (sim/sleeping.py).
    sleep: SleepConfig = dc.field(default_factory=SleepConfig)

    def validate(self) -> None:
        _check(self.simulation_duration >= 0, "simulation_duration", "must be >= 0")
        _check(self.policy == "" or self.policy in POLICIES, "policy", f"must be one of {POLICIES} or empty")
        _check(
            self.plant_config.time_step > 0, "plant_config.time_step", "must be > 0 (discrete plant)"
        )
        for name in ("robot", "shelf", "mushrooms", "crate", "operator", "predictor", "grasp", "planner",
                     "controller", "damage", "breakaway", "grip_policy", "operator_contact", "sleep"):  # fmt: skip
            try:
                getattr(self, name).validate(name)
            except ValueError as e:
                raise ScenarioError(str(e)) from None
        _check(
            self.planner.grip_force_n <= self.controller.grip_force_limit_n, "planner.grip_force_n",
            "must be at most controller.grip_force_limit_n",
        )
        _check(self.camera.width >= 16 and self.camera.height >= 16, "camera.width", "too small")
        _check(
            self.grasp.kind != "grconvnet" or self.camera.depth,
            "camera.depth",
            "the grconvnet grasp source needs a depth camera",
        )
        model = ResolveModelPath(self.robot.model)
        _check(model.exists(), "robot.model", f"file not found: {model}")
        for key, rel in (("predictor.weights", self.predictor.weights),
                         ("grasp.weights", self.grasp.weights)):  # fmt: skip
            if rel:
                path = ResolveModelPath(rel)
                _check(path.exists(), key, f"not found: {path}")


# Who does what: the operator alone, or the robot beside them planning on the operator's
# current pose (reactive), on a constant-velocity extrapolation, on the learned predictor, or on
# the operator's true future (an upper bound).
POLICIES = ("manual", "reactive", "constant_velocity", "astgcn", "oracle")
ASTGCN_PICKING_WEIGHTS = "package://hrc_planner/weights/astgcn_picking"


def ApplyPolicy(scenario: "Scenario", policy: Optional[str] = None) -> "Scenario":
    """A copy of `scenario` with its policy (or `policy`, which then becomes the scenario's)
    applied to the predictor and planner blocks:

    - manual: the robot stays at home (planner.enabled false) and the operator picks the whole
      shelf (operator.zone_x_max unbounded);
    - reactive: predictor zero_velocity (the current pose held over the horizon);
    - constant_velocity, oracle: that predictor;
    - astgcn: the learned predictor (the picking weights unless astgcn weights are set).
    """
    out = copy.deepcopy(scenario)
    if policy is not None:
        out.policy = policy
    p = out.policy
    if p == "":
        return out
    if p not in POLICIES:
        raise ScenarioError(f"policy: unknown {p!r}; one of {POLICIES}")
    out.planner.enabled = p != "manual"
    if p == "manual":
        out.operator.zone_x_max = math.inf
    elif p == "reactive":
        out.predictor.kind = "zero_velocity"
    elif p == "astgcn":
        if out.predictor.kind != "astgcn" or not out.predictor.weights:
            out.predictor.weights = ASTGCN_PICKING_WEIGHTS
        out.predictor.kind = "astgcn"
    else:
        out.predictor.kind = p
    return out


def SeedScenario(scenario: "Scenario", seed: int) -> "Scenario":
    """A copy of `scenario` with one seed for the mushroom placement (seed), the operator
    (seed + 1) and the run's noise (seed)."""
    out = copy.deepcopy(scenario)
    out.random_seed = int(seed)
    out.mushrooms.seed = int(seed)
    out.operator.seed = int(seed) + 1
    return out


# ---------------------------------------------------------------------------------------------
# Loading


class _TagTolerantLoader(yaml.SafeLoader):
    """Reads Drake's tagged YAML (`!Rpy`, `!UniformVector`, ...) as plain mappings."""


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        return {"__tag__": tag_suffix, **loader.construct_mapping(node, deep=True)}
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)

# Limits of a scenario document: its size, and the number of nodes it has once every alias
# is expanded (a few nested aliases can otherwise stand for billions of nodes).
MAX_YAML_CHARS = 1_000_000
MAX_YAML_NODES = 100_000


def _ExpandedNodes(node, limit: int) -> int:
    """Nodes under `node` with aliases expanded, counted on the composed graph (each distinct
    node once), so the count stops at a little over `limit` however large the expansion."""
    sizes: dict[int, int] = {}

    def size(n) -> int:
        key = id(n)
        if key in sizes:
            if sizes[key] < 0:
                raise ScenarioError("an alias refers to a node that contains it (recursive alias)")
            return sizes[key]
        sizes[key] = -1
        total = 1
        if isinstance(n, yaml.SequenceNode):
            for child in n.value:
                total = min(total + size(child), limit + 1)
        elif isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                total = min(total + size(k) + size(v), limit + 1)
        sizes[key] = total
        return total

    return size(node)


def _LoadYaml(text: str):
    """Parses one YAML document with the scenario limits (size, alias expansion, nesting).

    Raises:
        ScenarioError (without the file name, which the caller adds).
    """
    if len(text) > MAX_YAML_CHARS:
        raise ScenarioError(f"{len(text)} characters, more than the {MAX_YAML_CHARS} a scenario may have")
    loader = None
    try:
        loader = _TagTolerantLoader(text)  # checks the characters: a ReaderError is a YAMLError
        node = loader.get_single_node()
        if node is None:
            return None
        if _ExpandedNodes(node, MAX_YAML_NODES) > MAX_YAML_NODES:
            raise ScenarioError(
                f"its aliases expand to more than {MAX_YAML_NODES} nodes; write the values out"
            )
        return loader.construct_document(node)
    except yaml.YAMLError as e:
        raise ScenarioError(f"not valid YAML: {' '.join(str(e).split())}") from None
    except RecursionError:
        raise ScenarioError("nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def CheckMushroomPlacement(scenario: "Scenario") -> None:
    """Raises a ScenarioError naming mushrooms.count when the mushrooms of `scenario` (with
    its seed) do not all fit on the shelf, and how many do."""
    import re

    from hrc_planner.sim.workcell import PlacementError, SampleMushrooms

    try:
        SampleMushrooms(scenario.shelf, scenario.mushrooms)
    except PlacementError as e:
        fit = re.search(r"placed only (\d+)", str(e))
        if fit is None:
            raise ScenarioError(f"mushrooms.count: {e}") from None
        raise ScenarioError(
            f"mushrooms.count: {scenario.mushrooms.count} do not fit on the shelf; at most "
            f"{fit.group(1)} fit with mushrooms.seed {scenario.mushrooms.seed} (or lower "
            "mushrooms.min_spacing, or widen mushrooms.x_range, height_fraction or azimuth_deg)"
        ) from None


def _field_types(cls) -> dict[str, object]:
    if dc.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        return {f.name: hints[f.name] for f in dc.fields(cls)}
    fields = getattr(cls, "__fields__", None)  # pydrake-bound config structs
    if fields is not None:
        return {f.name: f.type for f in fields}
    return {}


def _check_tree(schema, data, key: str) -> None:
    """Names the dotted key of the first unknown field or wrongly typed value."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin is typing.Union:  # Optional[X]
        if data is None:
            return
        schema = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(schema), typing.get_args(schema)
    if schema is float:
        ok = isinstance(data, (int, float)) and not isinstance(data, bool)
        _check(ok and math.isfinite(float(data)), key, f"expected a finite number, got {Excerpt(data)}")
    elif schema is int:
        _check(isinstance(data, int) and not isinstance(data, bool), key, f"expected an integer, got {Excerpt(data)}")
    elif schema is bool:
        _check(isinstance(data, bool), key, f"expected true/false, got {Excerpt(data)}")
    elif schema is str:
        _check(isinstance(data, str), key, f"expected a string, got {Excerpt(data)}")
    elif origin is list:
        _check(isinstance(data, list), key, f"expected a list, got {Excerpt(data)}")
        for i, item in enumerate(data):
            _check_tree(args[0], item, f"{key}[{i}]")
    elif _field_types(schema):
        _check(isinstance(data, dict), key or "scenario", f"expected a mapping, got {Excerpt(data)}")
        fields = _field_types(schema)
        for name, value in data.items():
            if name == "__tag__":
                continue
            label = name if isinstance(name, str) and len(name) <= 60 else Excerpt(name, 60)
            _check(name in fields, f"{key}.{label}" if key else label, "unknown key")
            _check_tree(fields[name], value, f"{key}.{name}" if key else name)


def LoadScenario(
    *,
    filename: Optional[Union[str, Path]] = None,
    scenario_name: Optional[str] = None,
    scenario_text: str = "{}",
) -> Scenario:
    """Loads and validates a scenario.

    Args:
        filename: a YAML file of named scenarios; defaults to systems/shiitake_bench.yaml.
        scenario_name: which scenario in the file; defaults to the file's first one.
        scenario_text: YAML layered over the loaded scenario (e.g. "{simulation_duration: 5}").
    Raises:
        ScenarioError naming the file, the scenario and the offending key.
    """
    path = Path(filename) if filename is not None else DEFAULT_SCENARIO_FILE
    where = str(path)
    try:
        if not path.exists():
            raise ScenarioError(f"scenario file not found: {path}")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ScenarioError(f"cannot read the file ({e})") from None
        raw = _LoadYaml(text)
        if not isinstance(raw, dict) or not raw:
            raise ScenarioError("expected a mapping of scenario names to scenarios")
        names = [k for k in raw if not str(k).startswith(".")]  # ".name" keys hold anchors
        if scenario_name is None:
            if not names:
                raise ScenarioError("no scenario in the file (only '.' keys)")
            scenario_name = names[0]
        if scenario_name not in raw:
            raise ScenarioError(f"no scenario named {Excerpt(scenario_name)}; the file has {Excerpt(names)}")
        where = f"{path} [{scenario_name}]"
        _check_tree(Scenario, raw[scenario_name] or {}, "")
        where_text = f"{where} + scenario_text"
        try:
            overlay = _LoadYaml(scenario_text) or {}
            _check_tree(Scenario, overlay, "")
        except ScenarioError as e:
            raise ScenarioError(f"{where_text}: {e}") from None
        try:
            scenario = yaml_load_typed(
                schema=Scenario, filename=str(path), child_name=scenario_name
            )
            scenario = yaml_load_typed(schema=Scenario, data=scenario_text, defaults=scenario)
        except (RuntimeError, ValueError, TypeError) as e:
            raise ScenarioError(str(e)) from e
        scenario = ApplyPolicy(scenario)  # an unknown policy raises, naming the key
        scenario.validate()
        CheckMushroomPlacement(scenario)
        return scenario
    except ScenarioError as e:
        if str(e).startswith(str(path)):
            raise
        raise ScenarioError(f"{where}: {e}") from None
