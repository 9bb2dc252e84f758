"""Simulator models, checked by their consumers: pybullet loads the URDF and the object comes
to rest on a plane; libsdformat parses the SDF; inertia matches the analytic box; the signed
distance field's signs match an independent inside test."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh

from brass_datasets import ycb
from brass_datasets.cli import main as datasets_main
from brass_datasets.errors import MeshFolderError
from brass_datasets.meshes import MeshLayout, locate
from brass_datasets.models import ExportedModels, ModelFormat, ModelOptions, export_models
from brass_datasets.sdf_grid import SignedDistanceGrid, signed_distances
from brass_datasets.sdformat import check_sdformat, sdformat_library

OBJECTS = Path(os.environ.get("BRASS_OBJECT_SCANS")
               or Path(__file__).resolve().parents[3] / "shared" / "data" / "objects")
BOX = (0.1, 0.2, 0.05)  # metres; resting on its largest face
BOX_MASS = 2.0
needs_objects = pytest.mark.skipif(not (OBJECTS / "plastic_banana").is_dir(),
                                   reason="shared/data/objects is not beside the repository")


def _box_folder(root: Path, layout: MeshLayout = MeshLayout.TEXTURED_OBJ) -> Path:
    box = trimesh.creation.box(extents=BOX)
    folder = root / "box"
    mesh_dir = folder if layout is MeshLayout.TEXTURED_OBJ else folder / layout.value
    mesh_dir.mkdir(parents=True)
    box.export(mesh_dir / "textured.obj")
    if layout is not MeshLayout.TEXTURED_OBJ:
        box.export(mesh_dir / "nontextured.ply")
        (mesh_dir / "texture_map.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return folder


@pytest.fixture(scope="module")
def box_models(tmp_path_factory: pytest.TempPathFactory) -> ExportedModels:
    root = tmp_path_factory.mktemp("box")
    return export_models(_box_folder(root), root / "out", ModelOptions(mass_kg=BOX_MASS))


@pytest.fixture(scope="module")
def banana_models(tmp_path_factory: pytest.TempPathFactory) -> ExportedModels:
    if not (OBJECTS / "plastic_banana").is_dir():
        pytest.skip("shared/data/objects is not beside the repository")
    out = tmp_path_factory.mktemp("banana")
    return export_models(OBJECTS / "plastic_banana", out,
                         ModelOptions(mass_kg=ycb.find("plastic_banana").mass_kg))


def _settle(models: ExportedModels, start_z: float) -> tuple[float, float, tuple[float, ...]]:
    """Drop the model on pybullet's plane until it stops: the height of its COM, of its
    lowest collision vertex, and the inertia pybullet uses."""
    import pybullet
    import pybullet_data

    client = pybullet.connect(pybullet.DIRECT)
    try:
        kw = {"physicsClientId": client}
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), **kw)
        pybullet.setGravity(0, 0, -9.81, **kw)
        plane = pybullet.loadURDF("plane.urdf", **kw)
        # A table's contact, not ice: without rolling and spinning friction a round object
        # never stops turning on the contact patch.
        pybullet.changeDynamics(plane, -1, spinningFriction=0.001, rollingFriction=0.0001,
                                **kw)
        body = pybullet.loadURDF(str(models.files[ModelFormat.URDF]), [0, 0, start_z],
                                 flags=pybullet.URDF_USE_INERTIA_FROM_FILE, **kw)
        for step in range(4000):
            pybullet.stepSimulation(**kw)
            linear, angular = pybullet.getBaseVelocity(body, **kw)
            if step > 100 and np.linalg.norm(linear) < 1e-4 and np.linalg.norm(angular) < 1e-3:
                break
        else:
            raise AssertionError(f"{models.name} still moving after 4000 steps")
        com, orientation = pybullet.getBasePositionAndOrientation(body, **kw)
        info = pybullet.getDynamicsInfo(body, -1, **kw)
        # the base pose is the inertial frame's; the mesh is in the link frame
        link = pybullet.multiplyTransforms(com, orientation,
                                           *pybullet.invertTransform(info[3], info[4]))
        rotation = np.array(pybullet.getMatrixFromQuaternion(link[1])).reshape(3, 3)
        vertices = models.solid.mesh.vertices @ rotation.T + np.array(link[0])
        return float(com[2]), float(vertices[:, 2].min()), tuple(info[2])
    finally:
        pybullet.disconnect(client)


def test_box_inertia_is_the_analytic_value(box_models: ExportedModels) -> None:
    a, b, c = BOX
    expected = BOX_MASS / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(box_models.mass.inertia_matrix, expected, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(box_models.mass.center_of_mass, 0, atol=1e-12)
    assert box_models.mass.volume_m3 == pytest.approx(a * b * c)
    urdf = ET.parse(box_models.files[ModelFormat.URDF]).getroot()
    inertia = urdf.find("link/inertial/inertia")
    assert inertia is not None
    assert float(inertia.attrib["ixx"]) == pytest.approx(expected[0, 0], rel=1e-15)
    assert float(inertia.attrib["ixy"]) == 0.0
    mass = urdf.find("link/inertial/mass")
    assert mass is not None and float(mass.attrib["value"]) == BOX_MASS


def test_box_urdf_rests_on_the_plane_in_pybullet(box_models: ExportedModels) -> None:
    com_z, lowest_z, inertia = _settle(box_models, 0.3)
    assert com_z == pytest.approx(BOX[2] / 2, abs=0.002)  # the COM half a height up
    assert lowest_z == pytest.approx(0.0, abs=0.002)
    np.testing.assert_allclose(inertia, np.diag(box_models.mass.inertia_matrix), rtol=1e-6)


@needs_objects
def test_real_object_urdf_rests_on_the_plane(banana_models: ExportedModels) -> None:
    assert banana_models.mass.mass_kg == pytest.approx(0.066)  # Table 5.1: Banana, 66 g
    com_z, lowest_z, _inertia = _settle(banana_models, 0.2)
    assert lowest_z == pytest.approx(0.0, abs=0.002)
    # pybullet collides with the convex hull: the COM must be at the height of one of the
    # hull's stable resting poses, computed independently by trimesh
    mesh = banana_models.solid.mesh
    poses, _ = trimesh.poses.compute_stable_poses(mesh.convex_hull,
                                                  center_mass=banana_models.mass.center_of_mass)
    heights = [(pose @ np.append(banana_models.mass.center_of_mass, 1))[2] for pose in poses]
    assert min(abs(h - com_z) for h in heights) < 0.002, (com_z, heights)
    urdf = banana_models.files[ModelFormat.URDF]
    for mesh in ET.parse(urdf).getroot().iter("mesh"):
        assert (urdf.parent / mesh.attrib["filename"]).is_file()


@pytest.mark.skipif(sdformat_library() is None, reason="Debian's libsdformat12 is missing")
def test_sdf_parses_with_libsdformat(box_models: ExportedModels, tmp_path: Path) -> None:
    check = check_sdformat(box_models.files[ModelFormat.SDFORMAT])
    assert check.valid, check.messages
    root = ET.parse(box_models.files[ModelFormat.SDFORMAT]).getroot()
    assert root.findtext("model/link/inertial/mass") == "2"
    broken = tmp_path / "broken.sdf"
    broken.write_text(box_models.files[ModelFormat.SDFORMAT].read_text().replace(
        "<mass>2</mass>", "<mass>two</mass>"))
    refused = check_sdformat(broken)
    assert not refused.valid and "mass" in refused.messages


def test_kinbody_links_meshes_and_mass(box_models: ExportedModels) -> None:
    path = box_models.files[ModelFormat.KINBODY]
    body = ET.parse(path).getroot().find("Body")
    assert body is not None and body.attrib["type"] == "dynamic"
    data, render = body.findtext("Geom/Data"), body.findtext("Geom/Render")
    assert data is not None and render is not None
    assert (path.parent / data.split()[0]).is_file() and (path.parent / render.split()[0]).is_file()
    assert float(body.findtext("Mass/total") or "nan") == BOX_MASS
    inertia = np.array((body.findtext("Mass/inertia") or "").split(), dtype=float)
    np.testing.assert_array_equal(inertia.reshape(3, 3), box_models.mass.inertia_matrix)


def _box_sdf(points: np.ndarray) -> np.ndarray:
    """The analytic signed distance to the centred box ``BOX``."""
    q = np.abs(points) - np.array(BOX) / 2
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
    return outside + np.minimum(q.max(axis=-1), 0)


def test_box_sdf_grid_is_the_analytic_field(box_models: ExportedModels) -> None:
    grid = SignedDistanceGrid.load(box_models.files[ModelFormat.SDF_GRID])
    assert max(grid.shape) == 32 + 6
    np.testing.assert_allclose(grid.values, _box_sdf(grid.points()), atol=1e-5)
    assert (grid.values[0] > 0).all() and (grid.values[:, :, -1] > 0).all()


@needs_objects
def test_real_object_sdf_signs_match_inside_outside_samples(
        banana_models: ExportedModels) -> None:
    grid = SignedDistanceGrid.load(banana_models.files[ModelFormat.SDF_GRID])
    mesh = banana_models.solid.mesh
    rng = np.random.default_rng(7)
    low, high = mesh.bounds
    samples = rng.uniform(low - 0.01, high + 0.01, size=(400, 3))
    inside = mesh.contains(samples)          # trimesh's own ray test: an independent judge
    assert 50 < inside.sum() < 350
    exact = signed_distances(mesh, samples)
    assert ((exact < 0) == inside).all()
    clear = np.abs(exact) > 1.5 * grid.spacing  # off the surface, interpolation keeps sign
    assert clear.sum() > 200
    assert ((grid.sample(samples[clear]) < 0) == inside[clear]).all()


@pytest.mark.parametrize("layout", [MeshLayout.YCB_GOOGLE_16K, MeshLayout.YCB_POISSON])
def test_ycb_layouts(tmp_path: Path, layout: MeshLayout) -> None:
    folder = _box_folder(tmp_path, layout)
    for given in (folder, folder / layout.value):
        found = locate(given)
        assert found.layout is layout and found.name == "box"
        assert found.solid_source.name == "nontextured.ply"
    exported = export_models(folder, tmp_path / "out", ModelOptions(
        mass_kg=1.0, formats=(ModelFormat.URDF,)))
    assert sorted(p.name for p in (tmp_path / "out" / "meshes").iterdir()) == [
        "collision.obj", "texture_map.png", "textured.obj"]
    assert list(exported.files) == [ModelFormat.URDF]


def test_bad_mesh_folders_are_named(tmp_path: Path) -> None:
    with pytest.raises(MeshFolderError, match="no textured.obj.*'notes.txt'"):
        (tmp_path / "notes.txt").write_text("x")
        locate(tmp_path)
    bowl = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    bowl.update_faces(bowl.triangles_center[:, 2] < 0.02)  # the cap cut off: a big hole
    (tmp_path / "open").mkdir()
    bowl.export(tmp_path / "open" / "textured.obj")
    with pytest.raises(MeshFolderError, match=r"open/textured.obj: the mesh has \d+ open edge"):
        export_models(tmp_path / "open", tmp_path / "o", ModelOptions(mass_kg=1.0))
    with pytest.raises(MeshFolderError, match="positive mass"):
        export_models(_box_folder(tmp_path), tmp_path / "o", ModelOptions(mass_kg=0.0))


@needs_objects
def test_cli_export_takes_the_mass_from_the_table(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    code = datasets_main(["ycb", "export", str(OBJECTS / "plastic_lemon"), str(tmp_path),
                          "--grid-resolution", "8"])
    assert code == 0
    assert "plastic_lemon.urdf" in capsys.readouterr().out
    mass = ET.parse(tmp_path / "plastic_lemon.urdf").getroot().find("link/inertial/mass")
    assert mass is not None and float(mass.attrib["value"]) == pytest.approx(0.029)
