"""Perception on top of the station: feature extractors and pose estimators wired to the station's cameras.

The station (:func:`eyehand.diagrams.station.make_station`) is a subsystem of a bigger Diagram; the
perception systems read its exported ports ``camera.left_image``, ``camera.right_image`` and ``camera.X_WL``:

==============================  =====================================================================
``left_features``               FeatureExtractor on the left image: shell, phone (and dots, with a target)
``right_features``              FeatureExtractor on the right image: shell, phone
``shell_pose``, ``phone_pose``  StereoPoseEstimator of the shell S and the phone P
``target_pose``                 PlanarPoseEstimator of the dot target O from the left camera (when present)
``stereo_calibration``          ConstantValueSource of the stereo calibration (StereoRig)
``left_calibration``            ConstantValueSource of the left camera's intrinsics (for target_pose)
==============================  =====================================================================

Timing: the extractors sample at the camera's rate at the camera's instants (t = 0 and every 1/fps s), which
see each new capture; the estimators sample ``latency_s`` later (default 1 ms), which see those features (Drake
computes simultaneous discrete updates from the same state). So an estimate made from the image captured at
t_k is on the outputs from t_k + latency_s until t_{k+1} + latency_s.

:func:`make_perception_diagram` holds the station at its start pose (suction off) and exports every output port
of the station under its own name, and

==================================  ===========================================================
``perception.X_LS_hat``             RigidTransform, the shell S in the left camera L (m)
``perception.X_WS_hat``             RigidTransform, the shell in the world, X_WL X_LS_hat (m)
``perception.shell_valid``          1 when the last estimate of the shell succeeded
``perception.X_LP_hat``             RigidTransform, the phone P in L (m)
``perception.X_WP_hat``             RigidTransform, the phone in the world (m)
``perception.phone_valid``          1 when the last estimate of the phone succeeded
``perception.X_LO_hat``             RigidTransform, the dot target O in L (m) (with a target)
``perception.X_WO_hat``             RigidTransform, the target in the world (m) (with a target)
``perception.target_valid``         1 when the last estimate of the target succeeded (with a target)
``perception.left.<t>_uv_px``       the left extractor's features of target t (pixels), and
``perception.left.<t>_visible``     their flags; likewise ``perception.right.<t>_...``
==================================  ===========================================================
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from eyehand.diagrams.scenario import Scenario
from eyehand.diagrams.station import (
    camera_intrinsics,
    camera_mounting,
    cell_models,
    export_outputs_of,
    hold_start_pose,
    make_station,
    target_pose,
)
from eyehand.systems.perception.feature_extractor import FeatureExtractor
from eyehand.systems.perception.planar_pose_estimator import PlanarPoseEstimator
from eyehand.systems.perception.stereo_pose_estimator import StereoPoseEstimator
from eyehand.vision.features.detect import dot_target_points
from eyehand.vision.pose.stereo import StereoRig

# Default delay of the pose estimators after the feature extractors (s): the processing latency.
DEFAULT_LATENCY_S = 1e-3


@dc.dataclass
class PerceptionSystems:
    """The perception subsystems added by :func:`add_perception`."""

    left_features: FeatureExtractor
    right_features: FeatureExtractor
    shell_pose: StereoPoseEstimator
    phone_pose: StereoPoseEstimator
    target_pose: PlanarPoseEstimator | None
    stereo_calibration: ConstantValueSource
    left_calibration: ConstantValueSource


def true_stereo_calibration(cell: Diagram, scenario: Scenario) -> StereoRig:
    """The exact calibration of the cell's cameras: the scenario's intrinsics and the rig's X_LR (m)."""
    plant = cell.GetSubsystemByName("plant")
    scene_graph = cell.GetSubsystemByName("scene_graph")
    _, X_PL, X_PR = camera_mounting(plant, scene_graph, cell_models(cell), scenario)
    intrinsics = camera_intrinsics(scenario)
    return StereoRig(intrinsics.K, intrinsics.dist, intrinsics.K, intrinsics.dist,
                     (X_PL.inverse() @ X_PR).GetAsMatrix4())


