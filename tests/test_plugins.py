"""The one plug-in registry (runtime/plugins.py): built-ins imported on first use, objects
registered at run time, entry points looked up only for unknown names and loaded once, and
every refusal one line of the registry's own error class."""

from __future__ import annotations

import importlib.metadata

import pytest

from protocol.errors import ConfigurationError
from runtime.plugins import Registry, describe

GROUP = "hapticnet.tests"


class _Error(ConfigurationError):
    pass


def _not_an_int(obj: object) -> str | None:
    return None if isinstance(obj, int) else f"{obj!r} is not a whole number"


def fake_entry_points(monkeypatch, *entries: tuple[str, str]) -> list[str]:
    """``entries`` (name, value) in GROUP; returns the groups asked for, in order."""
    asked: list[str] = []
    eps = [importlib.metadata.EntryPoint(name=n, value=v, group=GROUP) for n, v in entries]

    def entry_points(**kwargs):
        asked.append(kwargs.get("group"))
        return importlib.metadata.EntryPoints([ep for ep in eps if ep.group == kwargs["group"]])

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    return asked


def registry(**kwargs) -> Registry[int]:
    settings = {
        "builtins": {"answer": 42, "base": "tests.test_plugins:BASE"},
        "group": GROUP,
        "check": _not_an_int,
        "error": _Error,
    }
    settings.update(kwargs)
    return Registry("number", **settings)


BASE = 10
NOT_A_NUMBER = "ten"


def test_built_ins_registered_and_entry_points_are_found_by_name(monkeypatch):
    asked = fake_entry_points(monkeypatch, ("seven", "tests.test_plugins:BASE"))
    numbers = registry()
    assert numbers.get("answer") == 42 and numbers.get("base") == 10  # imported on first use
    assert asked == []  # known names never look at the entry points
    numbers.register("one", 1)
    assert numbers.names(entry_points=False) == ["answer", "base", "one"]
    assert numbers.names() == ["answer", "base", "one", "seven"]  # not loaded by this
    assert "seven" in numbers and "eight" not in numbers
    asked.clear()
    assert numbers.get("seven") == 10
    assert asked == [GROUP]
    asked.clear()
    assert numbers.get("seven") == 10 and asked == []  # loaded once, then kept
    assert numbers.names(entry_points=False)[-1] == "seven"
    assert numbers.find("eight") is None


def test_a_taken_name_needs_replace_and_the_same_object_is_a_no_op():
    numbers = registry()
    numbers.register("answer", 42)  # the built-in itself: nothing to do
    with pytest.raises(_Error, match=r"number 'answer' is already registered to 42; .*replace"):
        numbers.register("answer", 41)
    numbers.register("answer", 41, replace=True)
    assert numbers.get("answer") == 41
    with pytest.raises(_Error, match="number 'x': 'ten' is not a whole number"):
        numbers.register("x", "ten")
    for bad in ("", " x", 3):
        with pytest.raises(_Error, match="a number name must be a non-empty word"):
            numbers.register(bad, 1)
    custom = registry(taken="{name!r} is taken by {old}")
    with pytest.raises(_Error, match=r"^'answer' is taken by 42$"):
        custom.register("answer", 0)


def test_an_unknown_name_lists_the_known_ones(monkeypatch):
    fake_entry_points(monkeypatch, ("seven", "tests.test_plugins:BASE"))
    with pytest.raises(_Error, match=r"^unknown number 'nine'; known: answer, base, seven$"):
        registry().get("nine")
    custom = registry(unknown="no {kind} {name!r} (have {known})")
    with pytest.raises(_Error, match=r"^no number 'nine' \(have answer, base, seven\)$"):
        custom.get("nine")


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("no_such_module_xyz:X", "cannot be loaded: ModuleNotFoundError: No module named"),
        ("tests.test_plugins:MISSING", "cannot be loaded: AttributeError"),
        ("tests.test_plugins:NOT_A_NUMBER", "(group hapticnet.tests): 'ten' is not a whole number"),
    ],
    ids=["no-module", "no-attribute", "checked"],
)
def test_a_broken_entry_point_is_one_line_naming_it(monkeypatch, value, words):
    fake_entry_points(monkeypatch, ("broken", value))
    with pytest.raises(_Error) as info:
        registry().get("broken")
    message = str(info.value)
    assert message.startswith(f"number 'broken': entry point broken = {value!r}")
    assert words in message and "\n" not in message
    assert "broken" not in registry().names(entry_points=False)  # nothing kept


def test_fresh_keeps_the_settings_and_forgets_what_was_registered():
    numbers = registry()
    numbers.register("one", 1)
    again = numbers.fresh()
    assert again.find("one") is None and again.get("answer") == 42
    assert again.kind == "number" and again.error is _Error and again.group == GROUP
    assert numbers.fresh(builtins={}).names(entry_points=False) == []


def test_without_a_group_no_entry_point_is_looked_at(monkeypatch):
    asked = fake_entry_points(monkeypatch, ("seven", "tests.test_plugins:BASE"))
    numbers = registry(group=None)
    assert numbers.find("seven") is None and "seven" not in numbers.names()
    assert asked == []


def test_describe_names_classes_and_functions():
    assert describe(Registry) == "runtime.plugins.Registry"
    assert describe(describe) == "runtime.plugins.describe"
    assert describe(42) == "42"


# ---- the plant models: the registry reaches the emulator's builders too --------------------


def test_a_plant_model_from_an_entry_point_builds_a_family_without_one(monkeypatch):
    import das_emulator.plant.models as models
    from devices import load_device

    device = load_device("planar3")
    monkeypatch.setattr(models, "REGISTRY", models.REGISTRY.fresh(builtins={}))
    assert not models.has_plant_model(device)
    eps = [
        importlib.metadata.EntryPoint(
            name="planar3",
            value="das_emulator.plant.models.planar3:build",
            group=models.ENTRY_POINT_GROUP,
        )
    ]
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group: importlib.metadata.EntryPoints([ep for ep in eps if ep.group == group]),
    )
    assert models.has_plant_model(device)
    from das_emulator.plant.models import planar3

    assert models.builder_for(device) is planar3.build
