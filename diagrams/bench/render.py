"""Benchmarks that print figures (never timed assertions): ``eyehand bench render``."""

from __future__ import annotations

import dataclasses as dc
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.station import make_simulator, station_of
from eyehand.diagrams.tasks import make_hold_diagram, make_task_diagram

BENCH_SCENARIO = "arm6-eye-to-hand"


def _scenario(renderer: str, width: int, height: int, fps: float = 20.0):
    scenario = load_scenario(BENCH_SCENARIO)
    scale = width / scenario.cameras.width
    cameras = dc.replace(
        scenario.cameras, renderer=renderer, width=width, height=height, fx=scenario.cameras.fx * scale,
        fy=scenario.cameras.fy * scale, cx=(width - 1) / 2, cy=(height - 1) / 2, fps=fps,
    )
    return dc.replace(scenario, cameras=cameras)


def time_render(renderer: str, width: int, height: int, frames: int) -> tuple[float, float]:
    """Median wall times (ms per image) of a bare render and of a whole capture (render, distortion, noise)."""
    diagram = make_hold_diagram(_scenario(renderer, width, height))
    simulator = make_simulator(diagram)
    # make_simulator initialises: the first capture has warmed up the render engine
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    context = simulator.get_mutable_context()
    camera_context = camera.GetMyMutableContextFromRoot(context)
    query_object = camera.query_object_input_port().Eval(camera_context)
    world = query_object.inspector().world_frame_id()
    X_WL = camera.X_WL_output_port().Eval(camera_context)
    bare, whole = [], []
    for _ in range(frames):
        start = time.perf_counter()
        query_object.RenderColorImage(camera._render_camera, world, X_WL)
        bare.append(time.perf_counter() - start)
        start = time.perf_counter()
        camera._capture(camera_context, camera_context.get_mutable_state())  # the sample event, both cameras
        whole.append((time.perf_counter() - start) / 2)
    return 1e3 * float(np.median(bare)), 1e3 * float(np.median(whole))


def real_time_factor(sim_seconds: float, fps: float) -> float:
    """Real-time factor of the first ``sim_seconds`` of pick-place-truth with both cameras at ``fps``: the
    approach, a contact-free arm motion from the start pose to above the shell."""
    scenario = _scenario("vtk", 640, 480, fps)
    scenario = dc.replace(scenario, task="pick_place_truth")
    simulator = make_simulator(make_task_diagram(scenario))
    start = time.perf_counter()
    simulator.AdvanceTo(sim_seconds)
    return sim_seconds / (time.perf_counter() - start)


def print_render_rows(renderers: list[str], frames: int) -> None:
    for renderer in renderers:
        for width, height in ((640, 480), (320, 240)):
            bare, whole = time_render(renderer, width, height, frames)
            print(f"  {renderer:4s} {width}x{height}: render {bare:7.2f} ms, whole capture {whole:7.2f} ms per image")


def bench_render(*, sim_seconds: float = 2.0, frames: int = 30, renderers: list[str] | None = None) -> None:
    """Prints per-frame render time per renderer and size, and the simulation real-time factor.

    VTK is measured as the cell uses it (EGL, no display). RenderEngineGl needs an X display: when there is
    none and xvfb-run exists, the GL rows are measured in a child process under a virtual display.
    """
    if renderers is not None:  # the child process: only the rows asked for
        print_render_rows(renderers, frames)
        return
    print(f"render cost per image (median of {frames} stereo captures of {BENCH_SCENARIO}):")
    print_render_rows(["vtk"], frames)
    if os.environ.get("DISPLAY"):
        print_render_rows(["gl"], frames)
    elif shutil.which("xvfb-run"):
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-m", "eyehand.diagrams.cli",
               "bench", "render", "--frames", str(frames), "--renderers", "gl"]
        subprocess.run(cmd, check=True)
    else:
        print("  gl: not measured (no X display and no xvfb-run)")
    rtf_cameras = real_time_factor(sim_seconds, 20.0)
    rtf_free = real_time_factor(sim_seconds, 1.0 / (2 * sim_seconds))
    print(f"real-time factor, approach motion of pick-place, {sim_seconds} s simulated, 1 ms plant, VTK:")
    print(f"  cameras at 20 Hz: {rtf_cameras:6.3f}")
    print(f"  cameras idle:     {rtf_free:6.3f}   (rendering costs {rtf_free / rtf_cameras:4.1f}x)")


def physics_real_time_factor(suction_mode: str, plant_time_step: float, cameras: bool = False) -> dict:
    """Runs pick-place-truth to the end once; returns its report (real_time_factor, success, errors)."""
    from eyehand.diagrams.run import run_scenario

    scenario = load_scenario("pick-place-truth")
    scenario = dc.replace(scenario, suction_mode=suction_mode, plant_time_step=plant_time_step,
                          cameras=dc.replace(scenario.cameras, enabled=cameras))
    return run_scenario(scenario, name="pick-place-truth")


def bench_physics() -> None:
    """Prints the real-time factor of pick-place-truth for each suction mode and plant step, cameras off,
    with the force mode at 1 ms as the baseline of the ratios. The scenario's default is weld at 2 ms."""
    print("pick-place-truth, cameras off (real-time factor = simulated s / wall s; > 1 is faster than real time)")
    print(f"  {'suction':7s} {'step':>7s} {'RTF':>7s} {'vs force 1 ms':>14s} {'error mm':>9s} {'slip mm':>8s}  ok")
    base = None
    for mode, step in (("force", 0.001), ("weld", 0.001), ("force", 0.002), ("weld", 0.002)):
        r = physics_real_time_factor(mode, step)
        base = base or r["real_time_factor"]
        print(f"  {mode:7s} {step * 1e3:5.1f}ms {r['real_time_factor']:7.2f} {r['real_time_factor'] / base:13.2f}x "
              f"{r['placement_error_mm']:9.3f} {r['max_slip_mm']:8.3f}  {r['success']}")
    r = physics_real_time_factor("weld", 0.002, cameras=True)
    print(f"  default (weld, 2 ms) with both cameras at 20 Hz: RTF {r['real_time_factor']:.2f}")
