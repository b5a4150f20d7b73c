"""The one schema layer for everything the project reads (docs/design.md, "Schemas").

Device files, scene files, the teleoperation file, the operator's path programs and the
management messages (after msgpack has decoded them) are declared as ``msgspec.Struct``
types with ``Meta`` constraints (the aliases below), and turned from plain values (what
``tomllib`` or ``msgpack`` returned) into typed, frozen values by ``convert``. msgspec checks
types, bounds, unknown keys and missing keys in C; ``convert`` turns its
``ValidationError`` into the project's message style, which names the key path, the bound and
the value given::

    joints[2].torque_limit_nm must be a number, got 'long'
    geometry.l1_m must be a number > 0, got 0.0
    joints[0].bogus is not a known key; known: counts_per_turn, direction, ...

and raises it as the caller's error type (``DeviceError`` for a device file,
``LocalProtocolError`` for a management message, ...), with the file in front when ``where``
is given. A check that msgspec cannot state (lo < hi, a name that must be known) goes in the
Struct's ``__post_init__`` as a ``ValueError`` whose text is the problem (``must be ...``); it
arrives here with its path like any other.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Mapping
from typing import Annotated, Any, TypeVar

import msgspec
from msgspec import Meta

from protocol.errors import ConfigurationError, HapticError

T = TypeVar("T")

_FMAX = sys.float_info.max

# ---- constrained types (the bounds every reader shares) ---------------------------------

#: a finite float: NaN and infinities are refused (msgspec's float takes both)
Finite = Annotated[float, Meta(ge=-_FMAX, le=_FMAX)]
#: a finite float > 0
Positive = Annotated[float, Meta(gt=0.0, le=_FMAX)]
#: a finite float >= 0
NonNegative = Annotated[float, Meta(ge=0.0, le=_FMAX)]
#: an integer >= 1
Count = Annotated[int, Meta(ge=1)]
#: an integer >= 0
NonNegativeInt = Annotated[int, Meta(ge=0)]
#: a non-empty string
Word = Annotated[str, Meta(min_length=1)]
#: a port number 1..65535
Port = Annotated[int, Meta(ge=1, le=65535)]


class SchemaError(ConfigurationError):
    """A value does not match its schema; ``path`` is the key path (``joints[2].limits``),
    ``problem`` the rest of the message."""

    def __init__(self, message: str, path: str = "", problem: str = "") -> None:
        super().__init__(message)
        self.path = path
        self.problem = problem


class Strict(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """Base of the project's schemas: unknown keys refused, values frozen once read."""


