"""Visual servoing laws: twist orders, the interaction matrix against finite differences, and sign tests."""

import numpy as np
import pytest

from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.laws import (
    PiLaw,
    ServoError,
    camera_to_tool_twist,
    ibvs_twist,
    point_interaction_matrix,
    pose_error_camera,
    probe_sample,
    saturate_twist,
    vw_to_wv,
    wv_to_vw,
)


def _exp(w):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def _move_camera(X_WC, v_C_vw, dt):
    """The camera pose after moving with the constant twist [v; w] (expressed in C) for dt (first order)."""
    X = X_WC.copy()
    X[:3, :3] = X_WC[:3, :3] @ _exp(v_C_vw[3:] * dt)
    X[:3, 3] = X_WC[:3, 3] + X_WC[:3, :3] @ v_C_vw[:3] * dt
    return X


def _project(X_WC, p_WP):
    p_CP = (np.linalg.inv(X_WC) @ np.column_stack([p_WP, np.ones(len(p_WP))]).T).T[:, :3]
    return p_CP[:, :2] / p_CP[:, 2:], p_CP[:, 2]


POINTS = np.array([[0.1, 0.1, 0.0], [-0.1, 0.1, 0.0], [-0.1, -0.1, 0.0], [0.1, -0.1, 0.0]])


def test_twist_orders():
    V_vw = np.arange(6.0)
    np.testing.assert_array_equal(vw_to_wv(V_vw), [3, 4, 5, 0, 1, 2])
    np.testing.assert_array_equal(wv_to_vw(vw_to_wv(V_vw)), V_vw)
    with pytest.raises(ServoError, match="V_vw"):
        vw_to_wv(np.zeros(5))


def test_interaction_matrix_matches_finite_differences():
    # d s / dt = L v_C: a 1e-6 s step of a 0.1 m/s, 0.2 rad/s twist moves each point as L predicts, to 1e-9
    # (the second-order term of the step).
    X_WC = np.eye(4)
    X_WC[:3, :3] = _exp([np.pi, 0, 0])  # looking down at the points from 0.8 m
    X_WC[:3, 3] = [0.02, -0.01, 0.8]
    v = np.array([0.1, -0.05, 0.08, 0.2, -0.1, 0.15])
    xy0, Z0 = _project(X_WC, POINTS)
    dt = 1e-6
    xy1, _ = _project(_move_camera(X_WC, v, dt), POINTS)
    predicted = point_interaction_matrix(xy0, Z0) @ v * dt
    np.testing.assert_allclose((xy1 - xy0).ravel(), predicted, atol=1e-9)


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_ibvs_reduces_the_error_and_converges(interaction):
    # A kinematic camera at 25 Hz with k = 0.5 starting 5 cm and 10 deg off: every step reduces ||e||, and
    # after 300 steps (12 s, e^-6 of the start) the camera is within 1 mm and 0.1 deg of the goal.
    X_goal = np.eye(4)
    X_goal[:3, :3] = _exp([np.pi, 0, 0])
    X_goal[:3, 3] = [0, 0, 0.6]
    xy_d, Z_d = _project(X_goal, POINTS)
    X = X_goal.copy()
    X[:3, :3] = X_goal[:3, :3] @ _exp([0, 0, np.radians(10)])
    X[:3, 3] += [0.05, -0.03, 0.1]
    errors = []
    for _ in range(300):
        xy, Z = _project(X, POINTS)
        v, e = ibvs_twist(xy, xy_d, Z, Z_d, gain=0.5, interaction=interaction)
        errors.append(np.linalg.norm(e))
        X = _move_camera(X, v, 0.04)
    assert all(b < a for a, b in zip(errors[:50], errors[1:51], strict=True))
    assert np.linalg.norm(X[:3, 3] - X_goal[:3, 3]) < 1e-3
    assert np.degrees(np.linalg.norm(rotation_log(X[:3, :3] @ X_goal[:3, :3].T))) < 0.1


def test_pbvs_pi_step_reduces_the_error_and_winds_up_no_further_than_its_limit():
    # Target seen 3 cm right and 2 deg rotated of where it should be: one PI step moves the camera so that
    # the error shrinks (sign test), and a long error keeps |Ki sum e| at the windup limit.
    X_CO_d = np.eye(4)
    X_CO_d[:3, 3] = [0, 0, 0.3]
    X_CO = X_CO_d.copy()
    X_CO[:3, 3] += [0.03, 0, 0]
    X_CO[:3, :3] = _exp([0, 0, np.radians(2)])
    law = PiLaw(Kp=1.0, Ki=0.2, period=0.05, windup_limit=0.02, output_limit=[0.1, 0.1, 0.1, 0.5, 0.5, 0.5])
    e = pose_error_camera(X_CO, X_CO_d)
    v, integral = law.step(e, np.zeros(6))
    # The camera moves by the twist for one period: the target's pose in the new camera frame.
    X_WC1 = _move_camera(np.eye(4), v, 0.05)
    e1 = pose_error_camera(np.linalg.inv(X_WC1) @ X_CO, X_CO_d)
    assert np.linalg.norm(e1) < np.linalg.norm(e)
    for _ in range(1000):
        _, integral = law.step(e, integral)
    assert np.all(np.abs(law.Ki * integral) <= 0.02 + 1e-12)


def test_saturation_keeps_direction():
    V = np.array([0.3, 0.4, 0.0, 0.0, 0.0, 2.0])
    S = saturate_twist(V, v_max=0.25, w_max=1.0)
    assert np.linalg.norm(S[:3]) <= 0.25 + 1e-12 and np.linalg.norm(S[3:]) <= 1.0 + 1e-12
    np.testing.assert_allclose(S / np.linalg.norm(S), V / np.linalg.norm(V))


