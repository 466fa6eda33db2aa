"""Tests for the SDFormat models in models/ (arms, suction cup, parts, table).

Every model is parsed with strict parsing (Drake parser warnings become
errors) through the ``package://eyehand/`` URL scheme.
"""

import importlib.util
import math
import pathlib
import re

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    ContactModel,
    DiscreteContactApproximation,
)
from pydrake.multibody.tree import RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from eyehand.vision import parts

MODELS_DIR = pathlib.Path(__file__).resolve().parents[2] / "models"

ALL_MODELS = [
    "arm6",
    "pa10",
    "suction_cup",
    "phone_body",
    "back_shell",
    "dot_target",
    "chessboard",
    "table",
]

# model -> (total mass range [kg], bodies, extra frames)
EXPECTED = {
    "arm6": ((20.0, 30.0), ["base"] + [f"link{i}" for i in range(1, 7)], ["flange"]),
    "pa10": ((30.0, 40.0), ["base"] + [f"link{i}" for i in range(1, 8)], ["flange"]),
    "suction_cup": ((0.25, 0.35), ["cup"], ["G"]),
    "phone_body": ((0.149, 0.151), ["phone_body"], []),
    "back_shell": ((0.0299, 0.0301), ["back_shell"], []),
    "dot_target": ((0.0499, 0.0501), ["dot_target"], []),
    "chessboard": ((0.199, 0.201), ["chessboard"], []),
    "table": ((1.0, 100.0), ["table"], []),
}

# Flat parts: (box size [m], hydroelastic modulus or None for rigid, mu).
FLAT_PARTS = {
    "phone_body": ((0.15, 0.07, 0.007), 1e7, 0.5),
    "back_shell": ((0.15, 0.07, 0.003), None, 0.6),
    "dot_target": ((0.12, 0.12, 0.002), 1e7, 0.5),
    "chessboard": ((0.24, 0.18, 0.003), 1e7, 0.5),
    "table": ((1.2, 0.9, 0.04), 1e7, 0.6),
}

ARM_EFFORTS = {
    "arm6": [150, 150, 80, 20, 20, 10],
    "pa10": [232, 232, 100, 100, 14.5, 14.5, 14.5],
}

# Zero-configuration flange pose documented in the SDF comments:
# (flange origin in base frame, flange +z in base frame).
ARM_ZERO_FLANGE = {
    "arm6": ((0.43, 0.0, 0.69), (1.0, 0.0, 0.0)),
    "pa10": ((0.0, 0.0, 1.317), (0.0, 0.0, 1.0)),
}

# Where the brief asks the flange-down configuration to be (approximately).
ARM_DOWN_TARGET = {"arm6": (0.45, 0.0, 0.30), "pa10": (0.50, 0.0, 0.35)}


def _make(time_step=0.001):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    parser = Parser(plant)
    # Strict parsing turns every parser warning into an error, so these tests
    # also prove that the files parse without warnings.
    parser.SetStrictParsing()
    parser.package_map().Add("eyehand", str(MODELS_DIR))
    return builder, plant, scene_graph, parser


def _load(name, weld=None):
    builder, plant, scene_graph, parser = _make()
    (model,) = parser.AddModelsFromUrl(f"package://eyehand/{name}.sdf")
    if weld is not None:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(weld, model))
    plant.Finalize()
    return builder, plant, scene_graph, model


def _geometries(plant, scene_graph, model, role):
    inspector = scene_graph.model_inspector()
    out = []
    for body_index in plant.GetBodyIndices(model):
        body = plant.get_body(body_index)
        frame_id = plant.GetBodyFrameIdOrThrow(body_index)
        for gid in inspector.GetGeometries(frame_id, role):
            out.append((body, gid))
    return inspector, out


def _documented_down_config(name):
    """Parses 'q = (...) deg -> flange origin at (...) m' from the SDF comment."""
    text = (MODELS_DIR / f"{name}.sdf").read_text()
    m = re.search(r"q = \(([^)]*)\) deg\s*->\s*flange origin at \(([^)]*)\) m", text)
    assert m, f"{name}.sdf does not document a flange-down configuration"
    q_deg = [float(v) for v in m.group(1).split(",")]
    p = [float(v) for v in m.group(2).split(",")]
    return np.radians(q_deg), np.array(p)


