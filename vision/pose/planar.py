"""Pose of a planar target from one camera: seed 001's closed form (eq 4-10), then optional refinement.

Pure numpy; no Drake. Frames (Drake monogram notation): C is the camera optical frame (+z forward, +x right,
+y down), O the target frame; ``X_CO`` is the pose of O in C, so ``p_CQ = R_CO p_OQ + p_CO``. Lengths in
metres, angles in radians, pixels in OpenCV's convention (the centre of the top-left pixel is (0, 0)).

The closed form, for a standard pinhole camera
    With ``p_OQ = (X_i, Y_i, 0)`` (the target's points in its plane z = 0), ``p_CO = (X, Y, Z)`` and the
    measured pixels undistorted and taken relative to the principal point, ``ix_i = u_i - cx`` and
    ``iy_i = v_i - cy`` (pixels), the pinhole model ``ix_i = fx (R11 X_i + R12 Y_i + X) / (R31 X_i + R32 Y_i
    + Z)`` (and likewise for iy_i with fy and row 2) becomes, divided by Z, linear in the eight unknowns
    ``M = [R11, R12, R21, R22, R31, R32, X, Y] / Z`` (seed eq 5-6)::

        [fx X_i, fx Y_i, 0, 0, -ix_i X_i, -ix_i Y_i, fx, 0] M = ix_i
        [0, 0, fy X_i, fy Y_i, -iy_i X_i, -iy_i Y_i, 0, fy] M = iy_i

    Four points give eight equations (eq 7); more are solved by least squares (eq 8). The first two columns of
    R have unit length (eq 9), so ``Z = 1 / |(M1, M3, M5)|`` or ``Z = 1 / |(M2, M4, M6)|`` (eq 10); the two
    are averaged, then ``X = M7 Z``, ``Y = M8 Z``, ``r1 = (M1, M3, M5) Z``, ``r2 = (M2, M4, M6) Z``,
    ``r3 = r1 x r2``, and R is projected onto the nearest rotation.

Mapping to seed 001's camera model (eq 1-3)
    The paper writes ``Ix = alpha_x f CX / (f - CZ)`` with focal length f (m), pixel scales alpha_x, alpha_y
    (pixels per m) and its camera z axis pointing back from the scene, so that ``f - CZ`` is the depth.
    Hence ``fx = f alpha_x``, ``fy = f alpha_y``, the paper's (Ix, Iy) are our ``(u - cx, v - cy)``, its
    ``f - CZ`` is our Z, and its eq 10 ``Z = f + 1 / |...|`` becomes ``Z = 1 / |...|``; the sign of the
    R31, R32 terms flips with the direction of the z axis. The paper's rows are ours divided by alpha_x
    (alpha_y), so both least-squares problems weigh the equations alike when ``alpha_x = alpha_y``.

Target points off the plane z = 0
    Any coplanar points may be given: they are expressed in a frame Q of their own plane (z_Q = 0, z_Q along
    +z_O when the plane is parallel to it), solved for X_CQ, and ``X_CO = X_CQ X_QO``. Points on z = 0 use
    Q = O.

Refinement
    :func:`refine_planar_pose` minimises the sum of squared reprojection errors (in undistorted pixels) over
    the 6-DOF pose by Levenberg-Marquardt, with an analytic Jacobian, from the closed form. Under Gaussian
    pixel noise that is the maximum-likelihood pose; ``cv2.solvePnP(..., flags=cv2.SOLVEPNP_IPPE)`` is the
    usual analytic alternative, and the tests compare the two.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from eyehand.vision.camera_model import pixels_to_normalized
from eyehand.vision.se3 import exp_so3, invert_pose, project_to_so3, skew

__all__ = [
    "PlanarPoseError",
    "PlanarPose",
    "planar_pose_closed_form",
    "refine_planar_pose",
    "planar_pose",
    "reprojection_residuals",
    "residuals_and_jacobian",
    "exp_so3",
]

# Model points are collinear when the second singular value of their centred coordinates is below this
# fraction of the first, coincident closer than this fraction of the target's size, and off their common
# plane by more than _COPLANAR_RTOL of its size.
_COLLINEAR_RTOL = 1e-6
_COINCIDENT_RTOL = 1e-9
_COPLANAR_RTOL = 1e-6
# The column-scaled linear system A M = B counts as singular when its condition number exceeds this.
_MAX_CONDITION = 1e10
# Levenberg-Marquardt: stop when the step is below this (rad and m, relative to the target distance) or the
# cost stops falling.
_LM_STEP_TOL = 1e-12
_LM_MAX_ITER = 50


class PlanarPoseError(ValueError):
    """Planar pose input that cannot be solved (malformed, too few, collinear or coincident points, points
    behind the camera, a singular system); the message names the argument."""


@dc.dataclass(frozen=True)
class PlanarPose:
    """A planar target pose.

    Attributes:
        X_CO: 4x4 pose of the target frame O in the camera frame C (m).
        rms_px: RMS reprojection error over the points (undistorted pixels).
        Z_estimates: the two depth estimates of seed eq 10 (m) before averaging (closed form only; the refined
            pose keeps those of its starting point).
        iterations: Levenberg-Marquardt iterations taken (0 for the closed form).
    """

    X_CO: np.ndarray
    rms_px: float
    Z_estimates: tuple[float, float]
    iterations: int = 0


# --------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------


def _array(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PlanarPoseError(f"{name}: must be a numeric array ({exc})") from None


def _intrinsics(K) -> tuple[float, float, float, float]:
    K = _array(K, "K")
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise PlanarPoseError(f"K: must be a finite 3x3 intrinsic matrix, got shape {K.shape}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise PlanarPoseError(f"K: fx and fy must be > 0, got {K[0, 0]}, {K[1, 1]}")
    if K[0, 1] != 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise PlanarPoseError("K: must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (zero skew)")
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])


def _inputs(p_OQ, uv):
    p = _array(p_OQ, "p_OQ")
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise PlanarPoseError(f"p_OQ: must have shape (N, 3) (or (N, 2) on z = 0), got {p.shape}")
    if p.shape[1] == 2:
        p = np.column_stack((p, np.zeros(len(p))))
    uv = _array(uv, "uv")
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise PlanarPoseError(f"uv: must have shape (N, 2), got {uv.shape}")
    if len(uv) != len(p):
        raise PlanarPoseError(f"uv: has {len(uv)} points but p_OQ has {len(p)}")
    if len(p) < 4:
        raise PlanarPoseError(f"p_OQ, uv: need at least 4 points, got {len(p)}")
    for name, arr in (("p_OQ", p), ("uv", uv)):
        if not np.isfinite(arr).all():
            raise PlanarPoseError(f"{name}: contains non-finite values (NaN or inf)")
    return p, uv


def _coincident(points: np.ndarray, name: str) -> None:
    size = float(np.ptp(points, axis=0).max())
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    gaps[np.diag_indices(len(points))] = np.inf
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    if size == 0.0 or gaps[i, j] <= _COINCIDENT_RTOL * size:
        raise PlanarPoseError(f"{name}: points {min(i, j)} and {max(i, j)} coincide")


def _plane_frame(p_OQ: np.ndarray) -> np.ndarray:
    """X_OQ: a frame Q whose plane z_Q = 0 holds the (coplanar) points; Q = O when they lie on z_O = 0."""
    _coincident(p_OQ, "p_OQ")
    centroid = p_OQ.mean(axis=0)
    _, s, vt = np.linalg.svd(p_OQ - centroid)
    if s[1] <= _COLLINEAR_RTOL * s[0]:
        raise PlanarPoseError("p_OQ: the target points are collinear; a plane needs three non-collinear points")
    size = float(np.ptp(p_OQ, axis=0).max())
    normal = vt[2]
    off = np.abs((p_OQ - centroid) @ normal).max()
    if off > _COPLANAR_RTOL * size:
        raise PlanarPoseError(f"p_OQ: the target points are not coplanar ({off:.3g} m off their best plane)")
    X_OQ = np.eye(4)
    if np.all(p_OQ[:, 2] == 0.0):
        return X_OQ
    if normal[2] < 0:
        normal = -normal
    if abs(normal[2]) > 1.0 - 1e-12:  # parallel to z_O = 0: only an offset along z_O
        X_OQ[2, 3] = float(p_OQ[:, 2].mean())
        return X_OQ
    x = vt[0] - (vt[0] @ normal) * normal
    x /= np.linalg.norm(x)
    X_OQ[:3, :3] = np.column_stack((x, np.cross(normal, x), normal))
    X_OQ[:3, 3] = centroid
    return X_OQ


def _transform(X: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ X[:3, :3].T + X[:3, 3]


def _normalized(uv, K, dist) -> np.ndarray:
    try:
        return pixels_to_normalized(uv, K, dist)
    except ValueError as exc:
        raise PlanarPoseError(f"uv: {exc}") from None


def _dist(dist) -> tuple[float, float]:
    d = _array(dist, "dist")
    if d.shape != (2,) or not np.isfinite(d).all():
        raise PlanarPoseError(f"dist: must be the pair (q1, q2), got {d}")
    return float(d[0]), float(d[1])


def _check_in_front(X_CO: np.ndarray, p_OQ: np.ndarray) -> None:
    z = _transform(X_CO, p_OQ)[:, 2]
    if not (z > 0).all():
        i = int(np.argmin(z))
        raise PlanarPoseError(
            f"uv: the pose that fits puts target point {i} behind the camera (Z = {z[i]:.4g} m)")


# --------------------------------------------------------------------------
# Closed form (seed 001 eq 4-10)
# --------------------------------------------------------------------------


def _closed_form_xy(xy_Q: np.ndarray, ixy: np.ndarray, fx: float, fy: float):
    """Seed eq 5-10 for points (X_i, Y_i) on z_Q = 0 and pixel offsets (ix_i, iy_i); returns (X_CQ, Z1, Z2)."""
    n = len(xy_Q)
    Xi, Yi = xy_Q[:, 0], xy_Q[:, 1]
    ix, iy = ixy[:, 0], ixy[:, 1]
    A = np.zeros((2 * n, 8))
    A[0::2, 0], A[0::2, 1], A[0::2, 4], A[0::2, 5], A[0::2, 6] = fx * Xi, fx * Yi, -ix * Xi, -ix * Yi, fx
    A[1::2, 2], A[1::2, 3], A[1::2, 4], A[1::2, 5], A[1::2, 7] = fy * Xi, fy * Yi, -iy * Xi, -iy * Yi, fy
    B = np.empty(2 * n)
    B[0::2], B[1::2] = ix, iy
    # Columns scaled to unit length so that the condition number measures geometry, not units.
    scale = np.linalg.norm(A, axis=0)
    if not (scale > 0).all():
        raise PlanarPoseError("uv: the linear system A M = B of seed eq 6 is singular (a zero column)")
    M_scaled, _, rank, sv = np.linalg.lstsq(A / scale, B, rcond=None)
    if rank < 8 or sv[0] > _MAX_CONDITION * sv[-1]:
        raise PlanarPoseError(
            "uv: the linear system A M = B of seed eq 6 is singular (condition "
            f"{sv[0] / max(sv[-1], 1e-300):.3g}): the image points are collinear, or 3 of 4 are")
    M = M_scaled / scale
    n1 = math.sqrt(M[0] ** 2 + M[2] ** 2 + M[4] ** 2)
    n2 = math.sqrt(M[1] ** 2 + M[3] ** 2 + M[5] ** 2)
    if n1 == 0.0 or n2 == 0.0:
        raise PlanarPoseError("uv: the solution of seed eq 8 has a zero rotation column (singular system)")
    Z1, Z2 = 1.0 / n1, 1.0 / n2  # eq 10, in our depth convention
    Z = 0.5 * (Z1 + Z2)
    r1 = np.array([M[0], M[2], M[4]]) * Z
    r2 = np.array([M[1], M[3], M[5]]) * Z
    R = project_to_so3(np.column_stack((r1, r2, np.cross(r1, r2))))
    X_CQ = np.eye(4)
    X_CQ[:3, :3] = R
    X_CQ[:3, 3] = [M[6] * Z, M[7] * Z, Z]
    return X_CQ, Z1, Z2


def planar_pose_closed_form(p_OQ, uv, K, dist=(0.0, 0.0)) -> PlanarPose:
    """The closed-form pose X_CO of a planar target from N >= 4 point correspondences (seed 001 eq 4-10).

    Args:
        p_OQ: (N, 3) coplanar target points in O (m), or (N, 2) points on z_O = 0.
        uv: (N, 2) their pixels in the (distorted) image, in the same order.
        K: 3x3 intrinsic matrix (pixels), zero skew.
        dist: radial distortion (q1, q2) of the image; removed before solving.

    Returns:
        The :class:`PlanarPose` (see the module docstring for the method).

    Raises:
        PlanarPoseError: fewer than 4 points, mismatched or malformed arrays, coincident or collinear target
            points, target points off a plane, coincident image points, a singular linear system (e.g.
            collinear image points), or a solution with target points behind the camera.
    """
    p_OQ, uv = _inputs(p_OQ, uv)
    fx, fy, cx, cy = _intrinsics(K)
    dist = _dist(dist)
    X_OQ = _plane_frame(p_OQ)
    _coincident(uv, "uv")
    p_QQi = _transform(invert_pose(X_OQ), p_OQ)
    xy = _normalized(uv, K, dist)
    _, s, _ = np.linalg.svd(xy - xy.mean(axis=0))
    if s[1] <= _COLLINEAR_RTOL * s[0]:
        raise PlanarPoseError(
            "uv: the image points are collinear (the target's plane seen edge-on): the linear system A M = B "
            "of seed eq 6 is singular")
    X_CQ, Z1, Z2 = _closed_form_xy(p_QQi[:, :2], xy * [fx, fy], fx, fy)
    X_CO = X_CQ @ invert_pose(X_OQ)
    _check_in_front(X_CO, p_OQ)
    residuals = reprojection_residuals(X_CO, p_OQ, xy, fx, fy)
    return PlanarPose(X_CO, float(np.sqrt(np.mean(residuals**2) * 2)), (Z1, Z2), 0)


# --------------------------------------------------------------------------
# Refinement
# --------------------------------------------------------------------------


def reprojection_residuals(X_CO, p_OQ, xy, fx, fy) -> np.ndarray:
    """Stacked [du_0, dv_0, du_1, ...] (undistorted pixels): the projection of p_OQ by X_CO minus ``xy``
    (undistorted normalised coordinates) scaled by fx, fy."""
    p_CQ = _transform(np.asarray(X_CO, float), np.asarray(p_OQ, float))
    proj = p_CQ[:, :2] / p_CQ[:, 2:3]
    return ((proj - xy) * [fx, fy]).ravel()


def residuals_and_jacobian(R, t, p_OQ, xy, fx, fy):
    """Reprojection residuals and their Jacobian, for Gauss-Newton and Levenberg-Marquardt.

    Args:
        R, t: rotation (3x3) and translation (3,) of X_CO (m).
        p_OQ: (N, 3) target points in O (m).
        xy: (N, 2) measured undistorted normalised coordinates.
        fx, fy: focal lengths (pixels) that scale the residuals into undistorted pixels.

    Returns:
        ``(r, J)``: residuals (2N,) ordered [du_0, dv_0, du_1, ...] (pixels) and their Jacobian (2N x 6) with
        respect to [dw; dv], the perturbation ``R <- exp([dw]x) R``, ``t <- t + dv`` (dw in C, rad; dv in m).
    """
    p = p_OQ @ R.T  # R p_OQ, in C
    p_CQ = p + t
    X, Y, Z = p_CQ[:, 0], p_CQ[:, 1], p_CQ[:, 2]
    r = np.column_stack((fx * (X / Z - xy[:, 0]), fy * (Y / Z - xy[:, 1]))).ravel()
    n = len(p)
    d_proj = np.zeros((n, 2, 3))  # d(fx X/Z, fy Y/Z) / d p_CQ
    d_proj[:, 0, 0] = fx / Z
    d_proj[:, 0, 2] = -fx * X / Z**2
    d_proj[:, 1, 1] = fy / Z
    d_proj[:, 1, 2] = -fy * Y / Z**2
    d_rotation = -skew(np.atleast_2d(p))  # d p_CQ / d dw = -[R p_OQ]x
    J = np.concatenate((d_proj @ d_rotation, d_proj), axis=2).reshape(2 * n, 6)
    return r, J


def refine_planar_pose(X_CO, p_OQ, uv, K, dist=(0.0, 0.0), *, max_iter: int = _LM_MAX_ITER) -> PlanarPose:
    """Refines a pose by Levenberg-Marquardt on the reprojection error (undistorted pixels).

    Works for any 3-D points (planar or not) given a starting pose in front of the camera, e.g. the closed
    form. The Jacobian is analytic (checked numerically by the tests).

    Args:
        X_CO: 4x4 starting pose of O in C (m).
        p_OQ: (N, 3) target points in O (m), N >= 4 (3 would leave a finite set of solutions).
        uv: (N, 2) measured pixels (distorted image).
        K: 3x3 intrinsic matrix (pixels).
        dist: radial distortion (q1, q2).
        max_iter: iteration limit.

    Returns:
        The refined :class:`PlanarPose` (``Z_estimates`` are those of the starting pose, both its depth).

    Raises:
        PlanarPoseError: malformed input, or the refined pose puts target points behind the camera.
    """
    p_OQ, uv = _inputs(p_OQ, uv)
    fx, fy, _, _ = _intrinsics(K)
    xy = _normalized(uv, K, _dist(dist))
    X0 = _array(X_CO, "X_CO")
    if X0.shape != (4, 4) or not np.isfinite(X0).all():
        raise PlanarPoseError(f"X_CO: must be a finite 4x4 transform, got shape {X0.shape}")
    _check_in_front(X0, p_OQ)
    R, t = project_to_so3(X0[:3, :3]), X0[:3, 3].copy()
    r, J = residuals_and_jacobian(R, t, p_OQ, xy, fx, fy)
    cost = float(r @ r)
    lam = 1e-3
    depth = max(float(np.linalg.norm(t)), 1e-9)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        JtJ, Jtr = J.T @ J, J.T @ r
        accepted = False
        for _ in range(30):
            H = JtJ + lam * np.diag(np.diag(JtJ) + 1e-12)
            try:
                step = -np.linalg.solve(H, Jtr)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            R_new, t_new = exp_so3(step[:3]) @ R, t + step[3:]
            z = (p_OQ @ R_new.T + t_new)[:, 2]
            if (z > 0).all():
                r_new, J_new = residuals_and_jacobian(R_new, t_new, p_OQ, xy, fx, fy)
                cost_new = float(r_new @ r_new)
                if cost_new <= cost:
                    accepted = True
                    break
            lam *= 10.0
        if not accepted:
            break
        small = np.linalg.norm(step[:3]) < _LM_STEP_TOL and np.linalg.norm(step[3:]) < _LM_STEP_TOL * depth
        converged = small or cost - cost_new <= 1e-15 * max(cost, 1e-300)
        R, t, r, J, cost = R_new, t_new, r_new, J_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        if converged:
            break
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, t
    return PlanarPose(X, float(math.sqrt(cost / len(p_OQ))), (float(t[2]), float(t[2])), iterations)


def planar_pose(p_OQ, uv, K, dist=(0.0, 0.0), *, refine: bool = True) -> PlanarPose:
    """The closed form (:func:`planar_pose_closed_form`), then, if ``refine``, :func:`refine_planar_pose`.

    The refined pose keeps the closed form's two depth estimates in ``Z_estimates``.
    """
    closed = planar_pose_closed_form(p_OQ, uv, K, dist)
    if not refine:
        return closed
    refined = refine_planar_pose(closed.X_CO, p_OQ, uv, K, dist)
    return dc.replace(refined, Z_estimates=closed.Z_estimates)
