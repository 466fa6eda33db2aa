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
