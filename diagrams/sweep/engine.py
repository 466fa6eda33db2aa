"""Monte Carlo sweeps: ``eyehand sweep SPEC --out DIR`` runs many trials of one or more scenarios.

A spec (YAML; :func:`parse_spec` documents every key) names the base scenarios, the scenario fields to vary
(a grid, or random distributions drawn from the spec's seed), the number of trials and the metrics to collect
from each run's report. A trial is ``run_scenario(load_scenario(base, overrides))`` in a worker process, where
the overrides are the spec's, the trial's parameter values and ``random_seed``, all ``--set`` strings.

Trial i runs grid point i mod P (P = scenarios x grid values, in spec order) for the (i div P)-th time, its
"repeat". The repeat alone fixes the trial's seed and its random draws (each parameter from its own stream),
so every grid point sees the same draws in the same repeat (common random numbers: comparisons between
controllers or grid values are paired), and nothing depends on the worker count or the engine.

Every finished trial is appended to ``DIR/journal.jsonl`` (one JSON object a line, flushed and fsynced) by
the parent process, then the journal is consolidated into ``DIR/results.parquet`` (one row per trial, by
trial), ``DIR/summary.csv`` and one ``DIR/plot_<parameter>.png`` per parameter. An interrupted sweep resumes
from its journal and runs only the trials missing there. A trial that raises is recorded with status "error"
and its message; a trial whose worker process dies is run again once, then recorded as an error.
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
import itertools
import json
import logging
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
import zlib
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_for_connections
from pathlib import Path

import numpy as np
import yaml as pyyaml

from eyehand.diagrams.progress import progress_bar
from eyehand.diagrams.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    builtin_scenarios,
    field_value,
    load_scenario_text,
    plain,
)
from eyehand.diagrams.sweep.report import is_number, summarize, write_plots, write_summary

SWEEP_DIR = Path(__file__).parent / "specs"
JOURNAL, RESULTS, SUMMARY, STATE = "journal.jsonl", "results.parquet", "summary.csv", "sweep.json"
DISTRIBUTIONS = ("grid", "choice", "uniform", "normal", "integers")
SPEC_KEYS = ("description", "scenarios", "overrides", "parameters", "trials", "seed", "metrics", "timeout_s")
RESERVED_COLUMNS = ("trial", "scenario", "seed", "status", "error", "wall_s")
MAX_ATTEMPTS = 2  # a trial whose worker dies is run this many times before it is recorded as an error
STARTED = "started"  # what a worker process says when it begins a trial
_NAME = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


class SweepError(ValueError):
    """A malformed spec (the message names the key: ``sweep spec: parameters.foo: ...``) or output folder."""


# ----------------------------------------------------------------------------------------------- the spec


@dc.dataclass(frozen=True)
class Parameter:
    """One varied scenario field: ``name`` is its dotted path, with ``[k]`` for one element of a list field
    (``X_WS.translation[0]``); ``args`` are the grid or choice values or the distribution's two numbers; with
    ``offset`` the value drawn is added to the base scenario's value (and is what the results record)."""

    name: str
    distribution: str
    args: tuple
    offset: bool = False

    @property
    def field(self) -> str:
        return _NAME.match(self.name).group(1)

    @property
    def index(self) -> int | None:
        k = _NAME.match(self.name).group(2)
        return None if k is None else int(k)


@dc.dataclass(frozen=True)
class SweepSpec:
    """A study: see :func:`parse_spec` for the YAML keys."""

    scenarios: tuple[str, ...]
    parameters: tuple[Parameter, ...]
    trials: int
    metrics: tuple[str, ...]
    description: str = ""
    overrides: tuple[tuple[str, object], ...] = ()
    seed: int = 0
    timeout_s: float | None = None
    base_dir: Path = Path(".")  # where scenario files named by a relative path are looked for

    @property
    def grid_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.distribution == "grid")

    @property
    def columns(self) -> tuple[str, ...]:
        """The results table's columns, in order."""
        return ("trial", "scenario", "seed", *(p.name for p in self.parameters), "status", *self.metrics,
                "error", "wall_s")

    def record(self) -> dict:
        """The spec as plain YAML/JSON data that :func:`parse_spec` reads back."""
        parameters = {}
        for p in self.parameters:
            entry = {p.distribution: list(p.args)}
            if p.offset:
                entry["offset"] = True
            parameters[p.name] = entry
        return {"description": self.description, "scenarios": list(self.scenarios),
                "overrides": dict(self.overrides), "parameters": parameters, "trials": self.trials,
                "seed": self.seed, "metrics": list(self.metrics), "timeout_s": self.timeout_s}


def builtin_specs() -> dict[str, Path]:
    """Built-in spec names mapped to their YAML files."""
    return {p.stem: p for p in sorted(SWEEP_DIR.glob("*.yaml"))}


