"""``eyehand sweep`` and ``eyehand bench sweep``: Monte Carlo studies on this machine or a Dask cluster.

    eyehand sweep --list                          the built-in specs, one line each
    eyehand sweep SPEC --out DIR [--workers N]    run a study on N local worker processes (default: one per core)
    eyehand sweep SPEC --out DIR --scheduler ADDRESS
                                                  run it on a Dask distributed cluster ("local": a LocalCluster)
    eyehand sweep [SPEC] --out DIR --resume       run only the trials missing from DIR (SPEC: the one DIR used)
    eyehand bench sweep [--trials N]              trials per minute: 1 and 2 local workers, a 2-worker LocalCluster

SPEC is a built-in spec name or a YAML file (its keys: eyehand.diagrams.sweep.engine.parse_spec). Every trial's
scenario is checked before any runs. Exit codes: 0 every trial ran (a task that failed is a result: success
false); 1 some trials raised (status error; a summary on stderr); 2 bad input, printed as
"eyehand: error: <key>: <message>"; 130 Ctrl-C, which stops the sweep after recording what finished
(DIR/results.parquet holds it).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import yaml as pyyaml

from eyehand.diagrams.scenario import builtin_scenarios
from eyehand.diagrams.sweep.engine import (
    RESULTS,
    SweepError,
    builtin_specs,
    load_spec,
    parse_spec,
    read_results,
    run_sweep,
    stored_spec,
    with_trials,
)
from eyehand.diagrams.sweep.report import format_summary, summarize

# The benchmark's study: ground-truth pick and place (a few seconds a trial, no rendering), shell spread.
BENCH_SPEC = """
description: "bench: ground-truth pick and place of a spread shell, cameras off"
scenarios: [pick-place-truth]
overrides: {cameras.enabled: false}
parameters:
  X_WS.translation[0]: {normal: [0, 0.005], offset: true}
  X_WS.translation[1]: {normal: [0, 0.005], offset: true}
