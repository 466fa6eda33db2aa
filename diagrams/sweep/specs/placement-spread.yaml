# Pick-and-place success against the spread of where the back shell lies: ground truth (the physical layer's
# limit: reach, grasp and seating) and seed 000's look-then-move (the shell's pose from the stereo images).
description: "pick-and-place success against the shell's placement spread (ground truth vs look-then-move)"
scenarios: [pick-place-truth, assembly-look-then-move]
parameters:
  X_WS.translation[0]: {normal: [0, 0.015], offset: true}
  X_WS.translation[1]: {normal: [0, 0.015], offset: true}
trials: 100
seed: 0
timeout_s: 900
metrics: [success, placement_error_mm, placement_error_deg, max_slip_mm, final_phase, failure]
