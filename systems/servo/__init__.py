"""The visual servos: IBVS (eye-to-hand, eye-in-hand, point), PBVS-PI, their shared inputs."""
