"""InnerLoop: port contract, twist tracking, joint limits, continuous vs discrete plant; resolved-rate math."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from eyehand.diagrams.scenario import load_scenario
from eyehand.diagrams.station import add_arm_and_tool, make_arm_control_plant, solve_start_configuration
from eyehand.systems.station.inner_loop import InnerLoop
from eyehand.vision.se3 import rotation_log
from eyehand.vision.servo.resolved_rate import damped_pseudo_inverse, limit_joint_rates


def _arm_diagram(arm="arm6", *, time_step=0.001, command="twist", value=None):
    """The arm and cup alone (no contact) driven by an InnerLoop with a constant command."""
    scenario = load_scenario("arm6-eye-in-hand" if arm == "arm6" else "pa10-eye-in-hand-dots")
    control_plant = make_arm_control_plant(scenario)
    q0 = solve_start_configuration(scenario, control_plant)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step), builder)
    arm_instance, _ = add_arm_and_tool(plant, scenario)
    plant.Finalize()
    plant.SetDefaultPositions(arm_instance, q0)
    loop = builder.AddNamedSystem("inner_loop", InnerLoop(control_plant, q_nominal=q0, command=command))
    builder.Connect(plant.get_state_output_port(arm_instance), loop.arm_state_input_port())
    builder.Connect(loop.arm_torque_output_port(), plant.get_actuation_input_port(arm_instance))
    if command == "twist":
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), loop.V_WG_command_input_port())
    else:
        from pydrake.common.value import AbstractValue

        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(value)))
        builder.Connect(source.get_output_port(), loop.X_WG_command_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    if time_step > 0:
        ResetIntegratorFromFlags(simulator, "explicit_euler", time_step)
    else:
        simulator.get_mutable_integrator().set_target_accuracy(1e-6)
    simulator.Initialize()
    return diagram, simulator, loop, q0


def _X_WG(diagram, simulator, loop):
    # A copy: Eval returns the cached value, which the next step overwrites.
    return RigidTransform(loop.X_WG_output_port().Eval(loop.GetMyContextFromRoot(simulator.get_context())))


def test_port_contract_and_no_periodic_event():
    diagram, simulator, loop, q0 = _arm_diagram(value=np.zeros(6))
    assert [loop.get_input_port(i).get_name() for i in range(loop.num_input_ports())] == [
        "arm_state", "V_WG_command"]
    assert [loop.get_output_port(i).get_name() for i in range(loop.num_output_ports())] == [
        "arm_torque", "X_WG", "V_WG_reference"]
    context = loop.CreateDefaultContext()
    assert context.num_continuous_states() == 6 and context.num_discrete_state_groups() == 0
    assert loop.GetUniquePeriodicDiscreteUpdateAttribute() is None
    np.testing.assert_allclose(context.get_continuous_state_vector().CopyToVector(), q0)
    with pytest.raises(RuntimeError, match="X_WG_command"):
        loop.X_WG_command_input_port()


@pytest.mark.parametrize("arm", ["arm6", "pa10"])
def test_tracks_a_commanded_twist(arm):
    # 5 cm/s along x and 0.2 rad/s about z (Drake order [w; v], in W) for 0.4 s. After the 0.1 s transient the
    # tool's displacement over 0.3 s matches the command within 0.5 mm and 0.005 rad (computed torque on an
    # exact model; the residual is the explicit-Euler integration of the reference and the 1 ms hold).
    V = np.array([0, 0, 0.2, 0.05, 0, 0])
    diagram, simulator, loop, _ = _arm_diagram(arm, value=V)
    simulator.AdvanceTo(0.1)
    X1 = _X_WG(diagram, simulator, loop)
    simulator.AdvanceTo(0.4)
    X2 = _X_WG(diagram, simulator, loop)
    np.testing.assert_allclose(X2.translation() - X1.translation(), 0.3 * V[3:], atol=5e-4)
    w = rotation_log((X2.rotation() @ X1.rotation().inverse()).matrix())
    np.testing.assert_allclose(w, 0.3 * V[:3], atol=5e-3)


def test_stops_at_joint_limits():
    # Spinning about the tool axis at 1 rad/s for 7 s asks the last joint for 7 rad, beyond its 2 pi limit:
    # it stops within the 0.02 rad margin (plus 1 mrad of tracking error), and never passes the limit.
    diagram, simulator, loop, q0 = _arm_diagram(value=np.zeros(6))
    X_WG0 = _X_WG(diagram, simulator, loop)
    axis_W = X_WG0.rotation().col(2)
    source = next(s for s in diagram.GetSystems() if isinstance(s, ConstantVectorSource))
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(simulator.get_mutable_context())).set_value(
        np.concatenate([axis_W * 1.0, np.zeros(3)]))
    plant = diagram.GetSubsystemByName("plant")
    upper, lower = plant.GetPositionUpperLimits(), plant.GetPositionLowerLimits()
    worst = -np.inf
    for t in np.arange(0.5, 7.01, 0.5):
        simulator.AdvanceTo(t)
        q = plant.GetPositions(plant.GetMyContextFromRoot(simulator.get_context()))
        worst = max(worst, np.max(q - upper), np.max(lower - q))
    assert worst < 0.0
    assert min(upper[5] - q[5], q[5] - lower[5]) < 0.021  # the last joint went to its limit and stopped there


def test_continuous_plant_matches_discrete():
    # A contact-free pose move of 8 cm and 20 deg: the continuous plant (time_step 0, error-controlled RK3) and
    # the 1 ms discrete plant end within 0.1 mm and 0.05 deg of each other (and of the goal) after 2.5 s
    # (the pose law converges as exp(-4 t) once the speed limit no longer binds).
    scenario = load_scenario("arm6-eye-in-hand")
    X_WG0 = scenario.X_WG_start.GetDeterministicValue()
    goal = RigidTransform(RotationMatrix.MakeZRotation(np.radians(20)) @ X_WG0.rotation(),
                          X_WG0.translation() + [0.05, 0.05, -0.04])
    ends = []
    for time_step in (0.0, 0.001):
        diagram, simulator, loop, _ = _arm_diagram(time_step=time_step, command="pose", value=goal)
        simulator.AdvanceTo(2.5)
        ends.append(_X_WG(diagram, simulator, loop))
    for X in ends:
        assert np.linalg.norm(X.translation() - goal.translation()) < 1e-4
    assert np.linalg.norm(ends[0].translation() - ends[1].translation()) < 1e-4
    w = rotation_log((ends[0].rotation() @ ends[1].rotation().inverse()).matrix())
    assert np.degrees(np.linalg.norm(w)) < 0.05


def test_rotation_log_against_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    vectors = [rng.normal(size=3) for _ in range(50)]
    vectors += [np.array([np.pi - 1e-6, 0, 0]), np.array([0, 1e-9, 0]), np.array([0, 0, np.pi])]
    for v in vectors:
        v = v if np.linalg.norm(v) <= np.pi else v / np.linalg.norm(v) * (np.linalg.norm(v) % np.pi)
        R = Rotation.from_rotvec(v).as_matrix()
        # Exact to 1e-7 rad; at exactly pi the sign of the axis is arbitrary.
        got = rotation_log(R)
        assert np.allclose(got, v, atol=1e-7) or np.isclose(np.linalg.norm(v), np.pi)


def test_damped_inverse_is_the_pseudo_inverse_away_from_singularities_and_bounded_near_them():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(6, 7))
    np.testing.assert_allclose(damped_pseudo_inverse(J, 1e-9), np.linalg.pinv(J), atol=1e-7)
    J[5] = J[4] * (1 + 1e-12)  # rank deficient
    assert np.abs(damped_pseudo_inverse(J, 1e-3, manipulability_threshold=0.05)).max() < 100


def test_joint_rate_limits_keep_direction():
    qdot = limit_joint_rates(np.array([4.0, -2.0]), np.zeros(2), -np.ones(2), np.ones(2), np.array([2.0, 2.0]))
    np.testing.assert_allclose(qdot, [2.0, -1.0])
    blocked = limit_joint_rates(np.array([1.0, 1.0]), np.array([0.99, 0.0]), -np.ones(2), np.ones(2), np.full(2, 5.0))
    np.testing.assert_allclose(blocked, [0.0, 1.0])


def _reference_rates_and_torque(plant, loop, q_ref, q, v, V=None, X_WGd=None):
    """The inner loop's law written out again with a fresh plant context and independent pieces where they exist
    (numpy's SVD, scipy's rotation vector); the torque is Drake's inverse dynamics with the force elements
    (gravity, joint damping), as the loop's, but from that fresh context."""
    from scipy.spatial.transform import Rotation

    g, n = loop.gains, plant.num_positions()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q_ref)
    G, W = plant.GetFrameByName("G"), plant.world_frame()
    if V is None:
        X_WG = G.CalcPoseInWorld(context)
        w = g.k_angular * Rotation.from_matrix((X_WGd.rotation() @ X_WG.rotation().inverse()).matrix()).as_rotvec()
        v_lin = g.k_linear * (X_WGd.translation() - X_WG.translation())
        V = np.concatenate([w * min(1, g.w_max / np.linalg.norm(w)), v_lin * min(1, g.v_max / np.linalg.norm(v_lin))])
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, G, np.zeros(3), W, W)
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    lam = g.damping
    if sigma[-1] < g.singular_threshold:
        lam = max(lam, g.singular_threshold * np.sqrt(1 - (sigma[-1] / g.singular_threshold) ** 2))
    J_pinv = (Vt.T * (sigma / (sigma**2 + lam**2))) @ U.T
    qdot = J_pinv @ V + (np.eye(n) - J_pinv @ J) @ (g.k_null * (loop._q_nominal - q_ref)) * (n > 6)
    qdot = limit_joint_rates(qdot, q_ref, plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(),
                             plant.GetVelocityUpperLimits(), margin=g.limit_margin)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    vdot = g.kp * (q_ref - q) + g.kd * (qdot - v)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)
    tau = plant.CalcInverseDynamics(context, vdot, forces)
    tau = np.clip(tau, -plant.GetEffortUpperLimits(), plant.GetEffortUpperLimits())
    return qdot, V, tau, G.CalcPoseInWorld(context)


