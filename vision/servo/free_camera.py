"""A free-flying camera servoed on four points: the visual-servoing literature's canonical cases, no robot.

Pure numpy; no Drake. The camera moves by the twist it is commanded, integrated over each sample by the SE(3)
exponential (as ViSP's vpSimulatorCamera does), so only the law is under test. Frames: O the target (its points
in its z = 0 plane), C the camera (+z forward). Twists are [v; w] in C (visual-servoing order).
"""

import dataclasses as dc

import numpy as np

from eyehand.vision.se3 import pose_matrix, se3_exp
from eyehand.vision.servo.laws import ServoError, ibvs_twist, pose_error_camera

SQUARE_4 = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])  # ViSP's target (m)


def pose_from_translation_theta_u(t, theta_u) -> np.ndarray:
    """4 x 4 pose from a translation (m) and a rotation vector theta u (rad): ViSP's vpHomogeneousMatrix(t, tu)."""
    return pose_matrix(np.asarray(theta_u, float).reshape(3), t)


@dc.dataclass
class ServoRun:
    """A servo run on a free-flying camera: one row per sample (the state before that sample's motion)."""

    X_CO: np.ndarray  # (K, 4, 4) target pose in the camera
    xy: np.ndarray  # (K, N, 2) normalised image points
    error: np.ndarray  # (K, M) the law's error
    twist: np.ndarray  # (K, 6) commanded [v; w] in C
    converged_at: int | None  # first sample with ||e||^2 below the threshold, or None

    @property
    def camera_path_O(self) -> np.ndarray:
        """(K, 3) camera positions in the target frame (m)."""
        return np.array([np.linalg.inv(X)[:3, 3] for X in self.X_CO])


def _project(X_CO, p_OQ):
    p = (X_CO @ np.column_stack([p_OQ, np.ones(len(p_OQ))]).T).T[:, :3]
    return p[:, :2] / p[:, 2:], p[:, 2]


def servo(X_CO_start, X_CO_goal, *, law: str = "ibvs", interaction: str = "current", gain: float = 0.5,
          dt: float = 0.04, p_OQ=SQUARE_4, max_samples: int = 2000, threshold: float = 1e-4,
          stop_at_threshold: bool = True) -> ServoRun:
    """Servos the camera from X_CO_start to X_CO_goal (4 x 4 target poses in the camera).

    ``law`` "ibvs": u = -k L+ e on the points (e = s - s*, normalised coordinates), the interaction matrix at
    the ``interaction`` features; "pbvs": the camera frame PBVS of seed 001 (e = [p - p*; theta u], v = k e). The
    run stops at ``max_samples``, when ||e||^2 < ``threshold`` (with ``stop_at_threshold``), or when a point
    reaches the camera plane (IBVS's failure at 180 deg).
    """
    if law not in ("ibvs", "pbvs"):
        raise ServoError(f"law: must be 'ibvs' or 'pbvs' (got {law!r})")
    X = np.array(X_CO_start, float)
    xy_goal, Z_goal = _project(np.asarray(X_CO_goal, float), p_OQ)
    rows = {"X": [], "xy": [], "e": [], "V": []}
    converged = None
    for k in range(max_samples):
        xy, Z = _project(X, p_OQ)
        if (Z <= 1e-3).any() or not np.isfinite(X).all():
            break  # a point reached the camera plane: the law cannot go on
        if law == "ibvs":
            V, e = ibvs_twist(xy, xy_goal, Z, Z_goal, gain=gain, interaction=interaction)
        else:
            e = pose_error_camera(X, X_CO_goal)
            V = gain * e
        for key, value in (("X", X), ("xy", xy), ("e", e), ("V", V)):
            rows[key].append(np.array(value, copy=True))
        if converged is None and float(e @ e) < threshold:
            converged = k
            if stop_at_threshold:
                break
        # The camera moves by V over dt: X_CO' = (X_OC exp(V dt))^-1 = exp(V dt)^-1 X_CO.
        X = np.linalg.inv(se3_exp(V, dt)) @ X
    return ServoRun(np.array(rows["X"]), np.array(rows["xy"]), np.array(rows["e"]), np.array(rows["V"]), converged)