def load_spec(name_or_path: str | Path, *, trials: int | None = None) -> SweepSpec:
    """Loads a built-in spec by name, or a spec YAML file; ``trials`` replaces its trial count."""
    builtins = builtin_specs()
    path = builtins.get(str(name_or_path), Path(name_or_path))
    if not path.is_file():
        raise SweepError(f"sweep spec: {str(name_or_path)!r} is neither a built-in spec ({', '.join(builtins)}) "
                         "nor a file")
    try:
        data = pyyaml.safe_load(path.read_text())
    except pyyaml.YAMLError as e:
        raise SweepError(f"sweep spec: {path}: not valid YAML: {e}") from None
    spec = parse_spec(data, base_dir=path.parent)
    return with_trials(spec, trials)


def with_trials(spec: SweepSpec, trials: int | None) -> SweepSpec:
    """``spec`` with its trial count replaced (``--trials``), unchanged for None."""
    if trials is None:
        return spec
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise SweepError(f"--trials: must be a whole number >= 1 (got {trials!r})")
    return dc.replace(spec, trials=trials)


def parse_spec(data, *, base_dir: Path | None = None) -> SweepSpec:
    """Checks and reads a spec's YAML data (a mapping), naming the bad key in every error.

    Keys:
        description: one line shown by ``eyehand sweep --list``.
        scenarios: a base scenario, or a list of them (built-in names or YAML files relative to the spec);
            the scenario is the outermost grid dimension and a column of the results.
        overrides: ``{dotted.field: value}`` applied to every trial (as ``--set``).
        parameters: ``{dotted.field: {DISTRIBUTION: ARGS, offset: false}}``; a list field's element is
            ``field[k]``. DISTRIBUTION is ``grid: [values]`` (every value, crossed with the other grids),
            ``choice: [values]`` (one at random), ``uniform: [low, high]``, ``normal: [mean, std]`` or
            ``integers: [low, high]`` (both ends included). ``offset: true`` adds the value to the base's.
        trials: the number of trials (rows of the results).
        seed: the seed of every draw (default 0).
        metrics: dotted keys into each run's report (``success``, ``placement_error_mm``, ...); a key a
            report lacks gives an empty value.
        timeout_s: a trial running longer than this is stopped and recorded as an error (default: none).
    """
    if not isinstance(data, dict):
        raise SweepError("sweep spec: the top level must be a mapping of spec keys "
                         f"({', '.join(SPEC_KEYS)})")
    for key in data:
        if key not in SPEC_KEYS:
            raise SweepError(f"sweep spec: {key}: unknown key (known: {', '.join(SPEC_KEYS)})")
    for key in ("scenarios", "trials", "metrics"):
        if key not in data:
            raise SweepError(f"sweep spec: {key}: is required")
    scenarios = data["scenarios"]
    scenarios = [scenarios] if isinstance(scenarios, str) else scenarios
    if not (isinstance(scenarios, list) and scenarios and all(isinstance(s, str) and s for s in scenarios)):
        raise SweepError(f"sweep spec: scenarios: expected a scenario name or a list of them (got {scenarios!r})")
    if len(set(scenarios)) != len(scenarios):
        raise SweepError(f"sweep spec: scenarios: each scenario once (got {scenarios!r})")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"sweep spec: description: expected a string (got {description!r})")
    overrides = data.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise SweepError(f"sweep spec: overrides: expected a mapping of dotted.field: value (got {overrides!r})")
    for key in overrides:
        if key == "random_seed":
            raise SweepError("sweep spec: overrides.random_seed: is set by the sweep, from seed and the trial")
    parameters = data.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise SweepError("sweep spec: parameters: expected a mapping of dotted.field: {distribution: args}")
    params = tuple(_parse_parameter(name, entry) for name, entry in parameters.items())
    for p in params:
        if p.index is None and any(q.field == p.field and q.index is not None for q in params):
            raise SweepError(f"sweep spec: parameters.{p.name}: vary the whole list or its elements, not both")
    trials = data["trials"]
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise SweepError(f"sweep spec: trials: must be a whole number >= 1 (got {trials!r})")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"sweep spec: seed: must be a whole number >= 0 (got {seed!r})")
    metrics = data["metrics"]
    if not (isinstance(metrics, list) and metrics and all(isinstance(m, str) and m for m in metrics)):
        raise SweepError(f"sweep spec: metrics: expected a list of report keys (got {metrics!r})")
    taken = set(RESERVED_COLUMNS) | {p.name for p in params}
    for k, metric in enumerate(metrics):
        if metric in taken or metric in metrics[:k]:
            raise SweepError(f"sweep spec: metrics: {metric!r} is already a column (of {', '.join(RESERVED_COLUMNS)}"
                             ", the parameters and the metrics before it)")
    timeout = data.get("timeout_s")
    if timeout is not None and not (is_number(timeout) and timeout > 0):
        raise SweepError(f"sweep spec: timeout_s: must be a number of seconds > 0 (got {timeout!r})")
    return SweepSpec(scenarios=tuple(scenarios), parameters=params, trials=trials, metrics=tuple(metrics),
                     description=description, overrides=tuple(overrides.items()), seed=seed,
                     timeout_s=None if timeout is None else float(timeout), base_dir=Path(base_dir or "."))


