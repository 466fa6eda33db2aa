"""``eyehand bench calibration``: accuracy and time of our calibration against OpenCV's, method by method.

Prints figures; asserts nothing (the tests hold the bars). Real data comes from the project's ``tests/data``
(Zhang's points, OpenCV's stereo sample with our corner detections and OpenCV's own, camodocal's hand-eye pairs; see
each folder's SOURCE.txt); synthetic cases are seeded. Both sides always get the same input (the same corner
detections, the same poses). The real-data calibrations are timed side by side: after one untimed call each, ours
and OpenCV's alternate, and the medians are compared with the bar of issue 20 (ours at most TIME_RATIO_BAR times
OpenCV's).
"""

from __future__ import annotations

import dataclasses as dc
import json
import time
from pathlib import Path

import cv2
import numpy as np

from eyehand.vision.calibration import camera as cal
from eyehand.vision.calibration import hand_eye as he
from eyehand.vision.features.chessboard import as_points, chessboard_object_points, detect_in_files

DATA_DIR = Path(__file__).resolve().parents[2] / "tests" / "data"
RADIAL = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3  # OpenCV flags for our model (k1, k2, zero skew)
SIZE = (640, 480)
TIME_RATIO_BAR = 3.0  # issue 20: camera and stereo calibration at most 3 times OpenCV's time on the same corners


@dc.dataclass
class Row:
    """One line of the table: a metric for ours and OpenCV's, and the median wall time of each (ms)."""

    case: str
    metric: str
    ours: float
    opencv: float
    ours_ms: float = float("nan")
    opencv_ms: float = float("nan")
    timed_side_by_side: bool = False


