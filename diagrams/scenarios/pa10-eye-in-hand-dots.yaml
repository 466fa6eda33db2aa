# 7-DOF PA-10-like arm (seed 001), cameras on the tool, the nine-dot target beside the parts.
description: "7-DOF PA-10-like arm, stereo pair on the tool (eye-in-hand), nine-dot target (seed 001)"
arm: pa10
X_WG_start:
  translation: [0.52, 0.0, 0.33]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_in_hand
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
  fps: 20.0
X_WS:
  translation: [0.45, 0.06, 0.003]
X_WP:
  translation: [0.45, -0.06, 0.007]
X_WO:
  translation: [0.63, 0.0, 0.002]
