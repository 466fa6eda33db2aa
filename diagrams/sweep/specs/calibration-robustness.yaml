# How much calibration error does each controller tolerate? Seed 000's look-then-move (open loop, eye-to-hand
# and eye-in-hand) against image-based look-and-move (eye-to-hand) and seed 001's PBVS-PI (eye-in-hand,
# tracking the dot target: its metric is final_pose_error_mm), each believing a wrong hand-eye pose and wrong
# intrinsics while the simulator keeps the truth (see Scenario.calibration_error); and the eye-in-hand IBVS
# through the shell's holes.
description: "calibration-error robustness: look-then-move vs binocular IBVS vs PBVS-PI"
scenarios:
  - assembly-look-then-move
  - assembly-look-then-move-eye-in-hand
  - assembly-ibvs-eye-to-hand
  - assembly-ibvs-eye-in-hand
  - seed001-pbvs
parameters:
  calibration_error.hand_eye_mm: {grid: [0, 2, 5, 10]}
  calibration_error.hand_eye_deg: {grid: [0, 1, 3]}
  calibration_error.intrinsics_pct: {uniform: [0, 3]}
# 5 set-ups x 12 error levels x 2 repeats; every set-up sees the same error directions in a repeat.
trials: 120
seed: 0
timeout_s: 900
metrics: [success, placement_error_mm, placement_error_deg, max_slip_mm, final_pose_error_mm,
          final_pose_error_deg, final_phase, failure, sim_time_s, wall_time_s]
