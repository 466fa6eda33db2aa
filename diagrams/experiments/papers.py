"""``eyehand experiment NAME --out DIR``: the papers' and the literature's experiments, with figures and a table.

Each experiment writes ``DIR/report.json``, ``DIR/summary.md`` (a table, with the published figure beside ours
where there is one) and PNG figures with labelled axes and units.

vs-canonical
    The standard cases on a free-flying camera (:mod:`eyehand.vision.servo.free_camera`; the camera moves by the
    commanded twist through the SE(3) exponential at 25 Hz, as ViSP's vpSimulatorCamera does), four points of
    a 0.2 m square:

    - ViSP's tutorial-ibvs-4pts: from cMo = (0.15, -0.1, 1.0 m; theta u = 10, -10, 50 deg) to (0, 0, 0.75 m)
      with gain 0.5: samples until ||e||^2 < 1e-4 for the current, desired and mean interaction matrices, and
      PBVS; ViSP reports 191 with the current matrix.
    - A pure rotation about the optical axis of 90 deg (IBVS retreats along the axis, then converges: the
      retreat distance is reported) and of 180 deg (IBVS with the current matrix retreats without end and fails;
      PBVS succeeds).

seed001-stationary
    Seed 001 Figs 6-9 on the seed001-pbvs scenario (PA-10-like arm, eye-in-hand, nine-dot target fixed on the
    table, desired target pose (0, 0, 300 mm), RPY (0, 0, 0) in the seed's frames): "kinematics alone" (task
    target_look_then_move: the target's planar pose from one look, through the believed eye-hand relation, the
    tool moved there open loop) against PI visual control in the camera frame (task pbvs_track), each with the
    exact eye-hand relation and with one 10 mm / 3 deg off (``calibration_error.hand_eye_mm``, ``_deg``;
    directions from the scenario's seed, recorded). The error plotted is the target's true pose in the camera
    against the desired one.

seed001-moving
    Seed 001 Figs 10-11 on the seed001-moving scenario: the target moved as a hand would (its
    ``target_motion``, eyehand.vision.servo.target_motion), rendered where it is, the arm keeping it at the desired
    pose with the PI law, alone (gains from the stability analysis) and with the target's motion predicted by an
    alpha-beta filter and fed forward (``pbvs_predictor``). Reports the maximum position and orientation
    tracking errors (overall and per axis) of both beside the paper's 35.5 mm (X) and 16.5 deg (pitch), and the
    error a camera standing still would have seen.

Errors (both seed 001 experiments): position p_CO - p_COd in the camera frame (mm); orientation the roll,
pitch, yaw (about the camera's x, y, z) of R_CO R_COd^T, which is the seed's R_CT for its target frame T (ours,
O, has +z towards the camera: T = O turned half a turn about x) (deg), and its angle.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from eyehand.vision.pose.stereo import fixed_angles_xyz
from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.free_camera import pose_from_translation_theta_u, servo
from eyehand.vision.servo.target_motion import AXES, hand_motion_offset

EXPERIMENTS = {"vs-canonical": "the classic visual servoing cases on a free-flying camera (ViSP's 4-point IBVS, "
                               "90 and 180 deg about the optical axis, interaction-matrix choices, PBVS)",
               "seed000-calibration": "look-then-move against binocular look-and-move as the calibration error "
                                      "grows, eye-to-hand and eye-in-hand: final placement error",
               "seed000-workspace": "eye-to-hand against eye-in-hand: stereo precision and usable workspace over the "
                                    "table, and the height at which the eye-in-hand pair loses binocular overlap",
               "seed001-stationary": "seed 001 Figs 6-9: kinematics alone vs PI visual control, fixed target, "
                                     "exact and 10 mm / 3 deg eye-hand relation",
               "seed001-moving": "seed 001 Figs 10-11: PI visual control keeps a hand-moved target at "
                                 "(0, 0, 300 mm); maximum tracking errors"}
VISP_ITERATIONS = 191  # ViSP's tutorial-ibvs-4pts, current interaction matrix


def _canonical_runs():
    goal = pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, 0.0])
    start = pose_from_translation_theta_u([0.15, -0.1, 1.0], np.radians([10.0, -10.0, 50.0]))
    runs = {f"ibvs_{choice}": servo(start, goal, interaction=choice) for choice in ("current", "desired", "mean")}
    runs["pbvs"] = servo(start, goal, law="pbvs")
    # Rotations about the optical axis; 180 deg is taken a hair short so that theta u has a defined axis.
    for deg in (90.0, 180.0):
        turned = pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, np.radians(deg) * (1 - 1e-6)])
        runs[f"rot{deg:.0f}_ibvs"] = servo(turned, goal, max_samples=1500)
        runs[f"rot{deg:.0f}_pbvs"] = servo(turned, goal, law="pbvs", max_samples=1500)
    return runs


def max_retreat(run) -> float:
    """How far the camera moved back along the optical axis beyond the start (m), over the run."""
    z = -run.camera_path_O[:, 2]
    return float(np.max(z) - z[0]) if len(z) else float("nan")


def _arm_runs(t_max: float | None):
    """The canonical cases on the arm (eyehand.diagrams.experiments.vs_arm), each within ``t_max`` s (default 12 s,
    15 s for the turns about the optical axis: 300 and 375 samples)."""
    from eyehand.diagrams.experiments.vs_arm import scaled, servo_on_arm

    goal = scaled(pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, 0.0]))
    start = scaled(pose_from_translation_theta_u([0.15, -0.1, 1.0], np.radians([10.0, -10.0, 50.0])))
    runs = {f"ibvs_{choice}": servo_on_arm(start, goal, interaction=choice, t_max=t_max or 12.0)
            for choice in ("current", "desired", "mean")}
    runs["pbvs"] = servo_on_arm(start, goal, law="pbvs", t_max=t_max or 12.0)
    for deg in (90.0, 180.0):
        turned = scaled(pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, np.radians(deg) * (1 - 1e-6)]))
        runs[f"rot{deg:.0f}_ibvs"] = servo_on_arm(turned, goal, t_max=t_max or 15.0)
        runs[f"rot{deg:.0f}_pbvs"] = servo_on_arm(turned, goal, law="pbvs", t_max=t_max or 15.0)
    return runs


def _rows(runs) -> dict:
    rows = {}
    for name, run in runs.items():
        final = run.error[-1] if len(run.error) else np.full(8, np.nan)
        rows[name] = {"samples_to_converge": run.converged_at, "converged": run.converged_at is not None,
                      "final_error_norm_sq": float(final @ final), "max_retreat_m": max_retreat(run),
                      "samples_run": int(len(run.error))}
    return rows


def vs_canonical(out: Path, *, arm: bool = True, arm_t_max: float | None = None) -> dict:
    """Runs the canonical cases on the free camera and (with ``arm``) on the arm, each arm run within
    ``arm_t_max`` s, and writes report.json, summary.md and the figures to ``out``."""
    runs = _canonical_runs()
    rows = _rows(runs)
    arm_runs = _arm_runs(arm_t_max) if arm else {}
    arm_rows = _rows(arm_runs)
    report = {"experiment": "vs-canonical", "dt_s": 0.04, "gain": 0.5, "threshold_error_norm_sq": 1e-4,
              "visp_iterations_current": VISP_ITERATIONS, "runs": rows, "arm": arm_rows}
    if arm:
        from eyehand.diagrams.experiments.vs_arm import SCALE

        report["arm_setup"] = {"scenario": "seed001-pbvs at 25 Hz", "square_half_side_m": 0.1 * SCALE,
                               "scale_of_visp_case": SCALE, "features": "rendered dots (0, +-40 mm), (+-40 mm, 0)",
                               "t_max_s": arm_t_max}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# vs-canonical: the classic visual servoing cases on a free-flying camera and on the arm", "",
             "Four points of a 0.2 m square, 25 Hz, gain 0.5, converged when ||e||^2 < 1e-4. On the arm: seed 001's "
             "7-DOF arm and eye-in-hand camera, the nine-dot target's four edge dots (the same images at 0.283 of "
             "the scale), rendered and measured, through the inner loop and the plant "
             "(eyehand.diagrams.experiments.vs_arm).", "",
             "| case | published | free camera: samples | max retreat (m) | arm: samples "
             "| max retreat (m, x 1/0.283) |", "|---|---|---|---|---|---|"]
    published = {"ibvs_current": f"{VISP_ITERATIONS} (ViSP tutorial-ibvs-4pts)",
                 "rot180_ibvs": "fails (Chaumette 1998)", "rot90_ibvs": "retreats, converges"}

    def samples(row):
        return row["samples_to_converge"] if row["converged"] else f"does not converge ({row['samples_run']} run)"

    for name, row in rows.items():
        on_arm = arm_rows.get(name)
        arm_cells = (f"{samples(on_arm)} | {on_arm['max_retreat_m'] / report['arm_setup']['scale_of_visp_case']:.3f}"
                     if on_arm else "- | -")
        lines.append(f"| {name} | {published.get(name, '')} | {samples(row)} | {row['max_retreat_m']:.3f} | "
                     f"{arm_cells} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plots(runs, out)
    if arm:
        _plots(arm_runs, out, prefix="arm_", goal_xy=runs["ibvs_current"].xy[-1])  # the same image points
    return report


def _plots(runs, out: Path, *, prefix: str = "", goal_xy=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name in ("ibvs_current", "rot90_ibvs", "rot180_ibvs", "pbvs"):
        run = runs[name]
        if not len(run.error):
            continue
        fig, axes = plt.subplots(2, 2, figsize=(10, 8))
        ax = axes[0, 0]
        for i in range(run.xy.shape[1]):
            ax.plot(run.xy[:, i, 0], run.xy[:, i, 1], lw=1)
            ax.plot(*run.xy[0, i], "o", color="0.5")
        goal = runs["ibvs_current"].xy[-1] if goal_xy is None else goal_xy
        ax.plot(goal[:, 0], goal[:, 1], "k*", ms=10, label="desired")
        ax.set_xlabel("x (normalised image coordinate)")
        ax.set_ylabel("y (normalised image coordinate)")
        ax.invert_yaxis()
        ax.legend(fontsize=8)
        ax.set_title(f"{prefix}{name}: feature trajectories")
        ax = axes[0, 1]
        t = 0.04 * np.arange(len(run.error))
        ax.semilogy(t, np.maximum(np.sum(run.error**2, axis=1), 1e-16))
        ax.axhline(1e-4, color="0.6", lw=0.8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("||e||^2")
        ax = axes[1, 0]
        for k, label in enumerate(("v_x (m/s)", "v_y (m/s)", "v_z (m/s)", "w_x (rad/s)", "w_y (rad/s)", "w_z (rad/s)")):
            ax.plot(t, run.twist[:, k], label=label, lw=1)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("camera twist in C")
        ax.legend(fontsize=7)
        ax = fig.add_subplot(2, 2, 4, projection="3d")
        axes[1, 1].remove()
        path = run.camera_path_O
        ax.plot(path[:, 0], path[:, 1], path[:, 2])
        for axis, values in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), path.T, strict=True):
            middle, half = 0.5 * (values.max() + values.min()), max(0.05, 0.5 * np.ptp(values))
            axis(middle - half, middle + half)  # at least 10 cm wide, so round-off does not fill an axis
        ax.set_xlabel("x_O (m)")
        ax.set_ylabel("y_O (m)")
        ax.set_zlabel("z_O (m)")
        ax.set_title("camera path in the target frame")
        fig.tight_layout()
        fig.savefig(out / f"{prefix}{name}.png", dpi=80)
        plt.close(fig)


HAND_EYE_ERROR = {"calibration_error.hand_eye_mm": 10.0, "calibration_error.hand_eye_deg": 3.0}
STATIONARY_RUNS = {  # name: (task, eye-hand relation accurate, the paper's figure)
    "kinematics_accurate": ("target_look_then_move", True, "Fig. 6"),
    "kinematics_inaccurate": ("target_look_then_move", False, "Fig. 7"),
    "pi_accurate": ("pbvs_track", True, "Fig. 8"),
    "pi_inaccurate": ("pbvs_track", False, "Fig. 9"),
}
PAPER_MOVING = {"max_position_error_mm": 35.5, "position_axis": "x", "max_orientation_error_deg": 16.5,
                "orientation_axis": "pitch"}
RECORD_PERIOD_S = 0.01


def relative_pose_error(X_CO: np.ndarray, X_CO_desired: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(p_CO - p_COd (mm, 3), roll, pitch, yaw of R_CO R_COd^T (deg, 3), its rotation angle (deg))."""
    R = X_CO[:3, :3] @ X_CO_desired[:3, :3].T
    return (1e3 * (X_CO[:3, 3] - X_CO_desired[:3, 3]), np.degrees(fixed_angles_xyz(R)),
            float(np.degrees(np.linalg.norm(rotation_log(R)))))


