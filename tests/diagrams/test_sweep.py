"""Monte Carlo sweeps: the spec, the trials, identical results on every engine, resumption, failures.

The sweeps here run a tiny study (ground-truth pick and place, cameras off, a fraction of a second simulated:
about a second a trial), on real worker processes; interruptions are real kills of a real `eyehand sweep`.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import psutil
import pytest
import yaml

from eyehand.diagrams.scenario import apply_overrides
from eyehand.diagrams.sweep.engine import (
    JOURNAL,
    SweepError,
    base_scenarios,
    builtin_specs,
    expand_trials,
    load_spec,
    local_dask_cluster,
    parse_spec,
    read_results,
    run_sweep,
    scenario_texts,
    trial_seed,
)
from eyehand.diagrams.sweep.report import summarize

TINY = """
description: tiny sweep of the tests
scenarios: [pick-place-truth]
overrides: {cameras.enabled: false, t_max: 0.25}
parameters:
  X_WG_start.translation[0]: {grid: [0.3, 0.32, 3.0]}  # 3 m is out of the arm's reach: that trial raises
  X_WS.translation[0]: {normal: [0, 0.01], offset: true}
  inner_loop.v_max: {uniform: [0.1, 0.3]}
trials: 6
metrics: [success, placement_error_mm, sim_time_s, final_phase]
"""


def deterministic(rows):
    """The rows without the one column that is a measurement of the machine (wall time)."""
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "tiny.yaml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def reference(spec_file, tmp_path_factory):
    """The tiny sweep run uninterrupted on one local worker: (output folder, results rows)."""
    out = tmp_path_factory.mktemp("reference")
    outcome = run_sweep(load_spec(spec_file), out, workers=1)
    assert outcome.ran == 6
    return out, deterministic(read_results(out))


def eyehand_sweep(*args, **popen):
    return subprocess.Popen([sys.executable, "-m", "eyehand.diagrams.cli", "sweep", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def wait_for_rows(out, count, process, timeout=60.0):
    """Waits until the sweep in ``out`` has journaled ``count`` rows (it must still be running)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        journal = out / JOURNAL
        if journal.exists() and journal.read_bytes().count(b"\n") >= count:
            return
        assert process.poll() is None, process.communicate()
        time.sleep(0.02)
    raise AssertionError(f"no {count} rows in {timeout} s")


def journal_lines(out):
    return [json.loads(line) for line in (out / JOURNAL).read_text().splitlines()]


# ----------------------------------------------------------------------------------------- spec and trials


@pytest.mark.parametrize("change, message", [
    ({"parameters": {"cameras.fps": {"gaussian": [0, 1]}}},
     "sweep spec: parameters.cameras.fps: unknown distribution 'gaussian' (known: grid, choice, uniform"),
    ({"parameters": {"cameras.fps": {"uniform": [5]}}},
     "sweep spec: parameters.cameras.fps.uniform: expected two numbers [low, high]"),
    ({"parameters": {"cameras.fps": {"grid": [5, "fast"]}}},
     "sweep spec: parameters.cameras.fps.grid: values must be all numbers"),
    ({"parameters": {"random_seed": {"integers": [0, 9]}}}, "sweep spec: parameters.random_seed: is set by the sweep"),
    ({"trials": 0}, "sweep spec: trials: must be a whole number >= 1"),
    ({"metrics": ["success", "seed"]}, "sweep spec: metrics: 'seed' is already a column"),
    ({"repeats": 3}, "sweep spec: repeats: unknown key"),
])
def test_spec_errors_name_the_key(change, message):
    data = {**yaml.safe_load(TINY), **change}
    with pytest.raises(SweepError) as e:
        parse_spec(data)
    assert str(e.value).startswith(message), str(e.value)


@pytest.mark.parametrize("parameter, message", [
    ({"cameras.fsp": {"grid": [5]}},
     "sweep spec: parameters.cameras.fsp: scenario 'pick-place-truth': cameras.fsp: 'fsp' is not a scenario field"),
    ({"X_WS.rotation.deg[3]": {"normal": [0, 1]}},
     "sweep spec: parameters.X_WS.rotation.deg[3]: X_WS.rotation.deg has 3"),
    ({"cameras.delay_frames": {"uniform": [0, 2]}}, "sweep spec: parameters.cameras.delay_frames: the field is a"),
    ({"X_WS.translation[3]": {"normal": [0, 1]}}, "sweep spec: parameters.X_WS.translation[3]: X_WS.translation has 3"),
    ({"X_WO.translation[0]": {"normal": [0, 1]}}, "sweep spec: parameters.X_WO.translation[0]: scenario 'pick-place"),
])
def test_parameters_must_name_scenario_fields_of_their_kind(parameter, message):
    spec = parse_spec({**yaml.safe_load(TINY), "parameters": parameter})
    with pytest.raises(SweepError) as e:
        base_scenarios(spec, scenario_texts(spec))
    assert str(e.value).startswith(message), str(e.value)


