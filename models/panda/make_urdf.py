"""Writes `panda_arm_hand.urdf` beside this file.

The Panda's kinematics, joint limits and link inertias are data (the tables below); the visual
geometry is a set of capsules laid along the arm's segments, and the collision geometry fills
each capsule with overlapping spheres (sphere pairs have closed-form distances and
penetrations; capsule-capsule contact falls back on a GJK/EPA solver that can fail on touching,
parallel capsules). The finger bodies and their compliant pads are boxes. The capsules
are specified where they are easiest to check, in the base frame at q = 0 (all joint angles
zero, arm pointing straight up), and expressed here in each link's frame. Run

    .venv/bin/python models/panda/make_urdf.py

after changing a table; `tests/test_models_panda.py` checks that the committed URDF is this
script's output.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

ARM = "panda"
HALF_PI = math.pi / 2

# name, parent, child, origin xyz [m], origin rpy [rad], lower, upper [rad], velocity [rad/s],
# acceleration [rad/s^2], effort [N m]. Franka Emika, "Robot and interface specifications"
# (Panda datasheet) and the kinematics of franka_description.
JOINTS = [
    ("panda_joint1", "panda_link0", "panda_link1", (0, 0, 0.333), (0, 0, 0), -2.8973, 2.8973, 2.1750, 15.0, 87.0),
    ("panda_joint2", "panda_link1", "panda_link2", (0, 0, 0), (-HALF_PI, 0, 0), -1.7628, 1.7628, 2.1750, 7.5, 87.0),
    ("panda_joint3", "panda_link2", "panda_link3", (0, -0.316, 0), (HALF_PI, 0, 0), -2.8973, 2.8973, 2.1750, 10.0, 87.0),
    ("panda_joint4", "panda_link3", "panda_link4", (0.0825, 0, 0), (HALF_PI, 0, 0), -3.0718, -0.0698, 2.1750, 12.5, 87.0),
    ("panda_joint5", "panda_link4", "panda_link5", (-0.0825, 0.384, 0), (-HALF_PI, 0, 0), -2.8973, 2.8973, 2.6100, 15.0, 12.0),
    ("panda_joint6", "panda_link5", "panda_link6", (0, 0, 0), (HALF_PI, 0, 0), -0.0175, 3.7525, 2.6100, 20.0, 12.0),
    ("panda_joint7", "panda_link6", "panda_link7", (0.088, 0, 0), (HALF_PI, 0, 0), -2.8973, 2.8973, 2.6100, 20.0, 12.0),
]
FLANGE_Z = 0.107  # panda_link7 -> panda_link8 (flange) [m]
HAND_YAW = -math.pi / 4  # panda_link8 -> panda_hand about z [rad]
FINGER_Z = 0.0584  # panda_hand -> finger joints [m]
FINGER_TRAVEL = 0.04  # per finger [m]; jaw opening 0..0.08 m
FINGER_VELOCITY = 0.05  # per finger [m/s]
FINGER_EFFORT = 70.0  # continuous grip force of the Franka Hand [N]
# Long, narrow fingers keep the hand body about 0.1 m away from the stipe, clear of the bag
# and of neighbouring caps (the Franka Hand's own fingers are 0.045 m long).
FINGER_LENGTH = 0.085  # finger body along the approach axis, from the finger joint [m]
PAD_Z = (FINGER_LENGTH - 0.022, FINGER_LENGTH)  # pad extent along the approach axis, finger frame [m]
PAD_X = 0.012  # pad extent along the stipe (hand x) [m]
# Fingertips narrow enough along the stipe to fit between a 2.5 cm stipe's bag and gills.
FINGER_X = 0.016  # finger body extent along the stipe (hand x) [m]
PAD_THICKNESS = 0.005  # compliant layer [m]
GRASP_Z = FINGER_Z + 0.5 * (PAD_Z[0] + PAD_Z[1])  # pad centre, hand frame [m]
TCP_Z = FINGER_Z + PAD_Z[1]  # fingertips, hand frame [m]

# Link inertias: Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, "Dynamic identification of the
# Franka Emika Panda robot with retrieval of feasible parameters using penalty-based
# optimization", IEEE RA-L 4(4), 2019. mass [kg], com [m], (ixx iyy izz ixy ixz iyz) [kg m^2].
INERTIA = {
    "panda_link0": (0.629769, (-0.041018, -0.00014, 0.049974), (0.00315, 0.00388, 0.004285, 8.2904e-7, 0.00015, 8.2299e-6)),
    "panda_link1": (4.970684, (0.003875, 0.002081, -0.04762), (0.70337, 0.70661, 0.009117, -0.000139, 0.006772, 0.019169)),
    "panda_link2": (0.646926, (-0.003141, -0.02872, 0.003495), (0.007962, 0.02811, 0.025995, -0.003925, 0.010254, 0.000704)),
    "panda_link3": (3.228604, (0.027518, 0.039252, -0.066502), (0.037242, 0.036155, 0.01083, -0.004761, -0.011396, -0.012805)),
    "panda_link4": (3.587895, (-0.05317, 0.104419, 0.027454), (0.025853, 0.019552, 0.028323, 0.007796, -0.001332, 0.008641)),
    "panda_link5": (1.225946, (-0.011953, 0.041065, -0.038437), (0.035549, 0.029474, 0.008627, -0.002117, -0.004037, 0.000229)),
    "panda_link6": (1.666555, (0.060149, -0.014117, -0.010517), (0.001964, 0.004354, 0.005433, 0.000109, -0.001158, 0.000341)),
    "panda_link7": (0.735522, (0.010517, -0.004252, 0.061597), (0.012516, 0.010027, 0.004815, -0.000428, -0.001196, -0.000741)),
    # Franka Hand (datasheet mass 0.73 kg) and fingers.
    "panda_hand": (0.73, (-0.01, 0.0, 0.03), (0.001, 0.0025, 0.0017, 0.0, 0.0, 0.0)),
    "panda_leftfinger": (0.015, (0.0, 0.01, 0.02), (2.375e-6, 2.375e-6, 7.5e-7, 0.0, 0.0, 0.0)),
    "panda_rightfinger": (0.015, (0.0, 0.01, 0.02), (2.375e-6, 2.375e-6, 7.5e-7, 0.0, 0.0, 0.0)),
}

# Capsules in the base frame at q = 0: link, end a, end b [m], radius [m], colour.
WHITE, GREY = "white", "grey"
CAPSULES = [
    ("panda_link1", (0, 0, 0.165), (0, 0, 0.333), 0.065, WHITE),
    ("panda_link2", (0, -0.06, 0.333), (0, 0.06, 0.333), 0.065, GREY),  # joint-2 housing
    ("panda_link2", (0, 0, 0.333), (0, 0, 0.52), 0.06, WHITE),
    ("panda_link3", (0, 0, 0.53), (0, 0, 0.649), 0.06, WHITE),
    ("panda_link3", (0, 0, 0.649), (0.06, 0, 0.649), 0.06, WHITE),
    ("panda_link4", (0.0825, -0.055, 0.649), (0.0825, 0.055, 0.649), 0.06, GREY),  # elbow
    ("panda_link4", (0.0825, 0, 0.649), (0.02, 0, 0.77), 0.055, WHITE),
    ("panda_link5", (0, 0, 0.77), (0, 0, 0.93), 0.045, WHITE),
    ("panda_link6", (0, -0.055, 1.033), (0, 0.055, 1.033), 0.06, GREY),  # wrist housing
    ("panda_link6", (0, 0, 1.033), (0.088, 0, 1.033), 0.05, WHITE),
    ("panda_link7", (0.088, 0, 1.06), (0.088, 0, 0.97), 0.04, GREY),
]
# The forearm (link5) and the flange (link7) run parallel, 0.088 m apart, when joint 6 is
# near zero; their radii sum to less than that, so the arm can fold its wrist straight.
# Boxes and cylinders of the base and the hand, in their own link frame.
BASE_SHAPES = [
    ("cylinder", (0, 0, 0.07), (0.08, 0.14), WHITE),  # radius, length
    ("box", (-0.09, 0, 0.045), (0.11, 0.14, 0.09), WHITE),
]
# Collision of the base and the hand: capsules (end a, end b, radius) in their link frame.
BASE_SPHERES = [((0, 0, 0.06), (0, 0, 0.14), 0.08), ((-0.1, 0, 0.05), (-0.02, 0, 0.05), 0.055)]
HAND_SPHERES = [((0, -0.075, 0.032), (0, 0.075, 0.032), 0.033), ((0, 0, 0.012), (0, 0, 0.012), 0.045)]
HAND_SHAPES = [
    ("cylinder", (0, 0, 0.005), (0.045, 0.01), GREY),
    ("box", (0, 0, 0.033), (0.06, 0.20, 0.05), WHITE),
]
COLOURS = {"white": "0.93 0.93 0.93 1", "grey": "0.25 0.25 0.27 1", "pad": "0.15 0.35 0.75 1"}

# Compliant finger pads of soft silicone rubber (Shore A about 20-30: Young's modulus about
# 0.5-1.5 MPa); the pad trials in hrc_planner/control/README.md chose the modulus.
PAD_HYDROELASTIC_MODULUS = 1.0e6  # [Pa]
PAD_DISSIPATION = 5.0  # Hunt-Crossley [s/m]
PAD_MU = (1.0, 0.8)  # static, dynamic friction of rubber on mushroom tissue


def _Rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _RpyToMatrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cp, sp = math.cos(p), math.sin(p)
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return _Rz(y) @ Ry @ _Rx(r)


def _MatrixToRpy(R: np.ndarray) -> tuple[float, float, float]:
    p = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(math.cos(p)) > 1e-9:
        return math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0])
    return math.atan2(-R[1, 2], R[1, 1]), p, 0.0


def LinkPosesAtZero() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(R_BL, p_BL) of every arm link in the base frame B at q = 0."""
    poses = {"panda_link0": (np.eye(3), np.zeros(3))}
    for _, parent, child, xyz, rpy, *_ in JOINTS:
        R, p = poses[parent]
        poses[child] = (R @ _RpyToMatrix(rpy), p + R @ np.asarray(xyz, float))
    return poses


