"""The shiitake model: its scenario block, its shape and frames, its material, its SDFormat.

Shared by the workcell (hrc_planner.sim), the control trials and the grip policy
(hrc_planner.control); it imports nothing of the package but pure helpers, so both can use it.

Frames: M, a mushroom's frame: origin on the stipe axis `embed` inside the bag surface, +z along
the stipe toward the cap, +x perpendicular to the stipe in the vertical plane (pointing up),
+y = z x x (horizontal, tangent to the bag). Grasp frames follow the `GraspCandidate`
convention (origin on the stipe axis, +z approach, +y jaw closing axis, +x along the stipe).
"""

# No `from __future__ import annotations`: Drake's yaml_load_typed reads MushroomsConfig's types.

import dataclasses as dc
import math
from typing import Optional, Sequence

import numpy as np

CAP_THICKNESS_RATIO = (0.30, 0.40)  # cap ellipsoid thickness / cap diameter
STIPE_EMBED = 0.006  # stipe base inside the bag surface [m]


def _Check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{key}: {msg}")


@dc.dataclass
class MushroomsConfig:
    """Shiitake fruiting from the bags' sides, placed by seed."""

    count: int = 14
    seed: int = 0
    cap_diameter: list[float] = dc.field(default_factory=lambda: [0.03, 0.08])  # [m]
    stipe_diameter: list[float] = dc.field(default_factory=lambda: [0.010, 0.020])  # [m]
    stipe_length: list[float] = dc.field(default_factory=lambda: [0.025, 0.05])  # [m]
    elevation_deg: list[float] = dc.field(default_factory=lambda: [5.0, 45.0])  # stipe tilt up
    azimuth_deg: float = 50.0  # max |azimuth| from -y on the bag's front
    # Height band on the bag, as fractions of the bag height from its bottom.
    height_fraction: list[float] = dc.field(default_factory=lambda: [0.35, 0.85])
    min_spacing: float = 0.12  # between cap centres [m]
    x_range: list[float] = dc.field(default_factory=lambda: [-0.45, 1.05])  # allowed cap x [m]

    def validate(self, key: str) -> None:
        _Check(1 <= self.count <= 60, f"{key}.count", "must be in [1, 60]")
        for name, lo, hi in (
            ("cap_diameter", 0.02, 0.12),
            ("stipe_diameter", 0.005, 0.03),
            ("stipe_length", 0.01, 0.08),
            ("elevation_deg", -10.0, 80.0),
            ("height_fraction", 0.0, 1.0),
            ("x_range", -5.0, 5.0),
        ):
            v = getattr(self, name)
            _Check(
                len(v) == 2 and lo <= v[0] <= v[1] <= hi,
                f"{key}.{name}",
                f"must be [min, max] within [{lo}, {hi}], got {v}",
            )
        _Check(0 <= self.azimuth_deg <= 90, f"{key}.azimuth_deg", "must be in [0, 90]")
        _Check(self.min_spacing > 0, f"{key}.min_spacing", "must be > 0")



