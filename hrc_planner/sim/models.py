"""Model files of the workcell: `package://hrc_planner/...` resolution and the arm.

`models/package.xml` names the package `hrc_planner`, so every model file and directive can
refer to its neighbours as `package://hrc_planner/<folder>/<file>`; `ConfigureParser` makes a
Drake `Parser` resolve those URLs offline.

The arm is a Franka Emika Panda with a pad-tipped parallel hand (`models/panda/`), standing on
a pedestal (a static box from the floor to the arm's base).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from hrc_planner.paths import MODELS_DIR
from hrc_planner.robot import (  # noqa: F401  (re-exported for the workcell's users)
    PANDA_ARM_JOINTS, PANDA_BASE_LINK, PANDA_FINGER_BODIES, PANDA_FINGER_JOINTS, PANDA_GRASP_FRAME,
    PANDA_HAND_LINK, PANDA_MAX_OPENING, PANDA_Q_READY, PANDA_TCP_FRAME,
)

PACKAGE_NAME = "hrc_planner"
PANDA_URL = f"package://{PACKAGE_NAME}/panda/panda_arm_hand.urdf"


# The Panda's base (link0) reaches about 0.145 m behind the first joint axis.
PEDESTAL_SIZE = (0.30, 0.24)  # along the base's x and y [m]
PEDESTAL_OFFSET_X = -0.04  # of the pedestal centre, along the base's x [m]


def ConfigureParser(parser: Parser) -> Parser:
    """Registers `package://hrc_planner` (the models/ folder) with `parser`.

    Raises:
        FileNotFoundError: when models/package.xml is missing (the package was installed
            without its source checkout).
    """
    package_xml = MODELS_DIR / "package.xml"
    if not package_xml.exists():
        raise FileNotFoundError(
            f"{package_xml} not found: hrc_planner's model files live in the source checkout; "
            "install the package in editable mode (`pip install -e .`)"
        )
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(package_xml))
    return parser


def MakeParser(plant: MultibodyPlant) -> Parser:
    """A `Parser` for `plant` that resolves `package://hrc_planner/...`."""
    return ConfigureParser(Parser(plant))


def MakePedestalSdf(height: float, name: str = "pedestal") -> str:
    """SDFormat text of a pedestal box of `height` [m]; its frame is the top centre (to weld)."""
    if not height > 0.05:
        raise ValueError(f"pedestal height must be > 0.05 m, got {height}")
    sx, sy = PEDESTAL_SIZE
    return f"""<?xml version="1.0"?>
<sdf version="1.9">
  <model name="{name}">
    <link name="{name}">
      <inertial><mass>20.0</mass><inertia><ixx>1</ixx><iyy>1</iyy><izz>1</izz></inertia></inertial>
      <visual name="{name}_visual">
        <pose>0 0 {-height / 2:.6g} 0 0 0</pose>
        <geometry><box><size>{sx} {sy} {height:.6g}</size></box></geometry>
        <material><diffuse>0.35 0.37 0.40 1</diffuse></material>
      </visual>
      <collision name="{name}">
        <pose>0 0 {-height / 2:.6g} 0 0 0</pose>
        <geometry><box><size>{sx} {sy} {height:.6g}</size></box></geometry>
      </collision>
    </link>
  </model>
</sdf>
"""


@dataclass
class PandaInstances:
    """What `AddPanda` added to the plant."""

    arm: ModelInstanceIndex  # the arm and its hand (7 + 2 actuated joints)
    pedestal: ModelInstanceIndex
    X_WB: RigidTransform  # pose of the arm's base (panda_link0) in world


def AddPanda(
    plant: MultibodyPlant,
    base_xyz=(0.75, -0.50, 0.75),
    base_yaw_deg: float = 90.0,
    *,
    parser: Parser | None = None,
    model_url: str = PANDA_URL,
    with_pedestal: bool = True,
) -> PandaInstances:
    """Adds the Panda with its hand, welded to a pedestal, and sets its default configuration.

    Args:
        plant: an unfinalised plant.
        base_xyz: position of the arm's base (the bottom of panda_link0) in world [m]; its z is
            the pedestal height.
        base_yaw_deg: rotation of the base about world z [deg]; 90 turns the arm's +x
            (its forward direction at q = 0) toward world +y, the shelf.
        parser: a parser for `plant` (one is made if None).
        model_url: the arm's model file (`package://hrc_planner/...` or a path).
        with_pedestal: add the pedestal box under the base.
    Returns:
        The model instances and the base pose.
    """
    if len(base_xyz) != 3:
        raise ValueError(f"base_xyz needs 3 numbers, got {base_xyz}")
    parser = ConfigureParser(parser or Parser(plant))
    X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, math.radians(base_yaw_deg)), np.asarray(base_xyz, float))
    if model_url.startswith("package://"):
        (arm,) = parser.AddModelsFromUrl(model_url)
    else:
        (arm,) = parser.AddModels(model_url)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(PANDA_BASE_LINK, arm), X_WB)
    pedestal = None
    if with_pedestal:
        (pedestal,) = parser.AddModelsFromString(MakePedestalSdf(float(base_xyz[2])), "sdf")
        X_BP = RigidTransform([PEDESTAL_OFFSET_X, 0.0, 0.0])
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("pedestal", pedestal), X_WB @ X_BP)
    q0 = np.concatenate([PANDA_Q_READY, [PANDA_MAX_OPENING / 2] * 2])  # fingers open
    for name, q in zip(PANDA_ARM_JOINTS + PANDA_FINGER_JOINTS, q0):
        plant.GetJointByName(name, arm).set_default_positions([q])
    return PandaInstances(arm=arm, pedestal=pedestal, X_WB=X_WB)


# Link pairs whose collision geometry overlaps in the Panda's default configuration although the
# links never touch in use (franka_description's SRDF, reason "Default"); their collisions are
# filtered out like the adjacent links Drake already filters.
PANDA_DEFAULT_OVERLAPS = (
    ("panda_link5", "panda_link7"),
    ("panda_link5", "panda_hand"),
    ("panda_leftfinger", "panda_rightfinger"),
)


# Link pairs whose relative pose depends on one or two joints only and whose collision geometry
# stays at least `PANDA_NEVER_CLOSE_M` apart over those joints' whole range (franka_description's
# SRDF, reason "Never"; for this model's geometry by a sweep of those joints,
# test_never_close_link_pairs_stay_apart_over_their_joints_range). Within a few centimetres of each
# other in every configuration, they were most of the robot's pairs in every distance query and
# every linearised QP, without ever constraining a motion.
PANDA_NEVER_CLOSE = (
    (("panda_link0", "panda_link2"), ("panda_joint1", "panda_joint2")),
    (("panda_link2", "panda_link4"), ("panda_joint3", "panda_joint4")),
    (("panda_link6", "panda_hand"), ("panda_joint7",)),
)
PANDA_NEVER_CLOSE_M = 0.01


def ApplyPandaCollisionFilters(plant: MultibodyPlant, scene_graph, arm: ModelInstanceIndex) -> None:
    """Excludes collisions between the link pairs of `PANDA_DEFAULT_OVERLAPS` and
    `PANDA_NEVER_CLOSE` (after Finalize)."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    manager = scene_graph.collision_filter_manager()
    for a, b in PANDA_DEFAULT_OVERLAPS + tuple(links for links, _ in PANDA_NEVER_CLOSE):
        ga = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(a, arm))
        gb = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(b, arm))
        manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(ga), GeometrySet(gb)))

