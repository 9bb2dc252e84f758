"""The data types a service method declares and exchanges (DESIGN.md, "Wire protocol").

Each type is a class used three ways: as a declaration (``@input(PointCloud, 'cloud')``),
as the value users build (``PointCloud(xyz=..., rgb=...)``), and as its own wire form
(``to_wire`` gives a tree of dicts, lists, scalars, bytes and ndarrays that either codec in
``_codec`` can carry; ``from_wire`` reads one back and validates it strictly). ``T[...]`` is an
array of ``T``, a Python list on both sides. Scalar types (String, Int, ...) have no instances:
their values are plain Python values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pybase64

from ._arrays import as_array, check_finite, check_shape, describe
from ._exceptions import ValidationError


class _BrassTypeMeta(type):
    """Gives every Brass type its array form ``T[...]`` (a metaclass, so that type checkers
    understand the subscription too)."""

    def __getitem__(cls, item: Any) -> ArrayOf:
        if item is not Ellipsis:
            raise TypeError(f"{cls.__name__}[...] is the only array form, got {item!r}")
        return ArrayOf(cls)  # type: ignore[arg-type]


class BrassType(metaclass=_BrassTypeMeta):
    """Base of every declarable type; subclasses define the three conversions."""

    type_name: ClassVar[str]

    @classmethod
    def validate(cls, value: Any, where: str) -> Any:
        """A Python-side value checked (and converted where harmless) for sending."""
        raise ValidationError(f"{where}: {cls.__name__} is not a concrete Brass type")

    @classmethod
    def to_wire(cls, value: Any) -> Any:
        return value

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> Any:
        """A decoded wire tree, checked strictly, as the value a method receives."""
        return cls.validate(tree, where)


@dataclass(frozen=True)
class ArrayOf:
    """``T[...]``: a list of values of one type."""

    item: type[BrassType]

    @property
    def type_name(self) -> str:
        return f"{self.item.type_name}[...]"

    def validate(self, value: Any, where: str) -> list[Any]:
        return [self.item.validate(v, f"{where}[{i}]") for i, v in enumerate(_items(value, where))]

    def to_wire(self, value: list[Any]) -> list[Any]:
        return [self.item.to_wire(v) for v in value]

    def from_wire(self, tree: Any, where: str) -> list[Any]:
        return [self.item.from_wire(v, f"{where}[{i}]") for i, v in enumerate(_items(tree, where))]


def _items(value: Any, where: str) -> list[Any] | tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise ValidationError(f"{where}: expected a list, got {describe(value)}")
    return value


def _fields(tree: Any, where: str, name: str, required: set[str],
            optional: set[str]) -> dict[str, Any]:
    if not isinstance(tree, dict):
        raise ValidationError(f"{where}: expected {name}, got {describe(tree)}")
    missing = required - tree.keys()
    unknown = tree.keys() - required - optional
    if missing:
        raise ValidationError(f"{where}: {name} is missing field(s) {sorted(missing)}")
    if unknown:
        raise ValidationError(f"{where}: {name} has unknown field(s) {sorted(unknown)}; "
                              f"expected {sorted(required | optional)}")
    return tree


# ---------------------------------------------------------------- scalars


class String(BrassType):
    type_name = "String"

    @classmethod
    def validate(cls, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise ValidationError(f"{where}: expected String, got {describe(value)}")
        return value


class Int(BrassType):
    type_name = "Int"

    @classmethod
    def validate(cls, value: Any, where: str) -> int:
        if isinstance(value, np.integer):
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValidationError(f"{where}: expected Int, got {describe(value)}")
        return value


class Float(BrassType):
    type_name = "Float"

    @classmethod
    def validate(cls, value: Any, where: str) -> float:
        if isinstance(value, (np.floating, np.integer)):
            return float(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValidationError(f"{where}: expected Float, got {describe(value)}")
        return float(value)


class Bool(BrassType):
    type_name = "Bool"

    @classmethod
    def validate(cls, value: Any, where: str) -> bool:
        if isinstance(value, np.bool_):
            return bool(value)
        if not isinstance(value, bool):
            raise ValidationError(f"{where}: expected Bool, got {describe(value)}")
        return value


class Bytes(BrassType):
    """Raw bytes; in verbose JSON written as ``{"base64": "..."}``."""

    type_name = "Bytes"

    @classmethod
    def validate(cls, value: Any, where: str) -> bytes:
        if isinstance(value, (bytes, bytearray, memoryview)):
            return bytes(value)
        if isinstance(value, dict) and set(value) == {"base64"}:
            try:
                return pybase64.b64decode(value["base64"], validate=True)
            except (ValueError, TypeError):
                raise ValidationError(f"{where}: 'base64' is not valid base64") from None
        raise ValidationError(f"{where}: expected Bytes, got {describe(value)}")


class Json(BrassType):
    """Any JSON value (objects, lists, strings, numbers, booleans, null)."""

    type_name = "Json"

    @classmethod
    def validate(cls, value: Any, where: str) -> Any:
        _check_json(value, where, depth=0)
        return value


# Exactly these types are JSON leaves that need no further look (bool and None included);
# anything else (floats, containers, subclasses) takes the checks below.
_PLAIN_LEAVES = frozenset({str, int, bool, type(None)})


def _check_json(value: Any, where: str, depth: int) -> None:
    """Every call validates its Json inputs and outputs, so plain leaves (strings, ints,
    booleans, None) inside dicts and lists are decided by exact type without a call each;
    floats and containers take one."""
    if depth > 64:
        raise ValidationError(f"{where}: Json nested deeper than 64 levels")
    kind = type(value)
    if (kind is dict or kind is list) and value and depth == 64:
        raise ValidationError(f"{where}: Json nested deeper than 64 levels")  # its items
    if kind is dict:
        for key, item in value.items():
            if type(key) is not str and not isinstance(key, str):
                raise ValidationError(f"{where}: Json object keys must be strings")
            if type(item) not in _PLAIN_LEAVES:
                _check_json(item, where, depth + 1)
    elif kind is list:
        for item in value:
            if type(item) not in _PLAIN_LEAVES:
                _check_json(item, where, depth + 1)
    elif kind in _PLAIN_LEAVES:
        pass
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValidationError(f"{where}: Json numbers must be finite")
    elif isinstance(value, dict | list):  # subclasses: checked the same way
        _check_json(dict(value) if isinstance(value, dict) else list(value), where, depth)
    elif not isinstance(value, (str, int, bool)):
        raise ValidationError(f"{where}: expected Json, got {describe(value)}")


class Vector(BrassType):
    """A 1-D real array (float64 unless sent otherwise)."""

    type_name = "Vector"

    @classmethod
    def validate(cls, value: Any, where: str) -> np.ndarray:
        array = as_array(value, where, default_dtype="float64")
        check_shape(array, where, (None,))
        return array


class Matrix(BrassType):
    """A 2-D real array (float64 unless sent otherwise)."""

    type_name = "Matrix"

    @classmethod
    def validate(cls, value: Any, where: str) -> np.ndarray:
        array = as_array(value, where, default_dtype="float64")
        check_shape(array, where, (None, None))
        return array


# ---------------------------------------------------------------- geometry


def _vec(value: Any, where: str, n: int) -> np.ndarray:
    array = as_array(value, where, dtypes=("float64",), default_dtype="float64")
    check_shape(array, where, (n,))
    check_finite(array, where)
    return array


def _unit_quaternion(value: Any, where: str) -> np.ndarray:
    quat = _vec(value, where, 4)
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        raise ValidationError(f"{where}: expected a unit quaternion (x, y, z, w), got norm "
                              f"{norm:.4g}")
    # Re-normalising a quaternion that is unit to rounding would change its last bits, so
    # values would not survive a round trip exactly.
    return quat if abs(norm - 1.0) < 1e-12 else quat / norm


@dataclass(frozen=True, eq=False)
class Pose(BrassType):
    """A 6-DoF pose: ``position`` (x, y, z) and unit quaternion ``orientation`` (x, y, z, w)
    in coordinate frame ``frame``."""

    position: Any = (0.0, 0.0, 0.0)
    orientation: Any = (0.0, 0.0, 0.0, 1.0)
    frame: str = ""
    type_name: ClassVar[str] = "Pose"

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec(self.position, "Pose.position", 3))
        object.__setattr__(self, "orientation",
                           _unit_quaternion(self.orientation, "Pose.orientation"))
        String.validate(self.frame, "Pose.frame")

    def matrix(self) -> np.ndarray:
        """The 4×4 homogeneous transform from this pose's local frame to ``frame``."""
        out = np.eye(4)
        out[:3, :3] = quaternion_matrix(self.orientation)
        out[:3, 3] = self.position
        return out

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Pose) and self.frame == other.frame
                and np.array_equal(self.position, other.position)
                and np.array_equal(self.orientation, other.orientation))

    @classmethod
    def validate(cls, value: Any, where: str) -> Pose:
        if isinstance(value, Pose):
            return value
        return cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: Pose) -> dict[str, Any]:
        return {"position": value.position.tolist(), "orientation": value.orientation.tolist(),
                "frame": value.frame}

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> Pose:
        f = _fields(tree, where, "Pose", {"position", "orientation"}, {"frame"})
        return cls(_vec(f["position"], f"{where}.position", 3),
                   _unit_quaternion(f["orientation"], f"{where}.orientation"),
                   String.validate(f.get("frame", ""), f"{where}.frame"))


