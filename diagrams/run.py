"""Running a whole scenario: ``eyehand run SCENARIO --out DIR`` writes report.json, plots and replay.html."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Diagram

from eyehand.diagrams.progress import progress_bar
from eyehand.diagrams.scenario import TARGET_TASKS, Scenario, pose
from eyehand.diagrams.station import (
    SHELL_TARGET,
    cell_models,
    choose_renderer,
    make_simulator,
    make_station,
    station_of,
    target_pose,
)
from eyehand.diagrams.tasks import make_task_diagram
from eyehand.vision.parts import X_PS_SEATED
from eyehand.vision.se3 import rotation_log

RECORD_PERIOD = 0.01  # the runner advances and records in steps of this (s)


def placement_error(X_WP: np.ndarray, X_WS: np.ndarray) -> tuple[float, float]:
    """Position (mm) and rotation (deg) error of the shell's pose on the phone against its seat X_PS_seated."""
    X_PS = np.linalg.inv(X_WP) @ X_WS
    E = np.linalg.inv(X_PS_SEATED) @ X_PS
    return 1e3 * float(np.linalg.norm(E[:3, 3])), float(np.degrees(np.linalg.norm(rotation_log(E[:3, :3]))))


def run_scenario(scenario: Scenario, *, name: str = "", out: Path | None = None, meshcat=None,
                 live: bool = False, progress: bool = False, diagram: Diagram | None = None) -> dict:
    """Simulates ``scenario`` until its task ends (done or failed) or ``t_max``; returns the report.

    ``diagram``: your own Diagram to run and score instead of the scenario's task Diagram: one that holds the
    scenario's station as its subsystem "station" (:func:`eyehand.diagrams.station.make_station`) and drives
    its inputs. Without a Supervisor in it (a subsystem "supervisor") it runs until ``t_max`` in one phase,
    "controller"; it succeeds when the shell ends seated within ``success``'s bounds, its slip measured while
    the cup holds it sealed.

    With ``out`` it also writes report.json, plots.png and, when ``meshcat`` is given, replay.html there: the
    run's plant positions, recorded every RECORD_PERIOD, drawn afterwards by a cell of its own
    (:class:`_Viewer`). With ``live`` that cell draws them in ``meshcat`` as the run goes, for a browser to
    watch. The simulated diagram has no visualizer: its publish events would end the integrator's steps of
    the continuous inner loop at other times and change the run's numbers.
    A scenario with task "calibrate" runs the calibration procedure instead (see calibration_run).
    """
    if scenario.task == "calibrate":
        from eyehand.diagrams.calibration_run import run_calibration

        return run_calibration(scenario, name=name, out=out)
    own = diagram is not None
    diagram = diagram if own else make_task_diagram(scenario)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    cell = station_of(diagram)
    plant = cell.GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    models = cell_models(diagram)
    shell = plant.GetBodyByName("back_shell", models.shell)
    phone = plant.GetBodyByName("phone_body", models.phone)
    cup_G = plant.GetFrameByName("G", models.cup)
    supervisor = diagram.GetSubsystemByName("supervisor") if diagram.HasSubsystemNamed("supervisor") else None
    frames = [] if meshcat is not None else None  # (t, the plant's positions) for the replay
    viewer = _Viewer(scenario, meshcat) if live and meshcat is not None else None

    rows, X_GS_sealed, max_slip = [], None, 0.0
    within_since = None
    servo_port = diagram.GetOutputPort("ibvs.error") if diagram.HasOutputPort("ibvs.error") else None
    pose_port = diagram.GetOutputPort("pbvs.error") if scenario.task == "look_and_move" and diagram.HasOutputPort(
        "pbvs.error") else None
    servo_error = []  # the place servo's error during the align phase (px, or mm for a position-based one)
    kept_port = diagram.GetOutputPort("servo.goal_kept") if diagram.HasOutputPort("servo.goal_kept") else None
    kept_spans = []  # [start, end]: the servo steered on a goal kept from its last measurement
    tol_mm, tol_deg, tol_slip = (scenario.success.placement_error_mm, scenario.success.placement_error_deg,
                                 scenario.success.max_slip_mm)
    phase_port = diagram.GetOutputPort("supervisor.phase") if supervisor else None
    bar = progress_bar(total=scenario.t_max, enabled=progress,
                       bar_format="simulated {n:.2f}/{total:.2f} s |{bar}| {desc} [{elapsed}<{remaining}]")
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    while True:
        t = context.get_time()
        status = diagram.GetOutputPort("suction.status").Eval(context)
        X_WS = plant.EvalBodyPoseInWorld(plant_context, shell).GetAsMatrix4()
        X_WG = cup_G.CalcPoseInWorld(plant_context).GetAsMatrix4()
        X_GS = np.linalg.inv(X_WG) @ X_WS
        step = supervisor.phases[int(phase_port.Eval(context)[0])] if supervisor else None
        phase = step.name if step else "controller" if own else "hold"
        # The shell is carried: from the lift until the release, or (no Supervisor) while the cup holds it.
        if (step.carrying if step else own and status[0] > 0.5 and status[4] == SHELL_TARGET):
            if X_GS_sealed is None:
                X_GS_sealed = X_GS
            max_slip = max(max_slip, 1e3 * float(np.linalg.norm(X_GS[:3, 3] - X_GS_sealed[:3, 3])))
        rows.append([t, X_WS[2, 3], status[2], status[0], status[1], *X_WG[:3, 3]])
        if frames is not None:
            frames.append((t, plant.GetPositions(plant_context).copy()))
            if viewer is not None:
                viewer.draw(*frames[-1])
        aligning = step is not None and step.group == "align"  # the place servo's phases
        if servo_port is not None and aligning:
            servo_error.append(float(max(servo_port.Eval(context))))
        if pose_port is not None and aligning:
            servo_error.append(1e3 * float(np.linalg.norm(pose_port.Eval(context)[:3])))
        if kept_port is not None:
            kept = kept_port.Eval(context)[0] > 0.5
            if kept and not (kept_spans and kept_spans[-1][1] is None):
                kept_spans.append([t, None])
            elif not kept and kept_spans and kept_spans[-1][1] is None:
                kept_spans[-1][1] = t
        if supervisor is not None or own:
            e_mm, e_deg = placement_error(plant.EvalBodyPoseInWorld(plant_context, phone).GetAsMatrix4(), X_WS)
            within = e_mm <= tol_mm and e_deg <= tol_deg
            within_since = (within_since if within_since is not None else t) if within else None
        bar.set_description_str(phase, refresh=False)
        bar.update(t - bar.n)
        if phase in ("done", "failed") or t >= scenario.t_max - 1e-9:
            break
        simulator.AdvanceTo(min(scenario.t_max, t + RECORD_PERIOD))
    wall, cpu = time.perf_counter() - wall_start, time.process_time() - cpu_start
    bar.close()

    X_WP = plant.EvalBodyPoseInWorld(plant_context, phone).GetAsMatrix4()
    err_mm, err_deg = placement_error(X_WP, X_WS)
    sim_time = context.get_time()
    log = supervisor.phase_log(supervisor.GetMyContextFromRoot(context)) if supervisor else [(phase, 0.0)]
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
        "success": bool(phase in ("done", "controller") and err_mm <= tol_mm and err_deg <= tol_deg
                        and max_slip <= tol_slip),
        "failure": "",
        "success_criteria": {"placement_error_mm": tol_mm, "placement_error_deg": tol_deg, "max_slip_mm": tol_slip},
        "placement_error_mm": err_mm,
        "placement_error_deg": err_deg,
        "max_slip_mm": max_slip,
        "final_phase": phase,
        "phases": _phase_log(log, kept_spans, context.get_time(),
                             supervisor.notes(supervisor.GetMyContextFromRoot(context)) if supervisor else ()),
    }
    if scenario.faults.blackout_s > 0:
        report["blind_motion_mm"] = blind_motion_mm(scenario, np.array(rows))
    if scenario.task == "hold":  # keep the start pose: nothing to miss
        report["success"], report["success_criteria"] = True, {}
    if supervisor is not None or own:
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
        # From the place servo's first phase to the phase after its last (the place descent, or "failed").
        groups = [(supervisor.phases[supervisor.phase_names.index(n)].group, t0) for n, t0 in log]
        inside = [k for k, (group, _) in enumerate(groups) if group == "align"]
        report["servo_time_s"] = (groups[inside[-1] + 1][1] - groups[inside[0]][1]
                                  if inside and inside[-1] + 1 < len(groups) else None)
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
    if not report["success"]:
        report["failure"] = _failure(report, supervisor.failure(supervisor.GetMyContextFromRoot(context))
                                     if supervisor else "", scenario.t_max)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        _plot(np.array(rows), log, out / "plots.png")
        if frames is not None:
            (viewer or _Viewer(scenario, meshcat)).write_replay(frames, out / "replay.html")
    return report


