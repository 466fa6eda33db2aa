"""The phone's sight dots through the held shell's holes, and the holes' rims, in rendered eye-in-hand views."""

from pathlib import Path

import numpy as np
import pytest

from eyehand.diagrams.scenario import SCENARIO_DIR, load_scenario
from eyehand.diagrams.snapshot import capture_initial, image_array
from eyehand.diagrams.truth import camera_truth
from eyehand.vision import parts
from eyehand.vision.camera_model import pixels_to_normalized, project_points, transform_points
from eyehand.vision.features.marks import find_phone_dots, find_shell_holes, find_sight_dots
from eyehand.vision.pose.stereo import triangulate_normalized
from eyehand.vision.servo.sight import sight_coarse_move


def _replace_once(text, old, new):
    assert text.count(old) == 1, old  # the scenario file changed: update the fixture
    return text.replace(old, new)


def _held_views(tmp_path_factory, name, p_WS):
    """Both cameras' images and truths with the tool (and the shell held under its cup) at p_WS, turned as at
    the seat, over the phone of assembly-ibvs-eye-in-hand."""
    text = (SCENARIO_DIR / "assembly-ibvs-eye-in-hand.yaml").read_text()
    text = _replace_once(text, "task: look_and_move", "task: hold")
    text = _replace_once(text, "translation: [0.45, -0.03, 0.40]\n  rotation: !Rpy { deg: [180, 0, 180] }",
                         f"translation: {list(p_WS)}\n  rotation: !Rpy {{ deg: [180, 0, 175] }}")
    text = _replace_once(text, "translation: [0.45, 0.06, 0.003]\n  rotation: !Rpy { deg: [0, 0, 8] }",
                         f"translation: {list(p_WS)}\n  rotation: !Rpy {{ deg: [0, 0, -5] }}")
    path = Path(tmp_path_factory.mktemp("sight")) / f"{name}.yaml"
    path.write_text(text)
    scenario = load_scenario(str(path))
    diagram, _, context = capture_initial(scenario)
    truth = camera_truth(diagram, context)
    X_WS = np.eye(4)
    X_WS[:3, 3] = p_WS
    X_WS[:2, :2] = _yaw(-5)
    return {side: (image_array(diagram, context, side), truth[side], X_WS) for side in ("left", "right")}


