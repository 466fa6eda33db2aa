"""SightPoseEstimator: the pose errors of the eye-in-hand PBVS assembly, triangulated by the pair on the tool."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.systems.servo.ibvs_eye_in_hand_controller import (
    SETTLE_SAMPLES,
    SIDES,
    SightInputs,
    dots_and_holes,
)
from eyehand.systems.servo.servo_inputs import ServoMode, set_fields, state_layout
from eyehand.vision import parts
from eyehand.vision.camera_model import pixels_to_normalized
from eyehand.vision.features.marks import CUP_MARK_Z_G
from eyehand.vision.pose.stereo import StereoError, triangulate, triangulate_normalized
from eyehand.vision.servo.laws import (
    ServoError,
    lies_flat,
    pair_frame,
    pose_error_camera,
    probe_sample,
    ray_plane_points,
)
from eyehand.vision.servo.sight import shell_from_holes, sight_pose_goal

# The discrete state's fields and sizes (1: a scalar), laid out in this order.
_FIELDS = (("X", 16), ("X_desired", 16), ("valid", 1), ("active", 1), ("converged", 1), ("settled", 1),
           ("stage", 1), ("error", 6), ("probed", 1), ("probe_p0", 6), ("probe_seen0", 1), ("probe_z0", 1),
           ("drop", 6), ("drop_ok", 1), ("coarse_W", 16), ("coarse_desired", 16), ("coarse_set", 1),
           ("coarse_done", 1), ("normal_W", 3), ("normal_set", 1), ("pick_probed", 1), ("pick_p0", 3),
           ("pick_seen0", 1), ("pick_z0", 1), ("pick_down", 3), ("pick_down_ok", 1), ("cup_L", 3), ("cup_set", 1),
           ("shell_W", 16), ("shell_set", 1), ("goal_kept", 1), ("lost", 1))
_STATE, _SIZE = state_layout(_FIELDS)
_SMOOTHING = 0.2  # weight of the newest sample in the running mean of the pose error (convergence test only)


class SightPoseEstimator(SightInputs, LeafSystem):
    """The target's pose and its goal in the left camera L, for seed 001's PI law (a PoseGoal with ``goal_input``
    feeding a VisualServoController that runs the PbvsPiLaw) in the eye-in-hand assembly of seed 000's parts.

    .. pydrake_system::

        name: SightPoseEstimator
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
        - X_LO_hat
        - X_LO_desired
        - valid
        - active
        - converged
        - error
        - stage
        - goal_kept
        - lost

    Frames: L, R the cameras on the tool G; S the shell; D the phone's pair of sight dots (origin at their
    midpoint, x from the magenta to the yellow dot, z the phone's normal); W the world. Every feature is
    triangulated by the pair (believed ``rig``); the believed ``X_GL`` gives only the world's vertical in L
    (from the arm's kinematics) and the cup's axis in L, never a position. The Supervisor's ``enable``
    (servo_enable) chooses what O is:

    - place (1): O = D, from the two dots seen through the carried shell's holes; the goal is D at the holes'
      rims' midpoint plus the drop (shell thickness + ``hover_m``, and ``probe_m`` more before the probe), its z
      along the shell's normal, its x from rim to rim (:func:`eyehand.vision.servo.sight.sight_pose_goal`).
      The holes ride with the cameras, so the goal is (nearly) fixed in L, as seed 001's X_CO_desired, yet
      measured in the same images: neither the grasp nor the hand-eye position enters it. The error's turn
      levels the shell onto the phone (the tilt between the arm's vertical and the cup's axis, both in L
      through the same believed rotation, so it reaches the tool exactly through eq 12) and yaws it onto the
      dots. Until all four (dot, camera) features show whole, dots partly hidden by their holes steer as well
      (target "glimpses"; ``stage`` 1, 2 with all four). Coarse stage (``stage`` 0), until a dot shows
      through the holes in both cameras: O = D from the two dots seen beside the shell (target
      "phone_dots"; the transfer ends short of the phone, where both cameras see them past the shell's far
      edge), against the same goal; D is kept in W (through the believed X_GL) once the shell covers the dots,
      so the move goes on until the holes meet them (as IbvsEyeInHandController's coarse stage).
    - probe (3): the Supervisor moves the tool straight down by ``probe_m``; the dots' triangulated motion
      over it is the world's vertical as the believed stereo rig reconstructs it (per metre of true descent),
      and the goal's drop then follows it instead of the modelled normal: an intrinsic error that shears the
      reconstruction shears the drop alike.
    - pick (2): O = S, from the shell's two holes on the table (x along them, z the world's vertical); the goal
      is S ``approach_m`` below the cup's bellows (seen by the same cameras) along the shell's own normal, as
      its outline pose (``X_LS_hat`` while ``shell_valid``) measures it and kept in W from its last valid
      sample (along the cup's axis as believed until then: a 3 deg hand-eye error would put the cup 3 mm off
      the shell's centre, and an off-centre shell hangs tilted on the cup), turned as the grasp parts.X_SG_GRASP
      says. While the bellows hides a hole from one camera (the open-loop approach, under
      calibration error, can end with the cup over one), the holes come from the other camera alone, where its
      rays meet the shell's top face (the table's plane plus the shell's thickness) as the arm and the believed
      X_GL place it: a coarse stage, some mm off under the hand-eye error, that never counts as converged;
      the triangulated holes take over once both cameras see them. Where neither camera sees both holes, the
      shell's outline pose gives its centre and x (z the believed vertical). With ``pick_probe_m`` > 0 the goal
      lies that much higher until the pick's probe.
    - pick probe (4): the Supervisor moves the tool straight down by ``pick_probe_m``; the holes' triangulated
      motion over it is the tool's descent as the believed rig reconstructs it (per metre), and the pick's goal
      then lies ``approach_m`` along it from the cup's face (the outline normal is a plane fit in the same
      reconstruction, which an intrinsic error shears differently: 3.6 deg off, 5.5 mm at the shell under
      3 %).

    In the pick, where the cup's bellows or the shell's features are hidden for some samples (the bellows over
    a hole in each view, the outline cut), the cup's last position is kept in L (it rides with the cameras) and
    the shell's last measured pose in W (it lies still), and the servo goes on towards them; ``goal_kept`` is 1
    for such samples, which count as converged only before the pick's probe (which, 20 mm lower, measures
    again; the run report notes them in its phase log). A camera
    that sees nothing at all (``blind``: a blacked-out or lost frame) is not a hidden part: ``valid`` is then 0
    and the controller holds still until the camera sees again. ``lost`` is 1 while, in the place's coarse stage,
    no dot was seen anywhere and no goal is kept (``valid`` 0; the Supervisor then searches).

    ``valid`` is 1 when the features needed were seen by both cameras and triangulated; ``active`` is 1 in
    place and pick (the controller's switch). ``converged`` is 1 once, for SETTLE_SAMPLES samples in a row,
    the running mean of the pose error (``error``, [p; theta u], m and rad) is within ``settle_m`` and
    ``settle_rad`` (place, with all four features whole) or ``pick_tol_m`` and ``pick_tol_rad`` (pick).
    Outputs are held between samples and never NaN.
    """

    def __init__(self, *, rig, X_GL: RigidTransform, period_s: float, offset_s: float = 0.0,
                 hover_m: float = 0.002, probe_m: float = 0.005, approach_m: float = 0.05, settle_m: float = 1e-4,
                 settle_rad: float = 2e-3, pick_tol_m: float = 0.001, pick_tol_rad: float = 0.0175,
                 pick_probe_m: float = 0.0):
        super().__init__()
        for name, value in (("period_s", period_s), ("hover_m", hover_m), ("probe_m", probe_m),
                            ("approach_m", approach_m), ("settle_m", settle_m), ("settle_rad", settle_rad),
                            ("pick_tol_m", pick_tol_m), ("pick_tol_rad", pick_tol_rad)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 (got {value})")
        if not pick_probe_m >= 0:
            raise ValueError(f"pick_probe_m: must be >= 0 (got {pick_probe_m})")
        self._pick_probe_m = pick_probe_m
        self.period_s = period_s
        self._rig = rig
        self._X_LR = np.asarray(rig.X_LR, float)
        self._X_GL = X_GL.GetAsMatrix4()
        self._hover, self._probe_m, self._approach = hover_m, probe_m, approach_m
        self._settle, self._pick_tol = (settle_m, settle_rad), (pick_tol_m, pick_tol_rad)
        R_LG = self._X_GL[:3, :3].T
        self._z_G_L = R_LG[:, 2]  # the cup's axis (out of the cup) in L
        self._R_LS_grasp = R_LG @ parts.X_SG_GRASP[:3, :3].T
        self._declare_sight_inputs()
        x0 = np.zeros(_SIZE)
        x0[_STATE["X"]] = x0[_STATE["X_desired"]] = np.eye(4).ravel()
        self._state = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        for name, key in (("X_LO_hat", "X"), ("X_LO_desired", "X_desired")):
            self._ports[name] = self.DeclareAbstractOutputPort(
                name, lambda: AbstractValue.Make(RigidTransform()), self._pose(_STATE[key]),
                prerequisites_of_calc=ticket)
        for name, size in (("valid", 1), ("active", 1), ("converged", 1), ("error", 6), ("stage", 1),
                           ("goal_kept", 1), ("lost", 1)):
            self._ports[name] = self.DeclareVectorOutputPort(name, size, self._slice(_STATE[name]),
                                                             prerequisites_of_calc=ticket)

    def X_LO_hat_output_port(self):
        return self._ports["X_LO_hat"]

    def X_LO_desired_output_port(self):
        return self._ports["X_LO_desired"]

    def valid_output_port(self):
        return self._ports["valid"]

    def active_output_port(self):
        return self._ports["active"]

    def converged_output_port(self):
        return self._ports["converged"]

    def error_output_port(self):
        return self._ports["error"]

    def stage_output_port(self):
        return self._ports["stage"]

    def goal_kept_output_port(self):
        return self._ports["goal_kept"]

    def lost_output_port(self):
        return self._ports["lost"]

    # Implementation.
    def _slice(self, index):
        def calc(context, output: BasicVector):
            output.SetFromVector(np.atleast_1d(context.get_discrete_state(self._state).get_value()[index]))

        return calc

    def _pose(self, index):
        def calc(context, output):
            output.set_value(RigidTransform(context.get_discrete_state(self._state).get_value()[index].reshape(4, 4)))

        return calc

    def _normalized(self, context, target: str, rows: int, side: str) -> tuple[np.ndarray, np.ndarray]:
        K, dist = (self._rig.K_left, self._rig.dist_left) if side == "left" else (self._rig.K_right,
                                                                                  self._rig.dist_right)
        uv = self._ports[f"{side}_{target}_uv"].Eval(context).reshape(rows, 2)
        return pixels_to_normalized(uv, K, dist), self._ports[f"{side}_{target}_visible"].Eval(context) > 0.5

    def _dots_and_rims(self, context) -> tuple[np.ndarray | None, bool]:
        """The dots and their rims triangulated in L (4 x 3: dots, then rims) and whether all four (dot,
        camera) features were whole; None when a dot is not seen, at least in part, by both cameras."""
        xy, whole = {}, True
        for side in SIDES:
            s_xy, s_seen = self._normalized(context, "sight", 4, side)
            g_xy, g_seen = self._normalized(context, "glimpses", 4, side)
            seen = s_seen[:2] & s_seen[2:]
            part = ~seen & g_seen[:2] & g_seen[2:]
            if not (seen | part).all():
                return None, False
            whole &= bool(seen.all())
            xy[side] = np.where(np.concatenate([part, part])[:, None], g_xy, s_xy)
        try:
            return triangulate_normalized(xy["left"], xy["right"], self._X_LR), whole
        except StereoError:  # rays that do not meet in front of both cameras
            return None, False

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        mode = int(round(self._enable_port.Eval(context)[0]))
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        up_L = (X_WG[:3, :3] @ self._X_GL[:3, :3]).T @ [0.0, 0.0, 1.0]  # the world's vertical in L, as believed
        x[_STATE["valid"]], x[_STATE["active"]] = 0.0, float(mode in (ServoMode.PLACE, ServoMode.PICK))
        x[_STATE["goal_kept"]], x[_STATE["lost"]] = 0.0, 0.0
        if mode == ServoMode.PROBE:
            self._probe(context, x, X_WG)
            goal = None
        elif mode == ServoMode.PICK_PROBE:
            self._pick_probe(context, x, X_WG)
            goal = None
        elif mode in (ServoMode.PLACE, ServoMode.PICK) and self.blind(context):
            goal = None  # a camera sees nothing at all: the controller holds still until it does
        elif mode == ServoMode.PLACE:
            if x[_STATE["probed"]] < 0.5:
                self._probe(context, x, X_WG, rest=True)  # the converged servo's last sample starts the probe
            goal = self._place(context, x, up_L)
        elif mode == ServoMode.PICK:
            if self._pick_probe_m > 0 and x[_STATE["pick_probed"]] < 0.5:
                self._pick_probe(context, x, X_WG, rest=True)
            goal = self._pick(context, x, up_L)
        else:
            goal = None
            x[_STATE["stage"]], x[_STATE["coarse_set"]], x[_STATE["coarse_done"]] = 0.0, 0.0, 0.0
            x[_STATE["normal_set"]], x[_STATE["cup_set"]], x[_STATE["shell_set"]] = 0.0, 0.0, 0.0
        if mode not in (ServoMode.PLACE, ServoMode.PICK):
            x[_STATE["converged"]], x[_STATE["settled"]], x[_STATE["error"]] = 0.0, 0.0, 0.0
        if goal is not None:
            X, X_desired, tol, full = goal
            first = x[_STATE["valid"]] < 0.5 and not x[_STATE["error"]].any()
            e = pose_error_camera(X, X_desired)
            x[_STATE["error"]] = e if first else (1 - _SMOOTHING) * x[_STATE["error"]] + _SMOOTHING * e
            x[_STATE["X"]], x[_STATE["X_desired"]], x[_STATE["valid"]] = X.ravel(), X_desired.ravel(), 1.0
            mean = x[_STATE["error"]]
            within = full and np.linalg.norm(mean[:3]) < tol[0] and np.linalg.norm(mean[3:]) < tol[1]
            x[_STATE["settled"]] = x[_STATE["settled"]] + 1 if within else 0
        elif mode in (ServoMode.PLACE, ServoMode.PICK):
            x[_STATE["settled"]] = 0  # features lost: the controller holds
        x[_STATE["converged"]] = float(x[_STATE["settled"]] >= SETTLE_SAMPLES)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _place(self, context, x, up_L):
        p, whole = self._dots_and_rims(context)
        if p is None and not x[_STATE["coarse_done"]]:
            return self._coarse(context, x, up_L)
        if p is None:
            return None
        x[_STATE["stage"]], x[_STATE["coarse_done"]] = (2.0 if whole else 1.0), 1.0
        normal_L = -self._z_G_L  # the shell's face normal: the cup holds it flat on its face
        drop = parts.SHELL_SIZE[2] + self._hover
        if x[_STATE["drop_ok"]] > 0.5:
            # The dots' motion per metre of the tool's height (both alike): the world's down as the believed rig
            # reconstructs it, since the tool went straight down.
            drop_L = drop * x[_STATE["drop"]].reshape(2, 3).mean(axis=0)
        else:  # modelled: before the probe (probe_m higher), or after one that did not see the dots throughout
            drop_L = -(drop + (0.0 if x[_STATE["probed"]] > 0.5 else self._probe_m)) * normal_L
        X, X_desired = sight_pose_goal(p[:2], p[2:], up=up_L, normal=normal_L, drop=drop_L)
        return X, X_desired, self._settle, whole

    def _coarse(self, context, x, up_L):
        """D and its goal from the dots beside the shell when both cameras see them and both holes; else D as
        kept in W, against the goal kept in L (the holes ride with the cameras); None before either."""
        x[_STATE["stage"]] = 0.0
        X_WL = self._X_WG_port.Eval(context).GetAsMatrix4() @ self._X_GL
        uv = dots_and_holes(self._ports, context)
        if uv is not None:
            try:
                p = triangulate(*uv, self._rig)
                drop_L = (parts.SHELL_SIZE[2] + self._hover + self._probe_m) * self._z_G_L
                X, X_desired = sight_pose_goal(p[:2], p[2:], up=up_L, normal=-self._z_G_L, drop=drop_L)
            except (StereoError, ServoError):
                X = None
            if X is not None:
                x[_STATE["coarse_W"]], x[_STATE["coarse_desired"]] = (X_WL @ X).ravel(), X_desired.ravel()
                x[_STATE["coarse_set"]] = 1.0
        if not x[_STATE["coarse_set"]]:
            x[_STATE["lost"]] = 1.0  # no dot seen anywhere, no goal kept: the Supervisor may search
            return None
        X = np.linalg.inv(X_WL) @ x[_STATE["coarse_W"]].reshape(4, 4)
        return X, x[_STATE["coarse_desired"]].reshape(4, 4), self._settle, False

    def _probe(self, context, x, X_WG, *, rest: bool = False):
        """The tool goes straight down by probe_m: the dots' triangulated motion per metre of descent is the
        world's up as the believed rig reconstructs it; the goal's drop is then along minus that."""
        p, whole = self._dots_and_rims(context)
        x[_STATE["probed"]] = float(not rest)
        seen = p is not None and whole
        keys = ("probe_p0", "probe_seen0", "probe_z0", "drop", "drop_ok")
        measured = probe_sample(p[:2].reshape(1, 6) if seen else np.zeros((1, 6)), [seen], X_WG[2, 3],
                                *(x[_STATE[k]] for k in keys), min_dz=0.5 * self._probe_m, rest=rest)
        set_fields(x, _STATE, keys, measured)

    def _pick_probe(self, context, x, X_WG, *, rest: bool = False):
        """The tool goes straight down by pick_probe_m over the shell: the holes' triangulated motion per metre of
        descent is the world's up as the believed rig reconstructs it; the approach point then lies along minus
        that from the cup, where the tool's straight descent takes it."""
        xy = {}
        for side in SIDES:
            h_xy, h_seen = self._normalized(context, "holes", 2, side)
            if h_seen.all():
                xy[side] = h_xy
        p = None
        if len(xy) == 2:
            try:
                p = triangulate_normalized(xy["left"], xy["right"], self._X_LR).mean(axis=0)
            except StereoError:
                p = None
        x[_STATE["pick_probed"]] = float(not rest)
        keys = ("pick_p0", "pick_seen0", "pick_z0", "pick_down", "pick_down_ok")
        measured = probe_sample(np.zeros((1, 3)) if p is None else p.reshape(1, 3), [p is not None], X_WG[2, 3],
                                *(x[_STATE[k]] for k in keys), min_dz=0.5 * self._pick_probe_m, rest=rest)
        set_fields(x, _STATE, keys, measured)

    def _pick(self, context, x, up_L):
        x[_STATE["stage"]] = 0.0
        X_WL = self._X_WG_port.Eval(context).GetAsMatrix4() @ self._X_GL
        measured = self._pick_measurement(context, up_L, X_WL)
        p_cup, X_LS, both = measured if measured is not None else (None, None, False)
        # A feature hidden for some samples (the bellows over a hole, the outline cut by the image's edge): the
        # cup rides with the cameras, so its last triangulated position is kept in L; the shell lies still on
        # the table, so its last measured pose is kept in W and seen through the arm's kinematics and the
        # believed X_GL. Such a goal steers on but counts as converged only before the pick's probe.
        if p_cup is not None:
            x[_STATE["cup_L"]], x[_STATE["cup_set"]] = p_cup, 1.0
        if X_LS is not None:
            x[_STATE["shell_W"]], x[_STATE["shell_set"]] = (X_WL @ X_LS).ravel(), 1.0
        x[_STATE["goal_kept"]] = float(p_cup is None or X_LS is None)
        if x[_STATE["goal_kept"]]:
            if not (x[_STATE["cup_set"]] and x[_STATE["shell_set"]]):
                return None
            p_cup = x[_STATE["cup_L"]]
            X_LS = np.linalg.inv(X_WL) @ x[_STATE["shell_W"]].reshape(4, 4)
            both = False
        R_WL = X_WL[:3, :3]
        normal_W = R_WL @ self._X_LS_port.Eval(context).rotation().matrix()[:, 2]
        if self._shell_valid_port.Eval(context)[0] > 0.5 and lies_flat(normal_W):  # (else a cut outline's fit)
            x[_STATE["normal_W"]], x[_STATE["normal_set"]] = normal_W, 1.0
        X_LS_desired = np.eye(4)
        X_LS_desired[:3, :3] = self._R_LS_grasp
        if x[_STATE["pick_down_ok"]] > 0.5:  # probed: the tool's straight descent, as the pair sees it
            X_LS_desired[:3, 3] = p_cup - CUP_MARK_Z_G * self._z_G_L + self._approach * x[_STATE["pick_down"]]
        else:  # along the measured normal, pick_probe_m higher before the probe
            down_L = -(R_WL.T @ x[_STATE["normal_W"]]) if x[_STATE["normal_set"]] else self._z_G_L
            height = self._approach + (0.0 if x[_STATE["pick_probed"]] > 0.5 else self._pick_probe_m)
            X_LS_desired[:3, 3] = p_cup + (height - CUP_MARK_Z_G) * down_L
        # Before the pick's probe any measurement may end the servo, a kept goal too: it only brings the tool
        # over the shell, and the probe and the servo after it measure again, 20 mm lower, where the holes show
        # wider of the bellows (under GL the bellows hid a different hole from each camera at the higher
        # hover, and a servo that could not converge there timed out).
        pre_probe = self._pick_probe_m > 0 and x[_STATE["pick_probed"]] < 0.5
        return X_LS, X_LS_desired, self._pick_tol, both or pre_probe

    def _pick_measurement(self, context, up_L, X_WL):
        """(p_cup, X_LS, both) as this sample measures them, None where their features are hidden: the cup's
        bellows triangulated; the shell from its two holes triangulated when both cameras see both (``both``),
        else from its outline pose (its centre and x, z the believed vertical), else from the holes where the
        rays of a camera that sees them meet the shell's top face (the table's plane plus the shell's
        thickness, placed by the arm and the believed X_GL): both from one camera when one sees both, else
        each from the camera that sees it (the bellows over a different hole in each view)."""
        xy, seen, cup_seen = {}, {}, True
        for side in SIDES:
            c_xy, c_seen = self._normalized(context, "cup", 1, side)
            h_xy, h_seen = self._normalized(context, "holes", 2, side)
            cup_seen &= bool(c_seen.all())
            xy[side], seen[side] = np.vstack([c_xy, h_xy]), h_seen
        both = bool(seen["left"].all() and seen["right"].all())
        rows = ([0] if cup_seen else []) + ([1, 2] if both else [])
        points = None
        if rows:
            try:
                points = triangulate_normalized(xy["left"][rows], xy["right"][rows], self._X_LR)
            except StereoError:  # rays that do not meet in front of both cameras
                points, both = None, False
        p_cup = points[0] if points is not None and cup_seen else None
        if both:
            return p_cup, shell_from_holes(*points[-2:], up_L), True
        if self._shell_valid_port.Eval(context)[0] > 0.5:
            X_LS_hat = self._X_LS_port.Eval(context)
            p, x_axis = X_LS_hat.translation(), X_LS_hat.rotation().matrix()[:, 0]
            try:
                return p_cup, pair_frame(p + x_axis, p - x_axis, up_L), False
            except ServoError:
                pass
        one = next((side for side in SIDES if seen[side].all()), None)
        sides = [one, one] if one else ["left" if seen["left"][k] else "right" if seen["right"][k] else None
                                        for k in range(2)]
        if None in sides:
            return p_cup, None, False
        try:
            holes = [ray_plane_points(xy[side][1 + k], np.eye(4) if side == "left" else self._X_LR, up_L,
                                      parts.SHELL_SIZE[2] - X_WL[2, 3])[0] for k, side in enumerate(sides)]
        except ServoError:
            return p_cup, None, False
        # Each hole from the one camera that sees it (the bellows over the other in each view): no camera sees
        # both, nor ever will at this hover, so this is the measurement the servo converges on (the top face's
        # height comes through the believed X_GL: the shell is then grasped a few mm off under a hand-eye
        # error, which the grasp measured at the seal and the place servo take up).
        return p_cup, shell_from_holes(holes[0], holes[1], up_L), one is None
