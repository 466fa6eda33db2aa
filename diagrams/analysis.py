"""The linear sampled-data model of the project's own visual loops, and its stability against simulation.

:func:`pbvs_loop_model` builds, for a "pbvs_track" scenario (seed 001's PI position-based loop), the pieces of
:mod:`eyehand.vision.servo.stability` from the project's own systems at the goal configuration:

- the arm and its inner loop: the same InnerLoop (resolved rate, computed torque) on the arm's MultibodyPlant,
  in a Diagram of their own, linearised about the goal (q = q_goal, v = 0, q_ref = q_goal, no command) by
  central differences of the Diagram's time derivatives (Drake's ``Linearize`` needs AutoDiff, which Python
  LeafSystems do not offer), then discretised over the camera period T with the zero-order hold and the
  controller's latency (the twist from the image captured at t_k starts 2 ms later);
- the error map e = C x: the target's pose error in the camera (seed 001's e_t) against the tool's pose,
  by central differences of the same geometry the estimator sees (X_CO = (X_WG X_GC)^-1 X_WO);
- the controller: the PbvsPiLaw as the VisualServoController runs it, U = Kp e + Ki (z + T e), z += T e, mapped
  to the tool by eq 12 through the X_GC the controller believes (``scenario.calibration_error``), while the error map
  uses the true one: a hand-eye error moves the eigenvalues, not the goal;
- the camera's output delay of ``cameras.delay_frames`` whole frames.

The gain studied is Kp with Ki / Kp kept at the scenario's ratio. :func:`simulated_critical_gain` finds the
same boundary by bisection on simulations of the full Diagram (rendered images, perception, the discrete
plant), started a few millimetres from the goal, inside the integrator's band and clear of saturation.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from eyehand.diagrams.assembly import add_camera_holds, make_pbvs_diagram, start_camera_holds, tool_to_camera
from eyehand.diagrams.beliefs import believed_calibration
from eyehand.diagrams.perception import DEFAULT_LATENCY_S
from eyehand.diagrams.scenario import Scenario, apply_overrides, pose
from eyehand.diagrams.station import (
    camera_intrinsics,
    camera_mounting,
    cell_models,
    command_by_twist,
    export_outputs_of,
    make_arm_control_plant,
    make_simulator,
    make_station,
    station_of,
    suction_off,
)
from eyehand.diagrams.tasks import make_twist_diagram
from eyehand.systems.perception.projected_points import ProjectedPoints
from eyehand.systems.perception.relative_pose import RelativePose
from eyehand.systems.servo.ibvs_controller import LEFT_SIDE, RIGHT_SIDE, IbvsController
from eyehand.systems.servo.servo_inputs import ServoMode
from eyehand.systems.station.inner_loop import InnerLoop
from eyehand.systems.task.supervisor import X_SG_GRASP
from eyehand.vision import parts
from eyehand.vision.camera_model import intrinsic_matrix, transform_points
from eyehand.vision.servo.laws import binocular_ibvs_twist, camera_to_tool_twist, pose_error_camera
from eyehand.vision.servo.stability import (
    closed_loop_matrix,
    critical_gain,
    ideal_critical_gain,
    spectral_radius,
    stepped_discretize,
    zoh_discretize,
)


@dc.dataclass
class LoopModel:
    """The pieces of a sampled-data visual loop (see :func:`eyehand.vision.servo.stability.closed_loop_matrix`)."""

    A: np.ndarray  # continuous arm + inner loop, x' = A x + B u (u the tool twist [w; v] in W)
    B: np.ndarray
    C: np.ndarray  # e = C x
    T: float  # camera period (s)
    tau: float  # latency from capture to the twist (s)
    delay_frames: int
    controller_of_gain: object  # gain -> (Ac, Bc, Cc, Dc)
    gain: float  # the scenario's gain
    # The arm as simulated on a discrete plant: (F, G, h) with x_{n+1} = F x_n + G u every plant step h (the
    # plant's step and the inner loop's explicit Euler at it); None for a continuous plant (A, B, held).
    step: tuple | None = None

    def discretized(self):
        """(Phi, Gamma0, Gamma1) of the held arm over one camera period (eyehand.vision.servo.stability)."""
        if self.step is not None:
            F, G, h = self.step
            return stepped_discretize(F, G, h, self.T, self.tau)
        return zoh_discretize(self.A, self.B, self.T, self.tau)

    def matrix(self, gain: float | None = None, delay_frames: int | None = None) -> np.ndarray:
        Phi, G0, G1 = self.discretized()
        d = self.delay_frames if delay_frames is None else delay_frames
        return closed_loop_matrix(Phi, G0, G1, self.C, self.controller_of_gain(self.gain if gain is None else gain), d)

    def eigenvalues(self, gain: float | None = None, delay_frames: int | None = None) -> np.ndarray:
        return np.linalg.eigvals(self.matrix(gain, delay_frames))

    def critical_gain(self, delay_frames: int | None = None, *, high: float = 500.0) -> float:
        return critical_gain(lambda g: self.matrix(g, delay_frames), low=0.1 * self.gain, high=high)

    def gain_margin(self, delay_frames: int | None = None) -> float:
        """How many times the scenario's gain the loop tolerates."""
        return self.critical_gain(delay_frames) / self.gain


