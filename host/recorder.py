"""Recording of a run: one row per control cycle, kept in memory and written once at the end.

The control loop calls ``Recorder.append(row)`` with a tuple in ``RECORD_COLUMNS`` order
(``host.telemetry``). That is the hot path: it stores a reference to the tuple in the current
chunk (a plain list of ``CHUNK_ROWS`` rows) and starts a new chunk when that one is full, so it
costs about a list append, never formats or writes, and memory grows a chunk at a time instead
of one large block being reallocated. Rows are checked, converted and written by ``close()``.

File formats (docs: README, "Recordings"), chosen by the path's suffix:

- ``.csv``: ``# key: value`` metadata lines (``format`` first, then the caller's metadata and
  ``start_time``, then ``units``), one header line of column names, then one line per cycle of
  comma-separated floats (shortest round-trip ``repr``; ``nan`` for unused columns). Directly
  usable as the emulator's ``replay:FILE`` operator input (columns ``t``, ``tip_x``, ``tip_y``,
  ``tip_z``).
- ``.npz``: one float64 array per column under its own name, ``__columns__`` (the order) and
  ``__metadata__`` (a JSON object of strings); loads with ``allow_pickle=False``.

``read_recording(path)`` reads both back as ``(columns, metadata)``.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from host.telemetry import RECORD_COLUMNS, RECORD_UNITS
from protocol.errors import ConfigurationError

#: rows per in-memory chunk (about 32 KiB of pointers per chunk)
CHUNK_ROWS = 4096
#: value of the ``format`` metadata entry written first in every recording
FORMAT_TAG = "hapticnet-recording 1"
#: suffixes and the format each selects
SUFFIXES = (".csv", ".npz")

_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*\Z")
_COLUMN_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_METADATA_RE = re.compile(r"#\s*([A-Za-z_][A-Za-z0-9_.-]*)\s*:\s?(.*)\Z")
_RESERVED_KEYS = ("format", "units")


class RecordingError(ConfigurationError):
    """A recording cannot be written or read; the message names the file and the reason."""


class _Closed:
    """Stands in for the current chunk once the recorder is closed."""

    __slots__ = ()

    def append(self, row: object) -> None:
        raise RecordingError("append() after close(): the recording has already been written")


class Recorder:
    """Collects one row per cycle and writes them to ``path`` (``.csv`` or ``.npz``) on close.

    ``metadata`` (device, scene, transport, ...) goes into the file as strings; ``start_time``
    (UTC, ISO 8601) is added unless given. The path is checked when the recorder is made so a
    long run does not end with nowhere to write; the file appears atomically on ``close()``.
    """

    __slots__ = ("_chunks", "_columns", "_metadata", "_path", "_rows")

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Any] | None = None,
        *,
        columns: Sequence[str] = RECORD_COLUMNS,
    ) -> None:
        self._path = Path(path)
        self._columns = _check_columns(tuple(columns), self._path)
        self._metadata = _check_metadata(dict(metadata or {}), self._path)
        self._metadata.setdefault("start_time", datetime.now(UTC).isoformat(timespec="seconds"))
        _check_writable(self._path)
        self._chunks: list[list[tuple]] = []
        self._rows: list[tuple] | _Closed = []

    # -- hot path -------------------------------------------------------------------------

    def append(self, row: tuple) -> None:
        """Keep ``row`` (a tuple in column order) for the file. No check, no copy, no I/O."""
        rows = self._rows
        rows.append(row)
        if len(rows) >= CHUNK_ROWS:
            self._chunks.append(rows)
            self._rows = []

    # -- off the hot path -----------------------------------------------------------------

    @property
    def path(self) -> Path:
        return self._path

    @property
    def columns(self) -> tuple[str, ...]:
        return self._columns

    @property
    def metadata(self) -> dict[str, str]:
        return dict(self._metadata)

    @property
    def closed(self) -> bool:
        return isinstance(self._rows, _Closed)

    def __len__(self) -> int:
        current = 0 if isinstance(self._rows, _Closed) else len(self._rows)
        return sum(len(c) for c in self._chunks) + current

    def close(self) -> None:
        """Check the rows and write the file (atomically: temporary file, then rename).
        Closing twice is a no-op; if writing fails the rows are kept and ``close()`` may be
        called again."""
        if self.closed:
            return
        data = self._as_array()
        write_recording(self._path, dict(zip(self._columns, data.T, strict=True)), self._metadata)
        self._chunks = []
        self._rows = _Closed()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        # write what was recorded even when the run failed: that is when it is wanted most
        self.close()

    def _as_array(self) -> np.ndarray:
        rows = [*self._chunks, self._rows] if isinstance(self._rows, list) else self._chunks
        n_cols = len(self._columns)
        out = np.empty((sum(len(c) for c in rows), n_cols), dtype=np.float64)
        start = 0
        for chunk in rows:
            if not chunk:
                continue
            try:
                out[start : start + len(chunk)] = chunk
            except (ValueError, TypeError) as exc:
                index, why = _first_bad_row(chunk, self._columns)
                raise RecordingError(
                    f"cannot write recording {self._path}: row {start + index} {why}"
                ) from exc
            start += len(chunk)
        return out


def write_recording(
    path: str | os.PathLike[str],
    columns: Mapping[str, Iterable[float]],
    metadata: Mapping[str, Any] | None = None,
) -> None:
    """Write equal-length columns and metadata in the format the suffix selects (see module
    docstring). ``format``, ``units`` (for known columns) and nothing else are added."""
    path = Path(path)
    names = _check_columns(tuple(columns), path)
    meta = {"format": FORMAT_TAG, **_check_metadata(dict(metadata or {}), path)}
    meta["units"] = ",".join(RECORD_UNITS.get(name, "") for name in names)
    arrays = [np.asarray(columns[name], dtype=np.float64).reshape(-1) for name in names]
    if len({a.shape for a in arrays}) > 1:
        lengths = ", ".join(f"{n}={a.size}" for n, a in zip(names, arrays, strict=True))
        raise RecordingError(f"cannot write recording {path}: columns differ in length ({lengths})")
    _check_writable(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            if path.suffix.lower() == ".npz":
                np.savez(
                    f,
                    __columns__=np.array(names, dtype=str),
                    __metadata__=np.array(json.dumps(meta)),
                    **dict(zip(names, arrays, strict=True)),
                )
            else:
                _write_csv(f, names, arrays, meta)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise RecordingError(f"cannot write recording {path}: {exc.strerror or exc}") from exc


def read_recording(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a ``.csv`` or ``.npz`` recording: ``({column: float64 array}, {key: value})``.

    Columns keep the file's order. A CSV without metadata lines (just a header and rows, as a
    person might write for ``replay:FILE``) is accepted.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"recording {path} not found")
    if path.is_dir():
        raise RecordingError(f"recording {path} is a directory, not a file")
    try:
        if path.suffix.lower() == ".npz":
            return _read_npz(path)
        return _read_csv(path)
    except OSError as exc:
        raise RecordingError(f"cannot read recording {path}: {exc.strerror or exc}") from exc


# -- CSV ------------------------------------------------------------------------------------


def _write_csv(f, names: tuple[str, ...], arrays: list[np.ndarray], meta: dict[str, str]) -> None:
    head = "".join(f"# {key}: {value}\n" for key, value in meta.items())
    f.write((head + ",".join(names) + "\n").encode())
    if not arrays or arrays[0].size == 0:
        return
    line = ",".join(["%r"] * len(names)) + "\n"
    data = np.column_stack(arrays)
    for start in range(0, len(data), CHUNK_ROWS):
        rows = data[start : start + CHUNK_ROWS].tolist()  # Python floats: repr round-trips
        f.write("".join([line % tuple(row) for row in rows]).encode())


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    metadata: dict[str, str] = {}
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        lines = f.read().splitlines()
    header_index = None
    for i, raw in enumerate(lines):
        line = raw.strip().lstrip("\ufeff")
        if not line:
            continue
        if line.startswith("#"):
            m = _METADATA_RE.match(line)
            if m:
                metadata[m.group(1)] = m.group(2).strip()
            continue
        header_index = i
        break
    if header_index is None:
        raise RecordingError(f"{path} is not a recording: no header line of column names")
    header = lines[header_index].strip().lstrip("\ufeff")
    names = tuple(n.strip() for n in header.split(","))
    if not all(_COLUMN_RE.match(n) for n in names):
        raise RecordingError(
            f"{path} line {header_index + 1}: expected a header of column names, "
            f"got {header[:60]!r}"
        )
    if len(set(names)) != len(names):
        raise RecordingError(f"{path} line {header_index + 1}: repeated column names")
    body = lines[header_index + 1 :]
    if not any(line.split("#", 1)[0].strip() for line in body):
        return {n: np.empty(0) for n in names}, metadata
    try:
        data = np.loadtxt(body, delimiter=",", dtype=np.float64, ndmin=2, comments="#")
    except ValueError:
        raise RecordingError(_explain_bad_csv(path, body, header_index + 2, len(names))) from None
    if data.shape[1] != len(names):
        raise RecordingError(
            f"{path}: {data.shape[1]} values per row, expected {len(names)} (the header's columns)"
        )
    return {n: data[:, i].copy() for i, n in enumerate(names)}, metadata


def _explain_bad_csv(path: Path, body: list[str], first_line_no: int, n_cols: int) -> str:
    for offset, raw in enumerate(body):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split(",")
        where = f"{path} line {first_line_no + offset}"
        if len(fields) != n_cols:
            return f"{where}: {len(fields)} values, expected {n_cols} (garbled or truncated)"
        for field in fields:
            try:
                float(field)
            except ValueError:
                return f"{where}: {field.strip()[:30]!r} is not a number"
    return f"{path}: garbled below the header"


# -- npz ------------------------------------------------------------------------------------


def _read_npz(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "__columns__" not in z.files or "__metadata__" not in z.files:
                raise RecordingError(
                    f"{path} is not a recording: no __columns__/__metadata__ entries"
                )
            names = [str(n) for n in z["__columns__"]]
            metadata = json.loads(str(z["__metadata__"]))
            columns = {n: np.asarray(z[n], dtype=np.float64) for n in names}
    except RecordingError:
        raise
    except (ValueError, KeyError, EOFError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path} is not a readable .npz recording: {exc}") from exc
    if not isinstance(metadata, dict):
        raise RecordingError(f"{path}: __metadata__ is not a JSON object")
    lengths = {a.shape for a in columns.values()}
    if len(lengths) > 1:
        raise RecordingError(f"{path}: columns differ in length")
    return columns, {str(k): str(v) for k, v in metadata.items()}


# -- checks ---------------------------------------------------------------------------------


def _check_columns(columns: tuple[str, ...], path: Path) -> tuple[str, ...]:
    if not columns:
        raise RecordingError(f"recording {path}: no columns")
    for name in columns:
        if not isinstance(name, str) or not _COLUMN_RE.match(name) or name.startswith("__"):
            raise RecordingError(f"recording {path}: bad column name {name!r}")
    if len(set(columns)) != len(columns):
        raise RecordingError(f"recording {path}: repeated column names")
    return columns


def _check_metadata(metadata: dict[str, Any], path: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not _KEY_RE.match(key):
            raise RecordingError(
                f"recording {path}: metadata key {key!r} must be a word (letters, digits, _ . -)"
            )
        if key in _RESERVED_KEYS:
            raise RecordingError(f"recording {path}: metadata key {key!r} is reserved")
        text = str(value)
        if "\n" in text or "\r" in text:
            raise RecordingError(f"recording {path}: metadata {key!r} spans several lines")
        out[key] = text
    return out


def _check_writable(path: Path) -> None:
    if path.suffix.lower() not in SUFFIXES:
        raise RecordingError(
            f"cannot write recording {path}: the name must end in .csv or .npz, "
            f"not {path.suffix or '(no suffix)'!r}"
        )
    if path.is_dir():
        raise RecordingError(f"cannot write recording {path}: it is a directory")
    parent = path.parent
    if not parent.is_dir():
        raise RecordingError(f"cannot write recording {path}: no directory {parent}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RecordingError(f"cannot write recording {path}: directory {parent} is not writable")


def _first_bad_row(rows: list, columns: tuple[str, ...]) -> tuple[int, str]:
    n_cols = len(columns)
    for i, row in enumerate(rows):
        try:
            values = tuple(row)
        except TypeError:
            return i, f"is a {type(row).__name__}, not a tuple"
        if len(values) != n_cols:
            return i, f"has {len(values)} values, expected {n_cols}"
        for name, v in zip(columns, values, strict=True):
            try:
                float(v)
            except (TypeError, ValueError):
                return i, f"column {name} is {v!r}, not a number"
    return 0, "cannot be converted to floats"
