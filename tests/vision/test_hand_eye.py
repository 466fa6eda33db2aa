"""Hand-eye calibration (eyehand.vision.calibration.hand_eye): touched points (seed 000 eq 16-22) and AX = XB
(Tsai-Lenz), side by side with the Kabsch fit and cv2.calibrateHandEye, on synthetic ground truth and on camodocal's
real pose pairs (tests/data/camodocal_handeye, see its SOURCE.txt)."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyehand.vision.calibration import camera as cal
from eyehand.vision.calibration import hand_eye as he
from eyehand.vision.calibration.camera import CalibrationError
from eyehand.vision.se3 import invert_pose, pose_matrix, rotation_angle_deg

CAMODOCAL = Path(__file__).resolve().parents[1] / "data" / "camodocal_handeye" / "TransformPairsOutput.yml"
X_AL_TRUE = pose_matrix([2.5, 0.3, -0.4], [0.6, -0.1, 0.9])
X_EC_TRUE = pose_matrix([0.3, -0.2, 0.4], [0.05, 0.02, 0.1])
X_AK_TRUE = pose_matrix([3.0, 0.1, 0.2], [0.6, 0.1, 0.0])
X_AC_TRUE = pose_matrix([2.8, 0.2, 0.1], [1.2, 0.1, 0.6])  # a fixed camera facing back at the arm (160 deg)
X_EK_TRUE = pose_matrix([0.1, 0.2, 0.3], [0.0, 0.05, 0.08])


def pose_error(X, Y):
    """(translation mm, rotation deg) between two poses in metres."""
    return 1e3 * np.linalg.norm(X[:3, 3] - Y[:3, 3]), rotation_angle_deg(X[:3, :3].T @ Y[:3, :3])


def touched_points(rng, n=6):
    """n points on and above a table patch in the base frame, and the same points in the left camera."""
    p_AQ = np.column_stack((rng.uniform(0.3, 0.7, n), rng.uniform(-0.2, 0.2, n), rng.uniform(0.0, 0.15, n)))
    p_LQ = (p_AQ - X_AL_TRUE[:3, 3]) @ X_AL_TRUE[:3, :3]
    return p_LQ, p_AQ


def cv_hand_eye(X_AE, X_CK, setup, method=cv2.CALIB_HAND_EYE_TSAI):
    """cv2.calibrateHandEye (TSAI unless told) with its documented conventions: eye-to-hand passes base2gripper."""
    G = X_AE if setup == "eye-in-hand" else np.array([invert_pose(X) for X in X_AE])
    R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G], [c[:3, :3] for c in X_CK],
                                [c[:3, 3] for c in X_CK], method=method)
    return pose_matrix(R, t.ravel())


def stations(rng, n=10, setup="eye-in-hand", noise_m=0.0):
    """Flange poses looking down at a work area, 10-35 deg apart, and the board pose the camera measures."""
    X_AE = []
    for _ in range(n):
        r = rng.normal(size=3)
        r *= np.radians(rng.uniform(10.0, 35.0)) / np.linalg.norm(r)
        X_AE.append(pose_matrix([np.pi, 0, 0], [0.5, 0.0, 0.5]) @ pose_matrix(r, rng.normal(scale=0.05, size=3)))
    X_AE = np.array(X_AE)
    if setup == "eye-in-hand":
        X_CK = [invert_pose(X_EC_TRUE) @ invert_pose(X) @ X_AK_TRUE for X in X_AE]
    else:
        X_CK = [invert_pose(X_AC_TRUE) @ X @ X_EK_TRUE for X in X_AE]
    # Board-pose noise: noise_m in translation and 2 noise_m rad in rotation (a 0.5 mm / 1 mrad board pose).
    X_CK = np.array([X @ pose_matrix(rng.normal(scale=2 * noise_m, size=3), rng.normal(scale=noise_m, size=3))
                     for X in X_CK])
    return X_AE, X_CK


# --------------------------------------------------------------------------
# Touched points
# --------------------------------------------------------------------------


def test_touched_points_exact_and_eye_in_hand():
    p_LQ, p_AQ = touched_points(np.random.default_rng(0))
    for method in ("linear", "kabsch"):
        res = he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-to-hand", method=method)
        assert res.name == "X_AL"
        np.testing.assert_allclose(res.X, X_AL_TRUE, atol=1e-12)  # exact data, round-off only
        assert res.spread_translation < 1e-12
    # Eye-in-hand (seed eq 22): X_GL = inv(X_AG) X_AL with the tool pose at which the cameras looked.
    X_AG = pose_matrix([np.pi, 0.1, 0.0], [0.5, 0.0, 0.6])
    res = he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-in-hand", X_AG=X_AG)
    assert res.name == "X_GL" and res.fixed_name == "X_AL"
    np.testing.assert_allclose(X_AG @ res.X, X_AL_TRUE, atol=1e-12)
    res = he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-in-hand", X_AG=X_AG, tool_frame="E")
    assert res.name == "X_EL"


def test_touched_points_linear_vs_kabsch_noise_sweep():
    """Seed eq 21 + SO(3) projection against the least-squares rigid fit, on the same noisy points."""
    rng = np.random.default_rng(1)
    for noise in (0.2e-3, 1e-3, 3e-3):  # stereo reconstruction and touching errors (m, per coordinate)
        lin, kab = [], []
        for _ in range(30):
            p_LQ, p_AQ = touched_points(rng)
            p_LQ = p_LQ + rng.normal(scale=noise, size=p_LQ.shape)
            p_AQ = p_AQ + rng.normal(scale=noise, size=p_AQ.shape)
            a, b = he.fit_rigid_linear(p_LQ, p_AQ), he.fit_rigid_kabsch(p_LQ, p_AQ)
            assert b.rms <= a.rms + 1e-15  # Kabsch minimises exactly this residual
            lin.append(pose_error(a.X_AB, X_AL_TRUE))
            kab.append(pose_error(b.X_AB, X_AL_TRUE))
        lin, kab = np.mean(lin, axis=0), np.mean(kab, axis=0)
        # The linear solve fits 12 unconstrained parameters to 18 numbers and then projects: measured about
        # 2x the Kabsch error (e.g. 12.7 vs 6.4 mm, 0.94 vs 0.47 deg at 1 mm noise over a 0.4 m patch with X_AL
        # 1.1 m away). Bound it at 3x, and check Kabsch is the better one.
        assert np.all(kab <= lin) and np.all(lin <= 3.0 * kab), (noise, lin, kab)
        # Errors scale with the noise: under 20 mm and 1.5 deg per mm of point noise for the linear method.
        assert lin[0] < 20.0 * noise * 1e3 and lin[1] < 1.5 * noise * 1e3


def test_touched_points_degenerate_input():
    p_LQ, p_AQ = touched_points(np.random.default_rng(2))
    with pytest.raises(CalibrationError, match="need at least 4 non-coplanar"):
        he.calibrate_hand_eye_touched_points(p_LQ[:3], p_AQ[:3], setup="eye-to-hand")
    flat_A = p_AQ.copy()
    flat_A[:, 2] = 0.0  # all on the table
    flat_L = (flat_A - X_AL_TRUE[:3, 3]) @ X_AL_TRUE[:3, :3]
    with pytest.raises(CalibrationError, match="p_LQ: the touched points are coplanar"):
        he.calibrate_hand_eye_touched_points(flat_L, flat_A, setup="eye-to-hand")
    # Kabsch needs only a plane: coplanar points are fine there.
    res = he.calibrate_hand_eye_touched_points(flat_L, flat_A, setup="eye-to-hand", method="kabsch")
    np.testing.assert_allclose(res.X, X_AL_TRUE, atol=1e-12)
    bad = p_AQ.copy()
    bad[2, 1] = np.nan
    with pytest.raises(CalibrationError, match=r"p_AQ: contains NaN or inf \(rows \[2\]\)"):
        he.calibrate_hand_eye_touched_points(p_LQ, bad, setup="eye-to-hand")
    with pytest.raises(CalibrationError, match="p_AQ: 5 points but p_LQ has 6"):
        he.calibrate_hand_eye_touched_points(p_LQ, p_AQ[:5], setup="eye-to-hand")
    with pytest.raises(CalibrationError, match=r"p_LQ: must have shape \(N, 3\)"):
        he.calibrate_hand_eye_touched_points(p_LQ[:, :2], p_AQ, setup="eye-to-hand")
    with pytest.raises(CalibrationError, match="X_AG: eye-in-hand needs"):
        he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-in-hand")
    with pytest.raises(CalibrationError, match="setup: must be one of"):
        he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-on-base")


# --------------------------------------------------------------------------
# AX = XB
# --------------------------------------------------------------------------


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_tsai_exact_and_same_as_opencv(setup):
    X_AE, X_CK = stations(np.random.default_rng(3), setup=setup)
    res = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup=setup)
    truth, fixed = (X_EC_TRUE, X_AK_TRUE) if setup == "eye-in-hand" else (X_AC_TRUE, X_EK_TRUE)
    assert res.name == ("X_EC" if setup == "eye-in-hand" else "X_AC")
    # Exact data: round-off only (1e-9 m, 1e-9 of a rotation matrix entry).
    np.testing.assert_allclose(res.X, truth, atol=1e-9)
    np.testing.assert_allclose(res.X_fixed, fixed, atol=1e-9)
    assert res.spread_translation < 1e-9 and res.spread_rotation_deg < 1e-6
    np.testing.assert_allclose(he.calibrate_hand_eye_tsai(X_AE, X_CK, setup=setup, recentre=False).X, truth, atol=1e-9)
    # OpenCV's Tsai on the same poses, with its conventions, gives the same X.
    np.testing.assert_allclose(cv_hand_eye(X_AE, X_CK, setup), truth, atol=1e-9)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_tsai_noise_sweep_vs_opencv(setup):
    rng = np.random.default_rng(4)
    for noise in (0.5e-3, 2e-3):
        ours, cv = [], []
        for _ in range(15):
            X_AE, X_CK = stations(rng, setup=setup, noise_m=noise)
            truth = X_EC_TRUE if setup == "eye-in-hand" else X_AC_TRUE
            ours.append(pose_error(he.calibrate_hand_eye_tsai(X_AE, X_CK, setup=setup).X, truth))
            cv.append(pose_error(cv_hand_eye(X_AE, X_CK, setup), truth))
        ours, cv = np.mean(ours, axis=0), np.mean(cv, axis=0)
        # Measured: within 3% of each other eye-in-hand (X_EC rotates 31 deg: e.g. 1.13 vs 1.10 mm, 0.096 deg
        # both at 0.5 mm); eye-to-hand, where X_AC rotates 161 deg and Tsai's tan(theta/2) parameter is poorly
        # conditioned, the re-centred solve is 3-20% better (6.8 vs 7.3 mm, 0.36 vs 0.44 deg at 2 mm). Require
        # ours within 5% of OpenCV's at each level (the same method; OpenCV 5.1 also screens its motions).
        assert np.all(ours <= 1.05 * cv), (noise, ours, cv)


def test_camodocal_real_pose_pairs_close_the_chain_better_than_opencv():
    """42 real (flange pose, marker pose) pairs from an arm with a fixed camera (eye-to-hand).

    camodocal's T1_i is the flange pose in the base X_AE_i and T2_i the marker pose in the camera X_CK_i: that
    reading is the one under which any solver closes the chain (the data README's 6.7 mm), and the camera it
    finds sits 1.5 m from the base. The metric is chain closure: the marker pose on the flange
    X_EK_i = inv(X_AE_i) X_AC X_CK_i, RMS distance of its translations from their mean (mm) and RMS angle from
    the mean rotation (deg).
    """
    X_AE, X_CK = he.load_poses(CAMODOCAL, role="robot"), he.load_poses(CAMODOCAL, role="target")
    assert X_AE.shape == X_CK.shape == (42, 4, 4)
    ours = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand")
    closure = {}
    for name in ("TSAI", "PARK", "HORAUD", "DANIILIDIS"):
        G = np.array([invert_pose(X) for X in X_AE])
        R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G], [c[:3, :3] for c in X_CK],
                                    [c[:3, 3] for c in X_CK], method=getattr(cv2, f"CALIB_HAND_EYE_{name}"))
        _, trans, rot = he.chain_closure(X_AE, X_CK, pose_matrix(R, t.ravel()), setup="eye-to-hand")
        closure[name] = (1e3 * trans, rot)
    ours_mm, ours_deg = 1e3 * ours.spread_translation, ours.spread_rotation_deg
    # The bar: at least as good as OpenCV's Tsai (measured 6.58 mm / 4.02 deg vs 23.1 mm / 4.57 deg).
    assert ours_mm <= closure["TSAI"][0] and ours_deg <= closure["TSAI"][1]
    # And as good as the best of OpenCV's methods here (Horaud 6.69 mm, Park 6.78 mm; rotation 4.02 deg):
    # within 2% of the best translation spread and 0.01 deg of the best rotation spread.
    assert ours_mm <= 1.02 * min(v[0] for v in closure.values())
    assert ours_deg <= min(v[1] for v in closure.values()) + 0.01
    # The camera is 1.5 m from the base, as a cell camera; the marker 0.11 m from the flange.
    assert 1.4 < np.linalg.norm(ours.X[:3, 3]) < 1.6 and np.linalg.norm(ours.X_fixed[:3, 3]) < 0.15
    # Tsai as published (no re-centring) is biased here: X_AC rotates about 166 deg, where the solve in
    # tan(theta/2) loses accuracy; it closes the chain 10x worse (measured 127 mm).
    plain = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand", recentre=False)
    assert plain.spread_translation > 5 * ours.spread_translation


def camodocal():
    return he.load_poses(CAMODOCAL, role="robot"), he.load_poses(CAMODOCAL, role="target")


def inverted(poses):
    return np.array([invert_pose(X) for X in poses])


def scaled(poses, factor):
    """The poses with their translations multiplied by factor (another length unit)."""
    out = np.array(poses, dtype=float)
    out[:, :3, 3] *= factor
    return out


def test_published_tsai_is_not_opencv_tsai_on_real_pairs():
    """solve_ax_xb_tsai's docstring: recentre=False is not OpenCV's TSAI on real data; the default is its HORAUD."""
    X_AE, X_CK = camodocal()
    plain = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand", recentre=False).X
    default = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand").X
    # Measured 30.4 mm and 9.74 deg apart; noise-free data agree to 1e-9 (test_tsai_exact_and_same_as_opencv).
    # Bound at a third and half of that: still far beyond any round-off.
    mm, deg = pose_error(plain, cv_hand_eye(X_AE, X_CK, "eye-to-hand"))
    assert mm > 10.0 and deg > 5.0
    # Measured 0.375 mm and 0.146 deg from HORAUD; bound at 1 mm and 0.3 deg (2x the measured figures and more).
    mm, deg = pose_error(default, cv_hand_eye(X_AE, X_CK, "eye-to-hand", cv2.CALIB_HAND_EYE_HORAUD))
    assert mm < 1.0 and deg < 0.3
    doc = " ".join(he.solve_ax_xb_tsai.__doc__.split())
    assert "as cv2.calibrateHandEye's TSAI" not in doc and "differ by 9.7 deg and 30 mm" in doc


def test_closure_diagnosis_on_real_pairs():
    """camodocal's 42 real pairs under the right reading close; under the wrong ones the diagnosis names the fix."""
    X_AE, X_CK = camodocal()
    right = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand", check_closure=True)  # does not raise
    d = he.diagnose_closure(X_AE, X_CK, right)
    assert d.closes and (d.field, d.message) == ("", "")
    # Measured 0.80% of the 0.82 m camera-marker distance and 4.0 deg: well inside the limits (5%, 10 deg).
    assert d.spread_ratio < he.MAX_SPREAD_RATIO / 4 and d.spread_rotation_deg < he.MAX_SPREAD_DEG / 2
    # The other setup: the old behaviour (a result, no error) unless check_closure.
    wrong = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-in-hand")
    d = he.diagnose_closure(X_AE, X_CK, wrong)
    # Measured 32.5% and 28.7 deg: far beyond the limits.
    assert not d.closes and d.spread_ratio > 4 * he.MAX_SPREAD_RATIO and d.spread_rotation_deg > 2 * he.MAX_SPREAD_DEG
    assert d.field == "setup" and "they close with setup eye-to-hand" in d.message
    with pytest.raises(CalibrationError, match=r"^setup: the poses do not close the chain of X_AK \(eye-in-hand\)"):
        he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-in-hand", check_closure=True)
    cases = {
        "robot inverted": (inverted(X_AE), X_CK, "setup", "they close with setup eye-in-hand (the same as the robot "
                                                          "poses inverted"),
        "target inverted": (X_AE, inverted(X_CK), "X_CK", "the target poses inverted (X_KC given for X_CK)"),
        # Robot poses in mm, the marker's in m: the rotations still close (4.0 deg) and the translations fit with
        # the target's scaled by 946 (the data's own scale is 0.946: the marker size may be 5% off).
        "robot in mm": (scaled(X_AE, 1e3), X_CK, "X_CK", "multiplied by 946: are the two files in different length "
                                                        "units"),
        "stations out of order": (X_AE, X_CK[np.random.default_rng(0).permutation(len(X_CK))], "X_AE",
                                  "no other setup or inversion closes them either"),
    }
    for name, (robot, target, field, text) in cases.items():
        res = he.calibrate_hand_eye_tsai(robot, target, setup="eye-to-hand")
        d = he.diagnose_closure(robot, target, res)
        assert not d.closes and d.field == field and text in d.message, (name, d)


def test_both_files_inverted_close_with_x_and_the_fixed_pose_exchanged():
    """Why diagnose_closure cannot catch both files inverted: the chain closes exactly, X_AK returned as X_EC."""
    X_AE, X_CK = stations(np.random.default_rng(14))
    res = he.calibrate_hand_eye_tsai(inverted(X_AE), inverted(X_CK), setup="eye-in-hand", check_closure=True)
    # Exact data: round-off only (1e-9 m, 1e-9 of a rotation matrix entry).
    np.testing.assert_allclose(res.X, X_AK_TRUE, atol=1e-9)
    np.testing.assert_allclose(res.X_fixed, X_EC_TRUE, atol=1e-9)
    assert res.spread_translation < 1e-9


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_noisy_synthetic_stations_close(setup):
    """Board poses with 2 mm / 4 mrad noise 0.4-0.8 m from the camera close well within the limits."""
    rng = np.random.default_rng(15)
    for _ in range(10):
        X_AE, X_CK = stations(rng, setup=setup, noise_m=2e-3)
        res = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup=setup, check_closure=True)
        d = he.diagnose_closure(X_AE, X_CK, res)
        # Measured 0.31-0.92% and 0.29-0.42 deg over these 20 trials; bound at 2% and 1 deg (the limits: 5%, 10 deg).
        assert d.closes and d.spread_ratio < 0.02 and d.spread_rotation_deg < 1.0