def _perturbed(X: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """X moved by dx = [dtheta; dp] (rotation vector and translation, in W)."""
    from scipy.spatial.transform import Rotation

    out = X.copy()
    out[:3, :3] = Rotation.from_rotvec(dx[:3]).as_matrix() @ X[:3, :3]
    out[:3, 3] = X[:3, 3] + dx[3:]
    return out


def goal_tool_pose(scenario: Scenario) -> RigidTransform:
    """X_WG at which the target sits at X_CO_desired in the (true) left camera."""
    cell = make_station(dc.replace(scenario, cameras=dc.replace(scenario.cameras, enabled=True)))
    plant = cell.GetSubsystemByName("plant")
    _, X_EL, _ = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)
    X_GL = tool_to_camera(cell, X_EL)
    return pose(scenario.X_WO) @ pose(scenario.X_CO_desired).inverse() @ X_GL.inverse()


def arm_linearization(scenario: Scenario, X_WG_goal: RigidTransform, *, step: float = 1e-6):
    """(A, B, J_G, q_goal) of the arm + InnerLoop (twist mode) linearised at the goal; x = [q; v; q_ref]."""
    from eyehand.diagrams.station import solve_start_configuration

    goal = dc.replace(scenario, X_WG_start=Transform(X_WG_goal))
    control_plant = make_arm_control_plant(scenario)
    q_goal = solve_start_configuration(goal, control_plant)
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_arm_control_plant(scenario))
    inner = builder.AddSystem(InnerLoop(control_plant, q_nominal=q_goal, command="twist", gains=scenario.inner_loop))
    builder.Connect(plant.get_state_output_port(), inner.arm_state_input_port())
    builder.Connect(inner.arm_torque_output_port(), plant.get_actuation_input_port())
    builder.ExportInput(inner.V_WG_command_input_port(), "V_WG_command")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, q_goal)
    inner.set_reference(inner.GetMyMutableContextFromRoot(context), q_goal)
    n = plant.num_positions()

    def state_vector():  # [q; v; q_ref] whatever the Diagram's own order
        return np.concatenate([plant.GetPositions(plant_context), plant.GetVelocities(plant_context),
                               inner.GetMyContextFromRoot(context).get_continuous_state_vector().CopyToVector()])

    def set_state(x):
        plant.SetPositions(plant_context, x[:n])
        plant.SetVelocities(plant_context, x[n:2 * n])
        inner.set_reference(inner.GetMyMutableContextFromRoot(context), x[2 * n:])

    def derivatives(x, u):
        set_state(x)
        diagram.get_input_port().FixValue(context, u)
        d = diagram.AllocateTimeDerivatives()
        diagram.CalcTimeDerivatives(context, d)
        return _reorder(d.CopyToVector(), diagram, plant, inner)

    x0, u0 = state_vector(), np.zeros(6)
    A = np.column_stack([(derivatives(x0 + step * e, u0) - derivatives(x0 - step * e, u0)) / (2 * step)
                         for e in np.eye(len(x0))])
    B = np.column_stack([(derivatives(x0, u0 + step * e) - derivatives(x0, u0 - step * e)) / (2 * step)
                         for e in np.eye(6)])
    set_state(x0)
    c = control_plant.CreateDefaultContext()
    control_plant.SetPositions(c, q_goal)
    G = control_plant.GetFrameByName("G")
    J = control_plant.CalcJacobianSpatialVelocity(c, JacobianWrtVariable.kV, G, np.zeros(3),
                                                  control_plant.world_frame(), control_plant.world_frame())
    return A, B, J, q_goal