def _parse_parameter(name, entry) -> Parameter:
    path = f"sweep spec: parameters.{name}"
    if not isinstance(name, str) or not _NAME.match(name):
        raise SweepError(f"{path}: expected a dotted scenario field, optionally with [index] (e.g. "
                         "cameras.fps, X_WS.translation[0])")
    if name.split("[")[0] == "random_seed":
        raise SweepError(f"{path}: is set by the sweep, from seed and the trial")
    if not isinstance(entry, dict):
        raise SweepError(f"{path}: expected {{distribution: args}} with a distribution of {', '.join(DISTRIBUTIONS)}"
                         f" (got {entry!r})")
    kinds = [k for k in entry if k != "offset"]
    for kind in kinds:
        if kind not in DISTRIBUTIONS:
            raise SweepError(f"{path}: unknown distribution {kind!r} (known: {', '.join(DISTRIBUTIONS)})")
    if len(kinds) != 1:
        raise SweepError(f"{path}: give exactly one distribution of {', '.join(DISTRIBUTIONS)} (got {kinds})")
    kind, args = kinds[0], entry[kinds[0]]
    offset = entry.get("offset", False)
    if not isinstance(offset, bool):
        raise SweepError(f"{path}.offset: expected true or false (got {offset!r})")
    if kind in ("grid", "choice"):
        if not (isinstance(args, list) and args):
            raise SweepError(f"{path}.{kind}: expected a non-empty list of values (got {args!r})")
        kinds_of_values = {_scalar_kind(v) for v in args}
        if None in kinds_of_values or len(kinds_of_values) != 1:
            raise SweepError(f"{path}.{kind}: values must be all numbers, all true/false or all strings "
                             f"(got {args!r})")
        if offset and kinds_of_values != {"number"}:
            raise SweepError(f"{path}.offset: an offset needs numbers (got {args!r})")
    else:
        if not (isinstance(args, list) and len(args) == 2 and all(is_number(x) for x in args)):
            raise SweepError(f"{path}.{kind}: expected two numbers [{_ARG_NAMES[kind]}] (got {args!r})")
        lo, hi = args
        if kind == "normal" and hi < 0:
            raise SweepError(f"{path}.normal: the standard deviation must be >= 0 (got {hi})")
        if kind == "uniform" and not lo < hi:
            raise SweepError(f"{path}.uniform: needs low < high (got {args})")
        if kind == "integers" and not (all(isinstance(x, int) for x in args) and lo <= hi):
            raise SweepError(f"{path}.integers: needs whole numbers low <= high (got {args})")
    return Parameter(name=name, distribution=kind, args=tuple(args), offset=offset)


_ARG_NAMES = {"uniform": "low, high", "normal": "mean, std", "integers": "low, high"}


def _scalar_kind(value) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if is_number(value):
        return "number"
    return "string" if isinstance(value, str) else None


# ------------------------------------------------------------------------------------- scenarios and trials


def scenario_texts(spec: SweepSpec) -> dict[str, str]:
    """The YAML text of each base scenario (a built-in name, or a file relative to the spec's folder)."""
    builtins, texts = builtin_scenarios(), {}
    for name in spec.scenarios:
        candidates = [builtins[name]] if name in builtins else [spec.base_dir / name, Path(name)]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            raise SweepError(f"sweep spec: scenarios: {name!r} is neither a built-in scenario "
                             f"({', '.join(builtins)}) nor a file")
        texts[name] = path.read_text()
    return texts


def base_scenarios(spec: SweepSpec, texts: dict[str, str]) -> dict[str, Scenario]:
    """Each base scenario with the spec's overrides applied, after checking that every parameter names one of
    its fields with a value of the parameter's kind."""
    bases = {}
    for name, text in texts.items():
        try:
            scenario = load_scenario_text(text, source=name)
        except ScenarioError as e:
            raise SweepError(f"sweep spec: scenarios: {e}") from None
        try:
            bases[name] = apply_overrides(scenario, _override_strings(spec.overrides))
        except ScenarioError as e:
            raise SweepError(f"sweep spec: overrides: scenario {name!r}: {e}") from None
        for p in spec.parameters:
            _check_parameter_field(p, bases[name], name)
    return bases


