"""Look-then-move (seed 000 eq 23): the tool pose command from stereo estimates and the hand-eye relation.

Frames: A arm base; L left camera; G tool (cup face); S back shell; P phone body. For eye-to-hand the camera is
fixed, X_AL comes from the hand-eye calibration; for eye-in-hand the camera rides on the tool and
X_AL = X_AG(at capture) X_GL with X_GL from the calibration. Poses are 4x4 homogeneous arrays.
"""

import numpy as np

from eyehand.vision.pose.stereo import fixed_angles_xyz


def camera_in_base(*, X_AL: np.ndarray | None = None, X_AG_capture: np.ndarray | None = None,
                   X_GL: np.ndarray | None = None) -> np.ndarray:
    """X_AL for either set-up: given directly (eye-to-hand), or X_AG(at capture) X_GL (eye-in-hand)."""
    if X_AL is not None:
        if X_AG_capture is not None or X_GL is not None:
            raise ValueError("X_AL: give X_AL (eye-to-hand) or X_AG_capture and X_GL (eye-in-hand), not both")
        return np.asarray(X_AL, float)
    if X_AG_capture is None or X_GL is None:
        raise ValueError("X_GL: eye-in-hand needs both X_AG_capture and X_GL")
    return np.asarray(X_AG_capture, float) @ np.asarray(X_GL, float)


def pose_command(X_AG: np.ndarray) -> np.ndarray:
    """u = [x y z alpha beta gamma] of seed 000 eq 23: position (m) and X-Y-Z fixed angles (rad) of G in A."""
    return np.concatenate([X_AG[:3, 3], fixed_angles_xyz(X_AG[:3, :3])])


def part_in_base(X_AL: np.ndarray, X_LB_hat: np.ndarray, *, resting: bool = False) -> np.ndarray:
    """X_AB of a part B seen at X_LB_hat: X_AL X_LB_hat. With ``resting`` the part lies on the horizontal table
    (its face up, as the shell and phone do before the arm takes them), so only its yaw about A's z is kept:
    the rotation about z nearest X_AB's (least squares). A stereo estimate through a wrong calibration tilts a
    part that is flat (some 10 deg under 2.4 % of intrinsic error at 0.4 m: the disparity error grows across the
    image); a tool sent to such a tilt rams the carried shell's edge into the phone."""
    X_AB = np.asarray(X_AL, float) @ np.asarray(X_LB_hat, float)
    if not resting:
        return X_AB
    R = X_AB[:3, :3]
    yaw = np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    X_level = X_AB.copy()
    X_level[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    return X_level


def grasp_command(X_AL: np.ndarray, X_LS_hat: np.ndarray, X_SG: np.ndarray, *, resting: bool = False) -> np.ndarray:
    """The tool pose X_AG that grasps the shell seen at X_LS_hat: X_AL X_LS_hat X_SG (``resting``: see
    :func:`part_in_base`)."""
    return part_in_base(X_AL, X_LS_hat, resting=resting) @ X_SG


def place_command(X_AL: np.ndarray, X_LP_hat: np.ndarray, X_PS_seated: np.ndarray, X_SG_held: np.ndarray, *,
                  resting: bool = False) -> np.ndarray:
    """The tool pose X_AG that seats the held shell on the phone seen at X_LP_hat: X_AL X_LP X_PS X_SG
    (``resting``: see :func:`part_in_base`)."""
    return part_in_base(X_AL, X_LP_hat, resting=resting) @ X_PS_seated @ X_SG_held


def relative_pose_goal(X_AG_capture: np.ndarray, X_GC: np.ndarray, X_CO_hat: np.ndarray,
                       X_CO_desired: np.ndarray) -> np.ndarray:
    """Seed 001's "kinematics alone": the tool pose X_AG that puts a target seen once at X_CO_desired.

    The target seen at X_CO_hat from an eye-in-hand camera C, with the tool at X_AG_capture, is believed at
    X_AO = X_AG_capture X_GC X_CO_hat in the base (X_GC the believed eye-hand relation); the camera must then
    be at X_AC = X_AO X_CO_desired^-1, so the tool at X_AC X_GC^-1. The arm moved there open loop leaves the
    target at X_CO_desired only if X_GC is right: with the truth X_GC' = X_GC D the target ends at
    D^-1 X_CO_desired X_CO_hat^-1 D X_CO_hat, off by as much as D fails to commute with the move.
    """
    X_GC = np.asarray(X_GC, float)
    X_AO = camera_in_base(X_AG_capture=X_AG_capture, X_GL=X_GC) @ np.asarray(X_CO_hat, float)
    return X_AO @ np.linalg.inv(np.asarray(X_CO_desired, float)) @ np.linalg.inv(X_GC)