def blind_motion_mm(scenario: Scenario, rows: np.ndarray) -> float | None:
    """How far the tool moved (mm) while the blacked-out camera left the controllers blind: from the first
    black frame's arrival (the next capture and its delay) and 0.25 s for the arm to stop (the inner loop, its
    twist zeroed mid-motion, overshoots by some 0.5 mm and settles to 0.01 mm in that time) to the blackout's
    end; None when the run ended before then. ``rows``: the run's records (t, ..., p_WG in the last three)."""
    f, c = scenario.faults, scenario.cameras
    t0 = f.blackout_start_s + (c.delay_frames + 1) / c.fps + 0.25
    inside = rows[(rows[:, 0] >= t0) & (rows[:, 0] <= f.blackout_start_s + f.blackout_s)]
    if len(inside) < 2:
        return None
    return 1e3 * float(np.max(np.linalg.norm(inside[:, -3:] - inside[0, -3:], axis=1)))


def _phase_log(log, kept_spans, t_end: float, notes=()) -> list[dict]:
    """The Supervisor's phases, each with notes on what it did unusually (``notes``: (time, text) pairs, such as
    a part never seen) and on what its servo did unseen: the spans in which it steered on a goal kept from its
    last measurement because the features were hidden."""
    phases = [{"name": n, "start_s": s} for n, s in log]
    for t, text in notes:
        entry = next(p for p in reversed(phases) if p["start_s"] <= t + 1e-9)
        entry.setdefault("notes", []).append(f"{t:.2f} s: {text}")
    for start, end in kept_spans:
        entry = next(p for p in reversed(phases) if p["start_s"] <= start + 1e-9)
        entry.setdefault("notes", []).append(
            f"{start:.2f}-{t_end if end is None else end:.2f} s: features hidden; the servo went on towards the "
            "goal kept from its last measurement (in a fixed frame)")
    return phases


