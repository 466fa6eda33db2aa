"""Experiments: vs-canonical reproduces the literature's figures and failures; seed 001's Figs 6-11 their claims."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyehand.diagrams.cli import main
from eyehand.diagrams.experiments.papers import (
    max_retreat,
    run_experiment,
    seed001_stationary,
    track_relative_pose,
    vs_canonical,
)
from eyehand.diagrams.experiments.vs_arm import SCALE, scaled, servo_on_arm
from eyehand.diagrams.scenario import load_scenario
from eyehand.vision.se3 import se3_exp
from eyehand.vision.servo.free_camera import pose_from_translation_theta_u, servo

# Measured maxima over the first 4 s of seed001-moving (`run_experiment("seed001-moving", out, t_max=4.0)`).
MOVING_4S = {"position_mm": 26.6, "orientation_deg": 5.0}


def test_se3_exponential_of_a_screw_motion():
    # A twist [v; w] held for dt: pure translation moves by v dt; a turn about z with v along x sweeps an arc.
    X = se3_exp(np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), 2.0)
    np.testing.assert_allclose(X[:3, 3], [0.2, 0.0, 0.0], atol=1e-15)
    X = se3_exp(np.array([1.0, 0.0, 0.0, 0.0, 0.0, np.pi]), 1.0)  # half a turn of radius 1 / pi
    np.testing.assert_allclose(X[:3, :3], Rotation.from_rotvec([0, 0, np.pi]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(X[:3, 3], [0.0, 2 / np.pi, 0.0], atol=1e-12)


def test_vs_canonical_reproduces_visp_and_the_classic_failures(tmp_path, capsys):
    vs_canonical(tmp_path, arm=False)  # the free camera's cases (the arm's: the test below)
    runs = json.loads((tmp_path / "report.json").read_text())["runs"]
    # ViSP's tutorial-ibvs-4pts takes 191 iterations with the current interaction matrix; the same law,
    # start, gain, rate and threshold here take exactly that many (the SE(3) integration is the same).
    assert runs["ibvs_current"]["samples_to_converge"] == 191
    assert all(runs[name]["converged"] for name in ("ibvs_desired", "ibvs_mean", "pbvs"))
    # 90 deg about the optical axis: IBVS retreats (here 0.32 m from 0.75 m) and converges; PBVS does not move
    # along the axis. 180 deg: IBVS with the current matrix retreats without end and fails; PBVS converges.
    assert runs["rot90_ibvs"]["converged"] and runs["rot90_ibvs"]["max_retreat_m"] > 0.2
    assert runs["rot90_pbvs"]["max_retreat_m"] == pytest.approx(0.0, abs=1e-9)
    assert not runs["rot180_ibvs"]["converged"] and runs["rot180_pbvs"]["converged"]
    for name in ("summary.md", "ibvs_current.png", "rot90_ibvs.png", "rot180_ibvs.png", "pbvs.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "191 (ViSP" in (tmp_path / "summary.md").read_text()


def test_experiment_alone_lists_and_an_unknown_name_is_named(capsys):
    assert main(["experiment"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in ("vs-canonical", "seed001-stationary", "seed001-moving"))
    assert main(["experiment", "nope", "--out", "/tmp/x"]) == 2
    assert "experiment: 'nope'" in capsys.readouterr().err


def test_seed001_stationary_kinematics_suffers_the_eye_hand_error_and_pi_does_not(tmp_path):
    # Seed 001 Figs 6-7 and 9, shortened: kinematics alone for 2 s (its moves settle in 1.5 s), PI control for 4 s
    # of the 5 (PI with the exact relation, Fig. 8, is tests/diagrams/test_pbvs.py's case). Measured at 5 s
    # (`eyehand experiment seed001-stationary`): with the believed eye-hand relation 10 mm / 3 deg off,
    # kinematics alone leaves the target 6.3 mm off (6.6 mm predicted by relative_pose_goal's formula with an
    # exact estimate), against 1.1 mm with the exact relation (the one look's estimate error); PI control 0.9 mm
    # either way. Bounds: kinematics, inaccurate > 4 mm and more than three times its accurate run; PI,
    # inaccurate under 1.5 mm at 4 s (the loop settles slowly: 2.6 mm at 3 s, 0.5-0.9 mm from 4 s on) and under a
    # third of the kinematic error.
    kinematic = seed001_stationary(tmp_path / "kin", t_max=2.0,
                                   runs=("kinematics_accurate", "kinematics_inaccurate"))["runs"]
    pi = seed001_stationary(tmp_path / "pi", t_max=4.0, runs=("pi_inaccurate",))["runs"]["pi_inaccurate"]
    kin_ok, kin_bad = kinematic["kinematics_accurate"], kinematic["kinematics_inaccurate"]
    assert kin_bad["eye_hand_error"]["mm"] == 10.0 and kin_ok["eye_hand_error"]["mm"] == 0.0
    assert pi["eye_hand_error"]["deg"] == 3.0
    assert kin_bad["final_position_error_mm"] > max(4.0, 3 * kin_ok["final_position_error_mm"])
    assert pi["final_position_error_mm"] < 1.5
    assert pi["last_0.5s_max_position_error_mm"] < kin_bad["last_0.5s_max_position_error_mm"] / 3
    assert all(row["target_lost_samples"] == 0 for row in (kin_ok, kin_bad, pi))
    for name in ("summary.md", "comparison.png", "kinematics_accurate.png", "kinematics_inaccurate.png"):
        assert (tmp_path / "kin" / name).stat().st_size > 0, name
    assert "Fig. 7" in (tmp_path / "kin" / "summary.md").read_text()


def test_seed001_moving_target_is_tracked_from_rendered_images(tmp_path):
    # Seed 001 Figs 10-11, the first 4 s of the 12 (they hold the run's maxima). The target moves 40 mm / 15 deg
    # at up to 81 mm/s; the camera sees it only through the renderer and the planar pose estimate. PI alone, at
    # the gains the stability analysis chose (Kp 5, Ki 1: a gain margin of 3 with a frame of delay), measured
    # over these 4 s: 26.6 mm (x 24.3 mm), 5.0 deg (pitch 3.3 deg), under the paper's 35.5 mm (at Kp 1.5 it was
    # 43.4 mm); the camera at most 46.2 mm from where it should be, a place that moved up to 126.9 mm (ratio
    # 0.36); orientation error 0.27 of a still camera's (18.7 deg). With the target's motion predicted (an
    # alpha-beta filter fed forward): 4.7 mm, 1.1 deg. Bounds: the target is never lost; PI alone stays under
    # the paper's 35.5 mm and the prediction under the 10 mm and 5 deg it must reach; both under 1.25 x the
    # measured maxima (room for another machine's renderer, not for a lost target, which would grow them without
    # bound); and the camera keeps up: its largest distance from where it should be is well under how far that
    # place moves (a camera standing still would lag by all of it).
    report = run_experiment("seed001-moving", tmp_path, t_max=4.0)
    assert report["target_lost_samples"] == 0 and report["with_prediction"]["target_lost_samples"] == 0
    assert set(report["max_position_error_axis_mm"]) == {"x", "y", "z"}
    assert set(report["max_orientation_error_axis_deg"]) == {"roll", "pitch", "yaw"}
    assert report["paper"]["max_position_error_mm"] == 35.5
    assert report["max_position_error_axis_mm"]["x"] < 35.5
    assert report["max_position_error_mm"] < 1.25 * MOVING_4S["position_mm"]
    assert report["max_orientation_error_deg"] < 1.25 * MOVING_4S["orientation_deg"]
    predicted = report["with_prediction"]
    assert predicted["max_position_error_mm"] < min(10.0, 1.25 * 4.7)
    assert predicted["max_orientation_error_deg"] < min(5.0, 1.25 * 1.1)
    assert report["max_camera_lag_mm"] < 0.5 * report["max_camera_goal_travel_mm"]  # 0.36 measured
    assert report["max_orientation_error_deg"] < 0.4 * report["still_camera_max_orientation_error_deg"]  # 0.27
    # The cameras render the target where the ground truth says, when it says: the planar pose estimate agrees
    # with the true pose at each image's capture to 0.15 mm, 0.12 deg (median; measured). One frame of lag
    # would put it 2-4 mm off at these speeds, hence 0.5 mm and 0.4 deg. No frame is stale either: the maximum
    # is 0.37 mm and 0.37 deg (it was 3.6 mm while the extractors' update times differed from the camera's
    # captures by round-off, so some updates read the previous frame), hence 1 mm and 1 deg.
    assert report["median_estimate_error_mm"] < 0.5 and report["median_estimate_error_deg"] < 0.4
    assert report["max_estimate_error_mm"] < 1.0 and report["max_estimate_error_deg"] < 1.0
    assert (tmp_path / "tracking_error.png").stat().st_size > 0 and (tmp_path / "target_motion.png").stat().st_size
    assert "35.5 mm (x)" in (tmp_path / "summary.md").read_text()


def test_seed001_runs_are_deterministic():
    # Same scenario and seed, same numbers: rendering, features, estimates and the simulation have no hidden state.
    scenario = load_scenario("seed001-moving", ["t_max=0.3"])
    a, b = track_relative_pose(scenario), track_relative_pose(scenario)
    for key in ("position_mm", "rpy_deg", "valid", "camera_lag_mm"):
        np.testing.assert_array_equal(a[key], b[key])


def test_seed001_experiments_name_bad_input(tmp_path):
    with pytest.raises(ValueError, match="^t_max:"):
        run_experiment("seed001-moving", tmp_path, t_max=0.0)
    with pytest.raises(ValueError, match="^t_max:"):
        run_experiment("seed000-workspace", tmp_path, t_max=1.0)
    with pytest.raises(ValueError, match="^runs:"):
        seed001_stationary(tmp_path, runs=("pi_sometimes",))


def test_the_canonical_cases_on_the_arm_follow_the_free_camera():
    # The arm (seed 001's, its eye-in-hand camera, rendered dots, the inner loop and plant) runs ViSP's case at
    # 0.283 of its scale, which leaves every image point where the free camera has it. Over the first 3 s
    # (75 samples) ||e||^2 stays within 10 % of the free camera's sample by sample (measured: within 2 %; the
    # full run converges at sample 191, as ViSP's does, `eyehand experiment vs-canonical`): the inner loop
    # follows the twist and the rendered features agree with the exact ones.
    goal = pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, 0.0])
    start = pose_from_translation_theta_u([0.15, -0.1, 1.0], np.radians([10.0, -10.0, 50.0]))
    free = servo(start, goal)
    arm = servo_on_arm(scaled(start), scaled(goal), t_max=3.0)
    n = len(arm.error)
    assert n >= 74
    np.testing.assert_allclose(np.sum(arm.error**2, axis=1), np.sum(free.error[:n] ** 2, axis=1), rtol=0.10)
    # 90 deg about the optical axis: IBVS retreats along it (the free camera by 0.318 m by sample 35, here at
    # scale), PBVS turns in place (within 1 mm). Two seconds cover the retreat's peak.
    turned = pose_from_translation_theta_u([0.0, 0.0, 0.75], [0.0, 0.0, np.radians(90.0)])
    free_retreat = max_retreat(servo(turned, goal, max_samples=60))
    ibvs = servo_on_arm(scaled(turned), scaled(goal), t_max=2.0)
    pbvs = servo_on_arm(scaled(turned), scaled(goal), law="pbvs", t_max=2.0)
    assert max_retreat(ibvs) == pytest.approx(SCALE * free_retreat, rel=0.10)
    assert abs(max_retreat(pbvs)) < 1e-3
