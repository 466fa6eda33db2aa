"""The station: the cell's hardware as one Diagram, the same for every task.

The station holds a MultibodyPlant and SceneGraph with the arm (base A welded to the world), the suction cup
(tool frame G) welded to the flange E, the table, the phone body P and the back shell S (free bodies resting
on the table), the optional dot target O and chessboard K; a StereoCamera that renders the left and right
images when it captures; the continuous InnerLoop that turns a tool pose or twist command into joint torques;
the SuctionGripper; and the true poses of the parts. What commands it (a Supervisor, a visual servo, a
calibration procedure, your own controller) is the task's: :func:`eyehand.diagrams.tasks.make_task_diagram`
adds it on top, wired by these ports' names, which do not depend on the task (manipulation's hardware
station is the model).

Input ports:

=========================== ====================================================================
``arm.X_WG_command``        RigidTransform, the tool pose to go to (used while ``arm.twist_active`` is 0)
``arm.V_WG_command``        [w; v] of G in W (rad/s, m/s), the tool twist (used while ``arm.twist_active`` is 1)
``arm.twist_active``        [1] to follow the twist command, [0] the pose command
``suction.command``         [1] suction on, [0] off
=========================== ====================================================================

Output ports:

=========================== ====================================================================
``camera.left_image``       ImageRgba8U, left camera L (distorted, noisy, delayed as configured)
``camera.right_image``      ImageRgba8U, right camera R
``camera.X_WL``             RigidTransform, pose of L in W at capture time (m)
``camera.X_WR``             RigidTransform, pose of R in W at capture time (m)
``camera.frame_stamp``      [capture time (s), frame index] of the images shown
``plant.state``             full plant state [q; v]
``plant.body_poses``        poses of all bodies in W
``arm.state``               arm joint state [q (rad); v (rad/s)]
``arm.X_WG``                RigidTransform, measured tool pose (m)
``suction.status``          [sealed, gap (m), pull (N), tilt (rad), part index or -1]
``shell.X_WS``              RigidTransform, true pose of the back shell S in W (m)
``phone.X_WP``              RigidTransform, true pose of the phone body P in W (m)
``scene_graph.query_object`` QueryObject, for users adding their own sensors
=========================== ====================================================================

The camera ports are absent when ``cameras.enabled`` is false. With ``target_motion`` the dot target is not in
the plant: the subsystem "moving_target" (MovingTarget) draws it for SceneGraph along its path, and
:func:`target_pose` gives its true pose either way. Simulate with :func:`make_simulator`, which also switches
the weld constraint in the "weld" suction mode.
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
import os
import shutil
import subprocess

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    GeometryInstance,
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatVisualizer,
    RenderEngineGlParams,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
    kHasRenderEngineGl,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    DiscreteContactApproximation,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.solvers import Solve
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from eyehand.diagrams.scenario import Scenario, ScenarioError, pose
from eyehand.models import models_dir
from eyehand.systems.perception.body_pose import BodyPose
from eyehand.systems.perception.stereo_camera import CameraFaults, CameraIntrinsics, StereoCamera
from eyehand.systems.station.inner_loop import InnerLoop
from eyehand.systems.station.moving_target import MovingTarget
from eyehand.systems.station.suction_gripper import SuctionGripper, SuctionTarget
from eyehand.vision.parts import PHONE_SIZE, SHELL_SIZE, X_SG_GRASP

RENDERER_NAME = "eyehand_renderer"
SHELL_TARGET = 0  # the shell's index among the suction gripper's targets (suction.status[4] while it holds it)


@dc.dataclass(frozen=True)
class ArmModel:
    """An arm model file, and an IK seed near the configurations the cell uses (deg)."""

    file: str
    q_seed_deg: tuple[float, ...]


ARM_MODELS = {
    "arm6": ArmModel("arm6.sdf", (0.0, 35.0, 10.0, 0.0, 45.0, 0.0)),
    "pa10": ArmModel("pa10.sdf", (0.0, 19.0, 0.0, 113.0, 0.0, 48.0, 0.0)),
}


@dc.dataclass
class CellModels:
    """Model instances of the cell (used by the builder and by ground-truth helpers)."""

    arm: ModelInstanceIndex
    cup: ModelInstanceIndex
    table: ModelInstanceIndex
    phone: ModelInstanceIndex
    shell: ModelInstanceIndex
    target: ModelInstanceIndex | None
    board: ModelInstanceIndex | None


def choose_renderer(requested: str) -> str:
    """Resolves "auto" to "gl" when an X display is present and Drake has RenderEngineGl, else "vtk"."""
    if requested == "auto":
        return "gl" if (kHasRenderEngineGl and os.environ.get("DISPLAY")) else "vtk"
    return requested


@contextlib.contextmanager
def virtual_display(needed: bool):
    """With ``needed`` and no X display, an Xvfb server (its DISPLAY set in this process's environment, which
    child processes inherit, until the block ends): RenderEngineGl needs one. RenderEngineVtk renders through
    EGL with or without it (:func:`add_renderer`).

    Raises:
        ScenarioError: naming cameras.renderer, when Xvfb is not installed or does not start.
    """
    if not needed or os.environ.get("DISPLAY"):
        yield
        return
    if shutil.which("Xvfb") is None:
        raise ScenarioError("cameras.renderer: 'gl' needs an X display: install Xvfb (apt-get install xvfb), run "
                            "under one, or use 'vtk'")
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                              pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    os.close(write)
    with os.fdopen(read) as pipe:
        number = pipe.readline().strip()  # Xvfb writes its display number once it accepts connections
    if not number:
        server.kill()
        raise ScenarioError("cameras.renderer: 'gl' needs an X display, and the Xvfb server started for it did "
                            "not start")
    os.environ["DISPLAY"] = f":{number}"
    try:
        yield
    finally:
        del os.environ["DISPLAY"]
        server.terminate()
        server.wait()


def needs_display(scenario: Scenario) -> bool:
    """Whether ``scenario`` renders with RenderEngineGl (which needs an X display)."""
    return scenario.cameras.enabled and scenario.cameras.renderer == "gl"


def camera_faults(scenario: Scenario) -> CameraFaults:
    """The scenario's ``faults`` of the cameras, for the StereoCamera."""
    f = scenario.faults
    return CameraFaults(
        blackouts=((f.blackout_start_s, f.blackout_start_s + f.blackout_s, f.blackout_camera),) if f.blackout_s else (),
        drop_rate=f.frame_drop_rate,
        noise_bursts=(((f.noise_burst_start_s, f.noise_burst_start_s + f.noise_burst_s, f.noise_burst_std),)
                      if f.noise_burst_s else ()))


