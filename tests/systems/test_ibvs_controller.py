"""IbvsController on fixed inputs: feature loss holds the arm and servoing resumes; never NaN."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from eyehand.systems.servo.ibvs_controller import IbvsController
from eyehand.vision import parts
from eyehand.vision.camera_model import project_points, transform_points
from eyehand.vision.pose.stereo import StereoRig

K = np.array([[1000.0, 0, 320.0], [0, 1000.0, 240.0], [0, 0, 1]])
X_LR = np.eye(4)
X_LR[0, 3] = 0.2
RIG = StereoRig(K, (0.0, 0.0), K, (0.0, 0.0), X_LR)
X_LP = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.1, 0.0, 0.6])


_simulators = {}


def _context(controller, *, enable=1.0, phone_valid=1.0):
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    _simulators[id(context)] = simulator
    controller.X_LP_hat_input_port().FixValue(context, X_LP)
    controller.phone_valid_input_port().FixValue(context, [phone_valid])
    controller.X_WG_input_port().FixValue(context, RigidTransform([0.45, 0.0, 0.1]))
    controller.enable_input_port().FixValue(context, [enable])
    controller.X_LS_hat_input_port().FixValue(context, X_LP)
    controller.shell_valid_input_port().FixValue(context, [1.0])
    p_L = np.array([[0.05, 0.02, 0.5]])  # the cup, 0.1 m short of the phone
    for side, X_CL in (("left", np.eye(4)), ("right", np.linalg.inv(X_LR))):
        controller.cup_uv_px_input_port(side).FixValue(context, project_points(transform_points(X_CL, p_L), K)[0])
        controller.cup_visible_input_port(side).FixValue(context, [1.0])
    return context


def _phone_px():
    """The phone's corners seen by each camera (pixels), from X_LP and the rig."""
    X_CL = {"left": np.eye(4), "right": np.linalg.inv(X_LR)}
    return {side: project_points(transform_points(X_CL[side] @ X_LP.GetAsMatrix4(), parts.phone_corners()), K)
            for side in ("left", "right")}


def _set_marks(controller, context, offset_px, visible, right_offset_px=None):
    phone = _phone_px()
    # Before the probe the servo aims probe_m (8 mm by default) above the 2 mm hover.
    desired = controller.desired_marks(phone, hover_m=0.010)
    for side in ("left", "right"):
        controller.phone_uv_px_input_port(side).FixValue(context, phone[side].ravel())
        uv = np.column_stack([desired[side], np.ones(4)]) @ K.T
        offset = offset_px if side == "left" or right_offset_px is None else right_offset_px
        controller.marks_uv_px_input_port(side).FixValue(context, (uv[:, :2] + offset).ravel())
        controller.marks_visible_input_port(side).FixValue(context, np.asarray(visible, float))


def _step(controller, context):
    """Runs the controller's next periodic update (the simulator owns ``context``)."""
    simulator = _simulators[id(context)]
    simulator.AdvanceTo(context.get_time() + controller.period_s)
    return (controller.V_WG_command_output_port().Eval(context),
            controller.holding_still_output_port().Eval(context)[0], controller.error_output_port().Eval(context))


@pytest.mark.parametrize("scheme", ["staged", "stacked"])
def test_feature_loss_holds_and_servoing_resumes(scheme):
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme=scheme, latch_until_s=1.0)
    context = _context(c)
    _set_marks(c, context, [5.0, -3.0], [1, 1, 1, 1])
    V, holding, error = _step(c, context)
    assert holding == 0 and np.linalg.norm(V) > 0 and np.isfinite(V).all()
    assert error[0] == pytest.approx(np.hypot(5, 3), rel=1e-9)
    _set_marks(c, context, [5.0, -3.0], [1, 0, 0, 0])  # three marks are lost in both images
    V, holding, _ = _step(c, context)
    assert holding == 1 and not V.any()
    _set_marks(c, context, [5.0, -3.0], [1, 1, 1, 1])  # they return
    V, holding, _ = _step(c, context)
    assert holding == 0 and np.linalg.norm(V) > 0


