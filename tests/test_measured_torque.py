"""The SPBS paper's wall experiment as the paper measured it (section 4.3, Figs 17-19): the
amplifiers' current monitors -> low-pass -> MAX1203 -> the sample's ``adc0..adc3`` -> the host's
measured currents and joint torques beside the commanded ones; the scale defined once
(``protocol.adc``) for the box and the host; which actuators carry the wall's force; and the
experiment through the real command line against a real emulator subprocess."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import host
from das_emulator.board import Board
from das_emulator.hardware.adc import AdcConfig, CurrentMonitorFilter
from devices import load_device
from host.controller import Controller
from host.link import LockStepCore
from host.measured_torque import (
    LAG_CYCLES,
    TOLERANCE_CODES,
    check_carries_monitors,
    code_step,
    compare,
    envelope_excess,
    min_rx_bytes,
    wall_experiment,
)
from host.testing import EmulatorProcess
from protocol.adc import (
    CURRENT_MONITOR,
    CURRENT_MONITOR_FILTER_TAU_S,
    MAX1203_LSB_V,
    code_to_volts,
    monitor_currents,
)
from protocol.errors import ConfigurationError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, EncoderSample
from runtime.recording import RECORD_COLUMNS, read_recording

SPBS = load_device("spbs")
ROOT = Path(__file__).resolve().parents[1]
#: the SPBS paper's wall (section 4.3): z = 0.020 m, the rendered force along its normal -z
WALL_Z_M = 0.020
ON_THE_WALL = (math.sqrt(0.35**2 - WALL_Z_M**2), 0.0, WALL_Z_M)


# ---- one scale for both sides ---------------------------------------------------------------


def test_the_emulator_scales_with_the_protocols_definition():
    cfg = AdcConfig()
    assert cfg.current_monitor is CURRENT_MONITOR
    assert cfg.current_monitor_filter_tau_s == CURRENT_MONITOR_FILTER_TAU_S
    assert cfg.lsb_v == MAX1203_LSB_V
    for amps in (-4.0, -1.3, 0.0, 0.007, 2.2, 5.15):
        code = cfg.code_for(cfg.monitor_volts(amps))
        measured = CURRENT_MONITOR.current_of_code(code)
        # the host decodes the middle of the code's step: at most half a code off
        assert abs(measured - amps) <= 0.5 * CURRENT_MONITOR.amps_per_code() + 1e-12
        assert CURRENT_MONITOR.current_a(code_to_volts(code)) == pytest.approx(measured)


def test_a_boards_codes_decode_to_its_filtered_currents():
    board = Board("spbs", "idle", start_s=0.0)
    board.apply_volts((1.0, -0.5, 0.25, 0.0), 0.0)
    board.advance(0.02)  # 20 filter time constants: settled
    codes = board.read_adc()
    got = monitor_currents(codes)
    for g, want in zip(got, board.output_current_a, strict=True):
        assert abs(g - want) <= 0.5 * CURRENT_MONITOR.amps_per_code() + 1e-9
    assert got[0] == pytest.approx(2.5, abs=0.007)  # 1 V x the SPBS's 2.5 A/V


def test_codes_a_packet_does_not_carry_are_nan():
    got = monitor_currents((2048, 2100))
    assert got[0] == pytest.approx(0.5 * CURRENT_MONITOR.amps_per_code())
    assert all(math.isnan(x) for x in got[2:])
    assert all(math.isnan(x) for x in monitor_currents(()))


def test_the_sample_size_that_carries_the_monitors():
    assert min_rx_bytes(4) == 24 and min_rx_bytes(2) == 20
    check_carries_monitors(SAMPLE_LAYOUTS[24], 4)
    with pytest.raises(ConfigurationError, match="rx_bytes >= 24"):
        check_carries_monitors(SAMPLE_LAYOUTS[22], 4)
    steps = code_step(SPBS)  # 12.2 mA x 19.4 mN*m/A x 10:1; x 200 rad/m at the slide
    assert steps[0] == pytest.approx(2.368e-3, rel=1e-3)
    assert steps[3] == pytest.approx(47.4e-3, rel=1e-3)


# ---- the host decodes them into the recording --------------------------------------------------


def _rows_for(rx_bytes: int, adc: tuple[int, ...]) -> list[tuple]:
    rows: list[tuple] = []
    ctl = Controller(SPBS, None, record=True)
    core = LockStepCore(ctl, SAMPLE_LAYOUTS[rx_bytes], CONTROL_LAYOUTS[16])
    core.start(0.0)
    sample = EncoderSample((0, 0, 0, 0), seq=1, box_time_us=0, status=0, adc=adc)
    core.on_sample(SAMPLE_LAYOUTS[rx_bytes].encode(sample), 0.001)
    rows.append(ctl.command_torques((0.1, -0.2, 0.0, 0.0)).row)
    return rows


def test_the_controllers_row_carries_measured_currents_and_torques():
    codes = (2048 + 82, 2048 - 164, 2048, 2048 - 41, 2500, 0, 0, 0)
    (row,) = _rows_for(32, codes)
    col = dict(zip(RECORD_COLUMNS, row, strict=True))
    amps = monitor_currents(codes)
    assert col["i_meas0"] == pytest.approx(amps[0]) and col["i_meas0"] == pytest.approx(
        1.0, abs=0.01
    )
    tau = SPBS.currents_to_joint_torques(amps)
    for i in range(4):
        assert col[f"tau_meas{i}"] == pytest.approx(tau[i])
    assert col["tau0"] == pytest.approx(0.1)  # the commanded torque beside it


def test_without_adc_fields_the_measured_columns_are_nan():
    for rx in (8, 16, 20):
        (row,) = _rows_for(rx, (2100, 2100)[: max(0, (rx - 16) // 2)])
        col = dict(zip(RECORD_COLUMNS, row, strict=True))
        carried = max(0, (rx - 16) // 2)
        for i in range(4):
            assert math.isnan(col[f"i_meas{i}"]) == (i >= carried), (rx, i)


# ---- the comparison's pure core ---------------------------------------------------------------


def _box_path(t: np.ndarray, commanded: np.ndarray, lag: int) -> np.ndarray:
    """What the emulated box reports for ``commanded`` joint-1 torques: row k's reading is the
    monitor's filter after command k - lag was held, quantised by the MAX1203."""
    cfg = AdcConfig()
    filt = CurrentMonitorFilter(1)
    amps = np.array(SPBS.joint_torques_to_currents((0.0, 1.0, 0.0, 0.0)))[1] * commanded
    out = np.zeros_like(commanded)
    for k in range(len(t)):
        j = k - lag
        if j >= 0:
            filt.advance(t[j + 1] - t[j] if j + 1 < len(t) else 1e-3, [amps[j]])
        code = cfg.code_for(cfg.monitor_volts(filt.filtered_a[0]))
        out[k] = SPBS.currents_to_joint_torques((0.0, CURRENT_MONITOR.current_of_code(code)))[1]
    return out


