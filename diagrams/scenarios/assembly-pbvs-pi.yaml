# Seed 001's PI position-based law on seed 000's task: the 7-DOF arm with the stereo pair on the tool picks the
# back shell and seats it on the phone; pick and place servo the triangulated pose of the shell's holes and of
# the phone's sight dots (seen through the holes) in the left camera, U = Kp e + Ki sum(e), mapped to the tool
# through the believed camera-to-tool relation (eq 12).
description: "7-DOF arm, eye-in-hand stereo pair: PI position-based pick and place through the shell's holes (seed 001 eq 11-12)"
arm: pa10
# The arm's base beside the parts (-y of them, facing +y): its forearm and wrist-pitch housing then stay on the
# far side of the tool from the rig (from the base at the origin, the housing, 50 mm in radius and 120 mm long
# across the arm's plane, fills the cameras' view).
X_WA:
  translation: [0.45, -0.55, 0.0]
  rotation: !Rpy { deg: [0, 0, 90] }
task: look_and_move
# The pick from the look and its probe take some 10 s, the whole task some 21 s.
t_max: 35.0
servo_law: pbvs_pi
suction_mode: force
plant_time_step: 0.001
# The look: the tool 0.40 m above the parts, both in view of the pair.
X_WG_start:
  translation: [0.45, -0.03, 0.40]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_in_hand
  # The rig of assembly-ibvs-eye-in-hand (the same cup, flange and shell): on a bracket 60 mm above the flange
  # face and 60 mm off the cup axis, pitched 19 deg back, the cameras 70 mm apart over the shell's two holes.
  X_parent_rig:
    translation: [0.0, -0.06, -0.06]
    rotation: !Rpy { deg: [-19, 0, 0] }
  baseline: 0.07
  vergence_deg: 6.0
  fx: 600.0
  fy: 600.0
  q1: -0.10
  q2: 0.03
  fps: 20.0
X_WS:
  translation: [0.45, 0.06, 0.003]
  rotation: !Rpy { deg: [0, 0, 8] }
X_WP:
  translation: [0.45, -0.06, 0.007]
  rotation: !Rpy { deg: [0, 0, -5] }
supervisor:
  # The transfer ends 20 mm above the believed seat and 40 mm short of it (along the tool's y, away from the
  # phone), where both cameras see both dots past the shell's far edge; the estimator's coarse stage takes D
  # from there until the dots show through the holes, at the pre-probe goal 7 mm above the seat (a far hole's
  # dot, seen at some 30 deg, shows in part only below some 13 mm: the pose needs each dot in both cameras).
  transfer_height: 0.02
  transfer_offset: [0.0, 0.04]
  # The pick servo from the look takes some 8 s (below), its probe and second servo 1.5 s more: the approach
  # phase ends at 9.4-10.3 s in the runs measured.
  timeout: 15.0
  # The pick servo starts at the look (no open-loop approach): under 10 mm, 3 deg and 3 % of calibration error
  # the believed shell is some 40 mm off and 10 deg tilted, and an approach there ended with the holes out of
  # view. The law's per-axis limit (ibvs.v_max in L) makes its path first close the error across the view,
  # then descend along the camera's axis: the holes stay in both views (at 0.2 m/s they left them at some
  # 0.22 m). The 0.33 m at 0.05 m/s take some 8 s.
  servo_pick_from_look: true
  # The pick's probe: the servo hovers 20 mm higher, the tool goes straight down by that, and the holes' motion
  # is the tool's descent as the pair sees it; the approach point then lies along it, not along the shell's
  # outline normal (3.6 deg off under 3 % intrinsic error: the cup 5.5 mm off the shell's centre, the shell
  # hanging 0.9 deg tilted on it).
  pick_probe_height: 0.02
pbvs_kp: 4.0
pbvs_ki: 4.0
ibvs:
  hover_m: 0.002
  # The probe: as deep as the dots lie below the rims at the hover (the shell's thickness plus the hover).
  probe_m: 0.005
# Success: the eye-in-hand closed loop, its cameras a few cm from the parts, seats the shell within 0.2 mm and
# 0.2 deg (the eye-to-hand one, from some 0.5 m away, within the default 0.5 mm and 0.5 deg).
success:
  placement_error_mm: 0.2
  placement_error_deg: 0.2
