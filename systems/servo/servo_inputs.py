"""ServoInputs: the inputs every visual servo that carries the shell reads, and their accessors (a mixin); the
servo modes the Supervisor sends them; the layout of a servo's discrete state."""

import enum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform


class ServoMode(enum.IntEnum):
    """The values of the Supervisor's ``servo_enable`` output, each servo's ``enable`` input."""

    OFF = 0
    PLACE = 1  # the closed-loop place's servo (the align phase)
    PICK = 2  # the closed-loop pick's servo (the approach phase)
    PROBE = 3  # the place's probe: the tool goes straight down under pose control, the servo watching
    PICK_PROBE = 4  # the pick's probe, likewise


def state_layout(fields) -> tuple[dict, int]:
    """The layout of a servo's discrete state from its (name, size) fields, in order: {name: index (size 1) or
    slice}, and the total size."""
    offsets = np.cumsum([0] + [size for _, size in fields])
    layout = {name: (int(start) if size == 1 else slice(int(start), int(start) + size))
              for (name, size), start in zip(fields, offsets[:-1], strict=True)}
    return layout, int(offsets[-1])


def set_fields(x: np.ndarray, layout: dict, keys, values) -> None:
    """Writes ``values`` into the fields ``keys`` of the state vector ``x`` laid out by :func:`state_layout`."""
    for key, value in zip(keys, values, strict=True):
        value = np.ravel(value)
        x[layout[key]] = value if isinstance(layout[key], slice) else value.item()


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
