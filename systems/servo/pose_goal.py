"""PoseGoal: a target's estimated pose in the camera, made the PBVS law's task (a PoseTask)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from eyehand.vision.servo.laws import PoseTask


class PoseGoal(LeafSystem):
    """The task of a position-based servo: the target's pose in the camera and where it must be.

    .. pydrake_system::

        name: PoseGoal
        input_ports:
        - X_CO_hat
        - valid
        - X_CO_desired (goal_input only)
        output_ports:
        - task

    ``X_CO_hat`` is the target's estimated pose in the camera C and ``valid`` its flag (a pose estimator's). The
    desired pose is ``X_CO_desired``, or with ``goal_input`` the input of that name (a goal measured in the same
    images, as the shell's holes give it). ``task`` is a PoseTask, or None while the estimate is invalid or not
    finite.
    """

    def __init__(self, *, X_CO_desired: RigidTransform, goal_input: bool = False):
        super().__init__()
        self._X_COd = X_CO_desired.GetAsMatrix4()
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", AbstractValue.Make(RigidTransform()))
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._X_COd_port = (self.DeclareAbstractInputPort("X_CO_desired", AbstractValue.Make(X_CO_desired))
                            if goal_input else None)
        self._task_port = self.DeclareAbstractOutputPort("task", lambda: AbstractValue.Make(None), self._calc_task)

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def X_CO_desired_input_port(self):
        if self._X_COd_port is None:
            raise RuntimeError("X_CO_desired: this PoseGoal was made without goal_input")
        return self._X_COd_port

    def task_output_port(self):
        return self._task_port

    def _calc_task(self, context, output):
        X_CO = self._X_CO_port.Eval(context).GetAsMatrix4()
        if self._valid_port.Eval(context)[0] < 0.5 or not np.isfinite(X_CO).all():
            output.set_value(None)
            return
        X_COd = self._X_COd if self._X_COd_port is None else self._X_COd_port.Eval(context).GetAsMatrix4()
        output.set_value(PoseTask(X_CO, X_COd))
