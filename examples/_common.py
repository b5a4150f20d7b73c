"""The command-line options every example takes: where the box is and how long to run."""

from __future__ import annotations

import argparse


def example_arguments(description: str, *, device: str = "spbs") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--das",
        default="127.0.0.1:5005",
        metavar="HOST:PORT",
        help="the box's data port (default %(default)s; start one with python -m das_emulator)",
    )
    parser.add_argument("--mgmt-port", type=int, default=None, help="default: data port + 1")
    parser.add_argument(
        "--duration", type=float, default=5.0, metavar="S", help="seconds (default %(default)g)"
    )
    parser.add_argument("--device", default=device, help="device (default %(default)s)")
    return parser


def run(main) -> int:
    """Run the example's coroutine (or plain function); a ``HapticError`` is one line (exit 2
    for a request that cannot be carried out, 1 when the box or the link failed), Ctrl-C exits
    130 without a traceback (the box has been sent zeros and released by then), anything else
    a traceback."""
    import asyncio
    import inspect
    import sys

    import host

    try:
        return asyncio.run(main()) if inspect.iscoroutinefunction(main) else main()
    except KeyboardInterrupt:
        print("interrupted: zero torques sent, the box released", file=sys.stderr)
        return 130
    except host.ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except host.HapticError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
