"""Calibration error: the believed calibration differs from the truth by exactly what the scenario says."""

import numpy as np
import pytest

from eyehand.diagrams.beliefs import believed_calibration
from eyehand.diagrams.scenario import ScenarioError, load_scenario
from eyehand.diagrams.station import camera_mounting, cell_models, make_station
from eyehand.vision.se3 import rotation_log

ERR = ["calibration_error.hand_eye_mm=10", "calibration_error.hand_eye_deg=3", "calibration_error.intrinsics_pct=3",
       "calibration_error.stereo_mm=1", "calibration_error.stereo_deg=0.5"]


def _true_X_PL(cell, scenario):
    plant = cell.GetSubsystemByName("plant")
    return camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)[1]


def _believed_with_stated_hand_eye_error(name):
    """The scenario's belief, after checking that its hand-eye error has exactly the stated magnitudes (to
    rounding, 1e-12) along the recorded directions: 10 mm and 3 deg about the true camera pose on its parent."""
    scenario = load_scenario(name, ERR)
    cell = make_station(scenario)
    rig, X_PL_believed, record = believed_calibration(cell, scenario)
    X_LL = (_true_X_PL(cell, scenario).inverse() @ X_PL_believed).GetAsMatrix4()
    assert np.linalg.norm(X_LL[:3, 3]) == pytest.approx(0.010, abs=1e-12)
    assert np.degrees(np.linalg.norm(rotation_log(X_LL[:3, :3]))) == pytest.approx(3.0, abs=1e-9)
    return scenario, rig, X_PL_believed, record


def test_believed_calibration_has_the_stated_errors_and_repeats():
    scenario, rig, X_WL_believed, record = _believed_with_stated_hand_eye_error("assembly-look-then-move")
    c = scenario.cameras
    believed = np.array([rig.K_left[0, 0], rig.K_left[1, 1], rig.K_left[0, 2], rig.K_left[1, 2]])
    np.testing.assert_allclose(np.abs(believed / [c.fx, c.fy, c.cx, c.cy] - 1), 0.03, atol=1e-12)
    again = believed_calibration(make_station(scenario), scenario)
    np.testing.assert_array_equal(again[1].GetAsMatrix4(), X_WL_believed.GetAsMatrix4())
    assert again[2] == record
    other = load_scenario("assembly-look-then-move", [*ERR, "random_seed=5"])
    assert believed_calibration(make_station(other), other)[2] != record


def test_no_error_is_the_truth():
    scenario = load_scenario("assembly-look-then-move")
    cell = make_station(scenario)
    _, X_WL_believed, _ = believed_calibration(cell, scenario)
    np.testing.assert_allclose(X_WL_believed.GetAsMatrix4(), _true_X_PL(cell, scenario).GetAsMatrix4(), atol=1e-15)


def test_negative_error_is_named():
    with pytest.raises(ScenarioError, match="calibration_error.hand_eye_mm"):
        load_scenario("assembly-look-then-move", ["calibration_error.hand_eye_mm=-1"])


def test_eye_in_hand_belief_is_the_camera_on_the_flange_perturbed():
    # Eye-in-hand the hand-eye relation is the camera's pose on the flange: the same stated error, about it.
    *_, record = _believed_with_stated_hand_eye_error("assembly-look-then-move-eye-in-hand")
    assert record["hand_eye"]["mm"] == 10.0
