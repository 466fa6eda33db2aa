# Do the closed loops hold beyond their own scenario? Every closed-loop assembly (binocular IBVS eye-to-hand and
# eye-in-hand, seed 001's PBVS-PI eye-in-hand) and, as the open-loop reference expected to miss under error,
# look-then-move, with the shell moved +-25 mm and yawed +-15 deg about its nominal pose, the phone moved
# +-10 mm and yawed +-5 deg, the controllers believing a hand-eye pose wrong by 0-10 mm and 0-3 deg and
# intrinsics wrong by 0-3 % (directions drawn from each trial's seed; see Scenario.calibration_error), rendered
# by VTK or GL (the sweep starts an Xvfb server for GL when there is no display). Success is each scenario's own
# bound (its `success` field): 0.2 mm / 0.2 deg eye-in-hand, 0.5 mm / 0.5 deg eye-to-hand.
description: "closed loops beyond their scenario: part placements and yaws, calibration errors, both renderers"
scenarios:
  - assembly-ibvs-eye-to-hand
  - assembly-ibvs-eye-in-hand
  - assembly-pbvs-pi
  - assembly-look-then-move
parameters:
  X_WS.translation[0]: {uniform: [-0.025, 0.025], offset: true}
  X_WS.translation[1]: {uniform: [-0.025, 0.025], offset: true}
  X_WS.rotation.deg[2]: {uniform: [-15, 15], offset: true}
  X_WP.translation[0]: {uniform: [-0.010, 0.010], offset: true}
  X_WP.translation[1]: {uniform: [-0.010, 0.010], offset: true}
  X_WP.rotation.deg[2]: {uniform: [-5, 5], offset: true}
  calibration_error.hand_eye_mm: {uniform: [0, 10]}
  calibration_error.hand_eye_deg: {uniform: [0, 3]}
  calibration_error.intrinsics_pct: {uniform: [0, 3]}
  cameras.renderer: {choice: [vtk, gl]}
# 4 scenarios x 40 repeats: in a repeat every scenario sees the same placements, errors and renderer.
trials: 160
seed: 0
timeout_s: 900
metrics: [success, placement_error_mm, placement_error_deg, max_slip_mm, final_phase, failure, servo_time_s,
          renderer, calibration_error.hand_eye.mm, calibration_error.hand_eye.deg, sim_time_s, wall_time_s]
