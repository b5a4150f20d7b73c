"""What a fixed-rate run shows: the dashboard frame, the end-of-run summary and the JSON
result carry the set rate, the overruns and the period error; a free-running loop says so."""

from __future__ import annotations

import dataclasses
import io
import math

from rich.console import Console

from host.dashboard import DEFAULT_REFRESH_HZ, Dashboard, format_summary, render, sample_snapshot
from host.guard import guard_rate
from host.results import RunResult
from host.telemetry import Percentiles

PACED = dataclasses.replace(
    sample_snapshot(),
    rate_set_hz=1000.0,
    overruns=4,
    period_error_us=Percentiles(0.8, 12.5, 48.25, 1012.0),
)
FREE = dataclasses.replace(
    sample_snapshot(), rate_set_hz=None, overruns=0, period_error_us=Percentiles()
)


def text_of(snapshot) -> str:
    console = Console(record=True, width=100, file=io.StringIO())
    console.print(render(snapshot))
    return console.export_text()


def line_with(text: str, needle: str) -> str:
    return next(line for line in text.splitlines() if needle in line)


def test_the_frame_shows_the_set_rate_the_period_error_and_the_overruns():
    text = text_of(PACED)
    assert "set 1000 Hz" in line_with(text, "cycles")
    assert line_with(text, "period err").split()[2:] == [
        "0.8", "12.5", "48.2", "1012.0", "overruns", "4",
    ]  # fmt: skip
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 80


def test_a_free_running_frame_says_so():
    text = text_of(FREE)
    assert "free-running" in line_with(text, "cycles")
    assert "overruns" not in text and line_with(text, "period err").count("—") == 4


def test_the_summary_names_the_rate_and_the_absolute_period_error():
    summary = format_summary(PACED)
    assert "(set 1000 Hz)" in summary.splitlines()[0]
    assert (
        "period error (us, |period - 1/1000 Hz|): p50 0.8  p99 12.5  p99.9 48.2  max 1012.0; "
        "overruns 4"
    ) in summary
    assert "period error: free-running (no set rate)" in format_summary(FREE)


def test_the_result_keys():
    result = RunResult("udp", 8, 16, 10, 1000.0, {}, {}, 0, 0, 0, 0, 0, 0.0, [])
    out = result.as_dict()
    assert out["rate_set_hz"] is None and out["overruns"] == 0
    assert out["period_error_us"] == {"p50": None, "p99": None, "p999": None, "max": None}
    paced = dataclasses.replace(
        result,
        rate_set_hz=1000.0,
        overruns=2,
        period_error_us={"p50": 1.04, "p99": 9.0, "p999": 30.0, "max": math.nan},
    ).as_dict()
    assert paced["rate_set_hz"] == 1000.0 and paced["overruns"] == 2
    assert paced["period_error_us"] == {"p50": 1.0, "p99": 9.0, "p999": 30.0, "max": None}


def test_the_guard_names_the_rate_it_judged_at():
    def judged(rate_hz, measured):
        return guard_rate(measured, rate_hz)

    assert judged(None, 9876.4) == (9876.4, "the measured rate of 9876 Hz")
    assert judged(1000.0, 998.0) == (1000.0, "the configured rate of 1000 Hz")
    rate, text = judged(1000.0, 700.0)  # the loop did not keep up: the stricter, slower rate
    assert rate == 700.0 and "measured rate of 700 Hz" in text and "configured 1000 Hz" in text


def test_the_dashboard_refreshes_ten_times_a_second_by_default():
    assert DEFAULT_REFRESH_HZ == 10.0
    assert Dashboard(sample_snapshot).refresh_hz == DEFAULT_REFRESH_HZ
