"""The demo: start an emulated box (SPBS, the wall-push operator: the seed's experiment of
section 4.3) as a subprocess, and run the haptic loop against it with the live dashboard.
Ctrl-C stops both cleanly."""

from __future__ import annotations

import argparse
import sys

from host.cli import CliError
from host.commands.run import add_run_arguments, options_from_args, run_session
from host.testing import EmulatorProcess, EmulatorStartError

HELP = "run the host against an emulated SPBS box pushing into the virtual wall"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p)
    p.add_argument(
        "--operator",
        default="wall-push",
        help="the emulator's operator model (default %(default)s)",
    )
    p.add_argument(
        "--profile", default="none", help="the emulator's timing profile: none or netburner-2010"
    )
    p.set_defaults(duration=10.0)


def run(args: argparse.Namespace) -> int:
    emulator_args = [
        "--device",
        args.device,
        "--operator",
        args.operator,
        "--profile",
        args.profile,
        "--quiet",
    ]
    try:
        emulator = EmulatorProcess(emulator_args).start()
    except EmulatorStartError as exc:
        raise CliError(str(exc)) from None
    try:
        args.das = emulator.das
        args.mgmt_port = emulator.mgmt_port
        args.timeout = 2.0
        options = options_from_args(args)
        dashboard = not (args.json or args.no_dashboard) and sys.stdout.isatty()
        if not args.json:
            print(
                f"emulated box (device {args.device}, operator {args.operator}) at "
                f"{emulator.das}; running {options.duration_s:g} s over "
                f"{options.transport.upper()}",
                flush=True,
            )
        return run_session(options, dashboard=dashboard, as_json=args.json)
    finally:
        emulator.stop()
