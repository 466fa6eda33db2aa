"""Seed 001's closed-form planar pose and its refinement: round trips, OpenCV's IPPE side by side, degenerates."""

import math

import cv2
import numpy as np
import pytest

from eyehand.vision import parts
from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points
from eyehand.vision.features.detect import dot_target_points
from eyehand.vision.pose.planar import (
    PlanarPoseError,
    planar_pose,
    planar_pose_closed_form,
    refine_planar_pose,
    residuals_and_jacobian,
)
from eyehand.vision.pose.stereo import rotation_from_fixed_angles_xyz
from eyehand.vision.se3 import exp_so3
from tests.conftest import pose_xyz_rpy

K = intrinsic_matrix(600.0, 620.0, 321.0, 238.5)
DIST = (-0.12, 0.05)
# Round trips without noise hold to 1e-9 (m, and dimensionless for rotation entries): the closed form is exact,
# so only round-off (about 1e-14 here) amplified by the conditioning of seed eq 8 is left.
EXACT = 1e-9


_pose = pose_xyz_rpy


def _random_pose(rng):
    """The target 0.3-0.6 m in front of the camera, facing it within about 30 deg, any in-plane rotation."""
    rpy = [math.pi + rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)]
    return _pose([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.3, 0.6)], rpy)


def _rotation_deg(A, B):
    return math.degrees(math.acos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)))


def _target(kind):
    if kind == "dots":
        return dot_target_points()  # the eight used dots, on the plane z = 0.3 mm of O
    if kind == "shell":
        return parts.shell_corners()
    if kind == "tilted":  # coplanar points on a plane that is not z = const
        R = rotation_from_fixed_angles_xyz(0.3, -0.2, 0.5)
        return parts.dot_centers() @ R.T + [0.01, -0.02, 0.03]
    return parts.dot_centers()


@pytest.mark.parametrize("kind", ["nine", "dots", "shell", "tilted"])
@pytest.mark.parametrize("dist", [(0.0, 0.0), DIST])
def test_round_trip(kind, dist):
    rng = np.random.default_rng(hash((kind, dist)) % 2**32)
    p_OQ = _target(kind)
    for _ in range(10):
        X_CO = _random_pose(rng)
        uv = project_points(transform_points(X_CO, p_OQ), K, dist)
        closed = planar_pose_closed_form(p_OQ, uv, K, dist)
        np.testing.assert_allclose(closed.X_CO, X_CO, rtol=0, atol=EXACT)
        # Without noise the two depth estimates of seed eq 10 agree.
        assert closed.Z_estimates[0] == pytest.approx(closed.Z_estimates[1], rel=1e-9)
        refined = planar_pose(p_OQ, uv, K, dist)
        np.testing.assert_allclose(refined.X_CO, X_CO, rtol=0, atol=EXACT)
        assert refined.rms_px < 1e-6


