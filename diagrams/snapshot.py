"""Snapshot: what the two cameras of a scenario see at t = 0, with the ground truth beside it."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from pydrake.systems.analysis import Simulator

from eyehand.diagrams.cell import make_cell_diagram
from eyehand.diagrams.scenario import Scenario
from eyehand.diagrams.truth import camera_truth


def capture_initial(scenario: Scenario):
    """Builds the cell, initialises it (the first capture happens then) and returns (diagram, context)."""
    diagram = make_cell_diagram(scenario)
    simulator = Simulator(diagram)
    simulator.get_mutable_context().SetTime(0.0)
    simulator.Initialize()
    return diagram, simulator, simulator.get_context()


def image_array(diagram, context, side: str) -> np.ndarray:
    """The RGB image (H x W x 3 uint8) on the exported port camera.<side>_image."""
    image = diagram.GetOutputPort(f"camera.{side}_image").Eval(context)
    return np.array(image.data, copy=True)[..., :3]


def write_snapshot(scenario: Scenario, out: Path) -> list[Path]:
    """Writes left.png, right.png and truth.json for ``scenario`` at t = 0; returns the paths written."""
    diagram, _, context = capture_initial(scenario)
    written = []
    for side in ("left", "right"):
        path = out / f"{side}.png"
        cv2.imwrite(str(path), cv2.cvtColor(image_array(diagram, context, side), cv2.COLOR_RGB2BGR))
        written.append(path)
    truth = camera_truth(diagram, context)
    path = out / "truth.json"
    path.write_text(json.dumps(truth, indent=2) + "\n")
    written.append(path)
    return written
