"""The operator sets mushrooms down in its crate: at most 2 cm above the floor or the pile."""

import numpy as np
import pytest

from hrc_planner.sim.placing import (
    MAX_DROP_M,
    Box,
    CrateInterior,
    InCrate,
    PlaceInCrate,
    RestingOrientation,
    RestingTilt,
    SupportAlong,
)
from hrc_planner.sim.workcell import CRATE_WALL, CrateConfig, SampleMushrooms, ShelfConfig
from hrc_planner.mushroom import MushroomsConfig

CRATE = CrateConfig(xyz=[0.0, 0.0, 0.55])


@pytest.fixture(scope="module")
def specs():
    return SampleMushrooms(ShelfConfig(), MushroomsConfig(count=14, seed=0))


def _SurfacePoints(spec, R, p, n=24):
    """Points on the stipe cylinder's and the cap ellipsoid's surfaces in world [K, 3] (written
    out here again, as the check of sim.placing's)."""
    u = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.linspace(-np.pi / 2, np.pi / 2, n)
    U, V = np.meshgrid(u, v)
    R_cap, c = 0.5 * spec.cap_diameter, 0.5 * spec.cap_thickness
    cap = np.column_stack([(R_cap * np.cos(V) * np.cos(U)).ravel(), (R_cap * np.cos(V) * np.sin(U)).ravel(),
                           (c * np.sin(V)).ravel() + spec.z_cap])  # fmt: skip
    r, h = 0.5 * spec.stipe_diameter, spec.z_cap
    Z, U2 = np.meshgrid(np.linspace(0, h, n), u)
    stipe = np.column_stack([(r * np.cos(U2)).ravel(), (r * np.sin(U2)).ravel(), Z.ravel()])
    return np.vstack([cap, stipe]) @ R.T + p


def test_support_function_bounds_the_shape(specs):
    for spec in specs[:5]:
        pts = _SurfacePoints(spec, spec.R_WM, spec.p_WM)
        lo, hi = Box(spec, spec.R_WM, spec.p_WM)
        assert np.all(pts >= lo - 1e-9) and np.all(pts <= hi + 1e-9)
        # Tight: the sampled surface reaches the box to within the sampling.
        np.testing.assert_allclose(pts.min(axis=0), lo, atol=2e-3)
        np.testing.assert_allclose(pts.max(axis=0), hi, atol=2e-3)
        d = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
        assert SupportAlong(spec, spec.R_WM, spec.p_WM, d) == pytest.approx((pts @ d).max(), abs=2e-3)


def _Inside(spec, R, p, x):
    """Whether points x [..., 3] lie in the mushroom's cap ellipsoid or stipe cylinder."""
    X = (x - p) @ R  # in M
    radii = np.array([spec.cap_diameter, spec.cap_diameter, spec.cap_thickness]) / 2
    cap = np.sum(((X - [0.0, 0.0, spec.z_cap]) / radii) ** 2, axis=-1) <= 1.0
    stipe = (np.hypot(X[..., 0], X[..., 1]) <= spec.stipe_diameter / 2) & (X[..., 2] >= 0) & (X[..., 2] <= spec.z_cap)
    return cap | stipe


def test_vertical_spans_match_a_scan_of_the_shape(specs):
    from hrc_planner.sim.placing import VerticalSpan

    rng = np.random.default_rng(0)
    for spec in specs[:3]:
        for R in (spec.R_WM, RestingOrientation(spec, spec.R_WM)):
            p = np.array([0.1, -0.2, 0.5])
            lo, hi = Box(spec, R, p)
            xy = rng.uniform(lo[:2], hi[:2], size=(60, 2))
            bottom, top = VerticalSpan(spec, R, p, xy)
            z = np.linspace(lo[2] - 1e-3, hi[2] + 1e-3, 2000)
            pts = np.concatenate([np.repeat(xy[:, None, :], len(z), axis=1), np.broadcast_to(z[None, :, None], (60, len(z), 1))], axis=2)
            inside = _Inside(spec, R, p, pts)  # [60, Z]
            hit = inside.any(axis=1)
            assert hit.sum() > 20 and np.array_equal(hit, np.isfinite(top))
            step = z[1] - z[0]
            np.testing.assert_allclose(top[hit], np.where(inside, z, -np.inf).max(axis=1)[hit], atol=step)
            np.testing.assert_allclose(bottom[hit], np.where(inside, z, np.inf).min(axis=1)[hit], atol=step)


