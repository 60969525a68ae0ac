"""Procedural geometry of the workcell: grow shelf, cultivation bags, shiitake, crates.

World frame W: z up, the shelf's front plane at y = 0, people and the robot at y < 0.

The pure part (no Drake) lays out the bags (`BagLayout`) and places the mushrooms by seed
(`SampleMushrooms`): each shiitake fruits from the front half of a bag's side, its stipe along
the bag's outward surface normal tilted upward, its cap an ellipsoid whose gill plane ends the
visible stipe. A `MushroomSpec` knows its graspable stipe segment and returns grasp frames in
the `GraspCandidate` convention (origin on the stipe axis, +z approach, +y jaw closing axis,
+x along the stipe, so jaws close across the stipe and never on the cap).

The Drake part writes SDFormat text for each piece (`MakeShelfSdf`, `MakeShiitakeSdf`,
`MakeCrateSdf`) and `AddWorkcell` adds them all to a plant. Mushrooms are free bodies held to
their bag by a weld constraint that the simulation releases when the stipe is picked
(`mount="constraint"`), or rigidly welded (`mount="weld"`, for rendering), or free. A simulation
may hold them by locking their free joints instead (`Workcell.Anchor`, per Context): rigid where
the constraint gives a little, and left out of SAP's solve (a locked joint's six velocities are
not unknowns of the contact problem; 14 mushrooms are 84 of the default plant's 93), until
`Workcell.Release` lets one go.

Frames: M, a mushroom's frame: origin on the stipe axis `embed` inside the bag surface, +z along
the stipe toward the cap, +x perpendicular to the stipe in the vertical plane (pointing up),
+y = z x x (horizontal, tangent to the bag).
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads ShelfConfig's and
# CrateConfig's field types (scenario blocks).

import dataclasses as dc
import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from hrc_planner.mushroom import (  # noqa: F401  (the mushroom model, re-exported)
    CAP_THICKNESS_RATIO, COLOURS, STIPE_EMBED, CalcShiitakeMassProperties, MakeShiitakeSdf,
    MushroomFrame, MushroomSpec, MushroomsConfig, _Check, SdfAt, SdfBox, SdfCollision, SdfContact,
    SdfVisual, ShiitakeMaterial,
)


@dc.dataclass
class ShelfConfig:
    """The grow shelf with upright cultivation bags (see hrc_planner.sim.workcell)."""

    origin_xyz: list[float] = dc.field(default_factory=lambda: [-0.55, 0.0, 0.0])
    length: float = 1.8  # along +x [m]
    depth: float = 0.45  # along +y [m]
    board_heights: list[float] = dc.field(default_factory=lambda: [0.80, 1.30])
    bags_per_board: int = 6
    bag_radius: float = 0.10
    bag_height: float = 0.32
    # Bag front surfaces relative to the shelf's front plane (y = origin y); negative values
    # stand the bags forward, overhanging the board edge toward the aisle, as pickers set them.
    bag_front_y: float = -0.04

    def validate(self, key: str) -> None:
        _Check(-0.15 <= self.bag_front_y <= 0.2, f"{key}.bag_front_y", "must be in [-0.15, 0.2] m")
        _Check(len(self.origin_xyz) == 3, f"{key}.origin_xyz", "needs 3 numbers")
        _Check(self.length > 0 and self.depth > 0, f"{key}.length", "shelf size must be > 0")
        _Check(len(self.board_heights) >= 1, f"{key}.board_heights", "needs at least one board")
        _Check(self.bags_per_board >= 1, f"{key}.bags_per_board", "must be >= 1")
        _Check(0.03 <= self.bag_radius <= 0.2, f"{key}.bag_radius", "must be in [0.03, 0.2] m")
        _Check(0.1 <= self.bag_height <= 0.6, f"{key}.bag_height", "must be in [0.1, 0.6] m")
        gaps = [b - a for a, b in zip(self.board_heights, self.board_heights[1:])]
        _Check(
            all(g > self.bag_height + 0.02 for g in gaps),
            f"{key}.board_heights",
            "boards must be further apart than the bag height",
        )


@dc.dataclass
class CrateConfig:
    """An open crate; `xyz` is the centre of its top rim."""

    xyz: list[float] = dc.field(default_factory=lambda: [1.20, -0.45, 0.55])
    size: list[float] = dc.field(default_factory=lambda: [0.30, 0.22, 0.12])  # outer [m]

    def validate(self, key: str) -> None:
        _Check(len(self.xyz) == 3, f"{key}.xyz", "needs 3 numbers")
        _Check(len(self.size) == 3 and min(self.size) > 0.03, f"{key}.size", "needs 3 sizes > 0.03")


# Shape details the scenario does not set.
BOARD_THICKNESS = 0.025  # [m]
POST_WIDTH = 0.04  # [m]
SHELF_HEADROOM = 0.10  # posts reach this far above the top bag [m]
CAP_CLEARANCE = 0.004  # between a cap and any bag, board or other cap [m]
CRATE_WALL = 0.008  # [m]
MAX_TRIES_PER_MUSHROOM = 400
FREE_BODY_ANGULAR_DAMPING = 2e-4  # of each mushroom's free joint [N m s]

class PlacementError(ValueError):
    """The mushrooms asked for do not fit on the bags; names the setting to change."""


# ---------------------------------------------------------------------------------------------
# Pure geometry


@dc.dataclass(frozen=True)
class BagSpec:
    """One upright cultivation bag (a cylinder standing on a board).

    Attributes:
        index: position in `BagLayout`'s list.
        board: index of the board it stands on.
        p_WB: centre of the bag's bottom face in world [3] [m].
        radius, height: [m].
    """

    index: int
    board: int
    p_WB: np.ndarray
    radius: float
    height: float

    @property
    def name(self) -> str:
        return f"bag_{self.index:02d}"


def BagLayout(shelf: ShelfConfig) -> list[BagSpec]:
    """The bags of `shelf`: `bags_per_board` on every board, evenly pitched along x, their
    front surfaces at `shelf.bag_front_y` from the shelf's front plane. Board by board, then +x."""
    x0, y0, z0 = shelf.origin_xyz
    pitch = shelf.length / shelf.bags_per_board
    bags = []
    for b, z_board in enumerate(shelf.board_heights):
        for k in range(shelf.bags_per_board):
            p = np.array([x0 + (k + 0.5) * pitch, y0 + shelf.bag_front_y + shelf.bag_radius, z0 + z_board])
            bags.append(BagSpec(len(bags), b, p, shelf.bag_radius, shelf.bag_height))
    return bags


