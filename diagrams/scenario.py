"""Typed scenarios: the YAML schema of a cell, loaded with Drake's ``yaml_load_typed``.

A scenario says which arm is used, where the cameras are and what they are like, where the parts lie and how
the plant is integrated. Every field carries its unit in its comment. Angles in YAML are written as
``!Rpy { deg: [roll, pitch, yaw] }`` inside a Transform.

Errors in a scenario file (an unknown key, a value of the wrong type, an impossible value) raise
:class:`ScenarioError`, whose message names the offending field by its dotted path, e.g.
``cameras.fps: must be > 0 (got -5.0)``.
"""


import dataclasses as dc
import math
import re
import typing
from pathlib import Path

import numpy as np
import yaml as pyyaml
from pydrake.common.schema import Rotation, Transform
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw

from eyehand.systems.station.inner_loop import InnerLoopGains
from eyehand.systems.station.suction_gripper import SuctionParams
from eyehand.systems.task.supervisor import SupervisorParams

SCENARIO_DIR = Path(__file__).parent / "scenarios"

ARMS = ("arm6", "pa10")
TASKS = ("hold", "pick_place_truth", "calibrate", "look_then_move", "look_and_move", "pbvs_track",
         "target_look_then_move")
SERVO_LAWS = ("ibvs", "pbvs_pi")  # the closed loop of task look_and_move eye-in-hand
TARGET_TASKS = ("pbvs_track", "target_look_then_move")  # seed 001: eye-in-hand, the dot target O
PICK_TASKS = ("pick_place_truth", "look_then_move", "look_and_move")  # the tasks that pick the shell
SUCTION_MODES = ("force", "weld")
MOUNTINGS = ("eye_to_hand", "eye_in_hand")
RENDERERS = ("auto", "vtk", "gl")


class ScenarioError(ValueError):
    """A scenario is malformed; the message starts with the dotted path of the offending field."""


@dc.dataclass
class StereoCameraConfig:
    """Two identical pinhole cameras L (left) and R (right) on one rig.

    The rig frame sits midway between the two optical centres with optical-frame axes (+z forward, +x right,
    +y down). L is at -baseline/2 and R at +baseline/2 along the rig's +x, each turned towards the other by
    ``vergence_deg`` about its own y axis. Pixel coordinates follow OpenCV: the centre of the top-left pixel
    is (0, 0).
    """

    # False leaves the cameras out of the Diagram (for controllers that do not look, and for benchmarks).
    enabled: bool = True
    # "eye_to_hand": the rig is fixed in the world W; "eye_in_hand": the rig is carried by the flange E.
    mounting: str = "eye_to_hand"
    # Pose of the rig frame in its parent (W for eye_to_hand, E for eye_in_hand) (m, rad).
    X_parent_rig: Transform = dc.field(default_factory=Transform)
    # Distance between the two optical centres (m).
    baseline: float = 0.12
    # Toe-in of each camera towards the other (deg).
    vergence_deg: float = 0.0
    # Image size (pixels).
    width: int = 640
    height: int = 480
    # Focal lengths and principal point (pixels).
    fx: float = 600.0
    fy: float = 600.0
    cx: float = 319.5
    cy: float = 239.5
    # Radial lens distortion of seed 000 eq 10-11 (same as OpenCV's k1, k2) (dimensionless).
    q1: float = 0.0
    q2: float = 0.0
    # Capture rate (Hz) and output latency (whole frames): an image captured at t_k is output at t_{k+d}.
    fps: float = 20.0
    delay_frames: int = 0
    # Standard deviation of additive Gaussian image noise (grey levels of 255).
    noise_std: float = 0.0
    # The feature extractors hold back a detection this far (pixels) from where its track predicts it, until a
    # second frame confirms it (eyehand.vision.features.gate: one noisy frame's false mark is no measurement);
    # 0 keeps every detection.
    jump_px: float = 20.0
    # Clipping range of the renderer (m).
    near: float = 0.03
    far: float = 5.0
    # "vtk" (headless EGL), "gl" (needs an X display) or "auto" (gl when a display exists, else vtk).
    renderer: str = "auto"


