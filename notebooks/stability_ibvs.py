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
# its goal (the carried shell 2 mm over its seat): the arm and InnerLoop linearised at that configuration, the
# four servo marks in both cameras against the tool's pose, and the IbvsController's law (u = -k L+ e, the
# staged scheme's second stage, interaction matrix at the desired features) differentiated there and mapped to
# the tool through the believed X_WL; sampled at the camera period with the 2 ms latency and d frames of
# camera delay. Below: the eigenvalues against k, the critical k against frame rate and delay beside the ideal
# limit 2 sin(pi / (2 (2d + 1))) / T, the stable region in the (k, delay) plane, and the staged scheme against
# the stacked one. A simulation of the full assembly at the boundary is not here yet: the place servo has no
# servo-only harness, and at high gains its twist saturates (5 cm/s) before the linear boundary is reached.
# In the test suite this runs with `EYEHAND_TEST_MODE=1` (fewer points).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from eyehand.diagrams.analysis import critical_gains_by_rate, ibvs_loop_model, plot_eigenvalues
from eyehand.diagrams.scenario import apply_overrides, load_scenario
from eyehand.vision.stability import spectral_radius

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