def test_first_mushroom_rests_just_above_the_floor(specs):
    lo_in, hi_in = CrateInterior(CRATE)
    assert lo_in[2] == pytest.approx(0.55 - 0.12 + CRATE_WALL)
    spec = specs[0]
    place = PlaceInCrate(spec, spec.R_WM, CRATE)
    lo, hi = Box(spec, spec.R_WM, place.p_WM)
    assert place.on_floor and lo[2] - lo_in[2] == pytest.approx(place.drop_m) and place.drop_m <= MAX_DROP_M
    assert np.all(lo[:2] >= lo_in[:2]) and np.all(hi[:2] <= hi_in[:2])  # inside the walls
    assert InCrate(CRATE, place.p_WM)
    with pytest.raises(ValueError, match="clearance"):
        PlaceInCrate(spec, spec.R_WM, CRATE, clearance=0.05)


def _Touches(spec, R, p, placed, floor) -> bool:
    """Whether the mushroom at p reaches below the floor or into one of `placed` (an
    independent check: dense surface samples of each tested inside the other's shapes)."""
    from hrc_planner.sim.placing import SurfacePoints

    if -SupportAlong(spec, R, p, np.array([0.0, 0.0, -1.0])) < floor:
        return True
    mine = SurfacePoints(spec, R, p, n=48)
    for s, Ro, po in placed:
        if _Inside(s, Ro, po, mine).any() or _Inside(spec, R, p, SurfacePoints(s, Ro, po, n=48)).any():
            return True
    return False


def test_a_full_floor_stacks_within_2_cm_of_the_pile(specs):
    lo_in, hi_in = CrateInterior(CRATE)
    placed, layers = [], []
    for spec in specs:
        R = RestingOrientation(spec, spec.R_WM)
        place = PlaceInCrate(spec, R, CRATE, placed)
        lo, hi = Box(spec, R, place.p_WM)
        assert np.all(lo[:2] >= lo_in[:2]) and np.all(hi[:2] <= hi_in[:2])  # inside the walls
        # Set down clear of everything, and lowered by 2 cm it would touch the floor or the pile.
        assert not _Touches(spec, R, place.p_WM, placed, lo_in[2])
        assert _Touches(spec, R, place.p_WM - [0.0, 0.0, MAX_DROP_M], placed, lo_in[2])
        assert _Touches(spec, R, place.p_WM - [0.0, 0.0, place.drop_m + 1e-3], placed, lo_in[2])
        layers.append(place.support_z - lo_in[2])
        placed.append((spec, R, place.p_WM))
    layers = np.array(layers)
    assert np.sum(layers < 1e-6) >= 6 and layers.max() > 0.02  # the floor fills first, then a pile grows


def _DropScene(specs, poses_at, times, duration, damage=None):
    """Free shiitake and a crate: mushroom k is set at pose poses_at(k, placed) -> (R_WM, p_WM)
    at times[k], at rest, and marked released; until then it falls freely far below, touching
    nothing. Returns the contact report and the final positions."""
    from _plants import SapPlantWithCrate
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import Simulator

    from hrc_planner.control.damage import DamageConfig, DamageMonitor
    from hrc_planner.mushroom import MakeShiitakeSdf

    builder, plant, parser, crate = SapPlantWithCrate(CRATE, "operator_crate")
    bodies = []
    for spec in specs:
        (inst,) = parser.AddModelsFromString(MakeShiitakeSdf(spec), "sdf")
        bodies.append(plant.GetBodyByName("shiitake", inst))
    plant.Finalize()
    monitor = builder.AddSystem(DamageMonitor(
        plant, [b.index() for b in bodies], damage or DamageConfig(),
        static_bodies=list(plant.GetBodyIndices(crate)),
    ))  # fmt: skip
    builder.Connect(plant.get_contact_results_output_port(), monitor.GetInputPort("contact_results"))
    simulator = Simulator(builder.Build())
    root = simulator.get_mutable_context()
    pc, mc = plant.GetMyMutableContextFromRoot(root), monitor.GetMyMutableContextFromRoot(root)
    for k, b in enumerate(bodies):
        plant.SetFreeBodyPose(pc, b, RigidTransform([2.0 * k, 5.0, -10.0]))
    placed = []
    for k, (spec, t) in enumerate(zip(specs, times)):
        simulator.AdvanceTo(t)
        for j, (s, _, _) in enumerate(placed):
            X = plant.EvalBodyPoseInWorld(pc, bodies[j])
            placed[j] = (s, X.rotation().matrix(), X.translation())
        R, p = poses_at(k, placed)
        plant.SetFreeBodyPose(pc, bodies[k], RigidTransform(RotationMatrix(R), p))
        plant.SetFreeBodySpatialVelocity(pc, bodies[k], SpatialVelocity.Zero())
        monitor.MarkReleased(mc, k, t)
        placed.append((spec, R, p))
    simulator.AdvanceTo(duration)
    final = [plant.EvalBodyPoseInWorld(pc, b).translation() for b in bodies]
    return monitor.GetOutputPort("contact_report").Eval(mc), final


