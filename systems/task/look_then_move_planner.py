"""LookThenMovePlanner: seed 000's open loop (eq 23), the tool pose commands from one look at the parts."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.parts import X_PS_SEATED
from eyehand.vision.servo.look_then_move import camera_in_base, grasp_command, part_in_base, place_command, pose_command

MOUNTINGS = ("eye_to_hand", "eye_in_hand")
_STATE = {"X_WS": slice(0, 16), "X_WP": slice(16, 32), "shell_valid": 32, "phone_valid": 33,
          "u_grasp": slice(34, 40), "u_place": slice(40, 46)}


class LookThenMovePlanner(LeafSystem):
    """Looks at the shell and the phone, then gives the Supervisor where they are and the commands u to them.

    .. pydrake_system::

        name: LookThenMovePlanner
        input_ports:
        - X_LS_hat
        - shell_valid
        - X_LP_hat
        - phone_valid
        - X_WG
        output_ports:
        - X_WS_hat
        - X_WP_hat
        - shell_valid
        - phone_valid
        - u_grasp
        - u_place

    Frames: W world (= the arm base A here); L left camera; S shell; P phone; G tool. The stereo estimates
    X_LS_hat, X_LP_hat (from StereoPoseEstimators) go to the world through the hand-eye relation the
    controller believes: eye-to-hand X_WL (``X_WL``), eye-in-hand X_WL = X_WG X_GL (``X_GL``, with the tool's
    measured pose when the estimate is taken). The look lasts until ``look_until_s``: every valid estimate up to
    then replaces the last, and afterwards the poses are held (look, then move; the parts do not move until the
    arm takes them, and a carried or covered part is no longer seen reliably). An invalid estimate never
    replaces a valid one; ``<part>_valid`` is 1 once a part has been seen. With ``resting`` (the default) the
    parts lie flat on the horizontal table, so a believed pose keeps only the estimate's yaw about the world's
    vertical (:func:`eyehand.vision.servo.look_then_move.part_in_base`): the tilt a wrong calibration gives a stereo
    estimate (some 10 deg under 2.4 % of intrinsic error, eye-in-hand) never reaches the tool.

    ``u_grasp`` and ``u_place`` are seed 000's eq 23 u = [x y z alpha beta gamma] (m; X-Y-Z fixed angles, rad)
    of the tool in the base for the grasp X_WS X_SG_grasp and the nominal place X_WP X_PS_seated X_SG_grasp
    (the Supervisor refines the place with the grasp actually measured). Updates every ``period_s`` at
    ``offset_s``: after the estimators' update at the same camera rate.
    """

    def __init__(self, *, mounting: str, X_SG_grasp: RigidTransform, period_s: float, offset_s: float = 0.0,
                 look_until_s: float = 0.1, X_WL: RigidTransform | None = None, X_GL: RigidTransform | None = None,
                 resting: bool = True):
        super().__init__()
        if mounting not in MOUNTINGS:
            raise ValueError(f"mounting: must be one of {', '.join(MOUNTINGS)} (got {mounting!r})")
        if (mounting == "eye_to_hand") != (X_WL is not None) or (mounting == "eye_in_hand") != (X_GL is not None):
            raise ValueError("X_WL, X_GL: eye_to_hand needs X_WL (and no X_GL), eye_in_hand needs X_GL (and no X_WL)")
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0 (got {period_s})")
        self.mounting, self.period_s, self._look_until = mounting, period_s, look_until_s
        self._resting = resting
        self._X_WL = None if X_WL is None else X_WL.GetAsMatrix4()
        self._X_GL = None if X_GL is None else X_GL.GetAsMatrix4()
        self._X_SG = X_SG_grasp.GetAsMatrix4()
        pose = AbstractValue.Make(RigidTransform())
        self._X_LS_port = self.DeclareAbstractInputPort("X_LS_hat", pose)
        self._shell_valid_port = self.DeclareVectorInputPort("shell_valid", 1)
        self._X_LP_port = self.DeclareAbstractInputPort("X_LP_hat", pose)
        self._phone_valid_port = self.DeclareVectorInputPort("phone_valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", pose)
        initial = np.zeros(46)
        initial[_STATE["X_WS"]] = initial[_STATE["X_WP"]] = np.eye(4).ravel()
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self._outputs = {}
        for name in ("X_WS", "X_WP"):
            self._outputs[name] = self.DeclareAbstractOutputPort(
                f"{name}_hat", lambda: AbstractValue.Make(RigidTransform()), self._pose_calc(_STATE[name]),
                prerequisites_of_calc=ticket)
        for name, size in (("shell_valid", 1), ("phone_valid", 1), ("u_grasp", 6), ("u_place", 6)):
            self._outputs[name] = self.DeclareVectorOutputPort(name, size, self._vector_calc(_STATE[name]),
                                                               prerequisites_of_calc=ticket)

    def X_LS_hat_input_port(self):
        return self._X_LS_port

    def shell_valid_input_port(self):
        return self._shell_valid_port

    def X_LP_hat_input_port(self):
        return self._X_LP_port

    def phone_valid_input_port(self):
        return self._phone_valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def X_WS_hat_output_port(self):
        return self._outputs["X_WS"]

    def X_WP_hat_output_port(self):
        return self._outputs["X_WP"]

    def shell_valid_output_port(self):
        return self._outputs["shell_valid"]

    def phone_valid_output_port(self):
        return self._outputs["phone_valid"]

    def u_grasp_output_port(self):
        return self._outputs["u_grasp"]

    def u_place_output_port(self):
        return self._outputs["u_place"]

    # Implementation.
    def _pose_calc(self, index):
        def calc(context, output):
            output.set_value(RigidTransform(context.get_discrete_state(self._state).get_value()[index].reshape(4, 4)))

        return calc

    def _vector_calc(self, index):
        def calc(context, output: BasicVector):
            output.SetFromVector(np.atleast_1d(context.get_discrete_state(self._state).get_value()[index]))

        return calc

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        if context.get_time() <= self._look_until:
            if self.mounting == "eye_to_hand":
                X_WL = camera_in_base(X_AL=self._X_WL)
            else:
                X_WL = camera_in_base(X_AG_capture=self._X_WG_port.Eval(context).GetAsMatrix4(), X_GL=self._X_GL)
            for part, pose_port, valid_port in (("S", self._X_LS_port, self._shell_valid_port),
                                                ("P", self._X_LP_port, self._phone_valid_port)):
                X_L = pose_port.Eval(context).GetAsMatrix4()
                if valid_port.Eval(context)[0] > 0.5 and np.isfinite(X_L).all():
                    x[_STATE[f"X_W{part}"]] = part_in_base(X_WL, X_L, resting=self._resting).ravel()
                    if part == "S":
                        x[_STATE["shell_valid"]] = 1.0
                        x[_STATE["u_grasp"]] = pose_command(grasp_command(X_WL, X_L, self._X_SG,
                                                                          resting=self._resting))
                    else:
                        x[_STATE["phone_valid"]] = 1.0
                        x[_STATE["u_place"]] = pose_command(place_command(X_WL, X_L, X_PS_SEATED, self._X_SG,
                                                                          resting=self._resting))
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
