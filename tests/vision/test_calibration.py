"""Zhang's method and stereo calibration (eyehand.vision.calibration.camera), side by side with OpenCV on real data.

Real data (tests/data, see each folder's SOURCE.txt): Zhang's own points and published result (zhang_msr) and
OpenCV's stereo chessboard sample (opencv_stereo). OpenCV's side of every comparison is computed here, on the
same points.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyehand.vision.calibration import camera as cal
from eyehand.vision.features.chessboard import (
    as_points,
    chessboard_object_points,
    detect_in_files,
    find_chessboard_corners,
    parse_pattern_size,
)

DATA = Path(__file__).resolve().parents[1] / "data"
ZHANG = DATA / "zhang_msr"
STEREO = DATA / "opencv_stereo"
SIZE = (640, 480)
# OpenCV's flags for our model: radial k1, k2 only (zero skew is OpenCV's default).
RADIAL = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3


def f32(arrays):
    return [np.asarray(a, np.float32) for a in arrays]


def cv_calibrate(objs, imgs, size=SIZE):
    rms, K, d, rvecs, tvecs = cv2.calibrateCamera(f32(objs), f32(imgs), size, None, None, flags=RADIAL)
    return rms, K, d.ravel(), rvecs, tvecs


# --------------------------------------------------------------------------
# Zhang's data
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def zhang():
    """Zhang's model (256 corners of 64 squares, inches) and its 5 views; each line of Model.txt and dataN.txt
    lists the 4 corners of one square, x y pairs, in the same order."""
    model = np.loadtxt(ZHANG / "Model.txt").reshape(-1, 2)
    obj = np.column_stack((model, np.zeros(len(model))))
    imgs = [np.loadtxt(ZHANG / f"data{i}.txt").reshape(-1, 2) for i in range(1, 6)]
    published = np.loadtxt(ZHANG / "calibration-result-zhang-withdistortion.txt", max_rows=1)
    k = np.loadtxt(ZHANG / "calibration-result-zhang-withdistortion.txt", skiprows=2, max_rows=1)
    alpha, gamma, beta, u0, v0 = published
    return [obj] * 5, imgs, dict(alpha=alpha, gamma=gamma, beta=beta, u0=u0, v0=v0, k1=k[0], k2=k[1])


def test_zhang_published_result_with_skew(zhang):
    objs, imgs, pub = zhang
    assert pub["alpha"] == 832.5 and pub["k1"] == -0.228601  # the file is the one the issue quotes
    res = cal.calibrate_camera(objs, imgs, SIZE, fix_skew=False)
    K = res.K
    # With skew estimated, our model is Zhang's, so we must reach his optimum: his printed values have 2-3
    # decimals (beta = 832.53) and 6 digits for k1, k2. 0.005 px is half the last printed digit of beta; we
    # measured |differences| <= 4e-4 px. k to 1e-5 (measured 1e-6): the cost is shallow in k2 (OpenCV's own
    # standard deviation for k2 on these points is 0.025), so 1e-5 still pins the same optimum.
    assert K[0, 0] == pytest.approx(pub["alpha"], abs=0.005)
    assert K[1, 1] == pytest.approx(pub["beta"], abs=0.005)
    assert K[0, 1] == pytest.approx(pub["gamma"], abs=1e-4)
    assert K[0, 2] == pytest.approx(pub["u0"], abs=0.005)
    assert K[1, 2] == pytest.approx(pub["v0"], abs=0.005)
    assert res.dist == pytest.approx([pub["k1"], pub["k2"]], abs=1e-5)


def test_zhang_published_result_zero_skew_and_opencv_rms(zhang):
    objs, imgs, pub = zhang
    res = cal.calibrate_camera(objs, imgs, SIZE)  # skew fixed at 0, seed eq 1
    assert res.K[0, 1] == 0.0
    # Fixing the skew at 0 instead of Zhang's 0.2045 px is a model change smaller than the estimate's own
    # uncertainty: OpenCV's standard deviations on these points are fx 1.40 px, cx 0.71 px, cy 0.65 px,
    # k1 0.004, k2 0.025 (calibrateCameraExtended). So the published values must lie well inside one sigma:
    # focal lengths 0.1% (0.83 px, 0.6 sigma; measured 0.035%), principal point 1 px (measured 0.11, 0.21 px),
    # k1 0.002 and k2 0.01 (measured 7e-5 and 6.5e-4).
    assert res.fx == pytest.approx(pub["alpha"], rel=1e-3)
    assert res.fy == pytest.approx(pub["beta"], rel=1e-3)
    assert res.cx == pytest.approx(pub["u0"], abs=1.0)
    assert res.cy == pytest.approx(pub["v0"], abs=1.0)
    assert res.dist[0] == pytest.approx(pub["k1"], abs=2e-3)
    assert res.dist[1] == pytest.approx(pub["k2"], abs=1e-2)
    rms_cv, K_cv, d_cv, rvecs_cv, tvecs_cv = cv_calibrate(objs, imgs)
    # The bar: RMS within 1% of OpenCV's with the same model (measured: equal to 1e-8 px).
    assert res.rms_px == pytest.approx(rms_cv, rel=0.01)
    # Same model, same points, same cost: the same optimum, so K agrees far inside the 1.4 px sigma (measured
    # 1e-4 px; 0.01 px allows for the two optimisers' stopping rules).
    np.testing.assert_allclose(res.K, K_cv, atol=0.01)
    np.testing.assert_allclose(res.dist, d_cv[:2], atol=1e-4)
    # Per-view poses: rotation within 1e-4 rad, translation within 1e-4 inch of OpenCV's.
    for i in range(5):
        np.testing.assert_allclose(res.rvecs[i], rvecs_cv[i].ravel(), atol=1e-4)
        np.testing.assert_allclose(res.tvecs[i], tvecs_cv[i].ravel(), atol=1e-4)


def test_zhang_closed_form_stages(zhang):
    """The closed form alone (no refinement) is Zhang's 'without distortion' estimate; refinement improves RMS."""
    objs, imgs, _ = zhang
    closed = cal.calibrate_camera(objs, imgs, SIZE, refine=False)
    full = cal.calibrate_camera(objs, imgs, SIZE)
    # Zhang's report gives alpha = 867.3 px for the model without distortion; the closed form ignores
    # distortion, so it must land near that value, 4% above the distorted model's 832.5 (within 2%).
    assert closed.K[0, 0] == pytest.approx(867.3, rel=0.02)
    np.testing.assert_allclose(closed.K, full.K_closed_form)
    assert full.rms_px < 0.5 * closed.rms_px  # distortion and refinement halve the error at least
    assert full.nfev > 0 and closed.nfev == 0


