"""The canonical visual servoing cases on the arm: the free-flying camera's cases (eyehand.vision.servo.free_camera)
run by the PA-10-like arm of seed 001, its eye-in-hand camera and the nine-dot target, from rendered images.

The target's four edge-midpoint dots, (0, +-p) and (+-p, 0) with p = 40 mm, form a square of half-side
a = p / sqrt(2) turned 45 deg. ViSP's case (a 0.2 m square, from cMo = (0.15, -0.1, 1.0 m; theta u = 10, -10,
50 deg) to (0, 0, 0.75 m)) is scaled by s = a / 0.1 = 0.283: translations shrink by s, rotations stay, so every
image point (x = X / Z) is the same as ViSP's and the free camera would take exactly its 191 samples. The
square's frame Q (ViSP's object frame: z into the plate) is our target O turned: X_OQ = [Rz(45 deg) Rx(180 deg)].

On the arm the loop is the project's: the StereoCamera's left image at 25 Hz, the FeatureExtractor's dots, the
PlanarPoseEstimator (for the current depths Z), the VisualServoController running IbvsLaw (u = -k L+ e, gain 0.5) or
PbvsPiLaw (Ki = 0: v = k e, the free camera's PBVS), the tool twist to the InnerLoop and the discrete plant. The
camera no longer moves by exactly the twist commanded: the inner loop lags it, the arm's joint limits bound it, and
the image is rendered and measured. A run stops when ||e||^2 < 1e-4 (the free camera's test), when the target leaves
the view for good, or at its time limit. """

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from eyehand.diagrams.analysis import goal_tool_pose
from eyehand.diagrams.assembly import make_pbvs_diagram, tool_to_camera
from eyehand.diagrams.beliefs import believed_calibration
from eyehand.diagrams.perception import DEFAULT_LATENCY_S, add_perception
from eyehand.diagrams.scenario import Scenario, load_scenario, pose
from eyehand.diagrams.station import (
    camera_mounting,
    cell_models,
    command_by_twist,
    export_outputs_of,
    make_simulator,
    make_station,
    suction_off,
)
from eyehand.systems.servo.point_goal import PointGoal
from eyehand.systems.servo.visual_servo_controller import VisualServoController
from eyehand.vision import parts
from eyehand.vision.features.detect import dot_target_points
from eyehand.vision.servo.free_camera import ServoRun
from eyehand.vision.servo.laws import IbvsLaw

SQUARE_DOTS = (1, 3, 5, 7)  # the used dots (0, -p), (-p, 0), (p, 0), (0, p): a square turned 45 deg
SCALE = parts.DOT_PITCH / np.sqrt(2) / 0.1  # our square's half-side over ViSP's
X_OQ = RigidTransform(RotationMatrix.MakeZRotation(np.pi / 4) @ RotationMatrix.MakeXRotation(np.pi))
FPS, GAIN, THRESHOLD = 25.0, 0.5, 1e-4


def scaled(X_QC_visp: np.ndarray) -> np.ndarray:
    """A ViSP-case pose of the target in the camera (cMo, 4 x 4, the 0.2 m square) scaled to our square."""
    X = np.array(X_QC_visp, float)
    X[:3, 3] *= SCALE
    return X


def _scenario(X_CQ_start: np.ndarray, X_CQ_goal: np.ndarray, t_max: float) -> Scenario:
    """seed001-pbvs at 25 Hz with the tool placed so that the left camera sees the square at X_CQ_start, the
    square's goal X_CQ_goal as its X_CO_desired, and the PBVS gains of the free camera's law (Kp = k, Ki = 0)."""
    base = load_scenario("seed001-pbvs")
    base = dc.replace(base, cameras=dc.replace(base.cameras, fps=FPS), t_max=t_max, pbvs_kp=GAIN, pbvs_ki=0.0)
    start = dc.replace(base, X_CO_desired=Transform(RigidTransform(X_CQ_start) @ X_OQ.inverse()))
    return dc.replace(base, X_WG_start=Transform(goal_tool_pose(start)),
                      X_CO_desired=Transform(RigidTransform(X_CQ_goal) @ X_OQ.inverse())).validate()