def _check_parameter_field(p: Parameter, scenario: Scenario, scenario_name: str) -> None:
    path = f"sweep spec: parameters.{p.name}"
    try:
        obj = field_value(scenario, p.field)
    except ScenarioError as e:
        raise SweepError(f"{path}: scenario {scenario_name!r}: {e}") from None
    if p.index is not None:
        if not isinstance(obj, list | tuple | np.ndarray):
            raise SweepError(f"{path}: {p.field} is not a list, so it has no [{p.index}]")
        if p.index >= len(obj):
            raise SweepError(f"{path}: {p.field} has {len(obj)} elements")
        obj = obj[p.index]
    values = p.args if p.distribution in ("grid", "choice") else ()
    if isinstance(obj, bool):
        ok = p.distribution in ("grid", "choice") and all(isinstance(v, bool) for v in values) and not p.offset
        want = "true/false values from grid or choice"
    elif isinstance(obj, int | np.integer):
        ok = p.distribution == "integers" or bool(values) and all(_scalar_kind(v) == "number" and isinstance(v, int)
                                                                 for v in values)
        want = "whole numbers (integers, or grid or choice of whole numbers)"
    elif isinstance(obj, float | np.floating):
        ok = p.distribution not in ("grid", "choice") or all(_scalar_kind(v) == "number" for v in values)
        want = "numbers"
    elif isinstance(obj, str):
        ok = p.distribution in ("grid", "choice") and all(isinstance(v, str) for v in values)
        want = "strings from grid or choice"
    else:
        raise SweepError(f"{path}: {p.field} is not a number, true/false or string field (it is a "
                         f"{type(obj).__name__}; vary one element with [k], or a field inside it)")
    if not ok:
        raise SweepError(f"{path}: the field is a {type(obj).__name__} of scenario {scenario_name!r}: "
                         f"give {want}")


@dc.dataclass(frozen=True)
class Trial:
    """One run: its index, base scenario, seed, parameter values (as recorded) and all its --set strings."""

    index: int
    scenario: str
    seed: int
    values: tuple[tuple[str, object], ...]
    overrides: tuple[str, ...]

    def row(self) -> dict:
        return {"trial": self.index, "scenario": self.scenario, "seed": self.seed, **dict(self.values)}


def grid_points(spec: SweepSpec) -> list[tuple[str, dict]]:
    """The grid: (scenario, {grid parameter: value}) for scenarios x grid values, the last varying fastest."""
    grids = spec.grid_parameters
    return [(scenario, dict(zip((p.name for p in grids), values, strict=True)))
            for scenario in spec.scenarios
            for values in itertools.product(*(p.args for p in grids))]


def trial_seed(spec_seed: int, repeat: int) -> int:
    """The scenario random_seed of every trial in this repeat."""
    return int(np.random.SeedSequence([spec_seed, repeat]).generate_state(1)[0]) & 0x7FFFFFFF


def draw(p: Parameter, spec_seed: int, repeat: int):
    """The value of a random parameter in this repeat, from its own stream (other parameters do not shift it)."""
    rng = np.random.default_rng([spec_seed, repeat, zlib.crc32(p.name.encode())])
    if p.distribution == "choice":
        return p.args[int(rng.integers(len(p.args)))]
    lo, hi = p.args
    if p.distribution == "uniform":
        return float(rng.uniform(lo, hi))
    if p.distribution == "normal":
        return float(rng.normal(lo, hi))
    return int(rng.integers(lo, hi, endpoint=True))


def expand_trials(spec: SweepSpec, bases: dict[str, Scenario]) -> list[Trial]:
    """Every trial of the spec, from its index alone (see the module docstring)."""
    points = grid_points(spec)
    trials = []
    for index in range(spec.trials):
        scenario, grid = points[index % len(points)]
        repeat = index // len(points)
        seed = trial_seed(spec.seed, repeat)
        values = {p.name: grid[p.name] if p.name in grid else draw(p, spec.seed, repeat) for p in spec.parameters}
        overrides = (*_override_strings(spec.overrides), *_parameter_overrides(spec, values, bases[scenario]),
                     f"random_seed={seed}")
        trials.append(Trial(index, scenario, seed, tuple(values.items()), overrides))
    return trials


def check_trials(trials: Iterable[Trial], texts: dict[str, str]) -> set[str]:
    """Applies every trial's overrides to its base scenario, as its worker will, so that a value the scenario
    refuses (a rate <= 0, a malformed angle) stops the sweep, naming the trial and the field, before any runs.
    Returns the renderers the trials use ("vtk", "gl"; "auto" as this machine resolves it)."""
    loaded = {name: load_scenario_text(text, source=name) for name, text in texts.items()}
    renderers = set()
    for t in trials:
        try:
            scenario = apply_overrides(loaded[t.scenario], t.overrides)
        except ScenarioError as e:
            values = ", ".join(f"{k}={v!r}" for k, v in t.values)
            raise SweepError(f"sweep spec: parameters: trial {t.index} ({t.scenario}; {values}): {e}") from None
        if scenario.cameras.enabled:
            renderers.add("gl" if scenario.cameras.renderer == "gl" or (
                scenario.cameras.renderer == "auto" and os.environ.get("DISPLAY")) else "vtk")
    return renderers


