"""The eye-in-hand place's goals: where the phone's sight dots must be seen through the carried shell's two holes.

The phone task's geometry for the servo laws of :mod:`eyehand.vision.servo.laws`: the laws see features and goals
only; these functions make the goals from the holes' rims and the dots (seed 000's eye-in-hand place through the
shell, and seed 001's PI law on the same features).
"""

import numpy as np

from eyehand.vision.parts import SIGHT_CENTERS
from eyehand.vision.se3 import exp_so3
from eyehand.vision.servo.laws import ServoError, pair_frame


def sight_goal(rim_xy: np.ndarray, drop_m: float, *, down_C, Z_rim, probe_shift=None,
               probe_m: float | None = None) -> np.ndarray:
    """Where a sight dot must be seen (normalised) for its hole's rim seen at ``rim_xy``: the dot ``drop_m``
    straight below the rim's centre C (the shell parallel to the phone, hovering drop_m - thickness above it).

    The dot is D = C + drop_m d, with d the world's down direction in the camera (``down_C``) and C at depth
    ``Z_rim``; it is seen displaced from C by the parallax q. Modelled: q = proj(D) - proj(C), which an error
    in the believed d (the hand-eye rotation) tilts. Measured (``probe_shift``, the dot's image motion, N x 2,
    while the cameras went straight down by ``probe_m`` to the goal): C seen from the camera is D seen from a
    camera drop_m lower, so q is minus the image motion of a further descent by drop_m; the motion's rate goes
    as 1 / depth^2, so q = -probe_shift (drop_m / probe_m) (Z_rim + (drop_m + probe_m) d_z) / Z_rim. Then d and
    Z_rim enter only that ratio (a 10 mm depth error moves q by 0.5 % at 0.13 m), not the direction of q.

    Args:
        rim_xy: N x 2 normalised image points of the rims' centres.
        drop_m: the dots' depth below the rims, along the vertical (m), > 0.
        down_C: the world's down direction in the camera (3-vector).
        Z_rim: depths of the rims' centres in the camera (N, or one for all; m).

    Returns:
        N x 2 desired normalised image points of the dots.
    """
    rim_xy = np.asarray(rim_xy, float).reshape(-1, 2)
    if not drop_m > 0:
        raise ServoError(f"drop_m: must be > 0 (got {drop_m})")
    Z_rim = np.broadcast_to(np.asarray(Z_rim, float), (len(rim_xy),))
    if (Z_rim <= 0).any():
        raise ServoError(f"Z_rim: depths must be > 0 (got {Z_rim.tolist()})")
    d = np.asarray(down_C, float)
    if probe_shift is not None:
        if probe_m is None or not probe_m > 0:
            raise ServoError(f"probe_m: must be > 0 with probe_shift (got {probe_m})")
        shift = np.asarray(probe_shift, float).reshape(rim_xy.shape)
        ratio = (drop_m / probe_m) * (Z_rim + (drop_m + probe_m) * d[2]) / Z_rim
        return rim_xy - ratio[:, None] * shift
    C = np.column_stack([rim_xy * Z_rim[:, None], Z_rim])
    D = C + drop_m * d
    if (D[:, 2] <= 0).any():
        raise ServoError("down_C: the dots would lie behind the camera")
    return D[:, :2] / D[:, 2:]