def _yaw(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return [[c, -s], [s, c]]


@pytest.fixture(scope="module")
def seated(tmp_path_factory):
    # The eye-in-hand rig of assembly-ibvs-eye-in-hand, the shell held 2 mm above its seat (the servo's goal).
    return _held_views(tmp_path_factory, "seated", [0.45, -0.06, 0.012])


@pytest.fixture(scope="module")
def beside(tmp_path_factory):
    # The same, the shell where the transfer ends: 20 mm above its seat, 40 mm short of it along the tool's y.
    return _held_views(tmp_path_factory, "beside", [0.45, -0.02, 0.03])


def _project(truth, X_WS, p_S):
    X_CW = np.linalg.inv(np.array(truth["X_WC"]))
    return project_points(transform_points(X_CW @ X_WS, p_S), np.array(truth["K"]), truth["dist"])


def test_dots_and_rims_are_found_in_both_cameras(seated):
    # 600 px focal length at some 0.14 m (0.23 mm per px): the dots are 20 px discs, the rims 55 px squares.
    # Measured: dots 0.12-0.37 px, rims 0.43-0.60 px from the projected centres (binary centroids of shaded,
    # resampled shapes; a square seen in perspective has its centroid off the image of its centre). Both cameras
    # see much the same biases, so the goal moves less: the scenario's placement test bounds what they cost.
    drop = np.array([0.0, 0.0, -parts.SHELL_SIZE[2] - 0.002])
    for side, (image, truth, X_WS) in seated.items():
        sight = find_sight_dots(image)
        assert sight.visible.all(), side
        dots = _project(truth, X_WS, parts.sight_centers() + drop)
        rims = _project(truth, X_WS, parts.sight_centers())
        dot_error = np.linalg.norm(sight.uv_px[:2] - dots, axis=1)
        rim_error = np.linalg.norm(sight.uv_px[2:] - rims, axis=1)
        assert dot_error.max() < 0.5 and rim_error.max() < 0.8, (side, dot_error, rim_error)
        holes = find_shell_holes(image)
        assert holes.visible.all()
        np.testing.assert_allclose(holes.uv_px, sight.uv_px[2:], atol=1e-9)  # the same rims, in the same order


def test_a_dot_hidden_behind_its_hole_wall_is_not_visible(seated):
    # Paint half of dot 1 with the phone's dark top: a cut dot would bias its centroid, so it is not reported
    # (nor its rim); dot 0 still is.
    image, truth, X_WS = seated["left"]
    u, v = np.round(_project(truth, X_WS, parts.sight_centers()[1:] + [0, 0, -0.005])[0]).astype(int)
    painted = image.copy()
    painted[v - 15:v + 16, u:u + 16] = image[v - 15, u + 18]
    sight = find_sight_dots(painted)
    assert sight.visible.tolist() == [True, False, True, False]


def test_no_shell_means_nothing_found():
    blank = np.full((480, 640, 3), 200, np.uint8)
    assert not find_sight_dots(blank).visible.any() and not find_shell_holes(blank).visible.any()


def test_dots_beside_the_shell_are_found_and_give_the_coarse_move(beside):
    # Where the transfer ends, both cameras see both dots past the shell's far edge (at some 0.16 m). Each
    # centroid is within 0.5 px of the projected dot centre (measured 0.16-0.26 px: binary centroids of resampled
    # discs, as through the holes). Triangulated with the rims, they give the coarse move: it must
    # bring each rim over its dot within 0.5 mm (measured 0.18-0.20 mm: the rims' centroids' perspective bias,
    # 0.4-0.6 px at 0.26 mm per px, is most of it), far inside the 10 mm that the glimpses then capture.
    X_WP = np.eye(4)
    X_WP[:3, 3] = [0.45, -0.06, 0.007]
    X_WP[:2, :2] = _yaw(-5)
    xy = {}
    for side, (image, truth, _) in beside.items():
        dots = find_phone_dots(image)
        assert dots.visible.all(), side
        error = np.linalg.norm(dots.uv_px - _project(truth, X_WP, parts.sight_centers()), axis=1)
        assert error.max() < 0.5, (side, error)
        holes = find_shell_holes(image)
        assert holes.visible.all(), side
        xy[side] = pixels_to_normalized(np.vstack([dots.uv_px, holes.uv_px]), np.array(truth["K"]), truth["dist"])
    X_WL, X_WR = (np.array(beside[side][1]["X_WC"]) for side in ("left", "right"))
    p_L = triangulate_normalized(xy["left"], xy["right"], np.linalg.inv(X_WL) @ X_WR)
    drop = parts.SHELL_SIZE[2] + 0.002
    T_L = sight_coarse_move(p_L[:2], p_L[2:], X_WL[:3, :3].T @ [0.0, 0.0, 1.0], drop)
    rims_W = transform_points(X_WL @ T_L, p_L[2:])
    dots_W = transform_points(X_WP, parts.sight_centers()) + [0.0, 0.0, drop]
    assert np.linalg.norm(rims_W - dots_W, axis=1).max() < 5e-4, rims_W - dots_W


def test_the_targets_of_one_image_share_its_face_but_never_another_images(seated, beside):
    # marks memoises the shell's face and the dots' colour masks per HSV array: each target must still see its
    # own image's (exactly: the same numbers as computed alone, image after image).
    from eyehand.vision.features.marks import image_hsv

    first = find_shell_holes(beside["left"][0])
    seated_holes = find_shell_holes(None, hsv=image_hsv(seated["left"][0]))
    again = find_shell_holes(None, hsv=image_hsv(beside["left"][0]))
    np.testing.assert_array_equal(again.uv_px, first.uv_px)
    assert not np.array_equal(seated_holes.uv_px, first.uv_px)
    hsv = image_hsv(seated["left"][0])
    assert find_sight_dots(None, hsv=hsv).visible.all() and not find_phone_dots(None, hsv=image_hsv(
        np.full((480, 640, 3), 200, np.uint8))).visible.any()


def test_the_colour_classes_and_the_cropped_blobs_match_the_whole_image_formulas(seated, beside):
    # marks classifies each pixel once (compiled) and labels blobs on their class's box only. On 2^18 seeded
    # random HSV pixels the class bits must equal the numpy formulas exactly; on rendered views each dot's
    # largest blob (pixels, area, centroid) and the face's bright level must equal what the whole image gives
    # (cv2.connectedComponentsWithStats on the full mask, np.percentile over every blue pixel), bit for bit.
    import cv2

    from eyehand.vision.features import marks

    hsv = np.random.default_rng(1).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    hsv[..., 0] %= 181
    codes, hist, _ = marks._classify(hsv)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    blue = (h >= 95) & (h <= 130) & (s >= 110)
    np.testing.assert_array_equal((codes & marks._BLUE) > 0, blue)
    for bit, (lo, hi) in zip(marks._DOTS, marks._SIGHT_HUES, strict=True):
        np.testing.assert_array_equal((codes & bit) > 0, (h >= lo) & (h <= hi) & (s >= 100) & (v >= 60))
    np.testing.assert_array_equal((codes & marks._GREEN) > 0, (h >= 45) & (h <= 80) & (s >= 120) & (v >= 40))
    np.testing.assert_array_equal(hist, np.bincount(v[blue], minlength=256))

    for views in (seated, beside):
        hsv = marks.image_hsv(views["left"][0])
        h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        face = marks._top_face(hsv)
        assert face.v_top == float(np.percentile(v[(h >= 95) & (h <= 130) & (s >= 110)], 95))
        for bit, (lo, hi) in zip(marks._DOTS, marks._SIGHT_HUES, strict=True):
            mask = ((h >= lo) & (h <= hi) & (s >= 100) & (v >= 60)).astype(np.uint8)
            n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
            assert n >= 2
            j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            (ys, xs), area = marks._largest_blob(hsv, bit)
            ys_full, xs_full = np.nonzero(labels == j)
            np.testing.assert_array_equal(ys, ys_full)
            np.testing.assert_array_equal(xs, xs_full)
            assert area == stats[j, cv2.CC_STAT_AREA]
            np.testing.assert_array_equal(marks._blob_centroid(ys, xs), centroids[j])
