"""Effect types by name: the table a scene file's ``type`` key is looked up in.

The built-in effects are in the same registry (``runtime.plugins.Registry``) as a user's, and
checked by the same rules; a type name not registered is looked up once in the entry-point
group ``hapticnet.effects`` (entry point name = type name, value = the Effect subclass, e.g.
in a package's ``pyproject.toml``::

    [project.entry-points."hapticnet.effects"]
    snap_point = "my_package.effects:SnapPoint"

) before the loader gives up with the list of known types.

What a user's effect provides (a subclass of ``host.rendering.Effect``)
-----------------------------------------------------------------------

- ``params_type``: a dataclass holding the effect's parameters. Its field names are the keys
  of the effect's table in a scene file, and each field's annotation says how the value is
  read: ``float``, ``int``, ``bool``, ``str``, ``Vector`` (one float per scene dimension),
  ``Matrix`` (dim x dim floats), ``pathlib.Path`` (relative to the scene file), another such
  dataclass (an inline table), ``tuple[ThatDataclass, ...]`` (an array of tables), or
  ``X | None`` for an optional key. A field without a default is required. Unknown, missing
  and ill-typed keys are refused by the loader, naming the file, the effect and the key.
  Values are checked in the dataclass' ``__post_init__``, which raises
  ``host.rendering.ParamError(key, problem)`` (``host.rendering.params`` has helpers:
  ``require_finite``, ``require_nonnegative``, ``require_positive``,
  ``require_finite_vector``), so parameters built in Python are checked exactly like those
  read from a file.
- ``__init__(self, params, dim, name)``: the loader calls ``cls(params, dim, name)``; call
  ``super().__init__(name, dim)`` first (it refuses a ``dim`` not in ``dims`` and sets
  ``name``, ``dim`` and ``_zero``, a zero force of the right length).
- ``dims``: the scene dimensions the effect lives in, ``(2, 3)`` unless set.
- ``force(self, x, v, dt)``: the force (N, a tuple of ``dim`` plain floats) at tip ``x`` (m)
  moving at ``v`` (m/s), ``dt`` (s) the cycle period (0 on the first cycle). It runs every
  cycle: use plain floats, allocate little, never do I/O; return ``self._zero`` for no force.
- optionally ``reset(self)`` to forget state between runs, and the figures the stability guard
  reads: the properties ``stiffness_n_per_m`` (largest K, N/m) and ``damping_ns_per_m``
  (largest |B|, N s/m), and ``virtual_damping_ns_per_m(period_s)`` when the discretisation
  adds damping. An effect that declares neither figure is not judged by the guard, which
  names it in its report's notes.

A minimal one, a magnetic snap point::

    @dataclass(frozen=True)
    class SnapParams:
        center_m: Vector
        radius_m: float
        stiffness_n_per_m: float

        def __post_init__(self):
            require_positive(self, "radius_m", "stiffness_n_per_m")

    class SnapPoint(Effect):
        params_type = SnapParams

        def __init__(self, params, dim, name="snap_point"):
            super().__init__(name, dim)
            ...

        def force(self, x, v, dt): ...

        @property
        def stiffness_n_per_m(self):
            return self.params.stiffness_n_per_m

    register_effect("snap_point", SnapPoint)   # then: [[effects]] type = "snap_point"
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Iterator, Mapping
from typing import cast

from host.rendering.contacts import BoxContact, PlaneWall, SphereContact
from host.rendering.effect import Effect
from host.rendering.errors import SceneError
from host.rendering.fem import FemBlock
from host.rendering.fields import DampingArea, FacilitatingArea, Spring
from host.rendering.friction import DryFriction
from host.rendering.params import unreadable_fields
from host.rendering.pixel_grid import PixelGrid
from host.rendering.rough import RoughWall
from runtime.plugins import Registry

#: the entry-point group searched for type names not registered
ENTRY_POINT_GROUP = "hapticnet.effects"


def _effect_problem(cls: object) -> str | None:
    """What keeps the loader from building ``cls``, or None."""
    if not isinstance(cls, type) or not issubclass(cls, Effect):
        return f"{cls!r} is not a subclass of host.rendering.Effect; register the effect's class"
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        return f"{cls.__qualname__} does not implement {missing}"
    dims = cls.dims
    if not (isinstance(dims, tuple) and dims and set(dims) <= {2, 3}):
        return f"{cls.__qualname__}.dims must be (2,), (3,) or (2, 3)"
    params = cls.params_type
    if not (isinstance(params, type) and dataclasses.is_dataclass(params)):
        return (
            f"{cls.__qualname__}.params_type must be the dataclass of its parameters "
            f"(its fields are the scene file's keys), got {params!r}"
        )
    bad = unreadable_fields(params)
    if bad:
        return f"{params.__qualname__} has fields a scene file cannot give: {'; '.join(bad)}"
    return None


def _params_type(cls: type[Effect]) -> type:
    """The parameter dataclass of a registered effect (``_effect_problem`` made sure of it)."""
    return cast(type, cls.params_type)


#: the built-in effects, in the same registry as a user's
_BUILTINS: dict[str, type[Effect]] = {
    "plane": PlaneWall,
    # the planar-robot report: a rigid wall is "a spring with a very high stiffness", i.e. a
    # plane wall
    "rigid_wall": PlaneWall,
    "sphere": SphereContact,
    "box": BoxContact,
    "spring": Spring,
    "damping_area": DampingArea,
    "facilitating_area": FacilitatingArea,
    "rough_wall": RoughWall,
    "friction": DryFriction,
    "pixel_grid": PixelGrid,
    "fem_block": FemBlock,
}
#: the built-in type names
BUILTIN_EFFECT_TYPES: tuple[str, ...] = tuple(_BUILTINS)

#: every effect type: built in, registered, and those of the ``hapticnet.effects`` entry points
REGISTRY: Registry[type[Effect]] = Registry(
    "effect type",
    builtins=_BUILTINS,
    group=ENTRY_POINT_GROUP,
    check=_effect_problem,
    error=SceneError,
)


def register_effect(type_name: str, cls: type[Effect], *, replace: bool = False) -> type[Effect]:
    """Make ``cls`` the effect of ``type = "type_name"`` in scene files; returns ``cls``.

    ``cls`` is a concrete ``Effect`` subclass with a ``params_type`` dataclass (the module
    docstring says what it must provide). Registering a name again with the same class does
    nothing; with another class it raises SceneError unless ``replace=True`` (which may also
    replace a built-in). Raises SceneError for a class the loader could not build.
    """
    return REGISTRY.register(type_name, cls, replace=replace)


def lookup_effect(type_name: str) -> tuple[type[Effect], type] | None:
    """(effect class, parameter dataclass) of ``type_name``: registered, or found in the
    ``hapticnet.effects`` entry points (and registered then); None if neither knows it."""
    cls = REGISTRY.find(type_name)
    return None if cls is None else (cls, _params_type(cls))


def effect_types() -> tuple[str, ...]:
    """The registered type names, built-ins first (entry points appear once used)."""
    return tuple(REGISTRY.names(entry_points=False))


def available_effect_types() -> tuple[str, ...]:
    """The registered type names and those the ``hapticnet.effects`` entry points offer."""
    return tuple(REGISTRY.names())


class _EffectTypes(Mapping[str, tuple[type[Effect], type]]):
    """``type`` name -> (effect class, parameter dataclass) of every registered type (entry
    points once used): read-only, and live."""

    def __getitem__(self, type_name: str) -> tuple[type[Effect], type]:
        if type_name not in effect_types():
            raise KeyError(type_name)
        cls = REGISTRY.get(type_name)
        return cls, _params_type(cls)

    def __iter__(self) -> Iterator[str]:
        return iter(effect_types())

    def __len__(self) -> int:
        return len(effect_types())

    def __repr__(self) -> str:
        return f"EFFECT_TYPES({list(self)})"


#: ``type`` name -> (effect class, parameter dataclass); a read-only, live view
EFFECT_TYPES: Mapping[str, tuple[type[Effect], type]] = _EffectTypes()
