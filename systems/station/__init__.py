"""The station's hardware systems: the inner loop, the suction gripper, a moving target."""
