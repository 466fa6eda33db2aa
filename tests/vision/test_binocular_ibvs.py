"""Seed 000's binocular IBVS for a part carried in front of static cameras: Jacobian, sign and convergence."""

import numpy as np
import pytest

from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.laws import ServoError, _stage_jacobian, binocular_ibvs_twist, twist_transform


def _exp(w):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


# Two cameras 0.2 m apart looking down at a part 0.6 m away: L at the origin, R at +x, X_RL maps L to R.
X_LR = np.eye(4)
X_LR[:3, :3] = _exp([0, np.radians(-9.5), 0])
X_LR[:3, 3] = [0.2, 0.0, 0.0]
X_RL = np.linalg.inv(X_LR)
MARKS_S = np.array([[0.069, 0.024, 0.0], [-0.069, 0.024, 0.0], [-0.069, -0.024, 0.0], [0.069, -0.024, 0.0]])


def _points_in(X_CL, X_LS):
    p = (X_CL @ X_LS @ np.column_stack([MARKS_S, np.ones(4)]).T).T[:, :3]
    return p[:, :2] / p[:, 2:], p[:, 2]


def _move_part(X_LS, V_L, dt):
    """The part after moving with twist [v; w] about L's origin, expressed in L, for dt (first order)."""
    X = X_LS.copy()
    R = _exp(V_L[3:] * dt)
    X[:3, :3] = R @ X_LS[:3, :3]
    X[:3, 3] = R @ X_LS[:3, 3] + V_L[:3] * dt
    return X


def _tasks(X_LS, X_LSd, scheme, stage=2):
    blocks = {}
    for side, X_CL, slots in (("left", np.eye(4), [1, 2]), ("right", X_RL, [0, 3])):
        xy, Z = _points_in(X_CL, X_LS)
        xy_d, Z_d = _points_in(X_CL, X_LSd)
        take = slots if scheme == "staged" else [0, 1, 2, 3]
        blocks[side] = {"xy": xy[take], "xy_desired": xy_d[take], "Z": Z[take], "Z_desired": Z_d[take], "X_CL": X_CL}
    if scheme == "staged":
        return [[blocks["left"]]] + ([[blocks["right"]]] if stage == 2 else [])
    return [[blocks["left"], blocks["right"]]]


def _goal():
    X = np.eye(4)
    X[:3, :3] = _exp([np.pi, 0, 0])
    X[:3, 3] = [0.1, 0.0, 0.6]
    return X


def test_jacobian_matches_finite_differences_in_both_cameras():
    # A part twist about L predicts the image motion in L and in R to first order (1e-9 over 1e-6 s).
    X_LS = _goal()
    V = np.array([0.02, -0.01, 0.03, 0.1, -0.2, 0.3])
    dt = 1e-6
    for X_CL in (np.eye(4), X_RL):
        xy0, Z0 = _points_in(X_CL, X_LS)
        xy1, _ = _points_in(X_CL, _move_part(X_LS, V, dt))
        np.testing.assert_allclose((xy1 - xy0).ravel() / dt, _stage_jacobian(xy0, Z0, X_CL) @ V, atol=1e-5)


def test_twist_transform_is_the_adjoint():
    # Moving a twist to another frame and back is the identity; a pure rotation about L's origin seen from R.
    T = twist_transform(X_RL)
    np.testing.assert_allclose(twist_transform(X_LR) @ T, np.eye(6), atol=1e-12)


@pytest.mark.parametrize("scheme", ["staged", "stacked"])
@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_binocular_ibvs_reduces_the_error_and_converges(scheme, interaction):
    # The part 20 mm, 15 mm, 30 mm and 5 deg off its goal, k = 2 at 20 Hz (kT = 0.1): one step reduces the
    # error (the sign test), and after 10 s (e^-20 of the start) the part is within 0.01 mm and 0.01 deg.
    X_goal = _goal()
    X = X_goal.copy()
    X[:3, :3] = _exp([0.0, 0.0, np.radians(5)]) @ X_goal[:3, :3]
    X[:3, 3] += [0.02, 0.015, -0.03]
    first = None
    stage = 1
    for k in range(200):
        tasks = _tasks(X, X_goal, scheme, stage)
        V, es = binocular_ibvs_twist(tasks, gain=2.0, interaction=interaction)
        norm = np.linalg.norm(np.concatenate(es))
        if k == 0:
            first = norm
        if k == 1:
            assert norm < first
        if scheme == "staged" and np.sqrt(np.mean(es[0] ** 2)) < 1e-3:
            stage = 2
        X = _move_part(X, V, 0.05)
    assert stage == 2 or scheme == "stacked"
    assert np.linalg.norm(X[:3, 3] - X_goal[:3, 3]) < 1e-5
    assert np.degrees(np.linalg.norm(rotation_log(X[:3, :3] @ X_goal[:3, :3].T))) < 0.01


