"""Perception on rendered images of the cell: accuracy in every built-in scenario, visibility, noise, bench."""

import dataclasses as dc
import json
import math

import numpy as np
import pytest
from pydrake.common.schema import Rotation, Transform
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from eyehand.diagrams.bench.vision import CONFIGURATIONS, METHODS, bench_vision
from eyehand.diagrams.perception import make_perception_diagram, true_poses
from eyehand.diagrams.scenario import builtin_scenarios, load_scenario
from eyehand.vision import parts
from eyehand.vision.camera_model import project_points, transform_points

# The tolerances on rendered 640 x 480 images: stereo pose of the shell and the phone within 0.5 mm and
# 0.5 deg, the dot target's planar pose within 1 mm and 1 deg. Measured with the estimators' default (seed 000's
# closed form refined by reprojection error in both images): at most 0.45 mm (the eye-to-hand phone) and 0.37 deg
# over the three scenarios, the same with 2 grey levels of noise; the target 0.06 mm and 0.05 deg. Seed 000's
# closed form alone reaches 2.5 mm and 3.9 deg (the pa10 phone): its tilt rests on disparities alone, and the
# point-sampled renderer leaves edges along the pixel grid uncertain by up to 0.5 px.
STEREO_TOL_MM, STEREO_TOL_DEG = 0.5, 0.5
TARGET_TOL_MM, TARGET_TOL_DEG = 1.0, 1.0


def _rotation_deg(A, B):
    return math.degrees(math.acos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)))


def _run(scenario, t_end=0.002):
    """Builds the perception Diagram, initialises it (the first capture) and runs past the estimators' first
    sample (at 1 ms)."""
    diagram = make_perception_diagram(scenario)
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(t_end)
    context = simulator.get_context()
    return diagram, context, true_poses(diagram, context)


def _truth_px(truth, side, X_WB, corners, scenario):
    c = scenario.cameras
    K = np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])
    X_CW = np.linalg.inv(truth[f"X_W{side[0].upper()}"])
    return project_points(transform_points(X_CW @ X_WB, corners), K, (c.q1, c.q2))


# The built-in scenarios of the issue (others, e.g. the calibration and pick-and-place tasks, move the arm).
SCENARIOS = ("arm6-eye-in-hand", "arm6-eye-to-hand", "pa10-eye-in-hand-dots")


def test_the_scenarios_are_built_in():
    assert set(SCENARIOS) <= set(builtin_scenarios())


@pytest.fixture(scope="module", params=SCENARIOS)
def builtin_run(request):
    scenario = load_scenario(request.param)
    return (request.param, scenario, *_run(scenario))


def test_stereo_pose_of_shell_and_phone_in_every_builtin_scenario(builtin_run):
    name, _, diagram, context, truth = builtin_run
    X_LW = np.linalg.inv(truth["X_WL"])
    for part, frame, key in (("shell", "S", "X_WS"), ("phone", "P", "X_WP")):
        assert diagram.GetOutputPort(f"perception.{part}_valid").Eval(context)[0] == 1.0, (name, part)
        X_LB_hat = diagram.GetOutputPort(f"perception.X_L{frame}_hat").Eval(context).GetAsMatrix4()
        X_LB = X_LW @ truth[key]
        error_mm = 1e3 * np.linalg.norm(X_LB_hat[:3, 3] - X_LB[:3, 3])
        error_deg = _rotation_deg(X_LB_hat, X_LB)
        assert error_mm < STEREO_TOL_MM and error_deg < STEREO_TOL_DEG, (name, part, error_mm, error_deg)
        # The world-frame output is the same estimate through the camera pose of the capture.
        X_WB_hat = diagram.GetOutputPort(f"perception.X_W{frame}_hat").Eval(context).GetAsMatrix4()
        np.testing.assert_allclose(X_WB_hat, truth["X_WL"] @ X_LB_hat, atol=1e-12)


