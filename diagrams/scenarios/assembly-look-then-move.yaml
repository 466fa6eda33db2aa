# Seed 000 look-then-move: the stereo pose of shell and phone from rendered images drives the pick and place.
description: "6-DOF arm, eye-to-hand stereo pair: look-then-move (seed 000 eq 23) from rendered images"
arm: arm6
task: look_then_move
# The physical suction force: the grasp comes from a vision estimate, so it is not the weld's nominal one.
suction_mode: force
plant_time_step: 0.001
X_WG_start:
  translation: [0.30, 0.25, 0.25]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_to_hand
  X_parent_rig:
    translation: [0.45, 0.0, 0.60]
    rotation: !Rpy { deg: [180, 0, 0] }
  baseline: 0.20
  vergence_deg: 9.5
  fx: 1000.0
  fy: 1000.0
X_WS:
  translation: [0.45, 0.06, 0.003]
  rotation: !Rpy { deg: [0, 0, 8] }
X_WP:
  translation: [0.45, -0.07, 0.007]
  rotation: !Rpy { deg: [0, 0, -5] }
# Success: the open loop's bound, 1 mm and 1 deg (the closed loops' are 0.5 and 0.2). Its place has no measurement at
# the seat: the tool goes to the believed seat and presses, and a shell landing flat there slides some 0.3-0.4 mm as
# it is pressed (0.54 mm measured eye-in-hand with exact calibration; 0.23 mm when the believed phone carried its
# stereo estimate's 0.1 deg tilt and the shell landed on an edge first).
success:
  placement_error_mm: 1.0
  placement_error_deg: 1.0