def PostCentres(shelf: ShelfConfig) -> list[tuple[float, float]]:
    """(x, y) of the shelf's posts [m]: four corners and one mid-length at the back, so that
    the front stays open between the ends."""
    x0, y0, _ = shelf.origin_xyz
    h = POST_WIDTH / 2
    xs_front = (x0 + h, x0 + shelf.length - h)
    xs_back = (x0 + h, x0 + shelf.length / 2, x0 + shelf.length - h)
    return [(x, y0 + h) for x in xs_front] + [(x, y0 + shelf.depth - h) for x in xs_back]


def _Lerp(lo_hi: Sequence[float], u: float) -> float:
    return float(lo_hi[0] + u * (lo_hi[1] - lo_hi[0]))


def _CapFits(spec: MushroomSpec, bags: list[BagSpec], shelf: ShelfConfig, placed) -> bool:
    rim = spec.CapRimPoints()
    boards = sorted(shelf.origin_xyz[2] + z for z in shelf.board_heights)
    for bag in bags:
        # Radial distance of the rim points from the bag's axis, where they are at its height.
        d = np.linalg.norm(rim[:, :2] - bag.p_WB[:2], axis=1)
        z = rim[:, 2] - bag.p_WB[2]
        inside = (d < bag.radius + CAP_CLEARANCE) & (z > -CAP_CLEARANCE) & (z < bag.height + CAP_CLEARANCE)
        if inside.any():
            return False
    for x, y in PostCentres(shelf):
        reach = POST_WIDTH / 2 + CAP_CLEARANCE
        if ((np.abs(rim[:, 0] - x) < reach) & (np.abs(rim[:, 1] - y) < reach)).any():
            return False
    # Under the next board up, above the board below.
    z_board = bags[spec.bag].p_WB[2]
    above = [z for z in boards if z > z_board + 1e-6]
    if above and rim[:, 2].max() > above[0] - BOARD_THICKNESS - CAP_CLEARANCE:
        return False
    if rim[:, 2].min() < z_board + CAP_CLEARANCE:
        return False
    for other in placed:
        gap = np.linalg.norm(spec.p_WCap - other.p_WCap)
        if gap < 0.5 * (spec.cap_diameter + other.cap_diameter) + CAP_CLEARANCE:
            return False
    return True