@dc.dataclass
class CalibrationError:
    """What the controllers believe differs from the truth by this much; the simulator keeps the truth.

    Directions (the axis of each rotation and translation, the sign of each intrinsic error) come from the
    scenario's random_seed and are recorded in the run's report.
    """

    hand_eye_mm: float = 0.0  # translation error of the believed camera pose (m x 1e-3)
    hand_eye_deg: float = 0.0  # rotation error of the believed camera pose (deg)
    intrinsics_pct: float = 0.0  # relative error of fx, fy, cx, cy (percent)
    stereo_mm: float = 0.0  # translation error of the believed X_LR (m x 1e-3)
    stereo_deg: float = 0.0  # rotation error of the believed X_LR (deg)


@dc.dataclass
class SuccessCriteria:
    """What a pick and place must reach to succeed (the run report's ``success``; ``failure`` names a miss)."""

    placement_error_mm: float = 0.5  # the shell's seat on the phone, position (mm)
    placement_error_deg: float = 0.5  # and rotation (deg)
    max_slip_mm: float = 1.0  # the shell's largest motion on the cup from the lift to the release (mm)


@dc.dataclass
class Faults:
    """Faults a real cell has, injected from the scenario (simulated time, s; a duration of 0 is no fault).
    The loops hold still while blind and resume, or fail safe with the reason in the report."""

    blackout_start_s: float = 0.0  # a camera's video goes black from here ...
    blackout_s: float = 0.0  # ... for this long
    blackout_camera: str = "both"  # "left", "right" or "both"
    frame_drop_rate: float = 0.0  # the probability that a capture is lost, each one drawn from random_seed
    noise_burst_start_s: float = 0.0  # both images get extra Gaussian noise from here ...
    noise_burst_s: float = 0.0  # ... for this long
    noise_burst_std: float = 30.0  # ... of this many grey levels (of 255)
    vacuum_drop_start_s: float = 0.0  # the vacuum pressure falls from here ...
    vacuum_drop_s: float = 0.0  # ... for this long
    vacuum_drop_fraction: float = 0.1  # ... to this share of its nominal value


@dc.dataclass
class TargetPredictor:
    """Task pbvs_track: predict the target's motion from its estimated poses and feed it forward into the PI
    law (eyehand.vision.servo.laws.PbvsPiLaw, ``predictor``).

    The defaults are the steady-state Kalman filter of a target of constant velocity driven by white
    acceleration, in Benedict and Bordner's pairing beta = alpha^2 / (2 - alpha), at the tracking index
    lambda = sigma_a T^2 / sigma_n = 2 of a hand's acceleration (sigma_a ~ 0.1 m/s^2) seen at T = 50 ms by a
    pose estimate good to sigma_n ~ 0.12 mm (seed001-moving's median), for which Kalman gives alpha = 0.86:
    the estimate is precise, so the filter trusts it and follows manoeuvres closely."""

    alpha: float = 0.8  # the share of the position and rotation residual taken at each sample (0, 1)
    beta: float = 0.5333  # the share (over the camera period) taken into the velocities (0, 2)


@dc.dataclass
class IbvsOptions:
    """Task look_and_move: seed 000's binocular look-and-move place (eyehand.systems.servo.ibvs_controller, or
    eyehand.systems.servo.ibvs_eye_in_hand_controller with the cameras on the tool; there scheme and stage_px do not
    apply: one stacked task on the sight dots)."""

    gain: float = 2.0  # k of u = -k L+ e (1/s)
    interaction: str = "desired"  # the interaction matrix at the "current", "desired" or "mean" features
    scheme: str = "staged"  # "staged" (left side with the left camera, then the right side) or "stacked"
    hover_m: float = 0.002  # the servo's goal: the shell this far above its seat (m); then straight down
    probe_m: float = 0.008  # the first servo aims this much higher, then a probe down measures the parallax (m)
    tol_px: float = 0.5  # converged once every task's RMS mark error stays below this (pixels) and the
    # correction still to make (twist / gain, a running mean) is below 0.1 mm and 0.11 deg
    stage_px: float = 1.0  # the staged scheme moves to its second stage below this left-side error (pixels)
    v_max: float = 0.05  # twist saturation, direction kept (m/s)
    w_max: float = 0.3  # (rad/s)
    pick_v_max: float = 0.05  # eye-in-hand: the closed pick's speed limit (m/s; it may start at the look)


