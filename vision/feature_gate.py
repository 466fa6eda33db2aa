"""A gate on features that jump between frames: one frame's false detection is no measurement.

Under a burst of image noise the detectors now and then take a noise blob for a mark or order a part's
features wrongly for one frame (the ``faults`` sweep's trial 24: marks 25-200 px off for two frames while the
shell moved some 3 px per frame); a servo that acts on such a frame commands a motion from corrupted data. Real
features move smoothly between frames, so each feature's track predicts where it must show next (its last
kept position moved on at its last velocity, in pixels per frame) and a detection further than ``jump_px``
from there is held back (reported unseen for that frame). A feature that truly jumped (a part bumped, a
feature seen again after long) shows at its new place in two frames in a row: the second one is kept and
restarts the track. Pure functions on arrays; the FeatureExtractor holds the tracks.
"""

import numpy as np

# A track's columns: the last kept (u, v), its velocity (du, dv) in pixels per frame, the frame index of the last
# kept detection (-1: none), and the last frame's raw detection (u, v) and its frame index (-1: none).
TRACK_COLUMNS = 8
_MAX_PREDICTION_FRAMES = 3  # beyond this many frames since the last kept detection the track predicts no motion


class FeatureGateError(ValueError):
    """Malformed input to the gate."""


def new_tracks(n: int) -> np.ndarray:
    """N empty tracks (N x TRACK_COLUMNS)."""
    tracks = np.zeros((n, TRACK_COLUMNS))
    tracks[:, 4] = -1.0
    tracks[:, 7] = -1.0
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
        detection starts one); one further than ``jump_px`` from its prediction is kept only when the previous
        frame given to the gate detected it within ``jump_px`` of this one (the feature moved: the track
        restarts there, at the velocity between the two). The prediction is the last kept position moved on at
        the track's velocity, or, more than 3 frames after it, the last kept position itself.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    seen = np.asarray(seen, float).ravel() > 0.5
    tracks = np.array(tracks, float)
    if tracks.shape != (len(seen), TRACK_COLUMNS) or len(uv) != len(seen):
        raise FeatureGateError(f"expected {len(seen)} detections and tracks of {TRACK_COLUMNS} columns (got "
                               f"{len(uv)} detections, tracks of shape {tracks.shape})")
    if not jump_px >= 0:
        raise FeatureGateError(f"jump_px: must be >= 0 (got {jump_px})")
    kept_at = tracks[:, 4]
    frames = index - kept_at
    has_track = kept_at >= 0
    recent = has_track & (frames <= _MAX_PREDICTION_FRAMES)
    predicted = tracks[:, :2] + tracks[:, 2:4] * np.where(recent, frames, 0.0)[:, None]
    continues = has_track & (np.linalg.norm(uv - predicted, axis=1) <= jump_px)
    confirmed = (tracks[:, 7] >= 0) & (np.linalg.norm(uv - tracks[:, 5:7], axis=1) <= jump_px)
    keep = seen & (~has_track | continues | confirmed | (jump_px == 0))
    velocity = np.zeros_like(uv)  # a new track, or one unseen for long: no motion known
    steady = keep & continues & recent
    velocity[steady] = (uv[steady] - tracks[steady, :2]) / frames[steady, None]
    jumped = keep & has_track & ~continues & confirmed
    velocity[jumped] = uv[jumped] - tracks[jumped, 5:7]
    out = tracks.copy()
    out[keep, :2], out[keep, 2:4], out[keep, 4] = uv[keep], velocity[keep], index
    out[:, 5:7] = np.where(seen[:, None], uv, 0.0)
    out[:, 7] = np.where(seen, index, -1.0)
    return keep, out