@dataclass(frozen=True, eq=False)
class Transform(BrassType):
    """A rigid transform taking points in ``child_frame`` to ``parent_frame``."""

    translation: Any = (0.0, 0.0, 0.0)
    rotation: Any = (0.0, 0.0, 0.0, 1.0)
    parent_frame: str = ""
    child_frame: str = ""
    type_name: ClassVar[str] = "Transform"

    def __post_init__(self) -> None:
        object.__setattr__(self, "translation",
                           _vec(self.translation, "Transform.translation", 3))
        object.__setattr__(self, "rotation",
                           _unit_quaternion(self.rotation, "Transform.rotation"))

    def matrix(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = quaternion_matrix(self.rotation)
        out[:3, 3] = self.translation
        return out

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Transform) and self.parent_frame == other.parent_frame
                and self.child_frame == other.child_frame
                and np.array_equal(self.translation, other.translation)
                and np.array_equal(self.rotation, other.rotation))

    @classmethod
    def validate(cls, value: Any, where: str) -> Transform:
        return value if isinstance(value, Transform) else cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: Transform) -> dict[str, Any]:
        return {"translation": value.translation.tolist(), "rotation": value.rotation.tolist(),
                "parent_frame": value.parent_frame, "child_frame": value.child_frame}

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> Transform:
        f = _fields(tree, where, "Transform", {"translation", "rotation"},
                    {"parent_frame", "child_frame"})
        return cls(_vec(f["translation"], f"{where}.translation", 3),
                   _unit_quaternion(f["rotation"], f"{where}.rotation"),
                   String.validate(f.get("parent_frame", ""), f"{where}.parent_frame"),
                   String.validate(f.get("child_frame", ""), f"{where}.child_frame"))