def arm_step_map(scenario: Scenario, q_goal: np.ndarray, *, step: float = 1e-6):
    """(F, G) of one plant step of the arm + InnerLoop (twist mode) at the goal, as the cell simulates them: the
    cell's own discrete plant (``scenario.plant_time_step``, SAP, with every body of the cell) and the inner
    loop's reference by explicit Euler at that step (eyehand.diagrams.station.make_simulator), by central
    differences of one simulated step of the arm's states; x = [q; v; q_ref] as :func:`arm_linearization`'s."""
    h = scenario.plant_time_step
    cell = make_twist_diagram(dc.replace(scenario, cameras=dc.replace(scenario.cameras, enabled=False)))
    simulator = make_simulator(cell)
    station = station_of(cell)
    plant, inner = station.GetSubsystemByName("plant"), station.GetSubsystemByName("inner_loop")
    arm = cell_models(cell).arm
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    inner_context = inner.GetMyMutableContextFromRoot(context)
    rest = plant.GetPositionsAndVelocities(plant_context).copy()  # the other bodies, as they lie
    n = len(q_goal)

    def stepped(x, u):
        context.SetTime(0.0)
        plant.SetPositionsAndVelocities(plant_context, rest)
        plant.SetPositions(plant_context, arm, x[:n])
        plant.SetVelocities(plant_context, arm, x[n:2 * n])
        inner.set_reference(inner_context, x[2 * n:])
        cell.GetInputPort("arm.V_WG_command").FixValue(context, u)
        simulator.Initialize()
        simulator.AdvanceTo(h)
        return np.concatenate([plant.GetPositions(plant_context, arm), plant.GetVelocities(plant_context, arm),
                               inner_context.get_continuous_state_vector().CopyToVector()])

    x0, u0 = np.concatenate([q_goal, np.zeros(n), q_goal]), np.zeros(6)
    F = np.column_stack([(stepped(x0 + step * e, u0) - stepped(x0 - step * e, u0)) / (2 * step)
                         for e in np.eye(len(x0))])
    G = np.column_stack([(stepped(x0, u0 + step * e) - stepped(x0, u0 - step * e)) / (2 * step) for e in np.eye(6)])
    return F, G


def _plant_step(scenario: Scenario, q_goal: np.ndarray):
    """A LoopModel's ``step`` for the scenario's plant: (F, G, h) when it is discrete, else None."""
    if scenario.plant_time_step > 0:
        return (*arm_step_map(scenario, q_goal), scenario.plant_time_step)
    return None


def _reorder(values, diagram, plant, inner):
    """The Diagram's derivative vector in the order [q; v; q_ref] (the subsystems' blocks, located by size)."""
    sizes = [(s, s.num_continuous_states()) for s in diagram.GetSystems() if s.num_continuous_states() > 0]
    blocks, start = {}, 0
    for system, size in sizes:
        blocks[system] = values[start:start + size]
        start += size
    return np.concatenate([blocks[plant], blocks[inner]])


def pbvs_loop_model(scenario: Scenario) -> LoopModel:
    """The linear sampled-data model of the scenario's PBVS-PI loop at its goal (see the module doc).

    It models make_pbvs_diagram(exact_feedback=True) too, which samples the true pose at the capture instants
    and delays it as the camera would.
    """
    if scenario.task != "pbvs_track":
        raise ValueError(f"task: pbvs_loop_model models 'pbvs_track' (got {scenario.task!r})")
    X_WG_goal = goal_tool_pose(scenario)
    A, B, J, q_goal = arm_linearization(scenario, X_WG_goal)
    n = J.shape[1]
    cell = make_station(scenario)
    plant = cell.GetSubsystemByName("plant")
    _, X_EL, _ = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)
    X_GC = tool_to_camera(cell, X_EL).GetAsMatrix4()  # the truth: where the camera is
    # What the controller believes (scenario.calibration_error): only the twist's mapping to the tool uses it.
    X_GC_believed = tool_to_camera(cell, believed_calibration(cell, scenario)[1]).GetAsMatrix4()
    X_WO, X_COd = pose(scenario.X_WO).GetAsMatrix4(), pose(scenario.X_CO_desired).GetAsMatrix4()
    X_WG0 = X_WG_goal.GetAsMatrix4()

    def error(dx):  # e_t of seed 001 with the tool moved by dx = [dtheta; dp] (Drake's [w; v] order)
        X_WC = _perturbed(X_WG0, dx) @ X_GC
        return pose_error_camera(np.linalg.inv(X_WC) @ X_WO, X_COd)

    h = 1e-6
    C_tool = np.column_stack([(error(h * e) - error(-h * e)) / (2 * h) for e in np.eye(6)])
    C = np.zeros((6, A.shape[0]))
    C[:, :n] = C_tool @ J
    X_WC0 = X_WG0 @ X_GC_believed
    # Eq 12 at the goal: the camera twist [v; w] in C as the tool twist [w; v] in W, through the believed X_GC.
    M = np.column_stack([camera_to_tool_twist(e, X_WC0[:3, :3], X_WG0[:3, 3] - X_WC0[:3, 3]) for e in np.eye(6)])
    T = 1.0 / scenario.cameras.fps
    ratio = scenario.pbvs_ki / scenario.pbvs_kp

    def controller(kp):
        ki = ratio * kp
        return np.eye(6), T * np.eye(6), M * ki, M * (kp + ki * T)

    return LoopModel(A=A, B=B, C=C, T=T, tau=2 * DEFAULT_LATENCY_S, delay_frames=scenario.cameras.delay_frames,
                     controller_of_gain=controller, gain=scenario.pbvs_kp, step=_plant_step(scenario, q_goal))