def test_without_its_marks_or_the_phone_the_place_servo_is_lost():
    # The Supervisor searches on `lost` (one interface with the eye-in-hand servos): 1 while the place servo holds
    # for lack of what it steers on, 0 once it sees the marks again, and 0 when the phone was never seen in pick.
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme="stacked", latch_until_s=1.0)
    context = _context(c)
    _set_marks(c, context, [5.0, -3.0], [1, 0, 0, 0])
    _, holding, _ = _step(c, context)
    assert holding == 1 and c.lost_output_port().Eval(context)[0] == 1.0
    _set_marks(c, context, [5.0, -3.0], [1, 1, 1, 1])
    _, holding, _ = _step(c, context)
    assert holding == 0 and c.lost_output_port().Eval(context)[0] == 0.0
    unseen = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, latch_until_s=1.0)
    context = _context(unseen, phone_valid=0.0)
    _set_marks(unseen, context, [0.0, 0.0], [1, 1, 1, 1])
    _step(unseen, context)
    assert unseen.lost_output_port().Eval(context)[0] == 1.0  # the phone never seen: nothing to steer on


def test_an_error_no_motion_removes_does_not_keep_it_from_converging():
    # Regression (generalisation sweep, IBVS eye-to-hand repeat 10: 2.6 % intrinsics error): the goal, moved to
    # the images through a believed calibration, disagreed with every pose by 0.8 px, so the RMS error never
    # fell below tol_px (0.5) and the align timed out with the tool at rest. Here the marks sit 0.8 px above
    # their goal in the left image and 0.8 px below it in the right one: a vertical disparity, which no pose of
    # the shell in front of a horizontal pair gives. The twist is nil and the servo converges.
    from eyehand.systems.servo.ibvs_controller import SETTLE_SAMPLES

    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme="stacked", latch_until_s=1.0)
    context = _context(c)
    _set_marks(c, context, [0.0, -0.8], [1, 1, 1, 1], right_offset_px=[0.0, 0.8])
    for _ in range(SETTLE_SAMPLES):
        V, holding, error = _step(c, context)
    assert error[0] == pytest.approx(0.8, rel=1e-9)  # the error seen: above tol_px
    assert holding == 0 and np.linalg.norm(V[3:]) < 1e-3 and np.linalg.norm(V[:3]) < 1e-4  # rad/s, m/s
    assert c.converged_output_port().Eval(context)[0] == 1.0
    _set_marks(c, context, [0.0, 0.8], [1, 1, 1, 1])  # 0.8 px in both: a shift some motion removes
    for _ in range(2 * SETTLE_SAMPLES):
        _step(c, context)
    assert c.converged_output_port().Eval(context)[0] == 0.0


@pytest.mark.parametrize("scheme", ["staged", "stacked"])
def test_the_final_fit_turns_only_about_the_vertical_and_keeps_the_cup_level(scheme):
    # Generalisation trials 64 and 92 (2.6 % intrinsic error, 9 mm hand-eye): the six-DOF fit answered a goal the
    # marks could not all meet with a 1 deg tilt and a yaw; the seat pressed the shell flat and left 0.6 deg of
    # yaw. Here the left image's marks are 1 px apart from their goal in a pattern the right image does not
    # share (up at the shell's +x end, down at its -x end): the final fit (stage 2, or stacked) turns the level
    # tool about the world's vertical only, with no tilt (1e-12 rad/s); a tilted tool is turned level.
    X_WG_level = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.45, 0.0, 0.1])
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme=scheme, latch_until_s=1.0,
                       stage_px=5.0)
    context = _context(c)
    c.X_WG_input_port().FixValue(context, X_WG_level)
    _set_marks(c, context, [0.0, 0.0], [1, 1, 1, 1])
    left = c.marks_uv_px_input_port("left").Eval(context).reshape(4, 2).copy()
    left[:, 1] += np.where(parts.shell_marks()[:, 0] > 0, 1.0, -1.0)
    c.marks_uv_px_input_port("left").FixValue(context, left.ravel())
    for _ in range(2):  # staged: stage 1, then (its error under stage_px) stage 2
        V, holding, _ = _step(c, context)
    assert holding == 0 and np.linalg.norm(V) > 1e-6
    np.testing.assert_allclose(V[:2], 0.0, atol=1e-12)  # w in W: about z only
    c.X_WG_input_port().FixValue(context, RigidTransform(RotationMatrix.MakeXRotation(np.pi - 0.02),
                                                        [0.45, 0.0, 0.1]))
    V, _, _ = _step(c, context)
    assert V[0] == pytest.approx(0.02 * c.gain, rel=1e-6)  # levelled at the gain, about x back to level


def test_disabled_or_without_the_phone_it_outputs_zero():
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05)
    context = _context(c, enable=0.0)
    _set_marks(c, context, [5.0, -3.0], [1, 1, 1, 1])
    V, holding, _ = _step(c, context)
    assert not V.any() and holding == 0
    context = _context(c, phone_valid=0.0)  # never saw the phone: nothing to servo to, so hold
    _set_marks(c, context, [5.0, -3.0], [1, 1, 1, 1])
    V, holding, _ = _step(c, context)
    assert not V.any() and holding == 1


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="scheme"):
        IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme="zigzag")
    with pytest.raises(ValueError, match="interaction"):
        IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, interaction="best")
    with pytest.raises(ValueError, match="gain"):
        IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, gain=-1.0)


