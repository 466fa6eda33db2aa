# How much calibration error does each controller tolerate? Seed 000's look-then-move (open loop) against
# image-based look-and-move (eye-to-hand and eye-in-hand) and PBVS-PI, each believing a wrong hand-eye pose
# and wrong intrinsics while the simulator keeps the truth (see Scenario.calibration_error).
description: "calibration-error robustness: look-then-move vs IBVS (eye-to-hand, eye-in-hand) vs PBVS-PI"
scenarios:
  - assembly-look-then-move
  - assembly-ibvs-eye-to-hand
  - assembly-ibvs-eye-in-hand
  - assembly-pbvs-pi
parameters:
  calibration_error.hand_eye_mm: {grid: [0, 2, 5, 10]}
  calibration_error.hand_eye_deg: {grid: [0, 1, 3]}
  calibration_error.intrinsics_pct: {uniform: [0, 3]}
# 4 controllers x 12 error levels x 2 repeats; every controller sees the same error directions in a repeat.
trials: 96
seed: 0
timeout_s: 900
metrics: [success, placement_error_mm, placement_error_deg, max_slip_mm, final_phase, failure, sim_time_s,
          wall_time_s]
