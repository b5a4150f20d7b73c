"""Emulator cost: microseconds per handled command (decode, firmware rules, DAC/amplifier,
plant step, encode) with the real SPBS board and the wall-push operator, beside a bare UDP
socket echo (recv + send on loopback, in one thread) measured in the same run, and the
two together: the echo with the firmware in it. The servers reply first and do the rest
after the reply has left (``BoxFirmware.after_reply``: apply the command to the DAC and the
amplifiers, advance the simulated mechanism, convert the next sample's ADC reading), so the
"critical path" column, receive to reply, is what the loop waits for (goal: at most 1.5x
the bare echo); "plant inline" is the whole cost when everything is done before the reply.
"echo + critical path" is the socket round trip with the critical path in it and the rest
done after the client has its reply; "echo + firmware" has everything in it.

The plant advances by the time between commands, so its share grows as the rate falls; the
rows give it at 1 kHz (the SPBS paper's rate) and 10 kHz.

The plant table (``--plant-devices``, every shipped device by default): for each device and
each plant (the multibody ``mujoco`` model, and the per-joint ``simple`` one), the cost of one
advance by the free-running loop's period (the echo with the critical path in it, measured in
the same run just before) and by 1 ms, with the wall-push operator's hand on the handle.
``load`` is cost / period: below 1 the plant keeps up with the free-running loop; above it
the box's plant coarsens its step and counts it (``status_reply.plant.coarse_steps``).
"""

from __future__ import annotations

import argparse
import json
import socket
import time

from rich.table import Table

from bench.options import add_json_argument, known_device, positive_int
from bench.timing import report_console
from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig
from devices import available_devices
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, MotorCommand

#: the box's critical path (receive to reply) at most this many bare echoes
GOAL_CRITICAL_PER_ECHO = 1.5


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
    parser.add_argument(
        "--plant-devices",
        type=device_list,
        default=None,
        metavar="A,B",
        help="devices of the plant table, comma-separated (default: every shipped device)",
    )
    add_json_argument(parser)


def device_list(text: str) -> list[str]:
    """argparse type: comma-separated device names or files, each known."""
    names = [t for t in (part.strip() for part in text.split(",")) if t]
    if not names:
        raise argparse.ArgumentTypeError("give at least one device")
    return [known_device(n) for n in names]


def _firmware(device: str, rx: int, tx: int) -> BoxFirmware:
    board = Board(device, "wall-push", start_s=0.0)
    return BoxFirmware(board, FirmwareConfig(rx_bytes=rx, tx_bytes=tx), start_time=0.0)


def handle_us(device: str, rx: int, tx: int, rate_hz: float, n: int) -> tuple[float, float]:
    """Pure path, one command per simulated period: (us per command with everything done
    before the reply, us on the critical path when the rest follows the reply as the servers
    do it)."""
    layout, sample = CONTROL_LAYOUTS[tx], SAMPLE_LAYOUTS[rx]
    volts = (0.1, -0.1, 0.05, 0.0)
    peer = ("127.0.0.1", 40000)
    dt = 1.0 / rate_hz
    out = []
    for defer in (False, True):
        fw = _firmware(device, rx, tx)
        fw.defer_plant = defer
        handle, after = fw.handle_command, fw.after_reply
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
            if defer:
                after(i * dt)  # what the servers do once the reply has left
            if sample.has("seq"):
                assert reply is not None  # every command of this stream is answered
                echo = sample.unpack(reply.data)[4]
        assert fw.counters.duplicate == 0 and fw.counters.late == 0
        out.append(critical / n * 1e6)
    return out[0], out[1]


def echo_us(rx: int, tx: int, n: int, firmware: BoxFirmware | None = None) -> tuple[float, float]:
    """Loopback UDP in one thread: client send, server recv (+ firmware) + send, client recv.
    The client echoes each sample's seq (from a table built beforehand, so that the client's
    share is the same with and without the firmware). Returns (us per round trip, send to
    reply, the firmware's critical path in it; us per command, everything included): the
    firmware's work after the reply is done once the client has its reply."""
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
    waited = 0.0
    try:
        t0 = clock()
        for _ in range(n):
            t_send = clock()
            client.send(requests[echo])
            data, addr = server.recvfrom(2048)
            if firmware is not None:
                now = clock() - t_start
                out = firmware.handle_command(data, addr, "udp", now)
                server.sendto(out.data, addr)  # type: ignore[union-attr]  # always answered
                got = client.recv(2048)
                waited += clock() - t_send
                firmware.after_reply(clock() - t_start)  # the servers' work after the reply
            else:
                server.sendto(reply, addr)
                got = client.recv(2048)
                waited += clock() - t_send
            if with_seq:
                echo = int.from_bytes(got[seq_at : seq_at + 2], "big")
        return waited / n * 1e6, (clock() - t0) / n * 1e6
    finally:
        server.close()
        client.close()


