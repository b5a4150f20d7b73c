"""Reading an effect's parameter table (TOML) into its frozen parameter dataclass, through the
project's schema layer (``protocol.schema``: msgspec).

One rule ties the scene file to the code: a parameter's TOML key is the dataclass field's name,
and the field's annotation says how to read it (``float``, ``int``, ``bool``, ``str``,
``Vector`` = one float per scene dimension, ``Matrix`` = dim x dim floats, ``Path`` relative to
the scene file, a nested parameter dataclass for an inline table, ``tuple[Class, ...]`` for an
array of tables, ``X | None`` for an optional key). msgspec converts the table into the
dataclass (types, missing keys, nested tables) and runs its ``__post_init__``; what msgspec
cannot know of a dataclass is checked first, on one walk of the annotations: keys the
dataclass does not have (msgspec passes over them) and the shapes that depend on the scene's
dimension (``Vector``, ``Matrix``). The dataclasses' ``__post_init__`` check values (finite,
non-negative, ...) with the helpers below, so parameters built in Python are checked exactly
like those read from a file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec

from host.rendering.errors import ParamError
from protocol.schema import describe, shown

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]
#: nested arrays of numbers of any shape (a small pixel grid written out in a scene file)
Grid = tuple[tuple[tuple[float, ...], ...], ...]


# ---- value checks for __post_init__ ------------------------------------------------------


def require_finite(obj: object, *names: str) -> None:
    """Each field ``names`` of ``obj`` is a finite number (or None), else ParamError."""
    for name in names:
        value = getattr(obj, name)
        if value is not None and not math.isfinite(value):
            raise ParamError(name, f"must be a finite number, got {value!r}")


def require_nonnegative(obj: object, *names: str) -> None:
    """Each field ``names`` of ``obj`` is finite and >= 0 (or None), else ParamError."""
    for name in names:
        value = getattr(obj, name)
        if value is not None and not (math.isfinite(value) and value >= 0.0):
            raise ParamError(name, f"must be finite and >= 0, got {value!r}")


def require_positive(obj: object, *names: str) -> None:
    """Each field ``names`` of ``obj`` is finite and > 0 (or None), else ParamError."""
    for name in names:
        value = getattr(obj, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise ParamError(name, f"must be finite and > 0, got {value!r}")


def require_finite_vector(obj: object, *names: str, nonzero: bool = False) -> None:
    """Each field ``names`` of ``obj`` has 2 or 3 finite components (or is None), none of them
    all zero if ``nonzero``, else ParamError."""
    for name in names:
        value = getattr(obj, name)
        if value is None:
            continue
        if len(value) not in (2, 3):
            raise ParamError(name, f"must have 2 or 3 components, got {len(value)}")
        if not all(math.isfinite(c) for c in value):
            raise ParamError(name, f"must be finite, got {list(value)}")
        if nonzero and not any(value):
            raise ParamError(name, "must not be the zero vector")


# ---- what a scene file can give ----------------------------------------------------------


def _type_name(tp: Any) -> str:
    return tp.__name__ if isinstance(tp, type) else str(tp)


def _optional(tp: Any) -> Any:
    """``X | None`` -> X; anything else as it is (a union of two types has no reader)."""
    if typing.get_origin(tp) in (types.UnionType, typing.Union):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return inner[0] if len(inner) == 1 else tp
    return tp


def _table_items(tp: Any) -> type | None:
    """The dataclass ``C`` of an array of tables ``tuple[C, ...]``, else None."""
    args = typing.get_args(tp)
    if (
        typing.get_origin(tp) is tuple
        and len(args) == 2
        and args[1] is Ellipsis
        and dataclasses.is_dataclass(args[0])
    ):
        return args[0]  # type: ignore[return-value]
    return None


def _readable(tp: Any, seen: set[type]) -> bool:
    """Whether a scene file can give a value of the annotation ``tp``."""
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return len(inner) == 1 and _readable(inner[0], seen)
    if tp in (float, int, bool, str, Path) or tp in (Vector, Matrix, Grid):
        return True
    if dataclasses.is_dataclass(tp):
        if tp in seen:
            return True
        seen.add(tp)  # type: ignore[arg-type]
        return not _unreadable(tp, seen)  # type: ignore[arg-type]
    items = _table_items(tp)
    if items is not None:
        return _readable(items, seen)
    args = typing.get_args(tp)
    return origin is tuple and bool(args) and all(a is int for a in args)  # a fixed-size tuple


def _unreadable(cls: type, seen: set[type]) -> list[str]:
    try:
        hints = typing.get_type_hints(cls)
    except Exception as exc:  # a forward reference that does not resolve, a typo
        return [f"its annotations cannot be resolved ({type(exc).__name__}: {exc})"]
    return [
        f"{f.name}: {_type_name(hints[f.name])}"
        for f in dataclasses.fields(cls)
        if not _readable(hints[f.name], seen)
    ]


def unreadable_fields(cls: type) -> list[str]:
    """The fields of the parameter dataclass ``cls`` (nested ones included) whose annotation
    no scene-file reader handles, as ``"name: annotation"``; empty when all can be read."""
    return _unreadable(cls, set())


# ---- reading a table ---------------------------------------------------------------------


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The annotation of each field of the dataclass ``cls``, in field order."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _check_keys_and_shapes(cls: type, table: dict[str, Any], dim: int, prefix: str) -> None:
    """What msgspec cannot check of a dataclass: keys it does not have, and the lengths the
    scene's dimension sets, in ``table`` and the tables nested in it. Values of another type
    are left to msgspec, which names them."""
    fields = _hints(cls)
    for key, raw in table.items():
        tp = fields.get(key)
        if tp is None:
            raise ParamError(f"{prefix}{key}", f"unknown key; known keys: {', '.join(fields)}")
        _check_value(_optional(tp), f"{prefix}{key}", raw, dim)


def _check_value(tp: Any, key: str, raw: Any, dim: int) -> None:
    if not isinstance(raw, dict | list):
        return
    if dataclasses.is_dataclass(tp):
        if isinstance(raw, dict):
            _check_keys_and_shapes(tp, raw, dim, f"{key}.")  # type: ignore[arg-type]
    elif tp == Vector:
        if len(raw) != dim:
            raise ParamError(
                key, f"must have {dim} components for this {dim}-D scene, got {len(raw)}"
            )
    elif tp == Matrix:
        if len(raw) != dim or not all(isinstance(r, list) and len(r) == dim for r in raw):
            raise ParamError(key, f"must be a {dim} x {dim} array of numbers, got {shown(raw)}")
    else:
        items = _table_items(tp)
        if items is not None and isinstance(raw, list):
            for i, item in enumerate(raw):
                _check_value(items, f"{key}[{i}]", item, dim)


def _paths(base_dir: Path | None) -> Callable[[type, Any], Any]:
    """msgspec's hook for the one type it does not know: a ``Path``, relative to the scene
    file's folder."""

    def decode(tp: type, raw: Any) -> Any:
        if tp is not Path:
            raise TypeError(f"no reader for {_type_name(tp)}")
        if not isinstance(raw, str):
            raise TypeError(f"must be a file name (string), got {shown(raw)}")
        path = Path(raw)
        return path if path.is_absolute() or base_dir is None else base_dir / path

    return decode


def build(cls: type, table: dict[str, Any], *, dim: int, base_dir: Path | None, prefix: str = ""):
    """An instance of the parameter dataclass ``cls`` from a TOML table.

    Raises ParamError naming the key (with ``prefix``) for an unknown, missing or ill-typed
    key, or for a value ``__post_init__`` refuses (of ``cls`` or of a table nested in it).
    """
    _check_keys_and_shapes(cls, table, dim, prefix)
    try:
        return msgspec.convert(table, cls, strict=True, dec_hook=_paths(base_dir))
    except msgspec.ValidationError as exc:
        path, problem = describe(exc, table, cls)
        refused = exc.__cause__
        if isinstance(refused, ParamError):  # a __post_init__ naming its own key
            path = f"{path}.{refused.key}" if path else refused.key
            problem = refused.problem
        raise ParamError(f"{prefix}{path}", problem) from None
