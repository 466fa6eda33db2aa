"""Running a whole scenario: ``eyehand run SCENARIO --out DIR`` writes report.json, plots and replay.html."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from eyehand.diagrams.assembly import make_task_diagram
from eyehand.diagrams.cell import cell_models, cell_of, choose_renderer, make_cell_diagram, make_simulator, target_pose
from eyehand.diagrams.scenario import TARGET_TASKS, Scenario, pose
from eyehand.systems.supervisor import LIFT, PHASES, PLACE
from eyehand.vision.parts import X_PS_SEATED
from eyehand.vision.resolved_rate import rotation_log

RECORD_PERIOD = 0.01  # the runner advances and records in steps of this (s)


def placement_error(X_WP: np.ndarray, X_WS: np.ndarray) -> tuple[float, float]:
    """Position (mm) and rotation (deg) error of the shell's pose on the phone against its seat X_PS_seated."""
    X_PS = np.linalg.inv(X_WP) @ X_WS
    E = np.linalg.inv(X_PS_SEATED) @ X_PS
    return 1e3 * float(np.linalg.norm(E[:3, 3])), float(np.degrees(np.linalg.norm(rotation_log(E[:3, :3]))))


class _Progress:
    """A one-line text progress bar on stderr (silent when stderr is not a terminal, except at the end)."""

    def __init__(self, total: float, enabled: bool):
        self.total, self.enabled, self.shown = total, enabled and sys.stderr.isatty(), -1

    def update(self, t: float, phase: str):
        k = int(40 * min(1.0, t / self.total))
        if self.enabled and k != self.shown:
            sys.stderr.write(f"\r[{'#' * k}{'.' * (40 - k)}] {t:6.2f} s  {phase:10s}")
            sys.stderr.flush()
            self.shown = k

    def close(self):
        if self.enabled:
            sys.stderr.write("\n")


def run_scenario(scenario: Scenario, *, name: str = "", out: Path | None = None, meshcat=None,
                 progress: bool = False) -> dict:
    """Simulates ``scenario`` until its task ends (done or failed) or ``t_max``; returns the report.

    With ``out`` it also writes report.json, plots.png and, when ``meshcat`` is given, replay.html there: the
    run's plant positions, recorded every RECORD_PERIOD, drawn afterwards by a cell of its own
    (:func:`_write_replay`). The simulated diagram has no visualizer: its publish events would end the
    integrator's steps of the continuous inner loop at other times and change the run's numbers.
    A scenario with task "calibrate" runs the calibration procedure instead (see calibration_run).
    """
    if scenario.task == "calibrate":
        from eyehand.diagrams.calibration_run import run_calibration

        return run_calibration(scenario, name=name, out=out)
    diagram = make_task_diagram(scenario)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    cell = cell_of(diagram)
    plant = cell.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    models = cell_models(diagram)
    shell = plant.GetBodyByName("back_shell", models.shell)
    phone = plant.GetBodyByName("phone_body", models.phone)
    cup_G = plant.GetFrameByName("G", models.cup)
    supervisor = cell.GetSubsystemByName("supervisor") if cell.HasSubsystemNamed("supervisor") else None
    frames = [] if meshcat is not None else None  # (t, the plant's positions) for the replay

    rows, X_GS_sealed, max_slip = [], None, 0.0
    within_since = None
    servo_port = diagram.GetOutputPort("ibvs.error_px") if diagram.HasOutputPort("ibvs.error_px") else None
    pose_port = diagram.GetOutputPort("pbvs.error") if scenario.task == "look_and_move" and diagram.HasOutputPort(
        "pbvs.error") else None
    servo_error = []  # the place servo's error during the align phase (px, or mm for a position-based one)
    tol_mm, tol_deg, tol_slip = 0.5, 0.5, 1.0
    bar = _Progress(scenario.t_max, progress)
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    while True:
        t = context.get_time()
        status = diagram.GetOutputPort("suction.status").Eval(context)
        X_WS = plant.EvalBodyPoseInWorld(plant_context, shell).GetAsMatrix4()
        X_WG = cup_G.CalcPoseInWorld(plant_context).GetAsMatrix4()
        X_GS = np.linalg.inv(X_WG) @ X_WS
        index = int(diagram.GetOutputPort("supervisor.phase").Eval(context)[0]) if supervisor else -1
        phase = PHASES[index] if supervisor else "hold"
        if LIFT <= index <= PLACE:  # the shell is carried: from the lift until the release
            if X_GS_sealed is None:
                X_GS_sealed = X_GS
            max_slip = max(max_slip, 1e3 * float(np.linalg.norm(X_GS[:3, 3] - X_GS_sealed[:3, 3])))
        rows.append([t, X_WS[2, 3], status[2], status[0], status[1], *X_WG[:3, 3]])
        if frames is not None:
            frames.append((t, plant.GetPositions(plant_context).copy()))
        if servo_port is not None and phase == "align":
            servo_error.append(float(max(servo_port.Eval(context))))
        if pose_port is not None and phase == "align":
            servo_error.append(1e3 * float(np.linalg.norm(pose_port.Eval(context)[:3])))
        if supervisor is not None:
            e_mm, e_deg = placement_error(plant.EvalBodyPoseInWorld(plant_context, phone).GetAsMatrix4(), X_WS)
            within = e_mm <= tol_mm and e_deg <= tol_deg
            within_since = (within_since if within_since is not None else t) if within else None
        bar.update(t, phase)
        if phase in ("done", "failed") or t >= scenario.t_max - 1e-9:
            break
        simulator.AdvanceTo(min(scenario.t_max, t + RECORD_PERIOD))
    wall, cpu = time.perf_counter() - wall_start, time.process_time() - cpu_start
    bar.close()

    X_WP = plant.EvalBodyPoseInWorld(plant_context, phone).GetAsMatrix4()
    err_mm, err_deg = placement_error(X_WP, X_WS)
    sim_time = context.get_time()
    log = supervisor.phase_log(supervisor.GetMyContextFromRoot(context)) if supervisor else [("hold", 0.0)]
    report = {
        "scenario": name,
        "seed": scenario.random_seed,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "cpu_time_s": cpu,  # of this process, all threads (the render engine's too): what other load leaves out
        "plant_time_step_s": scenario.plant_time_step,
        "renderer": choose_renderer(scenario.cameras.renderer) if scenario.cameras.enabled else "none",
        "suction_mode": scenario.suction_mode,
        "success": bool(phase == "done" and err_mm <= tol_mm and err_deg <= tol_deg and max_slip <= tol_slip),
        "success_criteria": {"placement_error_mm": tol_mm, "placement_error_deg": tol_deg, "max_slip_mm": tol_slip},
        "placement_error_mm": err_mm,
        "placement_error_deg": err_deg,
        "max_slip_mm": max_slip,
        "final_phase": phase,
        "failure": supervisor.failure(supervisor.GetMyContextFromRoot(context)) if supervisor else "",
        "phases": [{"name": n, "start_s": s} for n, s in log],
    }
    if supervisor is not None:
        # The time from the start until the shell came within the placement tolerance for good (s).
        report["convergence_time_s"] = within_since
        if scenario.cameras.enabled:
            report["final_feature_error_px"] = seated_feature_error_px(diagram, context)
    if scenario.task in ("look_then_move", "look_and_move") + TARGET_TASKS:
        from eyehand.diagrams.beliefs import believed_calibration

        report["calibration_error"] = believed_calibration(cell, scenario)[2]
    if scenario.task == "look_and_move":
        key = "servo_final_error_mm" if pose_port is not None else "servo_final_error_px"
        report[key] = servo_error[-1] if servo_error else None
        spans = zip(log[:-1], log[1:], strict=True)
        report["servo_time_s"] = next((b - a for (n, a), (_, b) in spans if n == "align"), None)
    if scenario.task in TARGET_TASKS:
        # The target's true pose in the left camera against the desired one (the shell is not moved here).
        X_WO = target_pose(diagram, context)
        X_LO = diagram.GetOutputPort("camera.X_WL").Eval(context).inverse() @ X_WO
        E = pose(scenario.X_CO_desired).inverse() @ X_LO
        report["final_pose_error_mm"] = 1e3 * float(np.linalg.norm(X_LO.translation()
                                                                    - pose(scenario.X_CO_desired).translation()))
        report["final_pose_error_deg"] = float(np.degrees(np.linalg.norm(rotation_log(E.rotation().matrix()))))
        report["success"] = bool(report["final_pose_error_mm"] <= 1.0 and report["final_pose_error_deg"] <= 0.5)
        report["success_criteria"] = {"final_pose_error_mm": 1.0, "final_pose_error_deg": 0.5}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        _plot(np.array(rows), log, out / "plots.png")
        if frames is not None:
            _write_replay(scenario, frames, meshcat, out / "replay.html")
    return report


