"""MovingTarget: SceneGraph gets the same pose as the ground-truth output (rendering: the seed001-moving test)."""

import numpy as np
import pytest
from pydrake.geometry import Box, GeometryInstance, PerceptionProperties, Role, SceneGraph
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from eyehand.systems.station.moving_target import MovingTarget
from eyehand.vision.servo.target_motion import hand_motion_offset, offset_pose

MOTION = dict(amplitude=[0.04, 0.03, 0.02, 0.17, 0.26, 0.17], frequency_hz=[0.15, 0.12, 0.18, 0.1, 0.12, 0.11],
              phase_rad=np.radians([0, 90, 45, 30, 0, 60]), ramp_s=1.0)
X_WO = RigidTransform([0.63, 0.0, 0.1])


def _plate():
    plate = GeometryInstance(RigidTransform([0, 0, -0.001]), Box(0.12, 0.12, 0.002), "plate")
    plate.set_perception_properties(PerceptionProperties())
    return plate


def test_geometry_pose_and_ground_truth_are_one_signal():
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    target = builder.AddSystem(MovingTarget(scene_graph, [_plate()], X_WO=X_WO, **MOTION))
    builder.Connect(target.geometry_pose_output_port(), scene_graph.get_source_pose_port(target.source_id))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    assert inspector.NumGeometriesWithRole(Role.kPerception) == 1
    for t in (0.0, 2.5, 7.3):
        context.SetTime(t)
        expected = X_WO.GetAsMatrix4() @ offset_pose(hand_motion_offset(t, **MOTION))
        X = target.X_WO_output_port().Eval(target.GetMyContextFromRoot(context)).GetAsMatrix4()
        np.testing.assert_allclose(X, expected, atol=1e-15)
        query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
        np.testing.assert_allclose(query.GetPoseInWorld(target.frame_id).GetAsMatrix4(), expected, atol=1e-15)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="^geometries:"):
        MovingTarget(SceneGraph(), [], X_WO=X_WO, **MOTION)
    with pytest.raises(ValueError, match="^ramp_s:"):
        MovingTarget(SceneGraph(), [_plate()], X_WO=X_WO, **(MOTION | {"ramp_s": -1.0}))
