"""Seed 001's PI position-based visual control on rendered images, and the controller on fixed inputs."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import load_scenario
from tests.servo_rigs import pbvs_servo


def test_pbvs_pi_holds_the_target_at_its_desired_pose():
    # From about 100 mm and 10 deg off, PBVS-PI with the dot target's planar pose (640x480, 20 Hz) brings the
    # target within 1 mm and 0.5 deg of (0, 0, 300 mm) in the camera in 5 s (measured with `eyehand run
    # seed001-pbvs`: 0.89 mm, 0.15 deg; 0.53 mm at 4 s: the loop settles slowly under the integrator and the
    # pose estimate's error, so the 1 mm bound has little margin; the run is deterministic).
    r = run_scenario(load_scenario("seed001-pbvs"), name="seed001-pbvs")
    assert r["success"], r
    assert r["final_pose_error_mm"] <= 1.0 and r["final_pose_error_deg"] <= 0.5


def test_pbvs_pi_does_not_care_about_the_hand_eye_error():
    # Seed 001's point: the law runs in the camera frame, so a 10 mm / 3 deg error in the believed X_GL changes
    # the path, not where the target ends up (measured 0.86 mm, 0.18 deg against 0.89 mm, 0.15 deg exact; the
    # same 1 mm / 0.5 deg bound). An intrinsic error is another matter: PBVS trusts the pose estimate, and 3 %
    # of fx, fy, cx, cy moved it 11 mm (`--set calibration_error.intrinsics_pct=3`).
    r = run_scenario(load_scenario("seed001-pbvs", ["calibration_error.hand_eye_mm=10",
                                                   "calibration_error.hand_eye_deg=3"]), name="seed001-pbvs")
    assert r["calibration_error"]["hand_eye"]["deg"] == 3.0
    assert r["final_pose_error_mm"] <= 1.0 and r["final_pose_error_deg"] <= 0.5


def _controller():
    X_COd = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0, 0, 0.3])
    controller = pbvs_servo(X_CO_desired=X_COd, X_GC=RigidTransform([0, 0.08, 0]), Kp=1.5, Ki=0.3,
                                  period_s=0.05)
    simulator = Simulator(controller.diagram)
    context = simulator.get_mutable_context()
    X_CO = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.02, 0, 0.3])  # target 2 cm to the right
    controller.input("X_CO_hat").FixValue(context, X_CO)
    controller.input("X_WG").FixValue(context, RigidTransform())
    controller.input("valid").FixValue(context, [1.0])
    return controller, simulator


def test_port_contract_and_sign():
    controller, simulator = _controller()
    assert [controller.diagram.get_input_port(i).get_name() for i in range(controller.diagram.num_input_ports())] == [
        "X_CO_hat", "valid", "X_WG"]
    assert [controller.diagram.get_output_port(i).get_name() for i in range(controller.diagram.num_output_ports())] == [
        "V_WG_command", "error", "converged", "holding_still"]
    simulator.AdvanceTo(0.01)  # the update at t = 0
    context = simulator.get_context()
    V = controller.output("V_WG_command").Eval(context)
    # The target appears too far right: the camera (and the tool, same rotation here) moves right (+x).
    assert V[3] > 0 and np.allclose(V[:3], 0) and np.allclose(V[4:], 0, atol=1e-12)
    np.testing.assert_allclose(controller.output("error").Eval(context), [0.02, 0, 0, 0, 0, 0], atol=1e-12)


def test_feature_loss_holds_the_arm_and_recovery_resumes():
    controller, simulator = _controller()
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(0.12)
    assert controller.output("holding_still").Eval(context)[0] == 0.0
    controller.input("valid").FixValue(context, [0.0])  # the target is lost
    simulator.AdvanceTo(0.22)
    np.testing.assert_array_equal(controller.output("V_WG_command").Eval(context), np.zeros(6))
    assert controller.output("holding_still").Eval(context)[0] == 1.0
    controller.input("valid").FixValue(context, [1.0])  # and found again
    simulator.AdvanceTo(0.32)
    assert controller.output("holding_still").Eval(context)[0] == 0.0
    assert controller.output("V_WG_command").Eval(context)[3] == pytest.approx(1.5 * 0.02, rel=0.2)


def test_a_goal_from_its_input_and_the_active_switch_that_empties_the_integral():
    # goal_input (the eye-in-hand place, where the shell's holes give the goal): the error is against the pose
    # on the X_CO_desired port; active 0 silences the law and empties its integral, so the next servo starts
    # with U = Kp e + Ki e T (one sample's integral), exactly.
    controller = pbvs_servo(X_CO_desired=RigidTransform(), X_GC=RigidTransform(), Kp=1.0, Ki=0.5,
                                  period_s=0.05, goal_input=True)
    assert [controller.diagram.get_input_port(i).get_name() for i in range(controller.diagram.num_input_ports())] == [
        "X_CO_hat", "valid", "X_WG", "X_CO_desired", "active"]
    simulator = Simulator(controller.diagram)
    context = simulator.get_mutable_context()
    controller.input("X_CO_hat").FixValue(context, RigidTransform([0.002, 0, 0.3]))  # 2 mm right, in band
    controller.input("X_CO_desired").FixValue(context, RigidTransform([0, 0, 0.3]))
    controller.input("X_WG").FixValue(context, RigidTransform())
    controller.input("valid").FixValue(context, [1.0])
    controller.input("active").FixValue(context, [1.0])
    simulator.AdvanceTo(0.12)  # samples at 0, 0.05, 0.1: three periods of integral
    np.testing.assert_allclose(controller.output("error").Eval(context), [0.002, 0, 0, 0, 0, 0], atol=1e-12)
    assert controller.output("V_WG_command").Eval(context)[3] == pytest.approx(0.002 + 0.5 * 3 * 0.002 * 0.05)
    controller.input("active").FixValue(context, [0.0])
    simulator.AdvanceTo(0.17)
    np.testing.assert_array_equal(controller.output("V_WG_command").Eval(context), np.zeros(6))
    np.testing.assert_array_equal(controller.output("error").Eval(context), np.zeros(6))
    controller.input("active").FixValue(context, [1.0])
    simulator.AdvanceTo(0.21)
    assert controller.output("V_WG_command").Eval(context)[3] == pytest.approx(0.002 + 0.5 * 0.002 * 0.05)
