"""Run the haptic loop against a box: read encoder counts, run the device's kinematics,
render the scene, map the force to motor torques (limited per motor, direction kept) and
send the amplifier voltages, in lock-step over UDP or TCP, until the duration is over or
Ctrl-C. Stopping for any reason sends zero commands and releases the box."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from devices import DEFAULT_DEVICE, available_devices
from host.cli import CliError
from host.commands.common import add_das_arguments, parse_das
from host.session import DRIVERS, HostSession, RunOptions, RunResult
from protocol.errors import HapticError, LinkLostError
from runtime.aio import run as run_async
from runtime.options import add_packet_size_arguments

HELP = "run the haptic loop against a box (real or emulated)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_das_arguments(p)
    add_run_arguments(p)


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--transport",
        choices=("udp", "tcp"),
        default="udp",
        help="real-time transport (default udp)",
    )
    p.add_argument(
        "--device",
        default=DEFAULT_DEVICE,
        help=f"device model: {', '.join(available_devices())}, or a .toml file "
        "(default %(default)s)",
    )
    p.add_argument(
        "--scene",
        default="wall",
        help="scene name (see host/scenes) or a .toml scene file (default %(default)s)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: run until Ctrl-C)",
    )
    add_packet_size_arguments(
        p,
        rx_help="sample size received",
        tx_help="command size sent",
    )
    p.add_argument(
        "--raw",
        action="store_true",
        help="the box has no management channel: just send the packets (give the "
        "sizes with --rx-bytes/--tx-bytes)",
    )
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE",
        help="record every cycle to FILE (.csv, or .npz); plot it with python -m host plot FILE",
    )
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="per-motor torque limit in N*m (default: the device's, 0.100 for SPBS)",
    )
    p.add_argument(
        "--stability",
        choices=("refuse", "warn"),
        default="refuse",
        help="if the scene is too stiff for the measured loop rate: stop the run "
        "(refuse, default) or only warn",
    )
    p.add_argument(
        "--driver",
        choices=DRIVERS,
        default="asyncio",
        help="asyncio event loop (default), or busy-poll: a thread spinning on a non-blocking "
        "socket (lower latency, one core at 100%%)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object with the results (implies --no-dashboard)",
    )
    p.add_argument(
        "--no-dashboard", action="store_true", help="no live dashboard; print a summary at the end"
    )


def options_from_args(args: argparse.Namespace) -> RunOptions:
    host, port = parse_das(args.das)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CliError("--duration must be a positive number of seconds")
    if args.torque_limit is not None and not (
        math.isfinite(args.torque_limit) and args.torque_limit > 0
    ):
        raise CliError("--torque-limit must be a positive number of N*m")
    return RunOptions(
        host=host,
        port=port,
        mgmt_port=args.mgmt_port,
        transport=args.transport,
        device=args.device,
        scene=args.scene,
        duration_s=args.duration,
        rx_bytes=args.rx_bytes,
        tx_bytes=args.tx_bytes,
        raw=args.raw,
        record=args.record,
        connect_timeout_s=args.timeout,
        stability=args.stability,
        torque_limit_nm=args.torque_limit,
        driver=args.driver,
    )


def result_json(result: RunResult) -> dict:
    out = result.as_dict()
    out["rtt_us"] = {k: _round(v) for k, v in out["rtt_us"].items()}
    out["period_us"] = {k: _round(v) for k, v in out["period_us"].items()}
    out["rate_hz"] = _round(out["rate_hz"])
    out["max_force_n"] = _round(out["max_force_n"], 6)
    out["max_torque_nm"] = [_round(x, 6) for x in out["max_torque_nm"]]
    return out


def _round(x: float, digits: int = 1):
    return None if x is None or not math.isfinite(x) else round(x, digits)


def run_session(options: RunOptions, *, dashboard: bool, as_json: bool) -> int:
    session = HostSession(options)
    error: HapticError | None = None
    try:
        if dashboard:
            from host.dashboard import Dashboard

            with Dashboard(session.snapshot):
                result = run_async(session.run())
        else:
            result = run_async(session.run())
    except HapticError as exc:
        error = exc
        result = getattr(exc, "result", None) or session.result()
    if as_json:
        print(json.dumps(result_json(result), indent=2))
    else:
        from host.dashboard import format_summary

        print(format_summary(session.snapshot()))
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
        for f in result.faults:
            print(f"fault ({f['source']}): {f['code']}: {f['cause']}", file=sys.stderr)
    if error is not None:
        what = "link lost" if isinstance(error, LinkLostError) else "error"
        message = str(error)
        if not message.startswith(what):
            message = f"{what}: {message}"
        print(message, file=sys.stderr)
        return 1
    if any(w.startswith("scene refused") for w in result.warnings):
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    options = options_from_args(args)
    dashboard = not (args.json or args.no_dashboard) and sys.stdout.isatty()
    return run_session(options, dashboard=dashboard, as_json=args.json)
