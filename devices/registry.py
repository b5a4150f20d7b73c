"""Finding device models by name or parameter file.

Each shipped device has a TOML file in ``devices/params/NAME.toml`` whose ``family`` key
names the module that implements it (``FAMILIES`` below). A user adds a device of a known
family by writing a TOML file and passing its path wherever a device name is accepted.
"""

from __future__ import annotations

import importlib
import tomllib
from pathlib import Path
from typing import Any

from devices.base import DeviceError, DeviceModel, UnknownDeviceError

PARAMS_DIR = Path(__file__).with_name("params")

#: family name -> "module:ClassName"; the class has ``from_params(params: dict)``.
FAMILIES: dict[str, str] = {
    "spbs": "devices.spbs:SPBS",
    "pantograph": "devices.pantograph:Pantograph",
    "twin_pantograph": "devices.twin_pantograph:TwinPantograph",
    "hiphad": "devices.hiphad:Hiphad",
    "planar3": "devices.planar3:Planar3R",
}

DEFAULT_DEVICE = "spbs"


def available_devices() -> list[str]:
    """Names of the shipped devices (their TOML files)."""
    return sorted(p.stem for p in PARAMS_DIR.glob("*.toml"))


def params_path(name_or_path: str | Path) -> Path:
    """The parameter file of a shipped device name, or the given TOML file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = PARAMS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise UnknownDeviceError(
                f"unknown device {str(name_or_path)!r}; shipped devices: "
                f"{', '.join(available_devices())} (or give the path of a .toml file)"
            )
    elif not path.is_file():
        raise UnknownDeviceError(f"device parameter file {str(path)!r} does not exist")
    return path


def read_params(name_or_path: str | Path) -> dict[str, Any]:
    """The parameter table of a shipped device name, or of a TOML file path."""
    path = params_path(name_or_path)
    try:
        with path.open("rb") as f:
            params = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceError(f"{path}: not valid TOML: {exc}") from None
    params.setdefault("name", path.stem)
    return params


def load_device(name_or_path: str | Path = DEFAULT_DEVICE) -> DeviceModel:
    """Build the device model for a shipped name or a TOML parameter file."""
    params = read_params(name_or_path)
    family = params.get("family")
    if family not in FAMILIES:
        raise DeviceError(
            f"device {params['name']!r}: unknown family {family!r}; "
            f"known families: {', '.join(sorted(FAMILIES))}"
        )
    module_name, class_name = FAMILIES[family].split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    try:
        model = cls.from_params(params)
    except (KeyError, TypeError) as exc:
        raise DeviceError(f"device {params['name']!r}: bad or missing parameter: {exc}") from None
    model.params = params
    model.source = str(params_path(name_or_path))
    return model
