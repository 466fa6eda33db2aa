"""Drake-free math: camera models, features, pose, calibration, control laws."""
