"""seed000-workspace: the assembly workspace is a subset of the arm's, and differs between the two mountings."""

import json

import pytest

from eyehand.diagrams.experiments.workspace import POS_BOUND_MM, ROT_BOUND_DEG, seed000_workspace


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    # A 100 mm grid and a few heights instead of 25 mm and 28 (`eyehand experiment seed000-workspace`).
    out = tmp_path_factory.mktemp("workspace")
    seed000_workspace(out, step=0.1, heights=[0.5, 0.3, 0.2, 0.15, 0.1, 0.06])
    return out


def test_the_fixed_rig_limits_eye_to_hand_and_the_arm_limits_eye_in_hand(report):
    r = json.loads((report / "report.json").read_text())
    e2h, eih = r["eye_to_hand"], r["eye_in_hand"]
    # Eye-to-hand: the fixed pair sees only part of what the arm reaches (seed 000: a subset of the arm's
    # workspace); eye-in-hand: the pair goes where the arm goes, so nearly all of the reach is seen.
    assert 0 < e2h["seen_area_m2"] < 0.5 * e2h["reachable_area_m2"]
    assert eih["seen_area_m2"] >= 0.8 * eih["reachable_area_m2"]
    assert eih["usable_area_m2"] > 2 * e2h["usable_area_m2"] > 0
    # Usable points meet the bound by definition; the eye-in-hand pair, 0.3 m up with a 0.08 m baseline at
    # fx 600, is the more precise here (its view is nearer: 0.2 mm against 0.6 mm at 0.6 m with fx 1000).
    for s in (e2h, eih):
        assert s["pos_err_mm_max"] <= POS_BOUND_MM and s["rot_err_deg_max"] <= ROT_BOUND_DEG
    assert eih["pos_err_mm_mean"] < e2h["pos_err_mm_mean"]


def test_the_eye_in_hand_pair_loses_binocular_overlap_coming_down(report):
    r = json.loads((report / "report.json").read_text())["eye_in_hand"]
    lost = r["binocular_overlap_lost_below_m"]
    # Seen whole in both images from 0.5 m down to 0.15 m of tool height; lost by 0.1 m (the shell, 150 mm
    # long, no longer fits both views that close).
    assert lost is not None and 0.06 <= lost <= 0.15
    above = [row for row in r["descent"] if row["height_m"] > lost]
    assert above and all(row["seen"] for row in above)
    for name in ("summary.md", "workspace.png", "eye_in_hand_descent.png"):
        assert (report / name).stat().st_size > 0
