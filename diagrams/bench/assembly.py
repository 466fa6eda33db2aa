"""``eyehand bench assembly``: wall time, real-time factor and where the time goes, per assembly scenario and
renderer.

Each scenario runs once plain and (unless ``--no-profile``) once under cProfile. The plain run gives the
wall and CPU time of the simulation loop (the report's ``wall_time_s`` and ``cpu_time_s``, without building
the Diagram), the real-time factor (simulated / wall seconds) and its CPU twin (simulated / CPU seconds of
this process, all its threads: what the other processes sharing the machine leave out), and the wall time per
kind, measured by timers around the systems' callbacks:

- render: the cameras' captures (StereoCamera: render, distort, noise);
- vision: the feature extractors and pose estimators (``eyehand.vision`` features, marks, stereo, planar pose);
- control: the controllers, the supervisor, the planners and the inner loop (rates, torque, tool pose);
- physics: the rest of the loop's time (the MultibodyPlant's step and contact, the suction model, SceneGraph,
  the simulator and framework).

A timer counts only the outermost timed callback, so time spent in one callback evaluating another's output is
not counted twice. The profiled run gives the same four kinds as shares of the profile's total (cumulative
times of the same callbacks); profiling inflates Python more than compiled code, so the shares are a guide.

RenderEngineGl needs an X display: without one, the "gl" rows are measured by this benchmark run again in a
child process under ``xvfb-run -a`` (as ``eyehand bench render`` does).
"""

from __future__ import annotations

import cProfile
import functools
import importlib
import json
import os
import pstats
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import load_scenario

DEFAULT_SCENARIOS = ("assembly-look-then-move", "assembly-look-then-move-eye-in-hand", "assembly-ibvs-eye-to-hand",
                     "assembly-ibvs-eye-in-hand", "assembly-pbvs-pi", "seed001-pbvs")
KINDS = ("render", "vision", "control", "physics")
# (kind, module, class, method): the systems' callbacks whose time is that kind's.
_CALLBACKS = (
    ("render", "eyehand.systems.perception.stereo_camera", "StereoCamera", "_capture"),
    ("vision", "eyehand.systems.perception.feature_extractor", "FeatureExtractor", "_update"),
    ("vision", "eyehand.systems.perception.stereo_pose_estimator", "StereoPoseEstimator", "_update"),
    ("vision", "eyehand.systems.perception.planar_pose_estimator", "PlanarPoseEstimator", "_update"),
    ("vision", "eyehand.systems.perception.sight_pose_estimator", "SightPoseEstimator", "_update"),
    ("control", "eyehand.systems.servo.ibvs_controller", "IbvsController", "_update"),
    ("control", "eyehand.systems.servo.ibvs_eye_in_hand_controller", "IbvsEyeInHandController", "_update"),
    ("control", "eyehand.systems.servo.visual_servo_controller", "VisualServoController", "_update"),
    ("control", "eyehand.systems.task.supervisor", "Supervisor", "_update"),
    ("control", "eyehand.systems.task.look_then_move_planner", "LookThenMovePlanner", "_update"),
    ("control", "eyehand.systems.task.kinematic_target_planner", "KinematicTargetPlanner", "_update"),
    ("control", "eyehand.systems.station.inner_loop", "InnerLoop", "_calc_rates"),
    ("control", "eyehand.systems.station.inner_loop", "InnerLoop", "_calc_torque"),
    ("control", "eyehand.systems.station.inner_loop", "InnerLoop", "_calc_X_WG"),
    ("control", "eyehand.systems.station.inner_loop", "InnerLoop", "DoCalcTimeDerivatives"),
)


def _source_suffix(module: str) -> str:
    """The file of an ``eyehand.<layer>.<name>`` module, relative to the repository: "systems/name.py"."""
    return "/".join(module.split(".")[1:]) + ".py"


def breakdown(stats: pstats.Stats) -> dict[str, float]:
    """Seconds per kind (render, vision, control, physics) from a profile of one run."""
    total = max(v[3] for v in stats.stats.values())  # the outermost call's cumulative time
    seconds = {"render": 0.0, "vision": 0.0, "control": 0.0}
    for (path, _, name), (_, _, _, cumulative, _) in stats.stats.items():
        for kind, module, _, function in _CALLBACKS:
            if path.replace("\\", "/").endswith(_source_suffix(module)) and name == function:
                seconds[kind] += cumulative
    seconds["physics"] = max(0.0, total - sum(seconds.values()))
    return seconds


