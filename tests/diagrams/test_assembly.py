"""Look-then-move assembly (seed 000 eq 23) on rendered images: the shell picked and seated by vision alone."""

import pytest

from eyehand.diagrams.assembly import make_assembly_diagram
from eyehand.diagrams.describe import describe_diagram
from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import load_scenario


def test_look_then_move_places_the_shell_from_rendered_images():
    # Exact calibration, 640x480 eye-to-hand cameras at 20 Hz: the bound for the open loop is 1 mm;
    # measured 0.38 mm, 0.08 deg (the stereo estimates' error, plus the force-mode grasp and placement).
    r = run_scenario(load_scenario("assembly-look-then-move"), name="assembly-look-then-move")
    assert r["success"] and r["final_phase"] == "done", r
    assert r["placement_error_mm"] <= 1.0 and r["placement_error_deg"] <= 1.0
    assert r["max_slip_mm"] <= 1.0


def test_vision_runs_at_the_camera_period_and_the_inner_loop_is_continuous():
    scenario = load_scenario("assembly-look-then-move")
    description = describe_diagram(make_assembly_diagram(scenario))
    by_name = {s["name"]: s for s in description["subsystems"]}
    period = 1 / scenario.cameras.fps
    for name in ("left_features", "right_features", "shell_pose", "phone_pose", "station/stereo_camera"):
        assert by_name[name]["update_period_s"] == pytest.approx(period), name
    assert by_name["station/inner_loop"]["update_period_s"] == "continuous"
    assert by_name["station/plant"]["update_period_s"] == pytest.approx(scenario.plant_time_step)
    assert by_name["supervisor"]["update_period_s"] == pytest.approx(scenario.supervisor.period)


ERROR = ["calibration_error.hand_eye_mm=10", "calibration_error.hand_eye_deg=3", "calibration_error.intrinsics_pct=3"]


def test_ibvs_places_the_shell_within_half_a_mm_eye_to_hand():
    # Exact calibration: the eye-to-hand bound for the closed loop is 0.5 mm and 0.5 deg. Measured
    # 0.25 mm and 0.09 deg (0.28 mm, 0.08 deg under GL): the final fit levels the cup face by kinematics, and the
    # shell hangs a little tilted on the cup, which the seat presses flat (the six-DOF fit gave 0.02-0.10 mm but
    # 0.23-0.25 deg, and 0.6 deg under calibration error). The servo's last error is below its convergence
    # threshold (0.5 px RMS: the features of four marks in two cameras never agree exactly).
    r = run_scenario(load_scenario("assembly-ibvs-eye-to-hand"), name="assembly-ibvs-eye-to-hand")
    assert r["success"] and r["final_phase"] == "done", r
    assert r["placement_error_mm"] <= 0.5 and r["placement_error_deg"] <= 0.5
    assert r["servo_final_error_px"] < 0.5 and r["convergence_time_s"] is not None


def test_look_then_move_eye_in_hand_places_the_shell():
    # One look from 0.3 m above with the pair on the tool, exact calibration: within the open loop's 1 mm (its
    # scenario's bound; measured 0.54 mm: the shell, believed and placed level, slides some 0.4 mm as it is pressed
    # on the seat).
    r = run_scenario(load_scenario("assembly-look-then-move-eye-in-hand"), name="eye-in-hand")
    assert r["success"], r
    assert r["placement_error_mm"] <= 1.0 and r["placement_error_deg"] <= 1.0


def test_closed_loop_diagram_runs_vision_and_control_at_the_camera_period():
    scenario = load_scenario("assembly-ibvs-eye-to-hand")
    by_name = {s["name"]: s for s in describe_diagram(make_assembly_diagram(scenario))["subsystems"]}
    period = 1 / scenario.cameras.fps
    for name in ("left_features", "right_features", "shell_pose", "phone_pose", "look_then_move", "ibvs"):
        assert by_name[name]["update_period_s"] == pytest.approx(period), name
    assert by_name["station/inner_loop"]["update_period_s"] == "continuous"


def test_assembly_builder_refuses_other_tasks():
    with pytest.raises(ValueError, match="task"):
        make_assembly_diagram(load_scenario("pick-place-truth"))


@pytest.mark.parametrize("overrides", [[], ERROR], ids=["exact", "hand-eye-and-intrinsic-error"])
def test_ibvs_eye_in_hand_seats_the_shell_within_a_fifth_of_a_mm(overrides):
    # The pair on the tool, the shell's holes over the phone's sight dots. The bound is 0.2 mm and
    # 0.2 deg; measured 0.055 mm, 0.003 deg exact, 0.104 mm, 0.043 deg with the hand-eye relation 10 mm and 3 deg
    # off and the intrinsics 3 % off (this scenario's seeded directions; 0.057 mm, 0.055 deg in the
    # seed000-calibration experiment's). The dots' and rims' centroids (0.1-0.6 px at 0.14 m, 0.23 mm per px,
    # largely common to both cameras) and the final descent's contact set the floor; neither the servo's goal
    # nor the coarse stage's move passes through the believed X_GL, and the pick servo starts at the look.
    r = run_scenario(load_scenario("assembly-ibvs-eye-in-hand", overrides), name="ibvs-eye-in-hand")
    assert r["success"] and r["final_phase"] == "done", r
    assert r["placement_error_mm"] <= 0.2 and r["placement_error_deg"] <= 0.2, r
    assert r["servo_final_error_px"] < 0.5 and r["convergence_time_s"] is not None


