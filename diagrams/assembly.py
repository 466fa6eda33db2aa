"""The assembly Diagram: the station, perception on its cameras, and the Supervisor fed by the estimates.

Task "look_then_move" (seed 000's open loop, eq 23): the shell's and phone's stereo poses, taken to the world
through the camera pose the controller believes, become the Supervisor's X_WS and X_WP. The approach follows
the shell's estimate; every later target is computed once when its phase begins (look, then move). The grasp
X_SG measured at the lift comes from the same estimates, so a calibration error moves the place target. The
controllers believe the calibration of :func:`eyehand.diagrams.beliefs.believed_calibration` (the truth with
``scenario.calibration_error``), while the simulator keeps the truth.

Exported ports: all of the station's outputs under their names; task "look_and_move" then adds ``ibvs.error``,
``ibvs.converged``, ``ibvs.holding_still``, ``ibvs.stage`` (the IbvsController's outputs; with ``servo_law``
"pbvs_pi" instead ``pbvs.error``, ``pbvs.holding_still`` of the VisualServoController and ``pbvs.converged``,
``pbvs.stage`` of the SightPoseEstimator); both then add
``perception.shell_valid``, ``perception.X_WS_hat``, ``perception.phone_valid``, ``perception.X_WP_hat`` (the
planner's believed world poses) and ``look_then_move.u_grasp``, ``look_then_move.u_place`` (eq 23's u).
"""

from __future__ import annotations

import dataclasses as dc

from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, PortDataType
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, ZeroOrderHold

from eyehand.diagrams.beliefs import believed_calibration
from eyehand.diagrams.perception import DEFAULT_LATENCY_S, add_perception
from eyehand.diagrams.scenario import Scenario, pose
from eyehand.diagrams.station import (
    camera_mounting,
    cell_models,
    command_by_pose,
    command_by_twist,
    export_outputs_of,
    make_station,
    suction_off,
)
from eyehand.systems.perception.relative_pose import RelativePose
from eyehand.systems.perception.sight_pose_estimator import SightPoseEstimator
from eyehand.systems.servo.ibvs_controller import IbvsController
from eyehand.systems.servo.ibvs_eye_in_hand_controller import SIGHT_TARGETS, IbvsEyeInHandController
from eyehand.systems.servo.pose_goal import PoseGoal
from eyehand.systems.servo.visual_servo_controller import VisualServoController
from eyehand.systems.task.kinematic_target_planner import KinematicTargetPlanner
from eyehand.systems.task.look_then_move_planner import LookThenMovePlanner
from eyehand.systems.task.supervisor import X_SG_GRASP, Supervisor
from eyehand.vision.parts import X_PS_SEATED
from eyehand.vision.servo.laws import PbvsPiLaw

PBVS_V_MAX, PBVS_W_MAX = 0.2, 0.8  # seed 001's tracking loop: the PI law's and the twist's limits (m/s, rad/s)


