"""Pluggable effects: a user's Effect subclass, registered by name or found through the
``hapticnet.effects`` entry points, is named from a TOML scene and rendered like a built-in."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from host.rendering import registry
from host.rendering.effect import Effect
from host.rendering.errors import ParamError, SceneError
from host.rendering.params import Vector, require_finite_vector, require_nonnegative
from host.rendering.registry import (
    BUILTIN_EFFECT_TYPES,
    EFFECT_TYPES,
    ENTRY_POINT_GROUP,
    available_effect_types,
    effect_types,
    register_effect,
)
from host.rendering.scene import load_scene
from host.rendering.stability import check_stability

# ---- a user's effect: a magnetic snap point ------------------------------------------------


@dataclass(frozen=True, slots=True)
class SnapParams:
    """A snap point at ``center_m`` that pulls the tool in within ``radius_m``."""

    center_m: Vector
    radius_m: float
    stiffness_n_per_m: float
    damping_ns_per_m: float = 0.0

    def __post_init__(self) -> None:
        require_finite_vector(self, "center_m")
        require_nonnegative(self, "stiffness_n_per_m", "damping_ns_per_m")
        if not self.radius_m > 0.0:
            raise ParamError("radius_m", f"must be > 0 m, got {self.radius_m}")


class SnapPoint(Effect):
    """Inside the capture radius a spring to the centre (with a damper); nothing outside."""

    params_type = SnapParams

    def __init__(self, params: SnapParams, dim: int, name: str = "snap_point") -> None:
        super().__init__(name, dim)
        if len(params.center_m) != dim:
            raise ParamError("center_m", f"must have {dim} components for a {dim}-D scene")
        self.params = params
        self._c = params.center_m
        self._r2 = params.radius_m * params.radius_m
        self._k = params.stiffness_n_per_m
        self._b = params.damping_ns_per_m

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        d2 = 0.0
        for xi, ci in zip(x, self._c, strict=False):
            d2 += (xi - ci) * (xi - ci)
        if not d2 < self._r2:
            return self._zero
        k, b = self._k, self._b
        return tuple(k * (ci - xi) - b * vi for xi, ci, vi in zip(x, self._c, v, strict=False))

    @property
    def stiffness_n_per_m(self) -> float:
        return self._k

    @property
    def damping_ns_per_m(self) -> float:
        return self._b


SNAP_SCENE = """
name = "snap"
dim = 2

