"""The calibration scenarios end to end (eyehand.diagrams.calibration_run): calibrate-eye-in-hand and
calibrate-eye-to-hand are simulated with their full number of views, every estimate is scored against the
simulator's truth, the calibration files load with OpenCV, and a run repeats exactly for a seed."""

import dataclasses as dc
import json

import cv2
import numpy as np
import pytest

from eyehand.diagrams.calibration_run import (
    DEFAULT_VIEWS,
    FILES,
    SUCCESS_CRITERIA,
    calibration_errors,
    run_calibration,
)
from eyehand.diagrams.scenario import load_scenario
from eyehand.vision.calibration.camera import CameraCalibration, StereoCalibration, load_calibration
from eyehand.vision.calibration.hand_eye import HandEyeCalibration

SCENARIOS = ("calibrate-eye-in-hand", "calibrate-eye-to-hand")
REPORT_KEYS = {"scenario", "seed", "setup", "sim_time_s", "wall_time_s", "real_time_factor", "plant_time_step_s",
               "renderer", "success", "success_criteria", "views_used", "views_rejected", "touched_points", "errors",
               "truth", "files"}

# Tolerances: the report's own success criteria (calibration_run.SUCCESS_CRITERIA), set from full runs (20 views)
# of both scenarios over seeds 0-3 at 1.4-3 times the largest error measured (the numbers are in the comment above
# SUCCESS_CRITERIA). These runs are the built-in scenarios at their seed 0; measured here:
#   eye-in-hand: focal <= 0.22 %, principal point <= 0.93 px, q1 <= 0.014, q2 <= 0.057, model <= 0.97 px,
#     RMS 0.18-0.19 px, baseline 0.002 mm, X_LR 0.05 deg, hand-eye 0.77 mm / 0.04 deg (AX = XB) and
#     0.46 mm / 0.05 deg (touched points), touches 0.02 mm from the corners;
#   eye-to-hand: focal <= 0.14 %, principal point <= 0.42 px, q1 <= 0.017, q2 <= 0.12, model <= 0.58 px,
#     RMS 0.17 px, baseline 0.04 mm, X_LR 0.04 deg, hand-eye 0.07 mm / 0.04 deg and 0.38 mm / 0.05 deg.
# The bounds are the focal length, principal point, baseline and hand-eye ones; q2 is weakly determined
# (see calibration_errors), hence its loose bound.
FOCAL_PCT = SUCCESS_CRITERIA["focal_pct"]  # 0.5 %
PRINCIPAL_PX = SUCCESS_CRITERIA["principal_point_px"]  # 2 px
BASELINE_MM = SUCCESS_CRITERIA["baseline_mm"]  # 0.5 mm
HAND_EYE_MM, HAND_EYE_DEG = SUCCESS_CRITERIA["hand_eye_mm"], SUCCESS_CRITERIA["hand_eye_deg"]  # 2 mm, 0.2 deg


@pytest.fixture(scope="module", params=SCENARIOS)
def run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    report = run_calibration(load_scenario(request.param), name=request.param, out=out)
    return request.param, report, out


def test_report_says_what_ran(run):
    name, r, out = run
    assert REPORT_KEYS <= set(r)
    assert r["scenario"] == name and r["seed"] == 0
    assert r["setup"] == ("eye-in-hand" if name.endswith("in-hand") else "eye-to-hand")
    assert r["views_used"] == DEFAULT_VIEWS >= 12 and r["views_rejected"] == []
    assert r["sim_time_s"] > 0 and r["real_time_factor"] > 0 and r["plant_time_step_s"] == 0.005
    assert json.loads((out / "report.json").read_text()) == json.loads(json.dumps(r))
    # Seed 000 eq 21 needs at least 4 non-coplanar points: eye-in-hand touches 4 corners (pooled over the
    # stations), eye-to-hand has the tool tip at every station.
    assert r["touched_points"] == (4 if r["setup"] == "eye-in-hand" else DEFAULT_VIEWS)


def test_intrinsics_within_tolerance(run):
    _, r, _ = run
    for side in ("left", "right"):
        e = r["errors"][side]
        assert max(abs(e["fx_pct"]), abs(e["fy_pct"])) <= FOCAL_PCT, (side, e)
        assert max(abs(e["cx_px"]), abs(e["cy_px"])) <= PRINCIPAL_PX, (side, e)
        assert abs(e["q1"]) <= SUCCESS_CRITERIA["q1"] and abs(e["q2"]) <= SUCCESS_CRITERIA["q2"], (side, e)
        assert e["model_px"] <= SUCCESS_CRITERIA["model_px"], (side, e)
        # The px and % forms agree (fx 600 eye-in-hand, 800 eye-to-hand).
        assert e["fx_px"] == pytest.approx(e["fx_pct"] / 100 * r["truth"]["fx"])
        # The RMS is the detected corners' own error, about 0.16 px (aliased rendering), never less than 0.1.
        assert 0.1 <= e["rms_px"] <= SUCCESS_CRITERIA["rms_px"], (side, e)