def add_perception(builder: DiagramBuilder, cell: Diagram, scenario: Scenario, *, calibration=None,
                   latency_s: float = DEFAULT_LATENCY_S, refine: bool = True, X_WL_port=None,
                   marks: bool = False, sight: bool = False) -> PerceptionSystems:
    """Adds the perception systems to ``builder`` and connects them to ``cell`` (already added to it).

    Args:
        builder: the builder that holds ``cell``.
        cell: a station made by ``make_station(scenario)``.
        scenario: its scenario (for the camera rate, the intrinsics and whether there is a dot target).
        calibration: the stereo calibration the estimators use (an object with K_left, dist_left, K_right,
            dist_right, X_LR, e.g. a StereoRig or a calibration result); default the exact one.
        latency_s: how long after the extractors the estimators sample (s), > 0.
        refine: refine the seed methods' closed forms by reprojection error (see the estimators).
        X_WL_port: the output port giving the pose of L in W that the estimators believe (a calibration's, for
            controllers); default the cell's true ``camera.X_WL``.
        marks: the extractors also find the shell's servo marks and the cup (targets "marks" and "cup", for the
            closed-loop pick and place, eye-to-hand).
        sight: the extractors also find the phone's sight dots through the carried shell's holes, the shell's
            holes, the cup and the sight dots beside the shell (targets "sight", "glimpses", "holes", "cup",
            "phone_dots": the eye-in-hand closed-loop place and pick).

    Returns:
        The added systems.
    """
    if not scenario.cameras.enabled:
        raise ValueError("scenario: cameras.enabled is false, so there is nothing to perceive")
    if not latency_s > 0:
        raise ValueError(f"latency_s: must be > 0 so that the estimators see the current features (got {latency_s})")
    period = 1.0 / scenario.cameras.fps
    if not latency_s < period:
        raise ValueError(f"latency_s: must be shorter than the camera period {period} s (got {latency_s})")
    rig = calibration if calibration is not None else true_stereo_calibration(cell, scenario)
    X_WL_port = X_WL_port if X_WL_port is not None else cell.GetOutputPort("camera.X_WL")
    has_target = scenario.X_WO is not None
    sight_targets = ("sight", "glimpses", "holes", "cup", "phone_dots")
    extra = (("marks", "cup") if marks else ()) + (sight_targets if sight and not marks else ())
    left_targets = ("shell", "phone", "dots") if has_target else ("shell", "phone")
    jump_px = scenario.cameras.jump_px
    left = builder.AddNamedSystem("left_features", FeatureExtractor(
        K=rig.K_left, dist=rig.dist_left, targets=left_targets + extra, period_s=period, jump_px=jump_px))
    right = builder.AddNamedSystem("right_features", FeatureExtractor(
        K=rig.K_right, dist=rig.dist_right, targets=("shell", "phone") + extra, period_s=period, jump_px=jump_px))
    builder.Connect(cell.GetOutputPort("camera.left_image"), left.image_input_port())
    builder.Connect(cell.GetOutputPort("camera.right_image"), right.image_input_port())
    for extractor in (left, right):
        builder.Connect(cell.GetOutputPort("camera.frame_stamp"), extractor.frame_stamp_input_port())
    stereo_source = builder.AddNamedSystem("stereo_calibration", ConstantValueSource(AbstractValue.Make(rig)))

    estimators = {}
    for part in ("shell", "phone"):
        est = builder.AddNamedSystem(f"{part}_pose", StereoPoseEstimator(
            part=part, period_s=period, offset_s=latency_s, refine=refine))
        builder.Connect(left.uv_px_output_port(part), est.left_uv_px_input_port())
        builder.Connect(left.visible_output_port(part), est.left_visible_input_port())
        builder.Connect(right.uv_px_output_port(part), est.right_uv_px_input_port())
        builder.Connect(right.visible_output_port(part), est.right_visible_input_port())
        builder.Connect(stereo_source.get_output_port(), est.calibration_input_port())
        builder.Connect(X_WL_port, est.X_WL_input_port())
        estimators[part] = est

    left_intrinsics = _LeftIntrinsics(np.asarray(rig.K_left, float), tuple(rig.dist_left))
    left_source = builder.AddNamedSystem("left_calibration", ConstantValueSource(AbstractValue.Make(left_intrinsics)))
    target = None
    if has_target:
        target = builder.AddNamedSystem("target_pose", PlanarPoseEstimator(
            p_OQ=dot_target_points(), period_s=period, offset_s=latency_s, refine=refine))
        builder.Connect(left.dots_uv_px_output_port(), target.uv_px_input_port())
        builder.Connect(left.dots_visible_output_port(), target.visible_input_port())
        builder.Connect(left_source.get_output_port(), target.calibration_input_port())
        builder.Connect(X_WL_port, target.X_WC_input_port())
    return PerceptionSystems(left, right, estimators["shell"], estimators["phone"], target, stereo_source,
                             left_source)


