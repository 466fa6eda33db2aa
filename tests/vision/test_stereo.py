"""Stereo reconstruction and seed 000's look-then-move pose: round trips, OpenCV side by side, degenerate input."""

import math

import cv2
import numpy as np
import pytest

from eyehand.vision import parts
from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points
from eyehand.vision.pose.planar import residuals_and_jacobian
from eyehand.vision.pose.stereo import (
    StereoError,
    StereoRig,
    _stereo_residuals,
    diagonal_intersection,
    fixed_angles_xyz,
    orthonormalize,
    refine_stereo_pose,
    rotation_from_fixed_angles_xyz,
    stereo_part_pose,
    stereo_rectangle_pose,
    triangulate,
    triangulate_normalized,
)
from tests.conftest import pose_xyz_rpy

K = intrinsic_matrix(600.0, 600.0, 319.5, 239.5)
K_R = intrinsic_matrix(610.0, 605.0, 322.0, 236.0)
# Round trips without noise hold to 1e-9 (m, and dimensionless for rotation entries): the closed forms are
# exact, so what is left is floating-point round-off (about 1e-13 here) amplified by the conditioning.
EXACT = 1e-9


_pose = pose_xyz_rpy


def _rig(rng, dist=(-0.1, 0.03)):
    """A random stereo pair: baseline 0.06-0.25 m along x, toed in by 0-10 deg."""
    b = rng.uniform(0.06, 0.25)
    toe = math.radians(rng.uniform(0.0, 10.0))
    X_LR = _pose([b, rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005)], [0.0, -2 * toe, 0.0])
    return StereoRig(K, dist, K_R, (dist[0] * 0.8, dist[1]), X_LR)


def _random_part_pose(rng):
    """A part 0.3-0.7 m in front of L, facing it within +-30 deg, any in-plane rotation."""
    rpy = [math.pi + rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)]
    return _pose([rng.uniform(-0.05, 0.1), rng.uniform(-0.05, 0.05), rng.uniform(0.3, 0.7)], rpy)


def _project(rig, X_LS, p_SQ):
    uv_L = project_points(transform_points(X_LS, p_SQ), rig.K_left, rig.dist_left)
    uv_R = project_points(transform_points(np.linalg.inv(rig.X_LR) @ X_LS, p_SQ), rig.K_right, rig.dist_right)
    return uv_L, uv_R


@pytest.mark.parametrize("seed", range(5))
def test_triangulation_round_trip_and_opencv(seed):
    rng = np.random.default_rng(seed)
    rig = _rig(rng)
    p_LQ = np.column_stack((rng.uniform(-0.2, 0.2, 20), rng.uniform(-0.15, 0.15, 20), rng.uniform(0.3, 1.0, 20)))
    uv_L, uv_R = _project(rig, np.eye(4), p_LQ)
    np.testing.assert_allclose(triangulate(uv_L, uv_R, rig), p_LQ, rtol=0, atol=EXACT)
    # OpenCV on the same undistorted normalised points, with P_L = [I | 0] and P_R = [R_RL | p_RL].
    xy_L = cv2.undistortPoints(uv_L.reshape(-1, 1, 2), K, np.array([*rig.dist_left, 0, 0, 0]),
                               criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-15)).reshape(-1, 2)
    xy_R = cv2.undistortPoints(uv_R.reshape(-1, 1, 2), K_R, np.array([*rig.dist_right, 0, 0, 0]),
                               criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-15)).reshape(-1, 2)
    X_RL = np.linalg.inv(rig.X_LR)
    h = cv2.triangulatePoints(np.eye(3, 4), X_RL[:3], xy_L.T, xy_R.T)
    np.testing.assert_allclose((h[:3] / h[3]).T, triangulate_normalized(xy_L, xy_R, rig.X_LR), atol=EXACT)


@pytest.mark.parametrize("seed", range(20))
def test_seed_pose_round_trip(seed):
    # Seed 000 steps 1-6 on exact projections of the shell's corners give X_LS to 1e-9, and the refined pose
    # stays there; the fixed angles reproduce the rotation.
    rng = np.random.default_rng(100 + seed)
    rig = _rig(rng, dist=(0.0, 0.0) if seed % 2 else (-0.12, 0.05))
    X_LS = _random_part_pose(rng)
    corners = parts.shell_corners()
    uv_L, uv_R = _project(rig, X_LS, corners)
    seed_pose = stereo_rectangle_pose(uv_L, uv_R, rig)
    np.testing.assert_allclose(seed_pose.X_LS, X_LS, rtol=0, atol=EXACT)
    np.testing.assert_allclose(seed_pose.p_LQ, transform_points(X_LS, corners), atol=EXACT)
    np.testing.assert_allclose(rotation_from_fixed_angles_xyz(*seed_pose.fixed_angles), X_LS[:3, :3], atol=EXACT)
    refined = stereo_part_pose(uv_L, uv_R, rig, corners)
    assert refined.refined and refined.rms_px < 1e-6
    np.testing.assert_allclose(refined.X_LS, X_LS, rtol=0, atol=EXACT)