@contextlib.contextmanager
def _display_for_workers(needed: bool):
    """An X display for the worker processes when some trials render with GL (see
    :func:`eyehand.diagrams.station.virtual_display`; they inherit this process's DISPLAY)."""
    from eyehand.diagrams.station import virtual_display

    try:
        with virtual_display(needed):
            yield
    except ScenarioError as e:
        raise SweepError(f"{e} (some trials use it)") from None


def _parameter_overrides(spec: SweepSpec, values: dict, base: Scenario) -> list[str]:
    """--set strings for the parameter values; an offset one is added to the base scenario's value."""
    items = []
    for p in spec.parameters:
        value = values[p.name]
        if p.offset:
            current = field_value(base, p.field)
            value = plain(current if p.index is None else current[p.index]) + value
        items.append((p.name, value))
    return _override_strings(items)


def _override_strings(items: Iterable[tuple[str, object]]) -> list[str]:
    return [f"{key}={_yaml_value(value)}" for key, value in items]


def _yaml_value(value) -> str:
    """``value`` as YAML that reads back exactly (``1.0e-05``, not ``1e-05``, which YAML 1.1 reads as a string)."""
    return pyyaml.safe_dump(value, default_flow_style=True, width=1 << 30).removesuffix("\n...\n").strip()


# ----------------------------------------------------------------------------------------- running a trial


@dc.dataclass(frozen=True)
class TrialJob:
    """What a worker needs to run a trial: everything travels with it (no shared files on a cluster)."""

    trial: Trial
    scenario_text: str
    metrics: tuple[str, ...]
    timeout_s: float | None


def run_trial(job: TrialJob) -> dict:
    """Runs one trial in this process; returns its results row. Never raises for a failing trial: the row says
    why. (The engines call it in a worker process of their own, which enforces timeout_s.)"""
    start = time.perf_counter()
    try:
        report = _report(job.trial, job.scenario_text)
        metrics = {m: report_value(report, m) for m in job.metrics}
    except Exception as e:  # a failing trial is a result, recorded with its message
        return failed_row(job, f"{type(e).__name__}: {e}", time.perf_counter() - start)
    return {**job.trial.row(), "status": "ok", **metrics, "error": None, "wall_s": time.perf_counter() - start}


def _report(trial: Trial, scenario_text: str) -> dict:
    from eyehand.diagrams.run import run_scenario

    scenario = apply_overrides(load_scenario_text(scenario_text, source=trial.scenario), trial.overrides)
    return run_scenario(scenario, name=trial.scenario)


def failed_row(job: TrialJob, error: str, wall_s: float | None) -> dict:
    return {**job.trial.row(), "status": "error", **dict.fromkeys(job.metrics), "error": error, "wall_s": wall_s}


def report_value(report: dict, key: str):
    """The value at a dotted key of a report (list elements by number); None where the report has none.
    Scalars are kept; anything else is stored as its JSON text."""
    value = report
    for part in key.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            return None
    value = plain(value)
    return value if value is None or isinstance(value, bool | int | float | str) else json.dumps(value)


# ---------------------------------------------------------------------------------------------- the engines


class _Runner:
    """One worker process that runs the trials sent through its socket, one at a time, and is killed when a
    trial runs past its timeout_s (even a simulation stuck in C++ is stopped that way).

    It is a fresh Python (``python -c``: Drake is not fork-safe once threads exist, and unlike multiprocessing's
    spawn this neither re-runs the parent's main script nor refuses to start under a daemonic Dask worker), in
    a session of its own, so Ctrl-C in the terminal reaches only the parent, which stops it. It exits when
    its parent is gone (its socket closes)."""

    def __init__(self):
        parent, child = socket.socketpair()
        code = f"from eyehand.diagrams.sweep.engine import _worker_main; _worker_main({child.fileno()})"
        self.process = subprocess.Popen([sys.executable, "-c", code], pass_fds=(child.fileno(),),
                                        stdin=subprocess.DEVNULL, start_new_session=True)
        child.close()
        self.conn = Connection(parent.detach())
        self.job, self.sent, self.started = None, 0.0, None  # its trial, when sent, when begun (None: not yet)

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Waits until the process has imported pydrake and the runner (most of its start-up)."""
        self.conn.send("ping")
        if not (self.conn.poll(timeout) and _receive(self.conn) == "pong"):
            code = self.stop()
            raise SweepError(f"sweep: a worker process did not start ({_exit_text(code)})")

    def submit(self, job: TrialJob) -> bool:
        """Hands the trial over; False if the process has died meanwhile."""
        try:
            self.conn.send(job)
        except OSError:
            return False
        self.job, self.sent, self.started = job, time.perf_counter(), None
        return True

    def receive(self):
        """The next message about the trial handed over (waiting for it): STARTED when the process begins it
        (a new process first imports pydrake: that does not count against the timeout), then its row; None
        if the process died."""
        message = _receive(self.conn)
        if message == STARTED:
            self.started = time.perf_counter()
        elif message is not None:
            self.job = None
        return message

    def deadline(self) -> float | None:
        """When the running trial's timeout_s expires (None: no timeout, or not begun)."""
        if self.job is None or self.job.timeout_s is None or self.started is None:
            return None
        return self.started + self.job.timeout_s

    def wall(self) -> float:
        return time.perf_counter() - (self.sent if self.started is None else self.started)

    def timed_out_row(self) -> dict:
        """Stops the process and returns the row of its overdue trial."""
        job, wall = self.job, self.wall()
        self.stop()
        return failed_row(job, f"TrialTimeout: ran longer than timeout_s = {job.timeout_s:g} s", wall)

    def stop(self, graceful: bool = False) -> int | None:
        """Ends the process (asks it to when ``graceful``, else kills it); returns its exit code."""
        if graceful:
            try:
                self.conn.send(None)
                self.process.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                pass
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        self.conn.close()
        return self.process.returncode


