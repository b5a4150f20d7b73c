"""The closed loop over a real, lossy kernel link: the emulator in one network namespace, the
host in another, joined by a veth pair (10.200.0.1 and 10.200.0.2, a /30 of their own), and
``iptables -m statistic --mode random`` dropping the data port's UDP datagrams at each loss
level. Prints the loop's rate at each level and its ratio to the lossless rate, measured in
the same run (a lossless run before and after each lossy run, to bracket the drift; each level
``--repeat`` times, the median ratio with its spread). ``--driver`` picks the host's driver
(with ``busy-poll`` the box spins on its UDP socket too).

Loss P % means: every datagram of the data port, command (host -> box) and reply (box -> host)
alike, is dropped with probability P, by its own rule in the box's namespace (INPUT for the
commands, OUTPUT for the replies), so a round trip fails with probability 1 - (1 - P)^2. The
rules' own packet counters give the number dropped in each direction.

The goal: at 5 % the loop keeps at least 80 % of its lossless rate once resends
adapt to the round trip. This benchmark only measures.

Needs root, ``ip netns`` and ``iptables`` (``apt-get install iproute2 iptables``). The
namespaces, the veth pair and the rules are removed on every exit path. This module also
holds that network topology for the tests (``tests/netns.py`` builds on it): the benchmark
may not import the tests, the tests may import the benchmark.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import functools
import glob
import itertools
import json
import math
import os
import re
import secrets
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from bench.options import (
    add_driver_argument,
    add_duration_argument,
    add_json_argument,
    add_repeat_argument,
)
from bench.timing import report_console
from host.testing import EmulatorProcess
from protocol.errors import ConfigurationError, HapticError

#: the box's and the host's addresses on the veth pair (a /30 of their own, on this machine)
BOX_IP = "10.200.0.1"
HOST_IP = "10.200.0.2"
PREFIX_LEN = 30
#: ports inside the box's namespace (nothing else listens there, so fixed ports are safe)
DATA_PORT = 5005
MGMT_PORT = 5006
#: packet sizes with a sequence number, a status field and an echo: the box can tell a resend
#: from a new command, and the host a duplicate from a new sample
SIZES = ("--rx-bytes", "24", "--tx-bytes", "24")
#: every iptables rule we insert carries this comment (plus ":" and its own name)
RULE_TAG = "hapticnet-netns"
#: the goal: share of the lossless rate kept at this loss level (%)
GOALS = {5.0: 0.8}
#: how long one command inside a namespace may take (ip, iptables, tc)
COMMAND_TIMEOUT_S = 20.0

_NS_NAME = re.compile(r"^hn-(?:box|host)-(\d+)-(?:\d+|probe)$")
_TMP_NAME = re.compile(r"^hn-netns-(\d+)-")
_COUNTER = itertools.count()
_SECRET_OPTION = "--secret-file"
_DEATH_SIGNAL = ["setpriv", "--pdeathsig", "KILL"] if shutil.which("setpriv") else []


class NetnsError(HapticError):
    """A command that builds or tears down the namespaces failed."""


def _run(argv: Sequence[str], *, check: bool = True, timeout: float = COMMAND_TIMEOUT_S):
    try:
        proc = subprocess.run(
            list(argv), capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"{' '.join(argv)}: {exc}") from None
    if check and proc.returncode != 0:
        last = (proc.stderr.strip() or proc.stdout.strip()).splitlines()[-1:] or ["no output"]
        raise NetnsError(f"{' '.join(argv)} failed ({proc.returncode}): {last[0]}")
    return proc


@functools.cache
def unavailable_reason() -> str | None:
    """None when namespaces, a veth pair and iptables' statistic match all work here; else
    why not, in one line. Probed once per process, in a namespace that is removed at once."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "needs root (network namespaces and iptables)"
    for tool, package in (("ip", "iproute2"), ("iptables", "iptables")):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (apt-get install {package})"
    probe = f"hn-box-{os.getpid()}-probe"
    try:
        _run(["ip", "netns", "add", probe])
    except NetnsError as exc:
        return f"ip netns add does not work here: {exc}"
    try:
        _run(["ip", "-n", probe, "link", "add", "hnpa", "type", "veth", "peer", "name", "hnpb"])
        rule = DropRule("probe", "INPUT", ("-p", "udp", "--dport", "9"), 0.5)
        _run(["ip", "netns", "exec", probe, "iptables", "-w", "-I", "INPUT", *rule.spec()])
    except NetnsError as exc:
        return f"veth or iptables' statistic match does not work in a namespace: {exc}"
    finally:
        _run(["ip", "netns", "del", probe], check=False)
    return None


