"""The eyehand command line, run as a user runs it (a subprocess), on the built-in scenarios."""

import json
import subprocess
import sys

import cv2
import numpy as np

from eyehand.diagrams.scenario import builtin_scenarios


def eyehand(*args):
    result = subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", *args], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_scenarios_lists_one_line_each():
    lines = eyehand("scenarios").strip().splitlines()
    assert [line.split()[0] for line in lines] == list(builtin_scenarios())
    assert all(len(line.split()) > 3 for line in lines)  # name and description


def test_snapshot_writes_images_and_truth(tmp_path):
    eyehand("snapshot", "arm6-eye-in-hand", "--out", str(tmp_path))
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert set(truth) == {"left", "right"}
    for side in ("left", "right"):
        image = cv2.imread(str(tmp_path / f"{side}.png"))
        assert image.shape == (480, 640, 3)
        entry = truth[side]
        assert np.array(entry["K"]).shape == (3, 3) and len(entry["dist"]) == 2
        X_WC = np.array(entry["X_WC"])
        assert X_WC.shape == (4, 4)
        np.testing.assert_allclose(X_WC[:3, :3] @ X_WC[:3, :3].T, np.eye(3), atol=1e-12)
        for key in ("shell_corners_px", "phone_corners_px"):
            uv = np.array(entry[key])
            assert uv.shape == (4, 2)
            # Each ground-truth corner lies on the part's outline in left.png: the 5 x 5 neighbourhood of a
            # corner holds both the part's colour and another (within 2 px either way).
            for u, v in np.rint(uv).astype(int):
                patch = image[v - 2 : v + 3, u - 2 : u + 3].reshape(-1, 3).astype(int)
                assert np.ptp(patch, axis=0).max() > 40, (side, key, u, v)
    assert (tmp_path / "cell.png").exists()


def test_describe_writes_json_and_picture(tmp_path):
    eyehand("describe", "pa10-eye-in-hand-dots", "--out", str(tmp_path))
    description = json.loads((tmp_path / "diagram.json").read_text())
    names = [s["name"] for s in description["subsystems"]]
    assert "station/stereo_camera" in names and "station/plant" in names and "hold_pose" in names
    for subsystem in description["subsystems"]:
        period = subsystem["update_period_s"]
        assert period == "continuous" or period > 0
    assert (tmp_path / "diagram.png").stat().st_size > 1000
