"""Scene files: shipped scenes load, and every loader error names the file, effect and key."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from host.rendering.errors import SceneError
from host.rendering.registry import BUILTIN_EFFECT_TYPES
from host.rendering.scene import available_scenes, load_scene

SHIPPED = {
    "wall": 3,
    "sphere": 3,
    "friction-wall": 2,
    "planar-block": 2,
    "pixel-grid": 2,
    "fixtures": 2,
    "peg-in-hole": 2,
    "sticky-block": 2,
}


def test_shipped_scenes_are_available_and_load_with_their_dimension():
    assert set(SHIPPED) <= set(available_scenes())
    for name, dim in SHIPPED.items():
        scene = load_scene(name, dim=dim)
        assert scene.name == name and scene.dim == dim and scene.effects
        assert scene.description
        assert scene.force((0.0,) * dim, (0.0,) * dim, 1e-3) is not None


def test_shipped_scene_files_document_their_units():
    for name in SHIPPED:
        text = (Path(load_scene(name).source)).read_text()
        assert "# Units:" in text, name


def test_default_scene_is_the_wall():
    assert load_scene().name == "wall"


def test_every_effect_type_is_used_by_a_shipped_scene():
    used = {e.type_name for n in SHIPPED for e in load_scene(n).effects}
    assert used == set(BUILTIN_EFFECT_TYPES)


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


WALL = """
dim = 3
[[effects]]
type = "plane"
name = "w"
point_m = [0.0, 0.0, 0.02]
normal = [0.0, 0.0, -1.0]
stiffness_n_per_m = {k}
"""


def error(path: Path, **kw) -> str:
    with pytest.raises(SceneError) as err:
        load_scene(path, **kw)
    return str(err.value)


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        (WALL.replace('"plane"', '"plain"'), "type", "unknown effect type 'plain'"),
        (WALL.format(k="nan"), "stiffness_n_per_m", "nan"),
        (WALL.format(k="-5.0"), "stiffness_n_per_m", ">= 0"),
        (WALL.format(k='"stiff"'), "stiffness_n_per_m", "must be a number"),
        (WALL.format(k="true"), "stiffness_n_per_m", "must be a number"),
        (WALL.replace("stiffness_n_per_m = {k}", ""), "stiffness_n_per_m", "missing"),
        (WALL.format(k=1) + "stifness = 3\n", "stifness", "unknown key"),
        (WALL.format(k=1).replace("[0.0, 0.0, 0.02]", "[0.0, 0.02]"), "point_m", "3 components"),
        (WALL.format(k=1).replace("[0.0, 0.0, -1.0]", "[0.0, 0.0, 0.0]"), "normal", "zero"),
        (
            WALL.format(k=1) + "friction = { static_coefficient = 0.1, coulomb_coefficient = 0.5,"
            " stiffness_n_per_m = 1.0 }\n",
            "friction.static_coefficient",
            ">= coulomb_coefficient",
        ),
    ],
)
def test_loader_errors_name_file_effect_and_key(tmp_path, body, key, words):
    path = write(tmp_path, body.format(k=1000.0) if "{k}" in body else body)
    text = error(path)
    assert str(path) in text
    assert f"key {key!r}" in text
    assert "effects[0]" in text
    assert words in text


def test_wrong_dimension_for_the_device_names_the_key(tmp_path):
    path = write(tmp_path, WALL.format(k=1.0))
    text = error(path, dim=2)
    assert str(path) in text and "key 'dim'" in text and "3-D" in text and "2-D" in text
    assert "key 'dim'" in error(load_scene("pixel-grid").source, dim=3)


def test_planar_only_effects_refuse_a_3d_scene(tmp_path):
    path = write(tmp_path, 'dim = 3\n[[effects]]\ntype = "pixel_grid"\nname = "g"\n')
    text = error(path)
    assert str(path) in text and "key 'type'" in text and "2-D" in text and "'g'" in text


def test_dimension_from_the_caller_when_the_file_has_none(tmp_path):
    path = write(
        tmp_path, 'name = "any"\n[[effects]]\ntype = "damping_area"\nk_damping_ns_per_m = 1.0\n'
    )
    assert load_scene(path, dim=2).dim == 2 and load_scene(path, dim=3).dim == 3
    assert "key 'dim'" in error(path)


def test_nested_table_and_array_keys_are_named(tmp_path):
    body = (
        'dim = 2\n[[effects]]\ntype = "pixel_grid"\nsize = [10, 10]\n'
        '[[effects.areas]]\nkind = "damping"\nmin_m = [0.0, 0.0]\nmax_m = [0.01, 0.01]\n'
        "k_damping_ns_per_m = 1.0\n"
        '[[effects.areas]]\nkind = "rigid_wall"\nmin_m = [0.0, 0.0]\nmax_m = [0.01, 0.01]\n'
        "normal = [0.5, 0.5]\nstiffness_n_per_m = 1.0\n"
    )
    text = error(write(tmp_path, body))
    assert "key 'areas[1].normal'" in text
    body = 'dim = 2\n[[effects]]\ntype = "spring"\nanchor_m = [0.0, 0.0]\nstiffness_n_per_m = 1.0\n'
    text = error(write(tmp_path, body + "region = { min_m = [0.0, 0.0] }\n"))
    assert "key 'region.max_m'" in text


def test_grid_file_is_relative_to_the_scene_and_a_missing_one_is_named(tmp_path):
    import numpy as np

    np.save(tmp_path / "env.npy", np.zeros((3, 3, 6)))
    body = 'dim = 2\n[[effects]]\ntype = "pixel_grid"\nfile = "{f}"\n'
    assert load_scene(write(tmp_path, body.format(f="env.npy"))).effects[0].shape == (3, 3, 6)
    text = error(write(tmp_path, body.format(f="gone.npy")))
    assert "key 'file'" in text and "gone.npy" in text


def test_unreadable_or_invalid_files_are_named(tmp_path):
    missing = tmp_path / "missing.toml"
    assert str(missing) in error(missing)
    bad = write(tmp_path, "dim = = 3\n", "bad.toml")
    assert str(bad) in error(bad) and "not valid TOML" in error(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00dim")
    assert str(binary) in error(binary)
    directory = tmp_path / "dir.toml"
    directory.mkdir()
    assert str(directory) in error(directory)
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        locked = write(tmp_path, WALL.format(k=1.0), "locked.toml")
        locked.chmod(0)
        assert "cannot read" in error(locked)


def test_unknown_scene_names_and_scene_keys(tmp_path):
    text = error("no-such-scene")
    assert "no-such-scene" in text and "wall" in text
    path = write(tmp_path, "dim = 3\ncolour = 'red'\n")
    text = error(path)
    assert str(path) in text and "key 'colour'" in text
    path = write(tmp_path, "dim = 3\nmax_force_n = -1\n")
    assert "key 'max_force_n'" in error(path)
    path = write(tmp_path, "dim = 4\n")
    assert "key 'dim'" in error(path)


@pytest.mark.parametrize(
    "body",
    ["", "# nothing yet\n", 'name = "bare"\ndim = 3\n', "dim = 2\neffects = []\n"],
)
def test_a_scene_file_without_effects_is_refused_naming_the_file(tmp_path, body):
    path = write(tmp_path, body, "bare.toml")
    text = error(path, dim=3)
    assert text.startswith(f"{path}: no effects") and "[[effects]]" in text and "plane" in text
    assert "\n" not in text


def test_a_scene_built_in_python_may_be_empty_free_space():
    from host.rendering.scene import Scene

    free = Scene("free", 3, [])
    assert free.force((0.1, 0.2, 0.3), (1.0, 0.0, 0.0), 1e-3) == (0.0, 0.0, 0.0)
    with pytest.raises(SceneError, match=r"effects\[0\] is a str, not an Effect"):
        Scene("bad", 3, ["wall"])


def test_a_parameter_error_is_the_schema_layers_error_and_a_scene_error():
    """One error for a value that does not match its schema, whichever file it is in: a
    scene's parameter error is a ``protocol.schema.SchemaError`` (key = path) and a
    SceneError, built in Python as read from a file."""
    from host.rendering.contacts import PlaneParams
    from host.rendering.errors import ParamError
    from protocol.schema import SchemaError

    with pytest.raises(ParamError) as err:
        PlaneParams(point_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), stiffness_n_per_m=-1.0)
    e = err.value
    assert isinstance(e, SchemaError) and isinstance(e, SceneError)
    assert e.key == e.path == "stiffness_n_per_m"
    assert e.problem == "must be finite and >= 0, got -1.0"
    assert str(e) == "stiffness_n_per_m: must be finite and >= 0, got -1.0"


def test_the_top_level_is_read_by_the_schema_with_the_bound_and_the_value(tmp_path):
    body = WALL.format(k=1.0)
    for top, key, words in (
        ("max_force_n = -1\n", "max_force_n", "must be a number > 0, got -1"),
        ("max_force_n = nan\n", "max_force_n", "must be a finite number, got nan"),
        ("name = 3\n", "name", "must be a string, got 3"),
        ("dim = 4\n", "dim", "must be 2 or 3, got 4"),
    ):
        text = error(write(tmp_path, top + body.replace("dim = 3\n", "", 1)))
        assert f"key {key!r}: {words}" in text, text
    text = error(write(tmp_path, body + "[[effects]]\ntype = 'plane'\npoint_m = 3\n"))
    assert "effects[1] (type 'plane', name 'plane'): key 'point_m'" in text
    assert "must be an array, got 3" in text