def test_models_dir_and_package_xml():
    spec = importlib.util.spec_from_file_location("eyehand_models_under_test", MODELS_DIR / "__init__.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.models_dir() == MODELS_DIR
    assert module.__doc__
    xml = (MODELS_DIR / "package.xml").read_text()
    assert 'format="2"' in xml
    assert "<name>eyehand</name>" in xml


@pytest.mark.parametrize("name", ALL_MODELS)
def test_parses_with_expected_bodies_frames_and_masses(name):
    (lo, hi), bodies, frames = EXPECTED[name]
    _, plant, scene_graph, model = _load(name)
    assert plant.GetModelInstanceName(model) == name
    names = sorted(plant.get_body(b).name() for b in plant.GetBodyIndices(model))
    assert names == sorted(bodies)
    for frame in frames:
        assert plant.HasFrameNamed(frame, model)
    total = 0.0
    for b in plant.GetBodyIndices(model):
        body = plant.get_body(b)
        assert body.default_mass() > 0
        assert body.default_spatial_inertia().IsPhysicallyValid(), body.name()
        total += body.default_mass()
    assert lo <= total <= hi, total
    # Every visual (illustration and perception) has an explicit diffuse colour.
    for role, getter in [
        (Role.kIllustration, "GetIllustrationProperties"),
        (Role.kPerception, "GetPerceptionProperties"),
    ]:
        inspector, geoms = _geometries(plant, scene_graph, model, role)
        assert geoms
        for _, gid in geoms:
            props = getattr(inspector, getter)(gid)
            assert props.HasProperty("phong", "diffuse"), inspector.GetName(gid)


@pytest.mark.parametrize("name", ALL_MODELS)
def test_collision_geometry_is_hydroelastic(name):
    _, plant, scene_graph, model = _load(name)
    inspector, geoms = _geometries(plant, scene_graph, model, Role.kProximity)
    if name in ARM_EFFORTS:
        assert geoms == [], "arm links must not have collision geometry"
        return
    assert geoms
    for _, gid in geoms:
        props = inspector.GetProximityProperties(gid)
        # The compliance_type value (internal::HydroelasticType) is not bound in
        # Python; its presence means <drake:rigid_hydroelastic/> or
        # <drake:compliant_hydroelastic/> was parsed. Compliant geometries also
        # carry a modulus, rigid ones do not.
        assert props.HasProperty("hydroelastic", "compliance_type")
        friction = props.GetProperty("material", "coulomb_friction")
        if name in FLAT_PARTS and FLAT_PARTS[name][1] is None:  # rigid (the shell: all it touches is soft)
            assert not props.HasProperty("hydroelastic", "hydroelastic_modulus")
            assert friction.dynamic_friction() == pytest.approx(FLAT_PARTS[name][2])
        else:
            assert props.HasProperty("hydroelastic", "hydroelastic_modulus")
            assert props.HasProperty("material", "hunt_crossley_dissipation")
            assert friction.dynamic_friction() >= 0.5
    if name == "suction_cup":
        (body, gid) = geoms[0]
        assert len(geoms) == 1
        props = inspector.GetProximityProperties(gid)
        assert props.GetProperty("hydroelastic", "hydroelastic_modulus") == 5e6
        # Coarse on purpose: the cup face is flat, and a finer mesh only multiplies contact polygons.
        assert props.GetProperty("hydroelastic", "resolution_hint") == 0.05
        assert props.GetProperty("material", "coulomb_friction").dynamic_friction() == pytest.approx(0.8)


def test_all_collision_geometry_makes_hydroelastic_contact():
    """Strict hydroelastic contact (no point fallback) between every part and
    the table: ComputeContactSurfaces throws if a geometry has no
    hydroelastic representation."""
    builder, plant, scene_graph, parser = _make()
    plant.set_contact_model(ContactModel.kHydroelastic)
    (table,) = parser.AddModelsFromUrl("package://eyehand/table.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table))
    parts = {}
    for name in ["suction_cup", "phone_body", "back_shell", "dot_target", "chessboard"]:
        (parts[name],) = parser.AddModelsFromUrl(f"package://eyehand/{name}.sdf")
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    # Spread the parts over the table, each pressed 0.5 mm into it (a real
    # overlap, so every pair must produce a contact surface).
    xs = {"suction_cup": -0.45, "phone_body": -0.3, "back_shell": -0.1, "dot_target": 0.1, "chessboard": 0.35}
    for name, model in parts.items():
        body = plant.get_body(plant.GetBodyIndices(model)[0])
        if name == "suction_cup":
            # Cup face (frame G, z = 0.08 in the link) pressed into the table:
            # flip the tool so +z points down.
            X = RigidTransform(RotationMatrix.MakeXRotation(math.pi), [xs[name], 0.0, 0.08 - 0.0005])
        else:
            # Frame at the top face: bottom face 0.5 mm below the table top.
            X = RigidTransform([xs[name], 0.0, FLAT_PARTS[name][0][2] - 0.0005])
        plant.SetFreeBodyPose(plant_context, body, X)
    query = plant.get_geometry_query_input_port().Eval(plant_context)
    surfaces = query.ComputeContactSurfaces(representation=plant.get_contact_surface_representation())
    inspector = query.inspector()
    touching = set()
    for s in surfaces:
        for gid in (s.id_M(), s.id_N()):
            touching.add(inspector.GetName(gid).split("::")[0])
    assert touching == set(parts) | {"table"}


@pytest.mark.parametrize("name", ["arm6", "pa10"])
def test_arm_joints_actuated_with_finite_limits(name):
    _, plant, _, model = _load(name, weld="base")
    n = len(ARM_EFFORTS[name])
    assert plant.num_positions(model) == n
    assert plant.num_actuators(model) == n
    for i in range(1, n + 1):
        joint = plant.GetJointByName(f"joint{i}", model)
        assert isinstance(joint, RevoluteJoint)
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        assert np.isfinite(lo) and np.isfinite(hi) and lo < 0 < hi
        vlo, vhi = joint.velocity_lower_limits()[0], joint.velocity_upper_limits()[0]
        assert np.isfinite(vhi) and vhi > 0 and vlo == -vhi
        assert 0 < joint.default_damping() <= 0.5
        actuator = plant.GetJointActuatorByName(f"joint{i}", model)
        assert actuator.joint().index() == joint.index()
        assert actuator.effort_limit() == pytest.approx(ARM_EFFORTS[name][i - 1])
    # Masses decrease from the base to the wrist.
    masses = [
        plant.GetBodyByName(b, model).default_mass() for b in ["base"] + [f"link{i}" for i in range(1, n + 1)]
    ]
    assert masses == sorted(masses, reverse=True)


@pytest.mark.parametrize("name", ["arm6", "pa10"])
def test_arm_zero_configuration(name):
    _, plant, _, model = _load(name, weld="base")
    context = plant.CreateDefaultContext()
    X_WF = plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetFrameByName("flange", model))
    p, z = ARM_ZERO_FLANGE[name]
    # 1e-9: pure round-off; the zero pose is exact by construction.
    np.testing.assert_allclose(X_WF.translation(), p, atol=1e-9)
    np.testing.assert_allclose(X_WF.rotation().matrix()[:, 2], z, atol=1e-9)


@pytest.mark.parametrize("name", ["arm6", "pa10"])
def test_arm_documented_flange_down_configuration(name):
    _, plant, _, model = _load(name, weld="base")
    q, p_doc = _documented_down_config(name)
    assert len(q) == plant.num_positions(model)
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(q > lo) and np.all(q < hi)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, model, q)
    X_WF = plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetFrameByName("flange", model))
    # 1e-6 (brief): the documented angles sum exactly to a vertical tool axis,
    # so only round-off remains.
    np.testing.assert_allclose(X_WF.rotation().matrix()[:, 2], [0.0, 0.0, -1.0], atol=1e-6)
    # 1 mm (brief): the comment states the position to 0.01 mm.
    np.testing.assert_allclose(X_WF.translation(), p_doc, atol=1e-3)
    # 2.5 cm: the brief asks for "about" this point; rounded angles move it a few mm.
    np.testing.assert_allclose(X_WF.translation(), ARM_DOWN_TARGET[name], atol=0.025)


