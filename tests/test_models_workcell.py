"""Procedural workcell geometry (hrc_planner.sim.workcell) and its model files."""

import math

import numpy as np
import pytest
from pydrake.geometry import Cylinder, Ellipsoid
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    DiscreteContactApproximation,
    MultibodyPlant,
)
from pydrake.multibody.tree import CalcSpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hrc_planner import MODELS_DIR
from hrc_planner.sim.models import AddPanda, MakeParser
from hrc_planner.sim.scenario import CrateConfig, MushroomsConfig, ShelfConfig
from hrc_planner.sim.workcell import (
    BagLayout,
    DefaultModelFiles,
    MushroomFrame,
    PlacementError,
    ShiitakeMaterial,
    AddWorkcell,
    SampleMushrooms,
)

FINGER_EXTENT_ALONG_STIPE = 0.016  # models/panda/make_urdf.py FINGER_X


def test_model_files_are_the_generator_output():
    for rel, text in DefaultModelFiles().items():
        assert (MODELS_DIR / rel).read_text() == text, rel


def test_bag_layout_matches_the_shelf():
    shelf = ShelfConfig()
    bags = BagLayout(shelf)
    assert len(bags) == shelf.bags_per_board * len(shelf.board_heights)
    for bag in bags:
        assert bag.p_WB[1] - bag.radius == pytest.approx(shelf.bag_front_y)  # front surface
        assert bag.p_WB[2] == pytest.approx(shelf.board_heights[bag.board])
    xs = sorted({round(b.p_WB[0], 9) for b in bags})
    assert np.allclose(np.diff(xs), shelf.length / shelf.bags_per_board)
    assert xs[0] > shelf.origin_xyz[0] and xs[-1] < shelf.origin_xyz[0] + shelf.length


def test_mushroom_frame_is_tilted_outward_normal():
    for az, el in [(0.0, 0.0), (0.7, 0.3), (-1.0, math.radians(45))]:
        R = MushroomFrame(az, el)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        z = R[:, 2]
        assert math.asin(z[2]) == pytest.approx(el)
        np.testing.assert_allclose(z[:2] / np.linalg.norm(z[:2]), [math.sin(az), -math.cos(az)])
        assert R[2, 0] >= 0 and R[2, 1] == pytest.approx(0.0, abs=1e-12)  # x up, y horizontal


@pytest.fixture(scope="module")
def mushrooms():
    return SampleMushrooms(ShelfConfig(), MushroomsConfig(count=12))


def test_sampling_is_seeded():
    shelf, cfg = ShelfConfig(), MushroomsConfig(count=8, seed=5)
    a, b = SampleMushrooms(shelf, cfg), SampleMushrooms(shelf, cfg)
    c = SampleMushrooms(shelf, cfg, seed=6)
    assert [m.p_WCap.tolist() for m in a] == [m.p_WCap.tolist() for m in b]
    assert not np.allclose([m.p_WCap for m in a], [m.p_WCap for m in c])