def SampleMushrooms(
    shelf: ShelfConfig, config: MushroomsConfig, seed: Optional[int] = None
) -> list[MushroomSpec]:
    """Places `config.count` shiitake on the bags of `shelf`, reproducibly for a seed.

    Each mushroom picks a bag (uniformly among those whose front lies in `config.x_range`), a
    root azimuth within +-`azimuth_deg` of -y, a root height in `height_fraction` of the bag,
    an elevation in `elevation_deg`, a cap diameter, and a stipe diameter and length that grow
    with the cap (larger fruit bodies have thicker stipes). A draw is rejected when its cap
    would touch a bag, a board or another cap, leaves `x_range`, or comes closer than
    `min_spacing` to another cap centre.

    Args:
        shelf, config: the scenario's shelf and mushroom settings.
        seed: overrides `config.seed`.
    Returns:
        The mushrooms, ids 0..count-1.
    Raises:
        PlacementError: when they cannot all be placed.
    """
    rng = np.random.default_rng(config.seed if seed is None else seed)
    bags = BagLayout(shelf)
    x_lo, x_hi = config.x_range
    usable = [b for b in bags if x_lo <= b.p_WB[0] <= x_hi]
    if not usable:
        raise PlacementError(f"mushrooms.x_range {config.x_range} contains no bag centre")
    az_max = math.radians(config.azimuth_deg)
    placed: list[MushroomSpec] = []
    for i in range(config.count):
        for _ in range(MAX_TRIES_PER_MUSHROOM):
            bag = usable[int(rng.integers(len(usable)))]
            azimuth = float(rng.uniform(-az_max, az_max))
            elevation = math.radians(_Lerp(config.elevation_deg, rng.uniform()))
            height = _Lerp(config.height_fraction, rng.uniform()) * bag.height
            size = float(rng.uniform())
            follow = lambda size=size: float(np.clip(size + rng.normal(0.0, 0.2), 0.0, 1.0))  # noqa: E731
            cap_d = _Lerp(config.cap_diameter, size)
            stipe_d = _Lerp(config.stipe_diameter, follow())
            stipe_l = _Lerp(config.stipe_length, follow())
            cap_t = cap_d * _Lerp(CAP_THICKNESS_RATIO, rng.uniform())
            R_WM = MushroomFrame(azimuth, elevation)
            n = R_WM @ np.array([0.0, 0.0, 1.0])
            radial = np.array([math.sin(azimuth), -math.cos(azimuth), 0.0])
            p_WM = bag.p_WB + (bag.radius * radial) + np.array([0.0, 0.0, height]) - STIPE_EMBED * n
            spec = MushroomSpec(
                id=i, bag=bag.index, R_WM=R_WM, p_WM=p_WM, cap_diameter=cap_d,
                cap_thickness=cap_t, stipe_diameter=stipe_d, stipe_length=stipe_l,
                elevation=elevation, azimuth=azimuth,
            )  # fmt: skip
            if not x_lo <= spec.p_WCap[0] <= x_hi:
                continue
            if any(np.linalg.norm(spec.p_WCap - o.p_WCap) < config.min_spacing for o in placed):
                continue
            if _CapFits(spec, bags, shelf, placed):
                placed.append(spec)
                break
        else:
            raise PlacementError(
                f"placed only {len(placed)} of mushrooms.count={config.count} on "
                f"{len(usable)} bags; lower mushrooms.count or mushrooms.min_spacing, or widen "
                "mushrooms.x_range / height_fraction / azimuth_deg"
            )
    return placed