[[effects]]
type = "snap_point"
name = "detent"
center_m = [0.01, 0.02]
radius_m = 0.005
stiffness_n_per_m = 400.0
"""


@pytest.fixture(autouse=True)
def clean_registry(monkeypatch):
    """Every test starts from the built-ins and leaves them so."""
    monkeypatch.setattr(registry, "REGISTRY", registry.REGISTRY.fresh())


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_registered_user_effect_is_built_from_a_scene_file_and_rendered(tmp_path):
    assert register_effect("snap_point", SnapPoint) is SnapPoint
    scene = load_scene(write(tmp_path, SNAP_SCENE))
    (snap,) = scene.effects
    assert isinstance(snap, SnapPoint) and snap.name == "detent" and snap.type_name == "snap_point"
    assert snap.params == SnapParams((0.01, 0.02), 0.005, 400.0)
    # 2 mm right of the centre: pulled back with k d = 0.8 N; outside the radius: nothing
    assert scene.force((0.012, 0.02), (0.0, 0.0), 1e-3) == pytest.approx((-0.8, 0.0))
    assert scene.force((0.02, 0.02), (0.0, 0.0), 1e-3) == (0.0, 0.0)
    # the stability guard reads its declared figures: 400 N/m needs 80 Hz with b = 3 N s/m
    assert check_stability(scene, 100.0).passive
    (finding,) = check_stability(scene, 50.0)
    assert finding.effect == "detent" and finding.parameter == "stiffness_n_per_m"
    assert finding.min_rate_hz == pytest.approx(400.0 / 6.0)


def test_the_loader_checks_a_user_effects_keys_like_a_built_ins(tmp_path):
    register_effect("snap_point", SnapPoint)
    cases = [
        (SNAP_SCENE.replace("radius_m = 0.005", "radius_m = -1.0"), "radius_m", "> 0 m"),
        (SNAP_SCENE.replace("radius_m = 0.005", ""), "radius_m", "missing"),
        (SNAP_SCENE + "strength = 3\n", "strength", "unknown key"),
        (SNAP_SCENE.replace("[0.01, 0.02]", "[0.01]"), "center_m", "2 components"),
    ]
    for body, key, words in cases:
        path = write(tmp_path, body)
        with pytest.raises(SceneError) as err:
            load_scene(path)
        text = str(err.value)
        assert str(path) in text and "'detent'" in text and f"key {key!r}" in text, text
        assert words in text, text


def test_built_ins_go_through_the_same_registry():
    assert effect_types()[: len(BUILTIN_EFFECT_TYPES)] == BUILTIN_EFFECT_TYPES
    assert EFFECT_TYPES["plane"][0].params_type is EFFECT_TYPES["plane"][1]
    for name in BUILTIN_EFFECT_TYPES:
        cls, params = EFFECT_TYPES[name]
        assert register_effect(name, cls) is cls  # the same class again: a no-op
        assert params is cls.params_type


def test_a_name_is_taken_unless_replaced():
    register_effect("snap_point", SnapPoint)

    class OtherSnap(SnapPoint):
        pass

    with pytest.raises(SceneError, match=r"already registered.*replace=True"):
        register_effect("snap_point", OtherSnap)
    with pytest.raises(SceneError, match="'plane' is already registered"):
        register_effect("plane", SnapPoint)
    register_effect("snap_point", OtherSnap, replace=True)
    assert EFFECT_TYPES["snap_point"][0] is OtherSnap


def test_classes_the_loader_could_not_build_are_refused_at_registration():
    class NoForce(Effect):
        params_type = SnapParams

    class NoParams(Effect):
        def force(self, x, v, dt):
            return self._zero

    @dataclass(frozen=True)
    class OddParams:
        centres: list

    class OddFields(NoParams):
        params_type = OddParams

    for cls, words in (
        (NoForce, "does not implement force"),
        (NoParams, "params_type must be the dataclass"),
        (OddFields, "centres: list"),
        (SnapParams, "not a subclass of host.rendering.Effect"),
        (len, "not a subclass"),
    ):
        with pytest.raises(SceneError, match=words):
            register_effect("odd", cls)
    for bad_name in ("", " snap", 3):
        with pytest.raises(SceneError, match="type name"):
            register_effect(bad_name, SnapPoint)
    assert "odd" not in EFFECT_TYPES


def test_unknown_types_list_the_known_ones_with_the_users(tmp_path):
    register_effect("snap_point", SnapPoint)
    path = write(tmp_path, SNAP_SCENE.replace('"snap_point"', '"snap_pint"'))
    with pytest.raises(SceneError) as err:
        load_scene(path)
    text = str(err.value)
    assert "unknown effect type 'snap_pint'" in text and "snap_point" in text and "plane" in text
    assert "register_effect" in text and ENTRY_POINT_GROUP in text


# ---- entry points ------------------------------------------------------------------------

PLUGIN = '''
from dataclasses import dataclass

from host.rendering import Effect


@dataclass(frozen=True)
class PushParams:
    force_n: float


class Push(Effect):
    """A constant push along +x."""

    params_type = PushParams

    def __init__(self, params, dim, name="push"):
        super().__init__(name, dim)
        self._f = (params.force_n,) + (0.0,) * (dim - 1)

    def force(self, x, v, dt):
        return self._f


class NotAnEffect:
    pass
'''


def install_plugin(tmp_path: Path, monkeypatch, entry_points: str) -> None:
    """A package installed the ordinary way: a module and a .dist-info on sys.path."""
    (tmp_path / "snapfx_plugin.py").write_text(PLUGIN)
    info = tmp_path / "snapfx-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: snapfx\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{entry_points}\n")
    monkeypatch.syspath_prepend(str(tmp_path))


PUSH_SCENE = 'dim = 3\n[[effects]]\ntype = "push"\nforce_n = 0.25\n'


def test_an_entry_point_names_an_effect_type(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "push = snapfx_plugin:Push")
    assert "push" in available_effect_types() and "push" not in effect_types()
    scene = load_scene(write(tmp_path, PUSH_SCENE))
    assert scene.force((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1e-3) == (0.25, 0.0, 0.0)
    assert "push" in effect_types()  # registered once used
    # declares neither figure: the guard skips it and says so, it does not crash
    report = check_stability(scene, 1000.0)
    assert report.passive and len(report.unchecked) == 1
    assert "push 'push'" in report.notes[0] and "not checked" in report.notes[0]


def test_a_broken_entry_point_is_named(tmp_path, monkeypatch):
    install_plugin(
        tmp_path,
        monkeypatch,
        "push = snapfx_plugin:Missing\nodd = snapfx_plugin:NotAnEffect\ngone = no_such_mod:X",
    )
    for kind, words in (
        ("push", "cannot be loaded"),
        ("odd", "not a subclass"),
        ("gone", "cannot be loaded: ModuleNotFoundError"),
    ):
        path = write(tmp_path, PUSH_SCENE.replace('"push"', f'"{kind}"'))
        with pytest.raises(SceneError) as err:
            load_scene(path)
        text = str(err.value)
        assert str(path) in text and f"entry point {kind} = '" in text, text
        assert "package snapfx" in text and words in text, text


def test_a_registered_name_wins_over_an_entry_point(tmp_path, monkeypatch):
    install_plugin(tmp_path, monkeypatch, "snap_point = snapfx_plugin:Push")
    register_effect("snap_point", SnapPoint)
    scene = load_scene(write(tmp_path, SNAP_SCENE))
    assert isinstance(scene.effects[0], SnapPoint)
    assert math.isclose(scene.effects[0].stiffness_n_per_m, 400.0)
