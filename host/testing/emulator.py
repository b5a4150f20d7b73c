"""Start an emulated box (``python -m das_emulator``) as a subprocess on free ports and find out
where it listens: used by ``python -m host demo``, the benchmarks, the project's integration
tests and a user's own tests (one way to do it). It runs the emulator as a program, so the host
never imports the emulator's code.

The child gets a session of its own: a Ctrl-C typed in the terminal reaches only the host,
which then stops its loop cleanly and stops the emulator itself."""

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

_LISTEN = re.compile(r"data udp\+tcp (\S+):(\d+), management tcp \S+:(\d+)")


class EmulatorStartError(HapticError):
    """The emulator subprocess exited or said nothing before the timeout."""


@dataclass
class EmulatorProcess:
    """A running ``python -m das_emulator``; a context manager that stops it on exit."""

    args: list[str] = field(default_factory=list)
    start_timeout_s: float = 10.0
    host: str = "127.0.0.1"
    data_port: int = 0
    mgmt_port: int = 0
    proc: subprocess.Popen | None = None
    output: list[str] = field(default_factory=list)

    @property
    def das(self) -> str:
        return f"{self.host}:{self.data_port}"

    def start(self) -> EmulatorProcess:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "das_emulator", "--port", "0", "--mgmt-port", "0", *self.args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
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
        return proc.returncode

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
