"""Scenes: a named list of effects read from TOML, whose forces add up (docs/design.md,
"Scenes and rendering"; the planar-robot report, eq. (10)).

A scene file::

    name = "wall"            # optional, default the file's stem
    description = "..."      # optional
    dim = 3                  # 2 or 3: the tip's dimension (optional if the caller gives one)
    max_force_n = 5.0        # optional: saturate the summed force to this norm (N)

    [[effects]]
    type = "plane"           # one of EFFECT_TYPES
    name = "wall"            # optional, default the type
    point_m = [0.0, 0.0, 0.020]
    ...                      # the effect's parameters: its parameter dataclass's fields

Shipped scenes live in ``host/scenes/NAME.toml``; ``load_scene`` takes such a name or the path
of a .toml file. Every problem raises SceneError naming the file, the effect and the key.

Per cycle the control loop calls ``scene.force(tip, velocity, dt)``: plain-float tuples in,
the summed force out, saturated (direction kept) to ``max_force_n`` and zero if anything came
out non-finite; the last force is kept in ``scene.last_force``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from host.rendering.contacts import (
    BoxContact,
    BoxParams,
    PlaneParams,
    PlaneWall,
    SphereContact,
    SphereParams,
)
from host.rendering.effect import Effect
from host.rendering.errors import ParamError, SceneError
from host.rendering.fem import FemBlock, FemBlockParams
from host.rendering.fields import (
    DampingArea,
    DampingAreaParams,
    FacilitatingArea,
    FacilitatingAreaParams,
    Spring,
    SpringParams,
)
from host.rendering.friction import DryFriction, DryFrictionParams
from host.rendering.params import Vector, build
from host.rendering.pixel_grid import PixelGrid, PixelGridParams
from host.rendering.rough import RoughWall, RoughWallParams
from host.rendering.vec import saturate

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
DEFAULT_SCENE = "wall"

#: ``type`` key -> (effect class, parameter dataclass)
EFFECT_TYPES: dict[str, tuple[type[Effect], type]] = {
    "plane": (PlaneWall, PlaneParams),
    # the planar-robot report: a rigid wall is "a spring with a very high stiffness", i.e. a plane
    # wall
    "rigid_wall": (PlaneWall, PlaneParams),
    "sphere": (SphereContact, SphereParams),
    "box": (BoxContact, BoxParams),
    "spring": (Spring, SpringParams),
    "damping_area": (DampingArea, DampingAreaParams),
    "facilitating_area": (FacilitatingArea, FacilitatingAreaParams),
    "rough_wall": (RoughWall, RoughWallParams),
    "friction": (DryFriction, DryFrictionParams),
    "pixel_grid": (PixelGrid, PixelGridParams),
    "fem_block": (FemBlock, FemBlockParams),
}

_SCENE_KEYS = ("name", "description", "dim", "max_force_n", "effects")


class Scene:
    """Effects whose forces add up, in a 2-D or 3-D tip space."""

    def __init__(
        self,
        name: str,
        dim: int,
        effects: Iterable[Effect],
        *,
        description: str = "",
        max_force_n: float | None = None,
        source: Path | None = None,
    ) -> None:
        if dim not in (2, 3):
            raise SceneError(f"scene {name!r}: dim must be 2 or 3, got {dim!r}")
        self.effects: tuple[Effect, ...] = tuple(effects)
        for e in self.effects:
            if e.dim != dim:
                raise SceneError(f"scene {name!r}: effect {e.name!r} is {e.dim}-D, scene {dim}-D")
        if max_force_n is not None and not (max_force_n > 0.0):
            raise SceneError(f"scene {name!r}: max_force_n must be > 0 N, got {max_force_n!r}")
        self.name = name
        self.dim = dim
        self.description = description
        self.max_force_n = max_force_n
        self.source = source
        self._limit = math.inf if max_force_n is None else float(max_force_n)
        self.last_force: Vector = (0.0,) * dim

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        """Summed force (N) on the tool at ``x`` (m) moving at ``v`` (m/s); ``dt`` (s) is the
        cycle period. Saturated to ``max_force_n``; zero if non-finite."""
        if self.dim == 3:
            fx = fy = fz = 0.0
            for e in self.effects:
                f = e.force(x, v, dt)
                fx += f[0]
                fy += f[1]
                fz += f[2]
            out = saturate((fx, fy, fz), self._limit)
        else:
            fx = fy = 0.0
            for e in self.effects:
                f = e.force(x, v, dt)
                fx += f[0]
                fy += f[1]
            out = saturate((fx, fy), self._limit)
        self.last_force = out
        return out

    def reset(self) -> None:
        """Forget every effect's motion history (before a new run)."""
        for e in self.effects:
            e.reset()
        self.last_force = (0.0,) * self.dim

    def effect(self, name: str) -> Effect:
        """The effect called ``name``."""
        for e in self.effects:
            if e.name == name:
                return e
        raise KeyError(f"scene {self.name!r} has no effect {name!r}")

    def __repr__(self) -> str:
        return f"Scene({self.name!r}, dim={self.dim}, effects={[e.name for e in self.effects]})"