def make_assembly_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None, calibration=None) -> Diagram:
    """Builds the look-then-move assembly Diagram of ``scenario`` (task "look_then_move").

    Args:
        scenario: a validated Scenario with task "look_then_move" and the cameras enabled.
        meshcat: passed to the station.
        calibration: the stereo calibration perception uses; default the scenario's believed one (the exact
            calibration perturbed by ``scenario.calibration_error``, see eyehand.diagrams.beliefs).

    Returns:
        A Diagram named "assembly" with subsystem "station" and the perception systems.
    """
    if scenario.task not in ("look_then_move", "look_and_move"):
        raise ValueError(f"task: make_assembly_diagram builds 'look_then_move' or 'look_and_move' "
                         f"(got {scenario.task!r})")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    rig, X_PL_believed, _ = believed_calibration(station, scenario)
    rig = calibration or rig
    closed_loop = scenario.task == "look_and_move"
    period = 1.0 / scenario.cameras.fps
    if scenario.cameras.mounting == "eye_to_hand":
        X_WL_believed, hand_eye = X_PL_believed, {"X_WL": X_PL_believed}
        believed = builder.AddNamedSystem("believed_X_WL", ConstantValueSource(AbstractValue.Make(X_WL_believed)))
        X_WL_port = believed.get_output_port()
    else:
        hand_eye = {"X_GL": tool_to_camera(station, X_PL_believed)}
        X_WL_port = None  # the estimators' own world outputs then use the camera's pose; the planner's do not
    eye_to_hand = scenario.cameras.mounting == "eye_to_hand"
    perception = add_perception(builder, station, scenario, calibration=rig, X_WL_port=X_WL_port,
                                marks=closed_loop and eye_to_hand, sight=closed_loop and not eye_to_hand)
    planner = builder.AddNamedSystem("look_then_move", LookThenMovePlanner(
        mounting=scenario.cameras.mounting, X_SG_grasp=X_SG_GRASP, period_s=period, offset_s=2 * DEFAULT_LATENCY_S,
        look_until_s=scenario.supervisor.look_time, **hand_eye))
    builder.Connect(perception.shell_pose.X_LS_hat_output_port(), planner.X_LS_hat_input_port())
    builder.Connect(perception.shell_pose.valid_output_port(), planner.shell_valid_input_port())
    builder.Connect(perception.phone_pose.X_LP_hat_output_port(), planner.X_LP_hat_input_port())
    builder.Connect(perception.phone_pose.valid_output_port(), planner.phone_valid_input_port())
    builder.Connect(station.GetOutputPort("arm.X_WG"), planner.X_WG_input_port())
    supervisor = add_supervisor(builder, station, scenario)
    builder.Connect(planner.X_WS_hat_output_port(), supervisor.X_WS_input_port())
    builder.Connect(planner.X_WP_hat_output_port(), supervisor.X_WP_input_port())
    builder.Connect(planner.shell_valid_output_port(), supervisor.X_WS_valid_input_port())
    builder.Connect(planner.phone_valid_output_port(), supervisor.X_WP_valid_input_port())
    if closed_loop:
        o = scenario.ibvs
        if eye_to_hand:
            servo = _add_eye_to_hand_servo(builder, station, scenario, perception, rig, X_WL_believed, period)
        elif scenario.servo_law == "pbvs_pi":
            servo = None
            _add_eye_in_hand_pbvs(builder, station, supervisor, scenario, perception, rig, hand_eye["X_GL"], period)
        else:
            servo = builder.AddNamedSystem("ibvs", IbvsEyeInHandController(
                rig=rig, X_GL=hand_eye["X_GL"], period_s=period, offset_s=2 * DEFAULT_LATENCY_S, gain=o.gain,
                interaction=o.interaction, hover_m=o.hover_m, probe_m=o.probe_m, tol_px=o.tol_px, v_max=o.v_max,
                w_max=o.w_max, pick_v_max=o.pick_v_max, approach_m=scenario.supervisor.approach_height))
            _connect_sight_inputs(builder, perception, servo)
        if servo is not None:
            builder.Connect(station.GetOutputPort("arm.X_WG"), servo.X_WG_input_port())
            builder.Connect(supervisor.servo_enable_output_port(), servo.enable_input_port())
            builder.Connect(servo.V_WG_command_output_port(), station.GetInputPort("arm.V_WG_command"))
            builder.Connect(servo.converged_output_port(), supervisor.servo_converged_input_port())
            builder.Connect(servo.lost_output_port(), supervisor.servo_lost_input_port())
            for name in ("error", "converged", "holding_still", "stage"):
                builder.ExportOutput(servo.GetOutputPort(name), f"ibvs.{name}")
    for part, est, frame in (("shell", perception.shell_pose, "S"), ("phone", perception.phone_pose, "P")):
        builder.ExportOutput(est.valid_output_port(), f"perception.{part}_valid")
        builder.ExportOutput(getattr(planner, f"X_W{frame}_hat_output_port")(), f"perception.X_W{frame}_hat")
    builder.ExportOutput(planner.u_grasp_output_port(), "look_then_move.u_grasp")
    builder.ExportOutput(planner.u_place_output_port(), "look_then_move.u_place")
    diagram = builder.Build()
    diagram.set_name("assembly")
    return diagram


def make_truth_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Task "pick_place_truth": the Supervisor picks and places the shell on the true poses of the shell and phone.

    Exported ports: the station's outputs and ``supervisor.phase``."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    supervisor = add_supervisor(builder, station, scenario)
    builder.Connect(station.GetOutputPort("shell.X_WS"), supervisor.X_WS_input_port())
    builder.Connect(station.GetOutputPort("phone.X_WP"), supervisor.X_WP_input_port())
    for port in (supervisor.X_WS_valid_input_port(), supervisor.X_WP_valid_input_port()):
        seen = builder.AddNamedSystem(f"{port.get_name()}_truth", ConstantVectorSource([1.0]))  # always there
        builder.Connect(seen.get_output_port(), port)
    diagram = builder.Build()
    diagram.set_name("pick_place_truth")
    return diagram


