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
- ``fem``: the condensed linear-FEM deformable block, optionally sticky (planar-environment
  paper)
- ``body_contact``: ``BodyContacts``, the wrench of a 2-D scene on a rigid rectangle (its
  corners in the scene, the scene's box corners in it)
- ``slave``: ``VirtualSlave`` and ``BlockParams``, the planar-environment paper's virtual
  slave, a rigid block simulated at the loop's rate in contact with a scene
- ``stability``: the passivity guard and direction-keeping saturation
"""

from __future__ import annotations

from host.rendering.body_contact import BodyContacts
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
    DEFAULT_PLANAR_SCENE,
    DEFAULT_SCENE,
    FunctionScene,
    Scene,
    SceneLike,
    as_scene,
    available_scenes,
    build_effect,
    load_scene,
)
from host.rendering.slave import BlockParams, VirtualSlave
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
    "DEFAULT_PLANAR_SCENE",
    "DEFAULT_SCENE",
    "EFFECT_TYPES",
    "BlockParams",
    "BodyContacts",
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
    "VirtualSlave",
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
