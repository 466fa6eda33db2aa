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
# Build the cell Diagram of the built-in scenario `pick-place-truth` from Python, simulate the ground-truth
# pick and place, look at what a camera sees, and plot the shell's height and the suction force. In the test
# suite this runs with `EYEHAND_TEST_MODE=1`, which stops the simulation early.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from eyehand.diagrams.scenario import builtin_scenarios, load_scenario
from eyehand.diagrams.station import make_simulator, station_of
from eyehand.diagrams.tasks import make_task_diagram
from eyehand.diagrams.truth import camera_truth

TEST_MODE = os.environ.get("EYEHAND_TEST_MODE") == "1"
print("built-in scenarios:", ", ".join(builtin_scenarios()))

# %% [markdown]
# A scenario is a typed dataclass loaded from YAML; change any field in Python before building. Here the
# cameras render at 10 Hz to save time (the scenario already holds the shell by the fast weld suction mode).

# %%
scenario = load_scenario("pick-place-truth")
scenario.cameras.fps = 10.0
diagram = make_task_diagram(scenario)
simulator = make_simulator(diagram)
context = simulator.get_context()
plant = station_of(diagram).GetSubsystemByName("plant")
supervisor = diagram.GetSubsystemByName("supervisor")  # its phases: supervisor.phase_names
shell = plant.GetBodyByName("back_shell")

t_end = 4.0 if TEST_MODE else scenario.t_max
times, heights, pulls, phases = [], [], [], []
while context.get_time() < t_end:
    simulator.AdvanceTo(context.get_time() + 0.02)
    times.append(context.get_time())
    heights.append(plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), shell).translation()[2])
    pulls.append(diagram.GetOutputPort("suction.status").Eval(context)[2])
    phases.append(supervisor.phase_names[int(diagram.GetOutputPort("supervisor.phase").Eval(context)[0])])
    if phases[-1] in ("done", "failed"):
        break
print("final phase:", phases[-1], "at", round(times[-1], 2), "s")

# %% [markdown]
# The shell's height and the cup's pull over the task.

# %%
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
ax1.plot(times, 1e3 * np.array(heights))
ax1.set_ylabel("shell height z_WS (mm)")
ax2.plot(times, pulls)
ax2.set_ylabel("suction pull (N)")
ax2.set_xlabel("time (s)")
fig.tight_layout()
assert max(heights) > 0.02, "the shell was lifted"  # more than 2 cm above the table

# %% [markdown]
# What the left camera sees now, with the ground-truth outline corners of the shell (S) and phone (P).

# %%
truth = camera_truth(diagram, context)
image = diagram.GetOutputPort("camera.left_image").Eval(context).data[..., :3]
fig, ax = plt.subplots(figsize=(6, 4.5))
ax.imshow(image)
for key, colour in (("shell_corners_px", "yellow"), ("phone_corners_px", "red")):
    uv = np.array(truth["left"][key])
    ax.plot(*np.vstack([uv, uv[:1]]).T, "+-", color=colour, lw=0.8)
ax.set_xlabel("u (px)")
ax.set_ylabel("v (px)")
