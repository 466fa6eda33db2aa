"""Look-then-move commands: composition of frames, and seed 000's u = [x y z alpha beta gamma]."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyehand.vision.pose.stereo import rotation_from_fixed_angles_xyz
from eyehand.vision.servo.look_then_move import camera_in_base, grasp_command, part_in_base, place_command, pose_command


def _pose(rotvec, p):
    X = np.eye(4)
    X[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    X[:3, 3] = p
    return X


def test_eye_in_hand_and_eye_to_hand_agree_when_consistent():
    rng = np.random.default_rng(0)
    X_AG = _pose(rng.normal(size=3) * 0.5, [0.4, 0.1, 0.3])
    X_GL = _pose(rng.normal(size=3) * 0.2, [0.0, 0.08, -0.05])
    X_AL = X_AG @ X_GL
    np.testing.assert_allclose(camera_in_base(X_AG_capture=X_AG, X_GL=X_GL), X_AL, atol=1e-15)
    np.testing.assert_allclose(camera_in_base(X_AL=X_AL), X_AL)
    with pytest.raises(ValueError, match="X_GL"):
        camera_in_base(X_AG_capture=X_AG)


def test_commands_reach_the_true_grasp_and_seat():
    # With exact estimates the grasp command puts G at X_AS X_SG and the place command seats the shell:
    # X_AS(after) = X_AG_place X_SG^-1 = X_AP X_PS_seated, to rounding (1e-12).
    rng = np.random.default_rng(1)
    X_AL = _pose(rng.normal(size=3), [0.45, 0.0, 0.6])
    X_AS = _pose([0, 0, 0.14], [0.45, 0.06, 0.003])
    X_AP = _pose([0, 0, -0.09], [0.45, -0.07, 0.007])
    X_SG = _pose([np.pi, 0, 0], [0, 0, 0])
    X_PS = _pose([0, 0, 0], [0, 0, 0.003])
    X_LA = np.linalg.inv(X_AL)
    np.testing.assert_allclose(grasp_command(X_AL, X_LA @ X_AS, X_SG), X_AS @ X_SG, atol=1e-12)
    X_AG = place_command(X_AL, X_LA @ X_AP, X_PS, X_SG)
    np.testing.assert_allclose(X_AG @ np.linalg.inv(X_SG), X_AP @ X_PS, atol=1e-12)


def test_pose_command_angles_round_trip():
    X = _pose([0.3, -0.4, 1.2], [0.1, 0.2, 0.3])
    u = pose_command(X)
    np.testing.assert_allclose(u[:3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(rotation_from_fixed_angles_xyz(*u[3:]), X[:3, :3], atol=1e-12)


def test_relative_pose_goal_reaches_the_desired_pose_only_with_the_true_eye_hand_relation():
    from eyehand.vision.servo.look_then_move import relative_pose_goal

    rng = np.random.default_rng(1)
    X_AG = _pose(rng.normal(size=3) * 0.5, [0.6, 0.05, 0.33])
    X_GC = _pose([0.17, 0.07, 0.01], [-0.04, 0.08, -0.08])
    X_COd = _pose([np.pi, 0, 0], [0, 0, 0.3])
    X_CO = _pose([np.pi - 0.1, 0.15, 0.2], [0.07, 0.04, 0.41])  # seen 100 mm and 14 deg off
    X_AO = X_AG @ X_GC @ X_CO
    goal = relative_pose_goal(X_AG, X_GC, X_CO, X_COd)
    np.testing.assert_allclose(np.linalg.inv(goal @ X_GC) @ X_AO, X_COd, atol=1e-12)
    # Believing X_GC D^-1 when the truth is (X_GC D^-1) D: the target ends at D^-1 X_COd X_CO^-1 D X_CO, as the
    # docstring says, millimetres off for 10 mm / 3 deg.
    D = _pose(np.radians(3) * np.array([0.6, 0.0, 0.8]), [0.006, 0.0, 0.008])
    goal = relative_pose_goal(X_AG, X_GC @ np.linalg.inv(D), X_CO, X_COd)
    final = np.linalg.inv(goal @ X_GC) @ X_AO
    np.testing.assert_allclose(final, np.linalg.inv(D) @ X_COd @ np.linalg.inv(X_CO) @ D @ X_CO, atol=1e-12)
    assert np.linalg.norm(final[:3, 3] - X_COd[:3, 3]) > 1e-3
    # No move, no error: a target already at the desired pose stays there whatever the belief.
    goal = relative_pose_goal(X_AG, X_GC @ np.linalg.inv(D), X_COd, X_COd)
    np.testing.assert_allclose(goal, X_AG, atol=1e-12)


def test_a_resting_part_is_levelled_with_its_yaw_kept():
    # Least squares among rotations about z: a part tilted 8 deg about its own x, yawed 25 deg, keeps 25 deg.
    yaw, tilt = np.radians(25.0), np.radians(8.0)
    c, s = np.cos(yaw), np.sin(yaw)
    R_z = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R_x = np.array([[1.0, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    X_LB = np.eye(4)
    X_LB[:3, :3], X_LB[:3, 3] = R_z @ R_x, [0.1, -0.2, 0.01]
    X_AB = part_in_base(np.eye(4), X_LB, resting=True)
    np.testing.assert_allclose(X_AB[:3, :3], R_z, atol=1e-12)
    np.testing.assert_allclose(X_AB[:3, 3], X_LB[:3, 3], atol=1e-15)
    np.testing.assert_allclose(part_in_base(np.eye(4), X_LB), X_LB, atol=1e-15)  # not resting: as estimated
