"""Snapshot: what the two cameras of a scenario see at t = 0, with the ground truth beside it."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import ClippingRange, ColorRenderCamera, RenderCameraCore
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from eyehand.diagrams.scenario import Scenario
from eyehand.diagrams.station import RENDERER_NAME, make_simulator, station_of
from eyehand.diagrams.tasks import make_hold_diagram
from eyehand.diagrams.truth import camera_truth


def capture_initial(scenario: Scenario):
    """Builds the station holding its start pose (task "hold"'s Diagram, whatever the scenario's task),
    initialises it (the first capture happens then) and returns (diagram, simulator, context)."""
    diagram = make_hold_diagram(scenario)
    simulator = make_simulator(diagram)
    return diagram, simulator, simulator.get_context()


def image_array(diagram, context, side: str) -> np.ndarray:
    """The RGB image (H x W x 3 uint8) on the exported port camera.<side>_image."""
    image = diagram.GetOutputPort(f"camera.{side}_image").Eval(context)
    return np.array(image.data, copy=True)[..., :3]


def render_overview(diagram, context, *, width: int = 800, height: int = 600) -> np.ndarray:
    """An RGB picture of the whole cell from an oblique viewpoint in front of the arm (for documentation)."""
    scene_graph = station_of(diagram).GetSubsystemByName("scene_graph")
    query_object = diagram.GetOutputPort("scene_graph.query_object").Eval(context)
    info = CameraInfo(width, height, np.radians(50.0))
    core = RenderCameraCore(RENDERER_NAME, info, ClippingRange(0.05, 10.0), RigidTransform())
    # Eye point in front of and above the cell, looking at the parts; optical frame +z forward, +y down.
    eye, target = np.array([1.45, -0.95, 1.05]), np.array([0.3, 0.0, 0.28])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    X_WV = RigidTransform(RotationMatrix(np.column_stack([x, np.cross(z, x), z])), eye)
    image = query_object.RenderColorImage(ColorRenderCamera(core, False), scene_graph.world_frame_id(), X_WV)
    return np.array(image.data, copy=True)[..., :3]


def write_snapshot(scenario: Scenario, out: Path) -> list[Path]:
    """Writes left.png, right.png, truth.json (and cell.png, an overview) at t = 0; returns the paths."""
    diagram, _, context = capture_initial(scenario)
    written = []
    for side in ("left", "right"):
        path = out / f"{side}.png"
        cv2.imwrite(str(path), cv2.cvtColor(image_array(diagram, context, side), cv2.COLOR_RGB2BGR))
        written.append(path)
    path = out / "cell.png"
    cv2.imwrite(str(path), cv2.cvtColor(render_overview(diagram, context), cv2.COLOR_RGB2BGR))
    written.append(path)
    truth = camera_truth(diagram, context)
    path = out / "truth.json"
    path.write_text(json.dumps(truth, indent=2) + "\n")
    written.append(path)
    return written
