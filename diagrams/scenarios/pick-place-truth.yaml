# Ground-truth pick and place (no vision in the loop): the physical layer every controller stands on.
description: "6-DOF arm picks the shell and seats it on the phone using true poses (suction, contact)"
arm: arm6
task: pick_place_truth
# The fast default that keeps contact correct: a weld holds the shell from the seal, 2 ms plant steps
# (the physical suction force at 1 ms is `suction_mode: force` with `plant_time_step: 0.001`).
suction_mode: weld
plant_time_step: 0.002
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