def _write_replay(scenario: Scenario, frames, meshcat, path: Path) -> None:
    """replay.html: the recorded plant positions ``frames`` ((t, q) pairs) drawn in ``meshcat`` by the
    MeshcatVisualizer of a cell built for the drawing alone (the moving target, a function of time, too)."""
    cell = make_cell_diagram(scenario, meshcat=meshcat)
    context = cell.CreateDefaultContext()
    plant = cell.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    visualizer = cell.GetSubsystemByName("meshcat_visualizer(visualizer)")
    visualizer_context = visualizer.GetMyContextFromRoot(context)
    visualizer.StartRecording(False)
    for t, q in frames:
        context.SetTime(t)
        plant.SetPositions(plant_context, q)
        visualizer.ForcedPublish(visualizer_context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())


def seated_feature_error_px(diagram, context) -> float:
    """RMS distance (pixels, both cameras) between the shell's corners as they are and as they would be seated.

    From the true poses and cameras: the image error that a perfect closed loop would drive to zero.
    """
    from eyehand.diagrams.truth import camera_truth, part_poses
    from eyehand.vision import parts
    from eyehand.vision.camera_model import project_points, transform_points

    truth, poses = camera_truth(diagram, context), part_poses(diagram, context)
    X_WS_seated = poses["X_WP"] @ X_PS_SEATED
    squared = []
    for side in ("left", "right"):
        t = truth[side]
        X_CW = np.linalg.inv(np.array(t["X_WC"]))
        seated = project_points(transform_points(X_CW @ X_WS_seated, parts.shell_corners()), np.array(t["K"]),
                                t["dist"])
        squared.extend(np.sum((np.array(t["shell_corners_px"]) - seated) ** 2, axis=1))
    return float(np.sqrt(np.mean(squared)))


def _plot(rows: np.ndarray, log, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rows[:, 0]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, 1e3 * rows[:, 1])
    axes[0].set_ylabel("shell height z_WS (mm)")
    axes[1].plot(t, rows[:, 2])
    axes[1].set_ylabel("suction pull (N)")
    for k, label in enumerate(("x", "y", "z")):
        axes[2].plot(t, 1e3 * rows[:, 5 + k], label=f"p_WG {label}")
    axes[2].set_ylabel("tool position (mm)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="best", fontsize=8)
    for ax in axes:
        for _, start in log:
            ax.axvline(start, color="0.8", lw=0.8)
    for name, start in log:
        axes[0].text(start, axes[0].get_ylim()[1], name, rotation=90, va="top", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