# --------------------------------------------------------------------------
# OpenCV's stereo sample
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stereo_corners():
    """Our detections in OpenCV's 13 stereo pairs (used by ours and OpenCV's alike)."""
    _, left, size = detect_in_files(str(STEREO / "left*.jpg"), (9, 6))
    _, right, _ = detect_in_files(str(STEREO / "right*.jpg"), (9, 6))
    assert size == SIZE and all(c is not None for c in left + right)
    return [chessboard_object_points((9, 6), 1.0)] * len(left), left, right


def test_detection_matches_opencv_reference_pipeline():
    """With OpenCV's samples' 23 x 23 window our detector reproduces the recorded OpenCV 5.1 detections."""
    ref = json.loads((STEREO / "corners_opencv.json").read_text())["corners"]
    for name in ("left01.jpg", "right05.jpg", "left13.jpg"):
        img = cv2.imread(str(STEREO / name), cv2.IMREAD_GRAYSCALE)
        ours = find_chessboard_corners(img, (9, 6), half_window=11)
        assert ours.shape == (54, 2) and ours.dtype == np.float64
        # Identical calls on identical pixels: equal to float32 rounding.
        np.testing.assert_allclose(ours, as_points(ref[name]["after_cornerSubPix"]), atol=1e-4)


def test_adaptive_subpixel_window_halves_the_rms(stereo_corners):
    """OpenCV's fixed 23 px window reaches the neighbouring corners (21.8 px apart) and spoils view 02."""
    objs, left, _ = stereo_corners
    _, wide, _ = detect_in_files(str(STEREO / "left*.jpg"), (9, 6), half_window=11)
    ours, samples = cal.calibrate_camera(objs, left, SIZE), cal.calibrate_camera(objs, wide, SIZE)
    # Measured 0.186 vs 0.418 px overall and 0.18 vs 1.24 px in view 02.
    assert ours.rms_px < 0.6 * samples.rms_px
    assert ours.per_view_rms_px[1] < 0.3 * samples.per_view_rms_px[1]


def test_opencv_stereo_sample_mono_and_stereo(stereo_corners):
    objs, left, right = stereo_corners
    mono = {}
    for name, imgs in (("left", left), ("right", right)):
        ours = cal.calibrate_camera(objs, imgs, SIZE)
        rms_cv, K_cv, d_cv, _, _ = cv_calibrate(objs, imgs)
        # The bar: per-camera RMS within 2% of OpenCV's on the same detections (measured 1e-15 relative).
        assert ours.rms_px == pytest.approx(rms_cv, rel=0.02)
        # Same optimum (OpenCV's sigma for fx here is ~0.9 px; measured 1e-7 px): 0.01 px.
        np.testing.assert_allclose(ours.K, K_cv, atol=0.01)
        mono[name] = (ours, K_cv, d_cv)
    (L, K1, D1), (R, K2, D2) = mono["left"], mono["right"]

    ours = cal.stereo_calibrate(objs, left, right, SIZE, left=L, right=R)
    out = cv2.stereoCalibrate(f32(objs), f32(left), f32(right), K1, D1, K2, D2, SIZE, flags=cv2.CALIB_FIX_INTRINSIC)
    rms_cv, R_cv, T_cv = out[0], out[5], out[6].ravel()
    # The bars: stereo RMS within 2%, baseline within 0.5% (measured 7e-10 and 5e-7 relative).
    assert ours.rms_px == pytest.approx(rms_cv, rel=0.02)
    assert ours.baseline == pytest.approx(np.linalg.norm(T_cv), rel=0.005)
    # OpenCV's (R, T) is our X_RL; X_LR is its inverse. Same optimum: 1e-4 rad, 1e-4 squares.
    assert cal.rotation_angle_deg(ours.R.T @ R_cv) < np.degrees(1e-4)
    np.testing.assert_allclose(ours.T, T_cv, atol=1e-4)
    np.testing.assert_allclose(ours.X_LR, np.linalg.inv(cal.pose_matrix(R_cv, T_cv)), atol=1e-4)
    # The right camera sits at +x of the left one (p_LR_x > 0), 3.33 squares away, as a horizontal rig does.
    assert ours.X_LR[0, 3] > 3.0
    # The closed form of seed eq 14-15 alone is already close: 1% of the baseline.
    assert np.linalg.norm(ours.X_LR_closed_form[:3, 3] - ours.X_LR[:3, 3]) < 0.01 * ours.baseline

    full = cal.stereo_calibrate(objs, left, right, SIZE, left=L, right=R, fix_intrinsics=False)
    out = cv2.stereoCalibrate(f32(objs), f32(left), f32(right), K1.copy(), D1.copy(), K2.copy(), D2.copy(), SIZE,
                              flags=cv2.CALIB_USE_INTRINSIC_GUESS | RADIAL)
    assert full.rms_px == pytest.approx(out[0], rel=0.02)
    assert full.baseline == pytest.approx(np.linalg.norm(out[6]), rel=0.005)
    np.testing.assert_allclose(full.K_left, out[1], atol=0.01)  # same optimum, as above
    assert full.rms_px <= ours.rms_px + 1e-12  # more freedom cannot fit worse


