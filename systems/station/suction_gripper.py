"""SuctionGripper: a vacuum cup's pull on a flat part, from the cup-to-part gap and tilt."""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, LeafSystem


@dc.dataclass
class SuctionParams:
    """Physical parameters of the vacuum cup (SI units unless the name says otherwise)."""

    vacuum_pressure: float = 60e3  # pressure difference across the sealed cup (Pa); -0.6 bar is typical
    cup_radius: float = 0.012  # effective radius of the cup lip (m)
    gap_range: float = 0.004  # gap at which the pull has fallen to zero (m)
    max_tilt_deg: float = 20.0  # tilt between cup axis and part normal at which the pull has fallen to zero (deg)
    max_force: float = 20.0  # holding force limit of the cup and its vacuum generator (N)
    seal_gap: float = 0.0005  # gaps below this count as sealed (m)
    seal_tilt_deg: float = 5.0  # tilts below this count as sealed (deg)


@dc.dataclass(frozen=True)
class SuctionTarget:
    """A part the cup can hold: its body index and the half sizes (m) of its top face (the body frame's
    origin is the face centre, +z out of the face)."""

    body_index: BodyIndex
    half_x: float
    half_y: float


def suction_pull(gap: float, tilt: float, lateral_ok: bool, params: SuctionParams) -> float:
    """The pull (N) of a cup that is on: vacuum pressure times cup area, falling off with gap and tilt.

    The pull is pressure x area when the lip touches (gap <= 0) and falls quadratically to zero at
    ``gap_range``; it falls linearly in cos(tilt) to zero at ``max_tilt_deg``; it is capped at ``max_force``;
    and it is zero when the cup's centre is not over the part's face (the lip would leak).
    """
    if not lateral_ok or gap >= params.gap_range:
        return 0.0
    f_gap = 1.0 if gap <= 0 else (1.0 - gap / params.gap_range) ** 2
    cos_max = np.cos(np.radians(params.max_tilt_deg))
    f_tilt = max(0.0, (np.cos(tilt) - cos_max) / (1.0 - cos_max))
    area = np.pi * params.cup_radius**2
    return float(min(params.max_force, params.vacuum_pressure * area * f_gap * f_tilt))


