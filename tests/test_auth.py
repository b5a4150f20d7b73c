"""Authenticated ownership through the real command lines and real sockets: a box started with
``--secret-file`` is claimed with the right secret, refused (NOT_AUTHORIZED) with a wrong or
missing one, and nothing moves while it is refused: the owner, the packet sizes and the
amplifier's output current stay as they were."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys

import pytest

import host
from host.management_client import ManagementClient
from host.testing import EmulatorProcess
from protocol.codes import ErrorCode
from protocol.errors import ConfigurationError, HapticError
from protocol.layouts import CONTROL_LAYOUTS, MotorCommand

pytestmark = pytest.mark.integration

HOST = [sys.executable, "-m", "host"]
SECRET = "the lab's shared secret"


def host_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*HOST, *args], capture_output=True, text=True, timeout=timeout)


def one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def key_file(tmp_path, text: str, name: str = "box.key"):
    path = tmp_path / name
    path.write_text(text + "\n")
    path.chmod(0o600)
    return str(path)


@pytest.fixture
def keys(tmp_path):
    return key_file(tmp_path, SECRET), key_file(tmp_path, "another secret", "other.key")


def box_args(emu: EmulatorProcess) -> list[str]:
    return ["--das", emu.das, "--mgmt-port", str(emu.mgmt_port)]


def status_of(emu: EmulatorProcess) -> dict:
    r = host_cli("status", *box_args(emu), "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_right_secret_runs_and_a_wrong_or_missing_one_is_refused(keys):
    right, wrong = keys
    with EmulatorProcess(["--operator", "idle", "--secret-file", right]) as emu:
        ok = host_cli("run", *box_args(emu), "--secret-file", right, "--duration", "0.5", "--json")
        missing = host_cli("run", *box_args(emu), "--duration", "0.5", "--json")
        after_missing = status_of(emu)
        bad = host_cli("run", *box_args(emu), "--secret-file", wrong, "--duration", "0.5")
        after_bad = status_of(emu)
    assert ok.returncode == 0, ok.stderr
    result = json.loads(ok.stdout)
    assert result["outcome"] == "completed" and result["cycles"] > 0
    assert missing.returncode == 1 and missing.stdout == ""
    line = one_line(missing.stderr)
    assert "needs a secret" in line and "--secret-file" in line and "not authorized" in line
    assert bad.returncode == 1
    line = one_line(bad.stderr)
    assert "refused the claim" in line and "does not match" in line
    for status in (after_missing, after_bad):
        assert status["owner"] is None and status["current_a"] == [0.0] * 4
        assert status["secret_required"] is True
        assert status["fault"] is None
    assert after_missing["management"]["not_authorized"] == 1
    assert after_bad["management"]["not_authorized"] == 2


def test_a_box_without_a_secret_needs_none_and_ignores_one_given(keys):
    right, _ = keys
    with EmulatorProcess(["--operator", "idle"]) as emu:
        r = host_cli("run", *box_args(emu), "--secret-file", right, "--duration", "0.3", "--json")
        s = host_cli("status", *box_args(emu), "--secret-file", right, "--json")
    assert r.returncode == 0, r.stderr
    assert s.returncode == 0 and json.loads(s.stdout)["secret_required"] is False


async def _owner_drives(emu: EmulatorProcess, secret: bytes, sock: socket.socket):
    """An authorised owner: claims with the secret, configures 24/24-byte packets and drives
    channel 0 at 0.4 V; the connection stays open (returned) so that it stays the owner."""
    mc = await ManagementClient.connect(emu.host, emu.mgmt_port)
    await mc.hello()
    await mc.claim(data_port=sock.getsockname()[1], secret=secret)
    await mc.configure(rx_bytes=24, tx_bytes=24)
    loop = asyncio.get_running_loop()
    data = CONTROL_LAYOUTS[24].encode(MotorCommand((0.4, 0.0, 0.0, 0.0), echo_seq=0))
    await loop.sock_sendto(sock, data, (emu.host, emu.data_port))
    assert len(await asyncio.wait_for(loop.sock_recv(sock, 128), 2.0)) == 24
    return mc, await mc.status()


def test_nothing_moves_while_an_intruder_is_refused(keys):
    right, wrong = keys

    async def scenario(emu):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        owner, before = await _owner_drives(emu, SECRET.encode(), sock)
        try:
            loop = asyncio.get_running_loop()
            runs = [
                await loop.run_in_executor(None, lambda a=a: host_cli("run", *box_args(emu), *a))
                for a in (
                    ["--secret-file", wrong, "--duration", "0.3"],
                    ["--duration", "0.3"],
                    ["--raw", "--rx-bytes", "24", "--tx-bytes", "24", "--duration", "0.3"],
                )
            ]
            after = await owner.status()
        finally:
            await owner.close()
            sock.close()
        return before, runs, after

    with EmulatorProcess(
        ["--operator", "idle", "--watchdog-ms", "10000", "--secret-file", right]
    ) as emu:
        before, runs, after = asyncio.run(scenario(emu))
    assert [r.returncode for r in runs] == [1, 1, 1], [r.stderr for r in runs]
    assert "refused the claim" in one_line(runs[0].stderr)
    assert "needs a secret" in one_line(runs[1].stderr)
    assert "no sample received" in runs[2].stderr  # the raw host's packets were foreign
    assert before.output_current_a[0] > 0.1
    assert after.owner == before.owner is not None
    assert (after.rx_bytes, after.tx_bytes, after.mode) == (24, 24, "lockstep")
    assert after.commanded_current_a == before.commanded_current_a
    assert after.output_current_a == pytest.approx(before.output_current_a, abs=1e-9)
    assert after.fault is None and after.counters["foreign"] > 0
    assert after.management["not_authorized"] == 2


def test_the_demo_starts_its_box_with_the_same_secret(keys, tmp_path):
    right, _ = keys
    r = host_cli("demo", "--duration", "0.5", "--json", "--secret-file", right, timeout=90)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["outcome"] == "completed"
    loose = tmp_path / "loose.key"
    loose.write_text(SECRET)
    loose.chmod(0o644)
    r = host_cli("demo", "--duration", "0.5", "--secret-file", str(loose))
    assert r.returncode == 2
    assert str(loose) in one_line(r.stderr) and "other users" in r.stderr


@pytest.mark.parametrize("command", ["run", "status"])
def test_a_bad_secret_file_is_refused_before_connecting(tmp_path, command):
    r = host_cli(command, "--das", "127.0.0.1:9", "--secret-file", str(tmp_path / "none.key"))
    assert r.returncode == 2
    line = one_line(r.stderr)
    assert "cannot read secret file" in line and "none.key" in line
    empty = key_file(tmp_path, "   ", "empty.key")
    r = host_cli(command, "--das", "127.0.0.1:9", "--secret-file", empty)
    assert r.returncode == 2 and "empty.key is empty" in one_line(r.stderr)


def test_the_api_takes_the_secret(keys):
    right, _ = keys

    async def run_with(emu, secret):
        async with host.connect(emu.das, mgmt_port=emu.mgmt_port, secret=secret) as dev:
            state = await dev.read()
            return state.counts, (await dev.status()).owner

    with EmulatorProcess(["--operator", "idle", "--secret-file", right]) as emu:
        counts, owner = asyncio.run(run_with(emu, SECRET))  # str: UTF-8
        assert len(counts) == 4 and owner is not None
        asyncio.run(run_with(emu, f"  {SECRET}\n".encode()))  # stripped as from a file
        for wrong in (None, "not it"):
            with pytest.raises(HapticError) as info:
                asyncio.run(run_with(emu, wrong))
            assert info.value.code == ErrorCode.NOT_AUTHORIZED
            assert "\n" not in str(info.value)
    with pytest.raises(ConfigurationError, match="empty"):
        host.connect("127.0.0.1:9", secret=" ")
    with pytest.raises(ConfigurationError, match="raw mode"):
        host.connect("127.0.0.1:9", raw=True, secret=SECRET)


def test_an_unclaimed_box_with_a_secret_obeys_no_raw_sender(keys):
    """No first-sender rule on a box with a secret: a raw host's commands are foreign."""
    right, _ = keys
    with EmulatorProcess(["--operator", "idle", "--secret-file", right]) as emu:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(0.3)
            s.sendto(
                CONTROL_LAYOUTS[16].encode(MotorCommand((1.0, 1.0, 1.0, 1.0))),
                (emu.host, emu.data_port),
            )
            with pytest.raises(TimeoutError):
                s.recv(64)  # no answer: the box has no owner to answer
        r = host_cli("run", *box_args(emu), "--raw", "--duration", "0.3", "--no-dashboard")
        status = status_of(emu)
    assert r.returncode == 1 and "no sample received" in r.stderr
    assert status["owner"] is None and status["current_a"] == [0.0] * 4
    assert status["counters"]["foreign"] > 1 and status["counters"]["valid"] == 0
