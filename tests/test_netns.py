"""Real network faults: the box (``python -m das_emulator --host 10.200.0.1``) in one network
namespace, the host (``python -m host run --das 10.200.0.1:5005``) in another, a veth pair
between them, and the kernel dropping real packets (iptables in the box's namespace). The
harness is tests/netns.py (and the topology it shares with ``python -m bench loss``,
bench/loss.py); every namespace, veth and rule is removed by the fixtures' finalizers.

Skipped, with the reason, when not root or when ``ip netns`` / a veth pair / iptables'
statistic match do not work here (.ci/run installs iproute2 and iptables).
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from bench.loss import SIZES, NetnsPair, cut_rules, loss_rules
from das_emulator.firmware import DEFAULT_WATCHDOG_TIMEOUT_S
from host.link import DEFAULT_MAX_CONSECUTIVE_LOSSES
from host.rto import ResendTimeout
from tests.netns import (
    Frame,
    Poll,
    StatusPoller,
    TimedRestore,
    WireTap,
    box_status,
    make_realtime,
    pressing_scene,
    recorded_commands,
    reply_has_fault,
    require_netns,
)

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
#: the box's watchdog (its default, which these tests do not change)
WATCHDOG_S = DEFAULT_WATCHDOG_TIMEOUT_S
#: one cycle of the 1 kHz loop the box is built for: the slack the watchdog gets (the box
#: checks it 0.1 ms after the 20 ms, and spins the last millisecond to keep that time)
CYCLE_S = 0.001


def earliest_link_lost_s() -> float:
    """How long after its last reply the host declares the link lost, at the earliest: the
    timeouts in a row that it takes, from the shortest timeout on, each one doubled."""
    rto = ResendTimeout()
    rto.timeout_s = rto.min_s
    total = 0.0
    for _ in range(DEFAULT_MAX_CONSECUTIVE_LOSSES):
        total += rto.timeout_s
        rto.on_timeout()
    return total


#: the host declares the link lost after this long without a reply, at the earliest (0.176 s)
LINK_LOST_S = earliest_link_lost_s()
#: the pause between the commit that cuts the data port and the one that restores it: with
#: the commits' own times the cut lasts about 0.1 s, longer than the watchdog's 20 ms and
#: shorter than the host's link-lost time; the test measures it on the wire
SHORT_CUT_PAUSE_S = 0.08
#: packets the loop's own resend accounting cannot see, at most: the start command (and a
#: resend of it before the first sample, not counted as a resend), the last command in
#: flight when the duration ends, the two bursts of three STOPPING zeros that end a run and
#: close the device, and the zero command sent before clearing a fault at opening
END_EFFECTS = 12
#: the 2nd and 3rd commands of each STOPPING burst echo the same sample as the 1st: the box
#: counts them as resends (duplicates)
STOP_REPEATS = 4


@pytest.fixture
def pair():
    """A fresh pair of namespaces; its finalizer removes them (and checks nothing is left)."""
    require_netns()
    netns = NetnsPair().up()
    yield netns
    left = netns.close()
    assert not left, f"left behind after the test: {left}"


def host_run(pair: NetnsPair, *args: str) -> subprocess.Popen:
    return pair.popen(
        "host",
        pair.host_argv("run", *SIZES, *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_driven(poller: StatusPoller, host: subprocess.Popen, timeout_s: float = 30.0) -> Poll:
    """The first answer in which the box drives current (the scene armed), without a fault."""
    driven = poller.wait_for(lambda p: p.max_output_a > 0.5 and p.fault is None, timeout_s)
    if driven is None:
        host.kill()
        _out, err = host.communicate(timeout=10)
        pytest.fail(f"the box never drove the motors (host: {err.strip()[-300:]})")
    return driven


# ---- random loss: every drop is counted ------------------------------------------------


@pytest.mark.parametrize("loss_pct", [1, 5])
def test_random_loss_is_survived_and_every_drop_is_counted(pair, loss_pct):
    """At P % loss in BOTH directions (each datagram of the data port, command or reply, is
    dropped with probability P by its own rule in the box's namespace: INPUT for commands,
    OUTPUT for replies) the 3 s loop runs to the end (exit 0) and the counts agree with the
    kernel's (the rules' own packet counters, ``iptables -L -v -x -n``):

    - the host sees a timeout, not which way the packet went: each drop, of a command or of
      its reply, costs one resend, and a resend that was not needed (the reply was late, not
      lost) brings a second copy of the sample, which the host counts (``duplicates`` or
      ``late``): resends = dropped commands + dropped replies + copies;
    - the box cannot see a command that never reached it, but it sees every resend that
      does: the first copy of a command to arrive is new, every later one a duplicate, so
      box duplicates = resends - dropped commands, whatever the reason for each resend;
    - ``lost`` is at least what was dropped and at most what was resent (a resend shown
      needless by a second copy may or may not stay counted lost).

    Each identity holds within END_EFFECTS packets: the commands before the first sample and
    after the last cycle, whose drops the loop's accounting does not see."""
    pair.start_box("--operator", "hold", *SIZES)
    before = box_status(pair)
    rules = loss_rules(loss_pct / 100.0)
    pair.insert(rules)
    try:
        host = host_run(pair, "--duration", "3", "--json")
        out, err = host.communicate(timeout=90)
        dropped = pair.dropped(rules)
    finally:
        pair.delete(rules)
    after = box_status(pair)

    assert host.returncode == 0, err
    r = json.loads(out)
    d_cmd, d_reply = dropped["commands"], dropped["replies"]
    box_dup = after.duplicate - before.duplicate
    box_valid = after.valid - before.valid
    copies = r["duplicates"] + r["late"]
    figures = (
        f"at {loss_pct} %: kernel dropped {d_cmd} commands + {d_reply} replies; host: "
        f"{r['cycles']} cycles, resends {r['resends']}, lost {r['lost']}, duplicates "
        f"{r['duplicates']}, late {r['late']}; box: {box_valid} valid commands, {box_dup} "
        f"duplicates"
    )
    print(figures)  # shown by pytest -rP
    assert d_cmd > 0 and d_reply > 0, figures
    assert r["lost"] > 0 and r["resends"] > 0, figures
    assert abs(r["resends"] - (d_cmd + d_reply + copies)) <= END_EFFECTS, figures
    assert abs((r["resends"] - d_cmd) - (box_dup - STOP_REPEATS)) <= END_EFFECTS, figures
    assert d_cmd + d_reply - END_EFFECTS <= r["lost"] <= r["resends"], figures
    # every command that reached the box was counted there: the cycles' commands and their
    # resends, less the dropped ones
    assert abs(box_valid - (r["cycles"] + r["resends"] - d_cmd)) <= END_EFFECTS, figures
    # four commands lost in a row (20 ms) may let the box's watchdog trip: the only fault
    # allowed, and the loop goes on (with the hold operator and the wall there is no force)
    assert all(f["source"] == "box" and f["code"] == "WATCHDOG" for f in r["faults"]), figures


