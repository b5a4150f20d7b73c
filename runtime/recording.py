"""The recording format, in one place: the columns and their units, and the code that writes
and reads a recording (README, "Recordings"). The host's recorder writes through it, ``host
plot`` and the emulator's ``replay:FILE`` operator read through it.

Columns are fixed whatever the device (4 counts, 4 joints, 3 tip and force components, 4
torques, 4 measured currents and torques), unused ones NaN, so that every recording has the
same format. ``t`` is the time in s since the first row; the clock value of the first row is
kept in the metadata (``t0_clock_s``) and the wall-clock start (``started``, ISO 8601) beside
it.

Two formats, chosen by the path's suffix when writing:

- ``.csv``: ``# key: value`` metadata lines (``format`` first, then the caller's metadata, then
  ``units``), one header line of column names, then one line per row of comma-separated
  floats (shortest round-trip ``repr``; ``nan`` for unused columns). A hand-written file with
  just a header and rows (what a person writes for ``replay:FILE``) reads too.
- ``.npz``: one float64 array per column under its own name, ``__columns__`` (the order) and
  ``__metadata__`` (a JSON object of strings); read with ``allow_pickle=False``.

``read_recording(path)`` reads either back as ``(metadata, columns)``; it looks at the file's
first bytes, not only at its name, so a file that is neither says so instead of failing deep
inside a parser. Every problem is a ``RecordingError`` (a ``ConfigurationError``) naming the
file, in one line, without echoing a binary file's bytes.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from protocol.errors import ConfigurationError

#: columns of a recording, in order (SI units: s, counts, rad or m, m, N, N*m or N, us, us, A,
#: N*m or N); ``period_error_us`` is the signed period error of a fixed-rate run's command (NaN
#: when the loop is free-running); ``i_meas0..3`` are the amplifiers' currents as the box's
#: current monitors and MAX1203 ADC measured them (the row's sample: two cycles and the
#: monitor's low-pass behind ``tau``; ``protocol.adc``), ``tau_meas0..3`` the
#: joint torques of those currents (the SPBS paper's Fig. 19); NaN where the sample carries
#: no ADC codes for the channel. For a device that turns its handle (the twin pantograph):
#: ``tip_rz`` the handle's angle (rad) and ``force_mz`` the rendered moment (N*m); the hand
#: force observer's estimates of the hand's wrench on the handle ``hand_fx, hand_fy, hand_mz``
#: (N, N, N*m) and of the handle's velocity ``obs_vx, obs_vy, obs_wz`` (m/s, rad/s); and under
#: a teleoperation or impedance controller the virtual slave's pose ``slave_x, slave_y,
#: slave_rz`` (m, rad) and ``env_fx, env_fy, env_mz``, the wrench the slave applies to its
#: environment (Lawrence's f_e: a transparent loop has hand_f = env_f); NaN where a device or
#: controller has none
RECORD_COLUMNS: tuple[str, ...] = (
    "t",
    "count0",
    "count1",
    "count2",
    "count3",
    "q0",
    "q1",
    "q2",
    "q3",
    "tip_x",
    "tip_y",
    "tip_z",
    "force_x",
    "force_y",
    "force_z",
    "tau0",
    "tau1",
    "tau2",
    "tau3",
    "rtt_us",
    "period_error_us",
    "i_meas0",
    "i_meas1",
    "i_meas2",
    "i_meas3",
    "tau_meas0",
    "tau_meas1",
    "tau_meas2",
    "tau_meas3",
    "tip_rz",
    "force_mz",
    "hand_fx",
    "hand_fy",
    "hand_mz",
    "obs_vx",
    "obs_vy",
    "obs_wz",
    "slave_x",
    "slave_y",
    "slave_rz",
    "env_fx",
    "env_fy",
    "env_mz",
)
#: units of each column, for headers and plots
RECORD_UNITS: dict[str, str] = {
    "t": "s",
    **{f"count{i}": "counts" for i in range(4)},
    **{f"q{i}": "rad or m" for i in range(4)},
    **{f"tip_{a}": "m" for a in "xyz"},
    **{f"force_{a}": "N" for a in "xyz"},
    **{f"tau{i}": "N*m or N" for i in range(4)},
    "rtt_us": "us",
    "period_error_us": "us",
    **{f"i_meas{i}": "A" for i in range(4)},
    **{f"tau_meas{i}": "N*m or N" for i in range(4)},
    "tip_rz": "rad",
    "force_mz": "N*m",
    "hand_fx": "N",
    "hand_fy": "N",
    "hand_mz": "N*m",
    "obs_vx": "m/s",
    "obs_vy": "m/s",
    "obs_wz": "rad/s",
    "slave_x": "m",
    "slave_y": "m",
    "slave_rz": "rad",
    "env_fx": "N",
    "env_fy": "N",
    "env_mz": "N*m",
}
#: value of the ``format`` metadata entry written first in every recording
FORMAT_TAG = "hapticnet-recording 1"
#: suffixes and the format each selects
SUFFIXES = (".csv", ".npz")
#: metadata keys the format itself writes
RESERVED_KEYS = ("format", "units")

_CSV_CHUNK_ROWS = 4096
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*\Z")
_COLUMN_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_METADATA_RE = re.compile(r"#\s*([A-Za-z_][A-Za-z0-9_.-]*)\s*:\s?(.*)\Z")
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"
#: what a CSV file that is not a recording is told
_NOT_CSV = "not a recording (CSV expected: '# key: value' lines, a header of column names, rows)"
_NOT_NPZ = "not a recording (.npz expected, as written by the host's --record)"


class RecordingError(ConfigurationError):
    """A recording cannot be written or read; the message names the file and the reason."""


class RecordingExistsError(RecordingError):
    """The recording's file exists already and overwriting was not asked for."""


