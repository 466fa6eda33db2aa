"""InnerLoop: resolved motion rate control in continuous time, then computed-torque joint control."""

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from eyehand.vision.servo.resolved_rate import pose_error_twist, resolved_rates


@dc.dataclass
class InnerLoopGains:
    """Gains and limits of the inner loop (SI units)."""

    kp: float = 900.0  # joint position gain of the computed-torque loop (1/s^2)
    kd: float = 60.0  # joint velocity gain (1/s); 2 sqrt(kp) is critical damping
    k_linear: float = 4.0  # pose mode: tool position error to linear velocity (1/s)
    k_angular: float = 4.0  # pose mode: tool rotation error to angular velocity (1/s)
    v_max: float = 0.25  # tool linear speed limit (m/s)
    w_max: float = 1.0  # tool angular speed limit (rad/s)
    damping: float = 1e-3  # minimum damped-least-squares damping (same units as J)
    singular_threshold: float = 0.04  # smallest singular value of J below which damping ramps up
    k_null: float = 2.0  # redundant arms: pull towards the nominal configuration in J's null space (1/s)
    limit_margin: float = 0.02  # no motion further into a joint position limit within this margin (rad)


class InnerLoop(LeafSystem):
    """Seed 001's resolved motion rate control, in continuous time, followed by joint torque control.

    .. pydrake_system::

        name: InnerLoop
        input_ports:
        - arm_state
        - X_WG_command (command "pose" or "switched")
        - V_WG_command (command "twist" or "switched")
        - twist_active (command "switched")
        output_ports:
        - arm_torque
        - X_WG
        - V_WG_reference

    Frames: W world (the arm base A is welded in it); G the tool frame (cup face).

    The commanded tool twist V_WG_command = [w; v] (rad/s, m/s, Drake order, expressed in W), or in "pose"
    mode the twist that drives G towards X_WG_command (saturated proportional law), or in "switched" mode the
    twist while ``twist_active`` is 1 and the pose law otherwise (a visual servo taking over from a
    supervisor's pose commands), is turned into joint rates
    qdot_ref = J_G^+ V (damped least squares near singularities; for a redundant arm plus a null-space pull
    towards ``q_nominal``), limited at joint position limits and scaled to respect the velocity limits. The
    joint reference q_ref integrates qdot_ref: it is this system's continuous state, and the system has no
    periodic event of its own. Joint torques follow from computed torque with gravity compensation,
    tau = M(q) [kp (q_ref - q) + kd (qdot_ref - v)] + C(q, v) v - tau_g(q), clipped to the effort limits.

    ``arm_state`` is [q (rad); v (rad/s)] of the arm; ``arm_torque`` (N m) goes to the plant's actuation; ``X_WG``
    is the measured tool pose and ``V_WG_reference`` the twist being executed ([w; v], rad/s and m/s).
    """

    def __init__(self, control_plant: MultibodyPlant, *, q_nominal, command: str = "pose",
                 tool_frame: str = "G", gains: InnerLoopGains | None = None):
        super().__init__()
        if command not in ("pose", "twist", "switched"):
            raise ValueError(f"command: must be 'pose', 'twist' or 'switched' (got {command!r})")
        self._plant = control_plant
        # Two scratch contexts, so that neither is rewritten back and forth within a step: one at the reference
        # q_ref (velocities zero) for the rates, one at the measured state (q, v) for the torque and X_WG. Each
        # is written only when its values change (a write invalidates the plant's kinematics caches); the values
        # last written are kept as bytes, an exact comparison that costs less than numpy's.
        self._ref_context = control_plant.CreateDefaultContext()
        self._state_context = control_plant.CreateDefaultContext()
        self._ref_q = self._state_q = self._state_v = b""
        self._p_GoGo_G = np.zeros(3)
        self._G = control_plant.GetFrameByName(tool_frame)
        self._W = control_plant.world_frame()
        self.gains = gains or InnerLoopGains()
        self.command = command
        n = control_plant.num_positions()
        self._n = n
        self._q_nominal = np.asarray(q_nominal, float)
        if self._q_nominal.shape != (n,):
            raise ValueError(f"q_nominal: expected {n} joint angles (got shape {self._q_nominal.shape})")
        self._q_lower = control_plant.GetPositionLowerLimits()
        self._q_upper = control_plant.GetPositionUpperLimits()
        self._v_max = control_plant.GetVelocityUpperLimits()
        self._tau_max = control_plant.GetEffortUpperLimits()
        self._forces = MultibodyForces(control_plant)

        self._arm_state_port = self.DeclareVectorInputPort("arm_state", 2 * n)
        self._pose_port = self._twist_port = self._active_port = None
        if command in ("pose", "switched"):
            self._pose_port = self.DeclareAbstractInputPort("X_WG_command", AbstractValue.Make(RigidTransform()))
        if command in ("twist", "switched"):
            self._twist_port = self.DeclareVectorInputPort("V_WG_command", 6)
        if command == "switched":
            self._active_port = self.DeclareVectorInputPort("twist_active", 1)
        command_tickets = {self.input_port_ticket(port.get_index())
                           for port in (self._pose_port, self._twist_port, self._active_port) if port is not None}
        self.DeclareContinuousState(BasicVector(self._q_nominal))  # q_ref starts at q_nominal
        # [qdot_ref; V] computed once per (q_ref, command) and shared by the derivatives and the torque.
        self._rates_cache = self.DeclareCacheEntry(
            "reference rates", ValueProducer(lambda: AbstractValue.Make(np.zeros(n + 6)), self._calc_rates),
            {self.xc_ticket()} | command_tickets)
        self._arm_torque_port = self.DeclareVectorOutputPort("arm_torque", n, self._calc_torque)
        self._X_WG_port = self.DeclareAbstractOutputPort(
            "X_WG", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WG,
            prerequisites_of_calc={self.input_port_ticket(self._arm_state_port.get_index())})
        self._V_WG_port = self.DeclareVectorOutputPort("V_WG_reference", 6, self._calc_V_WG_reference)

    def arm_state_input_port(self):
        return self._arm_state_port

    def X_WG_command_input_port(self):
        if self._pose_port is None:
            raise RuntimeError("X_WG_command: this InnerLoop takes a twist command (command='twist')")
        return self._pose_port

    def V_WG_command_input_port(self):
        if self._twist_port is None:
            raise RuntimeError("V_WG_command: this InnerLoop takes a pose command (command='pose')")
        return self._twist_port

    def twist_active_input_port(self):
        if self._active_port is None:
            raise RuntimeError(f"twist_active: only a 'switched' InnerLoop has it (command={self.command!r})")
        return self._active_port

    def arm_torque_output_port(self):
        return self._arm_torque_port

    def X_WG_output_port(self):
        return self._X_WG_port

    def V_WG_reference_output_port(self):
        return self._V_WG_port

    def set_reference(self, context, q) -> None:
        """Sets the joint reference q_ref (rad), e.g. to the plant's initial configuration."""
        context.get_mutable_continuous_state_vector().SetFromVector(np.asarray(q, float))

    # Implementation.
    def _set_reference(self, q_ref):
        if q_ref.tobytes() != self._ref_q:
            self._plant.SetPositions(self._ref_context, q_ref)
            self._ref_q = q_ref.tobytes()

    def _set_state(self, q, v=None):
        """Writes the measured q (and v, when given) into the state context if they changed."""
        if q.tobytes() != self._state_q:
            self._plant.SetPositions(self._state_context, q)
            self._state_q = q.tobytes()
        if v is not None and v.tobytes() != self._state_v:
            self._plant.SetVelocities(self._state_context, v)
            self._state_v = v.tobytes()

    def _reference(self, context):
        return context.get_continuous_state_vector().CopyToVector()

    def _calc_rates(self, context, value):
        """[qdot_ref (rad/s); V (Drake order, rad/s and m/s)] at the reference configuration."""
        q_ref = self._reference(context)
        self._set_reference(q_ref)
        g = self.gains
        twist = self.command == "twist" or (self.command == "switched" and self._active_port.Eval(context)[0] > 0.5)
        if twist:
            V = self._twist_port.Eval(context)
        else:
            X_WG = self._G.CalcPoseInWorld(self._ref_context).GetAsMatrix4()
            X_WGd = self._pose_port.Eval(context).GetAsMatrix4()
            V = pose_error_twist(X_WG, X_WGd, k_angular=g.k_angular, k_linear=g.k_linear,
                                 w_max=g.w_max, v_max=g.v_max)
        J = self._plant.CalcJacobianSpatialVelocity(
            self._ref_context, JacobianWrtVariable.kV, self._G, self._p_GoGo_G, self._W, self._W)
        qdot = resolved_rates(J, V, q_ref, self._q_nominal, self._q_lower, self._q_upper, self._v_max,
                              damping=g.damping, manipulability_threshold=g.singular_threshold, k_null=g.k_null,
                              margin=g.limit_margin)
        value.set_value(np.concatenate([qdot, V]))

    def _rates(self, context) -> np.ndarray:
        return self._rates_cache.Eval(context)

    def DoCalcTimeDerivatives(self, context, derivatives):
        derivatives.get_mutable_vector().SetFromVector(self._rates(context)[: self._n])

    def _calc_torque(self, context, output: BasicVector):
        x = self._arm_state_port.Eval(context)
        q, v = x[: self._n], x[self._n:]
        q_ref = self._reference(context)
        qdot_ref = self._rates(context)[: self._n]
        g = self.gains
        vdot = g.kp * (q_ref - q) + g.kd * (qdot_ref - v)
        self._set_state(q, v)
        self._plant.CalcForceElementsContribution(self._state_context, self._forces)  # gravity and the rest
        tau = self._plant.CalcInverseDynamics(self._state_context, vdot, self._forces)
        output.SetFromVector(np.clip(tau, -self._tau_max, self._tau_max))

    def _calc_X_WG(self, context, output):
        self._set_state(self._arm_state_port.Eval(context)[: self._n])  # the pose needs q only
        output.set_value(self._G.CalcPoseInWorld(self._state_context))

    def _calc_V_WG_reference(self, context, output: BasicVector):
        output.SetFromVector(self._rates(context)[self._n:])
