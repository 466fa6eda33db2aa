"""Cameras and perception: the stereo camera, feature extraction, pose estimators, exact features."""
