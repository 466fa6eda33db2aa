"""The PBVS-PI loop's linear model, built from the project's own InnerLoop and arm at the goal."""

import numpy as np
import pytest

from eyehand.diagrams.analysis import is_stable, pbvs_loop_model, simulate_pbvs_error
from eyehand.diagrams.scenario import load_scenario
from eyehand.vision.stability import ideal_critical_gain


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


def test_the_model_predicts_where_the_simulated_loop_turns_unstable():
    # Fed the target's exact pose (make_pbvs_diagram(exact_feedback=True): no estimate noise, no camera delay),
    # the full Diagram's loop (the discrete plant, the InnerLoop, the controller) is stable 10 % below the
    # predicted critical Kp and unstable 10 % above it (measured: stable at 48, unstable at 52, predicted 50.4).
    scenario = load_scenario("seed001-pbvs")
    predicted = pbvs_loop_model(scenario, exact_feedback=True).critical_gain()
    assert is_stable(simulate_pbvs_error(scenario, 0.9 * predicted, t_end=2.5, exact_feedback=True))
    assert not is_stable(simulate_pbvs_error(scenario, 1.1 * predicted, t_end=2.5, exact_feedback=True))
