"""KinematicTargetPlanner on fixed inputs: hold, one look through the believed X_GC, then no more looking."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from eyehand.systems.task.kinematic_target_planner import KinematicTargetPlanner
from eyehand.vision.servo.look_then_move import relative_pose_goal

X_COd = RigidTransform(RollPitchYaw(np.radians([180.0, 0.0, 0.0])), [0.0, 0.0, 0.3])
X_GC = RigidTransform(RollPitchYaw(np.radians([10.0, 4.0, 0.7])), [-0.04, 0.08, -0.08])
X_WG = RigidTransform(RollPitchYaw(np.radians([180.0, 0.0, 10.0])), [0.56, 0.04, 0.33])
X_CO = RigidTransform(RollPitchYaw(np.radians([172.0, 5.0, -9.0])), [0.07, 0.04, 0.41])


def _planner(valid=1.0):
    planner = KinematicTargetPlanner(X_CO_desired=X_COd, X_GC=X_GC, period_s=0.05, offset_s=0.002,
                                     look_until_s=0.1)
    simulator = Simulator(planner)
    context = simulator.get_mutable_context()
    planner.X_CO_hat_input_port().FixValue(context, X_CO)
    planner.valid_input_port().FixValue(context, [valid])
    planner.X_WG_input_port().FixValue(context, X_WG)
    simulator.Initialize()
    return planner, simulator, context


def test_ports_hold_then_one_look():
    planner, simulator, context = _planner()
    assert [planner.get_input_port(i).get_name() for i in range(planner.num_input_ports())] == [
        "X_CO_hat", "valid", "X_WG"]
    assert [planner.get_output_port(i).get_name() for i in range(planner.num_output_ports())] == [
        "X_WG_command", "looked"]
    # Before the first sample: hold where the tool is.
    np.testing.assert_allclose(planner.X_WG_command_output_port().Eval(context).GetAsMatrix4(),
                               X_WG.GetAsMatrix4(), atol=1e-15)
    assert planner.looked_output_port().Eval(context)[0] == 0.0
    simulator.AdvanceTo(0.01)
    goal = relative_pose_goal(X_WG.GetAsMatrix4(), X_GC.GetAsMatrix4(), X_CO.GetAsMatrix4(), X_COd.GetAsMatrix4())
    np.testing.assert_allclose(planner.X_WG_command_output_port().Eval(context).GetAsMatrix4(), goal, atol=1e-12)
    assert planner.looked_output_port().Eval(context)[0] == 1.0
    # After the look (0.1 s) a new estimate, e.g. of the target seen from where the arm went, changes nothing.
    simulator.AdvanceTo(0.12)
    planner.X_CO_hat_input_port().FixValue(context, X_COd)
    planner.X_WG_input_port().FixValue(context, RigidTransform(goal))
    simulator.AdvanceTo(0.5)
    np.testing.assert_allclose(planner.X_WG_command_output_port().Eval(context).GetAsMatrix4(), goal, atol=1e-12)


def test_without_a_valid_estimate_it_holds():
    planner, simulator, context = _planner(valid=0.0)
    simulator.AdvanceTo(0.3)
    np.testing.assert_allclose(planner.X_WG_command_output_port().Eval(context).GetAsMatrix4(),
                               X_WG.GetAsMatrix4(), atol=1e-15)
    assert planner.looked_output_port().Eval(context)[0] == 0.0


@pytest.mark.parametrize("kwargs, field", [({"period_s": 0.0}, "period_s"),
                                            ({"look_until_s": 0.001}, "look_until_s")])
def test_bad_arguments_are_named(kwargs, field):
    args = dict(X_CO_desired=X_COd, X_GC=X_GC, period_s=0.05, offset_s=0.002, look_until_s=0.1) | kwargs
    with pytest.raises(ValueError, match=f"^{field}:"):
        KinematicTargetPlanner(**args)
