# Seed 000 look-and-move with the stereo pair on the tool: the pick servoed from the look on the cup's bellows
# and the shell's holes (then down until the cup seals), the place by the binocular IBVS on the phone's two
# sight dots seen through the shell's two holes.
description: "6-DOF arm, eye-in-hand stereo pair: pick servoed from the look, binocular IBVS place through the shell's holes (seed 000 eq 28)"
arm: arm6
task: look_and_move
suction_mode: force
plant_time_step: 0.001
# The look: the tool 0.40 m above the parts, both in view of the pair.
X_WG_start:
  translation: [0.45, -0.03, 0.40]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_in_hand
  # Rig on a bracket 60 mm above the flange face E and 60 mm off the cup axis (along E -y, clear of the wrist),
  # pitched 19 deg back towards the axis; the cameras stand 70 mm apart, over the shell's two holes, so each
  # sees its own hole nearly head-on and the other at some 25 deg, both in front of the cup.
  X_parent_rig:
    translation: [0.0, -0.06, -0.06]
    rotation: !Rpy { deg: [-19, 0, 0] }
  baseline: 0.07
  vergence_deg: 6.0
  fx: 600.0
  fy: 600.0
  q1: -0.10
  q2: 0.03
X_WS:
  translation: [0.45, 0.06, 0.003]
  rotation: !Rpy { deg: [0, 0, 8] }
X_WP:
  translation: [0.45, -0.06, 0.007]
  rotation: !Rpy { deg: [0, 0, -5] }
supervisor:
  # The closed pick starts at the look (no open-loop approach): one off by the believed pose's error (some 40 mm
  # under 10 mm and 3 deg of hand-eye error and 3 % of intrinsic error) can end with the cup's bellows hiding a
  # hole from a camera; the servo's straight path in the cameras keeps the shell clear of the cup.
  servo_pick_from_look: true
  # The transfer ends 20 mm above the believed seat and 40 mm short of it (along the tool's y, away from the
  # phone), where both cameras see both sight dots past the shell's far edge (25 to 55 mm short: room for the
  # transfer's error); the place servo's coarse stage moves the holes over the dots from there. The servoed
  # align converges exponentially: give it time under error.
  transfer_height: 0.02
  transfer_offset: [0.0, 0.04]
  timeout: 10.0
ibvs:
  gain: 3.0
  hover_m: 0.002
  # The probe: as deep as the dots lie below the rims at the hover (the shell's thickness plus the hover).
  probe_m: 0.005
  # The pick servo covers the whole approach from the look, 0.35 m: at up to 0.2 m/s.
  pick_v_max: 0.2
# Success: the eye-in-hand closed loop, its cameras a few cm from the parts, seats the shell within 0.2 mm and
# 0.2 deg (the eye-to-hand one, from some 0.5 m away, within the default 0.5 mm and 0.5 deg).
success:
  placement_error_mm: 0.2
  placement_error_deg: 0.2
