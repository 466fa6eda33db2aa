"""Scenario loading: good files load; bad ones fail with a message naming the field, and no traceback."""

import subprocess
import sys

import numpy as np
import pytest

from eyehand.diagrams.scenario import ScenarioError, builtin_scenarios, load_scenario, load_scenario_text


def test_builtins_load_and_validate():
    for name in builtin_scenarios():
        scenario = load_scenario(name)
        assert scenario.description


@pytest.mark.parametrize(
    "text, field",
    [
        ("cameras: {fpz: 10}", "cameras.fpz"),
        ("bogus: 1", "bogus"),
        ("cameras: {fps: fast}", "cameras.fps"),
        ("cameras: {width: 640.5}", "cameras.width"),
        ("cameras: {fps: -5}", "cameras.fps"),
        ("cameras: {delay_frames: -1}", "cameras.delay_frames"),
        ("cameras: {mounting: on_the_ceiling}", "cameras.mounting"),
        ("cameras: {near: 2.0, far: 1.0}", "cameras.far"),
        ("cameras: {cx: 700}", "cameras.cx"),
        ("arm: ur5", "arm"),
        ("plant_time_step: 0.5", "plant_time_step"),
        ("X_WS: {translation: [1, 2]}", "X_WS.translation"),
        ("X_WS: {translaton: [1, 2, 3]}", "X_WS.translaton"),
        ("X_WG_start: {translation: [3.0, 0, 0.3]}", "X_WG_start"),
        ("target_motion: {ramp_s: 1.0}", "target_motion"),  # no X_WO: nothing to move
        ("X_WO: {}\ntarget_motion: {amplitude_m: [0.01, 0.02]}", "target_motion.amplitude_m"),
        ("X_WO: {}\ntarget_motion: {amplitude_deg: [1, 2, x]}", "target_motion.amplitude_deg"),
        ("X_WO: {}\ntarget_motion: {frequency_hz: [0.1, 0.1, 0.1, 0.1, 0.1, 0]}", "target_motion.frequency_hz"),
        ("X_WO: {}\ntarget_motion: {ramp_s: 0}", "target_motion.ramp_s"),
        ("task: target_look_then_move", "task"),  # needs the dot target and eye-in-hand cameras
        ("servo_law: pbvs", "servo_law"),
        ("task: look_and_move\nservo_law: pbvs_pi", "servo_law"),  # the eye-in-hand place only
        ("task: look_and_move\nshell_fixed: true", "shell_fixed"),  # a welded shell cannot be picked
        ("supervisor: {pick_probe_height: -0.01}", "supervisor.pick_probe_height"),  # 0 (none) is allowed
        ("supervisor: {search_step: -0.01}", "supervisor.search_step"),  # 0 (no search) is allowed
        ("supervisor: {search_max: 0}", "supervisor.search_max"),
        ("X_WS: {rotation: !Rpy {deg: 18}}", "X_WS.rotation.deg"),  # one angle where three are needed
        ("X_WS: {rotation: !Rpy {deg: [0, 18]}}", "X_WS.rotation.deg"),
        ("X_WP: {rotation: !Rpy {yaw: 18}}", "X_WP.rotation.yaw"),
        ("X_WS: {rotation: !AngleAxis {angle_deg: 10, axis: [0, 1]}}", "X_WS.rotation.axis"),
        ("faults: {blackout_s: -1}", "faults.blackout_s"),
        ("faults: {blackout_camera: middle}", "faults.blackout_camera"),
        ("faults: {frame_drop_rate: 1.0}", "faults.frame_drop_rate"),
        ("faults: {noise_burst_std: 300}", "faults.noise_burst_std"),
        ("faults: {vacuum_drop_fraction: 1.5}", "faults.vacuum_drop_fraction"),
        ("suction_mode: weld\nfaults: {vacuum_drop_s: 1}", "faults.vacuum_drop_s"),  # a weld ignores the vacuum
        ("cameras: {enabled: false}\nfaults: {blackout_s: 1}", "faults"),
        ("faults: {blackout: 1}", "faults.blackout"),
    ],
)
def test_bad_field_is_named(text, field):
    with pytest.raises(ScenarioError) as info:
        scenario = load_scenario_text(text)
        if field == "X_WG_start":  # reachability is checked when the cell is built
            from eyehand.diagrams.station import make_station

            make_station(scenario)
    assert str(info.value).split(":")[0].endswith(field) or f"{field}:" in str(info.value), str(info.value)
    assert "schema" not in str(info.value) and "pybind11" not in str(info.value)  # Drake's words are not ours