def test_stereo_within_tolerance(run):
    _, r, _ = run
    e = r["errors"]["stereo"]
    assert abs(e["baseline_mm"]) <= BASELINE_MM, e
    assert e["rotation_deg"] <= SUCCESS_CRITERIA["stereo_rotation_deg"], e
    assert e["rms_px"] <= SUCCESS_CRITERIA["rms_px"], e


def test_hand_eye_within_tolerance_by_both_methods(run):
    _, r, _ = run
    name = "X_EL" if r["setup"] == "eye-in-hand" else "X_AL"
    for key, method in (("hand_eye_tsai", "tsai-lenz"), ("hand_eye_touched_points", "touched-points-linear")):
        e = r["errors"][key]
        assert e["estimate"] == name and e["method"] == method
        assert e["translation_mm"] <= HAND_EYE_MM and e["rotation_deg"] <= HAND_EYE_DEG, (key, e)
    touch = r["errors"]["hand_eye_touched_points"]["touch_mm"]
    if r["setup"] == "eye-in-hand":
        # The tip is commanded onto each corner and stops within the touch tolerance (20 um; measured 0.02 mm).
        assert touch <= 0.03
    else:
        assert touch is None
    assert r["success"]


def test_calibration_files_load_with_opencv(run):
    _, r, out = run
    assert r["files"] == {**FILES, "report": "report.json"}
    i = r["truth"]
    for side in ("left", "right"):
        fs = cv2.FileStorage(str(out / FILES[side]), cv2.FILE_STORAGE_READ)
        K, d = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().ravel()
        assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (640, 480)
        fs.release()
        e = r["errors"][side]
        assert K[0, 0] - i["fx"] == pytest.approx(e["fx_px"]) and K[1, 2] - i["cy"] == pytest.approx(e["cy_px"])
        assert d[0] - i["q1"] == pytest.approx(e["q1"]) and np.all(d[2:] == 0)
    fs = cv2.FileStorage(str(out / FILES["stereo"]), cv2.FILE_STORAGE_READ)
    T = fs.getNode("T").mat().ravel()
    assert fs.getNode("R").mat().shape == (3, 3)
    fs.release()
    assert 1e3 * np.linalg.norm(T) - i["baseline_mm"] == pytest.approx(r["errors"]["stereo"]["baseline_mm"])
    name = "X_EL" if r["setup"] == "eye-in-hand" else "X_AL"
    # AX = XB names its result after the camera C it was given (the left camera L), the touched points after L.
    stored = {"hand_eye_tsai": "X_EC" if name == "X_EL" else "X_AC", "hand_eye_touched_points": name}
    for key, node in stored.items():
        fs = cv2.FileStorage(str(out / FILES[key]), cv2.FILE_STORAGE_READ)
        X = fs.getNode(node).mat()
        fs.release()
        error_mm = 1e3 * np.linalg.norm(X[:3, 3] - np.array(i[name])[:3, 3])
        assert error_mm == pytest.approx(r["errors"][key]["translation_mm"])
    # And our own loader reads them back as the result types.
    assert isinstance(load_calibration(out / FILES["left"]), CameraCalibration)
    assert isinstance(load_calibration(out / FILES["stereo"]), StereoCalibration)
    assert isinstance(load_calibration(out / FILES["hand_eye_tsai"]), HandEyeCalibration)


def test_same_seed_same_numbers():
    # A short run (4 views, the fewest accepted) twice: the stations are drawn from the scenario's seed and the
    # rendering is deterministic, so every number repeats exactly.
    scenario = load_scenario("calibrate-eye-to-hand")
    first = run_calibration(scenario, views=4)
    second = run_calibration(scenario, views=4)
    assert first["errors"] == second["errors"]
    assert first["sim_time_s"] == second["sim_time_s"] and first["views_used"] == 4


def test_only_calibration_scenarios_run():
    with pytest.raises(ValueError, match="task"):
        run_calibration(load_scenario("pick-place-truth"))
    scenario = load_scenario("calibrate-eye-to-hand")
    with pytest.raises(ValueError, match="views"):
        run_calibration(scenario, views=3)
    with pytest.raises(ValueError, match="X_GK"):
        run_calibration(dc.replace(scenario, X_GK=None))
    with pytest.raises(ValueError, match="delay_frames"):
        run_calibration(dc.replace(scenario, cameras=dc.replace(scenario.cameras, delay_frames=1)))


