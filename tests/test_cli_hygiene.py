"""The command lines' manners, through real subprocesses (issue 23, defects 3 and 6): argument
errors are one line with a ``--help`` hint, exit status 2; an emulated box started by
``python -m host demo`` or ``host.testing.EmulatorProcess`` dies with the process that started
it, kill -9 included, and frees its ports; ``EmulatorProcess(port=P)`` listens on P."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.testing import EmulatorProcess

pytestmark = pytest.mark.integration

PY = sys.executable


@pytest.mark.parametrize(
    "argv",
    [
        ["host", "run", "--bogus"],  # a bad flag
        ["host", "demo", "--duration", "x"],  # a bad value
        ["host", "run", "--transport", "carrier-pigeon"],  # a bad choice
        ["host", "kinematics"],  # a missing option
        ["host"],  # a missing command
        ["host", "nope"],  # an unknown command
        ["das_emulator", "--bogus"],
        ["das_emulator", "--port", "70000"],
        ["das_emulator", "--port", "65535"],  # refused after parsing
        ["das_emulator", "--profile", "fast"],
        ["das_emulator", "model", "--bogus"],
        ["das_emulator", "model", "--width", "x"],
    ],
)
def test_an_argument_error_is_one_line_with_a_help_hint(argv):
    r = subprocess.run([PY, "-m", *argv], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: python -m "), r.stderr
    assert lines[0].endswith("--help)"), r.stderr


def test_a_bad_flag_of_a_command_points_at_the_command_s_help():
    r = subprocess.run([PY, "-m", "host", "run", "--bogus"], capture_output=True, text=True)
    assert r.stderr == (
        "error: python -m host run: unrecognized arguments: --bogus "
        "(see python -m host run --help)\n"
    )


def test_a_port_error_keeps_argparse_s_message():
    r = subprocess.run(
        [PY, "-m", "das_emulator", "--port", "70000"], capture_output=True, text=True
    )
    assert "argument --port: 70000 is not a port number" in r.stderr


# -- the emulator dies with its parent ---------------------------------------------------------

needs_proc = pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")


def _children(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            found += [int(c) for c in task.read_text().split()]
    return found


def _gone(pid: int) -> bool:
    """Exited: no such process, or a zombie no one reaped yet (its sockets are closed)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True
    return any(line.startswith("State:") and "Z" in line.split()[1] for line in status.splitlines())


def _listening_tcp_ports(pid: int) -> set[int]:
    """The TCP ports process ``pid`` listens on (its socket inodes in /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").glob("*"):
        with contextlib.suppress(OSError):
            link = os.readlink(fd)
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                    ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def _wait_for(what: str, ok, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = ok()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _assert_dies_with(parent: subprocess.Popen, emulator_pid: int, ports: set[int]) -> None:
    """kill -9 ``parent``: its emulator must be gone within seconds and ``ports`` free."""
    assert ports and all(not _port_free(p) for p in ports)  # held while it runs
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(10)
    try:
        _wait_for("the emulator to die with its parent", lambda: _gone(emulator_pid), 8.0)
    finally:
        if not _gone(emulator_pid):
            os.kill(emulator_pid, signal.SIGKILL)  # leave nothing behind, even on a failure
    for port in ports:  # the data port's UDP socket too
        assert _port_free(port) and _port_free(port, socket.SOCK_DGRAM), port


@needs_proc
def test_kill_9_of_the_demo_takes_its_emulator_with_it():
    demo = subprocess.Popen(
        [PY, "-m", "host", "demo", "--duration", "30", "--json"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:

        def emulator_up() -> tuple[int, set[int]] | None:
            for child in _children(demo.pid):
                ports = _listening_tcp_ports(child)
                if len(ports) == 2:  # data (TCP beside UDP) and management
                    return child, ports
            return None

        emulator, ports = _wait_for("the demo's emulator to listen", emulator_up)
        cmdline = Path(f"/proc/{emulator}/cmdline").read_bytes().split(b"\0")
        assert b"das_emulator" in cmdline
        _assert_dies_with(demo, emulator, ports)
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)


@needs_proc
def test_kill_9_of_a_process_holding_an_emulator_process_takes_the_emulator_with_it():
    code = (
        "import time\n"
        "from host.testing import EmulatorProcess\n"
        "e = EmulatorProcess(['--operator', 'idle']).start()\n"
        "print(e.proc.pid, e.data_port, e.mgmt_port, flush=True)\n"
        "time.sleep(60)\n"
    )
    holder = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None
        pid, data_port, mgmt_port = map(int, holder.stdout.readline().split())
        assert _listening_tcp_ports(pid) == {data_port, mgmt_port}
        assert not _port_free(data_port, socket.SOCK_DGRAM)
        _assert_dies_with(holder, pid, {data_port, mgmt_port})
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(10)
        if holder.stdout is not None:
            holder.stdout.close()


def test_the_emulator_stops_cleanly_when_its_stdin_closes():
    emu = EmulatorProcess(["--operator", "idle"]).start()
    try:
        assert emu.proc is not None and emu.proc.stdin is not None
        emu.proc.stdin.close()  # what any exit of this process does
        assert emu.proc.wait(8) == 0  # the clean stop, as on SIGTERM
    finally:
        emu.stop()
    assert any(line.startswith("das-emulator stopped: ") for line in emu.output)


# -- EmulatorProcess(port=...) ----------------------------------------------------------------


def _free_port_pair() -> int:
    """A port P with P and P + 1 free (TCP and UDP), for the moment."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port < 65535 and all(
            _port_free(p, kind)
            for p in (port, port + 1)
            for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM)
        ):
            return port
    raise AssertionError("no two free ports in a row")


def test_emulator_process_listens_on_the_port_given_and_the_next_for_management():
    port = _free_port_pair()
    with EmulatorProcess(["--operator", "idle"], port=port) as emu:
        assert (emu.data_port, emu.mgmt_port) == (port, port + 1)
        assert emu.das == f"127.0.0.1:{port}"
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
        socket.create_connection(("127.0.0.1", port + 1), timeout=2).close()


def test_emulator_process_takes_a_management_port_of_its_own():
    port, mgmt = _free_port_pair(), _free_port_pair()
    with EmulatorProcess(["--operator", "idle"], port=port, mgmt_port=mgmt) as emu:
        assert (emu.data_port, emu.mgmt_port) == (port, mgmt)


def test_emulator_process_refuses_a_port_that_is_not_one():
    from protocol.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="port 70000 is not a port number"):
        EmulatorProcess(port=70000).start()