def _fmt(values) -> str:
    return " ".join(f"{0.0 if abs(v) < 5e-13 else v:.12g}" for v in values)


def _Geometry(kind: str, size) -> str:
    if kind == "capsule":
        return f'<drake:capsule radius="{size[0]:.6g}" length="{size[1]:.6g}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{size[0]:.6g}" length="{size[1]:.6g}"/>'
    return f'<box size="{_fmt(size)}"/>'


def _Shape(name: str, kind: str, xyz, rpy, size, colour: str, contact: str = "", collide=True) -> str:
    geometry = _Geometry(kind, size)
    origin = f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
    text = (
        f'    <visual name="{name}_visual">\n      {origin}\n      <geometry>{geometry}</geometry>\n'
        f'      <material name="{colour}"/>\n    </visual>\n'
    )
    if collide:
        text += (
            f'    <collision name="{name}">\n      {origin}\n      <geometry>{geometry}</geometry>'
            f"{contact}\n    </collision>\n"
        )
    return text


def _Spheres(name: str, a, b, radius: float) -> str:
    """Collision spheres covering the capsule a-b (link frame), spaced at most 0.75 radius."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, math.ceil(np.linalg.norm(b - a) / (0.75 * radius)) + 1)
    out = []
    for k, t in enumerate(np.linspace(0.0, 1.0, n)):
        p = (1 - t) * a + t * b
        out.append(
            f'    <collision name="{name}_s{k}">\n      <origin xyz="{_fmt(p)}" rpy="0 0 0"/>\n'
            f'      <geometry><sphere radius="{radius:.6g}"/></geometry>\n    </collision>\n'
        )
    return "".join(out)


def _Inertial(link: str) -> str:
    mass, com, (ixx, iyy, izz, ixy, ixz, iyz) = INERTIA[link]
    return (
        f'    <inertial>\n      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n      <mass value="{mass}"/>\n'
        f'      <inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="{ixy}" ixz="{ixz}" iyz="{iyz}"/>\n'
        f"    </inertial>\n"
    )


def _CapsuleInLink(a_B, b_B, R_BL, p_BL) -> tuple[np.ndarray, tuple, float]:
    a = R_BL.T @ (np.asarray(a_B, float) - p_BL)
    b = R_BL.T @ (np.asarray(b_B, float) - p_BL)
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    # Any rotation taking +z to the axis.
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return 0.5 * (a + b), _MatrixToRpy(R), length, a, b


def _PadContact() -> str:
    mu_s, mu_d = PAD_MU
    return (
        "\n      <drake:proximity_properties>\n        <drake:compliant_hydroelastic/>\n"
        f'        <drake:hydroelastic_modulus value="{PAD_HYDROELASTIC_MODULUS:g}"/>\n'
        f'        <drake:hunt_crossley_dissipation value="{PAD_DISSIPATION:g}"/>\n'
        f'        <drake:mu_static value="{mu_s:g}"/>\n        <drake:mu_dynamic value="{mu_d:g}"/>\n'
        "      </drake:proximity_properties>"
    )


def _Finger(link: str) -> str:
    body = ("box", (0, 0.011, 0.5 * FINGER_LENGTH), (FINGER_X, 0.012, FINGER_LENGTH), WHITE)
    pad_xyz = (0, 0.5 * PAD_THICKNESS, 0.5 * (PAD_Z[0] + PAD_Z[1]))
    pad_size = (PAD_X, PAD_THICKNESS, PAD_Z[1] - PAD_Z[0])
    text = f'  <link name="{link}">\n' + _Inertial(link)
    text += _Shape(f"{link}_body", body[0], body[1], (0, 0, 0), body[2], body[3])
    text += _Shape(f"{link}_pad", "box", pad_xyz, (0, 0, 0), pad_size, "pad", _PadContact())
    return text + "  </link>\n"


def MakeUrdf() -> str:
    """The URDF text of the Panda arm with the pad-tipped hand."""
    poses = LinkPosesAtZero()
    out = [
        '<?xml version="1.0"?>\n',
        "<!-- Generated by make_urdf.py beside this file; edit that script, not this file. -->\n",
        '<robot name="panda" xmlns:drake="http://drake.mit.edu">\n',
    ]
    for name, rgba in COLOURS.items():
        out.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>\n')
    for link in ["panda_link0"] + [j[2] for j in JOINTS]:
        out.append(f'  <link name="{link}">\n' + _Inertial(link))
        if link == "panda_link0":
            for i, (kind, xyz, size, colour) in enumerate(BASE_SHAPES):
                out.append(_Shape(f"{link}_{i}", kind, xyz, (0, 0, 0), size, colour, collide=False))
            for i, (a, b, radius) in enumerate(BASE_SPHERES):
                out.append(_Spheres(f"{link}_{i}", a, b, radius))
        R_BL, p_BL = poses[link]
        for i, (owner, a, b, radius, colour) in enumerate(c for c in CAPSULES if c[0] == link):
            centre, rpy, length, a_L, b_L = _CapsuleInLink(a, b, R_BL, p_BL)
            out.append(_Shape(f"{link}_{i}", "capsule", centre, rpy, (radius, length), colour, collide=False))
            out.append(_Spheres(f"{link}_{i}", a_L, b_L, radius))
        out.append("  </link>\n")
    out.append('  <link name="panda_link8"/>\n')
    out.append(f'  <link name="panda_hand">\n' + _Inertial("panda_hand"))
    for i, (kind, xyz, size, colour) in enumerate(HAND_SHAPES):
        out.append(_Shape(f"panda_hand_{i}", kind, xyz, (0, 0, 0), size, colour, collide=False))
    for i, (a, b, radius) in enumerate(HAND_SPHERES):
        out.append(_Spheres(f"panda_hand_{i}", a, b, radius))
    out.append("  </link>\n")
    out.append(_Finger("panda_leftfinger"))
    out.append(_Finger("panda_rightfinger"))

    for name, parent, child, xyz, rpy, lower, upper, vel, acc, effort in JOINTS:
        out.append(
            f'  <joint name="{name}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="{vel}"'
            f' drake:acceleration="{acc}"/>\n'
            f"  </joint>\n"
        )
    out.append(
        '  <joint name="panda_joint8" type="fixed">\n    <parent link="panda_link7"/>\n'
        f'    <child link="panda_link8"/>\n    <origin xyz="0 0 {FLANGE_Z}" rpy="0 0 0"/>\n  </joint>\n'
        '  <joint name="panda_hand_joint" type="fixed">\n    <parent link="panda_link8"/>\n'
        f'    <child link="panda_hand"/>\n    <origin xyz="0 0 0" rpy="0 0 {HAND_YAW!r}"/>\n  </joint>\n'
    )
    for side, yaw in (("left", 0.0), ("right", math.pi)):
        out.append(
            f'  <joint name="panda_finger_joint{1 if side == "left" else 2}" type="prismatic">\n'
            f'    <parent link="panda_hand"/>\n    <child link="panda_{side}finger"/>\n'
            f'    <origin xyz="0 0 {FINGER_Z}" rpy="0 0 {yaw!r}"/>\n    <axis xyz="0 1 0"/>\n'
            f'    <limit lower="0" upper="{FINGER_TRAVEL}" effort="{FINGER_EFFORT}"'
            f' velocity="{FINGER_VELOCITY}"/>\n  </joint>\n'
        )
    out.append(
        "  <!-- G: between the pads; +z approach, +y jaw closing axis (GraspCandidate). -->\n"
        f'  <frame name="panda_grasp" link="panda_hand" xyz="0 0 {GRASP_Z:.6g}" rpy="0 0 0"/>\n'
        f'  <frame name="panda_tcp" link="panda_hand" xyz="0 0 {TCP_Z:.6g}" rpy="0 0 0"/>\n'
    )
    joints = [j[0] for j in JOINTS] + ["panda_finger_joint1", "panda_finger_joint2"]
    for name in joints:
        out.append(
            f'  <transmission name="{name}_tran">\n    <type>transmission_interface/SimpleTransmission</type>\n'
            f'    <joint name="{name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
            f'    <actuator name="{name}_motor"><mechanicalReduction>1</mechanicalReduction></actuator>\n'
            f"  </transmission>\n"
        )
    out.append("</robot>\n")
    return "".join(out)


def main() -> None:
    path = Path(__file__).with_name("panda_arm_hand.urdf")
    path.write_text(MakeUrdf())
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
