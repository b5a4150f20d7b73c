"""The emulator's command line through real subprocesses."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import socket
import subprocess
import sys

import pytest

from devices.registry import params_path
from host.management_client import ManagementClient
from host.testing import EmulatorProcess
from protocol.layouts import CONTROL_LAYOUTS, MotorCommand

pytestmark = pytest.mark.integration


def test_help_documents_every_option():
    out = subprocess.run(
        [sys.executable, "-m", "das_emulator", "--help"], capture_output=True, text=True, check=True
    ).stdout
    out = re.sub(r"-\s+", "-", out)  # argparse wraps lines after hyphens
    for option in (
        "--host",
        "--port",
        "--mgmt-port",
        "--device",
        "--operator",
        "--profile",
        "--watchdog-ms",
        "wall-push",
        "replay:FILE",
        "netburner-2010",
    ):
        assert option in out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_listens_answers_and_stops_with_a_summary(sig):
    emu = EmulatorProcess(["--operator", "idle"]).start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2.0)
            s.sendto(
                CONTROL_LAYOUTS[16].encode(MotorCommand((0.0,) * 4)), (emu.host, emu.data_port)
            )
            assert len(s.recv(64)) == 8
    finally:
        emu.proc.send_signal(sig)
        emu.proc.wait(10)
    assert emu.proc.returncode == 0
    summary = [line for line in emu.output if line.startswith("das-emulator stopped: ")]
    assert summary, emu.output
    counters = json.loads(summary[0].split(": ", 1)[1])["counters"]
    assert counters["valid"] == 1


def test_bad_arguments_give_one_line_errors():
    for args in (["--device", "teapot"], ["--operator", "dance"], ["--profile", "x"]):
        r = subprocess.run(
            [sys.executable, "-m", "das_emulator", "--port", "0", *args],
            capture_output=True,
            text=True,
            timeout=20,
        )
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr
        assert r.stderr.strip()


def emulator(*args: str) -> subprocess.CompletedProcess:
    """Run the program to completion (it is expected to refuse to start)."""
    return subprocess.run(
        [sys.executable, "-m", "das_emulator", *args], capture_output=True, text=True, timeout=30
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--port", "70000"], "argument --port: 70000 is not a port number (0..65535"),
        (["--port", "-3"], "argument --port: -3 is not a port number"),
        (["--mgmt-port", "70000"], "argument --mgmt-port: 70000 is not a port number"),
        (["--port", "0", "--mgmt-port", "-1"], "argument --mgmt-port: -1 is not a port number"),
        (["--watchdog-ms", "0"], "argument --watchdog-ms: 0 ms is outside"),
        (["--watchdog-ms", "-1"], "argument --watchdog-ms: -1 ms is outside"),
        (["--watchdog-ms", "nan"], "argument --watchdog-ms: nan ms is outside"),
        (["--watchdog-ms", "inf"], "argument --watchdog-ms: inf ms is outside"),
        (["--port", "65535"], "--port 65535 leaves no PORT + 1 for management"),
    ],
)
def test_bad_ports_and_watchdog_give_argparse_errors(args, words):
    r = emulator(*args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("python -m das_emulator: error: ") and words in last


@pytest.mark.parametrize("kind", [socket.SOCK_DGRAM, socket.SOCK_STREAM])
def test_a_data_port_in_use_is_one_line_and_exit_1(kind):
    with socket.socket(socket.AF_INET, kind) as taken:
        taken.bind(("127.0.0.1", 0))
        if kind == socket.SOCK_STREAM:
            taken.listen()
        port = taken.getsockname()[1]
        r = emulator("--port", str(port), "--mgmt-port", "0")
    assert r.returncode == 1, r.stderr
    proto = "udp" if kind == socket.SOCK_DGRAM else "tcp"
    assert r.stderr.startswith(
        f"error: cannot bind the data port ({proto} 127.0.0.1:{port}): address already in use"
    )
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_a_management_port_in_use_is_one_line_and_exit_1():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = emulator("--port", "0", "--mgmt-port", str(port))
    assert r.returncode == 1, r.stderr
    assert f"management port (tcp 127.0.0.1:{port}): address already in use" in r.stderr
    assert r.stderr.count("\n") == 1


@pytest.mark.parametrize(
    ("host", "words"),
    [("192.0.2.1", "is not an address of this machine"), ("host.invalid", "unknown host")],
)
def test_an_address_that_cannot_be_bound_is_one_line_and_exit_2(host, words):
    r = emulator("--host", host, "--port", "0", "--mgmt-port", "0")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: cannot bind the data port") and words in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


async def _hello_device(emu: EmulatorProcess) -> str | None:
    async with await ManagementClient.connect(emu.host, emu.mgmt_port) as mc:
        return (await mc.hello()).device


def test_hello_reply_names_the_emulated_device(tmp_path):
    with EmulatorProcess(["--operator", "idle"]) as emu:
        assert asyncio.run(_hello_device(emu)) == "spbs"
    with EmulatorProcess(["--operator", "idle", "--device", "hiphad"]) as emu:
        assert asyncio.run(_hello_device(emu)) == "hiphad"
    own = tmp_path / "bench_unit.toml"
    own.write_text('name = "lab-pantograph"\n' + params_path("pantograph").read_text())
    with EmulatorProcess(["--operator", "idle", "--device", str(own)]) as emu:
        assert asyncio.run(_hello_device(emu)) == "lab-pantograph"


async def _configure_and_release(emu: EmulatorProcess):
    async with await ManagementClient.connect(emu.host, emu.mgmt_port) as mc:
        await mc.hello()
        await mc.claim()
        configured = await mc.configure(rx_bytes=64, tx_bytes=64)
        assert (configured.rx_bytes, configured.tx_bytes) == (64, 64)
        await mc.release()
        return await mc.status()


def test_release_returns_to_the_sizes_given_on_the_command_line():
    with EmulatorProcess(["--operator", "idle", "--rx-bytes", "10", "--tx-bytes", "18"]) as emu:
        status = asyncio.run(_configure_and_release(emu))
        assert (status.rx_bytes, status.tx_bytes, status.mode) == (10, 18, "lockstep")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2.0)
            s.sendto(
                CONTROL_LAYOUTS[18].encode(MotorCommand((0.0,) * 4)), (emu.host, emu.data_port)
            )
            assert len(s.recv(128)) == 10
