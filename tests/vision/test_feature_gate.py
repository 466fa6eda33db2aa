"""The jump gate: features that move smoothly are kept, a one-frame jump is held back, a real jump confirmed."""

import numpy as np
import pytest

from eyehand.vision.features.gate import FeatureGateError, gate_jumps, new_tracks

# Gate of 20 px (the scenario default) against motions of a few px per frame (the align) and jumps of 25-200 px
# (the faults sweep's noisy frames).
JUMP = 20.0


def _run(frames, n=1):
    tracks, kept = new_tracks(n), []
    for index, uv, seen in frames:
        keep, tracks = gate_jumps(uv, seen, index, tracks, jump_px=JUMP)
        kept.append(keep.tolist())
    return kept, tracks


def test_a_feature_moving_fast_but_smoothly_is_kept_and_a_one_frame_jump_is_not():
    # 15 px per frame (under the gate) then 35 px per frame (over it, predicted by the track's velocity);
    # frame 6 jumps 100 px away for one frame and is held back; frame 7 continues the motion and is kept.
    u = [0.0, 15.0, 30.0, 65.0, 100.0, 135.0, 270.0, 205.0]
    frames = [(k, [[u[k], 50.0]], [1]) for k in range(len(u))]
    kept, tracks = _run(frames)
    assert kept == [[True]] * 6 + [[False], [True]]
    np.testing.assert_allclose(tracks[0, :2], [205.0, 50.0])


def test_a_real_jump_is_kept_once_a_second_frame_confirms_it():
    frames = [(0, [[10.0, 10.0]], [1]), (1, [[10.0, 10.0]], [1]), (2, [[200.0, 10.0]], [1]),
              (3, [[201.0, 10.0]], [1]), (4, [[202.0, 10.0]], [1])]
    kept, tracks = _run(frames)
    assert kept == [[True], [True], [False], [True], [True]]
    np.testing.assert_allclose(tracks[0, 2:4], [1.0, 0.0])  # the velocity after the restart: 1 px per frame


def test_after_long_unseen_the_track_predicts_no_motion():
    # Moving 10 px per frame, then unseen for 6 frames (a blackout, the tool held still): seen again where it
    # was last kept, it continues; a lost frame (index skipped) within 3 frames extrapolates.
    frames = [(0, [[0.0, 0.0]], [1]), (1, [[10.0, 0.0]], [1])] + [(k, [[0.0, 0.0]], [0]) for k in range(2, 8)]
    frames += [(8, [[12.0, 0.0]], [1]), (9, [[12.0, 0.0]], [1]), (11, [[12.0, 0.0]], [1])]
    kept, _ = _run(frames)
    assert kept[-3:] == [[True], [True], [True]]
    kept, _ = _run([(0, [[0.0, 0.0]], [1]), (1, [[10.0, 0.0]], [1]), (3, [[30.0, 0.0]], [1])])
    assert kept[-1] == [True]


def test_features_are_gated_each_on_its_own_and_zero_keeps_all():
    tracks = new_tracks(2)
    _, tracks = gate_jumps([[0.0, 0.0], [0.0, 0.0]], [1, 1], 0, tracks, jump_px=JUMP)
    keep, _ = gate_jumps([[1.0, 0.0], [90.0, 0.0]], [1, 1], 1, tracks, jump_px=JUMP)
    assert keep.tolist() == [True, False]
    keep, _ = gate_jumps([[1.0, 0.0], [90.0, 0.0]], [1, 1], 1, tracks, jump_px=0.0)
    assert keep.tolist() == [True, True]


def test_bad_input_names_the_problem():
    with pytest.raises(FeatureGateError, match="tracks"):
        gate_jumps([[0.0, 0.0]], [1], 0, new_tracks(2), jump_px=JUMP)
    with pytest.raises(FeatureGateError, match="jump_px"):
        gate_jumps([[0.0, 0.0]], [1], 0, new_tracks(1), jump_px=-1.0)


def test_a_feature_moving_steadily_faster_than_the_gate_is_lost_for_one_frame_only():
    # 25 px per frame from a standing start (jump_px 20): the second frame is held back, the third confirmed by
    # the raw detections' velocity, the rest continue the track (regression: without the raw velocity every
    # later frame was held back). A lost capture (index 5 skipped) is extrapolated over.
    frames = [(k, [[25.0 * k, 0.0]], [1]) for k in (0, 1, 2, 3, 4, 6, 7)]
    kept, tracks = _run(frames)
    assert kept == [[True], [False], [True], [True], [True], [True], [True]]
    np.testing.assert_allclose(tracks[0, 2:4], [25.0, 0.0])
