"""Camera and stereo calibration by Zhang's method (seed 000 eq 1-15), written out, with OpenCV YAML files.

Pure numpy/numba/OpenCV; no Drake. OpenCV is used only for small helpers (``cv2.Rodrigues`` and its
derivative, ``cv2.FileStorage``); the homographies, the closed form, the distortion estimate and the
nonlinear refinement are ours, and the tests compare them side by side with ``cv2.calibrateCamera`` and
``cv2.stereoCalibrate``.

Refinement
    Levenberg-Marquardt on the reprojection error (:func:`_lm_views`) with the analytic Jacobian, computed point
    by point in compiled loops as two narrow blocks: each residual depends on the shared parameters (intrinsics,
    the stereo pose) and on its own view's board pose only, so the normal equations are solved by blocks, the
    views eliminated by Schur complement. On 13 views of 54 corners that takes about OpenCV's time
    (``eyehand bench calibration`` prints the ratios); the dense Jacobian with scipy's MINPACK took 18 times.

Camera model
    A board point ``p_KQ`` (board frame K, the board in its plane z = 0) is seen in view i at
    ``p_CQ = R_i p_KQ + t_i`` (camera optical frame C: +z forward, +x right, +y down), so ``(R_i, t_i)`` is
    the pose ``X_CK_i`` of the board in the camera, exactly OpenCV's ``rvecs``/``tvecs``. With
    ``(x, y) = (X/Z, Y/Z)``, ``r^2 = x^2 + y^2`` and ``d = 1 + q1 r^2 + q2 r^4`` (seed eq 10-11)::

        u = fx x d + s y d + cx,      v = fy y d + cy

    in pixels, OpenCV's pixel convention (the centre of the top-left pixel is (0, 0)). ``q1, q2`` are
    OpenCV's ``k1, k2`` (with ``p1 = p2 = k3 = 0``). The skew ``s`` is fixed at 0 by default, as in seed
    eq 1 and OpenCV; ``fix_skew=False`` estimates it too, as Zhang's report does (Zhang's alpha, beta,
    gamma, u0, v0 are our fx, fy, s, cx, cy).

Stereo
    Two cameras L (left) and R (right) see the same board in each view. ``X_LR`` is the pose of R in L
    (``p_LQ = X_LR p_RQ``). OpenCV's ``stereoCalibrate`` returns ``R, T`` with ``p_RQ = R p_LQ + T``: that is
    ``X_RL = inv(X_LR)``, and :class:`StereoCalibration` gives both. The baseline is ``|T| = |p_LR|`` in
    board units.

RMS
    ``rms_px`` is ``sqrt(mean over point observations of |uv_model - uv_measured|^2)``, OpenCV's definition
    for both ``calibrateCamera`` and ``stereoCalibrate`` (over both cameras' observations).

Errors
    Bad shapes or non-finite values raise :class:`CalibrationError` (a ``ValueError``) naming the argument;
    degenerate data (fewer than 3 views, board planes all parallel such as fronto-parallel-only views,
    collinear points) raise it naming the problem, where OpenCV returns numbers without a warning.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import cv2
import numba
import numpy as np

from eyehand.vision.camera_model import undistort_normalized
from eyehand.vision.se3 import invert_pose, mean_rotation, pose_matrix, project_to_so3, rotation_angle_deg

__all__ = [
    "CalibrationError",
    "CameraCalibration",
    "StereoCalibration",
    "estimate_homography",
    "intrinsics_from_homographies",
    "extrinsics_from_homography",
    "radial_distortion_linear",
    "calibrate_camera",
    "estimate_board_pose",
    "stereo_extrinsics_closed_form",
    "stereo_calibrate",
    "project_board_points",
    "save_calibration",
    "load_calibration",
    "pose_matrix",
    "invert_pose",
    "project_to_so3",
    "mean_rotation",
    "rotation_angle_deg",
]

# Views are degenerate (board planes nearly parallel, e.g. all fronto-parallel) when V's second-smallest
# singular value is below this fraction of its largest, V built from homographies in image coordinates scaled to
# about [-1, 1]. Measured on synthetic 9x6 boards at 0.1-1 px noise: fronto-parallel-only views give 0.7-1.6e-3
# and 2 deg tilts 1-3e-3 (focal length off by up to 60%); 5 deg tilts 2.5-3e-3 (off by 5-10% at 0.5-1 px);
# 10 deg tilts 1e-2; Zhang's data 0.026 and OpenCV's stereo sample 0.11-0.12 (see tests/vision/test_calibration.py).
_V_DEGENERACY_RATIO = 5e-3
# Homography DLT: points are collinear when the design matrix's second-smallest singular value is below this
# fraction of its largest (after Hartley normalisation).
_COLLINEAR_RATIO = 1e-6
# Board points must lie in their plane z = 0: |z| up to this fraction of the board's extent.
_PLANAR_RTOL = 1e-9
# Tolerance of the nonlinear refinements (Levenberg-Marquardt, :func:`_lm_views`): MINPACK's xtol, ftol and gtol.
_LSQ_TOL = 1e-12
# A stereo pair must see the board from two places: the parallax between its cameras, the disparity fx b / Z of the
# board at its mean distance Z from the left camera (b the baseline, fx the left focal length), must be at least
# this. Corners are located to 0.1-0.5 px (per-camera RMS 0.19-0.46 px on OpenCV's stereo sample), so below 1 px of
# disparity the pair's depth is mostly noise (relative depth error = corner error / disparity, 10-50% at 1 px).
# Measured: OpenCV's stereo sample (baseline 3.33 squares, the board 11.8-16.8 squares away) gives 127 px; its left
# images given as both left and right give 3.3e-14 px (baseline 8.8e-16 squares).
MIN_STEREO_DISPARITY_PX = 1.0


class CalibrationError(ValueError):
    """The calibration input is malformed or degenerate; the message names the argument or the problem."""


# --------------------------------------------------------------------------
# Rotations and poses
# --------------------------------------------------------------------------


def _rodrigues(rvecs) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3) and their derivatives (n, 3, 3, 3), at
    ``[v, k, i, j]`` the derivative of ``R_v[i, j]`` in ``rvec_v[k]`` (cv2.Rodrigues and its Jacobian)."""
    pairs = [cv2.Rodrigues(r.reshape(3, 1)) for r in np.asarray(rvecs, float).reshape(-1, 3)]
    return np.array([R for R, _ in pairs]), np.array([J for _, J in pairs]).reshape(-1, 3, 3, 3)


# --------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------


def _array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name}: must be a numeric array ({exc})") from None
    return arr


def _finite(arr: np.ndarray, name: str) -> np.ndarray:
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)) if arr.ndim else []
        where = f" (rows {list(map(int, bad[:5]))})" if len(bad) else ""
        raise CalibrationError(f"{name}: contains NaN or inf{where}")
    return arr


def _image_points(value, name: str) -> np.ndarray:
    arr = _array(value, name)
    if arr.ndim == 3 and arr.shape[1] == 1 and arr.shape[2] == 2:  # OpenCV 4.x (N, 1, 2)
        arr = arr.reshape(-1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise CalibrationError(f"{name}: must have shape (N, 2) pixels, got {arr.shape}")
    return _finite(arr, name)


def _board_points(value, name: str) -> np.ndarray:
    """(N, 2) board-plane points from (N, 2) or (N, 3) with z = 0."""
    arr = _array(value, name)
    if arr.ndim == 3 and arr.shape[1] == 1:
        arr = arr.reshape(arr.shape[0], -1)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise CalibrationError(f"{name}: must have shape (N, 3) (or (N, 2)) board points, got {arr.shape}")
    _finite(arr, name)
    if arr.shape[1] == 3:
        extent = float(np.ptp(arr[:, :2], axis=0).max()) if len(arr) else 0.0
        if np.abs(arr[:, 2]).max(initial=0.0) > _PLANAR_RTOL * max(extent, 1.0):
            raise CalibrationError(f"{name}: board points must lie in the board plane z = 0 "
                                   f"(max |z| = {np.abs(arr[:, 2]).max():.3g})")
        arr = arr[:, :2]
    return arr


def _image_size(value) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value)
    except (TypeError, ValueError):
        raise CalibrationError(f"image_size: must be (width, height) in pixels, got {value!r}") from None
    if w <= 0 or h <= 0:
        raise CalibrationError(f"image_size: must be positive, got {(w, h)}")
    return w, h