@dc.dataclass
class TargetMotion:
    """The dot target moved as a hand would move it (seed 001 Figs 10-11; eyehand.vision.servo.target_motion).

    Each axis of the target's rest frame (its pose X_WO) follows amplitude sin(2 pi frequency t + phase),
    faded in from rest by a minimum-jerk ramp: X_WO(t) = X_WO [Rz(yaw) Ry(pitch) Rx(roll), (x, y, z)]. The
    target is then not welded to the table: it is drawn and rendered from a geometry source of its own
    (eyehand.systems.station.moving_target), held by an unseen hand (no mass, no contact).
    """

    # Amplitudes along the rest frame's x, y, z (m) and of roll, pitch, yaw about its x, y, z (deg).
    amplitude_m: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    amplitude_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Frequency (Hz, > 0) and phase (deg) of each axis, in the order x, y, z, roll, pitch, yaw.
    frequency_hz: list[float] = dc.field(default_factory=lambda: [0.25] * 6)
    phase_deg: list[float] = dc.field(default_factory=lambda: [0.0] * 6)
    # The motion fades in over this time from rest (zero velocity and acceleration at t = 0) (s).
    ramp_s: float = 1.0

    def amplitude(self) -> np.ndarray:
        """The six amplitudes in SI units (m, m, m, rad, rad, rad)."""
        return np.concatenate([self.amplitude_m, np.radians(self.amplitude_deg)])

    def phase_rad(self) -> np.ndarray:
        return np.radians(self.phase_deg)