def simulate_pbvs_error(scenario: Scenario, kp: float, *, t_end: float = 3.0, offset_mm: float = 3.0,
                        offset_deg: float = 0.5, exact_feedback: bool = False) -> np.ndarray:
    """The target's pose error norm (m, with rad x 0.1 m) every camera period, simulating the full Diagram from
    the goal moved by offset_mm and offset_deg, at gain kp (Ki at the scenario's ratio)."""
    X_WG = goal_tool_pose(scenario)
    X_start = RigidTransform(RotationMatrix.MakeZRotation(np.radians(offset_deg)) @ X_WG.rotation(),
                             X_WG.translation() + 1e-3 * offset_mm * np.array([0.6, -0.8, 0.0]))
    s = dc.replace(scenario, X_WG_start=Transform(X_start), pbvs_kp=kp,
                   pbvs_ki=scenario.pbvs_ki / scenario.pbvs_kp * kp, t_max=t_end)
    diagram = make_pbvs_diagram(s, exact_feedback=exact_feedback)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    if exact_feedback:
        start_camera_holds(diagram, context, diagram.GetSubsystemByName("exact_X_LO").X_CB_output_port(),
                           name="exact_hold", delay_frames=s.cameras.delay_frames)
    T = 1.0 / s.cameras.fps
    errors = []
    for k in range(1, int(round(t_end / T)) + 1):
        simulator.AdvanceTo(k * T)
        e = diagram.GetOutputPort("pbvs.error").Eval(context)
        errors.append(np.linalg.norm(e[:3]) + 0.1 * np.linalg.norm(e[3:]))
        if not np.isfinite(errors[-1]) or errors[-1] > 0.05:
            break  # diverging: no need to watch it leave
    return np.array(errors)


PLACE_SERVO_LIMIT_PX = 50.0  # a place servo whose mark error passes this (pixels) has left the linear regime


def place_servo_goal(scenario: Scenario, hover_m: float) -> np.ndarray:
    """X_WG (4 x 4) with the carried shell (at the nominal grasp) ``hover_m`` over its seat on the phone."""
    X_Z = np.eye(4)
    X_Z[2, 3] = hover_m
    return pose(scenario.X_WP).GetAsMatrix4() @ parts.X_PS_SEATED @ X_Z @ X_SG_GRASP.GetAsMatrix4()


def first_place_hover(scenario: Scenario) -> float:
    """The hover of the place servo's first goal, before the probe measures the parallax (m)."""
    return scenario.ibvs.hover_m + scenario.ibvs.probe_m


