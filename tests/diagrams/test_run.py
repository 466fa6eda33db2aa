"""Whole runs of pick-place-truth: physical success in both suction modes and on both arms, the report,
determinism, the failure phase, and the Meshcat replay drawn by headless Chromium."""

import dataclasses as dc
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import builtin_scenarios, load_scenario

# The bounds for a ground-truth pick and place: the shell seated within 0.5 mm and 0.5 deg of its
# nominal seat, and it moves at most 1 mm in the cup while carried (measured here: about 0.1 mm / 0.02 deg
# in the force mode, 0.03 mm in the weld mode).
PLACE_MM, PLACE_DEG, SLIP_MM = 0.5, 0.5, 1.0
REPORT_KEYS = {"scenario", "seed", "sim_time_s", "wall_time_s", "real_time_factor", "cpu_time_s", "plant_time_step_s",
               "renderer", "success", "placement_error_mm", "placement_error_deg", "max_slip_mm", "phases"}


def _no_cameras(name, **changes):
    scenario = load_scenario(name)
    return dc.replace(scenario, cameras=dc.replace(scenario.cameras, enabled=False), **changes)


@pytest.fixture(scope="module")
def default_report():
    # The scenario's own configuration: weld suction mode, 2 ms plant.
    return run_scenario(_no_cameras("pick-place-truth"), name="pick-place-truth")


def test_default_configuration_places_the_shell(default_report):
    r = default_report
    assert REPORT_KEYS <= set(r)
    assert r["success"] and r["final_phase"] == "done"
    assert r["placement_error_mm"] <= PLACE_MM and r["placement_error_deg"] <= PLACE_DEG
    assert r["max_slip_mm"] <= SLIP_MM
    names = [p["name"] for p in r["phases"]]
    assert names == ["look", "approach", "descend", "seal", "lift", "transfer", "align", "place", "release",
                     "retreat", "done"]
    starts = [p["start_s"] for p in r["phases"]]
    assert starts == sorted(starts) and starts[0] == 0.0


@pytest.mark.parametrize("name, mode, step", [
    ("pick-place-truth", "force", 0.001),  # the physical suction force, which holds the shell by friction
    ("pick-place-truth-pa10", "force", 0.001),
    ("pick-place-truth-pa10", "weld", 0.002),
])
def test_force_mode_and_the_seven_dof_arm(name, mode, step):
    r = run_scenario(_no_cameras(name, suction_mode=mode, plant_time_step=step), name=name)
    assert r["success"], r
    assert r["placement_error_mm"] <= PLACE_MM and r["placement_error_deg"] <= PLACE_DEG
    assert r["max_slip_mm"] <= SLIP_MM


def test_same_seed_same_numbers(default_report):
    again = run_scenario(_no_cameras("pick-place-truth"), name="pick-place-truth")
    for key in ("sim_time_s", "placement_error_mm", "placement_error_deg", "max_slip_mm", "phases", "success"):
        assert again[key] == default_report[key], key


def test_the_replay_changes_no_number(default_report, tmp_path):
    # The replay is drawn after the run from recorded positions: a visualizer in the simulated diagram ended the
    # continuous inner loop's integrator steps at its own publish times (1/64 s) and moved the placement.
    from pydrake.geometry import Meshcat

    drawn = run_scenario(_no_cameras("pick-place-truth"), name="pick-place-truth", out=tmp_path, meshcat=Meshcat())
    for key in ("sim_time_s", "placement_error_mm", "placement_error_deg", "max_slip_mm", "phases", "success"):
        assert drawn[key] == default_report[key], key
    assert (tmp_path / "replay.html").stat().st_size > 10_000


def test_watching_live_changes_no_number(default_report):
    # --meshcat draws each recorded frame as the run goes, from a cell of its own: the simulated diagram and its
    # numbers are those of the run without it.
    from eyehand.diagrams.cli import _meshcat

    live = run_scenario(_no_cameras("pick-place-truth"), name="pick-place-truth", meshcat=_meshcat(), live=True)
    for key in ("placement_error_mm", "placement_error_deg", "max_slip_mm", "phases", "success"):
        assert live[key] == default_report[key], key