@dc.dataclass
class Scenario:
    """One cell: arm, tool, table, phone body P, back shell S, optional dot target O and board K."""

    # One line shown by `eyehand scenarios`.
    description: str = ""
    # "arm6" (6-DOF industrial arm, seed 000) or "pa10" (7-DOF arm shaped like the PA-10, seed 001).
    arm: str = "arm6"
    # Pose of the arm base A in the world W (the table top is the plane z = 0 of W) (m, rad).
    X_WA: Transform = dc.field(default_factory=Transform)
    # Tool pose G in W at the start, reached by inverse kinematics at build time (m, rad).
    X_WG_start: Transform = dc.field(
        default_factory=lambda: Transform(translation=[0.45, 0.0, 0.35], rotation=_rpy_deg([180, 0, 180]))
    )
    cameras: StereoCameraConfig = dc.field(default_factory=StereoCameraConfig)
    # Pose of the back shell S (top-face centre) in W at the start (m, rad).
    X_WS: Transform = dc.field(
        default_factory=lambda: Transform(translation=[0.45, 0.06, 0.003])
    )
    # Pose of the phone body P (top-face centre) in W at the start (m, rad).
    X_WP: Transform = dc.field(
        default_factory=lambda: Transform(translation=[0.45, -0.06, 0.007])
    )
    # The phone lies in a fixture (welded to the table at X_WP); false makes it a free body on the table.
    phone_fixed: bool = True
    # The shell welded to the table at X_WS, for tasks that never pick it (seed 001's target tasks, calibration):
    # the free shell resting on the compliant mat costs most of the plant's step.
    shell_fixed: bool = False
    # Optional dot target O (seed 001) and chessboard K, welded to the table when given (m, rad).
    X_WO: Transform | None = None
    # With a target: none keeps it welded at X_WO; a motion moves it from X_WO as a hand would (see TargetMotion).
    target_motion: TargetMotion | None = None
    X_WK: Transform | None = None
    # Or the chessboard carried by the tool: its pose K in the tool frame G, welded to the cup (m, rad).
    X_GK: Transform | None = None
    # What drives the arm: "hold" keeps the start pose; "pick_place_truth" runs the Supervisor on true poses;
    # "calibrate" leaves the tool pose command as the Diagram's input port arm.X_WG_command (the calibration
    # procedures drive it); "look_then_move" runs the Supervisor on the stereo estimates (seed 000's open loop);
    # "look_and_move" is look_then_move with a visual servo for the place (seed 000's closed loop, options in
    # ibvs); "pbvs_track" holds the dot target O at X_CO_desired from the left camera with seed 001's PI
    # controller; "target_look_then_move" is seed 001's "kinematics alone": one look at the target, then the
    # tool moved open loop to where the believed eye-hand relation says X_CO_desired is.
    task: str = "hold"
    # "force": the cup pulls with vacuum pressure x area (SuctionGripper); "weld": a weld constraint holds
    # the shell from the moment the cup seals (faster; needs the discrete plant).
    suction_mode: str = "force"
    suction: SuctionParams = dc.field(default_factory=SuctionParams)
    inner_loop: InnerLoopGains = dc.field(default_factory=InnerLoopGains)
    supervisor: SupervisorParams = dc.field(default_factory=SupervisorParams)
    # Task pbvs_track: the target's desired pose in the left camera (m, rad), and the PI gains (1/s, 1/s^2).
    X_CO_desired: Transform = dc.field(
        default_factory=lambda: Transform(translation=[0.0, 0.0, 0.3], rotation=_rpy_deg([180, 0, 0])))
    pbvs_kp: float = 1.5
    pbvs_ki: float = 0.3
    # Task pbvs_track: predict a moving target's motion and feed it forward (none: the PI law alone).
    pbvs_predictor: TargetPredictor | None = None
    ibvs: IbvsOptions = dc.field(default_factory=IbvsOptions)
    # Task look_and_move with eye_in_hand cameras: the law of the closed pick and place, "ibvs" (seed 000's
    # binocular IBVS on the sight dots) or "pbvs_pi" (seed 001's PI law, gains pbvs_kp and pbvs_ki, on the dots'
    # triangulated pose against the holes'; ibvs.hover_m, probe_m, v_max and w_max apply to both).
    servo_law: str = "ibvs"
    # Calibration error of what the controllers believe (vision tasks).
    calibration_error: CalibrationError = dc.field(default_factory=CalibrationError)
    # The bounds of a successful pick and place.
    success: SuccessCriteria = dc.field(default_factory=SuccessCriteria)
    # Camera and vacuum faults injected into the run (none by default).
    faults: Faults = dc.field(default_factory=Faults)
    # Simulated time after which `eyehand run` stops if the task has not ended (s).
    t_max: float = 20.0
    # Plant time step (s); 0 makes the plant continuous (integrated with error control).
    plant_time_step: float = 0.001
    # Seed of every random draw (image noise and later perturbations).
    random_seed: int = 0

    def validate(self) -> "Scenario":
        """Checks values that the schema types cannot; raises ScenarioError naming the field."""
        c = self.cameras
        _check_choice("arm", self.arm, ARMS)
        _check_choice("cameras.mounting", c.mounting, MOUNTINGS)
        _check_choice("cameras.renderer", c.renderer, RENDERERS)
        _check_choice("task", self.task, TASKS)
        _check_choice("suction_mode", self.suction_mode, SUCTION_MODES)
        if self.task in TARGET_TASKS and (self.X_WO is None or c.mounting != "eye_in_hand"):
            raise ScenarioError(f"task: {self.task} needs the dot target (X_WO) and eye_in_hand cameras")
        if self.shell_fixed and self.task in PICK_TASKS:
            raise ScenarioError(f"shell_fixed: task {self.task} picks the shell, which must be free")
        if self.task in ("look_then_move", "look_and_move") + TARGET_TASKS and not c.enabled:
            raise ScenarioError(f"cameras.enabled: {self.task} needs the cameras")
        _check_choice("ibvs.interaction", self.ibvs.interaction, ("current", "desired", "mean"))
        _check_choice("ibvs.scheme", self.ibvs.scheme, ("staged", "stacked"))
        _check_choice("servo_law", self.servo_law, SERVO_LAWS)
        if self.servo_law == "pbvs_pi" and (self.task != "look_and_move" or c.mounting != "eye_in_hand"):
            raise ScenarioError(f"servo_law: 'pbvs_pi' needs task look_and_move and eye_in_hand cameras "
                                f"(got task {self.task!r}, cameras.mounting {c.mounting!r})")
        for name in ("gain", "hover_m", "probe_m", "tol_px", "stage_px", "v_max", "w_max", "pick_v_max"):
            _check_positive(f"ibvs.{name}", getattr(self.ibvs, name))
        if self.suction_mode == "weld" and self.plant_time_step == 0:
            raise ScenarioError("suction_mode: 'weld' needs a discrete plant (plant_time_step > 0)")
        for group in ("suction", "inner_loop", "supervisor", "success"):
            for f in dc.fields(getattr(self, group)):
                value = getattr(getattr(self, group), f.name)
                if isinstance(value, list):
                    if len(value) != 2 or not all(math.isfinite(v) for v in value):
                        raise ScenarioError(f"{group}.{f.name}: expected 2 finite numbers (got {value})")
                elif f.name in _MAY_BE_ZERO:
                    if not (math.isfinite(value) and value >= 0):
                        raise ScenarioError(f"{group}.{f.name}: must be >= 0 (got {value})")
                elif not isinstance(value, bool):
                    _check_positive(f"{group}.{f.name}", value)
        if self.target_motion is not None:
            _check_target_motion(self)
        if self.pbvs_predictor is not None:
            a, b = self.pbvs_predictor.alpha, self.pbvs_predictor.beta
            if not 0 < a < 1:
                raise ScenarioError(f"pbvs_predictor.alpha: must be in (0, 1) (got {a})")
            if not 0 < b < 2:
                raise ScenarioError(f"pbvs_predictor.beta: must be in (0, 2) (got {b})")
            if self.task != "pbvs_track":
                raise ScenarioError(f"pbvs_predictor: predicts the target of task pbvs_track (got task {self.task!r})")
        _check_faults(self)
        _check_positive("t_max", self.t_max)
        _check_positive("pbvs_kp", self.pbvs_kp)
        if not (math.isfinite(self.pbvs_ki) and self.pbvs_ki >= 0):
            raise ScenarioError(f"pbvs_ki: must be >= 0 (got {self.pbvs_ki})")
        for f in dc.fields(self.calibration_error):
            value = getattr(self.calibration_error, f.name)
            if not (math.isfinite(value) and value >= 0):
                raise ScenarioError(f"calibration_error.{f.name}: must be >= 0 (got {value})")
        if self.calibration_error.intrinsics_pct >= 50:
            raise ScenarioError(
                f"calibration_error.intrinsics_pct: must be < 50 (got {self.calibration_error.intrinsics_pct})")
        for name in ("fx", "fy", "fps", "baseline", "near"):
            _check_positive(f"cameras.{name}", getattr(c, name))
        for name in ("width", "height"):
            value = getattr(c, name)
            if not 16 <= value <= 8192:
                raise ScenarioError(f"cameras.{name}: must be between 16 and 8192 pixels (got {value})")
        if not 0 <= c.cx < c.width:
            raise ScenarioError(f"cameras.cx: must lie inside the image, 0 <= cx < width (got {c.cx})")
        if not 0 <= c.cy < c.height:
            raise ScenarioError(f"cameras.cy: must lie inside the image, 0 <= cy < height (got {c.cy})")
        if c.far <= c.near:
            raise ScenarioError(f"cameras.far: must exceed cameras.near (got far={c.far}, near={c.near})")
        if c.delay_frames < 0:
            raise ScenarioError(f"cameras.delay_frames: must be >= 0 (got {c.delay_frames})")
        if not 0 <= c.noise_std <= 128:
            raise ScenarioError(f"cameras.noise_std: must be in [0, 128] grey levels (got {c.noise_std})")
        if not c.jump_px >= 0:
            raise ScenarioError(f"cameras.jump_px: must be >= 0 pixels (got {c.jump_px})")
        if abs(c.vergence_deg) >= 45:
            raise ScenarioError(f"cameras.vergence_deg: must be within (-45, 45) (got {c.vergence_deg})")
        for name in ("q1", "q2"):
            if not math.isfinite(getattr(c, name)):
                raise ScenarioError(f"cameras.{name}: must be finite (got {getattr(c, name)})")
        if not (self.plant_time_step == 0 or 1e-5 <= self.plant_time_step <= 0.01):
            raise ScenarioError(
                f"plant_time_step: must be 0 (continuous) or within [1e-5, 0.01] s (got {self.plant_time_step})"
            )
        if self.random_seed < 0:
            raise ScenarioError(f"random_seed: must be >= 0 (got {self.random_seed})")
        if self.X_WK is not None and self.X_GK is not None:
            raise ScenarioError("X_GK: the chessboard is either on the table (X_WK) or on the tool (X_GK), not both")
        for name in ("X_WA", "X_WG_start", "X_WS", "X_WP", "X_WO", "X_WK", "X_GK", "cameras.X_parent_rig"):
            obj = self
            for part in name.split("."):
                obj = getattr(obj, part)
            if obj is not None:
                if obj.base_frame not in (None, ""):
                    raise ScenarioError(f"{name}.base_frame: is not supported (got {obj.base_frame!r})")
                if not obj.IsDeterministic():
                    raise ScenarioError(f"{name}: must be deterministic (random poses belong in sweeps)")
        return self