def _views(object_points, image_points, *, obj_name="object_points", img_name="image_points",
           min_views: int = 3) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if isinstance(object_points, np.ndarray) and object_points.ndim == 2:
        raise CalibrationError(f"{obj_name}: must be a list of per-view (N, 3) arrays, got one {object_points.shape}"
                               " array")
    try:
        n_obj, n_img = len(object_points), len(image_points)
    except TypeError:
        raise CalibrationError(f"{obj_name}, {img_name}: must be lists of per-view arrays") from None
    if n_obj != n_img:
        raise CalibrationError(f"{img_name}: {n_img} views but {obj_name} has {n_obj}")
    if n_obj < min_views:
        raise CalibrationError(f"{obj_name}: Zhang's method needs at least {min_views} board views (seed eq 9: "
                               f"V b = 0 has a unique solution only for l >= 3), got {n_obj}")
    objs, imgs = [], []
    for i, (o, m) in enumerate(zip(object_points, image_points, strict=True)):
        o = _board_points(o, f"{obj_name}[{i}]")
        m = _image_points(m, f"{img_name}[{i}]")
        if len(o) != len(m):
            raise CalibrationError(f"{img_name}[{i}]: {len(m)} points but {obj_name}[{i}] has {len(o)}")
        if len(o) < 4:
            raise CalibrationError(f"{obj_name}[{i}]: a homography needs at least 4 points, got {len(o)}")
        objs.append(o)
        imgs.append(m)
    return objs, imgs


# --------------------------------------------------------------------------
# Projection with derivatives
# --------------------------------------------------------------------------


# Compiled loops over the points: one pass computes a point's pixel, residual and Jacobian rows. On 13 views of 54
# corners a Jacobian takes 0.06 ms (with cv2.Rodrigues for the 13 views, 0.11 ms); the numpy version, 20 array
# operations, took 0.35 ms.


@numba.njit(cache=True)
def _pixel(intr, with_skew, X, Y, Z, J_in, J_p):
    """The pixel (u, v) of the camera-frame point (X, Y, Z) (the module's camera model).

    Args:
        intr: [fx, fy, cx, cy, k1, k2] or, with_skew, [fx, fy, cx, cy, s, k1, k2].
        J_in: (2, len(intr)) output, d (u, v) / d intr; or (0, len(intr)): no derivatives.
        J_p: (2, 3) output, d (u, v) / d (X, Y, Z), written when J_in has rows.
    """
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    off = 5 if with_skew else 4
    s = intr[4] if with_skew else 0.0
    k1, k2 = intr[off], intr[off + 1]
    iz = 1.0 / Z
    x, y = X * iz, Y * iz
    r2 = x * x + y * y
    d = 1.0 + r2 * (k1 + k2 * r2)
    xd, yd = x * d, y * d
    if J_in.shape[0]:
        J_in[:] = 0.0
        J_in[0, 0], J_in[1, 1], J_in[0, 2], J_in[1, 3] = xd, yd, 1.0, 1.0
        if with_skew:
            J_in[0, 4] = yd
        ku, kv = fx * x + s * y, fy * y
        J_in[0, off], J_in[0, off + 1] = ku * r2, ku * r2 * r2
        J_in[1, off], J_in[1, off + 1] = kv * r2, kv * r2 * r2
        dd = 2.0 * (k1 + 2.0 * k2 * r2)  # d d / d x = dd * x, d d / d y = dd * y
        dxd_dx, dxd_dy = d + dd * x * x, dd * x * y
        dyd_dx, dyd_dy = dxd_dy, d + dd * y * y
        # d (u, v) / d (X, Y, Z) = (d (u, v) / d (x, y)) (d (x, y) / d (X, Y, Z)), the latter [[1, 0, -x], [0, 1, -y]]/Z
        du_dx, du_dy = fx * dxd_dx + s * dyd_dx, fx * dxd_dy + s * dyd_dy
        dv_dx, dv_dy = fy * dyd_dx, fy * dyd_dy
        J_p[0, 0], J_p[0, 1], J_p[0, 2] = du_dx * iz, du_dy * iz, -(du_dx * x + du_dy * y) * iz
        J_p[1, 0], J_p[1, 1], J_p[1, 2] = dv_dx * iz, dv_dy * iz, -(dv_dx * x + dv_dy * y) * iz
    return fx * xd + s * yd + cx, fy * yd + cy


@numba.njit(cache=True)
def _rotate(R, t, p, out):
    """out = R p + t (3,)."""
    for i in range(3):
        out[i] = R[i, 0] * p[0] + R[i, 1] * p[1] + R[i, 2] * p[2] + t[i]


@numba.njit(cache=True)
def _rotation_derivative(dR, p, out):
    """out[i, k] = d (R p)_i / d rvec_k (3, 3), from dR[k, i, j] = d R_ij / d rvec_k."""
    for i in range(3):
        for k in range(3):
            out[i, k] = dR[k, i, 0] * p[0] + dR[k, i, 1] * p[1] + dR[k, i, 2] * p[2]


@numba.njit(cache=True)
def _camera_rows(intr, with_skew, R, dR, t, P, view, uv_obs, jac):
    """Reprojection residuals of board points seen in their views, and their derivatives.

    Args:
        intr: as :func:`_pixel`'s.
        R, dR, t: (n, 3, 3), (n, 3, 3, 3) and (n, 3): each view's ``X_CK`` and the rotation's derivative
            (:func:`_rodrigues`).
        P: (N, 3) board points; view: (N,) the view of each; uv_obs: (N, 2) measured pixels.
        jac: compute the derivatives.

    Returns:
        r (2 N,): ``uv_model - uv_measured``, u then v per point; and (empty unless jac) d r / d intr (2 N, len(intr))
        and d r / d (rvec, t) of the point's view (2 N, 6).
    """
    n, ni = P.shape[0], intr.shape[0]
    rows = 2 * n if jac else 0
    r, Jg, Jv = np.empty(2 * n), np.zeros((rows, ni)), np.zeros((rows, 6))
    J_in, J_p = np.zeros((2 if jac else 0, ni)), np.zeros((2, 3))
    p, dRP = np.empty(3), np.empty((3, 3))
    for m in range(n):
        v = view[m]
        _rotate(R[v], t[v], P[m], p)
        u, w = _pixel(intr, with_skew, p[0], p[1], p[2], J_in, J_p)
        r[2 * m], r[2 * m + 1] = u - uv_obs[m, 0], w - uv_obs[m, 1]
        if jac:
            _rotation_derivative(dR[v], P[m], dRP)
            for a in range(2):
                Jg[2 * m + a] = J_in[a]
                for k in range(3):
                    Jv[2 * m + a, k] = J_p[a, 0] * dRP[0, k] + J_p[a, 1] * dRP[1, k] + J_p[a, 2] * dRP[2, k]
                    Jv[2 * m + a, 3 + k] = J_p[a, k]
    return r, Jg, Jv


