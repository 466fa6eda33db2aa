"""Seed 000's workspace comparison: eye-to-hand against eye-in-hand precision and usable workspace.

Seed 000 (section "Eye-to-Hand or Eye-in-Hand Vision"): "due to the fact that the binocular field of view
appears to be different for eye-to-hand and eye-in-hand configurations ... the actual workspace for assembly
tasks will be a subset of the manipulator workspace". This measures that subset on rendered images.

For each mounting the shell is placed at every point of a grid on the table (the phone is taken out of view):

- eye-to-hand (``arm6-eye-to-hand``'s fixed rig): the cell renders both cameras; the point is *seen* when the
  shell's four corners are found in both images, and its stereo pose (seed 000 steps 1-6, then refined) is
  scored against the plant's exact pose; it is *reachable* when the arm's IK finds the grasp above it;
- eye-in-hand (``assembly-look-then-move-eye-in-hand``'s rig on the flange): the arm takes the look pose over
  the point (the scenario's look: the tool ``look_height`` above the table, 60 mm beside the shell as it is
  over the shell and phone there); the point is reachable when that look pose is, and seen when both images
  then find the shell.

The *usable* workspace is the area (m^2) of the grid points both reachable and seen with a stereo pose within
1 mm and 1 deg (look-then-move's acceptance bound; the shell square to the pixel grid, as here, is the
hardest case for the edge fits, about 0.6 mm and 0.8 deg eye-to-hand). The eye-in-hand pair also descends
over the nominal point, ``look_height`` from 0.60 m down to 0.06 m: the stereo error against the height, and
the height below which the pair loses binocular overlap (the shell no longer whole in both images).
"""

from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform

from eyehand.diagrams.perception import true_stereo_calibration
from eyehand.diagrams.scenario import Scenario, load_scenario, pose
from eyehand.diagrams.station import cell_models, make_arm_control_plant, make_station, solve_start_configuration
from eyehand.systems.task.supervisor import X_SG_GRASP
from eyehand.vision import parts
from eyehand.vision.features.detect import find_features
from eyehand.vision.pose.stereo import StereoError, stereo_part_pose

POS_BOUND_MM, ROT_BOUND_DEG = 1.0, 1.0  # usable: the stereo pose this close (look-then-move's acceptance bound)
APPROACH_M = 0.05  # the grasp is reachable when the tool can be this far above the shell's top face
LOOK_OFFSET_M = (0.0, -0.06)  # the eye-in-hand look: the tool beside the shell, as over the shell and phone
FAR_AWAY = [0.45, -2.0, 0.007]  # where the phone goes: out of every view


@dc.dataclass
class Cell:
    """A cell built for moving the shell and the arm, rendering, and scoring the stereo pose."""

    scenario: Scenario
    diagram: object
    context: object
    rig: object

    @classmethod
    def of(cls, scenario: Scenario) -> Cell:
        s = dc.replace(scenario, X_WP=Transform(RigidTransform(FAR_AWAY)), phone_fixed=False).validate()
        diagram = make_station(s)
        return cls(s, diagram, diagram.CreateDefaultContext(), true_stereo_calibration(diagram, s))

    def _plant(self):
        plant = self.diagram.GetSubsystemByName("plant")
        return plant, plant.GetMyMutableContextFromRoot(self.context)

    def place_shell(self, X_WS: RigidTransform) -> None:
        plant, c = self._plant()
        plant.SetFreeBodyPose(c, plant.GetBodyByName("back_shell", cell_models(self.diagram).shell), X_WS)

    def set_arm(self, q: np.ndarray) -> None:
        plant, c = self._plant()
        plant.SetPositions(c, cell_models(self.diagram).arm, q)

    def measure(self) -> dict:
        """Renders both cameras and scores the shell's stereo pose: {seen_left, seen_right, seen, pos_mm,
        rot_deg} (errors None when not seen in both)."""
        camera = self.diagram.GetSubsystemByName("stereo_camera")
        cc = camera.GetMyMutableContextFromRoot(self.context)
        camera._capture(cc, cc.get_mutable_state())  # the capture StereoCamera runs: render, distort, noise
        images = [port.Eval(cc).data for port in (camera.left_image_output_port(), camera.right_image_output_port())]
        r = self.rig
        f_L = find_features(images[0], r.K_left, r.dist_left, ("shell",))["shell"]
        f_R = find_features(images[1], r.K_right, r.dist_right, ("shell",))["shell"]
        row = {"seen_left": bool(f_L.all_visible), "seen_right": bool(f_R.all_visible), "seen": False,
               "pos_mm": None, "rot_deg": None}
        if not (f_L.all_visible and f_R.all_visible):
            return row
        try:
            X_LS_hat = stereo_part_pose(f_L.uv_px, f_R.uv_px, r, parts.shell_corners()).X_LS
        except StereoError:
            return row
        plant, c = self._plant()
        X_WS = plant.EvalBodyPoseInWorld(c, plant.GetBodyByName("back_shell", cell_models(self.diagram).shell))
        X_LS = (camera.X_WL_output_port().Eval(cc).inverse() @ X_WS).GetAsMatrix4()
        cos = np.clip((np.trace(X_LS_hat[:3, :3].T @ X_LS[:3, :3]) - 1) / 2, -1.0, 1.0)
        row.update(seen=True, pos_mm=1e3 * float(np.linalg.norm(X_LS_hat[:3, 3] - X_LS[:3, 3])),
                   rot_deg=float(np.degrees(np.arccos(cos))))
        return row


