"""The linear sampled-data model of the project's own visual loops, and its stability against simulation.

:func:`pbvs_loop_model` builds, for a "pbvs_track" scenario (seed 001's PI position-based loop), the pieces of
:mod:`eyehand.vision.stability` from the project's own systems at the goal configuration:

- the arm and its inner loop: the same InnerLoop (resolved rate, computed torque) on the arm's MultibodyPlant,
  in a Diagram of their own, linearised about the goal (q = q_goal, v = 0, q_ref = q_goal, no command) by
  central differences of the Diagram's time derivatives (Drake's ``Linearize`` needs AutoDiff, which Python
  LeafSystems do not offer), then discretised over the camera period T with the zero-order hold and the
  controller's latency (the twist from the image captured at t_k starts 2 ms later);
- the error map e = C x: the target's pose error in the camera (seed 001's e_t) against the tool's pose,
  by central differences of the same geometry the estimator sees (X_CO = (X_WG X_GC)^-1 X_WO);
- the controller: the PI law as PbvsPiController runs it, U = Kp e + Ki (z + T e), z += T e, mapped to the
  tool by eq 12 through the X_GC the controller believes (``scenario.calibration_error``), while the error map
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
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from eyehand.diagrams.assembly import make_pbvs_diagram, tool_to_camera
from eyehand.diagrams.beliefs import believed_calibration
from eyehand.diagrams.cell import (
    camera_mounting,
    cell_models,
    make_arm_control_plant,
    make_cell_diagram,
    make_simulator,
)
from eyehand.diagrams.perception import DEFAULT_LATENCY_S
from eyehand.diagrams.scenario import Scenario, apply_overrides, pose
from eyehand.systems.inner_loop import InnerLoop
from eyehand.vision.stability import (
    closed_loop_matrix,
    critical_gain,
    ideal_critical_gain,
    spectral_radius,
    zoh_discretize,
)
from eyehand.vision.visual_servo import camera_to_tool_twist, pose_error_camera


@dc.dataclass
class LoopModel:
    """The pieces of a sampled-data visual loop (see :func:`eyehand.vision.stability.closed_loop_matrix`)."""

    A: np.ndarray  # continuous arm + inner loop, x' = A x + B u (u the tool twist [w; v] in W)
    B: np.ndarray
    C: np.ndarray  # e = C x
    T: float  # camera period (s)
    tau: float  # latency from capture to the twist (s)
    delay_frames: int
    controller_of_gain: object  # gain -> (Ac, Bc, Cc, Dc)
    gain: float  # the scenario's gain

    def matrix(self, gain: float | None = None, delay_frames: int | None = None) -> np.ndarray:
        Phi, G0, G1 = zoh_discretize(self.A, self.B, self.T, self.tau)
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
    cell = make_cell_diagram(dc.replace(scenario, cameras=dc.replace(scenario.cameras, enabled=True)))
    plant = cell.GetSubsystemByName("plant")
    _, X_EL, _ = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), cell_models(cell), scenario)
    X_GL = tool_to_camera(cell, X_EL)
    return pose(scenario.X_WO) @ pose(scenario.X_CO_desired).inverse() @ X_GL.inverse()


def arm_linearization(scenario: Scenario, X_WG_goal: RigidTransform, *, step: float = 1e-6):
    """(A, B, J_G, q_goal) of the arm + InnerLoop (twist mode) linearised at the goal; x = [q; v; q_ref]."""
    from eyehand.diagrams.cell import solve_start_configuration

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
    A, B, J, _ = arm_linearization(scenario, X_WG_goal)
    n = J.shape[1]
    cell = make_cell_diagram(scenario)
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
                     controller_of_gain=controller, gain=scenario.pbvs_kp)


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
    if exact_feedback:  # the holds start with the target as it is, like a camera that has been running
        X_LO = RigidTransform(diagram.GetSubsystemByName("exact_X_LO").X_CB_output_port().Eval(
            diagram.GetSubsystemByName("exact_X_LO").GetMyContextFromRoot(context)))
        for k in range(1 + s.cameras.delay_frames):
            hold = diagram.GetSubsystemByName(f"exact_hold_{k}")
            hold.GetMyMutableContextFromRoot(context).get_mutable_abstract_state(0).set_value(X_LO)
    T = 1.0 / s.cameras.fps
    errors = []
    for k in range(1, int(round(t_end / T)) + 1):
        simulator.AdvanceTo(k * T)
        e = diagram.GetOutputPort("pbvs.error").Eval(context)
        errors.append(np.linalg.norm(e[:3]) + 0.1 * np.linalg.norm(e[3:]))
        if not np.isfinite(errors[-1]) or errors[-1] > 0.05:
            break  # diverging: no need to watch it leave
    return np.array(errors)


def is_stable(errors: np.ndarray) -> bool:
    """Stable when the error's last third is smaller (RMS) than its first third and nothing diverged."""
    if len(errors) < 9 or not np.isfinite(errors).all() or errors[-1] > 0.05:
        return False
    third = len(errors) // 3
    return float(np.sqrt(np.mean(errors[-third:] ** 2))) < float(np.sqrt(np.mean(errors[:third] ** 2)))


