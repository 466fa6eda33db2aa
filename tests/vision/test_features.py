"""Features on synthetic images drawn like the renderer draws them: corners, order, visibility, dots.

The images are drawn here without Drake: each face of the part (top, and the side faces the camera sees, as
darker shades of the top colour like the renderer's headlight makes them) is filled at 4x resolution, area
averaged down (anti-aliasing) and resampled through the lens distortion exactly as StereoCamera does. Ground
truth is the projection of the model, so the tests measure the detector alone. Rendered scenes are tested in
tests/diagrams/test_perception.py.
"""

import math

import cv2
import numpy as np
import pytest

from eyehand.vision import parts
from eyehand.vision.camera_model import (
    apply_distortion,
    distortion_remap,
    intrinsic_matrix,
    project_points,
    transform_points,
)
from eyehand.vision.features import detect as features
from eyehand.vision.features.detect import PHONE, SHELL, dot_target_points, find_dots, find_features, find_part_corners
from eyehand.vision.pose.stereo import rotation_from_fixed_angles_xyz

W, H = 640, 480
K = intrinsic_matrix(600.0, 600.0, 319.5, 239.5)
DIST = (-0.1, 0.03)
TABLE = (206, 206, 201)
SS = 4  # supersampling of the synthetic renderer
COLOURS = {"shell": (38, 101, 214), "phone": (30, 30, 35)}
FEATURE_COLOURS = {"shell": (5, 5, 5), "phone": (200, 25, 25)}


def _pose(xyz, rpy_deg):
    X = np.eye(4)
    X[:3, :3] = rotation_from_fixed_angles_xyz(*np.radians(rpy_deg))
    X[:3, 3] = xyz
    return X


def looking_at(eye, target=(0.0, 0.0, 0.0), roll_deg=0.0):
    """X_CW of a camera at ``eye`` (W) aimed at ``target``, its x axis near +x_W, turned by ``roll_deg`` about
    the optical axis."""
    z = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z)) @ rotation_from_fixed_angles_xyz(0, 0, np.radians(roll_deg))
    X_WC = np.eye(4)
    X_WC[:3, :3], X_WC[:3, 3] = R, eye
    return np.linalg.inv(X_WC)


def looking_down(x, y, z):
    """X_CW of a camera at (x, y, z) in W looking straight down (optical z = -z_W, x_C = x_W)."""
    return np.linalg.inv(_pose((x, y, z), (180.0, 0.0, 0.0)))