class CallbackTimer:
    """Wall seconds spent in the systems' callbacks, per kind, while active (a context manager).

    It wraps the callbacks' methods on their classes, so it must be entered before the Diagram is built (the
    systems bind their callbacks when constructed), and it restores them on exit. Only the outermost timed
    call is counted, and the count starts again when run_scenario's simulator is made (after its
    initialisation events), so that it covers the simulation loop as the report's wall time does.
    """

    def __init__(self):
        self.seconds = {kind: 0.0 for kind in KINDS[:3]}
        self._depth = 0
        self._saved = []

    def _wrap(self, kind, method):
        @functools.wraps(method)
        def timed(*args):
            if self._depth:
                return method(*args)
            self._depth = 1
            start = time.perf_counter()
            try:
                return method(*args)
            finally:
                self.seconds[kind] += time.perf_counter() - start
                self._depth = 0

        return timed

    def _restart_after(self, make_simulator):
        @functools.wraps(make_simulator)
        def restarted(*args, **kwargs):
            simulator = make_simulator(*args, **kwargs)
            self.seconds = dict.fromkeys(self.seconds, 0.0)
            return simulator

        return restarted

    def __enter__(self):
        import eyehand.diagrams.run as run

        self._saved.append((run, "make_simulator", run.make_simulator))
        run.make_simulator = self._restart_after(run.make_simulator)
        for kind, module, class_name, name in _CALLBACKS:
            cls = getattr(importlib.import_module(module), class_name)
            self._saved.append((cls, name, cls.__dict__[name]))
            setattr(cls, name, self._wrap(kind, cls.__dict__[name]))
        return self

    def __exit__(self, *exc):
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)
        self._saved.clear()


def inner_loop_step_us(name: str, command: str, steps: int = 2000) -> float:
    """CPU microseconds per simulated step of the scenario's InnerLoop alone (best of 5 x ``steps``), evaluated as
    a simulation step does (tool pose, torque, derivatives) on a reference and arm state that change every
    step; the command ("pose" or "twist") is fixed."""
    import numpy as np
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform

    from eyehand.diagrams.station import make_arm_control_plant, solve_start_configuration
    from eyehand.systems.station.inner_loop import InnerLoop

    scenario = load_scenario(name)
    plant = make_arm_control_plant(scenario)
    q0 = solve_start_configuration(scenario, plant)
    loop = InnerLoop(plant, q_nominal=q0, command=command, gains=scenario.inner_loop)
    context = loop.CreateDefaultContext()
    if command == "pose":
        X_WGd = RigidTransform(scenario.X_WG_start.GetDeterministicValue().translation() + [0.05, 0.0, -0.05])
        loop.X_WG_command_input_port().FixValue(context, AbstractValue.Make(X_WGd))
    else:
        loop.V_WG_command_input_port().FixValue(context, [0.1, 0.0, 0.0, 0.05, 0.0, 0.0])
    rng = np.random.default_rng(0)
    n = len(q0)
    references = [q0 + 1e-3 * rng.standard_normal(n) for _ in range(64)]
    states = [np.concatenate([q0 + 1e-3 * rng.standard_normal(n), rng.standard_normal(n)]) for _ in range(64)]
    derivatives = loop.AllocateTimeDerivatives()
    best = np.inf
    for _ in range(5):
        start = time.process_time()
        for k in range(steps):
            context.SetContinuousState(references[k % 64])
            loop.arm_state_input_port().FixValue(context, states[k % 64])
            loop.X_WG_output_port().Eval(context)
            loop.arm_torque_output_port().Eval(context)
            loop.CalcTimeDerivatives(context, derivatives)
        best = min(best, (time.process_time() - start) / steps)
    return 1e6 * best