def test_the_paper_formulation_gives_the_same_unknowns():
    # Seed 001 eq 6 in its own camera model (focal length f in m, pixel scales alpha in px/m, the camera z
    # axis pointing back, depth f - Z): the rows are ours divided by alpha_x (alpha_y), the unknowns ours up to
    # the signs of R31, R32 -- so its least-squares solution is ours, as the module docstring says.
    f, ax, ay = 0.008, 75000.0, 77500.0  # fx = 600, fy = 620
    p_OQ = parts.dot_centers()
    X_CO = _pose([0.02, -0.01, 0.45], [math.pi + 0.2, -0.1, 0.7])
    uv = project_points(transform_points(X_CO, p_OQ), K)
    Ix, Iy = uv[:, 0] - K[0, 2], uv[:, 1] - K[1, 2]
    Xs, Ys = Ix / ax, Iy / ay  # the paper's Ix*, Iy*
    X, Y = p_OQ[:, 0], p_OQ[:, 1]
    A = np.zeros((2 * len(X), 8))
    A[0::2] = np.column_stack((f * X, f * Y, 0 * X, 0 * X, Xs * X, Xs * Y, f + 0 * X, 0 * X))
    A[1::2] = np.column_stack((0 * X, 0 * X, f * X, f * Y, Ys * X, Ys * Y, 0 * X, f + 0 * X))
    B = np.empty(2 * len(X))
    B[0::2], B[1::2] = Xs, Ys
    M = np.linalg.lstsq(A, B, rcond=None)[0]
    # Paper: M = [R11, R12, R21, R22, R31', R32', X, Y] / (f - Z') with its z axis reversed (R3j' = -R3j) and
    # f - Z' the depth Z of the point O's origin.
    depth = X_CO[2, 3]
    R = X_CO[:3, :3]
    expected = np.array([R[0, 0], R[0, 1], R[1, 0], R[1, 1], -R[2, 0], -R[2, 1], X_CO[0, 3], X_CO[1, 3]]) / depth
    np.testing.assert_allclose(M, expected, rtol=1e-9, atol=1e-12)
    # ... and its eq 10 (Z' = f + 1/|...|, i.e. depth = 1/|...|) is our depth.
    assert 1.0 / math.sqrt(M[0] ** 2 + M[2] ** 2 + M[4] ** 2) == pytest.approx(depth, rel=1e-9)


def test_refined_pose_is_no_worse_than_opencv_ippe():
    # 500 seeded trials of the eight used dots with 0.5 px of Gaussian pixel noise: the median rotation and
    # translation errors of the refined pose (maximum likelihood under this noise) are at most 1.0 times
    # IPPE's on the same points (measured: 0.91 and 0.91 times). The closed form is worse than both (its least
    # squares is algebraic), which is why the refinement exists.
    rng = np.random.default_rng(2024)
    p_OQ = dot_target_points()
    errors = {"closed": [], "refined": [], "ippe": []}
    cv_dist = np.array([DIST[0], DIST[1], 0.0, 0.0, 0.0])
    for _ in range(500):
        X_CO = _random_pose(rng)
        uv = project_points(transform_points(X_CO, p_OQ), K, DIST) + rng.normal(0.0, 0.5, (len(p_OQ), 2))
        closed = planar_pose_closed_form(p_OQ, uv, K, DIST).X_CO
        refined = refine_planar_pose(closed, p_OQ, uv, K, DIST).X_CO
        ok, rvec, tvec = cv2.solvePnP(p_OQ, uv, K, cv_dist, flags=cv2.SOLVEPNP_IPPE)
        assert ok
        ippe = np.eye(4)
        ippe[:3, :3], ippe[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        for key, X in (("closed", closed), ("refined", refined), ("ippe", ippe)):
            errors[key].append((np.linalg.norm(X[:3, 3] - X_CO[:3, 3]), _rotation_deg(X, X_CO)))
    median = {k: np.median(np.array(v), axis=0) for k, v in errors.items()}
    assert median["refined"][0] <= 1.0 * median["ippe"][0], median
    assert median["refined"][1] <= 1.0 * median["ippe"][1], median
    assert median["closed"][1] > median["refined"][1]


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    X = _random_pose(rng)
    p = parts.dot_centers()
    xy = rng.uniform(-0.2, 0.2, (9, 2))
    r0, J = residuals_and_jacobian(X[:3, :3], X[:3, 3], p, xy, 600.0, 620.0)
    h = 1e-7
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        r1, _ = residuals_and_jacobian(exp_so3(d[:3]) @ X[:3, :3], X[:3, 3] + d[3:], p, xy, 600.0, 620.0)
        np.testing.assert_allclose((r1 - r0) / h, J[:, i], rtol=1e-4, atol=1e-2)


def test_exp_so3_is_rodrigues():
    w = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(exp_so3(w), cv2.Rodrigues(w)[0], atol=1e-14)
    np.testing.assert_allclose(exp_so3(np.zeros(3)), np.eye(3))


# Degenerate input: each raises a PlanarPoseError (a ValueError) whose message names the argument.


def _good():
    p_OQ = parts.dot_centers()
    X_CO = _pose([0.0, 0.0, 0.4], [math.pi, 0.1, 0.2])
    return p_OQ, project_points(transform_points(X_CO, p_OQ), K, DIST)


def test_fewer_than_four_points():
    p_OQ, uv = _good()
    with pytest.raises(PlanarPoseError, match="p_OQ, uv: need at least 4 points"):
        planar_pose(p_OQ[:3], uv[:3], K, DIST)


def test_collinear_and_coincident_target_points():
    p_OQ, uv = _good()
    with pytest.raises(PlanarPoseError, match="p_OQ: the target points are collinear"):
        planar_pose(p_OQ[[0, 1, 2, 2]] + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0.01, 0, 0]], uv[:4], K, DIST)
    coincident = p_OQ.copy()
    coincident[3] = coincident[0]
    with pytest.raises(PlanarPoseError, match="p_OQ: points 0 and 3 coincide"):
        planar_pose(coincident, uv, K, DIST)
    off_plane = p_OQ.copy()
    off_plane[4, 2] = 0.01
    with pytest.raises(PlanarPoseError, match="p_OQ: the target points are not coplanar"):
        planar_pose(off_plane, uv, K, DIST)


