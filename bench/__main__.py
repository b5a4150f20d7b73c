"""``python -m bench NAME``: run one benchmark. Each benchmark module exposes
``add_arguments(parser)`` and ``run(args) -> int``; they print ratios measured side by side in
one run, never absolute pass/fail thresholds.

Bad arguments are refused before anything is measured, with one line on stderr and exit
status 2; exit status 1 means the box or the link failed during a benchmark.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from protocol.errors import ConfigurationError, HapticError

#: subcommand -> (module, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "codec": ("bench.codec", "ns per pack/unpack of the wire layouts beside a bare struct call"),
    "kinematics": ("bench.kinematics", "us per FK, Jacobian and torque map for every device"),
    "emulator": ("bench.emulator", "us per handled command beside a bare socket echo"),
    "loop": ("bench.loop", "the whole closed loop beside a raw ping-pong"),
    "sweep": ("bench.sweep", "payload sweep reproducing the SPBS paper's Tables 2 and 3"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``error: ...``), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = OneLineParser(prog="python -m bench", description=__doc__)
    sub = parser.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    modules = {}
    for name, (module_name, help_text) in BENCHMARKS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # not built yet
        modules[name] = module
        p = sub.add_parser(name, help=help_text, description=module.__doc__)
        module.add_arguments(p)
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    try:
        return modules[args.benchmark].run(args) or 0
    except ConfigurationError as exc:  # the request cannot be carried out as given
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except HapticError as exc:  # the box or the link failed
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
