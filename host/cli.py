"""The host command line: ``python -m host COMMAND``.

Each command lives in a module of ``host.commands`` exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Errors a person can act on are
``CliError`` (or the project's own error types): printed as one line, no traceback; exit
status 2 for a request that cannot be carried out, 1 when the box or the link failed. Bad
arguments are one line too (``error: python -m host run: ... (see python -m host run --help)``,
exit status 2), every command's parser being a ``runtime.options.OneLineParser``.
"""

from __future__ import annotations

import argparse
import importlib

from protocol.errors import ConfigurationError
from runtime.exits import exit_status
from runtime.options import OneLineParser

#: command -> module implementing it
COMMANDS: dict[str, str] = {
    "kinematics": "host.commands.kinematics",
    "run": "host.commands.run",
    "status": "host.commands.status",
    "demo": "host.commands.demo",
    "plot": "host.commands.plot",
    "goto": "host.commands.goto",
    "home": "host.commands.home",
    "calibrate": "host.commands.calibrate",
}


class CliError(ConfigurationError):
    """A problem with the user's request; the message says what to change."""


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = OneLineParser(
        prog="python -m host", description="Host side of a networked haptic device."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    modules = {}
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # command not built yet
        modules[name] = module
        p = sub.add_parser(name, help=module.HELP, description=module.__doc__)
        module.add_arguments(p)
    return parser, modules


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, except that arguments no parser knows are refused by the
    command's own parser, whose ``--help`` lists what it takes."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        commands = next(
            a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)
        )
        commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parse_args(parser, argv)
    return exit_status(lambda: modules[args.command].run(args))