def test_the_envelope_holds_at_the_boxs_lag_and_is_sharp():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5e-3, 2e-3, 3000))
    commanded = np.where((t % 0.5) < 0.25, -0.2, 0.0) + 0.01 * np.sin(t * 7.0)
    measured = _box_path(t, commanded, LAG_CYCLES)
    step = code_step(SPBS)[1]
    assert np.nanmax(envelope_excess(t, commanded, measured, LAG_CYCLES)) <= TOLERANCE_CODES * step
    # a lag it does not have is seen at once: the steps are 84 codes tall
    assert np.nanmax(envelope_excess(t, commanded, measured, LAG_CYCLES + 1)) > 20 * step


def test_compare_reports_peaks_and_lag():
    t = np.arange(4000) * 1e-3
    commanded = -0.2 * np.clip(np.sin(t * 2.0), 0.0, None)
    columns = {"t": t, **{f"tau{i}": np.zeros_like(t) for i in range(4)}}
    columns |= {f"tau_meas{i}": np.zeros_like(t) for i in range(4)}
    columns["tau1"] = commanded
    columns["tau_meas1"] = _box_path(t, commanded, LAG_CYCLES)
    rows = compare(columns, SPBS)
    assert rows[1].peak_commanded == pytest.approx(0.2, rel=1e-3)
    assert abs(rows[1].peak_measured - 0.2) <= code_step(SPBS)[1]
    assert rows[1].lag_cycles == LAG_CYCLES and rows[1].within_tolerance
    del columns["tau_meas2"]
    with pytest.raises(ConfigurationError, match="tau_meas2"):
        compare(columns, SPBS)


# ---- which actuators carry the wall's force ---------------------------------------------------


def _torques(q, force):
    return np.abs(np.array(SPBS.joint_torques(q, force))[:3])


