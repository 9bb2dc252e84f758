"""Checks for numpy arrays that arrive in inputs: dtype, rank and shape, with messages that
name the input and say what was expected."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._exceptions import ValidationError

REAL_KINDS = "fiu"


def describe(value: Any) -> str:
    """A short description of what a value is, for error messages."""
    if isinstance(value, np.ndarray):
        return f"{value.dtype} array of shape {tuple(value.shape)}"
    if isinstance(value, dict):
        return f"object with keys {sorted(value)[:8]}"
    if isinstance(value, list):
        return f"list of {len(value)}"
    return type(value).__name__


def as_array(value: Any, where: str, *, dtypes: Sequence[str] | None = None,
             kinds: str = REAL_KINDS, default_dtype: str | None = None,
             strict: bool = False) -> np.ndarray:
    """``value`` as an ndarray of an allowed dtype.

    Lists (verbose JSON) are converted to ``default_dtype``. An ndarray of another dtype is
    converted unless ``strict``, which is how wire data is read: a float64 cloud where
    float32 is declared is a client bug worth a 422, not a silent copy.
    """
    if isinstance(value, np.ndarray):
        array = value
    elif isinstance(value, (list, tuple, int, float)) and not isinstance(value, bool):
        try:
            array = np.asarray(value, dtype=default_dtype)
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"{where}: expected a numeric array, got {describe(value)}"
                                  f" ({exc})") from None
        if array.dtype == object:
            raise ValidationError(f"{where}: expected a rectangular numeric array, got ragged"
                                  " nested lists")
        return _convert(array, where, dtypes, kinds, default_dtype)
    else:
        raise ValidationError(f"{where}: expected a numeric array, got {describe(value)}")
    if strict and dtypes is not None and array.dtype.name not in dtypes:
        raise ValidationError(f"{where}: expected dtype {' or '.join(dtypes)}, got "
                              f"{array.dtype.name}")
    return _convert(array, where, dtypes, kinds, default_dtype)


def _convert(array: np.ndarray, where: str, dtypes: Sequence[str] | None, kinds: str,
             default_dtype: str | None) -> np.ndarray:
    if dtypes is not None and array.dtype.name not in dtypes:
        if array.dtype.kind not in REAL_KINDS or default_dtype is None:
            raise ValidationError(f"{where}: expected dtype {' or '.join(dtypes)}, got "
                                  f"{array.dtype.name}")
        return array.astype(default_dtype)
    if array.dtype.kind not in kinds:
        raise ValidationError(f"{where}: expected a numeric array, got dtype {array.dtype}")
    return array


def check_shape(array: np.ndarray, where: str, *shapes: tuple[int | None, ...]) -> None:
    """Require one of ``shapes`` (None matches any length in that axis)."""
    for shape in shapes:
        if len(shape) == array.ndim and all(s is None or s == a
                                            for s, a in zip(shape, array.shape)):
            return
    wanted = " or ".join(_shape_text(s) for s in shapes)
    raise ValidationError(f"{where}: expected shape {wanted}, got {tuple(array.shape)}")


def _shape_text(shape: tuple[int | None, ...]) -> str:
    names = iter("NMK")
    parts = [str(s) if s is not None else next(names, "?") for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def check_finite(array: np.ndarray, where: str) -> None:
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        raise ValidationError(f"{where}: expected finite numbers, got NaN or infinity")