def test_cli_reports_bad_file_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras:\n  fps: -5\n")
    result = subprocess.run(
        [sys.executable, "-m", "eyehand.diagrams.cli", "snapshot", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )
    assert result.returncode == 2
    assert "cameras.fps" in result.stderr and "Traceback" not in result.stderr
    missing = subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", "describe", "nope", "--out", "x"],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "nope" in missing.stderr and "Traceback" not in missing.stderr


def test_overrides_merge_and_name_bad_fields():
    scenario = load_scenario("pick-place-truth", ["cameras.fps=10", "X_WS.translation=[0.4, 0.1, 0.003]"])
    assert scenario.cameras.fps == 10 and scenario.cameras.fx == load_scenario("pick-place-truth").cameras.fx
    assert list(scenario.X_WS.translation) == [0.4, 0.1, 0.003]
    for bad, field in ((["cameras.fpz=1"], "cameras.fpz"), (["cameras.fps=-1"], "cameras.fps"), (["fps"], "--set")):
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            load_scenario("pick-place-truth", bad)


def test_set_indexes_list_elements_and_pose_angles():
    base = load_scenario("assembly-pbvs-pi")
    scenario = load_scenario("assembly-pbvs-pi", ["X_WS.translation[0]=0.47", "X_WS.rotation.deg[2]=18",
                                                  "X_WP.rotation.deg=[0, 0, -3]", "X_WS.translation[1]=0.05"])
    assert list(scenario.X_WS.translation) == [0.47, 0.05, 0.003]  # in order, each on the one before
    assert list(scenario.X_WS.rotation.value.deg) == [0, 0, 18]
    assert list(scenario.X_WP.rotation.value.deg) == [0, 0, -3]
    assert list(scenario.X_WP.translation) == list(base.X_WP.translation)  # the rest of the pose is kept
    # The angles of a pose that the scenario leaves unrotated (the identity) start from zero.
    assert list(load_scenario("pick-place-truth", ["X_WA.rotation.deg[2]=5"]).X_WA.rotation.value.deg) == [0, 0, 5]


@pytest.mark.parametrize("override, message", [
    ("X_WS.rotation.deg=18", "X_WS.rotation.deg: expected three finite angles [roll, pitch, yaw] in deg (got 18)"),
    ("X_WS.rotation.deg=[0, 18]", "X_WS.rotation.deg: expected three finite angles"),
    ("X_WS.rotation.yaw=18", "X_WS.rotation.yaw: unknown field (known: deg of !Rpy"),
    ("X_WS.translation[3]=0.4", "X_WS.translation[3]: X_WS.translation has 3 elements"),
    ("cameras.fps[0]=10", "cameras.fps[0]: cameras.fps is not a list, so it has no [0]"),
    ("X_WS.translation[x]=0.4", "--set 'X_WS.translation[x]=0.4': expected FIELD=VALUE"),
])
def test_malformed_overrides_name_the_field(override, message):
    # Before, each of these raised Drake's "The fields ['deg'] were unknown to the schema" or worked on a field
    # that the override did not name.
    with pytest.raises(ScenarioError) as info:
        load_scenario("pick-place-truth", [override])
    assert str(info.value).startswith(message), str(info.value)


@pytest.mark.parametrize("override, message", [
    ("X_WS.rotation.deg=18", "eyehand: error: X_WS.rotation.deg: expected three finite angles"),
    ("X_WG_start.translation[0]=3.0", "eyehand: error: X_WG_start: no joint configuration of arm6 reaches"),
])
def test_cli_names_a_bad_override_and_exits_2(tmp_path, override, message):
    result = subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", "run", "pick-place-truth", "--out",
                             str(tmp_path), "--no-replay", "--set", "cameras.enabled=false", "--set", override],
                            capture_output=True, text=True)
    assert result.returncode == 2 and result.stderr.startswith(message), result.stderr


def test_cli_set_option(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "eyehand.diagrams.cli", "snapshot", "arm6-eye-to-hand", "--out", str(tmp_path),
         "--set", "cameras.width=320", "--set", "cameras.height=240", "--set", "cameras.cx=159.5",
         "--set", "cameras.cy=119.5"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    import cv2

    assert cv2.imread(str(tmp_path / "left.png")).shape == (240, 320, 3)


def test_a_fixed_shell_is_welded_where_it_lies():
    # seed 001's target tasks never pick the shell: shell_fixed welds it at X_WS, so the plant has no free body
    # to step in contact with the mat; its pose in the plant is X_WS exactly.
    from eyehand.diagrams.station import cell_models, make_station

    free = load_scenario("seed001-pbvs", ["shell_fixed=false"])
    for scenario, extra in ((load_scenario("seed001-pbvs"), 0), (free, 7)):
        diagram = make_station(scenario)
        plant = diagram.GetSubsystemByName("plant")
        shell = plant.GetBodyByName("back_shell", cell_models(diagram).shell)
        assert shell.is_floating_base_body() == bool(extra)
        context = plant.CreateDefaultContext()
        p_WS = plant.EvalBodyPoseInWorld(context, shell).translation()
        # (1e-12 m: the pose composed through the table's frame, in floating point)
        np.testing.assert_allclose(p_WS, scenario.X_WS.translation, atol=1e-12)
    assert free.shell_fixed is False and load_scenario("seed001-pbvs").shell_fixed


def test_a_zero_search_step_turns_the_align_search_off():
    # 0 means "no search" (supervisor.search_step): the scenario takes it, and the task's Supervisor never searches.
    from eyehand.diagrams.tasks import make_task_diagram

    def searches(overrides):
        diagram = make_task_diagram(load_scenario("assembly-ibvs-eye-in-hand", overrides))
        return diagram.GetSubsystemByName("supervisor")._search

    assert searches([]) and not searches(["supervisor.search_step=0"])
