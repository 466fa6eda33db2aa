"""``calibrate camera|stereo|hand-eye`` (eyehand.diagrams.calibrate_cli) on the real data in tests/data."""

import argparse
import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyehand.diagrams.calibrate_cli import add_calibrate_parser, plain_text
from eyehand.diagrams.cli import main
from eyehand.vision.calibration.hand_eye import load_poses
from eyehand.vision.se3 import invert_pose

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
    assert "camera: 13 of 13 files used\n" in capsys.readouterr().out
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
    assert err == ("eyehand: error: --images: the 9x6 board was found in only 2 of 3 files (need >= 3); "
                   "not readable as images: notes.jpg\n")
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


# --------------------------------------------------------------------------
# Issue 22: the command line's contract, through eyehand's main
# --------------------------------------------------------------------------


def test_stereo_same_images_as_left_and_right_is_an_error(tmp_path, capsys):
    same = STEREO / "left0[3-6].jpg"  # four views keep the detection short
    out = tmp_path / "x.yaml"
    assert main(["calibrate", "stereo", "--left", str(same), "--right", str(same), "--out", str(out)]) == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --right: the baseline is ") and "same camera or the same images" in err
    assert not out.exists()


def test_unreadable_files_are_told_from_images_without_the_board(tmp_path, capsys):
    shutil.copy(STEREO / "left03.jpg", tmp_path / "left03.jpg")
    (tmp_path / "notes.txt").write_text("not an image")
    cv2.imwrite(str(tmp_path / "wall.png"), np.full((480, 640), 128, np.uint8))  # an image without the board
    out = tmp_path / "x.yaml"
    assert main(["calibrate", "camera", "--images", str(tmp_path / "*"), "--out", str(out)]) == 2
    assert error_of(capsys) == ("eyehand: error: --images: the 9x6 board was found in only 1 of 3 files (need >= 3); "
                                "not readable as images: notes.txt; board not found in: wall.png\n")
    # One usable image and nothing else: no empty list at the end.
    assert main(["calibrate", "camera", "--images", str(tmp_path / "*.jpg"), "--out", str(out)]) == 2
    assert error_of(capsys) == "eyehand: error: --images: the 9x6 board was found in only 1 of 1 files (need >= 3)\n"
    # Enough views: the files left out are listed by reason on success too.
    for name in ("left04.jpg", "left05.jpg"):
        shutil.copy(STEREO / name, tmp_path / name)
    assert main(["calibrate", "camera", "--images", str(tmp_path / "*"), "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith("camera: 3 of 5 files used (not readable as images: notes.txt; "
                                              "board not found in: wall.png)\n")


HELP = [[], ["camera"], ["stereo"], ["hand-eye"]]


@pytest.mark.parametrize("command", HELP, ids=["calibrate"] + [c[0] for c in HELP[1:]])
def test_help_is_plain_text(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["calibrate", *command, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: eyehand calibrate")
    assert "``" not in out and not re.search(r":(func|mod|class|meth|attr|data):", out), out


def test_plain_text_strips_roles_and_literals():
    assert plain_text(":func:`~a.b.load` and :mod:`a.b`, ``x``") == "load and a.b, x"


def test_hand_eye_help_defines_pose_files_output_and_spread(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "hand-eye", "--help"])
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps the usage and options
    for phrase in ("--setup {eye-in-hand,eye-to-hand}", "eye_in_hand and eye_to_hand are accepted",
                   "X_AE, the flange (end effector) E in the robot base A", "not its inverse X_EA",
                   "X_CK, the target K (board or marker) in the camera C", "not its inverse X_KC",
                   "translations in any one length unit", "the output's translations are in that unit",
                   "writes X_EC, the camera in the flange frame", "X_AK, the target in the base frame",
                   "writes X_AC, the camera in the base frame", "X_EK, the target in the flange frame",
                   "RMS distance of its translations from their mean", "RMS angle of its rotations",
                   "--keep-unclosed writes the result anyway"):
        assert phrase in out, phrase


def test_hand_eye_accepts_the_scenarios_spelling_of_setup(tmp_path, capsys):
    out = tmp_path / "he.yaml"
    assert main(["calibrate", "hand-eye", "--robot-poses", str(CAMODOCAL), "--target-poses", str(CAMODOCAL),
                 "--setup", "eye_to_hand", "--out", str(out)]) == 0
    assert "hand-eye (eye-to-hand," in capsys.readouterr().out
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("setup").string() == "eye-to-hand"
    fs.release()


def write_poses(path, poses) -> Path:
    path.write_text(json.dumps({"poses": np.asarray(poses).tolist()}))
    return path


def test_hand_eye_poses_that_do_not_close_are_an_error(tmp_path, capsys):
    """camodocal's real eye-to-hand pairs read the wrong way: exit 2 naming the reading that closes."""
    X_AE, X_CK = load_poses(CAMODOCAL, role="robot"), load_poses(CAMODOCAL, role="target")
    out = tmp_path / "he.yaml"

    def hand_eye(robot, target, setup, *extra):
        return main(["calibrate", "hand-eye", "--robot-poses", str(robot), "--target-poses", str(target), "--setup",
                     setup, "--out", str(out), *extra])

    assert hand_eye(CAMODOCAL, CAMODOCAL, "eye-in-hand") == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --setup: the poses do not close the chain of X_AK (eye-in-hand)")
    # The reading that closes and its spread: measured 6.58 mm, as test_calibrate_hand_eye_on_camodocal_file.
    spread = re.search(r"they close with setup eye-to-hand \(.*?\): spread ([0-9.e-]+)", err)
    assert spread and float(spread.group(1)) == pytest.approx(0.00658, abs=1e-4)  # 0.1 mm: its printed digits
    assert not out.exists()
    robot_inverted = write_poses(tmp_path / "robot_inverted.json", [invert_pose(X) for X in X_AE])
    assert hand_eye(robot_inverted, CAMODOCAL, "eye-to-hand") == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --setup: ") and "the same as the robot poses inverted" in err
    target_inverted = write_poses(tmp_path / "target_inverted.json", [invert_pose(X) for X in X_CK])
    assert hand_eye(CAMODOCAL, target_inverted, "eye-to-hand") == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --target-poses: ") and "the target poses inverted" in err
    robot_mm = X_AE.copy()
    robot_mm[:, :3, 3] *= 1e3
    assert hand_eye(write_poses(tmp_path / "robot_mm.json", robot_mm), CAMODOCAL, "eye-to-hand") == 2
    err = error_of(capsys)
    assert err.startswith("eyehand: error: --target-poses: ") and "different length units" in err
    assert not out.exists()
    # The user may keep the result: the old behaviour, the spreads printed.
    assert hand_eye(CAMODOCAL, CAMODOCAL, "eye-in-hand", "--keep-unclosed") == 0
    assert "rotation spread 28.67" in capsys.readouterr().out and out.exists()
