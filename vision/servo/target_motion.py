"""A hand-like motion of a target (seed 001 Figs 10-11): one smooth sinusoid per axis, faded in from rest.

The paper's target was moved by hand; for a repeatable experiment the motion here is a sum of sinusoids, one per
axis of the target's rest frame O0, each faded in by a minimum-jerk ramp so that the target starts at rest with
zero velocity and acceleration:

    offset_i(t) = s(t / ramp_s) a_i sin(2 pi f_i t + phi_i),   i in (x, y, z, roll, pitch, yaw),
    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] (1 after),

and the target's pose is X_WO(t) = X_WO0 X_O0O(t), X_O0O = [Rz(yaw) Ry(pitch) Rx(roll), (x, y, z)]. Units: m
and rad, Hz. Pure numpy: the same function gives the renderer its pose and the report its ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from eyehand.vision.pose.stereo import rotation_from_fixed_angles_xyz

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def minimum_jerk(tau: float) -> float:
    """The minimum-jerk blend 10 tau^3 - 15 tau^4 + 6 tau^5 from 0 at tau <= 0 to 1 at tau >= 1."""
    tau = min(1.0, max(0.0, float(tau)))
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def check_motion(amplitude, frequency_hz, phase_rad, ramp_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motion's parameters as three 6-vectors, checked; a bad one raises ValueError naming it."""
    arrays = []
    for name, value in (("amplitude", amplitude), ("frequency_hz", frequency_hz), ("phase_rad", phase_rad)):
        a = np.asarray(value, float)
        if a.shape != (6,) or not np.isfinite(a).all():
            raise ValueError(f"{name}: expected 6 finite numbers for {', '.join(AXES)} (got {value!r})")
        arrays.append(a)
    if (arrays[1] <= 0).any():
        raise ValueError(f"frequency_hz: must all be > 0 (got {arrays[1].tolist()})")
    if not (math.isfinite(ramp_s) and ramp_s > 0):
        raise ValueError(f"ramp_s: must be > 0 (got {ramp_s})")
    return arrays[0], arrays[1], arrays[2]


def hand_motion_offset(t: float, amplitude, frequency_hz, phase_rad, ramp_s: float) -> np.ndarray:
    """[x, y, z (m), roll, pitch, yaw (rad)] of the target from its rest pose at time ``t`` (s)."""
    a, f, phi = check_motion(amplitude, frequency_hz, phase_rad, ramp_s)
    return minimum_jerk(t / ramp_s) * a * np.sin(2.0 * np.pi * f * t + phi)


def offset_pose(offset) -> np.ndarray:
    """The 4x4 pose X_O0O of an offset [x, y, z, roll, pitch, yaw] (m, rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    offset = np.asarray(offset, float)
    X = np.eye(4)
    X[:3, :3] = rotation_from_fixed_angles_xyz(*offset[3:])
    X[:3, 3] = offset[:3]
    return X


# The state of alpha_beta_pose_step: [p_WO (3), v (3), R_WO row-major (9), w (3), initialised (1)].
ALPHA_BETA_STATE_SIZE = 19


def benedict_bordner_beta(alpha: float) -> float:
    """The beta that pairs with ``alpha`` in Benedict and Bordner's alpha-beta filter, beta = alpha^2 / (2 - alpha):
    the steady state of the Kalman filter of a constant-velocity body driven by white acceleration."""
    if not 0 < alpha < 1:
        raise ValueError(f"alpha: must be in (0, 1) (got {alpha})")
    return alpha**2 / (2.0 - alpha)


def alpha_beta_pose_step(state: np.ndarray, X_WO: np.ndarray, period: float, alpha: float,
                         beta: float) -> np.ndarray:
    """One pose measurement ``X_WO`` (4 x 4, m) of a moving body into an alpha-beta filter: returns the new state
    (ALPHA_BETA_STATE_SIZE numbers), the body's filtered pose and spatial velocity in W (v in m/s at its origin,
    w in rad/s). The filter predicts with the velocities over ``period`` (s), then moves the prediction by
    ``alpha`` of the residual and the velocities by ``beta / period`` of it; the rotation's residual is the
    rotation vector of R_meas R_pred^T. The first measurement starts it at rest."""
    from eyehand.vision.se3 import exp_so3, rotation_log

    s, X_WO = np.array(state, float), np.asarray(X_WO, float)
    if s.shape != (ALPHA_BETA_STATE_SIZE,) or X_WO.shape != (4, 4) or not np.isfinite(X_WO).all():
        raise ValueError("alpha_beta_pose_step: expected a state of 19 numbers and a finite 4 x 4 pose")
    if s[18] < 0.5:
        s[:] = 0.0
        s[:3], s[6:15], s[18] = X_WO[:3, 3], X_WO[:3, :3].ravel(), 1.0
        return s
    p_pred = s[:3] + period * s[3:6]
    R_pred = exp_so3(period * s[15:18]) @ s[6:15].reshape(3, 3)
    r_p = X_WO[:3, 3] - p_pred
    r_R = rotation_log(X_WO[:3, :3] @ R_pred.T)
    s[:3], s[3:6] = p_pred + alpha * r_p, s[3:6] + beta / period * r_p
    s[6:15], s[15:18] = (exp_so3(alpha * r_R) @ R_pred).ravel(), s[15:18] + beta / period * r_R
    return s


def follow_twist(state: np.ndarray, p_WC: np.ndarray, R_WC: np.ndarray) -> np.ndarray:
    """The camera twist [v; w] in C (m/s, rad/s) that keeps a camera at ``p_WC``, ``R_WC`` fixed to the body
    whose motion the alpha-beta ``state`` estimates: the body's angular velocity, and its velocity carried from
    its origin to the camera's, v_C = v_O + w x (p_WC - p_WO)."""
    s = np.asarray(state, float)
    w = s[15:18]
    v = s[3:6] + np.cross(w, np.asarray(p_WC, float) - s[:3])
    return np.concatenate([R_WC.T @ v, R_WC.T @ w])
