"""Model generation (Section 4.3) from a small simulated scan, with a perfect calibration
written from the simulator's truth: turntable poses, clouds, Poisson mesh and masks in the
layout, the mesh close to the true one, its unseen bottom closed on the turntable; and the
errors for missing or bad views."""

from __future__ import annotations

import numpy as np
import pytest
from brass_scanner_control import formats
from brass_scanner_control.capture import scan
from brass_scanner_control.errors import (
    ChessboardNotFoundError,
    LayoutError,
    MissingViewError,
    ScanInputError,
)
from brass_scanner_control.layout import ObjectReader, ObjectWriter, TablePose
from brass_scanner_control.metrics import sample_surface, surface_score
from brass_scanner_control.model import ModelParams, build_model
from brass_scanner_control.sim import build_simulated_rig
from brass_scanner_control.sim.geometry import truth_calibration
from brass_scanner_control.sim.rig import on_table
from brass_scanner_control.store import LocalFolder
from scanner_fixtures import scans_or_skip, small_settings
from scipy.spatial import cKDTree

from brass_datasets.render import TexturedMesh


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    objects_dir = scans_or_skip()
    settings = small_settings(stops=6, depth_scale=1.0, carmine_rgb_scale=0.5, cameras=(1, 3, 5))
    mesh = TexturedMesh.from_folder(objects_dir / "plastic_apple")
    sim = build_simulated_rig(settings, mesh)
    folder = tmp_path_factory.mktemp("apple")
    writer = ObjectWriter(LocalFolder(folder))
    scan(sim.rig, writer, settings.stops, settings.timings)
    writer.calibration(truth_calibration(sim.truth))
    return folder, sim, mesh


def mine_to_sim(sim, pose: TablePose) -> np.ndarray:
    """The simulator's table frame from the model's, through the reference camera."""
    return sim.truth.cameras["NP5"].world_from_camera @ np.linalg.inv(pose.H_table_from_ref)


@pytest.mark.slow
def test_the_model_matches_the_true_mesh_and_the_layout_is_complete(scanned):
    folder, sim, mesh = scanned
    store = LocalFolder(folder)
    result = build_model(ObjectReader(store), ObjectWriter(store))
    assert result.views == 18
    reader = ObjectReader(store)
    T = mine_to_sim(sim, reader.table_pose(0))
    vertices = result.vertices @ T[:3, :3].T + T[:3, 3]
    truth = sample_surface(mesh.transformed(on_table(mesh)), mesh.triangles, 20000)
    score = surface_score(sample_surface(vertices, result.triangles, 20000), truth)
    assert score.chamfer_m < 0.002
    assert score.fscore[0.005] > 0.95
    for name in ("poses/turntable.h5", "clouds/merged_cloud.ply", "meshes/poisson.ply",
                 "clouds/NP3_60.pcd", "poses/NP5_300_pose.h5", "masks/N3_120_mask.pbm",
                 "masks/NP5_0_mask.pbm"):
        assert store.exists(name), name
    mask = reader.mask("NP3", 0)
    assert mask.shape == (512, 640) and 0.001 < mask.mean() < 0.2
    _, normal = reader.turntable()
    assert normal @ np.linalg.inv(reader.table_pose(0).H_table_from_ref)[:3, 2] > 0.999


def unseen_bottom_found(vertices: np.ndarray, triangles: np.ndarray, mesh) -> float:
    """Fraction of the true surface in the lowest centimetre (which faces the turntable,
    away from every camera) within 5 mm of the model."""
    truth = sample_surface(mesh.transformed(on_table(mesh)), mesh.triangles, 20000)
    bottom = truth[truth[:, 2] < 0.01]
    model = sample_surface(vertices, triangles, 20000)
    return float((cKDTree(model).query(bottom)[0] < 0.005).mean())


@pytest.mark.slow
def test_the_unseen_bottom_is_closed_on_the_turntable(scanned):
    folder, sim, mesh = scanned
    found = {}
    for closed in (True, False):
        params = ModelParams(masks=False) if closed else ModelParams(masks=False, underside=None)
        result = build_model(ObjectReader(LocalFolder(folder)), None, params)
        T = mine_to_sim(sim, result.table.poses[0])
        vertices = result.vertices @ T[:3, :3].T + T[:3, 3]
        found[closed] = unseen_bottom_found(vertices, result.triangles, mesh)
    assert found[True] > 0.85
    assert found[False] < 0.5   # Poisson alone, trimmed, stops where the cameras stop


@pytest.mark.slow
def test_plane_equalised_poses_turn_about_one_axis(scanned):
    result = build_model(ObjectReader(LocalFolder(scanned[0])), None,
                         ModelParams(masks=False, poisson_depth=6))
    normals = [np.linalg.inv(p.H_table_from_ref)[:3, 2] for p in result.table.poses.values()]
    assert np.abs(np.array(normals) - normals[0]).max() < 1e-9
    offsets = np.array([p.board_frame_offset for p in result.table.poses.values()])
    # One board on one turntable: the centre sits at the same board coordinates at every
    # stop, up to the in-plane angle, which equalisation leaves to solvePnP.
    assert np.abs(offsets - offsets[0]).max() < 0.002
    assert np.linalg.norm(offsets[0]) > 0.05


def copy_of(folder, tmp_path):
    out = tmp_path / "copy"
    out.mkdir()
    for path in folder.iterdir():
        if path.is_file():
            (out / path.name).write_bytes(path.read_bytes())
    return out


def test_a_missing_depth_view_is_named(scanned, tmp_path):
    folder = copy_of(scanned[0], tmp_path)
    (folder / "NP3_120.h5").unlink()
    with pytest.raises(MissingViewError, match=r"NP3_120\.h5: view is missing"):
        build_model(ObjectReader(LocalFolder(folder)), None, ModelParams(masks=False))


def test_a_depth_map_of_the_wrong_size_is_named(scanned, tmp_path):
    folder = copy_of(scanned[0], tmp_path)
    (folder / "NP5_60.h5").write_bytes(formats.encode_h5({"depth": np.zeros((4, 4),
                                                                              np.uint16)}))
    with pytest.raises(LayoutError, match=r"NP5_60\.h5: depth map is 4x4"):
        build_model(ObjectReader(LocalFolder(folder)), None, ModelParams(masks=False))


def test_a_view_without_the_board_is_named(scanned, tmp_path):
    folder = copy_of(scanned[0], tmp_path)
    blank = formats.encode_image(np.zeros((512, 640, 3), np.uint8), ".jpg")
    (folder / "NP5_180.jpg").write_bytes(blank)
    with pytest.raises(ChessboardNotFoundError, match=r"NP5_180\.jpg: chessboard"):
        build_model(ObjectReader(LocalFolder(folder)), None, ModelParams(masks=False))


def test_an_all_missing_depth_map_leaves_no_object(scanned, tmp_path):
    folder = copy_of(scanned[0], tmp_path)
    empty = formats.encode_h5({"depth": np.zeros((480, 640), np.uint16)})
    for path in folder.glob("NP*_*.h5"):
        path.write_bytes(empty)
    with pytest.raises(ScanInputError, match="object points survived segmentation"):
        build_model(ObjectReader(LocalFolder(folder)), None, ModelParams(masks=False))
