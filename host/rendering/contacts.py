"""Rigid contacts: a plane wall (half-space or thin plate), a sphere and a box, each rendered
through a god-object proxy (Zilles and Salisbury 1995) as a passive spring-damper.

SPBS paper, sections 4.1 and 4.3: the virtual wall is a spring with damping (stiff contact
about 1000 N/m). Planar-environment paper, "Virtual environment simulation": rigid constraints
are a passive spring-damper with predictor-corrector force discretisation (Ellis et al. 1996)
and reset-integrator dry friction (``host.rendering.friction``).

The proxy is a point that stays on the object's surface while the tool is inside: it enters
where the tool's path first crosses the surface (so a tool that jumps past a thin object in one
cycle is still held on the side it came from), then slides without friction to the surface
point nearest the tool (projection onto the tangent plane, then back onto the surface). The
force is

    F = k (proxy - x) - b_eff (v . n) n,   with its normal part clamped to F . n >= 0,

so damping acts only in contact and never pulls the tool into the surface. ``b_eff = b``, plus
``k dt / 2`` with ``predictor_corrector = true``: the spring is evaluated at the position
predicted half a period ahead, ``x + v dt / 2``, the mid-point of the zero-order hold the force
is applied over (ASSUMED reading of Ellis et al.: the paper names the method, not the formula).
The stability guard counts that term as virtual damping.

A tool found inside an object on the first cycle (or after ``reset``) feels nothing from it
until it has come out: no force step when a run starts with the tool where an object is (e.g.
HIPHAD's home (0.1, 0.1, 0.1) m lies inside the shipped wall's half-space), in the spirit of
the box's own rule that leaving a fault never produces a torque step.

Objects are in the scene's frame; boxes are axis-aligned. All three work in 2-D too (a line
wall, a disc, a rectangle): inside, the arithmetic is on unpacked 3-vectors (a 2-D tip is
padded with z = 0 and a 2-D box reaches from z = -inf to +inf), three to four times faster than
loops over tuples on the hot path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from host.rendering.effect import Effect
from host.rendering.errors import ParamError
from host.rendering.friction import ContactFriction, reset_integrator_step
from host.rendering.params import (
    Vector,
    require_finite_vector,
    require_nonnegative,
    require_positive,
)
from host.rendering.vec import unit

#: chord length (as a fraction of the segment) below which a segment only grazes an object
_GRAZE = 1e-9


@dataclass(frozen=True, slots=True)
class PlaneParams:
    """A plane wall: the surface through ``point_m`` with unit ``normal`` facing free space
    (the tool's side). ``thickness_m`` = inf is a half-space; a finite value is a plate of
    that thickness behind the surface, which the proxy keeps the tool from passing through."""

    point_m: Vector  # a point of the surface (m)
    normal: Vector  # outward normal, towards the tool (normalised on use)
    stiffness_n_per_m: float  # k (N/m)
    damping_ns_per_m: float = 0.0  # b, in contact only (N s/m)
    thickness_m: float = math.inf  # plate thickness (m); inf = half-space
    predictor_corrector: bool = False
    friction: ContactFriction | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "point_m")
        require_finite_vector(self, "normal", nonzero=True)
        if len(self.point_m) != len(self.normal):
            raise ParamError("normal", "must have as many components as point_m")
        require_nonnegative(self, "stiffness_n_per_m", "damping_ns_per_m")
        if not self.thickness_m > 0.0:  # inf allowed, NaN refused
            raise ParamError(
                "thickness_m", f"must be > 0 (inf: a half-space), got {self.thickness_m}"
            )


@dataclass(frozen=True, slots=True)
class SphereParams:
    """A solid sphere (a disc in 2-D)."""

    center_m: Vector  # centre (m)
    radius_m: float  # radius (m)
    stiffness_n_per_m: float  # k (N/m)
    damping_ns_per_m: float = 0.0  # b, in contact only (N s/m)
    predictor_corrector: bool = False
    friction: ContactFriction | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "center_m")
        require_positive(self, "radius_m")
        require_nonnegative(self, "stiffness_n_per_m", "damping_ns_per_m")


@dataclass(frozen=True, slots=True)
class BoxParams:
    """A solid axis-aligned box (a rectangle in 2-D) from corner ``min_m`` to ``max_m``."""

    min_m: Vector  # lower corner (m)
    max_m: Vector  # upper corner (m)
    stiffness_n_per_m: float  # k (N/m)
    damping_ns_per_m: float = 0.0  # b, in contact only (N s/m)
    predictor_corrector: bool = False
    friction: ContactFriction | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "min_m", "max_m")
        if len(self.min_m) != len(self.max_m) or not all(
            lo < hi for lo, hi in zip(self.min_m, self.max_m, strict=False)
        ):
            raise ParamError("max_m", f"must exceed min_m on every axis, got {list(self.max_m)}")
        require_nonnegative(self, "stiffness_n_per_m", "damping_ns_per_m")


def _pad3(a: Sequence[float]) -> tuple[float, float, float]:
    return (a[0], a[1], 0.0) if len(a) == 2 else (a[0], a[1], a[2])


class _Contact(Effect):
    """Spring-damper response and surface friction shared by the contacts (3-vectors)."""

    def __init__(self, params, dim: int, name: str) -> None:
        super().__init__(name, dim)
        self.params = params
        self._k = params.stiffness_n_per_m
        self._b = params.damping_ns_per_m
        self._half_k = 0.5 * self._k if params.predictor_corrector else 0.0
        fr = params.friction
        self._friction = (
            None
            if fr is None
            else (
                fr.coulomb_coefficient,
                fr.static_coefficient,
                fr.stiffness_n_per_m,
                fr.damping_ns_per_m,
            )
        )
        self._p3: tuple[float, ...] = (0.0, 0.0, 0.0)  # friction integrator state (tangent)

    def _out(self, f0: float, f1: float, f2: float) -> Vector:
        return (f0, f1) if self.dim == 2 else (f0, f1, f2)

    def _respond(
        self,
        s0: float,
        s1: float,
        s2: float,
        n0: float,
        n1: float,
        n2: float,
        v0: float,
        v1: float,
        v2: float,
        dt: float,
    ) -> Vector:
        """The force for spring force ``s`` and unit normal ``n`` at velocity ``v``: damping
        along n, the normal part clamped to push only, surface friction added."""
        vn = v0 * n0 + v1 * n1 + v2 * n2
        b = self._b + self._half_k * dt if 0.0 < dt < math.inf else self._b
        sn = s0 * n0 + s1 * n1 + s2 * n2
        fn = sn - b * vn
        if fn < 0.0:  # the damper would pull the tool in: the normal force stops at zero
            fn = 0.0
        # tangential part of the spring, plus the (clamped) normal force
        f0 = s0 - sn * n0 + fn * n0
        f1 = s1 - sn * n1 + fn * n1
        f2 = s2 - sn * n2 + fn * n2
        fr = self._friction
        if fr is None:
            return self._out(f0, f1, f2)
        if fn <= 0.0:
            self._p3 = (0.0, 0.0, 0.0)
            return self._out(f0, f1, f2)
        mu_c, mu_s, kt, beta = fr
        p0, p1, p2 = self._p3
        pn = p0 * n0 + p1 * n1 + p2 * n2
        p = (p0 - pn * n0, p1 - pn * n1, p2 - pn * n2)
        vt = (v0 - vn * n0, v1 - vn * n1, v2 - vn * n2)
        self._p3, (t0, t1, t2) = reset_integrator_step(p, vt, dt, mu_c * fn, mu_s * fn, kt, beta)
        return self._out(f0 + t0, f1 + t1, f2 + t2)

    @property
    def stiffness_n_per_m(self) -> float:
        fr = self.params.friction
        return max(self._k, 0.0 if fr is None else fr.sticking_stiffness_n_per_m)

    @property
    def damping_ns_per_m(self) -> float:
        fr = self.params.friction
        return max(self._b, 0.0 if fr is None else fr.damping_ns_per_m)

    def virtual_damping_ns_per_m(self, period_s: float) -> float:
        fr = self.params.friction
        return max(self._b + self._half_k * period_s, 0.0 if fr is None else fr.damping_ns_per_m)


class PlaneWall(_Contact):
    """A plane wall; the proxy is the tool's projection onto the face it entered through."""

    type_name = "plane"
    params_type = PlaneParams

    def __init__(self, params: PlaneParams, dim: int, name: str = "plane") -> None:
        if len(params.point_m) != dim:
            raise ParamError("point_m", f"must have {dim} components for a {dim}-D scene")
        super().__init__(params, dim, name)
        self.normal = unit(params.normal)
        self._n3 = _pad3(self.normal)
        self._offset = sum(p * n for p, n in zip(params.point_m, self.normal, strict=True))
        self._t = params.thickness_m
        self.reset()

    def reset(self) -> None:
        self._side = 0  # 0 free, +1 touching the front face, -1 touching the back face
        self._s_prev: float | None = None  # signed distance on the previous free cycle
        self._p3 = (0.0, 0.0, 0.0)
        self._touch: tuple[Sequence[float], float] | None = None  # (tool, depth) in contact

    @property
    def proxy(self) -> Vector | None:
        """The proxy (m) on the surface, None out of contact."""
        if self._touch is None:
            return None
        x, depth = self._touch
        sign = 1.0 if self._side == 1 else -1.0
        return tuple(xi + sign * depth * ni for xi, ni in zip(x, self.normal, strict=True))

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        n0, n1, n2 = self._n3
        if self.dim == 3:
            x0, x1, x2 = x
            v0, v1, v2 = v
        else:
            (x0, x1), x2 = x, 0.0
            (v0, v1), v2 = v, 0.0
        s = x0 * n0 + x1 * n1 + x2 * n2 - self._offset
        if s != s:  # NaN position: no force, state kept
            return self._zero
        side = self._side
        if side == 0:
            prev = self._s_prev
            self._s_prev = s
            if s >= 0.0:
                return self._zero
            t = self._t
            if prev is None:  # first cycle inside: nothing until the tool comes out
                return self._zero
            if prev >= 0.0:  # crossed, or jumped right through, the front face
                side = 1
            elif prev <= -t < s:  # came in through the back face of a plate
                side = -1
            else:
                return self._zero
            self._side = side
        if side == 1:
            depth = -s
        else:
            depth = s + self._t
            n0, n1, n2 = -n0, -n1, -n2
        if depth <= 0.0:
            self._side, self._s_prev, self._p3, self._touch = 0, s, (0.0, 0.0, 0.0), None
            return self._zero
        self._touch = (x, depth)
        kd = self._k * depth
        return self._respond(kd * n0, kd * n1, kd * n2, n0, n1, n2, v0, v1, v2, dt)


_P3 = tuple[float, float, float]


class _ProxyContact(_Contact):
    """God-object proxy for a convex solid; subclasses give the geometry (3-vectors)."""

    def reset(self) -> None:
        self._proxy: _P3 | None = None
        self._normal: _P3 = (0.0, 0.0, 1.0)
        self._prev: _P3 | None = None
        self._p3 = (0.0, 0.0, 0.0)

    @property
    def proxy(self) -> Vector | None:
        """The proxy (m) on the surface, None out of contact."""
        p = self._proxy
        return None if p is None else p[: self.dim]

    # geometry, in subclasses ------------------------------------------------------------
    def _inside(self, x: _P3) -> bool:  # strictly inside
        raise NotImplementedError

    def _chord_start(self, a: _P3, b: _P3) -> float | None:
        """Segment parameter in [0, 1] where a->b enters the interior, None if it misses."""
        raise NotImplementedError

    def _nearest(self, x: _P3) -> tuple[_P3, _P3]:
        """Nearest surface point and outward normal for a point on (or inside) the surface."""
        raise NotImplementedError

    def _project(self, p: _P3, n_old: _P3) -> tuple[_P3, _P3]:
        """Nearest surface point and outward normal for a point outside or on the surface."""
        raise NotImplementedError

    # ------------------------------------------------------------------------------------
    def _release(self, x: _P3) -> Vector:
        self._proxy, self._prev, self._p3 = None, x, (0.0, 0.0, 0.0)
        return self._zero

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        if self.dim == 3:
            x0, x1, x2 = x
            v0, v1, v2 = v
        else:
            (x0, x1), x2 = x, 0.0
            (v0, v1), v2 = v, 0.0
        if not math.isfinite(x0 + x1 + x2):
            return self._zero
        tool = (x0, x1, x2)
        proxy = self._proxy
        if proxy is None:
            prev = self._prev
            self._prev = tool
            # contact starts where the path from outside first crosses the surface; a tool
            # that was inside on the first cycle feels nothing until it has come out
            if prev is None or self._inside(prev):
                return self._zero
            t0 = self._chord_start(prev, tool)
            if t0 is None:
                return self._zero
            a0, a1, a2 = prev
            proxy, n = self._nearest(
                (a0 + t0 * (x0 - a0), a1 + t0 * (x1 - a1), a2 + t0 * (x2 - a2))
            )
        else:
            n = self._normal
        # slide the proxy towards the tool on the surface
        n0, n1, n2 = n
        p0, p1, p2 = proxy
        dn = (x0 - p0) * n0 + (x1 - p1) * n1 + (x2 - p2) * n2
        if dn >= 0.0:
            return self._release(tool)
        proxy, n = self._project((x0 - dn * n0, x1 - dn * n1, x2 - dn * n2), n)
        n0, n1, n2 = n
        p0, p1, p2 = proxy
        dn = (x0 - p0) * n0 + (x1 - p1) * n1 + (x2 - p2) * n2
        if dn >= 0.0 or (not self._inside(tool) and self._chord_start(proxy, tool) is None):
            return self._release(tool)
        self._proxy, self._normal = proxy, n
        k = self._k
        return self._respond(
            k * (p0 - x0), k * (p1 - x1), k * (p2 - x2), n0, n1, n2, v0, v1, v2, dt
        )


class SphereContact(_ProxyContact):
    """A solid sphere (disc in 2-D) behind a proxy."""

    type_name = "sphere"
    params_type = SphereParams

    def __init__(self, params: SphereParams, dim: int, name: str = "sphere") -> None:
        if len(params.center_m) != dim:
            raise ParamError("center_m", f"must have {dim} components for a {dim}-D scene")
        super().__init__(params, dim, name)
        self._c = _pad3(params.center_m)
        self._r = params.radius_m
        self.reset()

    def _inside(self, x: _P3) -> bool:
        c0, c1, c2 = self._c
        d0, d1, d2 = x[0] - c0, x[1] - c1, x[2] - c2
        return d0 * d0 + d1 * d1 + d2 * d2 < self._r * self._r

    def _chord_start(self, a: _P3, b: _P3) -> float | None:
        c0, c1, c2 = self._c
        a0, a1, a2 = a
        d0, d1, d2 = b[0] - a0, b[1] - a1, b[2] - a2
        f0, f1, f2 = a0 - c0, a1 - c1, a2 - c2
        aa = d0 * d0 + d1 * d1 + d2 * d2
        if aa == 0.0:
            return None
        bb = 2.0 * (f0 * d0 + f1 * d1 + f2 * d2)
        cc = f0 * f0 + f1 * f1 + f2 * f2 - self._r * self._r
        disc = bb * bb - 4.0 * aa * cc
        if disc <= 0.0:
            return None
        root = math.sqrt(disc)
        lo = max((-bb - root) / (2.0 * aa), 0.0)
        hi = min((-bb + root) / (2.0 * aa), 1.0)
        return lo if hi - lo > _GRAZE else None

    def _on_surface(self, p: _P3, n_old: _P3) -> tuple[_P3, _P3]:
        c0, c1, c2 = self._c
        d0, d1, d2 = p[0] - c0, p[1] - c1, p[2] - c2
        size = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        n = n_old if size == 0.0 else (d0 / size, d1 / size, d2 / size)
        r = self._r
        return (c0 + r * n[0], c1 + r * n[1], c2 + r * n[2]), n

    def _nearest(self, x: _P3) -> tuple[_P3, _P3]:
        return self._on_surface(x, (0.0, 1.0, 0.0) if self.dim == 2 else (0.0, 0.0, 1.0))

    def _project(self, p: _P3, n_old: _P3) -> tuple[_P3, _P3]:
        return self._on_surface(p, n_old)


class BoxContact(_ProxyContact):
    """A solid axis-aligned box (rectangle in 2-D) behind a proxy; past an edge the proxy's
    normal turns round the edge (a rounded edge of zero radius)."""

    type_name = "box"
    params_type = BoxParams

    def __init__(self, params: BoxParams, dim: int, name: str = "box") -> None:
        if len(params.min_m) != dim:
            raise ParamError("min_m", f"must have {dim} components for a {dim}-D scene")
        super().__init__(params, dim, name)
        if dim == 2:
            self._lo: tuple[float, ...] = (params.min_m[0], params.min_m[1], -math.inf)
            self._hi: tuple[float, ...] = (params.max_m[0], params.max_m[1], math.inf)
        else:
            self._lo, self._hi = tuple(params.min_m), tuple(params.max_m)
        self.reset()

    def _inside(self, x: _P3) -> bool:
        lo, hi = self._lo, self._hi
        return lo[0] < x[0] < hi[0] and lo[1] < x[1] < hi[1] and lo[2] < x[2] < hi[2]

    def _chord_start(self, a: _P3, b: _P3) -> float | None:
        t0, t1 = 0.0, 1.0
        for ai, bi, lo, hi in zip(a, b, self._lo, self._hi, strict=True):
            d = bi - ai
            if d == 0.0:
                if not lo < ai < hi:
                    return None
                continue
            ta, tb = (lo - ai) / d, (hi - ai) / d
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
        return t0 if t1 - t0 > _GRAZE else None

    def _nearest(self, x: _P3) -> tuple[_P3, _P3]:
        best, axis, sign = math.inf, 0, 1.0
        for i, (xi, lo, hi) in enumerate(zip(x, self._lo, self._hi, strict=True)):
            if xi - lo < best:
                best, axis, sign = xi - lo, i, -1.0
            if hi - xi < best:
                best, axis, sign = hi - xi, i, 1.0
        q = list(x)
        q[axis] = self._hi[axis] if sign > 0 else self._lo[axis]
        n = [0.0, 0.0, 0.0]
        n[axis] = sign
        return (q[0], q[1], q[2]), (n[0], n[1], n[2])

    def _project(self, p: _P3, n_old: _P3) -> tuple[_P3, _P3]:
        (l0, l1, l2), (h0, h1, h2) = self._lo, self._hi
        p0, p1, p2 = p
        q0 = l0 if p0 < l0 else h0 if p0 > h0 else p0
        q1 = l1 if p1 < l1 else h1 if p1 > h1 else p1
        q2 = l2 if p2 < l2 else h2 if p2 > h2 else p2
        d0, d1, d2 = p0 - q0, p1 - q1, p2 - q2
        size = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if size <= 1e-15:
            return (q0, q1, q2), n_old
        return (q0, q1, q2), (d0 / size, d1 / size, d2 / size)
