"""IbvsEyeInHandController on fixed inputs: feature loss holds the arm and servoing resumes; never NaN."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from eyehand.systems.servo.ibvs_eye_in_hand_controller import IbvsEyeInHandController
from eyehand.systems.task.supervisor import X_SG_GRASP
from eyehand.vision import parts
from eyehand.vision.camera_model import transform_points
from eyehand.vision.pose.stereo import StereoRig
from eyehand.vision.servo.sight import sight_goal

K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
X_LR = np.eye(4)
X_LR[0, 3] = 0.07
RIG = StereoRig(K, (0.0, 0.0), K, (0.0, 0.0), X_LR)
# The left camera 125 mm straight above the hole over dot 0, looking along the tool's axis (down).
X_GL = RigidTransform([-0.035, -0.012, -0.125])
X_WG = RigidTransform(RollPitchYaw(np.pi, 0, np.pi), [0.45, -0.06, 0.03])
X_CL = {"left": np.eye(4), "right": np.linalg.inv(X_LR)}


def _controller():
    return IbvsEyeInHandController(rig=RIG, X_GL=X_GL, period_s=0.05, hover_m=0.002, probe_m=0.005)


def _context(controller, enable=1.0):
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    controller.X_WG_input_port().FixValue(context, X_WG)
    controller.enable_input_port().FixValue(context, [enable])
    return simulator, context


def _set_sight(controller, context, offset_px, visible, right_offset_px=None):
    """Rims where the nominal grasp puts them; dots offset_px (right camera: right_offset_px, default the same)
    from where the (modelled) goal wants them."""
    p_GH = transform_points(X_SG_GRASP.inverse().GetAsMatrix4(), parts.sight_centers())
    X_WL = X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4()
    for side in ("left", "right"):
        X_CG = X_CL[side] @ np.linalg.inv(X_GL.GetAsMatrix4())
        p_CH = transform_points(X_CG, p_GH)
        rim_xy = p_CH[:, :2] / p_CH[:, 2:]
        down_C = (X_WL @ np.linalg.inv(X_CL[side]))[:3, :3].T @ [0, 0, -1.0]
        # Before the probe: the goal is probe_m above the hover.
        goal = sight_goal(rim_xy, parts.SHELL_SIZE[2] + 0.002 + 0.005, down_C=down_C, Z_rim=p_CH[:, 2])
        dots = np.column_stack([goal, np.ones(2)]) @ K.T
        rims = np.column_stack([rim_xy, np.ones(2)]) @ K.T
        shift = offset_px if side == "left" or right_offset_px is None else right_offset_px
        uv = np.vstack([dots[:, :2] + shift, rims[:, :2]])
        for name in ("sight", "glimpses"):  # whole dots, and the same as glimpses (no dot partly hidden)
            controller.uv_px_input_port(name, side).FixValue(context, uv.ravel())
            controller.visible_input_port(name, side).FixValue(context, np.asarray(visible * 2, float))


def _step(controller, simulator, context):
    simulator.AdvanceTo(context.get_time() + controller.period_s)
    return (controller.V_WG_command_output_port().Eval(context),
            controller.holding_still_output_port().Eval(context)[0], controller.error_output_port().Eval(context),
            controller.stage_output_port().Eval(context)[0])


def test_feature_loss_holds_and_servoing_resumes():
    c = _controller()
    simulator, context = _context(c)
    _set_sight(c, context, [5.0, -3.0], [1, 1])
    V, holding, error, stage = _step(c, simulator, context)
    assert holding == 0 and np.linalg.norm(V) > 0 and np.isfinite(V).all() and stage == 2
    np.testing.assert_allclose(error, [np.hypot(5, 3)] * 2, rtol=1e-9)
    _set_sight(c, context, [5.0, -3.0], [1, 0])  # dot 1 is lost in both images: yaw is not seen
    V, holding, _, _ = _step(c, simulator, context)
    assert holding == 1 and not V.any()
    _set_sight(c, context, [5.0, -3.0], [1, 1])  # it returns
    V, holding, _, _ = _step(c, simulator, context)
    assert holding == 0 and np.linalg.norm(V) > 0


def test_it_converges_on_the_error_the_law_corrects_not_on_a_residual_no_motion_removes():
    # The pair is displaced along its x only, so a point's y is the same in both images whatever the motion: dots
    # seen 4 px lower in the left image and 4 px higher in the right (a vertical disparity, as a shell held a
    # little tilted and a wrong calibration leave) are an error no motion removes. The servo converges on it
    # (the RMS error, 4 px, is over the pre-probe tolerance of 3 px: the generalisation sweep's align timed out
    # at 0.9 px of such a residual after the probe). An error the law does correct, 4 px along x in both
    # images, keeps it from converging.
    for right, expected in (([0.0, -4.0], 1.0), ([4.0, 0.0], 0.0)):
        c = _controller()
        simulator, context = _context(c)
        _set_sight(c, context, [right[0], -right[1]] if right[1] else right, [1, 1], right_offset_px=right)
        for _ in range(6):
            V, holding, error, stage = _step(c, simulator, context)
        assert holding == 0 and stage == 2
        np.testing.assert_allclose(error, [4.0, 4.0], rtol=1e-9)
        assert c.converged_output_port().Eval(context)[0] == expected, right


def test_the_tool_moves_the_way_that_reduces_the_error():
    # Dots seen 5 px right of their goal in both images: the cameras (and the tool) must move right, along
    # the cameras' +x, which is the tool's +x here.
    c = _controller()
    simulator, context = _context(c)
    _set_sight(c, context, [5.0, 0.0], [1, 1])
    V, _, _, _ = _step(c, simulator, context)
    v_G = X_WG.rotation().inverse() @ V[3:]
    assert v_G[0] > 0 and abs(v_G[1]) < 0.1 * v_G[0]


def test_disabled_it_outputs_zero_and_bad_options_are_named():
    c = _controller()
    simulator, context = _context(c, enable=0.0)
    _set_sight(c, context, [5.0, -3.0], [1, 1])
    V, holding, _, stage = _step(c, simulator, context)
    assert not V.any() and holding == 0 and stage == 0
    with pytest.raises(ValueError, match="interaction"):
        IbvsEyeInHandController(rig=RIG, X_GL=X_GL, period_s=0.05, interaction="best")
    with pytest.raises(ValueError, match="probe_m"):
        IbvsEyeInHandController(rig=RIG, X_GL=X_GL, period_s=0.05, probe_m=0.0)


def _set_beside(controller, context, shift_W, dots_visible):
    """No dot through the holes; the rims at the nominal grasp and both dots seen beside the shell, where the
    rims would be over them (at the unprobed goal's height) after the tool moved by shift_W (m, world)."""
    p_GH = transform_points(X_SG_GRASP.inverse().GetAsMatrix4(), parts.sight_centers())
    p_WH = transform_points(X_WG.GetAsMatrix4(), p_GH)
    p_WD = p_WH + shift_W - [0.0, 0.0, parts.SHELL_SIZE[2] + 0.002 + 0.005]
    X_WL = X_WG.GetAsMatrix4() @ X_GL.GetAsMatrix4()
    for side in ("left", "right"):
        X_CW = X_CL[side] @ np.linalg.inv(X_WL)
        rims, dots = (transform_points(X_CW, p) for p in (p_WH, p_WD))
        rims_uv = (rims / rims[:, 2:]) @ K.T
        dots_uv = (dots / dots[:, 2:]) @ K.T
        for name in ("sight", "glimpses"):
            controller.uv_px_input_port(name, side).FixValue(context, np.zeros(8))
            controller.visible_input_port(name, side).FixValue(context, np.zeros(4))
        controller.uv_px_input_port("holes", side).FixValue(context, rims_uv[:, :2].ravel())
        controller.visible_input_port("holes", side).FixValue(context, np.ones(2))
        controller.uv_px_input_port("phone_dots", side).FixValue(context, dots_uv[:, :2].ravel())
        controller.visible_input_port("phone_dots", side).FixValue(context, np.full(2, float(dots_visible)))


def test_the_coarse_stage_moves_the_holes_towards_the_dots_seen_beside_the_shell_and_keeps_its_goal():
    # The dots 30 mm along the world's -y of where the holes would be over them: the tool must go that way, at
    # the saturated speed (gain 2/s x 30 mm > 50 mm/s), with no turn (to 1e-6: exact features, exact calibration).
    c = _controller()
    simulator, context = _context(c)
    shift = np.array([0.0, -0.03, 0.0])
    _set_beside(c, context, shift, dots_visible=True)
    V, holding, _, stage = _step(c, simulator, context)
    assert holding == 0 and stage == 0
    np.testing.assert_allclose(V[3:], 0.05 * shift / np.linalg.norm(shift), atol=1e-6)
    np.testing.assert_allclose(V[:3], 0.0, atol=1e-6)
    _set_beside(c, context, shift, dots_visible=False)  # the shell now covers the dots: the goal is kept
    V_kept, holding, _, _ = _step(c, simulator, context)
    assert holding == 0
    np.testing.assert_allclose(V_kept, V, atol=1e-12)


def test_with_no_dots_seen_anywhere_it_holds_and_is_lost_until_it_sees_them():
    c = _controller()
    simulator, context = _context(c)
    _set_beside(c, context, np.zeros(3), dots_visible=False)
    V, holding, _, _ = _step(c, simulator, context)
    assert holding == 1 and not V.any()
    assert c.lost_output_port().Eval(context)[0] == 1.0  # the Supervisor may search
    _set_beside(c, context, np.array([0.0, -0.03, 0.0]), dots_visible=True)
    _step(c, simulator, context)
    assert c.lost_output_port().Eval(context)[0] == 0.0
    _set_beside(c, context, np.zeros(3), dots_visible=False)  # covered again: the goal is kept, not lost
    _, holding, _, _ = _step(c, simulator, context)
    assert holding == 0 and c.lost_output_port().Eval(context)[0] == 0.0