def test_errors_are_zero_for_perfect_estimates():
    # calibration_errors against synthetic "estimates" equal to the truth: every error is zero (the scoring's
    # signs and units are checked in the runs above).
    from eyehand.diagrams.calibration_run import CalibrationData
    from eyehand.systems.perception.stereo_camera import CameraIntrinsics

    i = CameraIntrinsics(640, 480, 800.0, 810.0, 320.0, 240.0, -0.1, 0.02)
    X_LR = np.eye(4)
    X_LR[0, 3] = 0.15
    X_he = np.eye(4)
    X_he[:3, 3] = [0.1, 0.2, 0.3]
    corners = np.array([[10.0, 10.0], [630.0, 10.0], [630.0, 470.0], [10.0, 470.0]])
    station = dc.make_dataclass("S", ["uv_left", "uv_right"])(corners, corners)
    data = CalibrationData(setup="eye-to-hand", stations=[station], rejected=[], image_size=(640, 480),
                           p_AQ_touched=None, p_AQ_true=None, tip_corner=22, p_GQ_tip=np.zeros(3), intrinsics=i,
                           X_hand_eye=X_he, hand_eye_name="X_AL", X_LR=X_LR, sim_time_s=1.0)
    cam = CameraCalibration(K=i.K, dist=np.array(i.dist), image_size=(640, 480), rms_px=0.0, rvecs=np.zeros((1, 3)),
                            tvecs=np.zeros((1, 3)), per_view_rms_px=np.zeros(1))
    stereo = StereoCalibration(K_left=i.K, dist_left=np.array(i.dist), K_right=i.K, dist_right=np.array(i.dist),
                               image_size=(640, 480), X_LR=X_LR, rms_px=0.0, rms_left_px=0.0, rms_right_px=0.0)
    he = HandEyeCalibration(X=X_he, name="X_AL", setup="eye-to-hand", method="tsai-lenz")
    e = calibration_errors(data, {"left": cam, "right": cam, "stereo": stereo, "hand_eye_tsai": he,
                                  "hand_eye_touched_points": he})
    for side in ("left", "right"):
        assert all(abs(v) < 1e-9 for v in e[side].values()), e[side]
    assert all(abs(v) < 1e-9 for v in e["stereo"].values())
    assert e["hand_eye_tsai"]["translation_mm"] < 1e-9 and e["hand_eye_tsai"]["rotation_deg"] < 1e-6


@pytest.mark.parametrize("roll_deg", [0.0, 90.0, 180.0, 250.0])
def test_corners_come_in_the_board_order_whatever_its_roll(roll_deg):
    # A synthetic image of the board (its black squares filled in, seen from the front at 0.4 m and tilted 20
    # deg) rolled about its normal: OpenCV's detector starts the 9 x 6 grid at whichever end it likes, and the
    # order is restored from the board's colouring (the square beyond corner 0 is black, beyond 53 white).
    from eyehand.diagrams.calibration_run import _detect
    from eyehand.vision import parts
    from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points
    from eyehand.vision.se3 import pose_matrix

    K = intrinsic_matrix(600.0, 600.0, 319.5, 239.5)
    roll, tilt = np.radians(roll_deg), np.radians(20.0)
    R_roll = cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
    R_tilt = cv2.Rodrigues(np.array([tilt, 0.0, 0.0]))[0]
    X_CK = pose_matrix(R_tilt @ np.diag([1.0, -1.0, -1.0]) @ R_roll, [0.01, -0.01, 0.4])  # K faces the camera
    image = np.full((480, 640, 4), 235, np.uint8)
    s = parts.BOARD_SQUARE
    for a in range(10):
        for b in range(7):
            if (a + b) % 2 == 0:  # black squares, as models/chessboard.sdf
                cx, cy = -0.09 + s * a, -0.06 + s * b
                square = np.array([[cx - s / 2, cy - s / 2, 0], [cx + s / 2, cy - s / 2, 0],
                                   [cx + s / 2, cy + s / 2, 0], [cx - s / 2, cy + s / 2, 0]])
                uv = project_points(transform_points(X_CK, square), K)
                cv2.fillConvexPoly(image, np.round(uv * 16).astype(np.int32), (10, 10, 10, 255), cv2.LINE_AA, 4)
    found = _detect(image)
    expected = project_points(transform_points(X_CK, parts.board_corners()), K)
    assert found is not None
    assert np.abs(found - expected).max() < 0.5