def sight_coarse_move(p_CD: np.ndarray, p_CH: np.ndarray, up_C, drop_m: float) -> np.ndarray:
    """The rigid motion T_C (4 x 4, in the camera frame C) that brings the carried shell's two holes over the
    phone's two sight dots, all four triangulated in C from one stereo pair: each hole's rim ``drop_m`` above
    its dot along the world's up ``up_C``. The coarse stage of the eye-in-hand place, from a view of the dots
    beside the shell: the holes' and the dots' positions are measured in the same camera at the same instant, so
    neither the grasp nor the hand-eye relation enters the move (only the believed vertical does, slightly).

    The turn is about ``up_C``, by the angle from the holes' line to the dots' line in the plane normal to it,
    about the holes' midpoint; then the midpoint goes to the dots' midpoint raised by drop_m. A point p of the
    shell (in C) moves to T_C p; the tool, rigid with it, moves by X_WC T_C X_CW in the world.

    Args:
        p_CD: 2 x 3 dots (dot 0, dot 1) in C (m).
        p_CH: 2 x 3 rims of their holes (hole 0 over dot 0), in C (m).
        up_C: the world's up direction in C (3-vector, normalised here).
        drop_m: the rims' height above the dots at the goal (m), > 0.

    Raises:
        ServoError: wrong shapes, non-finite values, non-positive drop_m, or coincident dots or holes (seen
            along up_C), which leave the turn undefined.
    """
    p_CD, p_CH = np.asarray(p_CD, float), np.asarray(p_CH, float)
    if p_CD.shape != (2, 3) or p_CH.shape != (2, 3):
        raise ServoError(f"p_CD, p_CH: expected 2 x 3 points each (got {p_CD.shape} and {p_CH.shape})")
    up = np.asarray(up_C, float)
    if not (np.isfinite(p_CD).all() and np.isfinite(p_CH).all() and np.isfinite(up).all()):
        raise ServoError("p_CD, p_CH, up_C: must be finite")
    if not drop_m > 0:
        raise ServoError(f"drop_m: must be > 0 (got {drop_m})")
    norm = np.linalg.norm(up)
    if not norm > 0:
        raise ServoError("up_C: must be a non-zero direction")
    up = up / norm

    def flat(d):
        d = d - (d @ up) * up
        if np.linalg.norm(d) < 1e-6:
            raise ServoError("p_CD, p_CH: the two dots (or the two holes) coincide seen along up_C")
        return d

    a, b = flat(p_CH[0] - p_CH[1]), flat(p_CD[0] - p_CD[1])
    R = exp_so3(np.arctan2(up @ np.cross(a, b), a @ b) * up)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p_CD.mean(axis=0) + drop_m * up - R @ p_CH.mean(axis=0)
    return T


def shell_from_holes(p_H0, p_H1, up) -> np.ndarray:
    """X_LS of the back shell from its two holes' centres (``p_H0`` at +x, ``p_H1`` at -x of S, in L) and the
    direction ``up`` of its face normal: x along the holes, the origin off their midpoint by their y in S."""
    X_LS = pair_frame(p_H0, p_H1, up)
    X_LS[:3, 3] -= SIGHT_CENTERS[0][1] * X_LS[:3, 1]
    return X_LS


def sight_pose_goal(p_dots, p_rims, *, up, normal, drop) -> tuple[np.ndarray, np.ndarray]:
    """Position-based place through the shell's holes: the pose of the phone's sight-dot pair D in the camera
    L as measured, and where the holes say it must be.

    Args:
        p_dots: 2 x 3, the dots (yellow, magenta) triangulated in L (m).
        p_rims: 2 x 3, the centres of their holes' rims, triangulated in L (m).
        up: the phone's normal in L (the world's vertical as the arm and the believed X_GL see it).
        normal: the shell's face normal in L (out of its top face: minus the cup axis, the shell held flat).
        drop: 3-vector in L, where the dots must lie from the rims at the goal (m): the shell's thickness plus
            the hover along -normal (modelled) or along the dots' measured motion in a straight probe down.

    Returns:
        (X_LD, X_LD_desired): D at the dots' midpoint, z along ``up``, x from the magenta to the yellow dot;
        the desired D at the rims' midpoint plus ``drop``, z along ``normal``, x from rim to rim. Their error
        (:func:`pose_error_camera`) is the pair's offset and the turn that levels the shell and yaws it onto
        the dots.
    """
    p_dots, p_rims = np.asarray(p_dots, float).reshape(2, 3), np.asarray(p_rims, float).reshape(2, 3)
    X_LD = pair_frame(p_dots[0], p_dots[1], up)
    X_LD_desired = pair_frame(p_rims[0], p_rims[1], normal)
    X_LD_desired[:3, 3] += np.asarray(drop, float)
    return X_LD, X_LD_desired