def measure(device: str, n: int) -> list[dict]:
    rows = []
    for rx, tx in ((8, 16), (24, 24)):
        bare, _ = echo_us(rx, tx, n)
        fw = _firmware(device, rx, tx)
        fw.defer_plant = True
        with_critical, with_fw = echo_us(rx, tx, n, fw)
        bare2, _ = echo_us(rx, tx, n)  # again, to bracket the machine's drift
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
                    "echo_with_critical_path_us": with_critical,
                    "echo_with_firmware_us": with_fw,
                    "critical_per_echo": critical / bare if bare else None,
                    "goal_critical_per_echo": GOAL_CRITICAL_PER_ECHO,
                }
            )
    return rows


def plant_us(device: str, plant: str, period_s: float, n: int) -> float:
    """Microseconds per advance of the board's plant by ``period_s``, wall-push operator."""
    board = Board(device, "wall-push", start_s=0.0, plant=plant)
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 0.0)  # starts the operator
    plant_ = board.plant
    began = time.perf_counter()
    for k in range(1, n + 1):
        plant_.advance(k * period_s)
    return (time.perf_counter() - began) / n * 1e6


def measure_plants(devices: list[str], n: int, free_period_us: float) -> list[dict]:
    """The plant table: every device and plant, at the free-running period and at 1 ms."""
    from das_emulator.plant.kinds import resolve_plant_kind
    from devices.registry import load_device

    rows = []
    # simulate at least 2 s of the free-running loop, at most n advances
    n_free = max(1, min(n * 10, int(2.0 / (free_period_us * 1e-6))))
    for device in devices:
        for plant in ("mujoco", "simple"):
            if plant == "mujoco" and resolve_plant_kind("auto", load_device(device)) != "mujoco":
                continue
            at_free = plant_us(device, plant, free_period_us * 1e-6, n_free)
            at_1ms = plant_us(device, plant, 1e-3, max(1, n // 10))
            rows.append(
                {
                    "device": device,
                    "plant": plant,
                    "free_period_us": free_period_us,
                    "advance_at_free_period_us": at_free,
                    "advance_1ms_us": at_1ms,
                    "load_at_free_period": at_free / free_period_us,
                    "load_at_1khz": at_1ms / 1e3,
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    _firmware(args.device, 8, 16)  # a device without a usable [plant] fails here, not midway
    rows = measure(args.device, args.commands)
    free_period = min(r["echo_with_critical_path_us"] for r in rows)
    devices = args.plant_devices if args.plant_devices is not None else available_devices()
    plants = measure_plants(devices, args.commands, free_period)
    if args.json:
        print(json.dumps({"firmware": rows, "plant": plants}, indent=2))
        return 0
    t = Table(title=f"emulator ({args.device}, wall-push): us per command, same run")
    for col in ("rx/tx B", "period", "handle, plant inline us", "critical path us",
                "bare UDP echo us", "echo + critical path us", "echo + firmware us",
                "critical / echo", "goal"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        ratio = r["critical_per_echo"]
        ok = ratio is not None and ratio <= r["goal_critical_per_echo"]
        t.add_row(
            f"{r['rx']}/{r['tx']}",
            f"{1e3 / r['rate_hz']:g} ms",
            f"{r['handle_us']:.1f}",
            f"{r['critical_us']:.1f}",
            f"{r['bare_echo_us']:.1f}",
            f"{r['echo_with_critical_path_us']:.1f}",
            f"{r['echo_with_firmware_us']:.1f}",
            f"[{'green' if ok else 'red'}]{ratio:.2f}x[/]" if ratio is not None else "-",
            f"<= {r['goal_critical_per_echo']}x",
        )
    report_console().print(t)
    t = Table(title="plant: us per advance (wall-push hand), same run")
    for col in ("device", "plant", "free-running period us", "advance by it us", "load",
                "advance by 1 ms us", "load at 1 kHz"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in plants:
        load = r["load_at_free_period"]
        t.add_row(
            r["device"],
            r["plant"],
            f"{r['free_period_us']:.1f}",
            f"{r['advance_at_free_period_us']:.1f}",
            f"[{'green' if load < 1.0 else 'red'}]{load:.2f}[/]",
            f"{r['advance_1ms_us']:.1f}",
            f"{r['load_at_1khz']:.3f}",
        )
    report_console().print(t)
    return 0