def test_pick_mode_servos_the_cup_and_holds_without_it():
    # enable = 2: the cup's bellows (triangulated) goes to the approach point over the latched shell; the
    # twist points from the cup to that point. Without the cup in both images it holds.
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, latch_until_s=1.0, approach_m=0.05)
    context = _context(c, enable=2.0)
    _set_marks(c, context, [0.0, 0.0], [1, 1, 1, 1])
    V, holding, error = _step(c, context)
    assert holding == 0 and np.isfinite(V).all() and np.linalg.norm(V[3:]) > 0
    assert error[0] > 0  # mm from the approach point
    c.cup_visible_input_port("right").FixValue(context, [0.0])
    V, holding, _ = _step(c, context)
    assert holding == 1 and not V.any()


def test_desired_marks_are_the_seated_marks_as_each_camera_sees_them():
    # Exact calibration: the homography transfer plus the modelled parallax puts the marks where the shell
    # seated hover_m above the phone projects (to 1e-9 in normalised coordinates); a measured slope of the
    # right size gives the same.
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, hover_m=0.002)
    X_Z = np.eye(4)
    X_Z[2, 3] = 0.002
    phone = _phone_px()
    desired = c.desired_marks(phone)
    for side, X_CL in (("left", np.eye(4)), ("right", np.linalg.inv(X_LR))):
        p = transform_points(X_CL @ X_LP.GetAsMatrix4() @ parts.X_PS_SEATED @ X_Z, parts.shell_marks())
        np.testing.assert_allclose(desired[side], p[:, :2] / p[:, 2:], atol=1e-9)


def test_a_probe_that_starts_on_a_lost_frame_still_measures_the_parallax():
    # Regression (faults sweep trial 24: 18 % of frames lost): the probe's first sample was a lost frame (every
    # mark unseen), it was taken as the reference all the same, nothing was measured, and the servo went back
    # to the pre-probe goal and finished 2 mm off (taking the first frame that sees the marks instead did not
    # do: two frames lost, and the tool was past half the probe). The reference is now the converged servo's
    # last sample, at rest before the probe.
    c = IbvsController(rig=RIG, X_WL=RigidTransform(), period_s=0.05, scheme="stacked", latch_until_s=1.0)
    context = _context(c)
    _set_marks(c, context, [0.0, 0.0], [1, 1, 1, 1])  # at the pre-probe goal, 10 mm above the seat
    _step(c, context)
    c.enable_input_port().FixValue(context, [3.0])  # the probe
    _set_marks(c, context, [0.0, 0.0], [0, 0, 0, 0])  # two lost frames: no mark seen
    _step(c, context)
    _step(c, context)
    # The tool 8 mm lower; the marks where they show 2 mm above the seat, then a lost frame at the probe's end.
    c.X_WG_input_port().FixValue(context, RigidTransform([0.45, 0.0, 0.1 - 0.008]))
    phone = _phone_px()
    low = c.desired_marks(phone, hover_m=0.002)
    for side in ("left", "right"):
        uv = np.column_stack([low[side], np.ones(4)]) @ K.T
        c.marks_uv_px_input_port(side).FixValue(context, uv[:, :2].ravel())
        c.marks_visible_input_port(side).FixValue(context, np.ones(4))
    _step(c, context)
    for side in ("left", "right"):
        c.marks_visible_input_port(side).FixValue(context, np.zeros(4))
    _step(c, context)
    for side in ("left", "right"):
        c.marks_visible_input_port(side).FixValue(context, np.ones(4))
    c.enable_input_port().FixValue(context, [1.0])
    _, holding, error = _step(c, context)
    # The goal is now 2 mm above the seat with the measured parallax: the marks, shown at the modelled one, are
    # on it within 0.1 px (measured 0.04 px: the modelled parallax is not quite linear in height, and the probe
    # extrapolates its 8 mm slope over the height above the phone); the pre-probe goal, 8 mm higher, is over 1 px
    # away.
    high = c.desired_marks(phone, hover_m=0.010)
    assert np.sqrt(np.mean(np.sum(((low["left"] - high["left"]) * 1000.0) ** 2, axis=1))) > 1.0
    assert holding == 0 and error[0] < 0.1
