"""Stereo reconstruction and the look-then-move pose of a rectangular part (seed 000, steps 1-6).

Pure numpy, with the per-point loops of triangulation and Gauss-Newton compiled by Numba; no Drake. Frames
(Drake monogram notation): L and R are the left and right camera optical frames (+z forward, +x right, +y
down), ``X_LR`` the pose of R in L, so ``p_LQ = X_LR p_RQ``; S is the part's frame at the centre of its top
face, +x along its long side, +z out of the top face (the shell S or the phone P of :mod:`eyehand.vision.parts`).
Lengths in metres, angles in radians, pixels in OpenCV's convention (the centre of the top-left pixel is
(0, 0)).

The part's pose follows seed 000's look-then-move procedure:

1. triangulate the four top-face corners from their left and right pixels;
2. in each image, intersect the two diagonals of the corner quadrilateral (a projective invariant, so the
   intersection is the image of the top face's centre) and triangulate the two intersections: ``r0 = p_LSo``;
3. ``x*`` runs from r0 to the midpoint of the shorter edge at the part's +x end, ``y*`` from r0 to the
   midpoint of the longer edge at its +y side;
4. ``z* = x* cross y*``, the normal of the top face;
5. the rotation ``R_LS = [x* y* z*]``, orthonormalised, and the position ``p_LSo = r0`` give ``X_LS_hat``;
6. its X-Y-Z fixed angles (alpha, beta, gamma).

Lens distortion (q1, q2) is removed from the pixels before anything else: diagonals are straight lines only in
the undistorted image.

The seed method infers the part's tilt from depth differences, i.e. from disparities alone: with an 80 mm
baseline at 0.38 m (the eye-in-hand scenes) 0.1 px of disparity error is 0.3 mm of depth, and over the
shell's 35 mm half width already 0.5 deg. :func:`refine_stereo_pose` (used by :func:`stereo_part_pose` and the
StereoPoseEstimator by default) starts from it and minimises the reprojection error of the part's known
corners in both images, which also uses each image's perspective of the known rectangle: 4 to 5 times more
accurate for the same corners (tests/vision/test_stereo.py).

Calibration objects: any object with attributes ``K_left``, ``dist_left``, ``K_right``, ``dist_right`` and
``X_LR`` (4x4) works, e.g. :class:`StereoRig` here or ``eyehand.vision.calibration.camera.StereoCalibration``.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numba
import numpy as np

from eyehand.vision.camera_model import _newton_undistort, pixels_to_normalized, pixels_to_normalized_newton
from eyehand.vision.pose.planar import residuals_and_jacobian
from eyehand.vision.se3 import exp_so3, exp_so3_compiled, project_to_so3

__all__ = [
    "StereoError",
    "StereoRig",
    "StereoPose",
    "triangulate",
    "triangulate_normalized",
    "diagonal_intersection",
    "stereo_rectangle_pose",
    "refine_stereo_pose",
    "stereo_part_pose",
    "orthonormalize",
    "fixed_angles_xyz",
    "rotation_from_fixed_angles_xyz",
]

# The baseline counts as zero below this length (m): triangulation is then undefined.
_MIN_BASELINE_M = 1e-9
# Rays count as parallel when the homogeneous coordinate of the DLT solution is below this fraction of its
# length (the point is then at more than ~1e9 baselines).
_PARALLEL_RATIO = 1e-9
# Points count as coincident closer than this fraction of the corner quadrilateral's size (normalised units).
_COINCIDENT_RATIO = 1e-9
# Rotation matrix tolerance (max |R^T R - I|) of the inputs that must be rotations.
_ROTATION_ATOL = 1e-6
# Gauss-Newton stops after a step below this (rad and m): from the seed pose the steps shrink about 100 times
# each (e.g. 2e-3, 5e-6, 4e-8), so the pose is then within about 1e-8 of the optimum (1e-6 px), three or four
# steps in all.
_GN_STEP_TOL = 1e-6


class StereoError(ValueError):
    """Stereo input that cannot be reconstructed (malformed, zero baseline, parallel rays, points behind a
    camera, a degenerate quadrilateral); the message names the argument."""


@dc.dataclass(frozen=True)
class StereoRig:
    """The calibration the stereo functions need: both cameras' intrinsics and X_LR.

    Attributes:
        K_left, K_right: 3x3 intrinsic matrices (pixels).
        dist_left, dist_right: radial distortion (q1, q2) of each camera (dimensionless).
        X_LR: 4x4 pose of the right camera frame R in the left camera frame L (m).
    """

    K_left: np.ndarray
    dist_left: tuple[float, float]
    K_right: np.ndarray
    dist_right: tuple[float, float]
    X_LR: np.ndarray

    def __post_init__(self):
        # Read-only copies of the arrays, so that the checks of a rig, done on its first use, hold for good (a
        # rig that fails them is checked, and refused, on every use).
        for name in ("K_left", "K_right", "X_LR"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value = value.copy()
                value.setflags(write=False)
                object.__setattr__(self, name, value)

    @property
    def baseline(self) -> float:
        """Distance between the two optical centres (m)."""
        return float(np.linalg.norm(np.asarray(self.X_LR, float)[:3, 3]))


@dc.dataclass(frozen=True)
class StereoPose:
    """A part pose from :func:`stereo_rectangle_pose`.

    Attributes:
        X_LS: 4x4 pose of the part frame S in the left camera frame L (m).
        fixed_angles: (alpha, beta, gamma), the X-Y-Z fixed angles of R_LS (rad): see
            :func:`fixed_angles_xyz`.
        p_LQ: (4, 3) triangulated corners in L, in the input order (m).
        p_LSo: (3,) triangulated centre r0 of the top face (m); equals ``X_LS[:3, 3]``.
        x_star, y_star, z_star: the unnormalised axes of steps 3-4, expressed in L (m, m, m^2).
        refined: whether X_LS was refined by :func:`refine_stereo_pose` (then ``p_LQ``, ``p_LSo`` and the
            starred axes are still those of the seed method, the starting point).
        rms_px: RMS reprojection error of the part's corners in both images for X_LS (undistorted pixels);
            NaN when the model was not given.
    """

    X_LS: np.ndarray
    fixed_angles: tuple[float, float, float]
    p_LQ: np.ndarray
    p_LSo: np.ndarray
    x_star: np.ndarray
    y_star: np.ndarray
    z_star: np.ndarray
    refined: bool = False
    rms_px: float = float("nan")


# --------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------


def _array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StereoError(f"{name}: must be a numeric array ({exc})") from None
    return arr


def _pixels(value, name: str, n: int | None = None) -> np.ndarray:
    arr = _array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(N, 2)"
        raise StereoError(f"{name}: must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise StereoError(f"{name}: contains non-finite values (NaN or inf)")
    return arr


def _rotation_checked(R, name: str) -> None:
    """Raises unless the 3x3 ``R`` (array or nested lists) is a rotation (to _ROTATION_ATOL), on plain floats."""
    (a, b, c), (d, e, f), (g, h, i) = (row[:3] for row in (R.tolist() if isinstance(R, np.ndarray) else R))
    # R^T R - I, entry by entry (it is symmetric).
    err = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0), abs(c * c + f * f + i * i - 1.0),
              abs(a * b + d * e + g * h), abs(a * c + d * f + g * i), abs(b * c + e * f + h * i))
    if not err <= _ROTATION_ATOL or a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0:
        raise StereoError(f"{name}: the 3x3 block must be a rotation (max |R^T R - I| = {err:.3g})")


def _distortion(d) -> tuple[float, float]:
    """(q1, q2) as plain floats: the first two entries of ``d``."""
    if type(d) is tuple and len(d) == 2:
        return float(d[0]), float(d[1])
    q = np.asarray(d, float).ravel()[:2].tolist()
    return tuple(q)


def _calibration(calibration):
    """(K_L, dist_L, K_R, dist_R, X_LR) from a calibration object, checked (see :func:`_kept`)."""
    return _kept(calibration, "_checked", lambda: _checked_calibration(calibration))


def _kernel_constants(calibration, K_L, d_L, K_R, d_R, X_LR):
    """What :func:`_part_pose_kernel` takes of a checked calibration: (fx, fy, cx, cy, q1, q2) of each camera,
    R_RL and p_RL (see :func:`_kept`)."""

    def constants():
        (fx_L, _, cx_L), (_, fy_L, cy_L), _ = K_L.tolist()
        (fx_R, _, cx_R), (_, fy_R, cy_R), _ = K_R.tolist()
        R_RL = np.ascontiguousarray(X_LR[:3, :3].T)
        return (fx_L, fy_L, cx_L, cy_L) + d_L, (fx_R, fy_R, cx_R, cy_R) + d_R, R_RL, -(R_RL @ X_LR[:3, 3])

    return _kept(calibration, "_kernel", constants)


def _kept(calibration, key: str, compute):
    """``compute()``, kept under ``key`` in a :class:`StereoRig` of arrays and tuples (its arrays are read-only,
    so what is derived from them holds; what raises is not kept, and raises again on every use); computed every
    time for any other calibration object."""
    if type(calibration) is not StereoRig:
        return compute()
    value = calibration.__dict__.get(key)
    if value is None:
        value = compute()
        if all(isinstance(getattr(calibration, name), np.ndarray) for name in ("K_left", "K_right", "X_LR")) and \
                all(type(getattr(calibration, name)) is tuple for name in ("dist_left", "dist_right")):
            object.__setattr__(calibration, key, value)
    return value


def _checked_calibration(calibration):
    try:
        K_L, K_R = calibration.K_left, calibration.K_right
        d_L, d_R = calibration.dist_left, calibration.dist_right
        X_LR = calibration.X_LR
    except AttributeError as exc:
        raise StereoError(
            f"calibration: needs K_left, dist_left, K_right, dist_right and X_LR ({exc})") from None
    X_LR = _array(X_LR, "calibration.X_LR")
    if X_LR.shape != (4, 4) or not np.isfinite(X_LR).all():
        raise StereoError(f"calibration.X_LR: must be a finite 4x4 transform, got shape {X_LR.shape}")
    rows = X_LR.tolist()
    _rotation_checked(rows[:3], "calibration.X_LR")
    baseline = math.sqrt(rows[0][3] ** 2 + rows[1][3] ** 2 + rows[2][3] ** 2)
    if baseline < _MIN_BASELINE_M:
        raise StereoError(
            f"calibration.X_LR: zero baseline ({baseline:.3g} m between the optical centres); "
            "a single viewpoint cannot triangulate")
    return (_intrinsics(K_L, "calibration.K_left"), _distortion(d_L), _intrinsics(K_R, "calibration.K_right"),
            _distortion(d_R), X_LR)


def _intrinsics(K, name: str) -> np.ndarray:
    K = _array(K, name)
    ok = K.shape == (3, 3) and bool(np.isfinite(K).all())
    if ok:
        (fx, s, _), (z, fy, _), last = K.tolist()
        ok = fx > 0 and fy > 0 and s == 0 and z == 0 and last == [0.0, 0.0, 1.0]
    if not ok:
        raise StereoError(f"{name}: must be a finite [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    return K


def _normalized(uv: np.ndarray, K, dist, name: str) -> np.ndarray:
    """Undistorted normalised coordinates of pixels: Newton's method on the radius (converged to 1e-15 within
    a few steps for the usual lenses), else the camera model's safeguarded solver (which also reports pixels
    where the distortion is not invertible)."""
    (fx, _, cx), (_, fy, cy), _ = K.tolist()
    x, y, converged = pixels_to_normalized_newton(uv[:, 0].copy(), uv[:, 1].copy(), fx, fy, cx, cy, *dist)
    if converged:
        return np.column_stack((x, y))
    try:
        return pixels_to_normalized(uv, K, dist)
    except ValueError as exc:
        raise StereoError(f"{name}: {exc}") from None


# --------------------------------------------------------------------------
# Triangulation
# --------------------------------------------------------------------------


def triangulate_normalized(xy_L, xy_R, X_LR) -> np.ndarray:
    """Triangulates points from undistorted normalised coordinates by the linear (DLT) method.

    Each point gives four equations ``x P3 - P1 = 0, y P3 - P2 = 0`` (one pair per camera) in its
    homogeneous position, with ``P_L = [I | 0]`` and ``P_R = [R_RL | p_RL]`` (the rows of ``X_RL``); the
    solution is the right singular vector of the smallest singular value. Without noise it is exact.
    Equivalent to ``cv2.triangulatePoints(P_L, P_R, xy_L.T, xy_R.T)``.

    Args:
        xy_L: (N, 2) undistorted normalised coordinates (X/Z, Y/Z) in the left camera (dimensionless).
        xy_R: (N, 2) the same points in the right camera.
        X_LR: 4x4 pose of R in L (m).

    Returns:
        p_LQ: (N, 3) positions of the points in L (m).

    Raises:
        StereoError: on bad shapes, a zero baseline, parallel rays (a point at infinity), or a point that lies
            behind (Z <= 0) either camera.
    """
    xy_L = _pixels(xy_L, "xy_L")
    xy_R = _pixels(xy_R, "xy_R", xy_L.shape[0])
    X_LR = _array(X_LR, "X_LR")
    if X_LR.shape != (4, 4) or not np.isfinite(X_LR).all():
        raise StereoError(f"X_LR: must be a finite 4x4 transform, got shape {X_LR.shape}")
    _rotation_checked(X_LR[:3, :3], "X_LR")
    if np.linalg.norm(X_LR[:3, 3]) < _MIN_BASELINE_M:
        raise StereoError("X_LR: zero baseline between the optical centres; a single viewpoint cannot triangulate")
    return _dlt(xy_L, xy_R, X_LR)


def _dlt(xy_L: np.ndarray, xy_R: np.ndarray, X_LR: np.ndarray) -> np.ndarray:
    """The DLT of :func:`triangulate_normalized` on checked input."""
    R_RL = np.ascontiguousarray(X_LR[:3, :3].T)
    return _checked_points(*_dlt_points(np.ascontiguousarray(xy_L), np.ascontiguousarray(xy_R), R_RL,
                                        -(R_RL @ X_LR[:3, 3])))


def _checked_points(p_LQ: np.ndarray, far: np.ndarray, z_R: np.ndarray) -> np.ndarray:
    """The points of :func:`_dlt_points`, or the error for the first whose rays are parallel or that lies behind
    a camera."""
    if far.any():
        raise StereoError(
            f"xy_L, xy_R: the two rays of point {int(np.flatnonzero(far)[0])} are parallel (point at infinity)")
    behind = (p_LQ[:, 2] <= 0) | (z_R <= 0)
    if behind.any():
        i = int(np.flatnonzero(behind)[0])
        raise StereoError(
            f"xy_L, xy_R: point {i} triangulates behind a camera (Z_L = {p_LQ[i, 2]:.4g} m, "
            f"Z_R = {z_R[i]:.4g} m): the left and right pixels do not see the same point")
    return p_LQ


@numba.njit(cache=True)
def _dlt_points(xy_L, xy_R, R_RL, p_RL):
    """The DLT, point by point: the positions in L, whether the rays are parallel, and the depths in R.

    The projection matrices are P_L = [I | 0] and P_R = [R_RL | p_RL]. The rows of each point's 4x4 system are
    scaled to unit length, which makes the smallest singular vector well defined whatever the units; it is the
    eigenvector of A^T A of the smallest eigenvalue (a symmetric 4x4 eigenproblem, cheaper than the SVD; the gap
    to the next eigenvalue, about (baseline / depth)^2, keeps it as accurate), found by :func:`_jacobi_min_vector`.
    """
    n = len(xy_L)
    P_R = np.empty((3, 4))
    P_R[:, :3], P_R[:, 3] = R_RL, p_RL
    p_LQ, far, z_R = np.empty((n, 3)), np.zeros(n, np.bool_), np.empty(n)
    A, AtA = np.empty((4, 4)), np.empty((4, 4))
    for i in range(n):
        A[0] = -1.0, 0.0, xy_L[i, 0], 0.0  # x P_L[2] - P_L[0]
        A[1] = 0.0, -1.0, xy_L[i, 1], 0.0
        A[2] = xy_R[i, 0] * P_R[2] - P_R[0]
        A[3] = xy_R[i, 1] * P_R[2] - P_R[1]
        for k in range(4):
            A[k] /= math.sqrt(A[k, 0] ** 2 + A[k, 1] ** 2 + A[k, 2] ** 2 + A[k, 3] ** 2)
        for r in range(4):
            for c in range(4):
                AtA[r, c] = A[0, r] * A[0, c] + A[1, r] * A[1, c] + A[2, r] * A[2, c] + A[3, r] * A[3, c]
        h = _jacobi_min_vector(AtA)
        w = h[3]
        far[i] = abs(w) <= _PARALLEL_RATIO * math.sqrt(max(1.0 - w * w, 0.0))  # |h| = 1
        p_LQ[i] = h[:3] / w if w != 0.0 else np.zeros(3)
        z_R[i] = p_LQ[i, 0] * R_RL[2, 0] + p_LQ[i, 1] * R_RL[2, 1] + p_LQ[i, 2] * R_RL[2, 2] + p_RL[2]
    return p_LQ, far, z_R


@numba.njit(cache=True)
def _jacobi_min_vector(S):
    """The unit eigenvector of the smallest eigenvalue of a symmetric matrix (overwritten), by cyclic Jacobi
    rotations (Golub and Van Loan, Matrix Computations, 8.5): each rotation zeroes one off-diagonal entry, and
    the sweeps stop once the off-diagonal part is below rounding against the whole. It replaces LAPACK's eigh,
    whose call right after a capture (its code out of the caches) cost the stereo pose 2-3 times its warm time;
    the eigenvectors agree to rounding (tests/vision/test_stereo.py compares the triangulation with OpenCV's)."""
    n = S.shape[0]
    V = np.eye(n)
    for _ in range(30):
        off, total = 0.0, 0.0
        for p in range(n):
            total += S[p, p] * S[p, p]
            for q in range(p + 1, n):
                off += 2.0 * S[p, q] * S[p, q]
        if off <= 1e-32 * (total + off):
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = S[p, q]
                if apq == 0.0:
                    continue
                theta = (S[q, q] - S[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # S <- S J (columns p, q)
                    skp, skq = S[k, p], S[k, q]
                    S[k, p], S[k, q] = c * skp - s * skq, s * skp + c * skq
                for k in range(n):  # S <- J^T S (rows p, q)
                    spk, sqk = S[p, k], S[q, k]
                    S[p, k], S[q, k] = c * spk - s * sqk, s * spk + c * sqk
                S[p, q] = S[q, p] = 0.0
                for k in range(n):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p], V[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    best = 0
    for p in range(1, n):
        if S[p, p] < S[best, best]:
            best = p
    return V[:, best].copy()


def triangulate(uv_L, uv_R, calibration) -> np.ndarray:
    """Triangulates points seen in both (distorted) images: distortion removed, then :func:`triangulate_normalized`.

    Args:
        uv_L: (N, 2) pixels in the left image.
        uv_R: (N, 2) pixels of the same points in the right image.
        calibration: a stereo calibration (see the module docstring).

    Returns:
        p_LQ: (N, 3) positions in the left camera frame L (m).

    Raises:
        StereoError: see :func:`triangulate_normalized`; also for pixels where the distortion is not invertible.
    """
    K_L, d_L, K_R, d_R, X_LR = _calibration(calibration)
    uv_L = _pixels(uv_L, "uv_L")
    uv_R = _pixels(uv_R, "uv_R", uv_L.shape[0])
    xy_L = _normalized(uv_L, K_L, d_L, "uv_L")
    xy_R = _normalized(uv_R, K_R, d_R, "uv_R")
    try:
        return triangulate_normalized(xy_L, xy_R, X_LR)
    except StereoError as exc:
        raise StereoError(str(exc).replace("xy_L, xy_R", "uv_L, uv_R")) from None


# --------------------------------------------------------------------------
# The look-then-move pose
# --------------------------------------------------------------------------


def diagonal_intersection(xy, name: str = "xy") -> np.ndarray:
    """The intersection of the diagonals 0-2 and 1-3 of a convex quadrilateral (4 x 2 points, any units).

    Raises:
        StereoError: naming ``name`` if corners coincide, the diagonals are parallel, or they do not cross
            inside the quadrilateral (the corners are not in cyclic order or the quadrilateral is not convex).
    """
    q = _pixels(xy, name, 4)
    size = float(np.ptp(q, axis=0).max())
    gaps = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)[np.triu_indices(4, 1)]
    if size == 0.0 or gaps.min() <= _COINCIDENT_RATIO * size:
        raise StereoError(f"{name}: two corners coincide")
    d1, d2 = q[2] - q[0], q[3] - q[1]
    A = np.column_stack((d1, -d2))
    det = float(np.linalg.det(A))
    if abs(det) <= 1e-12 * size * size:
        raise StereoError(f"{name}: the diagonals 0-2 and 1-3 are parallel (collinear corners)")
    s, t = np.linalg.solve(A, q[1] - q[0])
    if not (0.0 < s < 1.0 and 0.0 < t < 1.0):
        raise StereoError(
            f"{name}: the diagonals 0-2 and 1-3 do not cross inside the quadrilateral (corners out of cyclic "
            "order, or the quadrilateral is not convex)")
    return q[0] + s * d1


def orthonormalize(M) -> np.ndarray:
    """The rotation matrix nearest to M in the Frobenius norm (polar factor by SVD, determinant +1; the planar
    pose's own)."""
    return project_to_so3(np.asarray(M, float))


def fixed_angles_xyz(R) -> tuple[float, float, float]:
    """The X-Y-Z fixed angles (alpha, beta, gamma) of a rotation matrix (rad).

    ``R = Rz(gamma) Ry(beta) Rx(alpha)``: rotate by alpha about the fixed X axis, then by beta about the fixed
    Y axis, then by gamma about the fixed Z axis (Drake's RollPitchYaw(alpha, beta, gamma)). Craig's textbook,
    which seed 000 follows, writes the same set as R_XYZ(gamma, beta, alpha) with gamma about X; here the
    names follow the order in which seed 000 lists them, ``u = [x y z alpha beta gamma]``.
    beta is in [-pi/2, pi/2]; at beta = +-pi/2 (gimbal lock) alpha is set to 0.
    """
    R = np.asarray(R, float)
    cb = math.hypot(R[0, 0], R[1, 0])
    beta = math.atan2(-R[2, 0], cb)
    if cb > 1e-12:
        alpha = math.atan2(R[2, 1], R[2, 2])
        gamma = math.atan2(R[1, 0], R[0, 0])
    else:  # beta = +-pi/2: only alpha - gamma (or alpha + gamma) is defined.
        alpha = 0.0
        gamma = math.atan2(-R[0, 1], R[1, 1])
    return alpha, beta, gamma


def rotation_from_fixed_angles_xyz(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """``Rz(gamma) Ry(beta) Rx(alpha)``, the inverse of :func:`fixed_angles_xyz` (angles in rad)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    return np.array([
        [cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa],
        [sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa],
        [-sb, cb * sa, cb * ca],
    ])


def stereo_rectangle_pose(uv_L, uv_R, calibration) -> StereoPose:
    """The pose X_LS_hat of a rectangular part from its four top-face corners in both images (seed 000 1-6).

    The corners come in the order of :func:`eyehand.vision.parts.outline_corners`: (+x, +y), (-x, +y),
    (-x, -y), (+x, -y) in the part frame S, +x along the long side. So the shorter edge at +x joins corners 0
    and 3 and the longer edge at +y joins corners 0 and 1 (see the module docstring for the steps).
    Orthonormalisation takes the rotation nearest to ``[x*/|x*|, y*/|y*|, z*/|z*|]``, which treats x* and y*
    alike (Gram-Schmidt would trust x* more).

    Args:
        uv_L: (4, 2) corner pixels in the left image, in that order.
        uv_R: (4, 2) the same corners in the right image.
        calibration: a stereo calibration (see the module docstring).

    Returns:
        The :class:`StereoPose`.

    Raises:
        StereoError: malformed input, zero baseline, a degenerate quadrilateral in either image (coincident or
            collinear corners, corners out of order), corners behind a camera, or a degenerate 3-D rectangle.
    """
    K_L, d_L, K_R, d_R, X_LR = _calibration(calibration)
    uv_L = _pixels(uv_L, "uv_L", 4)
    uv_R = _pixels(uv_R, "uv_R", 4)
    return _seed_pose(_normalized(uv_L, K_L, d_L, "uv_L"), _normalized(uv_R, K_R, d_R, "uv_R"), X_LR)


def _diagonals(q: np.ndarray, name: str) -> np.ndarray:
    """:func:`diagonal_intersection` of checked (4, 2) corners; anything close to degenerate goes to the checked
    function (which raises)."""
    c, ok = _diagonal_kernel(np.ascontiguousarray(q))
    return c if ok else diagonal_intersection(q, name)


@numba.njit(cache=True)
def _diagonal_kernel(q):
    """The intersection of the diagonals 0-2 and 1-3 of (4, 2) corners, and False when the corners are close to
    degenerate (nearly coincident, parallel diagonals, or an intersection near a corner or outside)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = q[0], q[1], q[2], q[3]
    ax, ay, bx, by = x2 - x0, y2 - y0, x3 - x1, y3 - y1
    det = by * ax - bx * ay
    size = max(max(x0, x1, x2, x3) - min(x0, x1, x2, x3), max(y0, y1, y2, y3) - min(y0, y1, y2, y3))
    if size > 0.0 and abs(det) > 1e-6 * size * size:
        cx, cy = x1 - x0, y1 - y0
        s, t = (by * cx - bx * cy) / det, (ay * cx - ax * cy) / det
        gap = min(math.hypot(x0 - x1, y0 - y1), math.hypot(x1 - x2, y1 - y2), math.hypot(x2 - x3, y2 - y3),
                  math.hypot(x3 - x0, y3 - y0), math.hypot(ax, ay), math.hypot(bx, by))
        if 1e-6 < s < 1.0 - 1e-6 and 1e-6 < t < 1.0 - 1e-6 and gap > 1e-6 * size:
            return np.array([x0 + s * ax, y0 + s * ay]), True
    return np.zeros(2), False


@numba.njit(cache=True)
def _seed_frame(p_LQ, r0):
    """Steps 3-5 from the triangulated corners and centre: X_LS, the axes x*, y*, z*, and False when x* and y*
    are parallel (no rectangle)."""
    X_LS = np.eye(4)
    x_star = 0.5 * (p_LQ[0] + p_LQ[3]) - r0  # step 3: to the midpoint of the shorter edge (+x end)
    y_star = 0.5 * (p_LQ[0] + p_LQ[1]) - r0  # ... and of the longer edge (+y side)
    z_star = np.cross(x_star, y_star)  # step 4
    nx, ny, nz = np.linalg.norm(x_star), np.linalg.norm(y_star), np.linalg.norm(z_star)
    if min(nx, ny) == 0.0 or nz <= 1e-9 * nx * ny:
        return X_LS, x_star, y_star, z_star, False
    # Step 5: the nearest rotation to M = [x*/|x*|, y*/|y*|, z*/|z*|], U V^T of its SVD. Here z* is normal to
    # x* and y*, so that rotation keeps z*'s direction and turns the unit x* and y* in their plane by the same
    # angle, to either side of their bisector u: x = (u + v) / sqrt(2), y = (u - v) / sqrt(2), with u and v the
    # unit sum and difference of the unit x* and y* (orthogonal as the two have the same length). x is then
    # made normal to z to rounding, and y = z x x.
    x_hat, y_hat, z = x_star / nx, y_star / ny, z_star / nz
    u, v = x_hat + y_hat, x_hat - y_hat
    x = u / np.linalg.norm(u) + v / np.linalg.norm(v)
    x -= (x[0] * z[0] + x[1] * z[1] + x[2] * z[2]) * z
    x /= np.linalg.norm(x)
    X_LS[:3, 0], X_LS[:3, 1], X_LS[:3, 2] = x, np.cross(z, x), z
    X_LS[:3, 3] = r0
    return X_LS, x_star, y_star, z_star, True


def _seed_pose(xy_L: np.ndarray, xy_R: np.ndarray, X_LR: np.ndarray) -> StereoPose:
    """Seed 000 steps 1-6 on undistorted normalised corners."""
    c_L = _diagonals(xy_L, "uv_L")  # step 2, in each image
    c_R = _diagonals(xy_R, "uv_R")
    R_RL = np.ascontiguousarray(X_LR[:3, :3].T)
    p, far, z_R, X_LS, x_star, y_star, z_star, ok = _seed_kernel(xy_L, c_L, xy_R, c_R, R_RL, -(R_RL @ X_LR[:3, 3]))
    try:
        _checked_points(p, far, z_R)  # steps 1 and 2
    except StereoError as exc:
        raise StereoError(str(exc).replace("xy_L, xy_R", "uv_L, uv_R")) from None
    if not ok:
        raise StereoError("uv_L, uv_R: the triangulated corners do not span a rectangle (x* and y* are parallel)")
    return StereoPose(X_LS, fixed_angles_xyz(X_LS[:3, :3]), p[:4], p[4], x_star, y_star, z_star)


@numba.njit(cache=True)
def _seed_kernel(xy_L, c_L, xy_R, c_R, R_RL, p_RL):
    """Steps 1-5 from the corners and diagonal intersections in both images: the DLT of the four corners and
    the centre (see :func:`_dlt_points`), then :func:`_seed_frame` (meaningful when the points pass
    :func:`_checked_points`)."""
    p, far, z_R = _dlt_points(np.vstack((xy_L, c_L.reshape(1, 2))), np.vstack((xy_R, c_R.reshape(1, 2))), R_RL, p_RL)
    X_LS, x_star, y_star, z_star, ok = _seed_frame(p[:4], p[4])
    return p, far, z_R, X_LS, x_star, y_star, z_star, ok


def _stereo_residuals(R, t, p_SQ, xy_L, xy_R, f_L, f_R, X_RL):
    """Residuals in both images and their Jacobian with respect to the perturbation of X_LS (see
    planar_pose.residuals_and_jacobian): in R the same perturbation reads exp([R_RL dw]x), R_RL dv."""
    r_L, J_L = residuals_and_jacobian(R, t, p_SQ, xy_L, *f_L)
    R_RL = X_RL[:3, :3]
    r_R, J_R = residuals_and_jacobian(R_RL @ R, R_RL @ t + X_RL[:3, 3], p_SQ, xy_R, *f_R)
    J_R = np.hstack((J_R[:, :3] @ R_RL, J_R[:, 3:] @ R_RL))
    return np.concatenate((r_L, r_R)), np.vstack((J_L, J_R))


@numba.njit(cache=True)
def _mv(A, x):
    """A x for a 3x3 A and a 3-vector x (written out: no BLAS call for so little)."""
    return np.array([A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2], A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
                     A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2]])


@numba.njit(cache=True)
def _mm(A, B):
    """A B for 3x3 matrices (written out, as :func:`_mv`)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@numba.njit(cache=True)
def _in_front(R, t, p_SQ, R_RL, t_RL):
    """Whether the model points of the pose (R, t) of S in L lie in front of both cameras."""
    for i in range(len(p_SQ)):
        p_L = _mv(R, p_SQ[i]) + t
        if not (p_L[2] > 0 and R_RL[2, 0] * p_L[0] + R_RL[2, 1] * p_L[1] + R_RL[2, 2] * p_L[2] + t_RL[2] > 0):
            return False
    return True


@numba.njit(cache=True)
def _normal_equations(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL):
    """J^T J, J^T r and the cost r . r of the reprojection residuals r (pixels) in both images.

    For the perturbation R <- exp([w]x) R, t <- t + v of X_LS, a model point a = R p_SQ moves by w x a + v in
    L and by R_RL (w x a + v) in R, so a residual row g . dp (g the projection's gradient in the camera's frame,
    h = g M with M = I or R_RL) has the Jacobian [a x h, h].
    """
    JtJ, Jtr = np.zeros((6, 6)), np.zeros(6)
    cost = 0.0
    M = np.empty((2, 3, 3))  # the two cameras' rotations from L
    M[0], M[1] = np.eye(3), R_RL
    a, p, row = np.empty(3), np.empty(3), np.empty(6)  # written in place: no allocation in the loops
    for i in range(len(p_SQ)):
        for c in range(3):
            a[c] = R[c, 0] * p_SQ[i, 0] + R[c, 1] * p_SQ[i, 1] + R[c, 2] * p_SQ[i, 2]
        for camera in range(2):
            (fx, fy), xy = (f_L, xy_L[i]) if camera == 0 else (f_R, xy_R[i])
            for c in range(3):
                p[c] = a[c] + t[c]
            if camera == 1:
                p0, p1, p2 = p[0], p[1], p[2]
                for c in range(3):
                    p[c] = R_RL[c, 0] * p0 + R_RL[c, 1] * p1 + R_RL[c, 2] * p2 + t_RL[c]
            iz = 1.0 / p[2]
            for k in range(2):  # u, then v
                f, w = (fx, p[0] * iz) if k == 0 else (fy, p[1] * iz)
                r = f * (w - xy[k])
                g = f * iz
                for c in range(3):
                    row[3 + c] = g * (M[camera, k, c] - w * M[camera, 2, c])
                h0, h1, h2 = row[3], row[4], row[5]
                row[0], row[1], row[2] = a[1] * h2 - a[2] * h1, a[2] * h0 - a[0] * h2, a[0] * h1 - a[1] * h0
                for c in range(6):
                    Jtr[c] += row[c] * r
                    for d in range(6):
                        JtJ[c, d] += row[c] * row[d]
                cost += r * r
    return JtJ, Jtr, cost


@numba.njit(cache=True)
def _cholesky_solve(A, b):
    """x with A x = b for a symmetric positive definite A, by Cholesky's factorisation; and False when A is
    not positive definite."""
    n = len(b)
    L = np.zeros((n, n))
    # The sums run from 0.0 in index order (as np.sum of the slices would), written out: no temporaries.
    for j in range(n):
        acc = 0.0
        for k in range(j):
            acc += L[j, k] ** 2
        d = A[j, j] - acc
        if not d > 0.0:
            return np.zeros(n), False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            acc = 0.0
            for k in range(j):
                acc += L[i, k] * L[j, k]
            L[i, j] = (A[i, j] - acc) / L[j, j]
    x = np.empty(n)
    for i in range(n):  # L y = b
        acc = 0.0
        for k in range(i):
            acc += L[i, k] * x[k]
        x[i] = (b[i] - acc) / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        acc = 0.0
        for k in range(i + 1, n):
            acc += L[k, i] * x[k]
        x[i] = (x[i] - acc) / L[i, i]
    return x, True


@numba.njit(cache=True)
def _gauss_newton(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL, max_iter):
    """Gauss-Newton from a start near the optimum on the residuals of both images: (X_LS, cost, True) once the
    step is below _GN_STEP_TOL (rad, m), or False as the last if the cost rises or it does not settle (then LM
    takes over). With residuals of a few tenths of a pixel it converges linearly, about 100 times per step, so
    the step that would follow the last one moves the corners by about 1e-6 px."""
    cost0 = -1.0
    for _ in range(max_iter):
        JtJ, Jtr, cost = _normal_equations(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL)
        if cost0 < 0.0:
            cost0 = cost
        elif cost > cost0 * (1.0 + 1e-9) + 1e-24:
            break
        step, ok = _cholesky_solve(JtJ, Jtr)
        if not (ok and np.isfinite(step).all()):
            break
        R, t = _mm(exp_so3_compiled(-step[0], -step[1], -step[2]), R), t - step[3:]
        if np.abs(step).max() < _GN_STEP_TOL:
            X = np.eye(4)
            X[:3, :3], X[:3, 3] = R, t
            return X, _normal_equations(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL)[2], True
    return np.eye(4), 0.0, False


def refine_stereo_pose(X_LS, p_SQ, uv_L, uv_R, calibration, *, max_iter: int = 30) -> tuple[np.ndarray, float]:
    """Refines a part pose by Gauss-Newton on the reprojection error of its model points in both images
    (Levenberg-Marquardt when Gauss-Newton does not settle).

    The maximum-likelihood pose under Gaussian pixel noise, when the part's geometry ``p_SQ`` is known: unlike
    the seed method (whose tilt rests on depth differences, i.e. on disparity alone) it also uses each image's
    perspective of the known shape.

    Args:
        X_LS: 4x4 starting pose of S in L (m), e.g. from :func:`stereo_rectangle_pose`.
        p_SQ: (N, 3) model points in S (m), N >= 3.
        uv_L: (N, 2) their pixels in the left image.
        uv_R: (N, 2) their pixels in the right image.
        calibration: a stereo calibration (see the module docstring).
        max_iter: iteration limit.

    Returns:
        ``(X_LS, rms_px)``: the refined pose and its RMS reprojection error (undistorted pixels).

    Raises:
        StereoError: malformed input, or the refined pose puts points behind a camera.
    """
    K_L, d_L, K_R, d_R, X_LR = _calibration(calibration)
    p_SQ = _array(p_SQ, "p_SQ")
    if p_SQ.ndim != 2 or p_SQ.shape[1] != 3 or len(p_SQ) < 3 or not np.isfinite(p_SQ).all():
        raise StereoError(f"p_SQ: must be (N, 3) finite model points with N >= 3, got shape {p_SQ.shape}")
    uv_L = _pixels(uv_L, "uv_L", len(p_SQ))
    uv_R = _pixels(uv_R, "uv_R", len(p_SQ))
    X0 = _array(X_LS, "X_LS")
    if X0.shape != (4, 4) or not np.isfinite(X0).all():
        raise StereoError(f"X_LS: must be a finite 4x4 transform, got shape {X0.shape}")
    xy_L = _normalized(uv_L, K_L, d_L, "uv_L")
    xy_R = _normalized(uv_R, K_R, d_R, "uv_R")
    return _refine(X0, p_SQ, xy_L, xy_R, K_L, K_R, X_LR, max_iter)


def _refine(X0, p_SQ, xy_L, xy_R, K_L, K_R, X_LR, max_iter: int = 30, *, rotation: bool = False
            ) -> tuple[np.ndarray, float]:
    """:func:`refine_stereo_pose` on checked, undistorted input (``rotation``: X0's 3x3 block is already a
    rotation, e.g. the seed pose's)."""
    f_L, f_R = (float(K_L[0, 0]), float(K_L[1, 1])), (float(K_R[0, 0]), float(K_R[1, 1]))
    R_RL = np.ascontiguousarray(X_LR[:3, :3].T)
    t_RL = -(R_RL @ X_LR[:3, 3])
    p_SQ, xy_L, xy_R = np.ascontiguousarray(p_SQ), np.ascontiguousarray(xy_L), np.ascontiguousarray(xy_R)

    def in_front(R, t):
        return _in_front(R, t, p_SQ, R_RL, t_RL)

    R, t = (X0[:3, :3].copy() if rotation else orthonormalize(X0[:3, :3])), X0[:3, 3].copy()
    if not in_front(R, t):
        raise StereoError("X_LS: the starting pose puts model points behind a camera")
    X, cost, settled = _gauss_newton(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL, 12)
    if settled and in_front(X[:3, :3], X[:3, 3]):
        return X, float(math.sqrt(cost / (2 * len(p_SQ))))
    X_RL = np.eye(4)
    X_RL[:3, :3], X_RL[:3, 3] = R_RL, t_RL
    # Levenberg-Marquardt, for starts far from the optimum.
    r, J = _stereo_residuals(R, t, p_SQ, xy_L, xy_R, f_L, f_R, X_RL)
    cost, lam = float(r @ r), 1e-3
    for _ in range(max_iter):
        JtJ, Jtr = J.T @ J, J.T @ r
        for _ in range(30):
            step = -np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), Jtr)
            R_new, t_new = exp_so3(step[:3]) @ R, t + step[3:]
            if in_front(R_new, t_new):
                r_new, J_new = _stereo_residuals(R_new, t_new, p_SQ, xy_L, xy_R, f_L, f_R, X_RL)
                cost_new = float(r_new @ r_new)
                if cost_new <= cost:
                    break
            lam *= 10.0
        else:
            break
        done = cost - cost_new <= 1e-15 * max(cost, 1e-300) or np.linalg.norm(step) < 1e-13
        R, t, r, J, cost, lam = R_new, t_new, r_new, J_new, cost_new, max(lam / 10.0, 1e-12)
        if done:
            break
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, t
    return X, float(math.sqrt(cost / (2 * len(p_SQ))))


