"""PointIbvsController: u = -k L+ e on image points of one (eye-in-hand) camera, for an arm in twist mode."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.camera_model import pixels_to_normalized, transform_points
from eyehand.vision.servo.laws import (
    INTERACTION_CHOICES,
    ServoError,
    camera_to_tool_twist,
    ibvs_twist,
    saturate_twist,
)


class PointIbvsController(LeafSystem):
    """The classic point-feature IBVS (seed 000 eq 28, ViSP's vpServo on vpFeaturePoint) in the camera frame.

    .. pydrake_system::

        name: PointIbvsController
        input_ports:
        - uv_px
        - visible
        - X_CO_hat
        - valid
        - X_WG
        output_ports:
        - V_WG_command
        - error
        - converged
        - holding_still

    Frames: C the camera (fixed on the tool, at ``X_GC`` as the controller believes), O the target, G the tool,
    W the world. ``uv_px`` and ``visible`` are a feature extractor's points on the target (2M and M values);
    ``points`` picks the N of them the law uses, ``p_OQ`` their positions in O. The desired features are those
    points seen from ``X_CO_desired``, their depths Z*; the current depths come from the target's estimated pose
    ``X_CO_hat`` (a planar pose estimate), as ViSP's examples take Z from a pose.

    Every ``period_s`` (at ``offset_s``): the points, undistorted to normalised coordinates by ``K`` and
    ``dist``, give e = s - s* and the camera twist v_C = -k L+ e (:func:`eyehand.vision.servo.laws.ibvs_twist`,
    the interaction matrix at the ``interaction`` features), scaled to ``v_max`` and ``w_max`` keeping its
    direction, then moved to the tool through X_GC (seed 001 eq 12) as V_WG = [w; v] in W for an InnerLoop in
    twist mode. When a used point is not visible or the pose is invalid the output is zero (the arm holds),
    ``holding_still`` is 1, and servoing resumes when they return. ``error`` is e (2N, normalised image
    coordinates), held; ``converged`` is 1 while the last sample's ||e|| was below ``tol``. Never NaN.
    """

    def __init__(self, *, K, dist, X_GC: RigidTransform, num_points: int, points, p_OQ,
                 X_CO_desired: RigidTransform, period_s: float, offset_s: float = 0.0, gain: float = 0.5,
                 interaction: str = "current", v_max: float = 0.2, w_max: float = 0.8, tol: float = 0.01):
        super().__init__()
        if interaction not in INTERACTION_CHOICES:
            raise ValueError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
        for name, value in (("period_s", period_s), ("gain", gain), ("v_max", v_max), ("w_max", w_max)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 (got {value})")
        self._points = np.asarray(points, int)
        self._p_OQ = np.asarray(p_OQ, float).reshape(-1, 3)
        if len(self._points) != len(self._p_OQ) or len(self._points) < 3:
            raise ValueError(f"points, p_OQ: need the same number (>= 3) of indices and positions "
                             f"(got {len(self._points)} and {len(self._p_OQ)})")
        if not ((self._points >= 0) & (self._points < num_points)).all():
            raise ValueError(f"points: indices must be in 0..{num_points - 1} (got {self._points.tolist()})")
        self._K, self._dist = np.asarray(K, float), tuple(dist)
        self._X_GC = X_GC.GetAsMatrix4()
        p_desired = transform_points(X_CO_desired.GetAsMatrix4(), self._p_OQ)
        if (p_desired[:, 2] <= 0).any():
            raise ValueError("X_CO_desired: puts target points behind the camera")
        self._xy_desired, self._Z_desired = p_desired[:, :2] / p_desired[:, 2:], p_desired[:, 2]
        self.gain, self.interaction, self.period_s = gain, interaction, period_s
        self._v_max, self._w_max, self._tol = v_max, w_max, tol
        self._uv_port = self.DeclareVectorInputPort("uv_px", 2 * num_points)
        self._visible_port = self.DeclareVectorInputPort("visible", num_points)
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", AbstractValue.Make(RigidTransform()))
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        n = len(self._points)
        # State: [V_WG_command (6); error (2N); holding_still (1); converged (1)].
        self._state = self.DeclareDiscreteState(6 + 2 * n + 2)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self._command_port = self.DeclareVectorOutputPort("V_WG_command", 6, self._slice(0, 6),
                                                          prerequisites_of_calc=ticket)
        self._error_port = self.DeclareVectorOutputPort("error", 2 * n, self._slice(6, 2 * n),
                                                        prerequisites_of_calc=ticket)
        self._holding_port = self.DeclareVectorOutputPort("holding_still", 1, self._slice(6 + 2 * n, 1),
                                                          prerequisites_of_calc=ticket)
        self._converged_port = self.DeclareVectorOutputPort("converged", 1, self._slice(7 + 2 * n, 1),
                                                            prerequisites_of_calc=ticket)

    def uv_px_input_port(self):
        return self._uv_port

    def visible_input_port(self):
        return self._visible_port

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def V_WG_command_output_port(self):
        return self._command_port

    def error_output_port(self):
        return self._error_port

    def holding_still_output_port(self):
        return self._holding_port

    def converged_output_port(self):
        return self._converged_port

    def _slice(self, start, size):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[start:start + size])

        return calc

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        n = len(self._points)
        x[:6], x[6 + 2 * n], x[7 + 2 * n] = 0.0, 1.0, 0.0  # hold unless every used point and the pose are there
        uv = self._uv_port.Eval(context).reshape(-1, 2)[self._points]
        seen = self._visible_port.Eval(context)[self._points] > 0.5
        X_CO = self._X_CO_port.Eval(context).GetAsMatrix4()
        if seen.all() and self._valid_port.Eval(context)[0] > 0.5 and np.isfinite(X_CO).all():
            try:
                xy = pixels_to_normalized(uv, self._K, self._dist)
                Z = transform_points(X_CO, self._p_OQ)[:, 2]
                v_C, e = ibvs_twist(xy, self._xy_desired, Z, self._Z_desired, gain=self.gain,
                                    interaction=self.interaction)
            except (ServoError, ValueError):
                v_C = None  # a degenerate view (a point behind the camera, a singular pose): hold
            if v_C is not None:
                v_C = saturate_twist(v_C, self._v_max, self._w_max)
                X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
                X_WC = X_WG @ self._X_GC
                x[:6] = camera_to_tool_twist(v_C, X_WC[:3, :3], X_WG[:3, 3] - X_WC[:3, 3])
                x[6:6 + 2 * n], x[6 + 2 * n], x[7 + 2 * n] = e, 0.0, float(np.linalg.norm(e) < self._tol)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
