"""Stereo reconstruction and the look-then-move pose of a rectangular part (seed 000, steps 1-6).

Pure numpy; no Drake. Frames (Drake monogram notation): L and R are the left and right camera optical frames
(+z forward, +x right, +y down), ``X_LR`` the pose of R in L, so ``p_LQ = X_LR p_RQ``; S is the part's frame
at the centre of its top face, +x along its long side, +z out of the top face (the shell S or the phone P of
:mod:`eyehand.vision.parts`). Lengths in metres, angles in radians, pixels in OpenCV's convention (the centre
of the top-left pixel is (0, 0)).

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

Calibration objects: any object with attributes ``K_left``, ``dist_left``, ``K_right``, ``dist_right`` and
``X_LR`` (4x4) works, e.g. :class:`StereoRig` here or ``eyehand.vision.calibration.StereoCalibration``.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from eyehand.vision.camera_model import pixels_to_normalized

__all__ = [
    "StereoError",
    "StereoRig",
    "StereoPose",
    "triangulate",
    "triangulate_normalized",
    "diagonal_intersection",
    "stereo_rectangle_pose",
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
    """

    X_LS: np.ndarray
    fixed_angles: tuple[float, float, float]
    p_LQ: np.ndarray
    p_LSo: np.ndarray
    x_star: np.ndarray
    y_star: np.ndarray
    z_star: np.ndarray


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


def _rotation_checked(R: np.ndarray, name: str) -> None:
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > _ROTATION_ATOL or np.linalg.det(R) <= 0:
        raise StereoError(f"{name}: the 3x3 block must be a rotation (max |R^T R - I| = {err:.3g})")


def _calibration(calibration):
    """(K_L, dist_L, K_R, dist_R, X_LR) from a calibration object, checked."""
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
    _rotation_checked(X_LR[:3, :3], "calibration.X_LR")
    baseline = float(np.linalg.norm(X_LR[:3, 3]))
    if baseline < _MIN_BASELINE_M:
        raise StereoError(
            f"calibration.X_LR: zero baseline ({baseline:.3g} m between the optical centres); "
            "a single viewpoint cannot triangulate")
    d_L = tuple(float(q) for q in np.asarray(d_L, float).ravel()[:2])
    d_R = tuple(float(q) for q in np.asarray(d_R, float).ravel()[:2])
    return np.asarray(K_L, float), d_L, np.asarray(K_R, float), d_R, X_LR


def _normalized(uv: np.ndarray, K, dist, name: str) -> np.ndarray:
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
    R_RL = X_LR[:3, :3].T
    P_R = np.column_stack((R_RL, -R_RL @ X_LR[:3, 3]))
    P_L = np.eye(3, 4)
    n = xy_L.shape[0]
    A = np.empty((n, 4, 4))
    A[:, 0] = xy_L[:, :1] * P_L[2] - P_L[0]
    A[:, 1] = xy_L[:, 1:] * P_L[2] - P_L[1]
    A[:, 2] = xy_R[:, :1] * P_R[2] - P_R[0]
    A[:, 3] = xy_R[:, 1:] * P_R[2] - P_R[1]
    if n == 0:
        return np.zeros((0, 3))
    # Rows of unit scale make the smallest singular vector well defined whatever the units.
    A /= np.linalg.norm(A, axis=2, keepdims=True)
    _, _, vt = np.linalg.svd(A)
    h = vt[:, -1, :]
    w = h[:, 3]
    far = np.abs(w) <= _PARALLEL_RATIO * np.linalg.norm(h[:, :3], axis=1)
    if far.any():
        raise StereoError(
            f"xy_L, xy_R: the two rays of point {int(np.flatnonzero(far)[0])} are parallel (point at infinity)")
    p_LQ = h[:, :3] / w[:, None]
    z_R = p_LQ @ R_RL[2] + P_R[2, 3]
    behind = (p_LQ[:, 2] <= 0) | (z_R <= 0)
    if behind.any():
        i = int(np.flatnonzero(behind)[0])
        raise StereoError(
            f"xy_L, xy_R: point {i} triangulates behind a camera (Z_L = {p_LQ[i, 2]:.4g} m, "
            f"Z_R = {z_R[i]:.4g} m): the left and right pixels do not see the same point")
    return p_LQ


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
    """The rotation matrix nearest to M in the Frobenius norm (polar factor by SVD, determinant +1)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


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
    xy_L = _normalized(uv_L, K_L, d_L, "uv_L")
    xy_R = _normalized(uv_R, K_R, d_R, "uv_R")
    c_L = diagonal_intersection(xy_L, "uv_L")  # step 2, in each image
    c_R = diagonal_intersection(xy_R, "uv_R")
    try:
        p = triangulate_normalized(np.vstack((xy_L, c_L)), np.vstack((xy_R, c_R)), X_LR)  # steps 1 and 2
    except StereoError as exc:
        raise StereoError(str(exc).replace("xy_L, xy_R", "uv_L, uv_R")) from None
    p_LQ, r0 = p[:4], p[4]
    x_star = 0.5 * (p_LQ[0] + p_LQ[3]) - r0  # step 3: to the midpoint of the shorter edge (+x end)
    y_star = 0.5 * (p_LQ[0] + p_LQ[1]) - r0  # ... and of the longer edge (+y side)
    z_star = np.cross(x_star, y_star)  # step 4
    nx, ny, nz = (float(np.linalg.norm(a)) for a in (x_star, y_star, z_star))
    if min(nx, ny) == 0.0 or nz <= 1e-9 * nx * ny:
        raise StereoError("uv_L, uv_R: the triangulated corners do not span a rectangle (x* and y* are parallel)")
    R_LS = orthonormalize(np.column_stack((x_star / nx, y_star / ny, z_star / nz)))  # step 5
    X_LS = np.eye(4)
    X_LS[:3, :3] = R_LS
    X_LS[:3, 3] = r0
    return StereoPose(X_LS, fixed_angles_xyz(R_LS), p_LQ, r0, x_star, y_star, z_star)