def _timed(fn, repeats: int):
    """(result of fn(), median wall time in ms over ``repeats`` calls)."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return out, 1e3 * float(np.median(times))


def _timed_pair(ours, opencv, repeats: int):
    """(ours(), opencv(), median ms of ours, median ms of OpenCV's): one untimed call of each (caches, imports),
    then ``repeats`` rounds of one call each, alternating, so that both see the same load of the machine."""
    out_ours, out_cv = ours(), opencv()
    t_ours, t_cv = [], []
    for _ in range(max(1, repeats)):
        for fn, times in ((ours, t_ours), (opencv, t_cv)):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    return out_ours, out_cv, 1e3 * float(np.median(t_ours)), 1e3 * float(np.median(t_cv))


def _f32(arrays):
    return [np.asarray(a, np.float32) for a in arrays]


def _cv_camera(objs, imgs, size=SIZE):
    rms, K, d, _, _ = cv2.calibrateCamera(_f32(objs), _f32(imgs), size, None, None, flags=RADIAL)
    return rms, K, d.ravel()


def _cv_hand_eye(X_AE, X_CK, setup, method=cv2.CALIB_HAND_EYE_TSAI):
    G = X_AE if setup == "eye-in-hand" else np.array([cal.invert_pose(X) for X in X_AE])
    R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G], [c[:3, :3] for c in X_CK],
                                [c[:3, 3] for c in X_CK], method=method)
    return cal.pose_matrix(R, t.ravel())


def _pose_error(X, Y):
    return 1e3 * float(np.linalg.norm(X[:3, 3] - Y[:3, 3])), cal.rotation_angle_deg(X[:3, :3].T @ Y[:3, :3])


def _zhang_rows(data: Path, repeats: int) -> list[Row]:
    z = data / "zhang_msr"
    model = np.loadtxt(z / "Model.txt").reshape(-1, 2)
    objs = [np.column_stack((model, np.zeros(len(model))))] * 5
    imgs = [np.loadtxt(z / f"data{i}.txt").reshape(-1, 2) for i in range(1, 6)]
    alpha, gamma, beta, u0, v0 = np.loadtxt(z / "calibration-result-zhang-withdistortion.txt", max_rows=1)
    ours, (rms, K, d), t_ours, t_cv = _timed_pair(lambda: cal.calibrate_camera(objs, imgs, SIZE),
                                                  lambda: _cv_camera(objs, imgs), repeats)
    skew = cal.calibrate_camera(objs, imgs, SIZE, fix_skew=False)
    published = np.array([[alpha, gamma, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])
    case = "Zhang, his data (5 views)"
    return [
        Row(case, "RMS reprojection (px)", ours.rms_px, rms, t_ours, t_cv, True),
        Row(case, "|fx - Zhang's 832.50| (px)", abs(ours.fx - alpha), abs(K[0, 0] - alpha)),
        Row(case, "|k1 - Zhang's -0.228601|", abs(ours.dist[0] + 0.228601), abs(d[0] + 0.228601)),
        Row(case + ", skew free", "max |K - Zhang's K| (px)", float(np.abs(skew.K - published).max()), float("nan")),
    ]


def _opencv_corners(s: Path, side: str) -> list[np.ndarray]:
    """OpenCV's own corners of the sample's ``side`` images (corners_opencv.json, in file order)."""
    ref = json.loads((s / "corners_opencv.json").read_text())["corners"]
    return [as_points(ref[name]["after_cornerSubPix"]) for name in sorted(ref) if name.startswith(side)]


def _stereo_rows(data: Path, repeats: int) -> list[Row]:
    s = data / "opencv_stereo"
    (_, left, size), t_det = _timed(lambda: detect_in_files(str(s / "left*.jpg")), 1)
    _, right, _ = detect_in_files(str(s / "right*.jpg"))
    objs = [chessboard_object_points((9, 6), 1.0)] * len(left)
    rows, mono = [], {}
    corners = {"left": left, "right": right, "left, OpenCV's corners": _opencv_corners(s, "left"),
               "right, OpenCV's corners": _opencv_corners(s, "right")}
    for name, imgs in corners.items():
        ours, (rms, K, d), t_ours, t_cv = _timed_pair(lambda imgs=imgs: cal.calibrate_camera(objs, imgs, size),
                                                      lambda imgs=imgs: _cv_camera(objs, imgs, size), repeats)
        mono[name] = (ours, K, d)
        rows.append(Row(f"OpenCV sample, {name} (13 views)", "RMS reprojection (px)", ours.rms_px, rms, t_ours, t_cv,
                        True))
    (L, K1, D1), (R, K2, D2) = mono["left"], mono["right"]
    for fix in (True, False):
        flags = cv2.CALIB_FIX_INTRINSIC if fix else cv2.CALIB_USE_INTRINSIC_GUESS | RADIAL
        ours, out, t_ours, t_cv = _timed_pair(
            lambda fix=fix: cal.stereo_calibrate(objs, left, right, size, left=L, right=R, fix_intrinsics=fix),
            lambda flags=flags: cv2.stereoCalibrate(_f32(objs), _f32(left), _f32(right), K1.copy(), D1.copy(),
                                                    K2.copy(), D2.copy(), size, flags=flags), repeats)
        case = "OpenCV sample, stereo " + ("fixed intrinsics" if fix else "all refined")
        rows.append(Row(case, "RMS reprojection (px)", ours.rms_px, out[0], t_ours, t_cv, True))
        rows.append(Row(case, "baseline (squares)", ours.baseline, float(np.linalg.norm(out[6]))))
    rows.append(Row("OpenCV sample, 26 images", "corner detection (ms, shared)", t_det, t_det))
    return rows


def _synthetic_camera_rows(rng, repeats: int) -> list[Row]:
    K_true = np.array([[800.0, 0.0, 330.0], [0.0, 790.0, 235.0], [0.0, 0.0, 1.0]])
    dist_true = (-0.25, 0.12)
    board = chessboard_object_points((9, 6), 0.03, centred=True)
    rows = []
    for noise in (0.1, 0.5, 1.0, 2.0):
        e_ours, e_cv, t_o, t_c = [], [], [], []
        for _ in range(12):
            uvs = []
            for _ in range(6):
                axis = rng.normal(size=2)
                axis /= np.linalg.norm(axis)
                rvec = np.r_[np.radians(rng.uniform(20, 40)) * axis, rng.uniform(-0.4, 0.4)]
                tvec = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), rng.uniform(0.45, 0.65)])
                uvs.append(cal.project_board_points(K_true, dist_true, rvec, tvec, board)
                           + rng.normal(scale=noise, size=(len(board), 2)))
            objs = [board] * 6
            ours, t1 = _timed(lambda objs=objs, uvs=uvs: cal.calibrate_camera(objs, uvs, SIZE), 1)
            (_, K, _), t2 = _timed(lambda objs=objs, uvs=uvs: _cv_camera(objs, uvs), 1)
            e_ours.append(abs(ours.fx - 800.0) / 8.0)
            e_cv.append(abs(K[0, 0] - 800.0) / 8.0)
            t_o.append(t1)
            t_c.append(t2)
        rows.append(Row(f"synthetic 6 views, {noise:g} px noise", "mean |fx error| (%)", float(np.mean(e_ours)),
                        float(np.mean(e_cv)), float(np.median(t_o)), float(np.median(t_c))))
    return rows


def _touched_points_rows(rng, repeats: int) -> list[Row]:
    """Seed eq 21 with SO(3) projection, and Kabsch, against OpenCV's nearest tool: cv2.estimateAffine3D, a
    RANSAC affine fit (it returns the best minimal-sample model, without a least-squares refit), projected onto
    SO(3) with its translation re-fitted."""
    X_AL = cal.pose_matrix([2.5, 0.3, -0.4], [0.6, -0.1, 0.9])
    noise = 1e-3
    lin, kab, aff, t_lin, t_kab, t_aff = [], [], [], [], [], []
    for _ in range(100):
        p_A = np.column_stack((rng.uniform(0.3, 0.7, 6), rng.uniform(-0.2, 0.2, 6), rng.uniform(0.0, 0.15, 6)))
        p_L = (p_A - X_AL[:3, 3]) @ X_AL[:3, :3] + rng.normal(scale=noise, size=(6, 3))
        p_A = p_A + rng.normal(scale=noise, size=(6, 3))
        a, t1 = _timed(lambda p_L=p_L, p_A=p_A: he.fit_rigid_linear(p_L, p_A), 1)
        b, t2 = _timed(lambda p_L=p_L, p_A=p_A: he.fit_rigid_kabsch(p_L, p_A), 1)
        (_, M, _), t3 = _timed(lambda p_L=p_L, p_A=p_A: cv2.estimateAffine3D(p_L, p_A), 1)
        R = cal.project_to_so3(M[:, :3])
        c = cal.pose_matrix(R, p_A.mean(axis=0) - R @ p_L.mean(axis=0))
        lin.append(_pose_error(a.X_AB, X_AL))
        kab.append(_pose_error(b.X_AB, X_AL))
        aff.append(_pose_error(c, X_AL))
        t_lin.append(t1)
        t_kab.append(t2)
        t_aff.append(t3)
    lin, kab, aff = np.mean(lin, axis=0), np.mean(kab, axis=0), np.mean(aff, axis=0)
    case = "touched points, 6 pts, 1 mm"
    ml, mk, ma = (float(np.median(t)) for t in (t_lin, t_kab, t_aff))
    return [
        Row(case + ", eq 21 + SO(3)", "X_AL error (mm)", lin[0], aff[0], ml, ma),
        Row(case + ", eq 21 + SO(3)", "X_AL error (deg)", lin[1], aff[1]),
        Row(case + ", Kabsch", "X_AL error (mm)", kab[0], aff[0], mk, ma),
        Row(case + ", Kabsch", "X_AL error (deg)", kab[1], aff[1]),
    ]


def _hand_eye_rows(data: Path, rng, repeats: int) -> list[Row]:
    path = data / "camodocal_handeye" / "TransformPairsOutput.yml"
    X_AE, X_CK = he.load_poses(path, role="robot"), he.load_poses(path, role="target")
    ours, t_ours = _timed(lambda: he.calibrate_hand_eye_tsai(X_AE, X_CK, setup="eye-to-hand"), repeats)
    X_cv, t_cv = _timed(lambda: _cv_hand_eye(X_AE, X_CK, "eye-to-hand"), repeats)
    _, trans, rot = he.chain_closure(X_AE, X_CK, X_cv, setup="eye-to-hand")
    case = "camodocal 42 real pairs, Tsai-Lenz"
    rows = [Row(case, "chain closure (mm RMS)", 1e3 * ours.spread_translation, 1e3 * trans, t_ours, t_cv),
            Row(case, "chain closure (deg RMS)", ours.spread_rotation_deg, rot)]
    X_EC = cal.pose_matrix([0.3, -0.2, 0.4], [0.05, 0.02, 0.1])
    X_AK = cal.pose_matrix([3.0, 0.1, 0.2], [0.6, 0.1, 0.0])
    X_AC = cal.pose_matrix([2.8, 0.2, 0.1], [1.2, 0.1, 0.6])
    X_EK = cal.pose_matrix([0.1, 0.2, 0.3], [0.0, 0.05, 0.08])
    for setup, truth in (("eye-in-hand", X_EC), ("eye-to-hand", X_AC)):
        e_ours, e_cv, t_o, t_c = [], [], [], []
        for _ in range(20):
            poses = []
            for _ in range(10):
                r = rng.normal(size=3)
                r *= np.radians(rng.uniform(10, 35)) / np.linalg.norm(r)
                poses.append(cal.pose_matrix([np.pi, 0, 0], [0.5, 0, 0.5]) @ cal.pose_matrix(r, rng.normal(scale=0.05,
                                                                                                       size=3)))
            A = np.array(poses)
            if setup == "eye-in-hand":
                C = [cal.invert_pose(X_EC) @ cal.invert_pose(X) @ X_AK for X in A]
            else:
                C = [cal.invert_pose(X_AC) @ X @ X_EK for X in A]
            C = np.array([X @ cal.pose_matrix(rng.normal(scale=4e-3, size=3), rng.normal(scale=2e-3, size=3))
                          for X in C])
            res, t1 = _timed(lambda A=A, C=C, setup=setup: he.calibrate_hand_eye_tsai(A, C, setup=setup), 1)
            Xc, t2 = _timed(lambda A=A, C=C, setup=setup: _cv_hand_eye(A, C, setup), 1)
            e_ours.append(_pose_error(res.X, truth))
            e_cv.append(_pose_error(Xc, truth))
            t_o.append(t1)
            t_c.append(t2)
        e_ours, e_cv = np.mean(e_ours, axis=0), np.mean(e_cv, axis=0)
        case = f"synthetic {setup}, 10 stations, 2 mm / 4 mrad"
        rows += [Row(case, "X error (mm)", e_ours[0], e_cv[0], float(np.median(t_o)), float(np.median(t_c))),
                 Row(case, "X error (deg)", e_ours[1], e_cv[1])]
    return rows


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3f}" if np.isfinite(a) and np.isfinite(b) and b != 0 else "-"


def bench_calibration(*, data_dir: str | Path | None = None, repeats: int = 5, seed: int = 0) -> list[Row]:
    """Prints a table of ours against OpenCV's for each calibration method, and returns its rows.

    Columns: the case, the metric, our value, OpenCV's, their ratio (ours / OpenCV: below 1 is better for
    errors; near 1 means the same optimum), and the median wall time of each side (ms) with its ratio. Then the
    time ratio of each real-data camera and stereo calibration, timed side by side, against TIME_RATIO_BAR.

    Args:
        data_dir: folder holding zhang_msr/, opencv_stereo/ and camodocal_handeye/ (default: the project's
            tests/data).
        repeats: calls timed per real-data case (the median is printed).
        seed: seed of the synthetic cases.

    Returns:
        The table rows.
    """
    data = Path(data_dir) if data_dir is not None else DATA_DIR
    for sub in ("zhang_msr", "opencv_stereo", "camodocal_handeye"):
        if not (data / sub).is_dir():
            raise FileNotFoundError(f"bench calibration needs {data / sub} (the project's tests/data)")
    rng = np.random.default_rng(seed)
    rows = (_zhang_rows(data, repeats) + _stereo_rows(data, repeats) + _synthetic_camera_rows(rng, repeats)
            + _touched_points_rows(rng, repeats) + _hand_eye_rows(data, rng, repeats))
    header = ("case", "metric", "ours", "OpenCV", "ratio", "ours ms", "OpenCV ms", "t ratio")
    table = [header] + [(r.case, r.metric, _fmt(r.ours), _fmt(r.opencv), _ratio(r.ours, r.opencv),
                         _fmt(r.ours_ms), _fmt(r.opencv_ms), _ratio(r.ours_ms, r.opencv_ms)) for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(header))]
    print(f"calibration: ours vs OpenCV {cv2.__version__} (ratio = ours / OpenCV)")
    for i, line in enumerate(table):
        print("  " + "  ".join(c.ljust(w) if j < 2 else c.rjust(w) for j, (c, w) in enumerate(zip(line, widths,
                                                                                                    strict=True))))
        if i == 0:
            print("  " + "  ".join("-" * w for w in widths))
    side = [r for r in rows if r.timed_side_by_side]
    width = max(len(r.case) for r in side)
    print(f"\ntime ours / OpenCV, side by side (medians of {repeats} alternating calls each; bar of issue 20: at most "
          f"{TIME_RATIO_BAR:g})")
    for r in side:
        ratio = r.ours_ms / r.opencv_ms
        print(f"  {r.case.ljust(width)}  {r.ours_ms:7.1f} ms / {r.opencv_ms:6.1f} ms = {ratio:5.2f}  "
              + ("within" if ratio <= TIME_RATIO_BAR else "OVER"))
    return rows
