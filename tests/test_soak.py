"""``python -m bench soak``: a 30 s version of the soak, as a test of behaviour (bounded
memory beyond the host's per-cycle record, counters that agree at the end), never of speed;
and its arithmetic, pure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

import host
from bench.soak import (
    RECORD_BYTES_PER_CYCLE,
    CountingScene,
    consistency,
    rss_kib,
    slope_per_minute,
)

REPO = Path(__file__).resolve().parents[1]
#: generous: the traced memory beyond the per-cycle record after the warm-up (KiB)
BEYOND_RECORD_GROWTH_BOUND_KIB = 2048.0
#: the emulator's resident memory after the warm-up (KiB), as generous
BOX_RSS_GROWTH_BOUND_KIB = 8192.0


def test_the_slope_is_least_squares_per_minute():
    line = [(t, 100.0 + 2.0 * t) for t in (0.0, 10.0, 20.0, 30.0)]  # 2 KiB a second
    assert slope_per_minute(line) == pytest.approx(120.0)
    noisy = [(0.0, 1.0), (10.0, 3.0), (20.0, 1.0), (30.0, 3.0)]
    assert slope_per_minute(noisy) == pytest.approx(20.0 / 500.0 * 60.0)  # sxy / sxx
    assert slope_per_minute([(5.0, 1.0)]) is None
    assert slope_per_minute([(5.0, 1.0), (5.0, 2.0)]) is None


def test_this_process_has_a_resident_size():
    assert rss_kib() > 0


def _result(**kw):
    fields = dict(
        cycles=1000, lost=2, resends=2, duplicates=0, late=1, reordered=0, faults=[],
        outcome=host.Outcome.COMPLETED,
    )  # fmt: skip
    return SimpleNamespace(**(fields | kw))


GOOD_BOX = {"valid": 1004, "samples_sent": 1003, "duplicate": 1, "malformed": 0, "foreign": 0}


def test_consistent_counters_pass_every_check():
    checks = consistency(_result(), GOOD_BOX, rendered=1000)
    assert all(checks.values()), checks


@pytest.mark.parametrize(
    ("result", "box", "rendered", "failed"),
    [
        (_result(), GOOD_BOX, 999, "samples rendered = cycles"),
        (_result(resends=4), GOOD_BOX, 1000, "lost <= resends <= lost + late"),
        (_result(), GOOD_BOX | {"valid": 999}, 1000, "box valid commands >= cycles"),
        (_result(), GOOD_BOX | {"valid": 1100}, 1000, "box valid commands <= commands sent"),
        (_result(), GOOD_BOX | {"samples_sent": 900}, 1000,
         "box samples sent >= samples the host saw"),
        (_result(), GOOD_BOX | {"foreign": 1}, 1000, "nothing malformed or foreign at the box"),
        (_result(outcome=host.Outcome.LINK_LOST), GOOD_BOX, 1000, "the run completed"),
    ],
)  # fmt: skip
def test_each_inconsistency_is_named(result, box, rendered, failed):
    checks = consistency(result, box, rendered)
    assert [name for name, ok in checks.items() if not ok] == [failed]


def test_cycles_that_commanded_zero_need_not_reach_the_scene():
    faults = [{"source": "host", "code": "zero_command", "cause": "3 cycles commanded zero"}]
    assert consistency(_result(faults=faults), GOOD_BOX, 997)["samples rendered = cycles"]


def test_the_counting_scene_renders_the_scene_and_counts():
    wall = host.as_scene("wall", 3)
    scene = CountingScene(wall)
    assert (scene.name, scene.dim, scene.effects) == (wall.name, 3, wall.effects)
    assert scene.force((0.0, 0.0, 0.05), (0.0, 0.0, 0.0), 1e-3) == wall.force(
        (0.0, 0.0, 0.05), (0.0, 0.0, 0.0), 1e-3
    )
    assert scene.calls == 1


@pytest.mark.integration
def test_a_short_soak_keeps_memory_bounded_and_counters_consistent():
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "soak", "--duration", "30", "--sample-every", "2",
         "--warmup", "10", "--cpus", "none", "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:] + proc.stdout[-2000:]
    r = json.loads(proc.stdout)
    assert r["outcome"] == "completed" and r["consistent"], r["checks"]
    assert r["host"]["cycles"] > 100 and r["samples_rendered"] == r["host"]["cycles"]
    assert r["host"]["lost"] <= r["host"]["resends"] <= r["host"]["lost"] + r["host"]["late"]
    assert r["box"]["valid"] >= r["host"]["cycles"]
    # a sample every 2 s, each with a live progress line
    samples = r["samples"]
    assert len(samples) >= 12
    assert [s["t_s"] for s in samples] == sorted(s["t_s"] for s in samples)
    assert proc.stderr.count("soak ") >= len(samples)
    for s in samples:
        assert s["rss_kib"] > 0 and s["traced_kib"] > 0 and s["box_rss_kib"] > 0
        # the record is what the host keeps per cycle, and no more
        assert s["record_kib"] * 1024 <= 1.2 * RECORD_BYTES_PER_CYCLE * s["cycles"] + 4096
    growth = r["growth_after_warmup_kib"]
    assert growth["beyond_record"] < BEYOND_RECORD_GROWTH_BOUND_KIB, growth
    assert growth["box_rss"] < BOX_RSS_GROWTH_BOUND_KIB, growth
    assert set(r["slopes_kib_per_min"]) >= {"rss", "traced", "beyond_record", "box_rss"}
