"""Haptic rendering: scenes of effects whose forces add up, checked for stability at the
loop's rate.

- ``scene``: ``Scene``, ``as_scene`` (anything a user passes -> a scene), ``FunctionScene``,
  ``load_scene``, ``available_scenes`` (TOML scene files)
- ``registry``: ``register_effect``, effect types by name (built-ins, a user's, entry points)
- ``effect``: the ``Effect`` interface and regions
- ``contacts``: plane wall, sphere, box behind a god-object proxy (SPBS paper,
  planar-environment paper)
- ``friction``: reset-integrator dry friction (Haessig and Friedland; the planar-environment paper)
- ``fields``: spring matrix, damping and facilitating areas (planar-robot report)
- ``rough``: the rough wall (planar-robot report)
- ``pixel_grid``: the planar-robot report's 300 x 600 x 6 pixel environment
- ``fem``: the condensed linear-FEM deformable block (planar-environment paper)
- ``stability``: the passivity guard and direction-keeping saturation
"""

from __future__ import annotations

from host.rendering.effect import Effect, Region
from host.rendering.errors import ParamError, SceneError
from host.rendering.params import Vector
from host.rendering.registry import (
    BUILTIN_EFFECT_TYPES,
    EFFECT_TYPES,
    available_effect_types,
    effect_types,
    register_effect,
)
from host.rendering.scene import (
    DEFAULT_SCENE,
    FunctionScene,
    Scene,
    SceneLike,
    as_scene,
    available_scenes,
    build_effect,
    load_scene,
)
from host.rendering.stability import (
    DEFAULT_DEVICE_DAMPING_NS_PER_M,
    StabilityFinding,
    StabilityReport,
    UncheckedEffect,
    check_stability,
)
from host.rendering.vec import saturate

__all__ = [
    "BUILTIN_EFFECT_TYPES",
    "DEFAULT_DEVICE_DAMPING_NS_PER_M",
    "DEFAULT_SCENE",
    "EFFECT_TYPES",
    "Effect",
    "FunctionScene",
    "ParamError",
    "Region",
    "Scene",
    "SceneError",
    "SceneLike",
    "StabilityFinding",
    "StabilityReport",
    "UncheckedEffect",
    "Vector",
    "as_scene",
    "available_effect_types",
    "available_scenes",
    "build_effect",
    "check_stability",
    "effect_types",
    "load_scene",
    "register_effect",
    "saturate",
]
