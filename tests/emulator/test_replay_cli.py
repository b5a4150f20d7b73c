"""``python -m das_emulator --operator replay:FILE`` through real subprocesses: a host
recording in either format replays, a recording of another device and a file that is not a
recording are refused with one line and exit status 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.testing import EmulatorProcess
from runtime.recording import RECORD_COLUMNS, write_recording

pytestmark = pytest.mark.integration


def recording(path: Path, device: str | None) -> Path:
    n = 21
    columns = {c: np.full(n, np.nan) for c in RECORD_COLUMNS}
    columns["t"] = np.linspace(0.0, 2.0, n)
    columns["tip_x"] = np.full(n, 0.35)
    columns["tip_y"] = np.zeros(n)
    columns["tip_z"] = 0.01 * np.sin(np.linspace(0.0, np.pi, n))
    write_recording(path, columns, {} if device is None else {"device": device, "scene": "wall"})
    return path


def emulator(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "das_emulator", "--port", "0", "--mgmt-port", "0", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def assert_one_line_exit_2(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_a_recording_replays_in_either_format(tmp_path: Path, suffix: str) -> None:
    path = recording(tmp_path / f"push{suffix}", "spbs")
    with EmulatorProcess(["--device", "spbs", "--operator", f"replay:{path}", "--quiet"]) as emu:
        assert emu.data_port > 0
        assert any(f"operator replay:{path}" in line for line in emu.output)


def test_a_recording_of_another_device_is_refused(tmp_path: Path) -> None:
    path = recording(tmp_path / "hiphad-run.npz", "hiphad")
    proc = emulator("--device", "spbs", "--operator", f"replay:{path}")
    assert_one_line_exit_2(proc, "hiphad-run.npz", "'hiphad'", "'spbs'")


def test_a_recording_without_a_device_is_accepted(tmp_path: Path) -> None:
    path = recording(tmp_path / "anon.npz", None)
    with EmulatorProcess(["--device", "spbs", "--operator", f"replay:{path}", "--quiet"]) as emu:
        assert emu.data_port > 0


def test_garbage_is_refused_without_a_decode_error_or_pickle_advice(tmp_path: Path) -> None:
    objects = tmp_path / "objects.npz"
    np.savez(objects, x=np.array([{"evil": 1}], dtype=object))
    line = assert_one_line_exit_2(emulator("--operator", f"replay:{objects}"), "not a recording")
    assert "pickle" not in line
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\x00\xff\xfe\x01 not text")
    line = assert_one_line_exit_2(emulator("--operator", f"replay:{binary}"), "not a recording")
    assert "binary file" in line and "codec" not in line and line.isprintable()
