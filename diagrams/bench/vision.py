"""``eyehand bench vision``: perception accuracy and cost on rendered frames of random poses.

For each configuration (eye-in-hand and eye-to-hand, 640x480 and 320x240; the dot target of seed 001 as an
extra one) the cell is built once; every trial then moves the shell and the phone on the table (x, y by up to
+-15 mm, yaw by up to +-15 deg, from a seeded generator) and the arm (every joint by up to +-0.02 rad, which moves
the eye-in-hand cameras), renders both cameras (StereoCamera's own capture: render, distortion, noise) and runs
the perception pipeline on the two images:

* features: the shell's and the phone's ordered corners in both images (``vision.features``);
* ``stereo``: seed 000's look-then-move pose from both images (``vision.stereo.stereo_rectangle_pose``);
* ``stereo_refined``: that pose refined by reprojection error in both images (``vision.stereo.stereo_part_pose``,
  what StereoPoseEstimator outputs);
* ``planar_closed_form``, ``planar_refined``: seed 001's closed form (eq 4-10) and its refinement, from the left
  camera alone, on the same corners (of the shell and of the phone), or in the target configuration on the
  target's eight used dots;
* ``opencv_ippe``: ``cv2.solvePnP(..., SOLVEPNP_IPPE)`` on the same points.

Errors are against the exact poses of the plant: position (mm) and rotation angle (deg) of the estimate in the
left camera frame. Statistics are over detected parts only; ``detection_rate`` is the fraction of parts (two per
trial; the target in its configuration) found in both images (the left one for the target). Times are medians
over the trials (ms): ``vision_ms_per_stereo_frame`` is features in both images plus the refined stereo pose of
both parts, run right after the frame's capture (as in the closed loop), ``render_ms_per_stereo_frame`` the
capture of both images, and ``vision_ms_per_stereo_frame_warm`` the same pipeline run again at once on the same
frame (its memory and the pipeline's code then in cache: what a loop over stored frames would measure).
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from eyehand.diagrams.perception import true_stereo_calibration
from eyehand.diagrams.scenario import Scenario, load_scenario
from eyehand.diagrams.station import cell_models, make_station
from eyehand.vision import parts
from eyehand.vision.features.detect import dot_target_points, find_features
from eyehand.vision.pose.planar import PlanarPoseError, planar_pose_closed_form, refine_planar_pose
from eyehand.vision.pose.stereo import StereoError, stereo_part_pose, stereo_rectangle_pose

CONFIGURATIONS = {
    "eye_in_hand_640": ("arm6-eye-in-hand", 640, 480),
    "eye_to_hand_640": ("arm6-eye-to-hand", 640, 480),
    "eye_in_hand_320": ("arm6-eye-in-hand", 320, 240),
    "eye_to_hand_320": ("arm6-eye-to-hand", 320, 240),
    "eye_in_hand_dots_640": ("pa10-eye-in-hand-dots", 640, 480),
}
METHODS = ("stereo", "stereo_refined", "planar_closed_form", "planar_refined", "opencv_ippe")
# Random pose spread of a trial: part translation (m) and yaw (rad) on the table, arm joints (rad).
PART_SHIFT_M = 0.015
PART_YAW_RAD = math.radians(15.0)
ARM_JOINT_RAD = 0.02


def bench_vision(out_dir, trials: int = 50, *, seed: int = 0, configurations=None) -> dict:
    """Runs the vision benchmark, writes ``out_dir/bench.json`` and prints a table.

    Args:
        out_dir: output directory (created if needed).
        trials: random rendered poses per configuration (the issue asks for at least 50).
        seed: seed of the pose generator (each configuration draws from its own stream).
        configurations: names among :data:`CONFIGURATIONS` (default all).

    Returns:
        The dict written to bench.json: configuration name -> {"trials", "detection_rate",
        "vision_ms_per_stereo_frame", "render_ms_per_stereo_frame", "features_ms_per_stereo_frame",
        "<method>_pos_err_mm_mean", "<method>_pos_err_mm_max", "<method>_rot_err_deg_mean",
        "<method>_rot_err_deg_max" for each method in :data:`METHODS`}; statistics without any detection are
        None.
    """
    if trials < 1:
        raise ValueError(f"trials: must be >= 1 (got {trials})")
    names = list(CONFIGURATIONS) if configurations is None else list(configurations)
    for name in names:
        if name not in CONFIGURATIONS:
            raise ValueError(f"configurations: unknown {name!r} (known: {', '.join(CONFIGURATIONS)})")
    results = {}
    for index, name in enumerate(names):
        scenario_name, width, height = CONFIGURATIONS[name]
        results[name] = _run_configuration(_scaled(load_scenario(scenario_name), width, height), trials,
                                           np.random.default_rng([seed, index]))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    print(format_table(results))
    print(f"wrote {out / 'bench.json'}")
    return results


def _scaled(scenario: Scenario, width: int, height: int) -> Scenario:
    """The scenario's cameras at another resolution (the same field of view and lens, rendered by VTK), with a
    free phone."""
    c = scenario.cameras
    s = width / c.width
    cameras = dc.replace(c, width=width, height=height, fx=c.fx * s, fy=c.fy * s, cx=(width - 1) / 2,
                         cy=(height - 1) / 2, renderer="vtk", enabled=True)
    # The phone is a free body here so that trials can move it (nothing is simulated).
    return dc.replace(scenario, cameras=cameras, phone_fixed=False).validate()


def _rotation_deg(A: np.ndarray, B: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))))


def _error(X_hat: np.ndarray, X: np.ndarray) -> tuple[float, float]:
    return 1e3 * float(np.linalg.norm(X_hat[:3, 3] - X[:3, 3])), _rotation_deg(X_hat, X)


def _planar(p_OQ, uv, K, dist, X_true, errors) -> None:
    """Seed 001's closed form, its refinement and OpenCV's IPPE on the same points."""
    try:
        closed = planar_pose_closed_form(p_OQ, uv, K, dist).X_CO
        refined = refine_planar_pose(closed, p_OQ, uv, K, dist).X_CO
    except PlanarPoseError:
        return
    ok, rvec, tvec = cv2.solvePnP(p_OQ, uv, K, np.array([dist[0], dist[1], 0.0, 0.0, 0.0]),
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return
    ippe = np.eye(4)
    ippe[:3, :3], ippe[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
    for method, X in (("planar_closed_form", closed), ("planar_refined", refined), ("opencv_ippe", ippe)):
        errors[method].append(_error(X, X_true))


def _timed_vision(left, right, rig, corners):
    """The timed pipeline: features in both images, then the refined stereo pose of both parts (what the
    StereoPoseEstimator runs). Returns both images' features, the refined poses X_LS by part, and the seconds
    taken by the features and by the whole."""
    start = time.perf_counter()
    f_L = find_features(left, rig.K_left, rig.dist_left, ("shell", "phone"))
    f_R = find_features(right, rig.K_right, rig.dist_right, ("shell", "phone"))
    middle = time.perf_counter()
    refined = {}
    for key in ("shell", "phone"):
        if f_L[key].all_visible and f_R[key].all_visible:
            try:
                refined[key] = stereo_part_pose(f_L[key].uv_px, f_R[key].uv_px, rig, corners[key]).X_LS
            except StereoError:
                pass
    end = time.perf_counter()
    return f_L, f_R, refined, (middle - start, end - start)


def _run_configuration(scenario: Scenario, trials: int, rng: np.random.Generator) -> dict:
    diagram = make_station(scenario)
    rig = true_stereo_calibration(diagram, scenario)
    context = diagram.CreateDefaultContext()
    plant = diagram.GetSubsystemByName("plant")
    camera = diagram.GetSubsystemByName("stereo_camera")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    camera_context = camera.GetMyMutableContextFromRoot(context)
    models = cell_models(diagram)
    bodies = {"shell": plant.GetBodyByName("back_shell", models.shell),
              "phone": plant.GetBodyByName("phone_body", models.phone)}
    X_W0 = {k: plant.EvalBodyPoseInWorld(plant_context, b) for k, b in bodies.items()}
    X_WO = None
    if models.target is not None:
        X_WO = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("dot_target", models.target))
    q0 = plant.GetPositions(plant_context, models.arm).copy()
    camera._capture(camera_context, camera_context.get_mutable_state())  # warm up the renderer
    corners = {"shell": parts.shell_corners(), "phone": parts.phone_corners()}
    # ... and the vision pipeline, whose compiled kernels load (or compile) on first use.
    _timed_vision(camera.left_image_output_port().Eval(camera_context).data,
                  camera.right_image_output_port().Eval(camera_context).data, rig, corners)
    K, dist = rig.K_left, rig.dist_left
    errors = {m: [] for m in METHODS}
    render_ms, vision_ms, features_ms, warm_ms = [], [], [], []
    found, attempts = 0, 0
    for _ in range(trials):
        for key, body in bodies.items():
            X = X_W0[key]
            dx, dy = rng.uniform(-PART_SHIFT_M, PART_SHIFT_M, 2)
            yaw = rng.uniform(-PART_YAW_RAD, PART_YAW_RAD)
            R = RollPitchYaw(0.0, 0.0, yaw).ToRotationMatrix() @ X.rotation()
            plant.SetFreeBodyPose(plant_context, body, RigidTransform(R, X.translation() + [dx, dy, 0.0]))
        plant.SetPositions(plant_context, models.arm, q0 + rng.uniform(-ARM_JOINT_RAD, ARM_JOINT_RAD, len(q0)))
        start = time.perf_counter()
        camera._capture(camera_context, camera_context.get_mutable_state())
        render_ms.append(1e3 * (time.perf_counter() - start))
        left = camera.left_image_output_port().Eval(camera_context).data
        right = camera.right_image_output_port().Eval(camera_context).data
        X_LW = camera.X_WL_output_port().Eval(camera_context).inverse()
        truth = {k: (X_LW @ plant.EvalBodyPoseInWorld(plant_context, b)).GetAsMatrix4() for k, b in bodies.items()}
        f_L, f_R, refined, seconds = _timed_vision(left, right, rig, corners)
        features_ms.append(1e3 * seconds[0])
        vision_ms.append(1e3 * seconds[1])
        # The same frame again at once: its memory and the pipeline's code now in cache.
        warm_ms.append(1e3 * _timed_vision(left, right, rig, corners)[3][1])
        # The seed method's own pose (untimed: stereo_part_pose refines it and keeps only the refined pose).
        stereo = {key: (stereo_rectangle_pose(f_L[key].uv_px, f_R[key].uv_px, rig).X_LS, X)
                  for key, X in refined.items()}

        for key in ("shell", "phone"):
            attempts += 1
            if key in stereo:
                found += 1
                errors["stereo"].append(_error(stereo[key][0], truth[key]))
                errors["stereo_refined"].append(_error(stereo[key][1], truth[key]))
                if X_WO is None:
                    _planar(corners[key], f_L[key].uv_px, K, dist, truth[key], errors)
        if X_WO is not None:
            attempts += 1
            dots = find_features(left, K, dist, ("dots",))["dots"]
            if dots.visible.sum() >= 4:
                found += 1
                _planar(dot_target_points()[dots.visible], dots.uv_px[dots.visible], K, dist,
                        (X_LW @ X_WO).GetAsMatrix4(), errors)
    row = {
        "trials": trials,
        "detection_rate": found / attempts,
        "vision_ms_per_stereo_frame": float(np.median(vision_ms)),
        "render_ms_per_stereo_frame": float(np.median(render_ms)),
        "features_ms_per_stereo_frame": float(np.median(features_ms)),
        "vision_ms_per_stereo_frame_warm": float(np.median(warm_ms)),
    }
    for method in METHODS:
        e = np.array(errors[method]).reshape(-1, 2)
        for i, what in enumerate(("pos_err_mm", "rot_err_deg")):
            row[f"{method}_{what}_mean"] = float(e[:, i].mean()) if len(e) else None
            row[f"{method}_{what}_max"] = float(e[:, i].max()) if len(e) else None
    return row


def format_table(results: dict) -> str:
    """The benchmark as a text table: one block of rows per configuration."""

    def number(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = [f"{'configuration':22s} {'trials':>6s} {'detect':>7s} {'vision ms':>9s} {'(warm)':>7s} {'render ms':>9s}",
             f"  {'method':20s} {'pos mm mean':>11s} {'max':>8s} {'rot deg mean':>12s} {'max':>8s}"]
    for name, row in results.items():
        lines.append(f"{name:22s} {row['trials']:6d} {row['detection_rate']:7.1%} "
                     f"{row['vision_ms_per_stereo_frame']:9.2f} {row['vision_ms_per_stereo_frame_warm']:7.2f} "
                     f"{row['render_ms_per_stereo_frame']:9.2f}")
        for method in METHODS:
            if row[f"{method}_pos_err_mm_mean"] is None:
                continue
            pos = (number(row[f"{method}_pos_err_mm_mean"], "11.3f"), number(row[f"{method}_pos_err_mm_max"], "8.3f"))
            rot = (number(row[f"{method}_rot_err_deg_mean"], "12.3f"), number(row[f"{method}_rot_err_deg_max"], "8.3f"))
            lines.append(f"  {method:20s} {pos[0]} {pos[1]} {rot[0]} {rot[1]}")
    return "\n".join(lines)
