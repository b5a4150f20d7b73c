"""``python -m host plot`` (host/commands/plot.py) through a real subprocess, on a synthetic
wall-push recording (the SPBS paper section 4.3, Figs 17-19) written with the Recorder; and
its errors: a file that is not a recording and an output that cannot be written are one line,
exit status 2 (1 is for a box or link that failed)."""

from __future__ import annotations

import argparse
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.cli import CliError
from host.recorder import Recorder
from runtime.recording import RECORD_COLUMNS, read_recording, write_recording

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
WALL_Z_M = 0.020  # the SPBS paper's wall, 20 mm into the page
STIFFNESS_N_PER_M = 1000.0
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def write_wall_push(path: Path, seconds: float = 4.0, rate_hz: float = 1000.0) -> None:
    """The sphere moves from home to 5 mm past the wall and back; a spring pushes it out."""
    meta = {"device": "spbs", "scene": "wall", "transport": "udp"}
    with Recorder(path, meta) as rec:
        for i in range(int(seconds * rate_hz)):
            t = i / rate_hz
            z = 0.0125 * (1 - math.cos(2 * math.pi * t / 2.0))
            fz = -STIFFNESS_N_PER_M * max(0.0, z - WALL_Z_M)
            tau = (0.2 * fz, 0.0, -0.2 * fz, math.nan)
            counts = (i % 65536, 0, 0, 0)
            q = (z / 0.35, 0.0, 0.0, 0.35)
            unmeasured = (math.nan,) * 22  # i_meas0..3, tau_meas0..3 (no ADC) and the rest
            rec.append(
                (t, *counts, *q, 0.35, 0.0, z, 0.0, 0.0, fz, *tau, 80.0 + i % 7, 1.5, *unmeasured)
            )


def run_host(*argv: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "host", *map(str, argv)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_plot_writes_a_png(tmp_path: Path, suffix: str) -> None:
    rec = tmp_path / f"rec{suffix}"
    out = tmp_path / "out.png"
    write_wall_push(rec)
    proc = run_host("plot", rec, "-o", out, "--title", "wall push", "--dpi", "80")
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()
    width, height = png_size(out)
    assert (width, height) == (9 * 80, 8 * 80)
    assert out.stat().st_size > 20_000  # three panels of curves, not a blank image
    assert out.read_bytes()[-8:-4] == b"IEND"  # complete


def test_missing_file_is_one_line_exit_2(tmp_path: Path) -> None:
    proc = run_host("plot", tmp_path / "nope.csv", "-o", tmp_path / "out.png")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "nope.csv" in lines[0] and "not found" in lines[0]
    assert not (tmp_path / "out.png").exists()


def assert_one_line_exit_2(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def test_garbled_file_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,tip_x\n0,0.1\n0.001,zzz\n")
    assert_one_line_exit_2(run_host("plot", bad), "bad.csv line 3")


def test_a_binary_file_is_not_echoed(tmp_path: Path) -> None:
    bad = tmp_path / "garbage.csv"
    bad.write_bytes(bytes(range(256)) * 4)
    line = assert_one_line_exit_2(run_host("plot", bad), "garbage.csv", "not a recording (CSV")
    assert line.isprintable() and "\\x" not in line
    assert not (tmp_path / "garbage.png").exists()


def test_a_garbage_npz_does_not_advise_pickle(tmp_path: Path) -> None:
    bad = tmp_path / "objects.npz"
    np.savez(bad, __columns__=np.array(["t"]), __metadata__=np.array("{}"),
             t=np.array([{"evil": 1}], dtype=object))  # fmt: skip
    line = assert_one_line_exit_2(run_host("plot", bad), "objects.npz", "not a recording (.npz")
    assert "pickle" not in line.lower()
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    assert_one_line_exit_2(run_host("plot", other), "other.npz", "not a recording")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_an_output_that_cannot_be_written_is_exit_2_not_1(tmp_path: Path) -> None:
    """The device is full (a symlink to /dev/full: every write fails, even as root)."""
    rec = tmp_path / "rec.csv"
    write_wall_push(rec, seconds=0.2)
    out = tmp_path / "full.png"
    out.symlink_to("/dev/full")
    line = assert_one_line_exit_2(run_host("plot", rec, "-o", out), "cannot write", "full.png")
    assert "No space left" in line


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("adir", "is a directory"),
        ("nowhere/out.png", "no directory"),
        ("out.xyz", "unknown image format 'xyz'"),
        ("rec.csv", "the recording itself"),
    ],
)
def test_bad_outputs_are_one_line_exit_2(tmp_path: Path, name: str, fragment: str) -> None:
    rec = tmp_path / "rec.csv"
    write_wall_push(rec, seconds=0.2)
    (tmp_path / "adir").mkdir()
    before = rec.read_bytes()
    assert_one_line_exit_2(run_host("plot", rec, "-o", tmp_path / name), fragment)
    assert rec.read_bytes() == before


