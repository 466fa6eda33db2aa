"""vs-canonical: the classic visual servoing cases reproduce the literature's figures and failures."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyehand.diagrams.cli import main
from eyehand.vision.free_camera import se3_exp


def test_se3_exponential_of_a_screw_motion():
    # A twist [v; w] held for dt: pure translation moves by v dt; a turn about z with v along x sweeps an arc.
    X = se3_exp(np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), 2.0)
    np.testing.assert_allclose(X[:3, 3], [0.2, 0.0, 0.0], atol=1e-15)
    X = se3_exp(np.array([1.0, 0.0, 0.0, 0.0, 0.0, np.pi]), 1.0)  # half a turn of radius 1 / pi
    np.testing.assert_allclose(X[:3, :3], Rotation.from_rotvec([0, 0, np.pi]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(X[:3, 3], [0.0, 2 / np.pi, 0.0], atol=1e-12)


def test_vs_canonical_reproduces_visp_and_the_classic_failures(tmp_path, capsys):
    assert main(["experiment", "vs-canonical", "--out", str(tmp_path)]) == 0
    runs = json.loads((tmp_path / "report.json").read_text())["runs"]
    # ViSP's tutorial-ibvs-4pts takes 191 iterations with the current interaction matrix; the same law,
    # start, gain, rate and threshold here take exactly that many (the SE(3) integration is the same).
    assert runs["ibvs_current"]["samples_to_converge"] == 191
    assert all(runs[name]["converged"] for name in ("ibvs_desired", "ibvs_mean", "pbvs"))
    # 90 deg about the optical axis: IBVS retreats (here 0.32 m from 0.75 m) and converges; PBVS does not move
    # along the axis. 180 deg: IBVS with the current matrix retreats without end and fails; PBVS converges.
    assert runs["rot90_ibvs"]["converged"] and runs["rot90_ibvs"]["max_retreat_m"] > 0.2
    assert runs["rot90_pbvs"]["max_retreat_m"] == pytest.approx(0.0, abs=1e-9)
    assert not runs["rot180_ibvs"]["converged"] and runs["rot180_pbvs"]["converged"]
    for name in ("summary.md", "ibvs_current.png", "rot90_ibvs.png", "rot180_ibvs.png", "pbvs.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "191 (ViSP" in (tmp_path / "summary.md").read_text()


def test_experiment_alone_lists_and_an_unknown_name_is_named(capsys):
    assert main(["experiment"]) == 0
    assert "vs-canonical" in capsys.readouterr().out
    assert main(["experiment", "nope", "--out", "/tmp/x"]) == 2
    assert "experiment: 'nope'" in capsys.readouterr().err
