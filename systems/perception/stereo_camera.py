"""StereoCamera: two pinhole cameras that render only when they capture, with lens distortion, noise and delay."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    FrameId,
    QueryObject,
    RenderCameraCore,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageRgba8U

from eyehand.vision.camera_model import apply_distortion, distortion_remap, intrinsic_matrix


@dc.dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in OpenCV's pixel convention (centre of the top-left pixel at (0, 0)).

    width, height (pixels); fx, fy, cx, cy (pixels); q1, q2 radial distortion (seed 000 eq 10-11).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    q1: float = 0.0
    q2: float = 0.0

    @property
    def K(self) -> np.ndarray:
        return intrinsic_matrix(self.fx, self.fy, self.cx, self.cy)

    @property
    def dist(self) -> tuple[float, float]:
        return (self.q1, self.q2)


@dc.dataclass(frozen=True)
class CameraFaults:
    """Faults of a real camera pair, injected at capture (times in s of simulated time).

    ``blackouts``: ((start_s, end_s, camera), ...) with camera "left", "right" or "both": a capture in
    [start_s, end_s) delivers a black image from that camera (a lost video link, a covered lens).
    ``drop_rate``: the probability that a capture is lost (drawn from (seed, frame index), so runs repeat): the
    outputs keep the previous frame, its stamp too, so a consumer can tell that nothing new arrived.
    ``noise_bursts``: ((start_s, end_s, std), ...): captures in [start_s, end_s) get Gaussian noise of ``std``
    grey levels on top of the camera's own (combined in quadrature).
    """

    blackouts: tuple = ()
    drop_rate: float = 0.0
    noise_bursts: tuple = ()

    def __post_init__(self):
        for start, end, camera in self.blackouts:
            if not 0 <= start <= end or camera not in ("left", "right", "both"):
                raise ValueError(f"blackouts: expected (start_s <= end_s, 'left'|'right'|'both') "
                                 f"(got {(start, end, camera)})")
        if not 0 <= self.drop_rate < 1:
            raise ValueError(f"drop_rate: must be in [0, 1) (got {self.drop_rate})")
        for start, end, std in self.noise_bursts:
            if not (0 <= start <= end and 0 <= std <= 128):
                raise ValueError(f"noise_bursts: expected (start_s <= end_s, 0 <= std <= 128) "
                                 f"(got {(start, end, std)})")

    def black(self, t: float, camera: int) -> bool:
        """Whether camera 0 (left) or 1 (right) delivers a black image at a capture at ``t``."""
        return any(start <= t < end and side in ("both", ("left", "right")[camera])
                   for start, end, side in self.blackouts)

    def burst_std(self, t: float) -> float:
        """The extra noise (grey levels) of a capture at ``t``."""
        return float(np.sqrt(sum(std**2 for start, end, std in self.noise_bursts if start <= t < end)))


@dc.dataclass
class _Frame:
    """One stereo capture: RGBA images (H x W x 4 uint8), camera poses in W, capture time (s), index."""

    left: np.ndarray
    right: np.ndarray
    X_WL: RigidTransform
    X_WR: RigidTransform
    time: float
    index: int


class StereoCamera(LeafSystem):
    """A synchronised stereo pair rendered from the scene at ``fps``, lens-distorted, noisy and delayed.

    .. pydrake_system::

        name: StereoCamera
        input_ports:
        - query_object
        output_ports:
        - left_image
        - right_image
        - X_WL
        - X_WR
        - frame_stamp

    Frames: W world; P the parent frame the rig is fixed to (W for eye-to-hand, a body of the arm for
    eye-in-hand); L and R the left and right optical frames (+z forward, +x right, +y down).

    Timing: a capture happens at t = 0 (initialisation) and then every 1/fps s; only then are the two images
    rendered. An image captured at t_k appears on the outputs at t_{k+d} for ``delay_frames`` = d; before the
    first delayed capture arrives the outputs are black images, the poses are identity and the stamp is
    [-1, -1]. Outputs are held between captures (zero-order hold).

    Images: the scene is rendered by an ideal pinhole camera with the given fx, fy over a canvas padded so that
    the radial distortion (q1, q2) can be applied by resampling, then Gaussian noise of ``noise_std`` grey
    levels is added, drawn from a generator seeded by (seed, frame index, camera), so that runs repeat.
    ``faults`` (:class:`CameraFaults`) black out a camera, lose captures or add bursts of noise.

    Ports: ``left_image``, ``right_image`` (ImageRgba8U); ``X_WL``, ``X_WR`` (RigidTransform, the camera poses
    at capture time, m); ``frame_stamp`` (2-vector: capture time (s) and frame index of the images shown).
    """

    def __init__(
        self,
        *,
        intrinsics: CameraIntrinsics,
        parent_frame_id: FrameId,
        X_PL: RigidTransform,
        X_PR: RigidTransform,
        fps: float,
        delay_frames: int = 0,
        noise_std: float = 0.0,
        seed: int = 0,
        renderer_name: str,
        clipping: tuple[float, float] = (0.03, 5.0),
        faults: CameraFaults | None = None,
    ):
        super().__init__()
        if fps <= 0:
            raise ValueError(f"fps: must be > 0 (got {fps})")
        if delay_frames < 0:
            raise ValueError(f"delay_frames: must be >= 0 (got {delay_frames})")
        self.intrinsics = intrinsics
        self._parent_frame_id = parent_frame_id
        self._X_PL = X_PL
        self._X_PR = X_PR
        self.period_s = 1.0 / fps
        self.delay_frames = delay_frames
        self._noise_std = noise_std
        self._seed = seed
        self.faults = faults or CameraFaults()

        i = intrinsics
        self._map_x, self._map_y, pad = distortion_remap(i.width, i.height, i.K, i.dist)
        self._distorts = (i.q1, i.q2) != (0.0, 0.0)
        pad_left, pad_top, pad_right, pad_bottom = pad
        # Drake's CameraInfo puts the centre of pixel (0, 0) at (0.5, 0.5); our convention (OpenCV's) puts it
        # at (0, 0), hence the half-pixel shift of the principal point (checked by a projection test).
        info = CameraInfo(
            i.width + pad_left + pad_right,
            i.height + pad_top + pad_bottom,
            i.fx,
            i.fy,
            i.cx + pad_left + 0.5,
            i.cy + pad_top + 0.5,
        )
        core = RenderCameraCore(renderer_name, info, ClippingRange(*clipping), RigidTransform())
        self._render_camera = ColorRenderCamera(core, False)

        self._query_object_port = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        blank = self._blank_frame()
        self._buffer_index = self.DeclareAbstractState(AbstractValue.Make([blank] * (delay_frames + 1)))
        self._count_index = self.DeclareAbstractState(AbstractValue.Make(-1))  # the last capture's index
        self.DeclareInitializationUnrestrictedUpdateEvent(self._capture)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period_s, self.period_s, self._capture)

        image_model = AbstractValue.Make(ImageRgba8U(i.width, i.height))
        state_ticket = {self.abstract_state_ticket(self._buffer_index)}
        self._left_image_port = self.DeclareAbstractOutputPort(
            "left_image", lambda: image_model.Clone(), self._calc_left_image, prerequisites_of_calc=state_ticket
        )
        self._right_image_port = self.DeclareAbstractOutputPort(
            "right_image", lambda: image_model.Clone(), self._calc_right_image, prerequisites_of_calc=state_ticket
        )
        pose_model = AbstractValue.Make(RigidTransform())
        self._X_WL_port = self.DeclareAbstractOutputPort(
            "X_WL", lambda: pose_model.Clone(), self._calc_X_WL, prerequisites_of_calc=state_ticket
        )
        self._X_WR_port = self.DeclareAbstractOutputPort(
            "X_WR", lambda: pose_model.Clone(), self._calc_X_WR, prerequisites_of_calc=state_ticket
        )
        self._frame_stamp_port = self.DeclareVectorOutputPort(
            "frame_stamp", 2, self._calc_frame_stamp, prerequisites_of_calc=state_ticket
        )

    # Port accessors (one spelling, never port numbers).
    def query_object_input_port(self):
        return self._query_object_port

    def left_image_output_port(self):
        return self._left_image_port

    def right_image_output_port(self):
        return self._right_image_port

    def X_WL_output_port(self):
        return self._X_WL_port

    def X_WR_output_port(self):
        return self._X_WR_port

    def frame_stamp_output_port(self):
        return self._frame_stamp_port

    def captures_so_far(self, context) -> int:
        """Number of stereo captures made up to this context's time (each one renders both images, unless
        ``faults`` lost it)."""
        return context.get_abstract_state(self._count_index).get_value() + 1

    def newest_frame(self, context) -> _Frame:
        """The most recent capture, whether or not the delay has released it to the outputs yet."""
        return self._buffer(context)[-1]

    # Implementation.
    def _buffer(self, context) -> list[_Frame]:
        return context.get_abstract_state(self._buffer_index).get_value()

    def _blank_frame(self) -> _Frame:
        i = self.intrinsics
        black = np.zeros((i.height, i.width, 4), np.uint8)
        black[..., 3] = 255
        return _Frame(black, black, RigidTransform(), RigidTransform(), -1.0, -1)

    def _capture(self, context, state):
        query_object = self._query_object_port.Eval(context)
        if self._parent_frame_id == query_object.inspector().world_frame_id():
            X_WP = RigidTransform()
        else:
            X_WP = query_object.GetPoseInWorld(self._parent_frame_id)
        buffer = self._buffer(context)
        t = context.get_time()
        index = context.get_abstract_state(self._count_index).get_value() + 1
        if self.faults.drop_rate > 0 and np.random.default_rng([self._seed, index, 2]).random() < self.faults.drop_rate:
            # Lost: nothing new arrives; the newest frame shows again when this capture's turn comes.
            state.get_mutable_abstract_state(self._count_index).set_value(index)
            state.get_mutable_abstract_state(self._buffer_index).set_value(buffer[1:] + [buffer[-1]])
            return
        X_WL = X_WP @ self._X_PL
        X_WR = X_WP @ self._X_PR
        frame = _Frame(
            left=self._image(query_object, X_WL, index, 0, t),
            right=self._image(query_object, X_WR, index, 1, t),
            X_WL=X_WL,
            X_WR=X_WR,
            time=t,
            index=index,
        )
        state.get_mutable_abstract_state(self._count_index).set_value(index)
        state.get_mutable_abstract_state(self._buffer_index).set_value(buffer[1:] + [frame])

    def _image(self, query_object, X_WC, index, camera, t) -> np.ndarray:
        if self.faults.black(t, camera):
            return self._blank_frame().left
        world = query_object.inspector().world_frame_id()
        ideal = np.array(query_object.RenderColorImage(self._render_camera, world, X_WC).data, copy=True)
        image = apply_distortion(ideal, self._map_x, self._map_y) if self._distorts else ideal
        std = float(np.hypot(self._noise_std, self.faults.burst_std(t)))
        if std > 0:
            rng = np.random.default_rng([self._seed, index, camera])
            noise = rng.standard_normal(image[..., :3].shape, dtype=np.float32)
            noise *= std
            noise += image[..., :3]
            image = image.copy()
            image[..., :3] = np.clip(np.rint(noise), 0, 255).astype(np.uint8)
        return image

    def _shown(self, context) -> _Frame:
        return self._buffer(context)[0]

    def _calc_left_image(self, context, output):
        output.get_mutable_value().mutable_data[:] = self._shown(context).left

    def _calc_right_image(self, context, output):
        output.get_mutable_value().mutable_data[:] = self._shown(context).right

    def _calc_X_WL(self, context, output):
        output.set_value(self._shown(context).X_WL)

    def _calc_X_WR(self, context, output):
        output.set_value(self._shown(context).X_WR)

    def _calc_frame_stamp(self, context, output: BasicVector):
        frame = self._shown(context)
        output.SetFromVector([frame.time, frame.index])
