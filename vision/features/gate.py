"""A gate on features that jump between frames: one frame's false detection is no measurement.

Under a burst of image noise the detectors now and then take a noise blob for a mark or order a part's
features wrongly for one frame (the ``faults`` sweep's trial 24: marks 25-200 px off for two frames while the
shell moved some 3 px per frame); a servo that acts on such a frame commands a motion from corrupted data. Real
features move smoothly between frames, so each feature's track predicts where it must show next (its last
kept position moved on at its last velocity, in pixels per frame) and a detection further than ``jump_px``
from there is held back (reported unseen for that frame). A feature that truly jumped (a part bumped, a
feature seen again after long) shows where its raw detections predict it in the next frame: that one is kept
and restarts the track. Pure functions on arrays; the FeatureExtractor holds the tracks.
"""

import numpy as np

# A track's columns: the last kept (u, v), its velocity (du, dv) in pixels per frame, the frame index of the last
# kept detection (-1: none); then the same of the raw detections, kept or not: the last frame's (u, v), its
# velocity from the raw detection before, its frame index (-1: the last frame did not detect the feature).
TRACK_COLUMNS = 10
_MAX_PREDICTION_FRAMES = 3  # beyond this many frames since the last kept detection the track predicts no motion


class FeatureGateError(ValueError):
    """Malformed input to the gate."""


def new_tracks(n: int) -> np.ndarray:
    """N empty tracks (N x TRACK_COLUMNS)."""
    tracks = np.zeros((n, TRACK_COLUMNS))
    tracks[:, 4] = -1.0
    tracks[:, 9] = -1.0
    return tracks


def gate_jumps(uv, seen, index: int, tracks, *, jump_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Keeps each detection that continues its track, for frame ``index``.

    Args:
        uv, seen: this frame's N x 2 detections (pixels) and N flags.
        index: this frame's index (frames are numbered in capture order; a lost capture skips a number).
        tracks: N x TRACK_COLUMNS, from :func:`new_tracks` or the previous call.
        jump_px: how far (pixels) from its prediction a detection may lie and be kept; 0 keeps every one.

    Returns:
        (the N flags of the detections kept, the new tracks). A feature with no track yet is kept (its first
        detection starts one). The track predicts the last kept position moved on at its velocity (more than 3
        frames after it, the position itself); a detection further than ``jump_px`` from there is kept only when the
        last frame's raw detection (kept or not) lies within ``jump_px`` of it, as it stands or moved on at the raw
        detections' velocity: the feature moved, and the track restarts there at their velocity. So a feature moving
        steadily at any speed is lost for at most one frame, and a one-frame false detection is never kept.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    seen = np.asarray(seen, float).ravel() > 0.5
    tracks = np.array(tracks, float)
    if tracks.shape != (len(seen), TRACK_COLUMNS) or len(uv) != len(seen):
        raise FeatureGateError(f"expected {len(seen)} detections and tracks of {TRACK_COLUMNS} columns (got "
                               f"{len(uv)} detections, tracks of shape {tracks.shape})")
    if not jump_px >= 0:
        raise FeatureGateError(f"jump_px: must be >= 0 (got {jump_px})")
    kept_at, raw_at = tracks[:, 4], tracks[:, 9]
    predicted, recent = _prediction(tracks[:, :4], kept_at, index)
    raw_predicted, raw_recent = _prediction(tracks[:, 5:9], raw_at, index)
    has_track = kept_at >= 0
    continues = has_track & (np.linalg.norm(uv - predicted, axis=1) <= jump_px)
    # Confirmed: where the last raw detection was, or where its motion takes it (a feature that jumped and stays,
    # or one that moves steadily faster than the gate).
    confirmed = (raw_at >= 0) & ((np.linalg.norm(uv - tracks[:, 5:7], axis=1) <= jump_px)
                                 | (np.linalg.norm(uv - raw_predicted, axis=1) <= jump_px))
    keep = seen & (~has_track | continues | confirmed | (jump_px == 0))
    raw_velocity = np.zeros_like(uv)
    raw_velocity[raw_recent] = (uv[raw_recent] - tracks[raw_recent, 5:7]) / (index - raw_at[raw_recent, None])
    velocity = np.zeros_like(uv)  # a new track, or one unseen for long: no motion known
    steady = keep & continues & recent
    velocity[steady] = (uv[steady] - tracks[steady, :2]) / (index - kept_at[steady, None])
    jumped = keep & has_track & ~continues
    velocity[jumped] = raw_velocity[jumped]
    out = tracks.copy()
    out[keep, :2], out[keep, 2:4], out[keep, 4] = uv[keep], velocity[keep], index
    out[:, 5:7], out[:, 7:9] = np.where(seen[:, None], uv, 0.0), np.where(seen[:, None], raw_velocity, 0.0)
    out[:, 9] = np.where(seen, index, -1.0)
    return keep, out


def _prediction(track, at, index) -> tuple[np.ndarray, np.ndarray]:
    """Where (u, v, du, dv) rows last seen at frame ``at`` predict a feature at frame ``index``, and whether they
    are recent (at most 3 frames old: older ones predict no motion)."""
    frames = index - at
    recent = (at >= 0) & (frames <= _MAX_PREDICTION_FRAMES)
    return track[:, :2] + track[:, 2:4] * np.where(recent, frames, 0.0)[:, None], recent