def simulated_critical_gain(scenario: Scenario, *, low: float, high: float, iterations: int = 6,
                            t_end: float = 3.0, exact_feedback: bool = False) -> float:
    """The gain where the full Diagram's loop turns unstable, by bisection between ``low`` and ``high``."""
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        if is_stable(simulate_pbvs_error(scenario, mid, t_end=t_end, exact_feedback=exact_feedback)):
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def stability_report(scenario: Scenario, *, delays=(0, 1, 2, 3), simulate=(0, 1), iterations: int = 5,
                     t_end: float = 2.5) -> dict:
    """Predicted and (for the delays in ``simulate``) simulated critical gains of a scenario's visual loop:
    PBVS-PI ("pbvs_track") or the IBVS place servo ("look_and_move", predictions only so far).

    Simulated: bisection on the full Diagram with exact feedback (make_pbvs_diagram(exact_feedback=True)),
    between 0.5x and 1.5x the prediction.
    """
    if scenario.task not in ("pbvs_track", "look_and_move"):
        raise ValueError(f"task: the stability analysis covers 'pbvs_track' and 'look_and_move' scenarios "
                         f"(got {scenario.task!r})")
    ibvs = scenario.task == "look_and_move"
    if ibvs:
        simulate = ()  # no servo-only harness for the place servo yet: the predictions only
    rows = []
    for d in delays:
        s = apply_overrides(scenario, [f"cameras.delay_frames={d}"])
        model = ibvs_loop_model(s) if ibvs else pbvs_loop_model(s)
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
            "simulation": "not yet for the place servo" if ibvs else
            "full Diagram, exact feedback sampled at the captures and delayed like the camera", "rows": rows}


def ibvs_loop_model(scenario: Scenario) -> LoopModel:
    """The linear sampled-data model of a "look_and_move" scenario's place servo at its goal (the shell hovering
    ``ibvs.hover_m`` over its seat, after the probe), for the gain k of u = -k L+ e.

    The arm and inner loop as for PBVS-PI; the error: the four marks of the carried shell (rigid with the tool
    at the nominal grasp) in both true cameras, normalised, against their place at the goal; the controller:
    the IbvsController's law (staged: its second stage, both tasks; or stacked) differentiated at the goal
    with the interaction matrix at the desired features, mapped to the tool through the believed X_WL.
    """
    from eyehand.systems.ibvs_controller import LEFT_SIDE, RIGHT_SIDE
    from eyehand.systems.supervisor import X_SG_GRASP
    from eyehand.vision import parts
    from eyehand.vision.camera_model import transform_points
    from eyehand.vision.visual_servo import binocular_ibvs_twist

    if scenario.task != "look_and_move":
        raise ValueError(f"task: ibvs_loop_model models 'look_and_move' (got {scenario.task!r})")
    o = scenario.ibvs
    X_Z = np.eye(4)
    X_Z[2, 3] = o.hover_m
    X_WS_goal = pose(scenario.X_WP).GetAsMatrix4() @ parts.X_PS_SEATED @ X_Z
    X_WG_goal = X_WS_goal @ X_SG_GRASP.GetAsMatrix4()
    A, B, J, _ = arm_linearization(scenario, RigidTransform(X_WG_goal))
    n = J.shape[1]
    cell = make_cell_diagram(scenario)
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
                     delay_frames=scenario.cameras.delay_frames, controller_of_gain=lambda k: k * D, gain=o.gain)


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