def test_stereo_same_images_as_left_and_right_is_an_error(stereo_corners):
    """The left images given as the right ones: OpenCV and the old code returned a baseline of 8.8e-16 squares."""
    objs, left, _ = stereo_corners
    with pytest.raises(cal.CalibrationError, match=r"^image_points_right: the baseline is .* board units, a disparity "
                                                   r"of .* px .*same camera or the same images"):
        cal.stereo_calibrate(objs, left, left, SIZE)


# --------------------------------------------------------------------------
# The same optimum as OpenCV's and as the previous implementation's
# --------------------------------------------------------------------------


def as_float32(arrays):
    """Points rounded to float32, as OpenCV takes them: then ours and OpenCV's minimise the same cost."""
    return [np.asarray(a, np.float32).astype(float) for a in arrays]


@pytest.fixture(scope="module")
def opencv_corners():
    """OpenCV 5.1's own corners of the 13 stereo pairs (corners_opencv.json; float32 values, so exact for both)."""
    ref = json.loads((STEREO / "corners_opencv.json").read_text())["corners"]
    left, right = ([as_points(ref[name]["after_cornerSubPix"]) for name in sorted(ref) if name.startswith(side)]
                   for side in ("left", "right"))
    assert len(left) == len(right) == 13 and all(np.array_equal(c, as_float32([c])[0]) for c in left + right)
    return [chessboard_object_points((9, 6), 1.0)] * 13, left, right


