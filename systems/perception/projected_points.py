"""ProjectedPoints: points fixed on one body, projected into a camera fixed on another (exact image features)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.camera_model import project_points, transform_points


class ProjectedPoints(LeafSystem):
    """The pixels (u, v) of points Q fixed on body B, seen by the camera C fixed at X_AC on body A.

    .. pydrake_system::

        name: ProjectedPoints
        input_ports:
        - body_poses
        output_ports:
        - uv_px
        - visible

    ``uv_px`` holds the N points' (u, v) in a row (2N, distorted pixels through ``K`` and ``dist``, as
    :func:`eyehand.vision.camera_model.project_points`), ``visible`` 1 for a point in front of the camera and
    inside the ``width`` x ``height`` image, else 0 (its pixels then 0). Stands in for a feature extractor when
    a loop is analysed on exact features (eyehand.diagrams.analysis): no noise, no occlusion test. Direct
    feedthrough from the plant's ``body_poses``, no state.
    """

    def __init__(self, *, body_A: BodyIndex, X_AC: RigidTransform, body_B: BodyIndex, p_BQ, K, dist, width: int,
                 height: int):
        super().__init__()
        self._A, self._B, self._X_AC = int(body_A), int(body_B), RigidTransform(X_AC)
        self._p_BQ = np.asarray(p_BQ, float).reshape(-1, 3)
        self._K, self._dist = np.asarray(K, float), tuple(dist)
        self._size = (width, height)
        n = len(self._p_BQ)
        self._body_poses_port = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._uv_port = self.DeclareVectorOutputPort("uv_px", 2 * n, self._calc_uv)
        self._visible_port = self.DeclareVectorOutputPort("visible", n, self._calc_visible)

    def body_poses_input_port(self):
        return self._body_poses_port

    def uv_px_output_port(self):
        return self._uv_port

    def visible_output_port(self):
        return self._visible_port

    def _project(self, context):
        poses = self._body_poses_port.Eval(context)
        X_CB = ((poses[self._A] @ self._X_AC).inverse() @ poses[self._B]).GetAsMatrix4()
        p_CQ = transform_points(X_CB, self._p_BQ)
        ahead = p_CQ[:, 2] > 1e-6
        uv = np.zeros((len(p_CQ), 2))
        if ahead.any():
            uv[ahead] = project_points(p_CQ[ahead], self._K, self._dist)
        w, h = self._size
        seen = ahead & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        return np.where(seen[:, None], uv, 0.0), seen

    def _calc_uv(self, context, output: BasicVector):
        output.SetFromVector(self._project(context)[0].ravel())

    def _calc_visible(self, context, output: BasicVector):
        output.SetFromVector(self._project(context)[1].astype(float))
