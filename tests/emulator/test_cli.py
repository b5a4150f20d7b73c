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

from das_emulator.cli import is_loopback, parse_args
from devices.registry import params_path
from host.management_client import ManagementClient
from host.testing import EmulatorProcess
from protocol.codes import ErrorCode
from protocol.errors import RemoteError
from protocol.layouts import CONTROL_LAYOUTS, MotorCommand
from protocol.management import claim_mac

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
        "--secret-file",
        "--mgmt-max-connections",
        "--mgmt-idle-timeout",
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
        (["--mgmt-max-connections", "0"], "argument --mgmt-max-connections: '0' is not a whole"),
        (["--mgmt-idle-timeout", "0"], "argument --mgmt-idle-timeout: '0' is not a positive"),
        (["--mgmt-idle-timeout", "nan"], "argument --mgmt-idle-timeout: 'nan' is not a positive"),
    ],
)
def test_bad_ports_and_watchdog_give_argparse_errors(args, words):
    r = emulator(*args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr  # one line, no usage block
    assert lines[0].startswith("error: python -m das_emulator: ") and words in lines[0]
    assert lines[0].endswith(" (see python -m das_emulator --help)")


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


# ---- where the box listens, and its secret -------------------------------------------------


def secret_file(tmp_path, text="lab secret\n", mode=0o600, name="box.key"):
    path = tmp_path / name
    path.write_text(text)
    path.chmod(mode)
    return path


def test_the_box_listens_on_loopback_unless_told_otherwise():
    assert parse_args([]).host == "127.0.0.1"
    with EmulatorProcess(["--operator", "idle"]) as emu:
        assert emu.host == "127.0.0.1"
        assert "no secret" in emu.output[0]
    for host in ("127.0.0.1", "127.3.2.1", "::1", "[::1]", "localhost", "LOCALHOST"):
        assert is_loopback(host), host
    for host in ("0.0.0.0", "::", "192.168.1.20", "10.0.0.1", "example.org", "127.0.0.1.nip.io"):
        assert not is_loopback(host), host


def test_a_non_loopback_address_without_a_secret_is_refused_at_start():
    r = emulator("--host", "0.0.0.0", "--port", "0", "--mgmt-port", "0")
    assert r.returncode == 2, r.stderr
    assert r.stdout == "" and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith(
        "error: --host 0.0.0.0 is not a loopback address: give --secret-file"
    )


def test_a_non_loopback_address_with_a_secret_starts(tmp_path):
    key = secret_file(tmp_path)
    with EmulatorProcess(
        ["--operator", "idle", "--host", "0.0.0.0", "--secret-file", str(key)]
    ) as emu:
        assert emu.host == "0.0.0.0" and "claims need the secret" in emu.output[0]
        assert "lab secret" not in " ".join(emu.output)  # the secret is never printed


@pytest.mark.parametrize(
    ("text", "mode", "words"),
    [
        ("lab secret", 0o644, "is readable or writable by other users (mode 0644): chmod o-rw"),
        ("lab secret", 0o606, "is readable or writable by other users"),
        (" \n", 0o600, "is empty"),
        (None, None, "cannot read secret file"),
    ],
    ids=["world-readable", "world-writable", "empty", "missing"],
)
def test_a_bad_secret_file_is_one_line_naming_it_and_exit_2(tmp_path, text, mode, words):
    path = tmp_path / "missing.key" if text is None else secret_file(tmp_path, text, mode)
    r = emulator("--port", "0", "--mgmt-port", "0", "--secret-file", str(path))
    assert r.returncode == 2, r.stderr
    assert r.stdout == "" and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert str(path) in r.stderr and words in r.stderr


async def _claims(emu: EmulatorProcess, secret: bytes | None):
    """Claim with ``secret`` (None: no MAC); the box's answer and its status."""
    async with await ManagementClient.connect(emu.host, emu.mgmt_port) as mc:
        hello = await mc.hello()
        try:
            await mc.claim(secret=secret)
            outcome = "owner"
        except RemoteError as exc:
            outcome = exc.code
        return hello, outcome, await mc.status()


def test_the_secret_file_is_what_claims_must_prove(tmp_path):
    key = secret_file(tmp_path, "  lab secret \n")  # surrounding whitespace is not the secret
    with EmulatorProcess(["--operator", "idle", "--secret-file", str(key)]) as emu:
        hello, outcome, status = asyncio.run(_claims(emu, b"lab secret"))
        assert hello.nonce is not None and outcome == "owner"
        _, outcome, status = asyncio.run(_claims(emu, b"lab secret "))  # stripped the same way
        assert outcome == "owner"
        for wrong in (None, b"lab-secret", b"lab secret!"):
            _, outcome, status = asyncio.run(_claims(emu, wrong))
            assert outcome == ErrorCode.NOT_AUTHORIZED and status.owner is None
        assert status.management["not_authorized"] == 3
        assert status.output_current_a == (0.0,) * 4


async def _a_second_connection(emu: EmulatorProcess):
    async with await ManagementClient.connect(emu.host, emu.mgmt_port) as first:
        await first.hello()
        async with await ManagementClient.connect(emu.host, emu.mgmt_port) as second:
            with pytest.raises(RemoteError) as info:
                await second.hello()
        return info.value, await first.status()


def test_the_maximum_of_management_connections_is_configurable():
    with EmulatorProcess(["--operator", "idle", "--mgmt-max-connections", "1"]) as emu:
        error, status = asyncio.run(_a_second_connection(emu))
    assert error.code == ErrorCode.TOO_MANY_CONNECTIONS and "maximum of 1" in str(error)
    assert status.management["refused"] == 1


def test_claim_mac_helper_matches_the_box(tmp_path):
    """The MAC a third-party host computes by the docs' recipe is accepted."""
    import hashlib
    import hmac

    key = secret_file(tmp_path, "k")

    async def go(emu):
        async with await ManagementClient.connect(emu.host, emu.mgmt_port) as mc:
            nonce = (await mc.hello()).nonce
            mac = hmac.new(b"k", bytes.fromhex(nonce), hashlib.sha256).hexdigest()
            assert mac == claim_mac(b"k", nonce)
            await mc.claim(mac=mac)
            return (await mc.status()).owner

    with EmulatorProcess(["--operator", "idle", "--secret-file", str(key)]) as emu:
        assert asyncio.run(go(emu)) is not None
