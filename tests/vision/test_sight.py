"""The phone's sight dots through the held shell's holes, and the holes' rims, in rendered eye-in-hand views."""

from pathlib import Path

import numpy as np
import pytest

from eyehand.diagrams.scenario import SCENARIO_DIR, load_scenario
from eyehand.diagrams.snapshot import capture_initial, image_array
from eyehand.diagrams.truth import camera_truth
from eyehand.vision import parts
from eyehand.vision.camera_model import project_points, transform_points
from eyehand.vision.marks import find_shell_holes, find_sight_dots


@pytest.fixture(scope="module")
def seated(tmp_path_factory):
    # The eye-in-hand rig of assembly-ibvs-eye-in-hand, the shell held 2 mm above its seat (the servo's goal).
    text = (SCENARIO_DIR / "assembly-ibvs-eye-in-hand.yaml").read_text().replace("task: look_and_move", "task: hold")
    text = text.replace("translation: [0.45, -0.02, 0.40]\n  rotation: !Rpy { deg: [180, 0, 180] }",
                        "translation: [0.45, -0.06, 0.012]\n  rotation: !Rpy { deg: [180, 0, 175] }")
    text = text.replace("translation: [0.45, 0.06, 0.003]\n  rotation: !Rpy { deg: [0, 0, 8] }",
                        "translation: [0.45, -0.06, 0.012]\n  rotation: !Rpy { deg: [0, 0, -5] }")
    path = Path(tmp_path_factory.mktemp("sight")) / "seated.yaml"
    path.write_text(text)
    scenario = load_scenario(str(path))
    diagram, _, context = capture_initial(scenario)
    truth = camera_truth(diagram, context)
    X_WS = np.eye(4)
    X_WS[:3, 3] = [0.45, -0.06, 0.012]
    c, s = np.cos(np.radians(-5)), np.sin(np.radians(-5))
    X_WS[:2, :2] = [[c, -s], [s, c]]
    return {side: (image_array(diagram, context, side), truth[side], X_WS) for side in ("left", "right")}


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
