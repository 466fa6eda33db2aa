"""The visual loops' linear models (PBVS-PI, the IBVS place servo), built from the project's own InnerLoop, arm
and discrete plant at the goal, against simulations of their Diagrams."""

import json

import numpy as np
import pytest

from eyehand.diagrams.analysis import (
    PLACE_SERVO_LIMIT_PX,
    first_place_hover,
    ibvs_loop_model,
    is_stable,
    pbvs_loop_model,
    simulate_pbvs_error,
    simulate_place_servo_error,
)
from eyehand.diagrams.scenario import load_scenario
from eyehand.vision.servo.stability import ideal_critical_gain


@pytest.fixture(scope="module")
def model():
    return pbvs_loop_model(load_scenario("seed001-pbvs"))


def test_the_arm_model_is_the_inner_loop_around_the_goal(model):
    # x = [q; v; q_ref] of the 7-DOF arm: the computed-torque poles at -sqrt(kp) = -30 (double, per joint), the
    # null-space pull at -k_null = -2, and six integrators (the reference integrates the commanded twist).
    eig = np.sort(np.linalg.eigvals(model.A).real)
    np.testing.assert_allclose(eig[:14], -30.0, atol=1e-3)
    assert eig[14] == pytest.approx(-2.0, abs=1e-3)
    np.testing.assert_allclose(eig[15:], 0.0, atol=1e-4)  # central differences: about 1e-5 of the -30s


def test_predicted_boundary_falls_with_delay_and_the_scenario_gain_is_inside(model):
    # The critical Kp (Ki / Kp fixed) for 0..3 frames of delay decreases, stays within 30 % of the ideal limit
    # 2 sin(pi / (2 (2d + 1))) / T (the inner loop and the 2 ms latency move it), and the scenario's Kp = 1.5
    # is well inside.
    gains = [model.critical_gain(d) for d in range(4)]
    assert all(b < a for a, b in zip(gains, gains[1:], strict=False))
    for d, g in enumerate(gains):
        assert g == pytest.approx(ideal_critical_gain(model.T, d), rel=0.3)
    assert np.max(np.abs(model.eigenvalues())) < 1.0


@pytest.mark.parametrize("delay", [0, 1])
def test_the_model_predicts_where_the_simulated_loop_turns_unstable(delay):
    # Fed the target's exact pose at the capture instants, delayed like the camera (make_pbvs_diagram(
    # exact_feedback=True): the estimate's noise out of the loop), the full Diagram's loop (the discrete plant,
    # the InnerLoop, the controller, 20 Hz) is stable 10 % below the predicted critical Kp and unstable 10 % above
    # it, with 0 and with 1 frame of delay (predicted 42.9 and 15.4; `eyehand analyze stability seed001-pbvs`
    # bisects the simulated boundary to 40.9 and 14.2; the acceptance band is 10 %).
    scenario = load_scenario("seed001-pbvs", [f"cameras.delay_frames={delay}"])
    predicted = pbvs_loop_model(scenario).critical_gain()
    assert is_stable(simulate_pbvs_error(scenario, 0.9 * predicted, t_end=2.5, exact_feedback=True))
    assert not is_stable(simulate_pbvs_error(scenario, 1.1 * predicted, t_end=2.5, exact_feedback=True))


def test_analyze_stability_writes_the_rows(tmp_path, capsys):
    from eyehand.diagrams.cli import main

    assert main(["analyze", "stability", "seed001-pbvs", "--out", str(tmp_path), "--no-simulation"]) == 0
    rows = json.loads((tmp_path / "report.json").read_text())["rows"]
    assert [r["delay_frames"] for r in rows] == [0, 1, 2, 3]
    assert all(r["predicted_critical_gain"] > 0 and r["simulated_critical_gain"] is None for r in rows)
    assert main(["analyze", "stability", "assembly-look-then-move", "--out", str(tmp_path), "--no-simulation"]) == 2
    assert "pbvs_track" in capsys.readouterr().err


def test_ibvs_place_servo_model():
    # The place servo of assembly-ibvs-eye-to-hand (staged, interaction at s*): its gain k = 3 is well inside,
    # and the boundary falls with delay within 30 % of the ideal limit (measured 36.4, 14.7, 10.2, 7.9 /s).
    model = ibvs_loop_model(load_scenario("assembly-ibvs-eye-to-hand"))
    assert model.C.shape[0] == 16 and np.max(np.abs(model.eigenvalues())) < 1.0
    gains = [model.critical_gain(d) for d in range(4)]
    assert all(b < a for a, b in zip(gains, gains[1:], strict=False))
    for d, g in enumerate(gains):
        assert g == pytest.approx(ideal_critical_gain(model.T, d), rel=0.3)


@pytest.mark.parametrize("delay", [0, 1])
def test_the_place_servo_model_predicts_where_its_simulated_loop_turns_unstable(delay):
    # The place servo's Diagram (discrete plant, InnerLoop, the IbvsController) on exact mark features sampled at
    # the captures and delayed like the camera, at its first goal: stable 10 % below the predicted critical k,
    # unstable 10 % above it (predicted 36.4 and 14.7 /s; bisection on simulation gives 37.0 and 15.4). Without
    # the plant's 1 ms step in the model (a continuous arm: 45.8 and 16.1) the first check fails at d = 0.
    scenario = load_scenario("assembly-ibvs-eye-to-hand", [f"cameras.delay_frames={delay}"])
    model = ibvs_loop_model(scenario, hover_m=first_place_hover(scenario))
    assert model.step is not None and model.step[2] == scenario.plant_time_step
    predicted = model.critical_gain()
    assert is_stable(simulate_place_servo_error(scenario, 0.9 * predicted), limit=PLACE_SERVO_LIMIT_PX)
    assert not is_stable(simulate_place_servo_error(scenario, 1.1 * predicted), limit=PLACE_SERVO_LIMIT_PX)
