# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Stability of seed 001's PI position-based loop, from the project's own Diagram
#
# `eyehand.diagrams.analysis.pbvs_loop_model` linearises the project's InnerLoop and arm at the goal of the
# `seed001-pbvs` scenario, discretises them over the camera period with the zero-order hold and the 2 ms latency,
# and closes the loop with the `PbvsPiLaw` as the `VisualServoController` runs it (Kp, Ki; eq 12 to the tool) and
# the camera's delay of d frames. Below: the eigenvalues against the gain, the critical gain against frame rate and
# delay, the stability region in the (Kp, Ki) plane, what the integrator buys under a moving target, and a
# simulation of the full Diagram just inside and just outside the predicted boundary. In the test suite this runs
# with `EYEHAND_TEST_MODE=1` (fewer points, shorter simulations).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from eyehand.diagrams.analysis import (
    critical_gains_by_rate,
    is_stable,
    pbvs_loop_model,
    plot_eigenvalues,
    simulate_pbvs_error,
)
from eyehand.diagrams.scenario import apply_overrides, load_scenario
from eyehand.vision.servo.stability import closed_loop_matrix, spectral_radius, zoh_discretize

TEST = os.environ.get("EYEHAND_TEST_MODE") == "1"
scenario = load_scenario("seed001-pbvs")
model = pbvs_loop_model(scenario)
print(f"T = {model.T} s, scenario Kp = {model.gain}, Ki = {scenario.pbvs_ki}")

# %% [markdown]
# ## Eigenvalues against Kp (Ki / Kp fixed), for 0, 1 and 2 frames of delay

# %%
fig = plot_eigenvalues(model, np.linspace(1.0, 60.0, 12 if TEST else 60), gain_name="Kp")

# %% [markdown]
# ## Critical gain against frame rate and delay, beside the ideal limit 2 sin(pi / (2 (2d + 1))) / T

# %%
rates = (10.0, 20.0) if TEST else (10.0, 20.0, 30.0)
table, fig = critical_gains_by_rate(scenario, pbvs_loop_model, rates, gain_name="Kp")

# %% [markdown]
# ## The stability region in the (Kp, Ki) plane at 20 Hz (spectral radius below 1), for d = 0 and 1

# %%
kp_grid = np.linspace(0.5, 50.0, 10 if TEST else 40)
ki_grid = np.linspace(0.0, 200.0, 8 if TEST else 40)


ratio = scenario.pbvs_ki / scenario.pbvs_kp
M = model.controller_of_gain(1.0)[3] / (1.0 + ratio * model.T)  # eq 12 at the goal: camera twist to tool twist
Phi, G0, G1 = zoh_discretize(model.A, model.B, model.T, model.tau)


def radius(kp, ki, d):
    """Spectral radius of the loop with the PI gains (Kp, Ki) and d frames of delay."""
    pi = (np.eye(6), model.T * np.eye(6), M * ki, M * (kp + ki * model.T))
    return spectral_radius(closed_loop_matrix(Phi, G0, G1, model.C, pi, d))


fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, d in zip(axes, (0, 1), strict=True):
    rho = np.array([[radius(kp, ki, d) for kp in kp_grid] for ki in ki_grid])
    cs = ax.contourf(kp_grid, ki_grid, np.minimum(rho, 1.5), levels=np.linspace(0.5, 1.5, 11), cmap="RdYlGn_r")
    ax.contour(kp_grid, ki_grid, rho, levels=[1.0], colors="k")
    ax.plot(scenario.pbvs_kp, scenario.pbvs_ki, "k*", ms=10)
    ax.set_xlabel("Kp (1/s)")
    ax.set_ylabel("Ki (1/s^2)")
    ax.set_title(f"spectral radius, d = {d} (black: 1; star: the scenario)")
    fig.colorbar(cs, ax=ax)
fig.tight_layout()

# %% [markdown]
# ## What the integrator buys under a moving target
#
# The camera integrates its twist, so proportional control alone follows a target moving at constant speed V
# with a lag of V / Kp; with the integral the lag goes to zero (a type-2 loop) and a constant acceleration a
# leaves a lag of a / Ki. The price is margin: the critical Kp falls as Ki / Kp grows.

# %%
ratios = np.linspace(0.0, 2.0, 5 if TEST else 21)
margins = []
for r in ratios:
    m = pbvs_loop_model(apply_overrides(scenario, [f"pbvs_ki={max(r, 1e-9) * scenario.pbvs_kp}"]))
    margins.append(m.critical_gain(1))
V, a = 0.05, 0.2  # a hand-like target motion: 5 cm/s, 0.2 m/s^2
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(ratios, margins, "o-")
ax.set_xlabel("Ki / Kp (1/s)")
ax.set_ylabel("critical Kp with 1 frame of delay (1/s)")
ax2 = ax.twinx()
ax2.plot(ratios[1:], [1e3 * a / (r * scenario.pbvs_kp) for r in ratios[1:]], "r--")
ax2.set_ylabel("lag under 0.2 m/s^2 at the scenario's Kp (mm)", color="r")
print(f"P only at Kp = {scenario.pbvs_kp}: a 5 cm/s target is followed {1e3 * V / scenario.pbvs_kp:.1f} mm behind")

# %% [markdown]
# ## The full Diagram just inside and just outside the predicted boundary (d = 0)
#
# The simulation reads the target's exact pose at the capture instants (`exact_feedback`): the planar pose
# estimate's 0.2-0.3 deg tilt noise, amplified by the lightly damped mode near the boundary, would otherwise
# hide the boundary under its own growth.

# %%
critical = model.critical_gain(0)
t_end = 1.5 if TEST else 3.0
fig, ax = plt.subplots(figsize=(7, 4))
for factor in (0.8, 1.2):
    errors = simulate_pbvs_error(scenario, factor * critical, t_end=t_end, exact_feedback=True)
    stable = is_stable(errors)
    ax.semilogy(model.T * np.arange(1, len(errors) + 1), 1e3 * np.maximum(errors, 1e-6),
                label=f"Kp = {factor:.1f} x {critical:.1f} ({'stable' if stable else 'unstable'})")
    print(f"Kp = {factor * critical:.1f}: {'stable' if stable else 'unstable'}")
    assert stable == (factor < 1), "the simulation disagrees with the predicted boundary"
ax.set_xlabel("time (s)")
ax.set_ylabel("target pose error (mm, with 0.1 m x rad)")
ax.legend()