def test_ax_xb_degenerate_input():
    X_AE, X_CK = stations(np.random.default_rng(5), n=6)
    with pytest.raises(CalibrationError, match="X_AE: AX = XB needs >= 3 stations"):
        he.calibrate_hand_eye_tsai(X_AE[:2], X_CK[:2], setup="eye-in-hand")
    # Pure translations: the flange never rotates.
    X_AE_t = np.array([pose_matrix([np.pi, 0, 0], [0.5 + 0.05 * i, 0.02 * i * i, 0.5]) for i in range(5)])
    X_CK_t = np.array([invert_pose(X_EC_TRUE) @ invert_pose(X) @ X_AK_TRUE for X in X_AE_t])
    with pytest.raises(CalibrationError, match="pure translations"):
        he.calibrate_hand_eye_tsai(X_AE_t, X_CK_t, setup="eye-in-hand")
    # Rotations about one axis only (a SCARA-like motion): X's rotation about it is undetermined.
    X_AE_z = np.array([pose_matrix([0, 0, a], [0.4 + 0.1 * a, 0.1 * a * a, 0.3]) for a in (0.0, 0.4, 0.9, 1.3, -0.5)])
    X_CK_z = np.array([invert_pose(X_EC_TRUE) @ invert_pose(X) @ X_AK_TRUE for X in X_AE_z])
    with pytest.raises(CalibrationError, match="parallel axes"):
        he.calibrate_hand_eye_tsai(X_AE_z, X_CK_z, setup="eye-in-hand")
    # OpenCV returns an answer for the same poses without an error, 23 deg and 0.1 m off.
    X_cv = cv_hand_eye(X_AE_z, X_CK_z, "eye-in-hand")
    assert pose_error(X_cv, X_EC_TRUE)[1] > 5.0
    bad = X_CK.copy()
    bad[3, 0, 3] = np.nan
    with pytest.raises(CalibrationError, match=r"X_CK: contains NaN or inf \(poses \[3\]\)"):
        he.calibrate_hand_eye_tsai(X_AE, bad, setup="eye-in-hand")
    skewed = X_AE.copy()
    skewed[1, :3, :3] *= 1.1
    with pytest.raises(CalibrationError, match=r"X_AE\[1\]: not a rigid transform"):
        he.calibrate_hand_eye_tsai(skewed, X_CK, setup="eye-in-hand")
    with pytest.raises(CalibrationError, match="X_CK: 5 poses but X_AE has 6"):
        he.calibrate_hand_eye_tsai(X_AE, X_CK[:5], setup="eye-in-hand")
    with pytest.raises(CalibrationError, match=r"X_AE: must have shape \(n, 4, 4\)"):
        he.calibrate_hand_eye_tsai(X_AE[:, :3], X_CK, setup="eye-in-hand")
    with pytest.raises(CalibrationError, match="A: AX = XB needs >= 2 motions"):
        he.solve_ax_xb_tsai(X_AE[:1], X_CK[:1])


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------


