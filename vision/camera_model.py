"""Pinhole camera with two-coefficient radial distortion, in pure numpy.

This module does not import Drake. OpenCV (``cv2``) is imported only inside
:func:`apply_distortion`, so the rest of the module needs nothing but numpy.

Conventions
-----------
Pixel coordinates ``(u, v)``
    In pixels. ``u`` grows to the right (columns) and ``v`` grows downwards
    (rows). The *centre* of the top-left pixel is at ``(0, 0)``, which is
    OpenCV's convention (and what ``cv2.remap`` uses). The top-left corner of
    the image is therefore at ``(-0.5, -0.5)`` and the geometric centre of a
    ``width x height`` image is at ``((width - 1) / 2, (height - 1) / 2)``.

Camera optical frame ``C``
    Origin at the optical centre; +z forward along the optical axis, +x right,
    +y down (so +x goes with +u and +y with +v). Distances are in metres (any
    consistent length unit works; only ratios X/Z, Y/Z matter for projection).

Intrinsics
    ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``: focal lengths ``fx, fy > 0``
    and principal point ``(cx, cy)``, all in pixels. Zero skew.

Radial distortion (Zhang-style, two coefficients)
    With normalised undistorted coordinates ``(x, y) = (X/Z, Y/Z)`` and
    ``r^2 = x^2 + y^2``::

        x_d = x (1 + q1 r^2 + q2 r^4)
        y_d = y (1 + q1 r^2 + q2 r^4)
        u = fx x_d + cx
        v = fy y_d + cy

    ``q1, q2`` are dimensionless (normalised-coordinate units) and are
    identical to OpenCV's ``k1, k2`` with ``k3 = p1 = p2 = 0``, i.e. OpenCV
    ``distCoeffs = [q1, q2, 0, 0, 0]``. ``dist`` arguments are the pair
    ``(q1, q2)``.

    Radially the model is ``r_d = f(r) = r (1 + q1 r^2 + q2 r^4)`` with
    ``f'(r) = 1 + 3 q1 r^2 + 5 q2 r^4``. It is only a valid (one-to-one) lens
    model on ``0 <= r < r_max``, where ``r_max`` is the first radius at which
    ``f'`` reaches 0 (``r_max = inf`` if it never does). Beyond ``r_max`` strong
    barrel distortion folds back on itself. Every function here raises
    ``ValueError`` if asked about points outside the valid region: undistorted
    radius ``r >= r_max``, or distorted radius ``r_d >= f(r_max)``.

Names (Drake monogram notation)
    ``p_CP``: positions of points ``P`` measured and expressed in frame ``C``,
    an ``(N, 3)`` array. ``X_AB``: the pose of frame ``B`` in frame ``A`` as a
    4x4 homogeneous rigid transform, so ``p_AQ = X_AB * p_BQ``.

Input checking
    All functions are vectorised over N points (N may be 0) and raise
    ``ValueError`` naming the offending argument for wrong shapes, non-finite
    values, ``fx <= 0`` or ``fy <= 0``, points with ``Z <= 0``, and distortion
    that is not invertible in the region asked about.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "intrinsic_matrix",
    "distort_normalized",
    "undistort_normalized",
    "project_points",
    "pixels_to_normalized",
    "pixels_to_normalized_newton",
    "transform_points",
    "distortion_remap",
    "apply_distortion",
]

# Points in the valid region may land this far (pixels) outside the unpadded
# ideal image before distortion_remap adds padding on that side. Absorbs
# floating-point round-off so that e.g. pincushion distortion needs no pad.
_PAD_ROUNDOFF_PX = 1e-6
# Margin (pixels) added to each side that needs padding, for interpolation.
_PAD_MARGIN_PX = 2
# Tolerances for checking that a 4x4 matrix is a rigid transform.
_ROTATION_ATOL = 1e-6
_BOTTOM_ROW_ATOL = 1e-12
# How many offending indices to list in an error message.
_MAX_LISTED = 10


# --------------------------------------------------------------------------
# Input validation helpers
# --------------------------------------------------------------------------


def _describe_indices(indices: np.ndarray) -> str:
    idx = [int(i) for i in indices[:_MAX_LISTED]]
    more = ", ..." if len(indices) > _MAX_LISTED else ""
    if len(indices) == 1:
        return f"at index {idx[0]}"
    return f"at indices [{', '.join(map(str, idx))}{more}]"


def _numeric_array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # e.g. ragged nested lists
        raise ValueError(f"{name} must be a numeric array: {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(
            f"{name} must be a real numeric array, got dtype {arr.dtype}"
        )
    return arr.astype(float, copy=False)


def _check_finite_rows(arr: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))
        raise ValueError(
            f"{name} contains non-finite values (NaN or inf) in {len(rows)} "
            f"row(s), first {_describe_indices(rows)}"
        )


def _points(value, ncols: int, name: str) -> np.ndarray:
    arr = _numeric_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != ncols:
        raise ValueError(
            f"{name} must have shape (N, {ncols}), got shape {arr.shape}"
        )
    _check_finite_rows(arr, name)
    return arr


def _scalar(value, name: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a real number, got a bool")
    arr = _numeric_array(value, name)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    x = float(arr)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def _positive_int(value, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, np.integer)
    ):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return int(value)


def _intrinsics(K) -> tuple[float, float, float, float]:
    """Validates K and returns (fx, fy, cx, cy)."""
    arr = _numeric_array(K, "K")
    if arr.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("K contains non-finite values (NaN or inf)")
    fx, fy = arr[0, 0], arr[1, 1]
    if not fx > 0:
        raise ValueError(f"K[0, 0] (fx) must be > 0, got {fx}")
    if not fy > 0:
        raise ValueError(f"K[1, 1] (fy) must be > 0, got {fy}")
    if arr[0, 1] != 0 or arr[1, 0] != 0:
        raise ValueError(
            f"K must have zero skew (K[0, 1] = K[1, 0] = 0), got "
            f"K[0, 1] = {arr[0, 1]}, K[1, 0] = {arr[1, 0]}"
        )
    if not np.array_equal(arr[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"K's last row must be [0, 0, 1], got {arr[2]}")
    return float(fx), float(fy), float(arr[0, 2]), float(arr[1, 2])


def _distortion(dist) -> tuple[float, float]:
    arr = _numeric_array(dist, "dist")
    if arr.shape != (2,):
        raise ValueError(
            f"dist must be the pair (q1, q2), got shape {arr.shape}. (OpenCV "
            "[k1, k2, p1, p2, k3] is equivalent only if p1 = p2 = k3 = 0; "
            "then pass its first two entries.)"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"dist contains non-finite values: {arr}")
    return float(arr[0]), float(arr[1])


def _tolerances(tol, max_iter) -> tuple[float, int]:
    tol = _scalar(tol, "tol")
    if tol <= 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    max_iter = _positive_int(max_iter, "max_iter")
    return tol, max_iter


# --------------------------------------------------------------------------
# Radial model
# --------------------------------------------------------------------------


def _radial_limit_sq(q1: float, q2: float) -> float:
    """Smallest s = r^2 > 0 with f'(r) = 1 + 3 q1 s + 5 q2 s^2 = 0 (or inf).

    The roots of 5 q2 s^2 + 3 q1 s + 1 are s = 2 / (-3 q1 -+ sqrt(D)) with
    D = 9 q1^2 - 20 q2 (the form that stays finite when q2 = 0). The smallest
    positive root, if any, is the one with the larger positive denominator.
    """
    disc = 9.0 * q1 * q1 - 20.0 * q2
    if disc < 0.0:
        return math.inf
    denom = -3.0 * q1 + math.sqrt(disc)
    if denom <= 0.0:
        return math.inf
    return 2.0 / denom


def _radial(r: np.ndarray, q1: float, q2: float) -> np.ndarray:
    s = r * r
    return r * (1.0 + s * (q1 + q2 * s))


def _monotonic_error(name: str, q1: float, q2: float, s_lim: float,
                     bad: np.ndarray, what: str) -> ValueError:
    idx = np.flatnonzero(bad)
    r_lim = math.sqrt(s_lim)
    return ValueError(
        f"{name}: radial distortion q1={q1}, q2={q2} is not invertible there. "
        f"The radial map r_d = r (1 + q1 r^2 + q2 r^4) stops being monotonic "
        f"at r = {r_lim:.6g} (r_d = {float(_radial(np.array(r_lim), q1, q2)):.6g}),"
        f" where its derivative 1 + 3 q1 r^2 + 5 q2 r^4 reaches 0; "
        f"{len(idx)} point(s) have {what} at or beyond that, first "
        f"{_describe_indices(idx)}"
    )


def _distort(xy: np.ndarray, q1: float, q2: float, name: str) -> np.ndarray:
    s = np.einsum("ij,ij->i", xy, xy)
    s_lim = _radial_limit_sq(q1, q2)
    bad = ~(s < s_lim)
    if bad.any():
        raise _monotonic_error(name, q1, q2, s_lim, bad,
                               "undistorted radius r")
    factor = 1.0 + s * (q1 + q2 * s)
    return xy * factor[:, None]


def _invert_radial(r_d: np.ndarray, q1: float, q2: float, s_lim: float,
                   tol: float, max_iter: int, name: str) -> np.ndarray:
    """Solves f(r) = r_d for r in [0, r_max) by bracketed Newton iteration.

    Each point keeps a bracket [lo, hi] with f(lo) <= r_d <= f(hi). As in
    Numerical Recipes' ``rtsafe``, a Newton step is replaced by bisection if it
    would leave the bracket, if f' <= 0, or if it is not at least halving the
    step taken two iterations earlier. So the iteration can neither wander onto
    the folded-back branch nor cycle (plain Newton does cycle, e.g. for
    q1 = 0.5, q2 = -0.2 near r = 1.05).
    """
    n = r_d.shape[0]
    lo = np.zeros(n)
    if math.isfinite(s_lim):
        hi = np.full(n, math.sqrt(s_lim))
    else:
        # f' > 0 everywhere and f grows without bound: grow hi until f(hi) >= r_d.
        hi = np.maximum(r_d, 1.0)
        for _ in range(2100):
            short = _radial(hi, q1, q2) < r_d
            if not short.any():
                break
            hi[short] *= 2.0
    r = np.where(r_d < hi, r_d, 0.5 * hi)  # start at r = r_d (no distortion)
    step_old = hi - lo  # |step| taken two iterations ago (rtsafe's dxold)
    step = step_old.copy()  # |step| taken in the previous iteration
    active = np.arange(n)
    for _ in range(max_iter):
        if active.size == 0:
            break
        ra, rda = r[active], r_d[active]
        s = ra * ra
        h = ra * (1.0 + s * (q1 + q2 * s)) - rda
        deriv = 1.0 + s * (3.0 * q1 + 5.0 * q2 * s)
        la = np.where(h <= 0.0, ra, lo[active])
        ha = np.where(h >= 0.0, ra, hi[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = h / deriv
        rn = ra - newton
        ok = ((deriv > 0.0) & (rn >= la) & (rn <= ha)
              & (np.abs(newton) <= 0.5 * step_old[active]))
        rn = np.where(ok, rn, 0.5 * (la + ha))
        taken = np.abs(rn - ra)
        step_old[active], step[active] = step[active], taken
        lo[active], hi[active], r[active] = la, ha, rn
        active = active[~(taken <= tol)]
    if active.size:
        raise ValueError(
            f"{name}: undistortion did not converge to tol={tol} within "
            f"max_iter={max_iter} iterations for {active.size} point(s), "
            f"first {_describe_indices(active)}"
        )
    s = r * r
    deriv = 1.0 + s * (3.0 * q1 + 5.0 * q2 * s)
    bad = ~(deriv > 0.0)
    if bad.any():
        raise _monotonic_error(name, q1, q2, s_lim, bad,
                               "a solution radius r")
    return r


def _undistort(xy_d: np.ndarray, q1: float, q2: float, tol: float,
               max_iter: int, name: str) -> np.ndarray:
    if q1 == 0.0 and q2 == 0.0:
        return xy_d.copy()
    r_d = np.hypot(xy_d[:, 0], xy_d[:, 1])
    s_lim = _radial_limit_sq(q1, q2)
    if math.isfinite(s_lim):
        rd_lim = float(_radial(np.array(math.sqrt(s_lim)), q1, q2))
        bad = ~(r_d < rd_lim)
        if bad.any():
            raise _monotonic_error(name, q1, q2, s_lim, bad,
                                   "distorted radius r_d")
    r = _invert_radial(r_d, q1, q2, s_lim, tol, max_iter, name)
    s = r * r
    factor = 1.0 + s * (q1 + q2 * s)  # = r_d / r > 0 on the valid branch
    return xy_d / factor[:, None]


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


def intrinsic_matrix(fx, fy, cx, cy) -> np.ndarray:
    """Builds the pinhole intrinsic matrix.

    Args:
        fx: Focal length along u, in pixels (> 0).
        fy: Focal length along v, in pixels (> 0).
        cx: Principal point u coordinate, in pixels (pixel-centre convention:
            the top-left pixel's centre is at u = 0).
        cy: Principal point v coordinate, in pixels.

    Returns:
        ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, float64 array (3, 3).

    Raises:
        ValueError: if an argument is not a finite real scalar, or fx <= 0 or
            fy <= 0.
    """
    fx, fy = _scalar(fx, "fx"), _scalar(fy, "fy")
    cx, cy = _scalar(cx, "cx"), _scalar(cy, "cy")
    if fx <= 0:
        raise ValueError(f"fx must be > 0, got {fx}")
    if fy <= 0:
        raise ValueError(f"fy must be > 0, got {fy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def distort_normalized(xy, q1, q2) -> np.ndarray:
    """Applies radial distortion to normalised image coordinates.

    Args:
        xy: (N, 2) undistorted normalised coordinates ``(X/Z, Y/Z)``
            (dimensionless).
        q1: Second-order radial coefficient (dimensionless; OpenCV's k1).
        q2: Fourth-order radial coefficient (dimensionless; OpenCV's k2).

    Returns:
        (N, 2) float64 distorted normalised coordinates
        ``xy * (1 + q1 r^2 + q2 r^4)``.

    Raises:
        ValueError: on bad shapes or non-finite values, or if some point lies
            at or beyond the radius where the radial map stops being monotonic
            (the message gives how many and their indices).
    """
    xy = _points(xy, 2, "xy")
    q1, q2 = _scalar(q1, "q1"), _scalar(q2, "q2")
    return _distort(xy, q1, q2, "xy")


def undistort_normalized(xy_d, q1, q2, *, tol=1e-12, max_iter=50) -> np.ndarray:
    """Inverts :func:`distort_normalized`.

    Solves the radial scalar equation ``r_d = r (1 + q1 r^2 + q2 r^4)`` for
    ``r`` with Newton's method (safeguarded by bisection inside the monotonic
    branch ``0 <= r < r_max``), starting from ``r = r_d``; then
    ``xy = xy_d / (1 + q1 r^2 + q2 r^4)``. Unlike plain fixed-point iteration
    (which is what OpenCV's undistortPoints does) this converges
    quadratically, including for strong barrel distortion.

    Args:
        xy_d: (N, 2) distorted normalised coordinates (dimensionless).
        q1: Second-order radial coefficient (dimensionless).
        q2: Fourth-order radial coefficient (dimensionless).
        tol: Convergence threshold on the Newton update of the radius, in
            normalised units (> 0).
        max_iter: Maximum number of iterations (>= 1).

    Returns:
        (N, 2) float64 undistorted normalised coordinates ``(X/Z, Y/Z)``.

    Raises:
        ValueError: on bad shapes or non-finite values; if a point's distorted
            radius is not reached by the monotonic branch of the radial map
            (the map is not invertible there, derivative <= 0); or if the
            iteration does not converge within ``max_iter``.
    """
    xy_d = _points(xy_d, 2, "xy_d")
    q1, q2 = _scalar(q1, "q1"), _scalar(q2, "q2")
    tol, max_iter = _tolerances(tol, max_iter)
    return _undistort(xy_d, q1, q2, tol, max_iter, "xy_d")


def project_points(p_CP, K, dist=(0.0, 0.0)) -> np.ndarray:
    """Projects points in the camera optical frame to (distorted) pixels.

    Equivalent to ``cv2.projectPoints(p_CP, 0, 0, K, [q1, q2, 0, 0, 0])``
    (which returns shape (N, 1, 2) instead), except that this function rejects
    points with Z <= 0 and points outside the valid distortion region.

    Args:
        p_CP: (N, 3) positions of points P in camera frame C (+z forward, +x
            right, +y down), in metres. Every point needs Z > 0.
        K: (3, 3) intrinsic matrix (pixels), see :func:`intrinsic_matrix`.
        dist: Radial distortion pair ``(q1, q2)`` (dimensionless).

    Returns:
        (N, 2) float64 pixel coordinates ``(u, v)``.

    Raises:
        ValueError: on bad shapes or non-finite values, fx or fy <= 0, points
            with Z <= 0 (the message gives how many and their indices), or
            points where the distortion map is not monotonic.
    """
    p = _points(p_CP, 3, "p_CP")
    fx, fy, cx, cy = _intrinsics(K)
    q1, q2 = _distortion(dist)
    z = p[:, 2]
    behind = ~(z > 0.0)
    if behind.any():
        idx = np.flatnonzero(behind)
        raise ValueError(
            f"p_CP has {len(idx)} point(s) with Z <= 0 (on or behind the "
            f"camera's z = 0 plane), {_describe_indices(idx)}"
        )
    xy = p[:, :2] / z[:, None]
    xy_d = _distort(xy, q1, q2, "p_CP")
    return np.column_stack((fx * xy_d[:, 0] + cx, fy * xy_d[:, 1] + cy))


def pixels_to_normalized(uv, K, dist=(0.0, 0.0)) -> np.ndarray:
    """Maps (distorted) pixels to undistorted normalised coordinates.

    The inverse of :func:`project_points` up to depth: the ray through pixel
    ``uv`` is ``Z * [x, y, 1]`` in frame C for any Z > 0. Equivalent to
    ``cv2.undistortPoints(uv, K, [q1, q2, 0, 0, 0])`` but solved to ~1e-15
    rather than with OpenCV's default 5 fixed-point iterations.

    Args:
        uv: (N, 2) pixel coordinates ``(u, v)`` in the distorted image.
        K: (3, 3) intrinsic matrix (pixels).
        dist: Radial distortion pair ``(q1, q2)`` (dimensionless).

    Returns:
        (N, 2) float64 undistorted normalised coordinates ``(X/Z, Y/Z)``.

    Raises:
        ValueError: on bad shapes or non-finite values, fx or fy <= 0, or
            pixels where the distortion is not invertible.
    """
    uv = _points(uv, 2, "uv")
    fx, fy, cx, cy = _intrinsics(K)
    q1, q2 = _distortion(dist)
    xy_d = np.column_stack(((uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy))
    return _undistort(xy_d, q1, q2, 1e-12, 50, "uv")


def pixels_to_normalized_newton(u, v, fx: float, fy: float, cx: float, cy: float, q1: float, q2: float):
    """:func:`pixels_to_normalized` of pixels (u, v) by plain Newton steps, for the lenses where they suffice:
    the undistorted normalised coordinates (x, y) and whether Newton's method converged for every point (if not,
    use :func:`pixels_to_normalized`, which is safeguarded and says where the distortion is not invertible).

    From r = r_d, Newton's method on r (1 + q1 r^2 + q2 r^4) = r_d converges to 1e-15 within 3 steps for the
    lenses of the scenarios; a point counts as converged when the residual is below 1e-13 and the radial map
    is still increasing there, after 3 steps or 3 more. Compiled by Numba.

    Args:
        u, v: (N,) pixel coordinates.
        fx, fy, cx, cy: the intrinsics (pixels); q1, q2: the radial distortion.

    Raises:
        ValueError: u and v of different shapes or not 1-D.
    """
    u, v = np.asarray(u, float), np.asarray(v, float)
    if u.ndim != 1 or u.shape != v.shape:
        raise ValueError(f"u, v: must be 1-D of the same length (got shapes {u.shape} and {v.shape})")
    return _newton_undistort(u, v, float(fx), float(fy), float(cx), float(cy), float(q1), float(q2))


@numba.njit(cache=True)
def _newton_undistort(u, v, fx, fy, cx, cy, q1, q2):
    """:func:`pixels_to_normalized_newton` on checked input."""
    x = (u - cx) / fx
    y = (v - cy) / fy
    if q1 == 0.0 and q2 == 0.0:
        return x, y, True
    r_d = np.sqrt(x * x + y * y)
    r = r_d.copy()
    f = np.ones_like(r)
    converged = False
    for steps in (3, 3):
        converged = True
        for i in range(len(r)):
            ri = r[i]
            for _ in range(steps):
                s = ri * ri
                ri = ri - (ri * (1.0 + s * (q1 + q2 * s)) - r_d[i]) / (1.0 + s * (3.0 * q1 + 5.0 * q2 * s))
            r[i] = ri
            s = ri * ri
            f[i] = 1.0 + s * (q1 + q2 * s)
            converged = converged and abs(ri * f[i] - r_d[i]) <= 1e-13 and 1.0 + s * (3.0 * q1 + 5.0 * q2 * s) > 0
        if converged:
            break
    return x / f, y / f, converged


def transform_points(X_AB, p_BQ) -> np.ndarray:
    """Re-expresses points with a rigid transform: ``p_AQ = X_AB * p_BQ``.

    Args:
        X_AB: (4, 4) homogeneous rigid transform, the pose of frame B in
            frame A (rotation R_AB in the top-left 3x3, translation p_AB in
            the last column, in metres; last row [0, 0, 0, 1]).
        p_BQ: (N, 3) positions of points Q in frame B, in metres.

    Returns:
        p_AQ: (N, 3) float64 positions of the points Q in frame A, in metres.

    Raises:
        ValueError: on bad shapes or non-finite values, or if X_AB is not a
            rigid transform (last row not [0, 0, 0, 1], or rotation block not
            orthonormal with determinant +1 to within 1e-6).
    """
    X = _numeric_array(X_AB, "X_AB")
    if X.shape != (4, 4):
        raise ValueError(f"X_AB must have shape (4, 4), got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("X_AB contains non-finite values (NaN or inf)")
    if not np.allclose(X[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0,
                       atol=_BOTTOM_ROW_ATOL):
        raise ValueError(f"X_AB's last row must be [0, 0, 0, 1], got {X[3]}")
    R = X[:3, :3]
    orth_err = np.abs(R.T @ R - np.eye(3)).max()
    if orth_err > _ROTATION_ATOL or np.linalg.det(R) <= 0.0:
        raise ValueError(
            "X_AB's 3x3 block must be a rotation matrix (orthonormal, det +1); "
            f"max |R^T R - I| = {orth_err:.3g}, det = {np.linalg.det(R):.6g}"
        )
    p = _points(p_BQ, 3, "p_BQ")
    return p @ R.T + X[:3, 3]


def distortion_remap(width, height, K, dist):
    """Builds cv2.remap maps that turn an ideal pinhole render into a
    distorted image.

    For every pixel ``(u, v)`` of the distorted output image (``width x
    height``, intrinsics ``K``, distortion ``dist``) this finds the ray through
    it and where that ray lands in an ideal, undistorted pinhole image with the
    same ``fx, fy``. Barrel distortion pulls rays from outside the output's
    field of view into the frame, so the ideal image must be rendered larger:

    * size ``(width + pad_left + pad_right) x (height + pad_top + pad_bottom)``
    * principal point ``(cx + pad_left, cy + pad_top)``, same ``fx, fy``.

    Each side's padding is the smallest integer that contains every mapped
    pixel centre, plus 2 px margin for interpolation; a side that needs no
    padding (e.g. every side for pincushion distortion, or ``dist = (0, 0)``)
    gets 0.

    Args:
        width: Output image width in pixels (int > 0).
        height: Output image height in pixels (int > 0).
        K: (3, 3) intrinsic matrix of the distorted output camera (pixels).
        dist: Radial distortion pair ``(q1, q2)`` (dimensionless).

    Returns:
        ``(map_x, map_y, pad)``: float32 arrays of shape (height, width)
        giving, for each output pixel, the (u, v) pixel coordinates to sample
        in the padded ideal image; and ``pad = (pad_left, pad_top, pad_right,
        pad_bottom)``, non-negative ints in pixels. With ``dist = (0, 0)`` the
        maps are the identity and the pad is zero.

    Raises:
        ValueError: on bad arguments, or if the distortion is not invertible
            somewhere in the output image (the radial map is not monotonic
            out to the image corners).
    """
    w = _positive_int(width, "width")
    h = _positive_int(height, "height")
    fx, fy, cx, cy = _intrinsics(K)
    q1, q2 = _distortion(dist)
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    if q1 == 0.0 and q2 == 0.0:
        return uu.astype(np.float32), vv.astype(np.float32), (0, 0, 0, 0)
    xy_d = np.column_stack((((uu - cx) / fx).ravel(), ((vv - cy) / fy).ravel()))
    try:
        xy = _undistort(xy_d, q1, q2, 1e-12, 50,
                        f"dist over the {w}x{h} output image")
    except ValueError as exc:
        raise ValueError(f"{exc} (pixel index = v * {w} + u)") from None
    ui = fx * xy[:, 0] + cx
    vi = fy * xy[:, 1] + cy

    def side(overshoot: float) -> int:
        if overshoot <= _PAD_ROUNDOFF_PX:
            return 0
        return int(math.ceil(overshoot - _PAD_ROUNDOFF_PX)) + _PAD_MARGIN_PX

    pad = (
        side(-float(ui.min())),
        side(-float(vi.min())),
        side(float(ui.max()) - (w - 1)),
        side(float(vi.max()) - (h - 1)),
    )
    map_x = (ui + pad[0]).reshape(h, w).astype(np.float32)
    map_y = (vi + pad[1]).reshape(h, w).astype(np.float32)
    return map_x, map_y, pad


def apply_distortion(ideal_image, map_x, map_y) -> np.ndarray:
    """Resamples an ideal (padded) pinhole image into the distorted image.

    Uses ``cv2.remap`` with bilinear interpolation (INTER_LINEAR) and
    BORDER_REPLICATE.

    Args:
        ideal_image: (H_ideal, W_ideal), (H_ideal, W_ideal, 1|3|4) image,
            dtype uint8 (uint16 and float32 also work), rendered with the
            padded size and principal point from :func:`distortion_remap`.
        map_x: (H, W) sample u coordinates in ``ideal_image``, pixels.
        map_y: (H, W) sample v coordinates in ``ideal_image``, pixels.

    Returns:
        (H, W) or (H, W, C) distorted image with ``ideal_image``'s dtype and
        channel count.

    Raises:
        ValueError: on bad shapes, dtypes or non-finite maps, or if the maps
            sample outside ``ideal_image`` (by more than half a pixel), which
            usually means it was rendered without the padding.
    """
    import cv2  # local import: the rest of the module is numpy-only

    img = np.asarray(ideal_image)
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        raise ValueError(
            f"ideal_image must have dtype uint8, uint16 or float32, "
            f"got {img.dtype}"
        )
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (1, 3, 4))):
        raise ValueError(
            "ideal_image must have shape (H, W) or (H, W, C) with C in "
            f"(1, 3, 4), got shape {img.shape}"
        )
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise ValueError(f"ideal_image is empty, shape {img.shape}")
    maps = []
    for name, m in (("map_x", map_x), ("map_y", map_y)):
        m = _numeric_array(m, name)
        if m.ndim != 2 or m.size == 0:
            raise ValueError(
                f"{name} must be a non-empty 2-D array, got shape {m.shape}"
            )
        if not np.isfinite(m).all():
            raise ValueError(f"{name} contains non-finite values")
        maps.append(np.ascontiguousarray(m, dtype=np.float32))
    mx, my = maps
    if mx.shape != my.shape:
        raise ValueError(
            f"map_x and map_y must have the same shape, got {mx.shape} and "
            f"{my.shape}"
        )
    h_ideal, w_ideal = img.shape[:2]
    for name, m, size in (("map_x", mx, w_ideal), ("map_y", my, h_ideal)):
        lo, hi = float(m.min()), float(m.max())
        if lo < -0.5 or hi > size - 0.5:
            raise ValueError(
                f"{name} samples [{lo:.3f}, {hi:.3f}] but ideal_image spans "
                f"only [-0.5, {size - 0.5}] along that axis (shape "
                f"{img.shape}); render it with distortion_remap's padding"
            )
    out = cv2.remap(np.ascontiguousarray(img), mx, my, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    if img.ndim == 3 and out.ndim == 2:
        out = out[:, :, None]
    return out
