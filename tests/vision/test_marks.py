"""The shell's servo marks and the cup's bellows, found in rendered images and checked against ground truth."""

import numpy as np
import pytest

from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.snapshot import capture_initial, image_array
from eyehand.diagrams.truth import camera_truth
from eyehand.vision.features.detect import FeatureError
from eyehand.vision.features.marks import find_cup, find_shell_marks


@pytest.fixture(scope="module")
def rendered():
    diagram, _, context = capture_initial(load_scenario("assembly-ibvs-eye-to-hand"))
    truth = camera_truth(diagram, context)
    return {side: (image_array(diagram, context, side), truth[side]) for side in ("left", "right")}


def test_marks_are_found_ordered_and_within_half_a_pixel(rendered):
    # 640x480 at about 0.7 m: the marks are 7 px discs. The darkness-weighted centroid measured 0.04-0.34 px
    # from the projected centres over the scenes tried (the disc's rim pixels are shaded by the renderer's
    # resampling); 0.5 px bounds that with margin, about 0.35 mm at this distance.
    for side, (image, truth) in rendered.items():
        marks = find_shell_marks(image)
        assert marks.visible.all(), side
        error = np.linalg.norm(marks.uv_px - np.array(truth["shell_marks_px"]), axis=1)
        assert error.max() < 0.5, (side, error)


def test_hidden_marks_are_reported_not_visible(rendered):
    # Paint over one mark with the top face's colour: that mark is not visible, the other three still are,
    # in their own slots (the window keeps the order).
    image, truth = rendered["left"]
    painted = image.copy()
    u, v = np.round(truth["shell_marks_px"][1]).astype(int)
    top = image[v, u + 12]  # top face beside the mark
    painted[v - 6:v + 7, u - 6:u + 7] = top
    marks = find_shell_marks(painted)
    assert marks.visible.tolist() == [True, False, True, True]
    error = np.linalg.norm(marks.uv_px[[0, 2, 3]] - np.array(truth["shell_marks_px"])[[0, 2, 3]], axis=1)
    assert error.max() < 0.5


def test_no_shell_means_no_marks_and_bad_images_are_named():
    blank = np.full((480, 640, 3), 200, np.uint8)
    assert not find_shell_marks(blank).visible.any()
    assert find_cup(blank) is None
    with pytest.raises(FeatureError, match="image"):
        find_shell_marks(np.zeros((10, 10), np.uint8))
    with pytest.raises(FeatureError, match="image"):
        find_cup(np.zeros((10, 10, 3), np.float32))


def test_an_occluder_cutting_into_the_window_leaves_the_holes_to_order_the_marks(rendered):
    # Regression (generalisation sweep, IBVS eye-to-hand repeat 20): the arm, lying over the carried shell's
    # edge, cut the camera window open, so no window was found and the marks were reported unseen: the servo
    # held still until the align timed out, the shell 26 mm off. The two through-holes now order the marks
    # (and a mirror image of them is refused). An orange band (the arm's colour) from the window over the
    # face's +y edge; the marks must be found in their slots within the first test's 0.5 px.
    for side, (image, truth) in rendered.items():
        marks_px = np.array(truth["shell_marks_px"])
        along_y = (marks_px[0] - marks_px[3]) / (2 * 0.024)  # px per m along the shell's +y
        along_x = (marks_px[0] - marks_px[1]) / (2 * 0.069)
        centre = marks_px.mean(axis=0)
        painted = image.copy()
        for t in np.linspace(0.0, 0.03, 200):  # from the window's centre (0.055, 0.020) to past the edge
            for w in np.linspace(-0.002, 0.002, 9):
                u, v = np.round(centre + (0.055 + w) * along_x + (0.020 + t) * along_y).astype(int)
                painted[v, u, :3] = (230, 100, 20)
        marks = find_shell_marks(painted)
        assert marks.visible.all(), side
        error = np.linalg.norm(marks.uv_px - marks_px, axis=1)
        assert error.max() < 0.5, (side, error)


def test_one_hole_beside_the_bellows_is_reported_in_its_slot(rendered):
    # Regression (assembly-pbvs-pi under GL, the pick's hover): the bellows hid a different hole from each
    # camera and find_shell_holes reported none, so the pick servo never measured the shell there and timed
    # out. Paint a green band (the bellows' colour) over the hole further right in the image and past the
    # shell's -y edge (so that, as the real bellows, it is no hole of the face): the other hole is reported
    # alone, in slot 0 (left of the bellows), at the pixel the unpainted image gives it (0.01 px: the same
    # pixels of the same hole), and none is reported without the bellows over the shell.
    from eyehand.vision.features.marks import find_shell_holes

    for side, (image, truth) in rendered.items():
        both = find_shell_holes(image)
        assert both.visible.all(), side
        marks_px = np.array(truth["shell_marks_px"])
        along_y = (marks_px[0] - marks_px[3]) / (2 * 0.024)
        along_x = (marks_px[0] - marks_px[1]) / (2 * 0.069)
        centre = marks_px.mean(axis=0)
        hx = max((0.035, -0.035), key=lambda x: (centre + x * along_x - 0.012 * along_y)[0])  # the right one
        painted = image.copy()
        for y in np.linspace(-0.045, -0.001, 300):
            for x in np.linspace(hx - 0.0095, hx + 0.0095, 80):
                u, v = np.round(centre + x * along_x + y * along_y).astype(int)
                painted[v, u, :3] = (30, 170, 40)
        one = find_shell_holes(painted)
        assert one.visible.tolist() == [True, False], side
        np.testing.assert_allclose(one.uv_px[0], both.uv_px[0], atol=0.01)
        painted[np.all(painted[..., :3] == (30, 170, 40), axis=-1), :3] = image[5, 5, :3]  # the table, no cup
        assert not find_shell_holes(painted).visible.any(), side