def test_seed_axes_follow_the_paper():
    # x* runs from the centre to the middle of the shorter (+x) edge, y* to the middle of the longer (+y) edge:
    # for the shell their lengths are half its length and half its width, and z* = x* x y* is the normal.
    rng = np.random.default_rng(7)
    rig = _rig(rng)
    X_LS = _random_part_pose(rng)
    pose = stereo_rectangle_pose(*_project(rig, X_LS, parts.shell_corners()), rig)
    np.testing.assert_allclose(pose.x_star, X_LS[:3, 0] * parts.SHELL_SIZE[0] / 2, atol=EXACT)
    np.testing.assert_allclose(pose.y_star, X_LS[:3, 1] * parts.SHELL_SIZE[1] / 2, atol=EXACT)
    np.testing.assert_allclose(pose.z_star, np.cross(pose.x_star, pose.y_star))
    np.testing.assert_allclose(pose.p_LSo, X_LS[:3, 3], atol=EXACT)


def test_refinement_beats_the_seed_method_with_noise():
    # With 0.2 px of corner noise (what rendered corners carry) the seed method's tilt rests on disparities
    # alone; the refinement also uses each image's perspective of the known rectangle. Over 200 seeded trials of
    # the eye-in-hand geometry (80 mm baseline, 0.38 m) the refined median rotation error is below half of the
    # seed's (measured: 0.30 against 1.3 deg).
    rng = np.random.default_rng(3)
    rig = StereoRig(K, (-0.1, 0.03), K, (-0.1, 0.03), _pose([0.08, 0, 0], [0, -math.radians(8), 0]))
    errors = {"seed": [], "refined": []}
    for _ in range(200):
        X_LS = _pose([0.04 + rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.38],
                     [math.pi + rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.3, 0.3)])
        uv_L, uv_R = _project(rig, X_LS, parts.shell_corners())
        uv_L, uv_R = uv_L + rng.normal(0, 0.2, uv_L.shape), uv_R + rng.normal(0, 0.2, uv_R.shape)
        for key, refine in (("seed", False), ("refined", True)):
            X = stereo_part_pose(uv_L, uv_R, rig, parts.shell_corners(), refine=refine).X_LS
            errors[key].append(math.degrees(math.acos(np.clip((np.trace(X[:3, :3].T @ X_LS[:3, :3]) - 1) / 2, -1, 1))))
    assert np.median(errors["refined"]) < 0.5 * np.median(errors["seed"])


def test_stereo_jacobian_matches_finite_differences():
    rng = np.random.default_rng(11)
    rig = _rig(rng)
    X_LS = _random_part_pose(rng)
    p = parts.phone_corners()
    xy_L = rng.uniform(-0.2, 0.2, (4, 2))
    xy_R = rng.uniform(-0.2, 0.2, (4, 2))
    X_RL = np.linalg.inv(rig.X_LR)
    f = (600.0, 600.0), (610.0, 605.0)
    r0, J = _stereo_residuals(X_LS[:3, :3], X_LS[:3, 3], p, xy_L, xy_R, *f, X_RL)
    h = 1e-7
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        R = rotation_from_fixed_angles_xyz(0, 0, 0)
        w = d[:3]
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        R = (np.eye(3) + W + W @ W / 2) @ X_LS[:3, :3]
        r1, _ = _stereo_residuals(R, X_LS[:3, 3] + d[3:], p, xy_L, xy_R, *f, X_RL)
        np.testing.assert_allclose((r1 - r0) / h, J[:, i], rtol=1e-4, atol=1e-2)
    # One camera's Jacobian is the planar one.
    r, J1 = residuals_and_jacobian(X_LS[:3, :3], X_LS[:3, 3], p, xy_L, *f[0])
    np.testing.assert_allclose(J1, J[:8])