def test_camera_to_tool_twist_matches_drake_shift():
    from pydrake.multibody.math import SpatialVelocity

    rng = np.random.default_rng(1)
    R_WC = _exp(rng.normal(size=3))
    v_C = rng.normal(size=6)
    p_CG_W = rng.normal(size=3) * 0.1
    V_WC_W = SpatialVelocity(w=R_WC @ v_C[3:], v=R_WC @ v_C[:3])
    expected = V_WC_W.Shift(p_CG_W).get_coeffs()
    np.testing.assert_allclose(camera_to_tool_twist(v_C, R_WC, p_CG_W), expected, atol=1e-12)


def test_bad_inputs_are_named():
    with pytest.raises(ServoError, match="Z"):
        point_interaction_matrix(np.zeros((1, 2)), [-1.0])
    with pytest.raises(ServoError, match="interaction"):
        ibvs_twist(np.zeros((4, 2)), np.zeros((4, 2)), 1.0, 1.0, gain=1.0, interaction="best")
    with pytest.raises(ServoError, match="gain"):
        ibvs_twist(np.zeros((4, 2)), np.zeros((4, 2)), 1.0, 1.0, gain=0.0)


def _probe_run(samples, n=2, min_dz=0.004):
    """Runs probe_sample over (xy, seen, z) samples from zero state."""
    state = (np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros((n, 2)), np.zeros(n))
    for xy, seen, z in samples:
        state = probe_sample(xy, seen, z, *state, min_dz=min_dz)
    return state


def test_the_probe_takes_its_reference_from_the_first_frame_that_sees_a_feature():
    # Two features moving by (1, -2) and (3, 0) per 8 mm of descent (exact, in any unit). A lost frame first
    # (nothing seen, its points zero), then feature 1 only, then both; the tool goes down 8 mm; a lost frame at
    # the end keeps what was measured.
    slope = np.array([[1.0, -2.0], [3.0, 0.0]]) / -0.008
    at = lambda z: np.array([[10.0, 20.0], [30.0, 40.0]]) + slope * (z - 0.1)  # noqa: E731
    samples = [(np.zeros((2, 2)), [0, 0], 0.1), (at(0.1), [0, 1], 0.1), (at(0.099), [1, 1], 0.099),
               (at(0.092), [1, 1], 0.092), (np.zeros((2, 2)), [0, 0], 0.092)]
    xy0, seen0, z0, measured, ok = _probe_run(samples)
    np.testing.assert_array_equal(seen0, [1, 1])
    np.testing.assert_allclose(z0, [0.099, 0.1])
    np.testing.assert_array_equal(ok, [1, 1])
    np.testing.assert_allclose(measured, slope, rtol=1e-9)


def test_the_probe_measures_nothing_short_of_min_dz_and_keeps_a_feature_it_never_saw_unmeasured():
    at = lambda z: np.full((2, 2), 5.0) + 100.0 * (z - 0.1)  # noqa: E731
    _, seen0, _, measured, ok = _probe_run([(at(0.1), [1, 0], 0.1), (at(0.097), [1, 0], 0.097)])
    np.testing.assert_array_equal(ok, [0, 0])  # 3 mm: short of min_dz (4 mm)
    _, seen0, _, measured, ok = _probe_run([(at(0.1), [1, 0], 0.1), (at(0.092), [1, 0], 0.092)])
    np.testing.assert_array_equal(ok, [1, 0])
    np.testing.assert_array_equal(seen0, [1, 0])
    np.testing.assert_allclose(measured[0], [100.0, 100.0], rtol=1e-9)
    assert not measured[1].any()


def test_at_rest_before_the_probe_the_last_sample_seeing_a_feature_is_its_reference():
    xy = lambda v: np.full((2, 2), v)  # noqa: E731
    state = (np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros((2, 2)), np.zeros(2))
    for v, seen, z in ((1.0, [1, 1], 0.2), (2.0, [1, 0], 0.1)):  # the servo's samples, the tool at rest
        state = probe_sample(xy(v), seen, z, *state, min_dz=0.004, rest=True)
    xy0, seen0, z0, _, ok = state
    np.testing.assert_array_equal(xy0[0], [2.0, 2.0])
    np.testing.assert_allclose(z0[0], 0.1)
    # Feature 1, unseen in the last sample, has no reference: its sample from elsewhere is not kept.
    np.testing.assert_array_equal(seen0, [1, 0])
    np.testing.assert_array_equal(ok, [0, 0])  # at rest nothing is measured
    lost = probe_sample(xy(0.0), [0, 0], 0.1, *state, min_dz=0.004, rest=True)  # a lost frame keeps them
    np.testing.assert_array_equal(lost[1], [1, 0])
    state = probe_sample(xy(0.0), [0, 0], 0.1, *state, min_dz=0.004)  # the probe's first frame is lost
    state = probe_sample(xy(2.8), [1, 0], 0.092, *state, min_dz=0.004)  # its end: feature 0 moved 0.8 in 8 mm
    np.testing.assert_allclose(state[3][0], [-100.0, -100.0], rtol=1e-9)
    np.testing.assert_array_equal(state[4], [1, 0])


def test_probe_sample_names_a_mismatch_and_a_bad_min_dz():
    zeros = (np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros((2, 2)), np.zeros(2))
    with pytest.raises(ServoError, match="one row per feature"):
        probe_sample(np.zeros((3, 2)), [1, 1, 1], 0.1, *zeros, min_dz=0.004)
    with pytest.raises(ServoError, match="min_dz"):
        probe_sample(np.zeros((2, 2)), [1, 1], 0.1, *zeros, min_dz=0.0)
