"""Supervisor and BodyPose: port contracts, and the phase logic on fixed inputs (no simulation)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex

from eyehand.systems.perception.body_pose import BodyPose
from eyehand.systems.task.supervisor import X_SG_GRASP, Supervisor, SupervisorParams

X_PS = RigidTransform([0, 0, 0.003])
X_WS = RigidTransform([0.45, 0.06, 0.003])
X_WP = RigidTransform([0.45, -0.07, 0.007])


def _fixture(status=(0, 0, 0, 0, -1), params=None, X_WG0=None, converged=None, seen=(True, True)):
    """A standalone Supervisor with fixed inputs (the servo's convergence too, when given), run by its own
    Simulator (its events as in a Diagram)."""
    from pydrake.systems.analysis import Simulator

    supervisor = Supervisor(X_PS_seated=X_PS, params=params or SupervisorParams())
    simulator = Simulator(supervisor)
    context = simulator.get_mutable_context()
    X_WG0 = X_WG0 or RigidTransform([0.3, 0.25, 0.25])
    supervisor.X_WG_input_port().FixValue(context, X_WG0)
    supervisor.X_WS_input_port().FixValue(context, X_WS)
    supervisor.X_WP_input_port().FixValue(context, X_WP)
    for port, part_seen in zip((supervisor.X_WS_valid_input_port(), supervisor.X_WP_valid_input_port()), seen,
                               strict=True):
        port.FixValue(context, [1.0 if part_seen else 0.0])
    supervisor.suction_status_input_port().FixValue(context, np.array(status, float))
    if converged is not None:
        supervisor.servo_converged_input_port().FixValue(context, [converged])
    simulator.Initialize()
    return supervisor, simulator, X_WG0


def test_port_contracts():
    supervisor, _, _ = _fixture()
    assert [supervisor.get_input_port(i).get_name() for i in range(supervisor.num_input_ports())] == [
        "X_WG", "X_WS", "X_WP", "X_WS_valid", "X_WP_valid", "suction_status"]
    assert [supervisor.get_output_port(i).get_name() for i in range(supervisor.num_output_ports())] == [
        "X_WG_command", "suction_command", "phase", "servo_enable", "twist_active"]
    assert not supervisor.HasAnyDirectFeedthrough()
    pose = BodyPose(BodyIndex(2))
    assert pose.body_poses_input_port().get_name() == "body_poses" and pose.X_WB_output_port().get_name() == "X_WB"
    c = pose.CreateDefaultContext()
    pose.body_poses_input_port().FixValue(c, [RigidTransform(), RigidTransform(), X_WS])
    np.testing.assert_array_equal(pose.X_WB_output_port().Eval(c).GetAsMatrix4(), X_WS.GetAsMatrix4())


def _apply(simulator, t):
    simulator.AdvanceTo(t)


def test_looks_first_then_approaches_above_the_grasp_and_descends_when_reached():
    supervisor, simulator, X_WG0 = _fixture()
    context = simulator.get_mutable_context()
    assert supervisor.phase(context) == "look"
    assert supervisor.suction_command_output_port().Eval(context)[0] == 0.0
    _apply(simulator, 0.055)  # still looking (updates at 0, 0.01, ... 0.05 s): holds the start pose
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               X_WG0.translation())
    _apply(simulator, 0.205)
    target = supervisor.X_WG_command_output_port().Eval(context)
    expected = X_WS @ X_SG_GRASP
    np.testing.assert_allclose(target.translation(), expected.translation() + [0, 0, 0.05], atol=1e-12)
    np.testing.assert_allclose(target.rotation().matrix(), expected.rotation().matrix(), atol=1e-12)
    supervisor.X_WG_input_port().FixValue(context, RigidTransform(target))  # the tool got there
    _apply(simulator, 0.215)
    assert supervisor.phase(context) == "descend"
    assert supervisor.suction_command_output_port().Eval(context)[0] == 1.0
    assert [name for name, _ in supervisor.phase_log(context)] == ["look", "approach", "descend"]
    assert supervisor.phase_log(context)[1][1] == pytest.approx(0.1)  # the look's end
    assert supervisor.phase_log(context)[2][1] == pytest.approx(0.21)  # the first update after it got there


def test_times_out_into_failure_and_holds():
    supervisor, simulator, X_WG0 = _fixture()
    context = simulator.get_mutable_context()
    timeout = supervisor.params.timeout
    _apply(simulator, timeout + 0.5)
    assert supervisor.phase(context) == "failed"
    assert "approach timed out" in supervisor.failure(context)
    assert supervisor.phase_names[int(supervisor.phase_output_port().Eval(context)[0])] == "failed"
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               X_WG0.translation())  # holds where the tool is


def test_a_part_never_seen_holds_the_tool_still_and_fails_saying_so():
    # Regression (generalisation sweep, IBVS eye-in-hand repeat 7): the shell hidden by the cup in one view at
    # the look, its believed pose was the identity, and the transfer went 240 mm past the phone. Now the
    # open-loop approach waits for the shell, the transfer for the phone, each still; a timeout names the part.
    supervisor, simulator, X_WG0 = _fixture(seen=(False, True))
    context = simulator.get_mutable_context()
    _apply(simulator, 1.0)
    assert supervisor.phase(context) == "approach"
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               X_WG0.translation(), atol=1e-12)
    assert [text for _, text in supervisor.notes(context)] == ["approach: the shell has not been seen; the tool "
                                                                "holds still"]
    supervisor.X_WS_valid_input_port().FixValue(context, [1.0])  # seen at last: the approach goes on
    _apply(simulator, 1.05)
    expected = X_WS @ X_SG_GRASP
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               expected.translation() + [0, 0, 0.05], atol=1e-12)
    supervisor, simulator, _ = _fixture(seen=(False, True))
    _apply(simulator, supervisor.params.look_time + supervisor.params.timeout + 0.02)  # the approach's own 6 s
    assert supervisor.failure(simulator.get_context()) == "approach timed out after 6.0 s: the shell has not been seen"


def test_the_transfer_waits_for_the_phone_and_a_grasp_unmeasured_is_the_nominal_one():
    # A servo pick with the shell's pose never estimated: the grasp is the nominal one (noted), and with the
    # phone never seen the transfer holds the lifted tool still, then fails naming the phone.
    params = SupervisorParams(servo_pick=True, servo_pick_from_look=True, grasp_at_seal=True)
    X_WG_top = RigidTransform([0.45, 0.06, 0.003])
    supervisor, simulator, _ = _fixture(status=(1, 0, 20, 0, 3), params=params, X_WG0=X_WG_top, converged=1.0,
                                        seen=(False, False))
    context = simulator.get_mutable_context()
    _apply(simulator, 0.5)  # approach (converged), descend (sealed), seal (dwell 0.2 s), lift, reached
    log = [name for name, _ in supervisor.phase_log(context)]
    assert log[:5] == ["look", "approach servo", "descend", "seal", "lift"], log
    assert "the place assumes the nominal grasp" in supervisor.notes(context)[0][1]
    lift_target = supervisor.X_WG_command_output_port().Eval(context)
    supervisor.X_WG_input_port().FixValue(context, RigidTransform(lift_target))  # the tool got there
    _apply(simulator, 0.6)
    assert supervisor.phase(context) == "transfer"
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               lift_target.translation(), atol=1e-12)  # still: the phone was never seen
    supervisor.X_WP_valid_input_port().FixValue(context, [1.0])
    _apply(simulator, 0.65)
    seat = X_WP @ X_PS @ X_SG_GRASP
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               seat.translation() + [0, 0, params.transfer_height], atol=1e-12)


def test_the_transfer_ends_offset_along_the_tool_and_a_bad_offset_is_named():
    # The transfer's target: above the seat by transfer_height, then transfer_offset along the tool's x and y
    # there (exact: the offset is applied to the pose the phase commands, no simulation in between).
    from eyehand.systems.task.supervisor import _State

    params = SupervisorParams(transfer_offset=[0.01, 0.04])
    supervisor = Supervisor(X_PS_seated=X_PS, params=params)
    context = supervisor.CreateDefaultContext()
    supervisor.X_WS_input_port().FixValue(context, X_WS)
    supervisor.X_WP_input_port().FixValue(context, X_WP)
    supervisor.X_WP_valid_input_port().FixValue(context, [1.0])
    transfer = supervisor.phase_names.index("transfer")
    target = supervisor._target(context, _State(phase=transfer, X_SG_held=X_SG_GRASP), RigidTransform())
    seat = X_WP @ X_PS @ X_SG_GRASP
    expected = seat.translation() + [0, 0, params.transfer_height] + seat.rotation().matrix()[:, :2] @ [0.01, 0.04]
    np.testing.assert_allclose(target.translation(), expected, atol=1e-12)
    np.testing.assert_allclose(target.rotation().matrix(), seat.rotation().matrix(), atol=1e-12)
    with pytest.raises(ValueError, match="transfer_offset"):
        Supervisor(X_PS_seated=X_PS, params=SupervisorParams(transfer_offset=[0.0, 0.0, 0.1]))


def test_the_pick_servo_can_start_at_the_look():
    # servo_pick_from_look: once the look is over, the approach is the servo's (servo_enable 2), with no
    # open-loop approach to reach first (the tool is 0.3 m from the believed grasp here).
    from pydrake.systems.analysis import Simulator

    supervisor = Supervisor(X_PS_seated=X_PS, params=SupervisorParams(servo_pick=True, servo_pick_from_look=True))
    simulator = Simulator(supervisor)
    context = simulator.get_mutable_context()
    supervisor.X_WG_input_port().FixValue(context, RigidTransform([0.3, 0.25, 0.25]))
    supervisor.X_WS_input_port().FixValue(context, X_WS)
    supervisor.X_WP_input_port().FixValue(context, X_WP)
    for port in (supervisor.X_WS_valid_input_port(), supervisor.X_WP_valid_input_port()):
        port.FixValue(context, [1.0])
    supervisor.suction_status_input_port().FixValue(context, np.array([0, 0, 0, 0, -1], float))
    supervisor.servo_converged_input_port().FixValue(context, [0.0])
    simulator.Initialize()
    _apply(simulator, 0.055)
    assert supervisor.servo_enable_output_port().Eval(context)[0] == 0.0  # still looking
    _apply(simulator, 0.125)
    assert supervisor.servo_enable_output_port().Eval(context)[0] == 2.0
    assert supervisor.phase(context) == "approach servo"


def test_the_pick_probe_goes_straight_down_between_two_servos():
    # pick_probe_height: the first converged servo is followed by a straight probe down by that height under
    # pose control (servo_enable 4, no twist), a dwell there, and the servo again; only its convergence ends
    # the approach (exact: the probe's target is the tool's pose less the height, nothing simulated between).
    params = SupervisorParams(servo_pick=True, servo_pick_from_look=True, pick_probe_height=0.02)
    supervisor, simulator, X_WG_high = _fixture(params=params, X_WG0=RigidTransform([0.45, 0.06, 0.073]),
                                                converged=0.0)
    context = simulator.get_mutable_context()
    _apply(simulator, 0.125)
    assert supervisor.servo_enable_output_port().Eval(context)[0] == 2.0
    assert supervisor.phase(context) == "approach servo above"
    supervisor.servo_converged_input_port().FixValue(context, [1.0])  # the servo at the higher hover
    _apply(simulator, 0.135)
    assert supervisor.servo_enable_output_port().Eval(context)[0] == 4.0
    assert supervisor.phase(context) == "approach probe"
    assert supervisor.twist_active_output_port().Eval(context)[0] == 0.0
    X_WG_low = RigidTransform(X_WG_high.translation() - [0, 0, 0.02])
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               X_WG_low.translation(), atol=1e-12)
    supervisor.servo_converged_input_port().FixValue(context, [0.0])  # the servo is off in the probe
    supervisor.X_WG_input_port().FixValue(context, X_WG_low)  # the tool got there, then dwells
    _apply(simulator, 0.145 + params.probe_dwell)
    assert supervisor.servo_enable_output_port().Eval(context)[0] == 2.0
    assert supervisor.phase(context) == "approach servo"
    supervisor.servo_converged_input_port().FixValue(context, [1.0])
    _apply(simulator, 0.155 + params.probe_dwell)
    assert supervisor.phase(context) == "descend"
    # The probe's steps are phases of their own in the log.
    log = [name for name, _ in supervisor.phase_log(context)]
    assert log == ["look", "approach servo above", "approach probe", "approach servo", "descend"], log
    with pytest.raises(ValueError, match="pick_probe_height"):
        Supervisor(X_PS_seated=X_PS, params=SupervisorParams(pick_probe_height=-0.01))


def test_a_vacuum_falling_while_carrying_fails_at_once_and_holds_the_tool():
    # The cup still sealed but its pull down to 1 N (a vacuum fault; nominal 20 N): the task fails there, with
    # the pull in the reason, and the tool holds where it is rather than carry on and fling the shell.
    params = SupervisorParams(servo_pick=True, servo_pick_from_look=True, grasp_at_seal=True)
    X_WG_top = RigidTransform([0.45, 0.06, 0.003])
    supervisor, simulator, _ = _fixture(status=(1, 0, 20, 0, 3), params=params, X_WG0=X_WG_top, converged=1.0)
    context = simulator.get_mutable_context()
    _apply(simulator, 0.5)
    assert supervisor.phase(context) == "lift"
    X_WG_now = RigidTransform([0.45, 0.06, 0.03])
    supervisor.X_WG_input_port().FixValue(context, X_WG_now)
    supervisor.suction_status_input_port().FixValue(context, np.array([1, 0, 1.0, 0, 3], float))
    _apply(simulator, 0.52)
    assert supervisor.phase(context) == "failed"
    assert supervisor.failure(context).startswith("the suction's pull fell to 1.00 N (under min_pull, 5 N) during "
                                                  "lift"), supervisor.failure(context)
    np.testing.assert_allclose(supervisor.X_WG_command_output_port().Eval(context).translation(),
                               X_WG_now.translation(), atol=1e-12)


def test_a_shell_dropped_while_the_transfer_waits_for_the_phone_still_fails_the_task():
    # Holding still for a part not yet seen does not stop the carried shell's checks.
    params = SupervisorParams(servo_pick=True, servo_pick_from_look=True, grasp_at_seal=True)
    supervisor, simulator, _ = _fixture(status=(1, 0, 20, 0, 3), params=params,
                                        X_WG0=RigidTransform([0.45, 0.06, 0.003]), converged=1.0, seen=(True, False))
    context = simulator.get_mutable_context()
    _apply(simulator, 0.5)
    supervisor.X_WG_input_port().FixValue(context, RigidTransform(supervisor.X_WG_command_output_port().Eval(context)))
    _apply(simulator, 0.6)
    assert supervisor.phase(context) == "transfer"
    supervisor.suction_status_input_port().FixValue(context, np.array([0, 0.004, 0, 0, -1], float))
    _apply(simulator, 0.62)
    assert supervisor.failure(context).startswith("the shell was dropped during transfer"), supervisor.failure(context)


def _to_the_align(lost):
    """A servoed pick and place (offset transfer) taken to the start of its align phase, the servo's lost input
    fixed at ``lost``: (params, supervisor, simulator, context)."""
    params = SupervisorParams(servo_pick=True, servo_pick_from_look=True, servo_place=True, grasp_at_seal=True,
                              transfer_offset=[0.0, 0.04])
    supervisor, simulator, _ = _fixture(status=(1, 0, 20, 0, 3), params=params,
                                        X_WG0=RigidTransform([0.45, 0.06, 0.003]), converged=1.0)
    context = simulator.get_mutable_context()
    supervisor.servo_lost_input_port().FixValue(context, [lost])
    _apply(simulator, 0.5)  # approach (converged), descend (sealed), seal, lift
    supervisor.servo_converged_input_port().FixValue(context, [0.0])
    for phase in ("lift", "transfer"):
        assert supervisor.phase(context) == phase
        supervisor.X_WG_input_port().FixValue(context, supervisor.X_WG_command_output_port().Eval(context))
        _apply(simulator, context.get_time() + 0.02)
    return params, supervisor, simulator, context


def test_a_place_servo_with_nothing_to_steer_on_searches_along_the_offset_then_fails_saying_so():
    # Generalisation trials 85 and 86 (10 mm, 2.9 deg of hand-eye error): the phone some 20 mm further than
    # believed, its dots lay out of view at the transfer's end and the servo held still until the align timed out
    # (nearer than believed, the carried shell covers them). Lost for search_dwell, the tool steps along the
    # offset's line (the tool's y here) about the transfer's end, 10 mm back, 10 forward, 20 back, ..., under pose
    # control (servo off), the servo again at each; past search_max either way, the task fails, saying so. Exact:
    # fixed inputs, the tool put where each phase commands.
    params, supervisor, simulator, context = _to_the_align(lost=1.0)
    assert supervisor.phase(context) == "align above" and supervisor.servo_enable_output_port().Eval(context)[0] == 1.0
    X_WG = RigidTransform(supervisor.X_WG_input_port().Eval(context))  # a copy: FixValue reuses the value
    for step, distance in enumerate((10, -10, 20, -20, 30, -30, 40, -40), start=1):
        _apply(simulator, context.get_time() + params.search_dwell + 0.05)
        assert supervisor.servo_enable_output_port().Eval(context)[0] == 0.0, step  # searching: pose control
        supervisor.servo_lost_input_port().FixValue(context, [0.0])  # a servo switched off is not lost
        command = supervisor.X_WG_command_output_port().Eval(context)
        expected = X_WG.translation() + 1e-3 * distance * X_WG.rotation().matrix()[:, 1]
        np.testing.assert_allclose(command.translation(), expected, atol=1e-12)
        supervisor.X_WG_input_port().FixValue(context, command)
        _apply(simulator, context.get_time() + 0.02)
        assert supervisor.servo_enable_output_port().Eval(context)[0] == 1.0, step  # there: the servo again
        _apply(simulator, context.get_time() + 0.04)  # its first sample, then lost again
        supervisor.servo_lost_input_port().FixValue(context, [1.0])
    _apply(simulator, context.get_time() + params.search_dwell + 0.05)
    assert supervisor.phase(context) == "failed"
    assert supervisor.failure(context) == ("align above: the servo saw nothing to steer on after a search of 40 mm "
                                           "either way along the transfer's offset")
    notes = [text for _, text in supervisor.notes(context)]
    assert len(notes) == 8 and "search 1: the tool 10 mm back" in notes[0] and "40 mm forward" in notes[-1], notes


def test_a_search_ends_when_the_servo_sees_its_target():
    params, supervisor, simulator, context = _to_the_align(lost=1.0)
    _apply(simulator, context.get_time() + params.search_dwell + 0.02)
    supervisor.X_WG_input_port().FixValue(context, supervisor.X_WG_command_output_port().Eval(context))
    supervisor.servo_lost_input_port().FixValue(context, [0.0])  # there, the servo sees the dots
    _apply(simulator, context.get_time() + 0.02)
    t_found = context.get_time()
    _apply(simulator, t_found + 2.0)
    assert supervisor.phase(context) == "align above" and supervisor.servo_enable_output_port().Eval(context)[0] == 1.0
    assert supervisor.notes(context)[-1][1] == "align above: the search found the servo's target"
    assert [phase for phase, _ in supervisor.phase_log(context)][-1] == "align above"


def test_a_place_servo_that_sees_its_target_is_not_searched_for():
    params, supervisor, simulator, context = _to_the_align(lost=0.0)
    _apply(simulator, context.get_time() + 2.0)
    assert supervisor.phase(context) == "align above" and supervisor.servo_enable_output_port().Eval(context)[0] == 1.0
    assert not supervisor.notes(context)
    with pytest.raises(ValueError, match="search_step"):
        Supervisor(X_PS_seated=X_PS, params=SupervisorParams(search_step=float("nan")))


@pytest.mark.parametrize("params, names", [
    (SupervisorParams(), ["look", "approach", "descend", "seal", "lift", "transfer", "align", "place", "release",
                          "retreat"]),
    (SupervisorParams(servo_pick=True, servo_place=True),
     ["look", "approach", "approach servo", "descend", "seal", "lift", "transfer", "align above", "probe", "align",
      "place", "release", "retreat"]),
    (SupervisorParams(servo_pick=True, servo_pick_from_look=True, pick_probe_height=0.02, servo_place=True),
     ["look", "approach servo above", "approach probe", "approach servo", "descend", "seal", "lift", "transfer",
      "align above", "probe", "align", "place", "release", "retreat"]),
])
def test_the_phases_are_assembled_from_the_task_each_with_its_own_name(params, names):
    from eyehand.systems.servo.servo_inputs import ServoMode

    supervisor = Supervisor(X_PS_seated=X_PS, params=params)
    assert supervisor.phase_names == names + ["done", "failed"]
    assert len(set(supervisor.phase_names)) == len(supervisor.phase_names)
    by_name = {phase.name: phase for phase in supervisor.phases}
    # Suction from the descent to the place; carried (the drop check) from the lift to the place.
    suction = [phase.name for phase in supervisor.phases if phase.suction]
    assert suction == names[names.index("descend"):names.index("place") + 1]
    assert [phase.name for phase in supervisor.phases if phase.carrying] == suction[2:]
    modes = {name: by_name[name].servo for name in names if by_name[name].servo != ServoMode.OFF}
    expected = {"approach servo above": ServoMode.PICK, "approach probe": ServoMode.PICK_PROBE,
                "approach servo": ServoMode.PICK, "align above": ServoMode.PLACE, "probe": ServoMode.PROBE,
                "align": ServoMode.PLACE}
    assert modes == {name: mode for name, mode in expected.items() if name in names and (
        params.servo_place or not name.startswith(("align", "probe")))}
