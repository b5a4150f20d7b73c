"""The live dashboard and the end-of-run summary (host/dashboard.py): a frame shows the numbers
of the snapshot it was given, torque bars against their limits, faults and progress."""

from __future__ import annotations

import dataclasses
import io
import math
import threading
import time

import pytest
from rich.console import Console

from host.dashboard import (
    PROGRESS_BAR_CELLS,
    TORQUE_BAR_CELLS,
    Dashboard,
    format_summary,
    render,
    sample_snapshot,
    torque_level,
)
from host.telemetry import LoopSnapshot, Percentiles

ESC = "\x1b["
RED = "\x1b[1;31m"
YELLOW = "\x1b[1;33m"
GREEN = "\x1b[32m"

SNAP = LoopSnapshot(
    elapsed_s=12.34,
    duration_s=30.0,
    cycles=12_340,
    rate_hz=1000.2,
    rtt_us=Percentiles(74.1, 121.5, 250.3, 1203.9),
    period_us=Percentiles(999.8, 1003.2, 1010.7, 1500.4),
    lost=3,
    late=2,
    duplicates=5,
    reordered=7,
    resends=11,
    tip=(0.346, 0.050, 0.0213),
    force=(0.0, 0.6, -0.8),
    torques=(0.15, 0.0, -0.27, 0.3),
    torque_limits=(0.3, 0.3, 0.3, 0.3),
    clamped=False,
    fault=None,
    transport="tcp",
    device="spbs",
    scene="wall",
)


def text_of(snapshot: LoopSnapshot, width: int = 100) -> str:
    console = Console(record=True, width=width, file=io.StringIO())
    console.print(render(snapshot))
    return console.export_text()


def ansi_of(snapshot: LoopSnapshot, width: int = 100) -> str:
    console = Console(
        record=True, width=width, file=io.StringIO(), force_terminal=True, color_system="standard"
    )
    console.print(render(snapshot))
    return console.export_text(styles=True)


def line_with(text: str, needle: str) -> str:
    lines = [line for line in text.splitlines() if needle in line]
    assert lines, f"{needle!r} not in\n{text}"
    return lines[0]


def torque_line(text: str, joint: int) -> str:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if "torque" in line and "joint side" in line)
    return lines[start + 1 + joint]  # under the heading


@dataclasses.dataclass(frozen=True)
class JointSnapshot(LoopSnapshot):
    """A snapshot with the per-joint fields the dashboard reads when the loop gives them."""

    joint_units: tuple[str, ...] = ()
    motor_torque_limits: tuple[float, ...] = ()


def with_joints(snapshot: LoopSnapshot, **fields) -> JointSnapshot:
    base = {f.name: getattr(snapshot, f.name) for f in dataclasses.fields(LoopSnapshot)}
    return JointSnapshot(**{**base, **fields})


#: the SPBS: three 0.100 N*m motors through 10:1 cams and a prismatic handle on a 5 mm drum
SPBS = with_joints(
    SNAP,
    torques=(0.22, 0.0, -0.5, 20.0),
    torque_limits=(1.0, 1.0, 1.0, 20.0),
    joint_units=("N*m", "N*m", "N*m", "N"),
    motor_torque_limits=(0.1, 0.1, 0.1, 0.1),
)


def test_frame_shows_the_snapshot_numbers() -> None:
    text = text_of(SNAP)
    for needle in ("spbs", "wall", "tcp", "1000.2 Hz", "12,340", "12.3 s"):
        assert needle in text, needle
    rtt = line_with(text, "rtt us")
    assert rtt.split()[2:] == ["74.1", "121.5", "250.3", "1203.9"]
    period = line_with(text, "period us")
    assert period.split()[2:] == ["999.8", "1003.2", "1010.7", "1500.4"]
    assert line_with(text, "p50").split() == ["p50", "p99", "p99.9", "max"]
    link = line_with(text, "link").split()
    assert link[1:] == ["lost", "3", "late", "2", "dup", "5", "reord", "7", "resend", "11"]
    tip = line_with(text, "tip mm")
    assert "+346.000" in tip and "+50.000" in tip and "+21.300" in tip  # m shown as mm
    force = line_with(text, "force N")
    assert "+0.600" in force and "-0.800" in force
    assert force.split("|F|")[1].strip() == "1.000"
    for joint, value in enumerate(("+0.1500", "+0.0000", "-0.2700", "+0.3000")):
        assert value in torque_line(text, joint)


