"""FeatureExtractor: ordered image features of the parts one camera sees, sampled at the camera rate."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from eyehand.vision.features.detect import USED_DOTS, PartFeatures, find_features
from eyehand.vision.features.gate import TRACK_COLUMNS, gate_jumps, new_tracks
from eyehand.vision.features.marks import (
    find_cup,
    find_phone_dots,
    find_shell_holes,
    find_shell_marks,
    find_sight_dots,
    image_hsv,
)

# Features per target: 4 top-face corners for a part, the 8 used dots for the target, the shell's 4 servo marks.
# "sight": the phone's 2 sight dots seen whole through the carried shell's holes, then the 2 holes' rims;
# "glimpses": the same with dots partly hidden too; "holes": the rims of the shell's 2 holes wherever it lies;
# "phone_dots": the 2 sight dots wherever they show whole (beside the carried shell).
TARGET_SIZES = {"shell": 4, "phone": 4, "dots": len(USED_DOTS), "marks": 4, "cup": 1, "sight": 4, "glimpses": 4,
                "holes": 2, "phone_dots": 2}
_HSV_TARGETS = {"marks", "cup", "sight", "glimpses", "holes", "phone_dots"}


class FeatureExtractor(LeafSystem):
    """Finds the shell's and the phone's ordered corners, or the nine-dot target's dots, in one camera's image.

    .. pydrake_system::

        name: FeatureExtractor
        input_ports:
        - image
        - frame_stamp
        output_ports:
        - shell_uv_px
        - shell_visible
        - phone_uv_px
        - phone_visible
        - dots_uv_px
        - dots_visible

    Only the targets given to the constructor have ports, in the order given. One instance serves one camera;
    a stereo pair uses two.

    Ports: ``image`` (ImageRgba8U, the camera's lens-distorted image); ``frame_stamp`` (the StereoCamera's:
    capture time (s) and frame index). An image whose index was read already (a lost capture, the previous
    frame shown again) or is -1 (none yet) is no new measurement: every feature then reads not visible, so
    that no consumer acts twice on one frame. ``<target>_uv_px``: the N features'
    pixels as [u0, v0, u1, v1, ...] (pixels, OpenCV's convention: the centre of the top-left pixel is (0, 0);
    distorted image coordinates, as seen); ``<target>_visible``: N flags, 1 where the feature was found and
    checked, else 0, and then its pixels read 0. A detection further than ``jump_px`` from where the feature's
    track predicts it is held back (reads not visible) until a second frame confirms it
    (:func:`eyehand.vision.features.gate.gate_jumps`; 0 keeps every detection). For "shell" and "phone" N = 4,
    the top-face corners in the
    order of ``eyehand.vision.parts.outline_corners``; for "dots" N = 8, the used dots in the order of
    ``eyehand.vision.features.detect.dot_target_points`` (see ``eyehand.vision.features.detect`` for the method); for
    "marks" N = 4, the shell's servo marks in the order of ``eyehand.vision.parts.shell_marks`` (see
    ``eyehand.vision.features.marks``); for "cup" N = 1, the suction cup's green bellows; for "sight" N = 4, the phone's
    two sight dots seen through the carried shell's holes and the holes' rims
    (``eyehand.vision.features.marks.find_sight_dots``), and for "glimpses" the same with dots partly hidden by their
    hole counted too; for "holes" N = 2, the rims of the shell's two holes
    (``eyehand.vision.features.marks.find_shell_holes``); for "phone_dots" N = 2, the sight dots wherever they show
    whole (``eyehand.vision.features.marks.find_phone_dots``).

    Frames: none; pixels of the camera whose image comes in, with intrinsics K (pixels) and radial
    distortion (q1, q2) given to the constructor (they straighten edges before lines are fitted).

    Timing: a periodic discrete update every ``period_s`` s from ``offset_s`` (and one at initialisation)
    reads the image and stores the features; the outputs come from that state only (zero-order hold, no
    direct feedthrough). A discrete update at the time of a camera capture sees that capture (Drake applies
    unrestricted updates, the camera's, before discrete ones) when the two times are the same number: the
    default ``offset_s`` is ``period_s``, the StereoCamera's own offset, so that Drake computes both event
    times alike. (With an offset of 0, k T and T + (k - 1) T differ by round-off at some k, and the update
    then runs just before the capture and reads the previous frame.) Before any image the outputs are zero.
    """

    def __init__(self, *, K, dist=(0.0, 0.0), targets=("shell", "phone"), period_s: float,
                 offset_s: float | None = None, jump_px: float = 20.0):
        super().__init__()
        targets = tuple(targets)
        unknown = [t for t in targets if t not in TARGET_SIZES]
        if unknown or not targets or len(set(targets)) != len(targets):
            raise ValueError(f"targets: must be distinct names among {', '.join(TARGET_SIZES)} (got {targets!r})")
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0 (got {period_s})")
        offset_s = period_s if offset_s is None else offset_s
        if not offset_s >= 0:
            raise ValueError(f"offset_s: must be >= 0 (got {offset_s})")
        K = np.asarray(K, float)
        if K.shape != (3, 3):
            raise ValueError(f"K: must be 3x3 (got shape {K.shape})")
        self._K = K
        self._dist = (float(dist[0]), float(dist[1]))
        self.targets = targets
        self.period_s = float(period_s)
        self.offset_s = float(offset_s)

        self._image_port = self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageRgba8U()))
        self._stamp_port = self.DeclareVectorInputPort("frame_stamp", 2)
        # State: for each target in order, its 2N pixels then its N flags.
        self._layout = {}
        start = 0
        for t in targets:
            n = TARGET_SIZES[t]
            self._layout[t] = (start, n)
            start += 3 * n
        self._size = start
        # The features, then the index of the frame they came from (-1: none yet).
        self._state_index = self.DeclareDiscreteState(np.concatenate([np.zeros(start), [-1.0]]))
        # Each feature's track for the jump gate (eyehand.vision.features.gate), targets in order.
        if not jump_px >= 0:
            raise ValueError(f"jump_px: must be >= 0 (got {jump_px})")
        self.jump_px = float(jump_px)
        self._tracks_index = self.DeclareDiscreteState(
            new_tracks(sum(TARGET_SIZES[t] for t in targets)).ravel())
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period_s, self.offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self._ports = {}
        for t in targets:
            start, n = self._layout[t]
            self._ports[f"{t}_uv_px"] = self.DeclareVectorOutputPort(
                f"{t}_uv_px", 2 * n, self._make_calc(start, 2 * n), prerequisites_of_calc=ticket)
            self._ports[f"{t}_visible"] = self.DeclareVectorOutputPort(
                f"{t}_visible", n, self._make_calc(start + 2 * n, n), prerequisites_of_calc=ticket)

    # Port accessors (one spelling, never port numbers).
    def image_input_port(self):
        return self._image_port

    def frame_stamp_input_port(self):
        return self._stamp_port

    def shell_uv_px_output_port(self):
        return self._port("shell_uv_px")

    def shell_visible_output_port(self):
        return self._port("shell_visible")

    def phone_uv_px_output_port(self):
        return self._port("phone_uv_px")

    def phone_visible_output_port(self):
        return self._port("phone_visible")

    def dots_uv_px_output_port(self):
        return self._port("dots_uv_px")

    def dots_visible_output_port(self):
        return self._port("dots_visible")

    def uv_px_output_port(self, target: str):
        """The ``<target>_uv_px`` port."""
        return self._port(f"{target}_uv_px")

    def visible_output_port(self, target: str):
        """The ``<target>_visible`` port."""
        return self._port(f"{target}_visible")

    # Implementation.
    def _port(self, name: str):
        if name not in self._ports:
            raise ValueError(f"{name}: this FeatureExtractor was made for targets {self.targets!r}")
        return self._ports[name]

    def _make_calc(self, start: int, size: int):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state_index).value()[start:start + size])

        return calc

    def _update(self, context, discrete_state):
        image = self._image_port.Eval(context)
        index = self._stamp_port.Eval(context)[1]
        values = np.zeros(self._size + 1)
        values[-1] = index
        fresh = index >= 0 and index != context.get_discrete_state(self._state_index).value()[-1]
        if fresh and image.width() > 0 and image.height() > 0:
            parts = tuple(t for t in self.targets if t not in _HSV_TARGETS)
            found = find_features(image.data, self._K, self._dist, parts) if parts else {}
            hsv = image_hsv(image.data) if _HSV_TARGETS & set(self.targets) else None  # one conversion
            if "marks" in self.targets:
                found["marks"] = find_shell_marks(None, hsv=hsv)
            if "cup" in self.targets:
                uv = find_cup(None, hsv=hsv)
                found["cup"] = PartFeatures.none(1) if uv is None else PartFeatures(uv[None], np.ones(1, bool))
            if "sight" in self.targets:
                found["sight"] = find_sight_dots(None, hsv=hsv)
            if "glimpses" in self.targets:
                found["glimpses"] = find_sight_dots(None, hsv=hsv, whole=False)
            if "holes" in self.targets:
                found["holes"] = find_shell_holes(None, hsv=hsv)
            if "phone_dots" in self.targets:
                found["phone_dots"] = find_phone_dots(None, hsv=hsv)
            tracks = context.get_discrete_state(self._tracks_index).value().reshape(-1, TRACK_COLUMNS).copy()
            row = 0
            for t, (start, n) in self._layout.items():
                keep, tracks[row:row + n] = gate_jumps(found[t].uv_px, found[t].visible, int(index),
                                                       tracks[row:row + n], jump_px=self.jump_px)
                values[start:start + 2 * n] = np.where(keep[:, None], found[t].uv_px, 0.0).ravel()
                values[start + 2 * n:start + 3 * n] = keep
                row += n
            discrete_state.get_mutable_vector(self._tracks_index).SetFromVector(tracks.ravel())
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(values)
