# 6-DOF arm (seed 000), stereo pair fixed above the cell looking down at the parts.
description: "6-DOF arm, stereo pair fixed in the cell (eye-to-hand), shell and phone on the table"
arm: arm6
X_WG_start:
  translation: [0.25, 0.30, 0.30]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_to_hand
  # Rig 0.60 m above the parts, optical axes down: camera x along world +x, y along world -y.
  X_parent_rig:
    translation: [0.45, 0.0, 0.60]
    rotation: !Rpy { deg: [180, 0, 0] }
  baseline: 0.20
  vergence_deg: 9.5
  width: 640
  height: 480
  fx: 1000.0
  fy: 1000.0
  cx: 319.5
  cy: 239.5
  q1: -0.12
  q2: 0.05
  fps: 20.0
X_WS:
  translation: [0.45, 0.06, 0.003]
X_WP:
  translation: [0.45, -0.06, 0.007]
