"""IbvsController: seed 000's binocular look-and-move (eq 24-28) placing the carried shell on the phone."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.systems.servo.servo_inputs import ServoInputs, ServoMode, set_fields, state_layout
from eyehand.vision import parts
from eyehand.vision.calibration.camera import CalibrationError, estimate_homography
from eyehand.vision.camera_model import pixels_to_normalized, transform_points
from eyehand.vision.features.marks import CUP_MARK_Z_G
from eyehand.vision.pose.planar import PlanarPoseError, planar_pose
from eyehand.vision.pose.stereo import StereoError, triangulate_normalized
from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.laws import (
    INTERACTION_CHOICES,
    ServoError,
    binocular_ibvs_twist,
    camera_to_tool_twist,
    level_rotation_vector,
    probe_sample,
    saturate_twist,
    task_jacobians,
    yaw_and_translation_basis,
)

SCHEMES = ("staged", "stacked")
# Seed 000's staged scheme: the left camera servos the shell's left side (its -x marks, nearer the left camera
# of a rig whose baseline runs along the shell), then the right camera the right side (+x marks).
LEFT_SIDE, RIGHT_SIDE = (1, 2), (0, 3)
# The discrete state's fields and sizes (1: a scalar), laid out in this order.
_STATE, _SIZE = state_layout((
    ("V", 6), ("error", 2), ("converged", 1), ("holding_still", 1), ("stage", 1), ("latched", 1), ("X_LP", 16),
    ("shell_latched", 1), ("X_LS", 16), ("phone_uv", 16), ("settled", 1), ("remaining", 6), ("probe_z0", 8),
    ("probe_xy0", 16), ("probe_seen0", 8), ("slope", 16), ("slope_ok", 8), ("lost", 1)))
SETTLE_SAMPLES = 3
_SMOOTHING = 0.2  # weight of the newest sample in the running mean of the correction still to make


class IbvsController(ServoInputs, LeafSystem):
    """u = -k L+ e on the shell's servo marks in both cameras, with desired marks taken from the phone.

    .. pydrake_system::

        name: IbvsController
        input_ports:
        - left_marks_uv_px
        - left_marks_visible
        - right_marks_uv_px
        - right_marks_visible
        - X_LP_hat
        - phone_valid
        - left_phone_uv_px
        - right_phone_uv_px
        - left_cup_uv_px
        - left_cup_visible
        - right_cup_uv_px
        - right_cup_visible
        - X_LS_hat
        - shell_valid
        - X_WG
        - enable
        output_ports:
        - V_WG_command
        - error
        - converged
        - holding_still
        - stage
        - lost

    Frames: L, R the left and right cameras (static: eye-to-hand); P the phone; S the shell; G the tool; W the
    world. Endpoint-closed: the error is between the carried shell's marks as seen and where the phone, as seen
    by the same cameras, says they must be, so the goal does not depend on the hand-eye calibration (the
    believed X_WL only maps the twist to the arm, which changes the path, not the goal).

    The phone's pose in L (``X_LP_hat``, from the stereo estimator) is latched while ``phone_valid`` and
    t <= ``latch_until_s``: the phone is fixed and the cameras are static, and later the carried shell covers
    it, with the phone's corners as each camera saw them then (``<side>_phone_uv_px``). The desired marks are
    the shell's marks seated on the phone and ``hover_m`` above it, carried into each image by that camera's
    own view of the phone (see :meth:`desired_marks`), so errors in the believed hand-eye relation and X_LR do
    not move the goal, and the intrinsics only through the small parallax of the marks' height.

    While ``enable`` is 1, every ``period_s`` (at ``offset_s``) the marks (pixels, undistorted to normalised
    points by the believed intrinsics) give e = s - s* and the shell's twist about L from
    :func:`eyehand.vision.servo.laws.binocular_ibvs_twist`, with depths from the desired pose (``Z``) and
    the interaction matrix chosen by ``interaction``. Scheme "staged" (seed 000): stage 1 servos the left side
    with the left camera; once its RMS error is below ``stage_px``, stage 2 servos the right side with the right
    camera in the null space of stage 1 (its task also holds every mark in both images: two marks in one camera
    each leave the depth free, and the pair together fixes it). Scheme "stacked": all marks of both cameras
    in one task. The law has four degrees of freedom, translation and the turn about the world's vertical (as
    the believed ``X_WL`` puts it in L); the tilt is the arm's own, the cup face turned level at the gain by
    kinematics (the phone lies flat and the seal holds the shell flat on the cup face). The twist is saturated
    (direction kept) and moved to the tool (the shell is rigid with it): V_WG = [w; v] in W through the believed
    ``X_WL``. ``converged`` is 1 once, for SETTLE_SAMPLES samples in a
    row, every task's RMS error that the law still corrects (J V / k) is below ``tol_px`` (pixels) and the
    correction still to make at the shell (twist / k moved to the desired shell centre, as a running mean over
    about 0.25 s, since the sub-pixel centroids flicker as the marks move over the pixel grid) is below
    ``settle_m`` and ``settle_rad``: the marks never agree exactly with one pose in both cameras (centroid
    biases, and a goal made inconsistent by the believed calibration's errors), and that residual, which the
    law leaves, is not a reason to wait.

    Probe (``enable`` = 3, between two place servos): the Supervisor moves the tool straight down by
    ``probe_m``; the marks' image motion per metre of descent, measured here, is the parallax of their height
    above the phone (the phone lies on the table, so its normal is the arm's vertical), and replaces the
    modelled one. Before the probe the place servo aims ``probe_m`` above the hover, after it at the hover, so
    the goal owes nothing to the believed intrinsics either.

    Pick (``enable`` = 2): the cup's green bellows, triangulated from both images, is servoed in L to the
    approach point ``approach_m`` above the shell's centre, as the shell latched in the look (X_LS_hat, like the
    phone) gives it: v_L = k (p* - p) (m/s), mapped to W through the believed X_WL, while the tool turns
    towards the grasp orientation the estimate implies; ``converged`` once within ``pick_tol_m``. Both points
    are seen by the same cameras, so the hand-eye error moves neither; ``error`` then holds the position
    error in mm.

    Feature loss: when a task lacks the marks it needs (at least 2 per camera used), the output is zero (the arm
    holds), ``holding_still`` is 1, and servoing resumes when they return; in place mode ``lost`` is then 1 too (nothing
    to steer on: the Supervisor may search, as for the eye-in-hand servos). While ``enable`` is 0 the output is zero.
    Outputs are held between samples and never NaN. ``error`` is the RMS error of [left task, right task]
    (pixels; 0 for a task not running), ``stage`` is 0 (off), 1 or 2.
    """

    def __init__(self, *, rig, X_WL: RigidTransform, period_s: float, offset_s: float = 0.0, gain: float = 2.0,
                 interaction: str = "desired", scheme: str = "staged", hover_m: float = 0.002,
                 latch_until_s: float = 0.2, tol_px: float = 0.5, stage_px: float = 1.0, v_max: float = 0.05,
                 w_max: float = 0.3, approach_m: float = 0.05, pick_tol_m: float = 0.001, settle_m: float = 1e-4,
                 settle_rad: float = 2e-3, probe_m: float = 0.008):
        super().__init__()
        if interaction not in INTERACTION_CHOICES:
            raise ValueError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
        if scheme not in SCHEMES:
            raise ValueError(f"scheme: must be one of {', '.join(SCHEMES)} (got {scheme!r})")
        for name, value in (("period_s", period_s), ("gain", gain), ("tol_px", tol_px), ("stage_px", stage_px),
                            ("v_max", v_max), ("w_max", w_max)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 (got {value})")
        self.period_s, self.gain, self.interaction, self.scheme = period_s, gain, interaction, scheme
        self._rig = rig
        self._X_RL = np.linalg.inv(np.asarray(rig.X_LR, float))
        self._X_WL = X_WL.GetAsMatrix4()
        self._hover, self._probe_m = hover_m, probe_m
        self._desired_memo = {}  # a pure function's last result (deterministic: keyed by all its inputs)
        self._latch_until, self._tol, self._stage_px = latch_until_s, tol_px, stage_px
        self._v_max, self._w_max = v_max, w_max
        self._approach, self._pick_tol = approach_m, pick_tol_m
        self._settle_m, self._settle_rad = settle_m, settle_rad
        self._ports = {}
        for side in ("left", "right"):
            self._ports[f"{side}_uv"] = self.DeclareVectorInputPort(f"{side}_marks_uv_px", 8)
            self._ports[f"{side}_visible"] = self.DeclareVectorInputPort(f"{side}_marks_visible", 4)
        self._X_LP_port = self.DeclareAbstractInputPort("X_LP_hat", AbstractValue.Make(RigidTransform()))
        self._phone_valid_port = self.DeclareVectorInputPort("phone_valid", 1)
        for side in ("left", "right"):
            self._ports[f"{side}_phone_uv"] = self.DeclareVectorInputPort(f"{side}_phone_uv_px", 8)
            self._ports[f"{side}_cup_uv"] = self.DeclareVectorInputPort(f"{side}_cup_uv_px", 2)
            self._ports[f"{side}_cup_visible"] = self.DeclareVectorInputPort(f"{side}_cup_visible", 1)
        self._declare_servo_inputs()
        self._state = self.DeclareDiscreteState(_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        for name, key, size in (("V_WG_command", "V", 6), ("error", "error", 2), ("converged", "converged", 1),
                                ("holding_still", "holding_still", 1), ("stage", "stage", 1), ("lost", "lost", 1)):
            self._ports[name] = self.DeclareVectorOutputPort(name, size, self._slice(_STATE[key]),
                                                             prerequisites_of_calc=ticket)

    def marks_uv_px_input_port(self, side: str):
        return self._ports[f"{side}_uv"]

    def marks_visible_input_port(self, side: str):
        return self._ports[f"{side}_visible"]

    def X_LP_hat_input_port(self):
        return self._X_LP_port

    def phone_valid_input_port(self):
        return self._phone_valid_port

    def phone_uv_px_input_port(self, side: str):
        return self._ports[f"{side}_phone_uv"]

    def cup_uv_px_input_port(self, side: str):
        return self._ports[f"{side}_cup_uv"]

    def cup_visible_input_port(self, side: str):
        return self._ports[f"{side}_cup_visible"]

    def V_WG_command_output_port(self):
        return self._ports["V_WG_command"]

    def error_output_port(self):
        return self._ports["error"]

    def converged_output_port(self):
        return self._ports["converged"]

    def holding_still_output_port(self):
        return self._ports["holding_still"]

    def stage_output_port(self):
        return self._ports["stage"]

    def lost_output_port(self):
        return self._ports["lost"]

    def desired_marks(self, phone_uv: dict, *, hover_m: float | None = None, slope=None) -> dict[str, np.ndarray]:
        """Where the marks must be seen (4 x 2 normalised, undistorted points per camera) for the phone seen at
        ``phone_uv`` ({"left", "right"}: its 4 corners' pixels), the shell ``hover_m`` above its seat.

        Per camera, and from that camera's view alone: the homography of the phone's top plane to the image,
        fitted to the phone's corners, carries the marks' (x, y) on the seat into the image exactly; the marks'
        height above that plane (the shell's thickness and the hover) adds a parallax. With ``slope`` ({"left",
        "right"}: 4 x 2 image motion per metre of height, measured by the probe; NaN rows for marks it did not
        see) it is height x slope, free of calibration; otherwise it comes from the phone's monocular pose
        (seed 001's planar pose), which an error in the believed intrinsics tilts. The goal is so tied to each
        camera's own image of the phone, not to the believed hand-eye relation nor to X_LR.
        """
        hover = self._hover if hover_m is None else hover_m
        X_SZ = np.eye(4)
        X_SZ[2, 3] = hover
        height = parts.X_PS_SEATED[2, 3] + hover
        marks = parts.shell_marks()
        raised = transform_points(parts.X_PS_SEATED @ X_SZ, marks)
        out = {}
        for side in ("left", "right"):
            K, dist = self._intrinsics(side)
            H = estimate_homography(parts.phone_corners()[:, :2], pixels_to_normalized(phone_uv[side], K, dist),
                                    refine=False, name=f"{side} phone corners")
            on_plane = np.column_stack([marks[:, :2], np.ones(4)]) @ H.T
            measured = np.full((4, 2), np.nan) if slope is None else np.asarray(slope[side], float)
            parallax = height * measured
            unmeasured = np.isnan(parallax).any(axis=1)
            if unmeasured.any():  # marks the probe did not see (or no probe yet): the modelled parallax
                X_CP = planar_pose(parts.phone_corners(), phone_uv[side], K, dist).X_CO
                p_flat, p_up = transform_points(X_CP, marks), transform_points(X_CP, raised)
                parallax[unmeasured] = (p_up[:, :2] / p_up[:, 2:] - p_flat[:, :2] / p_flat[:, 2:])[unmeasured]
            out[side] = on_plane[:, :2] / on_plane[:, 2:] + parallax
        return out

    def _desired_for(self, phone_uv: np.ndarray, hover: float, slope) -> dict[str, np.ndarray]:
        """:meth:`desired_marks`, computed once per goal: its inputs (the latched phone, the hover, the probed
        slopes) change twice in a servo, not every sample."""
        key = (phone_uv.tobytes(), hover, None if slope is None else slope.tobytes())
        if self._desired_memo.get("key") != key:
            phone = {"left": phone_uv[0], "right": phone_uv[1]}
            sides = None if slope is None else {"left": slope[0], "right": slope[1]}
            self._desired_memo = {"key": key, "value": self.desired_marks(phone, hover_m=hover, slope=sides)}
        return {side: marks.copy() for side, marks in self._desired_memo["value"].items()}

    def _intrinsics(self, side: str):
        r = self._rig
        return (r.K_left, r.dist_left) if side == "left" else (r.K_right, r.dist_right)

    # Implementation.
    def _slice(self, index):
        def calc(context, output: BasicVector):
            output.SetFromVector(np.atleast_1d(context.get_discrete_state(self._state).get_value()[index]))

        return calc

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        t = context.get_time()
        for pose_port, valid_port, key, flag in ((self._X_LP_port, self._phone_valid_port, "X_LP", "latched"),
                                                 (self._X_LS_port, self._shell_valid_port, "X_LS", "shell_latched")):
            if t <= self._latch_until and valid_port.Eval(context)[0] > 0.5:
                X = pose_port.Eval(context).GetAsMatrix4()
                if np.isfinite(X).all():
                    x[_STATE[key]], x[_STATE[flag]] = X.ravel(), 1.0
                    if key == "X_LP":  # the phone's corners as each camera saw them (the estimate used them all)
                        x[_STATE["phone_uv"]] = np.concatenate([self._ports[f"{side}_phone_uv"].Eval(context)
                                                                for side in ("left", "right")])
        x[_STATE["V"]], x[_STATE["holding_still"]], x[_STATE["lost"]] = 0.0, 0.0, 0.0
        mode = int(round(self._enable_port.Eval(context)[0]))
        if mode == ServoMode.PROBE:
            x[_STATE["converged"]], x[_STATE["settled"]], x[_STATE["remaining"]] = 0, 0, 0.0
            self._probe(context, x)
        elif mode not in (ServoMode.PLACE, ServoMode.PICK):
            x[_STATE["stage"]], x[_STATE["converged"]], x[_STATE["error"]], x[_STATE["settled"]] = 0, 0, 0, 0
            x[_STATE["remaining"]] = 0.0
        elif x[_STATE["latched" if mode == ServoMode.PLACE else "shell_latched"]] < 0.5:
            x[_STATE["holding_still"]] = 1.0  # the part was never seen: nothing to servo to
            x[_STATE["lost"]] = float(mode == ServoMode.PLACE)
        elif mode == ServoMode.PLACE:
            if not (x[_STATE["slope_ok"]] > 0.5).any():
                self._probe(context, x, rest=True)  # the converged servo's last sample starts the probe
            try:
                self._servo(context, x)
            except (ServoError, CalibrationError, PlanarPoseError):
                x[_STATE["V"]], x[_STATE["holding_still"]] = 0.0, 1.0  # a degenerate view of phone or marks: hold
        else:
            self._pick(context, x)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _marks_xy(self, context):
        """Both cameras' marks as normalised points (8 x 2, left then right) and their visibility (8)."""
        xy, seen = [], []
        for side in ("left", "right"):
            K, dist = self._intrinsics(side)
            xy.append(pixels_to_normalized(self._ports[f"{side}_uv"].Eval(context).reshape(4, 2), K, dist))
            seen.append(self._ports[f"{side}_visible"].Eval(context) > 0.5)
        return np.vstack(xy), np.concatenate(seen)

    def _probe(self, context, x, *, rest: bool = False):
        """The tool goes straight down (the Supervisor's kinematic move): the marks' image motion per metre of
        descent, measured here (:func:`eyehand.vision.servo.laws.probe_sample`), is the parallax of height
        above the phone, with no calibration in it. With ``rest`` (the servo before the probe) the marks seen
        become the probe's references."""
        xy, seen = self._marks_xy(context)
        z = self._X_WG_port.Eval(context).GetAsMatrix4()[2, 3]
        keys = ("probe_xy0", "probe_seen0", "probe_z0", "slope", "slope_ok")
        measured = probe_sample(xy, seen, z, *(x[_STATE[k]] for k in keys), min_dz=0.5 * self._probe_m, rest=rest)
        set_fields(x, _STATE, keys, measured)

    def _pick(self, context, x):
        uv, seen = {}, True
        for side in ("left", "right"):
            seen &= bool(self._ports[f"{side}_cup_visible"].Eval(context)[0] > 0.5)
            uv[side] = self._ports[f"{side}_cup_uv"].Eval(context)
        if not seen:
            x[_STATE["holding_still"]] = 1.0  # the cup is not in both images: hold still
            return
        r = self._rig
        xy_L = pixels_to_normalized(uv["left"][None], r.K_left, r.dist_left)
        xy_R = pixels_to_normalized(uv["right"][None], r.K_right, r.dist_right)
        try:
            p_L = triangulate_normalized(xy_L, xy_R, np.asarray(r.X_LR, float))[0]
        except StereoError:  # rays that do not meet in front of both cameras: not the cup
            x[_STATE["holding_still"]] = 1.0
            return
        X_LS = x[_STATE["X_LS"]].reshape(4, 4)
        p_Ld = transform_points(X_LS, np.array([[0.0, 0.0, self._approach - CUP_MARK_Z_G]]))[0]
        e_L = p_Ld - p_L
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        R_WGd = self._X_WL[:3, :3] @ X_LS[:3, :3] @ parts.X_SG_GRASP[:3, :3]
        w_W = self.gain * rotation_log(R_WGd @ X_WG[:3, :3].T)
        v_W = self._X_WL[:3, :3] @ (self.gain * e_L)
        V_vw = saturate_twist(np.concatenate([v_W, w_W]), self._v_max, self._w_max)
        x[_STATE["V"]] = np.concatenate([V_vw[3:], V_vw[:3]])
        x[_STATE["error"]] = [1e3 * np.linalg.norm(e_L), 0.0]
        x[_STATE["stage"]] = 0.0
        x[_STATE["converged"]] = float(np.linalg.norm(e_L) < self._pick_tol)

    def _servo(self, context, x):
        stage = max(1, int(x[_STATE["stage"]])) if self.scheme == "staged" else 1
        X_LP = x[_STATE["X_LP"]].reshape(4, 4)
        phone_uv = x[_STATE["phone_uv"]].reshape(2, 4, 2)
        # Before the probe the servo aims probe_m higher, with the modelled parallax; after, at hover_m with the
        # measured one (marks the probe did not see keep the model's).
        probed = x[_STATE["slope_ok"]] > 0.5
        hover = self._hover if probed.any() else self._hover + self._probe_m
        slope = np.where(probed[:, None], x[_STATE["slope"]].reshape(8, 2), np.nan).reshape(2, 4, 2)
        desired = self._desired_for(phone_uv, hover, slope if probed.any() else None)
        X_SZ = np.eye(4)
        X_SZ[2, 3] = hover
        X_LSd = X_LP @ parts.X_PS_SEATED @ X_SZ
        p_LM = transform_points(X_LSd, parts.shell_marks())
        Z_desired = {"left": p_LM[:, 2], "right": transform_points(self._X_RL, p_LM)[:, 2]}
        X_CL = {"left": np.eye(4), "right": self._X_RL}
        ALL = (0, 1, 2, 3)
        if self.scheme == "staged":
            # Stage 2's task is the right side seen by the right camera and, for depth, every mark seen by both.
            plan = [[("left", LEFT_SIDE)]] + ([[("right", RIGHT_SIDE), ("left", ALL), ("right", ALL)]]
                                              if stage == 2 else [])
        else:
            plan = [[("left", ALL), ("right", ALL)]]

        def build(plan):
            """The tasks of ``plan`` (their blocks, RMS errors in pixels, focal lengths per row); None when a block
            sees fewer than two of its marks."""
            tasks, rms, scales = [], [], []
            for task_plan in plan:
                blocks, squared, scale = [], [], []
                for side, slots in task_plan:
                    uv = self._ports[f"{side}_uv"].Eval(context).reshape(4, 2)
                    seen = [k for k in slots if self._ports[f"{side}_visible"].Eval(context)[k] > 0.5]
                    if len(seen) < 2:
                        return None
                    Kc, dist = self._intrinsics(side)
                    xy = pixels_to_normalized(uv[seen], Kc, dist)
                    blocks.append({"xy": xy, "xy_desired": desired[side][seen], "Z": Z_desired[side][seen],
                                   "Z_desired": Z_desired[side][seen], "X_CL": X_CL[side]})
                    # The error in pixels, to first order (the focal lengths scale normalised coordinates).
                    squared.extend(np.sum(((xy - desired[side][seen]) * np.diag(Kc)[:2]) ** 2, axis=1))
                    scale.append(np.tile(np.diag(Kc)[:2], len(seen)))
                tasks.append(blocks)
                rms.append(float(np.sqrt(np.mean(squared))))
                scales.append(np.concatenate(scale))
            return tasks, rms, scales

        built = build(plan)
        final = self.scheme == "stacked" or stage == 2
        law = build([[("left", ALL), ("right", ALL)]]) if final and self.scheme == "staged" else built
        if built is None or law is None:
            x[_STATE["holding_still"]], x[_STATE["lost"]] = 1.0, 1.0  # marks lost: hold still until they return
            return
        tasks, rms, scales = built
        if final:
            # The final fit: every mark both cameras see, in one task, on four degrees of freedom: translation and
            # the turn about the world's vertical (as the calibration believes it); the tilt is levelled by
            # kinematics below. With all six, a believed calibration's errors (the goal's marks disagree with
            # every pose) spread over a tilt of some 1 deg and a yaw, which the seat's contact, pressing the shell
            # flat, left as 0.6 deg of yaw error (generalisation trials 64 and 92). Stage 1 (seed 000's left side
            # with the left camera) takes all six: two marks in one camera would leave no freedom to level.
            basis = yaw_and_translation_basis(self._X_WL[:3, :3].T @ [0.0, 0.0, 1.0])
            V_raw, _ = binocular_ibvs_twist(law[0], gain=self.gain, interaction=self.interaction, basis=basis)
        else:
            V_raw, _ = binocular_ibvs_twist(tasks, gain=self.gain, interaction=self.interaction)
        V_L = saturate_twist(V_raw, self._v_max, self._w_max)
        if self.scheme == "stacked":
            rms = [rms[0], rms[0]]
        rms = rms + [0.0] * (2 - len(rms))
        x[_STATE["error"]] = rms
        if self.scheme == "staged" and stage == 1 and rms[0] < self._stage_px:
            stage = 2
        x[_STATE["stage"]] = stage
        # Converged after SETTLE_SAMPLES samples in a row with the error the law still corrects (J V / k, in
        # pixels: the features' change under the twist over the gain) within tol_px and that step at the shell
        # below settle_m and settle_rad. The features of four marks in two cameras never agree exactly with one
        # pose: sub-pixel centroid biases, and a believed calibration's errors (intrinsics, the pair's
        # extrinsics) make the goal inconsistent by up to a few pixels; that residual the law does not correct
        # (no motion removes it, or only one along a direction the damped null-space step leaves alone), so it
        # is no part of the test (the generalisation sweep's align timeouts had 0.76 px of it, at rest).
        Js, _ = task_jacobians(tasks, interaction=self.interaction)
        removable = [float(np.sqrt(np.mean(np.sum((J @ V_raw / self.gain * scale).reshape(-1, 2) ** 2, axis=1))))
                     for J, scale in zip(Js, scales, strict=True)]
        # Image noise makes each sample's twist jitter: judge its running mean (about 0.25 s of samples).
        # The correction at the shell (the twist is about L's origin, where a small turn reads as a big shift).
        at_shell = np.concatenate([V_L[:3] + np.cross(V_L[3:], X_LSd[:3, 3]), V_L[3:]]) / self.gain
        x[_STATE["remaining"]] = (1 - _SMOOTHING) * x[_STATE["remaining"]] + _SMOOTHING * at_shell
        remaining = x[_STATE["remaining"]]
        within = (final and max(removable) < self._tol
                  and np.linalg.norm(remaining[:3]) < self._settle_m
                  and np.linalg.norm(remaining[3:]) < self._settle_rad)
        x[_STATE["settled"]] = x[_STATE["settled"]] + 1 if within else 0
        x[_STATE["converged"]] = float(x[_STATE["settled"]] >= SETTLE_SAMPLES)
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        # The shell, the tool and their twist: one rigid body; move the twist from L's origin to G.
        V_WG = camera_to_tool_twist(V_L, self._X_WL[:3, :3], X_WG[:3, 3] - self._X_WL[:3, 3])
        if final:  # the tilt is the arm's own: the cup face turns level at the servo's gain, by kinematics, about G
            V_WG[:3] += self.gain * level_rotation_vector(X_WG[:3, :3])
        x[_STATE["V"]] = V_WG

