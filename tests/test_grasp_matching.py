"""Detector grasps matched to the shelf's stipes by position, validated and completed
(hrc_planner.grasp.matching), with hand-built stipes and camera-ray frames."""

import numpy as np
import pytest

pytest.importorskip("pydrake")

from pydrake.math import RigidTransform, RotationMatrix  # noqa: E402

from hrc_planner.grasp.matching import MatchConfig, MatchGrasps, Present, StipeGeometry  # noqa: E402
from hrc_planner.grasp.types import GraspCandidate  # noqa: E402

CAMERA = np.array([0.0, -0.5, 0.9])


def _stipes():
    """Two stipes leaving a bag front (y = 0) toward the camera side, tilted up 30 deg; 4 cm
    long, 15 mm thick, 10 cm apart; caps 1 cm beyond the gills."""
    axis = np.array([0.0, -np.cos(np.pi / 6), np.sin(np.pi / 6)])
    root = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    return StipeGeometry(root=root, axis=np.tile(axis, (2, 1)), length=np.array([0.04, 0.04]),
                         diameter=np.array([0.015, 0.015]), cap=root + 0.05 * axis)  # fmt: skip


def _detected(p, jaw_across=True, opening=0.02, quality=0.8):
    """A grasp as `lift_grasp` gives it: +z along the camera ray to p, +y the jaw axis (across
    the stipe's image direction, or along it), x = y x z."""
    z = p - CAMERA
    z /= np.linalg.norm(z)
    a = _stipes().axis[0]
    along = a - np.dot(a, z) * z
    along /= np.linalg.norm(along)
    y = np.cross(z, along) if jaw_across else along
    return GraspCandidate(RigidTransform(RotationMatrix(np.column_stack([np.cross(y, z), y, z])), p), opening,
                          quality)  # fmt: skip


def _on_stipe(i, fraction, offset=0.0):
    s = _stipes()
    side = np.cross(s.axis[i], [1.0, 0.0, 0.0])
    return s.root[i] + fraction * s.length[i] * s.axis[i] + offset * side / np.linalg.norm(side)


def test_candidate_near_a_stipe_gets_its_id_and_the_convention():
    p = _on_stipe(1, 0.6, offset=0.007)  # the visible surface, 7 mm off the axis
    (g,), reasons = MatchGrasps([_detected(p, opening=0.012)], _stipes())
    assert reasons == ["matched"] and g.mushroom_id == 1
    s = _stipes()
    R = g.X_WG.rotation().matrix()
    assert np.allclose(R[:, 0], s.axis[1])  # x along the stipe toward the cap
    assert abs(np.dot(R[:, 2], s.axis[1])) < 1e-9  # approach perpendicular to the stipe
    ray = (p - CAMERA) / np.linalg.norm(p - CAMERA)
    assert np.dot(R[:, 2], ray) > 0.5  # from the camera's side, as the network approached
    assert np.allclose(np.cross(R[:, 2], R[:, 0]), R[:, 1])  # y = z x x: the jaws across it
    q = g.X_WG.translation()
    assert np.linalg.norm(np.cross(q - s.root[1], s.axis[1])) < 1e-9  # origin on the axis
    assert np.dot(q - s.root[1], s.axis[1]) == pytest.approx(np.dot(p - s.root[1], s.axis[1]))
    assert g.opening == pytest.approx(0.015 + MatchConfig().min_clearance)  # widened to clear it
    assert g.quality == 0.8


def test_candidate_far_from_every_mushroom_gets_none():
    g0 = _detected(np.array([0.5, -0.05, 1.0]))
    (g,), reasons = MatchGrasps([g0], _stipes())
    assert g.mushroom_id is None and reasons == ["no_stipe"]
    assert g.X_WG.IsExactlyEqualTo(g0.X_WG)  # left as detected


@pytest.mark.parametrize("fraction, jaw_across, reason", [
    (0.15, True, "band"),  # near the bag: not the upper-middle stipe
    (0.95, True, "band"),  # under the gills
    (0.6, False, "angle"),  # the jaws would close along the stipe
])  # fmt: skip
def test_validation_rejects(fraction, jaw_across, reason):
    cfg = MatchConfig(clamp_to_band=False)
    (g,), reasons = MatchGrasps([_detected(_on_stipe(0, fraction), jaw_across)], _stipes(), cfg)
    assert reasons == [reason] and g.mushroom_id is None


@pytest.mark.parametrize("fraction, moved_to", [(0.15, 0.4), (0.95, 0.85), (0.6, 0.6)])
def test_a_grasp_outside_the_grip_band_is_moved_along_its_stipe_into_it(fraction, moved_to):
    """The network found the stipe and the jaws' angle: the pads close on the upper middle."""
    s = _stipes()
    (g,), reasons = MatchGrasps([_detected(_on_stipe(0, fraction))], s)
    assert reasons == ["matched"] and g.mushroom_id == 0
    q = g.X_WG.translation()
    assert np.linalg.norm(np.cross(q - s.root[0], s.axis[0])) < 1e-9  # on the axis
    assert np.dot(q - s.root[0], s.axis[0]) == pytest.approx(moved_to * s.length[0])
    (g,), reasons = MatchGrasps([_detected(_on_stipe(0, fraction), False)], s)  # the jaws along it
    assert reasons == ["angle"] and g.mushroom_id is None