# ---- a cut link: zero current within the watchdog time, then "link lost" ----------------


def test_a_cut_link_zeroes_the_current_within_the_watchdog_time_and_ends_with_link_lost(
    pair, tmp_path
):
    """Everything on the data port is dropped (UDP and TCP, both directions: a pulled cable;
    the management port stays open) while the host commands a steady 5 N. The box's
    amplifier current, as its status reports it (``output_current_a``, read on the emulated
    amplifier, not a flag), is zero within the watchdog time plus one 1 kHz cycle, and the
    host stops with "link lost" (exit 1).

    The time is measured from the earliest moment the rule can have been in force: the later
    of the moment its commit started and the moment the box's last reply left (a kernel
    stamp on the box's veth end: the rule was not yet in force then), to the moment, on the
    box's clock, at which the current went to zero. The status is polled back to back on one
    management connection from 0.1 s before the cut on (every 5 ms before that), so two
    answers bracket that moment: the last one still showing current and the first showing
    none. The box stamps its latched fault with the moment it zeroed the amplifiers; the test
    checks that the stamp lies inside the bracket (the reading and the stamp agree), that no
    later answer shows current, and that the stamp is within the bound. (The bracket's upper
    end alone would add the poll interval, up to a few tenths of a millisecond, to the box's
    reaction.) The start errs on the long side. The box and the poller
    run at real-time priority, as a box's firmware does, so that this shared machine's load
    delays neither (without it the emulator's timer has been seen up to 7 ms late here).
    20 % random loss would not do instead: the link is lost only after 40 timeouts in a row,
    at 20 % each way about 0.36^40."""
    box = pair.start_box("--operator", "hold", *SIZES)
    realtime = make_realtime(box.proc.pid)
    scene = pressing_scene(tmp_path)
    cut = TimedRestore(pair, cut_rules(), "-I")
    with (
        WireTap(pair) as tap,
        StatusPoller(pair, realtime=realtime, idle_s=0.005) as poller,
    ):
        host = host_run(pair, "--scene", scene, "--duration", "30", "--json")
        wait_driven(poller, host)
        time.sleep(0.2)
        poller.fast()  # back to back from 0.1 s before the cut on
        time.sleep(0.1)
        cut.commit()
        out, err = host.communicate(timeout=60)
        poller.wait_for(lambda p: p.t_send > cut.t_done + 0.1, 5.0)

    assert tap.kernel_drops == 0, "the wire tap missed frames: its record is not complete"
    last_reply = tap.replies()[-1].t
    assert last_reply < cut.t_done, "a reply left the box after the cut was in force"
    t_cut = max(cut.t_write, last_reply)
    polls = poller.polls
    first = next(
        i for i, p in enumerate(polls) if poller.on_box_clock(p) > t_cut and p.current_zero
    )
    zero, before_zero = polls[first], polls[first - 1]
    to_zero_s = poller.on_box_clock(zero) - t_cut
    trip_s = poller.box_t0 + zero.fault_at_s - t_cut if zero.fault_at_s is not None else None
    gaps = poller.gaps_ms(polls[max(0, first - 200) : first + 1])
    last_on_s = poller.on_box_clock(before_zero) - t_cut
    measured = (
        f"zero current {to_zero_s * 1e3:.2f} ms after the cut (the last answer with current, "
        f"{before_zero.max_output_a:.2f} A, came {last_on_s * 1e3:.2f} ms after it; the box "
        f"latched {zero.fault} at "
        f"{'?' if trip_s is None else f'{trip_s * 1e3:.2f}'} ms; the answer reached the "
        f"poller at {(zero.t_recv - t_cut) * 1e3:.2f} ms); bound {(WATCHDOG_S + CYCLE_S) * 1e3:.1f}"
        f" ms; rule committed within {(cut.t_done - cut.t_write) * 1e3:.1f} ms, the last reply "
        f"left {(last_reply - cut.t_write) * 1e3:+.2f} ms from its start; status answers every "
        f"{sorted(gaps)[len(gaps) // 2]:.2f} ms (largest gap {max(gaps):.2f} ms); real-time "
        f"priority {'on' if realtime else 'not allowed'}"
    )
    print(measured)  # shown by pytest -rP
    assert before_zero.max_output_a > 0.5, measured  # the current was on until the cut
    assert zero.fault == "WATCHDOG", measured
    assert trip_s is not None and last_on_s < trip_s <= to_zero_s, measured
    assert all(p.current_zero for p in polls[first:]), measured  # and it stayed zero
    assert trip_s <= WATCHDOG_S + CYCLE_S, measured

    assert host.returncode == 1, err
    assert "link lost" in err and "Traceback" not in err, err
    assert json.loads(out)["outcome"] == "link_lost"
    # the management channel stayed open all along: the status kept coming
    assert sum(p.t_send > cut.t_done + 0.1 for p in polls) > 10, measured