@dc.dataclass(frozen=True)
class MushroomSpec:
    """One shiitake: where it grows and its shape.

    Attributes:
        id: the mushroom's index (also in its model name, `shiitake_{id:02d}`).
        bag: index of the bag it fruits from.
        R_WM: orientation of the mushroom frame M in world [3, 3].
        p_WM: origin of M (on the stipe axis, `embed` inside the bag surface) [3] [m].
        cap_diameter: [m].
        cap_thickness: full thickness of the cap ellipsoid [m].
        stipe_diameter: [m].
        stipe_length: visible stipe, from the bag surface to the gill plane [m].
        embed: stipe length inside the bag [m].
        elevation: stipe tilt above horizontal [rad].
        azimuth: of the stipe's root on the bag, from -y toward +x [rad].
    """

    id: int
    bag: int
    R_WM: np.ndarray
    p_WM: np.ndarray
    cap_diameter: float
    cap_thickness: float
    stipe_diameter: float
    stipe_length: float
    embed: float = STIPE_EMBED
    elevation: float = 0.0
    azimuth: float = 0.0

    @property
    def name(self) -> str:
        return f"shiitake_{self.id:02d}"

    @property
    def z_gills(self) -> float:
        """Height of the gill plane along M's z [m]."""
        return self.embed + self.stipe_length

    @property
    def z_cap(self) -> float:
        """Centre of the cap ellipsoid along M's z: its surface meets the stipe at the gills."""
        R, c, r = 0.5 * self.cap_diameter, 0.5 * self.cap_thickness, 0.5 * self.stipe_diameter
        return self.z_gills + c * math.sqrt(1.0 - (r / R) ** 2)

    @property
    def stipe_axis_W(self) -> np.ndarray:
        """Unit vector along the stipe, from the bag toward the cap [3]."""
        return self.R_WM[:, 2].copy()

    @property
    def p_WCap(self) -> np.ndarray:
        """Centre of the cap ellipsoid in world [3] [m]."""
        return self.p_WM + self.z_cap * self.R_WM[:, 2]

    def p_WStipe(self, fraction: float) -> np.ndarray:
        """The stipe-axis point `fraction` of the visible stipe out from the bag [3] [m]."""
        return self.p_WM + (self.embed + fraction * self.stipe_length) * self.R_WM[:, 2]

    def CalcGraspPose(
        self, grip_fraction: float = 0.62, approach_angle: float = 0.0, pitch: float = 0.0
    ):
        """A grasp frame G on the stipe.

        Args:
            grip_fraction: where along the visible stipe, from the bag (0) to the gills (1);
                the upper middle is 0.55-0.75.
            approach_angle: about the stipe axis [rad]; 0 approaches from below (the gripper
                moves along M's +x, up toward the stipe), pi from above, +-pi/2 from the sides.
            pitch: tilt of the approach about the jaw closing axis toward the bag [rad]; the
                pads still close across the stipe, and the hand's palm moves out from the bag
                (a stipe gripped 2-3 cm from the bag leaves no room for a palm square to it).
        Returns:
            (R_WG [3, 3], p_WG [3]): +z_G the approach, +y_G the jaw closing axis (across the
            stipe), +x_G along the stipe toward the cap when pitch = 0.
        """
        if not 0.0 < grip_fraction < 1.0:
            raise ValueError(f"grip_fraction must be in (0, 1), got {grip_fraction}")
        if not abs(pitch) < math.pi / 2:
            raise ValueError(f"pitch must be in (-pi/2, pi/2), got {pitch}")
        x_M, y_M, a = self.R_WM[:, 0], self.R_WM[:, 1], self.R_WM[:, 2]
        z = math.cos(approach_angle) * x_M + math.sin(approach_angle) * y_M
        y_G = np.cross(z, a)
        x_G = math.cos(pitch) * a + math.sin(pitch) * z
        z_G = math.cos(pitch) * z - math.sin(pitch) * a
        return np.column_stack([x_G, y_G, z_G]), self.p_WStipe(grip_fraction)

    def X_WM(self):
        """M's pose in world as a Drake RigidTransform."""
        from pydrake.math import RigidTransform, RotationMatrix

        return RigidTransform(RotationMatrix(self.R_WM), self.p_WM)

    def X_WG(self, grip_fraction: float = 0.62, approach_angle: float = 0.0, pitch: float = 0.0):
        """`CalcGraspPose` as a Drake RigidTransform."""
        from pydrake.math import RigidTransform, RotationMatrix

        R, p = self.CalcGraspPose(grip_fraction, approach_angle, pitch)
        return RigidTransform(RotationMatrix(R), p)

    def TopHeight(self, R_WM: np.ndarray, p_WM: np.ndarray) -> float:
        """The highest point in world z [m] of this mushroom posed at (R_WM [3, 3], p_WM [3]):
        the top of its cap ellipsoid or of either end of its whole stipe (the part that was in
        the bag included), whichever is higher."""
        R_WM, p_WM = np.asarray(R_WM, dtype=float), np.asarray(p_WM, dtype=float)
        R, c, r = 0.5 * self.cap_diameter, 0.5 * self.cap_thickness, 0.5 * self.stipe_diameter
        e = R_WM[2]  # the world z axis in M: the z components of M's axes
        cap_z = p_WM[2] + self.z_cap * e[2]
        cap_top = cap_z + math.sqrt(R * R * (e[0] ** 2 + e[1] ** 2) + c * c * e[2] ** 2)
        # A cylinder's ends reach r sqrt(1 - axis_z^2) above its axis end points.
        rim = r * math.sqrt(max(0.0, 1.0 - e[2] ** 2))
        stipe_top = max(p_WM[2], p_WM[2] + self.z_gills * e[2]) + rim
        return float(max(cap_top, stipe_top))

    def CapRimPoints(self, n: int = 16) -> np.ndarray:
        """Points on the cap ellipsoid's surface (rim circle, top and underside) [n + 2, 3]."""
        R, c = 0.5 * self.cap_diameter, 0.5 * self.cap_thickness
        t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        local = np.column_stack([R * np.cos(t), R * np.sin(t), np.zeros(n)])
        local = np.vstack([local, [0, 0, c], [0, 0, -c]])
        return self.p_WCap + local @ self.R_WM.T


