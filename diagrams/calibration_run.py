"""The simulated calibration procedures: ``eyehand run calibrate-eye-in-hand`` and ``calibrate-eye-to-hand``.

A scenario with ``task: calibrate`` and a chessboard K runs :func:`run_calibration`: the arm moves the cameras
over the board lying on the table (eye-in-hand, ``X_WK``) or presents the board held on its suction cup to the
fixed cameras (eye-to-hand, ``X_GK``) through a set of stations; at each one, once the arm is still, the two
cameras capture, the board's inner corners are detected in the rendered images and the robot's pose is read
from the plant's forward kinematics. From these, everything in :mod:`eyehand.vision` is estimated and scored
against the simulator's truth:

* the intrinsics of each camera (Zhang's method, :func:`~eyehand.vision.calibration.camera.calibrate_camera`);
* the stereo extrinsics (:func:`~eyehand.vision.calibration.camera.stereo_calibrate`);
* the hand-eye pose by AX = XB (Tsai-Lenz, :func:`~eyehand.vision.calibration.hand_eye.calibrate_hand_eye_tsai`)
  from the robot poses and the left camera's per-view board poses: ``X_EL`` eye-in-hand, ``X_AL`` eye-to-hand;
* the hand-eye pose by seed 000's touched points (eq 16-22): points reconstructed by the calibrated stereo pair
  and touched by the tool tip, their positions then read from the arm's kinematics (below).

Touched points (seed 000 eq 16-22 need at least 4 non-coplanar points)
    Eye-to-hand: the cup holds the board by its back with one inner corner on the cup axis (the scenario's
    ``X_GK`` puts it there, 3 mm beyond the cup face: the plate's thickness), so the tool's tip is a point
    both cameras see at every station: its stereo reconstruction ``p_LQ`` and its kinematic position ``p_AQ``
    form one pair, and the stations, at different depths and places, make the set non-coplanar.
    :func:`~eyehand.vision.calibration.hand_eye.calibrate_hand_eye_touched_points` then gives ``X_AL``.
    Eye-in-hand: after the stations, the tool tip (cup axis down) touches :data:`TOUCHED_CORNERS`, four corners of
    the board lying on the table, once each: the tool is commanded onto the corner's true position (the
    operator guiding the tip onto the mark) and the touched position ``p_AQ`` is read from the kinematics. At
    every station the stereo pair reconstructed the same corners, ``p_LQ``, while the flange was at ``X_AE_j``,
    so ``X_EA_j p_AQ = X_EL p_LQ``: seed eq 18-21 with the flange frame E in place of the base A, pooled over
    the stations. The corners of one flat board are coplanar in the world but not in L once pooled over
    stations that see the board from different directions; the seed's single fixed pose (eq 22) would need a
    non-planar target, which the cell does not have.
    Reconstruction: at a station every corner is triangulated and the board's geometry fitted to them; the
    touched corners are read off the fitted board (a corner triangulated alone errs by about 0.5 mm in depth).

Timing
    A move fixes the Diagram's input ``arm.X_WG_command`` and advances the simulation until the measured tool
    pose is within :data:`SETTLE_TOL_M` / :data:`SETTLE_TOL_DEG` of the command, or, when an unmodelled load
    (the board on the cup) leaves a static offset, until the tool is still (:data:`STILL_SPEED_M_S`). The
    simulator then advances to the next capture instant t_k = k / fps: the plant's state there is the one the
    camera renders (its capture is an update at t_k), and it is where the robot's pose is read.

Truth: the StereoCamera's intrinsics and its ``X_WL``, ``X_WR`` outputs, the arm base pose and the plant's
kinematics. No estimate uses it. The stations are planned with it (the board's pattern projected inside both
images, the arm's inverse kinematics within its joint limits), as a cell designer would with the cell's
drawings; a view whose detected corners stray more than :data:`DETECTION_CHECK_PX` from the projected truth is
rejected (a safeguard against a false detection; it never happens in the built-in scenarios); and the touches
aim at the true corners.

Frames (monogram notation): W world, A arm base, E flange, G tool (cup face), L and R the camera optical frames,
V the stereo rig (midway between L and R, axes of the cameras without their toe-in), K the board (centre of
its top face). Lengths in metres internally; the report gives mm, px, deg and %.
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import Solve

from eyehand.diagrams.scenario import Scenario, pose
from eyehand.diagrams.station import (
    cell_models,
    choose_renderer,
    make_arm_control_plant,
    make_simulator,
    station_of,
)
from eyehand.diagrams.tasks import make_calibrate_diagram
from eyehand.vision import parts
from eyehand.vision.calibration.camera import calibrate_camera, save_calibration, stereo_calibrate
from eyehand.vision.calibration.hand_eye import (
    HandEyeCalibration,
    calibrate_hand_eye_touched_points,
    calibrate_hand_eye_tsai,
    fit_rigid_kabsch,
    fit_rigid_linear,
)
from eyehand.vision.camera_model import pixels_to_normalized, project_points, transform_points
from eyehand.vision.features.chessboard import find_chessboard_corners
from eyehand.vision.pose.stereo import StereoError, triangulate
from eyehand.vision.se3 import exp_so3, invert_pose, pose_matrix, rotation_angle_deg, rotation_log

__all__ = ["run_calibration", "collect_calibration_data", "estimate_calibration", "calibration_errors",
           "CalibrationData", "StationSampling", "SAMPLING", "DEFAULT_VIEWS", "TOUCHED_CORNERS", "SUCCESS_CRITERIA",
           "FILES"]

# Views (stations accepted) of a full run; the issue asks for at least 12.
DEFAULT_VIEWS = 20
# Settling: the measured tool pose within this of the command (m, deg) ...
SETTLE_TOL_M = 1e-4
SETTLE_TOL_DEG = 0.05
# ... or, with a static offset, the tool moving slower than this (m/s, deg/s) while within SETTLE_NEAR_M /
# SETTLE_NEAR_DEG of the command. The inner loop's model of the arm does not include the board held on the cup
# (eye-to-hand), whose weight then leaves the tool 5-8 mm and 2-3 deg from the command (measured), still.
STILL_SPEED_M_S = 5e-4
STILL_SPEED_DEG_S = 0.02
SETTLE_NEAR_M = 0.02
SETTLE_NEAR_DEG = 5.0
# The settling test runs every CHECK_PERIOD_S of simulated time; a move that takes longer than MOVE_TIMEOUT_S
# is abandoned (its station skipped).
CHECK_PERIOD_S = 0.02
MOVE_TIMEOUT_S = 8.0
# The board's pattern with its quiet zone (_PATTERN_HALF) must project this far inside both images (pixels);
# stations are planned with a wider margin, for the arm's static offset under load (eye-to-hand, below).
IMAGE_MARGIN_PX = 2.0
PLAN_MARGIN_PX = 15.0
# A detected corner further than this from the truth's projection rejects the view (pixels): a mis-ordered or
# false detection, never seen in the built-in scenarios, but a safeguard for user scenarios.
DETECTION_CHECK_PX = 2.0
# Joints must stay this far inside their limits at a station (rad), so that the resolved-rate moves between
# stations are not stopped at a limit.
JOINT_MARGIN_RAD = math.radians(5.0)
# Stations, and the straight joint-space paths to them from where the arm is when they are planned (sampled at
# SINGULARITY_SAMPLES points), keep the tool Jacobian's smallest singular value above this: 2.5 times the inner
# loop's default singular_threshold, about 10 deg of the arm6 wrist's pitch away from its singularity. Measured:
# a station at 15 deg from it (0.07) made the resolved-rate motion turn the wrist over into a joint limit.
MIN_SINGULAR_VALUE = 0.1
SINGULARITY_SAMPLES = 9
# Eye-in-hand touched points: the four outermost inner corners of the board (indices into board_corners()).
TOUCHED_CORNERS = (0, 8, 45, 53)
# Eye-in-hand touches: the tool comes down on a corner from this height above it (m), and settles within
# these (m, deg); nothing loads the tool there, so it converges on the command.
TOUCH_HOVER_M = 0.015
TOUCH_TOL_M = 2e-5
TOUCH_TOL_DEG = 0.01
# The calibration files written to ``out``, by estimate.
FILES = {"left": "left.yaml", "right": "right.yaml", "stereo": "stereo.yaml", "hand_eye_tsai": "hand_eye.yaml",
         "hand_eye_touched_points": "hand_eye_touched_points.yaml"}
# Planning rounds: the first plan, then replacements for stations rejected after their capture.
REPLANS = 3
# Candidate stations drawn per wanted view before giving up (most candidates fail the checks on purpose: the
# distributions below are wide and the checks keep what fits).
MAX_DRAWS_PER_VIEW = 60


@dc.dataclass(frozen=True)
class StationSampling:
    """How the pose of the board relative to the stereo rig V is drawn at each station.

    The board K faces the rig (its +z back along V's optical axis, at an in-plane angle within ``roll_deg`` of
    the one nearest the arm's start orientation), its centre at a depth in ``depth_m`` along V's optical axis,
    then tilted by an angle in ``tilt_deg`` about an axis in the image plane at a stratified azimuth. Its centre
    is pushed sideways, in a stratified direction, as far towards the image border as both images allow (at
    most ``offset`` x depth along V's x and y): corners near the border are what determine the distortion.
    (m, deg, dimensionless)
    """

    depth_m: tuple[float, float]
    tilt_deg: tuple[float, float]
    roll_deg: float
    offset: tuple[float, float]


# Per mounting. Eye-in-hand (fx 600): the board's pattern fills about half the image width at 0.30-0.40 m.
# Eye-to-hand (fx 800, the rig looking at the arm from the front of the cell): 0.42-0.60 m.
SAMPLING = {
    "eye_in_hand": StationSampling(depth_m=(0.28, 0.40), tilt_deg=(15.0, 40.0), roll_deg=25.0, offset=(0.5, 0.4)),
    "eye_to_hand": StationSampling(depth_m=(0.42, 0.60), tilt_deg=(15.0, 40.0), roll_deg=25.0, offset=(0.4, 0.3)),
}
# The offset is tried at these fractions of its largest value, in turn, until the board fits.
OFFSET_STEPS = (1.0, 0.85, 0.7, 0.55, 0.4, 0.25, 0.1, 0.0)
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0

# What must be seen of the board: its 10 x 7 squares (200 x 140 mm) and a quiet zone of 8 mm of the white plate
# around them (the plate's margin is 20 mm), where the detector looks for the outer squares' edges (m).
_PATTERN_HALF = (0.5 * (parts.BOARD_INNER_CORNERS[0] + 1) * parts.BOARD_SQUARE + 0.008,
                 0.5 * (parts.BOARD_INNER_CORNERS[1] + 1) * parts.BOARD_SQUARE + 0.008)


def _pattern_outline() -> np.ndarray:
    """The outline that must be inside both images, in K (with points along the sides: distortion bends them)."""
    hx, hy = _PATTERN_HALF
    t = np.linspace(-1.0, 1.0, 5)
    sides = [np.column_stack((hx * t, np.full(5, s * hy))) for s in (-1, 1)]
    sides += [np.column_stack((np.full(5, s * hx), hy * t)) for s in (-1, 1)]
    xy = np.vstack(sides)
    return np.column_stack((xy, np.zeros(len(xy))))


def _rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(rotation_angle_deg(R_a.T @ R_b))


# --------------------------------------------------------------------------
# The simulated cell
# --------------------------------------------------------------------------


@dc.dataclass
class _Station:
    """One accepted view: detected corners, robot poses (4x4, from kinematics) and the truth at capture."""

    uv_left: np.ndarray
    uv_right: np.ndarray
    X_AE: np.ndarray
    X_AG: np.ndarray
    X_WL: np.ndarray
    X_WR: np.ndarray
    X_WK: np.ndarray
    time_s: float


class _Cell:
    """The calibration task's Diagram (the station, its pose command exported) with its simulator, and the moves,
    captures and kinematics of the procedure."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.diagram = make_calibrate_diagram(scenario)
        self.simulator = make_simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        d = station_of(self.diagram)
        self.plant = d.GetSubsystemByName("plant")
        self.plant_context = self.plant.GetMyContextFromRoot(self.context)
        models = cell_models(d)
        if models.board is None:
            raise ValueError("X_WK: a calibration scenario needs the chessboard (X_WK on the table, X_GK on the tool)")
        self.A = self.plant.GetFrameByName("base", models.arm)
        self.E = self.plant.GetFrameByName("flange", models.arm)
        self.G = self.plant.GetFrameByName("G", models.cup)
        self.K = self.plant.GetFrameByName("chessboard", models.board)
        self.arm = models.arm
        self.camera = d.GetSubsystemByName("stereo_camera")
        self.camera_context = self.camera.GetMyContextFromRoot(self.context)
        self.command = self.diagram.GetInputPort("arm.X_WG_command")
        self.period_s = 1.0 / scenario.cameras.fps
        self.time_step = self.plant.time_step()
        self.command.FixValue(self.context, self.X_W("G"))  # hold where the arm starts

    # Kinematics of the measured joint angles (the plant's state).
    def X_W(self, frame: str) -> RigidTransform:
        return getattr(self, frame).CalcPoseInWorld(self.plant_context)

    def X_A(self, frame: str) -> np.ndarray:
        return getattr(self, frame).CalcPose(self.plant_context, self.A).GetAsMatrix4()

    def W_in_A(self) -> np.ndarray:
        """X_AW (4x4): the world in the arm base frame."""
        return invert_pose(self.A.CalcPoseInWorld(self.plant_context).GetAsMatrix4())

    def q(self) -> np.ndarray:
        return self.plant.GetPositions(self.plant_context, self.arm)

    def time(self) -> float:
        return self.context.get_time()

    def camera_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """X_WL, X_WR (4x4) of the images shown."""
        c = self.camera
        return (c.X_WL_output_port().Eval(self.camera_context).GetAsMatrix4(),
                c.X_WR_output_port().Eval(self.camera_context).GetAsMatrix4())

    def move(self, X_WGd: RigidTransform, *, reach_m: float = SETTLE_TOL_M, reach_deg: float = SETTLE_TOL_DEG,
             allow_still: bool = True, timeout_s: float = MOVE_TIMEOUT_S) -> bool:
        """Commands the tool pose X_WGd and simulates until the measured tool pose is within ``reach_m`` /
        ``reach_deg`` of it or, with ``allow_still``, still within SETTLE_NEAR_M / SETTLE_NEAR_DEG of it.

        Returns:
            False when neither happened within ``timeout_s`` of simulated time.
        """
        self.command.FixValue(self.context, X_WGd)
        T_d = X_WGd.GetAsMatrix4()
        t_end = self.time() + timeout_s
        X_prev = self.X_W("G").GetAsMatrix4()
        while self.time() < t_end:
            self.simulator.AdvanceTo(self.time() + CHECK_PERIOD_S)
            X = self.X_W("G").GetAsMatrix4()
            err_m = float(np.linalg.norm(X[:3, 3] - T_d[:3, 3]))
            err_deg = _rotation_error_deg(X[:3, :3], T_d[:3, :3])
            if err_m < reach_m and err_deg < reach_deg:
                return True
            speed = float(np.linalg.norm(X[:3, 3] - X_prev[:3, 3])) / CHECK_PERIOD_S
            spin = _rotation_error_deg(X[:3, :3], X_prev[:3, :3]) / CHECK_PERIOD_S
            if (allow_still and err_m < SETTLE_NEAR_M and err_deg < SETTLE_NEAR_DEG and speed < STILL_SPEED_M_S
                    and spin < STILL_SPEED_DEG_S):
                return True
            X_prev = X
        return False

    def capture(self):
        """Advances to the next capture instant; returns (left RGBA, right RGBA, X_AE, X_AG, X_WK, t).

        The robot poses are those of the plant's state at the capture instant, which is what is rendered.
        """
        k = math.floor(self.time() / self.period_s + 1e-9) + 1
        t_k = k * self.period_s
        self.simulator.AdvanceTo(t_k)
        X_AE, X_AG = self.X_A("E"), self.X_A("G")
        X_WK = self.X_W("K").GetAsMatrix4()
        self.simulator.AdvanceTo(t_k + 0.5 * self.time_step)
        stamp = self.diagram.GetOutputPort("camera.frame_stamp").Eval(self.context)
        if abs(stamp[0] - t_k) > 1e-6:
            raise RuntimeError(f"camera: expected a capture at {t_k:.6f} s, the images shown are from {stamp[0]:.6f} s"
                               " (cameras.delay_frames must be 0 for calibration)")
        left = np.array(self.diagram.GetOutputPort("camera.left_image").Eval(self.context).data, copy=True)
        right = np.array(self.diagram.GetOutputPort("camera.right_image").Eval(self.context).data, copy=True)
        return left, right, X_AE, X_AG, X_WK, t_k


# --------------------------------------------------------------------------
# Stations
# --------------------------------------------------------------------------


class _Planner:
    """Draws stations (tool poses) and checks them with the cell's truth before the arm goes there."""

    def __init__(self, cell: _Cell, scenario: Scenario, rng: np.random.Generator):
        self.cell, self.rng = cell, rng
        self.eye_in_hand = scenario.cameras.mounting == "eye_in_hand"
        self.sampling = SAMPLING[scenario.cameras.mounting]
        i = cell.camera.intrinsics
        self.K, self.dist, self.size = i.K, i.dist, (i.width, i.height)
        X_WL, X_WR = cell.camera_poses()
        X_WG = cell.X_W("G").GetAsMatrix4()
        X_WV = _rig_pose(X_WL, X_WR)
        if self.eye_in_hand:
            self.X_GL, self.X_GR = invert_pose(X_WG) @ X_WL, invert_pose(X_WG) @ X_WR
            self.X_GV = invert_pose(X_WG) @ X_WV
            self.X_WK = cell.X_W("K").GetAsMatrix4()
            R_VK_nominal = (X_WV[:3, :3]).T @ self.X_WK[:3, :3]
        else:
            self.X_WL, self.X_WR, self.X_WV = X_WL, X_WR, X_WV
            self.X_GK = pose(scenario.X_GK).GetAsMatrix4()
            R_VK_nominal = X_WV[:3, :3].T @ X_WG[:3, :3] @ self.X_GK[:3, :3]
        # The board's in-plane angle when it faces the rig squarely, nearest its orientation at the start (the
        # arm's wrist then turns least between stations).
        kx = R_VK_nominal[:, 0]
        self.roll0 = math.atan2(-kx[1], kx[0])
        self.control_plant = make_arm_control_plant(scenario)
        self.control_context = self.control_plant.CreateDefaultContext()
        self.G_control = self.control_plant.GetFrameByName("G")
        self.q_lower = self.control_plant.GetPositionLowerLimits() + JOINT_MARGIN_RAD
        self.q_upper = self.control_plant.GetPositionUpperLimits() - JOINT_MARGIN_RAD

    def draw(self, index: int, n: int):
        """A drawn station: (depth, tilt, tilt azimuth, roll, offset direction), the angles in rad.

        The tilt azimuth is stratified over the n stations; the offset direction follows the golden-ratio
        sequence, so that the board visits every side and corner of the images.
        """
        s, rng = self.sampling, self.rng
        depth = rng.uniform(*s.depth_m)
        tilt = math.radians(rng.uniform(*s.tilt_deg))
        azimuth = 2 * math.pi * (index + rng.uniform()) / n
        roll = self.roll0 + math.radians(rng.uniform(-s.roll_deg, s.roll_deg))
        direction = 2 * math.pi * ((index * _GOLDEN + rng.uniform(-0.05, 0.05)) % 1.0)
        return depth, tilt, azimuth, roll, direction

    def X_VK(self, depth, tilt, azimuth, roll, direction, fraction: float) -> np.ndarray:
        """The board pose in the rig frame for a draw, its centre offset by ``fraction`` of the largest offset."""
        s = self.sampling
        p = np.array([fraction * s.offset[0] * math.cos(direction) * depth,
                      fraction * s.offset[1] * math.sin(direction) * depth, depth])
        # Facing V: K z = -V z; then the in-plane roll about K z, then the tilt about an axis of V's image plane.
        R_facing = np.diag([1.0, -1.0, -1.0]) @ exp_so3(np.array([0.0, 0.0, roll]))
        R_tilt = exp_so3(tilt * np.array([math.cos(azimuth), math.sin(azimuth), 0.0]))
        return pose_matrix(R_tilt @ R_facing, p)

    def tool_pose(self, X_VK: np.ndarray) -> np.ndarray:
        """X_WG that realises X_VK."""
        if self.eye_in_hand:
            X_WV = self.X_WK @ invert_pose(X_VK)
            return X_WV @ invert_pose(self.X_GV)
        return self.X_WV @ X_VK @ invert_pose(self.X_GK)

    def camera_and_board_poses(self, X_WG: np.ndarray):
        """(X_WL, X_WR, X_WK) for the tool at X_WG."""
        if self.eye_in_hand:
            return X_WG @ self.X_GL, X_WG @ self.X_GR, self.X_WK
        return self.X_WL, self.X_WR, X_WG @ self.X_GK

    def board_inside(self, X_WL, X_WR, X_WK, margin_px: float = IMAGE_MARGIN_PX) -> bool:
        """Whether the board's pattern (with its quiet zone) projects inside both images, IMAGE_MARGIN_PX from
        the border, seen from its front."""
        w, h = self.size
        for X_WC in (X_WL, X_WR):
            X_CK = invert_pose(X_WC) @ X_WK
            if X_CK[:3, 2] @ X_CK[:3, 3] >= 0:  # the camera is behind the board's face
                return False
            p_CQ = transform_points(X_CK, _pattern_outline())
            if (p_CQ[:, 2] <= 0.05).any():
                return False
            try:
                uv = project_points(p_CQ, self.K, self.dist)
            except ValueError:  # beyond the distortion model's monotonic range: far outside the image
                return False
            m = margin_px
            if (uv < m).any() or (uv[:, 0] > w - 1 - m).any() or (uv[:, 1] > h - 1 - m).any():
                return False
        return True

    def reachable(self, X_WG: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        """Joint angles that put G at X_WG within the joint limits (less the margin), or None."""
        plant = self.control_plant
        ik = InverseKinematics(plant)
        G = self.G_control
        X = RigidTransform(X_WG)
        p = X.translation()
        ik.AddPositionConstraint(G, np.zeros(3), plant.world_frame(), p - 1e-6, p + 1e-6)
        ik.AddOrientationConstraint(plant.world_frame(), X.rotation(), G, RotationMatrix(), 1e-5)
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(self.q_lower, self.q_upper, ik.q())
        prog.AddQuadraticErrorCost(np.eye(len(q_seed)), q_seed, ik.q())
        prog.SetInitialGuess(ik.q(), q_seed)
        result = Solve(prog)
        if not result.is_success():
            return None
        q = result.GetSolution(ik.q())
        # The resolved-rate moves follow the configuration continuously: a station whose IK solution is on
        # another branch (a flipped wrist or elbow), or that only a path near a singularity leads to, would not be
        # reached from here (the arm would turn its wrist over and run into a joint limit).
        if np.abs(q - q_seed).max() > math.radians(90.0):
            return None
        for f in np.linspace(0.0, 1.0, SINGULARITY_SAMPLES):
            if self.sigma_min(q_seed + f * (q - q_seed)) < MIN_SINGULAR_VALUE:
                return None
        return q

    def sigma_min(self, q: np.ndarray) -> float:
        """Smallest singular value of the tool Jacobian J_G (m/s and rad/s per rad/s) at q."""
        plant = self.control_plant
        plant.SetPositions(self.control_context, q)
        J = plant.CalcJacobianSpatialVelocity(self.control_context, JacobianWrtVariable.kV, self.G_control,
                                              np.zeros(3), plant.world_frame(), plant.world_frame())
        return float(np.linalg.svd(J, compute_uv=False)[-1])

    def plan(self, n: int, q_start: np.ndarray) -> list[np.ndarray]:
        """n tool poses that pass the checks, in a short visiting order (nearest neighbour from the start)."""
        found, draws = [], 0
        while len(found) < n:
            draws += 1
            if draws > MAX_DRAWS_PER_VIEW * n:
                raise RuntimeError(f"stations: only {len(found)} of {n} drawn stations see the board inside both "
                                   "images within the arm's reach; check the scenario's cameras and board pose")
            draw = self.draw(len(found), n)
            X_WG = next((X for X in (self.tool_pose(self.X_VK(*draw, f)) for f in OFFSET_STEPS)
                         if self.board_inside(*self.camera_and_board_poses(X), PLAN_MARGIN_PX)), None)
            if X_WG is None:
                continue
            q = self.reachable(X_WG, q_start)
            if q is None:
                continue
            found.append((X_WG, q))
        order, left = [], list(range(len(found)))
        q_now = q_start
        while left:
            j = min(left, key=lambda k: float(np.abs(found[k][1] - q_now).max()))
            left.remove(j)
            order.append(found[j][0])
            q_now = found[j][1]
        return order


def _rig_pose(X_WL: np.ndarray, X_WR: np.ndarray) -> np.ndarray:
    """The rig frame V: midway between the optical centres, rotation midway between the two cameras'."""
    R = X_WL[:3, :3] @ exp_so3(rotation_log(X_WL[:3, :3].T @ X_WR[:3, :3]) / 2)
    return pose_matrix(R, (X_WL[:3, 3] + X_WR[:3, 3]) / 2)


# --------------------------------------------------------------------------
# Corners
# --------------------------------------------------------------------------


def _board_order(uv: np.ndarray, grey: np.ndarray) -> np.ndarray | None:
    """The detected corners re-ordered as board_corners() lists them, from the image alone.

    OpenCV's detector orders a 9 x 6 grid row by row but may start at any of its four corners. The board's
    colouring is not symmetric (the square beyond inner corner 0, at the (-x, -y) corner, is black; the one
    beyond corner 53, at (+x, +y), is white), and seen from its front the grid's x and y run with a fixed
    handedness in the image; together they fix the order.
    """
    nx, ny = parts.BOARD_INNER_CORNERS
    grid = uv.reshape(ny, nx, 2)
    h, w = grey.shape
    for cand in (grid, grid[::-1, ::-1], grid[:, ::-1], grid[::-1, :]):
        ex, ey = cand[0, 1] - cand[0, 0], cand[1, 0] - cand[0, 0]
        # Board x then y, seen from the front (camera +y down): clockwise on the screen, negative cross product.
        if ex[0] * ey[1] - ex[1] * ey[0] >= 0:
            continue
        first = cand[0, 0] - 0.5 * (cand[1, 1] - cand[0, 0])  # centre of the corner square beyond corner 0
        last = cand[-1, -1] + 0.5 * (cand[-1, -1] - cand[-2, -2])
        if not all(0 <= p[0] < w - 1 and 0 <= p[1] < h - 1 for p in (first, last)):
            return None
        if _grey_at(grey, first) < _grey_at(grey, last):
            return cand.reshape(-1, 2)
    return None


def _grey_at(grey: np.ndarray, p) -> float:
    x, y = int(round(p[0])), int(round(p[1]))
    return float(grey[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].mean())


def _detect(rgba: np.ndarray) -> np.ndarray | None:
    grey = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
    uv = find_chessboard_corners(grey, parts.BOARD_INNER_CORNERS)
    return None if uv is None else _board_order(uv, grey)


# --------------------------------------------------------------------------
# The procedure
# --------------------------------------------------------------------------


def run_calibration(scenario: Scenario, *, name: str = "", out: Path | None = None,
                    views: int | None = None) -> dict:
    """Runs the calibration procedure of a ``task: calibrate`` scenario; returns the report.

    Args:
        scenario: a validated Scenario with task "calibrate", cameras enabled and a chessboard (``X_WK``
            eye-in-hand; ``X_GK`` eye-to-hand, with an inner corner on the cup axis).
        name: the scenario's name, copied into the report.
        out: when given, the folder for the calibration files (OpenCV FileStorage YAML: left.yaml, right.yaml,
            stereo.yaml, hand_eye.yaml by AX = XB, hand_eye_touched_points.yaml) and report.json.
        views: number of stations (views) to use; DEFAULT_VIEWS when None. At least 4; the issue asks for 12
            or more, and the success criteria are set for DEFAULT_VIEWS (fewer views give larger errors).

    Returns:
        The report: scenario, seed, setup, sim_time_s, wall_time_s, real_time_factor, plant_time_step_s,
        renderer, success (every error within ``success_criteria``), success_criteria, views_used,
        views_rejected, touched_points, errors (per camera, stereo, hand-eye by each method; see
        :func:`calibration_errors`), truth, files.

    Raises:
        ValueError: the scenario is not a calibration scenario.
        RuntimeError: too few stations could be planned or seen.
    """
    views = DEFAULT_VIEWS if views is None else int(views)
    _check_scenario(scenario, views)
    wall_start = time.perf_counter()
    data = collect_calibration_data(scenario, views)
    results = estimate_calibration(data)
    wall = time.perf_counter() - wall_start
    errors = calibration_errors(data, results)
    criteria = dict(SUCCESS_CRITERIA)
    report = {
        "scenario": name,
        "seed": scenario.random_seed,
        "setup": data.setup,
        "sim_time_s": data.sim_time_s,
        "wall_time_s": wall,
        "real_time_factor": data.sim_time_s / wall if wall > 0 else None,
        "plant_time_step_s": scenario.plant_time_step,
        "renderer": choose_renderer(scenario.cameras.renderer),
        "success": not (failures := _failures(errors, criteria)),
        "failure": "; ".join(failures),
        "success_criteria": criteria,
        "views_used": len(data.stations),
        "views_rejected": data.rejected,
        "touched_points": int(results["hand_eye_touched_points"].n),
        "errors": errors,
        "truth": data.truth_report(),
        "files": {},
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        for key, file in FILES.items():
            save_calibration(out / file, results[key])
            report["files"][key] = file
        report["files"]["report"] = "report.json"
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


@dc.dataclass
class CalibrationData:
    """What a simulated calibration run measured, and the truth it is scored against.

    Attributes:
        setup: "eye-in-hand" or "eye-to-hand".
        stations: the accepted views (corners in both images, robot poses from kinematics).
        rejected: stations skipped, with the simulated time and the reason.
        image_size: (width, height) (pixels).
        p_AQ_touched: eye-in-hand, (4, 3) kinematic positions of TOUCHED_CORNERS touched by the tool tip (m);
            p_AQ_true their true positions.
        tip_corner: eye-to-hand, index of the board corner at the tool tip, and p_GQ_tip its position in G (m).
        intrinsics: the cameras' true CameraIntrinsics (both cameras are identical).
        X_hand_eye: the true hand-eye pose (4x4), named by hand_eye_name: X_EL eye-in-hand, X_AL eye-to-hand.
        X_LR: the true pose of R in L (4x4, m).
        sim_time_s: simulated time at the end of the run (s).
    """

    setup: str
    stations: list
    rejected: list
    image_size: tuple[int, int]
    p_AQ_touched: np.ndarray | None
    p_AQ_true: np.ndarray | None
    tip_corner: int | None
    p_GQ_tip: np.ndarray | None
    intrinsics: object
    X_hand_eye: np.ndarray
    hand_eye_name: str
    X_LR: np.ndarray
    sim_time_s: float

    def truth_report(self) -> dict:
        """The truth as the report gives it (pixels, mm for the baseline, 4x4 poses in m)."""
        i = self.intrinsics
        return {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy, "q1": i.q1, "q2": i.q2,
                "baseline_mm": 1e3 * float(np.linalg.norm(self.X_LR[:3, 3])), "X_LR": self.X_LR.tolist(),
                self.hand_eye_name: self.X_hand_eye.tolist()}


def collect_calibration_data(scenario: Scenario, views: int) -> CalibrationData:
    """Simulates the procedure: plans and visits the stations (and, eye-in-hand, touches the board)."""
    eye_in_hand = scenario.cameras.mounting == "eye_in_hand"
    cell = _Cell(scenario)
    planner = _Planner(cell, scenario, np.random.default_rng(scenario.random_seed))
    truth = _truth(cell, eye_in_hand)
    tip_corner, p_GQ = (None, None) if eye_in_hand else _tip_corner(planner.X_GK)
    stations, rejected = [], []
    for _ in range(REPLANS):  # the first plan, then replacements for stations rejected after the capture
        for X_WG in planner.plan(views - len(stations), cell.q()):
            station, reason = _visit(cell, planner, RigidTransform(X_WG))
            if station is None:
                rejected.append({"time_s": cell.time(), "reason": reason})
            else:
                stations.append(station)
        if len(stations) >= views:
            break
    if len(stations) < 4:
        raise RuntimeError(f"stations: only {len(stations)} views seen; rejected: {rejected}")
    p_AQ, p_AQ_true = _touch(cell, planner) if eye_in_hand else (None, None)
    i = cell.camera.intrinsics
    return CalibrationData(
        setup="eye-in-hand" if eye_in_hand else "eye-to-hand", stations=stations, rejected=rejected,
        image_size=(i.width, i.height), p_AQ_touched=p_AQ, p_AQ_true=p_AQ_true, tip_corner=tip_corner,
        p_GQ_tip=p_GQ, intrinsics=i,
        X_hand_eye=truth["X_hand_eye"], hand_eye_name=truth["hand_eye_name"], X_LR=truth["X_LR"],
        sim_time_s=cell.time())


def estimate_calibration(data: CalibrationData) -> dict:
    """Every estimate from the measured data: {"left", "right": CameraCalibration, "stereo": StereoCalibration,
    "hand_eye_tsai", "hand_eye_touched_points": HandEyeCalibration}."""
    st = data.stations
    obj = [parts.board_corners()] * len(st)
    uv_l = [s.uv_left for s in st]
    uv_r = [s.uv_right for s in st]
    left = calibrate_camera(obj, uv_l, data.image_size)
    right = calibrate_camera(obj, uv_r, data.image_size)
    stereo = stereo_calibrate(obj, uv_l, uv_r, data.image_size, left=left, right=right)
    X_AE = np.array([s.X_AE for s in st])
    tsai = calibrate_hand_eye_tsai(X_AE, left.X_CK, setup=data.setup)
    if data.setup == "eye-in-hand":
        touched = _touched_points_eye_in_hand(st, stereo, data.p_AQ_touched)
    else:
        c = [data.tip_corner]
        p_LQ = np.vstack([_reconstruct(s, stereo, c) for s in st])
        p_AQ = np.array([s.X_AG[:3, :3] @ data.p_GQ_tip + s.X_AG[:3, 3] for s in st])
        touched = calibrate_hand_eye_touched_points(p_LQ, p_AQ, setup=data.setup)
    return {"left": left, "right": right, "stereo": stereo, "hand_eye_tsai": tsai,
            "hand_eye_touched_points": touched}


def _check_scenario(scenario: Scenario, views: int) -> None:
    if scenario.task != "calibrate":
        raise ValueError(f"task: run_calibration needs task 'calibrate' (got {scenario.task!r})")
    if not scenario.cameras.enabled:
        raise ValueError("cameras.enabled: the calibration needs the cameras")
    if scenario.cameras.delay_frames != 0:
        raise ValueError("cameras.delay_frames: must be 0 for calibration (images are paired with robot poses)")
    if scenario.cameras.mounting == "eye_in_hand" and scenario.X_WK is None:
        raise ValueError("X_WK: eye-in-hand calibration needs the chessboard on the table (X_WK)")
    if scenario.cameras.mounting == "eye_to_hand" and scenario.X_GK is None:
        raise ValueError("X_GK: eye-to-hand calibration needs the chessboard on the tool (X_GK)")
    if views < 4:
        raise ValueError(f"views: need at least 4 (got {views})")


def _tip_corner(X_GK: np.ndarray) -> tuple[int, np.ndarray]:
    """The board corner on the tool axis (eye-to-hand touched points): its index and its position p_GQ (m).

    The point is the tool's tip: the board's thickness (the mounting's design) puts it p_GQ beyond the cup face.
    """
    p_GQ = transform_points(X_GK, parts.board_corners())
    d = np.linalg.norm(p_GQ[:, :2], axis=1)
    k = int(np.argmin(d))
    if d[k] > 1e-6 or abs(p_GQ[k, 2]) > 0.02:
        raise ValueError("X_GK: eye-to-hand touched points need an inner corner of the board on the cup axis, at "
                         f"most 20 mm from the cup face (the nearest is {1e3 * d[k]:.1f} mm off the axis)")
    return k, p_GQ[k]


def _visit(cell: _Cell, planner: _Planner, X_WG: RigidTransform):
    """Moves to a station and captures; returns (station, "") or (None, reason)."""
    if not cell.move(X_WG):
        return None, "the arm did not settle"
    left, right, X_AE, X_AG, X_WK, t = cell.capture()
    X_WL, X_WR = cell.camera_poses()
    if not planner.board_inside(X_WL, X_WR, X_WK):
        return None, "the board is not inside both images"
    uv = []
    for image, X_WC in ((left, X_WL), (right, X_WR)):
        found = _detect(image)
        if found is None:
            return None, "no chessboard detected"
        expected = project_points(transform_points(invert_pose(X_WC) @ X_WK, parts.board_corners()), planner.K,
                                  planner.dist)
        if np.abs(found - expected).max() > DETECTION_CHECK_PX:
            return None, "detected corners disagree with the truth"
        uv.append(found)
    return _Station(uv[0], uv[1], X_AE, X_AG, X_WL, X_WR, X_WK, t), ""


def _touch(cell: _Cell, planner: _Planner) -> tuple[np.ndarray, np.ndarray]:
    """Eye-in-hand: touches TOUCHED_CORNERS with the tool tip, cup axis down.

    The tool is commanded onto each corner's true position (the operator guiding the tip onto the mark); where
    the tip then is, by the forward kinematics of the measured joint angles, is the touched position.

    Returns:
        (p_AQ touched, p_AQ true), each (4, 3) (m).
    """
    R_WG = RotationMatrix(pose(cell.scenario.X_WG_start).rotation())
    if R_WG.matrix()[2, 2] > -0.99:
        R_WG = RotationMatrix.MakeXRotation(math.pi)
    p_WQ = transform_points(planner.X_WK, parts.board_corners()[list(TOUCHED_CORNERS)])
    up = np.array([0.0, 0.0, TOUCH_HOVER_M])
    touched = []
    for p in p_WQ:
        cell.move(RigidTransform(R_WG, p + up), reach_m=1e-3, reach_deg=0.5, allow_still=False)
        if not cell.move(RigidTransform(R_WG, p), reach_m=TOUCH_TOL_M, reach_deg=TOUCH_TOL_DEG, allow_still=False):
            raise RuntimeError(f"touch: the tool tip did not settle on the board corner at {p.round(4).tolist()} m")
        touched.append(cell.X_A("G")[:3, 3])
        cell.move(RigidTransform(R_WG, p + up), reach_m=1e-3, reach_deg=0.5, allow_still=False)
    X_AW = cell.W_in_A()
    return np.array(touched), transform_points(X_AW, p_WQ)


def _triangulate(uv_l, uv_r, stereo) -> np.ndarray:
    try:
        return triangulate(uv_l, uv_r, stereo)
    except StereoError as exc:
        raise RuntimeError(f"touched points: {exc}") from None


def _reconstruct(station: _Station, stereo, corners) -> np.ndarray:
    """Stereo reconstruction p_LQ (m) of some of the board's corners at a station.

    Every corner is triangulated, the board's geometry is fitted to them (least-squares rigid fit), and the
    asked corners are read off the fitted board: a corner's own triangulation errs by about 0.5 mm in depth at
    0.5 m (0.2 px of corner error, 0.15 m baseline), the fit of 54 averages that down.
    """
    p_LQ = _triangulate(station.uv_left, station.uv_right, stereo)
    X_LK = fit_rigid_kabsch(parts.board_corners(), p_LQ, names=("p_KQ", "p_LQ")).X_AB
    return transform_points(X_LK, parts.board_corners()[list(corners)])


def _touched_points_eye_in_hand(stations, stereo, p_AQ: np.ndarray) -> HandEyeCalibration:
    """X_EL from the touched corners (p_AQ) and their stereo reconstructions at every station (eq 18-21 in E)."""
    idx = list(TOUCHED_CORNERS)
    p_LQ = np.vstack([_reconstruct(s, stereo, idx) for s in stations])
    p_EQ = np.vstack([transform_points(invert_pose(s.X_AE), p_AQ) for s in stations])
    fit = fit_rigid_linear(p_LQ, p_EQ, names=("p_LQ", "p_EQ"))
    return HandEyeCalibration(X=fit.X_AB, name="X_EL", setup="eye-in-hand", method="touched-points-linear",
                              spread_translation=fit.rms, n=len(idx))


# --------------------------------------------------------------------------
# Truth and scores
# --------------------------------------------------------------------------


def _truth(cell: _Cell, eye_in_hand: bool) -> dict:
    """The true hand-eye pose (X_EL or X_AL) and X_LR, from the capture at initialisation."""
    X_WL, X_WR = cell.camera_poses()
    X_WA = cell.A.CalcPoseInWorld(cell.plant_context).GetAsMatrix4()
    if eye_in_hand:
        X_WE = cell.X_W("E").GetAsMatrix4()
        X_hand_eye, hand_eye_name = invert_pose(X_WE) @ X_WL, "X_EL"
    else:
        X_hand_eye, hand_eye_name = invert_pose(X_WA) @ X_WL, "X_AL"
    return {"hand_eye_name": hand_eye_name, "X_hand_eye": X_hand_eye, "X_LR": invert_pose(X_WL) @ X_WR}


# Bounds of a successful run (the report's success_criteria), for DEFAULT_VIEWS views. Measured over seeds 0-3
# of both built-in scenarios (20 views): focal length within 0.22 %, principal point within 1.3 px, q1 within
# 0.023, q2 within 0.18 (q2 weighs r^4 and the board's corners reach r = 0.35-0.45 only: see calibration_errors),
# model_px within 1.7 px, RMS 0.14-0.21 px (the rendered corners' own error: the renderer does not anti-alias),
# baseline within 0.15 mm, X_LR's rotation within 0.11 deg, hand-eye within 0.8 mm and 0.09 deg by either method.
# The bounds leave 1.4-3 times that. (With 15 views the principal point erred by up to 2.9 px eye-to-hand.)
SUCCESS_CRITERIA = {
    "focal_pct": 0.5,
    "principal_point_px": 2.0,
    "q1": 0.04,
    "q2": 0.3,
    "model_px": 3.0,
    "rms_px": 0.3,
    "baseline_mm": 0.5,
    "stereo_rotation_deg": 0.25,
    "hand_eye_mm": 2.0,
    "hand_eye_deg": 0.2,
}


def calibration_errors(data: CalibrationData, results: dict) -> dict:
    """Each estimate's error against the truth (estimate minus truth where signed).

    Per camera: fx, fy, cx, cy in px and % of the true value, q1, q2, the RMS reprojection error (px), and
    ``model_px``, the largest distance between where the estimated and the true camera models put the same ray,
    over the part of the image the board's corners covered (px), ``model_image_px`` the same over the whole
    image, corners included (an extrapolation there). They combine the intrinsics' errors as they matter for
    measuring: q1, q2 and the focal length are strongly correlated when the corners stay away from the image's
    corners (q2 weighs r^4), so that their separate errors overstate the error of the model.
    Stereo: baseline (mm, %), X_LR's translation (mm) and rotation (deg) errors, RMS (px).
    Hand-eye, for each method: translation (mm) and rotation (deg) errors and the method's own residual (mm);
    for the touched points also ``touch_mm``, how far from the true corners the tool tip stopped (eye-in-hand;
    None eye-to-hand, where the touched point is the tip itself).
    """
    i = data.intrinsics
    errors = {}
    for side in ("left", "right"):
        cal = results[side]
        e = {"rms_px": cal.rms_px}
        for key, est, true in (("fx", cal.fx, i.fx), ("fy", cal.fy, i.fy), ("cx", cal.cx, i.cx), ("cy", cal.cy, i.cy)):
            e[f"{key}_px"] = est - true
            e[f"{key}_pct"] = 100.0 * (est - true) / true
        e["q1"] = float(cal.dist[0] - i.q1)
        e["q2"] = float(cal.dist[1] - i.q2)
        seen = np.vstack([getattr(st, f"uv_{side}") for st in data.stations]).astype(np.float32)
        e["model_px"] = _model_error_px(cal.K, cal.dist, i.K, i.dist, data.image_size, cv2.convexHull(seen))
        e["model_image_px"] = _model_error_px(cal.K, cal.dist, i.K, i.dist, data.image_size)
        errors[side] = e
    stereo = results["stereo"]
    X_LR = data.X_LR
    baseline = float(np.linalg.norm(X_LR[:3, 3]))
    errors["stereo"] = {
        "baseline_mm": 1e3 * (stereo.baseline - baseline),
        "baseline_pct": 100.0 * (stereo.baseline - baseline) / baseline,
        "translation_mm": 1e3 * float(np.linalg.norm(stereo.X_LR[:3, 3] - X_LR[:3, 3])),
        "rotation_deg": _rotation_error_deg(stereo.X_LR[:3, :3], X_LR[:3, :3]),
        "rms_px": stereo.rms_px,
    }
    X_true = data.X_hand_eye
    for key in ("hand_eye_tsai", "hand_eye_touched_points"):
        result = results[key]
        errors[key] = {
            "estimate": data.hand_eye_name,
            "method": result.method,
            "translation_mm": 1e3 * float(np.linalg.norm(result.X[:3, 3] - X_true[:3, 3])),
            "rotation_deg": _rotation_error_deg(result.X[:3, :3], X_true[:3, :3]),
            "residual_mm": 1e3 * result.spread_translation,
        }
    # Eye-in-hand, how far from the true corners the tool tip stopped; eye-to-hand the touched point is the tip.
    errors["hand_eye_touched_points"]["touch_mm"] = (
        None if data.p_AQ_touched is None
        else 1e3 * float(np.linalg.norm(data.p_AQ_touched - data.p_AQ_true, axis=1).max()))
    return errors


def _model_error_px(K, dist, K_true, dist_true, image_size, hull=None, n: int = 33) -> float:
    """Largest pixel distance between the estimated and the true projections of the rays of an n x n grid over
    the image (including its border and corners), or over the part of it inside ``hull`` (pixels, (M, 2))."""
    w, h = image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    uv = np.column_stack((u.ravel(), v.ravel()))
    if hull is not None:
        contour = np.asarray(hull, np.float32).reshape(-1, 1, 2)
        uv = uv[[cv2.pointPolygonTest(contour, (float(x), float(y)), False) >= 0 for x, y in uv]]
    xy = pixels_to_normalized(uv, K_true, dist_true)
    try:
        uv_est = project_points(np.column_stack((xy, np.ones(len(xy)))), K, dist)
    except ValueError:  # the estimated distortion folds over inside the image
        return math.inf
    return float(np.linalg.norm(uv_est - uv, axis=1).max())


def _failures(errors: dict, c: dict) -> list[str]:
    """Each error beyond its bound in ``c`` (SUCCESS_CRITERIA), as "what: value > bound"; none on success."""
    checks = []
    for side in ("left", "right"):
        e = errors[side]
        checks += [(f"{side} focal error (%)", max(abs(e["fx_pct"]), abs(e["fy_pct"])), c["focal_pct"]),
                   (f"{side} principal point error (px)", max(abs(e["cx_px"]), abs(e["cy_px"])),
                    c["principal_point_px"]),
                   (f"{side} q1 error", abs(e["q1"]), c["q1"]), (f"{side} q2 error", abs(e["q2"]), c["q2"]),
                   (f"{side} model error (px)", e["model_px"], c["model_px"]),
                   (f"{side} RMS reprojection (px)", e["rms_px"], c["rms_px"])]
    s = errors["stereo"]
    checks += [("stereo baseline error (mm)", abs(s["baseline_mm"]), c["baseline_mm"]),
               ("stereo rotation error (deg)", s["rotation_deg"], c["stereo_rotation_deg"]),
               ("stereo RMS reprojection (px)", s["rms_px"], c["rms_px"])]
    for key in ("hand_eye_tsai", "hand_eye_touched_points"):
        checks += [(f"{key} translation error (mm)", errors[key]["translation_mm"], c["hand_eye_mm"]),
                   (f"{key} rotation error (deg)", errors[key]["rotation_deg"], c["hand_eye_deg"])]
    return [f"{what} {value:.4g} > {bound:g}" for what, value, bound in checks if not value <= bound]
