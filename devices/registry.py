"""Finding device models by name or parameter file, and the device families.

Each shipped device has a TOML file in ``devices/params/NAME.toml`` whose ``family`` key
names the class that implements it. A user adds a device of a known family by writing a TOML
file and passing its path wherever a device name is accepted, and a new family by writing one
class with ``from_params(params: dict) -> DeviceModel``, made known either

- at run time: ``devices.register_family("my_family", MyFamily)``, or
- by an installed package, in the entry-point group ``hapticnet.devices`` (each entry point's
  name a family name, its object the class), e.g. in that package's ``pyproject.toml``::

      [project.entry-points."hapticnet.devices"]
      my_family = "my_package.devices:MyFamily"

  Entry points are looked at only for a family that is not known otherwise, and loaded only
  when a file names that family.

Every problem with a file is a ``DeviceError`` whose message starts with the file's path and
names the key (``devices.params_common``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from devices.base import DeviceError, DeviceModel, UnknownDeviceError
from devices.params_common import shown
from runtime.plugins import Registry

PARAMS_DIR = Path(__file__).with_name("params")
#: the entry-point group of device families added by installed packages
ENTRY_POINT_GROUP = "hapticnet.devices"

#: the shipped families: name -> "module:ClassName", imported when first used
FAMILIES: dict[str, str] = {
    "spbs": "devices.spbs:SPBS",
    "pantograph": "devices.pantograph:Pantograph",
    "twin_pantograph": "devices.twin_pantograph:TwinPantograph",
    "hiphad": "devices.hiphad:Hiphad",
    "planar3": "devices.planar3:Planar3R",
    "null": "devices.null:NullDevice",
}

DEFAULT_DEVICE = "spbs"


@runtime_checkable
class DeviceFamily(Protocol):
    """What a device family is: a class whose ``from_params(params)`` builds its model."""

    __name__: str

    def from_params(self, params: dict[str, Any]) -> DeviceModel: ...


def _family_problem(cls: object) -> str | None:
    if isinstance(cls, DeviceFamily) and callable(cls.from_params):
        return None
    return f"{cls!r} has no from_params(params) to build a model with"


#: every device family: shipped, registered, and those of the ``hapticnet.devices`` entry points
REGISTRY: Registry[DeviceFamily] = Registry(
    "device family",
    builtins=FAMILIES,
    group=ENTRY_POINT_GROUP,
    check=_family_problem,
    error=DeviceError,
    unknown="unknown device family {name!r}; known families: {known} (a new one is registered "
    f"with devices.register_family or the {ENTRY_POINT_GROUP} entry-point group)",
    taken="device family {name!r} is already known; pass replace=True to replace it",
)


def available_devices() -> list[str]:
    """Names of the shipped devices (their TOML files)."""
    return sorted(p.stem for p in PARAMS_DIR.glob("*.toml"))


# ---- families -----------------------------------------------------------------------------


def register_family(name: str, cls: DeviceFamily, *, replace: bool = False) -> None:
    """Make ``cls`` the class of device family ``name``: a parameter file with
    ``family = "name"`` is then built by ``cls.from_params(params)``, which returns a
    ``DeviceModel``. Registering a name that is taken (a shipped family included) raises
    DeviceError unless ``replace`` is true; registering the same class again is a no-op."""
    REGISTRY.register(name, cls, replace=replace)


def known_families() -> list[str]:
    """Every family name a parameter file may give: shipped, registered, and those of the
    ``hapticnet.devices`` entry points (not loaded by this)."""
    return sorted(REGISTRY.names())


def family_class(name: str) -> DeviceFamily:
    """The class of device family ``name``: registered, shipped, or loaded from its entry
    point (then registered). DeviceError, listing the known families, if there is none."""
    return REGISTRY.get(name)


# ---- parameter files ----------------------------------------------------------------------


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
    elif not path.exists():
        raise UnknownDeviceError(f"device parameter file {str(path)!r} does not exist")
    elif not path.is_file():
        raise UnknownDeviceError(f"device parameter file {str(path)!r} is not a file")
    return path


def read_params(name_or_path: str | Path) -> dict[str, Any]:
    """The parameter table of a shipped device name, or of a TOML file path, with ``name``
    defaulting to the file's stem. DeviceError naming the file if it cannot be read."""
    path = params_path(name_or_path)
    try:
        with path.open("rb") as f:
            params = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise DeviceError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise DeviceError(f"{path}: not valid TOML: the file is not UTF-8 text") from None
    except OSError as exc:
        raise DeviceError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    params.setdefault("name", path.stem)
    if not isinstance(params["name"], str) or not params["name"].strip():
        raise DeviceError(f"{path}: name must be a non-empty string, got {shown(params['name'])}")
    return params


def load_device(name_or_path: str | Path = DEFAULT_DEVICE) -> DeviceModel:
    """Build the device model for a shipped name or a TOML parameter file. Every problem
    with the file is a DeviceError starting with the file's path."""
    path = params_path(name_or_path)
    params = read_params(path)
    family = params.get("family")
    if family is None:
        raise DeviceError(f"{path}: no 'family' key; known families: {', '.join(known_families())}")
    if not isinstance(family, str):
        raise DeviceError(
            f"{path}: family must be a string, got {shown(family)}; known families: "
            f"{', '.join(known_families())}"
        )
    try:
        cls = family_class(family)
    except DeviceError as exc:
        raise DeviceError(f"{path}: {exc}") from None
    try:
        model = cls.from_params(params)
    except DeviceError as exc:  # ParamError names the key; the file goes in front
        raise DeviceError(f"{path}: {exc}") from None
    except KeyError as exc:  # a family class that reads the table without devices.Params
        raise DeviceError(f"{path}: missing parameter {exc}") from None
    except (TypeError, ValueError) as exc:
        raise DeviceError(f"{path}: bad parameter: {exc}") from None
    if not isinstance(model, DeviceModel):
        raise DeviceError(
            f"{path}: family {family!r}: {cls.__name__}.from_params returned "
            f"{type(model).__name__}, not a DeviceModel"
        )
    model.name = params["name"]
    model.params = params
    model.source = str(path)
    return model
