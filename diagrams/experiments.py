"""``eyehand experiment NAME --out DIR``: the papers' and the literature's experiments, with figures and a table.

Each experiment writes ``DIR/report.json``, ``DIR/summary.md`` (a table, with the published figure beside ours
where there is one) and PNG figures with labelled axes and units.

vs-canonical
    The standard cases on a free-flying camera (:mod:`eyehand.vision.free_camera`; the camera moves by the
    commanded twist through the SE(3) exponential at 25 Hz, as ViSP's vpSimulatorCamera does), four points of
    a 0.2 m square:

    - ViSP's tutorial-ibvs-4pts: from cMo = (0.15, -0.1, 1.0 m; theta u = 10, -10, 50 deg) to (0, 0, 0.75 m)
      with gain 0.5: samples until ||e||^2 < 1e-4 for the current, desired and mean interaction matrices, and
      PBVS; ViSP reports 191 with the current matrix.
    - A pure rotation about the optical axis of 90 deg (IBVS retreats along the axis, then converges: the
      retreat distance is reported) and of 180 deg (IBVS with the current matrix retreats without end and fails;
      PBVS succeeds).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eyehand.vision.free_camera import pose_from_translation_theta_u, servo

EXPERIMENTS = {"vs-canonical": "the classic visual servoing cases on a free-flying camera (ViSP's 4-point IBVS, "
                               "90 and 180 deg about the optical axis, interaction-matrix choices, PBVS)",
               "seed000-workspace": "eye-to-hand against eye-in-hand: stereo precision and usable workspace over the "
                                    "table, and the height at which the eye-in-hand pair loses binocular overlap"}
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


def _retreat(run) -> float:
    """How far the camera moved back along the optical axis beyond the start (m), over the run."""
    z = -run.camera_path_O[:, 2]
    return float(np.max(z) - z[0]) if len(z) else float("nan")


def vs_canonical(out: Path) -> dict:
    """Runs the canonical cases and writes report.json, summary.md and the figures to ``out``."""
    runs = _canonical_runs()
    rows = {}
    for name, run in runs.items():
        final = run.error[-1] if len(run.error) else np.full(8, np.nan)
        rows[name] = {"samples_to_converge": run.converged_at, "converged": run.converged_at is not None,
                      "final_error_norm_sq": float(final @ final), "max_retreat_m": _retreat(run),
                      "samples_run": int(len(run.error))}
    report = {"experiment": "vs-canonical", "dt_s": 0.04, "gain": 0.5, "threshold_error_norm_sq": 1e-4,
              "visp_iterations_current": VISP_ITERATIONS, "runs": rows}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# vs-canonical: the classic visual servoing cases on a free-flying camera", "",
             "Four points of a 0.2 m square, 25 Hz, gain 0.5, converged when ||e||^2 < 1e-4.", "",
             "| case | samples to converge | published | max retreat (m) |", "|---|---|---|---|"]
    published = {"ibvs_current": f"{VISP_ITERATIONS} (ViSP tutorial-ibvs-4pts)",
                 "rot180_ibvs": "fails (Chaumette 1998)", "rot90_ibvs": "retreats, converges"}
    for name, row in rows.items():
        samples = row["samples_to_converge"] if row["converged"] else "does not converge"
        lines.append(f"| {name} | {samples} | {published.get(name, '')} | {row['max_retreat_m']:.3f} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plots(runs, out)
    return report


def _plots(runs, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name in ("ibvs_current", "rot90_ibvs", "rot180_ibvs", "pbvs"):
        run = runs[name]
        fig, axes = plt.subplots(2, 2, figsize=(10, 8))
        ax = axes[0, 0]
        for i in range(run.xy.shape[1]):
            ax.plot(run.xy[:, i, 0], run.xy[:, i, 1], lw=1)
            ax.plot(*run.xy[0, i], "o", color="0.5")
        goal = runs["ibvs_current"].xy[-1]
        ax.plot(goal[:, 0], goal[:, 1], "k*", ms=10, label="desired")
        ax.set_xlabel("x (normalised image coordinate)")
        ax.set_ylabel("y (normalised image coordinate)")
        ax.invert_yaxis()
        ax.legend(fontsize=8)
        ax.set_title(f"{name}: feature trajectories")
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
        fig.savefig(out / f"{name}.png", dpi=80)
        plt.close(fig)


def run_experiment(name: str, out: Path) -> dict:
    if name not in EXPERIMENTS:
        raise ValueError(f"experiment: {name!r} is not one of {', '.join(EXPERIMENTS)}")
    if name == "seed000-workspace":
        from eyehand.diagrams.workspace import seed000_workspace

        return seed000_workspace(out)
    return vs_canonical(out)
