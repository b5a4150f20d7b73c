"""Emulator cost: microseconds per handled command (decode, firmware rules, DAC/amplifier,
plant step, encode) with the real SPBS board and the wall-push operator, beside a bare UDP
socket echo (recv + send on loopback, in one thread) measured in the same run, and the
two together: the echo with the firmware in it. The servers reply first and advance the
simulated mechanism after the reply has left, so the "critical path" column is what the
loop waits for; "plant inline" is the whole cost when the plant is advanced first.

The plant advances by the time between commands, so its share grows as the rate falls; the
rows give it at 1 kHz (the SPBS paper's rate) and 10 kHz.
"""

from __future__ import annotations

import argparse
import json
import socket
import time

from rich.table import Table

from bench.timing import known_device, positive_int, report_console
from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, MotorCommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--commands", type=positive_int, default=20000, help="commands per measurement (>= 1)"
    )
    parser.add_argument(
        "--device",
        type=known_device,
        default="spbs",
        help="device the plant simulates, a shipped name or a .toml file (default spbs)",
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def _firmware(device: str, rx: int, tx: int) -> BoxFirmware:
    board = Board(device, "wall-push", start_s=0.0)
    return BoxFirmware(board, FirmwareConfig(rx_bytes=rx, tx_bytes=tx), start_time=0.0)


def handle_us(device: str, rx: int, tx: int, rate_hz: float, n: int) -> tuple[float, float]:
    """Pure path, one command per simulated period: (us per command with the plant advanced
    before the reply, us on the critical path when the plant catches up after the reply as
    the servers do)."""
    layout, sample = CONTROL_LAYOUTS[tx], SAMPLE_LAYOUTS[rx]
    volts = (0.1, -0.1, 0.05, 0.0)
    peer = ("127.0.0.1", 40000)
    dt = 1.0 / rate_hz
    out = []
    for defer in (False, True):
        fw = _firmware(device, rx, tx)
        fw.defer_plant = defer
        handle, advance = fw.handle_command, fw.board.advance
        clock = time.perf_counter
        critical = 0.0
        echo = 0
        for i in range(200 + n):
            # each command echoes the sample before it, as a host does (no resends)
            data = layout.encode(MotorCommand(volts, echo_seq=echo))
            t0 = clock()
            reply = handle(data, peer, "udp", i * dt)
            if i >= 200:
                critical += clock() - t0
            advance(i * dt)  # a no-op unless deferred: the catch-up, off the critical path
            if sample.has("seq"):
                echo = sample.unpack(reply.data)[4]
        assert fw.counters.duplicate == 0 and fw.counters.late == 0
        out.append(critical / n * 1e6)
    return out[0], out[1]


def echo_us(rx: int, tx: int, n: int, firmware: BoxFirmware | None = None) -> float:
    """Loopback UDP in one thread: client send, server recv (+ firmware) + send, client recv.
    The client echoes each sample's seq (from a table built beforehand, so that the client's
    share is the same with and without the firmware)."""
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.connect(server.getsockname())
    layout, sample = CONTROL_LAYOUTS[tx], SAMPLE_LAYOUTS[rx]
    volts = (0.1, -0.1, 0.05, 0.0)
    with_seq = layout.has("echo_seq") and sample.has("seq")
    requests = [layout.encode(MotorCommand(volts, echo_seq=e if with_seq else None))
                for e in range(0x10000 if with_seq else 1)]  # fmt: skip
    seq_at = sample.offset("seq") if with_seq else 0
    reply = bytes(rx)
    clock = time.perf_counter
    t_start = clock()
    echo = 0
    try:
        t0 = clock()
        for _ in range(n):
            client.send(requests[echo])
            data, addr = server.recvfrom(2048)
            if firmware is not None:
                now = clock() - t_start
                out = firmware.handle_command(data, addr, "udp", now)
                server.sendto(out.data, addr)
                firmware.board.advance(now)  # the servers' catch-up, after the reply
            else:
                server.sendto(reply, addr)
            got = client.recv(2048)
            if with_seq:
                echo = int.from_bytes(got[seq_at : seq_at + 2], "big")
        return (clock() - t0) / n * 1e6
    finally:
        server.close()
        client.close()


def measure(device: str, n: int) -> list[dict]:
    rows = []
    for rx, tx in ((8, 16), (24, 24)):
        bare = echo_us(rx, tx, n)
        fw = _firmware(device, rx, tx)
        fw.defer_plant = True
        with_fw = echo_us(rx, tx, n, fw)
        bare2 = echo_us(rx, tx, n)  # again, to bracket the machine's drift
        bare = min(bare, bare2)
        for rate in (1000.0, 10000.0):
            inline, critical = handle_us(device, rx, tx, rate, n)
            rows.append(
                {
                    "rx": rx,
                    "tx": tx,
                    "rate_hz": rate,
                    "handle_us": inline,
                    "critical_us": critical,
                    "bare_echo_us": bare,
                    "echo_with_firmware_us": with_fw,
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    _firmware(args.device, 8, 16)  # a device without a usable [plant] fails here, not midway
    rows = measure(args.device, args.commands)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    t = Table(title=f"emulator ({args.device}, wall-push): us per command, same run")
    for col in ("rx/tx B", "period", "handle, plant inline us", "critical path us",
                "bare UDP echo us", "echo + firmware us", "critical / echo"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(
            f"{r['rx']}/{r['tx']}",
            f"{1e3 / r['rate_hz']:g} ms",
            f"{r['handle_us']:.1f}",
            f"{r['critical_us']:.1f}",
            f"{r['bare_echo_us']:.1f}",
            f"{r['echo_with_firmware_us']:.1f}",
            f"{r['critical_us'] / r['bare_echo_us']:.2f}x",
        )
    report_console().print(t)
    return 0