def add_supervisor(builder: DiagramBuilder, station: Diagram, scenario: Scenario) -> Supervisor:
    """Adds the Supervisor of a pick-and-place task and wires it to ``station``: the tool pose and suction
    commands, and with task "look_and_move" the switch to the place servo's twist (the servo's own ports are
    the caller's). Exports the station's outputs, ``supervisor.phase`` and, with "look_and_move",
    ``supervisor.servo_enable``. The caller connects the believed poses X_WS, X_WP and their valid flags."""
    params = scenario.supervisor
    if scenario.task in ("look_then_move", "look_and_move"):  # X_WS from one look (LookThenMovePlanner)
        params = dc.replace(params, grasp_at_seal=True)
    if scenario.task == "look_and_move":  # the align phase is the place servo, hovering ibvs.hover_m up
        params = dc.replace(params, servo_place=True, servo_pick=True, align_height=scenario.ibvs.hover_m,
                            probe_height=scenario.ibvs.probe_m)
    supervisor = builder.AddNamedSystem("supervisor", Supervisor(X_PS_seated=RigidTransform(X_PS_SEATED),
                                                                 params=params))
    builder.Connect(station.GetOutputPort("arm.X_WG"), supervisor.X_WG_input_port())
    builder.Connect(station.GetOutputPort("suction.status"), supervisor.suction_status_input_port())
    builder.Connect(supervisor.X_WG_command_output_port(), station.GetInputPort("arm.X_WG_command"))
    builder.Connect(supervisor.suction_command_output_port(), station.GetInputPort("suction.command"))
    export_outputs_of(builder, station)
    builder.ExportOutput(supervisor.phase_output_port(), "supervisor.phase")
    if scenario.task == "look_and_move":
        builder.Connect(supervisor.twist_active_output_port(), station.GetInputPort("arm.twist_active"))
        builder.ExportOutput(supervisor.servo_enable_output_port(), "supervisor.servo_enable")
    else:
        command_by_pose(builder, station)
    return supervisor


def _add_eye_to_hand_servo(builder, station, scenario, perception, rig, X_WL_believed, period) -> IbvsController:
    """The eye-to-hand IbvsController, fed the marks, the cup and the latched phone and shell."""
    o = scenario.ibvs
    servo = builder.AddNamedSystem("ibvs", IbvsController(
        rig=rig, X_WL=X_WL_believed, period_s=period, offset_s=2 * DEFAULT_LATENCY_S, gain=o.gain,
        interaction=o.interaction, scheme=o.scheme, hover_m=o.hover_m, tol_px=o.tol_px, stage_px=o.stage_px,
        v_max=o.v_max, w_max=o.w_max, latch_until_s=scenario.supervisor.look_time,
        approach_m=scenario.supervisor.approach_height, probe_m=o.probe_m))
    for side, extractor in (("left", perception.left_features), ("right", perception.right_features)):
        builder.Connect(extractor.uv_px_output_port("marks"), servo.marks_uv_px_input_port(side))
        builder.Connect(extractor.visible_output_port("marks"), servo.marks_visible_input_port(side))
        builder.Connect(extractor.uv_px_output_port("cup"), servo.cup_uv_px_input_port(side))
        builder.Connect(extractor.uv_px_output_port("phone"), servo.phone_uv_px_input_port(side))
        builder.Connect(extractor.visible_output_port("cup"), servo.cup_visible_input_port(side))
    builder.Connect(perception.shell_pose.X_LS_hat_output_port(), servo.X_LS_hat_input_port())
    builder.Connect(perception.shell_pose.valid_output_port(), servo.shell_valid_input_port())
    builder.Connect(perception.phone_pose.X_LP_hat_output_port(), servo.X_LP_hat_input_port())
    builder.Connect(perception.phone_pose.valid_output_port(), servo.phone_valid_input_port())
    return servo