def make_place_servo_diagram(scenario: Scenario, *, gain: float | None = None,
                             X_WG_start: RigidTransform | None = None) -> Diagram:
    """The IBVS place servo of a "look_and_move" scenario apart from the Supervisor and perception, for its
    simulated stability boundary.

    The cell as the scenario builds it (discrete plant, the InnerLoop taking the tool twist, suction off, no
    rendering), the scenario's IbvsController in place mode at ``gain`` (default ``ibvs.gain``), fed exact
    features: the carried shell's four marks, rigid with the cup at the nominal grasp, projected into both true
    cameras (ProjectedPoints), sampled at the capture instants and held back by ``cameras.delay_frames`` more
    frames, as the camera and feature extractor would deliver them; and the phone's corners and pose as the
    look latches them, exact. With no probe the controller servoes to its first goal,
    :func:`first_place_hover` over the seat. The controller believes ``scenario.calibration_error``'s rig and
    X_WL, as in the assembly. ``X_WG_start`` defaults to that goal. Exported: the station's outputs and
    ``ibvs.error``, ``ibvs.stage``, ``ibvs.holding_still``.
    """
    if scenario.task != "look_and_move" or scenario.cameras.mounting != "eye_to_hand":
        raise ValueError(f"task: make_place_servo_diagram builds the eye-to-hand 'look_and_move' place servo "
                         f"(got task {scenario.task!r}, mounting {scenario.cameras.mounting!r})")
    o, c = scenario.ibvs, scenario.cameras
    start = X_WG_start if X_WG_start is not None else RigidTransform(place_servo_goal(scenario, first_place_hover(
        scenario)))
    s = dc.replace(scenario, X_WG_start=Transform(start), cameras=dc.replace(c, enabled=False))
    builder = DiagramBuilder()
    cell = builder.AddNamedSystem("station", make_station(s))
    command_by_twist(builder, cell)
    suction_off(builder, cell)
    plant = cell.GetSubsystemByName("plant")
    models = cell_models(cell)
    rig, X_WL_believed, _ = believed_calibration(cell, scenario)
    _, X_WL, X_WR = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), models, scenario)
    period = 1.0 / c.fps
    servo = builder.AddNamedSystem("ibvs", IbvsController(
        rig=rig, X_WL=X_WL_believed, period_s=period, offset_s=2 * DEFAULT_LATENCY_S,
        gain=o.gain if gain is None else gain, interaction=o.interaction, scheme=o.scheme, hover_m=o.hover_m,
        tol_px=o.tol_px, stage_px=o.stage_px, v_max=o.v_max, w_max=o.w_max, latch_until_s=period,
        probe_m=o.probe_m))
    i = camera_intrinsics(scenario)
    K = intrinsic_matrix(i.fx, i.fy, i.cx, i.cy)
    world = plant.world_body().index()
    cup = plant.GetBodyByName("cup", models.cup)
    X_cup_G = plant.GetFrameByName("G", models.cup).GetFixedPoseInBodyFrame().GetAsMatrix4()
    p_cup_marks = transform_points(X_cup_G @ np.linalg.inv(X_SG_GRASP.GetAsMatrix4()), parts.shell_marks())
    phone = plant.GetBodyByName("phone_body", models.phone).index()
    body_poses = cell.GetOutputPort("plant.body_poses")
    for side, X_WC in (("left", X_WL), ("right", X_WR)):
        marks = builder.AddNamedSystem(f"exact_{side}_marks", ProjectedPoints(
            body_A=world, X_AC=X_WC, body_B=cup.index(), p_BQ=p_cup_marks, K=K, dist=i.dist, width=c.width,
            height=c.height))
        corners = builder.AddNamedSystem(f"exact_{side}_phone", ProjectedPoints(
            body_A=world, X_AC=X_WC, body_B=phone, p_BQ=parts.phone_corners(), K=K, dist=i.dist, width=c.width,
            height=c.height))
        for system in (marks, corners):
            builder.Connect(body_poses, system.body_poses_input_port())
        held = add_camera_holds(builder, marks.uv_px_output_port(), name=f"exact_{side}_hold", period=period,
                                delay_frames=c.delay_frames)
        builder.Connect(held, servo.marks_uv_px_input_port(side))
        builder.Connect(marks.visible_output_port(), servo.marks_visible_input_port(side))
        builder.Connect(corners.uv_px_output_port(), servo.phone_uv_px_input_port(side))
        for port, size in ((servo.cup_uv_px_input_port(side), 2), (servo.cup_visible_input_port(side), 1)):
            builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(size))).get_output_port(), port)
    X_LP = builder.AddNamedSystem("exact_X_LP", RelativePose(body_A=world, X_AC=X_WL, body_B=phone))
    builder.Connect(body_poses, X_LP.body_poses_input_port())
    builder.Connect(X_LP.X_CB_output_port(), servo.X_LP_hat_input_port())
    for port, value in ((servo.phone_valid_input_port(), 1.0), (servo.shell_valid_input_port(), 0.0),
                        (servo.enable_input_port(), float(ServoMode.PLACE))):
        builder.Connect(builder.AddSystem(ConstantVectorSource([value])).get_output_port(), port)
    shell = builder.AddSystem(ConstantValueSource(AbstractValue.Make(RigidTransform())))
    builder.Connect(shell.get_output_port(), servo.X_LS_hat_input_port())
    builder.Connect(cell.GetOutputPort("arm.X_WG"), servo.X_WG_input_port())
    builder.Connect(servo.V_WG_command_output_port(), cell.GetInputPort("arm.V_WG_command"))
    export_outputs_of(builder, cell)
    for name in ("error", "stage", "holding_still"):
        builder.ExportOutput(servo.GetOutputPort(name), f"ibvs.{name}")
    diagram = builder.Build()
    diagram.set_name("place_servo")
    return diagram


