"""The shared RGB-D renderer: geometry against analytic values, texture orientation,
instance ids, shading, the depth-noise model's statistics and back-projection."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from brass import ValidationError
from brass_datasets.render import (
    BACKGROUND,
    Intrinsics,
    Lighting,
    Scene,
    TexturedMesh,
    UVOrigin,
    backproject,
    kinect_depth_noise,
    look_at,
    project,
)

OBJECTS = Path(os.environ.get("BRASS_OBJECT_SCANS")
               or Path(__file__).resolve().parents[3] / "shared" / "data" / "objects")
SMALL = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


def translation(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose


def test_box_front_face_has_the_analytic_depth_and_footprint() -> None:
    scene = Scene()
    scene.add(TexturedMesh.box([0.2, 0.2, 0.2]), translation(0, 0, 1.0))
    out = scene.render(SMALL, np.eye(4))
    u, v = np.meshgrid(np.arange(SMALL.width), np.arange(SMALL.height))
    # the front face z = 0.9 spans |x|, |y| <= 0.1, i.e. |u - cx| <= fx * 0.1 / 0.9
    half = SMALL.fx * 0.1 / 0.9
    inside = (np.abs(u - SMALL.cx) < half - 0.5) & (np.abs(v - SMALL.cy) < half - 0.5)
    outside = (np.abs(u - SMALL.cx) > half + 0.5) | (np.abs(v - SMALL.cy) > half + 0.5)
    assert np.allclose(out.depth[inside], 0.9, atol=1e-5)
    assert np.isnan(out.depth[outside]).all()
    assert (out.instance[inside] == 0).all() and (out.instance[outside] == BACKGROUND).all()
    assert np.allclose(out.normals[inside], [0, 0, -1], atol=1e-5)
    assert out.rgb.shape == (120, 160, 3) and out.rgb.dtype == np.uint8


def test_rendered_points_lie_on_the_box_surface_from_an_oblique_camera() -> None:
    extents = np.array([0.3, 0.2, 0.1])
    box_pose = translation(0.05, -0.02, 0.05)
    scene = Scene()
    scene.add(TexturedMesh.box(extents), box_pose)
    camera = look_at([0.6, -0.5, 0.7], [0.05, -0.02, 0.05])
    out = scene.render(SMALL, camera)
    points = backproject(out.depth, SMALL)
    hit = np.isfinite(out.depth)
    assert hit.sum() > 500
    world = points[hit] @ camera[:3, :3].T + camera[:3, 3]
    local = world - box_pose[:3, 3]
    # every hit is on the surface: the largest normalised coordinate is exactly 1
    assert np.allclose(np.abs(local / (extents / 2)).max(axis=1), 1.0, atol=1e-3)


def two_colour(rows: int, cols: int, split_rows: bool) -> np.ndarray:
    texture = np.zeros((rows, cols, 3), np.uint8)
    if split_rows:
        texture[: rows // 2] = (255, 0, 0)
        texture[rows // 2:] = (0, 0, 255)
    else:
        texture[:, : cols // 2] = (0, 255, 0)
        texture[:, cols // 2:] = (255, 255, 0)
    return texture


def test_texture_top_row_and_left_column_land_where_documented() -> None:
    # Looking straight down at the plane with +y up in the image and +x to the right.
    camera = look_at([0, 0, 1.0], [0, 0, 0], up=(0, 1, 0))
    for split_rows in (True, False):
        scene = Scene()
        scene.add(TexturedMesh.plane(2.0, 2.0, two_colour(64, 64, split_rows)), np.eye(4))
        rgb = scene.render(SMALL, camera).rgb
        if split_rows:   # texture top (red) along +y: the image's top half
            assert (rgb[:50, :] == (255, 0, 0)).all() and (rgb[70:, :] == (0, 0, 255)).all()
        else:            # texture left (green) along -x: the image's left half
            assert (rgb[:, :70] == (0, 255, 0)).all()
            assert (rgb[:, 90:] == (255, 255, 0)).all()


def test_untextured_mesh_uses_its_colour_and_light_scales_it() -> None:
    scene = Scene()
    scene.add(TexturedMesh.box([0.2, 0.2, 0.2], color=(200, 100, 50)), translation(0, 0, 1))
    centre = (SMALL.height // 2, SMALL.width // 2)
    assert tuple(scene.render(SMALL, np.eye(4)).rgb[centre]) == (200, 100, 50)
    towards = scene.render(SMALL, np.eye(4), Lighting((0, 0, 1), 0.2, 0.8)).rgb[centre]
    away = scene.render(SMALL, np.eye(4), Lighting((0, 0, -1), 0.2, 0.8)).rgb[centre]
    assert tuple(towards) == (200, 100, 50)           # 0.2 + 0.8 * cos 0
    assert tuple(away) == (40, 20, 10)                # ambient only
    dim = scene.render(SMALL, np.eye(4), Lighting((0, 0, 1), intensity=0.5)).rgb[centre]
    assert tuple(dim) == (100, 50, 25)


def test_instance_ids_and_occlusion() -> None:
    scene = Scene()
    back = scene.add(TexturedMesh.box([0.4, 0.4, 0.05]), translation(0, 0, 1.5), 7)
    front = scene.add(TexturedMesh.box([0.1, 0.1, 0.1]), translation(0, 0, 1.0), 3)
    assert (back, front) == (7, 3)
    out = scene.render(SMALL, np.eye(4))
    centre = (SMALL.height // 2, SMALL.width // 2)
    assert out.instance[centre] == 3 and out.depth[centre] == pytest.approx(0.95, abs=1e-5)
    assert out.instance[centre[0], centre[1] + 20] == 7
    assert out.depth[centre[0], centre[1] + 20] == pytest.approx(1.475, abs=1e-5)
    assert out.instance[0, 0] == BACKGROUND
    assert set(np.unique(out.instance)) == {BACKGROUND, 3, 7}
    assert Scene().render(SMALL, np.eye(4)).instance.max() == BACKGROUND


def test_depth_noise_follows_the_disparity_model() -> None:
    rng = np.random.default_rng(0)
    baseline, focal, step, sigma = 0.075, 580.0, 1 / 8, 0.08
    stds = {}
    for z in (1.0, 2.0):
        noisy = kinect_depth_noise(np.full((200, 200), z, np.float32), rng, baseline=baseline,
                                   focal=focal, disparity_step=step, sigma=sigma)
        assert np.isfinite(noisy).all()             # a flat wall has no edges
        disparity = focal * baseline / noisy.astype(np.float64)
        assert np.allclose(disparity / step, np.round(disparity / step), atol=1e-3)
        # noise then rounding: variance sigma^2 + step^2 / 12 in disparity
        predicted = z**2 / (focal * baseline) * np.sqrt(sigma**2 + step**2 / 12)
        stds[z] = float(noisy.std())
        assert stds[z] == pytest.approx(predicted, rel=0.15)
        assert float(noisy.mean()) == pytest.approx(z, abs=0.2 * predicted + 1e-3)
    assert stds[2.0] / stds[1.0] == pytest.approx(4.0, rel=0.2)


def test_depth_noise_drops_edges_holes_and_out_of_range() -> None:
    depth = np.full((60, 80), 1.0, np.float32)
    depth[:, 40:] = 2.0                            # a step at column 40
    depth[10, 10] = np.nan
    depth[50:, :5] = 0.2                           # closer than the sensor sees
    noisy = kinect_depth_noise(depth, np.random.default_rng(1), sigma=0.0)
    assert np.isnan(noisy[:, 39:41]).all()
    assert np.isnan(noisy[10, 10]) and np.isnan(noisy[50:, :5]).all()
    assert np.isfinite(noisy[20:40, 15:30]).all()
    kept = kinect_depth_noise(depth, np.random.default_rng(1), sigma=0.0, edge_dropout=False)
    assert np.isfinite(kept[:, 39:41]).all()
    with pytest.raises(ValidationError, match="depth must be"):
        kinect_depth_noise(np.ones(5), np.random.default_rng(0))


def test_backproject_round_trips_through_project() -> None:
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.5, 3.0, (SMALL.height, SMALL.width)).astype(np.float32)
    depth[5, 7] = np.nan
    points = backproject(depth, SMALL)
    assert points.shape == (120, 160, 3) and points.dtype == np.float32
    assert np.isnan(points[5, 7]).all()
    ok = np.isfinite(depth)
    pixels = project(points, SMALL)
    u, v = np.meshgrid(np.arange(SMALL.width), np.arange(SMALL.height))
    assert np.allclose(pixels[ok], np.stack([u, v], -1)[ok], atol=1e-3)
    assert np.allclose(points[..., 2][ok], depth[ok])
    with pytest.raises(ValidationError, match="intrinsics are 160×120"):
        backproject(depth[:10], SMALL)


def test_intrinsics_scaling_keeps_pixel_centres() -> None:
    k = Intrinsics.kinect()
    half = k.scaled(0.5)
    assert (half.width, half.height) == (320, 240)
    assert half.fx == pytest.approx(262.5) and half.cx == pytest.approx(159.5)
    assert Intrinsics.kinect(320, 240) == half
    assert np.allclose(k.K, [[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]])
    with pytest.raises(ValidationError, match="fx and fy"):
        Intrinsics(0, 1, 0, 0, 10, 10)


def test_bad_poses_and_meshes_are_refused() -> None:
    scene = Scene()
    with pytest.raises(ValidationError, match="world_from_object"):
        scene.add(TexturedMesh.box([1, 1, 1]), np.eye(3))
    with pytest.raises(ValidationError, match="not a rotation"):
        scene.add(TexturedMesh.box([1, 1, 1]), np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValidationError, match="world_from_camera"):
        scene.render(SMALL, np.zeros((4, 4)) * np.nan)
    with pytest.raises(ValidationError, match="triangles"):
        TexturedMesh(np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(ValidationError, match="needs triangle_uvs"):
        TexturedMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), texture=np.zeros((2, 2, 3)))


@pytest.mark.skipif(not (OBJECTS / "soap").is_dir(), reason="shared object scans not present")
def test_real_scan_textures_follow_the_obj_v_convention() -> None:
    """Sampled the wrong way round, the scans' UVs land on the texture atlas's black
    margin; the right way (v from the bottom row, as OBJ has it) shows the soap's plain
    blue surface."""
    def dark_fraction(origin: UVOrigin) -> float:
        mesh = TexturedMesh.from_folder(OBJECTS / "soap", uv_origin=origin)
        centre = mesh.vertices.mean(axis=0)
        scene = Scene()
        scene.add(mesh, np.eye(4))
        out = scene.render(SMALL, look_at(centre + [0.0, -0.25, 0.25], centre))
        on_object = out.instance == 0
        assert on_object.sum() > 300
        return float((out.rgb[on_object].max(axis=1) < 20).mean())

    assert dark_fraction(UVOrigin.BOTTOM) < 0.01
    assert dark_fraction(UVOrigin.TOP) > 0.05
