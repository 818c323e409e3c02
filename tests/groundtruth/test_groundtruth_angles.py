"""Joint angles from tag rotations: geometry, offsets, rendered-and-detected accuracy, fusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from groundtruth_rig import Rig

from gripstate.groundtruth.angles import (
    average_rotations,
    calibrate_offsets,
    estimate_camera_rotations,
    fused_joint_angles,
    rot_z,
    signed_angle_z,
)
from gripstate.groundtruth.apriltag import TagLayout, resolve_ambiguity
from gripstate.groundtruth.camera import Camera

ACCURACY_DEG = 0.5  # the seed paper's stated accuracy of its tag rig


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_signed_angle_recovers_rotation_about_z_in_any_common_frame() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        W = _random_rotation(rng)  # arbitrary camera/world frame
        Ra = W @ rot_z(rng.uniform(-np.pi, np.pi))
        delta = rng.uniform(-3.0, 3.0)
        got = float(signed_angle_z(Ra, Ra @ rot_z(delta)))
        assert got == pytest.approx(delta, abs=1e-9)
        assert float(signed_angle_z(Ra @ rot_z(delta), Ra)) == pytest.approx(-delta, abs=1e-9)


def test_signed_angle_is_insensitive_to_small_normal_errors() -> None:
    # A tag's normal is its worst-determined axis; 1 deg of tilt must not move the angle much.
    Ra = np.eye(3)
    Rb = rot_z(math.radians(40)) @ _rot_x(math.radians(1.0))
    assert math.degrees(float(signed_angle_z(Ra, Rb))) == pytest.approx(40.0, abs=0.01)


def test_average_rotations_is_the_weighted_midpoint() -> None:
    R = _random_rotation(np.random.default_rng(3))
    a = math.radians(30)
    mid = average_rotations(np.stack([R, R @ rot_z(a)]))
    assert np.allclose(mid, R @ rot_z(a / 2), atol=1e-9)
    assert np.allclose(average_rotations(np.stack([R, R @ rot_z(a)]), np.array([1, 0])), R)


def _poses_across_ranges(rig: Rig) -> list[np.ndarray]:
    """Poses in which every joint visits its opening limit, its closing limit and between."""
    lo, hi = np.asarray(rig.hand.lower_rad()), np.asarray(rig.hand.upper_rad())
    fracs = [0.0, 1.0, 0.5, 0.1, 0.9, 0.3, 0.7, 0.2]
    F, J = lo.shape
    idx = (np.arange(len(fracs))[:, None, None] + np.arange(F)[:, None] + np.arange(J)) % len(fracs)
    return [lo + np.asarray(fracs)[i] * (hi - lo) for i in idx]


@pytest.fixture(scope="module")
def errors(rig: Rig, calibrated_layout: TagLayout) -> dict[str, np.ndarray]:
    """Absolute errors (P, F, J) in degrees: camera 1 alone, camera 2 alone, fused."""
    rng = np.random.default_rng(11)
    cams = list(rig.cameras)
    out: dict[str, list[np.ndarray]] = {"cam1": [], "cam2": [], "fused": []}
    for q in _poses_across_ranges(rig):
        obs = rig.observe(q, rng, calibrated_layout)
        out["cam1"].append(fused_joint_angles([obs[0]], [cams[0]], calibrated_layout) - q)
        out["cam2"].append(fused_joint_angles([obs[1]], [cams[1]], calibrated_layout) - q)
        out["fused"].append(fused_joint_angles(obs, cams, calibrated_layout) - q)
    return {k: np.degrees(np.abs(np.stack(v))) for k, v in out.items()}


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(e**2)))


def test_calibrated_offsets_match_how_the_tags_were_stuck_on(
    rig: Rig, calibrated_layout: TagLayout
) -> None:
    # Only differences along a chain are defined: compare each tag with the palm tag.
    cal = {t.id: t.offset_deg for t in calibrated_layout.tags}
    palm = 0
    for t in calibrated_layout.tags:
        want = rig.true_offsets_deg[t.id] - rig.true_offsets_deg[palm]
        got = cal[t.id] - cal[palm]
        assert math.remainder(got - want, 360) == pytest.approx(0.0, abs=0.5), t


def test_rendered_tags_give_joint_angles_within_half_a_degree(
    errors: dict[str, np.ndarray],
) -> None:
    assert np.isfinite(errors["fused"]).all(), "every joint seen by at least one camera"
    for name, e in errors.items():
        assert np.isfinite(e).mean() > 0.9, name
        assert np.nanmax(e) < ACCURACY_DEG, (name, np.nanmax(e))


def test_two_cameras_are_at_least_as_accurate_as_one(errors: dict[str, np.ndarray]) -> None:
    fused = _rms(errors["fused"])
    assert fused <= _rms(errors["cam1"])
    assert fused <= _rms(errors["cam2"])
    assert np.isfinite(errors["fused"]).sum() >= np.isfinite(errors["cam1"]).sum()


def test_closing_a_joint_increases_its_angle(rig: Rig, calibrated_layout: TagLayout) -> None:
    rng = np.random.default_rng(5)
    q0 = np.radians(np.tile([20.0, 30.0, 0.0], (rig.hand.n_fingers, 1)))
    step = np.radians(np.tile([4.0, 6.0, 8.0], (rig.hand.n_fingers, 1)))
    cams = list(rig.cameras)
    a = fused_joint_angles(rig.observe(q0, rng, calibrated_layout), cams, calibrated_layout)
    b = fused_joint_angles(rig.observe(q0 + step, rng, calibrated_layout), cams, calibrated_layout)
    assert np.all(np.degrees(b - a) == pytest.approx(np.degrees(step), abs=ACCURACY_DEG))


def test_fusion_without_extrinsics_estimates_the_camera_rotation(
    rig: Rig, calibrated_layout: TagLayout
) -> None:
    bare = [
        Camera(c.K, c.dist, c.image_size, name=c.name) for c in rig.cameras
    ]  # no extrinsics: camera 1's frame becomes the world
    rng = np.random.default_rng(2)
    q = np.radians(np.tile([35.0, 45.0, 10.0], (rig.hand.n_fingers, 1)))
    frames = [rig.observe(q, rng, calibrated_layout) for _ in range(2)]
    R = estimate_camera_rotations(frames, bare)
    c1, c2 = rig.cameras
    true_R12 = c1.R_world_camera.T @ c2.R_world_camera
    err = np.degrees(np.arccos(np.clip((np.trace(R[1].T @ true_R12) - 1) / 2, -1, 1)))
    assert err < 0.2
    got = fused_joint_angles(frames[0], bare, calibrated_layout, R)
    assert np.max(np.degrees(np.abs(got - q))) < ACCURACY_DEG


def test_offsets_calibrated_at_a_pose_reproduce_that_pose(rig: Rig) -> None:
    rng = np.random.default_rng(4)
    cams = list(rig.cameras)
    q_known = np.radians(np.tile([10.0, 20.0, -30.0], (rig.hand.n_fingers, 1)))
    layout = calibrate_offsets(rig.layout, [rig.observe(q_known, rng)], cams, q_known)
    again = fused_joint_angles(rig.observe(q_known, rng, layout), cams, layout)
    assert np.max(np.degrees(np.abs(again - q_known))) < 0.2
    assert layout.calibration["known_pose_deg"][0] == pytest.approx([10.0, 20.0, -30.0])


def test_calibration_names_tags_that_were_not_seen(rig: Rig) -> None:
    rng = np.random.default_rng(6)
    obs = rig.observe(rig.known_pose(), rng)
    for o in obs:
        o.pop(5, None)
    with pytest.raises(
        ValueError, match=r"tags \[5\] never seen; tags \[6\] seen without their parent"
    ):
        calibrate_offsets(rig.layout, [obs], list(rig.cameras), rig.known_pose())


def test_ambiguous_pose_is_resolved_by_the_shared_normal(rig: Rig) -> None:
    rng = np.random.default_rng(8)
    obs = rig.observe(rig.known_pose(), rng)[0]
    tag = 4
    o = obs[tag]
    assert o.alternatives, "IPPE returns the mirror pose too"
    alt_R, alt_t, alt_e = o.alternatives[0]
    flipped = dict(obs)
    flipped[tag] = type(o)(
        tag, o.corners_px, alt_R, alt_t, alt_e, o.area_px, [(o.R, o.t_m, o.error_px)]
    )
    fixed = resolve_ambiguity(flipped)
    assert np.allclose(fixed[tag].R, o.R)
    assert np.allclose(resolve_ambiguity(obs)[tag].R, o.R)


def test_tag_pose_accounts_for_lens_distortion() -> None:
    import cv2

    from gripstate.groundtruth.apriltag import tag_pose
    from gripstate.groundtruth.synthetic import look_at_camera

    cam = look_at_camera((0.0, 0.0, 0.5), name="wide")
    cam.dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])  # strong barrel distortion
    h = 0.008
    square = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    R_true = _rot_x(math.radians(20)) @ rot_z(math.radians(35))  # tag -> camera
    t_true = np.array([0.15, 0.08, 0.45])  # far off-centre, where distortion is large
    px, _ = cv2.projectPoints(square, cv2.Rodrigues(R_true)[0], t_true, cam.K, cam.dist)
    o = tag_pose(px.reshape(4, 2), 2 * h, cam)
    assert o is not None
    assert math.degrees(float(signed_angle_z(R_true, o.R))) == pytest.approx(0.0, abs=0.01)
    np.testing.assert_allclose(o.t_m, t_true, atol=1e-5)
    ignored = Camera(cam.K, np.zeros(5), cam.image_size)
    wrong = tag_pose(px.reshape(4, 2), 2 * h, ignored)
    assert abs(math.degrees(float(signed_angle_z(R_true, wrong.R)))) > 0.05 or not np.allclose(
        wrong.t_m, t_true, atol=1e-3
    )
