"""Files that ship in a package folder, named by their stem or given as a path: the scenes
(``host/scenes``) and the emulated operator's path programs (``das_emulator/operators``)."""

from __future__ import annotations

from pathlib import Path


def shipped_names(folder: Path) -> list[str]:
    """The stems of the ``.toml`` files in ``folder``, sorted."""
    return sorted(p.stem for p in folder.glob("*.toml"))


def shipped_file(
    folder: Path, name_or_path: str | Path, what: str, listed: str, error: type[Exception]
) -> Path:
    """The given ``.toml`` path as it is, else the shipped file of that name in ``folder``;
    ``error`` when there is none: one line, "unknown ``what`` ...; shipped ``listed``: ..." """
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    shipped = folder / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise error(
            f"unknown {what} {str(name_or_path)!r}; shipped {listed}: "
            f"{', '.join(shipped_names(folder))} (or give the path of a .toml file)"
        )
    return shipped
