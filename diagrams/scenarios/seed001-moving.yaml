# Seed 001 Figs 10-11: the nine-dot target moved by a hand, the 7-DOF arm keeps it at (0, 0, 300 mm) in its
# eye-in-hand camera with the PI position-based law (seed001-pbvs with the target raised and moving).
description: "seed 001 moving target: PBVS-PI keeps a hand-moved dot target at (0, 0, 300 mm) in the camera"
arm: pa10
task: pbvs_track
t_max: 12.0
# The camera starts at the desired pose: X_WO X_CO_desired^-1 X_GL^-1 with the true X_GL (computed once with
# eyehand.diagrams.assembly.tool_to_camera), so the tracking error is the motion's alone.
X_WG_start:
  translation: [0.66344, 0.06489, 0.30476]
  rotation: !Rpy { deg: [170, 4, 0] }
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
# The rest pose of the target, held 100 mm above the table so that it can move down and tilt freely.
X_WO:
  translation: [0.63, 0.0, 0.10]
# A slow hand: 20-40 mm and 10-15 deg, periods of 5.6-10 s, faded in over 1 s (up to 81 mm/s and 19 deg/s
# while it fades in, 48 mm/s and 11 deg/s after).
target_motion:
  amplitude_m: [0.04, 0.03, 0.02]
  amplitude_deg: [10.0, 15.0, 10.0]
  frequency_hz: [0.15, 0.12, 0.18, 0.1, 0.12, 0.11]
  phase_deg: [0.0, 90.0, 45.0, 30.0, 0.0, 60.0]
  ramp_s: 1.0
X_CO_desired:
  translation: [0.0, 0.0, 0.3]
  rotation: !Rpy { deg: [180, 0, 0] }
# The PI gains, from the stability analysis of this loop (`eyehand analyze stability seed001-moving --out DIR
# --no-simulation --set pbvs_kp=5 --set pbvs_ki=1`): at 20 Hz its critical Kp (Ki/Kp = 0.2) is 42.8 /s with no
# frame of delay and 15.7 /s with one, so Kp 5 /s keeps a gain margin of 3 even with a frame of delay (8.6
# without). seed001-pbvs's 1.5 /s lags this hand by 48 mm; 5 /s by 27 mm, under the paper's 35.5 mm.
pbvs_kp: 5.0
pbvs_ki: 1.0