def test_coincident_and_collinear_image_points():
    p_OQ, uv = _good()
    same = uv.copy()
    same[5] = same[2]
    with pytest.raises(PlanarPoseError, match="uv: points 2 and 5 coincide"):
        planar_pose(p_OQ, same, K, DIST)
    # The plane seen edge-on: every image point on one line, so A M = B is singular.
    line = np.column_stack((np.linspace(100, 500, 9), np.full(9, 240.0)))
    with pytest.raises(PlanarPoseError, match="uv: the image points are collinear .* singular"):
        planar_pose(p_OQ, line, K, (0.0, 0.0))


def test_points_behind_the_camera():
    # Image points of a target that straddles the camera's plane z = 0 (half of it behind the camera) have no
    # solution in front: the closed form's pose puts some points behind.
    p_OQ = np.array([[-0.2, 0, 0], [0.2, 0, 0], [0.2, 0.1, 0], [-0.2, 0.1, 0]])
    X_CO = _pose([0.0, 0.0, 0.05], [0.0, -1.2, 0.0])
    p_CQ = transform_points(X_CO, p_OQ)
    assert (p_CQ[:, 2] < 0).any() and (p_CQ[:, 2] > 0).any()
    uv = p_CQ[:, :2] / p_CQ[:, 2:] * [600, 620] + [321, 238.5]
    with pytest.raises(PlanarPoseError, match="uv: .*behind the camera"):
        planar_pose(p_OQ, uv, K)
    with pytest.raises(PlanarPoseError, match="X_CO: .*behind the camera|uv: .*behind the camera"):
        refine_planar_pose(X_CO, p_OQ, uv, K)


def test_malformed_input():
    p_OQ, uv = _good()
    with pytest.raises(PlanarPoseError, match="uv: has 8 points but p_OQ has 9"):
        planar_pose(p_OQ, uv[:8], K, DIST)
    with pytest.raises(PlanarPoseError, match="uv: contains non-finite"):
        planar_pose(p_OQ, np.where(np.arange(9)[:, None] == 4, np.nan, uv), K, DIST)
    with pytest.raises(PlanarPoseError, match="K: "):
        planar_pose(p_OQ, uv, np.eye(2), DIST)
    with pytest.raises(PlanarPoseError, match="dist: "):
        planar_pose(p_OQ, uv, K, (0.1,))
    with pytest.raises(PlanarPoseError, match="p_OQ: must have shape"):
        planar_pose(p_OQ[:, :1], uv, K, DIST)
    with pytest.raises(ValueError):  # PlanarPoseError is a ValueError
        planar_pose(p_OQ[:2], uv[:2], K, DIST)