@numba.njit(cache=True)
def _part_pose_kernel(uv_L, uv_R, cam_L, cam_R, R_RL, t_RL, p_SQ):
    """:func:`stereo_part_pose` with refinement, compiled whole: the corners undistorted (Newton), the seed pose
    (diagonals, DLT, steps 3-5) and its Gauss-Newton refinement, the same arithmetic as the step-by-step path.
    Returns (ok, p_LQ (5, 3) corners and centre, X_seed, x*, y*, z*, X_LS, cost); ok is False when a step
    leaves its regular path (Newton not converged, near-degenerate diagonals, rays or points the checks refuse,
    Gauss-Newton not settled or ending behind a camera)."""
    xy = np.empty((10, 2))
    ok = True
    for camera in range(2):
        uv, (fx, fy, cx, cy, q1, q2) = (uv_L, cam_L) if camera == 0 else (uv_R, cam_R)
        x, y, converged = _newton_undistort(uv[:, 0].copy(), uv[:, 1].copy(), fx, fy, cx, cy, q1, q2)
        xy[5 * camera:5 * camera + 4, 0], xy[5 * camera:5 * camera + 4, 1] = x, y
        xy[5 * camera + 4], regular = _diagonal_kernel(xy[5 * camera:5 * camera + 4])
        ok = ok and converged and regular
    p, far, z_R = _dlt_points(xy[:5], xy[5:], R_RL, t_RL)
    X_seed, x_star, y_star, z_star, spans = _seed_frame(p[:4], p[4])
    X, cost = np.eye(4), 0.0
    if not (ok and spans and not far.any() and (p[:, 2] > 0).all() and (z_R > 0).all()):
        return False, p, X_seed, x_star, y_star, z_star, X, cost
    f_L, f_R = (cam_L[0], cam_L[1]), (cam_R[0], cam_R[1])
    R, t = X_seed[:3, :3].copy(), X_seed[:3, 3].copy()
    xy_L, xy_R = xy[:4].copy(), xy[5:9].copy()
    if not _in_front(R, t, p_SQ, R_RL, t_RL):
        return False, p, X_seed, x_star, y_star, z_star, X, cost
    X, cost, settled = _gauss_newton(R, t, p_SQ, xy_L, xy_R, f_L, f_R, R_RL, t_RL, 12)
    ok = settled and _in_front(X[:3, :3].copy(), X[:3, 3].copy(), p_SQ, R_RL, t_RL)
    return ok, p, X_seed, x_star, y_star, z_star, X, cost


