"""The station and the task Diagrams: every built-in scenario builds and runs on the same station ports; rendering
agrees with the camera model."""

import dataclasses as dc
import json

import numpy as np
import pytest

from eyehand.diagrams.describe import describe_diagram
from eyehand.diagrams.scenario import builtin_scenarios, load_scenario
from eyehand.diagrams.snapshot import capture_initial, image_array
from eyehand.diagrams.station import make_simulator, make_station, station_of
from eyehand.diagrams.tasks import make_task_diagram
from eyehand.diagrams.truth import camera_truth, part_poses
from eyehand.vision.features.detect import find_part_corners
from tests.conftest import OVERHEAD, scenario_from

EXPORTED_OUTPUTS = [
    "camera.left_image", "camera.right_image", "camera.X_WL", "camera.X_WR", "camera.frame_stamp",
    "plant.state", "plant.body_poses", "arm.state", "arm.X_WG", "suction.status", "shell.X_WS", "phone.X_WP",
    "scene_graph.query_object",
]
STATION_INPUTS = ["arm.X_WG_command", "arm.V_WG_command", "arm.twist_active", "suction.command"]


def test_there_are_the_three_required_scenarios():
    names = set(builtin_scenarios())
    assert {"arm6-eye-in-hand", "arm6-eye-to-hand", "pa10-eye-in-hand-dots"} <= names
    assert load_scenario("pa10-eye-in-hand-dots").X_WO is not None


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
def test_builtin_scenario_builds_advances_and_sees_every_corner(name):
    scenario = load_scenario(name)
    diagram = make_task_diagram(scenario)
    expected = list(EXPORTED_OUTPUTS)
    if scenario.task in ("pick_place_truth", "look_then_move", "look_and_move"):
        expected.append("supervisor.phase")
    if scenario.task == "look_and_move":
        expected.append("supervisor.servo_enable")
        expected += (["pbvs.error", "pbvs.holding_still", "pbvs.converged", "pbvs.stage", "servo.goal_kept"]
                     if scenario.servo_law == "pbvs_pi" else ["ibvs.error", "ibvs.converged", "ibvs.holding_still",
                                                              "ibvs.stage"])
    if scenario.task in ("look_then_move", "look_and_move"):
        expected += ["perception.shell_valid", "perception.X_WS_hat", "perception.phone_valid", "perception.X_WP_hat",
                     "look_then_move.u_grasp", "look_then_move.u_place"]
    if scenario.task == "pbvs_track":
        expected += ["pbvs.error", "pbvs.converged", "pbvs.holding_still", "perception.X_LO_hat",
                     "perception.target_valid"]
    assert [diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())] == expected
    simulator = make_simulator(diagram)
    context = simulator.get_context()
    if scenario.task == "calibrate":  # the calibration procedure drives the tool pose through this input
        diagram.GetInputPort("arm.X_WG_command").FixValue(context, scenario.X_WG_start.GetDeterministicValue())
    plant = station_of(diagram).GetSubsystemByName("plant")
    q_arm0 = diagram.GetOutputPort("arm.state").Eval(context)[: plant.num_actuators()].copy()
    parts0 = part_poses(diagram, context)

    # At the start both cameras see all four outline corners of the shell and of the phone, 10 px or more
    # inside the image (margin for the detector's search window). The PBVS scenario looks at the dot target
    # instead (checked below).
    for side, entry in camera_truth(diagram, context).items() if scenario.task != "pbvs_track" else ():
        for key in ("shell_corners_px", "phone_corners_px"):
            uv = np.array(entry[key])
            assert (uv >= 10).all() and (uv[:, 0] <= entry["width"] - 11).all(), (side, key, uv)
            assert (uv[:, 1] <= entry["height"] - 11).all(), (side, key, uv)

    simulator.AdvanceTo(0.1)
    if scenario.task == "pbvs_track":
        assert diagram.GetOutputPort("perception.target_valid").Eval(context)[0] == 1.0
    q_arm = diagram.GetOutputPort("arm.state").Eval(context)[: plant.num_actuators()]
    # The inner loop holds the arm within 1 mrad of its start (computed torque with gravity compensation on an
    # exact model: the residual is the integrator's error); the parts rest on the table within 0.1 mm
    # (hydroelastic contact, no sinking).
    if scenario.task in ("hold", "calibrate", "look_then_move"):  # look_then_move looks first, for 0.1 s
        # (pbvs_track moves at once)
        np.testing.assert_allclose(q_arm, q_arm0, atol=1e-3)
    for key, X0 in parts0.items():
        X = part_poses(diagram, context)[key]
        assert np.linalg.norm(X[:3, 3] - X0[:3, 3]) < 1e-4, key
    # Frames at k / fps < 0.1 s (at 20 Hz: 0 and 0.05 s); the one due at 0.1 s is taken at the start of the next
    # step (Drake applies update events at the end time of AdvanceTo only when the simulation goes on).
    last_index = np.ceil(0.1 * scenario.cameras.fps - 1e-9) - 1
    assert diagram.GetOutputPort("camera.frame_stamp").Eval(context)[1] == last_index


