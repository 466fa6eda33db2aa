"""Tests for eyehand.vision.camera_model (pure numpy; cv2 used as a reference)."""

import ast
import pathlib

import cv2
import numpy as np
import pytest

from eyehand.vision import camera_model
from eyehand.vision.camera_model import (
    apply_distortion,
    distort_normalized,
    distortion_remap,
    intrinsic_matrix,
    pixels_to_normalized,
    pixels_to_normalized_newton,
    project_points,
    transform_points,
    undistort_normalized,
)

WIDTH, HEIGHT = 640, 480
FX = FY = 600.0
# Pixel-centre convention: the image centre is ((W - 1) / 2, (H - 1) / 2).
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2
K = intrinsic_matrix(FX, FY, CX, CY)

# Corners of the (q1, q2) box from the brief plus a few interior pairs.
Q_PAIRS = [
    (-0.4, -0.1), (-0.4, 0.2), (0.2, -0.1), (0.2, 0.2),
    (-0.25, 0.1), (-0.1, 0.0), (0.0, 0.0), (0.1, 0.05),
]


def _random_pixels(rng, n):
    """Random pixel positions covering the whole 640x480 image area."""
    uv = np.column_stack((rng.uniform(-0.5, WIDTH - 0.5, n),
                          rng.uniform(-0.5, HEIGHT - 0.5, n)))
    corners = np.array([[-0.5, -0.5], [WIDTH - 0.5, -0.5],
                        [-0.5, HEIGHT - 0.5], [WIDTH - 0.5, HEIGHT - 0.5]])
    return np.vstack((uv, corners))


def _random_q(rng, n):
    return np.column_stack((rng.uniform(-0.4, 0.2, n), rng.uniform(-0.1, 0.2, n)))


def _cv_dist(q1, q2):
    return np.array([q1, q2, 0.0, 0.0, 0.0])


def _rd_limit(q1, q2):
    """Largest distorted radius reachable on the monotonic branch (or inf)."""
    s = camera_model._radial_limit_sq(q1, q2)
    if not np.isfinite(s):
        return np.inf
    r = np.sqrt(s)
    return r * (1 + q1 * s + q2 * s * s)


def test_intrinsic_matrix():
    np.testing.assert_array_equal(
        intrinsic_matrix(500, 400, 10.5, 20.25),
        [[500, 0, 10.5], [0, 400, 20.25], [0, 0, 1]])


def test_module_does_not_import_drake():
    tree = ast.parse(pathlib.Path(camera_model.__file__).read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append(node.module or "")
    assert not [n for n in names if "drake" in n.lower()], names
    assert set(n.split(".")[0] for n in names) <= {"__future__", "math", "numba", "numpy", "cv2"}


@pytest.mark.parametrize(
    "q1,q2",
    Q_PAIRS + [tuple(q) for q in _random_q(np.random.default_rng(1), 12)],
    ids=lambda q: f"{q:.3f}",
)
def test_distort_undistort_round_trip(q1, q2):
    rng = np.random.default_rng(7)
    xy = (_random_pixels(rng, 2000) - [CX, CY]) / [FX, FY]
    # 1e-10 normalised (= 6e-8 px at f = 600): Newton stops at 1e-12 in r and
    # f'(r) >= ~0.3 over this field of view, so the inverse is accurate to
    # ~1e-12; observed errors are ~1e-16. 1e-10 leaves two orders of margin.
    tol = 1e-10

    # Undistorted points over the field of view -> distort -> undistort.
    xy_d = distort_normalized(xy, q1, q2)
    np.testing.assert_allclose(undistort_normalized(xy_d, q1, q2), xy,
                               rtol=0, atol=tol)

    # Distorted image points -> undistort -> distort. With the strongest
    # barrel pairs (e.g. q1=-0.4, q2=-0.1) the image corners are beyond the
    # fold-back radius; keep only points on the invertible branch, staying
    # 1% inside the limit where the map is still well conditioned.
    inside = np.hypot(*xy.T) < 0.99 * _rd_limit(q1, q2)
    xy_u = undistort_normalized(xy[inside], q1, q2)
    np.testing.assert_allclose(distort_normalized(xy_u, q1, q2), xy[inside],
                               rtol=0, atol=tol)


def test_undistort_is_robust_near_the_fold_and_where_plain_newton_cycles():
    # Unsafeguarded Newton from r = r_d cycles for q1=0.5, q2=-0.2 at r ~ 1.05
    # (fold-back at r = sqrt(2)); also sweep radii up to 99.9% of the fold.
    for q1, q2 in [(0.5, -0.2), (-1.0, 0.3), (-0.6, 0.0), (-0.4, -0.1)]:
        r_max = np.sqrt(camera_model._radial_limit_sq(q1, q2))
        r = np.linspace(0.0, 0.999 * r_max, 2001)
        xy = np.column_stack((r * np.cos(0.7), r * np.sin(0.7)))
        back = undistort_normalized(distort_normalized(xy, q1, q2), q1, q2)
        # 1e-10: observed <= 1.1e-13; f'(r) falls to ~3e-3 at 99.9% of the
        # fold, amplifying round-off (~1e-16) by ~300x, still far below 1e-10.
        np.testing.assert_allclose(back, xy, rtol=0, atol=1e-10)


def test_project_points_matches_cv2():
    rng = np.random.default_rng(2)
    n = 500
    xy = (_random_pixels(rng, n) - [CX, CY]) / [FX, FY]
    z = rng.uniform(0.2, 5.0, len(xy))
    p_CP = np.column_stack((xy * z[:, None], z))
    for q1, q2 in Q_PAIRS:
        ours = project_points(p_CP, K, (q1, q2))
        ref, _ = cv2.projectPoints(p_CP, np.zeros(3), np.zeros(3), K,
                                   _cv_dist(q1, q2))
        assert ref.shape == (len(p_CP), 1, 2)  # cv2 returns (N, 1, 2)
        # 1e-9 px: both evaluate the same closed-form polynomial in float64;
        # round-off at |u| ~ 1e3 px is ~1e-13 px, so 1e-9 is generous.
        np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-9)


