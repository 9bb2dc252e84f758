"""Encoders and decoders for the file formats of the BigBIRD/YCB layout: JPEG/PNG images,
``.h5`` depth maps and transforms (h5py), ``.pbm`` masks (binary P4, written by hand), and
``.pcd``/``.ply`` clouds and meshes (Open3D through a temporary file). Each decoder raises
:class:`LayoutError` naming the file when the bytes are not what the layout expects."""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import cv2
import h5py
import numpy as np
import open3d as o3d

from .errors import LayoutError

DEPTH_UNIT_M = 1e-4  # depth maps store uint16 in units of 100 micrometres, 0 = missing


def encode_image(rgb: np.ndarray, ext: str, quality: int = 95) -> bytes:
    if rgb.dtype != np.uint8 or rgb.ndim not in (2, 3):
        raise LayoutError(f"image: expected uint8 (H, W[, 3]), got {rgb.dtype} {rgb.shape}")
    data = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, data, params)
    if not ok:
        raise LayoutError(f"image: OpenCV could not encode {ext}")
    return buf.tobytes()


def decode_image(data: bytes, name: str, gray: bool = False) -> np.ndarray:
    flag = cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if image is None:
        raise LayoutError(f"{name}: not a readable image ({len(data)} bytes)")
    return image if gray else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def depth_to_units(depth_m: np.ndarray) -> np.ndarray:
    """Metres (NaN = missing) to the layout's uint16 units (0 = missing)."""
    units = np.where(np.isfinite(depth_m), np.round(depth_m / DEPTH_UNIT_M), 0)
    return np.clip(units, 0, 65535).astype(np.uint16)


def units_to_depth(units: np.ndarray, scale: float = 1.0, bias: float = 0.0) -> np.ndarray:
    """The layout's uint16 units to metres, NaN where 0, with the sensor's scale and bias."""
    depth = units.astype(np.float64) * DEPTH_UNIT_M * scale + bias
    return np.where(units > 0, depth, np.nan)


def encode_h5(datasets: Mapping[str, np.ndarray | float]) -> bytes:
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        for key, value in datasets.items():
            array = np.asarray(value)
            f.create_dataset(key, data=array,
                             compression="gzip" if array.size > 1024 else None)
    return buf.getvalue()


def decode_h5(data: bytes, name: str) -> dict[str, np.ndarray]:
    try:
        with h5py.File(io.BytesIO(data), "r") as f:
            return {key: np.asarray(f[key]) for key in f if isinstance(f[key], h5py.Dataset)}
    except (OSError, ValueError) as exc:
        raise LayoutError(f"{name}: not a readable HDF5 file ({exc})") from None


def encode_pbm(mask: np.ndarray) -> bytes:
    """A binary PBM; ``mask`` True pixels are written black (1), as the layout's object
    pixels are."""
    if mask.ndim != 2:
        raise LayoutError(f"mask: expected (H, W), got {mask.shape}")
    height, width = mask.shape
    packed = np.packbits(mask.astype(bool), axis=1)
    return f"P4\n{width} {height}\n".encode() + packed.tobytes()


def decode_pbm(data: bytes, name: str) -> np.ndarray:
    """A PBM (P4 or P1) as a bool array, True where black."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos)
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        if end == pos:
            raise LayoutError(f"{name}: truncated PBM header")
        tokens.append(data[pos:end])
        pos = end
    magic, width, height = tokens[0], int(tokens[1]), int(tokens[2])
    body = data[pos + 1:]
    if magic == b"P4":
        row = (width + 7) // 8
        if len(body) < row * height:
            raise LayoutError(f"{name}: PBM body has {len(body)} bytes, expected "
                              f"{row * height} for {width}x{height}")
        bits = np.unpackbits(np.frombuffer(body[:row * height], np.uint8).reshape(height, row),
                             axis=1)
        return bits[:, :width].astype(bool)
    if magic == b"P1":
        values = [c for c in body.decode("ascii") if c in "01"]
        if len(values) < width * height:
            raise LayoutError(f"{name}: PBM body too short")
        return np.array(values[:width * height], dtype=np.uint8).reshape(height, width) == 1
    raise LayoutError(f"{name}: not a PBM file (magic {magic!r})")


def _temp_file(suffix: str, data: bytes = b"") -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return path


def encode_cloud(points: np.ndarray, colors: np.ndarray | None, ext: str) -> bytes:
    """A ``.pcd`` or ``.ply`` cloud; colours uint8 RGB."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if colors is not None:
        cloud.colors = o3d.utility.Vector3dVector(np.asarray(colors, np.float64) / 255.0)
    path = _temp_file(ext)
    try:
        if not o3d.io.write_point_cloud(Path(path), cloud, write_ascii=False, compressed=False):
            raise LayoutError(f"cloud: Open3D could not write {ext}")
        with open(path, "rb") as f:
            return f.read()
    finally:
        os.unlink(path)


def decode_cloud(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(points (N, 3) float64, colours (N, 3) uint8 or None)."""
    path = _temp_file(os.path.splitext(name)[1] or ".pcd", data)
    try:
        cloud = o3d.io.read_point_cloud(Path(path))
    finally:
        os.unlink(path)
    if len(data) > 0 and not cloud.has_points():
        raise LayoutError(f"{name}: no points could be read (corrupt or unsupported cloud)")
    points = np.asarray(cloud.points)
    colors = (np.round(np.asarray(cloud.colors) * 255).astype(np.uint8)
              if cloud.has_colors() else None)
    return points, colors


def encode_mesh(vertices: np.ndarray, triangles: np.ndarray) -> bytes:
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                     o3d.utility.Vector3iVector(triangles))
    path = _temp_file(".ply")
    try:
        o3d.io.write_triangle_mesh(Path(path), mesh)
        with open(path, "rb") as f:
            return f.read()
    finally:
        os.unlink(path)


def decode_mesh(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray]:
    path = _temp_file(".ply", data)
    try:
        mesh = o3d.io.read_triangle_mesh(Path(path))
    finally:
        os.unlink(path)
    if not mesh.has_triangles():
        raise LayoutError(f"{name}: no triangles could be read")
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)