def test_which_actuators_carry_the_walls_force():
    """The SPBS paper: "actuator 1 and actuator 3 were operating in order to generate the
    reaction force". The model, at the paper's configuration (home tool along +x moved onto
    the wall, no roll) and the paper's wall normal (z): actuators 2 and 3, equal and
    opposite, and actuator 1 none (its axis u1 is z itself)."""
    q = SPBS.inverse(ON_THE_WALL)
    tau = np.array(SPBS.joint_torques(q, (0.0, 0.0, -1.0)))
    assert abs(tau[0]) < 1e-12
    assert tau[1] == pytest.approx(-tau[2]) and abs(tau[1]) == pytest.approx(0.193, abs=1e-3)
    # no roll of the handle about its axis within the joint limits makes actuator 2 the idle
    # one for this wall: it carries at least 0.09 N*m per N wherever the handle is rolled
    for roll_deg in range(-30, 31, 5):
        qr = SPBS.inverse(ON_THE_WALL, roll=math.radians(roll_deg))
        assert _torques(qr, (0.0, 0.0, -1.0))[1] > 0.09
    # agreement 1: the paper's actuators counted cyclically from the model's second
    # (paper 1, 2, 3 = model 3, 1, 2): the loaded pair {model 2, 3} is the paper's {3, 1}
    relabel = {1: 2, 2: 3, 3: 1}  # model number -> the paper's
    loaded = sorted(relabel[i + 1] for i in np.argsort(_torques(q, (0.0, 0.0, -1.0)))[1:])
    assert loaded == [1, 3]
    # agreement 2 (the same by symmetry): the wall turned 120 deg about x, the tool moving
    # onto it along actuator 2's axis u2 = (0, -sin 120, cos 120) instead of z: actuators 1
    # and 3 carry it, exactly as 2 and 3 carried the z wall, and actuator 2 none
    u2 = (0.0, -math.sin(2 * math.pi / 3), math.cos(2 * math.pi / 3))
    x = ON_THE_WALL[0]
    q2 = SPBS.inverse((x, WALL_Z_M * u2[1], WALL_Z_M * u2[2]))
    tau = _torques(q2, tuple(-c for c in u2))
    assert tau[1] < 1e-12 and tau[0] == pytest.approx(tau[2], rel=1e-9)
    assert tau[0] == pytest.approx(_torques(q, (0.0, 0.0, -1.0))[1], rel=1e-9)
    # agreement 3: the wall of the paper's own statics example (Figs 5-6, Table 1), normal
    # -y: at Table 1's configuration actuators 1 and 3 carry it, as the table says
    table1 = (*np.radians([40.39, 8.42, 9.43]), 0.0)
    t1 = _torques(table1, (0.0, -1.0, 0.0))
    paper = np.array([33.636, 1.813, 44.873])  # Table 1's |tau|, for its r of 0.079 m
    np.testing.assert_allclose(t1 / t1[2], paper / paper[2], atol=2e-3)
    # and so does a -y wall with the handle rolled 20-30 deg, but not unrolled
    assert _torques(SPBS.inverse((ON_THE_WALL[0], WALL_Z_M, 0.0), roll=math.radians(30.0)),
                    (0.0, -1.0, 0.0))[1] < 1e-3  # fmt: skip
    assert np.argmax(_torques(SPBS.inverse((ON_THE_WALL[0], WALL_Z_M, 0.0)), (0, -1, 0))) == 0


# ---- plots ------------------------------------------------------------------------------------


def test_the_wall_figure_panels(tmp_path):
    pytest.importorskip("matplotlib")
    from host.commands import plot

    t = np.arange(2000) * 1e-3
    z = 0.0125 * (1 - np.cos(2 * np.pi * t / 2.0))
    fz = -1000.0 * np.clip(z - WALL_Z_M, 0.0, None)
    columns = {c: np.full(t.shape, np.nan) for c in RECORD_COLUMNS}
    columns |= {"t": t, "tip_x": np.full_like(t, 0.35), "tip_y": 0 * t, "tip_z": z}
    columns |= {"force_x": 0 * t, "force_y": 0 * t, "force_z": fz}
    for i, k in enumerate((0.0, 0.19, -0.19, 0.06)):
        columns[f"tau{i}"] = k * fz
        columns[f"tau_meas{i}"] = k * fz + 1e-3
    meta = {"device": "spbs", "scene": "wall"}
    assert plot.has_measured_torque(columns)
    assert plot.wall_planes(meta) == [(2, pytest.approx(WALL_Z_M))]
    fig = plot.plot_wall(columns, meta, title="wall")
    pos, _, torque, slide = fig.axes[:4]
    assert any(line.get_ydata()[0] == pytest.approx(20.0) for line in pos.lines)  # the wall
    assert len(torque.lines) == 6 and len(slide.lines) == 2  # commanded + measured each
    assert "mN·m" in torque.get_ylabel() and "[N]" in slide.get_ylabel()


