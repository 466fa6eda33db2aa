"""Task systems: the Supervisor's phases, the look-then-move and kinematic planners."""
