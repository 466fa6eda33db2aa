"""The point IBVS servo (PointGoal, IbvsLaw, VisualServoController): the sign of its step, its mapping to the tool,
holding on feature loss, bad input."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from eyehand.vision.camera_model import intrinsic_matrix, project_points, transform_points
from eyehand.vision.servo.laws import point_interaction_matrix
from tests.servo_rigs import point_servo

K = intrinsic_matrix(600.0, 600.0, 319.5, 239.5)
DIST = (-0.1, 0.03)
P_OQ = np.array([[0.0, -0.04, 0.0], [-0.04, 0.0, 0.0], [0.04, 0.0, 0.0], [0.0, 0.04, 0.0]])
X_GC = RigidTransform(RollPitchYaw(0.17, 0.0, 0.0), [0.0, 0.08, -0.05])
X_WG = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.3), [0.5, 0.0, 0.4])
X_CO_GOAL = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 0.25])


def _step(X_CO: RigidTransform, visible=(1.0,) * 4):
    """The controller's output after one sample with the target at X_CO (exact features and pose)."""
    c = point_servo(K=K, dist=DIST, X_GC=X_GC, num_points=4, points=(0, 1, 2, 3), p_OQ=P_OQ,
                            X_CO_desired=X_CO_GOAL, period_s=0.04, gain=0.5)
    simulator = Simulator(c.diagram)
    context = simulator.get_mutable_context()
    uv = project_points(transform_points(X_CO.GetAsMatrix4(), P_OQ), K, DIST)
    c.input("uv_px").FixValue(context, uv.ravel())
    c.input("visible").FixValue(context, np.array(visible))
    c.input("X_CO_hat").FixValue(context, X_CO)
    c.input("valid").FixValue(context, [1.0])
    c.input("X_WG").FixValue(context, X_WG)
    simulator.AdvanceTo(1e-3)
    return (c.output("V_WG_command").Eval(context), c.output("error").Eval(context),
            c.output("holding_still").Eval(context)[0])


def test_one_step_reduces_the_error_and_the_twist_is_the_cameras_moved_to_the_tool():
    X_CO = RigidTransform(RollPitchYaw(np.pi + 0.1, -0.05, 0.4), [0.02, -0.01, 0.3])
    V_WG, e, holding = _step(X_CO)
    assert holding == 0.0 and np.linalg.norm(e) > 0.01
    # Back from the tool to the camera: w_C = R_CW w, v_C = R_CW (v_G + w x p_GC).
    X_WC = X_WG @ X_GC
    R_CW = X_WC.rotation().inverse().matrix()
    w, v_G = V_WG[:3], V_WG[3:]
    v_C = np.concatenate([R_CW @ (v_G + np.cross(w, X_WC.translation() - X_WG.translation())), R_CW @ w])
    # de/dt = L v_C = -k L L+ e with the exact depths and features (L is 8 x 6: the part of e in L's range),
    # so the error falls: e . de/dt < 0. Here e lies almost wholly in L's range (e . L L+ e = 0.99998 |e|^2,
    # measured), so the rate is nearly -k |e|^2; 0.4 of that still leaves room for other displacements.
    p = transform_points(X_CO.GetAsMatrix4(), P_OQ)
    L = point_interaction_matrix(p[:, :2] / p[:, 2:], p[:, 2])
    np.testing.assert_allclose(L @ v_C, -0.5 * L @ np.linalg.pinv(L) @ e, atol=1e-9)
    assert e @ (L @ v_C) < -0.4 * 0.5 * (e @ e)


def test_a_lost_point_holds_the_arm_and_it_resumes():
    X_CO = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.2), [0.01, 0.0, 0.3])
    V_WG, _, holding = _step(X_CO, visible=(1.0, 0.0, 1.0, 1.0))
    assert holding == 1.0 and not V_WG.any()
    V_WG, _, holding = _step(X_CO)
    assert holding == 0.0 and np.abs(V_WG).max() > 0


def test_bad_input_is_named():
    kwargs = dict(K=K, dist=DIST, X_GC=X_GC, num_points=4, p_OQ=P_OQ, X_CO_desired=X_CO_GOAL, period_s=0.04)
    with pytest.raises(ValueError, match="points: indices"):
        point_servo(points=(0, 1, 2, 4), **kwargs)
    with pytest.raises(ValueError, match="interaction"):
        point_servo(points=(0, 1, 2, 3), interaction="median", **kwargs)
    with pytest.raises(ValueError, match="X_CO_desired"):
        point_servo(points=(0, 1, 2, 3), **dict(kwargs, X_CO_desired=RigidTransform([0, 0, -0.3])))


def test_converged_within_its_tolerance_and_not_before_or_while_holding():
    # At the goal the features are the desired ones: ||e|| = 0 < tol (0.01). 5 mm off at 0.25 m is an error of
    # 0.02 in normalised coordinates per point (0.04 for the four): not converged; a lost point: not converged.
    def converged(X_CO, visible=(1.0,) * 4):
        c = point_servo(K=K, dist=DIST, X_GC=X_GC, num_points=4, points=(0, 1, 2, 3), p_OQ=P_OQ,
                                X_CO_desired=X_CO_GOAL, period_s=0.04, gain=0.5)
        simulator = Simulator(c.diagram)
        context = simulator.get_mutable_context()
        uv = project_points(transform_points(X_CO.GetAsMatrix4(), P_OQ), K, DIST)
        for port, value in ((c.input("uv_px"), uv.ravel()), (c.input("visible"), np.array(visible)),
                            (c.input("X_CO_hat"), X_CO), (c.input("valid"), [1.0]),
                            (c.input("X_WG"), X_WG)):
            port.FixValue(context, value)
        before = c.output("converged").Eval(context)[0]
        simulator.AdvanceTo(1e-3)
        return before, c.output("converged").Eval(context)[0]

    assert converged(X_CO_GOAL) == (0.0, 1.0)
    assert converged(RigidTransform(X_CO_GOAL.rotation(), [0.005, 0.0, 0.25]))[1] == 0.0
    assert converged(X_CO_GOAL, visible=(1.0, 0.0, 1.0, 1.0))[1] == 0.0
