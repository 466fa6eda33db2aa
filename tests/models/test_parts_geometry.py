"""The part geometry the vision code assumes (eyehand.vision.parts) is the geometry of the SDF models."""

import numpy as np
import pytest
from pydrake.geometry import Box, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from eyehand.diagrams.cell import make_parser
from eyehand.vision import parts


@pytest.mark.parametrize("model, body, size", [
    ("back_shell", "back_shell", parts.SHELL_SIZE),
    ("phone_body", "phone_body", parts.PHONE_SIZE),
])
def test_box_parts_match(model, body, size):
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
            boxes.append((shape, inspector.GetPoseInFrame(geometry_id).translation()))
    assert len(boxes) == 1
    shape, p_B_box = boxes[0]
    # Exact: the same numbers written twice (SDF and Python), compared to 1 um.
    np.testing.assert_allclose([shape.width(), shape.depth(), shape.height()], size, atol=1e-6)
    # The part frame is the top-face centre: the box hangs half its thickness below it.
    np.testing.assert_allclose(p_B_box, [0, 0, -size[2] / 2], atol=1e-6)


def test_corner_order_starts_near_the_asymmetric_feature():
    corners = parts.shell_corners()
    window = np.array([*parts.SHELL_WINDOW_CENTER, 0.0])
    assert np.argmin(np.linalg.norm(corners - window, axis=1)) == 0
    # Counter-clockwise seen from above (+z): positive signed area.
    x, y = corners[:, 0], corners[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
