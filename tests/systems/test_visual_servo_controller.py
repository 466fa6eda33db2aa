"""VisualServoController: any law object plugs in (here one written in the test), its memory kept in the
controller's state; no task holds the arm; the active switch starts the law afresh."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from eyehand.systems.servo.visual_servo_controller import VisualServoController
from eyehand.vision.servo.laws import PoseTask, ServoError


class CountingLaw:
    """A law of one's own: v = k (p_CO - p_CO_desired), no turn; its state counts the samples it stepped."""

    error_size, state_size = 3, 1

    def __init__(self, k):
        self.k = k

    def initial_state(self):
        return np.zeros(1)

    def hold(self, state):
        return state

    def step(self, task, state, X_WC):
        e = task.X_CO[:3, 3] - task.X_CO_desired[:3, 3]
        if not np.isfinite(e).all():
            raise ServoError("e: not finite")
        return np.concatenate([self.k * e, np.zeros(3)]), e, state + 1

    def converged(self, e):
        return bool(np.linalg.norm(e) < 1e-3)


def _rig(switchable=False):
    controller = VisualServoController(CountingLaw(2.0), X_GC=RigidTransform(), period_s=0.05,
                                       switchable=switchable)
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    controller.X_WG_input_port().FixValue(context, RigidTransform())
    return controller, simulator, context


def _task(p):
    X_CO = np.eye(4)
    X_CO[:3, 3] = p
    return PoseTask(X_CO, np.eye(4))


def test_a_law_of_ones_own_runs_and_its_memory_is_the_controllers_state():
    controller, simulator, context = _rig()
    assert [controller.get_output_port(i).get_name() for i in range(controller.num_output_ports())] == [
        "V_WG_command", "error", "converged", "holding_still"]
    controller.task_input_port().FixValue(context, AbstractValue.Make(_task([0.01, 0.0, 0.0])))
    simulator.AdvanceTo(0.12)  # samples at 0, 0.05, 0.1
    # Camera = tool here (X_GC identity, at the world's origin): V_WG = [w; v] = [0; k e], exactly.
    np.testing.assert_allclose(controller.V_WG_command_output_port().Eval(context), [0, 0, 0, 0.02, 0, 0])
    np.testing.assert_allclose(controller.error_output_port().Eval(context), [0.01, 0, 0])
    assert controller.converged_output_port().Eval(context)[0] == 0.0
    assert context.get_discrete_state_vector().GetAtIndex(6 + 3 + 2) == 3.0  # three steps, counted
    # The task at the goal: converged by the law's own test; a task the law refuses: hold, memory kept.
    controller.task_input_port().FixValue(context, AbstractValue.Make(_task([0.0002, 0.0, 0.0])))
    simulator.AdvanceTo(0.17)
    assert controller.converged_output_port().Eval(context)[0] == 1.0
    controller.task_input_port().FixValue(context, AbstractValue.Make(_task([np.nan, 0.0, 0.0])))
    simulator.AdvanceTo(0.22)
    assert not controller.V_WG_command_output_port().Eval(context).any()
    assert controller.holding_still_output_port().Eval(context)[0] == 1.0
    assert controller.converged_output_port().Eval(context)[0] == 0.0
    assert context.get_discrete_state_vector().GetAtIndex(11) == 4.0


def test_no_task_holds_the_arm_and_the_active_switch_starts_afresh():
    controller, simulator, context = _rig(switchable=True)
    controller.active_input_port().FixValue(context, [1.0])
    controller.task_input_port().FixValue(context, AbstractValue.Make(None))  # the features are missing
    simulator.AdvanceTo(0.02)
    assert controller.holding_still_output_port().Eval(context)[0] == 1.0
    controller.task_input_port().FixValue(context, AbstractValue.Make(_task([0.0, 0.01, 0.0])))
    simulator.AdvanceTo(0.07)
    assert controller.V_WG_command_output_port().Eval(context)[4] == pytest.approx(0.02)
    controller.active_input_port().FixValue(context, [0.0])  # another controller drives the arm
    simulator.AdvanceTo(0.12)
    assert not context.get_discrete_state_vector().CopyToVector().any()  # everything zero, the law's memory too
    with pytest.raises(RuntimeError, match="active"):
        VisualServoController(CountingLaw(1.0), X_GC=RigidTransform(), period_s=0.05).active_input_port()
    with pytest.raises(ValueError, match="period_s"):
        VisualServoController(CountingLaw(1.0), X_GC=RigidTransform(), period_s=0.0)