def _reach(scenario: Scenario, control_plant, X_WG: RigidTransform) -> np.ndarray | None:
    """The arm's joint angles putting the tool at X_WG, or None when out of reach."""
    try:
        return solve_start_configuration(dc.replace(scenario, X_WG_start=Transform(X_WG)), control_plant)
    except ValueError:
        return None


def _shell_at(x: float, y: float) -> RigidTransform:
    return RigidTransform([x, y, parts.SHELL_SIZE[2]])


def _look_pose(X_WG_look: RigidTransform, x: float, y: float, height: float) -> RigidTransform:
    return RigidTransform(X_WG_look.rotation(), [x + LOOK_OFFSET_M[0], y + LOOK_OFFSET_M[1], height])


def survey(xs, ys, *, look_height: float = 0.30, heights=None) -> dict:
    """The workspace survey over the grid ``xs`` x ``ys`` (m): per mounting, each point's reach, detection and
    stereo error, the usable area, and (eye-in-hand) the descent over the nominal point at ``heights``."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    cell_area = float(np.mean(np.diff(xs)) * np.mean(np.diff(ys))) if len(xs) > 1 and len(ys) > 1 else 0.0
    heights = np.linspace(0.60, 0.06, 28) if heights is None else np.asarray(heights, float)
    out = {"grid_x_m": xs.tolist(), "grid_y_m": ys.tolist(), "cell_area_m2": cell_area, "look_height_m": look_height,
           "bounds": {"pos_mm": POS_BOUND_MM, "rot_deg": ROT_BOUND_DEG}}
    for mounting, name in (("eye_to_hand", "arm6-eye-to-hand"), ("eye_in_hand", "assembly-look-then-move-eye-in-hand")):
        scenario = load_scenario(name)
        cell = Cell.of(scenario)
        control_plant = make_arm_control_plant(scenario)
        X_look = pose(scenario.X_WG_start)
        q_rest = _reach(scenario, control_plant, X_look)
        points = []
        for x in xs:
            for y in ys:
                X_WS = _shell_at(x, y)
                cell.place_shell(X_WS)
                grasp = _reach(scenario, control_plant, X_WS @ RigidTransform([0, 0, APPROACH_M]) @ X_SG_GRASP)
                if mounting == "eye_to_hand":
                    reachable = grasp is not None
                    cell.set_arm(q_rest)  # the arm out of the way, at the scenario's start
                else:
                    look = _reach(scenario, control_plant, _look_pose(X_look, x, y, look_height))
                    reachable = grasp is not None and look is not None
                    if look is None:
                        points.append({"x": float(x), "y": float(y), "reachable": False, "seen": False,
                                       "seen_left": False, "seen_right": False, "pos_mm": None, "rot_deg": None,
                                       "usable": False})
                        continue
                    cell.set_arm(look)
                row = {"x": float(x), "y": float(y), "reachable": reachable, **cell.measure()}
                row["usable"] = bool(reachable and row["seen"] and row["pos_mm"] <= POS_BOUND_MM
                                     and row["rot_deg"] <= ROT_BOUND_DEG)
                points.append(row)
        usable = [p for p in points if p["usable"]]
        seen = [p for p in points if p["seen"]]
        summary = {
            "points": points,
            "reachable_area_m2": cell_area * sum(p["reachable"] for p in points),
            "seen_area_m2": cell_area * len(seen),
            "usable_area_m2": cell_area * len(usable),
            "pos_err_mm_mean": _mean([p["pos_mm"] for p in usable]),
            "pos_err_mm_max": _max([p["pos_mm"] for p in usable]),
            "rot_err_deg_mean": _mean([p["rot_deg"] for p in usable]),
            "rot_err_deg_max": _max([p["rot_deg"] for p in usable]),
        }
        if mounting == "eye_in_hand":
            summary["descent"] = _descent(cell, scenario, control_plant, X_look, heights)
            summary["binocular_overlap_lost_below_m"] = _overlap_lost(summary["descent"])
        out[mounting] = summary
    return out


def _descent(cell: Cell, scenario: Scenario, control_plant, X_look: RigidTransform, heights) -> list[dict]:
    """The eye-in-hand pair over the nominal shell point, tool at each height: detection and stereo error."""
    X_WS = pose(scenario.X_WS)
    x, y = X_WS.translation()[:2]
    cell.place_shell(_shell_at(x, y))
    rows = []
    for h in heights:
        q = _reach(scenario, control_plant, _look_pose(X_look, x, y, float(h)))
        if q is None:
            rows.append({"height_m": float(h), "reachable": False})
            continue
        cell.set_arm(q)
        rows.append({"height_m": float(h), "reachable": True, **cell.measure()})
    return rows


def _overlap_lost(descent: list[dict]) -> float | None:
    """The highest tool height (m) at which, coming down, the shell is no longer whole in both images while it
    was at every height above; None if it never is lost."""
    seen_before = False
    for row in descent:  # from high to low
        if not row.get("reachable"):
            continue
        if row["seen_left"] and row["seen_right"]:
            seen_before = True
        elif seen_before:
            return row["height_m"]
    return None


def _mean(values):
    return float(np.mean(values)) if values else None


def _max(values):
    return float(np.max(values)) if values else None


def seed000_workspace(out: Path, *, step: float = 0.025, heights=None) -> dict:
    """Runs the survey on a grid at ``step`` (m) and writes report.json, summary.md and the figures."""
    xs = np.arange(0.20, 0.70 + 1e-9, step)
    ys = np.arange(-0.30, 0.30 + 1e-9, step)
    report = {"experiment": "seed000-workspace", **survey(xs, ys, heights=heights)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    e2h, eih = report["eye_to_hand"], report["eye_in_hand"]

    def cell(v, fmt):
        return "-" if v is None else format(v, fmt)

    lost = eih["binocular_overlap_lost_below_m"]
    lines = [
        "# seed000-workspace: eye-to-hand against eye-in-hand", "",
        f"Shell on a {len(xs)} x {len(ys)} grid ({1e3 * step:.0f} mm) over x {xs[0]:.2f}-{xs[-1]:.2f} m, "
        f"y {ys[0]:.2f}-{ys[-1]:.2f} m; usable = reachable and seen in both images with the stereo pose within "
        f"{POS_BOUND_MM} mm and {ROT_BOUND_DEG} deg. Seed 000 gives no figures, only that the assembly workspace "
        "is a subset of the manipulator's, different for the two mountings.", "",
        "| mounting | reachable (m^2) | seen (m^2) | usable (m^2) | pos err mean / max (mm) "
        "| rot err mean / max (deg) |", "|---|---|---|---|---|---|"]
    for name, s in (("eye-to-hand", e2h), ("eye-in-hand", eih)):
        lines.append(f"| {name} | {s['reachable_area_m2']:.4f} | {s['seen_area_m2']:.4f} | {s['usable_area_m2']:.4f} | "
                     f"{cell(s['pos_err_mm_mean'], '.3f')} / {cell(s['pos_err_mm_max'], '.3f')} | "
                     f"{cell(s['rot_err_deg_mean'], '.3f')} / {cell(s['rot_err_deg_max'], '.3f')} |")
    lines += ["", "Eye-in-hand pair over the shell, coming down: binocular overlap lost below "
              f"{'(never, down to the lowest height)' if lost is None else f'{lost:.3f} m of tool height'}.", ""]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plots(report, xs, ys, out)
    return report


def _plots(report: dict, xs, ys, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    for ax, key in zip(axes, ("eye_to_hand", "eye_in_hand"), strict=True):
        points = report[key]["points"]
        grid = np.full((len(ys), len(xs)), np.nan)
        reach = np.zeros((len(ys), len(xs)))
        for k, p in enumerate(points):
            i, j = k % len(ys), k // len(ys)
            reach[i, j] = p["reachable"]
            if p["seen"]:
                grid[i, j] = p["pos_mm"]
        mesh = ax.pcolormesh(xs, ys, grid, shading="nearest", cmap="viridis", vmin=0.0, vmax=2 * POS_BOUND_MM)
        if 0 < reach.sum() < reach.size:
            ax.contour(xs, ys, reach, levels=[0.5], colors="r", linewidths=1.5)
        ax.set_xlabel("shell x in W (m)")
        ax.set_title(f"{key.replace('_', '-')} (red: the arm's reach)")
        ax.set_aspect("equal")
    axes[0].set_ylabel("shell y in W (m)")
    fig.colorbar(mesh, ax=axes, label="stereo position error (mm); blank: not seen whole in both images")
    fig.savefig(out / "workspace.png", dpi=80)
    plt.close(fig)

    descent = [r for r in report["eye_in_hand"]["descent"] if r.get("reachable")]
    fig, ax = plt.subplots(figsize=(7, 4))
    h = [r["height_m"] for r in descent]
    ax.plot(h, [r["pos_mm"] if r["seen"] else np.nan for r in descent], "o-", label="position error (mm)")
    ax.plot(h, [r["rot_deg"] if r["seen"] else np.nan for r in descent], "s-", label="rotation error (deg)")
    lost = report["eye_in_hand"]["binocular_overlap_lost_below_m"]
    if lost is not None:
        ax.axvline(lost, color="r", ls="--", label=f"binocular overlap lost ({lost:.2f} m)")
    ax.set_xlabel("tool height above the table (m)")
    ax.set_ylabel("stereo pose error (mm, deg)")
    ax.set_title("eye-in-hand pair over the shell")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "eye_in_hand_descent.png", dpi=80)
    plt.close(fig)
