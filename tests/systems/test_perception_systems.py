"""FeatureExtractor, StereoPoseEstimator and PlanarPoseEstimator: port contracts, Calc with fixed inputs, and
zero-order hold between samples."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U

from eyehand.systems.perception.feature_extractor import FeatureExtractor
from eyehand.systems.perception.planar_pose_estimator import PlanarPoseEstimator
from eyehand.systems.perception.stereo_pose_estimator import StereoPoseEstimator
from eyehand.vision import parts
from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points
from eyehand.vision.features.detect import dot_target_points, find_features
from eyehand.vision.pose.stereo import StereoRig, rotation_from_fixed_angles_xyz
from tests.conftest import pose_xyz_rpy
from tests.vision.test_features import DIST, K, scene

PERIOD = 0.05
# Exact inputs give exact estimates: 1e-9 m and 1e-9 in rotation entries (round-off of the closed forms).
EXACT = 1e-9


def _names(ports):
    return [p.get_name() for p in ports]


def _inputs(system):
    return _names(system.get_input_port(i) for i in range(system.num_input_ports()))


def _outputs(system):
    return _names(system.get_output_port(i) for i in range(system.num_output_ports()))


def _rgba(rgb):
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[..., :3] = rgb
    image.mutable_data[..., 3] = 255
    return image


_pose = pose_xyz_rpy


def _rigid(X):
    return RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])


# --------------------------------------------------------------------------
# FeatureExtractor
# --------------------------------------------------------------------------


def test_feature_extractor_ports():
    extractor = FeatureExtractor(K=K, dist=DIST, targets=("shell", "phone", "dots"), period_s=PERIOD)
    assert _inputs(extractor) == ["image", "frame_stamp"]
    assert _outputs(extractor) == ["shell_uv_px", "shell_visible", "phone_uv_px", "phone_visible", "dots_uv_px",
                                   "dots_visible"]
    assert extractor.image_input_port().get_name() == "image"
    sizes = {"shell_uv_px": 8, "shell_visible": 4, "phone_uv_px": 8, "phone_visible": 4, "dots_uv_px": 16,
             "dots_visible": 8}
    for name, size in sizes.items():
        port = getattr(extractor, f"{name}_output_port")()
        assert port.get_name() == name and port.size() == size
    assert extractor.uv_px_output_port("dots").get_name() == "dots_uv_px"
    # Outputs come from state only, and are zeros (never NaN) before any image.
    assert not extractor.HasAnyDirectFeedthrough()
    context = extractor.CreateDefaultContext()
    for name in sizes:
        np.testing.assert_array_equal(extractor.GetOutputPort(name).Eval(context), 0.0)
    only_shell = FeatureExtractor(K=K, targets=("shell",), period_s=PERIOD)
    assert _outputs(only_shell) == ["shell_uv_px", "shell_visible"]
    with pytest.raises(ValueError, match="phone_uv_px"):
        only_shell.phone_uv_px_output_port()


def test_feature_extractor_arguments():
    with pytest.raises(ValueError, match="targets"):
        FeatureExtractor(K=K, targets=("shell", "board"), period_s=PERIOD)
    with pytest.raises(ValueError, match="targets"):
        FeatureExtractor(K=K, targets=("shell", "shell"), period_s=PERIOD)
    with pytest.raises(ValueError, match="period_s"):
        FeatureExtractor(K=K, period_s=0.0)
    with pytest.raises(ValueError, match="offset_s"):
        FeatureExtractor(K=K, period_s=PERIOD, offset_s=-1.0)
    with pytest.raises(ValueError, match="K"):
        FeatureExtractor(K=np.eye(2), period_s=PERIOD)


def test_feature_extractor_samples_and_holds():
    image, truth = scene()
    other, _ = scene(shell_xy_yaw=(0.03, 0.08, 40.0))
    # (jump_px 0: the other image moves the shell by 30 mm and 40 deg between two frames; the gate's own test
    # is below)
    extractor = FeatureExtractor(K=K, dist=DIST, period_s=PERIOD, offset_s=0.01, jump_px=0.0)
    simulator = Simulator(extractor)
    context = simulator.get_mutable_context()
    extractor.image_input_port().FixValue(context, _rgba(image))
    extractor.frame_stamp_input_port().FixValue(context, [0.0, 0.0])
    simulator.Initialize()  # the initialisation sample
    expected = find_features(image, K, DIST)
    for name in ("shell", "phone"):
        uv = extractor.uv_px_output_port(name).Eval(context)
        np.testing.assert_array_equal(uv, expected[name].uv_px.ravel())
        np.testing.assert_array_equal(extractor.visible_output_port(name).Eval(context), 1.0)
        assert np.abs(uv.reshape(4, 2) - truth[name]).max() < 0.2
    held = extractor.shell_uv_px_output_port().Eval(context).copy()
    # A new image: nothing changes before the next sample at t = 0.01 s ...
    extractor.image_input_port().FixValue(context, _rgba(other))
    extractor.frame_stamp_input_port().FixValue(context, [0.01, 1.0])
    simulator.AdvanceTo(0.009)
    np.testing.assert_array_equal(extractor.shell_uv_px_output_port().Eval(context), held)
    # ... and after it the outputs are the new image's.
    simulator.AdvanceTo(0.011)
    np.testing.assert_array_equal(extractor.shell_uv_px_output_port().Eval(context),
                                  find_features(other, K, DIST)["shell"].uv_px.ravel())
    # The same frame again (a lost capture: its stamp has not moved): no new measurement, nothing visible.
    simulator.AdvanceTo(0.061)
    np.testing.assert_array_equal(extractor.shell_visible_output_port().Eval(context), 0.0)
    extractor.frame_stamp_input_port().FixValue(context, [0.11, 3.0])  # the next frame: seen again
    simulator.AdvanceTo(0.111)
    np.testing.assert_array_equal(extractor.shell_visible_output_port().Eval(context), 1.0)
    # A blank image: flags and pixels go to zero at the next sample (t = 0.16 s).
    extractor.image_input_port().FixValue(context, _rgba(np.full_like(image, 200)))
    extractor.frame_stamp_input_port().FixValue(context, [0.16, 4.0])
    simulator.AdvanceTo(0.161)
    np.testing.assert_array_equal(extractor.shell_visible_output_port().Eval(context), 0.0)
    np.testing.assert_array_equal(extractor.shell_uv_px_output_port().Eval(context), 0.0)


def test_feature_extractor_holds_back_a_jump_until_a_second_frame_confirms_it():
    # The shell shows 30 mm and 40 deg away from one frame to the next (a noisy frame's false detection looks
    # so to the extractor): its corners read not visible for that frame, then, seen there again in the next
    # frame, visible (the track restarts). The phone, which did not move, stays visible throughout.
    image, _ = scene()
    other, _ = scene(shell_xy_yaw=(0.03, 0.08, 40.0))
    extractor = FeatureExtractor(K=K, dist=DIST, period_s=PERIOD, offset_s=0.01)
    assert extractor.jump_px == 20.0
    simulator = Simulator(extractor)
    context = simulator.get_mutable_context()
    extractor.image_input_port().FixValue(context, _rgba(image))
    extractor.frame_stamp_input_port().FixValue(context, [0.0, 0.0])
    simulator.Initialize()
    np.testing.assert_array_equal(extractor.shell_visible_output_port().Eval(context), 1.0)
    for k, (picture, shell_seen) in enumerate(((other, 0.0), (other, 1.0), (image, 0.0)), start=1):
        extractor.image_input_port().FixValue(context, _rgba(picture))
        extractor.frame_stamp_input_port().FixValue(context, [0.01 + PERIOD * (k - 1), float(k)])
        simulator.AdvanceTo(0.011 + PERIOD * (k - 1))
        np.testing.assert_array_equal(extractor.shell_visible_output_port().Eval(context), shell_seen)
        np.testing.assert_array_equal(extractor.phone_visible_output_port().Eval(context), 1.0)
    with pytest.raises(ValueError, match="jump_px"):
        FeatureExtractor(K=K, dist=DIST, period_s=PERIOD, jump_px=-1.0)


# --------------------------------------------------------------------------
# StereoPoseEstimator
# --------------------------------------------------------------------------

RIG = StereoRig(intrinsic_matrix(600.0, 600.0, 319.5, 239.5), (-0.1, 0.03),
                intrinsic_matrix(605.0, 602.0, 321.0, 238.0), (-0.09, 0.02),
                _pose([0.08, 0.001, -0.002], [0.0, -math.radians(8.0), 0.0]))


def _stereo_inputs(X_LB, p_BQ):
    uv_L = project_points(transform_points(X_LB, p_BQ), RIG.K_left, RIG.dist_left)
    uv_R = project_points(transform_points(np.linalg.inv(RIG.X_LR) @ X_LB, p_BQ), RIG.K_right, RIG.dist_right)
    return uv_L, uv_R


def _fix_stereo(estimator, context, uv_L, uv_R, visible=(1.0, 1.0, 1.0, 1.0), X_WL=None):
    estimator.left_uv_px_input_port().FixValue(context, uv_L.ravel())
    estimator.right_uv_px_input_port().FixValue(context, uv_R.ravel())
    estimator.left_visible_input_port().FixValue(context, np.ones(4))
    estimator.right_visible_input_port().FixValue(context, np.asarray(visible, float))
    estimator.calibration_input_port().FixValue(context, RIG)
    if X_WL is not None:
        estimator.X_WL_input_port().FixValue(context, _rigid(X_WL))


def test_stereo_pose_estimator_ports():
    shell = StereoPoseEstimator(part="shell", period_s=PERIOD)
    assert _inputs(shell) == ["left_uv_px", "left_visible", "right_uv_px", "right_visible", "calibration", "X_WL"]
    assert _outputs(shell) == ["X_LS_hat", "X_WS_hat", "fixed_angles_LS", "valid"]
    phone = StereoPoseEstimator(part="phone", period_s=PERIOD)
    assert _outputs(phone) == ["X_LP_hat", "X_WP_hat", "fixed_angles_LP", "valid"]
    assert phone.X_LP_hat_output_port().get_name() == "X_LP_hat"
    assert shell.X_LS_hat_output_port().get_name() == "X_LS_hat"
    assert shell.left_uv_px_input_port().size() == 8 and shell.right_visible_input_port().size() == 4
    with pytest.raises(ValueError, match="X_LP_hat"):
        shell.X_LP_hat_output_port()
    with pytest.raises(ValueError, match="part"):
        StereoPoseEstimator(part="board", period_s=PERIOD)
    with pytest.raises(ValueError, match="period_s"):
        StereoPoseEstimator(period_s=-1.0)
    assert not shell.HasAnyDirectFeedthrough()
    context = shell.CreateDefaultContext()
    assert shell.valid_output_port().Eval(context)[0] == 0.0
    assert shell.X_LS_hat_output_port().Eval(context).IsExactlyIdentity()
    assert np.isfinite(shell.fixed_angles_LS_output_port().Eval(context)).all()


@pytest.mark.parametrize(("part", "refine"), [("shell", True), ("phone", False)])
def test_stereo_pose_estimator_exact_inputs_and_hold(part, refine):
    p_BQ = parts.shell_corners() if part == "shell" else parts.phone_corners()
    X_LB = _pose([0.05, 0.02, 0.4], [math.pi + 0.15, -0.1, 0.4])
    X_WL = _pose([0.4, 0.1, 0.6], [math.pi, 0.05, 0.2])
    estimator = StereoPoseEstimator(part=part, period_s=PERIOD, offset_s=0.001, refine=refine)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    _fix_stereo(estimator, context, *_stereo_inputs(X_LB, p_BQ), X_WL=X_WL)
    simulator.Initialize()
    assert estimator.valid_output_port().Eval(context)[0] == 1.0
    X = estimator.pose_output_port().Eval(context).GetAsMatrix4()
    np.testing.assert_allclose(X, X_LB, atol=EXACT)
    np.testing.assert_allclose(estimator.world_pose_output_port().Eval(context).GetAsMatrix4(), X_WL @ X_LB,
                               atol=EXACT)
    angles = estimator.GetOutputPort(f"fixed_angles_L{estimator.frame}").Eval(context)
    np.testing.assert_allclose(rotation_from_fixed_angles_xyz(*angles), X_LB[:3, :3], atol=EXACT)
    # A corner hidden in the right image: at the next sample (t = 0.001 s) valid drops to 0, the pose holds.
    uv_L, uv_R = _stereo_inputs(_pose([0.0, 0.0, 0.5], [math.pi, 0, 0]), p_BQ)
    _fix_stereo(estimator, context, uv_L, uv_R, visible=(1.0, 0.0, 1.0, 1.0))
    simulator.AdvanceTo(0.0005)
    assert estimator.valid_output_port().Eval(context)[0] == 1.0
    simulator.AdvanceTo(0.002)
    assert estimator.valid_output_port().Eval(context)[0] == 0.0
    np.testing.assert_allclose(estimator.pose_output_port().Eval(context).GetAsMatrix4(), X_LB, atol=EXACT)
    # Visible again: the new pose from the sample at t = 0.051 s.
    _fix_stereo(estimator, context, uv_L, uv_R)
    simulator.AdvanceTo(0.0515)
    np.testing.assert_allclose(estimator.pose_output_port().Eval(context).GetAsMatrix4(),
                               _pose([0.0, 0.0, 0.5], [math.pi, 0, 0]), atol=EXACT)


def test_stereo_pose_estimator_degenerate_input_is_invalid_not_nan():
    estimator = StereoPoseEstimator(period_s=PERIOD)
    context = estimator.CreateDefaultContext()
    uv = np.tile([[100.0, 100.0]], (4, 1))  # all corners coincide: StereoError inside, caught
    _fix_stereo(estimator, context, uv, uv)
    simulator = Simulator(estimator, context)
    simulator.Initialize()
    assert estimator.valid_output_port().Eval(context)[0] == 0.0
    assert np.isfinite(estimator.X_WS_hat_output_port().Eval(context).GetAsMatrix4()).all()


# --------------------------------------------------------------------------
# PlanarPoseEstimator
# --------------------------------------------------------------------------


class _Intrinsics:
    K = intrinsic_matrix(600.0, 600.0, 319.5, 239.5)
    dist = (-0.1, 0.03)


def test_planar_pose_estimator_ports():
    estimator = PlanarPoseEstimator(p_OQ=dot_target_points(), period_s=PERIOD)
    assert _inputs(estimator) == ["uv_px", "visible", "calibration", "X_WC"]
    assert _outputs(estimator) == ["X_CO_hat", "X_WO_hat", "valid"]
    assert estimator.uv_px_input_port().size() == 16 and estimator.visible_input_port().size() == 8
    assert estimator.X_CO_hat_output_port().get_name() == "X_CO_hat"
    assert not estimator.HasAnyDirectFeedthrough()
    context = estimator.CreateDefaultContext()
    assert estimator.valid_output_port().Eval(context)[0] == 0.0
    assert estimator.X_CO_hat_output_port().Eval(context).IsExactlyIdentity()
    with pytest.raises(ValueError, match="p_OQ"):
        PlanarPoseEstimator(p_OQ=np.zeros((3, 3)), period_s=PERIOD)
    with pytest.raises(ValueError, match="period_s"):
        PlanarPoseEstimator(p_OQ=dot_target_points(), period_s=0.0)


def test_planar_pose_estimator_exact_inputs_and_hold():
    p_OQ = dot_target_points()
    X_CO = _pose([0.03, -0.02, 0.42], [math.pi + 0.2, 0.1, -0.6])
    X_WC = _pose([0.5, 0.0, 0.5], [math.pi, 0.0, 0.3])
    uv = project_points(transform_points(X_CO, p_OQ), _Intrinsics.K, _Intrinsics.dist)
    estimator = PlanarPoseEstimator(p_OQ=p_OQ, period_s=PERIOD, offset_s=0.001)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    estimator.uv_px_input_port().FixValue(context, uv.ravel())
    visible = np.ones(8)
    visible[3] = 0.0  # one dot hidden: seven are plenty
    estimator.visible_input_port().FixValue(context, visible)
    estimator.calibration_input_port().FixValue(context, _Intrinsics())
    estimator.X_WC_input_port().FixValue(context, _rigid(X_WC))
    simulator.Initialize()
    assert estimator.valid_output_port().Eval(context)[0] == 1.0
    np.testing.assert_allclose(estimator.X_CO_hat_output_port().Eval(context).GetAsMatrix4(), X_CO, atol=EXACT)
    np.testing.assert_allclose(estimator.X_WO_hat_output_port().Eval(context).GetAsMatrix4(), X_WC @ X_CO,
                               atol=EXACT)
    # Three visible dots are too few: invalid from the next sample, the pose held.
    estimator.visible_input_port().FixValue(context, np.array([1.0, 1, 1, 0, 0, 0, 0, 0]))
    simulator.AdvanceTo(0.0009)
    assert estimator.valid_output_port().Eval(context)[0] == 1.0
    simulator.AdvanceTo(0.0011)
    assert estimator.valid_output_port().Eval(context)[0] == 0.0
    np.testing.assert_allclose(estimator.X_CO_hat_output_port().Eval(context).GetAsMatrix4(), X_CO, atol=EXACT)
