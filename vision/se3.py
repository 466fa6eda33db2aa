"""SE(3) and SO(3) helpers on numpy arrays: the one home of the library's rotation and pose arithmetic.

Rotations are 3 x 3 matrices or rotation vectors (axis times angle, rad); poses are 4 x 4 homogeneous
transforms named by monogram, X_AB the pose of B in A. Twists are [v; w] (linear then angular), as in
:mod:`eyehand.vision.servo.laws`. Drake's RigidTransform and RotationMatrix are used where the diagrams hold
poses; these are for the Drake-free math.
"""

import math

import numba
import numpy as np


def skew(v) -> np.ndarray:
    """The cross-product matrix [v]x of a 3-vector (3 x 3), or of each row of an N x 3 array (N x 3 x 3)."""
    v = np.asarray(v, float)
    rows = np.atleast_2d(v)
    S = np.zeros((len(rows), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -rows[:, 2], rows[:, 1]
    S[:, 1, 0], S[:, 1, 2] = rows[:, 2], -rows[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -rows[:, 1], rows[:, 0]
    return S[0] if v.ndim == 1 else S


def exp_so3(w) -> np.ndarray:
    """The rotation matrix exp([w]x) of a rotation vector w (rad), by Rodrigues' formula."""
    w = np.asarray(w, float).ravel()
    return exp_so3_compiled(w[0], w[1], w[2])


@numba.njit(cache=True)
def exp_so3_compiled(w0, w1, w2):
    """:func:`exp_so3` of (w0, w1, w2), compiled (for numba kernels); first order below 1e-12 rad."""
    theta = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if theta < 1e-12:
        a, b = 1.0, 0.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    return np.array([
        [1.0 - b * (w1 * w1 + w2 * w2), b * w0 * w1 - a * w2, b * w0 * w2 + a * w1],
        [b * w0 * w1 + a * w2, 1.0 - b * (w0 * w0 + w2 * w2), b * w1 * w2 - a * w0],
        [b * w0 * w2 - a * w1, b * w1 * w2 + a * w0, 1.0 - b * (w0 * w0 + w1 * w1)],
    ])


def rotation_log(R) -> np.ndarray:
    """The rotation vector (axis times angle, rad) of a rotation matrix, robust near 0 and pi."""
    return rotation_log_compiled(np.ascontiguousarray(R, float))


@numba.njit(cache=True)
def rotation_log_compiled(R):
    """:func:`rotation_log` of a contiguous float 3 x 3 matrix, compiled (for numba kernels)."""
    cos = min(max((np.trace(R) - 1.0) / 2.0, -1.0), 1.0)
    angle = np.arccos(cos)
    axis_sin = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return axis_sin  # sin(angle) ~ angle
    if np.pi - angle < 1e-4:
        # Near pi the skew part vanishes: take the axis from the symmetric part.
        B = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.maximum(np.diag(B), 0.0))
        k = np.argmax(axis)
        axis = B[k] / axis[k]
        axis /= np.linalg.norm(axis)
        if np.dot(axis, axis_sin) < 0:
            axis = -axis
        return angle * axis
    return angle / np.sin(angle) * axis_sin


def rotation_angle_deg(R) -> float:
    """Angle of a rotation matrix, in degrees (0..180), by atan2 of sin and cos (accurate near 0, unlike acos)."""
    R = np.asarray(R, float)
    s = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return math.degrees(math.atan2(s, (np.trace(R) - 1.0) / 2.0))


def project_to_so3(M) -> np.ndarray:
    """The rotation closest to a 3x3 matrix in the Frobenius norm: ``U diag(1, 1, det(U V^T)) V^T``."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def mean_rotation(rotations) -> np.ndarray:
    """Chordal L2 mean of rotations: the projection onto SO(3) of their arithmetic mean."""
    return project_to_so3(np.mean(np.asarray(rotations, float), axis=0))


def pose_matrix(R, t) -> np.ndarray:
    """The 4x4 rigid transform ``[[R, t], [0, 1]]`` from a rotation (3x3) or rotation vector (3,) and t (3,)."""
    R = np.asarray(R, float)
    if R.shape == (3,) or R.shape == (3, 1):
        R = exp_so3(R)
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = np.asarray(t, float).reshape(3)
    return X


def invert_pose(X) -> np.ndarray:
    """Inverse of a 4x4 rigid transform: ``X_BA`` from ``X_AB``."""
    X = np.asarray(X, float)
    R, t = X[:3, :3], X[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def se3_exp(V_vw, dt: float) -> np.ndarray:
    """The pose reached from the identity moving with the constant twist [v; w] (in the moving frame) for dt."""
    v, w = np.asarray(V_vw[:3], float) * dt, np.asarray(V_vw[3:], float) * dt
    theta = np.linalg.norm(w)
    W = skew(w)
    if theta < 1e-12:
        Vm = np.eye(3) + 0.5 * W
    else:
        Vm = np.eye(3) + (1 - np.cos(theta)) / theta**2 * W + (theta - np.sin(theta)) / theta**3 * W @ W
    return pose_matrix(exp_so3(w), Vm @ v)