def stereo_part_pose(uv_L, uv_R, calibration, p_SQ=None, *, refine: bool = True) -> StereoPose:
    """The seed method (:func:`stereo_rectangle_pose`), then, given the model corners ``p_SQ`` and ``refine``,
    :func:`refine_stereo_pose` from it.

    Args:
        uv_L, uv_R: (4, 2) corner pixels in the left and right images, ordered as ``parts.outline_corners``.
        calibration: a stereo calibration (see the module docstring).
        p_SQ: (4, 3) the part's top-face corners in S (m), e.g. ``parts.shell_corners()``.
        refine: refine when ``p_SQ`` is given.

    Returns:
        The :class:`StereoPose`.
    """
    K_L, d_L, K_R, d_R, X_LR = _calibration(calibration)
    uv_L, uv_R = _pixels(uv_L, "uv_L", 4), _pixels(uv_R, "uv_R", 4)
    if p_SQ is not None and refine:
        p = _array(p_SQ, "p_SQ")
        if p.shape == (4, 3) and np.isfinite(p).all():
            # Everything in one compiled call; input that leaves any step's regular path is redone below, step
            # by step, which raises that step's error or takes Levenberg-Marquardt.
            ok, p_LQ, X_seed, x_star, y_star, z_star, X_LS, cost = _part_pose_kernel(
                uv_L, uv_R, *_kernel_constants(calibration, K_L, d_L, K_R, d_R, X_LR), np.ascontiguousarray(p))
            if ok:
                return StereoPose(X_LS, fixed_angles_xyz(X_LS[:3, :3]), p_LQ[:4], p_LQ[4], x_star, y_star, z_star,
                                  refined=True, rms_px=float(math.sqrt(cost / 8.0)))
    xy_L = _normalized(uv_L, K_L, d_L, "uv_L")
    xy_R = _normalized(uv_R, K_R, d_R, "uv_R")
    seed = _seed_pose(xy_L, xy_R, X_LR)
    if p_SQ is None or not refine:
        return seed
    p_SQ = _array(p_SQ, "p_SQ")
    if p_SQ.shape != (4, 3) or not np.isfinite(p_SQ).all():
        raise StereoError(f"p_SQ: must be the (4, 3) finite corners of the part, got shape {p_SQ.shape}")
    X_LS, rms = _refine(seed.X_LS, p_SQ, xy_L, xy_R, K_L, K_R, X_LR, rotation=True)
    return StereoPose(X_LS, fixed_angles_xyz(X_LS[:3, :3]), seed.p_LQ, seed.p_LSo, seed.x_star, seed.y_star,
                      seed.z_star, refined=True, rms_px=rms)
