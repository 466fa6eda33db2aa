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
# # eyehand quick start
#
# Build the cell Diagram of a built-in scenario from Python, simulate it for a moment, and look at what the
# two cameras see beside the ground truth. In the test suite this runs with `EYEHAND_TEST_MODE=1`, which
# shortens the simulation.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np
from pydrake.systems.analysis import Simulator

from eyehand.diagrams.cell import make_cell_diagram
from eyehand.diagrams.scenario import builtin_scenarios, load_scenario
from eyehand.diagrams.truth import camera_truth

TEST_MODE = os.environ.get("EYEHAND_TEST_MODE") == "1"
print("built-in scenarios:", ", ".join(builtin_scenarios()))

# %% [markdown]
# A scenario is a typed dataclass loaded from YAML; change any field in Python before building.

# %%
scenario = load_scenario("arm6-eye-in-hand")
scenario.cameras.noise_std = 2.0  # grey levels
diagram = make_cell_diagram(scenario)
simulator = Simulator(diagram)
simulator.Initialize()
simulator.AdvanceTo(0.06 if TEST_MODE else 1.0)
context = simulator.get_context()
print("frame stamp [capture time (s), index]:", diagram.GetOutputPort("camera.frame_stamp").Eval(context))

# %% [markdown]
# The left and right images, with the projected ground-truth outline corners of the shell (S) and phone (P).

# %%
truth = camera_truth(diagram, context)
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, side in zip(axes, ("left", "right"), strict=True):
    image = diagram.GetOutputPort(f"camera.{side}_image").Eval(context).data[..., :3]
    ax.imshow(image)
    for key, colour in (("shell_corners_px", "yellow"), ("phone_corners_px", "red")):
        uv = np.array(truth[side][key])
        ax.plot(*np.vstack([uv, uv[:1]]).T, "+-", color=colour, lw=0.8)
    ax.set_title(f"{side} camera")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
fig.tight_layout()
assert all(np.isfinite(np.array(truth[s]["shell_corners_px"])).all() for s in truth)