def shown(value: Any) -> str:
    """A value as a message shows it: strings quoted, booleans as TOML writes them, tables
    and long arrays abbreviated, control characters escaped (the value may come from a
    hostile file or peer)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:40] + "...")
    if isinstance(value, bytes):
        return f"{len(value)} bytes"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ---- msgspec's messages in the project's words ------------------------------------------

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_EXPECTED = re.compile(r"^Expected `(?P<type>[^`]+)`(?P<rest>.*)$", re.S)
_GOT = re.compile(r", got `(?P<got>[^`]+)`$")
_BOUND = re.compile(r"^\s*(?P<op>>=|<=|>|<)\s*(?P<num>\S+)$")
_LENGTH = re.compile(r"^ of length (?P<op>>=|<=)?\s*(?P<num>\d+)(?:, got \d+)?$")
_MISSING_FIELD = re.compile(r"^Object missing required field `(?P<name>[^`]+)`$")
_UNKNOWN_FIELD = re.compile(r"^Object contains unknown field `(?P<name>[^`]+)`$")
_MARKED = re.compile(r"^\x00(?P<key>[^\x00]+)\x00(?P<problem>.*)$", re.S)
_TOKEN = re.compile(r"\.([A-Za-z_][\w-]*)|\[(\d+)\]|\[(?:'|\")?([^\]'\"]*)(?:'|\")?\]")

_TYPE_WORDS = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "array": "an array",
    "object": "a table",
    "null": "absent",
}


def _number_text(text: str) -> str:
    try:
        x = float(text)
    except ValueError:
        return text
    return f"{x:g}" if not x.is_integer() else str(int(x))


def _walk(data: Any, path: str) -> tuple[bool, Any]:
    """The value at ``path`` (msgspec's ``.a[0].b``) in ``data``: (found, value)."""
    value = data
    for attr, index, key in _TOKEN.findall(path):
        try:
            if attr:
                value = value[attr]
            elif index:
                value = value[int(index)]
            else:
                value = value[key]
        except (KeyError, IndexError, TypeError):
            return False, None
    return True, value


def _dotted(path: str) -> str:
    return path[1:] if path.startswith(".") else path


def _type_at(schema: Any, path: str) -> Any:
    """The declared type at ``path`` (msgspec's ``.a[0].b``) in ``schema``, or None."""
    tp = schema
    for attr, index, key in _TOKEN.findall(path):
        tp = _unwrap(tp)
        if attr and isinstance(tp, type) and issubclass(tp, msgspec.Struct):
            tp = _struct_hints(tp).get(attr)
        elif index or key:
            args = [a for a in getattr(tp, "__args__", ()) if a is not Ellipsis]
            tp = args[-1] if args else None
        else:
            return None
        if tp is None:
            return None
    return _unwrap(tp)


def _known_keys(schema: Any, path: str) -> list[str]:
    """The field names of the Struct type at ``path`` in ``schema`` (for 'known: ...')."""
    tp = _type_at(schema, path)
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return [f.encode_name for f in msgspec.structs.fields(tp)]
    return []


def _choices(schema: Any, path: str) -> list[Any]:
    """The values a ``Literal`` or an ``Enum`` at ``path`` allows."""
    import enum
    import typing

    tp = _type_at(schema, path)
    if typing.get_origin(tp) is typing.Literal:
        return list(typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return [m.value for m in tp]
    return []


def _unwrap(tp: Any) -> Any:
    """``Annotated[X, ...]`` and ``X | None`` -> X (the Struct inside, when there is one)."""
    for _ in range(4):
        origin = getattr(tp, "__origin__", None)
        metadata = getattr(tp, "__metadata__", None)
        if metadata is not None and origin is not None:
            tp = origin
            continue
        args = getattr(tp, "__args__", None)
        if args and type(None) in args:
            rest = [a for a in args if a is not type(None)]
            if len(rest) == 1:
                tp = rest[0]
                continue
        break
    return tp


def _struct_hints(cls: type) -> dict[str, Any]:
    import typing

    try:
        hints = typing.get_type_hints(cls, include_extras=True)
    except Exception:  # a forward reference that cannot be resolved: no names then
        return {}
    out = {}
    for f in msgspec.structs.fields(cls):
        out[f.encode_name] = hints.get(f.name)
    return out


def describe(exc: msgspec.ValidationError, data: Any, schema: Any = None) -> tuple[str, str]:
    """(key path, problem) of msgspec's ``exc`` raised converting ``data``, worded as the
    project's messages are: ``must be a number > 0, got -1.0``."""
    m = _AT.match(str(exc))
    what = (m.group("what") if m else str(exc)).strip()
    raw_path = (m.group("path") or "") if m else ""
    path = _dotted(raw_path)
    found, value = _walk(data, raw_path)
    got = f", got {shown(value)}" if found else ""
    missing = _MISSING_FIELD.match(what)
    if missing:
        name = missing.group("name")
        return (f"{path}.{name}" if path else name), "is missing (required)"
    unknown = _UNKNOWN_FIELD.match(what)
    if unknown:
        name = unknown.group("name")
        known = _known_keys(schema, raw_path) if schema is not None else []
        tail = f"; known: {', '.join(known)}" if known else ""
        return (f"{path}.{name}" if path else name), f"is not a known key{tail}"
    expected = _EXPECTED.match(what)
    if expected:
        kind = expected.group("type")
        rest = _GOT.sub("", expected.group("rest"))
        words = _TYPE_WORDS.get(kind.split(" ")[0], f"`{kind}`")
        if found and isinstance(value, float) and not math.isfinite(value) and kind == "float":
            return path, f"must be a finite number{got}"
        bound = _BOUND.match(rest)
        if bound:
            op, num = bound.group("op"), float(bound.group("num"))
            if abs(num) >= _FMAX:
                return path, f"must be a finite number{got}"
            return path, f"must be {words} {op} {_number_text(bound.group('num'))}{got}"
        length = _LENGTH.match(rest)
        if length:
            op = length.group("op")
            n = length.group("num")
            if kind == "str":
                text = "a non-empty string" if op == ">=" and n == "1" else f"a string {op} {n}"
                return path, f"must be {text}{got}"
            items = _item_words(schema, raw_path) if schema is not None else "items"
            if op is None:
                count = f", got {len(value)}: {shown(value)}" if found and _sized(value) else got
                return path, f"must be {words} of {n} {items}{count}"
            return path, f"must be {words} of {op} {n} {items}{got}"
        if kind.startswith("str") and "matching regex" in rest:
            return path, f"must be {words} of the documented form{got}"
        if kind.startswith("array") and schema is not None:
            words = _array_words(schema, raw_path, path)
        return path, f"must be {words}{got}"
    if what.startswith("Invalid enum value"):
        options = _choices(schema, raw_path) if schema is not None else []
        if options:
            wanted = " or ".join(
                shown(o)
                if not isinstance(o, int) or isinstance(o, bool)
                else f"{o:+d}"
                if set(options) <= {1, -1}
                else str(o)
                for o in options
            )
            return path, f"must be {wanted}{got}"
        return path, f"is not one of the known values{got}"
    marked = _MARKED.match(what)
    if marked:  # ``invalid(key, problem)`` from a __post_init__: the key goes on the path
        key = marked.group("key")
        return (f"{path}.{key}" if path else key), marked.group("problem")
    # a __post_init__ check (its text is the problem), or a message msgspec may add later
    return path, what


def invalid(key: str, problem: str) -> ValueError:
    """The error a Struct's ``__post_init__`` raises for its field ``key``: ``convert``
    reports it at that key's path (``joints[3].limits must be [lo, hi] with lo < hi``)."""
    return ValueError(f"\x00{key}\x00{problem}")


def _item_words(schema: Any, path: str) -> str:
    """'numbers', 'integers', 'strings' or 'tables' for the array type at ``path``."""
    tp = _type_at(schema, path)
    args = {_unwrap(a) for a in getattr(tp, "__args__", ()) if a is not Ellipsis}
    if args == {float}:
        return "numbers"
    if args == {int}:
        return "integers"
    if args == {str}:
        return "strings"
    if args and all(isinstance(a, type) and issubclass(a, msgspec.Struct) for a in args):
        return "tables"
    return "items"


def _array_words(schema: Any, raw_path: str, path: str) -> str:
    """The array type at ``raw_path`` in words: 'an array of 2 numbers', 'an array of
    tables ([[joints]])' (as TOML writes one), or 'an array' when its items are mixed."""
    items = _item_words(schema, raw_path)
    if items == "items":
        return "an array"
    if items == "tables":
        return f"an array of tables ([[{path}]])" if path else "an array of tables"
    args = getattr(_type_at(schema, raw_path), "__args__", ())
    if args and Ellipsis not in args and getattr(_type_at(schema, raw_path), "__origin__", None):
        return f"an array of {len(args)} {items}"
    return f"an array of {items}"


def _sized(value: Any) -> bool:
    return isinstance(value, list | tuple)


def convert(
    data: Any,
    schema: type[T] | Any,
    *,
    where: str = "",
    error: Callable[[str], HapticError] | None = None,
    strict: bool = True,
    dec_hook: Callable[[type, Any], Any] | None = None,
) -> T:
    """``data`` (plain values) as ``schema``, or the caller's ``error`` (default
    ``SchemaError``) with the message ``"<where>: <key path> <problem>"``. ``strict=False``
    lets strings stand for numbers and the like (command-line text)."""
    try:
        return msgspec.convert(data, schema, strict=strict, dec_hook=dec_hook)
    except msgspec.ValidationError as exc:
        path, problem = describe(exc, data, schema)
        body = f"{path} {problem}" if path else problem
        message = f"{where}: {body}" if where else body
        if error is None:
            raise SchemaError(message, path, problem) from None
        raise error(message) from None


def to_builtins(value: Any) -> Any:
    """A Struct (or anything built of them) as plain values: for msgpack and TOML writers."""
    return msgspec.to_builtins(value)


__all__ = [
    "Count",
    "Finite",
    "NonNegative",
    "NonNegativeInt",
    "Port",
    "Positive",
    "SchemaError",
    "Strict",
    "Word",
    "convert",
    "describe",
    "invalid",
    "shown",
    "to_builtins",
]