def test_suction_cup_frames():
    _, plant, _, model = _load("suction_cup", weld="cup")
    context = plant.CreateDefaultContext()
    X_CG = plant.CalcRelativeTransform(
        context, plant.GetFrameByName("cup", model), plant.GetFrameByName("G", model)
    )
    # 1e-12: exact value from the file, round-off only.
    np.testing.assert_allclose(X_CG.GetAsMatrix4(), RigidTransform([0, 0, 0.08]).GetAsMatrix4(), atol=1e-12)


@pytest.mark.parametrize("name", [n for n in FLAT_PARTS if n != "back_shell"])  # the shell: seven boxes, below
def test_flat_part_top_face_at_origin(name):
    size, modulus, mu = FLAT_PARTS[name]
    _, plant, scene_graph, model = _load(name)
    inspector, geoms = _geometries(plant, scene_graph, model, Role.kProximity)
    assert len(geoms) == 1
    _, gid = geoms[0]
    shape = inspector.GetShape(gid)
    # 1e-12: values copied verbatim from the file; round-off only.
    np.testing.assert_allclose([shape.width(), shape.depth(), shape.height()], size, atol=1e-12)
    X = inspector.GetPoseInFrame(gid)
    np.testing.assert_allclose(X.translation(), [0, 0, -size[2] / 2], atol=1e-12)
    props = inspector.GetProximityProperties(gid)
    if modulus is not None:
        assert props.GetProperty("hydroelastic", "hydroelastic_modulus") == modulus
    assert props.GetProperty("material", "coulomb_friction").dynamic_friction() == pytest.approx(mu)
    body = plant.get_body(plant.GetBodyIndices(model)[0])
    np.testing.assert_allclose(body.default_com(), [0, 0, -size[2] / 2], atol=1e-12)