def test_torque_bars_reflect_their_limits() -> None:
    text = text_of(SNAP)
    filled = [torque_line(text, j).count("━") for j in range(4)]
    assert filled == [round(f * TORQUE_BAR_CELLS) for f in (0.5, 0.0, 0.9, 1.0)]  # |tau| / limit
    assert all(
        torque_line(text, j).count("━") + torque_line(text, j).count("─") == TORQUE_BAR_CELLS
        for j in range(4)
    )
    assert "50% of 0.300 N·m" in torque_line(text, 0)
    assert "AT LIMIT" in torque_line(text, 3) and "AT LIMIT" not in torque_line(text, 2)
    # a larger limit, a shorter bar
    wide = text_of(dataclasses.replace(SNAP, torque_limits=(0.6, 0.6, 0.6, 0.6)))
    assert torque_line(wide, 0).count("━") == round(0.25 * TORQUE_BAR_CELLS)
    assert "AT LIMIT" not in wide


def test_torque_colours_near_and_at_the_limit() -> None:
    ansi = ansi_of(SNAP)
    assert GREEN in torque_line(ansi, 0) and RED not in torque_line(ansi, 0)
    assert YELLOW in torque_line(ansi, 2)  # 90 % of the limit
    assert RED in torque_line(ansi, 3)  # at the limit
    assert torque_level(0.1, 0.3) == "ok"
    assert torque_level(-0.25, 0.3) == "near"
    assert torque_level(0.3, 0.3) == torque_level(-0.5, 0.3) == "at"
    assert torque_level(0.1, math.nan) == torque_level(math.nan, 0.3) == torque_level(1, 0) == ""


def test_missing_limits_and_values_are_shown_as_such() -> None:
    snap = dataclasses.replace(SNAP, torque_limits=(0.3,), torques=(0.1, math.nan))
    text = text_of(snap)
    assert "(no limit)" in torque_line(text, 1)
    empty = text_of(LoopSnapshot())
    assert "—" in line_with(empty, "rtt us") and "—" in line_with(empty, "tip mm")
    assert "—" in line_with(empty, "torque")


def test_fault_and_clamp_are_shown() -> None:
    calm = text_of(SNAP)
    assert "no fault" in calm and "not clamped" in calm and "FAULT" not in calm
    bad = dataclasses.replace(SNAP, fault="watchdog", clamped=True)
    text = text_of(bad)
    state = line_with(text, "state")
    assert "FAULT: watchdog" in state and "CLAMPED" in state
    assert RED.replace("1;31", "1;37;41") in line_with(ansi_of(bad), "FAULT")  # white on red


def test_progress_with_a_duration_only() -> None:
    text = text_of(SNAP)
    progress = line_with(text, "progress")
    assert "41%" in progress and "12.3 s of 30.0 s" in progress and "17.7 s left" in progress
    assert progress.count("━") == round(12.34 / 30.0 * PROGRESS_BAR_CELLS)
    assert "progress" not in text_of(dataclasses.replace(SNAP, duration_s=None))
    done = line_with(text_of(dataclasses.replace(SNAP, elapsed_s=31.0)), "progress")
    assert "100%" in done and "0.0 s left" in done
    long = line_with(
        text_of(dataclasses.replace(SNAP, elapsed_s=75.0, duration_s=3600)), "progress"
    )
    assert "1:15 of 1:00:00" in long


def test_frame_fits_80_columns() -> None:
    text = text_of(sample_snapshot(), width=200)
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 80


def test_summary_is_plain_text_with_the_numbers() -> None:
    summary = format_summary(dataclasses.replace(SNAP, fault="watchdog", clamped=True))
    assert ESC not in summary
    for needle in (
        "spbs / wall / tcp",
        "12340 cycles in 12.34 s of 30.00 s",
        "1000.2 Hz",
        "p50 74.1  p99 121.5  p99.9 250.3  max 1203.9",
        "p50 999.8",
        "lost 3, late 2, duplicates 5, reordered 7, resends 11",
        "x +346.000  y +50.000  z +21.300",
        "|F| 1.000",
        "joint 0 torque: +0.1500 N*m = 50% of its joint-side limit 0.300 N*m",
        "joint 3 torque: +0.3000 N*m = 100% of its joint-side limit 0.300 N*m, at the limit",
        "clamped: yes; fault: watchdog",
    ):
        assert needle in summary, needle
    assert "fault: none" in format_summary(LoopSnapshot())