class Canvas:
    """An ideal (padded) image drawn at SS x resolution, then anti-aliased and distorted like StereoCamera."""

    def __init__(self, K=K, dist=DIST, w=W, h=H):
        self.K, self.dist, self.w, self.h = K, dist, w, h
        self.map_x, self.map_y, pad = distortion_remap(w, h, K, dist)
        self.pad = pad
        self.wi, self.hi = w + pad[0] + pad[2], h + pad[1] + pad[3]
        self.img = np.zeros((self.hi * SS, self.wi * SS, 3), np.uint8)
        self.img[:] = TABLE

    def _px(self, p_CQ):
        # Ideal (undistorted, padded) pixel coordinates at SS x, pixel centres at (i + 0.5) SS - 0.5.
        uv = project_points(p_CQ, self.K, (0.0, 0.0)) + [self.pad[0], self.pad[1]]
        return (uv + 0.5) * SS - 0.5

    def polygon(self, p_CQ, colour):
        """Fills the pixels whose centres lie inside the (convex) projected polygon: point sampling, like the
        renderer, at SS x; area averaging then gives coverage. (cv2.fillPoly also fills pixels the outline
        only touches, which would bias every edge by up to a sub-pixel.)"""
        pts = self._px(p_CQ)
        x0, y0 = np.maximum(np.floor(pts.min(axis=0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + 1, [self.img.shape[1], self.img.shape[0]])
        if x1 <= x0 or y1 <= y0:
            return
        xs, ys = np.meshgrid(np.arange(x0, x1, dtype=float), np.arange(y0, y1, dtype=float))
        a, b = pts, np.roll(pts, -1, axis=0)
        sign = np.sign(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
        inside = np.ones(xs.shape, bool)
        for (ax, ay), (bx, by) in zip(a, b, strict=True):
            inside &= sign * ((bx - ax) * (ys - ay) - (by - ay) * (xs - ax)) > 0
        self.img[y0:y1, x0:x1][inside] = np.asarray(colour, float).round().astype(np.uint8)

    def image(self, noise_std=0.0, seed=0):
        ideal = cv2.resize(self.img, (self.wi, self.hi), interpolation=cv2.INTER_AREA)
        out = apply_distortion(ideal, self.map_x, self.map_y)
        if noise_std > 0:
            rng = np.random.default_rng(seed)
            out = np.clip(np.rint(out + rng.normal(0.0, noise_std, out.shape)), 0, 255).astype(np.uint8)
        return out


def draw_box_part(canvas, X_CS, name):
    """The part's visible side faces (headlight-shaded: cosine to the optical axis), then its top face and its
    asymmetric feature."""
    size = SHELL.size if name == "shell" else PHONE.size
    top = parts.outline_corners(size)
    bottom = top - [0.0, 0.0, size[2]]
    colour = np.array(COLOURS[name], float)
    R = X_CS[:3, :3]
    p_SC = -R.T @ X_CS[:3, 3]
    normals = [(0, 1), (-1, 0), (0, -1), (1, 0)]
    half = np.array(size[:2]) / 2
    for k, n in enumerate(normals):
        if np.dot(n, p_SC[:2] - np.multiply(n, half)) > 0:
            face = np.array([top[k], top[(k + 1) % 4], bottom[(k + 1) % 4], bottom[k]])
            shade = abs(R[2, :2] @ n)
            canvas.polygon(transform_points(X_CS, face), tuple(float(c) for c in colour * shade))
    canvas.polygon(transform_points(X_CS, top), tuple(float(c) for c in colour * abs(R[2, 2])))
    fx, fy = parts.SHELL_WINDOW_CENTER if name == "shell" else parts.PHONE_MARKER_CENTER
    sx, sy = parts.SHELL_WINDOW_SIZE if name == "shell" else parts.PHONE_MARKER_SIZE
    marker = np.array([[fx + sx / 2, fy + sy / 2, 1e-4], [fx - sx / 2, fy + sy / 2, 1e-4],
                       [fx - sx / 2, fy - sy / 2, 1e-4], [fx + sx / 2, fy - sy / 2, 1e-4]])
    canvas.polygon(transform_points(X_CS, marker), FEATURE_COLOURS[name])
    return project_points(transform_points(X_CS, top), canvas.K, canvas.dist)


def draw_dots(canvas, X_CO, skip=()):
    plate = np.array([[0.06, 0.06, 0], [-0.06, 0.06, 0], [-0.06, -0.06, 0], [0.06, -0.06, 0]])
    canvas.polygon(transform_points(X_CO, plate), (242, 242, 242))
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    for i, c in enumerate(parts.dot_centers()):
        if i in skip:
            continue
        r = (parts.DOT_BIG_DIAMETER if i == 8 else parts.DOT_DIAMETER) / 2
        ring = np.column_stack((c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(len(a), features.DOT_TOP_Z)))
        canvas.polygon(transform_points(X_CO, ring), (5, 5, 5))
    return project_points(transform_points(X_CO, dot_target_points()), canvas.K, canvas.dist)


def scene(shell_xy_yaw=(0.0, 0.09, 10.0), phone_xy_yaw=(0.0, -0.09, -7.0), eye=(0.0, 0.0, 0.50), roll_deg=0.0,
          noise_std=0.0):
    """Shell and phone lying on the table (z = 0 is the table, W), seen by a camera at ``eye`` aimed at the
    origin."""
    X_CW = looking_at(eye, roll_deg=roll_deg) if eye[:2] != (0.0, 0.0) else looking_down(*eye)
    canvas = Canvas()
    truth = {}
    for name, (x, y, yaw), thick in (("shell", shell_xy_yaw, SHELL.size[2]), ("phone", phone_xy_yaw, PHONE.size[2])):
        truth[name] = draw_box_part(canvas, X_CW @ _pose((x, y, thick), (0, 0, yaw)), name)
    return canvas.image(noise_std), truth


def _corner_errors(found, expected):
    return np.linalg.norm(found.uv_px - expected, axis=1)


# Tolerance of a corner on these anti-aliased images: 0.2 px. Drawn at 4x, an edge along the pixel grid is
# known only to a quarter pixel (+-0.125 px), so a corner of two such edges to 0.18 px (measured 0.18 at yaw 0);
# oblique edges average the quarter-pixel steps out and give 0.01-0.09 px, checked against 0.1 px.
CORNER_TOL_PX = 0.2
OBLIQUE_TOL_PX = 0.1


def _total_least_squares_line(xy: np.ndarray) -> np.ndarray:
    """The reference: the total least squares line n . x = c through ``xy`` by SVD, as (nx, ny, c), |n| = 1."""
    mean = xy.mean(axis=0)
    n = np.linalg.svd(xy - mean, full_matrices=False)[2][-1]
    return np.array([n[0], n[1], n @ mean])


@pytest.mark.parametrize("yaw", [0.0, 37.0, 90.0, 152.0, 180.0, 241.0, 270.0, 333.0])
def test_corners_are_found_and_ordered_whatever_the_in_plane_rotation(yaw):
    image, truth = scene(shell_xy_yaw=(0.01, 0.09, yaw), phone_xy_yaw=(-0.01, -0.09, yaw + 11.0))
    found = find_features(image, K, DIST)
    tol = CORNER_TOL_PX if yaw % 90 == 0 else OBLIQUE_TOL_PX
    for name in ("shell", "phone"):
        assert found[name].visible.all(), name
        assert _corner_errors(found[name], truth[name]).max() < tol, (name, found[name].uv_px, truth[name])


@pytest.mark.parametrize(("eye", "roll_deg"), [((0.15, 0.20, 0.42), 8.0), ((-0.20, -0.10, 0.45), -25.0)])
def test_side_faces_do_not_move_the_top_face_corners(eye, roll_deg):
    # Oblique views (25-30 deg) show side bands of 1-5 px outside some edges (the phone is 7 mm thick); the
    # corners are those of the top face all the same.
    image, truth = scene(eye=eye, roll_deg=roll_deg)
    found = find_features(image, K, DIST)
    for name in ("shell", "phone"):
        assert found[name].visible.all(), name
        assert _corner_errors(found[name], truth[name]).max() < CORNER_TOL_PX, name


def test_noise_of_two_grey_levels():
    # Tolerance 0.25 px: with 2 grey levels of noise an edge point moves by about 0.02 px, averaged over 40-160
    # profiles per side; the bound leaves room for the synthetic image's own 0.18 px (an axis-aligned edge).
    image, truth = scene(noise_std=2.0)
    found = find_features(image, K, DIST)
    for name in ("shell", "phone"):
        assert found[name].visible.all(), name
        assert _corner_errors(found[name], truth[name]).max() < 0.25, name


def test_part_cut_by_the_image_border_is_not_visible():
    # The shell half out of the top of the image: all four flags false and coordinates zero; the phone stays.
    image, truth = scene(shell_xy_yaw=(0.0, 0.19, 3.0))
    assert (truth["shell"][:, 1] < 0).any() and (truth["shell"][:, 1] > 0).any()
    found = find_features(image, K, DIST)
    assert not found["shell"].visible.any()
    np.testing.assert_array_equal(found["shell"].uv_px, 0.0)
    assert found["phone"].visible.all()


def test_occluded_corner_is_flagged_alone():
    # A grey disc (an occluder, like the arm's grey links) over one corner of the shell: that corner is not
    # visible, the three others are, at their true positions (the sides are fitted on their visible parts).
    image, truth = scene()
    u, v = truth["shell"][1]
    cv2.circle(image, (int(round(u)), int(round(v))), 9, (120, 120, 125), -1, lineType=cv2.LINE_AA)
    found = find_part_corners(image, SHELL, K, DIST)
    np.testing.assert_array_equal(found.visible, [True, False, True, True])
    assert found.uv_px[1].tolist() == [0.0, 0.0]
    assert _corner_errors(found, truth["shell"])[[0, 2, 3]].max() < CORNER_TOL_PX


def test_part_cut_by_an_occluder_is_not_visible_rather_than_wrong():
    # A grey band across the phone's -x end hides two corners and shortens the visible quadrilateral: it is not
    # the image of a 150 x 70 mm rectangle, so nothing is reported (instead of wrong corners).
    image, truth = scene()
    c = truth["phone"]
    x = int(round(0.75 * c[1, 0] + 0.25 * c[0, 0]))
    image[:, : x] = np.where((np.arange(image.shape[0]) > c[:, 1].min() - 30)[:, None, None] & (
        np.arange(image.shape[0]) < c[:, 1].max() + 30)[:, None, None], (150, 150, 150), image[:, : x])
    found = find_part_corners(image, PHONE, K, DIST)
    assert not found.visible.any()


def test_missing_asymmetric_feature_means_not_visible():
    # Without its window the shell's order is ambiguous (two-fold): not visible.
    X_CW = looking_down(0.0, 0.0, 0.4)
    canvas = Canvas()
    X_CS = X_CW @ _pose((0.0, 0.0, SHELL.size[2]), (0, 0, 5))
    canvas.polygon(transform_points(X_CS, SHELL.corners), COLOURS["shell"])
    assert not find_part_corners(canvas.image(), SHELL, K, DIST).visible.any()


def test_absent_parts_and_blank_images():
    blank = np.full((H, W, 3), TABLE, np.uint8)
    found = find_features(blank, K, DIST, targets=("shell", "phone", "dots"))
    for name, n in (("shell", 4), ("phone", 4), ("dots", 8)):
        assert found[name].uv_px.shape == (n, 2) and not found[name].visible.any()
    black = np.zeros((H, W, 4), np.uint8)
    assert not find_features(black, K, DIST)["phone"].visible.any()


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="targets"):
        find_features(np.zeros((H, W, 3), np.uint8), K, DIST, targets=("shell", "board"))
    with pytest.raises(ValueError, match="image"):
        find_features(np.zeros((H, W), np.uint8), K, DIST)
    with pytest.raises(ValueError, match="model"):
        find_part_corners(np.zeros((H, W, 3), np.uint8), "plate", K, DIST)
    with pytest.raises(ValueError, match="dist"):
        find_features(np.zeros((H, W, 3), np.uint8), K, (0.1, 0.0, 0.0))


def _target_scene(X_CO, skip=(), noise_std=0.0):
    canvas = Canvas()
    truth = draw_dots(canvas, X_CO, skip)
    return canvas.image(noise_std), truth


@pytest.mark.parametrize("yaw", [0.0, 90.0, 200.0, 301.0])
def test_dots_are_found_ordered_by_the_big_dot(yaw):
    # Tolerance 0.1 px: a dot's weighted centroid moves with the perspective of its disc by about
    # (r / Z)^2 f sin(tilt) ~ 0.01 px here, and the anti-aliased drawing adds about as much.
    X_CO = np.linalg.inv(_pose((0.02, -0.01, 0.40), (180 + 12, -9, 0))) @ _pose((0, 0, 0), (0, 0, yaw))
    image, truth = _target_scene(X_CO)
    found = find_dots(image, K, DIST)
    assert found.visible.all()
    assert np.linalg.norm(found.uv_px - truth, axis=1).max() < 0.1


def test_dots_with_noise_and_a_hidden_dot():
    X_CO = np.linalg.inv(_pose((0.0, 0.0, 0.35), (180, 0, 0))) @ _pose((0, 0, 0), (0, 0, 20))
    image, truth = _target_scene(X_CO, skip=(2,), noise_std=2.0)
    found = find_dots(image, K, DIST)
    # Dot 2 (index 2 of the used dots) is missing: not visible, coordinates zero; the rest are found.
    np.testing.assert_array_equal(found.visible, [i != 2 for i in range(8)])
    np.testing.assert_array_equal(found.uv_px[2], 0.0)
    assert np.linalg.norm(found.uv_px[found.visible] - truth[found.visible], axis=1).max() < 0.15


def test_dots_need_the_big_dot():
    X_CO = np.linalg.inv(_pose((0.0, 0.0, 0.35), (180, 0, 0)))
    image, _ = _target_scene(X_CO, skip=(8,))
    assert not find_dots(image, K, DIST).visible.any()


def test_used_dots_and_their_model_points():
    # Eight of the nine dots, all but the big one at (+pitch, +pitch); their centroids are the dots' top faces.
    assert features.USED_DOTS == tuple(range(8))
    p = dot_target_points()
    assert p.shape == (8, 3)
    np.testing.assert_allclose(p[:, :2], parts.dot_centers()[:8, :2])
    assert np.all(p[:, 2] == features.DOT_TOP_Z)
    assert not np.any(np.all(np.isclose(p[:, :2], [parts.DOT_PITCH, parts.DOT_PITCH]), axis=1))


def test_feature_candidates_rotate_the_rectangle_onto_itself():
    # P_1 moves each corner of the rectangle one place on; the feature candidates are P_r of the feature.
    hx, hy = SHELL.size[0] / 2, SHELL.size[1] / 2
    corners = SHELL.corners[:, :2]
    P1 = np.array([[0, -hx / hy], [hy / hx, 0]])
    np.testing.assert_allclose(corners @ P1.T, np.roll(corners, -1, axis=0))
    candidates = features._feature_candidates(SHELL)
    for r in range(4):
        np.testing.assert_allclose(candidates[r], np.linalg.matrix_power(P1, r) @ parts.SHELL_WINDOW_CENTER)
    assert math.isclose(np.linalg.norm(candidates[2] + candidates[0]), 0.0, abs_tol=1e-15)


def test_block_line_fits_match_total_least_squares_per_side():
    # The one-pass fit of the 4 edge blocks (compiled moments) is the SVD line fit of each block's kept points.
    rng = np.random.default_rng(7)
    counts = np.array([40, 25, 37, 19])
    angles = [0.3, 1.9, 3.4, 4.9]
    xs, ys = [], []
    for n, a in zip(counts, angles, strict=True):
        t = rng.uniform(-50, 50, n)
        xs.append(100 + t * math.cos(a) + rng.normal(0, 0.3, n))
        ys.append(80 + t * math.sin(a) + rng.normal(0, 0.3, n))
    keep = (rng.random(counts.sum()) > 0.2).astype(float)
    lines = features._fit_lines(np.concatenate(xs), np.concatenate(ys), keep, counts)
    start = 0
    for k, n in enumerate(counts):
        kept = keep[start:start + n] > 0
        ref = _total_least_squares_line(np.column_stack((xs[k][kept], ys[k][kept])))
        sign = 1.0 if ref[:2] @ lines[k, :2] > 0 else -1.0
        np.testing.assert_allclose(lines[k], sign * ref, atol=1e-9)
        start += n


def test_corner_visibility_matches_the_probe_rule():
    # Corner k is visible when it is inside the image and the 9 probes (2, 4, 6 px along each side, rounded half
    # to even) fall on the part's mask; an occluder over one corner hides that corner alone.
    mask = np.zeros((120, 200), np.uint8)
    cv2.fillConvexPoly(mask, np.array([[20, 15], [180, 25], [170, 105], [25, 95]], np.int32), 255)
    origin = np.array([100.0, 50.0])
    corners = np.array([[20.0, 15.0], [180.0, 25.0], [170.0, 105.0], [25.0, 95.0]]) + 0.3 + origin
    assert features._corner_visibility(mask, origin, corners, W, H).tolist() == [True] * 4
    hidden = mask.copy()
    hidden[85:, 150:] = 0
    assert features._corner_visibility(hidden, origin, corners, W, H).tolist() == [True, True, False, True]
    # Out of the image (the border margin) or off the mask's box: not visible.
    assert not features._corner_visibility(mask, origin, corners, 120, H)[1]
    assert not features._corner_visibility(mask, origin - 300.0, corners - 300.0, W, H).any()


def test_edge_profiles_are_the_signal_interpolated_bilinearly():
    # The profiles across a quadrilateral's sides are the silhouette signal interpolated bilinearly at each
    # sample, the ROI's border replicated beyond it: against scipy's order-1 map_coordinates (mode "nearest")
    # at the same sample positions, to float32 rounding (1e-4 on values up to 255).
    from scipy.ndimage import map_coordinates

    signal = np.random.default_rng(3).integers(0, 256, (90, 140), dtype=np.uint8)
    origin = np.array([200.0, 100.0])
    # A quadrilateral whose far side runs outside the ROI (samples beyond it read the replicated border).
    quad = np.array([[205.3, 104.1], [345.0, 112.7], [338.2, 196.4], [207.9, 186.0]])
    counts, base, normal, profile = features._profile_samples(quad, signal, origin)
    assert (counts >= 6).all() and profile.shape == (counts.sum(), len(features._OFFSETS))
    u = base[:, :1] - origin[0] + features._OFFSETS * normal[:, :1]
    v = base[:, 1:] - origin[1] + features._OFFSETS * normal[:, 1:]
    expected = map_coordinates(signal.astype(float), [v.ravel(), u.ravel()], order=1, mode="nearest")
    np.testing.assert_allclose(profile.ravel(), expected, rtol=0, atol=1e-4)
    # Each profile starts inside and ends outside its side (the outward normal points away from the centre).
    centre = quad.mean(axis=0)
    assert (np.einsum("ij,ij->i", base - centre, normal) > 0).all()


def test_an_outline_with_a_vertex_far_outside_the_image_is_refused_clearly():
    # A degenerate outline (nearly parallel adjacent sides meeting far away) once asked cv2.remap for more than
    # 32767 rows of profiles and raised from deep inside OpenCV; now a side longer than any image's diagonal is
    # refused before sampling, with a message naming it.
    quad = np.array([[10.0, 10.0], [9.0e4, 30.0], [300.0, 200.0], [12.0, 190.0]])
    counts, *_ = features._profile_samples(quad, np.zeros((50, 50), np.uint8), np.zeros(2))
    assert (counts == 0).all()
    candidates, half, model_xy = features._model_constants(features.SHELL)
    status, *_ = features._quad_corners(
        quad, np.zeros((50, 50), np.uint8), np.zeros(2), np.zeros((50, 50), np.uint8), False, 100.0, np.zeros(2),
        features._NO_FEATURE, model_xy, candidates, half, 0.01, (500.0, 500.0, 160.0, 120.0, 0.0, 0.0), 320, 240)
    assert "too short or too long" in features._PART_ERRORS[status]


def test_colour_classes_match_opencv_hsv_on_every_colour():
    # The coarse classes are computed from packed pixels with OpenCV's 8-bit HSV arithmetic: on all 2^24 colours
    # they must be exactly the thresholds applied to cv2.cvtColor(..., COLOR_RGB2HSV), or a pixel at a threshold
    # would flip class and the coarse blobs would change.
    code = np.arange(1 << 24, dtype=np.uint32)
    rgb = np.stack([code & 255, (code >> 8) & 255, code >> 16], axis=-1).astype(np.uint8).reshape(4096, 4096, 3)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(int)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    small, blue, red, dark = features._subsampled_classes(code.reshape(4096, 4096), 1)
    np.testing.assert_array_equal(small, code.reshape(4096, 4096))
    for mask, expected in ((blue, (h >= 95) & (h <= 130) & (s >= 90) & (v >= 60)),
                           (red, ((h <= 8) | (h >= 172)) & (s >= 150) & (v >= 80)), (dark, v <= 100)):
        np.testing.assert_array_equal(mask[1:-1, 1:4097] > 0, expected)


@pytest.mark.parametrize("shape", [(480, 640), (240, 320), (100, 481), (37, 500), (16, 16)])
def test_subsampling_keeps_the_pixels_opencv_nearest_exact_keeps(shape):
    # The packed subsampled image (the coarse classes' and the dots') is the centre pixel of each f x f block, as
    # cv2.resize with INTER_NEAREST_EXACT keeps it.
    rgba = np.random.default_rng(shape[1]).integers(0, 256, shape + (4,), dtype=np.uint8)
    img = features._Image(rgba, K, DIST)
    f, (h, w) = img.f, shape
    expected = cv2.resize(rgba[:h // f * f, :w // f * f], (w // f, h // f), interpolation=cv2.INTER_NEAREST_EXACT)
    np.testing.assert_array_equal(img.classes[0], expected.view(np.uint32)[..., 0])
    np.testing.assert_array_equal(img.small_hsv, cv2.cvtColor(expected, cv2.COLOR_RGB2HSV))


def test_packed_silhouette_signals_match_their_formulas():
    # The silhouette signals read RGBA pixels as 32-bit words; on 2^20 seeded random colours they must compute
    # exactly what they did on RGB copies: cv2.cvtColor's grey level for the phone, the 10-bit fixed-point
    # projection (rounded half up) for the shell; or the corners would move.
    rgba = np.random.default_rng(0).integers(0, 256, (1024, 1024, 4), dtype=np.uint8)
    words = rgba.view(np.uint32)[..., 0]
    grey, dark = features._phone_signal(words, 0, 0, 1024, 1024, 77)
    np.testing.assert_array_equal(grey, cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY))
    np.testing.assert_array_equal(dark[1:1025, 1:1025] > 0, (rgba[..., :3] <= 77).all(axis=2))
    assert not dark[0].any() and not dark[-1].any() and not dark[:, 0].any() and not dark[:, 1025:].any()
    weights = np.array([-410, 287, 900], np.int32)
    signal, mask = features._shell_signal(words, 0, 0, 1024, 1024, weights, 40)
    rgb = rgba[..., :3].astype(np.int64)
    expected = np.clip((rgb @ weights + 512) >> 10, 0, 255)
    np.testing.assert_array_equal(signal, expected)
    np.testing.assert_array_equal(mask[1:1025, 1:1025] > 0, expected <= 40)


def test_rgb_rgba_and_strided_images_give_the_same_corners():
    # RGBA images are read in place as words, others packed box by box: the corners must not depend on which.
    image, _ = scene(eye=(0.15, 0.20, 0.42), roll_deg=8.0)
    rgb = np.ascontiguousarray(image[..., :3])
    rgba = np.dstack((rgb, np.full(rgb.shape[:2], 255, np.uint8)))
    wide = np.zeros(rgb.shape[:2] + (5,), np.uint8)
    wide[..., :4] = rgba
    found = [find_features(im, K, DIST) for im in (rgb, rgba, wide[..., :4])]
    for name in ("shell", "phone"):
        assert found[0][name].visible.all()
        for other in found[1:]:
            np.testing.assert_array_equal(other[name].uv_px, found[0][name].uv_px)


@pytest.mark.parametrize("failing", ["edge points", "feature"])
def test_safeguarded_undistortion_fallbacks_give_the_same_corners(monkeypatch, failing):
    # The edge points and the asymmetric feature's position are undistorted by Newton's method inside the
    # compiled call; where it does not converge (strong distortion) the safeguarded solver takes over. Forced
    # here for every part: both solve the same equation, so the corners agree to round-off (1e-9 px leaves a
    # thousand times the differences seen; the feature only picks the corners' order, so there they are equal).
    import eyehand.vision.features.detect as features

    image, _ = scene(eye=(0.15, 0.20, 0.42), roll_deg=8.0)
    newton = find_features(image, K, DIST)
    compiled, compiled_image = features._part_kernel, features._image_parts
    fallbacks = []

    def image_fails(*args):  # the one-call path hands every part to the fallback path
        status, corners_px, visible = compiled_image(*args)
        status[:] = features._NEWTON_FAILED if failing == "edge points" else features._FEATURE_NEWTON
        return status, corners_px, visible

    def fails(*args):
        if failing == "edge points":
            fallbacks.append(args)
            return (features._NEWTON_FAILED,) + compiled(*args)[1:]
        if np.isnan(args[7][0]):  # the feature's normalised position not given: fail
            return (features._FEATURE_NEWTON,) + compiled(*args)[1:]
        fallbacks.append(args[7])
        return compiled(*args)

    monkeypatch.setattr(features, "_image_parts", image_fails)
    monkeypatch.setattr(features, "_part_kernel", fails)
    safeguarded = find_features(image, K, DIST)
    assert len(fallbacks) == 2  # one per part
    for name in ("shell", "phone"):
        assert safeguarded[name].visible.all()
        np.testing.assert_allclose(safeguarded[name].uv_px, newton[name].uv_px, rtol=0,
                                   atol=1e-9 if failing == "edge points" else 0.0)
