"""Pose from features: stereo triangulation and pose, closed-form planar pose."""