def test_same_optimum_as_opencv_on_the_same_float32_points(zhang, opencv_corners):
    """Same model, cost and points as cv2.calibrateCamera: the same minimum, to what the two stopping rules leave.

    OpenCV's standard deviations on these data are 0.9-1.4 px on the focal lengths (calibrateCameraExtended): the
    bars below are a million times tighter, so they check the same minimum, not an equally good estimate. Measured:
    K within 3.4e-9 relative (8e-7 px), k1, k2 within 2.7e-9, RMS within 3e-15 px, rvecs within 1.5e-9 rad and
    tvecs within 2.4e-8 squares (the board is 12-17 squares away) on the stereo sample; 6e-10 px, 3e-12, 4e-16 px,
    5e-13 rad and 1e-11 inch on Zhang's data. Bars: 1e-7 relative on K and absolute on k1, k2 and the rotations,
    1e-12 px on the RMS, 1e-6 board units on the translations.
    """
    zhang_objs, zhang_imgs, _ = zhang
    _, left, right = opencv_corners
    cases = [(as_float32(zhang_objs), as_float32(zhang_imgs)), (opencv_corners[0], left), (opencv_corners[0], right)]
    for objs, imgs in cases:
        ours = cal.calibrate_camera(objs, imgs, SIZE)
        rms_cv, K_cv, d_cv, rvecs_cv, tvecs_cv = cv_calibrate(objs, imgs)
        np.testing.assert_allclose(ours.K, K_cv, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(ours.dist, d_cv[:2], rtol=0, atol=1e-7)
        assert ours.rms_px == pytest.approx(rms_cv, abs=1e-12)
        np.testing.assert_allclose(ours.rvecs, np.reshape(rvecs_cv, (-1, 3)), rtol=0, atol=1e-7)
        np.testing.assert_allclose(ours.tvecs, np.reshape(tvecs_cv, (-1, 3)), rtol=0, atol=1e-6)


def test_stereo_same_optimum_as_opencv_on_the_same_points(opencv_corners):
    """cv2.stereoCalibrate with the same intrinsics held (CALIB_FIX_INTRINSIC), run to 1e-12 instead of its default
    (30 iterations, 1e-6: it then stops 3e-6 squares and 2e-5 deg short). Measured: T within 1.4e-8 squares of a
    3.35 baseline, R within 7.4e-8 deg, RMS within 7e-15 px. Bars: 1e-6 squares, 1e-6 deg, 1e-12 px."""
    objs, left, right = opencv_corners
    L, R = cal.calibrate_camera(objs, left, SIZE), cal.calibrate_camera(objs, right, SIZE)
    ours = cal.stereo_calibrate(objs, left, right, SIZE, left=L, right=R)
    out = cv2.stereoCalibrate(f32(objs), f32(left), f32(right), L.K, L.dist_opencv, R.K, R.dist_opencv, SIZE,
                              flags=cv2.CALIB_FIX_INTRINSIC,
                              criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    assert ours.rms_px == pytest.approx(out[0], abs=1e-12)
    np.testing.assert_allclose(ours.T, out[6].ravel(), rtol=0, atol=1e-6)
    assert cal.rotation_angle_deg(ours.R.T @ out[5]) < 1e-6


# The previous implementation (the same steps, with scipy's MINPACK Levenberg-Marquardt on the dense Jacobian and
# one refinement per view for the board poses; commit dc83e61) on the data's own points: per case [fx, fy, cx, cy,
# skew, k1, k2, rms_px], and per stereo refinement [baseline, T (3), rms_px, rms_left_px, rms_right_px].
PREVIOUS = {
    "zhang": [832.2070134700616, 832.2425845853819, 304.0683643757323, 206.3724259369071, 0.0, -0.22853075366431633,
              0.19100790298029138, 0.3368890395334395],
    "zhang, skew free": [832.4997928999319, 832.529632019694, 303.9589021072326, 206.585244198511, 0.20449858207102253,
                         -0.22860149197582325, 0.19035403415778235, 0.33643390303190496],
    "left": [536.4482006984462, 536.7361702286282, 342.38527710156507, 234.32450290596157, 0.0, -0.2809619302606151,
             0.07845156539211527, 0.41750692325267325],
    "right": [541.4337791698837, 540.9635874660881, 328.11618824857135, 247.04482175189327, 0.0, -0.2834232017135213,
              0.09307601455886617, 0.45958005713072425],
}
PREVIOUS_STEREO = {
    True: [3.3459583693573784, -3.3455057795256744, 0.04453981675406588, 0.032321716484588286, 0.4547849122434701,
           0.4341309806794181, 0.47454075106667953],
    False: [3.339556637640342, -3.3392984900201794, 0.04098395432525148, 0.006666786668238198, 0.4509936554301577,
            0.42946415554038136, 0.47154118969873543],
}


def test_same_results_as_the_previous_implementation(zhang, opencv_corners):
    """The block-sparse refinement reaches the minimum the dense one did (both stop at xtol = ftol = gtol = 1e-12).

    Measured: K within 6.4e-7 px (6e-9 relative; the skew-free fit on Zhang's 5 views is the least determined), k1,
    k2 within 1.8e-8, RMS within 1.3e-15 px (flat at the minimum); stereo baselines within 3.6e-10 relative, T within
    1.5e-9 squares, RMS within 1.4e-9 px (with the intrinsics held, the stereo RMS moves to first order with them,
    and they moved by 1e-9 relative). Bars: 1e-5 px, 1e-7, 1e-12 px; 1e-8 relative, 1e-8 squares and 1e-8 px.
    """
    zhang_objs, zhang_imgs, _ = zhang
    objs, left, right = opencv_corners
    mono = {"zhang": cal.calibrate_camera(zhang_objs, zhang_imgs, SIZE),
            "zhang, skew free": cal.calibrate_camera(zhang_objs, zhang_imgs, SIZE, fix_skew=False),
            "left": cal.calibrate_camera(objs, left, SIZE), "right": cal.calibrate_camera(objs, right, SIZE)}
    for case, res in mono.items():
        fx, fy, cx, cy, skew, k1, k2, rms = PREVIOUS[case]
        np.testing.assert_allclose(res.K, [[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], rtol=0, atol=1e-5)
        np.testing.assert_allclose(res.dist, [k1, k2], rtol=0, atol=1e-7)
        assert res.rms_px == pytest.approx(rms, abs=1e-12), case
    for fix, (baseline, *T, rms, rms_left, rms_right) in PREVIOUS_STEREO.items():
        res = cal.stereo_calibrate(objs, left, right, SIZE, left=mono["left"], right=mono["right"], fix_intrinsics=fix)
        assert res.baseline == pytest.approx(baseline, rel=1e-8)
        np.testing.assert_allclose(res.T, T, rtol=0, atol=1e-8)
        np.testing.assert_allclose([res.rms_px, res.rms_left_px, res.rms_right_px], [rms, rms_left, rms_right], rtol=0,
                                   atol=1e-8)


# --------------------------------------------------------------------------
# Synthetic ground truth and noise sweeps
# --------------------------------------------------------------------------

K_TRUE = np.array([[800.0, 0.0, 330.0], [0.0, 790.0, 235.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.25, 0.12])
BOARD = chessboard_object_points((9, 6), 0.03, centred=True)


def synthetic_views(rng, n=6, tilt_deg=(20.0, 40.0), noise_px=0.0, K=K_TRUE, dist=DIST_TRUE):
    """n views of a 9x6 board (30 mm squares) 0.45-0.65 m away, tilted about random in-plane axes."""
    rvecs, tvecs, uvs = [], [], []
    for _ in range(n):
        axis = rng.normal(size=2)
        axis /= np.linalg.norm(axis)
        rvec = np.radians(rng.uniform(*tilt_deg)) * np.array([axis[0], axis[1], 0.0])
        rvec[2] = rng.uniform(-0.4, 0.4)
        tvec = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), rng.uniform(0.45, 0.65)])
        uv = cal.project_board_points(K, dist, rvec, tvec, BOARD) + rng.normal(scale=noise_px, size=(len(BOARD), 2))
        rvecs.append(rvec)
        tvecs.append(tvec)
        uvs.append(uv)
    return [BOARD] * n, uvs, np.array(rvecs), np.array(tvecs)


def test_noise_free_recovery():
    rng = np.random.default_rng(0)
    objs, uvs, rvecs, tvecs = synthetic_views(rng)
    res = cal.calibrate_camera(objs, uvs, SIZE)
    # Exact data: only round-off remains (1e-6 px, 1e-9 relative on the focal length).
    np.testing.assert_allclose(res.K, K_TRUE, atol=1e-6)
    np.testing.assert_allclose(res.dist, DIST_TRUE, atol=1e-9)
    np.testing.assert_allclose(res.rvecs, rvecs, atol=1e-9)
    np.testing.assert_allclose(res.tvecs, tvecs, atol=1e-9)
    assert res.rms_px < 1e-6


def test_noise_sweep_ours_vs_opencv():
    """Estimate error vs pixel noise, ours and OpenCV's on the same seeded data."""
    rng = np.random.default_rng(5)
    focal_errors = []
    for noise in (0.1, 0.5, 1.0, 2.0):
        err_ours, err_cv = [], []
        for _ in range(12):
            objs, uvs, _, _ = synthetic_views(rng, noise_px=noise)
            ours = cal.calibrate_camera(objs, uvs, SIZE)
            _, K_cv, d_cv, _, _ = cv_calibrate(objs, uvs)
            err_ours.append([abs(ours.fx - 800) / 800, abs(ours.cx - 330), abs(ours.dist[0] + 0.25)])
            err_cv.append([abs(K_cv[0, 0] - 800) / 800, abs(K_cv[0, 2] - 330), abs(d_cv[0] + 0.25)])
        e_ours, e_cv = np.mean(err_ours, axis=0), np.mean(err_cv, axis=0)
        # Same model and cost, so the same optimum: mean errors within 1% of OpenCV's (plus round-off).
        assert np.all(e_ours <= 1.01 * e_cv + 1e-9), (noise, e_ours, e_cv)
        focal_errors.append(e_ours[0])
    # The error grows about linearly with the noise (measured mean relative focal errors 0.10%, 0.35%, 0.88%,
    # 1.9%: six views of a board filling half the image is a weak geometry). Over 12 trials the means are
    # ordered, and at 2 px the error is below 4%, twice the measured value.
    assert np.all(np.diff(focal_errors) > 0) and focal_errors[-1] < 0.04


def test_stereo_noise_sweep_ours_vs_opencv():
    rng = np.random.default_rng(7)
    X_LR_true = cal.pose_matrix([0.01, -0.03, 0.005], [0.12, 0.002, -0.004])
    X_RL_true = np.linalg.inv(X_LR_true)
    for noise in (0.2, 1.0):
        objs, uv_l, rvecs, tvecs = synthetic_views(rng, n=8, noise_px=noise)
        uv_r = []
        for rv, tv in zip(rvecs, tvecs, strict=True):
            X_RK = X_RL_true @ cal.pose_matrix(rv, tv)
            rv_r = cv2.Rodrigues(X_RK[:3, :3])[0].ravel()
            uv_r.append(cal.project_board_points(K_TRUE, DIST_TRUE, rv_r, X_RK[:3, 3], BOARD)
                        + rng.normal(scale=noise, size=(len(BOARD), 2)))
        L, R = cal.calibrate_camera(objs, uv_l, SIZE), cal.calibrate_camera(objs, uv_r, SIZE)
        ours = cal.stereo_calibrate(objs, uv_l, uv_r, SIZE, left=L, right=R)
        out = cv2.stereoCalibrate(f32(objs), f32(uv_l), f32(uv_r), L.K, L.dist_opencv, R.K, R.dist_opencv, SIZE,
                                  flags=cv2.CALIB_FIX_INTRINSIC)
        err_ours = abs(ours.baseline - 0.12)
        err_cv = abs(np.linalg.norm(out[6]) - 0.12)
        # Same intrinsics and cost: baseline errors within 1% of each other (plus 1 um of round-off).
        assert err_ours <= 1.01 * err_cv + 1e-6
        assert err_ours < 2e-3 * noise  # under 2 mm per px of noise on a 120 mm baseline at 0.5 m


def test_stereo_baseline_limit_is_one_pixel_of_disparity():
    """The limit scales with the scene: the disparity fx b / Z of the board (views 0.45-0.65 m away, fx 800 px)."""
    rng = np.random.default_rng(13)
    objs, uv_l, rvecs, tvecs = synthetic_views(rng)
    Z = np.mean(np.linalg.norm(tvecs, axis=1))
    for disparity_px, accepted in ((3.0, True), (0.3, False)):
        X_RL = cal.pose_matrix([0.0, 0.0, 0.0], [-disparity_px * Z / K_TRUE[0, 0], 0.0, 0.0])
        uv_r = []
        for rv, tv in zip(rvecs, tvecs, strict=True):
            X = X_RL @ cal.pose_matrix(rv, tv)
            uv_r.append(cal.project_board_points(K_TRUE, DIST_TRUE, cv2.Rodrigues(X[:3, :3])[0].ravel(), X[:3, 3],
                                                 BOARD))
        if accepted:  # noise-free data: the 2 mm baseline comes back to round-off (1e-9 m)
            res = cal.stereo_calibrate(objs, uv_l, uv_r, SIZE)
            assert res.baseline == pytest.approx(np.linalg.norm(X_RL[:3, 3]), abs=1e-9)
        else:
            with pytest.raises(cal.CalibrationError, match=r"disparity of 0\.3 px .*need >= 1 px"):
                cal.stereo_calibrate(objs, uv_l, uv_r, SIZE)


# --------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------


def numerical_jacobian(f, x, eps=1e-6):
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((f(x + d) - f(x - d)) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("with_skew", [False, True])
def test_pixel_jacobians_match_numerical(with_skew):
    rng = np.random.default_rng(3)
    intr = np.array([800.0, 790.0, 330.0, 235.0] + ([0.7] if with_skew else []) + [-0.25, 0.12])
    p = np.column_stack((rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.2, 0.2, 7), rng.uniform(0.4, 0.8, 7)))

    def pixel(intr, q):
        return np.array(cal._pixel(intr, with_skew, *q, np.zeros((0, len(intr))), np.zeros((2, 3))))

    for q in p:
        J_in, J_p = np.zeros((2, len(intr))), np.zeros((2, 3))
        np.testing.assert_array_equal(cal._pixel(intr, with_skew, *q, J_in, J_p), pixel(intr, q))
        # Central differences with eps = 1e-6 are accurate to ~1e-6 relative here.
        np.testing.assert_allclose(J_in, numerical_jacobian(lambda x, q=q: pixel(x, q), intr), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(J_p, numerical_jacobian(lambda x: pixel(intr, x), q), rtol=1e-5, atol=1e-3)
    # The model of the module docstring, written out once more.
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    d = 1 + intr[-2] * (x * x + y * y) + intr[-1] * (x * x + y * y) ** 2
    s = intr[4] if with_skew else 0.0
    np.testing.assert_allclose([pixel(intr, q) for q in p],
                               np.column_stack((intr[0] * x * d + s * y * d + intr[2], intr[1] * y * d + intr[3])),
                               rtol=1e-14)


def dense_jacobian(Jg, Jv, row_view):
    """The full Jacobian [J_g, J_v in the 6 columns of each row's view] from :func:`cal._lm_views`'s blocks."""
    n = int(row_view.max()) + 1
    J = np.zeros((len(Jg), Jg.shape[1] + 6 * n))
    J[:, :Jg.shape[1]] = Jg
    for v in range(n):
        J[row_view == v, Jg.shape[1] + 6 * v:Jg.shape[1] + 6 * v + 6] = Jv[row_view == v]
    return J


@pytest.mark.parametrize("with_skew", [False, True])
def test_camera_refinement_jacobian_matches_numerical(with_skew):
    rng = np.random.default_rng(13)
    objs, uvs, rvecs, tvecs = synthetic_views(rng, n=3, noise_px=0.5)
    intr = np.array([800.0, 790.0, 330.0, 235.0] + ([0.7] if with_skew else []) + [-0.25, 0.12])
    evaluate, row_view = cal._camera_problem(objs, uvs, with_skew)
    x = np.concatenate((intr, np.column_stack((rvecs, tvecs)).ravel())) + rng.normal(scale=1e-3, size=len(intr) + 18)
    ni = len(intr)
    r, Jg, Jv = evaluate(x[:ni], x[ni:].reshape(-1, 6), jac=True)
    np.testing.assert_array_equal(r, evaluate(x[:ni], x[ni:].reshape(-1, 6)))
    # Central differences (eps 1e-6) against the assembled block Jacobian: 1e-4 px per unit is far below the
    # 1e2-1e3 px per unit entries.
    num = numerical_jacobian(lambda x: evaluate(x[:ni], x[ni:].reshape(-1, 6)), x)
    np.testing.assert_allclose(dense_jacobian(Jg, Jv, row_view), num, atol=1e-4)


@pytest.mark.parametrize("fix_intrinsics", [True, False])
def test_stereo_refinement_jacobian_matches_numerical(fix_intrinsics):
    rng = np.random.default_rng(14)
    objs, uv_l, rvecs, tvecs = synthetic_views(rng, n=3, noise_px=0.5)
    uv_r = [u + 5.0 for u in uv_l]  # any data: the Jacobian does not depend on it
    intr = np.array([800.0, 790.0, 330.0, 235.0, -0.25, 0.12])
    evaluate, row_view, unpack = cal._stereo_problem(objs, uv_l, uv_r, intr, intr * 1.01, fix_intrinsics)
    head = [] if fix_intrinsics else np.r_[intr, intr * 1.01]
    x = np.concatenate((head, [0.01, -0.03, 0.005, -0.12, 0.002, 0.004], np.column_stack((rvecs, tvecs)).ravel()))
    g = len(x) - 18
    r, Jg, Jv = evaluate(x[:g], x[g:].reshape(-1, 6), jac=True)
    np.testing.assert_array_equal(r, evaluate(x[:g], x[g:].reshape(-1, 6)))
    num = numerical_jacobian(lambda x: evaluate(x[:g], x[g:].reshape(-1, 6)), x)
    np.testing.assert_allclose(dense_jacobian(Jg, Jv, row_view), num, atol=1e-4)  # as above
    il, ir, r_rl, t_rl = unpack(x[:g])
    np.testing.assert_array_equal(ir, intr * 1.01)
    np.testing.assert_array_equal(np.r_[r_rl, t_rl], x[g - 6:g])


def test_normal_blocks_are_the_dense_normal_equations():
    """The blocks _lm_views solves with are those of J^T J and J^T r, whatever the order of the views' rows."""
    rng = np.random.default_rng(15)
    row_view = rng.permutation(np.repeat(np.arange(4), 10))
    Jg, Jv, r = rng.normal(size=(40, 5)), rng.normal(size=(40, 6)), rng.normal(size=40)
    U, W, V, bg, bv = cal._normal_blocks(r, Jg, Jv, row_view, 4)
    J = dense_jacobian(Jg, Jv, row_view)
    A, b = J.T @ J, J.T @ r
    np.testing.assert_allclose(U, A[:5, :5], atol=1e-12)
    np.testing.assert_allclose(bg, b[:5], atol=1e-12)
    for v in range(4):
        c = slice(5 + 6 * v, 11 + 6 * v)
        np.testing.assert_allclose(W[v], A[:5, c], atol=1e-12)
        np.testing.assert_allclose(V[v], A[c, c], atol=1e-12)
        np.testing.assert_allclose(bv[v], b[c], atol=1e-12)


def test_homography_dlt_and_refinement_vs_opencv():
    rng = np.random.default_rng(11)
    H_true = np.array([[700.0, 40.0, 300.0], [-30.0, 650.0, 200.0], [0.2, 0.4, 1.0]])
    xy = BOARD[:, :2] * 10
    q = np.column_stack((xy, np.ones(len(xy)))) @ H_true.T
    uv = q[:, :2] / q[:, 2:]
    H = cal.estimate_homography(xy, uv)
    np.testing.assert_allclose(H / H[2, 2], H_true, rtol=1e-9)  # exact data: exact H
    uv_noisy = uv + rng.normal(scale=0.5, size=uv.shape)

    def err(H):
        p = np.column_stack((xy, np.ones(len(xy)))) @ H.T
        return np.sqrt(np.mean(np.sum((p[:, :2] / p[:, 2:] - uv_noisy) ** 2, axis=1)))

    dlt = cal.estimate_homography(xy, uv_noisy, refine=False)
    ours = cal.estimate_homography(xy, uv_noisy)
    H_cv, _ = cv2.findHomography(xy, uv_noisy, 0)  # least squares, then LM refinement
    assert err(ours) <= err(dlt)
    assert err(ours) <= err(H_cv) * (1 + 1e-6)  # both minimise the same image distance


def test_board_pose_vs_solvepnp():
    rng = np.random.default_rng(2)
    objs, uvs, rvecs, tvecs = synthetic_views(rng, n=1, noise_px=0.3)
    rvec, tvec = cal.estimate_board_pose(K_TRUE, DIST_TRUE, objs[0], uvs[0])
    ok, rv_cv, tv_cv = cv2.solvePnP(objs[0], uvs[0], K_TRUE, np.r_[DIST_TRUE, 0, 0, 0], flags=cv2.SOLVEPNP_ITERATIVE)
    # Both are the maximum-likelihood pose: equal to 1e-6 rad and 1e-6 m.
    np.testing.assert_allclose(rvec, rv_cv.ravel(), atol=1e-6)
    np.testing.assert_allclose(tvec, tv_cv.ravel(), atol=1e-6)


def test_stereo_closed_form_is_seed_eq_14_15():
    X_LR = cal.pose_matrix([0.02, -0.1, 0.03], [0.1, 0.0, 0.01])
    X_LK = np.array([cal.pose_matrix([0.3 * i, 0.1, -0.2], [0.0, 0.01 * i, 0.5]) for i in range(3)])
    X_RK = np.array([np.linalg.inv(X_LR) @ X for X in X_LK])
    np.testing.assert_allclose(cal.stereo_extrinsics_closed_form(X_LK, X_RK), X_LR, atol=1e-12)
    # Eq 14-15 literally: R_LR = R_LK R_RK^-1, p_LR = -R_LR p_RK + p_LK.
    R = X_LK[0, :3, :3] @ np.linalg.inv(X_RK[0, :3, :3])
    np.testing.assert_allclose(R, X_LR[:3, :3], atol=1e-12)
    np.testing.assert_allclose(-R @ X_RK[0, :3, 3] + X_LK[0, :3, 3], X_LR[:3, 3], atol=1e-12)


# --------------------------------------------------------------------------
# Degenerate and malformed input
# --------------------------------------------------------------------------


def fronto_parallel_views(rng, noise_px):
    uvs = []
    for _ in range(5):
        rvec = np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)])
        tvec = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.4, 0.6)])
        uvs.append(cal.project_board_points(K_TRUE, DIST_TRUE, rvec, tvec, BOARD)
                   + rng.normal(scale=noise_px, size=(len(BOARD), 2)))
    return [BOARD] * 5, uvs


