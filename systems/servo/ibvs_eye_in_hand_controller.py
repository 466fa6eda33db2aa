"""IbvsEyeInHandController: seed 000's binocular look-and-move (eq 24-28) with the stereo pair on the tool."""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.systems.perception.feature_extractor import TARGET_SIZES
from eyehand.systems.servo.servo_inputs import ServoInputs, ServoMode, set_fields, state_layout
from eyehand.vision import parts
from eyehand.vision.camera_model import pixels_to_normalized, transform_points
from eyehand.vision.features.marks import CUP_MARK_Z_G
from eyehand.vision.pose.stereo import StereoError, triangulate, triangulate_normalized
from eyehand.vision.se3 import exp_so3, invert_pose, rotation_log
from eyehand.vision.servo.laws import (
    INTERACTION_CHOICES,
    ServoError,
    binocular_ibvs_twist,
    camera_to_tool_twist,
    level_rotation_vector,
    lies_flat,
    pair_frame,
    probe_sample,
    saturate_twist,
    task_jacobians,
    yaw_and_translation_basis,
)
from eyehand.vision.servo.resolved_rate import pose_error_twist
from eyehand.vision.servo.sight import shell_from_holes, sight_coarse_move, sight_goal

SIDES = ("left", "right")
# The FeatureExtractor targets both eye-in-hand servos read from each camera (this controller and the
# SightPoseEstimator), as inputs <side>_<target>_uv_px and <side>_<target>_visible.
SIGHT_TARGETS = ("sight", "glimpses", "holes", "cup", "phone_dots")
# The discrete state's fields and sizes (1: a scalar), laid out in this order.
_STATE, _SIZE = state_layout((
    ("V", 6), ("error", 2), ("converged", 1), ("holding_still", 1), ("stage", 1), ("settled", 1), ("remaining", 6),
    ("probe_z0", 4), ("probe_xy0", 8), ("probe_seen0", 4), ("slope", 8), ("slope_ok", 4), ("coarse_goal", 12),
    ("coarse_set", 1), ("coarse_done", 1), ("normal_W", 3), ("normal_set", 1), ("lost", 1)))
SETTLE_SAMPLES = 3
_SMOOTHING = 0.2  # weight of the newest sample in the running mean of the correction still to make
# Before the probe the goal's parallax is modelled through the believed X_GL: with it 3 deg off, translation and
# yaw leave some 0.5 px of the four dots' error they cannot null; that servo only brings the probe's start.
_UNPROBED_TOL_PX = 3.0


class SightInputs(ServoInputs):
    """The inputs both eye-in-hand servos (IbvsEyeInHandController, SightPoseEstimator) read, and their
    accessors: each camera's SIGHT_TARGETS features ``<side>_<target>_uv_px`` and ``<side>_<target>_visible``
    (in that order, sized as the FeatureExtractor's outputs), then the :class:`ServoInputs`. A mixin of a
    LeafSystem."""

    def _declare_sight_inputs(self) -> None:
        self._ports = {}
        for target in SIGHT_TARGETS:
            rows = TARGET_SIZES[target]
            for side in SIDES:
                self._ports[f"{side}_{target}_uv"] = self.DeclareVectorInputPort(f"{side}_{target}_uv_px", 2 * rows)
                self._ports[f"{side}_{target}_visible"] = self.DeclareVectorInputPort(f"{side}_{target}_visible",
                                                                                      rows)
        self._declare_servo_inputs()

    def uv_px_input_port(self, target: str, side: str):
        """The pixels of one of SIGHT_TARGETS in one camera ("left" or "right")."""
        return self._ports[f"{side}_{target}_uv"]

    def visible_input_port(self, target: str, side: str):
        return self._ports[f"{side}_{target}_visible"]

    def blind(self, context) -> bool:
        """Whether a camera shows none of its features, not even the cup (always in view, on the tool): a
        blacked-out or lost frame. A servo then holds still, rather than steer on a goal kept in a fixed frame
        (which is for a part hidden in some samples, not for a camera that sees nothing)."""
        return any(not any((self._ports[f"{side}_{target}_visible"].Eval(context) > 0.5).any()
                           for target in SIGHT_TARGETS) for side in SIDES)


