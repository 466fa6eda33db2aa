"""SightPoseEstimator on fixed inputs: the place error from triangulated dots and rims, and the probe that
measures the vertical instead of believing the hand-eye rotation, in the place and in the pick."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from eyehand.systems.perception.sight_pose_estimator import SightPoseEstimator
from eyehand.systems.task.supervisor import X_SG_GRASP
from eyehand.vision import parts
from eyehand.vision.camera_model import transform_points
from eyehand.vision.pose.stereo import StereoRig
from eyehand.vision.servo.laws import pose_error_camera

K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
X_LR = np.eye(4)
X_LR[0, 3] = 0.07
RIG = StereoRig(K, (0.0, 0.0), K, (0.0, 0.0), X_LR)
# The left camera 125 mm above the hole over dot 0, looking along the tool's axis (down); the controller
# believes it turned 2 deg about its x axis (a hand-eye rotation error).
X_GL = RigidTransform([-0.035, -0.012, -0.125])
X_GL_BELIEVED = X_GL @ RigidTransform(RotationMatrix.MakeXRotation(np.radians(2.0)), [0, 0, 0])
X_WG = RigidTransform(RollPitchYaw(np.pi, 0, np.pi), [0.45, -0.06, 0.03])
HOVER, PROBE = 0.002, 0.005
THICK = parts.SHELL_SIZE[2]


def _rims_W(X_WG):
    return transform_points(X_WG.GetAsMatrix4() @ X_SG_GRASP.inverse().GetAsMatrix4(), parts.sight_centers())


# The phone's dots: straight below the rims by the thickness, the hover and the probe height (the first goal).
DOTS_W = _rims_W(X_WG) + [0.0, 0.0, -(THICK + HOVER + PROBE)]


def _show(estimator, context, X_WG):
    """The dots and rims as both cameras on the tool at X_WG see them (exact pixels, all whole)."""
    for side, X_LC in (("left", np.eye(4)), ("right", X_LR)):
        X_CW = np.linalg.inv(X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4() @ X_LC)
        p_C = transform_points(X_CW, np.vstack([DOTS_W, _rims_W(X_WG)]))
        uv = (p_C / p_C[:, 2:]) @ K.T
        for target in ("sight", "glimpses"):
            estimator.uv_px_input_port(target, side).FixValue(context, uv[:, :2].ravel())
            estimator.visible_input_port(target, side).FixValue(context, np.ones(4))
        for target, rows in (("holes", 2), ("cup", 1), ("phone_dots", 2)):
            estimator.uv_px_input_port(target, side).FixValue(context, np.zeros(2 * rows))
            estimator.visible_input_port(target, side).FixValue(context, np.zeros(rows))
    estimator.X_WG_input_port().FixValue(context, X_WG)


def _step(estimator, simulator, context, enable):
    estimator.enable_input_port().FixValue(context, [enable])
    simulator.AdvanceTo(context.get_time() + estimator.period_s)
    return pose_error_camera(estimator.X_LO_hat_output_port().Eval(context).GetAsMatrix4(),
                             estimator.X_LO_desired_output_port().Eval(context).GetAsMatrix4())


def test_the_probe_measures_the_vertical_that_the_believed_rotation_gets_wrong():
    estimator = SightPoseEstimator(rig=RIG, X_GL=X_GL_BELIEVED, period_s=0.05, hover_m=HOVER, probe_m=PROBE)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    _show(estimator, context, X_WG)
    # Before the probe the drop is modelled along the believed cup axis, 2 deg off: the 10 mm drop then reads
    # as 10 mm x sin(2 deg) = 0.35 mm of error although the shell is right above its seat. The tilt (the arm's
    # vertical against the cup axis, both through the same believed rotation) is zero, as it truly is.
    e = _step(estimator, simulator, context, 1.0)
    assert estimator.valid_output_port().Eval(context)[0] == 1 and estimator.active_output_port().Eval(context)[0] == 1
    # (2 um: the chord 2 sin(1 deg) against sin(2 deg), and rounding)
    assert abs(np.linalg.norm(e[:3]) - (THICK + HOVER + PROBE) * np.sin(np.radians(2.0))) < 2e-6
    assert np.linalg.norm(e[3:]) < 1e-9
    # The probe: the tool straight down by PROBE (sampled at its start and its end, the controller off).
    _step(estimator, simulator, context, 3.0)
    assert estimator.active_output_port().Eval(context)[0] == 0
    X_WG_low = RigidTransform(X_WG.rotation(), X_WG.translation() - [0, 0, PROBE])
    _show(estimator, context, X_WG_low)
    _step(estimator, simulator, context, 3.0)
    # At the hover, the drop along the dots' measured motion: no error left (exact pixels; 1 um of rounding in
    # the triangulation), and converged after three samples.
    for _ in range(3):
        e = _step(estimator, simulator, context, 1.0)
        assert np.linalg.norm(e[:3]) < 1e-6 and np.linalg.norm(e[3:]) < 1e-9
    assert estimator.converged_output_port().Eval(context)[0] == 1


def test_a_dot_seen_by_one_camera_only_is_no_estimate():
    estimator = SightPoseEstimator(rig=RIG, X_GL=X_GL, period_s=0.05)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    _show(estimator, context, X_WG)
    for target in ("sight", "glimpses"):  # the right camera loses dot 1 (and so its rim's row)
        estimator.visible_input_port(target, "right").FixValue(context, [1.0, 0.0, 1.0, 0.0])
    _step(estimator, simulator, context, 1.0)
    assert estimator.valid_output_port().Eval(context)[0] == 0
    assert estimator.converged_output_port().Eval(context)[0] == 0


def test_the_coarse_stage_takes_the_dots_beside_the_shell_and_keeps_them_in_the_world():
    # No dot through the holes; both dots seen beside the shell, 30 mm along the world's -y of where the holes
    # would be over them (at the first goal's height), the rims seen as holes. D's error must be that 30 mm
    # (to 1e-9 m: exact pixels and calibration); hidden afterwards (the shell over them), D is kept. Before any
    # is seen, the estimator is lost.
    estimator = SightPoseEstimator(rig=RIG, X_GL=X_GL, period_s=0.05, hover_m=HOVER, probe_m=PROBE)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    _show(estimator, context, X_WG)
    shift = np.array([0.0, -0.03, 0.0])

    def show_beside(dots_seen):
        for side, X_LC in (("left", np.eye(4)), ("right", X_LR)):
            X_CW = np.linalg.inv(X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4() @ X_LC)
            dots, rims = (transform_points(X_CW, p) for p in (DOTS_W + shift, _rims_W(X_WG)))
            for target in ("sight", "glimpses"):
                estimator.visible_input_port(target, side).FixValue(context, np.zeros(4))
            estimator.uv_px_input_port("phone_dots", side).FixValue(context,
                                                                   ((dots / dots[:, 2:]) @ K.T)[:, :2].ravel())
            estimator.visible_input_port("phone_dots", side).FixValue(context, np.full(2, float(dots_seen)))
            estimator.uv_px_input_port("holes", side).FixValue(context, ((rims / rims[:, 2:]) @ K.T)[:, :2].ravel())
            estimator.visible_input_port("holes", side).FixValue(context, np.ones(2))

    show_beside(False)  # the holes seen, no dot anywhere (the shell over them): no estimate, lost
    _step(estimator, simulator, context, 1.0)
    assert estimator.valid_output_port().Eval(context)[0] == 0 and estimator.lost_output_port().Eval(context)[0] == 1
    show_beside(True)
    e = _step(estimator, simulator, context, 1.0)
    assert estimator.valid_output_port().Eval(context)[0] == 1 and estimator.stage_output_port().Eval(context)[0] == 0
    X_WL = X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4()
    np.testing.assert_allclose(X_WL[:3, :3] @ e[:3], shift, atol=1e-9)
    np.testing.assert_allclose(e[3:], 0.0, atol=1e-9)
    for side in ("left", "right"):
        estimator.visible_input_port("phone_dots", side).FixValue(context, np.zeros(2))
    np.testing.assert_allclose(_step(estimator, simulator, context, 1.0), e, atol=1e-12)
    assert estimator.converged_output_port().Eval(context)[0] == 0  # a coarse goal never counts as converged
    assert estimator.lost_output_port().Eval(context)[0] == 0  # a kept goal: not lost


def test_the_pick_probe_measures_the_descent_that_the_believed_cup_axis_gets_wrong():
    # The pick: the shell flat on the table, the tool right over its centre, 75 mm up (the approach height plus
    # the probe); the controller believes the cameras turned 2 deg about L's y (the shell's origin off its holes
    # then stays where it is: y is kept). Before the probe the approach point lies along the believed cup axis:
    # its 75 mm lever (the approach, the probe and the bellows 5 mm behind the face) reads as 75 mm x 2 sin(1 deg)
    # = 2.6 mm of error. The probe, straight down by 20 mm, measures the descent as the pair sees it; at the
    # approach height only the bellows' 5 mm along the believed axis remain: 0.17 mm. (2 um: rounding.)
    from eyehand.vision.features.marks import CUP_MARK_Z_G

    approach, probe = 0.05, 0.02
    X_GL_turned = X_GL @ RigidTransform(RotationMatrix.MakeYRotation(np.radians(2.0)), [0, 0, 0])
    estimator = SightPoseEstimator(rig=RIG, X_GL=X_GL_turned, period_s=0.05, approach_m=approach,
                                   pick_probe_m=probe)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    X_WS = RigidTransform(RotationMatrix.MakeZRotation(np.radians(8.0)), [0.45, 0.06, THICK])
    holes_W = transform_points(X_WS.GetAsMatrix4(), parts.sight_centers())
    estimator.X_LS_hat_input_port().FixValue(context, RigidTransform())
    estimator.shell_valid_input_port().FixValue(context, [0.0])  # no outline: the believed cup axis

    def show(height):
        X_WG = RigidTransform((X_WS @ X_SG_GRASP).rotation(), X_WS.translation() + [0, 0, height])
        for side, X_LC in (("left", np.eye(4)), ("right", X_LR)):
            X_CW = np.linalg.inv(X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4() @ X_LC)
            p_C = transform_points(X_CW, np.vstack([(X_WG @ [0, 0, CUP_MARK_Z_G])[None], holes_W]))
            uv = ((p_C / p_C[:, 2:]) @ K.T)[:, :2]
            for target, points in (("cup", uv[:1]), ("holes", uv[1:])):
                estimator.uv_px_input_port(target, side).FixValue(context, points.ravel())
                estimator.visible_input_port(target, side).FixValue(context, np.ones(len(points)))
            for target, rows in (("sight", 4), ("glimpses", 4), ("phone_dots", 2)):  # none seen
                estimator.uv_px_input_port(target, side).FixValue(context, np.zeros(2 * rows))
                estimator.visible_input_port(target, side).FixValue(context, np.zeros(rows))
        estimator.X_WG_input_port().FixValue(context, X_WG)

    show(approach + probe)
    e = _step(estimator, simulator, context, 2.0)
    assert estimator.valid_output_port().Eval(context)[0] == 1
    assert abs(np.linalg.norm(e[:3]) - (approach + probe - CUP_MARK_Z_G) * 2 * np.sin(np.radians(1.0))) < 2e-6
    _step(estimator, simulator, context, 4.0)  # the probe: sampled at its start and its end, the law off
    assert estimator.active_output_port().Eval(context)[0] == 0
    show(approach)
    _step(estimator, simulator, context, 4.0)
    e = _step(estimator, simulator, context, 2.0)
    assert abs(np.linalg.norm(e[:3]) - (-CUP_MARK_Z_G) * 2 * np.sin(np.radians(1.0))) < 2e-6


def test_the_pick_keeps_the_shell_in_the_world_while_its_holes_are_hidden():
    # The pick 75 mm above the shell with the exact X_GL; then the bellows hide both holes in both views and the
    # outline is cut. Before, the estimator gave no goal there and the servo held where it was (under GL
    # rendering the approach timed out so). Now the shell's last measured pose is kept in W: with the tool moved
    # 10 mm along the world's x, the shell is where that motion puts it in L (to 1e-9 m: exact pixels and
    # calibration), the goal (from the cup, seen as before) is unchanged, and the sample is marked goal_kept
    # and never converged. Once the holes show again, the measurement takes over.
    from eyehand.vision.features.marks import CUP_MARK_Z_G

    estimator = SightPoseEstimator(rig=RIG, X_GL=X_GL, period_s=0.05, approach_m=0.05)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    X_WS = RigidTransform(RotationMatrix.MakeZRotation(np.radians(8.0)), [0.45, 0.06, THICK])
    holes_W = transform_points(X_WS.GetAsMatrix4(), parts.sight_centers())
    estimator.X_LS_hat_input_port().FixValue(context, RigidTransform())
    estimator.shell_valid_input_port().FixValue(context, [0.0])
    X_WG_over = RigidTransform((X_WS @ X_SG_GRASP).rotation(), X_WS.translation() + [0, 0, 0.075])

    def show(X_WG, holes_seen):
        for side, X_LC in (("left", np.eye(4)), ("right", X_LR)):
            X_CW = np.linalg.inv(X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4() @ X_LC)
            p_C = transform_points(X_CW, np.vstack([(X_WG @ [0, 0, CUP_MARK_Z_G])[None], holes_W]))
            uv = ((p_C / p_C[:, 2:]) @ K.T)[:, :2]
            estimator.uv_px_input_port("cup", side).FixValue(context, uv[0])
            estimator.visible_input_port("cup", side).FixValue(context, [1.0])
            estimator.uv_px_input_port("holes", side).FixValue(context, uv[1:].ravel())
            estimator.visible_input_port("holes", side).FixValue(context, np.full(2, float(holes_seen)))
            for target, rows in (("sight", 4), ("glimpses", 4), ("phone_dots", 2)):
                estimator.uv_px_input_port(target, side).FixValue(context, np.zeros(2 * rows))
                estimator.visible_input_port(target, side).FixValue(context, np.zeros(rows))
        estimator.X_WG_input_port().FixValue(context, X_WG)

    def outputs():
        return (estimator.X_LO_hat_output_port().Eval(context).GetAsMatrix4(),
                estimator.X_LO_desired_output_port().Eval(context).GetAsMatrix4(),
                *(estimator.GetOutputPort(n).Eval(context)[0] for n in ("valid", "goal_kept", "converged")))

    show(X_WG_over, True)
    _step(estimator, simulator, context, 2.0)
    X_LS, X_LS_desired, valid, kept, _ = outputs()
    assert (valid, kept) == (1, 0)
    X_WG_moved = RigidTransform([0.01, 0.0, 0.0]) @ X_WG_over
    show(X_WG_moved, False)
    for _ in range(5):
        _step(estimator, simulator, context, 2.0)
        X_LS_kept, X_LS_desired_kept, valid, kept, converged = outputs()
        assert (valid, kept, converged) == (1, 1, 0)
    X_WL = (X_WG_over @ X_GL).GetAsMatrix4()
    X_WL_moved = (X_WG_moved @ X_GL).GetAsMatrix4()
    np.testing.assert_allclose(X_LS_kept, np.linalg.inv(X_WL_moved) @ X_WL @ X_LS, atol=1e-9)
    np.testing.assert_allclose(X_LS_desired_kept, X_LS_desired, atol=1e-9)
    show(X_WG_moved, True)
    _step(estimator, simulator, context, 2.0)
    X_LS_seen, _, valid, kept, _ = outputs()
    assert (valid, kept) == (1, 0)
    np.testing.assert_allclose(X_LS_seen, X_LS_kept, atol=1e-9)  # the shell has not moved: the same pose