def test_dot_target_planar_pose(builtin_run):
    name, _, diagram, context, truth = builtin_run
    if "X_WO" not in truth:
        assert not diagram.HasOutputPort("perception.X_LO_hat")
        return
    assert diagram.GetOutputPort("perception.target_valid").Eval(context)[0] == 1.0
    np.testing.assert_array_equal(diagram.GetOutputPort("perception.left.dots_visible").Eval(context), 1.0)
    X_LO_hat = diagram.GetOutputPort("perception.X_LO_hat").Eval(context).GetAsMatrix4()
    X_LO = np.linalg.inv(truth["X_WL"]) @ truth["X_WO"]
    assert 1e3 * np.linalg.norm(X_LO_hat[:3, 3] - X_LO[:3, 3]) < TARGET_TOL_MM
    assert _rotation_deg(X_LO_hat, X_LO) < TARGET_TOL_DEG


def test_exported_ports(builtin_run):
    name, scenario, diagram, context, _ = builtin_run
    names = [diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())]
    cell = diagram.GetSubsystemByName("station")
    assert names[: cell.num_output_ports()] == [cell.get_output_port(i).get_name()
                                                for i in range(cell.num_output_ports())]
    expected = ["perception.X_LS_hat", "perception.X_WS_hat", "perception.shell_valid", "perception.X_LP_hat",
                "perception.X_WP_hat", "perception.phone_valid"]
    if scenario.X_WO is not None:
        expected += ["perception.X_LO_hat", "perception.X_WO_hat", "perception.target_valid"]
    for side, targets in (("left", ("shell", "phone", "dots") if scenario.X_WO is not None else ("shell", "phone")),
                          ("right", ("shell", "phone"))):
        for t in targets:
            expected += [f"perception.{side}.{t}_uv_px", f"perception.{side}.{t}_visible"]
    assert names[cell.num_output_ports():] == expected
    for subsystem in ("station", "left_features", "right_features", "shell_pose", "phone_pose", "stereo_calibration"):
        assert diagram.HasSubsystemNamed(subsystem)
    # Before the estimators' first sample (1 ms after the capture) the estimates are not valid yet.
    fresh = Simulator(diagram)
    fresh.Initialize()
    assert diagram.GetOutputPort("perception.shell_valid").Eval(fresh.get_context())[0] == 0.0


def _variant(name="arm6-eye-to-hand", **fields):
    return dc.replace(load_scenario(name), **fields)


def test_shell_partly_out_of_view_is_not_visible():
    # The shell moved so that it crosses the top of both eye-to-hand images: every flag of it is 0 (and its
    # pixels are 0), its pose is not valid; the phone is unaffected.
    scenario = _variant(X_WS=Transform(translation=[0.45, 0.175, 0.003]))
    diagram, context, truth = _run(scenario)
    for side in ("left", "right"):
        v = _truth_px(truth, side, truth["X_WS"], parts.shell_corners(), scenario)[:, 1]
        assert v.min() < 0 < v.max()
        np.testing.assert_array_equal(diagram.GetOutputPort(f"perception.{side}.shell_visible").Eval(context), 0.0)
        np.testing.assert_array_equal(diagram.GetOutputPort(f"perception.{side}.shell_uv_px").Eval(context), 0.0)
        np.testing.assert_array_equal(diagram.GetOutputPort(f"perception.{side}.phone_visible").Eval(context), 1.0)
    assert diagram.GetOutputPort("perception.shell_valid").Eval(context)[0] == 0.0
    assert diagram.GetOutputPort("perception.phone_valid").Eval(context)[0] == 1.0