def quaternion_matrix(quat: np.ndarray) -> np.ndarray:
    """3×3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = quat
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class CameraIntrinsics(BrassType):
    """Pinhole intrinsics of a ``width``×``height`` camera, with optional distortion
    coefficients in the ``plumb_bob`` (k1, k2, t1, t2, k3) order."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    type_name: ClassVar[str] = "CameraIntrinsics"

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValidationError(f"CameraIntrinsics: width and height must be positive, got "
                                  f"{self.width}×{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValidationError("CameraIntrinsics: fx and fy must be positive")
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @classmethod
    def validate(cls, value: Any, where: str) -> CameraIntrinsics:
        return value if isinstance(value, CameraIntrinsics) else cls.from_wire(value, where)

    @classmethod
    def to_wire(cls, value: CameraIntrinsics) -> dict[str, Any]:
        return {"width": value.width, "height": value.height, "fx": value.fx, "fy": value.fy,
                "cx": value.cx, "cy": value.cy, "distortion": list(value.distortion)}

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> CameraIntrinsics:
        f = _fields(tree, where, "CameraIntrinsics",
                    {"width", "height", "fx", "fy", "cx", "cy"}, {"distortion"})
        distortion = as_array(f.get("distortion", []), f"{where}.distortion",
                              default_dtype="float64")
        check_shape(distortion, f"{where}.distortion", (None,))
        try:
            fx, fy, cx, cy = (Float.validate(f[k], f"{where}.{k}") for k in
                              ("fx", "fy", "cx", "cy"))
            return cls(Int.validate(f["width"], f"{where}.width"),
                       Int.validate(f["height"], f"{where}.height"), fx, fy, cx, cy,
                       distortion=tuple(distortion.tolist()))
        except ValidationError as exc:
            raise ValidationError(f"{where}: {exc.message}") from None


# ---------------------------------------------------------------- images and 3-D data
# In their own module; imported here, after everything they build on is defined.
from ._sensor_types import DepthImage, Image, Mesh, PointCloud  # noqa: E402

# ---------------------------------------------------------------- names

TypeSpec = type[BrassType] | ArrayOf

SCALAR_TYPES: tuple[type[BrassType], ...] = (String, Int, Float, Bool, Bytes, Json)
_STRUCTURED: tuple[type[BrassType], ...] = (Vector, Matrix, Pose, Transform, CameraIntrinsics,
                                            Image, DepthImage, PointCloud, Mesh)
ALL_TYPES: dict[str, type[BrassType]] = {t.type_name: t for t in SCALAR_TYPES + _STRUCTURED}


def as_type_spec(declared: Any) -> TypeSpec:
    """The type a declaration names: a Brass type, ``T[...]`` or a canonical type string.
    Raises TypeError for anything else (the decorator turns it into a DeclarationError)."""
    if isinstance(declared, ArrayOf):
        return declared
    if isinstance(declared, type) and issubclass(declared, BrassType) and declared in \
            ALL_TYPES.values():
        return declared
    if isinstance(declared, str):
        return parse_type_name(declared)
    raise TypeError(f"expected a Brass type such as PointCloud or Pose[...], got {declared!r}")


def parse_type_name(name: str) -> TypeSpec:
    """The type of a canonical type string (``PointCloud``, ``Pose[...]``)."""
    base = name[:-5] if name.endswith("[...]") else name
    if base not in ALL_TYPES:
        raise TypeError(f"unknown type {name!r}; known types: {', '.join(sorted(ALL_TYPES))}")
    return ArrayOf(ALL_TYPES[base]) if base != name else ALL_TYPES[base]


__all__ = ["ArrayOf", "Bool", "BrassType", "Bytes", "CameraIntrinsics", "DepthImage", "Float",
           "Image", "Int", "Json", "Matrix", "Mesh", "PointCloud", "Pose", "String",
           "Transform", "Vector"]
