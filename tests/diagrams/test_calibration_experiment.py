"""seed000-calibration: under approximate calibration the closed loop keeps its precision, the open loop not."""

import json

from eyehand.diagrams.experiments.calibration import FULL, seed000_calibration, settings


def test_settings_ramp_all_errors_together_then_each_alone():
    s = settings(levels=(0.0, 0.5), singles=True)
    assert s["all x 0.5"] == {k: 0.5 * v for k, v in FULL.items()}
    assert s["hand_eye_deg only"] == {"hand_eye_mm": 0.0, "hand_eye_deg": 3.0, "intrinsics_pct": 0.0}
    assert list(s) == ["all x 0", "all x 0.5", "hand_eye_mm only", "hand_eye_deg only", "intrinsics_pct only"]


def test_with_the_full_error_ibvs_keeps_its_bound_and_look_then_move_does_not(tmp_path):
    # Seed 000's central claim, as the experiment runs it (the suite's only run of these two loops under the full
    # error): 10 mm / 3 deg hand-eye and 3 % intrinsic error, eye-to-hand. The closed loop (pick by the cup's
    # image, place by the marks, the parallax probed) seats within the eye-to-hand bound, 0.5 mm and 0.5 deg
    # (measured 0.34 mm, 0.24 deg); look-then-move, its believed shell some 30 mm off, misses it (measured 130 mm
    # off): not a success, and over ten times the closed loop's error.
    seed000_calibration(tmp_path, levels=(1.0,), singles=False,
                        scenarios=("assembly-look-then-move", "assembly-ibvs-eye-to-hand"))
    report = json.loads((tmp_path / "report.json").read_text())
    runs = report["settings"]["all x 1"]["runs"]
    ibvs = runs["look-and-move (binocular IBVS), eye-to-hand"]
    ltm = runs["look-then-move, eye-to-hand"]
    assert ibvs["status"] == "ok" and ibvs["success"]
    assert ibvs["placement_error_mm"] < 0.5 and ibvs["placement_error_deg"] < 0.5
    assert ltm["status"] == "ok" and not ltm["success"]
    assert ltm["placement_error_mm"] > 10 * ibvs["placement_error_mm"]
    assert "all x 1" in (tmp_path / "summary.md").read_text()
    assert (tmp_path / "placement_error.png").stat().st_size > 0