@pytest.mark.parametrize("noise_px", [0.0, 0.5])
def test_fronto_parallel_views_raise_where_opencv_returns_garbage(noise_px):
    objs, uvs = fronto_parallel_views(np.random.default_rng(4), noise_px)
    with pytest.raises(cal.CalibrationError, match="degenerate.*fronto-parallel"):
        cal.calibrate_camera(objs, uvs, SIZE)
    if noise_px:
        rms, K, _, _, _ = cv_calibrate(objs, uvs)
        # OpenCV returns a plausible RMS with a focal length far from the true 800 px, and no warning.
        assert rms < 1.5 and abs(K[0, 0] - 800.0) > 100.0


def test_slightly_tilted_views_are_accepted():
    objs, uvs, _, _ = synthetic_views(np.random.default_rng(8), n=5, tilt_deg=(10.0, 12.0), noise_px=0.5)
    res = cal.calibrate_camera(objs, uvs, SIZE)
    assert res.fx == pytest.approx(800.0, rel=0.03)  # 10 deg tilts at 0.5 px: a few % at worst


def test_malformed_input_names_the_argument():
    objs, uvs, _, _ = synthetic_views(np.random.default_rng(9), n=4)
    with pytest.raises(cal.CalibrationError, match="at least 3 board views"):
        cal.calibrate_camera(objs[:2], uvs[:2], SIZE)
    bad = [u.copy() for u in uvs]
    bad[1][5, 0] = np.nan
    with pytest.raises(cal.CalibrationError, match=r"image_points\[1\]: contains NaN"):
        cal.calibrate_camera(objs, bad, SIZE)
    with pytest.raises(cal.CalibrationError, match=r"image_points\[2\]: must have shape \(N, 2\)"):
        cal.calibrate_camera(objs, uvs[:2] + [np.zeros((54, 3))] + uvs[3:], SIZE)
    with pytest.raises(cal.CalibrationError, match=r"image_points\[0\]: 50 points but object_points\[0\] has 54"):
        cal.calibrate_camera(objs, [uvs[0][:50]] + uvs[1:], SIZE)
    with pytest.raises(cal.CalibrationError, match="image_points: 3 views but object_points has 4"):
        cal.calibrate_camera(objs, uvs[:3], SIZE)
    lifted = BOARD.copy()
    lifted[0, 2] = 0.01
    with pytest.raises(cal.CalibrationError, match=r"object_points\[0\]: .*plane z = 0"):
        cal.calibrate_camera([lifted] + objs[1:], uvs, SIZE)
    with pytest.raises(cal.CalibrationError, match="image_size"):
        cal.calibrate_camera(objs, uvs, (640, 0))
    line = np.column_stack((np.arange(10.0), np.zeros(10)))
    with pytest.raises(cal.CalibrationError, match="collinear"):
        cal.estimate_homography(line, line * 10 + 5)
    # OpenCV 4.x-shaped (N, 1, 2) corners are accepted.
    res = cal.calibrate_camera(objs, [u.reshape(-1, 1, 2) for u in uvs], SIZE)
    assert res.rms_px < 1e-6


