"""Image and 3-D data types (``Image``, ``DepthImage``, ``PointCloud``, ``Mesh``): arrays whose
dtype, layout and sizes are checked together. Part of ``_types``, which re-exports them;
import them from there (or from ``brass``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._arrays import as_array, check_shape
from ._exceptions import ValidationError
from ._types import BrassType, CameraIntrinsics, String, _fields, _vec

# ---------------------------------------------------------------- images


_IMAGE_ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("uint8", 3), "bgr8": ("uint8", 3), "rgba8": ("uint8", 4), "bgra8": ("uint8", 4),
    "mono8": ("uint8", 1), "mono16": ("uint16", 1), "32FC1": ("float32", 1),
}


@dataclass(frozen=True, eq=False)
class Image(BrassType):
    """An H×W×C image; ``encoding`` fixes dtype and channels (rgb8, bgr8, rgba8, bgra8,
    mono8, mono16, 32FC1). An H×W array is read as one channel."""

    data: Any
    encoding: str = "rgb8"
    type_name: ClassVar[str] = "Image"

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", _image_data(self.data, self.encoding, "Image",
                                                     strict=False))

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Image) and self.encoding == other.encoding
                and np.array_equal(self.data, other.data))

    @classmethod
    def validate(cls, value: Any, where: str) -> Image:
        return value if isinstance(value, Image) else cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: Image) -> dict[str, Any]:
        return {"data": value.data, "encoding": value.encoding}

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> Image:
        f = _fields(tree, where, "Image", {"data"}, {"encoding"})
        encoding = String.validate(f.get("encoding", "rgb8"), f"{where}.encoding")
        return cls(_image_data(f["data"], encoding, where, strict=True), encoding)


def _image_data(value: Any, encoding: str, where: str, strict: bool) -> np.ndarray:
    if encoding not in _IMAGE_ENCODINGS:
        raise ValidationError(f"{where}.encoding: expected one of {sorted(_IMAGE_ENCODINGS)}, "
                              f"got {encoding!r}")
    dtype, channels = _IMAGE_ENCODINGS[encoding]
    array = as_array(value, f"{where}.data", dtypes=(dtype,), default_dtype=dtype, strict=strict)
    if array.ndim == 2 and channels == 1:
        array = array[:, :, None]
    check_shape(array, f"{where}.data ({encoding})", (None, None, channels))
    return array


@dataclass(frozen=True, eq=False)
class DepthImage(BrassType):
    """An H×W depth image in metres (float32; NaN or 0 where the sensor saw nothing),
    optionally with the intrinsics of the camera that took it."""

    data: Any
    intrinsics: CameraIntrinsics | None = None
    type_name: ClassVar[str] = "DepthImage"

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", _depth_data(self.data, "DepthImage", strict=False))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, DepthImage) and self.intrinsics == other.intrinsics
                and np.array_equal(self.data, other.data, equal_nan=True))

    @classmethod
    def validate(cls, value: Any, where: str) -> DepthImage:
        return value if isinstance(value, DepthImage) else cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: DepthImage) -> dict[str, Any]:
        tree: dict[str, Any] = {"data": value.data}
        if value.intrinsics is not None:
            tree["intrinsics"] = CameraIntrinsics.to_wire(value.intrinsics)
        return tree

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> DepthImage:
        f = _fields(tree, where, "DepthImage", {"data"}, {"intrinsics"})
        intrinsics = f.get("intrinsics")
        return cls(_depth_data(f["data"], where, strict=True),
                   None if intrinsics is None
                   else CameraIntrinsics.from_wire(intrinsics, f"{where}.intrinsics"))


def _depth_data(value: Any, where: str, strict: bool) -> np.ndarray:
    array = as_array(value, f"{where}.data", dtypes=("float32",), default_dtype="float32",
                     strict=strict)
    check_shape(array, f"{where}.data", (None, None))
    return array


# ---------------------------------------------------------------- 3-D data


@dataclass(frozen=True, eq=False)
class PointCloud(BrassType):
    """Points ``xyz`` (float32, N×3, or H×W×3 when *organized* like the depth image it came
    from; NaN marks a missing point), with optional ``rgb`` (uint8) and ``normals``
    (float32) of the same layout, the camera ``intrinsics``, a ``gravity`` direction in the
    cloud's frame and the ``frame`` name."""

    xyz: Any
    rgb: Any = None
    normals: Any = None
    intrinsics: CameraIntrinsics | None = None
    gravity: Any = None
    frame: str = ""
    type_name: ClassVar[str] = "PointCloud"
    _optional: ClassVar[frozenset[str]] = frozenset(
        {"rgb", "normals", "intrinsics", "gravity", "frame"})

    def __post_init__(self) -> None:
        self._check(strict=False, where="PointCloud")

    def _check(self, strict: bool, where: str) -> None:
        xyz = as_array(self.xyz, f"{where}.xyz", dtypes=("float32",), default_dtype="float32",
                       strict=strict)
        check_shape(xyz, f"{where}.xyz", (None, 3), (None, None, 3))
        object.__setattr__(self, "xyz", xyz)
        lead = xyz.shape[:-1]
        for name, dtype in (("rgb", "uint8"), ("normals", "float32")):
            value = getattr(self, name)
            if value is not None:
                array = as_array(value, f"{where}.{name}", dtypes=(dtype,),
                                 default_dtype=dtype, strict=strict)
                check_shape(array, f"{where}.{name} (same layout as xyz)", (*lead, 3))
                object.__setattr__(self, name, array)
        if self.gravity is not None:
            object.__setattr__(self, "gravity", _vec(self.gravity, f"{where}.gravity", 3))
        if self.intrinsics is not None and self.organized and (
                (self.intrinsics.height, self.intrinsics.width) != lead):
            raise ValidationError(
                f"{where}.intrinsics: {self.intrinsics.width}×{self.intrinsics.height} does "
                f"not match the organized cloud's {lead[1]}×{lead[0]}")

    @property
    def organized(self) -> bool:
        return bool(self.xyz.ndim == 3)

    @property
    def shape(self) -> tuple[int, ...]:
        """(H, W) for an organized cloud, (N,) otherwise."""
        return tuple(self.xyz.shape[:-1])

    def __len__(self) -> int:
        return int(np.prod(self.shape))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PointCloud) or other.frame != self.frame:
            return False
        pairs = [(self.xyz, other.xyz), (self.rgb, other.rgb), (self.normals, other.normals),
                 (self.gravity, other.gravity)]
        return self.intrinsics == other.intrinsics and all(
            (a is None and b is None) or (a is not None and b is not None
                                          and np.array_equal(a, b, equal_nan=True))
            for a, b in pairs)

    @classmethod
    def validate(cls, value: Any, where: str) -> PointCloud:
        if isinstance(value, PointCloud):
            return value
        if isinstance(value, np.ndarray):
            return cls(as_array(value, where, default_dtype="float32",
                                dtypes=("float32",)))
        return cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: PointCloud) -> dict[str, Any]:
        tree: dict[str, Any] = {"xyz": value.xyz}
        for name in ("rgb", "normals", "gravity"):
            if getattr(value, name) is not None:
                tree[name] = getattr(value, name)
        if value.intrinsics is not None:
            tree["intrinsics"] = CameraIntrinsics.to_wire(value.intrinsics)
        if value.frame:
            tree["frame"] = value.frame
        return tree

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> PointCloud:
        f = _fields(tree, where, "PointCloud", {"xyz"}, set(cls._optional))
        intrinsics = f.get("intrinsics")
        cloud = object.__new__(cls)
        for name in ("xyz", "rgb", "normals", "gravity"):
            object.__setattr__(cloud, name, f.get(name))
        object.__setattr__(cloud, "intrinsics", None if intrinsics is None else
                           CameraIntrinsics.from_wire(intrinsics, f"{where}.intrinsics"))
        object.__setattr__(cloud, "frame", String.validate(f.get("frame", ""),
                                                           f"{where}.frame"))
        cloud._check(strict=True, where=where)
        return cloud


