"""``calibrate camera|stereo|hand-eye`` (eyehand.diagrams.calibrate_cli) on the real data in tests/data."""

import argparse
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyehand.diagrams.calibrate_cli import add_calibrate_parser

DATA = Path(__file__).resolve().parents[1] / "data"
STEREO = DATA / "opencv_stereo"
CAMODOCAL = DATA / "camodocal_handeye" / "TransformPairsOutput.yml"


def run(argv) -> int:
    """Parses ``argv`` with a parser holding only ``calibrate``, as eyehand's main does, and runs the command."""
    parser = argparse.ArgumentParser(prog="eyehand")
    add_calibrate_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


def read(path, *keys):
    """Values of ``keys`` from an OpenCV FileStorage file: matrices as arrays, numbers as floats."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    out = {}
    for k in keys:
        node = fs.getNode(k)
        assert not node.empty(), k
        out[k] = node.real() if node.isReal() or node.isInt() else node.mat()
    fs.release()
    return out


def test_calibrate_camera_on_real_photos(tmp_path, capsys):
    out = tmp_path / "left.yaml"
    assert run(["calibrate", "camera", "--images", STEREO / "left*.jpg", "--board", "9x6", "--square", "1",
                "--out", out]) == 0
    assert "13 of 13 images used" in capsys.readouterr().out
    v = read(out, "camera_matrix", "distortion_coefficients", "image_width", "image_height", "rms")
    K, d = v["camera_matrix"], v["distortion_coefficients"].ravel()
    # Sane for this 640x480 camera: OpenCV's own figures on these images are fx 536, cx 342, cy 234 px,
    # k1 -0.28 with its 23 px corner window; ours differ by its window, a few px at most.
    assert 520 < K[0, 0] < 550 and 520 < K[1, 1] < 550 and 330 < K[0, 2] < 355 and 220 < K[1, 2] < 250
    assert d.shape == (5,) and -0.35 < d[0] < -0.2 and np.all(d[2:] == 0)
    assert (v["image_width"], v["image_height"]) == (640, 480) and 0 < v["rms"] < 0.3


def test_calibrate_stereo_on_real_pairs(tmp_path, capsys):
    out = tmp_path / "stereo.yaml"
    assert run(["calibrate", "stereo", "--left", STEREO / "left*.jpg", "--right", STEREO / "right*.jpg",
                "--out", out]) == 0
    assert "13 of 13 pairs used" in capsys.readouterr().out
    v = read(out, "R", "T", "X_LR", "baseline", "rms", "camera_matrix_right")
    # A horizontal rig: R within 1 deg of identity, T along -x (p_R = R p_L + T), 3.33 squares, as OpenCV
    # reports for this sample (3.345 squares with its 23 px corner window).
    angle = np.degrees(np.arccos(np.clip((np.trace(v["R"]) - 1) / 2, -1, 1)))
    assert angle < 1.0 and v["T"].ravel()[0] < -3.2
    assert v["baseline"] == pytest.approx(3.33, rel=0.01) and 0 < v["rms"] < 0.3
    np.testing.assert_allclose(v["X_LR"], np.linalg.inv(np.block([[v["R"], v["T"]], [np.zeros((1, 3)), 1]])),
                               atol=1e-12)


def test_calibrate_hand_eye_on_camodocal_file(tmp_path, capsys):
    out = tmp_path / "hand_eye.yaml"
    assert run(["calibrate", "hand-eye", "--robot-poses", CAMODOCAL, "--target-poses", CAMODOCAL,
                "--setup", "eye-to-hand", "--out", out]) == 0
    assert "X_AC" in capsys.readouterr().out
    v = read(out, "X_AC", "X_EK", "spread_translation")
    X = v["X_AC"]
    assert np.abs(X[:3, :3].T @ X[:3, :3] - np.eye(3)).max() < 1e-12 and np.array_equal(X[3], [0, 0, 0, 1])
    # The fixed camera is 1.5 m from the arm base and the chain closes to 6.6 mm RMS (measured; 1 cm bound).
    assert 1.4 < np.linalg.norm(X[:3, 3]) < 1.6 and v["spread_translation"] < 0.01


def error_of(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_bad_glob_names_images(tmp_path, capsys):
    assert run(["calibrate", "camera", "--images", tmp_path / "none*.jpg", "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --images: no files match")
    assert not (tmp_path / "x.yaml").exists()


def test_too_few_detections_and_bad_board(tmp_path, capsys):
    for name in ("left01.jpg", "left02.jpg"):
        shutil.copy(STEREO / name, tmp_path / name)
    (tmp_path / "notes.jpg").write_bytes(b"not an image")
    assert run(["calibrate", "camera", "--images", tmp_path / "*.jpg", "--out", tmp_path / "x.yaml"]) == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --images: the 9x6 board was found in only 2 of 3 images (need >= 3)")
    assert "notes.jpg" in err
    assert run(["calibrate", "camera", "--images", tmp_path / "*.jpg", "--board", "9by6", "--out", "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --board:")
    assert run(["calibrate", "camera", "--images", tmp_path / "*.jpg", "--square", "-1", "--out", "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --square: must be > 0")


def test_stereo_unpaired_images(tmp_path, capsys):
    assert run(["calibrate", "stereo", "--left", STEREO / "left*.jpg", "--right", STEREO / "right0*.jpg",
                "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --right: 9 images but --left has 13")


def test_hand_eye_bad_pose_files(tmp_path, capsys):
    two = tmp_path / "two.yaml"
    two.write_text("- [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
                   "- [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    assert run(["calibrate", "hand-eye", "--robot-poses", two, "--target-poses", two, "--setup", "eye-in-hand",
                "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --robot-poses: AX = XB needs >= 3 stations")
    assert run(["calibrate", "hand-eye", "--robot-poses", CAMODOCAL, "--target-poses", two, "--setup", "eye-in-hand",
                "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --target-poses: 2 poses but --robot-poses has 42")
    assert run(["calibrate", "hand-eye", "--robot-poses", tmp_path / "missing.yml", "--target-poses", two,
                "--setup", "eye-in-hand", "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --robot-poses:")
    assert run(["calibrate", "hand-eye", "--robot-poses", two, "--target-poses", two, "--setup", "on-base",
                "--out", tmp_path / "x.yaml"]) == 2
    assert error_of(capsys).startswith("eyehand: error: --setup: must be one of eye-in-hand, eye-to-hand")