def vacuum_drop(scenario: Scenario) -> tuple[float, float, float] | None:
    """The scenario's vacuum fault (start_s, end_s, fraction), for the SuctionGripper, or None."""
    f = scenario.faults
    return ((f.vacuum_drop_start_s, f.vacuum_drop_start_s + f.vacuum_drop_s, f.vacuum_drop_fraction)
            if f.vacuum_drop_s else None)


def add_renderer(scene_graph: SceneGraph, kind: str) -> None:
    """Adds our render engine to ``scene_graph`` under RENDERER_NAME; ``kind`` is "vtk" or "gl"."""
    if kind == "gl":
        if not kHasRenderEngineGl:
            raise RuntimeError("cameras.renderer: 'gl' is not available in this Drake build; use 'vtk'")
        if not os.environ.get("DISPLAY"):
            raise RuntimeError("cameras.renderer: 'gl' needs an X display (run under xvfb-run) or use 'vtk'")
        engine = MakeRenderEngineGl(RenderEngineGlParams())
    else:  # EGL with or without an X display: the same pixels either way
        engine = MakeRenderEngineVtk(RenderEngineVtkParams(backend="EGL"))
    scene_graph.AddRenderer(RENDERER_NAME, engine)


def make_parser(plant: MultibodyPlant) -> Parser:
    """A Parser that resolves package://eyehand/... to the shipped models (offline)."""
    parser = Parser(plant)
    parser.package_map().Add("eyehand", str(models_dir()))
    return parser


