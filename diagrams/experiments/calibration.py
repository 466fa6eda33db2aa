"""Seed 000's central claim as an experiment: look-then-move against binocular look-and-move as the calibration
error grows, eye-to-hand and eye-in-hand.

Seed 000 (conclusion): "the look-then-move open-loop approach typically fails to maintain task precision
without precise calibration, whereas the look-and-move closed-loop one appears to be capable of achieving tasks
with precision despite only approximate calibration". Here every assembly scenario of both kinds runs, from
rendered images, with what its controllers believe perturbed by ``calibration_error`` (the simulator keeps the
truth): the three errors together at fractions ``levels`` of FULL (10 mm and 3 deg of hand-eye error, 3 % on
the intrinsics, the visual control issue's figures), and, with ``singles``, each of the three alone at its full
size. Each setting is a sweep (eyehand.diagrams.sweep.engine: worker processes, a timeout, a journal) over the
scenarios, with the same seeded error directions for every controller. The placement error is the shell's
final pose against its seat (the report's ``placement_error_mm`` / ``_deg``); a run whose task fails (the
shell missed, dropped or never placed) is marked so.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eyehand.diagrams.scenario import builtin_scenarios
from eyehand.diagrams.sweep.engine import parse_spec, run_sweep

FULL = {"hand_eye_mm": 10.0, "hand_eye_deg": 3.0, "intrinsics_pct": 3.0}
LEVELS = (0.0, 0.25, 0.5, 1.0)
# (label, scenario, closed loop).
CONTROLLERS = (
    ("look-then-move, eye-to-hand", "assembly-look-then-move", False),
    ("look-and-move (binocular IBVS), eye-to-hand", "assembly-ibvs-eye-to-hand", True),
    ("look-then-move, eye-in-hand", "assembly-look-then-move-eye-in-hand", False),
    ("look-and-move (binocular IBVS), eye-in-hand", "assembly-ibvs-eye-in-hand", True),
    ("look-and-move (PBVS-PI, seed 001), eye-in-hand, 7-DOF", "assembly-pbvs-pi", True),
)
BOUNDS_MM = {"closed loop, eye-to-hand": 0.5, "closed loop, eye-in-hand": 0.2, "look-then-move, exact": 1.0}
METRICS = ["success", "placement_error_mm", "placement_error_deg", "final_phase", "failure", "wall_time_s"]


def settings(levels=LEVELS, singles: bool = True) -> dict[str, dict]:
    """{name: calibration_error values}: the combined ramp, then each error alone at full size."""
    out = {f"all x {level:g}": {k: level * v for k, v in FULL.items()} for level in levels}
    if singles:
        for key, value in FULL.items():
            out[f"{key} only"] = {k: (value if k == key else 0.0) for k in FULL}
    return out


def controllers(names=None):
    """The controllers whose scenario is built in (``names``: a subset of their scenarios)."""
    known = set(builtin_scenarios())
    return [c for c in CONTROLLERS if c[1] in known and (names is None or c[1] in names)]


def seed000_calibration(out: Path, *, levels=LEVELS, singles: bool = True, scenarios=None, workers: int = 2,
                        seed: int = 0) -> dict:
    """Runs every setting's sweep into ``out/sweeps/<setting>`` and writes report.json, summary.md and the
    figure (see the module docstring)."""
    chosen = controllers(scenarios)
    if not chosen:
        raise ValueError(f"scenarios: none of {scenarios!r} is an assembly scenario of this experiment")
    out = Path(out)
    table = {}
    for name, errors in settings(levels, singles).items():
        spec = parse_spec({
            "description": f"seed000-calibration: {name}", "scenarios": [c[1] for c in chosen],
            "overrides": {f"calibration_error.{k}": v for k, v in errors.items()}, "trials": len(chosen),
            "seed": seed, "metrics": METRICS, "timeout_s": 1800})
        folder = out / "sweeps" / name.replace(" ", "_")
        outcome = run_sweep(spec, folder, workers=workers, resume=(folder / "journal.jsonl").exists())
        rows = {r["scenario"]: r for r in outcome.rows}
        table[name] = {"calibration_error": errors, "runs": {
            label: {k: rows[scenario].get(k) for k in ("status", *METRICS, "error")}
            for label, scenario, _ in chosen}}
    report = {"experiment": "seed000-calibration", "full_error": FULL, "levels": list(levels),
              "controllers": [{"label": c[0], "scenario": c[1], "closed_loop": c[2]} for c in chosen],
              "bounds_mm": BOUNDS_MM, "settings": table}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "summary.md").write_text(_summary(report) + "\n")
    _plot(report, out / "placement_error.png")
    return report


def _cell(run: dict) -> str:
    if run["status"] != "ok":
        return f"error ({run['error']})"
    mm, deg = run["placement_error_mm"], run["placement_error_deg"]
    if run["success"]:
        return f"{mm:.3f} mm, {deg:.3f} deg"
    if run["final_phase"] == "done":  # placed, but beyond the scenario's success bound
        return f"placed {mm:.2f} mm, {deg:.2f} deg off (beyond its bound)"
    return f"fails: {run['failure'] or run['final_phase']}" + (f" (shell {mm:.0f} mm off)" if mm is not None else "")


def _summary(report: dict) -> str:
    labels = [c["label"] for c in report["controllers"]]
    lines = ["# seed000-calibration: look-then-move against look-and-move as the calibration error grows", "",
             "What the controllers believe is off by the setting's hand-eye error (mm, deg; seeded directions, the "
             "same for every controller) and intrinsic error (%); the simulator keeps the truth. Final placement "
             "of the shell against its seat. Seed 000 gives no numbers: its claim is that the closed loop keeps "
             "pixel-level precision under approximate calibration while the open loop does not. The issue's "
             "bounds: closed loop 0.5 mm eye-to-hand, 0.2 mm eye-in-hand; look-then-move 1 mm with exact "
             "calibration.", "",
             "| setting | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for name, setting in report["settings"].items():
        lines.append(f"| {name} | " + " | ".join(_cell(setting["runs"][label]) for label in labels) + " |")
    return "\n".join(lines)


def _plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = report["levels"]
    fig, ax = plt.subplots(figsize=(8, 5))
    for k, c in enumerate(report["controllers"]):
        y = []
        for level in levels:
            run = report["settings"][f"all x {level:g}"]["runs"][c["label"]]
            ok = run["status"] == "ok" and run["final_phase"] == "done" and run["placement_error_mm"] is not None
            y.append(run["placement_error_mm"] if ok else np.nan)
        style = "-o" if c["closed_loop"] else "--s"
        ax.semilogy(levels, np.maximum(y, 1e-3), style, label=c["label"])
        failed = [lv for lv, v in zip(levels, y, strict=True) if np.isnan(v)]
        if failed:
            ax.plot(failed, [20.0 * 1.25**k] * len(failed), "x", color=ax.lines[-1].get_color(), ms=10)
    for label, bound in report["bounds_mm"].items():
        ax.axhline(bound, color="0.6", lw=0.8, ls=":")
        ax.text(levels[-1], bound, f" {label}: {bound} mm", fontsize=7, va="bottom", ha="right", color="0.4")
    ax.set_xlabel("calibration error, fraction of 10 mm + 3 deg hand-eye and 3 % intrinsics")
    ax.set_ylabel("placement error (mm); x at the top: task failed")
    ax.set_title("seed 000: open loop against closed loop under calibration error")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
