"""The eyehand command line.

    eyehand scenarios [--show NAME]            built-in scenarios, one line each (--show: one's YAML)
    eyehand describe SCENARIO --out DIR        diagram.json, diagram.dot and diagram.png of the Diagram
    eyehand snapshot SCENARIO --out DIR        left.png, right.png, cell.png and truth.json at t = 0
    eyehand run SCENARIO --out DIR             simulate the task: report.json, plots.png, replay.html
    eyehand bench render                       render cost per frame and real-time factor
    eyehand bench physics                      real-time factor of pick-place-truth per suction mode and step
    eyehand bench calibration                  accuracy and time of our calibration against OpenCV's
    eyehand bench vision --out DIR             detection rate, pose accuracy and time per stereo frame
    eyehand bench assembly                     wall time, real-time factor and its breakdown per scenario and renderer
    eyehand bench sweep                        sweep trials per minute: 1 and 2 local workers, a Dask cluster
    eyehand calibrate camera|stereo|hand-eye   calibrate from real images or pose files (see their --help)
    eyehand experiment [NAME --out DIR]        an experiment's report.json, summary.md and figures (alone: list)
    eyehand analyze stability SCENARIO --out DIR   predicted and simulated critical gains per camera delay
    eyehand sweep SPEC --out DIR               Monte Carlo study: results.parquet, summary.csv, plots (--list)

SCENARIO is a built-in name (eyehand scenarios) or a path to a scenario YAML file.

Exit codes: 0 done (for run: the task succeeded); 1 the command ran but its task did not succeed (run: the
reason is the report's "failure" and is printed; sweep: a trial raised); 2 bad input (an unknown scenario,
a malformed field or option, named in the message); 130 interrupted by Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from eyehand.diagrams.calibrate_cli import add_calibrate_parser
from eyehand.diagrams.scenario import TARGET_TASKS, ScenarioError, builtin_scenarios, load_scenario
from eyehand.diagrams.sweep.commands import add_bench_sweep_parser, add_sweep_parser


def _load(args):
    """The scenario the command names, with its --set overrides; one rendering with GL gets an X display
    (an Xvfb server, when there is none) for the rest of the command."""
    from eyehand.diagrams.station import needs_display, virtual_display

    scenario = load_scenario(args.scenario, args.set)
    args.resources.enter_context(virtual_display(needs_display(scenario)))
    return scenario


def _cmd_scenarios(args) -> int:
    scenarios = builtin_scenarios()
    if args.show is not None:
        if args.show not in scenarios:
            raise ScenarioError(f"--show: {args.show!r} is not a built-in scenario ({', '.join(scenarios)})")
        print(scenarios[args.show].read_text(), end="")
        return 0
    width = max(map(len, scenarios))
    for name, path in scenarios.items():
        print(f"{name:{width}s}  {load_scenario(path).description}")
    return 0


def _cmd_describe(args) -> int:
    from eyehand.diagrams.describe import describe_diagram, write_diagram_picture
    from eyehand.diagrams.tasks import make_task_diagram

    scenario = _load(args)
    out = _out_dir(args.out)
    diagram = make_task_diagram(scenario)
    (out / "diagram.json").write_text(json.dumps(describe_diagram(diagram), indent=2) + "\n")
    picture = write_diagram_picture(diagram, out)
    print(f"wrote {out / 'diagram.json'} and {picture}")
    return 0


def _cmd_snapshot(args) -> int:
    from eyehand.diagrams.snapshot import write_snapshot

    scenario = _load(args)
    out = _out_dir(args.out)
    for path in write_snapshot(scenario, out):
        print(f"wrote {path}")
    return 0


def _cmd_run(args) -> int:
    from eyehand.diagrams.run import run_scenario

    scenario = _load(args)
    out = _out_dir(args.out)
    meshcat = None
    if (args.meshcat or not args.no_replay) and scenario.task != "calibrate":
        meshcat = _meshcat()
        if args.meshcat:
            print(f"eyehand: watch the run live at {meshcat.web_url()} (this machine only)", file=sys.stderr)
    report = run_scenario(scenario, name=str(args.scenario), out=out, meshcat=meshcat, live=args.meshcat,
                          progress=True)
    verdict = "succeeded" if report["success"] else f"did not succeed: {report['failure']}"
    if scenario.task == "calibrate":
        print(f"{args.scenario}: calibration {verdict}; wrote {out / 'report.json'} and the calibration files")
    elif scenario.task in TARGET_TASKS:
        print(f"{args.scenario} {verdict}: target held at {report['final_pose_error_mm']:.3f} mm, "
              f"{report['final_pose_error_deg']:.3f} deg from its desired pose in the camera; wrote {out}")
    else:
        print(f"{args.scenario} {verdict}: placement error {report['placement_error_mm']:.3f} mm, "
              f"{report['placement_error_deg']:.3f} deg; slip {report['max_slip_mm']:.3f} mm; "
              f"real-time factor {report['real_time_factor']:.2f}")
        print(f"wrote {out / 'report.json'}, {out / 'plots.png'}"
              + (f", {out / 'replay.html'}" if meshcat is not None else ""))
    if args.meshcat and sys.stdin.isatty():
        input(f"eyehand: the scene stays at {meshcat.web_url()}; press Enter to exit ")
    return 0 if report["success"] else 1


def _meshcat():
    """A Meshcat server on localhost (this machine only), started without its "listening" line."""
    import logging

    from pydrake.geometry import Meshcat, MeshcatParams

    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        return Meshcat(MeshcatParams(host="localhost"))
    finally:
        logger.setLevel(level)


def _cmd_experiment(args) -> int:
    from eyehand.diagrams.experiments.papers import EXPERIMENTS, run_experiment

    if args.name is None:
        for name, text in EXPERIMENTS.items():
            print(f"{name:20s} {text}")
        return 0
    if args.name not in EXPERIMENTS:
        print(f"eyehand: error: experiment: {args.name!r} is not one of {', '.join(EXPERIMENTS)}", file=sys.stderr)
        return 2
    if args.out is None:
        print("eyehand: error: --out: an experiment needs an output directory", file=sys.stderr)
        return 2
    out = _out_dir(args.out)
    run_experiment(args.name, out)
    print(f"{args.name}: wrote {out / 'report.json'}, {out / 'summary.md'} and the figures")
    print((out / "summary.md").read_text())
    return 0


def _cmd_analyze(args) -> int:
    from eyehand.diagrams.analysis import stability_report

    scenario = _load(args)
    out = _out_dir(args.out)
    try:
        report = stability_report(scenario, simulate=() if args.no_simulation else (0, 1))
    except ValueError as e:
        print(f"eyehand: error: {e}", file=sys.stderr)
        return 2
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"{'delay (frames)':>14s} {'predicted':>10s} {'simulated':>10s} {'margin':>7s}")
    for row in report["rows"]:
        simulated = row["simulated_critical_gain"]
        print(f"{row['delay_frames']:14d} {row['predicted_critical_gain']:10.2f} "
              f"{'-' if simulated is None else f'{simulated:.2f}':>10s} {row['gain_margin']:7.1f}")
    print(f"gain: {report['gain_name']}; wrote {out / 'report.json'}")
    return 0


def _cmd_bench(args) -> int:
    from eyehand.diagrams.bench import render

    if args.bench == "render":
        render.bench_render(sim_seconds=args.sim_seconds, frames=args.frames,
                           renderers=args.renderers.split(",") if args.renderers else None)
    elif args.bench == "physics":
        render.bench_physics()
    elif args.bench == "assembly":
        from eyehand.diagrams.bench.assembly import DEFAULT_SCENARIOS, bench_assembly

        names = args.scenarios.split(",") if args.scenarios else DEFAULT_SCENARIOS
        bench_assembly(names, renderers=args.renderers.split(","), overrides=args.set, profile=not args.no_profile,
                       out=_out_dir(args.out) if args.out else None, rows_only=args.rows_only)
    elif args.bench == "vision":
        from eyehand.diagrams.bench.vision import bench_vision

        bench_vision(_out_dir(args.out), trials=args.trials)
    else:
        from eyehand.diagrams.bench.calibration import bench_calibration

        bench_calibration(repeats=5, seed=0)
    return 0


def _out_dir(path: str) -> Path:
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _add_set_option(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a scenario field, e.g. --set cameras.fps=10 (repeatable; VALUE is YAML)")


RUN_EPILOG = """exit codes: 0 the task succeeded; 1 it did not (report.json's "failure" says why, e.g. "t_max (20 s)
reached in phase approach" or "placement_error_mm 0.71 > 0.5"); 2 bad input (the field is named); 130 Ctrl-C.
The numbers of a run are the same with or without the replay and --meshcat."""


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eyehand", description=__doc__.split("\n\n")[0],
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    scenarios = sub.add_parser("scenarios", help="list the built-in scenarios, or print one's YAML")
    scenarios.add_argument("--show", metavar="NAME", help="print the YAML of the built-in scenario NAME")
    scenarios.set_defaults(func=_cmd_scenarios)
    for name, func, help_text in (
        ("describe", _cmd_describe, "write diagram.json and a picture of the scenario's Diagram"),
        ("snapshot", _cmd_snapshot, "write what the two cameras see at t = 0, with ground truth"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("scenario", help="built-in scenario name or YAML file")
        p.add_argument("--out", required=True, help="output directory")
        _add_set_option(p)
        p.set_defaults(func=func)
    run = sub.add_parser("run", help="simulate a scenario's task and write report.json, plots and a replay",
                         description="Simulate a scenario's task until it ends or t_max; write report.json, "
                                     "plots.png and replay.html (a Meshcat recording: open it in a browser).",
                         epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", help="built-in scenario name or YAML file")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--no-replay", action="store_true", help="skip the Meshcat recording (replay.html)")
    run.add_argument("--meshcat", action="store_true",
                     help="watch the run live in a browser at the printed localhost address (this machine only); "
                          "on a terminal the run then waits for Enter before it exits")
    _add_set_option(run)
    run.set_defaults(func=_cmd_run)
    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    render = bench_sub.add_parser("render", help="render cost per frame and simulation real-time factor")
    render.add_argument("--frames", type=int, default=30, help="frames timed per renderer and size")
    render.add_argument("--sim-seconds", type=float, default=2.0, help="simulated seconds of arm motion")
    render.add_argument("--renderers", help="comma-separated renderers to time alone (vtk, gl); default all")
    render.set_defaults(func=_cmd_bench)
    bench_sub.add_parser("physics", help="real-time factor of pick-place-truth, per suction mode and plant step"
                         ).set_defaults(func=_cmd_bench)
    bench_sub.add_parser("calibration", help="accuracy and time of ours against OpenCV for each calibration method"
                         ).set_defaults(func=_cmd_bench)
    vision = bench_sub.add_parser("vision", help="perception accuracy against ground truth and OpenCV, and speed")
    vision.add_argument("--out", required=True, help="output directory for bench.json")
    vision.add_argument("--trials", type=int, default=50, help="random rendered poses per configuration")
    vision.set_defaults(func=_cmd_bench)
    assembly = bench_sub.add_parser("assembly", help="wall time, real-time factor and its breakdown per assembly "
                                    "scenario")
    assembly.add_argument("--scenarios", help="comma-separated scenarios (default: the assembly scenarios)")
    assembly.add_argument("--renderers", default="vtk,gl",
                          help="comma-separated renderers (vtk, gl; gl runs under xvfb-run without a display)")
    assembly.add_argument("--no-profile", action="store_true", help="skip the profiled runs (the shares)")
    assembly.add_argument("--rows-only", action="store_true", help=argparse.SUPPRESS)  # the gl child process
    assembly.add_argument("--out", help="also write bench.json here")
    _add_set_option(assembly)
    assembly.set_defaults(func=_cmd_bench)
    add_bench_sweep_parser(bench_sub)
    analyze = sub.add_parser("analyze", help="analyses of a scenario's loops")
    analyze_sub = analyze.add_subparsers(dest="analysis", required=True)
    stability = analyze_sub.add_parser("stability", help="predicted and simulated critical gains per camera delay")
    stability.add_argument("scenario", help="built-in scenario name or YAML file (task pbvs_track or look_and_move)")
    stability.add_argument("--out", required=True, help="output directory for report.json")
    stability.add_argument("--no-simulation", action="store_true", help="the predictions only (fast)")
    _add_set_option(stability)
    stability.set_defaults(func=_cmd_analyze)
    experiment = sub.add_parser("experiment", help="run an experiment (report.json, summary.md, figures); "
                                "alone, list them")
    experiment.add_argument("name", nargs="?", help="experiment name (omit to list them)")
    experiment.add_argument("--out", help="output directory")
    experiment.set_defaults(func=_cmd_experiment)
    add_calibrate_parser(sub)
    add_sweep_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        with contextlib.ExitStack() as args.resources:
            return args.func(args)
    except ScenarioError as e:
        print(f"eyehand: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\neyehand: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
