"""The fixed-rate servo against the real emulator: ``--rate`` on the real command line and
``rate_hz=`` through the API, with both drivers. Cycle counts are checked within a band wide
enough not to depend on the machine's load (speed is measured in bench/, never here)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import host
from host.testing import EmulatorProcess
from runtime.aio import run as run_async
from runtime.recording import read_recording

pytestmark = pytest.mark.integration

HOST = [sys.executable, "-m", "host"]
PERCENTILE_KEYS = {"p50", "p99", "p999", "max"}


def host_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*HOST, *args], capture_output=True, text=True, timeout=timeout)


def in_band(cycles: int, rate_hz: float, duration_s: float) -> bool:
    """About ``rate_hz`` cycles a second: never more than 5 % above (the schedule never
    catches up), and at least half (a loaded machine overruns now and then)."""
    return 0.5 * rate_hz * duration_s <= cycles <= 1.05 * rate_hz * duration_s


@pytest.mark.parametrize("driver", ["asyncio", "busy-poll"])
def test_run_at_a_fixed_rate_through_the_command_line(driver, tmp_path):
    record = tmp_path / f"servo-{driver}.csv"
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = host_cli(
            "run", "--das", emu.das, "--mgmt-port", str(emu.mgmt_port), "--driver", driver,
            "--rate", "1000", "--duration", "2", "--record", str(record), "--json",
        )  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert in_band(result["cycles"], 1000.0, 2.0), result["cycles"]
    assert result["rate_set_hz"] == 1000.0
    assert isinstance(result["overruns"], int) and result["overruns"] >= 0
    errors = result["period_error_us"]
    assert set(errors) == PERCENTILE_KEYS
    assert all(isinstance(errors[k], float) and errors[k] >= 0.0 for k in PERCENTILE_KEYS)
    assert errors["p50"] <= errors["p99"] <= errors["p999"] <= errors["max"]
    assert result["faults"] == []
    metadata, columns = read_recording(record)
    assert metadata["rate_set_hz"] == "1000"
    column = columns["period_error_us"]
    assert len(column) == len(columns["t"]) > 0
    assert math.isnan(column[0])  # the start command has no period before it
    assert np.isfinite(column[1:]).all()
    # the recorded signed errors are among those the result summarises by absolute value
    assert np.abs(column[1:]).max() <= errors["max"] + 0.1


def test_free_running_through_the_api_reports_no_rate(tmp_path):
    record = tmp_path / "free.npz"

    async def go(emu):
        async with host.connect(emu.das, mgmt_port=emu.mgmt_port, connect_timeout_s=2.0) as dev:
            result = await dev.run("wall", duration_s=1.0, record=record)
            return result, dev.snapshot()

    with EmulatorProcess(["--operator", "hold"]) as emu:
        result, snapshot = run_async(go(emu))
    out = result.as_dict()
    assert out["rate_set_hz"] is None and out["overruns"] == 0
    assert out["period_error_us"] == dict.fromkeys(PERCENTILE_KEYS)
    assert snapshot.rate_set_hz is None
    _, columns = read_recording(record)
    assert np.isnan(columns["period_error_us"]).all() and len(columns["t"]) > 100


def test_rate_through_the_api_and_the_snapshot():
    async def go(emu):
        async with host.connect(
            emu.das, mgmt_port=emu.mgmt_port, rx_bytes=24, tx_bytes=24, connect_timeout_s=2.0
        ) as dev:
            with pytest.raises(host.ConfigurationError, match="rate_hz"):
                await dev.run("wall", duration_s=1.0, rate_hz=-1)
            result = await dev.run("wall", duration_s=1.5, rate_hz=500)
            return result, dev.snapshot()

    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        result, snapshot = run_async(go(emu))
    assert result.ok, result.error
    assert in_band(result.cycles, 500.0, 1.5), result.cycles
    assert result.rate_set_hz == 500.0 and snapshot.rate_set_hz == 500.0
    assert snapshot.overruns == result.overruns
    assert math.isfinite(snapshot.period_error_us.max)


def test_the_guard_judges_at_the_configured_rate(tmp_path):
    scene = tmp_path / "stiff.toml"
    text = (Path(__file__).parent.parent / "host" / "scenes" / "wall.toml").read_text()
    scene.write_text(text.replace("stiffness_n_per_m = 1000.0", "stiffness_n_per_m = 1.0e5"))
    with EmulatorProcess(["--operator", "idle"]) as emu:
        das = ["--das", emu.das, "--mgmt-port", str(emu.mgmt_port), "--scene", str(scene)]
        refused = host_cli("run", *das, "--rate", "1000", "--duration", "5", "--no-dashboard")
    assert refused.returncode == 1, refused.stderr
    assert "scene refused at the" in refused.stderr and "Traceback" not in refused.stderr
    # judged at the set rate, or, should a loaded machine not keep up, at the measured one
    assert (
        "at the configured rate of 1000 Hz" in refused.stderr
        or "did not keep up with the configured 1000 Hz" in refused.stderr
    )
    assert "set 1000 Hz" in refused.stdout  # the summary names the set rate


@pytest.mark.parametrize("bad", ["0", "-5", "nan", "inf", "20"])
def test_a_bad_rate_is_one_line_and_exit_2_before_any_connection(bad):
    r = host_cli("run", "--das", "127.0.0.1:9", "--rate", bad, "--duration", "1")
    assert r.returncode == 2, r.stderr
    assert "--rate" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