def test_fixed_angles():
    rng = np.random.default_rng(5)
    for _ in range(50):
        angles = (rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi))
        R = rotation_from_fixed_angles_xyz(*angles)
        np.testing.assert_allclose(fixed_angles_xyz(R), angles, atol=1e-12)
        # X-Y-Z fixed angles: alpha about the fixed X first, then beta about Y, then gamma about Z.
        a, b, g = angles
        Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
        Rz = np.array([[math.cos(g), -math.sin(g), 0], [math.sin(g), math.cos(g), 0], [0, 0, 1]])
        np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)
    # Gimbal lock: beta = +-90 deg keeps the rotation, with alpha set to 0.
    for beta in (math.pi / 2, -math.pi / 2):
        R = rotation_from_fixed_angles_xyz(0.3, beta, -0.4)
        a, b, g = fixed_angles_xyz(R)
        assert a == 0.0 and b == pytest.approx(beta)
        np.testing.assert_allclose(rotation_from_fixed_angles_xyz(a, b, g), R, atol=1e-12)


def test_orthonormalize_gives_the_nearest_rotation():
    rng = np.random.default_rng(2)
    R = rotation_from_fixed_angles_xyz(0.2, -0.4, 1.0)
    M = R + rng.normal(0, 1e-3, (3, 3))
    Q = orthonormalize(M)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-14)
    assert np.linalg.det(Q) == pytest.approx(1.0)
    assert np.linalg.norm(Q - R) <= np.linalg.norm(M - R)


@pytest.mark.parametrize("seed", range(5))
def test_seed_rotation_is_the_svd_nearest_rotation_with_noise(seed):
    # Step 5's closed form (x* and y* turned by the same angle in their plane) is the SVD's nearest rotation to
    # [x*/|x*|, y*/|y*|, z*/|z*|] when noise makes x* and y* skew: to 1e-12 (rounding of either, with margin).
    rng = np.random.default_rng(300 + seed)
    rig = _rig(rng)
    uv_L, uv_R = _project(rig, _random_part_pose(rng), parts.shell_corners())
    pose = stereo_rectangle_pose(uv_L + rng.normal(0, 2.0, (4, 2)), uv_R + rng.normal(0, 2.0, (4, 2)), rig)
    M = np.column_stack([a / np.linalg.norm(a) for a in (pose.x_star, pose.y_star, pose.z_star)])
    assert abs(M[:, 0] @ M[:, 1]) > 1e-4  # the noise made x* and y* skew
    np.testing.assert_allclose(pose.X_LS[:3, :3], orthonormalize(M), rtol=0, atol=1e-12)


def test_diagonal_intersection_is_the_image_of_the_centre():
    X = _pose([0.02, 0.01, 0.5], [math.pi + 0.4, 0.3, 0.7])
    uv = project_points(transform_points(X, parts.phone_corners()), K)
    centre = project_points(transform_points(X, np.zeros((1, 3))), K)[0]
    np.testing.assert_allclose(diagonal_intersection(uv), centre, atol=1e-9)


# Degenerate input: each raises a StereoError (a ValueError) whose message names the argument.


def _good():
    rng = np.random.default_rng(0)
    rig = _rig(rng)
    return rig, *_project(rig, _random_part_pose(rng), parts.shell_corners())


def test_a_rig_is_checked_once_and_cannot_change_after():
    # A StereoRig keeps its checked calibration (the per-frame checks cost more than the pose's own arithmetic
    # in the closed loop), so its arrays are read-only copies: the caller's arrays stay writable, the rig's
    # cannot be changed under its kept checks, and a rig that fails them fails on every use.
    rig, uv_L, uv_R = _good()
    X_LR = np.array(rig.X_LR)
    kept = StereoRig(rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, X_LR)
    first = stereo_part_pose(uv_L, uv_R, kept, parts.shell_corners())
    X_LR[0, 3] += 0.01
    assert X_LR.flags.writeable and not kept.X_LR.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        kept.X_LR[0, 3] = 0.0
    np.testing.assert_array_equal(stereo_part_pose(uv_L, uv_R, kept, parts.shell_corners()).X_LS, first.X_LS)
    flat = StereoRig(K, (0, 0), K, (0, 0), np.eye(4))
    for _ in range(2):
        with pytest.raises(StereoError, match="X_LR.*zero baseline"):
            stereo_part_pose(uv_L, uv_R, flat, parts.shell_corners())


def test_zero_baseline():
    rig, uv_L, uv_R = _good()
    flat = StereoRig(K, (0, 0), K, (0, 0), np.eye(4))
    with pytest.raises(StereoError, match="X_LR.*zero baseline"):
        stereo_rectangle_pose(uv_L, uv_R, flat)
    with pytest.raises(StereoError, match="X_LR.*zero baseline"):
        triangulate(uv_L, uv_R, flat)
    with pytest.raises(StereoError, match="X_LR"):
        triangulate_normalized(np.zeros((1, 2)), np.zeros((1, 2)), np.eye(4))