def test_dashboard_reads_snapshots_from_its_own_thread() -> None:
    threads: set[int] = set()
    snaps = iter(
        [dataclasses.replace(SNAP, cycles=n) for n in range(1, 1000)]
    )  # each frame a newer snapshot

    def get_snapshot() -> LoopSnapshot:
        threads.add(threading.get_ident())
        return next(snaps)

    out = io.StringIO()
    console = Console(file=out, width=100, force_terminal=True, color_system="standard")
    with Dashboard(get_snapshot, refresh_hz=50, console=console):
        time.sleep(0.15)
    assert threads - {threading.get_ident()}  # refreshed by rich's thread, not the caller's
    assert "cycles" in out.getvalue() and "74.1" in out.getvalue()


def test_dashboard_survives_a_failing_snapshot() -> None:
    def broken() -> LoopSnapshot:
        raise RuntimeError("loop gone")

    out = io.StringIO()
    console = Console(file=out, width=100, force_terminal=True)
    with Dashboard(broken, refresh_hz=50, console=console):
        time.sleep(0.05)
    assert "loop gone" in out.getvalue()


def test_refresh_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="refresh_hz"):
        Dashboard(sample_snapshot, refresh_hz=0)


def test_torques_are_labelled_joint_side_with_the_motor_limit_behind_them() -> None:
    text = text_of(SPBS)
    heading = line_with(text, "torque")
    assert heading.startswith("torque") and "joint side" in heading
    assert "motor 0.100 N·m x 10:1 (0-2), 0.100 N·m / 5.00 mm (3)" in heading
    assert "+0.2200 N·m" in torque_line(text, 0) and "22% of 1.00 N·m" in torque_line(text, 0)
    summary = format_summary(SPBS)
    assert (
        "joint 0 torque: +0.2200 N*m = 22% of its joint-side limit 1.00 N*m "
        "(motor limit 0.100 N*m x 10:1)"
    ) in summary
    assert "22% of 1.000" not in summary and "22% of 1.000" not in text


def test_a_prismatic_joint_is_shown_in_newtons() -> None:
    row = torque_line(text_of(SPBS), 3)
    assert "+20.0000 N " in row and "100% of 20.0 N AT LIMIT" in row and "N·m" not in row
    summary = format_summary(SPBS)
    assert (
        "joint 3 force: +20.0000 N = 100% of its joint-side limit 20.0 N "
        "(motor limit 0.100 N*m / 5.00 mm), at the limit"
    ) in summary


def test_without_per_joint_units_every_joint_is_in_newton_metres() -> None:
    text = text_of(SNAP)
    assert all("N·m" in torque_line(text, j) for j in range(4))
    assert "limit = motor limit x transmission" in line_with(text, "torque")
    one = with_joints(SNAP, motor_torque_limits=(0.03,) * 4)  # direct-ish: 10:1 everywhere
    assert "limit = motor 0.0300 N·m x 10:1" in line_with(text_of(one), "torque")
    assert "joint 3 torque: +0.3000 N*m" in format_summary(SNAP)


def test_frame_with_per_joint_fields_fits_80_columns() -> None:
    text = text_of(SPBS, width=200)
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 80


def test_the_observer_and_the_slave_are_shown_when_the_loop_has_them() -> None:
    """The twin pantograph: the handle's pose, the observer's hand wrench and handle
    velocity; under a teleoperation controller the slave and the environment's force."""
    twin = dataclasses.replace(
        SNAP,
        device="twin_pantograph",
        pose=(-0.05, 0.2, 0.012),
        hand=(0.25, -1.5, 0.004),
        handle_velocity=(0.0, 0.031, -0.2),
        controller="four-channel",
        slave=(-0.0501, 0.2012, 0.010, 0.2, -1.25, 0.003),
    )
    for text in (text_of(twin), format_summary(twin)):
        assert "-1.500" in line_with(text, "hand") and "observer" in line_with(text, "hand")
        assert "+31.000" in line_with(text, "velocity")
        assert "+201.200" in line_with(text, "slave") and "four-channel" in text
        assert "-1.250" in line_with(text, "f_e")
    assert max(len(line.rstrip()) for line in text_of(twin, width=200).splitlines()) <= 80
    plain = text_of(SNAP) + format_summary(SNAP)  # no observer: nothing of it
    assert "observer" not in plain and "slave" not in plain