def simulate_place_servo_error(scenario: Scenario, gain: float, *, t_end: float = 2.5, offset_mm: float = 0.05,
                               offset_deg: float = 0.01) -> np.ndarray:
    """The place servo's mark error (pixels, the norm of its tasks' RMS errors) every camera period, simulating
    :func:`make_place_servo_diagram` at ``gain`` from its goal moved by ``offset_mm`` and ``offset_deg``: small
    enough for the first sample to pass to the staged scheme's second stage (the one modelled) and for the twist
    to stay clear of its saturation."""
    X_WG = RigidTransform(place_servo_goal(scenario, first_place_hover(scenario)))
    X_start = RigidTransform(RotationMatrix.MakeZRotation(np.radians(offset_deg)) @ X_WG.rotation(),
                             X_WG.translation() + 1e-3 * offset_mm * np.array([0.6, -0.8, 0.0]))
    diagram = make_place_servo_diagram(scenario, gain=gain, X_WG_start=X_start)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    for side in ("left", "right"):
        start_camera_holds(diagram, context, diagram.GetSubsystemByName(f"exact_{side}_marks").uv_px_output_port(),
                           name=f"exact_{side}_hold", delay_frames=scenario.cameras.delay_frames)
    T = 1.0 / scenario.cameras.fps
    errors = []
    for k in range(1, int(round(t_end / T)) + 1):
        simulator.AdvanceTo(k * T)
        errors.append(float(np.linalg.norm(diagram.GetOutputPort("ibvs.error").Eval(context))))
        if not np.isfinite(errors[-1]) or errors[-1] > PLACE_SERVO_LIMIT_PX:
            break
    return np.array(errors)


