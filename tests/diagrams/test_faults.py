"""Faults a real cell has, injected from the scenario: each closed loop holds still while blind and resumes, or
fails safe with the reason in the report. One whole-task simulation per fault (shortened as in test_assembly)."""

from eyehand.diagrams.run import run_scenario
from eyehand.diagrams.scenario import load_scenario

# As test_assembly's SHORT: the weld holds the shell from the seal, the plant steps 2 ms, shorter lift, retreat
# and release; vision, the servos and the seat unchanged.
SHORT = ["suction_mode=weld", "plant_time_step=0.002", "supervisor.lift_height=0.04",
         "supervisor.retreat_height=0.01", "supervisor.release_dwell=0.2"]


def test_a_blackout_during_the_pick_servo_holds_the_tool_still_and_the_task_resumes():
    # Both cameras black for 0.5 s in the middle of PBVS-PI's pick servo (its approach runs from the look to
    # about 9.6 s in this shortened scenario). That servo steers on a goal kept in a fixed frame when a part is
    # hidden; a camera that sees nothing at all is not that, and the tool must stay still until it sees again.
    # Still: the tool moved under 0.05 mm from 0.3 s after the blackout began (the next capture, then the arm
    # stopping: its inner loop overshoots by some 0.5 mm when the twist is zeroed mid-motion and settles to
    # 0.01 mm in 0.25 s) to its end; the servo's twist is zero from the first black frame. The task then seats
    # the shell within the scenario's own bounds (0.2 mm, 0.2 deg).
    r = run_scenario(load_scenario("assembly-pbvs-pi", SHORT + [
        "faults.blackout_start_s=5.0", "faults.blackout_s=0.5"]), name="blackout")
    assert r["blind_motion_mm"] is not None and r["blind_motion_mm"] < 0.05, r
    assert r["success"], r


def test_lost_frames_never_drive_the_servo_twice_on_one_image():
    # A third of the captures lost (each one drawn from the seed): the features of a frame shown again read
    # not visible (no new measurement), so the eye-to-hand IBVS holds for that sample rather than act twice
    # on one image, and seats the shell within its bounds (0.5 mm, 0.5 deg), if more slowly.
    r = run_scenario(load_scenario("assembly-ibvs-eye-to-hand", SHORT + ["faults.frame_drop_rate=0.33"]),
                     name="lost frames")
    assert r["success"], r


def test_a_burst_of_image_noise_during_the_place_servo_is_ridden_out():
    # 0.4 s of 40 grey levels of extra noise (of 255; the scenario's own is 0) in both images while the
    # eye-in-hand IBVS aligns the shell (align from about 5.8 s here): features the burst spoils read not
    # visible or noisy, the servo holds or steers on them briefly, and still seats the shell within 0.2 mm and
    # 0.2 deg.
    r = run_scenario(load_scenario("assembly-ibvs-eye-in-hand", SHORT + [
        "faults.noise_burst_start_s=6.5", "faults.noise_burst_s=0.4", "faults.noise_burst_std=40"]), name="noise")
    assert r["success"], r


def test_a_vacuum_drop_during_the_transfer_fails_safe_with_the_reason():
    # The vacuum pressure falls to a tenth at 4.6 s, in the transfer of pick-place-truth with the suction
    # force (its transfer runs from 4.1 to 5.4 s): the Supervisor sees the cup's pull under min_pull and fails
    # at once, saying so, with the tool held still (the Supervisor's own test); the run reports it.
    r = run_scenario(load_scenario("pick-place-truth", [
        "suction_mode=force", "plant_time_step=0.001", "faults.vacuum_drop_start_s=4.6",
        "faults.vacuum_drop_s=5"]), name="vacuum")
    assert not r["success"] and r["final_phase"] == "failed", r
    assert r["failure"].startswith("the suction's pull fell to"), r["failure"]
    assert "during transfer" in r["failure"], r["failure"]