def _connect_sight_inputs(builder, perception, system) -> None:
    """Both cameras' SIGHT_TARGETS features and the shell's outline pose into an eye-in-hand servo
    (IbvsEyeInHandController or SightPoseEstimator)."""
    for side, extractor in (("left", perception.left_features), ("right", perception.right_features)):
        for target in SIGHT_TARGETS:
            builder.Connect(extractor.uv_px_output_port(target), system.uv_px_input_port(target, side))
            builder.Connect(extractor.visible_output_port(target), system.visible_input_port(target, side))
    builder.Connect(perception.shell_pose.X_LS_hat_output_port(), system.X_LS_hat_input_port())
    builder.Connect(perception.shell_pose.valid_output_port(), system.shell_valid_input_port())


def _add_eye_in_hand_pbvs(builder, station, supervisor, scenario, perception, rig, X_GL, period) -> None:
    """Seed 001's PI law for the eye-in-hand pick and place (``servo_law`` "pbvs_pi"): the SightPoseEstimator's
    pose and goal in L, 1 ms after the features, made a PoseTask (PoseGoal) for the VisualServoController
    running the PbvsPiLaw, 1 ms later."""
    o = scenario.ibvs
    estimator = builder.AddNamedSystem("sight_pose", SightPoseEstimator(
        rig=rig, X_GL=X_GL, period_s=period, offset_s=DEFAULT_LATENCY_S, hover_m=o.hover_m, probe_m=o.probe_m,
        approach_m=scenario.supervisor.approach_height, pick_probe_m=scenario.supervisor.pick_probe_height))
    _connect_sight_inputs(builder, perception, estimator)
    goal = builder.AddNamedSystem("pbvs_goal", PoseGoal(X_CO_desired=RigidTransform(), goal_input=True))
    law = PbvsPiLaw(Kp=scenario.pbvs_kp, Ki=scenario.pbvs_ki, period=period, v_max=o.v_max, w_max=o.w_max)
    controller = builder.AddNamedSystem("pbvs", VisualServoController(
        law, X_GC=X_GL, period_s=period, offset_s=2 * DEFAULT_LATENCY_S, v_max=o.v_max, w_max=o.w_max,
        switchable=True))
    for name in ("X_LO_hat", "X_LO_desired", "valid"):
        target = {"X_LO_hat": "X_CO_hat", "X_LO_desired": "X_CO_desired"}.get(name, name)
        builder.Connect(estimator.GetOutputPort(name), goal.GetInputPort(target))
    builder.Connect(estimator.GetOutputPort("active"), controller.active_input_port())
    builder.Connect(goal.task_output_port(), controller.task_input_port())
    builder.Connect(station.GetOutputPort("arm.X_WG"), estimator.X_WG_input_port())
    builder.Connect(station.GetOutputPort("arm.X_WG"), controller.X_WG_input_port())
    builder.Connect(supervisor.servo_enable_output_port(), estimator.enable_input_port())
    builder.Connect(controller.V_WG_command_output_port(), station.GetInputPort("arm.V_WG_command"))
    builder.Connect(estimator.converged_output_port(), supervisor.servo_converged_input_port())
    builder.Connect(estimator.lost_output_port(), supervisor.servo_lost_input_port())
    builder.ExportOutput(controller.error_output_port(), "pbvs.error")
    builder.ExportOutput(controller.holding_still_output_port(), "pbvs.holding_still")
    builder.ExportOutput(estimator.converged_output_port(), "pbvs.converged")
    builder.ExportOutput(estimator.stage_output_port(), "pbvs.stage")
    builder.ExportOutput(estimator.goal_kept_output_port(), "servo.goal_kept")