def growth_per_sample(errors: np.ndarray) -> float:
    """The error's growth factor per sample over its second half, from a straight-line fit to log(error): the
    simulated loop's spectral radius, once its slowest mode dominates (the fit spans several of its
    oscillations, so their ripple averages out)."""
    tail = np.asarray(errors, float)[len(errors) // 2:]
    return float(np.exp(np.polyfit(np.arange(len(tail)), np.log(np.maximum(tail, 1e-300)), 1)[0]))


def is_stable(errors: np.ndarray, *, limit: float = 0.05) -> bool:
    """Stable when nothing diverged (passed ``limit``, in the errors' unit) and the error decays: it fell below
    1e-3 of its start, or its last third is smaller (RMS) than its first third (a loop that grew into the
    twist's saturation and cycles there fails this) and its second half still shrinks (a mode growing slowly
    from the transient's tail fails that: :func:`growth_per_sample` >= 1)."""
    errors = np.asarray(errors, float)
    if len(errors) < 9 or not np.isfinite(errors).all() or errors[-1] > limit:
        return False
    if errors[-1] < 1e-3 * errors[0]:
        return True
    third = len(errors) // 3
    shrank = np.sqrt(np.mean(errors[-third:] ** 2)) < np.sqrt(np.mean(errors[:third] ** 2))
    return bool(shrank and growth_per_sample(errors) < 1.0)


def simulated_critical_gain(scenario: Scenario, *, low: float, high: float, iterations: int = 6,
                            t_end: float = 3.0, exact_feedback: bool = False) -> float:
    """The gain where the full Diagram's loop turns unstable, by bisection between ``low`` and ``high``: Kp of
    the PBVS-PI loop ("pbvs_track", :func:`simulate_pbvs_error`) or k of the IBVS place servo
    ("look_and_move", :func:`simulate_place_servo_error`, on exact features whatever ``exact_feedback``)."""

    def stable(gain):
        if scenario.task == "look_and_move":
            return is_stable(simulate_place_servo_error(scenario, gain, t_end=t_end), limit=PLACE_SERVO_LIMIT_PX)
        return is_stable(simulate_pbvs_error(scenario, gain, t_end=t_end, exact_feedback=exact_feedback))

    for _ in range(iterations):
        mid = 0.5 * (low + high)
        if stable(mid):
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def stability_report(scenario: Scenario, *, delays=(0, 1, 2, 3), simulate=(0, 1), iterations: int = 5,
                     t_end: float = 2.5) -> dict:
    """Predicted and (for the delays in ``simulate``) simulated critical gains of a scenario's visual loop:
    PBVS-PI ("pbvs_track") or the IBVS place servo ("look_and_move").

    Simulated: bisection between 0.5x and 1.5x the prediction, on the full Diagram with exact feedback
    (make_pbvs_diagram(exact_feedback=True)) for PBVS-PI, on :func:`make_place_servo_diagram` for the place
    servo. The place servo is studied at the goal it servoes to first, before the probe
    (``ibvs.hover_m + ibvs.probe_m`` over the seat), for the prediction as for the simulation.
    """
    if scenario.task not in ("pbvs_track", "look_and_move"):
        raise ValueError(f"task: the stability analysis covers 'pbvs_track' and 'look_and_move' scenarios "
                         f"(got {scenario.task!r})")
    ibvs = scenario.task == "look_and_move"
    rows = []
    for d in delays:
        s = apply_overrides(scenario, [f"cameras.delay_frames={d}"])
        model = ibvs_loop_model(s, hover_m=first_place_hover(s)) if ibvs else pbvs_loop_model(s)
        predicted = model.critical_gain()
        row = {"delay_frames": d, "delay_s": d / s.cameras.fps, "predicted_critical_gain": predicted,
               "gain": model.gain, "gain_margin": predicted / model.gain,
               "spectral_radius_at_gain": spectral_radius(model.matrix()), "simulated_critical_gain": None}
        if d in simulate:
            row["simulated_critical_gain"] = simulated_critical_gain(
                s, low=0.5 * predicted, high=1.5 * predicted, iterations=iterations, t_end=t_end,
                exact_feedback=True)
            row["relative_difference"] = row["simulated_critical_gain"] / predicted - 1.0
        rows.append(row)
    return {"scenario_task": scenario.task, "fps": scenario.cameras.fps,
            "gain_name": "ibvs.gain (k of u = -k L+ e)" if ibvs else "pbvs_kp (Ki/Kp fixed)",
            "simulation": "the place servo's Diagram (discrete plant, InnerLoop, IbvsController) on exact features"
            if ibvs else "full Diagram, exact feedback", "feedback": "sampled at the captures and delayed like the "
            "camera", "rows": rows}


def ibvs_loop_model(scenario: Scenario, *, hover_m: float | None = None) -> LoopModel:
    """The linear sampled-data model of a "look_and_move" scenario's place servo at its goal (the shell hovering
    ``hover_m``, default ``ibvs.hover_m`` as after the probe, over its seat), for the gain k of u = -k L+ e.

    The arm and inner loop as for PBVS-PI; the error: the four marks of the carried shell (rigid with the tool
    at the nominal grasp) in both true cameras, normalised, against their place at the goal; the controller:
    the IbvsController's law (staged: its second stage, both tasks; or stacked) differentiated at the goal
    with the interaction matrix at the desired features, mapped to the tool through the believed X_WL.
    """

    if scenario.task != "look_and_move":
        raise ValueError(f"task: ibvs_loop_model models 'look_and_move' (got {scenario.task!r})")
    o = scenario.ibvs
    X_WG_goal = place_servo_goal(scenario, o.hover_m if hover_m is None else hover_m)
    X_WS_goal = X_WG_goal @ np.linalg.inv(X_SG_GRASP.GetAsMatrix4())
    A, B, J, q_goal = arm_linearization(scenario, RigidTransform(X_WG_goal))
    n = J.shape[1]
    cell = make_station(scenario)
    plant = cell.GetSubsystemByName("plant")
    _, X_WL, X_WR = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)
    X_LW, X_RW = X_WL.inverse().GetAsMatrix4(), X_WR.inverse().GetAsMatrix4()
    X_GS = np.linalg.inv(X_SG_GRASP.GetAsMatrix4())
    marks = parts.shell_marks()

    def features(dx):  # the marks in L and in R (normalised), the tool moved by dx = [dtheta; dp] in W
        X_WS = _perturbed(X_WG_goal, dx) @ X_GS
        out = []
        for X_CW in (X_LW, X_RW):
            p = transform_points(X_CW @ X_WS, marks)
            out.append(p[:, :2] / p[:, 2:])
        return np.concatenate([f.ravel() for f in out])

    s0, h = features(np.zeros(6)), 1e-7
    C_tool = np.column_stack([(features(h * e) - features(-h * e)) / (2 * h) for e in np.eye(6)])
    C = np.zeros((16, A.shape[0]))
    C[:, :n] = C_tool @ J
    rig, X_WL_believed, _ = believed_calibration(cell, scenario)
    X_WL_believed = X_WL_believed.GetAsMatrix4()
    X_RL_believed = np.linalg.inv(np.asarray(rig.X_LR, float))
    xy_d = {"left": s0[:8].reshape(4, 2), "right": s0[8:].reshape(4, 2)}
    Z_d = {"left": transform_points(X_LW @ X_WS_goal, marks)[:, 2],
           "right": transform_points(X_RW @ X_WS_goal, marks)[:, 2]}
    X_CL = {"left": np.eye(4), "right": X_RL_believed}
    ALL = (0, 1, 2, 3)
    plan = ([[("left", LEFT_SIDE)], [("right", RIGHT_SIDE), ("left", ALL), ("right", ALL)]] if o.scheme == "staged"
            else [[("left", ALL), ("right", ALL)]])

    def law(e):  # the tool twist [w; v] in W for feature errors e (16), gain 1, the interaction at s*
        xy = {"left": xy_d["left"] + e[:8].reshape(4, 2), "right": xy_d["right"] + e[8:].reshape(4, 2)}
        tasks = [[{"xy": xy[side][list(slots)], "xy_desired": xy_d[side][list(slots)], "Z": Z_d[side][list(slots)],
                   "Z_desired": Z_d[side][list(slots)], "X_CL": X_CL[side]} for side, slots in task] for task in plan]
        V_L, _ = binocular_ibvs_twist(tasks, gain=1.0, interaction="desired")
        return camera_to_tool_twist(V_L, X_WL_believed[:3, :3], X_WG_goal[:3, 3] - X_WL_believed[:3, 3])

    g = 1e-6
    D = np.column_stack([(law(g * e) - law(-g * e)) / (2 * g) for e in np.eye(16)])
    return LoopModel(A=A, B=B, C=C, T=1.0 / scenario.cameras.fps, tau=2 * DEFAULT_LATENCY_S,
                     delay_frames=scenario.cameras.delay_frames, controller_of_gain=lambda k: k * D, gain=o.gain,
                     step=_plant_step(scenario, q_goal))