def _exit_text(code: int | None) -> str:
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def _died_row(job: TrialJob, code: int | None, wall: float | None) -> dict:
    return failed_row(job, f"WorkerDied: the worker process died running this trial {MAX_ATTEMPTS} times "
                           f"(the last {_exit_text(code)})", wall)


def _receive(conn):
    try:
        return conn.recv()
    except (EOFError, OSError):
        return None


def _worker_main(fd: int) -> None:
    """A worker process: runs the trials it receives until told to stop (None) or its parent is gone."""
    import eyehand.diagrams.run  # noqa: F401 - importing pydrake is most of a worker's start-up

    conn = Connection(fd)
    while True:
        try:
            job = conn.recv()
            if job is None:
                return
            if job == "ping":
                conn.send("pong")
                continue
            conn.send(STARTED)
            conn.send(run_trial(job))
        except (EOFError, OSError):
            return


class LocalEngine:
    """Worker processes on this machine, no service needed, each fed one trial at a time through its own pipe
    (a _Runner), so the parent knows which trial a dying worker was running: that trial is run again once,
    then recorded as an error, and only that worker is replaced. Ctrl-C is the parent's, which stops them."""

    def __init__(self, workers: int):
        self._count, self._runners = workers, []

    def __enter__(self) -> LocalEngine:
        try:
            for _ in range(self._count):
                self._runners.append(_Runner())
            for runner in self._runners:
                runner.wait_ready()
        except BaseException:
            self._stop(graceful=False)
            raise
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._stop(graceful=exc_type is None)

    def _stop(self, graceful: bool) -> None:
        for runner in self._runners:
            runner.stop(graceful)
        self._runners = []

    def run(self, jobs: Iterable[TrialJob]) -> Iterator[dict]:
        """Yields each job's results row as it finishes (in the order they finish)."""
        pending, deaths, runners = deque(jobs), Counter(), self._runners
        while pending or any(r.job is not None for r in runners):
            for k, runner in enumerate(runners):
                if runner.job is None and pending:
                    job = pending.popleft()
                    if not runner.submit(job):  # died while idle: replaced, the job goes to the next one
                        pending.appendleft(job)
                        runner.stop()
                        runners[k] = _Runner()
            busy = [r for r in runners if r.job is not None]
            if not busy:
                continue
            deadlines = [d for d in (r.deadline() for r in busy) if d is not None]
            timeout = max(0.0, min(deadlines) - time.perf_counter()) if deadlines else None
            ready = set(wait_for_connections([r.conn for r in busy], timeout))  # a message, or a death (EOF)
            for k, runner in enumerate(runners):
                if runner.job is None:
                    continue
                if runner.conn in ready:
                    job, wall = runner.job, runner.wall()
                    message = runner.receive()
                    if message == STARTED:
                        continue
                    if message is not None:
                        yield message
                        continue
                    code = runner.stop()
                    runners[k] = _Runner()
                    deaths[job.trial.index] += 1
                    if deaths[job.trial.index] < MAX_ATTEMPTS:
                        pending.appendleft(job)
                    else:
                        yield _died_row(job, code, wall)
                elif (deadline := runner.deadline()) is not None and time.perf_counter() > deadline:
                    row = runner.timed_out_row()
                    runners[k] = _Runner()
                    yield row


_IDLE_RUNNERS: queue.SimpleQueue = queue.SimpleQueue()  # in a Dask worker: its started, idle _Runners


def run_trial_in_child(job: TrialJob) -> dict:
    """A Dask task: runs the trial in a child process of the Dask worker (a _Runner, reused from task to task),
    with the same rules as the local engine: timeout_s stops it, a death is retried once."""
    code = wall = None
    for _ in range(MAX_ATTEMPTS):
        try:
            runner = _IDLE_RUNNERS.get_nowait()
        except queue.Empty:
            runner = _Runner()
        if not runner.submit(job):
            runner.stop()
            continue
        message = runner.receive()
        if message == STARTED:
            if not runner.conn.poll(job.timeout_s):
                return runner.timed_out_row()
            message = runner.receive()
        if message is not None:
            _IDLE_RUNNERS.put(runner)
            return message
        wall = runner.wall()
        code = runner.stop()
    return _died_row(job, code, wall)


