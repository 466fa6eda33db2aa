"""The cell builder: one function makes the whole Diagram of a scenario.

The Diagram holds a MultibodyPlant and SceneGraph with the arm (base A welded to the world), the suction cup
(tool frame G) welded to the flange E, the table, the phone body P and the back shell S (free bodies resting
on the table), the optional dot target O and chessboard K, and a StereoCamera that renders the left and right
images when it captures. Until the inner loop and the supervisor are wired in, the arm holds its start
configuration with Drake's inverse-dynamics controller (gravity compensated PID).

Exported ports (stable names):

=========================  ====================================================================
``camera.left_image``       ImageRgba8U, left camera L (distorted, noisy, delayed as configured)
``camera.right_image``      ImageRgba8U, right camera R
``camera.X_WL``             RigidTransform, pose of L in W at capture time (m)
``camera.X_WR``             RigidTransform, pose of R in W at capture time (m)
``camera.frame_stamp``      [capture time (s), frame index] of the images shown
``plant.state``             full plant state [q; v]
``plant.body_poses``        poses of all bodies in W
``arm.state``               arm joint state [q (rad); v (rad/s)]
``scene_graph.query_object`` QueryObject, for users adding their own sensors
=========================  ====================================================================
"""

from __future__ import annotations

import dataclasses as dc
import os

import numpy as np
from pydrake.geometry import (
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    Meshcat,
    MeshcatVisualizer,
    RenderEngineGlParams,
    RenderEngineVtkParams,
    SceneGraph,
    kHasRenderEngineGl,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.solvers import Solve
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from eyehand.diagrams.scenario import Scenario, pose
from eyehand.models import models_dir
from eyehand.systems.stereo_camera import CameraIntrinsics, StereoCamera

RENDERER_NAME = "eyehand_renderer"


@dc.dataclass(frozen=True)
class ArmModel:
    """An arm model file, and an IK seed near the configurations the cell uses (deg)."""

    file: str
    q_seed_deg: tuple[float, ...]


ARM_MODELS = {
    "arm6": ArmModel("arm6.sdf", (0.0, 35.0, 10.0, 0.0, 45.0, 0.0)),
    "pa10": ArmModel("pa10.sdf", (0.0, 19.0, 0.0, 113.0, 0.0, 48.0, 0.0)),
}

# Hold gains of the start-pose controller: stiff enough that gravity sag stays below 0.1 mm.
_HOLD_KP, _HOLD_KI, _HOLD_KD = 400.0, 10.0, 40.0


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


def add_renderer(scene_graph: SceneGraph, kind: str) -> None:
    """Adds our render engine to ``scene_graph`` under RENDERER_NAME; ``kind`` is "vtk" or "gl"."""
    if kind == "gl":
        if not kHasRenderEngineGl:
            raise RuntimeError("cameras.renderer: 'gl' is not available in this Drake build; use 'vtk'")
        if not os.environ.get("DISPLAY"):
            raise RuntimeError("cameras.renderer: 'gl' needs an X display (run under xvfb-run) or use 'vtk'")
        engine = MakeRenderEngineGl(RenderEngineGlParams())
    else:
        backend = "GLX" if os.environ.get("DISPLAY") else "EGL"
        engine = MakeRenderEngineVtk(RenderEngineVtkParams(backend=backend))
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
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("phone_body", phone), pose(scenario.X_WP))
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("back_shell", shell), pose(scenario.X_WS))
    target = board = None
    if scenario.X_WO is not None:
        target = parser.AddModels(url="package://eyehand/dot_target.sdf")[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("dot_target", target), pose(scenario.X_WO))
    if scenario.X_WK is not None:
        board = parser.AddModels(url="package://eyehand/chessboard.sdf")[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("chessboard", board), pose(scenario.X_WK))
    return CellModels(arm, cup, table, phone, shell, target, board)


def make_arm_control_plant(scenario: Scenario) -> MultibodyPlant:
    """A finalised plant of the arm and cup alone (same joint order as the cell), for control and IK."""
    plant = MultibodyPlant(0.0)
    add_arm_and_tool(plant, scenario)
    plant.Finalize()
    return plant


def solve_start_configuration(scenario: Scenario, control_plant: MultibodyPlant | None = None) -> np.ndarray:
    """Joint angles (rad) that put the tool frame G at ``scenario.X_WG_start``, by Drake's IK.

    Raises:
        ValueError: naming X_WG_start, when the pose is out of reach within the joint limits.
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
        raise ValueError(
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


def make_cell_diagram(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Builds the cell Diagram of ``scenario`` (see the module docstring for its exported ports).

    Args:
        scenario: a validated Scenario.
        meshcat: when given, a MeshcatVisualizer draws the scene in it.

    Returns:
        The Diagram, named "cell", with subsystems "plant", "scene_graph", "stereo_camera",
        "arm_controller", "arm_setpoint" (and "meshcat_visualizer(visualizer)" when asked).
    """
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(
        time_step=scenario.plant_time_step,
        contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="sap" if scenario.plant_time_step > 0 else "",
    )
    plant, scene_graph = AddMultibodyPlant(config, builder)
    models = add_cell_models(plant, scenario)
    plant.Finalize()

    renderer = choose_renderer(scenario.cameras.renderer)
    add_renderer(scene_graph, renderer)

    control_plant = make_arm_control_plant(scenario)
    q0 = solve_start_configuration(scenario, control_plant)
    plant.SetDefaultPositions(models.arm, q0)
    n = control_plant.num_positions()
    controller = builder.AddNamedSystem(
        "arm_controller",
        InverseDynamicsController(
            control_plant, np.full(n, _HOLD_KP), np.full(n, _HOLD_KI), np.full(n, _HOLD_KD), False
        ),
    )
    setpoint = builder.AddNamedSystem("arm_setpoint", ConstantVectorSource(np.concatenate([q0, np.zeros(n)])))
    builder.Connect(setpoint.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(plant.get_state_output_port(models.arm), controller.get_input_port_estimated_state())
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port(models.arm))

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
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)

    builder.ExportOutput(camera.left_image_output_port(), "camera.left_image")
    builder.ExportOutput(camera.right_image_output_port(), "camera.right_image")
    builder.ExportOutput(camera.X_WL_output_port(), "camera.X_WL")
    builder.ExportOutput(camera.X_WR_output_port(), "camera.X_WR")
    builder.ExportOutput(camera.frame_stamp_output_port(), "camera.frame_stamp")
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "plant.body_poses")
    builder.ExportOutput(plant.get_state_output_port(models.arm), "arm.state")
    builder.ExportOutput(scene_graph.get_query_output_port(), "scene_graph.query_object")
    diagram = builder.Build()
    diagram.set_name("cell")
    return diagram


def cell_models(diagram: Diagram) -> CellModels:
    """Recovers the CellModels of a cell Diagram from its plant's model instance names."""
    plant = diagram.GetSubsystemByName("plant")

    def instance(name):
        return plant.GetModelInstanceByName(name) if plant.HasModelInstanceNamed(name) else None

    arm = instance("arm6") or instance("pa10")
    return CellModels(
        arm, instance("suction_cup"), instance("table"), instance("phone_body"), instance("back_shell"),
        instance("dot_target"), instance("chessboard"),
    )
