"""Set-up helpers for 2- and 3-vectors as plain-float tuples (unit normals, tangent bases).

The per-cycle code inlines its arithmetic instead: on 3-vectors plain floats beat numpy by a
wide margin, and unpacked arithmetic beats loops over tuples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from host.rendering.errors import SceneError
from host.rendering.params import Vector


def unit(a: Sequence[float]) -> Vector:
    """``a / |a|``; raises ZeroDivisionError for the zero vector."""
    n = math.sqrt(sum(x * x for x in a))
    if not n > 0.0:
        raise ZeroDivisionError("zero vector has no direction")
    return tuple(x / n for x in a)


def tangent_basis(n: Sequence[float]) -> tuple[Vector, ...]:
    """Unit vectors orthogonal to the unit normal ``n`` and to each other (1 in 2-D, 2 in
    3-D), built deterministically (same normal, same basis)."""
    if len(n) == 2:
        return ((-n[1], n[0]),)
    nx, ny, nz = n
    # the coordinate axis least aligned with n, made orthogonal to it
    ax = min(range(3), key=lambda i: abs(n[i]))
    e = [0.0, 0.0, 0.0]
    e[ax] = 1.0
    d = e[0] * nx + e[1] * ny + e[2] * nz
    t1 = unit((e[0] - d * nx, e[1] - d * ny, e[2] - d * nz))
    t2 = (ny * t1[2] - nz * t1[1], nz * t1[0] - nx * t1[2], nx * t1[1] - ny * t1[0])
    return (t1, t2)


def saturate(force: Sequence[float], max_norm: float) -> tuple[float, ...]:
    """``force`` scaled by one factor so that its norm is at most ``max_norm`` (N): its
    direction is kept. A force with a NaN or infinite component becomes zero.
    ``max_norm`` may be inf (no limit); it must be > 0."""
    if not max_norm > 0.0:
        raise SceneError(f"max_norm must be > 0 N, got {max_norm!r}")
    size = math.hypot(*force)
    if not size < math.inf:  # NaN or inf somewhere
        return (0.0,) * len(force)
    if size <= max_norm:
        return tuple(force)
    scale = max_norm / size
    return tuple(c * scale for c in force)