# --------------------------------------------------------------------------
# OpenCV FileStorage YAML
# --------------------------------------------------------------------------


def test_camera_yaml_round_trip_through_cv_filestorage(tmp_path, zhang):
    objs, imgs, _ = zhang
    res = cal.calibrate_camera(objs, imgs, SIZE)
    path = cal.save_calibration(tmp_path / "camera.yaml", res)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), res.K)
    d = fs.getNode("distortion_coefficients").mat()
    assert d.shape == (1, 5)
    np.testing.assert_array_equal(d.ravel(), [res.dist[0], res.dist[1], 0, 0, 0])
    assert int(fs.getNode("image_width").real()) == 640 and int(fs.getNode("image_height").real()) == 480
    assert fs.getNode("rms").real() == res.rms_px
    fs.release()
    back = cal.load_calibration(path)
    assert isinstance(back, cal.CameraCalibration)
    np.testing.assert_array_equal(back.K, res.K)
    np.testing.assert_array_equal(back.dist, res.dist)
    np.testing.assert_array_equal(back.rvecs, res.rvecs)
    np.testing.assert_array_equal(back.tvecs, res.tvecs)
    assert back.image_size == res.image_size and back.rms_px == res.rms_px


def test_stereo_yaml_round_trip_through_cv_filestorage(tmp_path):
    rng = np.random.default_rng(12)
    objs, uv_l, rvecs, tvecs = synthetic_views(rng)
    X_RL = cal.pose_matrix([0.0, 0.02, 0.0], [-0.1, 0.0, 0.0])
    uv_r = []
    for rv, tv in zip(rvecs, tvecs, strict=True):
        X = X_RL @ cal.pose_matrix(rv, tv)
        uv_r.append(cal.project_board_points(K_TRUE, DIST_TRUE, cv2.Rodrigues(X[:3, :3])[0].ravel(), X[:3, 3], BOARD))
    res = cal.stereo_calibrate(objs, uv_l, uv_r, SIZE)
    np.testing.assert_allclose(res.X_RL, X_RL, atol=1e-9)  # exact data
    path = cal.save_calibration(tmp_path / "stereo.yaml", res)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("R").mat(), res.R)
    np.testing.assert_array_equal(fs.getNode("T").mat().ravel(), res.T)
    np.testing.assert_array_equal(fs.getNode("camera_matrix_left").mat(), res.K_left)
    assert fs.getNode("baseline").real() == pytest.approx(0.1, abs=1e-9)
    fs.release()
    back = cal.load_calibration(path)
    assert isinstance(back, cal.StereoCalibration)
    np.testing.assert_array_equal(back.X_LR, res.X_LR)
    np.testing.assert_array_equal(back.K_right, res.K_right)
    assert back.rms_px == res.rms_px and back.fix_intrinsics


