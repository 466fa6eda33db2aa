"""Resolved motion rate control (seed 001's inner loop): tool twists to joint rates, and pose errors to twists.

Twists here are Drake-ordered, V = [w; v] (angular then linear), expressed in the world frame W, for the tool
frame G: ``V_WG``. Poses are 4x4 homogeneous arrays ``X_WG``. Pure numpy: usable on a real controller. The
public functions check their input and call kernels compiled by Numba (cached after the first use): the inner
loop evaluates them at every 1 ms step, where numpy's per-call overhead was most of their cost.
"""

import numba
import numpy as np

from eyehand.vision.se3 import rotation_log_compiled


def damped_pseudo_inverse(J: np.ndarray, damping: float, *, manipulability_threshold: float = 0.0) -> np.ndarray:
    """Damped least-squares inverse J^T (J J^T + lambda^2 I)^-1, from one SVD of J.

    The damping grows as the smallest singular value of J falls below ``manipulability_threshold`` (a variable
    damping as in Nakamura and Chiaverini): far from singularities the inverse is the plain pseudo-inverse
    (lambda = ``damping``, usually tiny), near them the joint rates stay bounded.

    Args:
        J: m x n Jacobian with m <= n.
        damping: minimum damping lambda (units of J's singular values).
        manipulability_threshold: below this smallest singular value the damping ramps up to
            ``manipulability_threshold`` itself.
    """
    J = np.asarray(J, float)
    if J.ndim != 2 or not np.isfinite(J).all():
        raise ValueError(f"J: expected a finite 2-D Jacobian (got shape {J.shape})")
    return _damped_pseudo_inverse(np.ascontiguousarray(J), float(damping), float(manipulability_threshold))


@numba.njit(cache=True)
def _damped_pseudo_inverse(J, damping, threshold):
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    sigma_min = sigma[-1] if J.shape[0] <= J.shape[1] else 0.0
    lam = damping
    if threshold > 0 and sigma_min < threshold:
        lam = max(damping, threshold * np.sqrt(1.0 - (sigma_min / threshold) ** 2))
    return (Vt.T * (sigma / (sigma**2 + lam**2))) @ U.T


@numba.njit(cache=True)
def _saturate(vector, limit):
    norm = np.linalg.norm(vector)
    return vector * (limit / norm) if norm > limit and limit > 0 else vector


def limit_joint_rates(qdot: np.ndarray, q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray,
                      v_max: np.ndarray, *, margin: float = 0.02) -> np.ndarray:
    """Joint rates that respect position limits (no motion further into a limit within ``margin`` rad of it)
    and velocity limits (all rates scaled by one factor, so that the tool keeps its direction of motion)."""
    return _limit_joint_rates(np.array(qdot, float), *(np.asarray(x, float) for x in (q, q_lower, q_upper, v_max)),
                              float(margin))


@numba.njit(cache=True)
def _limit_joint_rates(qdot, q, q_lower, q_upper, v_max, margin):
    """:func:`limit_joint_rates`, changing ``qdot`` in place."""
    into_lower = (q <= q_lower + margin) & (qdot < 0)
    into_upper = (q >= q_upper - margin) & (qdot > 0)
    qdot[into_lower | into_upper] = 0.0
    ratio = np.max(np.abs(qdot) / v_max) if len(qdot) else 0.0
    return qdot / ratio if ratio > 1.0 else qdot


def resolved_rates(J: np.ndarray, V: np.ndarray, q: np.ndarray, q_nominal: np.ndarray, q_lower: np.ndarray,
                   q_upper: np.ndarray, v_max: np.ndarray, *, damping: float, manipulability_threshold: float,
                   k_null: float, margin: float) -> np.ndarray:
    """Seed 001's resolved motion rate law: the joint rates qdot (rad/s) that give the tool twist V = [w; v].

    qdot = J^+ V by the damped inverse (:func:`damped_pseudo_inverse`), plus for a redundant arm (J wider than
    tall) the pull k_null (q_nominal - q) projected into J's null space, (I - J^+ J); then limited at the joint
    position limits (within ``margin`` rad) and scaled to the velocity limits ``v_max`` (:func:`limit_joint_rates`).
    """
    return _resolved_rates(np.ascontiguousarray(J, float), *(np.asarray(x, float) for x in (
        V, q, q_nominal, q_lower, q_upper, v_max)), float(damping), float(manipulability_threshold), float(k_null),
        float(margin))


@numba.njit(cache=True)
def _resolved_rates(J, V, q, q_nominal, q_lower, q_upper, v_max, damping, threshold, k_null, margin):
    J_pinv = _damped_pseudo_inverse(J, damping, threshold)
    qdot = J_pinv @ V
    n = J.shape[1]
    if n > J.shape[0]:
        qdot += (np.eye(n) - J_pinv @ J) @ (k_null * (q_nominal - q))
    return _limit_joint_rates(qdot, q, q_lower, q_upper, v_max, margin)


def pose_error_twist(X_WG: np.ndarray, X_WGd: np.ndarray, *, k_angular: float, k_linear: float,
                     w_max: float, v_max: float) -> np.ndarray:
    """A proportional tool twist V_WG = [w; v] (rad/s, m/s) that drives G towards the desired pose Gd.

    w = k_angular log(R_WGd R_WG^T), v = k_linear (p_WGd - p_WG), each saturated in norm (rad/s, m/s) keeping
    its direction, so that long moves run at constant speed and end exponentially.
    """
    return _pose_error_twist(np.ascontiguousarray(X_WG, float), np.ascontiguousarray(X_WGd, float),
                             float(k_angular), float(k_linear), float(w_max), float(v_max))


@numba.njit(cache=True)
def _pose_error_twist(X_WG, X_WGd, k_angular, k_linear, w_max, v_max):
    R = np.ascontiguousarray(X_WGd[:3, :3]) @ np.ascontiguousarray(X_WG[:3, :3].T)
    w = k_angular * rotation_log_compiled(R)
    v = k_linear * (X_WGd[:3, 3] - X_WG[:3, 3])
    return np.concatenate((_saturate(w, w_max), _saturate(v, v_max)))
