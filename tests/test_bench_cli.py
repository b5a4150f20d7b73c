"""``python -m bench``'s arguments: every bad value is one line on stderr and exit status 2,
before anything is measured (bench/__main__.py and the benchmarks' add_arguments). Nothing
here runs a benchmark: in process, the measuring functions are replaced by ones that fail."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import bench.__main__ as bench_main
from bench.options import comma_choices, cpu_placement, known_device, positive_float, positive_int
from bench.placement import Placement, can_pin, default_placement
from bench.timing import paired_ratios

REPO = Path(__file__).resolve().parents[1]

#: (arguments, what the one line must say)
BAD_ARGUMENTS = [
    (["loop", "--transport", "foo"], ["--transport", "'foo'", "udp or tcp"]),
    (["loop", "--transport", "udp,quic"], ["--transport", "'quic'"]),
    (["loop", "--driver", "threads"], ["--driver", "'threads'", "asyncio or busy-poll"]),
    (["loop", "--rx-bytes", "9"], ["--rx-bytes", "9"]),
    (["loop", "--tx-bytes", "100"], ["--tx-bytes", "100"]),
    (["loop", "--duration", "0"], ["--duration", "> 0"]),
    (["loop", "--duration", "nan"], ["--duration", "'nan'"]),
    (["loop", "--repeat", "0"], ["--repeat", ">= 1"]),
    (["loop", "--device", "warp"], ["--device", "'warp'", "spbs or null"]),
    (["loop", "--cpus", "0,99999"], ["--cpus", "CPU 99999 does not exist here"]),
    (["loop", "--cpus", "first"], ["--cpus", "HOST,BOX", "'first'"]),
    (["loop", "--cpus", "0,1,2"], ["--cpus", "HOST,BOX"]),
    (["loop", "--split", "--rx-bytes", "24", "--tx-bytes", "24"], ["--split", "8/16", "24/24"]),
    (["loop", "--split", "--page", "client"], ["--split", "--page"]),
    (["jitter", "--scheduling", "fast"], ["--scheduling", "'fast'", "normal or realtime"]),
    (["jitter", "--variants", "bare,fancy"], ["--variants", "'fancy'"]),
    (["jitter", "--rate", "0"], ["--rate", "> 0"]),
    (["emulator", "--commands", "0"], ["--commands", ">= 1", "got 0"]),
    (["emulator", "--commands", "many"], ["--commands", "'many'"]),
    (["emulator", "--device", "no_such_device"], ["--device", "unknown device 'no_such_device'"]),
    (["codec", "--number", "0"], ["--number", ">= 1"]),
    (["codec", "--repeat", "-3"], ["--repeat", ">= 1"]),
    (["kinematics", "--device", "warp"], ["--device", "unknown device 'warp'", "spbs"]),
    (["sweep", "--trials", "0"], ["--trials", ">= 1"]),
    (["sweep", "--repeat", "-2"], ["--repeat", ">= 1"]),
    (["sweep", "--cpus", "99999,0"], ["--cpus", "CPU 99999 does not exist here"]),
    (["sweep", "--duration", "-1"], ["--duration", "> 0"]),
    (["sweep", "--transport", "foo"], ["--transport", "'foo'"]),
    (["sweep", "--sizes", "7:16"], ["--sizes", "'7:16'"]),
    (["sweep", "--json", "/no/such/dir/rows.json"], ["--json", "no directory /no/such/dir"]),
    (["soak", "--duration", "0"], ["--duration", "> 0"]),
    (["soak", "--sample-every", "-1"], ["--sample-every", "> 0"]),
    (["soak", "--duration", "30", "--warmup", "30"], ["--warmup 30 s", "leaves nothing"]),
    (["soak", "--transport", "quic"], ["--transport", "'quic'"]),
    (["soak", "--cpus", "0,99999"], ["--cpus", "CPU 99999"]),
    (["nosuch"], ["invalid choice", "'nosuch'"]),
]


def run_bench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bench", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.integration
@pytest.mark.parametrize(
    ("args", "fragments"), BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS]
)
def test_bad_arguments_are_one_line_exit_2_through_the_command_line(args, fragments):
    proc = run_bench(*args)
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert proc.stdout == ""  # no table, no progress: nothing was measured


@pytest.fixture
def nothing_is_measured(monkeypatch):
    """Replace every benchmark's measuring entry point with one that fails the test."""
    import bench.codec
    import bench.emulator
    import bench.kinematics
    import bench.loop
    import bench.soak
    import bench.sweep

    def measured(*args, **kwargs):
        raise AssertionError("a benchmark ran although its arguments were bad")

    for module, name in (
        (bench.codec, "measure"),
        (bench.kinematics, "measure"),
        (bench.emulator, "measure"),
        (bench.loop, "measure"),
        (bench.sweep, "sweep"),
        (bench.loop, "ping_measure"),
        (bench.sweep, "_trial"),
        (bench.soak, "soak"),
    ):
        monkeypatch.setattr(module, name, measured)


