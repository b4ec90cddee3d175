"""Tests for the task fixtures (holes): generated meshes, SDF models, contact physics."""

from __future__ import annotations

import importlib.util
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, Cylinder,
                              ProximityProperties, Role)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                     DiscreteContactApproximation)
from pydrake.multibody.tree import PrismaticJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

FIXTURES_DIR = Path(__file__).resolve().parents[1] / "models" / "fixtures"
MESH_DIR = FIXTURES_DIR / "meshes"


def _load_mesh_generator():
    spec = importlib.util.spec_from_file_location(
        "make_fixture_meshes", FIXTURES_DIR / "make_fixture_meshes.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


meshgen = _load_mesh_generator()

# SDF file -> (collision geometry names, which of them are compliant).
FIXTURE_GEOMETRIES = {
    "hole.sdf": ({"hole_block_collision"}, set()),
    "two_stage.sdf": ({"two_stage_block_collision"}, set()),
    "threaded_hole.sdf": ({"threaded_plate_collision", "thread_ridge_collision"}, set()),
    "packing_box.sdf": ({"packing_box_collision"}, set()),
    "packing_rigid.sdf": (
        {"packing_box_collision", "pen_0_collision", "pen_1_collision", "pen_2_collision"},
        set(),
    ),
    "packing_soft.sdf": (
        {"packing_box_collision", "sponge_collision", "tissue_collision"},
        {"sponge_collision", "tissue_collision"},
    ),
}


# --- Meshes -------------------------------------------------------------------


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "v":
            vertices.append([float(x) for x in parts[1:4]])
        elif parts and parts[0] == "f":
            faces.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    return np.array(vertices), np.array(faces)


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@pytest.mark.parametrize("filename", sorted(meshgen.MESHES))
def test_mesh_is_closed_and_outward_oriented(filename):
    vertices, faces = read_obj(MESH_DIR / filename)
    assert faces.shape[1] == 3
    # Closed and consistently oriented: each directed edge occurs once and its
    # reverse occurs once, so every edge is shared by exactly two faces.
    directed = Counter()
    for a, b, c in faces:
        directed.update([(a, b), (b, c), (c, a)])
    assert max(directed.values()) == 1
    assert all(directed[(b, a)] == 1 for a, b in directed)
    # No duplicate vertices, no unused vertices, no degenerate triangles.
    assert len(np.unique(np.round(vertices, 9), axis=0)) == len(vertices)
    assert set(faces.ravel()) == set(range(len(vertices)))
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert np.linalg.norm(np.cross(b - a, c - a), axis=1).min() > 1e-10
    # Outward normals: positive volume equal to the analytic solid's volume.
    volume = signed_volume(vertices, faces)
    expected = meshgen.analytic_volumes()[filename]
    assert volume > 0
    assert volume == pytest.approx(expected, rel=0.01)
    # Hole frame: the rim plane is z = 0 (the ridge lies below it, inside the hole).
    if filename == "thread_ridge.obj":
        assert vertices[:, 2].max() < -1.5e-3
        assert np.hypot(vertices[:, 0], vertices[:, 1]).min() == pytest.approx(9.0e-3, abs=1e-6)
    else:
        assert vertices[:, 2].max() == 0.0


def test_generator_reproduces_committed_meshes(tmp_path):
    written = meshgen.main(out_dir=tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in MESH_DIR.glob("*.obj"))
    for path in written:
        assert path.read_bytes() == (MESH_DIR / path.name).read_bytes(), path.name
    again = meshgen.main(out_dir=tmp_path / "again")
    for first, second in zip(written, again):
        assert first.read_bytes() == second.read_bytes()


# --- SDF models ---------------------------------------------------------------


def fixture_plant(sdf_name: str):
    """Builder, plant and scene graph with the fixture's hole frame welded at the world origin."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    plant.set_contact_model(ContactModel.kHydroelasticWithFallback)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kTamsi)
    (model,) = Parser(plant).AddModels(str(FIXTURES_DIR / sdf_name))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("fixture", model))
    return builder, plant, scene_graph, model


@pytest.mark.parametrize("sdf_name", sorted(FIXTURE_GEOMETRIES))
def test_sdf_parses_with_hydroelastic_collision_geometry(sdf_name):
    _, plant, scene_graph, model = fixture_plant(sdf_name)
    plant.Finalize()
    assert [plant.get_body(i).name() for i in plant.GetBodyIndices(model)] == ["fixture"]
    assert plant.GetBodyByName("fixture", model).default_mass() > 0.1
    inspector = scene_graph.model_inspector()
    ids = inspector.GetAllGeometryIds(Role.kProximity)
    names = {inspector.GetName(g).split("::")[-1]: g for g in ids}
    expected_names, compliant = FIXTURE_GEOMETRIES[sdf_name]
    assert set(names) == expected_names
    for name, gid in names.items():
        props = inspector.GetProximityProperties(gid)
        assert props.HasGroup("hydroelastic"), name
        assert props.HasProperty("material", "coulomb_friction"), name
        assert props.HasProperty("material", "relaxation_time"), name
        has_modulus = props.HasProperty("hydroelastic", "hydroelastic_modulus")
        assert has_modulus == (name in compliant), name
    assert len(inspector.GetAllGeometryIds(Role.kIllustration)) == len(expected_names)


# --- Physics: dropping a compliant peg into the fixtures -------------------------

PEG_RADIUS = 0.0175
PEG_HEIGHT = 0.08
PEG_MASS = 0.1


def add_peg(plant, radius, height, mass, translation_only=False):
    """A compliant-hydroelastic cylinder peg, free or held upright (x, y, z slides only)."""
    instance = plant.AddModelInstance("peg")
    peg = plant.AddRigidBody(
        "peg", instance, SpatialInertia.SolidCylinderWithMass(mass, radius, height, [0, 0, 1])
    )
    props = ProximityProperties()
    AddCompliantHydroelasticProperties(0.005, 5e7, props)
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.3, 0.3), properties=props)
    props.AddProperty("material", "relaxation_time", 1e-3)
    plant.RegisterCollisionGeometry(peg, RigidTransform(), Cylinder(radius, height), "peg", props)
    slides = []
    if translation_only:
        parent = plant.world_body()
        carriages = [
            plant.AddRigidBody(f"peg_carriage_{axis}", instance, SpatialInertia.Zero())
            for axis in "xy"
        ]
        for axis, child in zip("xyz", carriages + [peg]):
            direction = np.eye(3)["xyz".index(axis)]
            slides.append(
                plant.AddJoint(
                    PrismaticJoint(f"peg_{axis}", parent.body_frame(), child.body_frame(), direction)
                )
            )
            parent = child
    return peg, slides


def drop_peg(sdf_name, x, y=0.0, radius=PEG_RADIUS, height=PEG_HEIGHT, mass=PEG_MASS,
             translation_only=False, duration=0.6, gap=0.01):
    """Drop a peg, bottom `gap` above the rim at (x, y) in the hole frame.

    Returns (peg bottom-centre position at the end, names of fixture geometries
    the peg touched at any 10 ms sample, hydroelastic contact count at the end).
    """
    builder, plant, scene_graph, _ = fixture_plant(sdf_name)
    peg, slides = add_peg(plant, radius, height, mass, translation_only)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    start = [x, y, gap + height / 2]
    if translation_only:
        for slide, value in zip(slides, start):
            slide.set_translation(context, value)
    else:
        plant.SetFreeBodyPose(context, peg, RigidTransform(start))
    inspector = scene_graph.model_inspector()
    (peg_geometry,) = plant.GetCollisionGeometriesForBody(peg)
    touched = set()
    simulator.Initialize()
    for t in np.arange(1, int(round(duration / 0.01)) + 1) * 0.01:
        simulator.AdvanceTo(t)
        results = plant.get_contact_results_output_port().Eval(context)
        for i in range(results.num_hydroelastic_contacts()):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            other = surface.id_N() if surface.id_M() == peg_geometry else surface.id_M()
            touched.add(inspector.GetName(other).split("::")[-1])
    bottom = plant.EvalBodyPoseInWorld(context, peg).multiply([0, 0, -height / 2])
    return bottom, touched, results.num_hydroelastic_contacts()


@pytest.mark.parametrize(
    "sdf_name, floor_z, must_touch",
    [
        ("hole.sdf", -0.040, {"hole_block_collision"}),
        ("two_stage.sdf", -0.050, {"two_stage_block_collision"}),
        ("packing_box.sdf", -0.040, {"packing_box_collision"}),
        ("packing_rigid.sdf", -0.040, {"packing_box_collision"}),
        ("packing_soft.sdf", -0.040, {"packing_box_collision", "sponge_collision",
                                      "tissue_collision"}),
    ],
)
def test_centred_free_peg_falls_to_hole_bottom(sdf_name, floor_z, must_touch):
    bottom, touched, num_contacts = drop_peg(sdf_name, x=0.0)
    assert bottom[2] == pytest.approx(floor_z, abs=0.002)
    assert np.hypot(bottom[0], bottom[1]) < 0.003
    assert num_contacts > 0
    assert must_touch <= touched


def test_off_centre_upright_peg_is_stopped_by_rim():
    # 8 mm off: the peg (r 17.5 mm) overhangs the r 20 mm hole's rim by 5.5 mm.
    # Held upright, as by the gripper: a free 80 mm peg here has its centre of
    # mass over the hole and topples over the rim instead.
    bottom, touched, num_contacts = drop_peg("hole.sdf", x=0.008, translation_only=True)
    assert bottom[2] > -0.03
    assert bottom[2] == pytest.approx(0.0, abs=0.002)  # resting on the rim plane
    assert num_contacts > 0
    assert "hole_block_collision" in touched


def test_threaded_section_peg_touches_thread_ridge():
    # Threaded section: r 8.5 mm, 20 mm tall; the ridge crest is at r 9.0 mm,
    # so 1.2 mm off centre the peg's edge (r 9.7 mm) overlaps the ridge.
    bottom, touched, _ = drop_peg(
        "threaded_hole.sdf", x=0.0012, radius=0.0085, height=0.02, mass=0.05, duration=0.3
    )
    assert "thread_ridge_collision" in touched
    assert bottom[2] > -0.025 - 0.002


def test_peg_offset_towards_pens_is_deflected_by_pen():
    # Upright peg 6 mm towards the pens: its edge (x = 23.5 mm) overlaps the
    # middle pen (surface at x = 22.5 mm), which pushes it back into the pocket.
    bottom, touched, _ = drop_peg("packing_rigid.sdf", x=0.006, translation_only=True, gap=0.02)
    assert "pen_0_collision" in touched
    assert bottom[0] < 0.0051  # pocket: wall at -22.5 mm, pen at +22.5 mm, peg r 17.5 mm
    assert bottom[2] == pytest.approx(-0.040, abs=0.002)