# ---------------------------------------------------------------------------------------------
# Model text (SDFormat 1.9 with Drake extensions)


def MakeShelfSdf(shelf: ShelfConfig) -> str:
    """SDFormat text of the static grow shelf: boards, posts and the bags (`bag_NN`), all on
    one link `grow_shelf` whose frame is the world frame."""
    x0, y0, z0 = shelf.origin_xyz
    L, D = shelf.length, shelf.depth
    bags = BagLayout(shelf)
    top = z0 + max(shelf.board_heights) + shelf.bag_height + SHELF_HEADROOM
    parts = []
    for b, z in enumerate(shelf.board_heights):
        pose = SdfAt(x0 + L / 2, y0 + D / 2, z0 + z - BOARD_THICKNESS / 2)
        size = (L, D, BOARD_THICKNESS)
        parts.append(SdfCollision(f"board_{b}", pose, SdfBox(size)))
        parts.append(SdfVisual(f"board_{b}_visual", pose, SdfBox(size), "board"))
    w = POST_WIDTH
    for i, (x, y) in enumerate(PostCentres(shelf)):
        pose = SdfAt(x, y, z0 + top / 2)
        parts.append(SdfCollision(f"post_{i}", pose, SdfBox((w, w, top))))
        parts.append(SdfVisual(f"post_{i}_visual", pose, SdfBox((w, w, top)), "post"))
    for bag in bags:
        cyl = f"<cylinder><radius>{bag.radius:.6g}</radius><length>{bag.height:.6g}</length></cylinder>"
        pose = SdfAt(bag.p_WB[0], bag.p_WB[1], bag.p_WB[2] + bag.height / 2)
        parts.append(SdfCollision(bag.name, pose, cyl))
        parts.append(SdfVisual(f"{bag.name}_visual", pose, cyl, "bag"))
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        '  <model name="grow_shelf">\n    <static>true</static>\n    <link name="grow_shelf">\n'
        + "".join(parts)
        + "    </link>\n  </model>\n</sdf>\n"
    )


def MakeCrateSdf(crate: CrateConfig, name: str = "crate") -> str:
    """SDFormat text of an open crate on a stand down to the floor (z = 0). The body frame is
    the centre of the top rim; the caller welds it to the world at `crate.xyz`."""
    sx, sy, sz = crate.size
    t = CRATE_WALL
    parts = []

    def add(part: str, centre, size, colour: str) -> None:
        parts.append(SdfCollision(f"{name}_{part}", SdfAt(*centre), SdfBox(size)))
        parts.append(SdfVisual(f"{name}_{part}_visual", SdfAt(*centre), SdfBox(size), colour))

    add("bottom", (0, 0, -sz + t / 2), (sx, sy, t), "crate")
    add("wall_xn", (-sx / 2 + t / 2, 0, -sz / 2), (t, sy, sz), "crate")
    add("wall_xp", (sx / 2 - t / 2, 0, -sz / 2), (t, sy, sz), "crate")
    add("wall_yn", (0, -sy / 2 + t / 2, -sz / 2), (sx - 2 * t, t, sz), "crate")
    add("wall_yp", (0, sy / 2 - t / 2, -sz / 2), (sx - 2 * t, t, sz), "crate")
    stand = crate.xyz[2] - sz
    if stand > 0.01:
        add("stand", (0, 0, -sz - stand / 2), (0.7 * sx, 0.7 * sy, stand), "stand")
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        f'  <model name="{name}">\n    <link name="{name}">\n'
        f"      <inertial><pose>0 0 {-sz / 2:.6g} 0 0 0</pose><mass>2.0</mass><inertia><ixx>0.03</ixx>"
        "<iyy>0.04</iyy><izz>0.05</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>\n"
        + "".join(parts)
        + "    </link>\n  </model>\n</sdf>\n"
    )