def _warm() -> None:
    """Starts a Dask worker's first trial process (before the clock of a benchmark starts)."""
    runner = _Runner()
    runner.wait_ready()
    _IDLE_RUNNERS.put(runner)


class DaskEngine:
    """Trials as tasks of a Dask distributed cluster, at ``address`` (``tcp://host:8786``). Each worker needs
    eyehand installed. A task runs its trial in a child process of the Dask worker (run_trial_in_child), so a
    crash or a timeout never takes a Dask worker down, and a worker may have several threads."""

    def __init__(self, address: str):
        self._address, self._client = address, None

    def __enter__(self) -> DaskEngine:
        from distributed import Client

        try:
            self._client = Client(self._address, timeout="30s")
        except (OSError, ValueError) as e:
            raise SweepError(f"--scheduler: cannot reach a Dask scheduler at {self._address!r}: {e}") from None
        try:
            self._client.wait_for_workers(1, timeout=120)
            self._client.run(_warm)
        except TimeoutError:
            self._client.close()
            raise SweepError(f"--scheduler: the Dask scheduler at {self._address!r} has no workers") from None
        except ImportError as e:
            self._client.close()
            raise SweepError(f"--scheduler: the Dask workers cannot import eyehand ({e}); install it there") from None
        return self

    def __exit__(self, *exc) -> None:
        self._client.close()

    def run(self, jobs: Iterable[TrialJob]) -> Iterator[dict]:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures = {self._client.submit(run_trial_in_child, job, key=f"eyehand-trial-{job.trial.index}-{token}",
                                       pure=False): job for job in jobs}
        try:
            for future in as_completed(futures):
                job = futures[future]
                try:
                    row = future.result()
                except Exception as e:  # e.g. KilledWorker: recorded, and the sweep goes on
                    row = failed_row(job, f"{type(e).__name__}: {e}", None)
                future.release()
                yield row
        finally:
            self._client.cancel([f for f in futures if not f.done()])


def local_dask_cluster(workers: int):
    """A Dask LocalCluster of ``workers`` processes with one thread each (to test and benchmark the
    distributed engine on one machine, as ``--scheduler local``). Its processes start with SIGINT ignored and
    keep it so (Python installs no KeyboardInterrupt handler then): Ctrl-C, which the terminal sends to its
    whole process group, stops only the parent, which closes the cluster. A Ctrl-C during the start is lost."""
    from distributed import LocalCluster

    main = threading.current_thread() is threading.main_thread()  # only the main thread may set handlers
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                            silence_logs=logging.CRITICAL)  # shutdown chatter; task errors come back as rows
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


# ----------------------------------------------------------------------------------- journal and results


def read_journal(path: Path) -> tuple[list[dict], int]:
    """The rows of a journal and the byte length of its complete lines (a line cut short by a kill is not
    counted; appending resumes after the last complete line)."""
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    rows, good = [], 0
    for line in data.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
        good += len(line)
    return rows, good


class _Journal:
    """Appends rows to the journal, each flushed and fsynced before the next trial's result is taken."""

    def __init__(self, path: Path, good_bytes: int):
        self._file = open(path, "ab")
        self._file.truncate(good_bytes)

    def append(self, row: dict) -> None:
        self._file.write((json.dumps(row) + "\n").encode())
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


def results_rows(journal_rows: list[dict], indices: Iterable[int]) -> list[dict]:
    """One row per trial of ``indices`` that the journal holds (the first, should there be more), by trial."""
    wanted, rows = set(indices), {}
    for row in journal_rows:
        if row["trial"] in wanted:
            rows.setdefault(row["trial"], row)
    return [rows[i] for i in sorted(rows)]


def write_results(rows: list[dict], columns: tuple[str, ...], path: Path) -> None:
    """The results table as Parquet (written to a temporary file, then renamed over the old one)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for column in columns:
        values = [row.get(column) for row in rows]
        try:
            arrays[column] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # a metric of several kinds (e.g. per scenario): as text
            arrays[column] = pa.array([None if v is None else str(v) for v in values], type=pa.string())
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.table(arrays), tmp)
    os.replace(tmp, path)


def read_results(out: Path) -> list[dict]:
    """The rows of ``out/results.parquet``, by trial."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / RESULTS).to_pylist()


def _check_folder(out: Path, state: dict, resume: bool) -> None:
    """Checks that ``out`` is new, or holds this sweep when resuming (with any trial count)."""
    path = out / STATE
    if path.exists():
        if not resume:
            raise SweepError(f"sweep: {out} already holds a sweep; pass --resume to continue it, or choose "
                             "another --out")
        stored, current = json.loads(path.read_text()), json.loads(json.dumps(state["spec"]))
        for key in current:
            if key not in ("trials", "description") and stored["spec"].get(key) != current[key]:
                raise SweepError(f"sweep: {out} holds a sweep with another spec ({key} differs); resume it with "
                                 "its own spec, or choose another --out")
        for name, text in state["scenario_texts"].items():
            if stored["scenario_texts"].get(name) != text:
                raise SweepError(f"sweep: scenario {name!r} has changed since the sweep in {out} started; "
                                 "choose another --out")
    elif (out / JOURNAL).exists():
        raise SweepError(f"sweep: {out} holds a journal but no {STATE}; choose another --out")