def test_trials_follow_from_their_index_alone(spec_file):
    spec = load_spec(spec_file)
    bases = base_scenarios(spec, scenario_texts(spec))
    trials = expand_trials(spec, bases)
    assert [dict(t.values)["X_WG_start.translation[0]"] for t in trials] == [0.3, 0.32, 3.0] * 2
    # a repeat shares its seed and random draws over the grid (common random numbers); repeats differ
    for a, b in ((0, 1), (1, 2), (3, 5)):
        assert trials[a].seed == trials[b].seed
        assert dict(trials[a].values)["inner_loop.v_max"] == dict(trials[b].values)["inner_loop.v_max"]
    assert trials[0].seed == trial_seed(0, 0) != trials[3].seed == trial_seed(0, 1)
    assert 0.1 <= dict(trials[3].values)["inner_loop.v_max"] <= 0.3
    # more trials extend the same sequence
    assert expand_trials(load_spec(spec_file, trials=9), bases)[:6] == trials
    # the offset is added to the base scenario's element, with full precision
    offset = dict(trials[3].values)["X_WS.translation[0]"]
    override = next(o for o in trials[3].overrides if o.startswith("X_WS.translation[0]="))
    assert yaml.safe_load(override.partition("=")[2]) == 0.45 + offset
    trial_scenario = apply_overrides(bases["pick-place-truth"], trials[3].overrides)
    assert list(trial_scenario.X_WS.translation) == [0.45 + offset, 0.06, 0.003]
    assert trials[3].overrides[0] == "cameras.enabled=false"
    assert trials[3].overrides[-1] == f"random_seed={trials[3].seed}"


def test_builtin_specs_fit_the_scenarios_that_exist():
    from eyehand.diagrams.scenario import builtin_scenarios

    specs = builtin_specs()
    assert {"calibration-robustness", "latency-fps", "placement-spread"} <= set(specs)
    for name in specs:
        spec = load_spec(name)
        assert len(spec.scenarios) * len(spec.parameters) > 0
        if all(s in builtin_scenarios() for s in spec.scenarios):
            base_scenarios(spec, scenario_texts(spec))  # every parameter names a field of every scenario
    assert len(load_spec("calibration-robustness").scenarios) == 5


def test_sweep_list_names_the_builtin_specs():
    out, err = eyehand_sweep("--list").communicate()
    assert [line.split()[0] for line in out.splitlines()[:len(builtin_specs())]] == list(builtin_specs())
    bench = subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", "bench", "sweep", "--help"],
                           capture_output=True, text=True)
    assert bench.returncode == 0 and "--trials" in bench.stdout


# ---------------------------------------------------------------------------------------- running sweeps


