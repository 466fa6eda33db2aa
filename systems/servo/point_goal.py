"""PointGoal: a feature extractor's points on a target, made the IBVS law's task (a PointTask)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from eyehand.vision.camera_model import pixels_to_normalized, transform_points
from eyehand.vision.servo.laws import PointTask


class PointGoal(LeafSystem):
    """The task of an IBVS on N points of a target seen by one camera: where they are and must be seen.

    .. pydrake_system::

        name: PointGoal
        input_ports:
        - uv_px
        - visible
        - X_CO_hat
        - valid
        output_ports:
        - task

    ``uv_px`` and ``visible`` are a feature extractor's points on the target (2M and M values); ``points`` picks
    the N of them the law uses, ``p_OQ`` their positions in the target frame O. ``task`` is a PointTask: the
    points undistorted to normalised coordinates by ``K`` and ``dist``, their depths from the target's estimated
    pose ``X_CO_hat`` (a planar pose estimate, as ViSP's examples take Z from a pose), and the desired features,
    those points seen from ``X_CO_desired`` with their depths Z*. It is None while a used point is not visible,
    the pose is invalid (``valid`` < 0.5) or not finite, or the view is degenerate (a point behind the camera).
    """

    def __init__(self, *, K, dist, num_points: int, points, p_OQ, X_CO_desired: RigidTransform):
        super().__init__()
        self._points = np.asarray(points, int)
        self._p_OQ = np.asarray(p_OQ, float).reshape(-1, 3)
        if len(self._points) != len(self._p_OQ) or len(self._points) < 3:
            raise ValueError(f"points, p_OQ: need the same number (>= 3) of indices and positions "
                             f"(got {len(self._points)} and {len(self._p_OQ)})")
        if not ((self._points >= 0) & (self._points < num_points)).all():
            raise ValueError(f"points: indices must be in 0..{num_points - 1} (got {self._points.tolist()})")
        self._K, self._dist = np.asarray(K, float), tuple(dist)
        p_desired = transform_points(X_CO_desired.GetAsMatrix4(), self._p_OQ)
        if (p_desired[:, 2] <= 0).any():
            raise ValueError("X_CO_desired: puts target points behind the camera")
        self._xy_desired, self._Z_desired = p_desired[:, :2] / p_desired[:, 2:], p_desired[:, 2]
        self.num_used = len(self._points)
        self._uv_port = self.DeclareVectorInputPort("uv_px", 2 * num_points)
        self._visible_port = self.DeclareVectorInputPort("visible", num_points)
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", AbstractValue.Make(RigidTransform()))
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._task_port = self.DeclareAbstractOutputPort("task", lambda: AbstractValue.Make(None), self._calc_task)

    def uv_px_input_port(self):
        return self._uv_port

    def visible_input_port(self):
        return self._visible_port

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def task_output_port(self):
        return self._task_port

    def _calc_task(self, context, output):
        output.set_value(None)
        uv = self._uv_port.Eval(context).reshape(-1, 2)[self._points]
        seen = self._visible_port.Eval(context)[self._points] > 0.5
        X_CO = self._X_CO_port.Eval(context).GetAsMatrix4()
        if not (seen.all() and self._valid_port.Eval(context)[0] > 0.5 and np.isfinite(X_CO).all()):
            return
        try:
            xy = pixels_to_normalized(uv, self._K, self._dist)
            Z = transform_points(X_CO, self._p_OQ)[:, 2]
        except ValueError:
            return  # a degenerate view: no task
        output.set_value(PointTask(xy, self._xy_desired, Z, self._Z_desired))