def _failure(report: dict, supervisor_failure: str, t_max: float) -> str:
    """Why a run did not succeed: the Supervisor's reason (a timed-out phase, a dropped shell), the end of
    simulated time before the task ended, or each success criterion missed (value > bound)."""
    if supervisor_failure:
        return supervisor_failure
    if report["final_phase"] not in ("done", "failed", "hold", "controller"):
        return f"t_max ({t_max:g} s) reached in phase {report['final_phase']}"
    missed = [f"{key} {report[key]:.4g} > {bound:g}" for key, bound in report["success_criteria"].items()
              if not report[key] <= bound]
    return "; ".join(missed) or "the task did not end"


class _Viewer:
    """Draws recorded plant positions in ``meshcat`` through the MeshcatVisualizer of a cell built for the
    drawing alone (the moving target, a function of time, too): live frame by frame, or as a recording."""

    def __init__(self, scenario: Scenario, meshcat):
        self.meshcat, self.cell = meshcat, make_station(scenario, meshcat=meshcat)
        self.context = self.cell.CreateDefaultContext()
        self.plant = self.cell.GetSubsystemByName("plant")
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.visualizer = self.cell.GetSubsystemByName("meshcat_visualizer(visualizer)")
        self.visualizer_context = self.visualizer.GetMyContextFromRoot(self.context)

    def draw(self, t: float, q: np.ndarray) -> None:
        self.context.SetTime(t)
        self.plant.SetPositions(self.plant_context, q)
        self.visualizer.ForcedPublish(self.visualizer_context)

    def write_replay(self, frames, path: Path) -> None:
        """replay.html: the recorded ``frames`` ((t, q) pairs) as a self-contained Meshcat animation."""
        self.visualizer.StartRecording(False)
        for t, q in frames:
            self.draw(t, q)
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
        path.write_text(self.meshcat.StaticHtml())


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