def test_transform_then_project_matches_cv2_with_pose():
    rng = np.random.default_rng(3)
    rvec = np.array([0.3, -0.2, 0.1])
    R_CW, _ = cv2.Rodrigues(rvec)
    p_CW = np.array([0.05, -0.02, 1.5])
    X_CW = np.eye(4)
    X_CW[:3, :3], X_CW[:3, 3] = R_CW, p_CW
    p_WP = rng.uniform(-0.3, 0.3, (100, 3))
    p_CP = transform_points(X_CW, p_WP)
    # Exact formula check: 1e-15 m-scale round-off, 1e-12 is generous.
    np.testing.assert_allclose(p_CP, p_WP @ R_CW.T + p_CW, rtol=0, atol=1e-12)
    ours = project_points(p_CP, K, (-0.25, 0.1))
    ref, _ = cv2.projectPoints(p_WP, rvec, p_CW, K, _cv_dist(-0.25, 0.1))
    # 1e-9 px: as in test_project_points_matches_cv2 (Rodrigues adds ~1e-16).
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-9)


def test_pixels_to_normalized_matches_cv2_undistort_points():
    rng = np.random.default_rng(4)
    uv = _random_pixels(rng, 1000)
    # OpenCV >= 4.x/5.1: by default exactly 5 fixed-point iterations are run
    # (errors up to ~5e-3 normalised at the corners with q1=-0.3), so ask for
    # iteration to convergence: COUNT+EPS, where EPS is a pixel reprojection
    # error threshold.
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    for q1, q2 in Q_PAIRS:
        pts = uv[np.hypot(*((uv - [CX, CY]) / FX).T) < 0.99 * _rd_limit(q1, q2)]
        ours = pixels_to_normalized(pts, K, (q1, q2))
        ref = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, _cv_dist(q1, q2),
                                  criteria=criteria)
        assert ref.shape == (len(pts), 1, 2)  # cv2 returns (N, 1, 2)
        # 1e-6 normalised (0.0006 px): the brief's bound for OpenCV's
        # fixed-point solver; with the criteria above it actually agrees to
        # ~1e-14, but fixed-point convergence is slow near the fold-back
        # radius, so we do not rely on more than this.
        np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=0, atol=1e-6)