def test_points_behind_a_camera():
    rig = StereoRig(K, (0, 0), K, (0, 0), _pose([0.1, 0, 0], [0, 0, 0]))
    # Rays that meet behind the cameras: the right pixel lies left of the left pixel's (negative disparity).
    uv_L = np.array([[300.0, 240.0]])
    uv_R = np.array([[340.0, 240.0]])
    with pytest.raises(StereoError, match="uv_L, uv_R.*behind"):
        triangulate(uv_L, uv_R, rig)


def test_parallel_rays():
    rig = StereoRig(K, (0, 0), K, (0, 0), _pose([0.1, 0, 0], [0, 0, 0]))
    with pytest.raises(StereoError, match="parallel"):
        triangulate(np.array([[300.0, 240.0]]), np.array([[300.0, 240.0]]), rig)


def test_degenerate_quadrilaterals():
    rig, uv_L, uv_R = _good()
    coincident = uv_L.copy()
    coincident[1] = coincident[0]
    with pytest.raises(StereoError, match="uv_L: two corners coincide"):
        stereo_rectangle_pose(coincident, uv_R, rig)
    collinear = np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 100.0], [400.0, 100.0]])
    undistorted = StereoRig(K, (0, 0), K, (0, 0), rig.X_LR)
    with pytest.raises(StereoError, match="uv_R.*parallel"):
        stereo_rectangle_pose(uv_L, collinear, undistorted)
    crossed = uv_L[[0, 2, 1, 3]]
    with pytest.raises(StereoError, match="uv_L.*do not cross"):
        stereo_rectangle_pose(crossed, uv_R, rig)


def test_malformed_input():
    rig, uv_L, uv_R = _good()
    with pytest.raises(StereoError, match=r"uv_L: must have shape \(4, 2\)"):
        stereo_rectangle_pose(uv_L[:3], uv_R, rig)
    with pytest.raises(StereoError, match="uv_R.*non-finite"):
        stereo_rectangle_pose(uv_L, np.full((4, 2), np.nan), rig)
    with pytest.raises(StereoError, match="calibration"):
        stereo_rectangle_pose(uv_L, uv_R, object())
    with pytest.raises(StereoError, match="uv_R"):
        triangulate(uv_L, uv_R[:2], rig)
    with pytest.raises(StereoError, match="p_SQ"):
        refine_stereo_pose(np.eye(4), np.zeros((2, 3)), uv_L[:2], uv_R[:2], rig)
    bad = StereoRig(K, (0, 0), K, (0, 0), np.diag([2.0, 1.0, 1.0, 1.0]) + np.eye(4, k=3) * 0.1)
    with pytest.raises(StereoError, match="X_LR.*rotation"):
        triangulate(uv_L, uv_R, bad)


@pytest.mark.parametrize("seed", range(4))
def test_part_pose_in_one_call_equals_the_step_by_step_pose(seed):
    # stereo_part_pose refines in one compiled call (the step-by-step path is its fallback): on noisy corners it
    # must give the seed method's pose, refined by refine_stereo_pose. Both run the same arithmetic, but
    # refine_stereo_pose re-orthonormalises its start (round-off, 1e-16), so the poses agree to 1e-12 (m, and
    # dimensionless for rotation entries), far below any estimate's error; the seed's fields are the seed's.
    rng = np.random.default_rng(seed)
    rig = _rig(rng)
    uv_L, uv_R = _project(rig, _random_part_pose(rng), parts.shell_corners())
    uv_L, uv_R = uv_L + rng.normal(0, 0.3, uv_L.shape), uv_R + rng.normal(0, 0.3, uv_R.shape)
    pose = stereo_part_pose(uv_L, uv_R, rig, parts.shell_corners())
    seed_pose = stereo_rectangle_pose(uv_L, uv_R, rig)
    X_LS, rms = refine_stereo_pose(seed_pose.X_LS, parts.shell_corners(), uv_L, uv_R, rig)
    assert pose.refined
    np.testing.assert_allclose(pose.X_LS, X_LS, atol=1e-12)
    assert abs(pose.rms_px - rms) < 1e-9 and rms > 0.05  # the noise leaves residuals
    for field in ("p_LQ", "p_LSo", "x_star", "y_star", "z_star"):
        np.testing.assert_array_equal(getattr(pose, field), getattr(seed_pose, field))
