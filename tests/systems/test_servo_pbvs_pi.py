"""The PBVS-PI servo (PoseGoal, PbvsPiLaw, VisualServoController) on fixed inputs: the predictor's feed-forward is
the twist that moves the camera with the target, added to the PI law's; without an estimate the arm holds and the
prediction starts afresh."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from eyehand.vision.se3 import exp_so3
from eyehand.vision.servo.laws import camera_to_tool_twist
from eyehand.vision.servo.target_motion import benedict_bordner_beta
from tests.servo_rigs import pbvs_servo

X_CO_DESIRED = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.0, 0.0, 0.3])
X_GC = RigidTransform(RollPitchYaw(np.radians(10), 0, 0), [0.0, 0.08, 0.0])
X_WG = RigidTransform(RollPitchYaw(np.radians([170, 4, 0])), [0.66, 0.06, 0.3])
V, W = np.array([0.04, -0.02, 0.01]), np.array([0.05, 0.1, -0.03])  # the target's motion in W (m/s, rad/s)
T = 0.05


def _controller(predictor):
    c = pbvs_servo(X_CO_desired=X_CO_DESIRED, X_GC=X_GC, Kp=5.0, Ki=1.0, period_s=T, v_max=1.0, w_max=5.0,
                         predictor=predictor)
    simulator = Simulator(c.diagram)
    c.input("X_WG").FixValue(simulator.get_mutable_context(), X_WG)
    return c, simulator


def _target(t):
    """The target's true pose in the (still) camera at time t: starting at the desired pose, moving at V, W."""
    X_WC = (X_WG @ X_GC).GetAsMatrix4()
    X_WO0 = X_WC @ X_CO_DESIRED.GetAsMatrix4()
    X_WO = np.eye(4)
    X_WO[:3, :3], X_WO[:3, 3] = exp_so3(W * t) @ X_WO0[:3, :3], X_WO0[:3, 3] + V * t
    return RigidTransform(np.linalg.inv(X_WC) @ X_WO)


def test_the_prediction_adds_the_twist_that_moves_the_camera_with_the_target():
    # The camera stands still while the target moves at a constant velocity: after 60 samples the filter has
    # the velocity (to 1e-9), so the two controllers' commands differ by exactly the camera twist that would
    # carry the camera along with the target (eq 12 to the tool), whatever the PI law says.
    alpha = 0.8
    with_p, sim_p = _controller((alpha, benedict_bordner_beta(alpha)))
    alone, sim_a = _controller(None)
    for k in range(61):
        for c, sim in ((with_p, sim_p), (alone, sim_a)):
            context = sim.get_mutable_context()
            c.input("X_CO_hat").FixValue(context, _target(k * T))
            c.input("valid").FixValue(context, [1.0])
            sim.AdvanceTo(k * T + 1e-6)
    difference = (with_p.output("V_WG_command").Eval(sim_p.get_context())
                  - alone.output("V_WG_command").Eval(sim_a.get_context()))
    X_WC = (X_WG @ X_GC).GetAsMatrix4()
    p_WO = (X_WC @ _target(60 * T).GetAsMatrix4())[:3, 3]
    v_C = X_WC[:3, :3].T @ (V + np.cross(W, X_WC[:3, 3] - p_WO))
    expected = camera_to_tool_twist(np.concatenate([v_C, X_WC[:3, :3].T @ W]), X_WC[:3, :3],
                                    X_WG.translation() - X_WC[:3, 3])
    np.testing.assert_allclose(difference, expected, atol=1e-9)
    # No estimate: the arm holds (a zero command), and the prediction starts again, at rest, from the next one.
    context = sim_p.get_mutable_context()
    with_p.input("valid").FixValue(context, [0.0])
    sim_p.AdvanceTo(61 * T + 1e-6)
    assert not with_p.output("V_WG_command").Eval(context).any()
    assert with_p.output("holding_still").Eval(context)[0] == 1


def test_converged_within_half_a_millimetre_and_half_a_degree_and_not_without_an_estimate():
    # The default tolerances, 0.5 mm and 0.5 deg (seed 001's success bounds are 1 mm and 0.5 deg): 0.3 mm and
    # 0.3 deg off is converged, 0.8 mm is not, and a sample without an estimate is not.
    def converged(X_CO, valid=1.0):
        c, simulator = _controller(None)
        context = simulator.get_mutable_context()
        c.input("X_CO_hat").FixValue(context, X_CO)
        c.input("valid").FixValue(context, [valid])
        simulator.AdvanceTo(1e-6)
        return c.output("converged").Eval(context)[0]

    near = RigidTransform(RollPitchYaw(np.pi + np.radians(0.3), 0, 0), [0.0003, 0.0, 0.3])
    assert converged(near) == 1.0
    assert converged(RigidTransform(X_CO_DESIRED.rotation(), [0.0008, 0.0, 0.3])) == 0.0
    assert converged(near, valid=0.0) == 0.0
