"""ServoInputs: the inputs every visual servo that carries the shell reads, and their accessors (a mixin)."""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform


class ServoInputs:
    """A mixin of a LeafSystem: ``X_LS_hat`` and ``shell_valid`` (the shell's outline pose in the left camera
    and whether it holds), ``X_WG`` (the tool's pose) and ``enable`` (the Supervisor's servo_enable), declared in
    that order by :meth:`_declare_servo_inputs`. Used by IbvsController, IbvsEyeInHandController and
    SightPoseEstimator."""

    def _declare_servo_inputs(self) -> None:
        self._X_LS_port = self.DeclareAbstractInputPort("X_LS_hat", AbstractValue.Make(RigidTransform()))
        self._shell_valid_port = self.DeclareVectorInputPort("shell_valid", 1)
        self._X_WG_port = self.DeclareAbstractInputPort("X_WG", AbstractValue.Make(RigidTransform()))
        self._enable_port = self.DeclareVectorInputPort("enable", 1)

    def X_LS_hat_input_port(self):
        return self._X_LS_port

    def shell_valid_input_port(self):
        return self._shell_valid_port

    def X_WG_input_port(self):
        return self._X_WG_port

    def enable_input_port(self):
        return self._enable_port
