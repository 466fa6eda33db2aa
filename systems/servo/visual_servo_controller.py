"""VisualServoController: one LeafSystem that runs any servo law on its task, for an arm in twist mode."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from eyehand.vision.servo.laws import ServoError, camera_to_tool_twist, saturate_twist


class VisualServoController(LeafSystem):
    """Runs a servo law (a plain object of eyehand.vision.servo.laws: IbvsLaw, PbvsPiLaw, or your own) at the
    camera's period, after ViSP's vpServo: the law sees only its task, this system does the rest.

    .. pydrake_system::

        name: VisualServoController
        input_ports:
        - task
        - X_WG
        - active (switchable only)
        output_ports:
        - V_WG_command
        - error
        - converged
        - holding_still

    Frames: C the camera (at ``X_GC`` on the tool, as the controller believes), G the tool, W the world.
    ``task`` is the law's task (a PointTask or PoseTask from a goal system, e.g. PointGoal or PoseGoal), or None
    when the features or the estimate are missing; ``X_WG`` the tool's measured pose.

    Every ``period_s`` (at ``offset_s``): the law steps on the task, v_C = [v; w] of C in C, which is scaled to
    ``v_max`` and ``w_max`` keeping its direction and moved to the tool (seed 001 eq 12) as V_WG = [w; v] in W.
    Without a task, or on one the law cannot use (ServoError), the output is zero (the arm holds),
    ``holding_still`` is 1, ``converged`` 0, ``error`` keeps its last value and the law keeps what its ``hold``
    keeps of its memory; servoing resumes with the next task. ``error`` is the law's error (``law.error_size``
    values: normalised image coordinates for IbvsLaw, [m; rad] for PbvsPiLaw); ``converged`` the law's own test
    of it. With ``switchable`` an input ``active`` below 0.5 zeroes everything, the law's memory included
    (another controller drives the arm; the next servo starts afresh). Outputs are held between samples.

    The law: ``error_size``, ``state_size``, ``initial_state()``, ``hold(state)``, ``step(task, state, X_WC)`` ->
    (v_C, e, new state) with X_WC = X_WG X_GC the camera's pose as this system believes it (for a law that
    predicts the target's motion in W), ``converged(e)``; its state is part of this system's discrete state.
    """

    def __init__(self, law, *, X_GC: RigidTransform, period_s: float, offset_s: float = 0.0, v_max: float = 0.2,
                 w_max: float = 0.8, switchable: bool = False):
        super().__init__()
        for name, value in (("period_s", period_s), ("v_max", v_max), ("w_max", w_max)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0 (got {value})")
        self.law, self.period_s = law, period_s
        self._X_GC = X_GC.GetAsMatrix4()
        self._v_max, self._w_max = v_max, w_max
        self._task_port = self.DeclareAbstractInputPort("task", AbstractValue.Make(None))
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._active_port = self.DeclareVectorInputPort("active", 1) if switchable else None
        # The discrete state: [V_WG_command (6); error; converged; holding_still; the law's state], as slices.
        sizes = (("V", 6), ("error", law.error_size), ("converged", 1), ("holding_still", 1), ("law", law.state_size))
        ends = np.cumsum([size for _, size in sizes])
        self._layout = {name: slice(int(end - size), int(end)) for (name, size), end in zip(sizes, ends, strict=True)}
        self._x0 = np.zeros(int(ends[-1]))
        self._x0[self._layout["law"]] = law.initial_state()
        self._state = self.DeclareDiscreteState(self._x0)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self._ports = {name: self.DeclareVectorOutputPort(name, size, self._slice(name), prerequisites_of_calc=ticket)
                       for name, size in (("V_WG_command", 6), ("error", law.error_size), ("converged", 1),
                                          ("holding_still", 1))}

    def task_input_port(self):
        return self._task_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def active_input_port(self):
        if self._active_port is None:
            raise RuntimeError("active: this VisualServoController was made without switchable")
        return self._active_port

    def V_WG_command_output_port(self):
        return self._ports["V_WG_command"]

    def error_output_port(self):
        return self._ports["error"]

    def converged_output_port(self):
        return self._ports["converged"]

    def holding_still_output_port(self):
        return self._ports["holding_still"]

    def _slice(self, name):
        key = "V" if name == "V_WG_command" else name

        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[self._layout[key]])

        return calc

    def _update(self, context, discrete_state):
        L = self._layout
        x = context.get_discrete_state(self._state).get_value().copy()
        if self._active_port is not None and self._active_port.Eval(context)[0] < 0.5:
            discrete_state.get_mutable_vector(self._state).SetFromVector(self._x0)  # off: the next servo starts afresh
            return
        task = self._task_port.Eval(context)
        X_WG = self._X_WG_port.Eval(context).GetAsMatrix4()
        X_WC = X_WG @ self._X_GC
        step = None
        if task is not None:
            try:
                step = self.law.step(task, x[L["law"]], X_WC)
            except ServoError:
                step = None  # a degenerate view (a point behind the camera, a singular pose): hold
        if step is None:
            x[L["V"]], x[L["converged"]], x[L["holding_still"]] = 0.0, 0.0, 1.0
            x[L["law"]] = self.law.hold(x[L["law"]])
        else:
            v_C, e, law_state = step
            v_C = saturate_twist(v_C, self._v_max, self._w_max)
            # The tool's twist from the camera's (seed 001 eq 12): same body, shifted from C to G.
            x[L["V"]] = camera_to_tool_twist(v_C, X_WC[:3, :3], X_WG[:3, 3] - X_WC[:3, 3])
            x[L["error"]], x[L["law"]] = e, law_state
            x[L["converged"]], x[L["holding_still"]] = float(self.law.converged(e)), 0.0
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