def test_mushrooms_respect_the_settings(mushrooms):
    cfg, shelf = MushroomsConfig(count=12), ShelfConfig()
    bags = BagLayout(shelf)
    assert [m.id for m in mushrooms] == list(range(12))
    for m in mushrooms:
        assert cfg.cap_diameter[0] <= m.cap_diameter <= cfg.cap_diameter[1]
        assert cfg.stipe_diameter[0] <= m.stipe_diameter <= cfg.stipe_diameter[1]
        assert cfg.stipe_length[0] <= m.stipe_length <= cfg.stipe_length[1]
        assert cfg.x_range[0] <= m.p_WCap[0] <= cfg.x_range[1]
        el = math.degrees(math.asin(m.stipe_axis_W[2]))
        assert cfg.elevation_deg[0] - 1e-9 <= el <= cfg.elevation_deg[1] + 1e-9
        # Rooted on the front of its bag: the stipe leaves the bag surface along the normal.
        bag = bags[m.bag]
        root = m.p_WStipe(0.0)
        radial = root[:2] - bag.p_WB[:2]
        assert np.linalg.norm(radial) == pytest.approx(bag.radius, abs=1e-9)
        assert abs(math.degrees(math.atan2(radial[0], -radial[1]))) <= cfg.azimuth_deg + 1e-9
        h = (root[2] - bag.p_WB[2]) / bag.height
        assert cfg.height_fraction[0] - 1e-9 <= h <= cfg.height_fraction[1] + 1e-9
        horizontal = m.stipe_axis_W[:2] / np.linalg.norm(m.stipe_axis_W[:2])
        np.testing.assert_allclose(horizontal, radial / np.linalg.norm(radial), atol=1e-9)
        # The cap clears every bag (rim points outside all bag cylinders).
        rim = m.CapRimPoints(32)
        for other in bags:
            d = np.linalg.norm(rim[:, :2] - other.p_WB[:2], axis=1)
            within = (rim[:, 2] > other.p_WB[2]) & (rim[:, 2] < other.p_WB[2] + other.height)
            assert np.all(d[within] > other.radius), (m.id, other.index)
    caps = np.array([m.p_WCap for m in mushrooms])
    gaps = np.linalg.norm(caps[:, None] - caps[None], axis=-1) + np.eye(len(caps))
    assert gaps.min() >= cfg.min_spacing
    assert len({m.bag for m in mushrooms}) >= 4  # spread over the shelf, not one bag


def test_grasp_frames_grip_the_upper_middle_stipe(mushrooms):
    for m in mushrooms:
        for angle in (0.0, 0.5, -0.5, math.pi / 2):
            R, p = m.CalcGraspPose(0.62, angle)
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0)
            np.testing.assert_allclose(R[:, 0], m.stipe_axis_W, atol=1e-12)  # jaws across it
            # On the stipe axis, 62 % of the way from the bag surface to the gills.
            s = (p - m.p_WM) @ m.stipe_axis_W
            assert s == pytest.approx(m.embed + 0.62 * m.stipe_length)
            np.testing.assert_allclose(p, m.p_WM + s * m.stipe_axis_W, atol=1e-12)
        # Approach 0 comes from below: the gripper moves up toward the stipe.
        R, _ = m.CalcGraspPose(0.62, 0.0)
        assert R[2, 2] > 0.7
        # Fingers 16 mm wide along the stipe touch neither the bag nor the cap's gills.
        assert 0.62 * m.stipe_length > FINGER_EXTENT_ALONG_STIPE / 2
        assert 0.38 * m.stipe_length > FINGER_EXTENT_ALONG_STIPE / 2
        # Pitch tilts the approach toward the bag about the closing axis; jaws still across.
        R0, p0 = m.CalcGraspPose(0.62, 0.3)
        R, p = m.CalcGraspPose(0.62, 0.3, pitch=0.4)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R[:, 1], R0[:, 1], atol=1e-12)
        np.testing.assert_allclose(p, p0)
        assert R[:, 2] @ m.stipe_axis_W == pytest.approx(-math.sin(0.4))
    with pytest.raises(ValueError, match="grip_fraction"):
        mushrooms[0].CalcGraspPose(1.2)
    with pytest.raises(ValueError, match="pitch"):
        mushrooms[0].CalcGraspPose(0.6, 0.0, pitch=2.0)


def test_impossible_placement_names_the_setting():
    with pytest.raises(PlacementError, match="mushrooms.count=60"):
        SampleMushrooms(ShelfConfig(), MushroomsConfig(count=60, min_spacing=0.2))
    with pytest.raises(PlacementError, match="x_range"):
        SampleMushrooms(ShelfConfig(), MushroomsConfig(x_range=[3.0, 4.0]))


def test_material_validation():
    with pytest.raises(ValueError, match="cap_density"):
        ShiitakeMaterial(cap_density=0.0)
    with pytest.raises(ValueError, match="mu_dynamic"):
        ShiitakeMaterial(mu_static=0.3, mu_dynamic=0.5)


def _Build(mount="constraint", mushrooms=None, with_panda=True, time_step=0.002):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    if time_step > 0:
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    parser = MakeParser(plant)
    crates = {"robot_crate": CrateConfig(), "operator_crate": CrateConfig(xyz=[-0.55, -0.45, 0.55])}
    workcell = AddWorkcell(
        plant, ShelfConfig(), mushrooms or MushroomsConfig(count=10), crates,
        scene_graph=scene_graph, parser=parser, mount=mount,
    )  # fmt: skip
    if with_panda:
        AddPanda(plant, parser=parser)
    plant.Finalize()
    diagram = builder.Build()
    return plant, scene_graph, diagram, workcell