trials: 12
metrics: [success, placement_error_mm]
"""


def add_sweep_parser(subparsers) -> None:
    """Adds ``eyehand sweep`` to the command line's subparsers."""
    p = subparsers.add_parser("sweep", help="run a Monte Carlo study of scenarios (parameters, trials, metrics)",
                              description="Run a Monte Carlo study: a spec's scenarios, parameters, trials and "
                                          "metrics, on local worker processes or a Dask cluster.",
                              epilog="\n\n".join(__doc__.split("\n\n")[1:3]),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", nargs="?", help="built-in spec name (see --list) or YAML file")
    p.add_argument("--list", action="store_true", help="list the built-in specs")
    p.add_argument("--out", help="output directory: journal.jsonl, results.parquet, summary.csv, plot_*.png")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core); with --scheduler local, Dask workers; "
                        "ignored with a scheduler address")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask distributed scheduler (tcp://host:8786), or 'local' for a LocalCluster")
    p.add_argument("--trials", type=int, help="override the spec's number of trials")
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out: run only missing trials")
    p.set_defaults(func=_cmd_sweep)


def add_bench_sweep_parser(bench_subparsers) -> None:
    """Adds ``eyehand bench sweep`` to the bench subcommands."""
    p = bench_subparsers.add_parser("sweep", help="sweep throughput: 1 and 2 local workers, a Dask LocalCluster")
    p.add_argument("--trials", type=int, default=12, help="trials per engine (ground-truth pick and place)")
    p.set_defaults(func=_cmd_bench_sweep)


def _cmd_sweep(args) -> int:
    spec, out = None, Path(args.out or ".")
    try:
        if args.list:
            print(list_specs())
            return 0
        spec = _spec_of(args)
        workers = args.workers if args.workers is not None else len(os.sched_getaffinity(0))
        outcome = run_sweep(spec, out, workers=workers, scheduler=args.scheduler, resume=args.resume, progress=True)
    except SweepError as e:
        print(f"eyehand: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if spec is None or not (out / RESULTS).exists():
            print("\neyehand: sweep interrupted before any trial ran", file=sys.stderr)
            return 130
        print(f"\neyehand: sweep interrupted with {len(read_results(out))} of {spec.trials} trials done (in "
              f"{out / RESULTS}); run the same command with --resume to finish it", file=sys.stderr)
        return 130
    print(format_summary(summarize(outcome.rows, spec)))
    failed = outcome.failed
    print(f"{len(outcome.rows)} trials ({outcome.ran} run now, {len(failed)} raised); wrote "
          + ", ".join(str(f) for f in outcome.files))
    if failed:
        kinds = Counter(row["error"].split(":")[0] for row in failed)
        print(f"eyehand: error: {len(failed)} of {len(outcome.rows)} trials raised (status error, not a task that "
              f"failed): {', '.join(f'{n} {kind}' for kind, n in kinds.most_common())}; first, trial "
              f"{failed[0]['trial']}: {failed[0]['error']}", file=sys.stderr)
        return 1
    return 0


def _spec_of(args):
    if args.out is None:
        raise SweepError("--out: the output directory is required")
    if args.spec is not None:
        return load_spec(args.spec, trials=args.trials)
    if not args.resume:
        raise SweepError("SPEC: name a built-in spec (see --list) or a YAML file")
    return with_trials(stored_spec(Path(args.out)), args.trials)


def list_specs() -> str:
    """One line per built-in spec: name, description, trials and scenarios (* not a built-in scenario here)."""
    known, lines, missing = builtin_scenarios(), [], False
    for name, path in builtin_specs().items():
        spec = parse_spec(pyyaml.safe_load(path.read_text()), base_dir=path.parent)
        scenarios = ", ".join(s if s in known else f"{s}*" for s in spec.scenarios)
        missing |= any(s not in known for s in spec.scenarios)
        lines.append(f"{name:24s} {spec.description} ({spec.trials} trials of {scenarios})")
    if missing:
        lines.append("* not a built-in scenario of this installation (yet): the spec cannot run until it is")
    return "\n".join(lines)


def _cmd_bench_sweep(args) -> int:
    bench_sweep(trials=args.trials)
    return 0


def bench_sweep(trials: int = 12) -> dict[str, float]:
    """Prints trials per minute of the bench study with 1 and 2 local workers and a 2-worker Dask LocalCluster
    (timed once every worker has started, start-up printed apart), and the 1 -> 2 worker scaling ratio. The
    mean trial time and the share of the time the workers were running trials tell the engine's overhead
    (idle workers) from contention for the cores (longer trials)."""
    spec = with_trials(parse_spec(pyyaml.safe_load(BENCH_SPEC)), trials)
    cores = len(os.sched_getaffinity(0))
    print(f"sweep throughput: {trials} trials of ground-truth pick and place (cameras off) per engine, "
          f"{cores} cores; trials/min counted from the moment every worker is ready")
    rates = {}
    for label, workers, scheduler in (("local, 1 worker", 1, None), ("local, 2 workers", 2, None),
                                      ("Dask LocalCluster, 2 workers", 2, "local")):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            outcome = run_sweep(spec, Path(out), workers=workers, scheduler=scheduler)
            total = time.perf_counter() - start
        rates[label] = 60 * trials / outcome.run_s
        trial_s = [r["wall_s"] for r in outcome.rows]
        print(f"  {label:29s} {rates[label]:6.1f} trials/min   (start-up {outcome.startup_s:4.1f} s, "
              f"{60 * trials / total:5.1f} trials/min with it; a trial {sum(trial_s) / trials:4.1f} s, workers busy "
              f"{sum(trial_s) / (workers * outcome.run_s):4.0%}; {len(outcome.failed)} failed)")
    ratio = rates["local, 2 workers"] / rates["local, 1 worker"]
    print(f"  scaling 1 -> 2 local workers: {ratio:.2f}x (target >= 1.8x on 2 free cores)")
    print(f"  machine check: 2 busy Python processes do {cpu_scaling():.2f}x the work of 1 right now "
          "(2.0 on 2 free cores; less when other work shares them)")
    return rates


def cpu_scaling(iterations: int = 15_000_000) -> float:
    """The work two CPU-bound processes do together against one alone, measured now: the most that two sweep
    workers can gain on this machine at this moment."""
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1, 1])  # both started
        start = time.perf_counter()
        pool.apply(_burn, (iterations,))
        one = time.perf_counter() - start
        start = time.perf_counter()
        pool.map(_burn, [iterations, iterations], chunksize=1)
        return 2 * one / (time.perf_counter() - start)


def _burn(iterations: int) -> int:
    total = 0
    for i in range(iterations):
        total += i
    return total
