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
# # How calibration errors move the eigenvalues of the visual loops
#
# Two effects, both from the project's own code:
#
# 1. **Interaction-matrix error in IBVS.** The law u = -k L_hat+ e runs with the depths it believes; the
#    error then evolves as e_{k+1} = (I - kT L L_hat+) e_k, so the loop is stable while kT lambda < 2 for
#    every eigenvalue lambda of L L_hat+ (ideal: all 1). Over- or under-estimated depth scales them.
# 2. **Hand-eye error in seed 001's PBVS-PI.** The controller maps its camera twist to the tool through the
#    X_GC it believes (`scenario.calibration_error`); the error map uses the true one. The goal does not move,
#    but the eigenvalues do: `pbvs_loop_model` of the scenario with the error shows by how much, and a
#    simulation of the full Diagram (exact feedback) just inside and outside the new boundary confirms it.
#
# In the test suite this runs with `EYEHAND_TEST_MODE=1` (fewer points, shorter simulations).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from eyehand.diagrams.analysis import is_stable, pbvs_loop_model, simulate_pbvs_error
from eyehand.diagrams.scenario import load_scenario
from eyehand.vision.servo.free_camera import SQUARE_4
from eyehand.vision.servo.laws import point_interaction_matrix

TEST = os.environ.get("EYEHAND_TEST_MODE") == "1"
T = 0.05

# %% [markdown]
# ## IBVS: the eigenvalues of L L_hat+ when the depth is believed wrong by a factor

# %%
p = SQUARE_4 + [0.0, 0.0, 0.75]  # the 0.2 m square 0.75 m in front of the camera
xy, Z = p[:, :2] / p[:, 2:], p[:, 2]
L = point_interaction_matrix(xy, Z)
factors = np.linspace(0.5, 2.0, 7 if TEST else 31)
lam_max, lam_min = [], []
for f in factors:
    lam = np.linalg.eigvals(L @ np.linalg.pinv(point_interaction_matrix(xy, f * Z))).real
    lam = lam[np.abs(lam) > 1e-9]  # the 8 - 6 = 2 directions no twist can produce stay 0
    lam_max.append(lam.max())
    lam_min.append(lam.min())
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(factors, np.array(lam_max), label="largest eigenvalue of L L_hat+")
ax.plot(factors, np.array(lam_min), label="smallest")
ax.plot(factors, 2 / (T * np.array(lam_max)) / (2 / T), "k--", label="critical k relative to the exact matrix")
ax.set_xlabel("believed depth / true depth")
ax.set_ylabel("eigenvalue (1), critical gain ratio (1)")
ax.legend(fontsize=8)
print(f"depth believed 2x: critical kT {2 / lam_max[-1]:.2f} (exact: 2); 0.5x: {2 / lam_max[0]:.2f}")

# %% [markdown]
# ## PBVS-PI: the critical gain against the hand-eye error the controller believes

# %%
errors_deg = (0.0, 5.0, 10.0) if TEST else (0.0, 1.0, 3.0, 5.0, 10.0, 15.0, 20.0)
critical = {}
for deg in errors_deg:
    s = load_scenario("seed001-pbvs", [f"calibration_error.hand_eye_deg={deg}", "calibration_error.hand_eye_mm=10"])
    critical[deg] = pbvs_loop_model(s).critical_gain(0)
    print(f"hand-eye error {deg:4.1f} deg (and 10 mm): critical Kp {critical[deg]:.2f} /s")
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(list(critical), list(critical.values()), "o-")
ax.set_xlabel("hand-eye rotation error (deg), with 10 mm")
ax.set_ylabel("critical Kp, no delay (1/s)")

# %% [markdown]
# ## The full Diagram with the 10 deg error, inside and outside its own boundary

# %%
s = load_scenario("seed001-pbvs", ["calibration_error.hand_eye_deg=10", "calibration_error.hand_eye_mm=10"])
boundary = critical[10.0]
fig, ax = plt.subplots(figsize=(7, 4))
for factor in (0.8, 1.2):
    errors = simulate_pbvs_error(s, factor * boundary, t_end=1.5 if TEST else 3.0, exact_feedback=True)
    stable = is_stable(errors)
    ax.semilogy(T * np.arange(1, len(errors) + 1), 1e3 * np.maximum(errors, 1e-6),
                label=f"Kp = {factor:.1f} x {boundary:.1f} ({'stable' if stable else 'unstable'})")
    print(f"Kp = {factor * boundary:.1f} with 10 deg of hand-eye error: {'stable' if stable else 'unstable'}")
    assert stable == (factor < 1), "the simulation disagrees with the predicted boundary"
ax.set_xlabel("time (s)")
ax.set_ylabel("target pose error (mm, with 0.1 m x rad)")
ax.legend()
