"""The part geometry the vision code assumes (eyehand.vision.parts) is the geometry of the SDF models."""

import numpy as np
from pydrake.geometry import Box, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from eyehand.diagrams.station import make_parser
from eyehand.vision import parts


def _collision_boxes(model: str, body: str):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    make_parser(plant).AddModels(url=f"package://eyehand/{model}.sdf")
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    frame_id = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(body).index())
    boxes = []
    for geometry_id in inspector.GetGeometries(frame_id, Role.kProximity):
        shape = inspector.GetShape(geometry_id)
        if isinstance(shape, Box):
            boxes.append((np.array([shape.width(), shape.depth(), shape.height()]),
                          inspector.GetPoseInFrame(geometry_id).translation()))
    return boxes


def test_phone_box_matches():
    boxes = _collision_boxes("phone_body", "phone_body")
    assert len(boxes) == 1
    size, p_B_box = boxes[0]
    # Exact: the same numbers written twice (SDF and Python), compared to 1 um.
    np.testing.assert_allclose(size, parts.PHONE_SIZE, atol=1e-6)
    # The part frame is the top-face centre: the box hangs half its thickness below it.
    np.testing.assert_allclose(p_B_box, [0, 0, -parts.PHONE_SIZE[2] / 2], atol=1e-6)


def test_shell_boxes_frame_its_outline_and_holes():
    # The shell is seven boxes framing its two through-holes: a 0.5 mm grid over the top face is covered exactly
    # once outside the holes and not at all inside them, and every box spans the thickness below the top face.
    boxes = _collision_boxes("back_shell", "back_shell")
    hx, hy, t = parts.SHELL_SIZE[0] / 2, parts.SHELL_SIZE[1] / 2, parts.SHELL_SIZE[2]
    xs, ys = np.meshgrid(np.arange(-hx + 2.5e-4, hx, 5e-4), np.arange(-hy + 2.5e-4, hy, 5e-4))
    cover = np.zeros(xs.shape, int)
    for size, p in boxes:
        np.testing.assert_allclose([size[2], p[2]], [t, -t / 2], atol=1e-6)
        cover += (np.abs(xs - p[0]) < size[0] / 2) & (np.abs(ys - p[1]) < size[1] / 2)
    in_hole = np.zeros(xs.shape, bool)
    for cx, cy in parts.SIGHT_CENTERS:
        in_hole |= (np.abs(xs - cx) < parts.SHELL_HOLE_SIZE / 2) & (np.abs(ys - cy) < parts.SHELL_HOLE_SIZE / 2)
    assert (cover[in_hole] == 0).all() and (cover[~in_hole] == 1).all()
    lo = np.min([p[:2] - s[:2] / 2 for s, p in boxes], axis=0)
    hi = np.max([p[:2] + s[:2] / 2 for s, p in boxes], axis=0)
    np.testing.assert_allclose([*lo, *hi], [-hx, -hy, hx, hy], atol=1e-6)


def test_corner_order_starts_near_the_asymmetric_feature():
    corners = parts.shell_corners()
    window = np.array([*parts.SHELL_WINDOW_CENTER, 0.0])
    assert np.argmin(np.linalg.norm(corners - window, axis=1)) == 0
    # Counter-clockwise seen from above (+z): positive signed area.
    x, y = corners[:, 0], corners[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