# -- in-process: cheaper paths of the same command ---------------------------------------------


def args_for(file: Path, output: Path | None = None) -> argparse.Namespace:
    """The arguments as the command's own parser makes them."""
    from host.commands import plot

    parser = argparse.ArgumentParser()
    plot.add_arguments(parser)
    out = [] if output is None else ["-o", str(output)]
    return parser.parse_args([str(file), *out, "--dpi", "50"])


def test_default_output_is_the_recording_name_with_png(tmp_path: Path, capsys) -> None:
    from host.commands import plot

    rec = tmp_path / "run.npz"
    write_wall_push(rec, seconds=0.5)
    assert plot.run(args_for(rec)) == 0
    assert png_size(tmp_path / "run.png")[0] == 9 * 50
    assert "wrote" in capsys.readouterr().out


def test_missing_matplotlib_says_how_to_install(tmp_path: Path, monkeypatch) -> None:
    from host.commands import plot

    rec = tmp_path / "run.csv"
    write_wall_push(rec, seconds=0.1)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(CliError, match=r"pip install 'hapticnet\[plot\]'"):
        plot.run(args_for(rec, tmp_path / "out.png"))


def test_panels_have_units_and_skip_absent_joints(tmp_path: Path) -> None:
    from host.commands import plot

    rec = tmp_path / "run.csv"
    write_wall_push(rec, seconds=1.2)
    metadata, columns = read_recording(rec)
    fig = plot.plot_recording(columns, metadata, title="t")
    pos, force, torque = fig.axes[:3]
    assert "[mm]" in pos.get_ylabel() and "[N]" in force.get_ylabel()
    assert "N·m" in torque.get_ylabel() and "[s]" in torque.get_xlabel()
    assert len(pos.lines) == 3 and len(force.lines) == 3
    assert len(torque.lines) == 3  # tau3 is NaN throughout: left out
    assert max(pos.lines[2].get_ydata()) == pytest.approx(25.0, rel=1e-3)  # z in mm


def test_empty_recording_and_bad_output_dir(tmp_path: Path) -> None:
    from host.commands import plot

    rec = tmp_path / "empty.csv"  # header only: a recorder writes none, a person might
    write_recording(rec, {c: [] for c in RECORD_COLUMNS}, {})
    with pytest.raises(CliError, match=r"empty\.csv: the recording has no rows"):
        plot.run(args_for(rec, tmp_path / "out.png"))
    with pytest.raises(CliError, match="no directory"):
        plot.run(args_for(rec, tmp_path / "nowhere" / "out.png"))


def test_a_failing_write_is_a_cli_error(tmp_path: Path, monkeypatch) -> None:
    from matplotlib.figure import Figure

    from host.commands import plot

    rec = tmp_path / "run.csv"
    write_wall_push(rec, seconds=0.1)

    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Figure, "savefig", refuse)
    with pytest.raises(CliError, match=r"cannot write .*out\.png: Permission denied"):
        plot.run(args_for(rec, tmp_path / "out.png"))


def test_old_recordings_with_absolute_time_plot_from_zero(tmp_path: Path) -> None:
    from host.commands import plot

    rec = tmp_path / "old.csv"
    t = 5000.0 + np.arange(100) * 1e-3
    write_recording(rec, {"t": t, "tip_x": np.zeros(100)}, {})
    metadata, columns = read_recording(rec)
    fig = plot.plot_recording(columns, metadata)
    assert fig.axes[0].lines[0].get_xdata()[0] == 0.0