def track_relative_pose(scenario) -> dict:
    """Simulates ``scenario`` (a seed 001 task) for ``t_max`` and records, every 10 ms, the target's true pose
    error in the left camera (true camera and target poses at that instant), and the estimate's validity.

    Returns arrays ``t`` (s), ``position_mm`` (N x 3), ``rpy_deg`` (N x 3), ``angle_deg`` (N), ``valid`` (N),
    ``still_position_mm``, ``still_rpy_deg``, ``still_angle_deg`` (the error a camera held at its start pose
    would see), ``camera_lag_mm`` (N, the camera's distance from where it should be, X_WO X_COd^-1) and
    ``camera_goal_travel_mm`` (N, how far that place is from where it was at the start), ``estimate_error_mm``
    and ``_deg`` (N, the planar pose estimate against the truth at its image's capture; NaN within 2 ms of a
    capture), ``wall_time_s`` and
    ``calibration_error`` (what the controller believed, as run reports it).
    """
    from eyehand.diagrams.beliefs import believed_calibration
    from eyehand.diagrams.perception import DEFAULT_LATENCY_S
    from eyehand.diagrams.scenario import pose
    from eyehand.diagrams.station import camera_mounting, cell_models, make_simulator, station_of, target_pose
    from eyehand.diagrams.tasks import make_task_diagram

    start = time.perf_counter()
    diagram = make_task_diagram(scenario)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    cell = station_of(diagram)
    plant = cell.GetSubsystemByName("plant")
    models = cell_models(cell)
    flange = plant.GetFrameByName("flange", models.arm).body()
    _, X_BL, _ = camera_mounting(plant, cell.GetSubsystemByName("scene_graph"), models, scenario)
    X_COd = pose(scenario.X_CO_desired).GetAsMatrix4()
    valid_port = diagram.GetOutputPort("perception.target_valid")
    estimate_port = diagram.GetOutputPort("perception.X_LO_hat")
    stamp_port, X_WL_capture_port = diagram.GetOutputPort("camera.frame_stamp"), diagram.GetOutputPort("camera.X_WL")
    columns = {key: [] for key in ("t", "position_mm", "rpy_deg", "angle_deg", "valid", "still_position_mm",
                                   "still_rpy_deg", "still_angle_deg", "camera_lag_mm", "camera_goal_travel_mm",
                                   "estimate_error_mm", "estimate_error_deg")}
    p_WCd_start = None
    X_LW_start = None
    steps = int(round(scenario.t_max / RECORD_PERIOD_S))
    for k in range(steps + 1):
        if k:
            simulator.AdvanceTo(k * RECORD_PERIOD_S)
        X_WL = (plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), flange) @ X_BL).GetAsMatrix4()
        X_WO = target_pose(diagram, context).GetAsMatrix4()
        X_LW_start = np.linalg.inv(X_WL) if X_LW_start is None else X_LW_start
        for prefix, X_LW in (("", np.linalg.inv(X_WL)), ("still_", X_LW_start)):
            p, rpy, angle = relative_pose_error(X_LW @ X_WO, X_COd)
            columns[f"{prefix}position_mm"].append(p)
            columns[f"{prefix}rpy_deg"].append(rpy)
            columns[f"{prefix}angle_deg"].append(angle)
        # Where the camera should be (X_WO X_COd^-1): how far it is from there, how far that is from the start.
        p_WCd = (X_WO @ np.linalg.inv(X_COd))[:3, 3]
        p_WCd_start = p_WCd if p_WCd_start is None else p_WCd_start
        columns["camera_lag_mm"].append(1e3 * float(np.linalg.norm(X_WL[:3, 3] - p_WCd)))
        columns["camera_goal_travel_mm"].append(1e3 * float(np.linalg.norm(p_WCd - p_WCd_start)))
        # The estimate against the truth at the capture of the frame it came from (the target's pose then); not
        # in the instant between a capture and the estimate from it (a sample can fall there by round-off).
        stamp = stamp_port.Eval(context)[0]
        p, angle = np.full(3, np.nan), np.nan
        if context.get_time() - stamp >= 2 * DEFAULT_LATENCY_S:
            X_LO_capture = X_WL_capture_port.Eval(context).inverse() @ target_pose(diagram, context, at_time=stamp)
            p, _, angle = relative_pose_error(estimate_port.Eval(context).GetAsMatrix4(),
                                              X_LO_capture.GetAsMatrix4())
        columns["estimate_error_mm"].append(float(np.linalg.norm(p)))
        columns["estimate_error_deg"].append(angle)
        columns["t"].append(context.get_time())
        columns["valid"].append(float(valid_port.Eval(context)[0]))
    run = {key: np.array(value) for key, value in columns.items()}
    run["wall_time_s"] = time.perf_counter() - start
    run["calibration_error"] = believed_calibration(cell, scenario)[2]
    return run