def add_arm_and_tool(plant: MultibodyPlant, scenario: Scenario, parser: Parser | None = None):
    """Adds the arm with its base welded at X_WA and the suction cup welded to the flange E."""
    parser = parser or make_parser(plant)
    arm = parser.AddModels(url=f"package://eyehand/{ARM_MODELS[scenario.arm].file}")[0]
    cup = parser.AddModels(url="package://eyehand/suction_cup.sdf")[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", arm), pose(scenario.X_WA))
    plant.WeldFrames(plant.GetFrameByName("flange", arm), plant.GetFrameByName("cup", cup), RigidTransform())
    return arm, cup


def add_cell_models(plant: MultibodyPlant, scenario: Scenario) -> CellModels:
    """Adds every model of the cell to ``plant`` (not finalised) and sets the parts' start poses."""
    parser = make_parser(plant)
    arm, cup = add_arm_and_tool(plant, scenario, parser)
    table = parser.AddModels(url="package://eyehand/table.sdf")[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), RigidTransform([0.35, 0.0, 0.0]))
    phone = parser.AddModels(url="package://eyehand/phone_body.sdf")[0]
    shell = parser.AddModels(url="package://eyehand/back_shell.sdf")[0]
    if scenario.phone_fixed:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("phone_body", phone), pose(scenario.X_WP))
    else:
        plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("phone_body", phone), pose(scenario.X_WP))
    if scenario.shell_fixed:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("back_shell", shell), pose(scenario.X_WS))
    else:
        plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("back_shell", shell), pose(scenario.X_WS))
    target = board = None
    if scenario.X_WO is not None and scenario.target_motion is None:  # a moving target is drawn by MovingTarget
        target = parser.AddModels(url="package://eyehand/dot_target.sdf")[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("dot_target", target), pose(scenario.X_WO))
    if scenario.X_WK is not None or scenario.X_GK is not None:
        board = parser.AddModels(url="package://eyehand/chessboard.sdf")[0]
        K = plant.GetFrameByName("chessboard", board)
        if scenario.X_WK is not None:
            plant.WeldFrames(plant.world_frame(), K, pose(scenario.X_WK))
        else:
            plant.WeldFrames(plant.GetFrameByName("G", cup), K, pose(scenario.X_GK))
    return CellModels(arm, cup, table, phone, shell, target, board)


def model_geometries(url: str, body: str) -> list[GeometryInstance]:
    """The visual geometry of one body of a model file, posed in the body frame, with its perception and
    illustration properties: what SceneGraph would get from the plant, for a body the plant does not hold."""
    plant, scene_graph = MultibodyPlant(0.0), SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    make_parser(plant).AddModels(url=url)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    geometries = []
    for geometry_id in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(body).index()),
                                               Role.kPerception):
        instance = GeometryInstance(inspector.GetPoseInFrame(geometry_id), inspector.GetShape(geometry_id),
                                    inspector.GetName(geometry_id))
        instance.set_perception_properties(inspector.GetPerceptionProperties(geometry_id))
        illustration = inspector.GetIllustrationProperties(geometry_id)
        if illustration is not None:
            instance.set_illustration_properties(illustration)
        geometries.append(instance)
    return geometries