def test_back_shell_boxes_are_rigid_with_their_tops_on_the_top_face():
    # The shell is seven boxes framing its holes (their layout: tests/models/test_parts_geometry.py).
    _, plant, scene_graph, model = _load("back_shell")
    inspector, geoms = _geometries(plant, scene_graph, model, Role.kProximity)
    assert len(geoms) == 7
    for _, gid in geoms:
        shape = inspector.GetShape(gid)
        # 1e-12: values copied verbatim from the file; round-off only.
        assert shape.height() == pytest.approx(0.003, abs=1e-12)
        assert inspector.GetPoseInFrame(gid).translation()[2] == pytest.approx(-0.0015, abs=1e-12)
        props = inspector.GetProximityProperties(gid)
        assert not props.HasProperty("hydroelastic", "hydroelastic_modulus")  # rigid
        assert props.GetProperty("material", "coulomb_friction").dynamic_friction() == pytest.approx(0.6)
    body = plant.get_body(plant.GetBodyIndices(model)[0])
    # 1e-9: the file's rounded COM of the seven boxes (uniform density), below the top face's centre.
    np.testing.assert_allclose(body.default_com(), [0, 0.000465, -0.0015], atol=1e-9)


def _visuals(name):
    _, plant, scene_graph, model = _load(name)
    inspector, geoms = _geometries(plant, scene_graph, model, Role.kPerception)
    out = {}
    for _, gid in geoms:
        diffuse = inspector.GetPerceptionProperties(gid).GetProperty("phong", "diffuse")
        out[inspector.GetName(gid).split("::")[-1]] = (
            inspector.GetShape(gid),
            inspector.GetPoseInFrame(gid).translation(),
            np.array([diffuse.r(), diffuse.g(), diffuse.b()]),
        )
    return out


def test_phone_and_shell_markers():
    phone = _visuals("phone_body")
    shape, p, rgb = phone["camera_bump_marker"]
    # 1e-9: exact values from the file (colours are stored as float32: 1e-6).
    np.testing.assert_allclose(p, [0.055, 0.02, 0.0001], atol=1e-9)
    np.testing.assert_allclose([shape.width(), shape.depth()], [0.012, 0.025], atol=1e-9)
    np.testing.assert_allclose(rgb, [0.8, 0.1, 0.1], atol=1e-6)
    np.testing.assert_allclose(phone["body"][2], [0.12, 0.12, 0.14], atol=1e-6)
    shell = _visuals("back_shell")
    shape, p, rgb = shell["camera_window"]
    np.testing.assert_allclose(p, [0.055, 0.02, 0.0001], atol=1e-9)
    np.testing.assert_allclose([shape.width(), shape.depth()], [0.018, 0.018], atol=1e-9)
    np.testing.assert_allclose(rgb, [0.02, 0.02, 0.02], atol=1e-6)
    np.testing.assert_allclose(shell["frame_centre"][2], [0.15, 0.4, 0.85], atol=1e-6)
    for k, (x, y) in enumerate(parts.SIGHT_CENTERS):
        shape, p, rgb = phone[f"sight_dot_{k}"]
        np.testing.assert_allclose(p, [x, y, 0.0001], atol=1e-9)
        assert 2 * shape.radius() == pytest.approx(parts.SIGHT_DOT_DIAMETER, abs=1e-9)


