"""Haptic rendering: scenes of effects whose forces add up, checked for stability at the
loop's rate (docs/design.md, "Scenes and rendering").

- ``scene``: ``Scene``, ``load_scene``, ``available_scenes`` (TOML scene files)
- ``effect``: the ``Effect`` interface and regions
- ``contacts``: plane wall, sphere, box behind a god-object proxy (seeds 000 and 002)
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
from host.rendering.scene import (
    DEFAULT_SCENE,
    EFFECT_TYPES,
    Scene,
    available_scenes,
    build_effect,
    load_scene,
)
from host.rendering.stability import (
    DEFAULT_DEVICE_DAMPING_NS_PER_M,
    StabilityFinding,
    check_stability,
)
from host.rendering.vec import saturate

__all__ = [
    "DEFAULT_DEVICE_DAMPING_NS_PER_M",
    "DEFAULT_SCENE",
    "EFFECT_TYPES",
    "Effect",
    "ParamError",
    "Region",
    "Scene",
    "SceneError",
    "StabilityFinding",
    "available_scenes",
    "build_effect",
    "check_stability",
    "load_scene",
    "saturate",
]
