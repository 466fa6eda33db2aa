"""What the controllers believe: the true calibration perturbed by ``scenario.calibration_error``."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Diagram

from eyehand.diagrams.scenario import Scenario
from eyehand.diagrams.station import camera_intrinsics, camera_mounting, cell_models
from eyehand.vision.pose.stereo import StereoRig


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _perturbation(rng, mm: float, deg: float) -> tuple[RigidTransform, dict]:
    axis_t, axis_r = _unit(rng), _unit(rng)
    X = RigidTransform(RotationMatrix(AngleAxis(np.radians(deg), axis_r)), 1e-3 * mm * axis_t)
    return X, {"translation_direction": axis_t.tolist(), "rotation_axis": axis_r.tolist(), "mm": mm, "deg": deg}


def believed_calibration(cell: Diagram, scenario: Scenario):
    """(stereo rig, X_PL believed, record): the calibration the controllers use, and how it was perturbed.

    P is the cameras' mounting parent: the world W for eye-to-hand (X_PL is the hand-eye relation X_WL) and the
    arm's flange body for eye-in-hand (X_PL is the camera on the flange; the tool's G follows by the cup's fixed
    geometry). The hand-eye error moves the believed left-camera pose: X_PL_believed = X_PL X_LL' with X_LL' a
    rotation of ``hand_eye_deg`` about a seeded axis and a translation of ``hand_eye_mm`` along a seeded
    direction. The intrinsic error scales fx, fy, cx, cy of both cameras by 1 +- intrinsics_pct / 100 (seeded
    signs); the stereo error perturbs X_LR likewise.
    """
    e = scenario.calibration_error
    rng = np.random.default_rng([scenario.random_seed, 7])
    plant = cell.GetSubsystemByName("plant")
    _, X_PL, X_PR = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)
    X_LL, hand_eye = _perturbation(rng, e.hand_eye_mm, e.hand_eye_deg)
    X_RR, stereo = _perturbation(rng, e.stereo_mm, e.stereo_deg)
    signs = rng.choice([-1.0, 1.0], size=4)
    i = camera_intrinsics(scenario)
    scale = 1.0 + signs * e.intrinsics_pct / 100.0
    K = np.array([[i.fx * scale[0], 0, i.cx * scale[2]], [0, i.fy * scale[1], i.cy * scale[3]], [0, 0, 1.0]])
    X_LR = X_PL.inverse() @ X_PR @ X_RR
    rig = StereoRig(K, i.dist, K, i.dist, X_LR.GetAsMatrix4())
    record = {"hand_eye": hand_eye, "stereo": stereo, "intrinsics_pct": e.intrinsics_pct,
              "intrinsics_signs_fx_fy_cx_cy": signs.tolist()}
    return rig, X_PL @ X_LL, record
