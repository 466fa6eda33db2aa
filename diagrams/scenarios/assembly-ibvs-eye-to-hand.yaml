# Seed 000 look-and-move: the pick's look-then-move approach refined by servoing the cup's bellows onto the
# shell, the place by the binocular staged IBVS on the shell's servo marks.
description: "6-DOF arm, eye-to-hand stereo pair: look-then-move pick refined by a servo, binocular staged IBVS place (seed 000 eq 28)"
arm: arm6
task: look_and_move
suction_mode: force
plant_time_step: 0.001
X_WG_start:
  translation: [0.30, 0.25, 0.25]
  rotation: !Rpy { deg: [180, 0, 180] }
cameras:
  mounting: eye_to_hand
  # In front of the parts (-y side), looking down at 37 deg from the vertical, so that the arm over the parts
  # does not hide the carried shell's marks; the baseline runs along the parts (world x).
  X_parent_rig:
    translation: [0.45, -0.40, 0.55]
    rotation: !Rpy { deg: [-143.471, 0, 0] }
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
supervisor:
  # The servoed phases (approach refinement, align) converge exponentially; give them time under error.
  timeout: 10.0
ibvs:
  gain: 3.0