def test_load_rejects_missing_and_foreign_files(tmp_path):
    with pytest.raises(cal.CalibrationError, match="no such file"):
        cal.load_calibration(tmp_path / "nope.yaml")
    fs = cv2.FileStorage(str(tmp_path / "other.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K_TRUE)
    fs.write("distortion_coefficients", np.array([[0.1, 0.01, 0.001, 0.0, 0.0]]))
    fs.write("rms", 0.3)
    fs.release()
    with pytest.raises(cal.CalibrationError, match="only the radial model"):
        cal.load_calibration(tmp_path / "other.yaml")


def test_parse_pattern_size():
    assert parse_pattern_size("9x6") == (9, 6)
    with pytest.raises(ValueError, match="COLSxROWS"):
        parse_pattern_size("9by6")


def test_homography_from_exactly_four_points_is_exact():
    # Four points fix a homography: the DLT's 8 x 9 system has its solution in the 9th right singular vector
    # (a reduced SVD leaves it out; that bug put the mapped corners 30 px off). Round trip to 1e-9 of the span.
    xy = np.array([[0.075, 0.035], [-0.075, 0.035], [-0.075, -0.035], [0.075, -0.035]])
    H_true = np.array([[800.0, 30.0, 300.0], [10.0, 900.0, 200.0], [0.1, 0.2, 1.0]])
    q = np.column_stack([xy, np.ones(4)]) @ H_true.T
    uv = q[:, :2] / q[:, 2:]
    for refine in (False, True):
        H = cal.estimate_homography(xy, uv, refine=refine)
        r = np.column_stack([xy, np.ones(4)]) @ H.T
        np.testing.assert_allclose(r[:, :2] / r[:, 2:], uv, atol=1e-9 * np.ptp(uv))