@pytest.mark.parametrize("principal_point", [(319.5, 239.5), (331.0, 228.0)])
@pytest.mark.parametrize("dist", [(0.0, 0.0), (-0.25, 0.1)])
def test_projection_agrees_with_rendering(principal_point, dist):
    # The shell's corners projected through our camera model (distortion included) against the corners the
    # perception's detector finds in the rendered image (sub-pixel edge fits). Tolerance 0.5 px as the issue
    # asks; measured here 0.016 px at most without distortion and 0.091 px with it (the resampling blurs edges
    # slightly). A half-pixel convention error would show as a 0.35-0.7 px offset on every corner, hence the
    # off-centre principal point too.
    cx, cy = principal_point
    scenario = scenario_from(OVERHEAD, cx=cx, cy=cy, q1=dist[0], q2=dist[1])
    diagram, _, context = capture_initial(scenario)
    truth = camera_truth(diagram, context)
    for side in ("left", "right"):
        image = image_array(diagram, context, side)
        expected = np.array(truth[side]["shell_corners_px"])
        found = find_part_corners(image, "shell", np.array(truth[side]["K"]), truth[side]["dist"])
        assert found.visible.all(), side
        errors = np.linalg.norm(found.uv_px - expected, axis=1)  # the detector orders the corners as the model
        assert errors.max() < 0.5, (side, errors)


def test_describe_lists_every_subsystem_with_its_period():
    scenario = load_scenario("arm6-eye-to-hand")
    description = describe_diagram(make_station(scenario))
    json.dumps(description)  # JSON-ready
    by_name = {s["name"]: s for s in description["subsystems"]}
    assert {"plant", "scene_graph", "stereo_camera", "inner_loop", "suction_gripper", "shell_pose",
            "phone_pose"} <= set(by_name)
    assert by_name["stereo_camera"]["update_period_s"] == pytest.approx(1 / scenario.cameras.fps)
    assert by_name["plant"]["update_period_s"] == pytest.approx(scenario.plant_time_step)
    assert by_name["inner_loop"]["update_period_s"] == "continuous"
    exported = [p["exported_as"] for s in description["subsystems"] for p in s["exported_outputs"]]
    assert sorted(exported) == sorted(EXPORTED_OUTPUTS)
    assert {"exported_as": "camera.X_WL", "port": "X_WL"} in by_name["stereo_camera"]["exported_outputs"]


def test_continuous_plant_option_builds():
    # plant_time_step 0 gives a continuous plant: no periodic update of its own.
    scenario = dc.replace(load_scenario("arm6-eye-to-hand"), plant_time_step=0.0)
    description = describe_diagram(make_station(scenario))
    plant = next(s for s in description["subsystems"] if s["name"] == "plant")
    assert plant["update_period_s"] == "continuous"


def test_meshcat_visualisation_is_optional_and_works():
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()  # serves on localhost only
    diagram = make_task_diagram(load_scenario("arm6-eye-to-hand"), meshcat=meshcat)
    assert station_of(diagram).HasSubsystemNamed("meshcat_visualizer(visualizer)")
    simulator = make_simulator(diagram)
    simulator.AdvanceTo(0.02)
    assert meshcat.HasPath("/drake/visualizer/back_shell")


def test_the_station_has_the_same_ports_whatever_the_task():
    # The station is hardware only: every built-in scenario's station has the same inputs and (cameras on) the
    # same outputs, and no task system (supervisor, servo, planner) inside it.
    for name in builtin_scenarios():
        scenario = load_scenario(name)
        station = make_station(scenario)
        inputs = [station.get_input_port(i).get_name() for i in range(station.num_input_ports())]
        outputs = [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
        assert inputs == STATION_INPUTS, name
        assert outputs == EXPORTED_OUTPUTS if scenario.cameras.enabled else [
            p for p in EXPORTED_OUTPUTS if not p.startswith("camera.")], name
        assert not any(station.HasSubsystemNamed(s) for s in ("supervisor", "hold_pose", "ibvs", "pbvs")), name