def test_failing_trial_is_recorded_not_dropped(reference, spec_file):
    out, rows = reference
    assert [r["trial"] for r in rows] == list(range(6))
    assert [r["status"] for r in rows] == ["ok", "ok", "error"] * 2
    for row in rows:
        if row["X_WG_start.translation[0]"] == 3.0:
            assert row["error"].startswith("ScenarioError: X_WG_start: no joint configuration of arm6 reaches")
            assert row["placement_error_mm"] is None
        else:
            assert row["error"] is None and row["sim_time_s"] == pytest.approx(0.25)
            assert row["final_phase"] == "approach" and row["success"] is False
    summary = summarize(read_results(out), load_spec(spec_file))
    assert [(s["X_WG_start.translation[0]"], s["trials"], s["failed"]) for s in summary] == [
        (0.3, 2, 0), (0.32, 2, 0), (3.0, 2, 2)]
    assert (out / "summary.csv").exists() and (out / "plot_X_WS.translation_0.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def dask_address():
    with local_dask_cluster(2) as cluster:
        yield cluster.scheduler_address


def test_one_and_two_workers_and_a_dask_cluster_give_the_same_table(reference, spec_file, dask_address, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec, tmp_path / "two", workers=2)
    assert deterministic(read_results(tmp_path / "two")) == reference[1]
    run_sweep(spec, tmp_path / "dask", scheduler=dask_address)
    assert deterministic(read_results(tmp_path / "dask")) == reference[1]


@pytest.mark.parametrize("engine", ["local", "dask"])
def test_a_trial_over_its_timeout_is_stopped_and_recorded(engine, dask_address, tmp_path):
    spec = parse_spec({**yaml.safe_load(TINY), "overrides": {"cameras.enabled": False, "t_max": 20},
                       "parameters": {}, "trials": 1, "timeout_s": 1.5})  # the whole pick and place: ~4 s
    outcome = run_sweep(spec, tmp_path, workers=1, scheduler=dask_address if engine == "dask" else None)
    (row,) = outcome.rows
    assert row["status"] == "error" and row["error"] == "TrialTimeout: ran longer than timeout_s = 1.5 s"
    assert row["placement_error_mm"] is None and 1.5 <= row["wall_s"] < 3


def test_a_folder_holding_a_sweep_is_only_resumed_with_its_own_spec(reference, spec_file):
    out = reference[0]
    with pytest.raises(SweepError, match="already holds a sweep; pass --resume"):
        run_sweep(load_spec(spec_file), out)
    other = parse_spec({**yaml.safe_load(TINY), "seed": 1})
    with pytest.raises(SweepError, match=r"holds a sweep with another spec \(seed differs\)"):
        run_sweep(other, out, resume=True)


def test_a_killed_sweep_resumes_to_the_same_table(reference, spec_file, tmp_path):
    out = tmp_path / "killed"
    process = eyehand_sweep(str(spec_file), "--out", str(out), "--workers", "1")
    wait_for_rows(out, 2, process)
    process.kill()  # SIGKILL: no clean-up at all
    process.communicate()
    before = {r["trial"] for r in journal_lines(out)}
    assert 2 <= len(before) < 6
    outcome = run_sweep(load_spec(spec_file), out, workers=1, resume=True)
    assert outcome.ran == 6 - len(before)  # only what was missing
    assert sorted(r["trial"] for r in journal_lines(out)) == list(range(6))  # no duplicates
    assert deterministic(read_results(out)) == reference[1]


def test_ctrl_c_stops_the_sweep_and_resume_finishes_it(reference, spec_file, tmp_path):
    out = tmp_path / "interrupted"
    # The sweep starts with Ctrl-C's default action, as from a terminal, whatever this process inherited: a
    # shell without job control starts its background jobs with SIGINT ignored, which a child keeps, and
    # Python then installs no KeyboardInterrupt handler.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        process = eyehand_sweep(str(spec_file), "--out", str(out), "--workers", "2", start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    wait_for_rows(out, 1, process)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in its terminal does: the whole process group
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    partial = deterministic(read_results(out))
    assert f"interrupted with {len(partial)} of 6 trials done" in err and "with --resume to finish it" in err
    assert 1 <= len(partial) < 6 and all(row in reference[1] for row in partial)
    resumed = eyehand_sweep(str(spec_file), "--out", str(out), "--workers", "2", "--resume")
    stdout, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 1, err  # two trials raised
    assert f"{6 - len(partial)} run now, 2 raised" in stdout
    assert "eyehand: error: 2 of 6 trials raised (status error, not a task that failed): 2 ScenarioError" in err
    assert deterministic(read_results(out)) == reference[1]


def test_the_trial_of_a_killed_worker_is_run_again(reference, spec_file, tmp_path):
    out = tmp_path / "worker-killed"
    process = eyehand_sweep(str(spec_file), "--out", str(out), "--workers", "1")
    wait_for_rows(out, 1, process)
    workers = [p for p in psutil.Process(process.pid).children() if "_worker_main" in " ".join(p.cmdline())]
    assert len(workers) == 1
    workers[0].kill()
    _, err = process.communicate(timeout=120)
    assert process.returncode == 1, err  # the two trials that raise, not the killed worker's: it ran again
    assert deterministic(read_results(out)) == reference[1]


def test_a_value_the_scenario_refuses_stops_the_sweep_before_any_trial(tmp_path):
    # t_max -1 passes the spec's check (a number for a number field) but not the scenario's: before this was
    # checked up front, each such trial was run and recorded as an error, and the sweep exited 0.
    spec = parse_spec({**yaml.safe_load(TINY), "parameters": {"t_max": {"grid": [0.25, -1]}}})
    with pytest.raises(SweepError, match=r"^sweep spec: parameters: trial 1 \(pick-place-truth; t_max=-1\): "
                                         r"t_max: must be > 0 \(got -1.0\)"):
        run_sweep(spec, tmp_path / "refused", workers=1)
    assert not (tmp_path / "refused").exists()


def test_cli_refuses_such_a_spec_with_exit_code_2(tmp_path):
    spec = tmp_path / "refused.yaml"
    spec.write_text(TINY.replace("X_WG_start.translation[0]: {grid: [0.3, 0.32, 3.0]}", "t_max: {grid: [0.25, -1]}"))
    _, err = (process := eyehand_sweep(str(spec), "--out", str(tmp_path / "out"))).communicate(timeout=120)
    assert process.returncode == 2 and err.startswith("eyehand: error: sweep spec: parameters: trial 1"), err
    assert not (tmp_path / "out").exists()


def test_a_pose_angle_is_a_parameter(tmp_path):
    # The shell's yaw swept about its nominal: each trial's scenario holds the drawn yaw, and runs. This failed
    # in every trial before (the spec's check passed, the override did not).
    spec = parse_spec({**yaml.safe_load(TINY), "overrides": {"cameras.enabled": False, "t_max": 0.05},
                       "parameters": {"X_WS.rotation.deg[2]": {"uniform": [-15, 15], "offset": True}}, "trials": 2})
    bases = base_scenarios(spec, scenario_texts(spec))
    for t in expand_trials(spec, bases):
        yaw = dict(t.values)["X_WS.rotation.deg[2]"]
        assert list(apply_overrides(bases["pick-place-truth"], t.overrides).X_WS.rotation.value.deg) == [0, 0, 8 + yaw]
    outcome = run_sweep(spec, tmp_path / "yaw", workers=1)
    assert [r["status"] for r in outcome.rows] == ["ok", "ok"], outcome.rows


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Debian xvfb is installed by `make test`")
def test_gl_trials_get_a_virtual_display(tmp_path, monkeypatch):
    # RenderEngineGl needs an X display: without one, each GL trial raised. The sweep now starts an Xvfb server
    # for its workers (and removes it at the end); VTK trials render through EGL either way.
    monkeypatch.delenv("DISPLAY", raising=False)
    spec = parse_spec({**yaml.safe_load(TINY), "overrides": {"t_max": 0.1},
                       "parameters": {"cameras.renderer": {"grid": ["vtk", "gl"]}}, "trials": 2,
                       "metrics": ["renderer", "sim_time_s"]})
    outcome = run_sweep(spec, tmp_path / "gl", workers=1)
    assert [(r["status"], r["renderer"]) for r in outcome.rows] == [("ok", "vtk"), ("ok", "gl")], outcome.rows
    assert "DISPLAY" not in os.environ


def test_the_generalisation_spec_shortened_places_the_shell_in_every_closed_loop(tmp_path):
    # The built-in generalisation spec cut to its first repeat of the closed loops (one trial each: every
    # scenario sees the same random placements, yaws, calibration errors and renderer), with the scenarios'
    # own physics: test_assembly's shortcuts (the weld, a 2 ms plant step) move this repeat's placements by
    # 0.1-2 mm (eye-to-hand 2.2 mm and 1.8 deg with the weld at 2 ms, eye-in-hand 0.27 mm with the force at
    # 2 ms), more than the bounds leave. Each loop succeeds by its own bound (its scenario's success field:
    # 0.5 mm / 0.5 deg eye-to-hand, 0.2 mm / 0.2 deg eye-in-hand). The full spec's figures are
    # docs/results.md's.
    data = yaml.safe_load(builtin_specs()["generalisation"].read_text())
    closed_loops = ["assembly-ibvs-eye-to-hand", "assembly-ibvs-eye-in-hand", "assembly-pbvs-pi"]
    data.update(scenarios=closed_loops, trials=3)
    outcome = run_sweep(parse_spec(data, base_dir=builtin_specs()["generalisation"].parent), tmp_path / "g",
                        workers=2)
    rows = {r["scenario"]: r for r in outcome.rows}
    assert set(rows) == set(closed_loops)
    for name, row in rows.items():
        assert row["status"] == "ok" and row["success"], (name, row["failure"], row["placement_error_mm"])