# -- writing --------------------------------------------------------------------------------


def check_recording_path(path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """``path`` as a Path if a recording can be written there, else RecordingError (or
    RecordingExistsError when it exists and ``overwrite`` is false). Checked before a run
    starts, so that a long run does not end with nowhere to write."""
    path = Path(path)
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
    if not overwrite and (path.exists() or path.is_symlink()):
        raise RecordingExistsError(
            f"recording {path} already exists; pass --force to overwrite it "
            "(overwrite=True from Python) or choose another name"
        )
    return path


def check_columns(columns: Iterable[str], path: str | os.PathLike[str]) -> tuple[str, ...]:
    """The column names as a tuple, if they are words, none repeated and none reserved."""
    names = tuple(columns)
    if not names:
        raise RecordingError(f"recording {path}: no columns")
    for name in names:
        if not isinstance(name, str) or not _COLUMN_RE.match(name) or name.startswith("__"):
            raise RecordingError(f"recording {path}: bad column name {name!r}")
    if len(set(names)) != len(names):
        raise RecordingError(f"recording {path}: repeated column names")
    return names


def check_metadata(metadata: Mapping[str, Any], path: str | os.PathLike[str]) -> dict[str, str]:
    """The metadata as one-line strings under word keys (``format`` and ``units`` reserved)."""
    out: dict[str, str] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not _KEY_RE.match(key):
            raise RecordingError(
                f"recording {path}: metadata key {key!r} must be a word (letters, digits, _ . -)"
            )
        if key in RESERVED_KEYS:
            raise RecordingError(f"recording {path}: metadata key {key!r} is reserved")
        text = str(value)
        if "\n" in text or "\r" in text:
            raise RecordingError(f"recording {path}: metadata {key!r} spans several lines")
        out[key] = text
    return out


def write_recording(
    path: str | os.PathLike[str],
    columns: Mapping[str, Iterable[float]],
    metadata: Mapping[str, Any] | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Write equal-length columns and metadata in the format the suffix selects (see the
    module docstring) and return the path. ``format`` and ``units`` (for known columns) are
    added. The file appears atomically (a temporary file, then a rename); without
    ``overwrite`` an existing file is never replaced, not even one that appeared meanwhile
    (RecordingExistsError)."""
    path = check_recording_path(path, overwrite=overwrite)
    names = check_columns(columns, path)
    meta = {"format": FORMAT_TAG, **check_metadata(dict(metadata or {}), path)}
    meta["units"] = ",".join(RECORD_UNITS.get(name, "") for name in names)
    arrays = [np.asarray(columns[name], dtype=np.float64).reshape(-1) for name in names]
    if len({a.shape for a in arrays}) > 1:
        lengths = ", ".join(f"{n}={a.size}" for n, a in zip(names, arrays, strict=True))
        raise RecordingError(f"cannot write recording {path}: columns differ in length ({lengths})")
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            if path.suffix.lower() == ".npz":
                entries: dict[str, Any] = dict(zip(names, arrays, strict=True))
                np.savez(
                    f,
                    __columns__=np.array(names, dtype=str),
                    __metadata__=np.array(json.dumps(meta)),
                    **entries,
                )
            else:
                _write_csv(f, names, arrays, meta)
        if overwrite:
            os.replace(tmp, path)
        else:
            _rename_no_clobber(tmp, path)
    except OSError as exc:
        raise RecordingError(f"cannot write recording {path}: {exc.strerror or exc}") from exc
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
    return path


def _rename_no_clobber(tmp: Path, path: Path) -> None:
    """Move ``tmp`` to ``path`` unless ``path`` exists: a hard link fails atomically on an
    existing name. Where links are not supported, check and rename (a small race)."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise RecordingExistsError(
            f"recording {path} appeared while recording; not overwritten"
        ) from None
    except OSError:
        if path.exists() or path.is_symlink():
            raise RecordingExistsError(
                f"recording {path} appeared while recording; not overwritten"
            ) from None
        os.replace(tmp, path)


def _write_csv(
    f: IO[bytes], names: tuple[str, ...], arrays: list[np.ndarray], meta: dict[str, str]
) -> None:
    head = "".join(f"# {key}: {value}\n" for key, value in meta.items())
    f.write((head + ",".join(names) + "\n").encode())
    if not arrays or arrays[0].size == 0:
        return
    line = ",".join(["%r"] * len(names)) + "\n"
    data = np.column_stack(arrays)
    for start in range(0, len(data), _CSV_CHUNK_ROWS):
        rows = data[start : start + _CSV_CHUNK_ROWS].tolist()  # Python floats: repr round-trips
        f.write("".join([line % tuple(row) for row in rows]).encode())


# -- reading --------------------------------------------------------------------------------


def read_recording(path: str | os.PathLike[str]) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """Read a ``.csv`` or ``.npz`` recording: ``({key: value}, {column: float64 array})``.

    Columns keep the file's order and all have the same length (possibly 0). A CSV without
    metadata lines (just a header and rows) is accepted; any other file, whatever its name,
    is a RecordingError that says what was expected.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"recording {path} not found")
    if path.is_dir():
        raise RecordingError(f"recording {path} is a directory, not a file")
    try:
        with open(path, "rb") as f:
            magic = f.read(8)
        if magic.startswith(_ZIP_MAGIC):
            return _read_npz(path)
        if magic.startswith(_NPY_MAGIC):
            raise RecordingError(f"{path}: {_NOT_NPZ}; this is a single numpy array (.npy)")
        if path.suffix.lower() == ".npz":
            raise RecordingError(f"{path}: {_NOT_NPZ}; this is not a zip archive")
        return _read_csv(path, path.read_bytes())
    except OSError as exc:
        raise RecordingError(f"cannot read recording {path}: {exc.strerror or exc}") from exc


def _shown(text: str, limit: int = 40) -> str:
    """``text`` quoted for a message if it is short printable text, else a placeholder."""
    if text.isprintable() and len(text) <= limit:
        return repr(text)
    if text.isprintable():
        return repr(text[:limit] + "...")
    return "(unprintable text)"


def _read_csv(path: Path, raw: bytes) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    if b"\x00" in raw:
        raise RecordingError(f"{path}: {_NOT_CSV}; this is a binary file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise RecordingError(f"{path}: {_NOT_CSV}; this is not UTF-8 text") from None
    lines = text.splitlines()
    metadata: dict[str, str] = {}
    header_index = None
    for i, raw_line in enumerate(lines):
        line = raw_line.strip()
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
        raise RecordingError(f"{path}: {_NOT_CSV}; no header line of column names")
    header = lines[header_index].strip()
    names = tuple(n.strip() for n in header.split(","))
    bad = [n for n in names if not _COLUMN_RE.match(n)]
    if bad:
        if not header.isprintable():
            raise RecordingError(f"{path}: {_NOT_CSV}; line {header_index + 1} is not text")
        raise RecordingError(
            f"{path} line {header_index + 1}: {_NOT_CSV}; expected a header of column names "
            f"(letters, digits, _), got {_shown(header, 60)}"
        )
    if len(set(names)) != len(names):
        raise RecordingError(f"{path} line {header_index + 1}: repeated column names")
    body = lines[header_index + 1 :]
    if not any(line.split("#", 1)[0].strip() for line in body):
        return metadata, {n: np.empty(0) for n in names}
    try:
        data = np.loadtxt(body, delimiter=",", dtype=np.float64, ndmin=2, comments="#")
    except ValueError:
        raise RecordingError(_explain_bad_csv(path, body, header_index + 2, len(names))) from None
    if data.shape[1] != len(names):
        raise RecordingError(
            f"{path}: {data.shape[1]} values per row, expected {len(names)} (the header's columns)"
        )
    return metadata, {n: data[:, i].copy() for i, n in enumerate(names)}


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
                return f"{where}: {_shown(field.strip(), 30)} is not a number"
    return f"{path}: garbled below the header"


def _member(z: np.lib.npyio.NpzFile, name: str, path: Path) -> np.ndarray:
    """One array of an open .npz (an entry that is not an .npy array comes back as bytes)."""
    value = z[name]
    if not isinstance(value, np.ndarray):
        raise RecordingError(f"{path}: {_NOT_NPZ}; its {name} entry is not an array")
    return value


def _read_npz(path: Path) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    # allow_pickle=False: a recording holds numbers and strings only; nothing in a file is run
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            if "__columns__" not in files or "__metadata__" not in files:
                raise RecordingError(
                    f"{path}: {_NOT_NPZ}; it has no __columns__ and __metadata__ entries"
                )
            order = _member(z, "__columns__", path)
            meta_text = _member(z, "__metadata__", path)
            if order.ndim != 1 or order.dtype.kind != "U" or meta_text.dtype.kind != "U":
                raise RecordingError(f"{path}: {_NOT_NPZ}; its __columns__ entry is damaged")
            names = [str(n) for n in order]
            missing = [n for n in names if n not in files]
            if missing:
                raise RecordingError(f"{path}: {_NOT_NPZ}; column {missing[0]!r} is missing")
            columns = {}
            for name in names:
                array = _member(z, name, path)
                if array.ndim != 1 or array.dtype.kind not in "iuf":
                    raise RecordingError(f"{path}: {_NOT_NPZ}; column {name!r} is not numbers")
                columns[name] = np.asarray(array, dtype=np.float64)
            metadata = json.loads(str(meta_text))
    except RecordingError:
        raise
    except ValueError as exc:
        # numpy's messages here advise allow_pickle=True, which must not be followed for a
        # file of unknown origin: say what the file is instead
        why = "it holds Python objects" if "pickle" in str(exc) else "it is damaged"
        raise RecordingError(f"{path}: {_NOT_NPZ}; {why}") from None
    except (KeyError, EOFError, zipfile.BadZipFile, zlib.error, UnicodeDecodeError):
        raise RecordingError(f"{path}: {_NOT_NPZ}; the archive is truncated or damaged") from None
    if not isinstance(metadata, dict):
        raise RecordingError(f"{path}: {_NOT_NPZ}; its __metadata__ is not a JSON object")
    try:
        check_columns(names, path)
    except RecordingError:
        raise RecordingError(f"{path}: {_NOT_NPZ}; its column names are damaged") from None
    if len({a.shape for a in columns.values()}) > 1:
        raise RecordingError(f"{path}: columns differ in length")
    return {str(k): str(v) for k, v in metadata.items()}, columns
