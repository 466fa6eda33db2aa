# Calibration of the stereo pair fixed in the cell (eye-to-hand): the suction cup holds the chessboard by its
# back and the arm presents it to the cameras at varied places and tilts (see diagrams/calibration_run.py).
description: "Calibrate the fixed stereo pair (eye-to-hand): the arm presents the board; intrinsics, stereo, hand-eye"
arm: arm6
task: calibrate
# 5 ms plant steps, 2.5 times fewer than 2 ms: no contact matters here and every pose is read with the arm
# still; the inner loop's explicit Euler step is then 0.15 / omega_n of its 30 rad/s joint loop (stable).
plant_time_step: 0.005
# Twice the default pose gains: the arm settles at a station in half the time (same speed limits).
inner_loop:
  k_linear: 8.0
  k_angular: 8.0
# At the start the board is held up and aside (the cup pointing at the cameras, as at every station), out of
# the way of the cameras' view of the shell and phone.
X_WG_start:
  translation: [0.50, 0.28, 0.38]
  rotation: !Rpy { deg: [75, 0, 90] }
cameras:
  mounting: eye_to_hand
  # Rig beyond the far end of the table, looking back at the arm and 15 deg down, 0.55 m from (0.60, 0, 0.30)
  # where the arm holds the board up to it: camera x along world +y, optical axis (-cos 15, 0, -sin 15).
  # (Looking down more steeply would need the cup pointed up more than the wrist's pitch range allows.)
  X_parent_rig:
    translation: [1.131, 0.0, 0.442]
    rotation: !Rpy { deg: [-105, 0, 90] }
  baseline: 0.15
  # The optical axes cross 0.53 m in front of the rig.
  vergence_deg: 8.0
  width: 640
  height: 480
  fx: 800.0
  fy: 800.0
  cx: 319.5
  cy: 239.5
  # Barrel distortion, about 11 px at the image corners.
  q1: -0.12
  q2: 0.05
  # Captures are only needed once the arm is still: at 4 Hz the cameras render (and add noise) a fifth as
  # often as at the default 20 Hz during the moves, and a capture is at most 0.25 s away once the arm stops.
  fps: 4.0
  # Sensor noise (grey levels of 255), so that corner detection is not noise-free.
  noise_std: 2.0
# The parts lie nearer the arm than usual, where the cameras see them beyond the board's working space.
# The shell is never picked here: welded where it lies (its contact with the mat would cost most of the step).
shell_fixed: true
X_WS:
  translation: [0.25, 0.06, 0.003]
X_WP:
  translation: [0.25, -0.06, 0.007]
# The board held by its back on the cup face, face out (its +z along the cup axis G +z), its inner corner (4, 2)
# on the cup axis, 3 mm (the plate's thickness) beyond the cup face: the tool tip is then a point both cameras
# see (the touched points of seed 000's hand-eye method).
X_GK:
  translation: [0.0, 0.01, 0.003]
