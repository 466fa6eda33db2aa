"""SuctionGripper: the force law, and on the real cell: hold, release, and no pull out of reach."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.station import make_simulator, station_of
from eyehand.diagrams.tasks import make_task_diagram
from eyehand.systems.station.suction_gripper import SuctionParams, suction_pull

P = SuctionParams()
FULL = P.vacuum_pressure * np.pi * P.cup_radius**2  # 27.1 N for 60 kPa on a 12 mm cup


def test_force_law():
    assert suction_pull(0.0, 0.0, True, P) == pytest.approx(min(P.max_force, FULL))
    small = dc.replace(P, max_force=100.0)
    assert suction_pull(0.0, 0.0, True, small) == pytest.approx(FULL)
    # Quadratic fall-off with gap, zero at gap_range and beyond; linear in cos(tilt) to zero at max tilt.
    assert suction_pull(P.gap_range / 2, 0.0, True, small) == pytest.approx(FULL / 4)
    assert suction_pull(P.gap_range, 0.0, True, small) == 0.0
    assert suction_pull(0.0, np.radians(P.max_tilt_deg), True, small) == pytest.approx(0.0, abs=1e-9)
    gaps = np.linspace(0, P.gap_range, 20)
    assert np.all(np.diff([suction_pull(g, 0.1, True, small) for g in gaps]) <= 0)
    assert suction_pull(0.0, 0.0, False, P) == 0.0  # cup not over the face: the lip leaks


def _transform(X):
    from pydrake.common.schema import Rotation, Transform

    return Transform(translation=X.translation(), rotation=Rotation(X.rotation()))


def _shell_pose(diagram, context):
    plant = station_of(diagram).GetSubsystemByName("plant")
    return plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), plant.GetBodyByName("back_shell"))


@pytest.mark.parametrize("height, expect_pull", [(0.0005, True), (0.010, False)])
def test_pulls_only_within_reach(height, expect_pull):
    # Cup 0.5 mm above the shell's face: sealed, full pull, the shell jumps to the cup. Cup 10 mm above (beyond
    # the 4 mm gap range): no pull at all and the shell stays on the table (within 20 um: it only settles about
    # 6 um into the compliant table mat, the hydroelastic penetration under its weight).
    scenario = load_scenario("pick-place-truth")
    X_WS = scenario.X_WS.GetDeterministicValue()
    X_SG = RigidTransform(RotationMatrix.MakeZRotation(np.pi) @ RotationMatrix.MakeXRotation(np.pi), [0, 0, 0])
    X_WG = X_WS @ X_SG
    X_WG = RigidTransform(X_WG.rotation(), X_WG.translation() + [0, 0, height])
    scenario = dc.replace(scenario, task="hold", X_WG_start=_transform(X_WG), suction_mode="force",
                          plant_time_step=0.001, cameras=dc.replace(scenario.cameras, enabled=False))
    diagram = make_task_diagram(scenario)
    simulator = make_simulator(diagram)
    context = simulator.get_mutable_context()
    source = diagram.GetSubsystemByName("suction_off")
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).set_value([1.0])
    z0 = _shell_pose(diagram, context).translation()[2]
    simulator.AdvanceTo(0.3)
    status = diagram.GetOutputPort("suction.status").Eval(context)
    z = _shell_pose(diagram, context).translation()[2]
    if expect_pull:
        assert status[0] == 1.0 and status[2] == pytest.approx(P.max_force) and status[4] == 0
        # The shell is held against the cup face: its face is within 0.2 mm of G (hydroelastic press).
        assert z == pytest.approx(X_WG.translation()[2], abs=2e-4)
    else:
        assert status[0] == 0.0 and status[2] == 0.0
        assert z == pytest.approx(z0, abs=2e-5)

    # Release: suction off, the shell falls back onto the table (its face at 3 mm, within 0.1 mm).
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).set_value([0.0])
    simulator.AdvanceTo(0.8)
    assert diagram.GetOutputPort("suction.status").Eval(context)[2] == 0.0
    assert _shell_pose(diagram, context).translation()[2] == pytest.approx(0.003, abs=1e-4)


def test_port_contract():
    diagram = make_task_diagram(dc.replace(load_scenario("pick-place-truth"), task="hold"))
    gripper = station_of(diagram).GetSubsystemByName("suction_gripper")
    assert [gripper.get_input_port(i).get_name() for i in range(gripper.num_input_ports())] == [
        "suction_command", "body_poses"]
    assert [gripper.get_output_port(i).get_name() for i in range(gripper.num_output_ports())] == [
        "spatial_forces", "status"]
    assert gripper.status_output_port().size() == 5