def MushroomFrame(azimuth: float, elevation: float) -> np.ndarray:
    """R_WM of a stipe rooted at `azimuth` (from -y toward +x) tilted `elevation` upward [3, 3]."""
    n = np.array([math.sin(azimuth), -math.cos(azimuth), 0.0])  # bag's outward normal
    z = math.cos(elevation) * n + math.sin(elevation) * np.array([0.0, 0.0, 1.0])
    x = np.array([0.0, 0.0, 1.0]) - math.sin(elevation) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


COLOURS = {
    "board": "0.55 0.45 0.33 1",
    "post": "0.45 0.47 0.50 1",
    "bag": "0.74 0.63 0.47 1",
    "cap": "0.42 0.25 0.13 1",
    "gills": "0.86 0.80 0.66 1",
    "stipe": "0.90 0.86 0.76 1",
    "crate": "0.20 0.45 0.30 1",
    "stand": "0.35 0.37 0.40 1",
}


@dc.dataclass
class ShiitakeMaterial:
    """Mass and contact properties of the fruit body.

    Sources and choices (where only ranges are known, the value chosen is stated):
    - Density: fresh fruit bodies are about 90 % water and porous; apparent densities of
      roughly 0.4-0.8 g/cm^3. Chosen: cap 0.55, stipe (denser, fibrous) 0.70 g/cm^3.
    - Hydroelastic modulus: compressive stiffness of fresh mushroom tissue is of the order of
      0.1-1 MPa; the stipe is about 5 x stiffer along its hyphae than across them, and the upper
      stipe is stiffer than the lower (McGarry & Burton, "Mechanical properties of the mushroom,
      Agaricus bisporus", Mycol. Res. 98:241-245, 1994). Shiitake stipes are fibrous and
      viscoelastic (compression and stress-relaxation tests: Li, Feng, Ru, Sun, Guo & Zheng,
      "Design of shiitake mushroom robotic picking grasper: considering stipe compressive stress
      relaxation", Machines 12(4):241, 2024). A gripper squeezes the stipe across its fibres, so
      the transverse value applies. Chosen: cap 0.3 MPa, stipe 0.8 MPa.
    - Hunt-Crossley dissipation: the tissue relaxes under load (Li et al. 2024) but no
      restitution data exist; chosen 3 s/m (a soft, lossy contact: at 0.1 m/s the damping adds
      30 % to the elastic force).
    - Friction: moist mushroom skin is slippery; no measured coefficient for shiitake on rubber
      was found. Chosen mu_static 0.6, mu_dynamic 0.5, so that with the Panda pads' rubber
      (1.0 / 0.8) Drake's combined coefficient 2 mu1 mu2 / (mu1 + mu2) is 0.75 / 0.62.
    The damage thresholds that go with these are in hrc_planner.control.damage.
    """

    cap_density: float = 550.0  # [kg/m^3]
    stipe_density: float = 700.0  # [kg/m^3]
    hydroelastic: bool = True  # compliant hydroelastic cap and stipe, else point contact
    cap_hydroelastic_modulus: float = 3.0e5  # [Pa] (0.1-1 MPa range; McGarry & Burton 1994)
    stipe_hydroelastic_modulus: float = 8.0e5  # [Pa] (across the fibres; Li et al. 2024)
    hunt_crossley_dissipation: float = 3.0  # [s/m] (chosen: no restitution data)
    mu_static: float = 0.6  # (chosen: moist tissue; no measured value for shiitake)
    mu_dynamic: float = 0.5
    point_stiffness: float = 2.0e3  # used without hydroelastics [N/m]

    def __post_init__(self) -> None:
        for name in ("cap_density", "stipe_density", "cap_hydroelastic_modulus",
                     "stipe_hydroelastic_modulus", "point_stiffness"):  # fmt: skip
            if not getattr(self, name) > 0:
                raise ValueError(f"ShiitakeMaterial.{name} must be > 0, got {getattr(self, name)}")
        if self.hunt_crossley_dissipation < 0:
            raise ValueError("ShiitakeMaterial.hunt_crossley_dissipation must be >= 0")
        if not 0 <= self.mu_dynamic <= self.mu_static:
            raise ValueError("ShiitakeMaterial: need 0 <= mu_dynamic <= mu_static")