def make_pbvs_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None, exact_feedback: bool = False) -> Diagram:
    """Seed 001's loop (task "pbvs_track"): the dot target's planar pose from the left camera, the PI law in
    the camera frame, the tool twist to the continuous inner loop. The controller believes the calibration of
    :func:`eyehand.diagrams.beliefs.believed_calibration` (X_GL and the left camera's intrinsics), exact unless
    ``scenario.calibration_error`` says otherwise.

    Exported ports: the station's outputs, and ``pbvs.error`` ([p; theta u] of the target in C, m and rad),
    ``pbvs.converged`` (1 within 0.5 mm and 0.5 deg of the goal), ``pbvs.holding_still`` (1 while the target is
    not seen), ``perception.X_LO_hat``, ``perception.target_valid``.

    With ``exact_feedback`` the controller reads the target's true pose in the camera (RelativePose, sampled at
    the capture instants and delayed by ``cameras.delay_frames``, as the estimate would be) instead of the
    planar pose estimate: for analysing the loop apart from the estimate's noise (eyehand.diagrams.analysis).
    The perception systems still run, for the exported ports.
    """
    if scenario.task != "pbvs_track":
        raise ValueError(f"task: make_pbvs_diagram builds 'pbvs_track' (got {scenario.task!r})")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    # The controller believes the calibration of eyehand.diagrams.beliefs: the truth with calibration_error.
    rig, X_EL_believed, _ = believed_calibration(station, scenario)
    perception = add_perception(builder, station, scenario, calibration=rig)
    X_GL = tool_to_camera(station, X_EL_believed)
    period = 1.0 / scenario.cameras.fps
    goal = builder.AddNamedSystem("pbvs_goal", PoseGoal(X_CO_desired=pose(scenario.X_CO_desired)))
    law = PbvsPiLaw(Kp=scenario.pbvs_kp, Ki=scenario.pbvs_ki, period=period, v_max=PBVS_V_MAX, w_max=PBVS_W_MAX,
                    predictor=None if scenario.pbvs_predictor is None else (scenario.pbvs_predictor.alpha,
                                                                            scenario.pbvs_predictor.beta))
    controller = builder.AddNamedSystem("pbvs", VisualServoController(
        law, X_GC=X_GL, period_s=period, offset_s=2 * DEFAULT_LATENCY_S, v_max=PBVS_V_MAX, w_max=PBVS_W_MAX))
    builder.Connect(goal.task_output_port(), controller.task_input_port())
    if exact_feedback:
        if scenario.target_motion is not None:
            raise ValueError("target_motion: exact_feedback reads the target's body in the plant; a moving target "
                             "is not one (leave target_motion out to analyse the loop)")
        plant = station.GetSubsystemByName("plant")
        models = cell_models(station)
        flange = plant.GetFrameByName("flange", models.arm).body()
        _, X_BL, _ = camera_mounting(plant, station.GetSubsystemByName("scene_graph"), models, scenario)
        truth = builder.AddNamedSystem("exact_X_LO", RelativePose(
            body_A=flange.index(), X_AC=X_BL, body_B=plant.GetBodyByName("dot_target", models.target).index()))
        builder.Connect(station.GetOutputPort("plant.body_poses"), truth.body_poses_input_port())
        # Sampled at the capture instants, then held back by the camera's delay (a chain of holds at the camera
        # period: each samples the one before it, as it was, one frame later).
        held = add_camera_holds(builder, truth.X_CB_output_port(), name="exact_hold", period=period,
                                delay_frames=scenario.cameras.delay_frames)
        one = builder.AddNamedSystem("exact_valid", ConstantVectorSource([1.0]))
        builder.Connect(held, goal.X_CO_hat_input_port())
        builder.Connect(one.get_output_port(), goal.valid_input_port())
    else:
        builder.Connect(perception.target_pose.X_CO_hat_output_port(), goal.X_CO_hat_input_port())
        builder.Connect(perception.target_pose.valid_output_port(), goal.valid_input_port())
    builder.Connect(station.GetOutputPort("arm.X_WG"), controller.X_WG_input_port())
    builder.Connect(controller.V_WG_command_output_port(), station.GetInputPort("arm.V_WG_command"))
    command_by_twist(builder, station)
    suction_off(builder, station)
    export_outputs_of(builder, station)
    builder.ExportOutput(controller.error_output_port(), "pbvs.error")
    builder.ExportOutput(controller.converged_output_port(), "pbvs.converged")
    builder.ExportOutput(controller.holding_still_output_port(), "pbvs.holding_still")
    builder.ExportOutput(perception.target_pose.X_CO_hat_output_port(), "perception.X_LO_hat")
    builder.ExportOutput(perception.target_pose.valid_output_port(), "perception.target_valid")
    diagram = builder.Build()
    diagram.set_name("pbvs")
    return diagram


