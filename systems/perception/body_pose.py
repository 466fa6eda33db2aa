"""BodyPose: picks one body's pose out of the plant's body poses (ground truth for a controller)."""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem


class BodyPose(LeafSystem):
    """The pose X_WB of one body B in the world W, from the plant's ``body_poses`` output.

    .. pydrake_system::

        name: BodyPose
        input_ports:
        - body_poses
        output_ports:
        - X_WB

    Stands in for a pose estimator when a scenario runs on ground truth. Direct feedthrough, no state.
    """

    def __init__(self, body_index: BodyIndex):
        super().__init__()
        self._body_index = int(body_index)
        self._body_poses_port = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._X_WB_port = self.DeclareAbstractOutputPort(
            "X_WB", lambda: AbstractValue.Make(RigidTransform()), self._calc)

    def body_poses_input_port(self):
        return self._body_poses_port

    def X_WB_output_port(self):
        return self._X_WB_port

    def _calc(self, context, output):
        output.set_value(self._body_poses_port.Eval(context)[self._body_index])