def test_pixels_to_normalized_inverts_project_points():
    rng = np.random.default_rng(5)
    xy = (_random_pixels(rng, 300) - [CX, CY]) / [FX, FY]
    z = rng.uniform(0.5, 3.0, len(xy))
    p_CP = np.column_stack((xy * z[:, None], z))
    for q in Q_PAIRS:
        back = pixels_to_normalized(project_points(p_CP, K, q), K, q)
        # 1e-10 normalised: same reasoning as the round-trip test.
        np.testing.assert_allclose(back, xy, rtol=0, atol=1e-10)


def test_newton_undistortion_matches_the_safeguarded_solver_where_it_converges():
    # Plain Newton steps (the detectors' fast path) agree with the safeguarded solver wherever they report
    # convergence, which is everywhere in the image for the scenarios' mild lenses; strong barrel distortion near
    # the fold of the radial map is left to the safeguarded solver.
    uv = _random_pixels(np.random.default_rng(9), 300)
    for q in Q_PAIRS:
        x, y, converged = pixels_to_normalized_newton(uv[:, 0], uv[:, 1], FX, FY, CX, CY, *q)
        if converged:
            np.testing.assert_allclose(np.column_stack((x, y)), pixels_to_normalized(uv, K, q), rtol=0, atol=1e-12)
    assert pixels_to_normalized_newton(uv[:, 0], uv[:, 1], FX, FY, CX, CY, -0.1, 0.03)[2]
    x, y, converged = pixels_to_normalized_newton([], [], FX, FY, CX, CY, -0.1, 0.03)
    assert converged and x.shape == y.shape == (0,)
    with pytest.raises(ValueError, match="same length"):
        pixels_to_normalized_newton(uv[:, 0], uv[:5, 1], FX, FY, CX, CY, -0.1, 0.03)


def test_empty_input():
    assert project_points(np.zeros((0, 3)), K, (-0.2, 0.1)).shape == (0, 2)
    assert pixels_to_normalized(np.zeros((0, 2)), K, (-0.2, 0.1)).shape == (0, 2)


def test_distortion_remap_identity_without_distortion():
    map_x, map_y, pad = distortion_remap(WIDTH, HEIGHT, K, (0.0, 0.0))
    assert pad == (0, 0, 0, 0)
    assert map_x.dtype == map_y.dtype == np.float32
    assert map_x.shape == map_y.shape == (HEIGHT, WIDTH)
    uu, vv = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    np.testing.assert_array_equal(map_x, uu)
    np.testing.assert_array_equal(map_y, vv)
    img = np.random.default_rng(6).integers(0, 256, (HEIGHT, WIDTH, 3),
                                             dtype=np.uint8)
    np.testing.assert_array_equal(apply_distortion(img, map_x, map_y), img)


def test_distortion_remap_pincushion_needs_no_pad():
    *_, pad = distortion_remap(WIDTH, HEIGHT, K, (0.2, 0.1))
    assert pad == (0, 0, 0, 0)


def test_distortion_remap_pad_is_minimal_and_maps_agree_with_projection():
    q = (-0.25, 0.1)
    map_x, map_y, pad = distortion_remap(WIDTH, HEIGHT, K, q)
    pl, pt, pr, pb = pad
    assert all(isinstance(p, int) and p > 0 for p in pad)
    w_ideal, h_ideal = WIDTH + pl + pr, HEIGHT + pt + pb
    # Minimal plus 2 px margin: the extreme samples are 2..3 px from the edge
    # pixel centres (float32 storage error ~1e-4 px is far below 1 px).
    assert 2.0 <= map_x.min() < 3.0 and 2.0 <= map_y.min() < 3.0
    assert 2.0 <= (w_ideal - 1) - map_x.max() < 3.0
    assert 2.0 <= (h_ideal - 1) - map_y.max() < 3.0
    # Re-projecting the ideal-image sample points with distortion must give
    # back the output pixel grid. 1e-3 px: maps are float32, whose spacing at
    # ~700 px is 6e-5 px; distortion's local gain is < 2, so errors < 2e-4 px.
    x = (map_x.astype(float) - (CX + pl)) / FX
    y = (map_y.astype(float) - (CY + pt)) / FY
    uv = project_points(np.column_stack((x.ravel(), y.ravel(), np.ones(x.size))),
                        K, q)
    uu, vv = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    np.testing.assert_allclose(uv, np.column_stack((uu.ravel(), vv.ravel())),
                               rtol=0, atol=1e-3)


