"""Ground truth of a cell at one instant: what each camera should see, computed from the plant's poses."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, Diagram

from eyehand.diagrams.station import cell_models, station_of
from eyehand.vision import parts
from eyehand.vision.camera_model import project_points, transform_points


def part_poses(diagram: Diagram, context: Context) -> dict[str, np.ndarray]:
    """Poses X_WS (shell), X_WP (phone) and, when present, X_WO (target), X_WK (board) as 4x4 arrays: the plant's
    bodies (a moving target is not one; :func:`eyehand.diagrams.station.target_pose` gives its pose)."""
    plant = station_of(diagram).GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    models = cell_models(diagram)
    names = {"X_WS": ("back_shell", models.shell), "X_WP": ("phone_body", models.phone),
             "X_WO": ("dot_target", models.target), "X_WK": ("chessboard", models.board)}
    poses = {}
    for key, (body, instance) in names.items():
        if instance is not None:
            X = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(body, instance))
            poses[key] = X.GetAsMatrix4()
    return poses


def camera_truth(diagram: Diagram, context: Context) -> dict[str, dict]:
    """For "left" and "right": K, dist [q1, q2], X_WC (4x4) of the images shown, projected outlines and the shell's
    servo marks (``shell_marks_px``).

    The corner pixels (4 x 2, OpenCV convention, lens distortion included) are those of the parts at the
    capture time of the images shown, in the order of :func:`eyehand.vision.parts.outline_corners`. They are
    exact for a capture made at ``context``'s time (delay 0, just after a capture), which is how
    ``eyehand snapshot`` uses them.
    """
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    camera_context = camera.GetMyContextFromRoot(context)
    i = camera.intrinsics
    poses = part_poses(diagram, context)
    truth = {}
    for side, port in (("left", camera.X_WL_output_port()), ("right", camera.X_WR_output_port())):
        X_WC = port.Eval(camera_context).GetAsMatrix4()
        X_CW = np.linalg.inv(X_WC)
        entry = {"K": i.K.tolist(), "dist": [i.q1, i.q2], "X_WC": X_WC.tolist(),
                 "width": i.width, "height": i.height}
        for name, key, corners in (("shell", "X_WS", parts.shell_corners()),
                                   ("phone", "X_WP", parts.phone_corners())):
            p_CQ = transform_points(X_CW @ poses[key], corners)
            entry[f"{name}_corners_px"] = project_points(p_CQ, i.K, i.dist).tolist()
        p_CM = transform_points(X_CW @ poses["X_WS"], parts.shell_marks())
        entry["shell_marks_px"] = project_points(p_CM, i.K, i.dist).tolist()
        truth[side] = entry
    return truth
