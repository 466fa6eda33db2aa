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

from eyehand.diagrams.analysis import ibvs_loop_model
from eyehand.diagrams.scenario import apply_overrides, load_scenario
from eyehand.vision.stability import ideal_critical_gain, spectral_radius

TEST = os.environ.get("EYEHAND_TEST_MODE") == "1"
scenario = load_scenario("assembly-ibvs-eye-to-hand")
model = ibvs_loop_model(scenario)
print(f"T = {model.T} s, scenario k = {model.gain} /s, spectral radius there {spectral_radius(model.matrix()):.3f}")

# %% [markdown]
# ## Eigenvalues against k, for 0, 1 and 2 frames of delay

# %%
gains = np.linspace(1.0, 60.0, 10 if TEST else 60)
fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
for ax, d in zip(axes, (0, 1, 2), strict=True):
    for g in gains:
        ev = model.eigenvalues(g, d)
        ax.scatter(ev.real, ev.imag, s=4, c=[[g / gains[-1], 0.2, 1 - g / gains[-1]]])
    ax.add_patch(plt.Circle((0, 0), 1.0, fill=False, color="k", lw=0.8))
    ax.set_aspect("equal")
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.3)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_title(f"d = {d}: critical k = {model.critical_gain(d):.1f} /s")
fig.suptitle("closed-loop eigenvalues, k from 1 (blue) to 60 /s (red)")
fig.tight_layout()

# %% [markdown]
# ## Critical k against frame rate and delay

# %%
rates = (10.0, 20.0) if TEST else (10.0, 20.0, 30.0)
table = {}
print(f"{'fps':>5s} {'delay':>5s} {'critical k':>11s} {'ideal':>7s}")
for fps in rates:
    m = ibvs_loop_model(apply_overrides(scenario, [f"cameras.fps={fps}"]))
    for d in range(4):
        table[fps, d] = m.critical_gain(d)
        print(f"{fps:5.0f} {d:5d} {table[fps, d]:11.2f} {ideal_critical_gain(m.T, d):7.2f}")
fig, ax = plt.subplots(figsize=(6, 4))
for fps in rates:
    ax.plot(range(4), [table[fps, d] for d in range(4)], "o-", label=f"{fps:.0f} Hz")
    ax.plot(range(4), [ideal_critical_gain(1 / fps, d) for d in range(4)], ":", color="0.5")
ax.set_xlabel("camera delay (frames)")
ax.set_ylabel("critical k (1/s); dotted: the ideal limit")
ax.set_yscale("log")
ax.legend()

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
