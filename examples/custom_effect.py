"""A user-written effect: a magnetic snap point that pulls the tool onto a point when it comes
within a capture radius, and lets go outside it. It subclasses ``host.Effect``, is registered
under a type name, and is named by a TOML scene (``snap_scene.toml``) beside the wall of the
SPBS paper's experiment; the emulated operator pushes the tool through it into the wall.

    python -m das_emulator --port 5005            # another terminal: an emulated SPBS box
    python examples/custom_effect.py --das 127.0.0.1:5005 --duration 5
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from _common import example_arguments, run

import host
from host.rendering.params import Vector, require_finite_vector, require_positive

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class SnapParams:
    """The keys of a ``type = "magnetic-snap"`` table: where, how far it reaches, how stiff."""

    point_m: Vector
    radius_m: float = 0.008
    stiffness_n_per_m: float = 300.0

    def __post_init__(self) -> None:
        require_finite_vector(self, "point_m")
        require_positive(self, "radius_m", "stiffness_n_per_m")


class MagneticSnap(host.Effect):
    """F = -k (x - p) within ``radius_m`` of ``point_m``, zero outside."""

    params_type = SnapParams

    def __init__(self, params: SnapParams, dim: int, name: str = "magnetic-snap") -> None:
        super().__init__(name, dim)
        self.params = params
        self._p = tuple(params.point_m)
        self._k = params.stiffness_n_per_m
        self._r = params.radius_m

    def force(self, x, v, dt):
        d = [xi - pi for xi, pi in zip(x, self._p, strict=True)]
        if math.hypot(*d) > self._r:
            return self._zero
        k = self._k
        return tuple(-k * di for di in d)

    @property
    def stiffness_n_per_m(self) -> float:  # what the stability guard checks
        return self._k


host.register_effect("magnetic-snap", MagneticSnap)


async def main() -> int:
    args = example_arguments(__doc__.splitlines()[0]).parse_args()
    scene = host.load_scene(HERE / "snap_scene.toml", dim=3)
    async with host.connect(args.das, device=args.device, mgmt_port=args.mgmt_port) as dev:
        result = await dev.run(scene, duration_s=args.duration)
    print(
        f"{result.outcome}: {result.cycles} cycles at {result.rate_hz:.0f} Hz over "
        f"{[e.name for e in scene.effects]}, largest force {result.max_force_n:.3f} N"
    )
    return 0 if result.ok else 1


if __name__ == "__main__":
    raise SystemExit(run(main))