# ---- a short cut: the latched fault is left only through the no-step rule ----------------


@dataclass
class ShortCut:
    """What the short-cut scenario observed (see ``short_cut``)."""

    polls: list[Poll]
    box_t0: float
    frames: list[Frame]
    kernel_drops: int
    cut: TimedRestore
    back: TimedRestore
    run1: dict
    run1_rc: int
    run1_err: str
    run2_rc: int
    run2_err: str
    recording: tuple[list[float], list[bool]]
    run1_end: float

    def box_time(self, p: Poll) -> float:
        return self.box_t0 + p.uptime_s

    def commands(self, t_from: float, t_to: float) -> list[Frame]:
        return [f for f in self.frames if f.kind == "command" and t_from <= f.t < t_to]

    def cut_on_wire_s(self) -> float:
        """How long no reply left the box: from the last before the cut was surely in force
        to the first after the rules' deletion began."""
        replies = [f.t for f in self.frames if f.kind == "reply"]
        before = max(t for t in replies if t < self.cut.t_done)
        after = min(t for t in replies if t > self.back.t_write)
        return after - before

    def cut_from(self) -> float:
        """The earliest moment the cut can have been in force: the later of its commit's start
        and the last reply to leave the box before the commit was done."""
        replies = [f.t for f in self.frames if f.kind == "reply" and f.t < self.cut.t_done]
        return max(self.cut.t_write, *replies[-1:])


