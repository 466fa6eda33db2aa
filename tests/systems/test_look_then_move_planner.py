"""LookThenMovePlanner on fixed inputs: eq 23's command through each hand-eye relation, the look, the hold."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from eyehand.systems.task.look_then_move_planner import LookThenMovePlanner
from eyehand.systems.task.supervisor import X_SG_GRASP
from eyehand.vision.parts import X_PS_SEATED
from eyehand.vision.servo.look_then_move import pose_command

X_WL = RigidTransform(RollPitchYaw(np.radians([-143.0, 0.0, 3.0])), [0.45, -0.40, 0.55])
X_LS = RigidTransform(RollPitchYaw(np.radians([150.0, 2.0, -8.0])), [0.01, 0.05, 0.62])
X_LP = RigidTransform(RollPitchYaw(np.radians([148.0, -1.0, 5.0])), [0.0, -0.05, 0.60])


def _run(planner, *, shell_valid=1.0, X_WG=None):
    simulator = Simulator(planner)
    context = simulator.get_mutable_context()
    planner.X_LS_hat_input_port().FixValue(context, X_LS)
    planner.shell_valid_input_port().FixValue(context, [shell_valid])
    planner.X_LP_hat_input_port().FixValue(context, X_LP)
    planner.phone_valid_input_port().FixValue(context, [1.0])
    planner.X_WG_input_port().FixValue(context, X_WG or RigidTransform())
    simulator.AdvanceTo(0.06)  # the updates at 0 and 0.05 s
    return simulator, context


def test_eye_to_hand_command_is_eq_23_through_the_believed_camera_pose():
    planner = LookThenMovePlanner(mounting="eye_to_hand", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_WL=X_WL,
                                  resting=False)
    _, context = _run(planner)
    X_WS = planner.X_WS_hat_output_port().Eval(context).GetAsMatrix4()
    np.testing.assert_allclose(X_WS, (X_WL @ X_LS).GetAsMatrix4(), atol=1e-12)
    np.testing.assert_allclose(planner.u_grasp_output_port().Eval(context),
                               pose_command((X_WL @ X_LS @ X_SG_GRASP).GetAsMatrix4()), atol=1e-12)
    assert planner.shell_valid_output_port().Eval(context)[0] == 1.0


def test_eye_in_hand_goes_through_the_tool_pose_and_the_look_is_held():
    X_GL = RigidTransform(RotationMatrix.MakeXRotation(0.17), [0.0, 0.08, -0.1])
    X_WG = RigidTransform(RollPitchYaw(np.radians([180.0, 0.0, 180.0])), [0.45, 0.0, 0.30])
    planner = LookThenMovePlanner(mounting="eye_in_hand", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_GL=X_GL,
                                  look_until_s=0.05, resting=False)
    simulator, context = _run(planner, X_WG=X_WG)
    expected = (X_WG @ X_GL @ X_LP).GetAsMatrix4()
    np.testing.assert_allclose(planner.X_WP_hat_output_port().Eval(context).GetAsMatrix4(), expected, atol=1e-12)
    # After the look, a moved arm and a new estimate change nothing (look, then move).
    planner.X_WG_input_port().FixValue(context, RigidTransform([0.3, 0.2, 0.2]))
    simulator.AdvanceTo(0.5)
    np.testing.assert_allclose(planner.X_WP_hat_output_port().Eval(context).GetAsMatrix4(), expected, atol=1e-12)


def test_resting_parts_keep_only_the_estimates_yaw():
    # The parts lie flat on the table: an estimate tilted by a wrong calibration (X_WL X_LP here is tilted by
    # some 6 deg) reaches the Supervisor level, at the same position and with the yaw of least squares.
    planner = LookThenMovePlanner(mounting="eye_to_hand", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_WL=X_WL)
    _, context = _run(planner)
    tilted = (X_WL @ X_LP).GetAsMatrix4()
    X_WP = planner.X_WP_hat_output_port().Eval(context).GetAsMatrix4()
    assert np.degrees(np.arccos(tilted[2, 2])) > 5
    np.testing.assert_allclose(X_WP[:3, 3], tilted[:3, 3], atol=1e-12)
    np.testing.assert_allclose(X_WP[:3, 2], [0, 0, 1], atol=1e-12)  # level
    yaw = np.arctan2(X_WP[1, 0], X_WP[0, 0])
    np.testing.assert_allclose(yaw, np.arctan2(tilted[1, 0] - tilted[0, 1], tilted[0, 0] + tilted[1, 1]), atol=1e-12)
    # u_place is eq 23's through the levelled phone: the tool over a flat seat.
    X_AG = (RigidTransform(X_WP) @ RigidTransform(X_PS_SEATED) @ X_SG_GRASP).GetAsMatrix4()
    np.testing.assert_allclose(planner.u_place_output_port().Eval(context), pose_command(X_AG), atol=1e-12)


def test_an_invalid_estimate_is_never_used():
    planner = LookThenMovePlanner(mounting="eye_to_hand", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_WL=X_WL)
    _, context = _run(planner, shell_valid=0.0)
    assert planner.shell_valid_output_port().Eval(context)[0] == 0.0
    np.testing.assert_array_equal(planner.X_WS_hat_output_port().Eval(context).GetAsMatrix4(), np.eye(4))


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="mounting"):
        LookThenMovePlanner(mounting="on_the_wall", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_WL=X_WL)
    with pytest.raises(ValueError, match="X_GL"):
        LookThenMovePlanner(mounting="eye_in_hand", X_SG_grasp=X_SG_GRASP, period_s=0.05, X_WL=X_WL)