def _record_state(out: Path, state: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    path = out / STATE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=1) + "\n")
    os.replace(tmp, path)


def stored_spec(out: Path) -> SweepSpec:
    """The spec that a sweep folder was run with (to resume it without naming the spec again)."""
    path = Path(out) / STATE
    if not path.exists():
        raise SweepError(f"sweep: {out} holds no sweep ({STATE} is missing); name the spec to start one")
    state = json.loads(path.read_text())
    return parse_spec(state["spec"], base_dir=Path(state["base_dir"]))


# ------------------------------------------------------------------------------------------------ the sweep


@dc.dataclass(frozen=True)
class SweepOutcome:
    """What a call of :func:`run_sweep` did."""

    rows: list[dict]  # the results table: one row per trial run so far, by trial
    ran: int  # trials run by this call (the others were in the journal already)
    startup_s: float  # until every worker was ready
    run_s: float  # from then until the last trial of this call finished
    files: tuple[Path, ...]  # results, summary and plots

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] == "error"]


def run_sweep(spec: SweepSpec, out: Path, *, workers: int = 1, scheduler: str | None = None,
              resume: bool = False, progress: bool = False) -> SweepOutcome:
    """Runs the trials of ``spec`` missing from ``out``'s journal and writes the results, summary and plots.

    Args:
        workers: local worker processes (ignored with ``scheduler``).
        scheduler: the address of a Dask distributed scheduler, or "local" for a LocalCluster of ``workers``
            processes; None runs local worker processes.
        resume: continue the sweep already in ``out`` (without it, a folder holding a sweep is refused).
        progress: show a progress bar on stderr.

    Raises:
        SweepError: the spec does not fit its scenarios, or ``out`` holds another sweep.
        KeyboardInterrupt: after writing the results of the trials finished so far.
    """
    out = Path(out)
    if workers < 1:
        raise SweepError(f"--workers: must be >= 1 (got {workers})")
    texts = scenario_texts(spec)
    trials = expand_trials(spec, base_scenarios(spec, texts))
    renderers = check_trials(trials, texts)
    state = {"spec": spec.record(), "base_dir": str(spec.base_dir.resolve()), "scenario_texts": texts}
    _check_folder(out, state, resume)
    journal_rows, good_bytes = read_journal(out / JOURNAL)
    done = results_rows(journal_rows, range(spec.trials))
    done_indices = {r["trial"] for r in done}
    jobs = [TrialJob(t, texts[t.scenario], spec.metrics, spec.timeout_s) for t in trials
            if t.index not in done_indices]
    start = time.perf_counter()
    # the folder is written only once the engine has started (a wrong --scheduler leaves it as it was)
    with (_display_for_workers(bool(jobs) and "gl" in renderers and scheduler in (None, "local")),
          _open_engine(workers, scheduler) if jobs else contextlib.nullcontext() as engine):
        run_start = time.perf_counter()
        _record_state(out, state)
        journal, bar = _Journal(out / JOURNAL, good_bytes), None
        try:
            if jobs:
                bar = progress_bar(total=spec.trials, initial=len(done), unit="trial", desc="sweep",
                                   enabled=progress)
                failed = sum(r["status"] == "error" for r in done)
                for row in engine.run(jobs):
                    journal.append(row)
                    failed += row["status"] == "error"
                    bar.set_postfix_str(f"{failed} raised", refresh=False)
                    bar.update()
            run_s = time.perf_counter() - run_start
        finally:
            journal.close()
            if bar is not None:
                bar.close()
            # from the file: what a Ctrl-C right after a row's write left there counts too
            rows = results_rows(read_journal(out / JOURNAL)[0], range(spec.trials))
            write_results(rows, spec.columns, out / RESULTS)
    files = (out / RESULTS, write_summary(summarize(rows, spec), out / SUMMARY), *write_plots(rows, spec, out))
    return SweepOutcome(rows=rows, ran=len(jobs), startup_s=run_start - start, run_s=run_s, files=files)


@contextlib.contextmanager
def _open_engine(workers: int, scheduler: str | None):
    """The engine a sweep runs on: local processes, a Dask scheduler, or a Dask LocalCluster ("local")."""
    if scheduler is None:
        with LocalEngine(workers) as engine:
            yield engine
    elif scheduler == "local":
        with local_dask_cluster(workers) as cluster, DaskEngine(cluster.scheduler_address) as engine:
            yield engine
    else:
        with DaskEngine(scheduler) as engine:
            yield engine