def pose(transform: Transform) -> RigidTransform:
    """The RigidTransform that a (deterministic) schema Transform describes."""
    return transform.GetDeterministicValue()


def _rpy_deg(deg):
    return Rotation(RollPitchYaw(np.radians(deg)))


def _check_faults(scenario: Scenario) -> None:
    f = scenario.faults
    for name in ("blackout_start_s", "blackout_s", "noise_burst_start_s", "noise_burst_s", "noise_burst_std",
                 "vacuum_drop_start_s", "vacuum_drop_s", "vacuum_drop_fraction", "frame_drop_rate"):
        value = getattr(f, name)
        if not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"faults.{name}: must be >= 0 (got {value})")
    _check_choice("faults.blackout_camera", f.blackout_camera, ("left", "right", "both"))
    if not f.frame_drop_rate < 1:
        raise ScenarioError(f"faults.frame_drop_rate: must be < 1 (got {f.frame_drop_rate})")
    if not f.noise_burst_std <= 128:
        raise ScenarioError(f"faults.noise_burst_std: must be at most 128 grey levels (got {f.noise_burst_std})")
    if not f.vacuum_drop_fraction < 1:
        raise ScenarioError(f"faults.vacuum_drop_fraction: must be < 1 (got {f.vacuum_drop_fraction})")
    if f.vacuum_drop_s > 0 and scenario.suction_mode != "force":
        raise ScenarioError("faults.vacuum_drop_s: a vacuum fault needs suction_mode 'force' (a weld holds the "
                            "part whatever the pressure)")
    if (f.blackout_s > 0 or f.frame_drop_rate > 0 or f.noise_burst_s > 0) and not scenario.cameras.enabled:
        raise ScenarioError("faults: camera faults need the cameras (cameras.enabled)")