def test_resting_orientation_lies_on_the_cap_and_the_stipe_end(specs):
    from hrc_planner.mushroom import CalcShiitakeMassProperties, ShiitakeMaterial

    down = np.array([0.0, 0.0, -1.0])
    for spec in specs:
        R = RestingOrientation(spec, spec.R_WM)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        a = R[:, 2]  # the stipe axis, from its cut end (at the origin here) to the cap
        beta = RestingTilt(spec)
        assert 0.1 < beta < 0.6 and a[2] == pytest.approx(np.sin(beta), abs=1e-9)  # on its side
        lowest = -SupportAlong(spec, R, np.zeros(3), down)
        # The lowest points of the stipe's cut end (its rim) and of the cap are level.
        u = down - (down @ a) * a
        rim = 0.5 * spec.stipe_diameter * u / np.linalg.norm(u)
        radii2 = np.array([0.5 * spec.cap_diameter, 0.5 * spec.cap_diameter, 0.5 * spec.cap_thickness]) ** 2
        d_M = R.T @ down
        cap = spec.z_cap * a + R @ (radii2 * d_M) / np.sqrt(radii2 @ d_M**2)
        assert rim[2] == pytest.approx(lowest, abs=1e-9) and cap[2] == pytest.approx(lowest, abs=1e-7)
        # Its centre of mass lies over the line between them: it neither rolls nor topples.
        _, z_com, _, _ = CalcShiitakeMassProperties(spec, ShiitakeMaterial())
        h = a[:2] / np.linalg.norm(a[:2])
        assert rim[:2] @ h < z_com * a[:2] @ h < cap[:2] @ h
    # The turn is the smallest: a mushroom lying so already is not turned.
    R = RestingOrientation(specs[0], specs[0].R_WM)
    np.testing.assert_allclose(RestingOrientation(specs[0], R), R, atol=1e-9)


def test_set_down_mushrooms_are_not_bruised_by_landing(specs):
    # Eight in a row into one crate: the floor fills and two land on the first layer.
    chosen = specs[:8]
    times = [0.4 * k for k in range(8)]

    def gently(k, placed):
        R = RestingOrientation(chosen[k], chosen[k].R_WM)
        return R, PlaceInCrate(chosen[k], R, CRATE, placed).p_WM

    report, final = _DropScene(chosen, gently, times, 3.6)
    assert all(InCrate(CRATE, p) for p in final)  # they stay in the crate
    assert all("landing" not in c for c in report.damage_causes)
    assert not report.damaged.any(), report.peak_force_n
    assert report.peak_force_by_cause_n["landing"] < 0.6 * 25.0


def test_a_mushroom_dropped_from_above_the_rim_records_landing(specs):
    from hrc_planner.control.damage import DamageConfig

    # As the operator used to let go: 3 cm above the rim (12 cm above the floor), as it hung.
    chosen = specs[:2]

    def drop(k, placed):
        return chosen[k].R_WM, np.asarray(CRATE.xyz) + [0.06 * (k - 0.5), 0.0, 0.03]

    report, _ = _DropScene(chosen, drop, [0.0, 0.0], 0.8, DamageConfig(bruise_force_n=10.0))
    assert report.peak_force_by_cause_n["landing"] > 10.0
    assert any(c and c[0] == "landing" for c in report.damage_causes)
    assert all(set(c) <= {"landing", "pile"} for c in report.damage_causes)
