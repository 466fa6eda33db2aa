# Seed 000 look-and-move with the stereo pair on the tool: pick by look-then-move (descending until the cup
# seals), place by the binocular IBVS on the phone's two sight dots seen through the shell's two holes.
description: "6-DOF arm, eye-in-hand stereo pair: look-then-move pick, binocular IBVS place through the shell's holes (seed 000 eq 28)"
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
  # The transfer ends 20 mm above the believed seat, where the dots show (at least in part) through the holes
  # within some 10 mm of the seat; the servoed align converges exponentially: give it time under error.
  transfer_height: 0.02
  timeout: 10.0
ibvs:
  gain: 3.0
  hover_m: 0.002
  # The probe: as deep as the dots lie below the rims at the hover (the shell's thickness plus the hover).
  probe_m: 0.005