def _diagram(scenario: Scenario, law: str, interaction: str):
    """(Diagram, prefix of its servo's exported ports, the servo): make_pbvs_diagram for PBVS; for IBVS the same
    cell and perception with the VisualServoController running the IbvsLaw on the square's dots (PointGoal)."""
    if law == "pbvs":
        diagram = make_pbvs_diagram(scenario)
        return diagram, "pbvs", diagram.GetSubsystemByName("pbvs")
    builder = DiagramBuilder()
    cell = builder.AddNamedSystem("station", make_station(scenario))
    rig, X_EL_believed, _ = believed_calibration(cell, scenario)
    perception = add_perception(builder, cell, scenario, calibration=rig)
    goal = builder.AddNamedSystem("servo_goal", PointGoal(
        K=rig.K_left, dist=rig.dist_left, num_points=len(dot_target_points()), points=SQUARE_DOTS,
        p_OQ=dot_target_points()[list(SQUARE_DOTS)], X_CO_desired=pose(scenario.X_CO_desired)))
    controller = builder.AddNamedSystem("servo", VisualServoController(
        IbvsLaw(num_points=len(SQUARE_DOTS), gain=GAIN, interaction=interaction),
        X_GC=tool_to_camera(cell, X_EL_believed), period_s=1.0 / scenario.cameras.fps,
        offset_s=2 * DEFAULT_LATENCY_S))
    builder.Connect(perception.left_features.dots_uv_px_output_port(), goal.uv_px_input_port())
    builder.Connect(perception.left_features.dots_visible_output_port(), goal.visible_input_port())
    builder.Connect(perception.target_pose.X_CO_hat_output_port(), goal.X_CO_hat_input_port())
    builder.Connect(perception.target_pose.valid_output_port(), goal.valid_input_port())
    builder.Connect(goal.task_output_port(), controller.task_input_port())
    builder.Connect(cell.GetOutputPort("arm.X_WG"), controller.X_WG_input_port())
    builder.Connect(controller.V_WG_command_output_port(), cell.GetInputPort("arm.V_WG_command"))
    command_by_twist(builder, cell)
    suction_off(builder, cell)
    export_outputs_of(builder, cell)
    builder.ExportOutput(controller.error_output_port(), "servo.error")
    builder.ExportOutput(controller.converged_output_port(), "servo.converged")
    builder.ExportOutput(controller.holding_still_output_port(), "servo.holding_still")
    return builder.Build(), "servo", controller


def servo_on_arm(X_CQ_start, X_CQ_goal, *, law: str = "ibvs", interaction: str = "current",
                 t_max: float = 12.0, lost_s: float = 1.0) -> ServoRun:
    """Runs one case on the arm (poses of the square in the camera, already scaled) and returns it sampled at
    the camera rate like the free camera's: the true X_CQ, the used points' normalised image positions (the
    controller's, for IBVS; the true projection for PBVS), the law's error, the commanded camera twist, and the
    first sample with ||e||^2 below the threshold (the run stops there), or None. A run whose controller holds
    for ``lost_s`` (the target out of view, or the arm unable to follow) stops too."""
    scenario = _scenario(np.asarray(X_CQ_start, float), np.asarray(X_CQ_goal, float), t_max)
    diagram, prefix, controller = _diagram(scenario, law, interaction)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    cell = diagram.GetSubsystemByName("station")
    plant = cell.GetSubsystemByName("plant")
    models = cell_models(cell)
    flange = plant.GetFrameByName("flange", models.arm).body()
    target = plant.GetBodyByName("dot_target", models.target)
    _, X_BL, _ = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), models, scenario)
    X_OQ_m = X_OQ.GetAsMatrix4()
    p_QS = (np.linalg.inv(X_OQ_m) @ np.column_stack([dot_target_points()[list(SQUARE_DOTS)], np.ones(4)]).T).T
    period = 1.0 / scenario.cameras.fps
    rows = {"X": [], "xy": [], "e": [], "V": []}
    converged, held = None, 0
    for k in range(int(round(t_max / period))):
        # Just after the controller's sample k (it runs 4 ms after each capture): its error and twist.
        simulator.AdvanceTo(k * period + 2 * DEFAULT_LATENCY_S + 1e-4)
        plant_context = plant.GetMyContextFromRoot(context)
        X_WC = plant.EvalBodyPoseInWorld(plant_context, flange) @ X_BL
        X_CQ = (X_WC.inverse() @ plant.EvalBodyPoseInWorld(plant_context, target)).GetAsMatrix4() @ X_OQ_m
        e = diagram.GetOutputPort(f"{prefix}.error").Eval(context).copy()
        holding = diagram.GetOutputPort(f"{prefix}.holding_still").Eval(context)[0] > 0.5
        held = held + 1 if holding else 0
        if held * period >= lost_s:
            break
        if holding:
            continue
        p = (X_CQ @ p_QS.T).T[:, :3]
        V_WG = controller.V_WG_command_output_port().Eval(controller.GetMyContextFromRoot(context))
        p_GC_W = X_WC.translation() - diagram.GetOutputPort("arm.X_WG").Eval(context).translation()
        R_CW = X_WC.rotation().inverse().matrix()
        rows["X"].append(X_CQ)
        rows["xy"].append(p[:, :2] / p[:, 2:])
        rows["e"].append(e)
        # The commanded twist of the camera, [v; w] in C: the tool's, moved from G to C.
        rows["V"].append(np.concatenate([R_CW @ (V_WG[3:] + np.cross(V_WG[:3], p_GC_W)), R_CW @ V_WG[:3]]))
        if k > 0 and float(e @ e) < THRESHOLD:
            converged = k  # samples from the first, as the free camera counts them
            break
    return ServoRun(np.array(rows["X"]), np.array(rows["xy"]), np.array(rows["e"]), np.array(rows["V"]), converged)
