"""Look-then-move (seed 000 eq 23): the tool pose command from stereo estimates and the hand-eye relation.

Frames: A arm base; L left camera; G tool (cup face); S back shell; P phone body. For eye-to-hand the camera is
fixed, X_AL comes from the hand-eye calibration; for eye-in-hand the camera rides on the tool and
X_AL = X_AG(at capture) X_GL with X_GL from the calibration. Poses are 4x4 homogeneous arrays.
"""

import numpy as np

from eyehand.vision.stereo import fixed_angles_xyz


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


def grasp_command(X_AL: np.ndarray, X_LS_hat: np.ndarray, X_SG: np.ndarray) -> np.ndarray:
    """The tool pose X_AG that grasps the shell seen at X_LS_hat: X_AL X_LS_hat X_SG."""
    return X_AL @ X_LS_hat @ X_SG


def place_command(X_AL: np.ndarray, X_LP_hat: np.ndarray, X_PS_seated: np.ndarray, X_SG_held: np.ndarray) -> np.ndarray:
    """The tool pose X_AG that seats the held shell on the phone seen at X_LP_hat: X_AL X_LP X_PS X_SG."""
    return X_AL @ X_LP_hat @ X_PS_seated @ X_SG_held
