"""ProjectedPoints: exact features for analysing a loop, against the camera model they stand in for."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from eyehand.systems.perception.projected_points import ProjectedPoints
from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points

K = intrinsic_matrix(600.0, 600.0, 320.0, 240.0)
DIST = (-0.1, 0.03)


def test_points_project_as_the_camera_model_and_out_of_view_ones_are_flagged():
    # Camera C on body A (index 1) at X_AC, points on body B (index 2); body 0 is the world. Two points ahead
    # and in view, one behind the camera, one ahead but outside the 640 x 480 image.
    X_AC = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.1, 0.0, 0.2])
    X_WA = RigidTransform(RollPitchYaw(0.0, 0.0, 0.5), [0.3, -0.1, 0.5])
    X_WC = X_WA @ X_AC
    X_WB = X_WC @ RigidTransform(RollPitchYaw(0.05, 0.0, 0.0), [0.0, 0.0, 0.6])
    p_BQ = np.array([[0.01, 0.02, 0.0], [-0.03, 0.01, 0.0], [0.0, 0.0, -0.7], [2.0, 0.0, 0.0]])
    system = ProjectedPoints(body_A=1, X_AC=X_AC, body_B=2, p_BQ=p_BQ, K=K, dist=DIST, width=640, height=480)
    context = system.CreateDefaultContext()
    system.body_poses_input_port().FixValue(context, [RigidTransform(), X_WA, X_WB])
    uv = system.uv_px_output_port().Eval(context).reshape(4, 2)
    visible = system.visible_output_port().Eval(context)
    np.testing.assert_array_equal(visible, [1.0, 1.0, 0.0, 0.0])
    p_CQ = transform_points((X_WC.inverse() @ X_WB).GetAsMatrix4(), p_BQ[:2])
    np.testing.assert_allclose(uv[:2], project_points(p_CQ, K, DIST), atol=1e-9)  # the same function, to rounding
    np.testing.assert_array_equal(uv[2:], 0.0)
