# Seed 001's PBVS-PI loop against the camera's frame rate and its output latency: the final pose error of the
# target in the camera after t_max measures convergence (slow frames and long delays make the PI loop
# oscillate or diverge). The target is placed with a few millimetres of spread so repeats differ.
description: "PBVS-PI convergence against camera frame rate and latency (seed 001)"
scenarios: [seed001-pbvs]
parameters:
  cameras.fps: {grid: [5, 10, 20, 30]}
  cameras.delay_frames: {grid: [0, 1, 2, 4]}
  X_WO.translation[0]: {normal: [0, 0.005], offset: true}
  X_WO.translation[1]: {normal: [0, 0.005], offset: true}
# 16 grid points x 3 repeats.
trials: 48
seed: 0
timeout_s: 600
metrics: [success, final_pose_error_mm, final_pose_error_deg, real_time_factor]
