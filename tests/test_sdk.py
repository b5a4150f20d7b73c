"""The blocking API with a background servo (``host.open``, ``host.sdk``), against an
emulated box over real sockets: a 100 Hz user loop through the 1 kHz servo, the force
falling to zero after its timeout, and the box left at zero current and released however
the block ends (checked with ``python -m host status``)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import host
from host.testing import EmulatorProcess

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]


def box_status(box: EmulatorProcess) -> dict:
    """The box as ``python -m host status --json`` reports it."""
    proc = subprocess.run(
        [sys.executable, "-m", "host", "status", "--das", box.das, "--mgmt-port",
         str(box.mgmt_port), "--json"],
        capture_output=True, text=True, timeout=30, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def released_at_zero(status: dict) -> bool:
    return status["owner"] is None and all(a == 0.0 for a in status["current_a"])


def test_a_100_hz_user_loop_renders_through_the_1_khz_servo_without_a_watchdog_fault():
    with EmulatorProcess(["--operator", "hold"]) as box:
        with host.open(box.das, mgmt_port=box.mgmt_port, rate_hz=1000.0) as dev:
            start = dev.position()
            t_end = time.monotonic() + 5.0
            while time.monotonic() < t_end:  # the Force Dimension shape: read, set, sleep
                dev.set_force((1.0, 0.0, 0.0))  # 1 N along +x against the hand's hold
                time.sleep(0.01)
            moved = [b - a for a, b in zip(start, dev.position(), strict=True)]
            applied = dev.force()
        result = dev.result
        status = box_status(box)
    assert moved[0] > 1e-4 and abs(moved[1]) < 0.2 * moved[0]  # along the force
    assert applied == pytest.approx((1.0, 0.0, 0.0))
    assert result is not None and result.ok and result.rate_set_hz == 1000.0
    # the servo ran on its own clock, many cycles for each of the user's 500 steps (how near
    # 1 kHz it stays is a speed, measured by a benchmark, not asserted by a test: on a quiet
    # machine 1000 Hz, beside two CPU burners about 920 Hz)
    assert result.cycles > 2 * 500, result.as_dict()
    # no fault in the run (a watchdog trip of the idle box before or after it is no fault)
    assert result.faults == [] and status["fault"] is None
    assert released_at_zero(status)


def test_a_force_not_set_again_falls_to_zero_after_its_timeout():
    with (
        EmulatorProcess(["--operator", "hold"]) as box,
        host.open(box.das, mgmt_port=box.mgmt_port, force_timeout_s=0.02) as dev,
    ):
        dev.set_force((0.5, 0.0, 0.0))
        dev.wait(5)
        assert dev.force() == pytest.approx((0.5, 0.0, 0.0))  # held meanwhile
        dev.wait(30)  # 20 ms at 1 kHz, and more
        assert dev.force() == (0.0, 0.0, 0.0)
        dev.set_torques((0.01, 0.0, 0.0, 0.0))
        dev.wait(5)
        assert dev.state().torques[0] == pytest.approx(0.01)
        dev.wait(30)
        assert dev.state().torques == (0.0, 0.0, 0.0, 0.0)
        with pytest.raises(host.ConfigurationError, match="3 components"):
            dev.set_force((1.0, 0.0))
        with pytest.raises(host.ConfigurationError, match="finite"):
            dev.set_force((float("nan"), 0.0, 0.0))


def test_an_exception_in_the_block_leaves_the_box_at_zero_and_released():
    with EmulatorProcess(["--operator", "hold"]) as box:
        with (
            pytest.raises(RuntimeError, match="the user's bug"),
            host.open(box.das, mgmt_port=box.mgmt_port) as dev,
        ):
            dev.set_force((2.0, 0.0, 0.0))
            dev.wait(10)
            raise RuntimeError("the user's bug")
        assert released_at_zero(box_status(box))
        with pytest.raises(host.ConfigurationError, match="closed"):
            dev.position()


def test_ctrl_c_in_an_sdk_script_exits_130_and_leaves_the_box_released():
    with EmulatorProcess(["--operator", "hold"]) as box:
        proc = subprocess.Popen(
            [sys.executable, str(ROOT / "examples" / "sdk_loop.py"), "--das", box.das,
             "--mgmt-port", str(box.mgmt_port), "--duration", "30"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        assert proc.stdout is not None
        first = proc.stdout.readline()  # the example says when its loop runs
        assert "holding" in first, first
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130, err
        assert "Traceback" not in err
        assert released_at_zero(box_status(box))


def test_bad_requests_are_refused_before_anything_starts():
    with pytest.raises(host.OptionError, match="das"):
        host.open("nowhere")
    with pytest.raises(host.ConfigurationError, match="force_timeout_s"):
        host.open("127.0.0.1:5005", force_timeout_s=0)
    with pytest.raises(host.ConfigurationError, match="rate_hz"):
        host.open("127.0.0.1:5005", rate_hz=-1)
    with (
        pytest.raises(host.HapticError, match=r"cannot reach|no reply"),
        host.open("127.0.0.1:9", mgmt_port=10),
    ):
        pass
