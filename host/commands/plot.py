"""Plot a recording the way the SPBS paper section 4.3 shows the wall-push experiment (Figs 17-19).

``python -m host plot FILE [-o OUT.png] [--title T] [--dpi N]``

FILE is a ``.csv`` or ``.npz`` recording (what ``host run --record`` writes). Three stacked
panels share the time axis (seconds since the first row): the tip position (x, y, z, shown in
mm), the Cartesian force at the haptic interface point (x, y, z, N) and the joint torques
(N*m; N for a prismatic joint). Columns that are NaN throughout (joints a device does not
have) are left out. OUT defaults to FILE with the suffix ``.png``; its suffix picks the image format
(png, pdf, svg, ...); an existing image is replaced. Needs matplotlib: ``pip install
'hapticnet[plot]'``.

A file that is not a recording, an output that cannot be written (no such directory, not
writable, an unknown image format) are one-line errors, exit status 2.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from host.cli import CliError
from runtime.recording import read_recording

if TYPE_CHECKING:
    from matplotlib.figure import Figure

HELP = (
    "plot a recording: tip position, force and joint torques against time (SPBS paper, Figs 17-19)"
)

#: (panel label with units, scale from SI to the displayed unit, columns)
PANELS: tuple[tuple[str, float, tuple[str, ...]], ...] = (
    ("tip position [mm]", 1e3, ("tip_x", "tip_y", "tip_z")),
    ("force [N]", 1.0, ("force_x", "force_y", "force_z")),
    ("joint torque [N·m] (prismatic: N)", 1.0, ("tau0", "tau1", "tau2", "tau3")),
)
#: legend label of each column
LABELS = {
    "tip_x": "x",
    "tip_y": "y",
    "tip_z": "z",
    "force_x": "$F_x$",
    "force_y": "$F_y$",
    "force_z": "$F_z$",
    **{f"tau{i}": f"joint {i}" for i in range(4)},
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="recording, .csv or .npz (from run --record)")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        help="image to write; the suffix picks the format (default: FILE with .png)",
    )
    parser.add_argument("--title", help="figure title (default: file name, device and scene)")
    parser.add_argument("--dpi", type=int, default=120, help="resolution (default 120)")


def run(args: argparse.Namespace) -> int:
    output: Path = args.output or args.file.with_suffix(".png")
    if args.dpi <= 0:
        raise CliError(f"--dpi must be positive, got {args.dpi}")
    check_output(output, args.file)
    metadata, columns = read_recording(args.file)
    if "t" not in columns:
        raise CliError(f"{args.file}: the recording has no t column (time, s) to plot against")
    if columns["t"].size == 0:
        raise CliError(f"{args.file}: the recording has no rows")
    fig = plot_recording(columns, metadata, title=args.title or default_title(args.file, metadata))
    check_format(fig, output)
    try:
        fig.savefig(output, dpi=args.dpi)
    except OSError as exc:  # not writable, disk full, ...: the request cannot be carried out
        raise CliError(f"cannot write {output}: {exc.strerror or exc}") from None
    except ValueError as exc:  # a format matplotlib cannot write after all
        raise CliError(f"cannot write {output}: {str(exc).splitlines()[0]}") from None
    print(f"wrote {output}")
    return 0


def check_output(output: Path, recording: Path) -> None:
    """Refuse an output that cannot be written, before the recording is read and plotted."""
    if output.is_dir():
        raise CliError(f"cannot write {output}: it is a directory")
    if not output.parent.is_dir():
        raise CliError(f"cannot write {output}: no directory {output.parent}")
    if not os.access(output.parent, os.W_OK | os.X_OK):
        raise CliError(f"cannot write {output}: directory {output.parent} is not writable")
    if output.exists() and not os.access(output, os.W_OK):
        raise CliError(f"cannot write {output}: the file is not writable")
    try:
        same = output.exists() and recording.exists() and output.samefile(recording)
    except OSError:
        same = False
    if same:
        raise CliError(f"cannot write {output}: it is the recording itself; choose another -o")


def check_format(fig: Figure, output: Path) -> None:
    """The image format the output's suffix names must be one matplotlib writes."""
    kind = output.suffix.lower().lstrip(".")
    supported = fig.canvas.get_supported_filetypes()
    if kind and kind not in supported:
        raise CliError(
            f"cannot write {output}: unknown image format {kind!r}; use one of "
            f"{', '.join(sorted(supported))}"
        )


def default_title(path: Path, metadata: dict[str, str]) -> str:
    what = " / ".join(metadata[k] for k in ("device", "scene", "transport") if metadata.get(k))
    return f"{path.name}: {what}" if what else path.name


def plot_recording(
    columns: dict[str, np.ndarray], metadata: dict[str, str], *, title: str = ""
) -> Figure:
    """The three-panel figure of a recording (no pyplot: no global state, any backend)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise CliError(
            "plotting needs matplotlib, which is not installed: pip install 'hapticnet[plot]'"
        ) from None
    if "t" not in columns:
        raise CliError("the recording has no t column (time, s)")
    t = np.asarray(columns["t"], dtype=float)
    if t.size == 0:
        raise CliError("the recording has no rows")
    t = t - t[0]

    fig = Figure(figsize=(9.0, 8.0), layout="constrained")
    axes = fig.subplots(len(PANELS), 1, sharex=True)
    for ax, (label, scale, names) in zip(axes, PANELS, strict=True):
        drawn = 0
        for name in names:
            values = columns.get(name)
            if values is None or not np.isfinite(values).any():
                continue
            ax.plot(t, np.asarray(values, dtype=float) * scale, label=LABELS.get(name, name), lw=1)
            drawn += 1
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if drawn:
            ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize="small")
        else:
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center")
    axes[-1].set_xlabel("time since start [s]")
    if title:
        fig.suptitle(title)
    return fig
