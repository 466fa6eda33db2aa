"""The SE(3)/SO(3) helpers against scipy and OpenCV (to 1e-12, rounding of double precision)."""

import cv2
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from eyehand.vision.se3 import (
    exp_so3,
    invert_pose,
    mean_rotation,
    pose_matrix,
    project_to_so3,
    rotation_angle_deg,
    rotation_log,
    se3_exp,
    skew,
)

RNG = np.random.default_rng(7)
VECTORS = [np.zeros(3), np.array([1e-9, 0.0, 0.0]), np.array([0.3, -0.2, 0.1]), np.array([0.0, 0.0, np.pi - 1e-6]),
           *RNG.normal(size=(5, 3))]


@pytest.mark.parametrize("w", VECTORS)
def test_exp_and_log_agree_with_scipy(w):
    np.testing.assert_allclose(exp_so3(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
    if np.linalg.norm(w) < np.pi:
        # Within 1e-4 rad of pi the log takes the axis from the symmetric part, which loses about eps / (pi -
        # angle) = 1e-10 here (measured 4.4e-11): 1e-9 there, 1e-12 elsewhere.
        np.testing.assert_allclose(rotation_log(exp_so3(w)), w, atol=1e-9 if np.linalg.norm(w) > 3 else 1e-12)
    angle = np.degrees(Rotation.from_rotvec(w).magnitude())
    assert rotation_angle_deg(exp_so3(w)) == pytest.approx(angle, abs=1e-9)


def test_skew_pose_and_inverse():
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(skew(v) @ [4.0, 5.0, 6.0], np.cross(v, [4.0, 5.0, 6.0]))
    assert skew(np.vstack([v, 2 * v])).shape == (2, 3, 3)
    rvec, t = np.array([0.2, -0.4, 0.1]), np.array([1.0, 2.0, 3.0])
    X = pose_matrix(rvec, t)
    np.testing.assert_allclose(X[:3, :3], cv2.Rodrigues(rvec.reshape(3, 1))[0], atol=1e-12)
    np.testing.assert_allclose(invert_pose(X) @ X, np.eye(4), atol=1e-12)


def test_projection_and_mean_give_rotations():
    R = exp_so3([0.1, 0.2, 0.3])
    # Entries perturbed by N(0, 1e-3): the nearest rotation lies within 4 standard deviations of R entry by entry
    # (200 draws: at most 2.5e-3), and is a rotation.
    nearest = project_to_so3(R + 1e-3 * np.random.default_rng(3).normal(size=(3, 3)))
    np.testing.assert_allclose(nearest, R, atol=4e-3)
    np.testing.assert_allclose(nearest @ nearest.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(nearest) > 0
    np.testing.assert_allclose(mean_rotation([exp_so3([0, 0, 0.1]), exp_so3([0, 0, -0.1])]), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("V", [np.zeros(6), np.array([0.1, 0.0, 0.0, 0.0, 0.0, 1e-13]), RNG.normal(size=6)])
def test_se3_exp_is_the_matrix_exponential_of_the_twist(V):
    xi = np.zeros((4, 4))
    xi[:3, :3], xi[:3, 3] = skew(V[3:]), V[:3]
    np.testing.assert_allclose(se3_exp(V, 0.7), expm(0.7 * xi), atol=1e-12)