def _centroid(img):
    img = img.astype(float)
    vv, uu = np.indices(img.shape)
    return np.array([(uu * img).sum(), (vv * img).sum()]) / img.sum()


def test_distorted_blob_lands_on_projected_ray():
    q = (-0.25, 0.1)
    map_x, map_y, (pl, pt, pr, pb) = distortion_remap(WIDTH, HEIGHT, K, q)
    w_ideal, h_ideal = WIDTH + pl + pr, HEIGHT + pt + pb
    vv, uu = np.indices((h_ideal, w_ideal), dtype=float)
    sigma = 2.0  # px; see the tolerance comment below
    # Rays through points near the corners, edges and centre of the output
    # (at arbitrary sub-pixel positions), scaled to various depths.
    target_uv = [[25.3, 22.7], [612.2, 455.6], [319.5, 239.5], [500.8, 120.1],
                 [150.4, 400.9]]
    xy = pixels_to_normalized(target_uv, K, q)
    rays = np.column_stack((xy, np.ones(len(xy)))) * [[0.5], [1.0], [2.0], [3.0], [0.7]]
    for ray in rays:
        # Ideal pinhole image of the ray in the padded canvas.
        u0 = FX * ray[0] / ray[2] + CX + pl
        v0 = FY * ray[1] / ray[2] + CY + pt
        blob = 255 * np.exp(-((uu - u0) ** 2 + (vv - v0) ** 2) / (2 * sigma**2))
        ideal = np.round(blob).astype(np.uint8)
        distorted = apply_distortion(ideal, map_x, map_y)
        assert distorted.shape == (HEIGHT, WIDTH) and distorted.dtype == np.uint8
        expected = project_points(ray[None], K, q)[0]
        assert 20 < expected[0] < WIDTH - 20 and 20 < expected[1] < HEIGHT - 20
        # 0.05 px (the brief's bound). The centroid is not exactly the
        # projected ray even with perfect maps: (a) bilinear resampling of a
        # locally scaled blob biases the centroid by ~0.06/0.04/0.025 px max
        # for sigma = 1/1.5/2 px (measured over 40 random positions, same with
        # a float64 numpy bilinear, so not cv2's fixed point); (b) the
        # distortion's curvature and varying area scale skew it by ~0.002
        # sigma^2 px; (c) uint8 rounding adds < 0.002 px. sigma = 2 px balances
        # (a) and (b): max 0.026 px over random positions, <= 0.017 px for
        # these five rays.
        np.testing.assert_allclose(_centroid(distorted), expected, rtol=0,
                                   atol=0.05)

        # Colour and RGBA images are remapped channel by channel identically.
        rgb = np.dstack((ideal, ideal // 2, 255 - ideal))
        out_rgb = apply_distortion(rgb, map_x, map_y)
        assert out_rgb.shape == (HEIGHT, WIDTH, 3)
        np.testing.assert_array_equal(out_rgb[..., 0], distorted)
        rgba = np.dstack((rgb, np.full_like(ideal, 255)))
        out_rgba = apply_distortion(rgba, map_x, map_y)
        assert out_rgba.shape == (HEIGHT, WIDTH, 4)
        np.testing.assert_array_equal(out_rgba[..., :3], out_rgb)
        assert (out_rgba[..., 3] == 255).all()


# ----------------------------------------------------------------- errors


def test_points_behind_camera_raise_with_indices():
    p = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.1, 0, 2.0], [0.2, 0.1, 0.0]])
    with pytest.raises(ValueError, match=r"p_CP has 2 point\(s\) with Z <= 0.*"
                                         r"indices \[1, 3\]"):
        project_points(p, K)
    with pytest.raises(ValueError, match=r"1 point\(s\).*at index 0"):
        project_points([[0.0, 0.0, -2.0]], K)


def test_nonpositive_focal_length_raises():
    with pytest.raises(ValueError, match="fx"):
        intrinsic_matrix(0.0, 600, CX, CY)
    with pytest.raises(ValueError, match="fy"):
        intrinsic_matrix(600, -1.0, CX, CY)
    bad_K = K.copy()
    bad_K[0, 0] = -600.0
    with pytest.raises(ValueError, match="fx"):
        project_points([[0, 0, 1.0]], bad_K)
    with pytest.raises(ValueError, match="fx"):
        distortion_remap(WIDTH, HEIGHT, bad_K, (0.0, 0.0))


