"""The host against the real emulator, as a user runs them: two subprocesses, real sockets,
the real command lines (``python -m das_emulator`` and ``python -m host``)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from devices import load_device
from host.rendering.scene import load_scene
from host.testing import EmulatorProcess
from runtime.recording import read_recording

pytestmark = pytest.mark.integration

HOST = [sys.executable, "-m", "host"]


def host_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*HOST, *args], capture_output=True, text=True, timeout=timeout)


def wall_stiffness() -> tuple[float, float]:
    """(k, wall z) of the shipped wall scene, read from the scene itself."""
    scene = load_scene("wall", dim=3)
    wall = scene.effects[0]
    return wall.params.stiffness_n_per_m, wall.params.point_m[2]


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_wall_push_force_follows_k_depth_and_torques_stay_limited(transport, tmp_path):
    record = tmp_path / f"wall-{transport}.csv"
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = host_cli(
            "run", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port),
            "--transport", transport, "--duration", "3", "--rx-bytes", "24", "--tx-bytes", "24",
            "--record", str(record), "--json",
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        result = json.loads(r.stdout)
        # stopping sent zeros and released the box: its amplifiers output nothing now
        s = host_cli("status", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port), "--json")
        assert s.returncode == 0, s.stderr
        status = json.loads(s.stdout)
    assert status["current_a"] == [0.0, 0.0, 0.0, 0.0]
    assert status["fault"] is None and status["owner"] is None
    assert result["transport"] == transport and result["cycles"] > 1000
    assert result["faults"] == []
    # a loaded machine may delay a reply past the 5 ms resend timeout now and then
    assert result["lost"] <= 0.002 * result["cycles"]
    if transport == "tcp":
        assert result["lost"] == 0  # TCP retransmits by itself: the host never resends

    meta, cols = read_recording(record)
    assert meta["device"] == "spbs" and len(cols["t"]) == result["cycles"]
    k, wall_z = wall_stiffness()
    depth = cols["tip_z"] - wall_z
    pushing = depth > 0.5e-3
    assert pushing.sum() > 100, "the operator never pushed into the wall"
    fz = -cols["force_z"][pushing]
    expected = k * depth[pushing]
    rel = np.abs(fz - expected) / expected
    assert np.median(rel) < 0.05 and np.quantile(rel, 0.95) < 0.05, (np.median(rel), rel.max())
    assert np.all(cols["force_z"][depth < -1e-3] == 0.0)  # free space far from the wall

    limits = load_device("spbs").motor_torque_limits_as_joint()
    for i, limit in enumerate(limits):
        assert np.nanmax(np.abs(cols[f"tau{i}"])) <= limit * (1 + 1e-9)
    assert max(result["max_torque_nm"]) <= max(limits) * (1 + 1e-9)


def test_unreachable_box_gives_a_clear_error_within_a_second():
    for transport in ("udp", "tcp"):
        t0 = time.monotonic()
        r = host_cli("run", "--das", "127.0.0.1:9", "--transport", transport, "--duration", "1",
                     "--no-dashboard", "--timeout", "0.5")  # fmt: skip
        elapsed = time.monotonic() - t0
        assert r.returncode != 0
        assert "Traceback" not in r.stderr
        assert "cannot reach the box" in r.stderr, r.stderr
        assert elapsed < 1.0 + 1.5, elapsed  # + interpreter start-up
    # the raw path (no management channel) too
    r = host_cli("run", "--das", "127.0.0.1:9", "--raw", "--duration", "1", "--no-dashboard",
                 "--timeout", "0.5")  # fmt: skip
    assert r.returncode != 0 and "cannot reach the box" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_box_killed_mid_run_gives_link_lost(transport):
    emu = EmulatorProcess(["--operator", "hold"]).start()
    try:
        proc = subprocess.Popen(
            [*HOST, "run", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port),
             "--transport", transport, "--duration", "20", "--no-dashboard"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        time.sleep(1.5)
        emu.kill()
        _out, err = proc.communicate(timeout=20)
    finally:
        emu.stop()
    assert proc.returncode not in (0, None)
    assert "link lost" in err, err
    assert "Traceback" not in err


def test_raw_box_without_management():
    with EmulatorProcess(["--operator", "idle", "--rx-bytes", "10", "--tx-bytes", "18"]) as emu:
        r = host_cli("run", "--das", emu.das, "--raw", "--rx-bytes", "10", "--tx-bytes", "18",
                     "--duration", "1", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["cycles"] > 100 and result["rx_bytes"] == 10


def test_demo_runs_from_the_command_line():
    r = host_cli("demo", "--duration", "2", "--json", timeout=90)
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["cycles"] > 500 and result["max_force_n"] > 0.0
    for key in ("transport", "rx_bytes", "tx_bytes", "cycles", "rate_hz", "rtt_us", "lost",
                "duplicates", "reordered", "max_force_n", "max_torque_nm", "faults"):  # fmt: skip
        assert key in result
    assert set(result["rtt_us"]) == {"p50", "p99", "p999", "max"}


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_busy_poll_driver_runs_the_same_loop(transport):
    with EmulatorProcess(["--operator", "hold"]) as emu:
        r = host_cli("run", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port),
                     "--transport", transport, "--driver", "busy-poll", "--duration", "1",
                     "--rx-bytes", "16", "--tx-bytes", "24", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["cycles"] > 200 and result["faults"] == []
    assert result["lost"] <= 0.002 * result["cycles"]  # a late reply under load, now and then


def test_stability_guard_refuses_a_scene_too_stiff_for_the_measured_rate(tmp_path):
    scene = tmp_path / "stiff.toml"
    text = (Path(__file__).parent.parent / "host" / "scenes" / "wall.toml").read_text()
    scene.write_text(text.replace("stiffness_n_per_m = 1000.0", "stiffness_n_per_m = 1.0e7"))
    with EmulatorProcess(["--operator", "idle"]) as emu:
        das = ["--das", emu.das, "--mgmt-port", str(emu.mgmt_port), "--scene", str(scene)]
        refused = host_cli("run", *das, "--duration", "5", "--no-dashboard")
        warned = host_cli("run", *das, "--duration", "1", "--stability", "warn", "--json")
    assert refused.returncode == 1, refused.stderr
    assert "scene refused at the measured rate" in refused.stderr
    assert "N/m" in refused.stderr and "Traceback" not in refused.stderr
    assert warned.returncode == 0, warned.stderr
    assert any("measured rate" in w for w in json.loads(warned.stdout)["warnings"])


def test_ctrl_c_stops_cleanly_with_zero_commands_and_release():
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        proc = subprocess.Popen(
            [*HOST, "run", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port),
             "--duration", "30", "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        time.sleep(2.5)  # the operator is pushing into the wall: the motors are driven
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        s = host_cli("status", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port), "--json")
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    result = json.loads(out)
    assert result["cycles"] > 1000 and result["max_force_n"] > 0.1
    status = json.loads(s.stdout)
    assert status["current_a"] == [0.0, 0.0, 0.0, 0.0] and status["owner"] is None
    assert status["fault"] is None  # released before the watchdog could trip