@pytest.mark.parametrize("arm, command", [("arm6", "pose"), ("arm6", "twist"), ("pa10", "pose")])
def test_rates_torque_and_pose_equal_the_law_on_random_states(arm, command):
    # The loop keeps two scratch plant contexts and writes them only when q_ref, q or v change; evaluated in
    # the order a simulation does (pose, torque, derivatives), with values that repeat and values that change
    # one at a time, it must give the law's numbers as a fresh computation does. 1e-9 (relative, and absolute in
    # N m, rad/s and m) is round-off: the two sides use different LAPACK routes and summation orders.
    from pydrake.common.value import AbstractValue

    scenario = load_scenario("arm6-eye-in-hand" if arm == "arm6" else "pa10-eye-in-hand-dots")
    plant = make_arm_control_plant(scenario)
    q0 = solve_start_configuration(scenario, plant)
    loop = InnerLoop(plant, q_nominal=q0, command=command)
    context = loop.CreateDefaultContext()
    derivatives = loop.AllocateTimeDerivatives()
    rng = np.random.default_rng(7)
    X_WG0 = scenario.X_WG_start.GetDeterministicValue()
    q_ref, q, v = q0, q0, np.zeros(len(q0))
    for k in range(24):
        change = k % 4  # 0: everything, 1: v only, 2: q_ref only, 3: nothing
        if change == 0:
            q = q0 + rng.uniform(-0.2, 0.2, len(q0))
        if change in (0, 1):
            v = rng.uniform(-0.5, 0.5, len(q0))
        if change in (0, 2):
            q_ref = q + rng.uniform(-0.01, 0.01, len(q0))
        if command == "twist":
            V, X_WGd = rng.uniform(-0.2, 0.2, 6), None
            loop.V_WG_command_input_port().FixValue(context, V)
        else:
            V, X_WGd = None, RigidTransform(RotationMatrix.MakeZRotation(rng.uniform(-0.5, 0.5)) @ X_WG0.rotation(),
                                            X_WG0.translation() + rng.uniform(-0.1, 0.1, 3))
            loop.X_WG_command_input_port().FixValue(context, AbstractValue.Make(X_WGd))
        loop.set_reference(context, q_ref)
        loop.arm_state_input_port().FixValue(context, np.concatenate([q, v]))
        qdot_expected, V_expected, tau_expected, X_WG_expected = _reference_rates_and_torque(
            plant, loop, q_ref, q, v, V, X_WGd)
        X_WG = loop.X_WG_output_port().Eval(context)
        tau = loop.arm_torque_output_port().Eval(context)
        loop.CalcTimeDerivatives(context, derivatives)
        np.testing.assert_allclose(X_WG.GetAsMatrix4(), X_WG_expected.GetAsMatrix4(), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(tau, tau_expected, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(derivatives.CopyToVector(), qdot_expected, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(loop.V_WG_reference_output_port().Eval(context), V_expected, rtol=1e-9, atol=1e-9)