def _scenario(name: str, overrides: dict, t_max: float | None):
    from eyehand.diagrams.scenario import load_scenario

    items = dict(overrides, **({"t_max": t_max} if t_max is not None else {}))
    return load_scenario(name, [f"{key}={value}" for key, value in items.items()])


def _lost(run: dict) -> int:
    """Samples without a valid target estimate after the first one (the first arrives 1 ms after t = 0)."""
    seen = np.flatnonzero(run["valid"] > 0.5)
    return int(np.sum(run["valid"][seen[0]:] < 0.5)) if len(seen) else len(run["valid"])


def _after_first_estimate(run: dict, key: str, statistic=np.nanmax) -> float:
    """``statistic`` (default the largest) of ``run[key]`` from the first valid estimate on, NaNs (not sampled)
    left out."""
    seen = np.flatnonzero(run["valid"] > 0.5)
    return float(statistic(run[key][seen[0]:])) if len(seen) else float("nan")


def _final(run: dict) -> dict:
    """The errors at the end of a run: norms, per axis, and the largest over its last 0.5 s."""
    tail = run["t"] >= run["t"][-1] - 0.5
    p, rpy = run["position_mm"], run["rpy_deg"]
    return {"final_position_error_mm": float(np.linalg.norm(p[-1])),
            "final_orientation_error_deg": float(run["angle_deg"][-1]),
            "final_position_error_xyz_mm": p[-1].tolist(), "final_orientation_error_rpy_deg": rpy[-1].tolist(),
            "last_0.5s_max_position_error_mm": float(np.max(np.linalg.norm(p[tail], axis=1))),
            "last_0.5s_max_orientation_error_deg": float(np.max(run["angle_deg"][tail]))}


