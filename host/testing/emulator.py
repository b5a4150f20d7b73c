"""Start an emulated box (``python -m das_emulator``) as a subprocess on free ports and find out
where it listens: used by ``python -m host demo``, the benchmarks, the project's integration
tests and a user's own tests (one way to do it). It runs the emulator as a program, so the host
never imports the emulator's code.

The child gets a session of its own: a Ctrl-C typed in the terminal reaches only the host,
which then stops its loop cleanly and stops the emulator itself. And it dies with its parent:
it runs with ``--stop-with-parent``, its stdin a pipe that only this process holds the other
end of, so that however this process ends (kill -9 included) the emulator stops within
moments and frees its ports (a pipe rather than Linux's ``PR_SET_PDEATHSIG``, which follows the
thread that started the child rather than its process and needs an unsafe ``preexec_fn``:
see ``das_emulator.cli.stop_with_parent``)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from protocol.errors import HapticError
from runtime.options import check_port

_LISTEN = re.compile(r"data udp\+tcp (\S+):(\d+), management tcp \S+:(\d+)")


class EmulatorStartError(HapticError):
    """The emulator subprocess exited or said nothing before the timeout."""


@dataclass
class EmulatorProcess:
    """A running ``python -m das_emulator``; a context manager that stops it on exit.

    ``port`` is the data port to listen on (0, the default: any free one) and ``mgmt_port`` the
    management port (0, the default: ``port + 1`` when a port is given, else any free one);
    once started, ``data_port`` and ``mgmt_port`` say where it listens."""

    args: list[str] = field(default_factory=list)
    start_timeout_s: float = 10.0
    host: str = "127.0.0.1"
    data_port: int = 0
    mgmt_port: int = 0
    proc: subprocess.Popen | None = None
    output: list[str] = field(default_factory=list)
    port: int = 0

    @property
    def das(self) -> str:
        return f"{self.host}:{self.data_port}"

    def start(self) -> EmulatorProcess:
        port = check_port(self.port, "port", allow_zero=True)
        mgmt_port = check_port(self.mgmt_port, "mgmt_port", allow_zero=True)
        if mgmt_port == 0 and port != 0:
            mgmt_port = port + 1
        ports = ["--port", str(port), "--mgmt-port", str(mgmt_port)]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "das_emulator", *ports, "--stop-with-parent", *self.args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.PIPE,  # never written: its end of file says this process is gone
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,  # the terminal's SIGINT is the host's to handle
        )
        return self._await_listening("the emulator did not start")

    def _await_listening(self, failure: str) -> EmulatorProcess:
        """Read its output until it says where it listens; stop it and raise on a timeout."""
        deadline = time.monotonic() + self.start_timeout_s
        assert self.proc is not None and self.proc.stdout is not None
        while True:
            line = self._readline(deadline)
            if line is None:
                self.stop()
                raise EmulatorStartError(f"{failure}: " + " | ".join(self.output[-5:]))
            self.output.append(line.rstrip())
            m = _LISTEN.search(line)
            if m:
                self.host, self.data_port, self.mgmt_port = m[1], int(m[2]), int(m[3])
                break
        threading.Thread(target=self._drain, daemon=True).start()
        return self

    def _readline(self, deadline: float) -> str | None:
        result: list[str] = []
        assert self.proc is not None and self.proc.stdout is not None
        stdout = self.proc.stdout
        t = threading.Thread(target=lambda: result.append(stdout.readline()))
        t.daemon = True
        t.start()
        t.join(max(0.0, deadline - time.monotonic()))
        if not result or not result[0]:
            return None
        return result[0]

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line.rstrip())

    def kill(self) -> None:
        """Kill it hard, as a box that loses power would vanish."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._close_stdin()

    def _close_stdin(self) -> None:
        if self.proc is not None and self.proc.stdin is not None:
            self.proc.stdin.close()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT (the emulator prints its counters), then kill if it lingers."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout_s)
        self._close_stdin()
        return proc.returncode

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
