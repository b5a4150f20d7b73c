"""One plug-in registry, name -> object, for everything the project lets a user add by name:
device families (``devices.registry``), effect types (``host.rendering.registry``), drivers
(``host.drivers``) and plant model builders (``das_emulator.plant.models``).

A ``Registry`` finds an object by name in three places, in this order:

- registered at run time (``register``), or loaded from an entry point before;
- built in: given as the object, or as ``"module:attr"``, imported on first use;
- the entry points of the registry's group in the installed packages
  (``importlib.metadata.entry_points(group=...)``), looked up only for a name known no other
  way, loaded once and then kept as registered.

What a plug-in must be is checked once, when it is registered or loaded (``check``: a problem
in words, or None). Every refusal is one line of the registry's own error class (DeviceError
for devices, SceneError for effects, ConfigurationError for drivers), naming the plug-in; for a
broken entry point, its name, value and package.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import types
from collections.abc import Callable, Mapping
from typing import Generic, TypeVar, cast

from protocol.errors import ConfigurationError

T = TypeVar("T")

#: the default message for a name that is taken; fields {kind}, {name} and {old}
TAKEN = "{kind} {name!r} is already registered to {old}; choose another name, or pass replace=True"
#: the default message for a name nobody knows; fields {kind}, {name} and {known}
UNKNOWN = "unknown {kind} {name!r}; known: {known}"


def describe(obj: object) -> str:
    """``module.QualifiedName`` of a class or function, else its repr: for messages."""
    if isinstance(obj, (type, types.FunctionType, types.BuiltinFunctionType)):
        return f"{obj.__module__}.{obj.__qualname__}"
    return repr(obj)


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [""])[0]


def _import(spec: str) -> object:
    """The object of ``"module:attr"`` (``attr`` may be dotted)."""
    module_name, _, attr = spec.partition(":")
    obj: object = importlib.import_module(module_name)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


class Registry(Generic[T]):
    """Objects of one ``kind`` ("device family", "effect type", "driver", ...) by name.

    ``builtins``: name -> the object or ``"module:attr"``; ``group``: the entry-point group
    looked at for unknown names (None: none); ``check(obj)``: what is wrong with an object
    given or loaded, or None when it will do; ``error``: the exception class of every
    refusal; ``unknown`` and ``taken``: the messages of ``get`` for an unknown name and of
    ``register`` for a taken one (``UNKNOWN``, ``TAKEN``).
    """

    def __init__(
        self,
        kind: str,
        *,
        builtins: Mapping[str, str | T] | None = None,
        group: str | None = None,
        check: Callable[[object], str | None] | None = None,
        error: type[Exception] = ConfigurationError,
        unknown: str = UNKNOWN,
        taken: str = TAKEN,
    ) -> None:
        self.kind = kind
        self.group = group
        self.error = error
        self._check = check
        self._unknown = unknown
        self._taken = taken
        self._builtins: dict[str, str | T] = dict(builtins or {})
        self._imported: dict[str, T] = {}  # built-ins given as "module:attr", once imported
        self._added: dict[str, T] = {}  # registered, or loaded from an entry point

    def fresh(self, builtins: Mapping[str, str | T] | None = None) -> Registry[T]:
        """A registry like this one with its built-ins (or ``builtins``) and nothing
        registered: what a test starts from."""
        return Registry(
            self.kind,
            builtins=self._builtins if builtins is None else builtins,
            group=self.group,
            check=self._check,
            error=self.error,
            unknown=self._unknown,
            taken=self._taken,
        )

    # ---- adding ---------------------------------------------------------------------------

    def register(self, name: str, obj: T, *, replace: bool = False) -> T:
        """Make ``obj`` the object of ``name``; returns it. A taken name (a built-in's
        included) is refused unless ``replace``; the same object again is a no-op."""
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            article = "an" if self.kind[:1] in "aeiou" else "a"
            raise self.error(
                f"{article} {self.kind} name must be a non-empty word without surrounding "
                f"spaces, got {name!r}"
            )
        problem = None if self._check is None else self._check(obj)
        if problem is not None:
            raise self.error(f"{self.kind} {name!r}: {problem}")
        current = self._known(name)
        if current is not None and (current is obj or current == obj):
            return obj
        if current is not None and not replace:
            raise self.error(self._taken.format(kind=self.kind, name=name, old=describe(current)))
        self._added[name] = obj
        return obj

    # ---- finding --------------------------------------------------------------------------

    def names(self, *, entry_points: bool = True) -> list[str]:
        """Every name known: built-ins first, then those registered, then (unless
        ``entry_points`` is false) those the entry points offer, none of them loaded."""
        names = dict.fromkeys(self._builtins)
        names.update(dict.fromkeys(self._added))
        if entry_points:
            names.update(dict.fromkeys(ep.name for ep in self._entry_points()))
        return list(names)

    def __contains__(self, name: object) -> bool:
        """Whether ``name`` is known, an entry point's included, without loading anything."""
        if name in self._added or name in self._builtins:
            return True
        return any(ep.name == name for ep in self._entry_points())

    def find(self, name: str) -> T | None:
        """The object of ``name``: registered, built in, or loaded from its entry point (and
        kept); None if nothing has that name."""
        obj = self._known(name)
        if obj is None:
            obj = self._from_entry_point(name)
        return obj

    def get(self, name: str) -> T:
        """The object of ``name`` (``find``); the registry's error, listing the known names,
        if nothing has it."""
        obj = self.find(name)
        if obj is None:
            known = ", ".join(sorted(self.names()))
            raise self.error(self._unknown.format(kind=self.kind, name=name, known=known))
        return obj

    # ---- inside ---------------------------------------------------------------------------

    def _known(self, name: str) -> T | None:
        """Registered or built in (imported and checked on first use); no entry points."""
        if name in self._added:
            return self._added[name]
        if name in self._imported:
            return self._imported[name]
        if name not in self._builtins:
            return None
        spec = self._builtins[name]
        obj = _import(spec) if isinstance(spec, str) else spec
        problem = None if self._check is None else self._check(obj)
        if problem is not None:  # a built-in of ours that is not what it should be
            raise self.error(f"{self.kind} {name!r}: {problem}")
        self._imported[name] = cast(T, obj)
        return self._imported[name]

    def _entry_points(self) -> list[importlib.metadata.EntryPoint]:
        if self.group is None:
            return []
        # through the module each time, so that a test can replace entry_points
        return list(importlib.metadata.entry_points(group=self.group))

    def _from_entry_point(self, name: str) -> T | None:
        found = [ep for ep in self._entry_points() if ep.name == name]
        if not found:
            return None
        ep = found[0]
        package = f" of package {ep.dist.name}" if ep.dist is not None else ""
        where = (
            f"{self.kind} {name!r}: entry point {ep.name} = {ep.value!r}{package} "
            f"(group {self.group})"
        )
        try:
            obj = ep.load()
        except Exception as exc:  # anything a third-party import may raise: a broken install
            raise self.error(
                f"{where} cannot be loaded: {type(exc).__name__}: {_first_line(exc)}"
            ) from None
        problem = None if self._check is None else self._check(obj)
        if problem is not None:
            raise self.error(f"{where}: {problem}")
        self._added[name] = cast(T, obj)
        return self._added[name]
