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

from eyehand.vision.stereo import rotation_from_fixed_angles_xyz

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