def plot_eigenvalues(model: LoopModel, gains, delays=(0, 1, 2), *, gain_name: str = "k"):
    """A figure of the closed-loop eigenvalues in the z-plane as the gain sweeps ``gains``, one panel per
    delay, with the unit circle and each delay's critical gain in the title."""
    import matplotlib.pyplot as plt

    gains = np.asarray(gains, float)
    fig, axes = plt.subplots(1, len(delays), figsize=(4.4 * len(delays), 4.2), squeeze=False)
    for ax, d in zip(axes[0], delays, strict=True):
        for g in gains:
            ev = model.eigenvalues(g, d)
            shade = g / gains[-1]
            ax.scatter(ev.real, ev.imag, s=4, color=(shade, 0.2, 1 - shade))
        ax.add_patch(plt.Circle((0, 0), 1.0, fill=False, color="k", lw=0.8))
        ax.set_aspect("equal")
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-1.3, 1.3)
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(f"d = {d} frames: critical {gain_name} = {model.critical_gain(d):.1f} /s")
    fig.suptitle(f"closed-loop eigenvalues, {gain_name} from {gains[0]:g} (blue) to {gains[-1]:g} /s (red)")
    fig.tight_layout()
    return fig


def critical_gains_by_rate(scenario: Scenario, model_of, rates, delays=range(4), *, gain_name: str = "k"):
    """({(fps, d): critical gain}, figure) of ``model_of(scenario at fps)``, printed and plotted beside the
    ideal limit 2 sin(pi / (2 (2d + 1))) * fps."""
    import matplotlib.pyplot as plt

    delays = list(delays)
    table = {}
    print(f"{'fps':>5s} {'delay':>5s} {'critical':>9s} {'ideal':>7s}")
    fig, ax = plt.subplots(figsize=(6, 4))
    for fps in rates:
        model = model_of(apply_overrides(scenario, [f"cameras.fps={fps}"]))
        for d in delays:
            table[fps, d] = model.critical_gain(d)
            print(f"{fps:5.0f} {d:5d} {table[fps, d]:9.2f} {ideal_critical_gain(model.T, d):7.2f}")
        ax.plot(delays, [table[fps, d] for d in delays], "o-", label=f"{fps:.0f} Hz")
        ax.plot(delays, [ideal_critical_gain(model.T, d) for d in delays], ":", color="0.5")
    ax.set_xlabel("camera delay (frames)")
    ax.set_ylabel(f"critical {gain_name} (1/s); dotted: the ideal limit")
    ax.set_yscale("log")
    ax.legend()
    return table, fig