@numba.njit(cache=True)
def _stereo_rows(intr_l, intr_r, free_intrinsics, R, dR, t, R_rl, dR_rl, t_rl, P, view, uv_l, uv_r, jac):
    """Stereo reprojection residuals and their derivatives: board points P (N, 3) of views ``view`` at ``X_LK``
    (R, dR, t per view as :func:`_camera_rows`'s) in L, and at ``X_RL X_LK`` in R (R_rl, dR_rl (3, 3, 3), t_rl).

    Returns:
        r (4 N,): the left image's residuals (u then v per point), then the right's; and (empty unless jac)
        d r / d [intr_L, intr_R (if free_intrinsics), rvec_RL, t_RL] (4 N, g) and d r / d (rvec, t) of ``X_LK`` of
        the point's view (4 N, 6).
    """
    n = P.shape[0]
    c = 12 if free_intrinsics else 0  # the first column of (rvec_RL, t_RL)
    rows = 4 * n if jac else 0
    r, Jg, Jv = np.empty(4 * n), np.zeros((rows, c + 6)), np.zeros((rows, 6))
    Jl_in, Jr_in = np.zeros((2 if jac else 0, 6)), np.zeros((2 if jac else 0, 6))
    Jl_p, Jr_p, Jr_pL = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3))
    p_L, p_R, dRP, dRP_rl = np.empty(3), np.empty(3), np.empty((3, 3)), np.empty((3, 3))
    for m in range(n):
        v = view[m]
        _rotate(R[v], t[v], P[m], p_L)
        _rotate(R_rl, t_rl, p_L, p_R)
        u, w = _pixel(intr_l, False, p_L[0], p_L[1], p_L[2], Jl_in, Jl_p)
        r[2 * m], r[2 * m + 1] = u - uv_l[m, 0], w - uv_l[m, 1]
        u, w = _pixel(intr_r, False, p_R[0], p_R[1], p_R[2], Jr_in, Jr_p)
        r[2 * n + 2 * m], r[2 * n + 2 * m + 1] = u - uv_r[m, 0], w - uv_r[m, 1]
        if not jac:
            continue
        _rotation_derivative(dR[v], P[m], dRP)
        _rotation_derivative(dR_rl, p_L, dRP_rl)
        for a in range(2):
            for k in range(3):  # d uv_R / d p_L
                Jr_pL[a, k] = Jr_p[a, 0] * R_rl[0, k] + Jr_p[a, 1] * R_rl[1, k] + Jr_p[a, 2] * R_rl[2, k]
        for a in range(2):
            left, right = 2 * m + a, 2 * n + 2 * m + a
            if free_intrinsics:
                Jg[left, :6], Jg[right, 6:12] = Jl_in[a], Jr_in[a]
            for k in range(3):
                Jv[left, k] = Jl_p[a, 0] * dRP[0, k] + Jl_p[a, 1] * dRP[1, k] + Jl_p[a, 2] * dRP[2, k]
                Jv[left, 3 + k] = Jl_p[a, k]
                Jv[right, k] = Jr_pL[a, 0] * dRP[0, k] + Jr_pL[a, 1] * dRP[1, k] + Jr_pL[a, 2] * dRP[2, k]
                Jv[right, 3 + k] = Jr_pL[a, k]
                Jg[right, c + k] = Jr_p[a, 0] * dRP_rl[0, k] + Jr_p[a, 1] * dRP_rl[1, k] + Jr_p[a, 2] * dRP_rl[2, k]
                Jg[right, c + 3 + k] = Jr_p[a, k]
    return r, Jg, Jv


def _intr_vector(K: np.ndarray, dist, with_skew: bool) -> np.ndarray:
    head = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]] + ([K[0, 1]] if with_skew else [])
    return np.array(head + [float(dist[0]), float(dist[1])])


