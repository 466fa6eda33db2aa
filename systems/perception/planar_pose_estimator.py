"""PlanarPoseEstimator: a planar target's pose from one camera (seed 001 closed form, eq 4-10, then refined)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.pose.planar import PlanarPoseError, planar_pose


class _Intrinsics:
    """Placeholder model value of the calibration port (K, dist)."""

    K = np.eye(3)
    dist = (0.0, 0.0)


class PlanarPoseEstimator(LeafSystem):
    """The pose X_CO_hat of a planar target O (the nine-dot plate, or any coplanar model points) in one camera.

    .. pydrake_system::

        name: PlanarPoseEstimator
        input_ports:
        - uv_px
        - visible
        - calibration
        - X_WC
        output_ports:
        - X_CO_hat
        - X_WO_hat
        - valid

    Ports: ``uv_px`` (2N-vector [u0, v0, ...], pixels of the distorted image) and ``visible`` (N flags) are a
    FeatureExtractor's outputs for the target, in the order of the model points ``p_OQ`` given to the
    constructor (for the dots, ``eyehand.vision.features.detect.dot_target_points()``); ``calibration`` (abstract) is
    the camera's calibration, any object with ``K`` (3x3, pixels) and ``dist`` ((q1, q2)), e.g. the camera's
    ``CameraIntrinsics``; ``X_WC`` (RigidTransform, m) the camera's pose at the capture, used only for
    ``X_WO_hat`` (optional: identity when not connected). ``X_CO_hat`` (RigidTransform, m) is the estimate,
    ``X_WO_hat = X_WC X_CO_hat``, ``valid`` 1 when the last sample gave one, else 0.

    Frames: C the camera optical frame (+z forward, +x right, +y down); O the target frame (for the dot plate,
    the centre of its top face, +z up); W the world.

    Method: the visible points (at least 4) go to seed 001's closed form (the linear system in the 8 unknowns
    of eq 6 by least squares over all points, Z from the two orthonormality estimates of eq 10 averaged, then
    X, Y and R), then, with ``refine`` (the default), Levenberg-Marquardt on the reprojection error from it
    (``eyehand.vision.pose.planar``).

    Timing: a periodic discrete update every ``period_s`` s from ``offset_s`` (and one at initialisation);
    outputs come from the state only (zero-order hold, no direct feedthrough); offset it a little after its
    FeatureExtractor to use the same frame's features. Without an estimate ``valid`` drops to 0 and the pose
    holds its last valid value (identity before the first).
    """

    def __init__(self, *, p_OQ, period_s: float, offset_s: float = 0.0, refine: bool = True):
        super().__init__()
        p_OQ = np.asarray(p_OQ, float)
        if p_OQ.ndim != 2 or p_OQ.shape[1] != 3 or len(p_OQ) < 4 or not np.isfinite(p_OQ).all():
            raise ValueError(f"p_OQ: must be (N, 3) finite model points with N >= 4 (got shape {p_OQ.shape})")
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0 (got {period_s})")
        if not offset_s >= 0:
            raise ValueError(f"offset_s: must be >= 0 (got {offset_s})")
        self._p_OQ = p_OQ
        n = len(p_OQ)
        self.period_s, self.offset_s, self.refine = float(period_s), float(offset_s), bool(refine)
        self._uv_port = self.DeclareVectorInputPort("uv_px", 2 * n)
        self._visible_port = self.DeclareVectorInputPort("visible", n)
        self._calibration_port = self.DeclareAbstractInputPort("calibration", AbstractValue.Make(_Intrinsics()))
        self._X_WC_port = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        # State: [p_CO (3), R_CO row by row (9), valid, p_WO (3), R_WO (9)].
        initial = np.zeros(25)
        initial[3:12] = initial[16:25] = np.eye(3).ravel()
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period_s, self.offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state_index)}
        pose = AbstractValue.Make(RigidTransform())
        self._X_CO_port = self.DeclareAbstractOutputPort(
            "X_CO_hat", lambda: pose.Clone(), self._calc_pose(0), prerequisites_of_calc=ticket)
        self._X_WO_port = self.DeclareAbstractOutputPort(
            "X_WO_hat", lambda: pose.Clone(), self._calc_pose(13), prerequisites_of_calc=ticket)
        self._valid_port = self.DeclareVectorOutputPort("valid", 1, self._calc_valid, prerequisites_of_calc=ticket)

    # Port accessors (one spelling, never port numbers).
    def uv_px_input_port(self):
        return self._uv_port

    def visible_input_port(self):
        return self._visible_port

    def calibration_input_port(self):
        return self._calibration_port

    def X_WC_input_port(self):
        return self._X_WC_port

    def X_CO_hat_output_port(self):
        return self._X_CO_port

    def X_WO_hat_output_port(self):
        return self._X_WO_port

    def valid_output_port(self):
        return self._valid_port

    # Implementation.
    def _calc_pose(self, start: int):
        def calc(context, output):
            x = context.get_discrete_state(self._state_index).value()
            output.set_value(RigidTransform(RotationMatrix(x[start + 3:start + 12].reshape(3, 3)), x[start:start + 3]))

        return calc

    def _calc_valid(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state_index).value()[12:13])

    def _update(self, context, discrete_state):
        x = np.array(context.get_discrete_state(self._state_index).value())
        x[12] = 0.0
        visible = np.asarray(self._visible_port.Eval(context)) > 0.5
        if visible.sum() >= 4:
            uv = np.asarray(self._uv_port.Eval(context)).reshape(-1, 2)
            calibration = self._calibration_port.Eval(context)
            try:
                estimate = planar_pose(self._p_OQ[visible], uv[visible], calibration.K, calibration.dist,
                                       refine=self.refine)
            except PlanarPoseError:
                estimate = None
            if estimate is not None and np.isfinite(estimate.X_CO).all():
                X_WC = self._X_WC_port.Eval(context).GetAsMatrix4() if self._X_WC_port.HasValue(context) else np.eye(4)
                X_WO = X_WC @ estimate.X_CO
                x[0:3], x[3:12], x[12] = estimate.X_CO[:3, 3], estimate.X_CO[:3, :3].ravel(), 1.0
                x[13:16], x[16:25] = X_WO[:3, 3], X_WO[:3, :3].ravel()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
