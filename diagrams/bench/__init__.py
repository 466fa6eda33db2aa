"""Benchmarks that print figures (never timed assertions): renders, whole assemblies, vision, calibration."""