def _K_dist(intr: np.ndarray, with_skew: bool) -> tuple[np.ndarray, np.ndarray]:
    s = intr[4] if with_skew else 0.0
    K = np.array([[intr[0], s, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    return K, np.array(intr[-2:], float)


def project_board_points(K, dist, rvec, tvec, p_KQ) -> np.ndarray:
    """Pixels (N, 2) of board points ``p_KQ`` ((N, 3) or (N, 2), board units) seen at pose (rvec, tvec).

    Args:
        K: 3x3 intrinsics (pixels), skew allowed.
        dist: (q1, q2), dimensionless.
        rvec: rotation vector (3,) of ``X_CK`` (rad).
        tvec: translation (3,) of ``X_CK`` (board units).
        p_KQ: board points.
    """
    K = np.asarray(K, float)
    P = _array(p_KQ, "p_KQ").reshape(-1, np.asarray(p_KQ).shape[-1])
    if P.shape[1] == 2:
        P = np.column_stack((P, np.zeros(len(P))))
    R, dR = _rodrigues(rvec)
    n = len(P)
    return _camera_rows(_intr_vector(K, dist, True), True, R, dR, np.asarray(tvec, float).reshape(1, 3), P,
                        np.zeros(n, np.int64), np.zeros((n, 2)), False)[0].reshape(n, 2)


# --------------------------------------------------------------------------
# Zhang's method, step by step
# --------------------------------------------------------------------------


def _hartley(points: np.ndarray) -> np.ndarray:
    """Similarity that moves points to centroid 0 and mean distance sqrt(2)."""
    c = points.mean(axis=0)
    scale = math.sqrt(2.0) / max(float(np.mean(np.linalg.norm(points - c, axis=1))), 1e-300)
    return np.array([[scale, 0.0, -scale * c[0]], [0.0, scale, -scale * c[1]], [0.0, 0.0, 1.0]])


def _refine_homography(H: np.ndarray, a: np.ndarray, b: np.ndarray, max_iter: int = 20) -> np.ndarray:
    """Gauss-Newton on the image distance |b - H(a)|, with step halving when the cost does not decrease.

    The overall scale of H is a gauge freedom: the minimum-norm least-squares step (np.linalg.lstsq) does not
    move along it, and H is renormalised after each step.
    """
    n = len(a)
    m = np.column_stack((a, np.ones(n)))

    def residuals(h):
        q = m @ h.reshape(3, 3).T
        return (q[:, :2] / q[:, 2:3] - b).ravel(), q

    h = H.ravel().copy()
    r, q = residuals(h)
    cost = r @ r
    for _ in range(max_iter):
        w = q[:, 2]
        J = np.zeros((n, 2, 9))
        J[:, 0, 0:3] = m / w[:, None]
        J[:, 1, 3:6] = m / w[:, None]
        J[:, 0, 6:9] = -m * (q[:, 0] / w ** 2)[:, None]
        J[:, 1, 6:9] = -m * (q[:, 1] / w ** 2)[:, None]
        step = np.linalg.lstsq(J.reshape(2 * n, 9), -r, rcond=None)[0]
        for _ in range(10):
            h_new = h + step
            h_new /= np.linalg.norm(h_new)
            r_new, q_new = residuals(h_new)
            if r_new @ r_new <= cost:
                break
            step = step / 2
        else:
            break
        converged = cost - r_new @ r_new <= 1e-14 * max(cost, 1e-300) or np.linalg.norm(step) < 1e-13
        h, r, q, cost = h_new, r_new, q_new, r_new @ r_new
        if converged:
            break
    return h.reshape(3, 3)


def estimate_homography(p_KQ, uv, *, refine: bool = True, name: str = "uv") -> np.ndarray:
    """Plane-to-image homography ``H`` with ``[u, v, 1] ~ H [x, y, 1]`` (seed eq 3).

    Normalised DLT (Hartley: both point sets moved to centroid 0, mean radius sqrt(2); the smallest right
    singular vector of the 2N x 9 design matrix), then, if ``refine``, minimisation of the image
    distance by Gauss-Newton (the maximum-likelihood estimate under pixel noise, Zhang's report, appendix A).

    Args:
        p_KQ: (N, 2) or (N, 3) (z = 0) board points, N >= 4, board units.
        uv: (N, 2) pixels.
        refine: do the nonlinear refinement.
        name: argument name used in error messages.

    Returns:
        3x3 homography, scaled to unit Frobenius norm with ``H[2, 2] >= 0``.

    Raises:
        CalibrationError: bad shapes, fewer than 4 points, or collinear points.
    """
    xy = _board_points(p_KQ, "p_KQ")
    uv = _image_points(uv, name)
    if len(xy) != len(uv) or len(xy) < 4:
        raise CalibrationError(f"{name}: need >= 4 matching points, got {len(xy)} board and {len(uv)} image points")
    T_o, T_i = _hartley(xy), _hartley(uv)
    a = xy @ T_o[:2, :2].T + T_o[:2, 2]
    b = uv @ T_i[:2, :2].T + T_i[:2, 2]
    n = len(a)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = a, 1.0
    A[1::2, 3:5], A[1::2, 5] = a, 1.0
    A[0::2, 6:9] = -b[:, :1] * np.column_stack((a, np.ones(n)))
    A[1::2, 6:9] = -b[:, 1:2] * np.column_stack((a, np.ones(n)))
    # With exactly 4 points A is 8 x 9 and the solution is the 9th right singular vector, which the reduced SVD
    # leaves out (the 9th singular value is then 0): the full V then. Otherwise the reduced SVD: the same V (to the
    # bit), without the 2N x 2N U of the full one (4.5 ms at N = 54, 23 ms at Zhang's 256, against 0.05 and 0.3).
    _, s, Vt = np.linalg.svd(A, full_matrices=len(A) < 9)
    s = np.concatenate([s, np.zeros(9 - len(s))])
    if s[-2] < _COLLINEAR_RATIO * s[0]:
        raise CalibrationError(f"{name}: the points are collinear (or fewer than 4 distinct): no homography")
    Hn = Vt[-1].reshape(3, 3)
    if refine:
        Hn = _refine_homography(Hn / np.linalg.norm(Hn), a, b)
    H = np.linalg.solve(T_i, Hn @ T_o)
    H /= np.linalg.norm(H)
    return -H if H[2, 2] < 0 else H


def _v(H: np.ndarray, i: int, j: int) -> np.ndarray:
    """Zhang's v_ij (seed eq 7): h_i^T B h_j = v_ij^T b, b = [B11, B12, B22, B13, B23, B33], h_i column i."""
    hi, hj = H[:, i], H[:, j]
    return np.array([hi[0] * hj[0], hi[0] * hj[1] + hi[1] * hj[0], hi[1] * hj[1],
                     hi[2] * hj[0] + hi[0] * hj[2], hi[2] * hj[1] + hi[1] * hj[2], hi[2] * hj[2]])


def _image_normaliser(image_size: tuple[int, int]) -> np.ndarray:
    """Pixels -> coordinates of about [-1, 1]: centre of the image at 0, scaled by 2 / max(width, height)."""
    w, h = image_size
    s = 2.0 / max(w, h)
    return np.array([[s, 0.0, -s * (w - 1) / 2], [0.0, s, -s * (h - 1) / 2], [0.0, 0.0, 1.0]])


def intrinsics_from_homographies(homographies, image_size, *, fix_skew: bool = True) -> np.ndarray:
    """Closed-form intrinsics from >= 3 board homographies (seed eq 4-9, Zhang's appendix B).

    Each view gives two linear equations in ``b`` (the entries of ``B = K^-T K^-1``): ``v12^T b = 0`` and
    ``(v11 - v22)^T b = 0`` (seed eq 8 prints ``v11 - v12``, a typo: eq 5 says ``h1^T B h1 = h2^T B h2``).
    Stacked, ``V b = 0`` (eq 9) is solved by the smallest right singular vector of V; ``fix_skew`` adds
    ``B12 = 0`` (zero skew, as in seed eq 1), dropping that column. The homographies are first mapped to image
    coordinates of about [-1, 1], which conditions V (B11 ~ 1/f^2 otherwise spans ten orders of magnitude);
    K is mapped back to pixels.

    Args:
        homographies: sequence of 3x3 plane-to-image homographies (pixels).
        image_size: (width, height) in pixels.
        fix_skew: estimate K with zero skew.

    Returns:
        3x3 intrinsic matrix K (pixels).

    Raises:
        CalibrationError: fewer than 3 views, or views whose board planes are all (nearly) parallel, e.g.
            fronto-parallel only (V then has a two-dimensional null space and the focal length is not
            determined), or a closed form without a real solution.
    """
    Hs = [np.asarray(H, float) for H in homographies]
    if len(Hs) < 3:
        raise CalibrationError(f"homographies: Zhang's closed form needs >= 3 views, got {len(Hs)}")
    N = _image_normaliser(_image_size(image_size))
    rows = []
    for H in Hs:
        Hn = N @ H
        Hn /= np.linalg.norm(Hn)
        rows += [_v(Hn, 0, 1), _v(Hn, 0, 0) - _v(Hn, 1, 1)]
    V = np.array(rows)
    cols = [0, 2, 3, 4, 5] if fix_skew else list(range(6))
    _, s, Vt = np.linalg.svd(V[:, cols], full_matrices=False)
    ratio = s[-2] / s[0]
    if ratio < _V_DEGENERACY_RATIO:
        raise CalibrationError(
            f"views are degenerate: the board planes are (nearly) parallel to each other in all {len(Hs)} "
            f"views (e.g. fronto-parallel only), so V b = 0 (seed eq 9) does not determine the intrinsics "
            f"(V's second-smallest singular value is {ratio:.2g} of its largest, below {_V_DEGENERACY_RATIO:g}); "
            f"tilt the board by 20-45 deg about different axes")
    b = np.zeros(6)
    b[cols] = Vt[-1]
    B11, B12, B22, B13, B23, B33 = b if b[0] > 0 else -b
    den = B11 * B22 - B12 * B12
    if not (B11 > 0 and den > 0):
        raise CalibrationError("views are inconsistent: B = K^-T K^-1 from V b = 0 is not positive definite "
                               "(noise too large for the board tilts)")
    v0 = (B12 * B13 - B11 * B23) / den
    lam = B33 - (B13 * B13 + v0 * (B12 * B13 - B11 * B23)) / B11
    if not lam > 0:
        raise CalibrationError("views are inconsistent: the closed form has no real focal length")
    alpha = math.sqrt(lam / B11)
    beta = math.sqrt(lam * B11 / den)
    gamma = -B12 * alpha * alpha * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha * alpha / lam
    Kn = np.array([[alpha, gamma, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])
    K = np.linalg.solve(N, Kn)
    return K / K[2, 2]


def extrinsics_from_homography(K, H) -> tuple[np.ndarray, np.ndarray]:
    """Board pose ``X_CK`` from a homography and K (Zhang's eq 2 of his report; seed eq 3 solved for it).

    ``r1 = l K^-1 h1``, ``r2 = l K^-1 h2``, ``r3 = r1 x r2``, ``t = l K^-1 h3`` with ``l = 1 / |K^-1 h1|`` and
    the sign chosen so that the board is in front of the camera (t_z > 0); ``[r1 r2 r3]`` is then projected onto
    SO(3).

    Returns:
        (R (3x3), t (3,)) of ``X_CK``, t in board units.
    """
    Kinv = np.linalg.inv(np.asarray(K, float))
    H = np.asarray(H, float)
    a1, a2, a3 = Kinv @ H[:, 0], Kinv @ H[:, 1], Kinv @ H[:, 2]
    lam = 1.0 / np.linalg.norm(a1)
    if a3[2] < 0:
        lam = -lam
    r1, r2 = lam * a1, lam * a2
    # r1 x r2, np.cross's arithmetic without its overhead (60 us for two 3-vectors)
    r3 = [r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2], r1[0] * r2[1] - r1[1] * r2[0]]
    R = project_to_so3(np.column_stack((r1, r2, r3)))
    return R, lam * a3


def radial_distortion_linear(K, object_points, image_points, rvecs, tvecs) -> np.ndarray:
    """Radial coefficients (q1, q2) by linear least squares (Zhang's report, eq 13), K and poses fixed.

    With ideal (undistorted) pixels ``(u, v)`` and normalised coordinates ``(x, y)`` of each board point,
    the measured pixels satisfy ``u_m - u = (u - u0)(q1 r^2 + q2 r^4)`` (and likewise for v), linear in
    (q1, q2).

    Returns:
        (2,) array (q1, q2), dimensionless.
    """
    K = np.asarray(K, float)
    rows, rhs = [], []
    for obj, img, r, t in zip(object_points, image_points, rvecs, tvecs, strict=True):
        P = np.column_stack((obj[:, :2], np.zeros(len(obj))))
        R = cv2.Rodrigues(np.asarray(r, float).reshape(3, 1))[0]
        p_C = P @ R.T + np.asarray(t, float)
        x, y = p_C[:, 0] / p_C[:, 2], p_C[:, 1] / p_C[:, 2]
        r2 = x * x + y * y
        u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        v = K[1, 1] * y + K[1, 2]
        du, dv = u - K[0, 2], v - K[1, 2]
        rows += [np.column_stack((du * r2, du * r2 * r2)), np.column_stack((dv * r2, dv * r2 * r2))]
        rhs += [img[:, 0] - u, img[:, 1] - v]
    return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]


@dc.dataclass(frozen=True)
class CameraCalibration:
    """Intrinsic calibration of one camera, with the board pose of every view.

    Attributes:
        K: 3x3 intrinsic matrix (pixels); ``K[0, 1]`` is the skew (0 unless fix_skew was False).
        dist: (q1, q2) radial coefficients (dimensionless; OpenCV's k1, k2).
        image_size: (width, height) in pixels.
        rms_px: RMS reprojection error over all points (pixels).
        rvecs: (n_views, 3) rotation vectors of ``X_CK`` per view (rad).
        tvecs: (n_views, 3) translations of ``X_CK`` per view (board units).
        per_view_rms_px: (n_views,) RMS reprojection error of each view (pixels).
        K_closed_form: K from the closed form (seed eq 9), before distortion and refinement.
        dist_linear: (q1, q2) from the linear estimate, before the refinement.
        nfev: function evaluations used by the refinement (0 when it was skipped).
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    rms_px: float
    rvecs: np.ndarray
    tvecs: np.ndarray
    per_view_rms_px: np.ndarray
    K_closed_form: np.ndarray | None = None
    dist_linear: np.ndarray | None = None
    nfev: int = 0

    @property
    def R(self) -> np.ndarray:
        """(n_views, 3, 3) rotation matrices of ``X_CK`` per view."""
        return np.array([cv2.Rodrigues(r.reshape(3, 1))[0] for r in self.rvecs]).reshape(-1, 3, 3)

    @property
    def X_CK(self) -> np.ndarray:
        """(n_views, 4, 4) board poses in the camera frame."""
        return np.array([pose_matrix(r, t) for r, t in zip(self.rvecs, self.tvecs, strict=True)]).reshape(-1, 4, 4)

    @property
    def dist_opencv(self) -> np.ndarray:
        """OpenCV's distCoeffs ``[k1, k2, p1, p2, k3] = [q1, q2, 0, 0, 0]``."""
        return np.array([self.dist[0], self.dist[1], 0.0, 0.0, 0.0])

    @property
    def fx(self) -> float:
        """Focal length along u (pixels)."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along v (pixels)."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point u (pixels)."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point v (pixels)."""
        return float(self.K[1, 2])


def _rms(residuals: np.ndarray) -> float:
    r = residuals.reshape(-1, 2)
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", r, r)))) if len(r) else 0.0


@numba.njit(cache=True)
def _normal_blocks(r, Jg, Jv, row_view, n_views):
    """The blocks of ``J^T J`` and ``J^T r`` for ``J = [J_g, J_v]``, J_v's rows in the columns of their view.

    Loops rather than BLAS: on a busy machine OpenBLAS's threads made the one-hot (n x M) (M x 36) product that sums
    the rows by view take 50 ms instead of 0.07 ms.

    Returns:
        ``U = J_g^T J_g`` (g, g); ``W[v] = J_g^T J_v`` over view v's rows (n, g, 6); ``V[v] = J_v^T J_v`` likewise
        (n, 6, 6); ``J_g^T r`` (g,); ``J_v^T r`` per view (n, 6).
    """
    g = Jg.shape[1]
    U, bg = np.zeros((g, g)), np.zeros(g)
    W, V, bv = np.zeros((n_views, g, 6)), np.zeros((n_views, 6, 6)), np.zeros((n_views, 6))
    for m in range(len(r)):
        v, rm = row_view[m], r[m]
        for a in range(g):
            ja = Jg[m, a]
            bg[a] += ja * rm
            for b in range(a, g):
                U[a, b] += ja * Jg[m, b]
            for b in range(6):
                W[v, a, b] += ja * Jv[m, b]
        for a in range(6):
            ja = Jv[m, a]
            bv[v, a] += ja * rm
            for b in range(a, 6):
                V[v, a, b] += ja * Jv[m, b]
    for a in range(g):
        for b in range(a):
            U[a, b] = U[b, a]
    for v in range(n_views):
        for a in range(6):
            for b in range(a):
                V[v, a, b] = V[v, b, a]
    return U, W, V, bg, bv


def _lm_views(evaluate, xg: np.ndarray, xv: np.ndarray, row_view: np.ndarray, max_nfev: int = 200):
    """Levenberg-Marquardt for residuals that each depend on the global parameters and on one view's only.

    The normal equations ``(J^T J + lam D^2) dx = -J^T r`` are built by blocks: the global block (g x g), each
    view's coupling (g x 6) and its own 6 x 6 block; the views are eliminated by Schur complement, so a step costs
    one g x g and n 6 x 6 solves instead of a (g + 6 n)-square one, and the dense M x (g + 6 n) J is never formed.
    D holds the largest column norms of J seen so far (MINPACK's scaling, scipy's ``x_scale="jac"``); lam follows
    Nielsen's rule on the gain ratio (cost decrease against the decrease the linear model predicts). Stops as
    MINPACK's lmder does with xtol = ftol = gtol = _LSQ_TOL: a relative cost decrease (actual and predicted) below
    it, a step below it relative to the scaled parameters, or the largest cosine between the residual and a column
    of J below it.

    Args:
        evaluate: ``evaluate(xg, xv)`` -> residuals r (M,); ``evaluate(xg, xv, jac=True)`` -> (r, J_g (M, g),
            J_v (M, 6)), J_v row m the derivative in the parameters of view ``row_view[m]``.
        xg: (g,) initial global parameters.
        xv: (n, 6) initial per-view parameters.
        row_view: (M,) view of each residual.
        max_nfev: cap on the residual evaluations.

    Returns:
        (xg, xv, r, nfev): the solution, its residuals and the residual evaluations used.
    """
    g, n = len(xg), len(xv)
    eye_g, eye_v = np.eye(g), np.eye(6)
    r, Jg, Jv = evaluate(xg, xv, jac=True)
    cost, nfev = 0.5 * (r @ r), 1
    dg, dv, lam, nu = np.zeros(g), np.zeros((n, 6)), 1e-3, 2.0
    while nfev < max_nfev:
        U, W, V, bg, bv = _normal_blocks(r, Jg, Jv, row_view, n)
        ng, nv = np.sqrt(np.diagonal(U)), np.sqrt(np.diagonal(V, axis1=1, axis2=2))
        norm_r = math.sqrt(2.0 * cost)
        with np.errstate(divide="ignore", invalid="ignore"):
            cosines = np.abs(np.concatenate((bg / ng, (bv / nv).ravel()))) / norm_r
        if norm_r == 0.0 or np.nanmax(cosines, initial=0.0) <= _LSQ_TOL:
            break
        dg, dv = np.maximum(dg, np.where(ng > 0, ng, 1.0)), np.maximum(dv, np.where(nv > 0, nv, 1.0))
        Us, bgs = U / np.outer(dg, dg), bg / dg  # in the scaled variables y = D x: unit diagonal
        Ws = W / (dg[None, :, None] * dv[:, None, :])
        Vs = V / (dv[:, :, None] * dv[:, None, :])
        bvs = bv / dv
        x_norm = math.sqrt(float(np.sum((dg * xg) ** 2) + np.sum((dv * xv) ** 2)))
        while True:
            Z = np.linalg.solve(Vs + lam * eye_v, np.concatenate((Ws.transpose(0, 2, 1), bvs[:, :, None]), axis=2))
            S = Us + lam * eye_g - np.einsum("nga,nah->gh", Ws, Z[:, :, :g])
            yg = np.linalg.solve(S, np.einsum("nga,na->g", Ws, Z[:, :, g]) - bgs)
            yv = -Z[:, :, g] - Z[:, :, :g] @ yg
            y2 = float(yg @ yg + np.sum(yv * yv))
            predicted = 0.5 * (lam * y2 - float(yg @ bgs + np.sum(yv * bvs)))
            xg_new, xv_new = xg + yg / dg, xv + yv / dv
            r_new = evaluate(xg_new, xv_new)
            nfev += 1
            cost_new = 0.5 * (r_new @ r_new)
            actual = cost - cost_new
            rho = actual / predicted if predicted > 0 else -1.0
            if rho > 0:
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
            else:
                lam *= nu
                nu *= 2.0
            converged = (math.sqrt(y2) <= _LSQ_TOL * x_norm
                         or (abs(actual) <= _LSQ_TOL * cost and predicted <= _LSQ_TOL * cost and rho <= 2.0))
            if rho > 0 or converged or nfev >= max_nfev:
                break
        if rho > 0:
            xg, xv, r, cost = xg_new, xv_new, r_new, cost_new
        if converged:
            break
        if rho > 0:
            _, Jg, Jv = evaluate(xg, xv, jac=True)
    return xg, xv, r, nfev


def _camera_problem(objs, imgs, with_skew: bool):
    """The reprojection error of all views, its Jacobian by blocks, and each residual's view (for :func:`_lm_views`).

    Returns:
        ``evaluate(intr, poses, jac=False)``: residuals ``uv_model - uv_measured`` (M = 2 N,), views in order, u then
        v per point; with jac, also d r / d intr (M, len(intr)) and d r / d pose of the point's view (M, 6), pose
        ``(rvec, t)`` of ``X_CK``. And ``row_view`` (M,).
    """
    view = np.repeat(np.arange(len(objs)), [len(o) for o in objs])
    P = np.column_stack((np.concatenate([o[:, :2] for o in objs]), np.zeros(len(view))))
    uv_obs = np.concatenate(imgs)

    def evaluate(intr, poses, jac: bool = False):
        R, dR = _rodrigues(poses[:, :3])
        out = _camera_rows(np.asarray(intr, float), with_skew, R, dR, np.ascontiguousarray(poses[:, 3:]), P, view,
                           uv_obs, jac)
        return out if jac else out[0]

    return evaluate, np.repeat(view, 2)


def _refine_camera(intr0, poses0, objs, imgs, with_skew: bool):
    """Levenberg-Marquardt on all parameters: [intrinsics, (rvec_i, t_i) per view], analytic Jacobian."""
    evaluate, row_view = _camera_problem(objs, imgs, with_skew)
    return _lm_views(evaluate, np.asarray(intr0, float), np.asarray(poses0, float), row_view)


def calibrate_camera(object_points, image_points, image_size, *, fix_skew: bool = True,
                     refine: bool = True) -> CameraCalibration:
    """Intrinsics with radial distortion by Zhang's method (seed 000 eq 1-11), with nonlinear refinement.

    Steps: a homography per view (normalised DLT, refined; :func:`estimate_homography`); the closed form
    ``V b = 0`` for K (:func:`intrinsics_from_homographies`); the board pose of each view
    (:func:`extrinsics_from_homography`); (q1, q2) by linear least squares (:func:`radial_distortion_linear`);
    then Levenberg-Marquardt on the reprojection error over all parameters (K, q1, q2 and every view's
    Rodrigues vector and translation), with the analytic Jacobian.

    Args:
        object_points: per-view (N_i, 3) board points in the board plane z = 0 (or (N_i, 2)), board units.
        image_points: per-view (N_i, 2) measured pixels ((N_i, 1, 2) accepted), OpenCV pixel convention.
        image_size: (width, height) in pixels.
        fix_skew: keep the skew at 0 (seed eq 1, OpenCV's model); False estimates it as Zhang does.
        refine: do the nonlinear refinement; False returns the closed form with the linear distortion.

    Returns:
        CameraCalibration.

    Raises:
        CalibrationError: fewer than 3 views, mismatched or malformed arrays, NaN, collinear points, or
            degenerate views (board planes all parallel, e.g. fronto-parallel only).
    """
    size = _image_size(image_size)
    objs, imgs = _views(object_points, image_points)
    Hs = [estimate_homography(o, m, name=f"image_points[{i}]") for i, (o, m) in enumerate(zip(objs, imgs,
                                                                                               strict=True))]
    K0 = intrinsics_from_homographies(Hs, size, fix_skew=fix_skew)
    poses = []
    for H in Hs:
        R, t = extrinsics_from_homography(K0, H)
        poses.append(np.concatenate((cv2.Rodrigues(R)[0].ravel(), t)))
    poses = np.array(poses)
    dist0 = radial_distortion_linear(K0, objs, imgs, poses[:, :3], poses[:, 3:])
    intr0 = _intr_vector(K0, dist0, not fix_skew)
    if refine:
        intr, poses, res, nfev = _refine_camera(intr0, poses, objs, imgs, not fix_skew)
    else:
        intr, nfev = intr0, 0
        res = np.concatenate([
            project_board_points(_K_dist(intr, not fix_skew)[0], dist0, p[:3], p[3:], o) - m
            for p, o, m in zip(poses, objs, imgs, strict=True)]).ravel()
    K, dist = _K_dist(intr, not fix_skew)
    counts = np.cumsum([0] + [2 * len(o) for o in objs])
    per_view = np.array([_rms(res[counts[i]:counts[i + 1]]) for i in range(len(objs))])
    return CameraCalibration(K=K, dist=dist, image_size=size, rms_px=_rms(res), rvecs=poses[:, :3].copy(),
                             tvecs=poses[:, 3:].copy(), per_view_rms_px=per_view, K_closed_form=K0,
                             dist_linear=np.asarray(dist0, float), nfev=int(nfev))


def _undistorted_normalised(K: np.ndarray, dist, uv: np.ndarray) -> np.ndarray:
    y_d = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x_d = (uv[:, 0] - K[0, 2] - K[0, 1] * y_d) / K[0, 0]
    return undistort_normalized(np.column_stack((x_d, y_d)), float(dist[0]), float(dist[1]))


def estimate_board_pose(K, dist, p_KQ, uv) -> tuple[np.ndarray, np.ndarray]:
    """Board pose ``X_CK`` for known intrinsics: homography of the undistorted normalised points, then
    Levenberg-Marquardt on the reprojection error (our counterpart of ``cv2.solvePnP`` for a planar board).

    Args:
        K: 3x3 intrinsics (pixels).
        dist: (q1, q2).
        p_KQ: (N, 3) board points (z = 0) or (N, 2), board units.
        uv: (N, 2) pixels.

    Returns:
        (rvec (3,), tvec (3,)) of ``X_CK``.
    """
    x = _board_poses(K, dist, [_board_points(p_KQ, "p_KQ")], [_image_points(uv, "uv")])[0]
    return x[:3], x[3:]


def _board_poses(K, dist, objs, imgs) -> np.ndarray:
    """(n, 6) poses (rvec, t) of ``X_CK`` in n views, each as :func:`estimate_board_pose` finds it, from checked
    (N_i, 2) board points and pixels.

    The start is the DLT homography of the undistorted normalised points, not refined: the refinement of the pose by
    reprojection error that follows reaches the same optimum. The views' refinements run as one (the block-diagonal
    case of :func:`_lm_views`: no global parameters): 13 views in 8 ms, against 24 ms one by one.
    """
    K = np.asarray(K, float)
    ends = np.cumsum([len(m) for m in imgs])[:-1]
    poses = []
    for xy, xy_n in zip(objs, np.split(_undistorted_normalised(K, dist, np.concatenate(imgs)), ends), strict=True):
        R, t = extrinsics_from_homography(np.eye(3), estimate_homography(xy, xy_n, refine=False, name="uv"))
        poses.append(np.concatenate((cv2.Rodrigues(R)[0].ravel(), t)))
    intr = _intr_vector(K, dist, True)
    evaluate, row_view = _camera_problem(objs, imgs, True)

    def pose_problem(_, poses, jac: bool = False):  # the intrinsics held: no global parameters
        if not jac:
            return evaluate(intr, poses)
        r, _, J_pose = evaluate(intr, poses, jac=True)
        return r, np.zeros((len(r), 0)), J_pose

    return _lm_views(pose_problem, np.zeros(0), np.array(poses), row_view)[1]


# --------------------------------------------------------------------------
# Stereo
# --------------------------------------------------------------------------


@dc.dataclass(frozen=True)
class StereoCalibration:
    """Calibration of a stereo pair: both cameras' intrinsics and the pose of the right camera in the left.

    Attributes:
        K_left, K_right: 3x3 intrinsics (pixels).
        dist_left, dist_right: (q1, q2) of each camera.
        image_size: (width, height) in pixels (both cameras).
        X_LR: 4x4 pose of the right camera frame R in the left camera frame L (board units).
        rms_px: RMS reprojection error over both cameras' points (pixels), OpenCV's stereo RMS.
        rms_left_px, rms_right_px: the same per camera.
        X_LK: (n_views, 4, 4) board pose in the left camera per view.
        X_LR_closed_form: X_LR from the per-view board poses (seed eq 14-15), before the joint refinement.
        fix_intrinsics: whether the intrinsics were held fixed (OpenCV's CALIB_FIX_INTRINSIC).
    """

    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    image_size: tuple[int, int]
    X_LR: np.ndarray
    rms_px: float
    rms_left_px: float
    rms_right_px: float
    X_LK: np.ndarray | None = None
    X_LR_closed_form: np.ndarray | None = None
    fix_intrinsics: bool = True

    @property
    def X_RL(self) -> np.ndarray:
        """4x4 pose of the left camera in the right camera."""
        return invert_pose(self.X_LR)

    @property
    def R(self) -> np.ndarray:
        """OpenCV's stereo R: ``p_R = R p_L + T``, the rotation of ``X_RL``."""
        return self.X_RL[:3, :3]

    @property
    def T(self) -> np.ndarray:
        """OpenCV's stereo T (board units): the translation of ``X_RL``."""
        return self.X_RL[:3, 3]

    @property
    def baseline(self) -> float:
        """Distance between the optical centres, ``|T|`` (board units)."""
        return float(np.linalg.norm(self.X_LR[:3, 3]))

    @property
    def essential_matrix(self) -> np.ndarray:
        """``E = [T]x R`` (OpenCV's convention: ``x_R^T E x_L = 0`` for normalised points)."""
        t = self.T
        return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ self.R

    @property
    def fundamental_matrix(self) -> np.ndarray:
        """``F = K_R^-T E K_L^-1`` for undistorted pixels, scaled so that F[2, 2] = 1 when possible."""
        F = np.linalg.inv(self.K_right).T @ self.essential_matrix @ np.linalg.inv(self.K_left)
        return F / F[2, 2] if abs(F[2, 2]) > 1e-12 * np.abs(F).max() else F


def stereo_extrinsics_closed_form(X_LK, X_RK) -> np.ndarray:
    """X_LR from the board poses seen by both cameras (seed eq 12-15), averaged over views.

    Per view ``R_LR = R_LK R_RK^T`` (eq 14) and ``p_LR = -R_LR p_RK + p_LK`` (eq 15), i.e.
    ``X_LR = X_LK inv(X_RK)``; the rotations are averaged by their chordal mean and the translations by
    their mean.

    Args:
        X_LK: (n, 4, 4) board poses in the left camera.
        X_RK: (n, 4, 4) board poses in the right camera, same views.

    Returns:
        4x4 X_LR.
    """
    X_LK, X_RK = np.asarray(X_LK, float), np.asarray(X_RK, float)
    if X_LK.shape != X_RK.shape or X_LK.ndim != 3 or X_LK.shape[1:] != (4, 4) or len(X_LK) == 0:
        raise CalibrationError(f"X_LK, X_RK: must both be (n, 4, 4) with n >= 1, got {X_LK.shape}, {X_RK.shape}")
    X = np.array([a @ invert_pose(b) for a, b in zip(X_LK, X_RK, strict=True)])
    return pose_matrix(mean_rotation(X[:, :3, :3]), X[:, :3, 3].mean(axis=0))


def _stereo_problem(objs, imgs_l, imgs_r, intr_l0, intr_r0, fix_intrinsics: bool):
    """The stereo reprojection error (left image, then right), its Jacobian by blocks and each residual's view, for
    :func:`_lm_views`: global parameters ``xg = [(intr_L, intr_R unless fixed), rvec_RL, t_RL]``, per view
    ``(rvec_LK_i, t_LK_i)``.

    Returns:
        ``evaluate(xg, xv, jac=False)`` (as :func:`_camera_problem`'s), ``row_view`` (M,), and
        ``unpack(xg) -> (intr_L, intr_R, rvec_RL, t_RL)``.
    """
    ni = 0 if fix_intrinsics else 6
    view = np.repeat(np.arange(len(objs)), [len(o) for o in objs])
    P = np.column_stack((np.concatenate([o[:, :2] for o in objs]), np.zeros(len(view))))
    obs_l, obs_r = np.concatenate(imgs_l), np.concatenate(imgs_r)

    def unpack(xg):
        il, ir = (intr_l0, intr_r0) if fix_intrinsics else (xg[:6], xg[6:12])
        return il, ir, xg[2 * ni:2 * ni + 3], xg[2 * ni + 3:]

    def evaluate(xg, xv, jac: bool = False):
        il, ir, r_rl, t_rl = unpack(np.asarray(xg, float))
        R, dR = _rodrigues(xv[:, :3])
        R_rl, dR_rl = _rodrigues(r_rl)
        out = _stereo_rows(np.ascontiguousarray(il), np.ascontiguousarray(ir), not fix_intrinsics, R, dR,
                           np.ascontiguousarray(xv[:, 3:]), R_rl[0], dR_rl[0], np.ascontiguousarray(t_rl), P, view,
                           obs_l, obs_r, jac)
        return out if jac else out[0]

    return evaluate, np.tile(np.repeat(view, 2), 2), unpack


def _check_baseline(baseline: float, fx: float, distance: float) -> None:
    disparity = fx * baseline / distance
    if disparity < MIN_STEREO_DISPARITY_PX:
        raise CalibrationError(
            f"image_points_right: the baseline is {baseline:.2g} board units, a disparity of {disparity:.2g} px for "
            f"the board at its mean distance of {distance:.3g} (need >= {MIN_STEREO_DISPARITY_PX:g} px): the left "
            "and right cameras are in the same place; are left and right the same camera or the same images?")


def stereo_calibrate(object_points, image_points_left, image_points_right, image_size, *,
                     left: CameraCalibration | None = None, right: CameraCalibration | None = None,
                     fix_intrinsics: bool = True) -> StereoCalibration:
    """Stereo extrinsics (seed eq 12-15), then refined jointly by reprojection error in both cameras.

    Each camera is first calibrated alone (:func:`calibrate_camera`) unless given; every view's board pose
    in each camera (:func:`estimate_board_pose`) gives ``X_LR`` in closed form
    (:func:`stereo_extrinsics_closed_form`). Levenberg-Marquardt then minimises the reprojection error of all
    points in both images over ``X_RL`` and the board pose of each view in L (and, unless
    ``fix_intrinsics``, both cameras' K, q1, q2: OpenCV's stereoCalibrate without CALIB_FIX_INTRINSIC).

    Args:
        object_points: per-view (N_i, 3) board points (z = 0), board units; views seen by both cameras.
        image_points_left: per-view (N_i, 2) pixels in the left image.
        image_points_right: per-view (N_i, 2) pixels in the right image.
        image_size: (width, height) in pixels.
        left: the left camera's calibration (its K and dist are used); None calibrates it from these views.
        right: likewise for the right camera.
        fix_intrinsics: hold K and distortion fixed (OpenCV's CALIB_FIX_INTRINSIC); False refines them too.

    Returns:
        StereoCalibration.

    Raises:
        CalibrationError: as :func:`calibrate_camera`, for either camera; or a baseline too short for the board's
            distance (a disparity below MIN_STEREO_DISPARITY_PX), as when the left and right images are the same.
    """
    size = _image_size(image_size)
    objs, imgs_l = _views(object_points, image_points_left, img_name="image_points_left")
    _, imgs_r = _views(object_points, image_points_right, img_name="image_points_right")
    for name, cam in (("left", left), ("right", right)):
        if cam is not None and cam.K[0, 1] != 0.0:
            raise CalibrationError(f"{name}: stereo calibration uses zero-skew intrinsics (OpenCV's model)")
    left = left if left is not None else calibrate_camera(objs, imgs_l, size)
    right = right if right is not None else calibrate_camera(objs, imgs_r, size)
    poses_l, poses_r = _board_poses(left.K, left.dist, objs, imgs_l), _board_poses(right.K, right.dist, objs, imgs_r)
    X_LK0 = np.array([pose_matrix(p[:3], p[3:]) for p in poses_l])
    X_RK0 = np.array([pose_matrix(p[:3], p[3:]) for p in poses_r])
    X_LR0 = stereo_extrinsics_closed_form(X_LK0, X_RK0)
    X_RL0 = invert_pose(X_LR0)

    intr_l0 = _intr_vector(left.K, left.dist, False)
    intr_r0 = _intr_vector(right.K, right.dist, False)
    evaluate, row_view, unpack = _stereo_problem(objs, imgs_l, imgs_r, intr_l0, intr_r0, fix_intrinsics)
    xg0 = np.concatenate(([] if fix_intrinsics else np.concatenate((intr_l0, intr_r0)),
                          cv2.Rodrigues(X_RL0[:3, :3])[0].ravel(), X_RL0[:3, 3]))
    xg, poses, res, _ = _lm_views(evaluate, xg0, poses_l, row_view)
    il, ir, r_rl, t_rl = unpack(xg)
    K_l, d_l = _K_dist(il, False)
    K_r, d_r = _K_dist(ir, False)
    X_RL = pose_matrix(r_rl, t_rl)
    _check_baseline(float(np.linalg.norm(t_rl)), K_l[0, 0], float(np.mean(np.linalg.norm(poses[:, 3:], axis=1))))
    n_l = 2 * sum(len(o) for o in objs)
    return StereoCalibration(
        K_left=K_l, dist_left=d_l, K_right=K_r, dist_right=d_r, image_size=size, X_LR=invert_pose(X_RL),
        rms_px=_rms(res), rms_left_px=_rms(res[:n_l]), rms_right_px=_rms(res[n_l:]),
        X_LK=np.array([pose_matrix(p[:3], p[3:]) for p in poses]), X_LR_closed_form=X_LR0,
        fix_intrinsics=fix_intrinsics)


# --------------------------------------------------------------------------
# OpenCV FileStorage YAML
# --------------------------------------------------------------------------


def _write_storage(path, fields: dict) -> Path:
    """Writes a flat mapping of scalars, strings and arrays as an OpenCV FileStorage YAML file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    if not fs.isOpened():
        raise CalibrationError(f"path: cannot open {path} for writing")
    try:
        for key, value in fields.items():
            if isinstance(value, str):
                fs.write(key, value)
            elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
                fs.write(key, int(value))
            elif np.ndim(value) == 0:
                fs.write(key, float(value))
            else:
                arr = np.asarray(value, float)
                fs.write(key, arr.reshape(1, -1) if arr.ndim == 1 else arr)
    finally:
        fs.release()
    return path


def _read_storage(path) -> cv2.FileStorage:
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"path: no such file {path}")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise CalibrationError(f"path: {path} is not an OpenCV FileStorage file ({exc.err})") from None
    if not fs.isOpened():
        raise CalibrationError(f"path: {path} is not an OpenCV FileStorage file")
    return fs


def _node_matrix(fs: cv2.FileStorage, key: str, path, shape=None) -> np.ndarray:
    node = fs.getNode(key)
    mat = None if node.empty() else node.mat()
    if mat is None:
        raise CalibrationError(f"{key}: missing from {path}")
    mat = np.asarray(mat, float)
    if shape is not None:
        if mat.size != int(np.prod(shape)):
            raise CalibrationError(f"{key}: expected {shape} values in {path}, got shape {mat.shape}")
        mat = mat.reshape(shape)
    return mat


def _node_real(fs: cv2.FileStorage, key: str, path) -> float:
    node = fs.getNode(key)
    if node.empty():
        raise CalibrationError(f"{key}: missing from {path}")
    return float(node.real())


def _radial_from_opencv(d: np.ndarray, key: str, path) -> np.ndarray:
    d = np.asarray(d, float).ravel()
    if d.size < 2 or np.any(np.abs(d[2:]) > 0):
        raise CalibrationError(f"{key}: only the radial model [k1, k2, 0, 0, 0] is supported, got {d} in {path}")
    return d[:2].copy()


def save_calibration(path, result) -> Path:
    """Saves a calibration as OpenCV FileStorage YAML (readable by ``cv2.FileStorage`` and OpenCV's samples).

    Camera keys: ``calibration_type: camera``, ``image_width``, ``image_height``, ``camera_matrix`` (3x3),
    ``distortion_coefficients`` (1x5: k1 k2 p1 p2 k3 = q1 q2 0 0 0), ``rms``, ``rvecs``/``tvecs``
    (n x 3, board pose per view), ``per_view_rms``.
    Stereo keys: ``calibration_type: stereo``, ``image_width``, ``image_height``, ``camera_matrix_left``,
    ``distortion_coefficients_left``, ``camera_matrix_right``, ``distortion_coefficients_right``, ``R``, ``T``
    (OpenCV's: ``p_R = R p_L + T``), ``X_LR`` (4x4 pose of R in L), ``baseline``, ``rms``, ``rms_left``,
    ``rms_right``.
    Hand-eye results (:mod:`eyehand.vision.calibration.hand_eye`) save their ``X_...`` matrices.

    Args:
        path: file to write (``.yaml``/``.yml``); parent folders are created.
        result: CameraCalibration, StereoCalibration or hand_eye.HandEyeCalibration.

    Returns:
        The path written.
    """
    if isinstance(result, CameraCalibration):
        return _write_storage(path, {
            "calibration_type": "camera",
            "image_width": int(result.image_size[0]), "image_height": int(result.image_size[1]),
            "camera_matrix": result.K, "distortion_coefficients": result.dist_opencv, "rms": result.rms_px,
            "rvecs": np.asarray(result.rvecs).reshape(-1, 3), "tvecs": np.asarray(result.tvecs).reshape(-1, 3),
            "per_view_rms": np.asarray(result.per_view_rms_px).reshape(1, -1),
        })
    if isinstance(result, StereoCalibration):
        zeros = np.zeros(3)
        return _write_storage(path, {
            "calibration_type": "stereo",
            "image_width": int(result.image_size[0]), "image_height": int(result.image_size[1]),
            "camera_matrix_left": result.K_left, "distortion_coefficients_left": np.r_[result.dist_left, zeros],
            "camera_matrix_right": result.K_right, "distortion_coefficients_right": np.r_[result.dist_right, zeros],
            "R": result.R, "T": result.T.reshape(3, 1), "X_LR": result.X_LR, "baseline": result.baseline,
            "rms": result.rms_px, "rms_left": result.rms_left_px, "rms_right": result.rms_right_px,
            "fix_intrinsics": int(result.fix_intrinsics),
        })
    from eyehand.vision.calibration.hand_eye import HandEyeCalibration, hand_eye_storage_fields

    if isinstance(result, HandEyeCalibration):
        return _write_storage(path, hand_eye_storage_fields(result))
    raise CalibrationError(f"result: cannot save a {type(result).__name__}")


def load_calibration(path):
    """Loads a file written by :func:`save_calibration` (or any FileStorage file with ``image_width``,
    ``image_height``, ``camera_matrix`` and radial ``distortion_coefficients``, such as the output of OpenCV's
    calibration sample; a missing ``rms`` loads as NaN).

    Returns:
        CameraCalibration, StereoCalibration or hand_eye.HandEyeCalibration, by ``calibration_type``
        (a file without it is read as a camera).

    Raises:
        CalibrationError: missing file or keys, or a distortion model other than radial k1, k2.
    """
    fs = _read_storage(path)
    try:
        node = fs.getNode("calibration_type")
        kind = "camera" if node.empty() else node.string()
        if kind == "hand_eye":
            from eyehand.vision.calibration.hand_eye import hand_eye_from_storage

            return hand_eye_from_storage(fs, path)
        size = (int(_node_real(fs, "image_width", path)), int(_node_real(fs, "image_height", path)))
        if kind == "camera":
            K = _node_matrix(fs, "camera_matrix", path, (3, 3))
            dist = _radial_from_opencv(_node_matrix(fs, "distortion_coefficients", path), "distortion_coefficients",
                                       path)
            views = {}
            for key in ("rvecs", "tvecs", "per_view_rms"):
                n = fs.getNode(key)
                views[key] = np.zeros((0, 3)) if n.empty() else np.asarray(n.mat(), float)
            rms = next((fs.getNode(k).real() for k in ("rms", "avg_reprojection_error") if not fs.getNode(k).empty()),
                       float("nan"))  # OpenCV's calibration sample writes avg_reprojection_error
            return CameraCalibration(K=K, dist=dist, image_size=size, rms_px=float(rms),
                                     rvecs=views["rvecs"].reshape(-1, 3), tvecs=views["tvecs"].reshape(-1, 3),
                                     per_view_rms_px=views["per_view_rms"].ravel())
        if kind == "stereo":
            return StereoCalibration(
                K_left=_node_matrix(fs, "camera_matrix_left", path, (3, 3)),
                dist_left=_radial_from_opencv(_node_matrix(fs, "distortion_coefficients_left", path),
                                              "distortion_coefficients_left", path),
                K_right=_node_matrix(fs, "camera_matrix_right", path, (3, 3)),
                dist_right=_radial_from_opencv(_node_matrix(fs, "distortion_coefficients_right", path),
                                               "distortion_coefficients_right", path),
                image_size=size, X_LR=_node_matrix(fs, "X_LR", path, (4, 4)), rms_px=_node_real(fs, "rms", path),
                rms_left_px=_node_real(fs, "rms_left", path), rms_right_px=_node_real(fs, "rms_right", path),
                fix_intrinsics=bool(_node_real(fs, "fix_intrinsics", path)))
        raise CalibrationError(f"calibration_type: unknown value {kind!r} in {path}")
    finally:
        fs.release()