def _seen_from(view_deg, jaw_deg):
    """A grasp on stipe 0 (at 0.6 of it) seen along a ray `view_deg` from the stipe axis, its
    jaws turned `jaw_deg` in the image from across the stipe."""
    s = _stipes()
    a, p = s.axis[0], _on_stipe(0, 0.6)
    n = np.cross(a, [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    v = np.deg2rad(view_deg)
    z = np.cos(v) * -a + np.sin(v) * n  # from the camera to p; the camera on the cap's side
    along = a - np.dot(a, z) * z
    along /= np.linalg.norm(along)
    j = np.deg2rad(jaw_deg)
    y = np.cos(j) * np.cross(z, along) + np.sin(j) * along
    return GraspCandidate(RigidTransform(RotationMatrix(np.column_stack([np.cross(y, z), y, z])), p), 0.02, 0.8)


@pytest.mark.parametrize("view_deg, jaw_deg, reason", [
    (90.0, 30.0, "matched"),  # from the side: within max_angle_deg (35)
    (90.0, 50.0, "angle"),
    (30.0, 50.0, "matched"),  # foreshortened to half its length: within 35 / sin(30 deg) = 70 deg
    (30.0, 80.0, "angle"),
    (15.0, 0.0, "end_on"),  # sin(15 deg) = 0.26 < min_side_view
])  # fmt: skip
def test_the_jaw_angle_check_widens_as_the_stipe_is_foreshortened(view_deg, jaw_deg, reason):
    assert MatchGrasps([_seen_from(view_deg, jaw_deg)], _stipes())[1] == [reason]


def test_reach_and_workspace():
    g = _detected(_on_stipe(0, 0.6))
    far = MatchConfig(reach_origin=[0.0, -1.5, 1.0], max_reach=0.8)
    assert MatchGrasps([g], _stipes(), far)[1] == ["reach"]
    near = MatchConfig(reach_origin=[0.0, -0.5, 1.0], max_reach=0.8)
    assert MatchGrasps([g], _stipes(), near)[1] == ["matched"]
    # Outside the robot's workspace a mushroom is not a match (nor, then, any other).
    assert MatchGrasps([g], _stipes(), MatchConfig(workspace=[False, True]))[1] == ["no_stipe"]


def test_removed_mushroom_is_not_matched():
    s = _stipes()
    caps = np.column_stack([s.cap, [0.03, 0.03]])
    assert Present(s, caps).tolist() == [True, True]
    moved = caps.copy()
    moved[0, :3] += [0.0, -0.05, 0.02]  # in the gripper, on its way out
    assert Present(s, moved).tolist() == [False, True]
    assert Present(s, caps, status=np.array([0, 2])).tolist() == [True, False]
    # The operator's hand on a cap leaves the mushroom on its bag (GRIPPED_BY_OPERATOR, 5).
    assert Present(s, caps, status=np.array([5, 1])).tolist() == [True, False]
    assert Present(s, caps[:1]).tolist() == [True, False]  # no cap reported: not on the shelf
    g = _detected(_on_stipe(0, 0.6))
    (out,), reasons = MatchGrasps([g], s, present=Present(s, moved))
    assert reasons == ["gone"] and out.mushroom_id is None


def test_rolls_about_the_stipe_follow_the_network_approach():
    cfg = MatchConfig(rolls_deg=(0.0, -45.0, 45.0))
    p = _on_stipe(0, 0.6)
    out, reasons = MatchGrasps([_detected(p)], _stipes(), cfg)
    assert reasons == ["matched"] and [g.mushroom_id for g in out] == [0, 0, 0]
    assert [g.quality for g in out] == pytest.approx([0.8, 0.79, 0.78])
    z0 = out[0].X_WG.rotation().col(2)
    for g, roll in zip(out, (0.0, 45.0, 45.0)):
        R = g.X_WG.rotation().matrix()
        assert np.allclose(R[:, 0], _stipes().axis[0]) and np.allclose(g.X_WG.translation(), out[0].X_WG.translation())
        assert np.degrees(np.arccos(np.clip(np.dot(R[:, 2], z0), -1, 1))) == pytest.approx(roll, abs=1e-6)
    with pytest.raises(ValueError):
        MatchConfig(rolls_deg=(45.0,))


def test_rolls_from_below_turn_from_the_approach_straight_up_at_the_stipe():
    s = _stipes()
    cfg = MatchConfig(rolls_deg=(0.0, 90.0), roll_reference="below")
    out, reasons = MatchGrasps([_detected(_on_stipe(0, 0.6))], s, cfg)
    assert reasons == ["matched"] and len(out) == 2
    a = s.axis[0]
    up = np.array([0.0, 0.0, 1.0]) - a[2] * a
    z = out[0].X_WG.rotation().col(2)
    np.testing.assert_allclose(z, up / np.linalg.norm(up), atol=1e-9)  # approaching from below
    assert abs(np.dot(out[1].X_WG.rotation().col(2), z)) < 1e-9  # turned a quarter about the stipe
    np.testing.assert_allclose(out[1].X_WG.rotation().col(0), a, atol=1e-9)
    both = MatchGrasps([_detected(_on_stipe(0, 0.6))], s, MatchConfig(rolls_deg=(0.0, 90.0), roll_reference="both"))[0]
    camera = MatchGrasps([_detected(_on_stipe(0, 0.6))], s, MatchConfig(rolls_deg=(0.0, 90.0)))[0]
    assert len(both) == 4 and [g.quality for g in both] == sorted((g.quality for g in both), reverse=True)
    for g, h in zip(both, camera + out):  # the camera's rolls, then those from below
        assert g.X_WG.IsNearlyEqualTo(h.X_WG, 1e-12)
    with pytest.raises(ValueError, match="roll_reference"):
        MatchConfig(roll_reference="above")