def make_target_look_then_move_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Seed 001's "kinematics alone" (task "target_look_then_move"), the approach its PI control is compared
    with: the dot target's planar pose from the left camera during the look (``supervisor.look_time``), taken
    through the believed eye-hand relation X_GL (:func:`eyehand.diagrams.beliefs.believed_calibration`) to the
    tool pose that would put the target at ``X_CO_desired``; the InnerLoop in pose mode then moves there, open
    loop (KinematicTargetPlanner).

    Exported ports: the station's outputs, and ``kinematic.X_WG_command`` (the tool pose commanded),
    ``kinematic.looked`` (1 once the look gave it), ``perception.X_LO_hat``, ``perception.target_valid``.
    """
    if scenario.task != "target_look_then_move":
        raise ValueError(f"task: make_target_look_then_move_diagram builds 'target_look_then_move' "
                         f"(got {scenario.task!r})")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(scenario, meshcat=meshcat))
    rig, X_EL_believed, _ = believed_calibration(station, scenario)
    perception = add_perception(builder, station, scenario, calibration=rig)
    planner = builder.AddNamedSystem("kinematic", KinematicTargetPlanner(
        X_CO_desired=pose(scenario.X_CO_desired), X_GC=tool_to_camera(station, X_EL_believed),
        period_s=1.0 / scenario.cameras.fps, offset_s=2 * DEFAULT_LATENCY_S,
        look_until_s=scenario.supervisor.look_time))
    builder.Connect(perception.target_pose.X_CO_hat_output_port(), planner.X_CO_hat_input_port())
    builder.Connect(perception.target_pose.valid_output_port(), planner.valid_input_port())
    builder.Connect(station.GetOutputPort("arm.X_WG"), planner.X_WG_input_port())
    builder.Connect(planner.X_WG_command_output_port(), station.GetInputPort("arm.X_WG_command"))
    command_by_pose(builder, station)
    suction_off(builder, station)
    export_outputs_of(builder, station)
    builder.ExportOutput(planner.X_WG_command_output_port(), "kinematic.X_WG_command")
    builder.ExportOutput(planner.looked_output_port(), "kinematic.looked")
    builder.ExportOutput(perception.target_pose.X_CO_hat_output_port(), "perception.X_LO_hat")
    builder.ExportOutput(perception.target_pose.valid_output_port(), "perception.target_valid")
    diagram = builder.Build()
    diagram.set_name("target_look_then_move")
    return diagram


def add_camera_holds(builder: DiagramBuilder, port, *, name: str, period: float, delay_frames: int):
    """``port``'s value as an exact measurement would reach a controller through the camera: sampled at the
    captures (k T) by a zero-order hold, then held back ``delay_frames`` more frames by one hold per frame (each
    samples the one before it, as it was, one frame later). The holds are named ``{name}_0``, ``{name}_1``, ...;
    returns the last one's output port. (See :func:`start_camera_holds`.)"""
    held = port
    for k in range(1 + delay_frames):
        if port.get_data_type() == PortDataType.kVectorValued:
            hold = ZeroOrderHold(period, port.size())
        else:
            hold = ZeroOrderHold(period, port.Allocate())
        builder.AddNamedSystem(f"{name}_{k}", hold)
        builder.Connect(held, hold.get_input_port())
        held = hold.get_output_port()
    return held


def start_camera_holds(diagram: Diagram, context, port, *, name: str, delay_frames: int) -> None:
    """Fills the holds of :func:`add_camera_holds` with ``port``'s present value (``context`` the root context),
    like a camera that has been running, so that the first samples are not zeros."""
    value = port.Eval(port.get_system().GetMyContextFromRoot(context))
    for k in range(1 + delay_frames):
        hold = diagram.GetSubsystemByName(f"{name}_{k}")
        hold_context = hold.GetMyMutableContextFromRoot(context)
        if hold.get_input_port().get_data_type() == PortDataType.kVectorValued:
            hold_context.get_mutable_discrete_state_vector().SetFromVector(value)
        else:
            hold_context.get_mutable_abstract_state(0).set_value(value)


def tool_to_camera(station: Diagram, X_BL: RigidTransform) -> RigidTransform:
    """X_GL of an eye-in-hand camera mounted at X_BL on the flange body B (the cup is welded to the flange)."""
    plant = station.GetSubsystemByName("plant")
    models = cell_models(station)
    flange = plant.GetFrameByName("flange", models.arm)
    X_BG = plant.CalcRelativeTransform(plant.CreateDefaultContext(), flange.body().body_frame(),
                                       plant.GetFrameByName("G", models.cup))
    return X_BG.inverse() @ X_BL