def test_workcell_builds_without_initial_contact():
    plant, scene_graph, diagram, workcell = _Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    assert len(workcell.mushrooms) == 10 and len(workcell.attachments) == 10
    for spec, b in zip(workcell.mushrooms, workcell.mushroom_bodies):
        X = plant.EvalBodyPoseInWorld(pc, plant.get_body(b))
        assert X.IsNearlyEqualTo(spec.X_WM(), 1e-12)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    assert query.ComputePointPairPenetration() == []
    # The rim of each crate is where the scenario puts it.
    for name, xyz in (("robot_crate", [1.20, -0.45, 0.55]), ("operator_crate", [-0.55, -0.45, 0.55])):
        X = plant.GetFrameByName(name, workcell.crates[name]).CalcPoseInWorld(pc)
        np.testing.assert_allclose(X.translation(), xyz)


def test_mushroom_bodies_match_their_shapes():
    plant, scene_graph, diagram, workcell = _Build(with_panda=False)
    inspector = scene_graph.model_inspector()
    m = ShiitakeMaterial()
    for spec, b in zip(workcell.mushrooms, workcell.mushroom_bodies):
        body = plant.get_body(b)
        names = sorted(inspector.GetName(g).split("::")[-1] for g in plant.GetCollisionGeometriesForBody(body))
        assert names == ["cap", "stipe"]
        # Independent mass from Drake's own shape volumes.
        R, c = spec.cap_diameter / 2, spec.cap_thickness / 2
        cap = CalcSpatialInertia(Ellipsoid(R, R, c), m.cap_density)
        stipe = CalcSpatialInertia(Cylinder(spec.stipe_diameter / 2, spec.z_cap), m.stipe_density)
        assert body.default_mass() == pytest.approx(cap.get_mass() + stipe.get_mass(), rel=1e-4)
        # ... and inertia about the body origin M (cap centred at z_cap, stipe at z_cap / 2).
        total = cap.Shift([0, 0, -spec.z_cap])
        total += stipe.Shift([0, 0, -spec.z_cap / 2])
        np.testing.assert_allclose(
            body.default_spatial_inertia().CopyToFullMatrix6(), total.CopyToFullMatrix6(),
            rtol=1e-4, atol=1e-10,
        )  # fmt: skip
        assert 0.002 < body.default_mass() < 0.08  # 2-80 g fresh shiitake
        cap_id = [g for g in plant.GetCollisionGeometriesForBody(body) if inspector.GetName(g).endswith("cap")][0]
        props = inspector.GetProximityProperties(cap_id)
        assert props.GetProperty("hydroelastic", "hydroelastic_modulus") == m.cap_hydroelastic_modulus


def test_constraint_holds_mushrooms_until_released():
    plant, _, diagram, workcell = _Build(with_panda=False)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyContextFromRoot(context)
    picked = workcell.attachments[3]
    simulator.AdvanceTo(0.3)
    drift = [
        np.linalg.norm(plant.EvalBodyPoseInWorld(pc, plant.get_body(b)).translation() - s.p_WM)
        for s, b in zip(workcell.mushrooms, workcell.mushroom_bodies)
    ]
    assert max(drift) < 1e-3
    plant.SetConstraintActiveStatus(pc, picked, False)
    simulator.AdvanceTo(0.6)
    z = plant.EvalBodyPoseInWorld(pc, plant.get_body(workcell.mushroom_bodies[3])).translation()[2]
    assert z < workcell.mushrooms[3].p_WM[2] - 0.1  # released: it falls