def measure(name: str, overrides=(), *, renderer: str = "vtk", profile: bool = True) -> dict:
    """One scenario with one renderer: the plain run's figures and, with ``profile``, the profiled shares."""
    scenario = load_scenario(name, [*overrides, f"cameras.renderer={renderer}"])
    start = time.perf_counter()
    with CallbackTimer() as timer:
        report = run_scenario(scenario, name=name)
    setup = time.perf_counter() - start - report["wall_time_s"]
    seconds = dict(timer.seconds, physics=max(0.0, report["wall_time_s"] - sum(timer.seconds.values())))
    row = {"scenario": name, "renderer": renderer, "overrides": list(overrides), "sim_time_s": report["sim_time_s"],
           "setup_s": setup, "wall_time_s": report["wall_time_s"], "cpu_time_s": report["cpu_time_s"],
           "real_time_factor": report["real_time_factor"],
           "cpu_real_time_factor": report["sim_time_s"] / report["cpu_time_s"],
           "wall_s_per_sim_s": {k: v / report["sim_time_s"] for k, v in seconds.items()},
           "success": report["success"], "placement_error_mm": report["placement_error_mm"],
           "placement_error_deg": report["placement_error_deg"]}
    if "final_pose_error_mm" in report:  # seed 001's tasks hold a target in view instead of placing the shell
        row["placement_error_mm"], row["placement_error_deg"] = (report["final_pose_error_mm"],
                                                                 report["final_pose_error_deg"])
    if profile:
        profiler = cProfile.Profile()
        profiler.enable()
        run_scenario(scenario, name=name)
        profiler.disable()
        profiled = breakdown(pstats.Stats(profiler))
        row["profiled_share"] = {k: v / sum(profiled.values()) for k, v in profiled.items()}
    return row


HEADER = (f"{'scenario':36s} {'rend':4s} {'sim s':>6s} {'wall s':>7s} {'RTF':>5s} {'cpuRTF':>6s} | wall s per sim s: "
          f"{'render':>6s} {'vision':>6s} {'control':>7s} {'physics':>7s} | profiled: render vision control physics"
          " | ok  error")


def format_row(row: dict) -> str:
    per = row["wall_s_per_sim_s"]
    share = row.get("profiled_share")
    profiled = " ".join(f"{100 * share[k]:5.1f}%" for k in KINDS) if share else f"{'(not profiled)':31s}"
    return (f"{row['scenario']:36s} {row['renderer']:4s} {row['sim_time_s']:6.2f} {row['wall_time_s']:7.1f} "
            f"{row['real_time_factor']:5.2f} {row['cpu_real_time_factor']:6.2f} |                  "
            f"{per['render']:6.2f} {per['vision']:6.2f} {per['control']:7.2f} {per['physics']:7.2f} | {profiled}"
            f" | {'yes' if row['success'] else 'no ':3s} {row['placement_error_mm']:.3f} mm "
            f"{row['placement_error_deg']:.3f} deg")


def _gl_rows_in_child(scenarios, overrides, profile: bool) -> list[dict]:
    """The "gl" rows, measured by this benchmark in a child process under a virtual X display."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", sys.executable, "-m", "eyehand.diagrams.cli",
               "bench", "assembly", "--scenarios", ",".join(scenarios), "--renderers", "gl", "--rows-only",
               "--out", tmp, *(a for o in overrides for a in ("--set", o))]
        if not profile:
            cmd.append("--no-profile")
        subprocess.run(cmd, check=True)
        return json.loads((Path(tmp) / "bench.json").read_text())["rows"]


def bench_assembly(scenarios=DEFAULT_SCENARIOS, *, renderers=("vtk", "gl"), overrides=(), profile: bool = True,
                   out: Path | None = None, rows_only: bool = False) -> list[dict]:
    """Runs each scenario with each renderer; prints one row each and returns (and writes to out/bench.json)
    them. ``overrides`` are ``--set`` strings applied to every scenario (e.g. "plant_time_step=0.002")."""
    if not rows_only:
        print(f"closed-loop benchmark{' with ' + ', '.join(overrides) if overrides else ''} (load average "
              f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores)")
        costs = [f"{command} {inner_loop_step_us(scenarios[0], command):.0f} us" for command in ("pose", "twist")]
        print(f"inner loop alone ({scenarios[0]}), CPU per step: {', '.join(costs)}")
        print(HEADER, flush=True)
    rows = []
    for renderer in renderers:
        if renderer == "gl" and not os.environ.get("DISPLAY"):
            if shutil.which("xvfb-run") is None:
                print("gl: not measured (no X display and no xvfb-run)")
                continue
            rows += _gl_rows_in_child(scenarios, overrides, profile)
            continue
        for name in scenarios:
            rows.append(measure(name, overrides, renderer=renderer, profile=profile))
            print(format_row(rows[-1]), flush=True)
    if not rows_only:
        print("RTF: simulated / wall s of the simulation loop (cpuRTF: / CPU s of this process, all threads); per "
              "simulated s: wall s in the systems' callbacks by kind, physics the rest; profiled: shares of a "
              "cProfile run (inflates Python code)")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return rows
