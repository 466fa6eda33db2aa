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
# # Stability of the binocular IBVS place servo, from the project's own Diagram
#
# `eyehand.diagrams.analysis.ibvs_loop_model` takes the `assembly-ibvs-eye-to-hand` scenario's place servo at
# its goal (the carried shell over its seat): the arm and InnerLoop at that configuration, stepped as the cell's
# discrete plant steps them (1 ms, SAP, the inner loop's reference by explicit Euler), the four servo marks in
# both cameras against the tool's pose, and the IbvsController's law (u = -k L+ e, the staged scheme's second
# stage, interaction matrix at the desired features) differentiated there and mapped to the tool through the
# believed X_WL; sampled at the camera period with the 2 ms latency and d frames of camera delay. Below: the
# eigenvalues against k, the critical k against frame rate and delay beside the ideal limit
# 2 sin(pi / (2 (2d + 1))) / T, the stable region in the (k, delay) plane, the staged scheme against the
# stacked one, what the plant's step costs, and the place servo's Diagram (`make_place_servo_diagram`: the
# discrete plant, the InnerLoop, the IbvsController on exact features sampled and delayed like the camera)
# just inside and just outside the predicted boundary.
# In the test suite this runs with `EYEHAND_TEST_MODE=1` (fewer points).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from eyehand.diagrams.analysis import (
    PLACE_SERVO_LIMIT_PX,
    critical_gains_by_rate,
    first_place_hover,
    ibvs_loop_model,
    is_stable,
    plot_eigenvalues,
    simulate_place_servo_error,
)
from eyehand.diagrams.scenario import apply_overrides, load_scenario
from eyehand.vision.servo.stability import spectral_radius

TEST = os.environ.get("EYEHAND_TEST_MODE") == "1"
scenario = load_scenario("assembly-ibvs-eye-to-hand")
model = ibvs_loop_model(scenario)
print(f"T = {model.T} s, scenario k = {model.gain} /s, spectral radius there {spectral_radius(model.matrix()):.3f}")

# %% [markdown]
# ## Eigenvalues against k, for 0, 1 and 2 frames of delay

# %%
fig = plot_eigenvalues(model, np.linspace(1.0, 60.0, 10 if TEST else 60), gain_name="k")

# %% [markdown]
# ## Critical k against frame rate and delay

# %%
rates = (10.0, 20.0) if TEST else (10.0, 20.0, 30.0)
table, fig = critical_gains_by_rate(scenario, ibvs_loop_model, rates, gain_name="k")

# %% [markdown]
# ## The stable region in the (k, delay) plane at 20 Hz

# %%
ks = np.linspace(1.0, 50.0, 10 if TEST else 50)
delays = range(4)
rho = np.array([[spectral_radius(model.matrix(k, d)) for k in ks] for d in delays])
fig, ax = plt.subplots(figsize=(7, 3.5))
cs = ax.pcolormesh(ks, np.arange(4), np.minimum(rho, 1.5), cmap="RdYlGn_r", vmin=0.5, vmax=1.5, shading="nearest")
ax.contour(ks, np.arange(4), rho, levels=[1.0], colors="k")
ax.plot(model.gain, scenario.cameras.delay_frames, "k*", ms=10)
ax.set_xlabel("k (1/s)")
ax.set_ylabel("camera delay (frames)")
ax.set_title("spectral radius (black: 1; star: the scenario)")
fig.colorbar(cs, ax=ax)

# %% [markdown]
# ## Staged (seed 000) against stacked

# %%
stacked = ibvs_loop_model(apply_overrides(scenario, ["ibvs.scheme=stacked"]))
for d in (0, 1):
    print(f"d = {d}: critical k staged {model.critical_gain(d):.2f}, stacked {stacked.critical_gain(d):.2f} /s")

# %% [markdown]
# ## What the plant's 1 ms step costs
#
# The same loop with the arm as a continuous system (the held twist integrated exactly over T) predicts a
# boundary about 25 % higher at d = 0: a 1 ms plant step is 2 % of the camera period, yet near z = -1 the
# computed-torque loop's phase lag at that step moves the boundary that much. The simulations below agree with
# the stepped model.

# %%
continuous = ibvs_loop_model(scenario)
continuous.step = None
for d in (0, 1):
    print(f"d = {d}: critical k with the 1 ms plant {model.critical_gain(d):.2f}, continuous arm "
          f"{continuous.critical_gain(d):.2f} /s")

# %% [markdown]
# ## The place servo's Diagram just inside and just outside the predicted boundary
#
# Exact features (the marks projected into both true cameras) keep the feature noise out of the loop, which
# near the boundary would otherwise hide it under its own growth; the servo starts 0.05 mm from its first goal
# (the hover before the probe), clear of the twist's 5 cm/s saturation.

# %%
first = ibvs_loop_model(scenario, hover_m=first_place_hover(scenario))
t_end = 1.5 if TEST else 3.0
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, d in zip(axes, (0, 1), strict=True):
    s_d = apply_overrides(scenario, [f"cameras.delay_frames={d}"])
    critical = first.critical_gain(d)
    for factor in (0.8, 1.2):
        errors = simulate_place_servo_error(s_d, factor * critical, t_end=t_end)
        stable = is_stable(errors, limit=PLACE_SERVO_LIMIT_PX)
        ax.semilogy(first.T * np.arange(1, len(errors) + 1), np.maximum(errors, 1e-6),
                    label=f"k = {factor:.1f} x {critical:.1f} ({'stable' if stable else 'unstable'})")
        print(f"d = {d}, k = {factor * critical:.1f}: {'stable' if stable else 'unstable'}")
        assert stable == (factor < 1), "the simulation disagrees with the predicted boundary"
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mark error (px, norm of the tasks' RMS)")
    ax.set_title(f"d = {d} frames")
    ax.legend()
