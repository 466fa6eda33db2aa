"""Hand-eye calibration: seed 000's touched points (eq 16-22) and AX = XB by Tsai and Lenz (seed 001).

Pure numpy/scipy/OpenCV; no Drake. Frames (Drake monogram notation, ``X_AB`` the pose of B in A,
``p_AQ = X_AB p_BQ``):

    A  arm base                  E  flange            G  tool (suction-cup face)
    L  left camera (the "two-camera frame" of seed 000)       C  the camera used for AX = XB
    K  calibration board / marker

Touched points (seed 000 eq 16-22)
    At least 4 non-coplanar points Q are reconstructed by the stereo pair, ``p_LQ`` (eq 16), and touched by
    the tool tip, ``p_AQ`` from the arm's kinematics (eq 17). ``p_AQ = X_AL p_LQ`` (eq 18-19) is linear in the
    12 entries of ``[R_AL | p_AL]`` (eq 20-21), solved by least squares; the 3x3 part is then projected onto
    SO(3) and ``p_AL`` re-fitted for that rotation. Eye-to-hand, ``X_AL`` is the answer. Eye-in-hand, the
    cameras ride on the tool and were held at one pose ``X_AG`` (from kinematics) while reconstructing, so
    ``X_GL = X_GA X_AL = inv(X_AG) X_AL`` (eq 22, the seed's ``T_L T = T_0 T  0_L T``); pass the flange pose
    ``X_AE`` instead to get ``X_EL``. The Kabsch/Umeyama SVD solution (the least-squares rigid fit) is offered
    beside it.

AX = XB (Tsai and Lenz 1989)
    Robot flange poses ``X_AE_i`` and board poses in the camera ``X_CK_i`` at n >= 3 stations.
    Eye-in-hand (camera on the flange, board fixed in the cell): ``X_AK = X_AE_i X_EC X_CK_i`` is the same for
    every i, so for stations i, j, ``A X = X B`` with ``A = inv(X_AE_j) X_AE_i``, ``B = X_CK_j inv(X_CK_i)``,
    ``X = X_EC``. Eye-to-hand (camera fixed, board on the flange): ``X_EK = inv(X_AE_i) X_AC X_CK_i`` is
    constant, giving the same equation with ``A = X_AE_j inv(X_AE_i)`` and ``X = X_AC``. These are the
    conventions of ``cv2.calibrateHandEye`` (its gripper2base is ``X_AE``; for eye-to-hand it is given
    ``inv(X_AE)``).

Chain closure
    A real-data check needs no ground truth: with a good X the constant end of the chain (``X_AK`` eye-in-hand,
    ``X_EK`` eye-to-hand) inferred from each station agrees. :func:`chain_closure` reports the RMS distance of
    its per-station translations from their mean and the RMS angle of its rotations from their chordal mean.
    :func:`diagnose_closure` compares them with what real data give (``calibrate_hand_eye_tsai(...,
    check_closure=True)`` raises when they are far beyond), and names the likely cause: poses that close under the
    other setup, or with the robot or target poses inverted, or with the target's translations in another unit.
    Inverting both the robot and the target poses is not reliably detected: the chain then closes exactly, with X
    and the fixed pose exchanged (``X_AK`` is returned as ``X_EC``, ``X_EK`` as ``X_AC``); only the noise weighs
    differently in the least squares.

Degenerate input raises :class:`~eyehand.vision.calibration.camera.CalibrationError` (a ValueError) naming the
problem: fewer than 4 or coplanar touched points; fewer than 3 stations, no two motions rotating by at least
``min_rotation_deg`` (pure translations), or motions whose rotation axes are all parallel (Tsai-Lenz needs two
motions with non-parallel axes, which takes at least 3 stations).
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
from pathlib import Path

import cv2
import numpy as np

from eyehand.vision.calibration.camera import CalibrationError, _node_matrix, _read_storage
from eyehand.vision.se3 import invert_pose, mean_rotation, pose_matrix, project_to_so3, rotation_angle_deg, skew

__all__ = [
    "RigidFit",
    "HandEyeCalibration",
    "fit_rigid_linear",
    "fit_rigid_kabsch",
    "calibrate_hand_eye_touched_points",
    "motion_pairs",
    "solve_ax_xb_tsai",
    "calibrate_hand_eye_tsai",
    "chain_closure",
    "ClosureDiagnosis",
    "diagnose_closure",
    "load_poses",
    "hand_eye_storage_fields",
    "hand_eye_from_storage",
]

SETUPS = ("eye-in-hand", "eye-to-hand")
# Touched points within this fraction of their extent from a plane count as coplanar: the linear solve of
# eq 21 then amplifies measurement noise along the plane normal by more than 1 / ratio = 100 times.
MIN_THICKNESS_RATIO = 0.01
# Points within this fraction of their extent from a line count as collinear (Kabsch needs a plane).
MIN_WIDTH_RATIO = 1e-3
# A motion rotating less than this is a pure translation for Tsai-Lenz: its axis is noise.
MIN_ROTATION_DEG = 1.0
# Motions whose rotation axes all lie within this angle of each other count as parallel (X's rotation about
# the common axis is then undetermined and its translation along it too).
MIN_AXIS_SPREAD_DEG = 2.0
_RIGID_ATOL = 1e-6
# Chain closure (diagnose_closure): the poses do not close when the translation spread exceeds this fraction of the
# mean camera-to-target distance |p_CK|, or the rotation spread exceeds MAX_SPREAD_DEG. Measured (the RMS spreads of
# calibrate_hand_eye_tsai with pairs "all", on tests/data/camodocal_handeye and the poses of the rendered runs):
#   right convention: camodocal's 42 real pairs 0.80% (6.6 mm at 0.82 m), 4.0 deg; its first and last 21 pairs
#     0.49% / 1.7 deg and 1.18% / 5.1 deg; the rendered calibrate-eye-in-hand and -eye-to-hand runs 0.04-0.05%,
#     0.05-0.08 deg;
#   wrong convention (the other setup, the robot or the target poses inverted), same data: 26-45%, 24-34 deg;
#   camodocal with the robot poses in mm and the target's in m: 18851%; the reverse: 18.7% (rotations 4.0 deg).
# 5% and 10 deg sit between: 4x above the worst right-convention translation (1.18%) and 4-5x below the smallest
# wrong ones (18.7%, 26%), 2x either way in rotation (5.1 and 24 deg). Both files inverted is the same chain with X
# and the fixed pose exchanged (see diagnose_closure), which no limit can tell from the right reading: 2.8-8.8% and
# 1.7-5.5 deg on camodocal and its halves (caught on the whole set and its last half), 0.10-0.14% on the rendered runs.
MAX_SPREAD_RATIO = 0.05
MAX_SPREAD_DEG = 10.0
# A fitted scale of the target's translations outside [1 / 2, 2] points at mixed length units (camodocal: 0.95).
_UNIT_SCALE_LIMIT = 2.0


# --------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------


def _points3(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name}: must be a numeric (N, 3) array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CalibrationError(f"{name}: must have shape (N, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        rows = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        raise CalibrationError(f"{name}: contains NaN or inf (rows {list(map(int, rows[:5]))})")
    return arr


def _poses(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name}: must be a sequence of 4x4 poses ({exc})") from None
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise CalibrationError(f"{name}: must have shape (n, 4, 4), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1))
        raise CalibrationError(f"{name}: contains NaN or inf (poses {list(map(int, bad[:5]))})")
    for i, X in enumerate(arr):
        R = X[:3, :3]
        if (np.abs(X[3] - [0, 0, 0, 1]).max() > _RIGID_ATOL or np.abs(R.T @ R - np.eye(3)).max() > _RIGID_ATOL
                or np.linalg.det(R) <= 0):
            raise CalibrationError(f"{name}[{i}]: not a rigid transform (rotation block not orthonormal with "
                                   f"det +1, or last row not [0, 0, 0, 1])")
    return arr


def _setup(value: str) -> str:
    v = str(value).replace("_", "-")
    if v not in SETUPS:
        raise CalibrationError(f"setup: must be one of {', '.join(SETUPS)}, got {value!r}")
    return v


# --------------------------------------------------------------------------
# Touched points
# --------------------------------------------------------------------------


@dc.dataclass(frozen=True)
class RigidFit:
    """A rigid transform fitted to point pairs, ``p_AQ ~ X_AB p_BQ``.

    Attributes:
        X_AB: 4x4 fitted pose.
        rms: RMS residual ``|X_AB p_BQ - p_AQ|`` (units of the points).
        max: largest residual.
        M_linear: for the linear method, the 3x4 least-squares ``[R | p]`` of seed eq 21 before the rotation
            was projected onto SO(3); None for Kabsch.
    """

    X_AB: np.ndarray
    rms: float
    max: float
    M_linear: np.ndarray | None = None


def _shape_ratios(p: np.ndarray) -> np.ndarray:
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return s / s[0] if s[0] > 0 else np.zeros(3)


def _pairs(p_BQ, p_AQ, names, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    b, a = _points3(p_BQ, names[0]), _points3(p_AQ, names[1])
    if len(a) != len(b):
        raise CalibrationError(f"{names[1]}: {len(a)} points but {names[0]} has {len(b)}")
    if len(b) < min_points:
        raise CalibrationError(f"{names[0]}: need at least {min_points} non-coplanar touched points (seed eq 16-21),"
                               f" got {len(b)}")
    return b, a


def _fit_result(X: np.ndarray, b: np.ndarray, a: np.ndarray, M=None) -> RigidFit:
    r = np.linalg.norm(b @ X[:3, :3].T + X[:3, 3] - a, axis=1)
    return RigidFit(X_AB=X, rms=float(np.sqrt(np.mean(r * r))), max=float(r.max()), M_linear=M)


def fit_rigid_linear(p_BQ, p_AQ, *, names=("p_BQ", "p_AQ")) -> RigidFit:
    """Seed 000 eq 18-21: least squares for the 12 entries of ``[R | p]``, then R projected onto SO(3).

    Each point gives ``[x y z 1] [r1; r2; r3; p] = p_AQ`` per coordinate (eq 21), so the three rows of
    ``[R | p]`` share one N x 4 design matrix ``[p_BQ 1]``, which has full rank only for >= 4 non-coplanar
    points. The 3x3 block is then replaced by the nearest rotation (SVD) and ``p`` re-fitted for it as
    ``mean(p_AQ) - R mean(p_BQ)``.

    Args:
        p_BQ: (N, 3) points in frame B (e.g. the left camera L, from stereo).
        p_AQ: (N, 3) the same points in frame A (e.g. the arm base, touched by the tool tip).
        names: argument names for error messages.

    Returns:
        RigidFit with X_AB.

    Raises:
        CalibrationError: fewer than 4 points, coplanar points, shapes or NaN.
    """
    b, a = _pairs(p_BQ, p_AQ, names, 4)
    ratios = _shape_ratios(b)
    if ratios[2] < MIN_THICKNESS_RATIO:
        raise CalibrationError(
            f"{names[0]}: the touched points are coplanar (their thickness is {ratios[2]:.2g} of their extent, "
            f"below {MIN_THICKNESS_RATIO}): seed eq 21 needs >= 4 non-coplanar points; add points off the plane")
    D = np.column_stack((b, np.ones(len(b))))
    M = np.linalg.lstsq(D, a, rcond=None)[0].T  # 3 x 4 = [R | p]
    R = project_to_so3(M[:, :3])
    return _fit_result(pose_matrix(R, a.mean(axis=0) - R @ b.mean(axis=0)), b, a, M)


def fit_rigid_kabsch(p_BQ, p_AQ, *, names=("p_BQ", "p_AQ")) -> RigidFit:
    """The least-squares rigid transform (Kabsch / Umeyama without scale) by SVD of the cross-covariance.

    Needs >= 3 non-collinear points (coplanar points are fine here).

    Returns:
        RigidFit with X_AB.
    """
    b, a = _pairs(p_BQ, p_AQ, names, 3)
    if _shape_ratios(b)[1] < MIN_WIDTH_RATIO:
        raise CalibrationError(f"{names[0]}: the points are collinear: the rotation about their line is undetermined")
    cb, ca = b.mean(axis=0), a.mean(axis=0)
    R = project_to_so3((a - ca).T @ (b - cb))
    return _fit_result(pose_matrix(R, ca - R @ cb), b, a)


@dc.dataclass(frozen=True)
class HandEyeCalibration:
    """A hand-eye result.

    Attributes:
        X: 4x4 hand-eye pose, named by ``name``: ``X_EC`` (AX = XB eye-in-hand), ``X_AC`` (AX = XB
            eye-to-hand), ``X_AL`` (touched points eye-to-hand), ``X_GL`` or ``X_EL`` (touched points
            eye-in-hand). Translations in the units of the input (metres for robots).
        name: the monogram name of X.
        setup: "eye-in-hand" or "eye-to-hand".
        method: "tsai-lenz", "touched-points-linear" or "touched-points-kabsch".
        X_fixed: the other constant of the problem: ``X_AK`` (board in base, AX = XB eye-in-hand), ``X_EK``
            (board on the flange, AX = XB eye-to-hand), or ``X_AL`` at the fixed pose (touched points
            eye-in-hand); None otherwise.
        fixed_name: its monogram name ("" when None).
        spread_translation: AX = XB chain closure, RMS translation spread of X_fixed over stations; touched
            points, the RMS fit residual (input units).
        spread_rotation_deg: AX = XB chain closure, RMS rotation spread (deg); 0 for touched points.
        n: number of stations (AX = XB) or touched points.
    """

    X: np.ndarray
    name: str
    setup: str
    method: str
    X_fixed: np.ndarray | None = None
    fixed_name: str = ""
    spread_translation: float = 0.0
    spread_rotation_deg: float = 0.0
    n: int = 0


def calibrate_hand_eye_touched_points(p_LQ, p_AQ, *, setup: str, X_AG=None, method: str = "linear",
                                      tool_frame: str = "G") -> HandEyeCalibration:
    """Seed 000's hand-eye procedure from >= 4 non-coplanar touched points (eq 16-22).

    Args:
        p_LQ: (N, 3) points reconstructed by the stereo pair, in the left camera frame (eq 16).
        p_AQ: (N, 3) the same points touched by the tool tip, in the arm base frame (eq 17).
        setup: "eye-to-hand" (returns X_AL) or "eye-in-hand" (returns X_GL = inv(X_AG) X_AL, eq 22).
        X_AG: eye-in-hand, 4x4 pose of the tool (or flange) in the base while the cameras reconstructed the
            points (from kinematics).
        method: "linear" (seed eq 21 with SO(3) projection) or "kabsch" (least-squares rigid fit).
        tool_frame: letter of the frame X_AG locates: "G" (tool) or "E" (flange); names the result.

    Returns:
        HandEyeCalibration; ``spread_translation`` is the RMS point residual of the fit.

    Raises:
        CalibrationError: fewer than 4 or coplanar points (linear), collinear points (kabsch), NaN, shapes,
            a missing X_AG for eye-in-hand, an unknown method or setup.
    """
    setup = _setup(setup)
    names = ("p_LQ", "p_AQ")
    if method == "linear":
        fit = fit_rigid_linear(p_LQ, p_AQ, names=names)
    elif method == "kabsch":
        fit = fit_rigid_kabsch(p_LQ, p_AQ, names=names)
    else:
        raise CalibrationError(f"method: must be 'linear' or 'kabsch', got {method!r}")
    label = f"touched-points-{method}"
    n = len(np.asarray(p_LQ))
    if setup == "eye-to-hand":
        return HandEyeCalibration(X=fit.X_AB, name="X_AL", setup=setup, method=label, spread_translation=fit.rms,
                                  n=n)
    if X_AG is None:
        raise CalibrationError("X_AG: eye-in-hand needs the tool pose at which the cameras saw the points (eq 22)")
    X_AG = _poses([X_AG], "X_AG")[0]
    return HandEyeCalibration(X=invert_pose(X_AG) @ fit.X_AB, name=f"X_{tool_frame}L", setup=setup, method=label,
                              X_fixed=fit.X_AB, fixed_name="X_AL", spread_translation=fit.rms, n=n)


# --------------------------------------------------------------------------
# AX = XB, Tsai and Lenz
# --------------------------------------------------------------------------


_SYM_INDEX = {(0, 1): 0, (0, 2): 1, (1, 2): 2}  # position of R_ij + R_ji in _quaternions' `sym`


def _quaternions(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations -> (n, 4) unit quaternions (w, x, y, z) with w >= 0, i.e. angles in [0, 180] deg.

    Shepperd's method, vectorised: each rotation uses the largest of 1 + trace, 1 + 2 R_ii - trace, which
    keeps the square root away from 0 (accurate near 180 deg, where the skew part of R vanishes).
    """
    R = np.asarray(R, float).reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.stack((tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]), axis=1)
    k = np.argmax(np.column_stack((tr, 2 * d[:, 1:] - tr[:, None])), axis=1)
    q = np.empty((len(R), 4))
    skew = np.stack((R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]), axis=1)
    sym = np.stack((R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]), axis=1)
    for case in range(4):
        m = k == case
        if not m.any():
            continue
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])  # 4 w
            q[m] = np.column_stack((s / 4, skew[m] / s[:, None]))
            continue
        i = case - 1
        s = 2.0 * np.sqrt(1.0 + 2 * d[m, case] - tr[m])  # 4 q_i
        qi = np.empty((m.sum(), 4))
        qi[:, 0] = skew[m, i] / s
        qi[:, 1 + i] = s / 4
        for j in {0, 1, 2} - {i}:
            qi[:, 1 + j] = sym[m, _SYM_INDEX[min(i, j), max(i, j)]] / s  # (R_ij + R_ji) / (4 q_i) = q_j
        q[m] = qi
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _modified_rodrigues(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) -> (n, 3) Tsai's ``P = 2 sin(theta / 2) n`` (twice the quaternion's vector part), theta <= pi."""
    return 2.0 * _quaternions(R)[:, 1:]


def motion_pairs(X_AE, X_CK, *, setup: str, pairs: str = "all") -> tuple[np.ndarray, np.ndarray]:
    """The motions (A, B) of ``A X = X B`` from stations (see the module docstring for the conventions).

    Args:
        X_AE: (n, 4, 4) flange poses in the base.
        X_CK: (n, 4, 4) board poses in the camera.
        setup: "eye-in-hand" or "eye-to-hand".
        pairs: "all" (every pair i < j, as cv2.calibrateHandEye) or "consecutive" (i, i + 1).

    Returns:
        (A, B), each (m, 4, 4).
    """
    setup = _setup(setup)
    X_AE, X_CK = _poses(X_AE, "X_AE"), _poses(X_CK, "X_CK")
    if len(X_AE) != len(X_CK):
        raise CalibrationError(f"X_CK: {len(X_CK)} poses but X_AE has {len(X_AE)}")
    if pairs == "all":
        ij = [(i, j) for i in range(len(X_AE)) for j in range(i + 1, len(X_AE))]
    elif pairs == "consecutive":
        ij = [(i, i + 1) for i in range(len(X_AE) - 1)]
    else:
        raise CalibrationError(f"pairs: must be 'all' or 'consecutive', got {pairs!r}")
    G = X_AE if setup == "eye-in-hand" else np.array([invert_pose(X) for X in X_AE])
    Ginv = np.array([invert_pose(X) for X in G])
    Cinv = np.array([invert_pose(X) for X in X_CK])
    A = np.array([Ginv[j] @ G[i] for i, j in ij]).reshape(-1, 4, 4)
    B = np.array([X_CK[j] @ Cinv[i] for i, j in ij]).reshape(-1, 4, 4)
    return A, B


def _check_motions(A: np.ndarray, min_rotation_deg: float, min_axis_spread_deg: float) -> None:
    q = _quaternions(A[:, :3, :3])
    angles = np.degrees(2.0 * np.arctan2(np.linalg.norm(q[:, 1:], axis=1), q[:, 0]))
    big = angles >= min_rotation_deg
    if big.sum() < 2:
        raise CalibrationError(
            f"motions are (nearly) pure translations: only {int(big.sum())} of {len(A)} robot motions rotate by "
            f">= {min_rotation_deg} deg (largest {angles.max(initial=0.0):.3g} deg); AX = XB needs two motions with "
            "rotations about non-parallel axes")
    axes = q[big, 1:] / np.linalg.norm(q[big, 1:], axis=1, keepdims=True)
    # For axes n_k, the second eigenvalue of mean(n n^T) is sin^2(phi / 2) for two axes phi apart.
    lam = np.linalg.eigvalsh(axes.T @ axes / len(axes))[1]
    spread = math.degrees(2.0 * math.asin(math.sqrt(max(lam, 0.0))))
    if spread < min_axis_spread_deg:
        raise CalibrationError(
            f"motions rotate about parallel axes (axis spread {spread:.3g} deg, below {min_axis_spread_deg} deg): "
            "the rotation of X about that axis is undetermined; rotate the robot about at least two different "
            "axes")


def _tsai_rotation(RA: np.ndarray, RB: np.ndarray) -> np.ndarray:
    PA, PB = _modified_rodrigues(RA), _modified_rodrigues(RB)
    # skew(P_A + P_B) P' = P_B - P_A, with P' = P_X / sqrt(4 - |P_X|^2) (Tsai-Lenz eq 12).
    Pp = np.linalg.lstsq(skew(PA + PB).reshape(-1, 3), (PB - PA).ravel(), rcond=None)[0]
    P = 2.0 * Pp / math.sqrt(1.0 + Pp @ Pp)
    n2 = P @ P
    R = (1.0 - n2 / 2.0) * np.eye(3) + 0.5 * (np.outer(P, P) + math.sqrt(max(4.0 - n2, 0.0)) * skew(P))
    return project_to_so3(R)


def solve_ax_xb_tsai(A, B, *, recentre: bool = True, min_rotation_deg: float = MIN_ROTATION_DEG,
                     min_axis_spread_deg: float = MIN_AXIS_SPREAD_DEG) -> np.ndarray:
    """Solves ``A_k X = X B_k`` for a rigid X by Tsai and Lenz's two-step method.

    Rotation: with ``P = 2 sin(theta / 2) n`` of each rotation, ``skew(P_A + P_B) P' = P_B - P_A`` is linear in
    ``P' = P_X / sqrt(4 - |P_X|^2)``, solved by least squares over all motions. Translation:
    ``(R_A - I) t_X = R_X t_B - t_A``, least squares. ``P'`` is ``tan(theta_X / 2) n_X``, which grows without
    bound as theta_X nears 180 deg (a camera facing back at the robot, common eye-to-hand), where the solve
    loses accuracy; ``recentre`` repeats the rotation step on ``A' = R0^T A R0`` with the first estimate R0,
    so that the remaining rotation is small, and composes the two (``recentre=False`` is the method as
    published).

    The published method is not OpenCV's TSAI to the digit. Both give the exact X on noise-free data, and on the
    rendered calibrate-eye-in-hand / -eye-to-hand runs (20 stations, 0.05-0.08 deg spread) ``recentre=False``
    and ``cv2.calibrateHandEye(..., CALIB_HAND_EYE_TSAI)`` agree to 0.001 deg and 0.008 mm; but on camodocal's 42
    real pose pairs, whose motions rotate by up to 179 deg, they differ by 9.7 deg and 30 mm (its first 21 pairs
    0.10 deg and 0.5 mm, its last 21 12.9 deg and 31 mm). Leaving out the motions that rotate by more than 120 deg
    brings them within 0.05 deg and 0.5 mm there. The default (re-centred) agrees with OpenCV's HORAUD: to 3e-8
    deg and 7e-8 mm on the rendered runs, to 0.15 deg and 0.4 mm on camodocal's pairs (0.0005 deg and 0.002 mm
    on the first 21, 0.31 deg and 0.7 mm on the last 21), and it closes the chain of camodocal's pairs to 6.6
    mm, against 127 mm for ``recentre=False``, 23 mm for OpenCV's TSAI and 6.7 mm for its HORAUD.

    Args:
        A: (m, 4, 4) motions of the robot side.
        B: (m, 4, 4) motions of the camera side.
        recentre: do the second, re-centred rotation step.
        min_rotation_deg: motions rotating less count as pure translations.
        min_axis_spread_deg: smallest spread of rotation axes accepted.

    Returns:
        4x4 X.

    Raises:
        CalibrationError: fewer than 2 motions, pure translations, parallel rotation axes, shapes, NaN.
    """
    A, B = _poses(A, "A"), _poses(B, "B")
    if len(A) != len(B):
        raise CalibrationError(f"B: {len(B)} motions but A has {len(A)}")
    if len(A) < 2:
        raise CalibrationError(f"A: AX = XB needs >= 2 motions (>= 3 stations), got {len(A)}")
    _check_motions(A, min_rotation_deg, min_axis_spread_deg)
    RA, RB = A[:, :3, :3], B[:, :3, :3]
    R = _tsai_rotation(RA, RB)
    if recentre:
        # A X = X B with X = X0 X': (X0^-1 A X0) X' = X' B; rotation part only.
        R = project_to_so3(R @ _tsai_rotation(np.einsum("ji,njk,kl->nil", R, RA, R), RB))
    C = (RA - np.eye(3)).reshape(-1, 3)
    d = (np.einsum("ij,nj->ni", R, B[:, :3, 3]) - A[:, :3, 3]).ravel()
    t = np.linalg.lstsq(C, d, rcond=None)[0]
    return pose_matrix(R, t)


def chain_closure(X_AE, X_CK, X, *, setup: str) -> tuple[np.ndarray, float, float]:
    """How well a hand-eye X closes the pose chain over all stations (no ground truth needed).

    Eye-in-hand, ``X_AK_i = X_AE_i X X_CK_i`` (board in base); eye-to-hand, ``X_EK_i = inv(X_AE_i) X X_CK_i``
    (board on the flange). Both should be one constant pose.

    Args:
        X_AE: (n, 4, 4) flange poses in the base.
        X_CK: (n, 4, 4) board poses in the camera.
        X: 4x4 hand-eye pose (X_EC eye-in-hand, X_AC eye-to-hand).
        setup: "eye-in-hand" or "eye-to-hand".

    Returns:
        (X_mean, translation_spread, rotation_spread_deg): the mean constant pose (chordal mean rotation,
        mean translation), the RMS distance of the per-station translations from the mean (input units), and
        the RMS angle of the per-station rotations from the mean rotation (deg).
    """
    setup = _setup(setup)
    X_AE, X_CK = _poses(X_AE, "X_AE"), _poses(X_CK, "X_CK")
    X = _poses([X], "X")[0]
    if len(X_AE) != len(X_CK):
        raise CalibrationError(f"X_CK: {len(X_CK)} poses but X_AE has {len(X_AE)}")
    G = X_AE if setup == "eye-in-hand" else np.array([invert_pose(T) for T in X_AE])
    chain = np.einsum("nij,jk,nkl->nil", G, X, X_CK)
    R_mean = mean_rotation(chain[:, :3, :3])
    p = chain[:, :3, 3]
    p_mean = p.mean(axis=0)
    trans = float(np.sqrt(np.mean(np.sum((p - p_mean) ** 2, axis=1))))
    rot = float(np.sqrt(np.mean([rotation_angle_deg(R_mean.T @ R) ** 2 for R in chain[:, :3, :3]])))
    return pose_matrix(R_mean, p_mean), trans, rot


def calibrate_hand_eye_tsai(X_AE, X_CK, *, setup: str, pairs: str = "all", recentre: bool = True,
                            min_rotation_deg: float = MIN_ROTATION_DEG,
                            min_axis_spread_deg: float = MIN_AXIS_SPREAD_DEG,
                            check_closure: bool = False) -> HandEyeCalibration:
    """Hand-eye calibration by AX = XB (Tsai-Lenz) from robot and board poses at >= 3 stations.

    Args:
        X_AE: (n, 4, 4) flange poses in the base (kinematics), n >= 3.
        X_CK: (n, 4, 4) board poses in the camera (e.g. from
            :func:`~eyehand.vision.calibration.camera.estimate_board_pose`).
        setup: "eye-in-hand" (camera on the flange: returns X_EC) or "eye-to-hand" (camera fixed, board on the
            flange: returns X_AC).
        pairs: "all" station pairs (as OpenCV) or "consecutive" ones.
        recentre: see :func:`solve_ax_xb_tsai`.
        min_rotation_deg: see :func:`solve_ax_xb_tsai`.
        min_axis_spread_deg: see :func:`solve_ax_xb_tsai`.
        check_closure: raise when the poses do not close the chain (see :func:`diagnose_closure`).

    Returns:
        HandEyeCalibration with X, the mean constant pose (X_AK or X_EK) and the chain closure spreads.

    Raises:
        CalibrationError: fewer than 3 stations, pure translations, parallel axes, shapes, NaN, non-rigid poses;
            with ``check_closure``, poses that do not close (the message starts with the input at fault,
            "setup: ", "X_AE: " or "X_CK: ", and names the likely cause).
    """
    setup = _setup(setup)
    X_AE, X_CK = _poses(X_AE, "X_AE"), _poses(X_CK, "X_CK")
    if len(X_AE) != len(X_CK):
        raise CalibrationError(f"X_CK: {len(X_CK)} poses but X_AE has {len(X_AE)}")
    if len(X_AE) < 3:
        raise CalibrationError(f"X_AE: AX = XB needs >= 3 stations (2 motions with non-parallel rotation axes), "
                               f"got {len(X_AE)}")
    A, B = motion_pairs(X_AE, X_CK, setup=setup, pairs=pairs)
    X = solve_ax_xb_tsai(A, B, recentre=recentre, min_rotation_deg=min_rotation_deg,
                         min_axis_spread_deg=min_axis_spread_deg)
    X_fixed, trans, rot = chain_closure(X_AE, X_CK, X, setup=setup)
    eye_in_hand = setup == "eye-in-hand"
    result = HandEyeCalibration(X=X, name="X_EC" if eye_in_hand else "X_AC", setup=setup, method="tsai-lenz",
                                X_fixed=X_fixed, fixed_name="X_AK" if eye_in_hand else "X_EK",
                                spread_translation=trans, spread_rotation_deg=rot, n=len(X_AE))
    if check_closure:
        diagnosis = diagnose_closure(X_AE, X_CK, result, pairs=pairs)
        if not diagnosis.closes:
            raise CalibrationError(f"{diagnosis.field}: {diagnosis.message}")
    return result


@dc.dataclass(frozen=True)
class ClosureDiagnosis:
    """Whether a hand-eye result closes its pose chain as real data do, and if not, the likely cause.

    Attributes:
        closes: both spreads are within the limits.
        spread_ratio: the translation spread over the mean camera-to-target distance ``|p_CK|`` (unit-free).
        spread_rotation_deg: the rotation spread (deg).
        field: when it does not close, the input most likely at fault: "setup", "X_AE" or "X_CK"; else "".
        message: when it does not close, the spreads, the limits and what closes instead; else "".
    """

    closes: bool
    spread_ratio: float
    spread_rotation_deg: float
    field: str = ""
    message: str = ""


def _spread_ratio(result: HandEyeCalibration, X_CK: np.ndarray) -> float:
    distance = float(np.mean(np.linalg.norm(X_CK[:, :3, 3], axis=1)))
    return result.spread_translation / distance if distance > 0 else math.inf


def _target_scale(X_AE: np.ndarray, X_CK: np.ndarray, result: HandEyeCalibration, pairs: str) -> float:
    """The factor s on the target's translations that best fits ``(R_A - I) t_X = s R_X t_B - t_A`` (least squares,
    the rotation R_X of ``result``): 1 when both files use one length unit, 1000 for robot mm and target m."""
    A, B = motion_pairs(X_AE, X_CK, setup=result.setup, pairs=pairs)
    M = np.column_stack(((A[:, :3, :3] - np.eye(3)).reshape(-1, 3),
                         -np.einsum("ij,nj->ni", result.X[:3, :3], B[:, :3, 3]).reshape(-1, 1)))
    return float(np.linalg.lstsq(M, -A[:, :3, 3].ravel(), rcond=None)[0][3])


def diagnose_closure(X_AE, X_CK, result: HandEyeCalibration, *, pairs: str = "all",
                     max_spread_ratio: float = MAX_SPREAD_RATIO,
                     max_spread_deg: float = MAX_SPREAD_DEG) -> ClosureDiagnosis:
    """Whether an AX = XB result closes the pose chain as real data do; if not, the likely cause.

    The chain does not close when its translation spread exceeds ``max_spread_ratio`` of the mean
    camera-to-target distance or its rotation spread ``max_spread_deg`` (see MAX_SPREAD_RATIO for the figures
    behind the defaults). The poses are then solved again under the other interpretations: the other setup, which
    is the same equation as the robot poses inverted (``X_EA`` given for ``X_AE``), the target poses inverted
    (``X_KC`` for ``X_CK``), and both inverted; those that close are named with their spreads. (Inverting one file
    or the other gives the same equation with X and the fixed pose exchanged, and so does inverting both against
    inverting none: the closure cannot tell which file holds the inverse, and the two readings' spreads differ only
    by how Tsai-Lenz's least squares weight the noise.) When none closes but the rotations do, the target's
    translations are fitted with a scale factor, which points at mixed length units when far from 1.

    Args:
        X_AE: (n, 4, 4) the robot poses given to :func:`calibrate_hand_eye_tsai`.
        X_CK: (n, 4, 4) the target poses given to it.
        result: its result.
        pairs: the ``pairs`` it was given.
        max_spread_ratio: largest translation spread accepted, as a fraction of the mean ``|p_CK|``.
        max_spread_deg: largest rotation spread accepted (deg).

    Returns:
        ClosureDiagnosis.
    """
    X_AE, X_CK = _poses(X_AE, "X_AE"), _poses(X_CK, "X_CK")
    ratio, rot = _spread_ratio(result, X_CK), result.spread_rotation_deg

    def closes(r: float, deg: float) -> bool:
        return r <= max_spread_ratio and deg <= max_spread_deg

    if closes(ratio, rot):
        return ClosureDiagnosis(True, ratio, rot)
    distance = float(np.mean(np.linalg.norm(X_CK[:, :3, 3], axis=1)))
    head = (f"the poses do not close the chain of {result.fixed_name} ({result.setup}): its spread is "
            f"{result.spread_translation:.3g} pose units ({100 * ratio:.3g}% of the mean camera-target distance "
            f"{distance:.3g}) and {rot:.3g} deg RMS over the stations, beyond {100 * max_spread_ratio:g}% and "
            f"{max_spread_deg:g} deg")
    other = "eye-in-hand" if result.setup == "eye-to-hand" else "eye-to-hand"
    X_EA, X_KC = (np.array([invert_pose(X) for X in Xs]) for Xs in (X_AE, X_CK))
    readings = (("setup", f"setup {other} (the same as the robot poses inverted, X_EA given for X_AE)", X_AE, X_CK,
                 other),
                ("X_CK", "the target poses inverted (X_KC given for X_CK)", X_AE, X_KC, result.setup),
                ("X_AE", "both the robot and the target poses inverted", X_EA, X_KC, result.setup))
    closing = []
    for field, label, a, c, setup in readings:
        try:
            alt = calibrate_hand_eye_tsai(a, c, setup=setup, pairs=pairs)
        except CalibrationError:
            continue
        r = _spread_ratio(alt, c)
        if closes(r, alt.spread_rotation_deg):
            closing.append((field, f"{label}: spread {alt.spread_translation:.3g} ({100 * r:.2g}%) and "
                                   f"{alt.spread_rotation_deg:.2g} deg"))
    if closing:
        return ClosureDiagnosis(False, ratio, rot, closing[0][0], head + "; they close with " + ", or with ".join(
            text for _, text in closing) + ": check the setup and which file holds an inverse")
    if rot <= max_spread_deg:
        scale = _target_scale(X_AE, X_CK, result, pairs)
        if not 1 / _UNIT_SCALE_LIMIT <= abs(scale) <= _UNIT_SCALE_LIMIT:
            return ClosureDiagnosis(False, ratio, rot, "X_CK", head + (
                f"; the rotations close but the translations fit only with the target's multiplied by {scale:.3g}: "
                "are the two files in different length units (e.g. robot poses in mm, target poses in m)?"))
    return ClosureDiagnosis(False, ratio, rot, "X_AE", head + (
        "; no other setup or inversion closes them either: check that both files list the same stations in the "
        "same order, with the frames this command expects"))


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------


def hand_eye_storage_fields(result: HandEyeCalibration) -> dict:
    """The FileStorage fields of a hand-eye result (used by calibration.save_calibration)."""
    fields = {"calibration_type": "hand_eye", "setup": result.setup, "method": result.method, result.name: result.X}
    if result.X_fixed is not None:
        fields[result.fixed_name] = result.X_fixed
    fields.update({"spread_translation": result.spread_translation,
                   "spread_rotation_deg": result.spread_rotation_deg, "n": int(result.n)})
    return fields


_NAMES = ("X_EC", "X_AC", "X_AL", "X_GL", "X_EL")
_FIXED = ("X_AK", "X_EK", "X_AL")


def hand_eye_from_storage(fs: cv2.FileStorage, path) -> HandEyeCalibration:
    """Reads a hand-eye result from an open FileStorage (see hand_eye_storage_fields)."""
    setup = _setup(fs.getNode("setup").string())
    method = fs.getNode("method").string()
    found = [k for k in _NAMES if not fs.getNode(k).empty()]
    if method.startswith("touched") and setup == "eye-in-hand":
        found = [k for k in found if k != "X_AL"]
    if not found:
        raise CalibrationError(f"X: none of {', '.join(_NAMES)} in {path}")
    name = found[0]
    fixed = [k for k in _FIXED if k != name and not fs.getNode(k).empty()]
    return HandEyeCalibration(
        X=_node_matrix(fs, name, path, (4, 4)), name=name, setup=setup, method=method,
        X_fixed=_node_matrix(fs, fixed[0], path, (4, 4)) if fixed else None, fixed_name=fixed[0] if fixed else "",
        spread_translation=float(fs.getNode("spread_translation").real()),
        spread_rotation_deg=float(fs.getNode("spread_rotation_deg").real()), n=int(fs.getNode("n").real()))


def load_poses(path, *, role: str) -> np.ndarray:
    """Reads a list of 4x4 poses from a file.

    Formats:
        * OpenCV FileStorage YAML/XML/JSON (a YAML file starting ``%YAML:1.0``, or ``.xml``) with
          - camodocal's TransformPairs file (jhu-lcsr/handeye_calib_camodocal ``TransformPairsOutput.yml``):
            ``frameCount`` and ``T1_<i>`` (the robot flange pose in the base, ``X_AE_i``) and ``T2_<i>`` (the
            marker pose in the camera, ``X_CK_i``), 4x4 ``!!opencv-matrix``; the same file serves as both robot
            and target poses;
          - or a sequence ``poses: [ !!opencv-matrix ..., ... ]`` of 4x4 matrices.
        * Plain YAML or JSON: a list of 4x4 nested lists, or a mapping ``{poses: [...]}``.

    Args:
        path: the file.
        role: "robot" (X_AE poses; reads T1_i of a camodocal file) or "target" (X_CK; reads T2_i).

    Returns:
        (n, 4, 4) float64 poses, translations in the file's units (metres for camodocal).

    Raises:
        CalibrationError: unreadable file, unknown layout, or entries that are not 4x4.
    """
    path = Path(path)
    if role not in ("robot", "target"):
        raise CalibrationError(f"role: must be 'robot' or 'target', got {role!r}")
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    text_head = path.read_text(errors="replace")[:64].lstrip()
    if text_head.startswith("%YAML") or path.suffix.lower() == ".xml":
        fs = _read_storage(path)
        try:
            if not fs.getNode("frameCount").empty():
                n = int(fs.getNode("frameCount").real())
                key = "T1" if role == "robot" else "T2"
                poses = [_node_matrix(fs, f"{key}_{i}", path, (4, 4)) for i in range(n)]
            elif not fs.getNode("poses").empty():
                node = fs.getNode("poses")
                poses = [np.asarray(node.at(i).mat(), float).reshape(4, 4) for i in range(node.size())]
            else:
                raise CalibrationError(f"{path}: expected camodocal's frameCount/T1_i/T2_i or a 'poses' sequence")
        finally:
            fs.release()
    else:
        try:
            if path.suffix.lower() == ".json":
                data = json.loads(path.read_text())
            else:
                import yaml

                data = yaml.safe_load(path.read_text())
        except Exception as exc:  # the parsers' many error types
            raise CalibrationError(f"{path}: cannot parse ({exc})") from None
        if isinstance(data, dict):
            data = data.get("poses")
        if not isinstance(data, list):
            raise CalibrationError(f"{path}: expected a list of 4x4 matrices or a mapping with 'poses'")
        poses = data
    try:
        arr = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: every pose must be a 4x4 matrix") from None
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise CalibrationError(f"{path}: every pose must be a 4x4 matrix, got shape {arr.shape}")
    return _poses(arr, str(path))