def CalcShiitakeMassProperties(spec: MushroomSpec, material: ShiitakeMaterial):
    """Mass [kg], centre of mass along M's z [m], and the inertia about the centre of mass in
    M's axes (ixx = iyy, izz) [kg m^2] of the cap ellipsoid plus the stipe cylinder."""
    R, c = 0.5 * spec.cap_diameter, 0.5 * spec.cap_thickness
    r, h = 0.5 * spec.stipe_diameter, spec.z_cap
    m_cap = material.cap_density * 4.0 / 3.0 * math.pi * R * R * c
    m_stipe = material.stipe_density * math.pi * r * r * h
    m = m_cap + m_stipe
    z_com = (m_cap * spec.z_cap + m_stipe * 0.5 * h) / m
    ixx = (
        m_cap * (R * R + c * c) / 5.0 + m_cap * (spec.z_cap - z_com) ** 2
        + m_stipe * (3 * r * r + h * h) / 12.0 + m_stipe * (0.5 * h - z_com) ** 2
    )  # fmt: skip
    izz = 0.4 * m_cap * R * R + 0.5 * m_stipe * r * r
    return m, z_com, ixx, izz


def SdfContact(material: ShiitakeMaterial, modulus: float, resolution: float) -> str:
    mu = (
        f"<drake:mu_static>{material.mu_static:g}</drake:mu_static>"
        f"<drake:mu_dynamic>{material.mu_dynamic:g}</drake:mu_dynamic>"
    )
    if not material.hydroelastic:
        return (
            f"<drake:proximity_properties><drake:point_contact_stiffness>{material.point_stiffness:g}"
            f"</drake:point_contact_stiffness>{mu}</drake:proximity_properties>"
        )
    return (
        "<drake:proximity_properties><drake:compliant_hydroelastic/>"
        f"<drake:hydroelastic_modulus>{modulus:g}</drake:hydroelastic_modulus>"
        f"<drake:mesh_resolution_hint>{resolution:.4g}</drake:mesh_resolution_hint>"
        f"<drake:hunt_crossley_dissipation>{material.hunt_crossley_dissipation:g}"
        f"</drake:hunt_crossley_dissipation>{mu}</drake:proximity_properties>"
    )


def SdfVisual(name: str, pose: str, geometry: str, colour: str) -> str:
    return (
        f'      <visual name="{name}"><pose>{pose}</pose><geometry>{geometry}</geometry>'
        f"<material><diffuse>{COLOURS[colour]}</diffuse></material></visual>\n"
    )


def SdfCollision(name: str, pose: str, geometry: str, props: str = "") -> str:
    return f'      <collision name="{name}"><pose>{pose}</pose><geometry>{geometry}</geometry>{props}</collision>\n'


def SdfBox(size: Sequence[float]) -> str:
    return "<box><size>" + " ".join(f"{s:.6g}" for s in size) + "</size></box>"


def SdfAt(x: float, y: float, z: float) -> str:
    return f"{x:.6g} {y:.6g} {z:.6g} 0 0 0"


def MakeShiitakeSdf(spec: MushroomSpec, material: Optional[ShiitakeMaterial] = None) -> str:
    """SDFormat text of one shiitake: a body `shiitake` whose frame is M, with a `stipe`
    cylinder and a `cap` ellipsoid (collision and visual) and a lighter `gills` visual."""
    material = material or ShiitakeMaterial()
    R, c = 0.5 * spec.cap_diameter, 0.5 * spec.cap_thickness
    r, h = 0.5 * spec.stipe_diameter, spec.z_cap
    mass, z_com, ixx, izz = CalcShiitakeMassProperties(spec, material)
    stipe = f"<cylinder><radius>{r:.6g}</radius><length>{h:.6g}</length></cylinder>"
    cap = f"<ellipsoid><radii>{R:.6g} {R:.6g} {c:.6g}</radii></ellipsoid>"
    gills = f"<ellipsoid><radii>{0.86 * R:.6g} {0.86 * R:.6g} {0.6 * c:.6g}</radii></ellipsoid>"
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        f'  <model name="{spec.name}">\n    <link name="shiitake">\n'
        f"      <inertial><pose>0 0 {z_com:.6g} 0 0 0</pose><mass>{mass:.6g}</mass><inertia>"
        f"<ixx>{ixx:.6g}</ixx><iyy>{ixx:.6g}</iyy><izz>{izz:.6g}</izz>"
        "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>\n"
        + SdfCollision("stipe", SdfAt(0, 0, 0.5 * h), stipe,
                     SdfContact(material, material.stipe_hydroelastic_modulus, 0.8 * r))
        + SdfCollision("cap", SdfAt(0, 0, spec.z_cap), cap,
                     SdfContact(material, material.cap_hydroelastic_modulus, 0.6 * min(R, c)))
        + SdfVisual("stipe_visual", SdfAt(0, 0, 0.5 * h), stipe, "stipe")
        + SdfVisual("cap_visual", SdfAt(0, 0, spec.z_cap), cap, "cap")
        + SdfVisual("gills_visual", SdfAt(0, 0, spec.z_cap - 0.5 * c), gills, "gills")
        + "    </link>\n  </model>\n</sdf>\n"
    )  # fmt: skip