def seed001_stationary(out: Path, *, t_max: float | None = None, runs=tuple(STATIONARY_RUNS)) -> dict:
    """Seed 001 Figs 6-9 (see the module docstring); ``t_max`` shortens every run (default the scenario's 5 s),
    ``runs`` picks some of STATIONARY_RUNS."""
    unknown = set(runs) - set(STATIONARY_RUNS)
    if unknown:
        raise ValueError(f"runs: {sorted(unknown)} not among {', '.join(STATIONARY_RUNS)}")
    start = time.perf_counter()
    rows, series = {}, {}
    for name in runs:
        task, accurate, figure = STATIONARY_RUNS[name]
        scenario = _scenario("seed001-pbvs", dict({"task": task}, **({} if accurate else HAND_EYE_ERROR)), t_max)
        run = track_relative_pose(scenario)
        series[name] = run
        rows[name] = {"task": task, "paper_figure": figure, "eye_hand_error": run["calibration_error"]["hand_eye"],
                      **_final(run),
                      "target_lost_samples": _lost(run), "sim_time_s": float(run["t"][-1]),
                      "max_estimate_error_mm": _after_first_estimate(run, "estimate_error_mm"),
                      "max_estimate_error_deg": _after_first_estimate(run, "estimate_error_deg"),
                      "wall_time_s": run["wall_time_s"]}
    report = {"experiment": "seed001-stationary", "scenario": "seed001-pbvs",
              "desired_X_CO": "(0, 0, 300 mm), RPY (0, 0, 0) in the seed's frames", "eye_hand_error_injected":
              HAND_EYE_ERROR, "runs": rows, "wall_time_s": time.perf_counter() - start}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# seed001-stationary: kinematics alone vs PI visual control, fixed target (seed 001 Figs 6-9)", "",
             "The target's true pose in the camera against (0, 0, 300 mm), RPY (0, 0, 0); inaccurate = the believed "
             f"eye-hand relation {HAND_EYE_ERROR['calibration_error.hand_eye_mm']:g} mm / "
             f"{HAND_EYE_ERROR['calibration_error.hand_eye_deg']:g} deg off. The paper gives these as plots only "
             "(no numbers): kinematics degrades with the eye-hand error, PI control does not.", "",
             "| run | paper | paper's finding | final position error (mm) | final orientation error (deg) |",
             "|---|---|---|---|---|"]
    finding = {"kinematics_accurate": "converges", "kinematics_inaccurate": "offset by the eye-hand error",
               "pi_accurate": "converges", "pi_inaccurate": "unaffected by the eye-hand error"}
    for name, row in rows.items():
        lines.append(f"| {name} | {row['paper_figure']} | {finding[name]} | {row['final_position_error_mm']:.2f} | "
                     f"{row['final_orientation_error_deg']:.2f} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    for name, run in series.items():
        title = f"{name.replace('_', ', ')} eye-hand relation ({STATIONARY_RUNS[name][2]} of seed 001)"
        _plot_pose_error(run, out / f"{name}.png", title)
    _plot_comparison(series, out / "comparison.png")
    return report


def _plot_comparison(series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, run in series.items():
        style = "-" if name.startswith("pi") else "--"
        axes[0].semilogy(run["t"], np.maximum(np.linalg.norm(run["position_mm"], axis=1), 1e-3), style, label=name)
        axes[1].semilogy(run["t"], np.maximum(run["angle_deg"], 1e-4), style, label=name)
    axes[0].set_ylabel("|target position error| in camera (mm)")
    axes[1].set_ylabel("target orientation error angle (deg)")
    for ax in axes:
        ax.set_xlabel("time (s)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("seed 001 Figs 6-9: kinematics alone (dashed) vs PI visual control (solid)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def seed001_moving(out: Path, *, t_max: float | None = None) -> dict:
    """Seed 001 Figs 10-11 (see the module docstring); ``t_max`` shortens the run (default the scenario's)."""
    scenario = _scenario("seed001-moving", {}, t_max)
    run = track_relative_pose(scenario)
    predicted = track_relative_pose(_scenario("seed001-moving", {"pbvs_predictor": "{}"}, t_max))
    from eyehand.diagrams.scenario import TargetPredictor

    predictor = TargetPredictor()
    p, rpy = np.abs(run["position_mm"]), np.abs(run["rpy_deg"])
    still_p = np.abs(run["still_position_mm"])
    m = scenario.target_motion
    offsets = np.array([hand_motion_offset(t, m.amplitude(), m.frequency_hz, m.phase_rad(), m.ramp_s)
                        for t in run["t"]])
    rates = np.gradient(offsets, run["t"], axis=0)
    report = {
        "experiment": "seed001-moving", "scenario": "seed001-moving",
        "max_position_error_mm": float(np.max(np.linalg.norm(run["position_mm"], axis=1))),
        "max_orientation_error_deg": float(np.max(run["angle_deg"])),
        "max_position_error_axis_mm": dict(zip("xyz", np.max(p, axis=0).tolist(), strict=True)),
        "max_orientation_error_axis_deg": dict(zip(AXES[3:], np.max(rpy, axis=0).tolist(), strict=True)),
        "paper": PAPER_MOVING,
        "still_camera_max_position_error_mm": float(np.max(np.linalg.norm(run["still_position_mm"], axis=1))),
        "still_camera_max_orientation_error_deg": float(np.max(run["still_angle_deg"])),
        "still_camera_max_position_error_axis_mm": dict(zip("xyz", np.max(still_p, axis=0).tolist(), strict=True)),
        "max_estimate_error_mm": _after_first_estimate(run, "estimate_error_mm"),
        "max_estimate_error_deg": _after_first_estimate(run, "estimate_error_deg"),
        "median_estimate_error_mm": _after_first_estimate(run, "estimate_error_mm", np.nanmedian),
        "median_estimate_error_deg": _after_first_estimate(run, "estimate_error_deg", np.nanmedian),
        "max_camera_lag_mm": float(np.max(run["camera_lag_mm"])),
        "max_camera_goal_travel_mm": float(np.max(run["camera_goal_travel_mm"])),
        "target_lost_samples": _lost(run),
        "target_motion": {"X_WO_rest_m": scenario.X_WO.translation.tolist(), "amplitude_m": m.amplitude_m,
                          "amplitude_deg": m.amplitude_deg, "frequency_hz": m.frequency_hz,
                          "phase_deg": m.phase_deg, "ramp_s": m.ramp_s,
                          "peak_speed_mm_s": 1e3 * float(np.max(np.linalg.norm(rates[:, :3], axis=1))),
                          "peak_rate_deg_s": float(np.degrees(np.max(np.abs(rates[:, 3:])))),
                          "law": "offset_i(t) = s(t / ramp_s) a_i sin(2 pi f_i t + phase_i), s minimum jerk, "
                                 "X_WO(t) = X_WO [Rz(yaw) Ry(pitch) Rx(roll), (x, y, z)]"},
        "with_prediction": {
            "max_position_error_mm": float(np.max(np.linalg.norm(predicted["position_mm"], axis=1))),
            "max_orientation_error_deg": float(np.max(predicted["angle_deg"])),
            "max_position_error_axis_mm": dict(zip("xyz", np.max(np.abs(predicted["position_mm"]), axis=0).tolist(),
                                                   strict=True)),
            "max_orientation_error_axis_deg": dict(zip(AXES[3:], np.max(np.abs(predicted["rpy_deg"]), axis=0).tolist(),
                                                       strict=True)),
            "target_lost_samples": _lost(predicted),
            "alpha": predictor.alpha, "beta": predictor.beta},
        "gains": {"Kp": scenario.pbvs_kp, "Ki": scenario.pbvs_ki}, "fps": scenario.cameras.fps,
        "sim_time_s": float(run["t"][-1]), "wall_time_s": run["wall_time_s"],
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    w = report["with_prediction"]
    axis_p = max(report["max_position_error_axis_mm"], key=report["max_position_error_axis_mm"].get)
    axis_r = max(report["max_orientation_error_axis_deg"], key=report["max_orientation_error_axis_deg"].get)
    paper_p = f"{PAPER_MOVING['max_position_error_mm']} mm ({PAPER_MOVING['position_axis']})"
    paper_r = f"{PAPER_MOVING['max_orientation_error_deg']} deg ({PAPER_MOVING['orientation_axis']})"
    lines = ["# seed001-moving: PI visual control keeps a hand-moved target at (0, 0, 300 mm) (seed 001 Figs 10-11)",
             "", f"Target motion: {m.amplitude_m} m, {m.amplitude_deg} deg (x y z, roll pitch yaw), "
             f"{m.frequency_hz} Hz, faded in over {m.ramp_s} s; Kp {scenario.pbvs_kp}, Ki {scenario.pbvs_ki}, "
             f"{scenario.cameras.fps:g} Hz camera; {report['sim_time_s']:.1f} s simulated.", "",
             f"PI alone: Kp and Ki from the stability analysis (gain margin 3 with a frame of delay). PI with "
             f"prediction: an alpha-beta filter (alpha {predictor.alpha}, beta {predictor.beta}) of the target's "
             "estimated pose feeds its motion forward into the same PI law (pbvs_predictor).", "",
             "| figure | paper | PI alone | PI with prediction | a camera standing still |", "|---|---|---|---|---|",
             f"| max position error, largest axis (Fig. 10) | {paper_p} | "
             f"{report['max_position_error_axis_mm'][axis_p]:.1f} mm ({axis_p}) | "
             f"{w['max_position_error_axis_mm'][axis_p]:.1f} mm ({axis_p}) | "
             f"{report['still_camera_max_position_error_axis_mm'][axis_p]:.1f} mm ({axis_p}) |",
             f"| max position error, x | {paper_p} | {report['max_position_error_axis_mm']['x']:.1f} mm | "
             f"{w['max_position_error_axis_mm']['x']:.1f} mm | "
             f"{report['still_camera_max_position_error_axis_mm']['x']:.1f} mm |",
             f"| max orientation error, largest axis (Fig. 11) | {paper_r} | "
             f"{report['max_orientation_error_axis_deg'][axis_r]:.1f} deg ({axis_r}) | "
             f"{w['max_orientation_error_axis_deg'][axis_r]:.1f} deg ({axis_r}) | |",
             f"| max orientation error, pitch | {paper_r} | {report['max_orientation_error_axis_deg']['pitch']:.1f} deg"
             f" | {w['max_orientation_error_axis_deg']['pitch']:.1f} deg | |",
             f"| max position error, norm | | {report['max_position_error_mm']:.1f} mm | "
             f"{w['max_position_error_mm']:.1f} mm | {report['still_camera_max_position_error_mm']:.1f} mm |",
             f"| max orientation error, angle | | {report['max_orientation_error_deg']:.1f} deg | "
             f"{w['max_orientation_error_deg']:.1f} deg | {report['still_camera_max_orientation_error_deg']:.1f} deg |",
             f"| camera's max distance from where it should be | | {report['max_camera_lag_mm']:.1f} mm | | "
             f"{report['max_camera_goal_travel_mm']:.1f} mm |",
             f"| planar pose estimate against the truth, median (max) | | "
             f"{report['median_estimate_error_mm']:.2f} mm, {report['median_estimate_error_deg']:.2f} deg "
             f"({report['max_estimate_error_mm']:.2f} mm, {report['max_estimate_error_deg']:.2f} deg) | | |",
             f"| samples without a target estimate | | {report['target_lost_samples']} | "
             f"{w['target_lost_samples']} | |"]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plot_pose_error(run, out / "tracking_error.png", "moving target, PI control (Figs. 10-11 of seed 001)",
                     still=True)
    _plot_target_motion(run["t"], offsets, out / "target_motion.png")
    return report


def _plot_target_motion(t: np.ndarray, offsets: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for k, axis in enumerate(AXES):
        ax, scale = (axes[0], 1e3) if k < 3 else (axes[1], np.degrees(1.0))
        ax.plot(t, scale * offsets[:, k], label=axis)
    axes[0].set_ylabel("target offset from rest (mm)")
    axes[1].set_ylabel("target rotation from rest (deg)")
    axes[1].set_xlabel("time (s)")
    axes[0].set_title("the hand-like target motion (eyehand.vision.servo.target_motion)")
    for ax in axes:
        ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_pose_error(run: dict, path: Path, title: str, *, still: bool = False) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    t = run["t"]
    for k, axis in enumerate("xyz"):
        line, = axes[0].plot(t, run["position_mm"][:, k], label=axis)
        if still:
            axes[0].plot(t, run["still_position_mm"][:, k], color=line.get_color(), ls=":", lw=0.8,
                         label=f"{axis}, camera standing still")
    for k, axis in enumerate(AXES[3:]):
        line, = axes[1].plot(t, run["rpy_deg"][:, k], label=axis)
        if still:
            axes[1].plot(t, run["still_rpy_deg"][:, k], color=line.get_color(), ls=":", lw=0.8,
                         label=f"{axis}, camera standing still")
    axes[0].set_ylabel("target position error in camera (mm)")
    axes[1].set_ylabel("target orientation error (deg)")
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(title)
    for ax in axes:
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_experiment(name: str, out: Path, *, t_max: float | None = None) -> dict:
    """Runs experiment ``name`` into ``out``; ``t_max`` shortens the simulated runs (s): the seed 001
    experiments' and vs-canonical's on the arm."""
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment: {name!r} is not one of {', '.join(EXPERIMENTS)}")
    if t_max is not None and not t_max > 0:
        raise ValueError(f"t_max: must be > 0 (got {t_max})")
    if t_max is not None and name in ("seed000-workspace", "seed000-calibration"):
        raise ValueError(f"t_max: {name} runs whole tasks or no timed simulation; it has no t_max")
    if name == "seed000-calibration":
        from eyehand.diagrams.experiments.calibration import seed000_calibration

        return seed000_calibration(out)
    if name == "seed000-workspace":
        from eyehand.diagrams.experiments.workspace import seed000_workspace

        return seed000_workspace(out)
    if name == "seed001-stationary":
        return seed001_stationary(out, t_max=t_max)
    if name == "seed001-moving":
        return seed001_moving(out, t_max=t_max)
    return vs_canonical(out, arm_t_max=t_max)