def available_scenes() -> list[str]:
    """Names of the shipped scenes."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def scene_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scene name, or the given .toml path."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    shipped = SCENES_DIR / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise SceneError(
            f"unknown scene {str(name_or_path)!r}; shipped scenes: "
            f"{', '.join(available_scenes())} (or give the path of a .toml file)"
        )
    return shipped


def build_effect(
    table: dict[str, Any], dim: int, *, base_dir: Path | None = None, index: int = 0
) -> Effect:
    """One effect from its table (``type``, optional ``name``, parameters). ParamError and
    SceneError messages name the effect and the key; the loader adds the file."""
    where = f"effects[{index}]"
    kind = table.get("type")
    if not isinstance(kind, str):
        raise SceneError(
            f"{where}: key 'type': missing or not a string; types: {', '.join(EFFECT_TYPES)}"
        )
    name = table.get("name", kind)
    where = f"effects[{index}] (type {kind!r}, name {name!r})"
    if not isinstance(name, str):
        raise SceneError(f"{where}: key 'name': must be a string, got {name!r}")
    if kind not in EFFECT_TYPES:
        raise SceneError(
            f"{where}: key 'type': unknown effect type {kind!r}; types: {', '.join(EFFECT_TYPES)}"
        )
    cls, params_cls = EFFECT_TYPES[kind]
    if dim not in cls.dims:
        raise SceneError(
            f"{where}: key 'type': a {kind} effect needs a "
            f"{' or '.join(f'{d}-D' for d in cls.dims)} scene (device), this one is {dim}-D"
        )
    body = {k: v for k, v in table.items() if k not in ("type", "name")}
    try:
        params = build(params_cls, body, dim=dim, base_dir=base_dir)
        effect = cls(params, dim, name)
    except ParamError as exc:
        raise SceneError(f"{where}: key {exc.key!r}: {exc.problem}") from None
    effect.type_name = kind  # an alias (rigid_wall) reports itself as written
    return effect


def load_scene(name_or_path: str | Path = DEFAULT_SCENE, dim: int | None = None) -> Scene:
    """The scene of a shipped name or a .toml path; ``dim`` (2 or 3), when given, is the
    device's tip dimension, which the scene must match."""
    path = scene_path(name_or_path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise SceneError(f"{path}: scene file does not exist") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read the scene file: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    for key in doc:
        if key not in _SCENE_KEYS:
            raise SceneError(
                f"{path}: key {key!r}: unknown scene key; known: {', '.join(_SCENE_KEYS)}"
            )
    name = doc.get("name", path.stem)
    if not isinstance(name, str):
        raise SceneError(f"{path}: key 'name': must be a string, got {name!r}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise SceneError(f"{path}: key 'description': must be a string, got {description!r}")
    file_dim = doc.get("dim")
    if file_dim is not None and (isinstance(file_dim, bool) or file_dim not in (2, 3)):
        raise SceneError(f"{path}: key 'dim': must be 2 or 3, got {file_dim!r}")
    if dim is not None and dim not in (2, 3):
        raise SceneError(f"{path}: the device's dimension must be 2 or 3, got {dim!r}")
    if file_dim is not None and dim is not None and file_dim != dim:
        raise SceneError(
            f"{path}: key 'dim': scene {name!r} is {file_dim}-D but the device's tip is {dim}-D"
        )
    scene_dim = file_dim if file_dim is not None else dim
    if scene_dim is None:
        raise SceneError(f"{path}: key 'dim': missing (give it in the file or load with dim=)")
    max_force = doc.get("max_force_n")
    if max_force is not None and (
        isinstance(max_force, bool) or not isinstance(max_force, int | float) or not max_force > 0.0
    ):
        raise SceneError(f"{path}: key 'max_force_n': must be a number > 0 N, got {max_force!r}")
    tables = doc.get("effects", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise SceneError(f"{path}: key 'effects': must be an array of tables ([[effects]])")
    effects = []
    for i, table in enumerate(tables):
        try:
            effects.append(build_effect(table, scene_dim, base_dir=path.parent, index=i))
        except SceneError as exc:
            raise SceneError(f"{path}: {exc}") from None
    return Scene(
        name,
        scene_dim,
        effects,
        description=description,
        max_force_n=None if max_force is None else float(max_force),
        source=path,
    )