@dc.dataclass(frozen=True)
class _LeftIntrinsics:
    """One camera's calibration as the PlanarPoseEstimator reads it: K (pixels) and dist (q1, q2)."""

    K: np.ndarray
    dist: tuple[float, float]


def true_poses(diagram: Diagram, context) -> dict[str, np.ndarray]:
    """Ground truth for a perception Diagram at ``context`` (its root context): X_WS, X_WP (and X_WO), and the
    cameras' X_WL, X_WR of the images shown, as 4x4 arrays (m)."""
    cell = diagram.GetSubsystemByName("station")
    plant = cell.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    models = cell_models(cell)
    out = {}
    for key, body, instance in (("X_WS", "back_shell", models.shell), ("X_WP", "phone_body", models.phone)):
        out[key] = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(body, instance)).GetAsMatrix4()
    if models.target is not None or cell.HasSubsystemNamed("moving_target"):
        out["X_WO"] = target_pose(diagram, context).GetAsMatrix4()
    for key in ("X_WL", "X_WR"):
        out[key] = diagram.GetOutputPort(f"camera.{key}").Eval(context).GetAsMatrix4()
    return out


def make_perception_diagram(scenario: Scenario, *, calibration=None, latency_s: float = DEFAULT_LATENCY_S,
                            refine: bool = True, meshcat: Meshcat | None = None) -> Diagram:
    """The station of ``scenario`` at rest, with perception on its cameras (see the module docstring for the ports).

    Args:
        scenario: a validated Scenario.
        calibration, latency_s, refine: see :func:`add_perception`.
        meshcat: passed to the cell.

    Returns:
        A Diagram named "perception_cell" whose subsystems are "station", "hold_pose" and those of
        :func:`add_perception`.
    """
    builder = DiagramBuilder()
    cell = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    systems = add_perception(builder, cell, scenario, calibration=calibration, latency_s=latency_s, refine=refine)
    hold_start_pose(builder, cell, scenario)
    export_outputs_of(builder, cell)
    for part, est, frame in (("shell", systems.shell_pose, "S"), ("phone", systems.phone_pose, "P")):
        builder.ExportOutput(est.pose_output_port(), f"perception.X_L{frame}_hat")
        builder.ExportOutput(est.world_pose_output_port(), f"perception.X_W{frame}_hat")
        builder.ExportOutput(est.valid_output_port(), f"perception.{part}_valid")
    if systems.target_pose is not None:
        builder.ExportOutput(systems.target_pose.X_CO_hat_output_port(), "perception.X_LO_hat")
        builder.ExportOutput(systems.target_pose.X_WO_hat_output_port(), "perception.X_WO_hat")
        builder.ExportOutput(systems.target_pose.valid_output_port(), "perception.target_valid")
    for side, extractor in (("left", systems.left_features), ("right", systems.right_features)):
        for target in extractor.targets:
            builder.ExportOutput(extractor.uv_px_output_port(target), f"perception.{side}.{target}_uv_px")
            builder.ExportOutput(extractor.visible_output_port(target), f"perception.{side}.{target}_visible")
    diagram = builder.Build()
    diagram.set_name("perception_cell")
    return diagram