def _check_target_motion(scenario: Scenario) -> None:
    m = scenario.target_motion
    if scenario.X_WO is None:
        raise ScenarioError("target_motion: moves the dot target, so X_WO (its rest pose) must be given")
    for name, size in (("amplitude_m", 3), ("amplitude_deg", 3), ("frequency_hz", 6), ("phase_deg", 6)):
        value = getattr(m, name)
        if len(value) != size or not all(math.isfinite(v) for v in value):
            raise ScenarioError(f"target_motion.{name}: expected {size} finite numbers (got {value})")
    if not all(f > 0 for f in m.frequency_hz):
        raise ScenarioError(f"target_motion.frequency_hz: must all be > 0 (got {m.frequency_hz})")
    _check_positive("target_motion.ramp_s", m.ramp_s)


def _check_choice(path, value, choices):
    if value not in choices:
        raise ScenarioError(f"{path}: must be one of {', '.join(choices)} (got {value!r})")


_MAY_BE_ZERO = ("pick_probe_height", "search_step")  # suction, inner_loop, supervisor fields where 0 means "none"


def _check_positive(path, value):
    if not (math.isfinite(value) and value > 0):
        raise ScenarioError(f"{path}: must be > 0 (got {value})")


def builtin_scenarios() -> dict[str, Path]:
    """Built-in scenario names mapped to their YAML files."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.yaml"))}


def load_scenario(name_or_path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Loads a built-in scenario by name, or a scenario YAML file by path, and validates it.

    Args:
        name_or_path: a built-in scenario name or a YAML file.
        overrides: ``"dotted.field=value"`` strings applied on top (the value is YAML, e.g.
            ``cameras.fps=10`` or ``X_WS.translation=[0.4, 0.1, 0.003]``), as ``eyehand run --set`` does.

    Raises:
        ScenarioError: the name is unknown, the file is missing, or a field is malformed (named by its path).
    """
    scenario = _load_scenario_file(name_or_path)
    return apply_overrides(scenario, overrides) if overrides else scenario