def target_pose(diagram: Diagram, context, at_time: float | None = None) -> RigidTransform:
    """The dot target's true pose X_WO at ``context`` (the root context of ``diagram``, a cell or a Diagram
    holding one): welded in the plant, or moved by the cell's MovingTarget, then optionally at another time
    ``at_time`` (s) of its path (e.g. an image's capture time)."""
    cell = station_of(diagram)
    if cell.HasSubsystemNamed("moving_target"):
        target = cell.GetSubsystemByName("moving_target")
        if at_time is not None:
            return RigidTransform(target.pose_at(at_time))
        return target.X_WO_output_port().Eval(target.GetMyContextFromRoot(context))
    models = cell_models(cell)
    if models.target is None:
        raise ValueError("X_WO: this cell has no dot target")
    plant = cell.GetSubsystemByName("plant")
    return plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                     plant.GetBodyByName("dot_target", models.target))


def make_arm_control_plant(scenario: Scenario, *, time_step: float = 0.0) -> MultibodyPlant:
    """A finalised plant of the arm, cup and any payload fixed to the tool (the chessboard at X_GK), with the
    cell's joint order, for control and IK: the controller knows what the arm carries. Continuous by default;
    with ``time_step`` > 0 discrete as the cell's plant is (SAP), for a model of the arm as simulated."""
    plant = MultibodyPlant(time_step)
    if time_step > 0:
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    parser = make_parser(plant)
    _, cup = add_arm_and_tool(plant, scenario, parser)
    if scenario.X_GK is not None:
        board = parser.AddModels(url="package://eyehand/chessboard.sdf")[0]
        plant.WeldFrames(plant.GetFrameByName("G", cup), plant.GetFrameByName("chessboard", board),
                         pose(scenario.X_GK))
    plant.Finalize()
    return plant


def solve_start_configuration(scenario: Scenario, control_plant: MultibodyPlant | None = None) -> np.ndarray:
    """Joint angles (rad) that put the tool frame G at ``scenario.X_WG_start``, by Drake's IK.

    Raises:
        ScenarioError: naming X_WG_start, when the pose is out of reach within the joint limits.
    """
    plant = control_plant or make_arm_control_plant(scenario)
    X_WG = pose(scenario.X_WG_start)
    ik = InverseKinematics(plant)
    G = plant.GetFrameByName("G")
    p = X_WG.translation()
    ik.AddPositionConstraint(G, np.zeros(3), plant.world_frame(), p - 1e-7, p + 1e-7)
    ik.AddOrientationConstraint(plant.world_frame(), X_WG.rotation(), G, RotationMatrix(), 1e-7)
    q_seed = np.radians(ARM_MODELS[scenario.arm].q_seed_deg)
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(len(q_seed)), q_seed, ik.q())
    prog.SetInitialGuess(ik.q(), q_seed)
    result = Solve(prog)
    if not result.is_success():
        raise ScenarioError(
            f"X_WG_start: no joint configuration of {scenario.arm} reaches {p.round(4).tolist()} m "
            "with that orientation within the joint limits"
        )
    return result.GetSolution(ik.q())


def camera_mounting(plant: MultibodyPlant, scene_graph: SceneGraph, models: CellModels, scenario: Scenario):
    """The frame the rig is fixed to and the poses X_PL, X_PR of the two cameras in it."""
    c = scenario.cameras
    half = c.baseline / 2
    toe = np.radians(c.vergence_deg)
    X_rig_L = RigidTransform(RotationMatrix.MakeYRotation(+toe), [-half, 0.0, 0.0])
    X_rig_R = RigidTransform(RotationMatrix.MakeYRotation(-toe), [+half, 0.0, 0.0])
    X_parent_rig = pose(c.X_parent_rig)
    if c.mounting == "eye_to_hand":
        return scene_graph.world_frame_id(), X_parent_rig @ X_rig_L, X_parent_rig @ X_rig_R
    flange = plant.GetFrameByName("flange", models.arm)
    X_BE = flange.GetFixedPoseInBodyFrame()
    X_B_rig = X_BE @ X_parent_rig
    frame_id = plant.GetBodyFrameIdOrThrow(flange.body().index())
    return frame_id, X_B_rig @ X_rig_L, X_B_rig @ X_rig_R


