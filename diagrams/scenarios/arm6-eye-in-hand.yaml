# 6-DOF arm (seed 000), stereo pair on the tool looking along the cup axis, above the parts at the start.
description: "6-DOF arm, stereo pair on the tool (eye-in-hand), shell and phone on the table"
arm: arm6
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
  q1: -0.10
  q2: 0.03
  fps: 20.0
X_WS:
  translation: [0.45, 0.06, 0.003]
X_WP:
  translation: [0.45, -0.06, 0.007]