@pytest.fixture(scope="module")
def short_cut(tmp_path_factory) -> ShortCut:
    """One run: the host renders a steady 5 N (run 1, 4 s, recorded) when the data port is
    cut for about 0.1 s, shorter than its link-lost time; the loop survives the cut, the box's
    watchdog trips. Then a second host opens the box (run 2, 0.5 s), which clears whatever is
    still latched. All along, the box's status and ADC are polled back to back, and every
    datagram on the box's veth end is recorded."""
    require_netns()
    tmp = tmp_path_factory.mktemp("short-cut")
    pair = NetnsPair().up()
    try:
        pair.start_box("--operator", "hold", *SIZES)
        scene = pressing_scene(tmp)
        record = tmp / "run1.csv"
        cut = TimedRestore(pair, cut_rules(), "-I")
        back = TimedRestore(pair, cut_rules(), "-D")
        with (
            WireTap(pair) as tap,
            StatusPoller(pair, adc=True) as poller,
        ):
            run1 = host_run(pair, "--scene", scene, "--duration", "4", "--json",
                            "--record", str(record))  # fmt: skip
            wait_driven(poller, run1)
            time.sleep(0.3)
            cut.commit()
            time.sleep(max(0.0, cut.t_done + SHORT_CUT_PAUSE_S - time.monotonic()))
            back.commit()
            out1, err1 = run1.communicate(timeout=60)
            run1_end = time.monotonic()
            run2 = host_run(pair, "--duration", "0.5", "--json")
            _out2, err2 = run2.communicate(timeout=60)
            settle = time.monotonic() + 0.05
            poller.wait_for(lambda p: p.t_send > settle, 5.0)
        observed = ShortCut(
            polls=poller.polls,
            box_t0=poller.box_t0,
            frames=tap.frames,
            kernel_drops=tap.kernel_drops,
            cut=cut,
            back=back,
            run1=json.loads(out1) if out1.strip() else {},
            run1_rc=run1.returncode,
            run1_err=err1,
            run2_rc=run2.returncode,
            run2_err=err2,
            recording=recorded_commands(record) if record.exists() else ([], []),
            run1_end=run1_end,
        )
    finally:
        left = pair.close()
    assert not left, f"left behind: {left}"
    return observed


def _trip_and_clear(sc: ShortCut) -> tuple[int, int]:
    """Indices of the first answer showing the watchdog fault after the cut, and of the
    first answer after it showing no fault."""
    polls = sc.polls
    trip = next(
        (i for i, p in enumerate(polls) if p.fault is not None and p.t_send > sc.cut.t_write),
        None,
    )
    assert trip is not None, "the box's watchdog never tripped during the cut"
    assert polls[trip].fault == "WATCHDOG", polls[trip]
    clear = next((i for i in range(trip, len(polls)) if polls[i].fault is None), None)
    assert clear is not None, "the fault was never cleared, not even by the next host"
    return trip, clear


