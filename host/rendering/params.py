"""Reading an effect's parameter table (TOML) into its frozen parameter dataclass.

One rule ties the scene file to the code: a parameter's TOML key is the dataclass field's name,
and the field's annotation says how to read it (``float``, ``int``, ``bool``, ``str``,
``Vector`` = one float per scene dimension, ``Matrix`` = dim x dim floats, ``Path`` relative to
the scene file, a nested parameter dataclass for an inline table, ``tuple[Class, ...]`` for an
array of tables, ``X | None`` for an optional key). This module checks types and shapes; the
dataclasses' ``__post_init__`` check values (finite, non-negative, ...) with the helpers below,
so parameters built in Python are checked exactly like those read from a file.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any

from host.rendering.errors import ParamError

Vector = tuple[float, ...]
Matrix = tuple[tuple[float, ...], ...]
#: nested arrays of numbers of any shape (a small pixel grid written out in a scene file)
Grid = tuple[tuple[tuple[float, ...], ...], ...]


# ---- value checks for __post_init__ ------------------------------------------------------


def require_finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value is not None and not math.isfinite(value):
            raise ParamError(name, f"must be a finite number, got {value!r}")


def require_nonnegative(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value is not None and not (math.isfinite(value) and value >= 0.0):
            raise ParamError(name, f"must be finite and >= 0, got {value!r}")


def require_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise ParamError(name, f"must be finite and > 0, got {value!r}")


def require_finite_vector(obj: object, *names: str, nonzero: bool = False) -> None:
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


# ---- reading a table ---------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp)


def _read_float(key: str, raw: Any) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise ParamError(key, f"must be a number, got {type(raw).__name__} {raw!r}")
    return float(raw)


def _read_grid(key: str, raw: Any, depth: int) -> Any:
    if depth == 0:
        return _read_float(key, raw)
    if not isinstance(raw, list):
        raise ParamError(key, f"must be an array nested {depth} deep, got {raw!r}")
    return tuple(_read_grid(f"{key}[{i}]", r, depth - 1) for i, r in enumerate(raw))


def _read(tp: Any, key: str, raw: Any, dim: int, base_dir: Path | None) -> Any:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        (inner,) = (a for a in typing.get_args(tp) if a is not type(None))
        return _read(inner, key, raw, dim, base_dir)
    if tp is float:
        return _read_float(key, raw)
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ParamError(key, f"must be an integer, got {type(raw).__name__} {raw!r}")
        return raw
    if tp is bool:
        if not isinstance(raw, bool):
            raise ParamError(key, f"must be true or false, got {type(raw).__name__} {raw!r}")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise ParamError(key, f"must be a string, got {type(raw).__name__} {raw!r}")
        return raw
    if tp is Path:
        if not isinstance(raw, str):
            raise ParamError(key, f"must be a file name (string), got {raw!r}")
        path = Path(raw)
        return path if path.is_absolute() or base_dir is None else base_dir / path
    if dataclasses.is_dataclass(tp):
        if not isinstance(raw, dict):
            raise ParamError(key, f"must be a table, got {type(raw).__name__} {raw!r}")
        return build(tp, raw, dim=dim, base_dir=base_dir, prefix=f"{key}.")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(raw, list):
            raise ParamError(key, f"must be an array, got {type(raw).__name__} {raw!r}")
        if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            return tuple(_read(args[0], f"{key}[{i}]", r, dim, base_dir) for i, r in enumerate(raw))
        if tp == Vector:
            if len(raw) != dim:
                raise ParamError(
                    key, f"must have {dim} components for this {dim}-D scene, got {len(raw)}"
                )
            return tuple(_read_float(f"{key}[{i}]", r) for i, r in enumerate(raw))
        if tp == Matrix:
            if len(raw) != dim or not all(isinstance(r, list) and len(r) == dim for r in raw):
                raise ParamError(key, f"must be a {dim} x {dim} array of numbers, got {raw!r}")
            return tuple(
                tuple(_read_float(f"{key}[{i}][{j}]", c) for j, c in enumerate(row))
                for i, row in enumerate(raw)
            )
        if tp == Grid:
            return _read_grid(key, raw, 3)
        if all(a is int for a in args):  # a fixed-size tuple of ints
            if len(raw) != len(args):
                raise ParamError(key, f"must have {len(args)} integers, got {raw!r}")
            return tuple(_read(int, f"{key}[{i}]", r, dim, base_dir) for i, r in enumerate(raw))
    raise TypeError(f"parameter {key}: no reader for annotation {_type_name(tp)}")


def _readable(tp: Any, seen: set[type]) -> bool:
    """Whether ``_read`` has a reader for the annotation ``tp`` (mirrors its branches)."""
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return len(inner) == 1 and _readable(inner[0], seen)
    if tp in (float, int, bool, str, Path) or tp in (Vector, Matrix, Grid):
        return True
    if dataclasses.is_dataclass(tp):
        if tp in seen:
            return True
        seen.add(tp)
        return not _unreadable(tp, seen)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            return _readable(args[0], seen)
        return bool(args) and all(a is int for a in args)
    return False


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


def build(cls: type, table: dict[str, Any], *, dim: int, base_dir: Path | None, prefix: str = ""):
    """An instance of the parameter dataclass ``cls`` from a TOML table.

    Raises ParamError naming the key (with ``prefix``) for an unknown, missing or ill-typed
    key, or for a value ``cls.__post_init__`` refuses.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise ParamError(f"{prefix}{key}", f"unknown key; known keys: {', '.join(fields)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ParamError(key, "missing (required)")
            continue
        kwargs[name] = _read(hints[name], key, table[name], dim, base_dir)
    try:
        return cls(**kwargs)
    except ParamError as exc:
        if prefix and not exc.key.startswith(prefix):
            raise ParamError(f"{prefix}{exc.key}", exc.problem) from None
        raise
