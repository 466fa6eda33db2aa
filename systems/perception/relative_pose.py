"""RelativePose: one body's pose seen from a frame fixed on another body (ground truth for an analysis)."""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem


class RelativePose(LeafSystem):
    """X_CB = (X_WA X_AC)^-1 X_WB: body B seen from the frame C fixed at X_AC on body A.

    .. pydrake_system::

        name: RelativePose
        input_ports:
        - body_poses
        output_ports:
        - X_CB

    Stands in for a pose estimator when a loop is analysed on exact measurements (e.g. the target in an
    eye-in-hand camera). Direct feedthrough from the plant's ``body_poses``, no state.
    """

    def __init__(self, *, body_A: BodyIndex, X_AC: RigidTransform, body_B: BodyIndex):
        super().__init__()
        self._A, self._B, self._X_AC = int(body_A), int(body_B), RigidTransform(X_AC)
        self._body_poses_port = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._X_CB_port = self.DeclareAbstractOutputPort(
            "X_CB", lambda: AbstractValue.Make(RigidTransform()), self._calc)

    def body_poses_input_port(self):
        return self._body_poses_port

    def X_CB_output_port(self):
        return self._X_CB_port

    def _calc(self, context, output):
        poses = self._body_poses_port.Eval(context)
        output.set_value((poses[self._A] @ self._X_AC).inverse() @ poses[self._B])
