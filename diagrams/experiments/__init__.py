"""The papers' and the literature's experiments: seed 001's and ViSP's cases, seed 000's calibration claim,
the workspace."""