def camera_intrinsics(scenario: Scenario) -> CameraIntrinsics:
    """The CameraIntrinsics that the scenario's camera block describes."""
    c = scenario.cameras
    return CameraIntrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.q1, c.q2)


def make_station(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Builds the station of ``scenario``: the cell's hardware only, whatever the task (see the module docstring
    for its ports, which do not depend on the task).

    Args:
        scenario: a validated Scenario (its cell settings: arm, parts, suction, cameras, inner loop, plant).
        meshcat: when given, a MeshcatVisualizer draws the scene in it.

    Returns:
        The Diagram, named "station", with subsystems "plant", "scene_graph", "inner_loop", "suction_gripper",
        "shell_pose", "phone_pose", "stereo_camera" (when enabled), "moving_target" (with ``target_motion``) and
        "meshcat_visualizer(visualizer)" when asked. A task builder (:func:`eyehand.diagrams.tasks.make_task_diagram`)
        wires its inputs.
    """
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(
        time_step=scenario.plant_time_step,
        contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="sap" if scenario.plant_time_step > 0 else "",
    )
    plant, scene_graph = AddMultibodyPlant(config, builder)
    models = add_cell_models(plant, scenario)
    cup_body = plant.GetBodyByName("cup", models.cup)
    shell_body = plant.GetBodyByName("back_shell", models.shell)
    phone_body = plant.GetBodyByName("phone_body", models.phone)
    if scenario.suction_mode == "weld":
        # The weld holds the shell at the nominal grasp; make_simulator switches it on when the cup seals.
        X_cup_G = plant.GetFrameByName("G", models.cup).GetFixedPoseInBodyFrame()
        plant.AddWeldConstraint(cup_body, X_cup_G @ RigidTransform(X_SG_GRASP).inverse(), shell_body,
                                RigidTransform())
    plant.Finalize()

    control_plant = make_arm_control_plant(scenario)
    q0 = solve_start_configuration(scenario, control_plant)
    plant.SetDefaultPositions(models.arm, q0)
    inner_loop = builder.AddNamedSystem(
        "inner_loop", InnerLoop(control_plant, q_nominal=q0, command="switched", gains=scenario.inner_loop))
    builder.Connect(plant.get_state_output_port(models.arm), inner_loop.arm_state_input_port())
    builder.Connect(inner_loop.arm_torque_output_port(), plant.get_actuation_input_port(models.arm))
    builder.ExportInput(inner_loop.X_WG_command_input_port(), "arm.X_WG_command")
    builder.ExportInput(inner_loop.V_WG_command_input_port(), "arm.V_WG_command")
    builder.ExportInput(inner_loop.twist_active_input_port(), "arm.twist_active")

    targets = [SuctionTarget(shell_body.index(), SHELL_SIZE[0] / 2, SHELL_SIZE[1] / 2),  # SHELL_TARGET
               SuctionTarget(phone_body.index(), PHONE_SIZE[0] / 2, PHONE_SIZE[1] / 2)]
    gripper = builder.AddNamedSystem("suction_gripper", SuctionGripper(
        cup_body_index=cup_body.index(), X_BG=plant.GetFrameByName("G", models.cup).GetFixedPoseInBodyFrame(),
        targets=targets, params=scenario.suction, apply_forces=scenario.suction_mode == "force",
        vacuum_drop=vacuum_drop(scenario)))
    builder.Connect(plant.get_body_poses_output_port(), gripper.body_poses_input_port())
    builder.Connect(gripper.spatial_forces_output_port(), plant.get_applied_spatial_force_input_port())
    builder.ExportInput(gripper.suction_command_input_port(), "suction.command")

    part_poses = {}
    for name, body in (("shell_pose", shell_body), ("phone_pose", phone_body)):
        part_poses[name] = builder.AddNamedSystem(name, BodyPose(body.index()))
        builder.Connect(plant.get_body_poses_output_port(), part_poses[name].body_poses_input_port())

    if scenario.target_motion is not None:
        m = scenario.target_motion
        target = builder.AddNamedSystem("moving_target", MovingTarget(
            scene_graph, model_geometries("package://eyehand/dot_target.sdf", "dot_target"), X_WO=pose(scenario.X_WO),
            amplitude=m.amplitude(), frequency_hz=m.frequency_hz, phase_rad=m.phase_rad(), ramp_s=m.ramp_s,
            name="dot_target"))
        builder.Connect(target.geometry_pose_output_port(), scene_graph.get_source_pose_port(target.source_id))

    if scenario.cameras.enabled:
        add_renderer(scene_graph, choose_renderer(scenario.cameras.renderer))
        parent_frame_id, X_PL, X_PR = camera_mounting(plant, scene_graph, models, scenario)
        c = scenario.cameras
        camera = builder.AddNamedSystem(
            "stereo_camera",
            StereoCamera(
                intrinsics=camera_intrinsics(scenario),
                parent_frame_id=parent_frame_id,
                X_PL=X_PL,
                X_PR=X_PR,
                fps=c.fps,
                delay_frames=c.delay_frames,
                noise_std=c.noise_std,
                seed=scenario.random_seed,
                renderer_name=RENDERER_NAME,
                clipping=(c.near, c.far),
                faults=camera_faults(scenario),
            ),
        )
        builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
        builder.ExportOutput(camera.left_image_output_port(), "camera.left_image")
        builder.ExportOutput(camera.right_image_output_port(), "camera.right_image")
        builder.ExportOutput(camera.X_WL_output_port(), "camera.X_WL")
        builder.ExportOutput(camera.X_WR_output_port(), "camera.X_WR")
        builder.ExportOutput(camera.frame_stamp_output_port(), "camera.frame_stamp")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)

    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "plant.body_poses")
    builder.ExportOutput(plant.get_state_output_port(models.arm), "arm.state")
    builder.ExportOutput(inner_loop.X_WG_output_port(), "arm.X_WG")
    builder.ExportOutput(gripper.status_output_port(), "suction.status")
    builder.ExportOutput(part_poses["shell_pose"].X_WB_output_port(), "shell.X_WS")
    builder.ExportOutput(part_poses["phone_pose"].X_WB_output_port(), "phone.X_WP")
    builder.ExportOutput(scene_graph.get_query_output_port(), "scene_graph.query_object")
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram


def make_simulator(diagram: Diagram, *, integrator_accuracy: float = 1e-4) -> Simulator:
    """A Simulator for a task Diagram (one holding the station as its subsystem "station", or the station itself),
    initialised, with the inner loop's reference at the arm's pose.

    With a discrete plant the continuous states (the inner loop's reference) are integrated by explicit Euler
    at the plant's step; with a continuous plant by Drake's error-controlled RK3 at ``integrator_accuracy``.

    In the "weld" suction mode it also switches the shell's weld constraint after every step: on while the
    suction gripper reports a seal on the shell, off once suction stops.
    """
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    cell = station_of(diagram)
    plant = cell.GetSubsystemByName("plant")
    inner_loop = cell.GetSubsystemByName("inner_loop")
    models = cell_models(cell)
    q0 = plant.GetPositions(plant.GetMyContextFromRoot(context), models.arm)
    inner_loop.set_reference(inner_loop.GetMyMutableContextFromRoot(context), q0)
    if plant.time_step() > 0:
        # The plant steps discretely; the continuous inner loop is integrated in step with it (explicit Euler
        # at the plant's step: its reference rates are smooth and held over the step anyway).
        ResetIntegratorFromFlags(simulator, "explicit_euler", plant.time_step())
    else:
        simulator.get_mutable_integrator().set_target_accuracy(integrator_accuracy)
    constraint_ids = plant.GetConstraintIds()
    if constraint_ids:
        weld = constraint_ids[0]
        gripper = cell.GetSubsystemByName("suction_gripper")
        plant.SetConstraintActiveStatus(plant.GetMyMutableContextFromRoot(context), weld, False)

        def switch_weld(root_context):
            status = gripper.status_output_port().Eval(gripper.GetMyContextFromRoot(root_context))
            command = gripper.suction_command_input_port().Eval(gripper.GetMyContextFromRoot(root_context))[0]
            plant_context = plant.GetMyMutableContextFromRoot(root_context)
            active = plant.GetConstraintActiveStatus(plant_context, weld)
            if not active and status[0] > 0.5 and status[4] == SHELL_TARGET:
                plant.SetConstraintActiveStatus(plant_context, weld, True)
            elif active and command < 0.5:
                plant.SetConstraintActiveStatus(plant_context, weld, False)
            return EventStatus.Succeeded()

        simulator.set_monitor(switch_weld)
    simulator.Initialize()
    return simulator


def export_outputs_of(builder: DiagramBuilder, system) -> None:
    """Exports every output port of ``system`` (a cell inside a bigger Diagram) under its own name."""
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        builder.ExportOutput(port, port.get_name())


def station_of(diagram: Diagram) -> Diagram:
    """The station itself, or the one a bigger Diagram holds as its subsystem "station"."""
    return diagram.GetSubsystemByName("station") if diagram.HasSubsystemNamed("station") else diagram


def cell_models(diagram: Diagram) -> CellModels:
    """Recovers the CellModels of a station (or of the station inside a bigger Diagram) from model names."""
    plant = station_of(diagram).GetSubsystemByName("plant")

    def instance(name):
        return plant.GetModelInstanceByName(name) if plant.HasModelInstanceNamed(name) else None

    arm = instance("arm6") if plant.HasModelInstanceNamed("arm6") else instance("pa10")
    return CellModels(
        arm, instance("suction_cup"), instance("table"), instance("phone_body"), instance("back_shell"),
        instance("dot_target"), instance("chessboard"),
    )


def command_by_pose(builder: DiagramBuilder, station: Diagram) -> None:
    """Has the station's arm follow its pose command ``arm.X_WG_command`` (the caller connects it): the twist
    command off and zero."""
    _connect_constant(builder, "twist_off", [0.0], station.GetInputPort("arm.twist_active"))
    _connect_constant(builder, "twist_zero", np.zeros(6), station.GetInputPort("arm.V_WG_command"))


def hold_start_pose(builder: DiagramBuilder, station: Diagram, scenario: Scenario) -> None:
    """Has the station's arm keep ``scenario.X_WG_start`` with the suction off (the cell at rest)."""
    hold = builder.AddNamedSystem("hold_pose", ConstantValueSource(AbstractValue.Make(pose(scenario.X_WG_start))))
    builder.Connect(hold.get_output_port(), station.GetInputPort("arm.X_WG_command"))
    command_by_pose(builder, station)
    suction_off(builder, station)


def command_by_twist(builder: DiagramBuilder, station: Diagram) -> None:
    """Has the station's arm follow its twist command ``arm.V_WG_command`` (the caller connects it); the pose
    command is then never read and stays unconnected."""
    _connect_constant(builder, "twist_on", [1.0], station.GetInputPort("arm.twist_active"))


def suction_off(builder: DiagramBuilder, station: Diagram) -> None:
    """Keeps the station's suction off."""
    _connect_constant(builder, "suction_off", [0.0], station.GetInputPort("suction.command"))


def _connect_constant(builder: DiagramBuilder, name: str, value, port) -> None:
    source = builder.AddNamedSystem(name, ConstantVectorSource(np.asarray(value, float)))
    builder.Connect(source.get_output_port(), port)