def test_non_finite_input_raises():
    with pytest.raises(ValueError, match=r"p_CP.*non-finite.*index 1"):
        project_points([[0, 0, 1.0], [np.nan, 0, 1.0]], K)
    with pytest.raises(ValueError, match=r"\bxy\b.*non-finite"):
        distort_normalized([[np.inf, 0.0]], -0.1, 0.0)
    with pytest.raises(ValueError, match=r"uv.*non-finite"):
        pixels_to_normalized([[np.nan, 1.0]], K)
    with pytest.raises(ValueError, match="q1"):
        undistort_normalized([[0.1, 0.1]], np.nan, 0.0)
    with pytest.raises(ValueError, match="cx"):
        intrinsic_matrix(600, 600, np.nan, CY)
    bad_K = K.copy()
    bad_K[0, 2] = np.nan
    with pytest.raises(ValueError, match="K"):
        project_points([[0, 0, 1.0]], bad_K)
    with pytest.raises(ValueError, match="dist"):
        project_points([[0, 0, 1.0]], K, (np.nan, 0.0))
    X = np.eye(4)
    X[0, 3] = np.inf
    with pytest.raises(ValueError, match="X_AB"):
        transform_points(X, [[0, 0, 0.0]])


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"p_CP must have shape \(N, 3\)"):
        project_points([0, 0, 1.0], K)
    with pytest.raises(ValueError, match=r"xy_d must have shape \(N, 2\)"):
        undistort_normalized(np.zeros((4, 3)), 0.1, 0.0)
    with pytest.raises(ValueError, match=r"K must have shape \(3, 3\)"):
        project_points([[0, 0, 1.0]], np.eye(4))
    with pytest.raises(ValueError, match=r"dist must be the pair"):
        project_points([[0, 0, 1.0]], K, [0.1, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"X_AB must have shape"):
        transform_points(np.eye(3), [[0, 0, 0.0]])
    with pytest.raises(ValueError, match=r"X_AB's 3x3 block"):
        transform_points(np.diag([2.0, 1, 1, 1]), [[0, 0, 0.0]])
    with pytest.raises(ValueError, match="width"):
        distortion_remap(640.0, HEIGHT, K, (0.0, 0.0))
    with pytest.raises(ValueError, match="ideal_image"):
        apply_distortion(np.zeros((10, 10, 2), np.uint8),
                         np.zeros((5, 5), np.float32), np.zeros((5, 5), np.float32))


def test_non_invertible_distortion_raises():
    q1, q2 = -0.4, -0.1  # folds back at r = 0.809, r_d = 0.5626
    with pytest.raises(ValueError, match=r"xy_d.*not invertible.*at index 1"):
        undistort_normalized([[0.1, 0.0], [0.6, 0.0]], q1, q2)
    with pytest.raises(ValueError, match=r"\bxy\b.*not invertible.*at index 0"):
        distort_normalized([[0.9, 0.0]], q1, q2)
    with pytest.raises(ValueError, match=r"p_CP.*not invertible"):
        project_points([[0.9, 0.0, 1.0]], K, (q1, q2))
    with pytest.raises(ValueError, match=r"uv.*not invertible"):
        pixels_to_normalized([[0.0, 0.0]], K, (q1, q2))
    # The corners of a 640x480, f=600 image are at r_d = 0.666 > 0.5626.
    with pytest.raises(ValueError, match=r"640x480.*not invertible"):
        distortion_remap(WIDTH, HEIGHT, K, (q1, q2))
    # q2 > 0 with a local maximum of r_d(r): beyond it there is no preimage
    # on the monotonic branch even though r_d grows again later.
    with pytest.raises(ValueError, match="not invertible"):
        undistort_normalized([[0.5, 0.0]], -1.0, 0.3)


def test_non_convergence_raises():
    with pytest.raises(ValueError, match=r"did not converge.*max_iter=1"):
        undistort_normalized([[0.5, 0.3]], -0.3, 0.05, max_iter=1)


def test_apply_distortion_rejects_unpadded_ideal_image():
    map_x, map_y, pad = distortion_remap(WIDTH, HEIGHT, K, (-0.25, 0.1))
    with pytest.raises(ValueError, match="padding"):
        apply_distortion(np.zeros((HEIGHT, WIDTH), np.uint8), map_x, map_y)