def apply_overrides(scenario: Scenario, overrides) -> Scenario:
    """``scenario`` with ``"FIELD=VALUE"`` overrides applied in order, checked and validated.

    FIELD is a dotted field path, optionally with ``[k]`` for one element of a list (``X_WS.translation[0]``,
    ``target_motion.amplitude_m[2]``). A pose's angles are ``POSE.rotation.deg``, its roll, pitch and yaw in
    degrees however the scenario writes its rotation, or one of them, ``POSE.rotation.deg[2]`` (the yaw).
    """
    nested: dict = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        match = _FIELD.match(key)
        if not sep or match is None:
            raise ScenarioError(f"--set {item!r}: expected FIELD=VALUE, FIELD a dotted field with an optional "
                                "[k], e.g. cameras.fps=10 or X_WS.translation[0]=0.47")
        try:
            parsed = pyyaml.safe_load(value)
        except pyyaml.YAMLError:
            raise ScenarioError(f"{key}: {value!r} is not a YAML value") from None
        path, index = match.group(1), match.group(2)
        if index is not None:
            current = _current_value(nested, scenario, path)
            if not isinstance(current, list | tuple | np.ndarray):
                raise ScenarioError(f"{key}: {path} is not a list, so it has no [{index}]")
            if int(index) >= len(current):
                raise ScenarioError(f"{key}: {path} has {len(current)} elements")
            current = [plain(x) for x in current]
            current[int(index)] = parsed
            parsed = current
        parts = path.split(".")
        if parts[-2:] == ["rotation", "deg"]:
            _check_angles(path, parsed)
            parts, parsed = parts[:-1], _Rpy([float(x) for x in parsed])
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{key}: {part} was set to a value above; set the fields inside it instead")
        node[parts[-1]] = parsed
    _check_shape(nested, Scenario, "")
    try:
        merged = yaml_load_typed(schema=Scenario, data=pyyaml.dump(nested, Dumper=_OverrideDumper),
                                 defaults=scenario)
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(f"--set: {e}") from None
    return merged.validate()


_FIELD = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(\d+)\])?$")


def field_value(scenario: Scenario, path: str):
    """The value of the scenario field at a dotted ``path`` (no ``[k]``); ``POSE.rotation.deg`` is a pose's roll,
    pitch and yaw (deg) whatever form its rotation is written in. Raises ScenarioError for a path that names
    no field."""
    parts = path.split(".")
    angles = parts[-2:] == ["rotation", "deg"]
    obj = scenario
    for k, part in enumerate(parts[:-1] if angles else parts):
        if obj is None:
            raise ScenarioError(f"{path}: the scenario has no {'.'.join(parts[:k])}")
        if not (dc.is_dataclass(obj) or isinstance(obj, Transform)) or part.startswith("_") or not hasattr(obj, part):
            known = f" (known fields here: {', '.join(f.name for f in dc.fields(obj))})" if dc.is_dataclass(obj) else ""
            raise ScenarioError(f"{path}: {part!r} is not a scenario field{known}")
        obj = getattr(obj, part)
    if angles:
        return rpy_deg(obj)
    return obj


def rpy_deg(rotation: Rotation) -> list[float]:
    """Roll, pitch and yaw (deg) of a deterministic schema Rotation: an ``!Rpy``'s own numbers, exactly."""
    if isinstance(rotation.value, Rotation.Rpy):
        return [float(x) for x in rotation.value.deg]
    return [float(x) for x in np.degrees(RollPitchYaw(rotation.GetDeterministicValue()).vector())]


def _current_value(nested: dict, scenario: Scenario, path: str):
    """A field's value as the overrides so far leave it: set by one of them, else the scenario's."""
    node, parts = nested, path.split(".")
    angles = parts[-2:] == ["rotation", "deg"]
    for part in parts[:-1] if angles else parts:
        if not isinstance(node, dict) or part not in node:
            return field_value(scenario, path)
        node = node[part]
    if angles:
        return node.deg if isinstance(node, _Rpy) else field_value(scenario, path)
    return node


def _check_angles(path: str, value) -> None:
    if not (isinstance(value, list | tuple) and len(value) == 3 and all(_is_number(x) for x in value)):
        raise ScenarioError(f"{path}: expected three finite angles [roll, pitch, yaw] in deg (got {value!r})")


def plain(x):
    """A numpy scalar as the Python number it holds (YAML and JSON take those); anything else as it is."""
    return x.item() if isinstance(x, np.generic) else x


@dc.dataclass(frozen=True)
class _Rpy:
    """A rotation override, written to YAML as Drake's ``!Rpy {deg: [roll, pitch, yaw]}``."""

    deg: list[float]


class _OverrideDumper(pyyaml.SafeDumper):
    """Dumps overrides as YAML that reads back exactly, with rotations as ``!Rpy`` mappings."""


