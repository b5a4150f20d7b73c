"""The emulator's command line through real subprocesses."""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys

import pytest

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