# ---------------------------------------------------------------------------------------------
# Adding the workcell to a plant

MOUNTS = ("constraint", "weld", "free")


@dc.dataclass
class Workcell:
    """What `AddWorkcell` added to the plant.

    Attributes:
        shelf: model instance of the grow shelf (static).
        crates: model instance of each crate, by name.
        mushrooms: the placed mushrooms, in id order.
        mushroom_instances: their model instances, in id order.
        mushroom_bodies: the `shiitake` body of each, in id order (BodyIndex).
        attachments: per mushroom, the weld constraint holding it to its bag
            (MultibodyConstraintId; mount "constraint" only, else empty).
        bags: the bag layout.
        free_joints: per mushroom, its free joint (mounts "constraint" and "free", else empty).
    """

    shelf: object
    crates: dict
    mushrooms: list[MushroomSpec]
    mushroom_instances: list
    mushroom_bodies: list
    attachments: list
    bags: list[BagSpec]
    free_joints: list = dc.field(default_factory=list)

    def Anchor(self, plant, context) -> None:
        """Holds every mushroom whose weld constraint is active in `context` by locking its free
        joint instead (the constraint off): where it is, rigidly, its velocities out of the
        contact solve. Only for mount "constraint"; a plant without them is left alone."""
        for constraint, joint in zip(self.attachments, self.free_joints):
            if plant.GetConstraintActiveStatus(context, constraint):
                plant.SetConstraintActiveStatus(context, constraint, False)
                joint.Lock(context)

    def Release(self, plant, context, i: int) -> None:
        """Lets mushroom i go from its bag in `context`: its weld constraint off and its free
        joint unlocked (held either way, or by `Anchor`)."""
        if self.attachments:
            plant.SetConstraintActiveStatus(context, self.attachments[i], False)
        if self.free_joints:
            self.free_joints[i].Unlock(context)


