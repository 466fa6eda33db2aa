# Calibration of the stereo pair carried on the tool (eye-in-hand): the arm moves the cameras over the
# chessboard lying on the table, then touches board corners with the cup (see diagrams/calibration_run.py).
description: "Calibrate the stereo pair on the tool (eye-in-hand): board on the table; intrinsics, stereo, hand-eye"
arm: arm6
task: calibrate
# 5 ms plant steps, 2.5 times fewer than 2 ms: no contact matters here and every pose is read with the arm
# still; the inner loop's explicit Euler step is then 0.15 / omega_n of its 30 rad/s joint loop (stable).
plant_time_step: 0.005
# Twice the default pose gains: the arm settles at a station in half the time (same speed limits).
inner_loop:
  k_linear: 8.0
  k_angular: 8.0
# The start view is that of arm6-eye-in-hand: both cameras see the shell and the phone.
X_WG_start:
  translation: [0.45, 0.0, 0.30]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_in_hand
  # Rig on the flange E, 80 mm off the cup axis along E +y, pitched 10 deg so it looks under the cup.
  X_parent_rig:
    translation: [0.0, 0.08, 0.0]
    rotation: !Rpy { deg: [10, 0, 0] }
  baseline: 0.08
  vergence_deg: 4.0
  width: 640
  height: 480
  fx: 600.0
  fy: 600.0
  cx: 319.5
  cy: 239.5
  # Barrel distortion, about 15 px at the image corners: an estimate without it would be far off.
  q1: -0.10
  q2: 0.03
  # Captures are only needed once the arm is still: at 4 Hz the cameras render (and add noise) a fifth as
  # often as at the default 20 Hz during the moves, and a capture is at most 0.25 s away once the arm stops.
  fps: 4.0
  # Sensor noise (grey levels of 255), so that corner detection is not noise-free.
  noise_std: 2.0
# The shell is never picked here: welded where it lies (its contact with the mat would cost most of the step).
shell_fixed: true
X_WS:
  translation: [0.45, 0.06, 0.003]
X_WP:
  translation: [0.45, -0.06, 0.007]
# The board beside the parts (its plate 240 x 180 mm rests on the table), long side along the world x axis.
X_WK:
  translation: [0.45, 0.25, 0.003]
