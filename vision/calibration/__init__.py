"""Calibration: Zhang's camera and stereo calibration, hand-eye (touched points, AX = XB)."""