# Shortened for the suite: the weld holds the shell from the seal and the plant steps 2 ms (pick-place-truth's
# fast default), a shorter lift and retreat, a shorter release dwell; vision, the servo and the seat unchanged.
SHORT = ["suction_mode=weld", "plant_time_step=0.002", "supervisor.lift_height=0.04",
         "supervisor.retreat_height=0.01", "supervisor.release_dwell=0.2"]


def test_pbvs_pi_eye_in_hand_seats_the_shell_within_a_fifth_of_a_mm_under_calibration_error():
    # Seed 001's PI law on the 7-DOF arm, the pair on the tool: the dots' triangulated pose against the holes'
    # goal, with the hand-eye relation 10 mm and 3 deg off and the intrinsics 3 % off (this scenario's seeded
    # directions). The bound is 0.2 mm and 0.2 deg; measured shortened 0.111 mm, 0.003 deg (the full
    # scenario: 0.074 mm here, 0.080 mm exact and 0.051 mm under this error at the seed000-calibration
    # experiment's seed; the shortened run's weld and 2 ms plant step change the final contact).
    # The dots' and rims' centroids, triangulated (some 0.05 mm at 0.14 m), and the final descent's contact set
    # the floor; the goal never passes through the believed X_GL's position. The pick servo starts at the look
    # (an open-loop approach to the believed shell, 40 mm and 10 deg off, lost the holes), and its probe puts
    # the cup over the shell's centre, so the shell hangs level. The servo ends within 0.1 mm of its goal (its
    # convergence test).
    r = run_scenario(load_scenario("assembly-pbvs-pi", ERROR + SHORT), name="pbvs-pi")
    assert r["success"] and r["final_phase"] == "done", r
    assert r["placement_error_mm"] <= 0.2 and r["placement_error_deg"] <= 0.2, r
    assert r["servo_final_error_mm"] < 0.1 and r["convergence_time_s"] is not None
    assert r["calibration_error"]["hand_eye"]["mm"] == 10.0 and r["calibration_error"]["intrinsics_pct"] == 3.0


def test_the_look_believes_the_phone_level_when_a_wrong_calibration_tilts_its_stereo_estimate():
    # Generalisation sweep trial 81: eye-in-hand, 2.4 % of intrinsic error (fy low, fx and cx high) tilted the
    # look's stereo estimate of the phone by 10-11 deg (the disparity error grows across the image); the
    # transfer sent the tool to that tilt and the carried shell's edge came down on the phone (transfer timed out).
    # The phone lies flat on the table: the believed pose is level, its yaw within 3 deg of the true -2.2 deg
    # (the intrinsic error's share). 0.2 s of the look only (the tool has left the look at 0.1 s).
    import numpy as np
    from pydrake.systems.analysis import Simulator

    from eyehand.diagrams.tasks import make_task_diagram

    scenario = load_scenario("assembly-ibvs-eye-in-hand", [
        "X_WS.translation[0]=0.4524", "X_WS.translation[1]=0.0772", "X_WS.rotation.deg[2]=13.08",
        "X_WP.translation[0]=0.4463", "X_WP.translation[1]=-0.0557", "X_WP.rotation.deg[2]=-2.20",
        "calibration_error.hand_eye_mm=0", "calibration_error.hand_eye_deg=0",
        "calibration_error.intrinsics_pct=2.4433020213536443", "cameras.renderer=vtk", "random_seed=1013476761"])
    diagram = make_task_diagram(scenario)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    context = simulator.get_context()
    assert diagram.GetOutputPort("perception.phone_valid").Eval(context)[0] == 1.0
    estimator = diagram.GetSubsystemByName("phone_pose")
    X_LP = estimator.X_LP_hat_output_port().Eval(estimator.GetMyContextFromRoot(context)).GetAsMatrix4()
    X_WG = diagram.GetOutputPort("arm.X_WG").Eval(context).GetAsMatrix4()  # still at the look
    X_WP_estimated = X_WG @ diagram.GetSubsystemByName("look_then_move")._X_GL @ X_LP
    assert np.degrees(np.arccos(X_WP_estimated[2, 2])) > 5.0  # the case reproduces: the estimate is tilted
    X_WP = diagram.GetOutputPort("perception.X_WP_hat").Eval(context).GetAsMatrix4()
    np.testing.assert_allclose(X_WP[:3, 2], [0, 0, 1], atol=1e-12)
    assert abs(np.degrees(np.arctan2(X_WP[1, 0], X_WP[0, 0])) - -2.20) < 3.0
