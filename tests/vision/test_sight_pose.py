"""Seed 001's PI law on the eye-in-hand place through the shell's holes: the dot pair's pose against the one
its holes give (eyehand.vision.servo.sight.sight_pose_goal), closed on a kinematic model of the rig."""

import numpy as np
import pytest

from eyehand.vision import parts
from eyehand.vision.camera_model import transform_points
from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.laws import PiLaw, ServoError, pair_frame, pose_error_camera, ray_plane_points
from eyehand.vision.servo.sight import sight_pose_goal


def _exp(w):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def _pose(R, p):
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


HOVER = 0.002
X_WP = _pose(_exp([0, 0, np.radians(-5)]), [0.45, -0.06, 0.007])
X_WS_GOAL = X_WP @ parts.X_PS_SEATED @ _pose(np.eye(3), [0, 0, HOVER])  # level, HOVER above the seat
# The left camera on the tool, seen from the shell: 0.13 m above it, 60 mm off the holes' line, pitched back.
X_SL = _pose(_exp([np.pi + np.radians(19), 0, 0]), [0.0, -0.07, 0.13])


def _measure(X_WS):
    """The dots and rims in L (exact), the world's up and the shell's normal in L, for the shell at X_WS."""
    X_WL = X_WS @ X_SL
    X_LW = np.linalg.inv(X_WL)
    dots = transform_points(X_LW @ X_WP, parts.sight_centers())
    rims = transform_points(X_LW @ X_WS, parts.sight_centers())
    return dots, rims, X_LW[:3, :3] @ [0, 0, 1.0], X_LW[:3, :3] @ X_WS[:3, 2]


def test_the_pi_law_on_the_holes_goal_seats_the_shell_at_its_hover():
    # The shell 4 mm and 3 mm off its hover, 6 mm high, yawed 3 deg and tilted 2 deg (a transfer under
    # calibration error): the PI law in L (20 Hz, the twist applied for one period) on the error between the dot
    # pair and its holes' goal (drop = thickness + hover along the shell's normal) brings the shell to its level
    # hover above the seat. Gains of assembly-pbvs-pi (Kp = Ki = 4: the integrator's two poles at -2/s). Exact
    # measurements, so the bounds (10 um, 0.01 deg after 6 s: e^-12 of the start) are numerical, far below the
    # 0.2 mm / 0.2 deg the assembly must meet.
    X_WS = X_WS_GOAL @ _pose(_exp([np.radians(2), 0, np.radians(3)]), [0.004, -0.003, 0.006])
    law = PiLaw(Kp=4.0, Ki=4.0, period=0.05, windup_limit=[0.05] * 3 + [0.2] * 3, output_limit=[0.05] * 3 + [0.3] * 3)
    integral, errors = np.zeros(6), []
    drop = parts.SHELL_SIZE[2] + HOVER
    for _ in range(120):
        dots, rims, up, normal = _measure(X_WS)
        X, X_desired = sight_pose_goal(dots, rims, up=up, normal=normal, drop=-drop * normal)
        e = pose_error_camera(X, X_desired)
        errors.append(np.linalg.norm(e))
        v_C, integral = law.step(e, integral)
        # The rig, the tool and the shell move as one body by the camera twist [v; w] (in L) for one period.
        X_WL = X_WS @ X_SL
        X_WL_next = _pose(X_WL[:3, :3] @ _exp(v_C[3:] * 0.05), X_WL[:3, 3] + X_WL[:3, :3] @ v_C[:3] * 0.05)
        X_WS = X_WL_next @ np.linalg.inv(X_SL)
    assert errors[20] < 0.2 * errors[0]
    E = np.linalg.inv(X_WS_GOAL) @ X_WS
    assert np.linalg.norm(E[:3, 3]) < 1e-5
    assert np.degrees(np.linalg.norm(rotation_log(E[:3, :3]))) < 1e-2


def test_the_goal_error_names_the_offset_and_the_yaw():
    # The shell 1 mm along the phone's x past its hover, level: the dots appear 1 mm off in L (exactly, to
    # rounding). Yawed 1 deg instead: the turn is 1 deg about the vertical, nothing else.
    for offset, yaw_deg, e_mm, e_deg in (([0.001, 0, 0], 0.0, 1.0, 0.0), ([0, 0, 0], 1.0, None, 1.0)):
        dots, rims, up, normal = _measure(X_WS_GOAL @ _pose(_exp([0, 0, np.radians(yaw_deg)]), offset))
        X, X_desired = sight_pose_goal(dots, rims, up=up, normal=normal,
                                       drop=-(parts.SHELL_SIZE[2] + HOVER) * normal)
        e = pose_error_camera(X, X_desired)
        if e_mm is not None:
            assert 1e3 * np.linalg.norm(e[:3]) == pytest.approx(e_mm, abs=1e-9)
        assert np.degrees(np.linalg.norm(e[3:])) == pytest.approx(e_deg, abs=1e-9)
        assert np.linalg.norm(e[3:] - (e[3:] @ up) * up) < 1e-12  # a turn about the vertical only


def test_a_pair_along_its_normal_is_refused():
    with pytest.raises(ServoError, match="along the normal"):
        pair_frame([0, 0, 1.0], [0, 0, 0.0], [0, 0, 1.0])


def test_a_ray_meets_its_plane_where_the_point_is():
    # The right camera (70 mm along L's x) sees the shell's holes; their rays meet the shell's top face, given
    # in L, at the holes (exact to rounding: 1e-12 m).
    X_WL = X_WS_GOAL @ X_SL
    X_LR = _pose(np.eye(3), [0.07, 0, 0])
    p_W = transform_points(X_WS_GOAL, parts.sight_centers())
    p_R = transform_points(np.linalg.inv(X_WL @ X_LR), p_W)
    up_L = np.linalg.inv(X_WL)[:3, :3] @ [0, 0, 1.0]
    p_L = ray_plane_points(p_R[:, :2] / p_R[:, 2:], X_LR, up_L, X_WS_GOAL[2, 3] - X_WL[2, 3])
    np.testing.assert_allclose(p_L, transform_points(np.linalg.inv(X_WL), p_W), atol=1e-12)
    with pytest.raises(ServoError, match="behind"):
        ray_plane_points(p_R[:, :2] / p_R[:, 2:], X_LR, up_L, -(X_WS_GOAL[2, 3] - X_WL[2, 3]))
