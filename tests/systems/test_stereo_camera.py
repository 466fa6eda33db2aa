"""StereoCamera: port contract, capture timing, delay, noise and determinism, on the real cell."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.sensors import ImageRgba8U

from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.station import make_simulator, station_of
from eyehand.diagrams.tasks import make_task_diagram
from tests.conftest import OVERHEAD, scenario_from


def _simulate(scenario, t_end):
    diagram = make_task_diagram(scenario)
    simulator = make_simulator(diagram)
    if t_end > 0:
        simulator.AdvanceTo(t_end)
    return diagram, simulator.get_context()


def test_port_contract():
    diagram = make_task_diagram(scenario_from(OVERHEAD))
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    assert [camera.get_input_port(i).get_name() for i in range(camera.num_input_ports())] == ["query_object"]
    assert [camera.get_output_port(i).get_name() for i in range(camera.num_output_ports())] == [
        "left_image", "right_image", "X_WL", "X_WR", "frame_stamp"]
    assert camera.query_object_input_port().get_name() == "query_object"
    context = diagram.CreateDefaultContext()
    camera_context = camera.GetMyContextFromRoot(context)
    image = camera.left_image_output_port().Eval(camera_context)
    assert isinstance(image, ImageRgba8U) and (image.width(), image.height()) == (640, 480)
    assert isinstance(camera.X_WR_output_port().Eval(camera_context), RigidTransform)
    # Outputs come from state only: no direct feedthrough from the scene to the images.
    assert not camera.HasAnyDirectFeedthrough()
    # Before any capture the stamp says so, and the image is black.
    np.testing.assert_array_equal(camera.frame_stamp_output_port().Eval(camera_context), [-1, -1])
    assert image.data[..., :3].max() == 0


@pytest.mark.parametrize("fps", [10.0, 25.0])
def test_renders_only_at_fps(fps):
    # Advancing to 0.6 s the camera has captured at t = 0 (initialisation) and at every k / fps < 0.6 s (Drake
    # applies the update due at the end time at the start of the next step): exactly ceil(0.6 fps) captures,
    # whatever the plant's 1 ms step (600 steps).
    diagram, context = _simulate(scenario_from(OVERHEAD, fps=fps), 0.6)
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    camera_context = camera.GetMyContextFromRoot(context)
    expected = int(np.ceil(0.6 * fps - 1e-9))
    assert camera.captures_so_far(camera_context) == expected
    stamp = camera.frame_stamp_output_port().Eval(camera_context)
    # The newest frame was captured at the last multiple of the period (to 1 us, the event-time rounding).
    assert stamp[0] == pytest.approx((expected - 1) / fps, abs=1e-6)


def test_output_delay_in_frames():
    # With a delay of 2 frames the images shown at t were captured 2 periods earlier.
    diagram, context = _simulate(scenario_from(OVERHEAD, fps=10.0, delay_frames=2), 0.55)
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    camera_context = camera.GetMyContextFromRoot(context)
    newest = camera.newest_frame(camera_context)
    time_shown, index_shown = camera.frame_stamp_output_port().Eval(camera_context)
    assert newest.index == 5 and index_shown == 3
    assert time_shown == pytest.approx(0.3, abs=1e-6)
    # Early on, before the first delayed frame arrives, the output is the "no image yet" frame.
    diagram, context = _simulate(scenario_from(OVERHEAD, fps=10.0, delay_frames=2), 0.15)
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    np.testing.assert_array_equal(
        camera.frame_stamp_output_port().Eval(camera.GetMyContextFromRoot(context)), [-1, -1])


def test_noise_is_seeded_and_has_the_configured_spread():
    def left(seed, noise):
        scenario = scenario_from(OVERHEAD, noise_std=noise, q1=0.0, q2=0.0)
        scenario.random_seed = seed
        diagram, context = _simulate(scenario, 0.0)
        return np.array(diagram.GetOutputPort("camera.left_image").Eval(context).data[..., :3], dtype=float)

    clean = left(0, 0.0)
    a, b, c = left(7, 4.0), left(7, 4.0), left(8, 4.0)
    np.testing.assert_array_equal(a, b)  # same seed, same numbers
    assert np.abs(a - c).max() > 0  # another seed, other numbers
    # Away from saturation (rendered levels 30..225) the residual is the added noise: its spread must be
    # within 5% of 4 grey levels (about 1e6 samples; rounding to integers adds 1/12 to the variance).
    free = (clean > 30) & (clean < 225)
    spread = np.std((a - clean)[free])
    assert spread == pytest.approx(np.sqrt(16 + 1 / 12), rel=0.05)


def test_eye_in_hand_cameras_ride_on_the_flange():
    scenario = load_scenario("arm6-eye-in-hand")
    diagram, context = _simulate(scenario, 0.0)
    plant = station_of(diagram).GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(context)
    X_WE = plant.GetFrameByName("flange").CalcPoseInWorld(plant_context)
    X_WL = diagram.GetOutputPort("camera.X_WL").Eval(context)
    X_WR = diagram.GetOutputPort("camera.X_WR").Eval(context)
    # The rig is 80 mm off the cup axis and the baseline 80 mm: L and R are 80 mm apart, both near E (1e-9 m,
    # rounding only).
    assert np.linalg.norm(X_WL.translation() - X_WR.translation()) == pytest.approx(0.08, abs=1e-9)
    p_EL = (X_WE.inverse() @ X_WL).translation()
    np.testing.assert_allclose(p_EL, [-0.04, 0.08, 0.0], atol=1e-9)


def test_injected_faults_black_out_lose_and_add_noise_to_frames():
    # The scenario's faults reach the camera: the left camera black from 0.1 s for 0.1 s (its captures at 0.1
    # and 0.15 s), a burst of 40 grey levels of noise from 0.3 s for 0.1 s, and half the captures lost, which
    # show the previous frame again under its stamp. Exact: black is 0, and a lost capture's frame is the
    # previous object itself; the burst's noise is measured against the same scene without it (the grey
    # levels' standard deviation of the difference, 40 within 10 %, the clipping at 0 and 255 narrowing it).
    import dataclasses as dc

    base = scenario_from(OVERHEAD, fps=20.0)
    faults = dc.replace(base.faults, blackout_start_s=0.1, blackout_s=0.1, blackout_camera="left",
                        noise_burst_start_s=0.3, noise_burst_s=0.1, noise_burst_std=40.0)
    diagram = make_task_diagram(dc.replace(base, faults=faults).validate())
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    simulator = make_simulator(diagram)
    context = camera.GetMyContextFromRoot(simulator.get_context())
    frames = {}
    for k in range(10):
        simulator.AdvanceTo(k * 0.05 + 0.001)
        frames[k] = camera.newest_frame(context)
    assert frames[2].left[..., :3].max() == 0 and frames[3].left[..., :3].max() == 0  # black
    assert frames[2].right[..., :3].max() > 0 and frames[4].left[..., :3].max() > 0  # the right one, and after
    clean = frames[5].right.astype(float)  # the scene is static: every clean frame is the same
    np.testing.assert_array_equal(frames[9].right, frames[5].right)
    burst = frames[6].right.astype(float)
    assert np.std((burst - clean)[..., :3]) == pytest.approx(40.0, rel=0.1)
    lossy = dc.replace(base, faults=dc.replace(base.faults, frame_drop_rate=0.5)).validate()
    diagram = make_task_diagram(lossy)
    camera = station_of(diagram).GetSubsystemByName("stereo_camera")
    simulator = make_simulator(diagram)
    context = camera.GetMyContextFromRoot(simulator.get_context())
    stamps = []
    for k in range(1, 21):
        simulator.AdvanceTo(k * 0.05 + 0.001)
        stamps.append(camera.frame_stamp_output_port().Eval(context)[1])
    assert camera.captures_so_far(context) == 21
    lost = sum(1 for a, b in zip(stamps[:-1], stamps[1:], strict=True) if a == b)
    assert 4 <= lost <= 16, stamps  # 19 chances at 0.5 (a 99.8 % binomial interval)
    assert sorted(stamps) == stamps  # a lost capture never shows a newer frame than it had