def test_after_a_short_cut_the_latched_fault_is_left_only_through_the_no_step_rule(short_cut):
    """The loop survives a cut of about 0.1 s (exit 0, cycles after it) while the box's watchdog
    trips during it; from the trip to the clear no non-zero command is applied, the host sends
    only zeros meanwhile, and the fault is left only after an all-zero command.

    How it is observed, without trusting the code under test to report it:

    - trip and clear: the box's status, polled back to back from the host's namespace on a
      management connection of the test's own; the trip is the first answer with the fault
      after the cut began, the clear the first answer after it without one;
    - nothing applied: in every answer between them, the output and the commanded current
      of every channel (the amplifier's and the DAC's state) are exactly zero, and the
      amplifiers' current monitors (ADC, the output current low-passed with a 1 ms time
      constant, so a pulse between two answers still shows in the next one) read their
      zero-current code once the trip's own decay is over (10 ms);
    - the host's side: the commands that reached the box while it was latched are read off the
      wire (a packet socket on the box's veth end, kernel-stamped; those that arrived while
      the cut was in force are left out, since the rule dropped them after the tap saw
      them), non-zero ones among them, and the box counted the host's zeros valid (read on
      the first answer after the clear); the host's recording shows what it commanded
      meanwhile;
    - no step on leaving: the last command to reach the box before the clear, from the wire,
      was all zero (the clear happened between two answers: some moment between them must
      follow an all-zero command with no other command in between)."""
    sc = short_cut
    assert sc.kernel_drops == 0, "the wire tap missed frames: its record is not complete"
    assert sc.run1_rc == 0, sc.run1_err
    assert "link lost" not in sc.run1_err
    cut_s = sc.cut_on_wire_s()
    assert WATCHDOG_S < cut_s < LINK_LOST_S, f"the cut lasted {cut_s * 1e3:.0f} ms on the wire"
    times, nonzero = sc.recording
    assert sum(t > sc.back.t_done + 0.1 for t in times) > 100, "the loop did not go on"
    assert sc.run2_rc == 0, sc.run2_err

    trip, clear = _trip_and_clear(sc)
    polls = sc.polls
    latched = polls[trip:clear]
    t_trip, t_clear = sc.box_time(polls[trip]), sc.box_time(polls[clear])
    t_last_latched = sc.box_time(polls[clear - 1])
    zero_codes = next(p.adc for p in polls if p.current_zero and p.owner is None)[:4]
    # the last latched answer is left out of the monitor check: its ADC is read by a second
    # request, which may come after the host's clear and its first rendered command
    settled = [p for p in latched[:-1] if sc.box_time(p) > t_trip + 0.010]
    gaps = [sc.box_time(b) - sc.box_time(a) for a, b in itertools.pairwise(latched)]
    widest = max(range(len(gaps)), key=gaps.__getitem__) if gaps else 0
    arrived = [
        f
        for f in sc.commands(t_trip, t_last_latched)
        if not sc.cut.t_write <= f.t <= sc.back.t_done
    ]
    recorded = [n for t, n in zip(times, nonzero, strict=True) if t_trip <= t <= t_clear]
    figures = (
        f"no reply for {cut_s * 1e3:.0f} ms on the wire; "
        f"the fault seen {(t_trip - sc.cut_from()) * 1e3:.1f} ms into the cut, cleared "
        f"{(t_clear - t_trip) * 1e3:.0f} ms later; {len(latched)} status answers in between "
        f"(largest gap {max(gaps, default=0) * 1e3:.1f} ms, "
        f"{(sc.box_time(latched[widest]) - t_trip) * 1e3:.0f} ms after the trip, while run 1 "
        f"ended {(sc.run1_end - t_trip) * 1e3:.0f} ms after it); {len(arrived)} commands "
        f"reached the box while latched, {sum(not f.is_zero for f in arrived)} non-zero; the "
        f"box counted {latched[-1].valid - latched[0].valid} valid commands (by the clear's answer "
        f"{polls[clear].valid - latched[0].valid}); the host recorded "
        f"{len(recorded)} cycles in that time, {sum(recorded)} with a non-zero torque"
    )
    print(figures)  # shown by pytest -rP
    bad = [p for p in latched if not p.current_zero]
    assert not bad, f"current while latched: {bad[0]}; {figures}"
    drift = max(abs(c - z) for p in settled for c, z in zip(p.adc[:4], zero_codes, strict=True))
    assert drift <= 1, f"a current monitor left its zero code by {drift}; {figures}"
    # the host's side of the rule: what reached the latched box was all zero, and the
    # recording shows the host commanded (and recorded) zero torque meanwhile
    # (the host clears the fault within a few ms of the link's return, so few or none arrive)
    assert all(f.is_zero for f in arrived), f"a non-zero command reached the box; {figures}"
    # the box counted the host's zeros valid: read on the first answer after the clear, since
    # the host clears within about a round trip of the box's first zero, often between two
    # answers (the wire check below shows the last command before the clear was all zero)
    assert polls[clear].valid > latched[0].valid, figures

    before = sc.commands(float("-inf"), t_clear)
    ok = any(
        c.is_zero and c.t < t_clear and (nxt.t if nxt else float("inf")) > t_last_latched
        for c, nxt in zip(before, [*before[1:], None], strict=True)
    )
    last = before[-1] if before else None
    assert ok, f"the fault was left after a non-zero command ({last}); {figures}"
    # the host reports the fault it ran into
    assert any(f["source"] == "box" and f["code"] == "WATCHDOG" for f in sc.run1["faults"]), (
        sc.run1["faults"]
    )


