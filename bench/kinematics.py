"""Kinematics cost: microseconds per forward kinematics, per Jacobian and per FK + Jacobian +
torque map for every shipped device, the plain-float path (what the 1 kHz loop calls) beside
the numpy path (tools, tests, the CLI), and a bare ``np.linalg.solve`` of a 3x3 system
measured in the same run as the unit.

Paths per device (``devices.base``):
- FK: ``tip(q)`` (plain) vs ``forward(q)`` (numpy path, all candidates);
- Jacobian: ``jacobian_floats(q)`` where a device has one (SPBS: J = B^-1 A of the SPBS paper
  eq (30)) vs ``tip_jacobian(q)``;
- FK + J + torques: ``joint_torques(q, F)`` (the device's plain-float map, fade-out included)
  vs the base class' numpy map ``J_tip^T F`` with ``condition_number``.

Goal (the SPBS paper's loop at 1 kHz leaves no room for numpy on 3-vectors, docs/design.md,
"Performance"): SPBS
FK + J + torques on the plain-float path within 5x of one bare numpy 3x3 solve.
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from rich.table import Table

from bench.options import add_json_argument, known_device
from bench.timing import calibrate_number, per_call_ns, report_console
from devices import DeviceModel, available_devices, load_device

GOAL_DEVICE = "spbs"
GOAL_RATIO = 5.0
#: interleaved measurement rounds of a full run (one with --quick)
ROUNDS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--device",
        action="append",
        type=known_device,
        metavar="NAME",
        help="only this device, a shipped name or a .toml file (repeatable); default every "
        "shipped device",
    )
    parser.add_argument("--quick", action="store_true", help="short runs (a few seconds)")
    add_json_argument(parser)


def _timer(quick: bool) -> Callable[[Callable[[], object]], float]:
    target_s, repeat = (0.004, 3) if quick else (0.015, 5)

    def us(fn: Callable[[], object]) -> float:
        fn()  # warm up (and fail early)
        return per_call_ns(fn, number=calibrate_number(fn, target_s), repeat=repeat) / 1e3

    return us


def _configurations(device: DeviceModel, n: int = 64) -> list[tuple[float, ...]]:
    """Reproducible, well-conditioned configurations inside the workspace. Each timed call
    takes the next one, so that no per-configuration memo (SPBS keeps the last platform
    frame) makes a repeated call look cheaper than a loop's."""
    qs = device.sample_joints(np.random.default_rng(2010), n)
    return [tuple(float(x) for x in q) for q in qs]


@runtime_checkable
class FloatJacobian(Protocol):
    """A device with a tip Jacobian in plain floats beside its numpy one (what its torque map
    uses each cycle)."""

    def jacobian_floats(self, q: Sequence[float]) -> Sequence[Sequence[float]]: ...


def bare_solve_us(us: Callable[[Callable[[], object]], float]) -> float:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    b = rng.normal(size=3)
    return us(lambda: np.linalg.solve(a, b))


def measure_device(device: DeviceModel, us) -> dict:
    nxt = itertools.cycle(_configurations(device)).__next__
    force = tuple(float(x) for x in np.linspace(1.0, 2.0, device.task_dim))
    plain_j = device.jacobian_floats if isinstance(device, FloatJacobian) else None

    def loop_cycle() -> object:  # what the controller does each cycle: tip, then torques
        q = nxt()
        device.tip(q)
        return device.joint_torques(q, force)

    return {
        "device": device.name,
        "fk_plain_us": us(lambda: device.tip(nxt())),
        "fk_numpy_us": us(lambda: device.forward(nxt())),
        "jacobian_plain_us": None if plain_j is None else us(lambda: plain_j(nxt())),
        "jacobian_numpy_us": us(lambda: device.tip_jacobian(nxt())),
        "torques_plain_us": us(lambda: device.joint_torques(nxt(), force)),
        "torques_numpy_us": us(lambda: DeviceModel.joint_torques(device, nxt(), force)),
        "cycle_plain_us": us(loop_cycle),
    }


def measure(names: list[str], quick: bool) -> tuple[list[dict], float]:
    """Every device and the bare solve, in interleaved rounds (best per figure is kept), so
    that load from other processes on the shared machine hits all figures alike."""
    us = _timer(quick)
    devices = [load_device(name) for name in names]
    solve = [bare_solve_us(us)]
    best: dict[str, dict] = {}
    for _ in range(1 if quick else ROUNDS):
        for device in devices:
            row = measure_device(device, us)
            old = best.setdefault(device.name, row)
            for key, value in row.items():
                if isinstance(value, float) and value < old[key]:
                    old[key] = value
            solve.append(bare_solve_us(us))
    solve_us = min(solve)
    rows = list(best.values())
    for r in rows:
        r["solve_us"] = solve_us
        r["torques_plain_ratio"] = r["torques_plain_us"] / solve_us
    return rows, solve_us


def run(args: argparse.Namespace) -> int:
    names = args.device or available_devices()
    rows, solve_us = measure(names, args.quick)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = Table(
        title=f"kinematics, us per call, plain / numpy path (bare 3x3 solve = {solve_us:.2f} us)"
    )
    table.add_column("device")
    for col in ("FK", "Jacobian", "FK + J + torques"):
        table.add_column(col, justify="right")
    table.add_column("FK+J+tau plain\n/ bare solve", justify="right")
    table.add_column("loop cycle\n(tip + torques)", justify="right")
    for r in rows:
        ratio = r["torques_plain_ratio"]
        cell = f"{ratio:.2f}x"
        if r["device"] == GOAL_DEVICE:
            cell = f"[{'green' if ratio <= GOAL_RATIO else 'red'}]{cell}[/]"
        table.add_row(
            r["device"],
            _pair(r["fk_plain_us"], r["fk_numpy_us"]),
            _pair(r["jacobian_plain_us"], r["jacobian_numpy_us"]),
            _pair(r["torques_plain_us"], r["torques_numpy_us"]),
            cell,
            f"{r['cycle_plain_us']:.2f}",
        )
    console = report_console()
    console.print(table)
    console.print(
        "plain: tip(), jacobian_floats() (- where a device has none), joint_torques(); numpy: "
        "forward(), tip_jacobian(), the base class' J_tip^T F with condition_number(). "
        f"Goal: {GOAL_DEVICE} FK + J + torques (plain) within {GOAL_RATIO:g}x of one bare solve."
    )
    return 0


def _pair(plain: float | None, numpy_path: float) -> str:
    left = "-" if plain is None else f"{plain:.2f}"
    return f"{left} / {numpy_path:.2f}"
