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
        - X_WG
        - X_CO_desired (goal_input only)
        output_ports:
        - task

    ``X_CO_hat`` is the target's estimated pose in the camera C and ``valid`` its flag (a pose estimator's);
    ``X_WG`` the tool's measured pose, through which the camera's pose X_WC = X_WG X_GC (the believed hand-eye
    relation ``X_GC``) enters the task for a law that predicts the target's motion in W. The desired pose is
    ``X_CO_desired``, or with ``goal_input`` the input of that name (a goal measured in the same images, as the
    shell's holes give it). ``task`` is a PoseTask, or None while the estimate is invalid or not finite.
    """

    def __init__(self, *, X_CO_desired: RigidTransform, X_GC: RigidTransform, goal_input: bool = False):
        super().__init__()
        self._X_COd = X_CO_desired.GetAsMatrix4()
        self._X_GC = X_GC.GetAsMatrix4()
        pose = AbstractValue.Make(RigidTransform())
        self._X_CO_port = self.DeclareAbstractInputPort("X_CO_hat", pose)
        self._valid_port = self.DeclareVectorInputPort("valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", pose)
        self._X_COd_port = (self.DeclareAbstractInputPort("X_CO_desired", AbstractValue.Make(X_CO_desired))
                            if goal_input else None)
        self._task_port = self.DeclareAbstractOutputPort("task", lambda: AbstractValue.Make(None), self._calc_task)

    def X_CO_hat_input_port(self):
        return self._X_CO_port

    def valid_input_port(self):
        return self._valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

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
        X_WC = self._X_WG_port.Eval(context).GetAsMatrix4() @ self._X_GC
        output.set_value(PoseTask(X_CO, X_COd, X_WC))