class SuctionGripper(LeafSystem):
    """A vacuum cup on the tool: pulls the part under it when suction is on.

    .. pydrake_system::

        name: SuctionGripper
        input_ports:
        - suction_command
        - body_poses
        output_ports:
        - spatial_forces
        - status

    Frames: W world; G the cup face on the cup body (+z out of the face, towards the part); F the top-face
    frame of a candidate part (its body frame: origin at the face centre, +z out of the face).

    ``suction_command`` (1-vector) is on when > 0.5. The gap is the height of G's origin above the face of F
    (m), the tilt the angle between -z_G and z_F (rad). Among the candidate parts the one with the smallest
    gap whose face lies under the cup is pulled with :func:`suction_pull`, along the cup axis towards the cup,
    at the point of the face under the cup centre; the opposite force acts on the cup body. The model has no
    memory: the vacuum builds and vanishes with the geometry and the command.

    ``spatial_forces`` (list of ExternallyAppliedSpatialForce) goes to the plant's applied_spatial_force input.
    ``status`` is [sealed (0 or 1), gap (m), pull (N), tilt (rad), index of the part pulled or -1]. With
    ``apply_forces=False`` (the weld mode, where a weld constraint holds the part) the status is computed the
    same and no force is output. ``vacuum_drop`` = (start_s, end_s, fraction) injects a fault: between those
    times the vacuum pressure, and so the pull, is that fraction of its nominal value.
    """

    def __init__(self, *, cup_body_index: BodyIndex, X_BG: RigidTransform, targets: list[SuctionTarget],
                 params: SuctionParams, apply_forces: bool = True,
                 vacuum_drop: tuple[float, float, float] | None = None):
        super().__init__()
        if vacuum_drop is not None and not (0 <= vacuum_drop[0] <= vacuum_drop[1] and 0 <= vacuum_drop[2] < 1):
            raise ValueError(f"vacuum_drop: expected (start_s <= end_s, fraction in [0, 1)) (got {vacuum_drop})")
        self._vacuum_drop = vacuum_drop
        self._cup = cup_body_index
        self._X_BG_matrix = X_BG.GetAsMatrix4()
        self._seal_tilt = np.radians(params.seal_tilt_deg)
        self._targets = list(targets)
        self.params = params
        self._apply_forces = apply_forces
        self._command_port = self.DeclareVectorInputPort("suction_command", 1)
        self._body_poses_port = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self._forces_port = self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc_forces)
        self._status_port = self.DeclareVectorOutputPort("status", 5, self._calc_status)

    def suction_command_input_port(self):
        return self._command_port

    def body_poses_input_port(self):
        return self._body_poses_port

    def spatial_forces_output_port(self):
        return self._forces_port

    def status_output_port(self):
        return self._status_port

    def evaluate(self, context):
        """(sealed, gap m, pull N, tilt rad, target k or -1, (X_WF, X_WG, p_WQ) as arrays or None)."""
        on = self._command_port.Eval(context)[0] > 0.5
        poses = self._body_poses_port.Eval(context)
        X_WG = poses[int(self._cup)].GetAsMatrix4() @ self._X_BG_matrix
        p = self.params
        best = (False, np.inf, 0.0, np.pi, -1, None)
        for k, target in enumerate(self._targets):
            X_WF = poses[int(target.body_index)].GetAsMatrix4()
            R_WF = X_WF[:3, :3]
            p_FG = R_WF.T @ (X_WG[:3, 3] - X_WF[:3, 3])
            gap = float(p_FG[2])
            lateral_ok = abs(p_FG[0]) <= target.half_x - p.cup_radius and abs(p_FG[1]) <= target.half_y - p.cup_radius
            if not lateral_ok or gap >= best[1] or gap < -p.gap_range:
                continue
            tilt = float(np.arccos(min(1.0, max(-1.0, -(R_WF[:, 2] @ X_WG[:3, 2])))))
            pull = suction_pull(gap, tilt, lateral_ok, p) * self._vacuum(context) if on else 0.0
            sealed = on and gap < p.seal_gap and tilt < self._seal_tilt
            p_WQ = X_WF[:3, 3] + R_WF[:, :2] @ p_FG[:2]  # the face point under the cup centre
            best = (sealed, gap, pull, tilt, k, (X_WF, X_WG, p_WQ))
        return best

    def _vacuum(self, context) -> float:
        """The share of the vacuum pressure the generator gives now (1 but in a ``vacuum_drop``)."""
        d = self._vacuum_drop
        return d[2] if d is not None and d[0] <= context.get_time() < d[1] else 1.0

    def _calc_status(self, context, output: BasicVector):
        sealed, gap, pull, tilt, k, _ = self.evaluate(context)
        output.SetFromVector([float(sealed), gap if np.isfinite(gap) else self.params.gap_range, pull, tilt, k])

    def _calc_forces(self, context, output):
        forces = []
        if self._apply_forces and self._command_port.Eval(context)[0] > 0.5:
            _, _, pull, _, k, data = self.evaluate(context)
            if pull > 0:
                X_WF, X_WG, p_WQ = data
                f_W = -pull * X_WG[:3, 2]  # on the part: along the cup axis, towards the cup
                X_WC = self._body_poses_port.Eval(context)[int(self._cup)].GetAsMatrix4()
                on_part = ExternallyAppliedSpatialForce()
                on_part.body_index = self._targets[k].body_index
                on_part.p_BoBq_B = X_WF[:3, :3].T @ (p_WQ - X_WF[:3, 3])
                on_part.F_Bq_W = SpatialForce(np.zeros(3), f_W)
                on_cup = ExternallyAppliedSpatialForce()
                on_cup.body_index = self._cup
                on_cup.p_BoBq_B = X_WC[:3, :3].T @ (p_WQ - X_WC[:3, 3])
                on_cup.F_Bq_W = SpatialForce(np.zeros(3), -f_W)
                forces = [on_part, on_cup]
        output.set_value(forces)
