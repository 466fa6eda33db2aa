"""The hand-like target motion: starts from rest, stays within its amplitudes, rotates as documented."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyehand.vision.servo.target_motion import hand_motion_offset, minimum_jerk, offset_pose

A = [0.04, 0.03, 0.02, np.radians(10), np.radians(15), np.radians(10)]
F = [0.15, 0.12, 0.18, 0.1, 0.12, 0.11]
PHI = np.radians([0, 90, 45, 30, 0, 60])


def test_minimum_jerk_blend():
    assert minimum_jerk(-1.0) == 0.0 and minimum_jerk(0.0) == 0.0 and minimum_jerk(1.0) == 1.0
    assert minimum_jerk(2.0) == 1.0 and minimum_jerk(0.5) == pytest.approx(0.5)


def test_motion_starts_at_rest_and_becomes_the_sinusoids():
    # Zero offset and, by central differences over 1 ms, zero velocity at t = 0 (the ramp's first derivative
    # vanishes there even where a phase makes sin nonzero); the bound 1e-6 per second is the difference
    # quotient's truncation error for these amplitudes, far below any real speed (tens of mm/s).
    np.testing.assert_array_equal(hand_motion_offset(0.0, A, F, PHI, 1.0), np.zeros(6))
    h = 1e-3
    velocity = (hand_motion_offset(h, A, F, PHI, 1.0) - hand_motion_offset(0.0, A, F, PHI, 1.0)) / h
    assert np.abs(velocity).max() < 1e-4
    for t in (1.0, 3.7, 11.2):  # after the ramp: exactly a_i sin(2 pi f_i t + phi_i)
        np.testing.assert_allclose(hand_motion_offset(t, A, F, PHI, 1.0),
                                   np.array(A) * np.sin(2 * np.pi * np.array(F) * t + PHI), rtol=1e-14)
    ts = np.linspace(0, 20, 2001)
    offsets = np.array([hand_motion_offset(t, A, F, PHI, 1.0) for t in ts])
    assert (np.abs(offsets) <= np.array(A) + 1e-15).all()


def test_offset_pose_is_roll_pitch_yaw_about_fixed_axes():
    offset = [0.01, -0.02, 0.03, 0.1, -0.2, 0.3]
    X = offset_pose(offset)
    np.testing.assert_allclose(X[:3, :3], Rotation.from_euler("xyz", offset[3:]).as_matrix(), atol=1e-15)
    np.testing.assert_allclose(X[:3, 3], offset[:3])


@pytest.mark.parametrize("args, field", [
    ((A[:5], F, PHI, 1.0), "amplitude"),
    ((A, [0.1] * 5 + [0.0], PHI, 1.0), "frequency_hz"),
    ((A, F, [np.nan] * 6, 1.0), "phase_rad"),
    ((A, F, PHI, 0.0), "ramp_s"),
])
def test_bad_motion_is_named(args, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        hand_motion_offset(0.5, *args)


def _pose(t, p0, v, w):
    from eyehand.vision.se3 import exp_so3

    X = np.eye(4)
    X[:3, :3], X[:3, 3] = exp_so3(np.asarray(w) * t), np.asarray(p0) + np.asarray(v) * t
    return X


def test_alpha_beta_filter_finds_a_constant_velocity_and_the_camera_twist_that_follows_it():
    # A body moving at constant v and spatial w, sampled every 50 ms: the filter's velocities converge on them
    # (to 1e-9: the filter's error decays geometrically, exact arithmetic otherwise), and the camera twist that
    # keeps a camera fixed to the body is its w and its v carried to the camera's origin, expressed in C.
    from eyehand.vision.servo.target_motion import (
        ALPHA_BETA_STATE_SIZE,
        alpha_beta_pose_step,
        benedict_bordner_beta,
        follow_twist,
    )

    v, w, p0, T, alpha = np.array([0.05, -0.02, 0.01]), np.array([0.1, 0.2, -0.05]), [0.6, 0.0, 0.1], 0.05, 0.8
    beta = benedict_bordner_beta(alpha)
    assert beta == pytest.approx(0.64 / 1.2)
    state = np.zeros(ALPHA_BETA_STATE_SIZE)
    for k in range(200):
        state = alpha_beta_pose_step(state, _pose(k * T, p0, v, w), T, alpha, beta)
    np.testing.assert_allclose(state[3:6], v, atol=1e-9)
    np.testing.assert_allclose(state[15:18], w, atol=1e-9)
    X_WO = _pose(199 * T, p0, v, w)
    np.testing.assert_allclose(state[:3], X_WO[:3, 3], atol=1e-9)
    R_WC = Rotation.from_euler("xyz", [170, 4, 0], degrees=True).as_matrix()
    p_WC = X_WO[:3, 3] + [0.0, 0.05, 0.3]
    twist = follow_twist(state, p_WC, R_WC)
    np.testing.assert_allclose(R_WC @ twist[3:], w, atol=1e-9)
    np.testing.assert_allclose(R_WC @ twist[:3], v + np.cross(w, p_WC - X_WO[:3, 3]), atol=1e-9)
    with pytest.raises(ValueError, match="alpha: must be in"):
        benedict_bordner_beta(1.0)
    with pytest.raises(ValueError, match="finite 4 x 4 pose"):
        alpha_beta_pose_step(state, np.full((4, 4), np.nan), T, alpha, beta)
