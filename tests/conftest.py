"""Shared fixtures: small scenarios built from YAML text, so tests state exactly what they use."""

from pathlib import Path

import pytest

from eyehand.diagrams.scenario import load_scenario_text

# Modules whose tests simulate whole tasks (closed loops, calibration procedures, sweeps, experiments, the
# notebooks): marked "simulation". `make test` runs everything; `make test-fast` leaves these out and keeps the
# unit, port-contract, scenario and command-line tests.
SIMULATION_MODULES = {
    "diagrams/test_analysis.py", "diagrams/test_assembly.py", "diagrams/test_bench_assembly.py",
    "diagrams/test_calibration_experiment.py", "diagrams/test_calibration_run.py", "diagrams/test_experiments.py",
    "diagrams/test_faults.py",
    "diagrams/test_pbvs.py", "diagrams/test_readme.py", "diagrams/test_run.py", "diagrams/test_sweep.py",
    "diagrams/test_workspace.py",
    "notebooks/test_notebooks.py",
}


def pytest_collection_modifyitems(config, items):
    tests = Path(__file__).parent
    for item in items:
        if Path(item.fspath).relative_to(tests).as_posix() in SIMULATION_MODULES:
            item.add_marker(pytest.mark.simulation)

# Two cameras 0.35 m above the shell with both optical centres over its top face: from there no side face of
# the 3 mm shell is visible, so its silhouette corners are exactly its top-face corners.
OVERHEAD = """
X_WG_start: {translation: [0.2, 0.35, 0.3], rotation: !Rpy {deg: [180, 0, 180]}}
cameras:
  mounting: eye_to_hand
  X_parent_rig: {translation: [0.46, 0.045, 0.35], rotation: !Rpy {deg: [180, 0, 3]}}
  baseline: 0.08
  fx: 800
  fy: 800
  q1: -0.25
  q2: 0.1
  fps: 10
X_WS: {translation: [0.45, 0.06, 0.003], rotation: !Rpy {deg: [0, 0, 10]}}
X_WP: {translation: [0.45, -0.09, 0.007]}
"""


@pytest.fixture
def overhead_text():
    return OVERHEAD


def scenario_from(text: str, **camera_overrides):
    """A validated Scenario from YAML text, with camera fields replaced by ``camera_overrides``."""
    import dataclasses as dc

    scenario = load_scenario_text(text)
    return dc.replace(scenario, cameras=dc.replace(scenario.cameras, **camera_overrides)).validate()


def pose_xyz_rpy(xyz, rpy):
    """A 4x4 pose from a position (m) and X-Y-Z fixed angles (rad), for tests of the vision layer."""
    import numpy as np

    from eyehand.vision.pose.stereo import rotation_from_fixed_angles_xyz

    X = np.eye(4)
    X[:3, :3] = rotation_from_fixed_angles_xyz(*rpy)
    X[:3, 3] = xyz
    return X