@dataclass(frozen=True, eq=False)
class Mesh(BrassType):
    """A triangle mesh: ``vertices`` (V×3 float), ``faces`` (F×3 indices into vertices),
    optional per-vertex ``normals``, ``colors`` (uint8 V×3) and texture ``uvs`` (V×2)."""

    vertices: Any
    faces: Any
    normals: Any = None
    colors: Any = None
    uvs: Any = None
    type_name: ClassVar[str] = "Mesh"

    def __post_init__(self) -> None:
        self._check(strict=False, where="Mesh")

    def _check(self, strict: bool, where: str) -> None:
        vertices = as_array(self.vertices, f"{where}.vertices", dtypes=("float32", "float64"),
                            default_dtype="float64", strict=strict)
        check_shape(vertices, f"{where}.vertices", (None, 3))
        faces = as_array(self.faces, f"{where}.faces", kinds="iu", default_dtype="int64")
        check_shape(faces, f"{where}.faces", (None, 3))
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValidationError(f"{where}.faces: indices must lie in [0, {len(vertices)}), "
                                  f"got [{faces.min()}, {faces.max()}]")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        for name, dtype, width in (("normals", "float32", 3), ("colors", "uint8", 3),
                                   ("uvs", "float32", 2)):
            value = getattr(self, name)
            if value is not None:
                array = as_array(value, f"{where}.{name}", dtypes=(dtype,), default_dtype=dtype,
                                 strict=strict)
                check_shape(array, f"{where}.{name} (one per vertex)", (len(vertices), width))
                object.__setattr__(self, name, array)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Mesh):
            return False
        pairs = [(self.vertices, other.vertices), (self.faces, other.faces),
                 (self.normals, other.normals), (self.colors, other.colors),
                 (self.uvs, other.uvs)]
        return all((a is None and b is None) or (a is not None and b is not None
                                                 and np.array_equal(a, b)) for a, b in pairs)

    @classmethod
    def validate(cls, value: Any, where: str) -> Mesh:
        return value if isinstance(value, Mesh) else cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: Mesh) -> dict[str, Any]:
        tree = {"vertices": value.vertices, "faces": value.faces}
        for name in ("normals", "colors", "uvs"):
            if getattr(value, name) is not None:
                tree[name] = getattr(value, name)
        return tree

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> Mesh:
        f = _fields(tree, where, "Mesh", {"vertices", "faces"}, {"normals", "colors", "uvs"})
        mesh = object.__new__(cls)
        for name in ("vertices", "faces", "normals", "colors", "uvs"):
            object.__setattr__(mesh, name, f.get(name))
        mesh._check(strict=True, where=where)
        return mesh