def test_after_a_short_cut_the_host_commands_zeros_from_the_fault_until_the_clear(short_cut):
    """The host's side of the no-step rule: once a sample has told it that the box latched a
    fault (the status field's FAULT bit, read off the wire as the reply leaves the box), every
    command it sends until the fault is cleared is all zero. The wire gives both: the first
    reply with FAULT, and every command that reached the box after it and before the clear."""
    sc = short_cut
    _trip, clear = _trip_and_clear(sc)
    t_clear = sc.box_time(sc.polls[clear - 1])
    faulted = [f for f in sc.frames if f.kind == "reply" and reply_has_fault(f)]
    assert faulted, "no reply carried the FAULT bit"
    after = sc.commands(faulted[0].t, t_clear)
    nonzero = [f for f in after if not f.is_zero]
    assert not nonzero, (
        f"{len(nonzero)} of the {len(after)} commands after the host's first sample with "
        f"FAULT were non-zero (first {nonzero[0].volts} V, "
        f"{(nonzero[0].t - faulted[0].t) * 1e3:.2f} ms after it)"
    )


# ---- python -m bench loss ------------------------------------------------------------------


def test_bench_loss_refuses_a_bad_level_before_measuring():
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "loss", "--loss", "0,120"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "--loss" in proc.stderr and "120" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("driver, repeat", [("asyncio", 2), ("busy-poll", 1)])
def test_bench_loss_measures_each_level_beside_the_lossless_rate(driver, repeat):
    """With busy-poll the box spins too: its dropped replies (iptables' OUTPUT DROP makes its
    sendto fail) must not stop it serving."""
    require_netns()
    argv = ["loss", "--loss", "0,5", "--duration", "1", "--driver", driver, "--repeat", str(repeat)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench", *argv, "--json"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    data = json.loads(out)
    rows = {r["loss_pct"]: r for r in data["rows"]}
    assert set(rows) == {0.0, 5.0} and data["lossless_rate_hz"] > 0
    assert rows[5.0]["dropped_commands"] > 0 and rows[5.0]["dropped_replies"] > 0
    assert rows[5.0]["resends"] > 0 and rows[5.0]["outcome"] == "completed"
    assert 0 < rows[5.0]["ratio_min"] <= rows[5.0]["ratio"] <= rows[5.0]["ratio_max"]
    assert rows[5.0]["runs"] == repeat and len(data["lossless_runs_hz"]) == repeat + 1
    assert data["driver"] == driver and rows[5.0]["late"] >= 0
    assert rows[5.0]["goal"] == 0.8 and rows[0.0]["goal"] is None
    leftovers = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert f"hn-box-{proc.pid}-" not in leftovers
