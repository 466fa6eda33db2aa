"""The sampled-data model in the ideal limit: the analytic contraction and stability boundaries, to 1e-6."""

import numpy as np
import pytest

from eyehand.vision.servo.stability import (
    StabilityError,
    closed_loop_matrix,
    critical_gain,
    ideal_critical_gain,
    ideal_loop_eigenvalues,
    spectral_radius,
    stepped_discretize,
    zoh_discretize,
)

T = 0.05  # 20 Hz


def _ideal(k, d, tau=0.0, n=1):
    """x' = u (a perfect inner loop), e = x (an exact interaction matrix), u = -k e."""
    Phi, G0, G1 = zoh_discretize(np.zeros((n, n)), np.eye(n), T, tau)
    return closed_loop_matrix(Phi, G0, G1, np.eye(n), -k * np.eye(n), d)


def test_error_contracts_by_one_minus_kT_per_sample():
    for k in (1.0, 5.0, 30.0):
        np.testing.assert_allclose(np.linalg.eigvals(_ideal(k, 0)), [1 - k * T], atol=1e-12)


@pytest.mark.parametrize("d, boundary", [(0, 2.0), (1, 1.0), (2, 0.618034), (3, 0.445042)])
def test_delay_boundary_is_2_sin_pi_over_2_2d_plus_1(d, boundary):
    assert ideal_critical_gain(T, d) * T == pytest.approx(boundary, abs=1e-6)
    k = critical_gain(lambda g: _ideal(g, d), low=1e-3, high=100.0)
    assert k * T == pytest.approx(2 * np.sin(np.pi / (2 * (2 * d + 1))), abs=1e-6)
    # The model's eigenvalues are the roots of z^(d+1) - z^d + kT (and d zeros... none here: no other state).
    kT = 0.3
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(_ideal(kT / T, d))),
                               np.sort_complex(ideal_loop_eigenvalues(kT, d)), atol=1e-9)


def test_a_latency_inside_the_period_matches_its_closed_form():
    # The twist from the image at t_k starts tau later: x_{k+1} = x_k - k ((T - tau) x_k + tau x_{k-1}), whose
    # root crosses z = -1 at k = 2 / (T - 2 tau) (a small latency moves that crossing out, for an integrator).
    for tau in (0.002, 0.01):
        k = critical_gain(lambda g, tau=tau: _ideal(g, 0, tau), low=1e-3, high=200.0)
        assert k == pytest.approx(2 / (T - 2 * tau), rel=1e-6)


def test_pi_controller_state_is_in_the_loop():
    # u = -(Kp e + Ki (z + T e)), z += T e (seed 001's PI as the project runs it), one frame of delay: a small
    # Ki keeps the proportional loop stable, a large one destabilises it.
    Phi, G0, G1 = zoh_discretize(np.zeros((1, 1)), np.eye(1), T)
    for Ki, stable in ((2.0, True), (400.0, False)):
        M = closed_loop_matrix(Phi, G0, G1, np.eye(1), ([[1.0]], [[T]], [[-Ki]], [[-(5.0 + Ki * T)]]), 1)
        assert M.shape == (3, 3) and (spectral_radius(M) < 1) == stable


def test_a_discrete_plant_stepped_over_the_period_matches_the_continuous_hold():
    """F = e^{A h}, G = int e^{A s} ds B stepped 50 times with the switch after 4 steps is the exact hold over
    T with tau = 4 h: the same (Phi, Gamma0, Gamma1) to rounding (1e-9)."""
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(4, 4)) - 3 * np.eye(4), rng.normal(size=(4, 2))
    h, tau = 0.001, 0.004
    F, G, _ = zoh_discretize(A, B, h)
    for stepped, exact in zip(stepped_discretize(F, G, h, T, tau), zoh_discretize(A, B, T, tau), strict=True):
        np.testing.assert_allclose(stepped, exact, atol=1e-9)


def test_bad_inputs_are_named():
    with pytest.raises(StabilityError, match="tau: must be a whole number"):
        stepped_discretize(np.eye(1), np.eye(1), 0.001, T, tau=0.0025)
    with pytest.raises(StabilityError, match="T"):
        ideal_critical_gain(0.0, 1)
    with pytest.raises(StabilityError, match="d"):
        ideal_critical_gain(T, -1)
    with pytest.raises(StabilityError, match="tau"):
        zoh_discretize(np.zeros((1, 1)), np.eye(1), T, tau=T)
    with pytest.raises(StabilityError, match="high"):
        critical_gain(lambda g: _ideal(g, 0), low=1e-3, high=1.0)