# ---- through the real command line and the API against a real emulator ------------------------


def _host(*argv: str | Path, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "host", *map(str, argv)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.integration
def test_the_wall_experiment_through_the_cli(tmp_path):
    """``host run --scene wall --rx-bytes 24 --tx-bytes 24 --record`` against ``das_emulator
    --operator wall-push``: the recorded measured torques stay within one ADC code of the
    range of the commands two cycles and ten filter time constants back; ``host plot`` writes
    Fig. 19. (24-byte commands echo the sample they answer, so that a resend is told apart:
    at 16 bytes the reply to a resend can be taken for the next command's, and the readings
    then fall one cycle further behind each time.)"""
    rec = tmp_path / "wall.csv"
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = _host("run", "--das", emu.das, "--mgmt-port", emu.mgmt_port, "--scene", "wall",
                  "--rx-bytes", "24", "--tx-bytes", "24", "--duration", "3.5", "--record", rec,
                  "--no-dashboard")  # fmt: skip
    assert r.returncode == 0, r.stderr
    metadata, columns = read_recording(rec)
    assert metadata["rx_bytes"] == "24"
    rows = compare(columns, SPBS)
    for row in rows:
        assert row.within_tolerance, row
    # the operator reached the wall: actuators 2 and 3 (joints 1, 2) carry it, 1 does not
    assert rows[1].peak_measured > 0.1 and rows[2].peak_measured > 0.1
    assert rows[0].peak_measured <= code_step(SPBS)[0]
    for j in (1, 2):
        assert abs(rows[j].peak_measured - rows[j].peak_commanded) < 0.05 * rows[j].peak_commanded
    out = tmp_path / "wall.png"
    p = _host("plot", rec, "-o", out, "--dpi", "60")
    assert p.returncode == 0, p.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert "joint 1: peak commanded" in p.stdout and "OUTSIDE" not in p.stdout


@pytest.mark.integration
def test_a_run_without_adc_fields_records_nan_and_plot_says_so(tmp_path):
    rec = tmp_path / "plain.npz"
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = _host("run", "--das", emu.das, "--mgmt-port", emu.mgmt_port, "--duration", "0.5",
                  "--record", rec, "--no-dashboard")  # fmt: skip
    assert r.returncode == 0, r.stderr
    _, columns = read_recording(rec)
    assert all(np.isnan(columns[f"tau_meas{i}"]).all() for i in range(4))
    p = _host("plot", rec, "-o", tmp_path / "p.png", "--figure", "wall")
    assert p.returncode == 2 and "--rx-bytes 24" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.integration
def test_the_api_entry_point_and_a_torque_step(tmp_path):
    """``wall_experiment`` on an open device, and a torque step through ``step()`` whose
    measured response starts exactly ``LAG_CYCLES`` rows later."""
    with pytest.raises(ConfigurationError, match="rx_bytes >= 24"):
        asyncio.run(wall_experiment(host.connect("127.0.0.1:9", rx_bytes=16), duration_s=1.0))

    class Step:
        calls = 0

        def __call__(self, x, v, dt):
            Step.calls += 1
            return (0.0, 0.0, -1.0 if (Step.calls // 40) % 2 else 0.0)

    rec = tmp_path / "step.npz"

    async def go(das, mgmt):
        async with host.connect(das, mgmt_port=mgmt, rx_bytes=24, tx_bytes=24) as dev:
            return await wall_experiment(
                dev, duration_s=2.5, scene=Step(), record=rec, rate_hz=1000.0
            )

    with EmulatorProcess(["--operator", "hold"]) as emu:
        result, rows = asyncio.run(go(emu.das, emu.mgmt_port))
    assert result.ok, result
    assert rows[1].peak_commanded > 0.15 and all(r.within_tolerance for r in rows)
    _, c = read_recording(rec)
    step = code_step(SPBS)[1]
    # two rows behind, not three: the first reading after a step of ~84 codes already has
    # 1 - exp(-1 ms / 1 ms) = 63 % of it at 1 kHz, far beyond what three rows would allow
    later = envelope_excess(c["t"], c["tau1"], c["tau_meas1"], LAG_CYCLES + 1, rtt_us=c["rtt_us"])
    assert np.nanmax(later) > 4 * TOLERANCE_CODES * step
