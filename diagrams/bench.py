"""Benchmarks that print figures (never timed assertions): ``eyehand bench render``."""

from __future__ import annotations

import dataclasses as dc
import os
import shutil
import subprocess
import sys
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from eyehand.diagrams.cell import make_cell_diagram
from eyehand.diagrams.scenario import load_scenario

BENCH_SCENARIO = "arm6-eye-to-hand"


def _scenario(renderer: str, width: int, height: int, fps: float = 20.0):
    scenario = load_scenario(BENCH_SCENARIO)
    scale = width / scenario.cameras.width
    cameras = dc.replace(
        scenario.cameras, renderer=renderer, width=width, height=height, fx=scenario.cameras.fx * scale,
        fy=scenario.cameras.fy * scale, cx=(width - 1) / 2, cy=(height - 1) / 2, fps=fps,
    )
    return dc.replace(scenario, cameras=cameras)


def time_render(renderer: str, width: int, height: int, frames: int) -> float:
    """Median wall time (ms) of one stereo capture (two renders, distortion, noise) of the cell."""
    diagram = make_cell_diagram(_scenario(renderer, width, height))
    simulator = Simulator(diagram)
    simulator.Initialize()  # first capture: warms up the render engine
    camera = diagram.GetSubsystemByName("stereo_camera")
    context = simulator.get_mutable_context()
    camera_context = camera.GetMyMutableContextFromRoot(context)
    samples = []
    for _ in range(frames):
        state = camera_context.get_mutable_state()
        start = time.perf_counter()
        camera._capture(camera_context, state)  # the camera's own sample event, timed alone
        samples.append(time.perf_counter() - start)
    return 1e3 * float(np.median(samples)) / 2  # per frame = per camera image


def real_time_factor(sim_seconds: float, fps: float) -> float:
    """Real-time factor of a contact-free arm motion (a joint step) with both cameras at ``fps``."""
    diagram = make_cell_diagram(_scenario("vtk" if not os.environ.get("DISPLAY") else "auto", 640, 480, fps))
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    setpoint = diagram.GetSubsystemByName("arm_setpoint")
    source = setpoint.get_mutable_source_value(setpoint.GetMyMutableContextFromRoot(context))
    target = source.get_value().copy()
    target[0] += 0.5  # swing the base joint by 0.5 rad, away from the parts
    source.set_value(target)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(sim_seconds)
    return sim_seconds / (time.perf_counter() - start)


def available_renderers() -> list[str]:
    """"vtk" always; "gl" when an X display exists (run under xvfb-run to get one)."""
    return ["vtk", "gl"] if os.environ.get("DISPLAY") else ["vtk"]


def bench_render(*, sim_seconds: float = 2.0, frames: int = 30) -> None:
    """Prints per-frame render time per renderer and size, and the simulation real-time factor."""
    if not os.environ.get("DISPLAY") and shutil.which("xvfb-run") and not os.environ.get("EYEHAND_NO_XVFB"):
        # Re-run under a virtual X display so RenderEngineGl can be measured beside VTK.
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-m", "eyehand.diagrams.cli",
               "bench", "render", "--frames", str(frames), "--sim-seconds", str(sim_seconds)]
        subprocess.run(cmd, check=True, env=dict(os.environ, EYEHAND_NO_XVFB="1"))
        return
    print(f"render cost per frame (median of {frames} stereo captures, ms per image):")
    base = {}
    for renderer in available_renderers():
        for width, height in ((640, 480), (320, 240)):
            ms = time_render(renderer, width, height, frames)
            base.setdefault((width, height), ms)
            ratio = base[(width, height)] / ms
            print(f"  {renderer:4s} {width}x{height}: {ms:7.2f} ms   (speed-up vs vtk: {ratio:4.1f}x)")
    rtf_cameras = real_time_factor(sim_seconds, 20.0)
    rtf_free = real_time_factor(sim_seconds, 1.0 / (2 * sim_seconds))
    print(f"real-time factor, arm joint step, {sim_seconds} s simulated, 1 ms plant:")
    print(f"  cameras at 20 Hz: {rtf_cameras:6.3f}")
    print(f"  cameras idle:     {rtf_free:6.3f}   (rendering costs {rtf_free / rtf_cameras:4.1f}x)")
