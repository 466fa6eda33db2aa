"""KinematicTargetPlanner: seed 001's "kinematics alone", one look at the target, then the arm moved open loop."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.servo.look_then_move import relative_pose_goal


class KinematicTargetPlanner(LeafSystem):
    """The tool pose that puts the target at X_CO_desired, computed once from the look, for a pose-mode InnerLoop.

    .. pydrake_system::

        name: KinematicTargetPlanner
        input_ports:
        - X_CO_hat
        - valid
        - X_WG
        output_ports:
        - X_WG_command
        - looked

    Frames: C the eye-in-hand camera (the left camera L), O the target, G the tool, W the world (the arm's base).
    ``X_CO_hat`` and ``valid`` come from a pose estimator, ``X_WG`` is the tool's measured pose. The planner
    believes the camera sits at ``X_GC`` on the tool. At initialisation the command is the tool's pose (hold);
    every ``period_s`` (at ``offset_s``) until ``look_until_s`` a valid estimate sets the command to
    :func:`eyehand.vision.servo.look_then_move.relative_pose_goal` (X_WG X_GC X_CO_hat X_CO_desired^-1 X_GC^-1, the
    tool pose at that sample); after ``look_until_s`` the command is held and images are no longer used (look,
    then move). ``looked`` is 1 once a valid estimate has set the command. The target must not move: this is
    the approach seed 001 compares its PI control against, whose accuracy rests on X_GC.
    """

    def __init__(self, *, X_CO_desired: RigidTransform, X_GC: RigidTransform, period_s: float,
                 offset_s: float = 0.0, look_until_s: float = 0.1):
        super().__init__()
        if not period_s > 0:
            raise ValueError(f"period_s: must be > 0 (got {period_s})")
        if not look_until_s >= offset_s:
            raise ValueError(f"look_until_s: must be >= offset_s {offset_s} s, or the planner never looks "
                             f"(got {look_until_s})")
        self.period_s, self._look_until = period_s, look_until_s
        self._X_COd = X_CO_desired.GetAsMatrix4()
        self._X_GC = X_GC.GetAsMatrix4()
        pose = AbstractValue.Make(RigidTransform())
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", pose)
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", pose)
        # State: [X_WG_command row by row (16); looked (1)].
        initial = np.zeros(17)
        initial[:16] = np.eye(4).ravel()
        self._state = self.DeclareDiscreteState(initial)
        self.DeclareInitializationDiscreteUpdateEvent(self._hold)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self._command_port = self.DeclareAbstractOutputPort(
            "X_WG_command", lambda: pose.Clone(), self._calc_command, prerequisites_of_calc=ticket)
        self._looked_port = self.DeclareVectorOutputPort("looked", 1, self._calc_looked, prerequisites_of_calc=ticket)

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def X_WG_command_output_port(self):
        return self._command_port

    def looked_output_port(self):
        return self._looked_port

    # Implementation.
    def _calc_command(self, context, output):
        output.set_value(RigidTransform(context.get_discrete_state(self._state).get_value()[:16].reshape(4, 4)))

    def _calc_looked(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[16:])

    def _hold(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        x[:16] = self._X_WG_port.Eval(context).GetAsMatrix4().ravel()
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        X_CO = self._X_CO_port.Eval(context).GetAsMatrix4()
        if context.get_time() <= self._look_until and self._valid_port.Eval(context)[0] > 0.5 \
                and np.isfinite(X_CO).all():
            X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
            x[:16] = relative_pose_goal(X_WG, self._X_GC, X_CO, self._X_COd).ravel()
            x[16] = 1.0
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
