"""Procedural imposters and surroundings for the test scenes: textured boxes and cylinders
the size of household products (never in a library), table tops and back walls.

Their textures are random colour blocks, stripes and specks, so an imposter has texture for
a recognizer's features to match against the library by mistake.
"""

from __future__ import annotations

import numpy as np

from brass_datasets.render import TexturedMesh

from .scenes_objects import SceneObject, surface_samples


def product_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Blocks of random colour with stripes and specks."""
    base = rng.integers(0, 256, 3)
    image = np.empty((size, size, 3), np.float64)
    image[:] = base
    for _ in range(int(rng.integers(3, 9))):
        r0, c0 = rng.integers(0, size, 2)
        h, w = rng.integers(size // 16, size // 2, 2)
        image[r0:r0 + h, c0:c0 + w] = rng.integers(0, 256, 3)
    if rng.random() < 0.5:
        period = int(rng.integers(6, 30))
        stripes = (np.arange(size) // period) % 2 == 0
        image[stripes] = 0.6 * image[stripes] + 0.4 * rng.integers(0, 256, 3)
    specks = rng.random((size, size)) < 0.02
    image[specks] = rng.integers(0, 256, (int(specks.sum()), 3))
    return image.clip(0, 255).astype(np.uint8)


def textured_box(extents: np.ndarray, texture: np.ndarray) -> TexturedMesh:
    """A box centred on its origin, each face showing the whole texture."""
    hx, hy, hz = np.asarray(extents, np.float64) / 2
    faces = []   # (centre, axis along u, axis along v) per face, v pointing down the image
    for sign in (-1.0, 1.0):
        faces.append(((sign * hx, 0, 0), (0, sign * hy, 0), (0, 0, -hz)))
        faces.append(((0, sign * hy, 0), (-sign * hx, 0, 0), (0, 0, -hz)))
        faces.append(((0, 0, sign * hz), (sign * hx, 0, 0), (0, hy, 0)))
    vertices, triangles, uvs = [], [], []
    for n, (centre, du, dv) in enumerate(faces):
        c, a, b = (np.asarray(x, np.float64) for x in (centre, du, dv))
        vertices += [c - a - b, c + a - b, c + a + b, c - a + b]
        uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
        for tri in ((0, 1, 2), (0, 2, 3)):
            triangles.append([4 * n + i for i in tri])
            uvs.append(uv[list(tri)])
    return TexturedMesh(np.array(vertices), np.array(triangles), np.array(uvs), texture)


def textured_cylinder(radius: float, height: float, texture: np.ndarray,
                      segments: int = 48) -> TexturedMesh:
    """A capped cylinder about z, centred on its origin; the texture wraps the side."""
    angles = np.linspace(0, 2 * np.pi, segments + 1)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], 1)
    top = np.c_[ring, np.full(len(ring), height / 2)]
    bottom = np.c_[ring, np.full(len(ring), -height / 2)]
    vertices = np.vstack([top, bottom, [[0, 0, height / 2], [0, 0, -height / 2]]])
    n = len(ring)
    triangles, uvs = [], []
    u = angles / (2 * np.pi)
    for i in range(segments):
        triangles += [[i, n + i, n + i + 1], [i, n + i + 1, i + 1]]
        uvs += [[[u[i], 0.1], [u[i], 0.9], [u[i + 1], 0.9]],
                [[u[i], 0.1], [u[i + 1], 0.9], [u[i + 1], 0.1]]]
        triangles += [[2 * n, i + 1, i], [2 * n + 1, n + i, n + i + 1]]
        uvs += [[[0.5, 0.02], [0.5, 0.02], [0.5, 0.02]], [[0.5, 0.98], [0.5, 0.98],
                                                          [0.5, 0.98]]]
    return TexturedMesh(vertices, np.array(triangles), np.array(uvs, np.float32), texture)


def procedural_imposter(rng: np.random.Generator, index: int) -> SceneObject:
    """A random box or standing cylinder of product size (4-20 cm)."""
    texture = product_texture(rng)
    if rng.random() < 0.5:
        extents = rng.uniform([0.04, 0.03, 0.03], [0.2, 0.12, 0.18])
        mesh = textured_box(extents, texture)
        half = extents / 2
    else:
        radius, height = rng.uniform(0.02, 0.06), rng.uniform(0.05, 0.2)
        mesh = textured_cylinder(radius, height, texture)
        half = np.array([radius, radius, height / 2])
    pose = np.eye(4)
    pose[2, 3] = half[2]
    return SceneObject(f"imposter_{index}", mesh, pose, float(np.linalg.norm(half[:2])),
                       float(2 * half[2]), float(2 * np.linalg.norm(half)),
                       surface_samples(mesh, 128))


def table_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Wood-like grain or a plain cloth of random colour."""
    base = 0.5 * rng.uniform(60, 220, 3) + 0.5 * rng.uniform(60, 220)
    rows = np.arange(size)[:, None] + 8 * np.sin(np.arange(size)[None, :] / rng.uniform(20, 60))
    if rng.random() < 0.6:
        grain = np.sin(rows / rng.uniform(3, 9)) * rng.uniform(4, 15)
    else:
        grain = np.zeros((size, size))
    speckle = rng.normal(0, rng.uniform(2, 8), (size, size))
    image = base[None, None, :] + (grain + speckle)[..., None]
    return image.clip(0, 255).astype(np.uint8)


def wall_texture(rng: np.random.Generator) -> np.ndarray:
    return (rng.uniform(40, 230, 3) + rng.normal(0, 3, (64, 64, 3))).clip(0, 255).astype(
        np.uint8)
