"""MovingTarget: a body that SceneGraph draws and renders along a prescribed path (seed 001's hand-held target)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector, GeometryFrame, GeometryInstance, SceneGraph
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from eyehand.vision.servo.target_motion import check_motion, hand_motion_offset, offset_pose


class MovingTarget(LeafSystem):
    """The pose X_WO(t) = X_WO0 X_O0O(t) of a target moved by a hand (eyehand.vision.servo.target_motion), and its
    geometry's pose for SceneGraph.

    .. pydrake_system::

        name: MovingTarget
        output_ports:
        - geometry_pose
        - X_WO

    The constructor registers a geometry source ``name`` with ``scene_graph``, one frame, and ``geometries``
    (GeometryInstances posed in the target frame O, with their roles' properties: perception for the cameras,
    illustration for a visualiser); connect ``geometry_pose`` (FramePoseVector) to
    ``scene_graph.get_source_pose_port(source_id)``. ``X_WO`` (RigidTransform, m) is the same pose: ground truth
    and what the cameras render come from one signal. The target is not part of the MultibodyPlant (no mass, no
    contact: a hand holds it). Both outputs depend on time only.

    Motion: per axis x, y, z (m), roll, pitch, yaw (rad) of O's rest frame, ``amplitude`` sin(2 pi
    ``frequency_hz`` t + ``phase_rad``), faded in over ``ramp_s`` s by a minimum-jerk ramp (6-vectors each).
    """

    def __init__(self, scene_graph: SceneGraph, geometries: list[GeometryInstance], *, X_WO: RigidTransform,
                 amplitude, frequency_hz, phase_rad, ramp_s: float, name: str = "moving_target"):
        super().__init__()
        self._motion = check_motion(amplitude, frequency_hz, phase_rad, ramp_s)
        self._ramp_s = float(ramp_s)
        if not geometries:
            raise ValueError("geometries: a moving target needs at least one geometry to be seen")
        self._X_WO0 = X_WO.GetAsMatrix4()
        self.source_id = scene_graph.RegisterSource(name)
        self.frame_id = scene_graph.RegisterFrame(self.source_id, GeometryFrame(name))
        for geometry in geometries:
            scene_graph.RegisterGeometry(self.source_id, self.frame_id, geometry)
        ticket = {self.time_ticket()}
        self._geometry_port = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc_geometry_pose,
            prerequisites_of_calc=ticket)
        self._X_WO_port = self.DeclareAbstractOutputPort(
            "X_WO", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WO, prerequisites_of_calc=ticket)

    def geometry_pose_output_port(self):
        return self._geometry_port

    def X_WO_output_port(self):
        return self._X_WO_port

    def pose_at(self, t: float) -> np.ndarray:
        """X_WO at time ``t`` (s), 4x4."""
        return self._X_WO0 @ offset_pose(hand_motion_offset(t, *self._motion, self._ramp_s))

    def _calc_geometry_pose(self, context, output):
        poses = FramePoseVector()
        poses.set_value(self.frame_id, RigidTransform(self.pose_at(context.get_time())))
        output.set_value(poses)

    def _calc_X_WO(self, context, output):
        output.set_value(RigidTransform(self.pose_at(context.get_time())))