def AddWorkcell(
    plant,
    shelf: ShelfConfig,
    mushrooms: MushroomsConfig | Sequence[MushroomSpec],
    crates: dict[str, CrateConfig],
    *,
    scene_graph=None,
    parser=None,
    material: Optional[ShiitakeMaterial] = None,
    mount: str = "constraint",
    seed: Optional[int] = None,
) -> Workcell:
    """Adds the shelf with its bags, the mushrooms and the crates to an unfinalised plant.

    Args:
        plant: the MultibodyPlant (discrete, with the SAP solver, for mount "constraint").
        shelf: shelf and bag settings.
        mushrooms: the mushroom settings (placed by `SampleMushrooms`) or placed mushrooms.
        crates: crate settings by model name (e.g. {"robot_crate": ..., "operator_crate": ...}).
        scene_graph: when given, each mushroom's collisions with its own bag (its stipe is
            rooted in it) are filtered out.
        parser: a Parser for `plant`; one is made if None.
        material: mass and contact properties of the mushrooms.
        mount: "constraint" (held by a weld constraint to release at picking), "weld" (welded
            for good: for rendering) or "free" (dropped from their pose).
        seed: overrides the mushroom settings' seed.
    Returns:
        The added instances and the placed mushrooms.
    """
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.tree import QuaternionFloatingJoint

    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    if mount == "constraint" and not plant.time_step() > 0:
        raise ValueError('mount="constraint" needs a discrete plant (time_step > 0) using SAP')
    parser = parser or Parser(plant)
    if isinstance(mushrooms, MushroomsConfig):
        specs = SampleMushrooms(shelf, mushrooms, seed)
    else:
        specs = list(mushrooms)
    material = material or ShiitakeMaterial()

    (shelf_instance,) = parser.AddModelsFromString(MakeShelfSdf(shelf), "sdf")
    crate_instances = {}
    for name, crate in crates.items():
        (crate_instances[name],) = parser.AddModelsFromString(MakeCrateSdf(crate, name), "sdf")
        plant.WeldFrames(
            plant.world_frame(), plant.GetFrameByName(name, crate_instances[name]),
            RigidTransform(np.asarray(crate.xyz, float)),
        )  # fmt: skip

    # The shelf's link frame is the world frame. (Mushrooms are held to the shelf body rather
    # than to the world body: Drake 1.51 crashes on weld constraints to the world body.)
    shelf_body = plant.GetBodyByName("grow_shelf", shelf_instance)
    instances, bodies, attachments, free_joints = [], [], [], []
    for spec in specs:
        (instance,) = parser.AddModelsFromString(MakeShiitakeSdf(spec, material), "sdf")
        body = plant.GetBodyByName("shiitake", instance)
        X_WM = spec.X_WM()
        if mount == "weld":
            plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WM)
        else:
            # An explicit free joint with a little angular damping: a fruit body weighs
            # tens of grams with a rotational inertia of a few 1e-6 kg m^2, and a spin
            # picked up between the compliant pads must not grow from step to step.
            joint = plant.AddJoint(
                QuaternionFloatingJoint(
                    f"{spec.name}_free", plant.world_frame(), body.body_frame(),
                    angular_damping=FREE_BODY_ANGULAR_DAMPING,
                )
            )  # fmt: skip
            joint.SetDefaultPose(X_WM)
            free_joints.append(joint)
        if mount == "constraint":
            attachments.append(
                plant.AddWeldConstraint(shelf_body, X_WM, body, RigidTransform())
            )
        instances.append(instance)
        bodies.append(body.index())

    bags = BagLayout(shelf)
    if scene_graph is not None:
        inspector = scene_graph.model_inspector()
        bag_ids = {
            inspector.GetName(g).split("::")[-1]: g
            for g in plant.GetCollisionGeometriesForBody(shelf_body)
        }
        manager = scene_graph.collision_filter_manager()
        for spec, body_index in zip(specs, bodies):
            bag_id = bag_ids[bags[spec.bag].name]
            mushroom_ids = plant.GetCollisionGeometriesForBody(plant.get_body(body_index))
            manager.Apply(
                CollisionFilterDeclaration().ExcludeBetween(
                    GeometrySet(bag_id), GeometrySet(mushroom_ids)
                )
            )
    return Workcell(
        shelf=shelf_instance, crates=crate_instances, mushrooms=specs,
        mushroom_instances=instances, mushroom_bodies=bodies, attachments=attachments, bags=bags,
        free_joints=free_joints,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The model files in models/ are these generators' output for the default settings.

DEFAULT_SHIITAKE = dict(cap_diameter=0.055, cap_thickness=0.019, stipe_diameter=0.015, stipe_length=0.035)


def DefaultModelFiles() -> dict[str, str]:
    """Relative path under models/ -> text, for the default shelf, a medium shiitake (its frame
    M at the model origin, stipe along +z) and the default robot crate."""
    shiitake = MushroomSpec(id=0, bag=0, R_WM=np.eye(3), p_WM=np.zeros(3), **DEFAULT_SHIITAKE)
    return {
        "workcell/grow_shelf.sdf": MakeShelfSdf(ShelfConfig()),
        "shiitake/shiitake.sdf": MakeShiitakeSdf(shiitake).replace(
            '<model name="shiitake_00">', '<model name="shiitake">'
        ),
        "crate/crate.sdf": MakeCrateSdf(CrateConfig()),
    }


def WriteDefaultModelFiles(models_dir: Optional[Path] = None) -> list[Path]:
    """Writes `DefaultModelFiles()` under `models_dir` (default: the repo's models/)."""
    from hrc_planner import MODELS_DIR

    root = Path(models_dir) if models_dir is not None else MODELS_DIR
    written = []
    for rel, text in DefaultModelFiles().items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in WriteDefaultModelFiles():
        print(f"wrote {p}")