class IbvsEyeInHandController(SightInputs, LeafSystem):
    """u = -k L+ e on the phone's two sight dots, seen through the carried shell's two holes by both cameras.

    .. pydrake_system::

        name: IbvsEyeInHandController
        input_ports:
        - left_sight_uv_px
        - left_sight_visible
        - right_sight_uv_px
        - right_sight_visible
        - left_glimpses_uv_px
        - left_glimpses_visible
        - right_glimpses_uv_px
        - right_glimpses_visible
        - left_holes_uv_px
        - left_holes_visible
        - right_holes_uv_px
        - right_holes_visible
        - left_cup_uv_px
        - left_cup_visible
        - right_cup_uv_px
        - right_cup_visible
        - left_phone_dots_uv_px
        - left_phone_dots_visible
        - right_phone_dots_uv_px
        - right_phone_dots_visible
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

    Frames: L, R the cameras, carried by the tool G (eye-in-hand); S the shell, held by the cup; P the phone;
    W the world. ``<side>_sight_*`` are the FeatureExtractor's target "sight"
    (:func:`eyehand.vision.features.marks.find_sight_dots`): rows 0, 1 the dots, rows 2, 3 the rims of their holes.

    Endpoint-closed: with the shell on the tool the rims are (nearly) fixed in the images and the dots move;
    the error of each dot, in each camera that sees it whole, is against where its own hole's rim, seen in the
    same image at the same instant, says it must be with the shell ``hover_m`` above its seat (the dot
    thickness + hover straight below the rim centre; :func:`eyehand.vision.servo.sight.sight_goal`). Neither
    the grasp nor the hand-eye relation X_GL enters the goal; the believed X_GL only maps the twist to the tool
    and gives the depths of the interaction matrix (path, not goal).

    While ``enable`` is 1, every ``period_s`` (at ``offset_s``): e = s - s* over the dots seen, and the cameras'
    twist about L from :func:`eyehand.vision.servo.laws.binocular_ibvs_twist` (moving "cameras", one stacked task,
    on translation and the turn about the world's vertical: two dots leave the turn about the line through them
    nearly unseen), saturated (direction kept) and moved to the tool through the believed X_GL; the tilt is the
    arm's own, by kinematics: the cup face turns level at the same rate (the phone lies flat, its normal the arm's
    vertical, and the seal holds the shell flat on the cup face), since a transfer to the believed phone tilts the
    shell against it by the hand-eye error, which translation and yaw cannot undo. Before the probe the goal is
    ``probe_m`` higher and the parallax is modelled (the world's vertical in each camera through the believed X_GL;
    the depths of the rims through the nominal grasp). Probe (``enable`` 3): the Supervisor moves the tool straight
    down by ``probe_m``; the parallax then is minus each dot's image motion over it, scaled by a ratio of depths
    near 1, with no calibration in its direction (see sight_goal), and the second servo, at ``hover_m``, uses it.
    Until all four (dot, camera) features show whole, dots partly hidden by their holes' rims or walls steer as well
    (target "glimpses": their visible part's centroid, biased but on the right side: a coarse capture of some 10 mm
    after the coarse stage). ``stage`` is 1 while fewer than all four (dot, camera) features are seen (a far hole's
    dot hides behind its wall when high), 2 with all four. ``converged`` is 1 once, for SETTLE_SAMPLES samples in a
    row, all four are seen, the RMS error the law still corrects (J V / k, each camera's) is below ``tol_px``
    (before the probe below 3 px, the modelled
    parallax's residual) and the correction still to make at the shell (twist / k, a running mean) is below
    ``settle_m`` and ``settle_rad``.

    Coarse stage: until both dots show through the holes (whole or in part), the servo moves the shell by what the
    pair sees of the dots beside it (``<side>_phone_dots``, :func:`eyehand.vision.features.marks.find_phone_dots`:
    the transfer ends short of the phone, where both cameras see both dots past the shell's far edge). Dots and rims
    (``<side>_holes``), triangulated in L at the same instant, give the rigid move that puts each rim over its dot
    at the unprobed goal's height (:func:`eyehand.vision.servo.sight.sight_coarse_move`); the goal (a tool pose in W,
    through the believed X_GL, the cup face level) is renewed at every sample that sees them and kept once the shell
    covers them; the tool goes there by the pose law (gain ``gain``, saturated). ``stage`` is 0 meanwhile. The move
    is measured, not believed: the hand-eye error enters only as a turn of the move (3 deg of the 25 mm left after
    the last sample that sees the dots: about 1 mm), which the glimpses then capture.

    Pick (``enable`` 2): the cup's green bellows and the shell's two holes on the table (FeatureExtractor
    targets "cup" and "holes"), each triangulated from both images, give the bellows and the point
    ``approach_m`` above the shell's centre in L, with the shell's x along the holes and its z along the world's
    vertical as believed: v_L = k (p* - p) (m/s) moves the cameras (and the cup) there, mapped to W through the
    believed X_GL (at most ``pick_v_max``), while the tool turns towards the grasp orientation they imply;
    ``converged`` once within ``pick_tol_m``. Both points are seen by the same cameras, so the hand-eye error moves
    neither; ``error`` then holds the position error in mm. Where the holes are not both seen by both cameras
    (the cup's bellows can cut one off the face's outline), the shell's stereo pose (``X_LS_hat`` while
    ``shell_valid``) gives the shell's centre and x axis instead. The cup turns to the believed vertical (it then
    comes down level, by the arm's kinematics, onto the flat shell: turned to the shell's measured normal, taken to
    W through the believed X_GL, it would come down 3 deg tilted), but the approach point lies ``approach_m``
    along the shell's measured normal (the outline pose's, kept from its last valid sample), so that the cup
    comes down on the shell's centre.

    Feature loss: without both dots seen by some camera (yaw needs two) and no coarse goal to reach (or once the
    servo on the dots has started), the output is zero (the arm holds),
    ``holding_still`` is 1, and servoing resumes when they return; ``lost`` is 1 while, in the coarse stage, no dot was
    seen anywhere and no goal is kept (the Supervisor then searches). While ``enable`` is 0 the output is zero. Outputs
    are held between samples and never NaN. ``error`` is the RMS error of the [left, right] camera's dots
    (pixels; 0 for a camera that sees none).
    """

    def __init__(self, *, rig, X_GL: RigidTransform, period_s: float, offset_s: float = 0.0, gain: float = 2.0,
                 interaction: str = "desired", hover_m: float = 0.002, probe_m: float = 0.005, tol_px: float = 0.5,
                 v_max: float = 0.05, w_max: float = 0.3, settle_m: float = 1e-4, settle_rad: float = 2e-3,
                 approach_m: float = 0.05, pick_tol_m: float = 0.001, pick_v_max: float = 0.05):
        super().__init__()
        if interaction not in INTERACTION_CHOICES:
            raise ValueError(f"interaction: must be one of {', '.join(INTERACTION_CHOICES)} (got {interaction!r})")
        for name, value in (("period_s", period_s), ("gain", gain), ("hover_m", hover_m), ("probe_m", probe_m),
                            ("tol_px", tol_px), ("v_max", v_max), ("w_max", w_max), ("pick_v_max", pick_v_max)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 (got {value})")
        self.period_s, self.gain, self.interaction = period_s, gain, interaction
        self._rig = rig
        X_LR = np.asarray(rig.X_LR, float)
        self._X_CL = {"left": np.eye(4), "right": np.linalg.inv(X_LR)}
        self._X_GL = X_GL.GetAsMatrix4()
        self._hover, self._probe_m, self._tol = hover_m, probe_m, tol_px
        self._v_max, self._w_max, self._settle_m, self._settle_rad = v_max, w_max, settle_m, settle_rad
        self._approach, self._pick_tol, self._pick_v_max = approach_m, pick_tol_m, pick_v_max
        # The rims' centres in each camera with the shell at the nominal grasp (depths of the goal only).
        X_GS = invert_pose(parts.X_SG_GRASP)
        p_GH = transform_points(X_GS, parts.sight_centers())
        self._p_CH = {side: transform_points(self._X_CL[side] @ np.linalg.inv(self._X_GL), p_GH) for side in SIDES}
        self._declare_sight_inputs()
        self._state = self.DeclareDiscreteState(_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        for name, key, size in (("V_WG_command", "V", 6), ("error", "error", 2), ("converged", "converged", 1),
                                ("holding_still", "holding_still", 1), ("stage", "stage", 1), ("lost", "lost", 1)):
            self._ports[name] = self.DeclareVectorOutputPort(name, size, self._slice(_STATE[key]),
                                                             prerequisites_of_calc=ticket)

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

    # Implementation.
    def _slice(self, index):
        def calc(context, output: BasicVector):
            output.SetFromVector(np.atleast_1d(context.get_discrete_state(self._state).get_value()[index]))

        return calc

    def _intrinsics(self, side: str):
        r = self._rig
        return (r.K_left, r.dist_left) if side == "left" else (r.K_right, r.dist_right)

    def _sight(self, context, *, glimpses: bool = False):
        """Each camera's dots and rims as normalised points (2 x 2 each) and which dots it sees (2): whole, or
        with ``glimpses`` any part of them where none is whole."""
        out = {}
        for side in SIDES:
            K, dist = self._intrinsics(side)
            uv = self._ports[f"{side}_sight_uv"].Eval(context).reshape(4, 2)
            flags = self._ports[f"{side}_sight_visible"].Eval(context)
            seen = (flags[:2] > 0.5) & (flags[2:] > 0.5)
            if glimpses:
                g_uv = self._ports[f"{side}_glimpses_uv"].Eval(context).reshape(4, 2)
                g_flags = self._ports[f"{side}_glimpses_visible"].Eval(context)
                part = ~seen & (g_flags[:2] > 0.5) & (g_flags[2:] > 0.5)
                uv = np.where(np.concatenate([part, part])[:, None], g_uv, uv)
                seen = seen | part
            xy = pixels_to_normalized(uv, K, dist)
            out[side] = (xy[:2], xy[2:], seen)
        return out

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        x[_STATE["V"]], x[_STATE["holding_still"]], x[_STATE["lost"]] = 0.0, 0.0, 0.0
        mode = int(round(self._enable_port.Eval(context)[0]))
        if mode in (ServoMode.PLACE, ServoMode.PICK) and self.blind(context):
            x[_STATE["holding_still"]], x[_STATE["converged"]], x[_STATE["settled"]] = 1.0, 0.0, 0.0  # blind: hold
        elif mode == ServoMode.PROBE:
            x[_STATE["converged"]], x[_STATE["settled"]], x[_STATE["remaining"]] = 0, 0, 0.0
            self._probe(context, x)
        elif mode == ServoMode.PICK:
            self._pick(context, x)
        elif mode != ServoMode.PLACE:
            x[_STATE["stage"]], x[_STATE["converged"]], x[_STATE["error"]], x[_STATE["settled"]] = 0, 0, 0, 0
            x[_STATE["remaining"]], x[_STATE["coarse_set"]], x[_STATE["coarse_done"]] = 0.0, 0.0, 0.0
            x[_STATE["normal_set"]] = 0.0
        else:
            if not (x[_STATE["slope_ok"]] > 0.5).any():
                self._probe(context, x, rest=True)  # the converged servo's last sample starts the probe
            try:
                self._servo(context, x)
            except ServoError:
                x[_STATE["V"]], x[_STATE["holding_still"]] = 0.0, 1.0  # a degenerate view: hold
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _pick(self, context, x):
        x[_STATE["stage"]] = 0.0
        xy, cup_seen, holes_seen = {}, True, True
        for side in SIDES:
            K, dist = self._intrinsics(side)
            cup_seen &= bool(self._ports[f"{side}_cup_visible"].Eval(context)[0] > 0.5)
            holes_seen &= bool((self._ports[f"{side}_holes_visible"].Eval(context) > 0.5).all())
            uv = np.vstack([self._ports[f"{side}_cup_uv"].Eval(context)[None],
                            self._ports[f"{side}_holes_uv"].Eval(context).reshape(2, 2)])
            xy[side] = pixels_to_normalized(uv, K, dist)
        outline = self._shell_valid_port.Eval(context)[0] > 0.5
        if not cup_seen or not (holes_seen or outline):
            x[_STATE["holding_still"]], x[_STATE["converged"]] = 1.0, 0.0  # cup or shell not in both images: hold
            return
        rows = slice(0, 3 if holes_seen else 1)  # the cup, and the holes when both cameras see them
        try:
            p_L = triangulate_normalized(xy["left"][rows], xy["right"][rows], np.asarray(self._rig.X_LR, float))
        except StereoError:  # rays that do not meet in front of both cameras: hold
            x[_STATE["holding_still"]], x[_STATE["converged"]] = 1.0, 0.0
            return
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        R_WL = X_WG[:3, :3] @ self._X_GL[:3, :3]
        # The shell in L: z the world's up as believed (the cup comes down along it, through the arm's exact
        # kinematics, so its face meets the flat shell flat), x from hole 1 to hole 0 (-x to +x) with the centre
        # off the holes' midpoint by their y in S; or x and the centre from the outline pose.
        z_S = R_WL.T @ [0.0, 0.0, 1.0]
        try:
            if holes_seen:
                p_cup, p_H0, p_H1 = p_L
                X_LS = shell_from_holes(p_H0, p_H1, z_S)
            else:
                p_cup, X_LS_hat = p_L[0], self._X_LS_port.Eval(context)
                p, x_axis = X_LS_hat.translation(), X_LS_hat.rotation().matrix()[:, 0]
                X_LS = pair_frame(p + x_axis, p - x_axis, z_S)
        except ServoError:  # the holes (or the outline's x) along the vertical: hold
            x[_STATE["holding_still"]], x[_STATE["converged"]] = 1.0, 0.0
            return
        R_LS, p_LS = X_LS[:3, :3], X_LS[:3, 3]
        # The approach point: above the shell along its own normal (the true vertical: the shell lies flat),
        # measured by the outline pose whenever it is valid and kept in W for when it is not (close to the shell
        # the outline leaves the views). Along the believed vertical, a 3 deg hand-eye error would put the cup
        # 3 mm off the shell's centre from 55 mm up, and the shell, held off-centre, would hang 0.7 deg tilted.
        normal_W = R_WL @ self._X_LS_port.Eval(context).rotation().matrix()[:, 2]
        if outline and lies_flat(normal_W):  # (a normal leaning further is an outline cut by the bellows)
            x[_STATE["normal_W"]], x[_STATE["normal_set"]] = normal_W, 1.0
        n_L = R_WL.T @ x[_STATE["normal_W"]] if x[_STATE["normal_set"]] else z_S
        e_L = p_LS + (self._approach - CUP_MARK_Z_G) * n_L - p_cup
        R_WGd = R_WL @ R_LS @ parts.X_SG_GRASP[:3, :3]
        w_W = self.gain * rotation_log(R_WGd @ X_WG[:3, :3].T)
        V_vw = saturate_twist(np.concatenate([R_WL @ (self.gain * e_L), w_W]), self._pick_v_max, self._w_max)
        x[_STATE["V"]] = np.concatenate([V_vw[3:], V_vw[:3]])
        x[_STATE["error"]] = [1e3 * np.linalg.norm(e_L), 0.0]
        x[_STATE["converged"]] = float(np.linalg.norm(e_L) < self._pick_tol)

    def _probe(self, context, x, *, rest: bool = False):
        """The tool goes straight down by probe_m (the Supervisor's kinematic move): each dot's image motion
        over it, measured here (:func:`eyehand.vision.servo.laws.probe_sample`), is the parallax of the hover
        goal. With ``rest`` (the servo before the probe) the dots seen become the probe's references."""
        sight = self._sight(context)
        dots = np.vstack([sight[side][0] for side in SIDES])
        seen = np.concatenate([sight[side][2] for side in SIDES])
        z = self._X_WG_port.Eval(context).GetAsMatrix4()[2, 3]
        keys = ("probe_xy0", "probe_seen0", "probe_z0", "slope", "slope_ok")
        measured = probe_sample(dots, seen, z, *(x[_STATE[k]] for k in keys), min_dz=0.5 * self._probe_m,
                                rest=rest)
        set_fields(x, _STATE, keys, measured)

    def _servo(self, context, x):
        whole = self._sight(context)
        # Until every dot shows whole in both cameras, the dots partly hidden by their holes steer too (coarse).
        full = all(whole[side][2].all() for side in SIDES)
        sight = whole if full else self._sight(context, glimpses=True)
        probed = x[_STATE["slope_ok"]].reshape(2, 2) > 0.5
        thickness = parts.SHELL_SIZE[2]
        drop = thickness + self._hover + (0.0 if probed.any() else self._probe_m)
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        X_WL = X_WG @ self._X_GL
        down_W = np.array([0.0, 0.0, -1.0])
        blocks, block_cameras, rms, dots_seen = [], [], [0.0, 0.0], set()
        for c, side in enumerate(SIDES):
            dot_xy, rim_xy, seen = sight[side]
            k = np.flatnonzero(seen)
            if len(k) == 0:
                continue
            R_CW = (X_WL @ np.linalg.inv(self._X_CL[side]))[:3, :3].T
            Z_rim = self._p_CH[side][k, 2]
            down_C = R_CW @ down_W
            desired = sight_goal(rim_xy[k], drop, down_C=down_C, Z_rim=Z_rim)
            measured = probed[c, k]
            if measured.any():
                # The dots' image motion over exactly probe_m of descent (the Supervisor's move ends within its
                # tolerance): minus the slope per metre of height, times probe_m.
                shift = -self._probe_m * x[_STATE["slope"]].reshape(2, 2, 2)[c, k[measured]]
                desired[measured] = sight_goal(rim_xy[k[measured]], drop, down_C=down_C, Z_rim=Z_rim[measured],
                                               probe_shift=shift, probe_m=self._probe_m)
            Z = Z_rim + drop * down_C[2]
            blocks.append({"xy": dot_xy[k], "xy_desired": desired, "Z": Z, "Z_desired": Z,
                           "X_CL": self._X_CL[side]})
            block_cameras.append(c)
            Kc, _ = self._intrinsics(side)
            rms[c] = float(np.sqrt(np.mean(np.sum(((dot_xy[k] - desired) * np.diag(Kc)[:2]) ** 2, axis=1))))
            dots_seen.update(k.tolist())
        if dots_seen != {0, 1} and not x[_STATE["coarse_done"]]:
            self._coarse(context, x, X_WG, drop)
            return
        if dots_seen != {0, 1}:
            x[_STATE["holding_still"]] = 1.0  # a dot lost: hold still until it returns
            x[_STATE["settled"]], x[_STATE["converged"]] = 0, 0
            return
        x[_STATE["coarse_done"]] = 1.0
        # Four degrees of freedom: translation, and the turn about the world's vertical (as the calibration
        # believes it); the tilt is levelled by kinematics below.
        basis = yaw_and_translation_basis(X_WL[:3, :3].T @ [0.0, 0.0, 1.0])
        V_raw, _ = binocular_ibvs_twist([blocks], gain=self.gain, interaction=self.interaction, moving="cameras",
                                        basis=basis)
        V_L = saturate_twist(V_raw, self._v_max, self._w_max)
        x[_STATE["error"]], x[_STATE["stage"]] = rms, 2.0 if full else 1.0
        # The error the law still corrects (J V / k, pixels, each camera's RMS): the four features never agree
        # exactly with one levelled pose (a shell held a little tilted on the cup face, a believed calibration's
        # errors), and that residual no motion of the four degrees of freedom removes (the generalisation sweep's
        # align timeouts had 0.9 px of it, at rest over the seat), so it is no part of the test.
        (J,), _ = task_jacobians([blocks], interaction=self.interaction, moving="cameras")
        change = (J @ V_raw / self.gain).reshape(-1, 2)
        removable, row = [0.0, 0.0], 0
        for block, c in zip(blocks, block_cameras, strict=True):
            n = len(block["xy"])
            Kc, _ = self._intrinsics(SIDES[c])
            removable[c] = float(np.sqrt(np.mean(np.sum((change[row:row + n] * np.diag(Kc)[:2]) ** 2, axis=1))))
            row += n
        # The correction at the shell's centre (the twist is about L's origin, where a small turn reads as a big
        # shift), as a running mean over about 0.25 s of samples: image noise makes each sample's twist jitter.
        p_LS = transform_points(np.linalg.inv(self._X_GL) @ invert_pose(parts.X_SG_GRASP), np.zeros((1, 3)))[0]
        at_shell = np.concatenate([V_L[:3] + np.cross(V_L[3:], p_LS), V_L[3:]]) / self.gain
        x[_STATE["remaining"]] = (1 - _SMOOTHING) * x[_STATE["remaining"]] + _SMOOTHING * at_shell
        remaining = x[_STATE["remaining"]]
        tol = self._tol if probed.any() else max(self._tol, _UNPROBED_TOL_PX)
        within = (full and max(removable) < tol and np.linalg.norm(remaining[:3]) < self._settle_m
                  and np.linalg.norm(remaining[3:]) < self._settle_rad)
        x[_STATE["settled"]] = x[_STATE["settled"]] + 1 if within else 0
        x[_STATE["converged"]] = float(x[_STATE["settled"]] >= SETTLE_SAMPLES)
        # The cameras, the tool and the shell: one rigid body; move the twist from L's origin to G. The tilt is
        # the arm's own: the cup face turns level (the phone lies flat; the seal holds the shell on the cup face),
        # by kinematics, about G.
        V_WG = camera_to_tool_twist(V_L, X_WL[:3, :3], X_WG[:3, 3] - X_WL[:3, 3])
        V_WG[:3] += self._levelling(X_WG)
        x[_STATE["V"]] = V_WG

    def _levelling(self, X_WG) -> np.ndarray:
        """The angular velocity (W, rad/s) that turns the cup face level at the servo's gain."""
        return self.gain * level_rotation_vector(X_WG[:3, :3])

    def _coarse(self, context, x, X_WG, drop):
        """The coarse stage: renew the goal from the dots seen beside the shell, if both cameras see both dots
        and both holes, and move towards the goal; hold without one."""
        x[_STATE["stage"]], x[_STATE["settled"]], x[_STATE["converged"]] = 0.0, 0, 0
        uv = dots_and_holes(self._ports, context)
        X_WL = X_WG @ self._X_GL
        if uv is not None:
            try:
                p_L = triangulate(*uv, self._rig)
                T_L = sight_coarse_move(p_L[:2], p_L[2:], X_WL[:3, :3].T @ [0.0, 0.0, 1.0], drop)
            except (StereoError, ServoError):
                T_L = None
            if T_L is not None:
                X_WGd = X_WL @ T_L @ np.linalg.inv(X_WL) @ X_WG
                X_WGd[:3, :3] = _levelled(X_WGd[:3, :3])
                x[_STATE["coarse_goal"]] = np.concatenate([X_WGd[:3, :3].ravel(), X_WGd[:3, 3]])
                x[_STATE["coarse_set"]] = 1.0
        if not x[_STATE["coarse_set"]]:
            # Neither the dots through the holes nor beside the shell, and no goal kept: hold, lost (the
            # Supervisor may search).
            x[_STATE["holding_still"]], x[_STATE["lost"]] = 1.0, 1.0
            return
        X_WGd = np.eye(4)
        goal = x[_STATE["coarse_goal"]]
        X_WGd[:3, :3], X_WGd[:3, 3] = goal[:9].reshape(3, 3), goal[9:]
        x[_STATE["V"]] = pose_error_twist(X_WG, X_WGd, k_angular=self.gain, k_linear=self.gain, w_max=self._w_max,
                                          v_max=self._v_max)



def dots_and_holes(ports: dict, context):
    """Each camera's pixels (4 x 2) of the phone's two dots beside the shell and the shell's two holes, for the
    coarse stage: (left, right), or None unless both cameras see all four (``ports`` as
    :class:`SightInputs` declares them)."""
    uv = []
    for side in SIDES:
        seen = [(ports[f"{side}_{t}_visible"].Eval(context) > 0.5).all() for t in ("phone_dots", "holes")]
        if not all(seen):
            return None
        uv.append(np.vstack([ports[f"{side}_{t}_uv"].Eval(context).reshape(2, 2) for t in ("phone_dots", "holes")]))
    return tuple(uv)


def _levelled(R_WG: np.ndarray) -> np.ndarray:
    """R_WG turned by the least rotation that points the cup axis z_G straight down."""
    return exp_so3(level_rotation_vector(R_WG)) @ R_WG
