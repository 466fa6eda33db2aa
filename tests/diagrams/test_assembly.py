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
    for name in ("left_features", "right_features", "shell_pose", "phone_pose", "cell/stereo_camera"):
        assert by_name[name]["update_period_s"] == pytest.approx(period), name
    assert by_name["cell/inner_loop"]["update_period_s"] == "continuous"
    assert by_name["cell/plant"]["update_period_s"] == pytest.approx(scenario.plant_time_step)
    assert by_name["cell/supervisor"]["update_period_s"] == pytest.approx(scenario.supervisor.period)


def test_assembly_builder_refuses_other_tasks():
    with pytest.raises(ValueError, match="task"):
        make_assembly_diagram(load_scenario("pick-place-truth"))
