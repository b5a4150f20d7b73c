"""The emulator's command line in-process: argument checks (ports, watchdog) and how
``main`` turns errors into exit statuses. The same behaviour through the real program is in
``test_cli.py``."""

from __future__ import annotations

import socket

import pytest

from das_emulator import cli
from protocol.errors import ConfigurationError, HapticError


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--port", "70000"], "argument --port: 70000 is not a port number (0..65535"),
        (["--port", "-3"], "argument --port: -3 is not a port number"),
        (["--port", "x"], "argument --port: 'x' is not a port number"),
        (["--mgmt-port", "70000"], "argument --mgmt-port: 70000 is not a port number"),
        (["--mgmt-port", "-1"], "argument --mgmt-port: -1 is not a port number"),
        (["--watchdog-ms", "0"], "argument --watchdog-ms: 0 ms is outside 1..10000 ms"),
        (["--watchdog-ms", "-5"], "argument --watchdog-ms: -5 ms is outside"),
        (["--watchdog-ms", "nan"], "argument --watchdog-ms: nan ms is outside"),
        (["--watchdog-ms", "inf"], "argument --watchdog-ms: inf ms is outside"),
        (["--watchdog-ms", "1e9"], "argument --watchdog-ms: 1e9 ms is outside"),
        (["--watchdog-ms", "soon"], "argument --watchdog-ms: 'soon' is not a number"),
        (["--port", "65535"], "--port 65535 leaves no PORT + 1 for management"),
        (["--port", "5005", "--mgmt-port", "5005"], "--mgmt-port must differ from --port"),
    ],
)
def test_bad_ports_and_watchdog_are_refused_by_the_parser(args, words, capsys):
    with pytest.raises(SystemExit) as info:
        cli.parse_args(args)
    assert info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1  # one line, no usage block
    assert lines[0].startswith("error: python -m das_emulator: ")
    assert lines[0].endswith(" (see python -m das_emulator --help)")
    assert words in lines[0]


def test_good_ports_and_watchdog_pass():
    args = cli.parse_args(["--port", "0", "--mgmt-port", "65535", "--watchdog-ms", "1"])
    assert (args.port, args.mgmt_port, args.watchdog_ms) == (0, 65535, 1.0)
    args = cli.parse_args(["--port", "65535", "--mgmt-port", "0", "--watchdog-ms", "10000"])
    assert (args.port, args.mgmt_port, args.watchdog_ms) == (65535, 0, 10000.0)
    assert cli.parse_args([]).port == 5005 and cli.parse_args([]).mgmt_port is None


@pytest.mark.parametrize(
    ("error", "status"),
    [(ConfigurationError("bad request"), 2), (HapticError("the box failed"), 1)],
)
def test_main_maps_haptic_errors_to_one_line_and_an_exit_status(error, status, monkeypatch, capsys):
    async def failing_serve(args):
        raise error

    monkeypatch.setattr(cli, "serve", failing_serve)
    assert cli.main(["--port", "0", "--no-uvloop"]) == status
    assert capsys.readouterr().err == f"error: {error}\n"


@pytest.mark.parametrize("bug", [ValueError("a bug"), OSError("a bug"), KeyError("a bug")])
def test_main_lets_anything_else_through_with_its_traceback(bug, monkeypatch):
    async def buggy_serve(args):
        raise bug

    monkeypatch.setattr(cli, "serve", buggy_serve)
    with pytest.raises(type(bug)):
        cli.main(["--port", "0", "--no-uvloop"])


@pytest.mark.integration
def test_main_exits_1_when_the_data_port_is_in_use(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert cli.main(["--port", str(port), "--mgmt-port", "0", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"cannot bind the data port (udp 127.0.0.1:{port}): address already in use" in err


@pytest.mark.integration
def test_main_exits_2_for_an_address_of_another_machine(capsys):
    assert cli.main(["--host", "192.0.2.1", "--port", "0", "--mgmt-port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "192.0.2.1 is not an address of this machine" in err
