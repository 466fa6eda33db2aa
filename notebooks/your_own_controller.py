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
# # Your own controller on the eyehand station
#
# The station is the cell's hardware as one Drake Diagram: the arm with its inner loop, the suction cup, the
# parts, the cameras. Its ports are the same whatever the task: it takes a tool twist (or pose) command and a
# suction command, and gives the tool pose, the suction status, the images and the parts' true poses. Here we
# build it, plug in a controller of our own (a proportional position-based servo on the shell's true pose,
# about 30 lines), pick and place the shell, and score the run with `run_scenario`, the function `eyehand run`
# uses. In the test suite this runs with `EYEHAND_TEST_MODE=1`, which uses the same code.

# %%
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.station import make_station
from eyehand.vision.parts import X_PS_SEATED, X_SG_GRASP
from eyehand.vision.se3 import rotation_log

# The scenario's cell (arm, parts, suction) without cameras: this controller reads the true poses.
scenario = load_scenario("pick-place-truth", ["cameras.enabled=false", "t_max=14"])
station = make_station(scenario)
print("station inputs: ", [station.get_input_port(i).get_name() for i in range(station.num_input_ports())])
print("station outputs:", [station.get_output_port(i).get_name() for i in range(station.num_output_ports())])

# %% [markdown]
# The controller goes through waypoints of the tool frame G: above the shell, down onto it with suction on
# (until the cup seals), straight up, above the seat, down until the shell sits on the phone (its height within
# 0.1 mm of the seat's), suction off until the seal is gone, straight up. The twist is proportional to the pose
# error, saturated. The place goals are the shell's: the tool goal is the seat composed with the grasp the cup
# actually holds, X_WG* = X_WP X_PS_seated X_GS^-1, so the servo corrects however the shell sits on the cup.

# %%
def raised(X: np.ndarray, h: float) -> np.ndarray:
    """The pose X (4x4) moved up by h (m) in the world."""
    X = X.copy()
    X[2, 3] += h
    return X


class MyPickPlace(LeafSystem):
    """A proportional PBVS on true poses: twist V = k [log(R* R^T); p* - p], saturated; suction by waypoint."""

    def __init__(self, gain=3.0, v_max=0.1, w_max=0.5, tol_m=2e-4):
        super().__init__()
        self.gain, self.v_max, self.w_max, self.tol_m = gain, v_max, w_max, tol_m
        pose = AbstractValue.Make(RigidTransform())
        self.X_WG, self.X_WS, self.X_WP = (self.DeclareAbstractInputPort(n, pose) for n in ("X_WG", "X_WS", "X_WP"))
        self.status = self.DeclareVectorInputPort("suction_status", 5)
        self.step = self.DeclareDiscreteState(1)  # the waypoint: 0 above the shell ... 6 retreated
        self.DeclarePeriodicDiscreteUpdateEvent(0.01, 0.0, self._next)
        self.DeclareVectorOutputPort("V_WG", 6, self._twist)
        self.DeclareVectorOutputPort("suction", 1, lambda c, out: out.SetFromVector([1 <= self._k(c) <= 4]),
                                     prerequisites_of_calc={self.xd_ticket()})  # on while 1 <= waypoint <= 4

    def _k(self, context):
        return int(context.get_discrete_state(self.step).GetAtIndex(0))

    def _goal(self, context) -> np.ndarray:
        X_WG, X_WS, X_WP = (p.Eval(context).GetAsMatrix4() for p in (self.X_WG, self.X_WS, self.X_WP))
        grasp = X_WS @ X_SG_GRASP  # the cup on the shell's face
        seat = X_WP @ X_PS_SEATED @ np.linalg.inv(np.linalg.inv(X_WG) @ X_WS)  # the tool that seats the shell
        high = raised(X_WG, X_WP[2, 3] + 0.1 - X_WG[2, 3])  # straight up to 10 cm above the phone
        return [raised(grasp, 0.05), raised(grasp, -0.001), high, raised(seat, 0.03), raised(seat, -0.0005),
                X_WG, high][self._k(context)]

    def _error(self, context):
        X_WG, X_WGd = self.X_WG.Eval(context).GetAsMatrix4(), self._goal(context)
        return np.concatenate([rotation_log(X_WGd[:3, :3] @ X_WG[:3, :3].T), X_WGd[:3, 3] - X_WG[:3, 3]])

    def _twist(self, context, out: BasicVector):
        V = self.gain * self._error(context)
        w, v = np.linalg.norm(V[:3]), np.linalg.norm(V[3:])
        out.SetFromVector(V * min(1.0, self.v_max / max(v, 1e-12), self.w_max / max(w, 1e-12)))

    def _next(self, context, state):
        k, e, sealed = self._k(context), self._error(context), self.status.Eval(context)[0] > 0.5
        there = np.linalg.norm(e[3:]) < self.tol_m and np.linalg.norm(e[:3]) < np.radians(0.2)
        X_WS, X_WP = self.X_WS.Eval(context).GetAsMatrix4(), self.X_WP.Eval(context).GetAsMatrix4()
        seated = abs(X_WS[2, 3] - (X_WP @ X_PS_SEATED)[2, 3]) < 1e-4  # the shell's height within 0.1 mm of its seat
        done = {1: sealed, 4: seated, 5: not sealed, 6: False}.get(k, there)
        if done:
            state.get_mutable_vector(self.step).SetAtIndex(0, k + 1)


# %% [markdown]
# Wire it to the station by port name: our twist and suction to the station's commands, the station's tool
# pose, parts' poses and suction status to our inputs; `arm.twist_active` at 1 has the arm follow the twist.

# %%
builder = DiagramBuilder()
station = builder.AddNamedSystem("station", make_station(scenario))
mine = builder.AddNamedSystem("my_controller", MyPickPlace())
builder.Connect(station.GetOutputPort("arm.X_WG"), mine.X_WG)
builder.Connect(station.GetOutputPort("shell.X_WS"), mine.X_WS)
builder.Connect(station.GetOutputPort("phone.X_WP"), mine.X_WP)
builder.Connect(station.GetOutputPort("suction.status"), mine.status)
builder.Connect(mine.GetOutputPort("V_WG"), station.GetInputPort("arm.V_WG_command"))
builder.Connect(mine.GetOutputPort("suction"), station.GetInputPort("suction.command"))
twist_on = builder.AddNamedSystem("twist_on", ConstantVectorSource([1.0]))
builder.Connect(twist_on.get_output_port(), station.GetInputPort("arm.twist_active"))
for i in range(station.num_output_ports()):  # the report reads the station's outputs by name
    builder.ExportOutput(station.get_output_port(i), station.get_output_port(i).get_name())
diagram = builder.Build()

# %% [markdown]
# Score it as `eyehand run` scores a built-in task: placement error of the shell on the phone, slip of the shell
# on the cup while it is carried, against the scenario's `success` bounds.

# %%
report = run_scenario(scenario, name="my-controller", diagram=diagram)
print(f"success: {report['success']}  placement error {report['placement_error_mm']:.3f} mm, "
      f"{report['placement_error_deg']:.3f} deg; slip {report['max_slip_mm']:.3f} mm; "
      f"seated for good from {report['convergence_time_s']:.2f} s")
assert report["success"], report["failure"]
