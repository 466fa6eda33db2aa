# Do the closed loops ride out a real cell's camera faults? Every closed-loop assembly with both cameras
# blacking out once (at a random time in the task, for up to 0.5 s), a share of the captures lost (up to 20 %)
# and a burst of image noise (up to 0.3 s of 30 grey levels), on top of the generalisation sweep's placement
# spread. The loops must hold still while blind and resume (each trial's report gives blind_motion_mm, how far
# the tool moved while the cameras saw nothing) or fail safe with the reason. A vacuum fault fails the task
# by design (eyehand.systems.task.supervisor, min_pull), so it is not drawn here; tests/diagrams/test_faults.py
# runs one.
description: "closed loops under camera faults: a blackout, lost frames, a burst of noise"
scenarios:
  - assembly-ibvs-eye-to-hand
  - assembly-ibvs-eye-in-hand
  - assembly-pbvs-pi
parameters:
  X_WS.translation[0]: {uniform: [-0.025, 0.025], offset: true}
  X_WS.translation[1]: {uniform: [-0.025, 0.025], offset: true}
  X_WS.rotation.deg[2]: {uniform: [-15, 15], offset: true}
  faults.blackout_start_s: {uniform: [2, 12]}
  faults.blackout_s: {uniform: [0, 0.5]}
  faults.frame_drop_rate: {uniform: [0, 0.2]}
  faults.noise_burst_start_s: {uniform: [2, 12]}
  faults.noise_burst_s: {uniform: [0, 0.3]}
# 3 scenarios x 10 repeats: in a repeat every scenario sees the same placement and faults.
trials: 30
seed: 0
timeout_s: 900
metrics: [success, placement_error_mm, placement_error_deg, final_phase, failure, blind_motion_mm, servo_time_s,
          sim_time_s, wall_time_s]