def test_fast_transfer_does_not_slip():
    # Twice the default tool speed limits (0.5 m/s, 2 rad/s) with the physical suction force: the shell still
    # moves less than 1 mm in the cup, and is seated within the bounds.
    scenario = _no_cameras("pick-place-truth", suction_mode="force", plant_time_step=0.001)
    scenario = dc.replace(scenario, inner_loop=dc.replace(scenario.inner_loop, v_max=0.5, w_max=2.0))
    r = run_scenario(scenario, name="fast")
    assert r["success"], r
    assert r["max_slip_mm"] <= SLIP_MM


def test_timeout_moves_to_the_failure_phase():
    # The shell 0.1 m beyond the arm's reach along x: the approach cannot finish and times out after 1 s.
    scenario = _no_cameras("pick-place-truth")
    from pydrake.common.schema import Transform

    scenario = dc.replace(scenario, X_WS=Transform(translation=[1.2, 0.0, 0.003]),
                          supervisor=dc.replace(scenario.supervisor, timeout=1.0))
    r = run_scenario(scenario, name="unreachable")
    assert not r["success"] and r["final_phase"] == "failed"
    assert "approach timed out" in r["failure"]
    assert [p["name"] for p in r["phases"]] == ["look", "approach", "failed"]
    assert r["phases"][2]["start_s"] == pytest.approx(0.1 + 1.0, abs=0.02)  # the look, then the approach's 1 s


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian chromium is installed by `make test`")
def test_cli_run_writes_report_plots_and_a_replay_that_chromium_draws(tmp_path):
    scenario = tmp_path / "short.yaml"
    # pick-place-truth without cameras, cut at 1 s (the approach): enough to record a replay.
    text = builtin_scenarios()["pick-place-truth"].read_text()
    scenario.write_text(text.replace("cameras:\n", "t_max: 1.0\ncameras:\n  enabled: false\n"))
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", "run", str(scenario), "--out", str(out)],
                            capture_output=True, text=True, timeout=600)
    # The task cannot end in 1 s: the run says so, in the report and by its exit code (1: ran, did not succeed).
    assert result.returncode == 1, result.stderr
    report = json.loads((out / "report.json").read_text())
    assert REPORT_KEYS <= set(report) and report["sim_time_s"] == pytest.approx(1.0)
    assert not report["success"] and report["failure"] == "t_max (1 s) reached in phase approach"
    assert "did not succeed: t_max (1 s) reached in phase approach" in result.stdout
    assert "Meshcat listening" not in result.stdout + result.stderr  # the replay's server is not a live viewer
    assert (out / "plots.png").stat().st_size > 10_000
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and "http://" not in html.split("<script")[0]  # self-contained
    shot = tmp_path / "shot.png"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                    "--use-angle=swiftshader", "--disable-background-networking", "--disable-component-update",
                    "--disable-sync", "--no-first-run", "--disable-quic", f"--user-data-dir={tmp_path / 'profile'}",
                    "--window-size=800,600", "--virtual-time-budget=8000", f"--screenshot={shot}",
                    (out / "replay.html").as_uri()], capture_output=True, timeout=180, check=True)
    import cv2

    image = cv2.imread(str(shot))[..., ::-1].astype(int)
    # The scene is drawn: the arm's orange links (diffuse 0.93 0.45 0.05 in arm6.sdf) cover hundreds of pixels;
    # Meshcat's empty scene (grey background and grid) has none.
    orange = (image[..., 0] > 180) & (image[..., 1] > 60) & (image[..., 1] < 150) & (image[..., 2] < 80)
    assert orange.sum() > 300, orange.sum()
    assert np.ptp(image) > 100


def test_the_phase_log_notes_where_the_servo_went_on_unseen():
    from eyehand.diagrams.run import _phase_log

    log = [("approach", 0.0), ("descend", 9.5), ("seal", 10.2)]
    phases = _phase_log(log, [[4.25, 6.0], [9.6, None]], t_end=10.0)
    assert [p["name"] for p in phases] == ["approach", "descend", "seal"]
    assert phases[0]["notes"] == ["4.25-6.00 s: features hidden; the servo went on towards the goal kept from its "
                                  "last measurement (in a fixed frame)"]
    assert phases[1]["notes"][0].startswith("9.60-10.00 s: features hidden") and "notes" not in phases[2]