_OverrideDumper.add_representer(_Rpy, lambda dumper, r: dumper.represent_mapping("!Rpy", {"deg": r.deg}))


def _load_scenario_file(name_or_path: str | Path) -> Scenario:
    builtins = builtin_scenarios()
    path = builtins.get(str(name_or_path), Path(name_or_path))
    if not path.is_file():
        raise ScenarioError(
            f"scenario: {str(name_or_path)!r} is neither a built-in scenario ({', '.join(builtins)}) nor a file"
        )
    return load_scenario_text(path.read_text(), source=str(path))


def load_scenario_text(text: str, *, source: str = "<string>") -> Scenario:
    """Loads and validates a scenario from YAML text (see :func:`load_scenario`)."""
    try:
        raw = pyyaml.load(text, Loader=_TagTolerantLoader)
    except pyyaml.YAMLError as e:
        raise ScenarioError(f"{source}: not valid YAML: {e}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: the top level must be a mapping of scenario fields")
    _check_shape(raw, Scenario, "")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text)
    except (RuntimeError, ValueError, TypeError) as e:
        raise ScenarioError(f"{source}: {e}") from None
    return scenario.validate()


class _TagTolerantLoader(pyyaml.SafeLoader):
    """A YAML loader that keeps Drake's tags (``!Rpy``) as plain mappings for the shape check."""


_TagTolerantLoader.add_multi_constructor(
    "!", lambda loader, suffix, node: loader.construct_mapping(node, deep=True)
    if isinstance(node, pyyaml.MappingNode) else loader.construct_object(node)
)


def _check_shape(data: dict, schema, prefix: str) -> None:
    """Checks keys and primitive types against a dataclass schema, naming fields by dotted path."""
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        path = f"{prefix}{key}"
        if key not in hints:
            known = ", ".join(f.name for f in dc.fields(schema))
            raise ScenarioError(f"{path}: unknown field (known fields here: {known})")
        _check_type(value, hints[key], path)


def _check_type(value, hint, path: str) -> None:
    args = typing.get_args(hint)
    if type(None) in args:  # Optional[T]
        if value is None:
            return
        hint = next(a for a in args if a is not type(None))
    if dc.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ScenarioError(f"{path}: expected a mapping of {hint.__name__} fields (got {value!r})")
        _check_shape(value, hint, path + ".")
    elif hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true or false (got {value!r})")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{path}: expected a number (got {value!r})")
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected a whole number (got {value!r})")
    elif hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string (got {value!r})")
    elif typing.get_origin(hint) is list:
        if not (isinstance(value, list) and all(_is_number(x) for x in value)):
            raise ScenarioError(f"{path}: expected a list of numbers (got {value!r})")
    elif hint is Transform:
        if not isinstance(value, dict):
            raise ScenarioError(f"{path}: expected a transform {{translation: [x, y, z], rotation: ...}}")
        unknown = set(value) - {"base_frame", "translation", "rotation"}
        if unknown:
            raise ScenarioError(f"{path}.{sorted(unknown)[0]}: unknown field (known: translation, rotation)")
        t = value.get("translation", [0, 0, 0])
        if not (isinstance(t, list) and len(t) == 3 and all(_is_number(x) for x in t)):
            raise ScenarioError(f"{path}.translation: expected three numbers [x, y, z] in m (got {t!r})")
        r = value.get("rotation")
        if isinstance(r, dict):  # a tagged rotation, read as a mapping: !Rpy {deg: ...} or !AngleAxis {...}
            unknown = set(r) - {"deg", "angle_deg", "axis"}
            if unknown:
                raise ScenarioError(f"{path}.rotation.{sorted(unknown)[0]}: unknown field (known: deg of !Rpy, "
                                    f"angle_deg and axis of !AngleAxis; --set {path}.rotation.deg[2]=YAW)")
            if "deg" in r:
                _check_angles(f"{path}.rotation.deg", r["deg"])
            if "angle_deg" in r and not _is_number(r["angle_deg"]):
                raise ScenarioError(f"{path}.rotation.angle_deg: expected a finite angle in deg "
                                    f"(got {r['angle_deg']!r})")
            if "axis" in r and not (isinstance(r["axis"], list) and len(r["axis"]) == 3
                                    and all(_is_number(x) for x in r["axis"])):
                raise ScenarioError(f"{path}.rotation.axis: expected three numbers [x, y, z] (got {r['axis']!r})")


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