def test_load_poses_formats(tmp_path):
    X_AE, _ = stations(np.random.default_rng(6), n=4)
    (tmp_path / "poses.json").write_text(json.dumps({"poses": X_AE.tolist()}))
    (tmp_path / "poses.yaml").write_text("\n".join(f"- {X.tolist()}" for X in X_AE) + "\n")
    fs = cv2.FileStorage(str(tmp_path / "poses_cv.yml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("poses", cv2.FILE_NODE_SEQ)
    for X in X_AE:
        fs.write("", X)
    fs.endWriteStruct()
    fs.release()
    for name in ("poses.json", "poses.yaml", "poses_cv.yml"):
        np.testing.assert_allclose(he.load_poses(tmp_path / name, role="robot"), X_AE, atol=1e-15)
    camodocal = he.load_poses(CAMODOCAL, role="target")
    assert camodocal.shape == (42, 4, 4)
    (tmp_path / "bad.yaml").write_text("- [[1, 0], [0, 1]]\n")
    with pytest.raises(CalibrationError, match="4x4"):
        he.load_poses(tmp_path / "bad.yaml", role="robot")
    with pytest.raises(CalibrationError, match="no such file"):
        he.load_poses(tmp_path / "missing.yaml", role="robot")


def test_hand_eye_yaml_round_trip_through_cv_filestorage(tmp_path):
    X_AE, X_CK = stations(np.random.default_rng(7), setup="eye-to-hand", noise_m=1e-3)
    res = he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand")
    path = cal.save_calibration(tmp_path / "hand_eye.yaml", res)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("X_AC").mat(), res.X)
    np.testing.assert_array_equal(fs.getNode("X_EK").mat(), res.X_fixed)
    assert fs.getNode("setup").string() == "eye-to-hand"
    fs.release()
    back = cal.load_calibration(path)
    assert isinstance(back, he.HandEyeCalibration)
    assert (back.name, back.setup, back.method, back.fixed_name, back.n) == ("X_AC", "eye-to-hand", "tsai-lenz",
                                                                             "X_EK", 10)
    np.testing.assert_array_equal(back.X, res.X)
    assert back.spread_translation == res.spread_translation
    p_LQ, p_AQ = touched_points(np.random.default_rng(8))
    X_AG = pose_matrix([3, 0, 0], [0.5, 0, 0.6])
    touched = he.calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup="eye-in-hand", X_AG=X_AG)
    back = cal.load_calibration(cal.save_calibration(tmp_path / "touched.yaml", touched))
    assert back.name == "X_GL" and back.fixed_name == "X_AL"
    np.testing.assert_array_equal(back.X, touched.X)