@pytest.mark.parametrize(
    ("args", "fragments"), BAD_ARGUMENTS, ids=[" ".join(a) for a, _ in BAD_ARGUMENTS]
)
def test_the_checks_fire_before_anything_is_measured(args, fragments, nothing_is_measured, capsys):
    try:
        status = bench_main.main(args)
    except SystemExit as exc:  # argparse's refusal
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")


def test_value_types():
    assert positive_int("3") == 3
    assert positive_float("0.25") == 0.25
    for bad in ("0", "-1", "x", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_int(bad)
    for bad in ("0", "-0.1", "inf", "nan", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            positive_float(bad)
    transports = comma_choices("udp", "tcp")
    assert transports(" udp , tcp") == "udp,tcp" and transports("tcp") == "tcp"
    for bad in ("", ",", "foo", "udp,foo"):
        with pytest.raises(argparse.ArgumentTypeError):
            transports(bad)
    assert known_device("spbs") == "spbs"
    with pytest.raises(argparse.ArgumentTypeError, match="unknown device 'warp'"):
        known_device("warp")


def test_cpu_placement():
    assert cpu_placement("none") is None and cpu_placement(" None ") is None
    assert cpu_placement("default") == default_placement()
    for bad in ("", "0", "0,1,2", "a,b", "0;1"):
        with pytest.raises(argparse.ArgumentTypeError, match="HOST,BOX"):
            cpu_placement(bad)
    if not can_pin():
        assert default_placement() is None
        return
    cpus = sorted(os.sched_getaffinity(0))
    assert cpu_placement(f"{cpus[0]},{cpus[-1]}") == Placement(cpus[0], cpus[-1])
    assert str(Placement(0, 1)) == "host on CPU 0, box on CPU 1"
    default = default_placement()
    assert {default.host, default.box} <= set(cpus)
    if {0, 1} <= set(cpus):
        assert default == Placement(0, 1)  # two different cores
    with pytest.raises(argparse.ArgumentTypeError, match="CPU 99999 does not exist"):
        cpu_placement("99999,0")


def test_paired_ratios_are_the_median_and_spread_of_the_pairs():
    r = paired_ratios([(5.0, 10.0), (6.0, 10.0), (9.0, 10.0)])
    assert r["ratios"] == pytest.approx([0.5, 0.6, 0.9])
    assert (r["ratio"], r["ratio_min"], r["ratio_max"]) == pytest.approx((0.6, 0.5, 0.9))
    assert paired_ratios([(4.0, 8.0), (6.0, 8.0)])["ratio"] == pytest.approx(0.625)


@pytest.mark.integration
def test_help_texts_cite_nothing_a_user_does_not_have():
    texts = [run_bench("--help").stdout]
    for name in bench_main.BENCHMARKS:
        proc = run_bench(name, "--help")
        assert proc.returncode == 0, proc.stderr
        texts.append(proc.stdout)
    for command in ("kinematics", "plot"):
        proc = subprocess.run(
            [sys.executable, "-m", "host", command, "--help"],
            cwd=REPO, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        texts.append(proc.stdout)
    cited = set()
    for text in texts:
        assert "../" not in text, text  # no path outside the repository
        # argparse wraps long lines: join a path split at a hyphen or a slash again
        joined = re.sub(r"([-/])\n\s*", r"\1", text)
        cited.update(re.findall(r"[\w./-]+\.(?:md|toml|py|csv)\b", joined))
    assert cited  # the help texts do cite files (docs, modules): each one must ship
    missing = [f for f in sorted(cited) if not any((REPO / d / f).exists() for d in ("", "docs"))]
    assert not missing, missing


@pytest.mark.skipif(os.geteuid() != 0, reason="only root can raise a priority it inherited")
def test_a_page_started_below_the_loop_cannot_raise_its_priority_again():
    """``bench loop --page``: what the page's process starts (the browser) keeps the low
    priority it inherits, even as root (Chromium raises its threads where it may)."""
    child = (
        "import os, subprocess, sys\n"
        "from bench.placement import lower_priority\n"
        "lower_priority('nice')\n"
        "r = subprocess.run([sys.executable, '-c', 'import os; os.setpriority(os.PRIO_PROCESS,"
        " 0, -8)'], capture_output=True, text=True)\n"
        "print('refused' if 'PermissionError' in r.stderr else 'raised', os.nice(0))\n"
    )
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["refused", "19"]
