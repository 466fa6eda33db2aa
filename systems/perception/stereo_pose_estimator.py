"""StereoPoseEstimator: a part's pose from its corners in both images (seed 000 look-then-move, steps 1-6)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision import parts
from eyehand.vision.pose.stereo import StereoError, StereoRig, stereo_part_pose

# The part's frame letter (for port names) and its top-face corners in that frame (m).
PARTS = {"shell": ("S", parts.shell_corners()), "phone": ("P", parts.phone_corners())}


class StereoPoseEstimator(LeafSystem):
    """The pose of the back shell (X_LS_hat) or of the phone body (X_LP_hat) from both cameras' corners.

    .. pydrake_system::

        name: StereoPoseEstimator
        input_ports:
        - left_uv_px
        - left_visible
        - right_uv_px
        - right_visible
        - calibration
        - X_WL
        output_ports:
        - X_LS_hat
        - X_WS_hat
        - fixed_angles_LS
        - valid

    (for the phone: X_LP_hat, X_WP_hat and fixed_angles_LP).

    Ports: ``left_uv_px``, ``right_uv_px`` (8-vectors [u0, v0, ..., u3, v3], pixels, distorted images) and
    ``left_visible``, ``right_visible`` (4 flags) are a FeatureExtractor's outputs for this part;
    ``calibration`` (abstract) is the stereo calibration, any object with ``K_left``, ``dist_left``,
    ``K_right``, ``dist_right`` (pixels, dimensionless) and ``X_LR`` (4x4, m), e.g.
    :class:`eyehand.vision.pose.stereo.StereoRig`; ``X_WL`` (RigidTransform, m) is the left camera's pose at the
    capture, used only for ``X_WS_hat`` (optional: identity when not connected). ``X_LS_hat`` (RigidTransform,
    m) is the estimate, ``X_WS_hat = X_WL X_LS_hat``, ``fixed_angles_LS`` its X-Y-Z fixed angles (alpha, beta,
    gamma) (rad, see ``eyehand.vision.pose.stereo.fixed_angles_xyz``), ``valid`` 1 when the last sample gave an
    estimate, else 0.

    Frames: L and R the left and right camera optical frames (+z forward, +x right, +y down); W the world; S
    the part at its top-face centre, +x along its long side, +z out of the top face (P for the phone).

    Method: seed 000's closed form (corners and the diagonals' intersection triangulated after the lens
    distortion is removed; x* to the midpoint of the shorter edge, y* to that of the longer edge, z* = x* cross
    y*, orthonormalised), then, with ``refine`` (the default), the pose that minimises the reprojection error of
    the part's known corners in both images, started from it (``eyehand.vision.pose.stereo.refine_stereo_pose``).

    Timing: a periodic discrete update every ``period_s`` s from ``offset_s`` (and one at initialisation);
    outputs come from the state only (zero-order hold, no direct feedthrough). Features and pose updating at
    the same instant would see the previous features (Drake computes simultaneous discrete updates from the
    same state), so this estimator is usually offset a little after its FeatureExtractor. When the corners are
    not all visible in both images, or the reconstruction fails, ``valid`` drops to 0 and the pose holds its
    last valid value (identity before the first).
    """

    def __init__(self, *, part: str = "shell", period_s: float, offset_s: float = 0.0, refine: bool = True):
        super().__init__()
        if part not in PARTS:
            raise ValueError(f"part: must be one of {', '.join(PARTS)} (got {part!r})")
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0 (got {period_s})")
        if not offset_s >= 0:
            raise ValueError(f"offset_s: must be >= 0 (got {offset_s})")
        self.part = part
        self.frame, self._p_BQ = PARTS[part]
        self.period_s, self.offset_s, self.refine = float(period_s), float(offset_s), bool(refine)
        self._left_uv_port = self.DeclareVectorInputPort("left_uv_px", 8)
        self._left_visible_port = self.DeclareVectorInputPort("left_visible", 4)
        self._right_uv_port = self.DeclareVectorInputPort("right_uv_px", 8)
        self._right_visible_port = self.DeclareVectorInputPort("right_visible", 4)
        self._calibration_port = self.DeclareAbstractInputPort(
            "calibration", AbstractValue.Make(StereoRig(np.eye(3), (0.0, 0.0), np.eye(3), (0.0, 0.0), np.eye(4))))
        self._X_WL_port = self.DeclareAbstractInputPort("X_WL", AbstractValue.Make(RigidTransform()))
        # State: [p_LB (3), R_LB row by row (9), valid, p_WB (3), R_WB (9), alpha, beta, gamma].
        initial = np.zeros(28)
        initial[3:12] = initial[16:25] = np.eye(3).ravel()
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period_s, self.offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state_index)}
        f = self.frame
        pose = AbstractValue.Make(RigidTransform())
        self._X_LB_port = self.DeclareAbstractOutputPort(
            f"X_L{f}_hat", lambda: pose.Clone(), self._calc_pose(0), prerequisites_of_calc=ticket)
        self._X_WB_port = self.DeclareAbstractOutputPort(
            f"X_W{f}_hat", lambda: pose.Clone(), self._calc_pose(13), prerequisites_of_calc=ticket)
        self._angles_port = self.DeclareVectorOutputPort(
            f"fixed_angles_L{f}", 3, self._calc_slice(25, 3), prerequisites_of_calc=ticket)
        self._valid_port = self.DeclareVectorOutputPort("valid", 1, self._calc_slice(12, 1),
                                                        prerequisites_of_calc=ticket)

    # Port accessors (one spelling, never port numbers).
    def left_uv_px_input_port(self):
        return self._left_uv_port

    def left_visible_input_port(self):
        return self._left_visible_port

    def right_uv_px_input_port(self):
        return self._right_uv_port

    def right_visible_input_port(self):
        return self._right_visible_port

    def calibration_input_port(self):
        return self._calibration_port

    def X_WL_input_port(self):
        return self._X_WL_port

    def X_LS_hat_output_port(self):
        return self._named("S", self._X_LB_port)

    def X_WS_hat_output_port(self):
        return self._named("S", self._X_WB_port)

    def fixed_angles_LS_output_port(self):
        return self._named("S", self._angles_port)

    def X_LP_hat_output_port(self):
        return self._named("P", self._X_LB_port)

    def X_WP_hat_output_port(self):
        return self._named("P", self._X_WB_port)

    def fixed_angles_LP_output_port(self):
        return self._named("P", self._angles_port)

    def pose_output_port(self):
        """``X_LS_hat`` or ``X_LP_hat``, whichever this estimator's part has."""
        return self._X_LB_port

    def world_pose_output_port(self):
        """``X_WS_hat`` or ``X_WP_hat``."""
        return self._X_WB_port

    def valid_output_port(self):
        return self._valid_port

    # Implementation.
    def _named(self, frame: str, port):
        if frame != self.frame:
            raise ValueError(f"X_L{frame}_hat: this estimator is for the {self.part} (frame {self.frame})")
        return port

    def _calc_pose(self, start: int):
        def calc(context, output):
            x = context.get_discrete_state(self._state_index).value()
            output.set_value(RigidTransform(RotationMatrix(x[start + 3:start + 12].reshape(3, 3)), x[start:start + 3]))

        return calc

    def _calc_slice(self, start: int, size: int):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state_index).value()[start:start + size])

        return calc

    def _update(self, context, discrete_state):
        x = np.array(context.get_discrete_state(self._state_index).value())
        x[12] = 0.0
        left_visible = self._left_visible_port.Eval(context)
        right_visible = self._right_visible_port.Eval(context)
        if np.all(left_visible > 0.5) and np.all(right_visible > 0.5):
            uv_L = np.asarray(self._left_uv_port.Eval(context)).reshape(4, 2)
            uv_R = np.asarray(self._right_uv_port.Eval(context)).reshape(4, 2)
            try:
                estimate = stereo_part_pose(uv_L, uv_R, self._calibration_port.Eval(context), self._p_BQ,
                                            refine=self.refine)
            except StereoError:
                estimate = None
            if estimate is not None and np.isfinite(estimate.X_LS).all():
                X_WL = self._X_WL_port.Eval(context).GetAsMatrix4() if self._X_WL_port.HasValue(context) else np.eye(4)
                X_WB = X_WL @ estimate.X_LS
                x[0:3], x[3:12] = estimate.X_LS[:3, 3], estimate.X_LS[:3, :3].ravel()
                x[12] = 1.0
                x[13:16], x[16:25] = X_WB[:3, 3], X_WB[:3, :3].ravel()
                x[25:28] = estimate.fixed_angles
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