def test_anchored_mushrooms_stay_exactly_in_place_until_released_and_a_released_one_stays_free():
    plant, _, diagram, workcell = _Build(with_panda=False)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    workcell.Release(plant, pc, 2)  # picked before the anchoring: it stays free
    workcell.Anchor(plant, pc)
    assert [j.is_locked(pc) for j in workcell.free_joints] == [i != 2 for i in range(len(workcell.mushrooms))]
    assert not any(plant.GetConstraintActiveStatus(pc, c) for c in workcell.attachments)
    simulator.AdvanceTo(0.3)
    for i, (s, b) in enumerate(zip(workcell.mushrooms, workcell.mushroom_bodies)):
        X = plant.EvalBodyPoseInWorld(pc, plant.get_body(b))
        if i == 2:
            assert X.translation()[2] < s.p_WM[2] - 0.1  # it fell
        else:
            assert X.IsNearlyEqualTo(s.X_WM(), 1e-12)  # held rigidly (the constraint gives < 1 mm)
    workcell.Release(plant, pc, 3)
    assert not workcell.free_joints[3].is_locked(pc)
    simulator.AdvanceTo(0.6)
    z = plant.EvalBodyPoseInWorld(pc, plant.get_body(workcell.mushroom_bodies[3])).translation()[2]
    assert z < workcell.mushrooms[3].p_WM[2] - 0.1


def test_mounts_and_errors():
    plant, *_ = _Build(mount="weld", with_panda=False)
    assert plant.num_positions() == 0
    plant, *_ = _Build(mount="free", with_panda=False)
    assert plant.num_positions() == 7 * 10
    with pytest.raises(ValueError, match="mount"):
        _Build(mount="glue", with_panda=False)
    with pytest.raises(ValueError, match="discrete"):
        _Build(mount="constraint", with_panda=False, time_step=0.0)


def test_shiitake_model_file_parses_offline():
    from hrc_planner.sim.workcell import DEFAULT_SHIITAKE, MushroomSpec

    spec = MushroomSpec(id=0, bag=0, R_WM=np.eye(3), p_WM=np.zeros(3), **DEFAULT_SHIITAKE)
    plant = MultibodyPlant(0.001)
    (instance,) = MakeParser(plant).AddModelsFromUrl("package://hrc_planner/shiitake/shiitake.sdf")
    body = plant.GetBodyByName("shiitake", instance)
    plant.Finalize()
    R, c = spec.cap_diameter / 2, spec.cap_thickness / 2
    expected = (
        CalcSpatialInertia(Ellipsoid(R, R, c), 550.0).get_mass()
        + CalcSpatialInertia(Cylinder(spec.stipe_diameter / 2, spec.z_cap), 700.0).get_mass()
    )
    assert body.default_mass() == pytest.approx(expected, rel=1e-4)


def test_a_mushrooms_top_height_by_hand():
    """The highest point of a mushroom (cap 6 cm x 2 cm, stipe 1.2 cm x 4 cm, 1 cm in the bag)
    standing, lying on its side, upside down and tilted 30 degrees."""
    from hrc_planner.mushroom import MushroomSpec

    spec = MushroomSpec(id=0, bag=0, R_WM=np.eye(3), p_WM=np.zeros(3), cap_diameter=0.06, cap_thickness=0.02,
                        stipe_diameter=0.012, stipe_length=0.04, embed=0.01)  # fmt: skip
    # The cap's centre: its surface meets the stipe at the gills (z 0.05).
    z_cap = 0.05 + 0.01 * math.sqrt(1.0 - (0.006 / 0.03) ** 2)
    p = np.array([0.2, 0.1, 0.5])
    assert spec.TopHeight(np.eye(3), p) == pytest.approx(0.5 + z_cap + 0.01)  # stipe up: the cap's crown
    side = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # M's z along world x
    assert spec.TopHeight(side, p) == pytest.approx(0.5 + 0.03)  # the cap's rim, 3 cm above its axis
    down = np.diag([1.0, -1.0, -1.0])  # cap underneath: the stipe's end in the bag is the top
    assert spec.TopHeight(down, p) == pytest.approx(0.5)
    a = math.radians(30.0)  # M's z tilted 30 degrees from the vertical
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), math.sin(a)], [0.0, -math.sin(a), math.cos(a)]])
    crown = math.sqrt(0.03**2 * math.sin(a) ** 2 + 0.01**2 * math.cos(a) ** 2)
    assert spec.TopHeight(tilt, p) == pytest.approx(0.5 + z_cap * math.cos(a) + crown)