def test_bad_tasks_are_named():
    X = _goal()
    tasks = _tasks(X, X, "stacked")
    with pytest.raises(ServoError, match="gain"):
        binocular_ibvs_twist(tasks, gain=0.0)
    with pytest.raises(ServoError, match="interaction"):
        binocular_ibvs_twist(tasks, gain=1.0, interaction="best")
    with pytest.raises(ServoError, match="tasks"):
        binocular_ibvs_twist([], gain=1.0)
    bad = [[dict(tasks[0][0], xy_desired=np.zeros((3, 2)))]]
    with pytest.raises(ServoError, match=r"tasks\[0\]\[0\].xy_desired"):
        binocular_ibvs_twist(bad, gain=1.0)
    with pytest.raises(ServoError, match="Z"):
        binocular_ibvs_twist([[dict(tasks[0][0], Z=-np.ones(4))]], gain=1.0)


def test_task_jacobians_predict_the_features_change_under_a_small_twist():
    # J V against the features after moving the part by V for 1 ms (first order: the difference is second
    # order in the step, below 1e-9 in normalised coordinates here, where the change is about 1e-5).
    from eyehand.vision.servo.laws import task_jacobians

    X_LS = np.eye(4)
    X_LS[:3, 3] = [0.1, 0.0, 0.6]
    (J,), (e,) = task_jacobians(_tasks(X_LS, X_LS, "stacked"), interaction="current")
    assert J.shape == (16, 6) and not e.any()
    V = np.array([0.002, -0.001, 0.003, 0.01, -0.02, 0.005])
    (_,), (e_moved,) = task_jacobians(_tasks(_move_part(X_LS, V, 1e-3), X_LS, "stacked"))
    np.testing.assert_allclose(e_moved, J @ V * 1e-3, atol=1e-9)
    with pytest.raises(ServoError, match="xy_desired"):
        task_jacobians([[dict(_tasks(X_LS, X_LS, "stacked")[0][0], xy_desired=np.zeros((3, 2)))]])


def test_a_face_lies_flat_within_the_calibration_errors():
    # 10 deg: the hand-eye rotation error (3 deg) and an intrinsic error's shear (some 4 deg at 3 %) with margin.
    from eyehand.vision.servo.laws import lies_flat

    tilted = lambda deg: [np.sin(np.radians(deg)), 0.0, np.cos(np.radians(deg))]  # noqa: E731
    assert lies_flat([0, 0, 2.0]) and lies_flat(tilted(9.9))
    assert not lies_flat(tilted(10.1)) and not lies_flat([0, 0, -1.0])
    assert not lies_flat([0, 0, 0]) and not lies_flat([np.nan, 0, 1])


@pytest.mark.parametrize("scheme", ["staged", "stacked"])
def test_a_basis_restricts_every_task_to_its_degrees_of_freedom(scheme):
    # Translation and the turn about an axis u (the world's vertical in L): the twist lies in that span, one task
    # or two, and it is the unrestricted law run on the reduced Jacobians J B (mapped back by B). From a goal
    # off by a yaw about u and a translation only, the restricted law still converges (to 1e-6 px).
    from eyehand.vision.servo.laws import task_jacobians, yaw_and_translation_basis

    u = np.array([0.05, -0.99, 0.1])
    u /= np.linalg.norm(u)
    B = yaw_and_translation_basis(u)
    X_LSd = _goal()
    X_LS = X_LSd.copy()
    X_LS[:3, :3] = _exp(0.1 * u) @ X_LSd[:3, :3]
    X_LS[:3, 3] += [0.01, -0.02, 0.015]
    V, _ = binocular_ibvs_twist(_tasks(X_LS, X_LSd, scheme), gain=1.0, interaction="current", basis=B)
    z, *_ = np.linalg.lstsq(B, V, rcond=None)
    np.testing.assert_allclose(B @ z, V, atol=1e-12)
    if scheme == "stacked":
        (J,), (e,) = task_jacobians(_tasks(X_LS, X_LSd, scheme), interaction="current")
        np.testing.assert_allclose(V, B @ np.linalg.pinv(J @ B) @ -e, atol=1e-12)
    for _ in range(400):
        V, es = binocular_ibvs_twist(_tasks(X_LS, X_LSd, scheme), gain=1.0, interaction="current", basis=B)
        X_LS = _move_part(X_LS, V, 0.05)
    assert max(np.abs(e).max() for e in es) * 800 < 1e-6  # normalised error times an 800 px focal length
    with pytest.raises(ServoError, match="basis"):
        binocular_ibvs_twist(_tasks(X_LS, X_LSd, scheme), gain=1.0, basis=np.ones((5, 4)))


def test_the_levelling_turn_points_the_cup_axis_down():
    from eyehand.vision.servo.laws import level_rotation_vector

    R = _exp([0.03, -0.02, 0.4]) @ _exp([np.pi, 0, 0])  # cup axis down, then tilted and yawed
    w = level_rotation_vector(R)
    np.testing.assert_allclose((_exp(w) @ R)[:, 2], [0, 0, -1], atol=1e-12)
    assert abs(w[2]) < 1e-12  # the least turn: no yaw
    np.testing.assert_array_equal(level_rotation_vector(_exp([np.pi, 0, 0])), 0.0)
