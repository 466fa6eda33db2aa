# Seed 001: PI position-based visual control in the camera frame, 7-DOF arm, eye-in-hand, nine-dot target.
description: "7-DOF PA-10-like arm keeps the nine-dot target at (0, 0, 300 mm) in its camera (seed 001 PBVS-PI)"
arm: pa10
task: pbvs_track
t_max: 5.0
X_WG_start:
  translation: [0.56, 0.04, 0.33]
  rotation: !Rpy { deg: [180, 0, 10] }
cameras:
  mounting: eye_in_hand
  X_parent_rig:
    translation: [0.0, 0.08, 0.0]
    rotation: !Rpy { deg: [10, 0, 0] }
  baseline: 0.08
  vergence_deg: 4.0
  fx: 600.0
  fy: 600.0
  fps: 20.0
# The shell is never picked here: welded where it lies (its contact with the mat would cost most of the step).
shell_fixed: true
X_WS:
  translation: [0.45, 0.06, 0.003]
X_WP:
  translation: [0.45, -0.06, 0.007]
X_WO:
  translation: [0.63, 0.0, 0.002]
# The target's desired pose in the left camera: 300 mm ahead, facing the camera (the seed's (0, 0, 300 mm),
# RPY (0, 0, 0) in its frame convention; our O has +z out of the plate, towards the camera).
X_CO_desired:
  translation: [0.0, 0.0, 0.3]
  rotation: !Rpy { deg: [180, 0, 0] }