def test_dot_target_layout():
    vis = _visuals("dot_target")
    dots = {k: v for k, v in vis.items() if k.startswith("dot_")}
    assert len(dots) == 9
    for k, (shape, p, _rgb) in dots.items():
        expected_r = 0.009 if k == "dot_pp" else 0.006
        assert shape.radius() == pytest.approx(expected_r)
        assert shape.length() == pytest.approx(0.0003)
        # Bottom of each dot on the top face (z = 0); 1e-12 is round-off.
        assert p[2] - shape.length() / 2 == pytest.approx(0.0, abs=1e-12)
        # Centres on the 40 mm grid (i, j in {-1, 0, 1}); 1e-12 is round-off.
        ij = p[:2] / 0.04
        np.testing.assert_allclose(ij, np.round(ij), atol=1e-12)
        assert set(np.round(ij)) <= {-1.0, 0.0, 1.0}
    np.testing.assert_allclose(dots["dot_pp"][1][:2], [0.04, 0.04], atol=1e-12)


def test_chessboard_layout():
    vis = _visuals("chessboard")
    black = [p[:2] for k, (s, p, _) in vis.items() if k.startswith("black_")]
    assert len(black) == 35
    black = np.array(black)

    def is_black(x, y):
        # 1e-6: square centres are on a 10 mm grid, far larger than round-off.
        return bool(np.any(np.all(np.abs(black - [x, y]) < 1e-6, axis=1)))

    assert is_black(-0.09, -0.06)  # (-x, -y) corner square is black
    assert not is_black(0.09, 0.06)  # opposite corner white: no 180 deg symmetry
    # Documented inner corner (i, j) at (-0.08 + 0.02 i, -0.05 + 0.02 j): each
    # has exactly two black neighbours, on one diagonal.
    for i in range(9):
        for j in range(6):
            x, y = -0.08 + 0.02 * i, -0.05 + 0.02 * j
            pp, mm = is_black(x + 0.01, y + 0.01), is_black(x - 0.01, y - 0.01)
            pm, mp = is_black(x + 0.01, y - 0.01), is_black(x - 0.01, y + 0.01)
            assert pp == mm and pm == mp and pp != pm
    # Board is 240 x 180 mm: 20 mm margin around the 200 x 140 mm pattern.
    assert np.max(np.abs(black[:, 0])) + 0.01 == pytest.approx(0.10)
    assert np.max(np.abs(black[:, 1])) + 0.01 == pytest.approx(0.07)


def test_back_shell_settles_on_phone_on_table():
    builder, plant, scene_graph, parser = _make(time_step=0.001)
    # Strict hydroelastic (no point-contact fallback) with the default discrete
    # approximation of Drake 1.51 (kLagged, i.e. the SAP solver).
    plant.set_contact_model(ContactModel.kHydroelastic)
    assert plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kLagged
    (table,) = parser.AddModelsFromUrl("package://eyehand/table.sdf")
    (phone,) = parser.AddModelsFromUrl("package://eyehand/phone_body.sdf")
    (shell,) = parser.AddModelsFromUrl("package://eyehand/back_shell.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table))
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    phone_body = plant.GetBodyByName("phone_body", phone)
    shell_body = plant.GetBodyByName("back_shell", shell)
    phone_top = 0.007  # phone resting on the table top (z = 0)
    plant.SetFreeBodyPose(plant_context, phone_body, RigidTransform([0, 0, phone_top]))
    # Shell bottom 2 mm above the phone top.
    plant.SetFreeBodyPose(plant_context, shell_body, RigidTransform([0, 0, phone_top + 0.003 + 0.002]))
    simulator.AdvanceTo(0.5)
    X_WP = plant.EvalBodyPoseInWorld(plant_context, phone_body)
    X_WS = plant.EvalBodyPoseInWorld(plant_context, shell_body)
    # 0.5 mm (brief): a seated shell must not sink into (or float above) the
    # phone by more than a fraction of its 3 mm thickness.
    assert abs(X_WS.translation()[2] - (phone_top + 0.003)) < 0.5e-3
    assert abs(X_WP.translation()[2] - phone_top) < 0.5e-3
    # Relative to the phone as well (X_PS = (0, 0, 0.003)); same reason.
    X_PS = X_WP.inverse() @ X_WS
    np.testing.assert_allclose(X_PS.translation(), [0, 0, 0.003], atol=0.5e-3)
    # 1 mrad: the shell fell flat; it must stay flat (no tipping/rocking).
    assert X_PS.rotation().ToAngleAxis().angle() < 1e-3
    # 1 cm/s: "settled" means the bounce has died out after 0.5 s.
    v = plant.GetVelocities(plant_context)
    assert np.max(np.abs(v)) < 0.01