def test_occluded_part_is_never_reported_with_wrong_coordinates():
    # The tool brought down over the shell's corner: the arm hides the shell in both eye-to-hand images and the
    # phone in the left one. Every feature flagged visible is within 1 px of its true projection (rendered corners
    # are within 0.8 px in the 640 x 480 views of `eyehand bench vision`), the hidden ones are flagged not visible.
    scenario = _variant(X_WG_start=Transform(translation=[0.53, 0.10, 0.05], rotation=Rotation(
        RollPitchYaw(np.radians([180.0, 0.0, 180.0])))))
    diagram, context, truth = _run(scenario)
    hidden = 0
    for side in ("left", "right"):
        for part, key, corners in (("shell", "X_WS", parts.shell_corners()), ("phone", "X_WP", parts.phone_corners())):
            visible = diagram.GetOutputPort(f"perception.{side}.{part}_visible").Eval(context) > 0.5
            uv = diagram.GetOutputPort(f"perception.{side}.{part}_uv_px").Eval(context).reshape(4, 2)
            expected = _truth_px(truth, side, truth[key], corners, scenario)
            assert (np.linalg.norm(uv - expected, axis=1)[visible] < 1.0).all(), (side, part)
            hidden += (~visible).sum()
    assert hidden >= 12  # the shell in both images and the phone in one
    assert diagram.GetOutputPort("perception.shell_valid").Eval(context)[0] == 0.0


def test_image_noise_of_two_grey_levels():
    # With 2 grey levels of Gaussian noise on every channel the eye-to-hand estimates stay within the issue's
    # tolerances (measured 0.45 mm and 0.37 deg, as without noise: averaged over 40-160 profiles a side, the
    # noise moves a corner by about 0.02 px).
    base = load_scenario("arm6-eye-to-hand")
    scenario = dc.replace(base, cameras=dc.replace(base.cameras, noise_std=2.0))
    diagram, context, truth = _run(scenario)
    X_LW = np.linalg.inv(truth["X_WL"])
    for part, frame, key in (("shell", "S", "X_WS"), ("phone", "P", "X_WP")):
        assert diagram.GetOutputPort(f"perception.{part}_valid").Eval(context)[0] == 1.0
        X_hat = diagram.GetOutputPort(f"perception.X_L{frame}_hat").Eval(context).GetAsMatrix4()
        X = X_LW @ truth[key]
        assert 1e3 * np.linalg.norm(X_hat[:3, 3] - X[:3, 3]) < STEREO_TOL_MM, part
        assert _rotation_deg(X_hat, X) < STEREO_TOL_DEG, part


def test_estimates_hold_between_samples():
    # Camera at 20 Hz: captures at 0 and 0.05 s, estimates at 0.001 and 0.051 s; in between the estimate is held
    # (the zero-order hold itself is checked on each system in tests/systems).
    diagram = make_perception_diagram(load_scenario("arm6-eye-to-hand"))
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = simulator.get_context()
    seen = []
    for t in (0.002, 0.03, 0.049, 0.0515):
        simulator.AdvanceTo(t)
        seen.append((diagram.GetOutputPort("camera.frame_stamp").Eval(context)[1],
                     diagram.GetOutputPort("perception.X_LS_hat").Eval(context).GetAsMatrix4()))
    assert [s[0] for s in seen] == [0, 0, 0, 1]
    for _, X in seen[1:]:
        np.testing.assert_array_equal(X, seen[0][1])  # a static scene gives the same estimate each frame


def test_bench_vision_writes_every_key(tmp_path, capsys):
    # Two trials per configuration keep this test short; `eyehand bench vision` runs 50.
    results = bench_vision(tmp_path, trials=2)
    written = json.loads((tmp_path / "bench.json").read_text())
    assert written == results
    assert {"eye_in_hand_640", "eye_to_hand_640", "eye_in_hand_320", "eye_to_hand_320"} <= set(written)
    assert set(written) == set(CONFIGURATIONS)
    for name, row in written.items():
        assert row["trials"] == 2
        for key in ("detection_rate", "vision_ms_per_stereo_frame", "vision_ms_per_stereo_frame_warm",
                    "render_ms_per_stereo_frame"):
            assert isinstance(row[key], float), (name, key)
        for method in METHODS:
            for what in ("pos_err_mm", "rot_err_deg"):
                for stat in ("mean", "max"):
                    assert f"{method}_{what}_{stat}" in row
        assert row["detection_rate"] == 1.0, name
    out = capsys.readouterr().out
    assert "eye_to_hand_320" in out and "opencv_ippe" in out
