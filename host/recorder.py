"""Recording of a run: one row per control cycle, kept in memory and written once at the end.

The control loop calls ``Recorder.append(row)`` with a tuple in ``RECORD_COLUMNS`` order
(``runtime.recording``): ``(now, count0..3, q0..3, tip_x, tip_y, tip_z, force_x, force_y,
force_z, tau0..3, rtt_us)``. That is the hot path: it stores a reference to the tuple in the
current chunk (a plain list of ``CHUNK_ROWS`` rows) and starts a new chunk when that one is
full, so it costs about a list append, never formats or writes, and memory grows a chunk at a
time instead of one large block being reallocated. Rows are checked, converted and written by
``close()``.

The file (``.csv`` or ``.npz`` by suffix, the format of ``runtime.recording``) is written
through ``runtime.recording.write_recording``:

- the path is checked when the recorder is made, before any connection: a bad name, a missing
  or read-only directory, or an existing file (unless ``overwrite=True``; ``host run
  --force``) fail at once, so a long run never ends with nowhere to write;
- nothing at all is written when no row was recorded (a failed connect leaves no file);
- column ``t`` starts at 0: the first row's clock value is subtracted and kept in the metadata
  as ``t0_clock_s``, beside the wall-clock start ``started`` (ISO 8601, added unless given);
- should the file appear during the run although overwriting was not asked for, the rows go
  to the first free ``NAME-1.csv``, ``NAME-2.csv``, ...; ``close()`` returns the path written.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from runtime.recording import (
    FORMAT_TAG,
    RECORD_COLUMNS,
    RecordingError,
    RecordingExistsError,
    check_columns,
    check_metadata,
    check_recording_path,
    write_recording,
)

__all__ = [
    "CHUNK_ROWS",
    "FORMAT_TAG",
    "T0_KEY",
    "Recorder",
    "RecordingError",
    "write_recording",
]

#: rows per in-memory chunk (about 32 KiB of pointers per chunk)
CHUNK_ROWS = 4096
#: metadata key of the clock value (s) of the first row, which ``t`` is relative to
T0_KEY = "t0_clock_s"
#: how many alternative names ``close()`` tries when the file appeared during the run
_MAX_ALTERNATIVES = 1000


class _Closed:
    """Stands in for the current chunk once the recorder is closed."""

    __slots__ = ()

    def append(self, row: object) -> None:
        raise RecordingError("append() after close(): the recording has already been written")


class Recorder:
    """Collects one row per cycle and writes them to ``path`` (``.csv`` or ``.npz``) on close.

    ``metadata`` (device, scene, transport, ...) goes into the file as strings; ``started``
    (UTC, ISO 8601) is added unless given. An existing file is refused here, at construction,
    unless ``overwrite`` is true. See the module docstring for what ``close()`` writes.
    """

    __slots__ = ("_chunks", "_columns", "_metadata", "_overwrite", "_path", "_rows", "_written")

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Any] | None = None,
        *,
        overwrite: bool = False,
        columns: Sequence[str] = RECORD_COLUMNS,
    ) -> None:
        self._path = check_recording_path(path, overwrite=overwrite)
        self._overwrite = bool(overwrite)
        self._columns = check_columns(columns, self._path)
        self._metadata = check_metadata(dict(metadata or {}), self._path)
        if T0_KEY in self._metadata:
            raise RecordingError(
                f"recording {self._path}: metadata key {T0_KEY!r} is reserved (the recorder "
                "sets it to the first row's clock value)"
            )
        self._metadata.setdefault("started", datetime.now(UTC).isoformat(timespec="seconds"))
        self._chunks: list[list[tuple]] = []
        self._rows: list[tuple] | _Closed = []
        self._written: Path | None = None

    # -- hot path -------------------------------------------------------------------------

    def append(self, row: tuple) -> None:
        """Keep ``row`` (a tuple in column order) for the file. No check, no copy, no I/O."""
        # a _Closed raises in append() before it would be counted (no narrowing on the hot path)
        rows: list[tuple] = self._rows  # type: ignore[assignment]
        rows.append(row)
        if len(rows) >= CHUNK_ROWS:
            self._chunks.append(rows)
            self._rows = []

    # -- off the hot path -----------------------------------------------------------------

    @property
    def path(self) -> Path:
        """Where the recording is to be written (see ``written`` for where it was)."""
        return self._path

    @property
    def written(self) -> Path | None:
        """The file ``close()`` wrote, or None (not closed yet, or no row recorded)."""
        return self._written

    @property
    def overwrite(self) -> bool:
        return self._overwrite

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

    def close(self) -> Path | None:
        """Check the rows and write the file; return its path, or None when no row was
        recorded (then nothing is written). Closing twice returns the same; if writing fails
        the rows are kept and ``close()`` may be called again."""
        if self.closed:
            return self._written
        if len(self) == 0:
            self._rows = _Closed()
            return None
        data = self._as_array()
        metadata = dict(self._metadata)
        if "t" in self._columns:
            i = self._columns.index("t")
            t0 = float(data[0, i])
            if np.isfinite(t0):
                data[:, i] -= t0
                metadata[T0_KEY] = repr(t0)
        columns = dict(zip(self._columns, data.T, strict=True))
        self._written = self._write(columns, metadata)
        self._chunks = []
        self._rows = _Closed()
        return self._written

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        # write what was recorded even when the run failed: that is when it is wanted most
        self.close()

    def _write(self, columns: dict[str, np.ndarray], metadata: dict[str, str]) -> Path:
        try:
            return write_recording(self._path, columns, metadata, overwrite=self._overwrite)
        except RecordingExistsError:
            pass  # it appeared during the run: keep the rows under a free name next to it
        stem, suffix = self._path.stem, self._path.suffix
        for k in range(1, _MAX_ALTERNATIVES + 1):
            other = self._path.with_name(f"{stem}-{k}{suffix}")
            if other.exists() or other.is_symlink():
                continue
            try:
                return write_recording(other, columns, metadata, overwrite=False)
            except RecordingExistsError:
                continue
        raise RecordingError(
            f"cannot write recording {self._path}: it appeared during the run and "
            f"{stem}-1{suffix} .. {stem}-{_MAX_ALTERNATIVES}{suffix} are taken too"
        )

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
