"""PbvsPiController: seed 001's PI position-based visual control in the camera frame (eq 11-12)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.servo.laws import PiLaw, camera_to_tool_twist, pose_error_camera, saturate_twist
from eyehand.vision.servo.target_motion import ALPHA_BETA_STATE_SIZE, alpha_beta_pose_step, follow_twist


class PbvsPiController(LeafSystem):
    """U = Kp e + Ki sum(e) on the target's pose error in the camera frame, mapped to the tool (eq 12).

    .. pydrake_system::

        name: PbvsPiController
        input_ports:
        - X_CO_hat
        - valid
        - X_WG
        - X_CO_desired (goal_input only)
        - active (goal_input only)
        output_ports:
        - V_WG_command
        - error
        - converged
        - holding_still

    Frames: C the camera (the left camera L of an eye-in-hand pair), O the target, G the tool, W the world.
    ``X_CO_hat`` is the target's estimated pose in C and ``valid`` its validity flag (from a pose estimator);
    ``X_WG`` the tool's measured pose. The controller believes the camera sits at ``X_GC`` on the tool (the
    hand-eye calibration): the law runs in the camera frame, so an error in X_GC changes the path, not the
    goal (seed 001's point).

    Every ``period_s`` (at ``offset_s``) it computes e = [p_CO - p_COd; theta u] (m, rad), steps the PI law
    (anti-windup: the integral's contribution is clamped at ``windup_limit`` and frozen while saturated), scales
    the camera twist [v; w] to ``v_max``, ``w_max`` keeping its direction, and outputs it as the tool's twist
    V_WG = [w; v] in W (Drake order) for an InnerLoop in twist mode. While the estimate is invalid it outputs
    zero (the arm holds), freezes the integral and sets ``holding_still`` to 1; it resumes when the estimate
    returns. ``error`` is e = [p_CO - p_COd (m); theta u (rad)] of the last sample that had an estimate;
    ``converged`` is 1 while the last sample's estimate put the target within ``tol_m`` and ``tol_rad`` of the
    goal. Outputs are held between samples and are never NaN.

    With ``goal_input`` the desired pose is not fixed: it is read from the input port ``X_CO_desired`` at each
    sample (a goal measured in the same images, as the shell's holes give it in the eye-in-hand place), and an
    input ``active`` switches the law: while it is below 0.5 the output, the error and the integral are zero
    (another controller, or the Supervisor's pose commands, drive the arm; the next servo starts afresh).
    ``X_CO_desired`` is then only the input's default value.

    With ``predictor`` = (alpha, beta) the target's motion is predicted and fed forward (for a moving target,
    seed 001 Figs 10-11): each valid estimate, placed in W as X_WG X_GC X_CO_hat, updates an alpha-beta filter
    of the target's pose and spatial velocity (eyehand.vision.servo.target_motion.alpha_beta_pose_step), and the
    camera twist that would move the camera with the target (follow_twist) is added to the PI law's before the
    saturation: the PI law then corrects what the prediction misses instead of chasing the whole motion. The
    filter starts again, at rest, after a sample without an estimate.
    """

    def __init__(self, *, X_CO_desired: RigidTransform, X_GC: RigidTransform, Kp, Ki, period_s: float,
                 offset_s: float = 0.0, v_max: float = 0.2, w_max: float = 0.8, windup_limit=(0.05,) * 3 + (0.2,) * 3,
                 goal_input: bool = False, predictor: tuple[float, float] | None = None, tol_m: float = 0.0005,
                 tol_rad: float = np.radians(0.5)):
        super().__init__()
        self.period_s = period_s
        if predictor is not None and not (0 < predictor[0] < 1 and 0 < predictor[1] < 2):
            raise ValueError(f"predictor: (alpha, beta) must be in (0, 1) x (0, 2) (got {predictor})")
        self._predictor = predictor
        self._X_COd = X_CO_desired.GetAsMatrix4()
        self._X_GC = X_GC.GetAsMatrix4()
        self._v_max, self._w_max = v_max, w_max
        self._tol_m, self._tol_rad = tol_m, tol_rad
        self.law = PiLaw(Kp, Ki, period=period_s, windup_limit=windup_limit,
                         output_limit=[v_max] * 3 + [w_max] * 3)
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", AbstractValue.Make(RigidTransform()))
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._X_COd_port = self._active_port = None
        if goal_input:
            self._X_COd_port = self.DeclareAbstractInputPort("X_CO_desired", AbstractValue.Make(X_CO_desired))
            self._active_port = self.DeclareVectorInputPort("active", 1)
        # State: [V_WG_command (6); error (6); integral (6); holding_still (1); the predictor's filter; converged].
        self._filter = slice(19, 19 + ALPHA_BETA_STATE_SIZE)
        self._state = self.DeclareDiscreteState(20 + ALPHA_BETA_STATE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        self._command_port = self.DeclareVectorOutputPort(
            "V_WG_command", 6, self._slice(0, 6), prerequisites_of_calc={self.discrete_state_ticket(self._state)})
        self._error_port = self.DeclareVectorOutputPort(
            "error", 6, self._slice(6, 6), prerequisites_of_calc={self.discrete_state_ticket(self._state)})
        self._converged_port = self.DeclareVectorOutputPort(
            "converged", 1, self._slice(19 + ALPHA_BETA_STATE_SIZE, 1),
            prerequisites_of_calc={self.discrete_state_ticket(self._state)})
        self._holding_port = self.DeclareVectorOutputPort(
            "holding_still", 1, self._slice(18, 1), prerequisites_of_calc={self.discrete_state_ticket(self._state)})

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def X_CO_desired_input_port(self):
        if self._X_COd_port is None:
            raise RuntimeError("X_CO_desired: this PbvsPiController was made without goal_input")
        return self._X_COd_port

    def active_input_port(self):
        if self._active_port is None:
            raise RuntimeError("active: this PbvsPiController was made without goal_input")
        return self._active_port

    def V_WG_command_output_port(self):
        return self._command_port

    def error_output_port(self):
        return self._error_port

    def converged_output_port(self):
        return self._converged_port

    def holding_still_output_port(self):
        return self._holding_port

    def _slice(self, start, size):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[start:start + size])

        return calc

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        X_CO = self._X_CO_port.Eval(context).GetAsMatrix4()
        X_COd = self._X_COd if self._X_COd_port is None else self._X_COd_port.Eval(context).GetAsMatrix4()
        if self._active_port is not None and self._active_port.Eval(context)[0] < 0.5:
            x[:] = 0.0  # switched off: no command, and the next servo starts with an empty integral
        elif self._valid_port.Eval(context)[0] < 0.5 or not np.isfinite(X_CO).all():
            x[:6], x[18], x[-1] = 0.0, 1.0, 0.0  # no estimate: hold still, keep the integral
            x[self._filter] = 0.0  # and predict afresh from the next one
        else:
            e = pose_error_camera(X_CO, X_COd)
            v_C, integral = self.law.step(e, x[12:18])
            X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
            X_WC = X_WG @ self._X_GC
            if self._predictor is not None:
                x[self._filter] = alpha_beta_pose_step(x[self._filter], X_WC @ X_CO, self.period_s, *self._predictor)
                v_C = v_C + follow_twist(x[self._filter], X_WC[:3, 3], X_WC[:3, :3])
            v_C = saturate_twist(v_C, self._v_max, self._w_max)
            # The tool's twist from the camera's (seed 001 eq 12): same body, shifted from C to G.
            x[:6] = camera_to_tool_twist(v_C, X_WC[:3, :3], X_WG[:3, 3] - X_WC[:3, 3])
            x[6:12], x[12:18], x[18] = e, integral, 0.0
            x[-1] = float(np.linalg.norm(e[:3]) <= self._tol_m and np.linalg.norm(e[3:]) <= self._tol_rad)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