@functools.cache
def emulator_takes_secret_file() -> bool:
    """True when ``python -m das_emulator --help`` lists ``--secret-file``: a box bound to a
    non-loopback address then wants it, and the host the same file (checked once)."""
    proc = subprocess.run(
        [sys.executable, "-m", "das_emulator", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    return _SECRET_OPTION in proc.stdout


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_namespaces() -> list[str]:
    """Delete namespaces (and secret files) of this harness left by a process that no longer
    exists (killed before its finalizers ran); returns the namespaces removed."""
    for path in glob.glob(os.path.join(tempfile.gettempdir(), "hn-netns-*-*")):
        m = _TMP_NAME.match(os.path.basename(path))
        if m and not _pid_alive(int(m[1])):
            shutil.rmtree(path, ignore_errors=True)
    proc = _run(["ip", "netns", "list"], check=False)
    removed = []
    for line in proc.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = _NS_NAME.match(name)
        if m and not _pid_alive(int(m[1])):
            _run(["ip", "netns", "del", name], check=False)
            removed.append(name)
    return removed


@dataclass(frozen=True)
class DropRule:
    """One iptables DROP rule in the box's namespace: ``chain`` INPUT (what reaches the box)
    or OUTPUT (what it sends), ``match`` the packets, ``probability`` None for all of them."""

    name: str
    chain: str
    match: tuple[str, ...]
    probability: float | None = None

    @property
    def comment(self) -> str:
        return f"{RULE_TAG}:{self.name}"

    def spec(self) -> list[str]:
        spec = [*self.match, "-m", "comment", "--comment", self.comment]
        if self.probability is not None:
            spec += ["-m", "statistic", "--mode", "random", "--probability", repr(self.probability)]
        return [*spec, "-j", "DROP"]


def loss_rules(probability: float, port: int = DATA_PORT) -> list[DropRule]:
    """Random loss of the data port's UDP datagrams, each direction its own rule."""
    return [
        DropRule("commands", "INPUT", ("-p", "udp", "--dport", str(port)), probability),
        DropRule("replies", "OUTPUT", ("-p", "udp", "--sport", str(port)), probability),
    ]


def cut_rules(port: int = DATA_PORT) -> list[DropRule]:
    """A pulled cable for the data port (UDP and TCP, both directions); the management port
    stays open."""
    return [
        DropRule(f"cut-{proto}-{way}", chain, ("-p", proto, flag, str(port)))
        for proto in ("udp", "tcp")
        for way, chain, flag in (("in", "INPUT", "--dport"), ("out", "OUTPUT", "--sport"))
    ]


def restore_text(rules: Sequence[DropRule], action: str) -> str:
    """``iptables-restore --noflush`` input that inserts (``-I``) or deletes (``-D``) the
    rules in one atomic commit."""
    lines = ["*filter"]
    for r in rules:
        head = [action, r.chain, "1"] if action == "-I" else [action, r.chain]
        lines.append(" ".join([*head, *r.spec()]))
    return "\n".join([*lines, "COMMIT", ""])


class NetnsPair:
    """Two network namespaces of this process, ``hn-box-PID-N`` (10.200.0.1) and
    ``hn-host-PID-N`` (10.200.0.2), joined by a veth pair; a context manager.

    ``close()`` (idempotent; also registered with ``atexit``) kills what was started in them,
    deletes this harness's iptables rules, the veth pair, the namespaces and the secret file,
    and checks that nothing is left."""

    def __init__(self) -> None:
        pid, n = os.getpid(), next(_COUNTER)
        self.box = f"hn-box-{pid}-{n}"
        self.host = f"hn-host-{pid}-{n}"
        self.box_if = f"hnb{pid}-{n}"[:15]
        self.host_if = f"hnh{pid}-{n}"[:15]
        self.procs: list[subprocess.Popen] = []
        self.secret_file: str | None = None
        self._tmp: str | None = None
        self._made: list[str] = []
        self._closed = False
        self._lock = threading.Lock()

    # ---- building and tearing down --------------------------------------------------------

    def up(self) -> NetnsPair:
        reason = unavailable_reason()
        if reason is not None:
            raise NetnsError(reason)
        remove_stale_namespaces()
        atexit.register(self.close)
        try:
            for ns in (self.box, self.host):
                _run(["ip", "netns", "add", ns])
                self._made.append(ns)
            _run(["ip", "-n", self.box, "link", "add", self.box_if, "type", "veth",
                  "peer", "name", self.host_if, "netns", self.host])  # fmt: skip
            for ns, dev, ip in (
                (self.box, self.box_if, BOX_IP),
                (self.host, self.host_if, HOST_IP),
            ):
                _run(["ip", "-n", ns, "addr", "add", f"{ip}/{PREFIX_LEN}", "dev", dev])
                _run(["ip", "-n", ns, "link", "set", dev, "up"])
                _run(["ip", "-n", ns, "link", "set", "lo", "up"])
            if emulator_takes_secret_file():
                self._tmp = tempfile.mkdtemp(prefix=f"hn-netns-{os.getpid()}-")
                self.secret_file = os.path.join(self._tmp, "secret")
                fd = os.open(self.secret_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                with os.fdopen(fd, "w") as f:
                    f.write(secrets.token_hex(32))
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> list[str]:
        """Tear everything down; returns what could not be removed (empty when clean)."""
        with self._lock:
            if self._closed:
                return []
            self._closed = True
        left: list[str] = []
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(5)
        for ns in self._made:  # anything else still running in our namespaces is ours too
            for pid in _run(["ip", "netns", "pids", ns], check=False).stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
        if self.box in self._made:
            with contextlib.suppress(NetnsError):
                self.delete_all_rules()
            _run(["ip", "-n", self.box, "link", "del", self.box_if], check=False)
        for ns in reversed(self._made):
            _run(["ip", "netns", "del", ns], check=False)
        names = _run(["ip", "netns", "list"], check=False).stdout.split()
        left += [ns for ns in self._made if ns in names]
        links = _run(["ip", "-o", "link", "show"], check=False).stdout
        left += [dev for dev in (self.box_if, self.host_if) if f" {dev}@" in links]
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)
        return left

    def __enter__(self) -> NetnsPair:
        return self.up()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- running things inside ------------------------------------------------------------

    def ns(self, side: str) -> str:
        if side not in ("box", "host"):
            raise ValueError(f"side must be box or host, got {side!r}")
        return self.box if side == "box" else self.host

    def argv(self, side: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run in a namespace; where util-linux's ``setpriv`` is, it is killed if
        this process dies first (a parent-death signal), so that nothing outlives us."""
        return [*_DEATH_SIGNAL, "ip", "netns", "exec", self.ns(side), *argv]

    def run(self, side: str, argv: Sequence[str], *, check: bool = True, timeout: float = 20.0):
        return _run(self.argv(side, argv), check=check, timeout=timeout)

    def popen(self, side: str, argv: Sequence[str], **kwargs) -> subprocess.Popen:
        """Start ``argv`` in a namespace; it is killed by ``close()`` if still running."""
        proc = subprocess.Popen(self.argv(side, argv), **kwargs)
        self.procs.append(proc)
        return proc

    def secret_args(self) -> list[str]:
        """``--secret-file F`` for the box and the host when the emulator takes it."""
        return [_SECRET_OPTION, self.secret_file] if self.secret_file else []

    def host_argv(self, command: str, *args: str) -> list[str]:
        """``python -m host COMMAND --das 10.200.0.1:5005 [--secret-file F] ARGS``."""
        das = f"{BOX_IP}:{DATA_PORT}"
        return [sys.executable, "-m", "host", command, "--das", das, *self.secret_args(), *args]

    # ---- iptables in the box's namespace --------------------------------------------------

    def iptables(self, *args: str, check: bool = True):
        return self.run("box", ["iptables", "-w", *args], check=check)

    def insert(self, rules: Sequence[DropRule]) -> None:
        for r in rules:
            self.iptables("-I", r.chain, "1", *r.spec())

    def delete(self, rules: Sequence[DropRule]) -> None:
        for r in rules:
            self.iptables("-D", r.chain, *r.spec(), check=False)

    def delete_all_rules(self) -> int:
        """Delete every rule carrying this harness's comment; returns how many."""
        n = 0
        for line in self.iptables("-S").stdout.splitlines():
            if RULE_TAG in line and line.startswith("-A "):
                self.run("box", ["iptables", "-w", "-D", *shlex.split(line[3:])], check=False)
                n += 1
        return n

    def dropped(self, rules: Sequence[DropRule]) -> dict[str, int]:
        """Packets each rule has dropped so far (its own counter, ``iptables -L -v -x -n``)."""
        counts: dict[str, int] = {}
        for chain in sorted({r.chain for r in rules}):
            out = self.iptables("-L", chain, "-v", "-x", "-n").stdout
            for line in out.splitlines():
                for r in rules:
                    if r.chain == chain and f"/* {r.comment} */" in line:
                        counts[r.name] = int(line.split()[0])
        missing = [r.name for r in rules if r.name not in counts]
        if missing:
            raise NetnsError(f"no iptables rule {missing} in {self.box}")
        return counts

    def start_box(self, *args: str, start_timeout_s: float = 20.0) -> BoxInNetns:
        """``python -m das_emulator`` in the box's namespace on 10.200.0.1:5005/5006."""
        box = BoxInNetns(pair=self, args=list(args), start_timeout_s=start_timeout_s)
        return box.start()


@dataclass
class BoxInNetns(EmulatorProcess):
    """An ``EmulatorProcess`` started inside the box's namespace, bound to 10.200.0.1."""

    pair: NetnsPair | None = None

    def start(self) -> BoxInNetns:
        assert self.pair is not None
        self.args = ["--host", BOX_IP, "--port", str(DATA_PORT), "--mgmt-port", str(MGMT_PORT),
                     *self.pair.secret_args(), *self.args]  # fmt: skip
        self.proc = self.pair.popen(
            "box",
            [sys.executable, "-m", "das_emulator", *self.args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,
        )
        self._await_listening("the emulator did not start in its namespace")
        return self


# ---- the benchmark ------------------------------------------------------------------------


def loss_levels(text: str) -> list[float]:
    """``0,1,5``: loss levels in %, each 0 <= P < 100."""
    levels = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(f"loss {item!r} is not a number of %") from None
        if not (math.isfinite(value) and 0.0 <= value < 100.0):
            raise argparse.ArgumentTypeError(f"loss {item!r} is not between 0 and 100 %")
        if value not in levels:
            levels.append(value)
    if not levels:
        raise argparse.ArgumentTypeError("give one or more loss levels in %, e.g. 0,1,5")
    return levels


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--loss",
        type=loss_levels,
        default=[0.0, 1.0, 5.0],
        metavar="P,...",
        help="loss levels in %% of each direction's datagrams (default 0,1,5); the lossless "
        "rate is measured anyway, before and after each lossy level",
    )
    add_duration_argument(parser, 3.0, "seconds per loss level")
    add_driver_argument(
        parser,
        help="the host's driver (default %(default)s); with busy-poll the box spins on its UDP "
        "socket too (its --busy-poll)",
    )
    add_repeat_argument(
        parser,
        3,
        "runs of each lossy level, each between two lossless runs (default %(default)s); "
        "the row gives the median ratio and its spread",
    )
    add_json_argument(parser, "result")


def run_level(pair: NetnsPair, loss_pct: float, duration_s: float, driver: str = "asyncio") -> dict:
    """One host run at ``loss_pct`` % in each direction; the rules are removed afterwards."""
    rules = loss_rules(loss_pct / 100.0) if loss_pct > 0 else []
    pair.insert(rules)
    try:
        argv = pair.host_argv("run", *SIZES, "--duration", f"{duration_s:g}", "--json",
                              "--stability", "warn", "--driver", driver)  # fmt: skip
        proc = pair.popen("host", argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            out, err = proc.communicate(timeout=duration_s + 60.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise HapticError(f"the host did not end at {loss_pct:g} % loss") from None
        drops = pair.dropped(rules) if rules else {"commands": 0, "replies": 0}
    finally:
        pair.delete(rules)
    if proc.returncode not in (0, 1) or not out.strip():
        line = (err.strip().splitlines() or ["no output"])[-1]
        raise HapticError(f"the host failed at {loss_pct:g} % loss: {line}")
    result = json.loads(out)
    return {
        "loss_pct": loss_pct,
        "rate_hz": result["rate_hz"] or 0.0,
        "cycles": result["cycles"],
        "lost": result["lost"],
        "resends": result["resends"],
        "duplicates": result["duplicates"],
        "dropped_commands": drops["commands"],
        "dropped_replies": drops["replies"],
        "rtt_p50_us": result["rtt_us"]["p50"],
        "rtt_p99_us": result["rtt_us"]["p99"],
        "late": result["late"],
        "outcome": result["outcome"],
    }


def measure(
    levels: Sequence[float], duration_s: float, driver: str = "asyncio", repeat: int = 1
) -> dict:
    """Lossless and lossy runs interleaved, ``repeat`` times over: a lossless run, then each
    lossy level followed by a lossless one (the machine's speed drifts from run to run). Each
    lossy run's ratio is to the mean of the two lossless runs around it; a level's row gives
    the median of its ratios with their spread (min..max), and the counters of the run whose
    ratio is the median. The row of 0 % (if asked for) is the mean of all lossless runs."""
    lossy = [p for p in levels if p > 0]
    runs: dict[float, list[dict]] = {p: [] for p in lossy}
    with NetnsPair() as pair:
        spin = ["--busy-poll"] if driver == "busy-poll" else []
        box = pair.start_box("--operator", "wall-push", *SIZES, *spin, "--quiet")
        try:
            lossless = [run_level(pair, 0.0, duration_s, driver)]
            for _ in range(repeat):
                for p in lossy:
                    before = lossless[-1]["rate_hz"]
                    r = run_level(pair, p, duration_s, driver)
                    lossless.append(run_level(pair, 0.0, duration_s, driver))
                    around = (before + lossless[-1]["rate_hz"]) / 2
                    r["ratio"] = r["rate_hz"] / around if around else 0.0
                    r["lossless_around_hz"] = around
                    runs[p].append(r)
        finally:
            box.stop()
    rates = [r["rate_hz"] for r in lossless]
    mean = sum(rates) / len(rates)
    rows = []
    for p in levels:
        if p == 0:
            row = dict(lossless[0], rate_hz=mean, ratio=1.0, ratio_min=1.0, ratio_max=1.0)
        else:
            ranked = sorted(runs[p], key=lambda r: r["ratio"])
            row = dict(ranked[(len(ranked) - 1) // 2])  # the median run (the lower of two)
            row["ratio"] = statistics.median(r["ratio"] for r in ranked)
            row["ratio_min"], row["ratio_max"] = ranked[0]["ratio"], ranked[-1]["ratio"]
            row["rate_hz"] = statistics.median(r["rate_hz"] for r in ranked)
            row["runs"] = len(ranked)
        row["goal"] = GOALS.get(p)
        rows.append(row)
    return {
        "lossless_rate_hz": mean,
        "lossless_runs_hz": rates,
        "duration_s": duration_s,
        "driver": driver,
        "repeat": repeat,
        "rows": rows,
    }


def run(args: argparse.Namespace) -> int:
    reason = unavailable_reason()
    if reason is not None:
        raise ConfigurationError(f"python -m bench loss {reason}")
    previous = signal.getsignal(signal.SIGTERM)
    # SIGTERM unwinds like Ctrl-C, so that the namespaces are removed on the way out
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        data = measure(args.loss, args.duration, args.driver, args.repeat)
    finally:
        signal.signal(signal.SIGTERM, previous)
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    from rich.table import Table

    t = Table(
        title="closed loop (SPBS, wall, 24/24 B) between two network namespaces, loss in each "
        f"direction; lossless runs (before, between and after the lossy levels) "
        f"{', '.join(f'{r:.0f}' for r in data['lossless_runs_hz'])} Hz; host driver "
        f"{data['driver']}; each lossy run's ratio is to the lossless runs around it, the row "
        f"gives the median of {data['repeat']} and the counters of the median run"
    )
    for col in ("loss %", "loop Hz", "/ lossless", "min..max", "goal", "lost", "resends", "late",
                "dropped cmd", "dropped reply", "rtt p50 us", "rtt p99 us", "outcome"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in data["rows"]:
        goal = r["goal"]
        colour = "" if goal is None else ("green" if r["ratio"] >= goal else "red")
        ratio = f"{r['ratio']:.2f}" if not colour else f"[{colour}]{r['ratio']:.2f}[/]"
        t.add_row(
            f"{r['loss_pct']:g}",
            f"{r['rate_hz']:.0f}",
            ratio,
            f"{r['ratio_min']:.2f}..{r['ratio_max']:.2f}",
            "" if goal is None else f">= {goal}",
            str(r["lost"]),
            str(r["resends"]),
            str(r["late"]),
            str(r["dropped_commands"]),
            str(r["dropped_replies"]),
            f"{r['rtt_p50_us']:.0f}" if r["rtt_p50_us"] is not None else "-",
            f"{r['rtt_p99_us']:.0f}" if r["rtt_p99_us"] is not None else "-",
            r["outcome"],
        )
    report_console().print(t)
    return 0
