"""Low-level motion control of one parachute inside its Voronoi cell (report §III-D, eqs 7–10,
Fig 1; gains §IV-F, eqs 22–23; original code ``voronoi_cell_centroid.m`` and
``low_level_control_chute.m``, code notes §2.9, §2.10).

Pure functions on numpy arrays and shapely geometries; lengths in m, times in s, angles in rad.

Weighted Voronoi centroid (eq. 8)
---------------------------------
With φ the density of N(g, σ² I) centred on the agent's goal g (the high-level target; the
report's Σ = 1e3 I, i.e. σ ≈ 31.6 m),

    M = ∫_V φ(q) dq,    C = (1 / M) ∫_V φ(q) q dq.

Closed form. In units of σ about g, the divergence theorem turns both integrals into sums over
the edges of the polygon (any polygon: convex or not, with holes, several parts). For an edge
at signed distance d from g (d > 0: g on the inner side of its line), spanning s0..s1 along it
from the foot of the perpendicular, with h = |d| and the outward normal n,

    M = w - Σ sign(d) W(h, s0, s1),     W = T(h, s1/h) - T(h, s0/h)
      = (h / 2π) ∫_s0^s1 exp(-(h² + s²)/2) / (h² + s²) ds     (Owen's T; the flux of the
        field -(q - g) e^{-|q - g|²/2} / (2π |q - g|²), whose divergence is φ),
    C - g = -σ Σ n pdf(h) (Φ(s1) - Φ(s0)) / M,

w the winding number of the boundary about g (1 inside, 0 outside, the angle fraction on the
boundary). Each edge is split at its foot into pieces lo..hi with 0 ≤ lo (the part s ≤ 0
mirrored), and every piece is computed scaled by exp(r0²/2), r0² = h² + lo² its squared
distance to g, so nothing underflows however far the goal is: pieces with r0 ≥ 4 by a 24-point
Gauss-Legendre rule on the integral above (its poles ±ih are then far from the interval; the
interval is cut where the integrand has fallen by e⁻³⁶; relative error ≤ 2e-14), nearer ones
with Owen's T (scipy), in the form T(h, a) + T(ah, 1/a) = (Φ(h) Q(ah) + Φ(ah) Q(h)) / 2 where
it cancels less; the moments with erfcx. The weights exp(-r0²/2) are then taken relative to
the nearest piece (when g is outside), their exponents computed as |q|² - 2 q·g with q relative
to the vertex nearest to g (digits stay: exact 0 at that vertex), so a goal 10 km or 2e5 σ away
works like a near one. Pieces below e⁻⁵⁰ of the nearest are only bounded. Cost: 0.15–0.2 ms
for a 64-gon, whatever the goal distance (the quadrature: 3 to 80 ms).

When it is used. The closed form carries no discretization error but can lose digits to
cancellation: M = 1 - Σ when the cell is tiny compared with σ around its goal, or front and
back edges nearly cancelling for a sliver seen edge-on. So it comes with an a-posteriori bound
on its rounding error: every term at 1e-13 relative (the measured accuracy of the pieces is
2e-14), the exponents of the weights at their rounding error (8 eps (|q|₁ (2 |g|₁ + |q|₁) + 1),
propagated through ∂C/∂(log weight) per edge), and the dropped pieces at their bound. It is
used when the bound on the error of C is below 1e-3 · ``rtol`` · the cell's bounding-box
diagonal (and the mass is positive and finite), which holds for cells like the avoidance's with
goals out to 10 km and more; otherwise, and for geometries that are not valid polygons, the
quadrature below.

Fallback quadrature. The cell is triangulated exactly (a fan from the point of the cell nearest
to g, so the peak of φ sits on a triangle vertex; constrained Delaunay if the cell is not
convex) and integrated with the 7-point degree-5 Gauss rule on triangles (Radon 1948; the
Strang–Fix / Dunavant degree-5 rule). Adaptive refinement by midpoint subdivision: each
triangle is compared with its four children; the change of C that this makes,
``|ΔS - C ΔM| / (M - ΔM)`` (exact, not linearized, so a triangle holding nearly all the mass is
judged right), is its error indicator. A triangle over which log φ may vary by more than 8 is
"steep": both of its estimates can miss a thin layer of mass, so its indicator also counts a
bound on its contribution, area times the maximum of φ over it. Triangles are split (Dörfler
marking, half of the total) until the indicators sum below ``rtol`` times the diagonal of the
cell's bounding box. Weights are in log space, ``log φ(q) = -(|q|² - 2 qᵀg) / (2σ²)`` in
coordinates centred on the cell, minus their largest value; for a far goal the part of the cell
where φ is below e⁻⁴⁰ times its peak is dropped first (a half-plane cut, exact to that factor).
It costs milliseconds (up to ~80 ms for a round cell with its goal a few hundred metres away).

Linear model (eqs 7, 22)
------------------------
    u = -k_p (p - C),   0 < k_p ≤ 1/dt,   u <- u min(1, v_max / |u|).

With k_p dt ≤ 1 and the norm bound, one step moves p along the segment [p, C] by at most
min(|C - p|, v_max dt): it never overshoots C and never moves further than s_i = v_max dt, the
margin of the cell (report §IV-D). By convexity the step stays in any convex cell containing p
and C.

Vertical brake (eq. 9)
----------------------
The report writes velocities positive up: v̄_z = -v_open < 0 is the open-sail sink velocity,
v_z,min = -v_min the slowest allowed descent, and v_z ≥ 0 the controllable part added to v̄_z:

    k_pz = -v̄_z / R_sv,   u_tmp = -v̄_z - k_pz (z - z_min),   v_z = min(u_tmp, v_z,min - v̄_z).

The plant takes a brake command b, a reduction of the sink rate in m/s (sink rate v_open - b),
clipped to [0, v_open - v_min]. In those terms eq. (9) is

    b = clip(v_open (1 - (z - z_min) / R_sv), 0, v_open - v_min):

no brake when z - z_min ≥ R_sv, linear in between, and the full brake (sink rate v_min) from
z - z_min ≤ R_sv v_min / v_open down to (and below) z_min. The landing brake (original
``ground_th``) sets b = v_open - v_min below ``brake_altitude_m``.

Unicycle model (eqs 10, 23) and the truncated ice-cream cone (Fig 1)
--------------------------------------------------------------------
For the pose (x, θ), h = (cos θ, sin θ), n = (-sin θ, cos θ) and the goal y,

    v = k_v max(0, hᵀ(y - x))  clipped to [0, v_max],
    ω = k_ω atan2(nᵀ(y - x), hᵀ(y - x)),   |ω| ≤ k_ω π = ω_max for k_ω = ω_max / π (eq. 23).

Under this law with y fixed, the motion stays in the truncated ice-cream cone (İşleyen,
van de Wouw, Arslan, arXiv 2209.12648): with w = x + h hᵀ(y - x) the projection of y on the
heading line,

    cone = conv{x, y, w} ∪ B(y, |y - w|)    if hᵀ(y - x) > 0,
    cone = B(y, |y - x|)                    otherwise (the goal is behind: turn in place first).

The discs are circumscribed polygons (the true disc lies inside them), oriented so that one edge
is tangent at w (resp. at x). :func:`unicycle_command` pulls the goal back along the segment,
g = x + λ (y - x), until the cone fits the cell. The cone of g is the cone of y scaled by λ about
x (its support in a direction a is aᵀx + λ (h_C(a) - aᵀx), h_C the support of the λ = 1 cone),
so for a convex cell {q : a_kᵀq ≤ b_k} (unit outward normals, one per edge) it fits iff
λ (h_C(a_k) - a_kᵀx) ≤ b_k - a_kᵀx for every k, and the largest fitting λ is in closed form:

    λ* = min(1, min over k with h_C(a_k) > a_kᵀx of (b_k - a_kᵀx) / (h_C(a_k) - a_kᵀx)),

h_C taken over x and the vertices of the cone's disc polygon (their hull holds the cone), with
a margin of 2e-10 m for the buffers of degenerate cones. No shapely containment test is needed
(about 0.13 ms per command in all, against ~2 ms for the bisection with its ~18 tests). A cell
that is not convex (or not a plain polygon) falls back on bisection on λ ∈ [0, 1] with shapely
containment tests, to ``tol_m``. The pull-back leaves ω unchanged and only lowers v.

Minimum forward speed (issue 15; the report's future work)
----------------------------------------------------------
A parafoil cannot stop: its speed stays in [v_min, v_max] with v_min > 0. The cone above then
no longer holds (it assumes the unicycle slows down onto its goal), and turning in place is not
available. With ``v_min`` > 0 (the onboard model's ``v_min_mps``), :func:`unicycle_command`
predicts what the plant does with the command held over the step and keeps a way out after it:

    prediction = arc(x, θ, v, ω, dt) ∪ D(e + s r n_e, r),   r = v_min / ω_max,

the arc the held (v, ω) traces over dt (exact for the kinematic unicycle; sampled, padded by the
sagitta of its chords) and the disc of the tightest loiter circle at its end e (tangent to the
end heading, on the side s of the turn, either side when ω = 0). If the prediction lies in the
cell, the agent can always keep circling inside the cell after this step: the cell of the next
step holds that disc when the neighbours do not come closer (the per-step argument of the cone).
Candidates, the first that fits: the law (10) toward the goal with v clipped to [v_min, v_max],
then the same ω at speeds geometric down to v_min (``SPEED_LEVELS``); then loitering at once,
(v_min, ±ω_max) on the circle through x tangent to the heading (its disc is the whole
prediction), on the goal's side first. A disc fits a convex cell {aᵀq ≤ b} iff aᵀc + r ≤ b on
every edge (exact, no polygon); other cells use shapely with circumscribed polygons.

At the goal the law turns the agent back whenever it passes, at ≥ v_min: it loiters round the
goal on circles that fit the cell. When nothing fits (the cell is smaller than the loiter
circle), ``fitted`` is False and the command is the loiter with the most room; the avoidance
then falls back on its emergency rule (:mod:`controllers.avoidance`).

Differences from the original code
----------------------------------
* Centroid (code notes §4, bug 17): the original used one point per triangle of a PDE-toolbox
  mesh, so the result depended on the mesh density; here the exact closed form (or an adaptive
  Gauss rule converging to a stated tolerance); log-space weights make the high level's 1000 m
  target clip unnecessary as an underflow guard.
* Linear speed (bug 11): the original clipped each axis to ±v_max, so the speed reached
  v_max √2 = 18.4 m/s > s_i = 13 m per step; here the norm is bounded.
* Cone fitting: the original moved the goal with a step rule ``min(δ, dy - δ)`` (δ the goal's
  distance to the cell boundary), capped at 10000 iterations and then raised an error, and did not
  handle a cone that degenerates to a segment; here the exact largest λ for a convex cell
  (bisection with at most ``max_iter`` checks otherwise), and when the agent is on or outside the
  boundary, or nothing fits, it turns in place toward the goal (v = 0), which keeps the body
  where it is.
* The discs of the cone are circumscribed polygons: a polygon inscribed in the circle (such as
  the original's ``circle.m`` 62-gon) is overhung by the true disc.

Guarantee and its limits: the cone bounds the continuous closed loop with the goal fixed and
the law re-evaluated continuously. A co-simulation that holds (v, ω) over a long communication
step, or wind and actuator noise, are not covered (the Voronoi margins of §IV-D are for those).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import NamedTuple

import numpy as np
import shapely
from scipy.special import erf, erfcx, ndtr, owens_t
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

__all__ = [
    "UnicycleCommand",
    "closest_point",
    "held_arc",
    "ice_cream_cone",
    "loiter_radius",
    "linear_velocity",
    "unicycle_command",
    "unicycle_commands",
    "LazyCones",
    "vertical_brake",
    "weighted_centroid",
    "weighted_centroids",
]

# ---------------------------------------------------------------------------------------------
# weighted centroid (eq. 8)

_S15 = math.sqrt(15.0)
# 7-point degree-5 rule on the triangle: barycentric coordinates (7, 3) and weights summing to 1
_A1, _B1 = (9.0 - 2.0 * _S15) / 21.0, (6.0 + _S15) / 21.0
_A2, _B2 = (9.0 + 2.0 * _S15) / 21.0, (6.0 - _S15) / 21.0
_GAUSS_BARY = np.array(
    [
        [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
        [_A1, _B1, _B1],
        [_B1, _A1, _B1],
        [_B1, _B1, _A1],
        [_A2, _B2, _B2],
        [_B2, _A2, _B2],
        [_B2, _B2, _A2],
    ]
)
_GAUSS_W = np.array([9.0 / 40.0] + [(155.0 + _S15) / 1200.0] * 3 + [(155.0 - _S15) / 1200.0] * 3)

_MAX_PASSES = 64
_MAX_TRIANGLES = 100_000
#: a triangle is "steep" if log φ may vary by more than this over it
_MAX_LOG_RANGE = 8.0
#: the part of the cell where φ is below exp(-_CLIP_LOG) times its peak is dropped
_CLIP_LOG = 40.0


def _as_xy(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{name} must have shape (2,), not {arr.shape}")
    if not (math.isfinite(arr[0]) and math.isfinite(arr[1])):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _positive(name: str, value: float, allow_inf: bool = False) -> float:
    value = float(value)
    if not value > 0 or (math.isinf(value) and not allow_inf):
        what = "> 0 (inf allowed)" if allow_inf else "> 0 and finite"
        raise ValueError(f"{name} must be {what}, got {value}")
    return value


def _triangles(cell: BaseGeometry, anchor: np.ndarray) -> np.ndarray:
    """Exact triangulation (T, 3, 2) of a cell with positive area: a fan from ``anchor`` (a point
    of the closed cell) when the cell is a convex polygon, constrained Delaunay otherwise."""
    convex = (
        isinstance(cell, Polygon)
        and not cell.interiors
        and cell.convex_hull.area - cell.area <= 1e-9 * cell.area
    )
    if convex:
        ring = np.asarray(cell.exterior.coords)[:-1]
        a, b = ring, np.roll(ring, -1, axis=0)
        tris = np.stack([np.broadcast_to(anchor, a.shape), a, b], axis=1)
    else:
        parts = shapely.get_parts(shapely.constrained_delaunay_triangles(cell))
        tris = np.stack([np.asarray(t.exterior.coords)[:3] for t in parts])
    area = _areas(tris)
    return tris[area > 1e-14 * max(cell.area, 1e-300)]


def _areas(tris: np.ndarray) -> np.ndarray:
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _split(tris: np.ndarray) -> np.ndarray:
    """Midpoint subdivision: (T, 3, 2) -> (T, 4, 3, 2)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    return np.stack(
        [
            np.stack([a, ab, ca], axis=1),
            np.stack([ab, b, bc], axis=1),
            np.stack([ca, bc, c], axis=1),
            np.stack([ab, bc, ca], axis=1),
        ],
        axis=1,
    )


def _rule(tris: np.ndarray, g: np.ndarray, inv_2s2: float):
    """Gauss points (T, 7, 2), log-weights (T, 7) without the area, areas (T,)."""
    pts = np.einsum("kj,tjd->tkd", _GAUSS_BARY, tris)
    logw = -(np.einsum("tkd,tkd->tk", pts, pts) - 2.0 * pts @ g) * inv_2s2
    return pts, logw, _areas(tris)


def _moments(pts, logw, area, shift):
    """Mass (T,) and first moment (T, 2) of each triangle, weights exp(logw - shift)."""
    w = np.exp(logw - shift) * _GAUSS_W * area[:, None]
    return w.sum(axis=1), np.einsum("tk,tkd->td", w, pts)


def _truncated_normal_mean(a: float, b: float) -> float:
    """Mean of the standard normal truncated to [a, b], a < b, without underflow in the tails."""
    if b <= 0.0:
        return -_truncated_normal_mean(-b, -a)
    if a < 0.0:  # the interval holds the mode: no cancellation
        num = math.exp(-0.5 * a * a) - math.exp(-0.5 * b * b)
        return num / (math.sqrt(2.0 * math.pi) * (float(ndtr(b)) - float(ndtr(a))))
    # 0 <= a < b: factor exp(-a²/2) out of both tails, Q(x) = erfcx(x/√2) exp(-x²/2) / 2
    decay = math.exp(-0.5 * (b - a) * (b + a))
    num = (1.0 - decay) / math.sqrt(2.0 * math.pi)
    den = 0.5 * (float(erfcx(a / math.sqrt(2.0))) - float(erfcx(b / math.sqrt(2.0))) * decay)
    return num / den


def _segment_centroid(a: np.ndarray, b: np.ndarray, goal: np.ndarray, sigma: float) -> np.ndarray:
    """Weighted centroid of the segment [a, b] (a zero-area cell): the truncated-normal mean of
    the goal's projection on the segment."""
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    t_g = float(u @ (goal - a))
    t = t_g + sigma * _truncated_normal_mean(-t_g / sigma, (length - t_g) / sigma)
    return a + min(max(t, 0.0), length) * u


def _clip_far_side(cell, anchor, goal, d_min, sigma, size):
    """The cell without the part where log φ is more than _CLIP_LOG below its peak (at the
    anchor, at distance d_min from the goal): with u the direction from the anchor to the goal,
    every q with uᵀ(anchor - q) ≥ δ has |q - g| ≥ d_min + δ, i.e. log φ lower by ≥ _CLIP_LOG for
    δ = sqrt(d_min² + 2 _CLIP_LOG σ²) - d_min. Only a far goal (δ < cell size) clips."""
    two_k_s2 = 2.0 * _CLIP_LOG * sigma * sigma
    delta = two_k_s2 / (d_min + math.sqrt(d_min * d_min + two_k_s2))
    if delta >= size:
        return cell
    u = (goal - anchor) / d_min
    t = np.array([-u[1], u[0]])
    base = anchor - delta * u
    span = 2.0 * size
    keep = Polygon([base - span * t, base + span * t, base + span * (t + u), base + span * (u - t)])
    return cell.intersection(keep)


# closed form (divergence theorem): constants

#: Gauss-Legendre rule on [0, 1] for the edge integrals of far pieces
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W
#: an edge integral is truncated where its integrand has fallen by exp(-_GL_TAIL)
_GL_TAIL = 36.0
#: pieces nearer than this to the goal (in σ) use Owen's T, further ones Gauss-Legendre
_NEAR = 4.0
#: pieces whose weight is below exp(-_DROP_LOG) times the largest one are only bounded
_DROP_LOG = 50.0
#: relative error of one term (Owen's T, erfcx, the 24-point rule: measured <= 2e-14)
_TERM_RTOL = 1e-13
_EPS = float(np.finfo(float).eps)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)


def _rings(cell: BaseGeometry) -> list[np.ndarray] | None:
    """Closed rings of a valid Polygon or MultiPolygon, exteriors counter-clockwise and holes
    clockwise; None for other geometries."""
    if isinstance(cell, Polygon):
        parts = [cell]
    elif isinstance(cell, shapely.MultiPolygon):
        parts = list(cell.geoms)
    else:
        return None
    if not cell.is_valid:
        return None
    rings = []
    for part in parts:
        if not part.interiors:
            coords = [shapely.get_coordinates(part)]
        else:
            coords = [np.asarray(r.coords) for r in (part.exterior, *part.interiors)]
        for k, ring in enumerate(coords):
            x, y = ring[:, 0], ring[:, 1]
            ccw = float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])) > 0.0
            rings.append(ring if ccw == (k == 0) else ring[::-1])
    return rings


#: rows of the Gauss-Legendre rule evaluated together (its (rows, 24) temporaries stay in cache)
_FAR_ROWS = 1024


def _far_pieces(h, lo, span, bounds=None):
    """exp(r0²/2) ∫_lo^(lo+span) h exp(-(h²+s²)/2) / (2π (h²+s²)) ds with r0² = h² + lo², lo >= 0,
    by the 24-point Gauss-Legendre rule on [lo, lo + min(span, t_max)], beyond which the integrand
    is below exp(-_GL_TAIL) times its value at lo. Accurate to 2e-14 when r0 >= _NEAR: the poles
    s = ±ih are then far from the interval compared with its length.

    ``bounds`` (K + 1,): the pieces of K cells, cell k's in rows bounds[k]:bounds[k + 1]; the
    rule's sums are then taken cell by cell (one matrix-vector product each, as for one cell
    alone: the product's rounding depends on the matrix it is part of), over groups of whole
    cells of about _FAR_ROWS rows (the same numbers, faster than all rows at once)."""
    if bounds is None:
        return _far_rule(h, lo, span, np.array([0, len(h)]))
    out = np.empty(len(h))
    cuts = bounds.tolist()
    first = 0  # index in cuts of the group's first cell
    while first < len(cuts) - 1:
        last = max(first + 1, int(np.searchsorted(bounds, cuts[first] + _FAR_ROWS, "right")) - 1)
        a, b = cuts[first], cuts[last]
        out[a:b] = _far_rule(h[a:b], lo[a:b], span[a:b], bounds[first : last + 1] - a)
        first = last
    return out


def _far_rule(h, lo, span, bounds):
    """:func:`_far_pieces` of the cells of ``bounds`` (their rows, from 0), all at once."""
    span = np.minimum(span, 2.0 * _GL_TAIL / (lo + np.sqrt(lo * lo + 2.0 * _GL_TAIL)))
    t = np.multiply.outer(span, _GL_X)
    s = t + lo[:, None]
    f = np.exp(-t * (s - 0.5 * t)) / (s * s + (h * h)[:, None])
    rule = np.empty(len(f))
    for a, b in pairwise(bounds.tolist()):
        if b > a:
            rule[a:b] = f[a:b] @ _GL_W
    return (h * span / (2.0 * math.pi)) * rule


def _near_pieces(h, lo, hi):
    """The same integral (times exp(-r0²/2), unscaled) for r0 < _NEAR, with Owen's T, and the
    magnitude of the terms that were added (for the rounding error):

        W = T(h, hi/h) - T(h, lo/h)                                            if lo <= h,
        W = -erf(h/√2) (Q(lo) - Q(hi)) / 2 + T(lo, h/lo) - T(hi, h/hi)          otherwise,

    the second from T(h, a) + T(ah, 1/a) = (Φ(h) Q(ah) + Φ(ah) Q(h)) / 2 (h, a > 0): each form
    cancels least where it is used."""
    pos = h > 0.0
    hs = np.where(pos, h, 1.0)
    direct = lo <= hs  # then T(h, hi/h) - T(h, lo/h), otherwise lo > h > 0 and hi > h
    t_hi = owens_t(np.where(direct, hs, hi), np.where(direct, hi / hs, hs / hi))
    t_lo = owens_t(
        np.where(direct, hs, lo), np.where(direct, lo / hs, hs / np.where(direct, 1.0, lo))
    )
    q_diff = np.where(direct, 0.0, 0.5 * erf(hs * _INV_SQRT_2) * (ndtr(-lo) - ndtr(-hi)))
    w = np.where(direct, t_hi - t_lo, t_lo - t_hi - q_diff)
    mag = np.abs(t_hi) + np.abs(t_lo) + np.abs(q_diff)
    return np.where(pos, w, 0.0), np.where(pos, mag, 0.0)


def _closed_form(rings: list[np.ndarray], goal: np.ndarray, sigma: float, tol: float):
    """Weighted centroid of a polygon by the divergence theorem, or None when its rounding error
    bound exceeds ``tol`` (m) or the mass underflows (module docstring); one cell of
    :func:`_closed_forms`."""
    a = rings[0][:-1] if len(rings) == 1 else np.concatenate([r[:-1] for r in rings])
    b = rings[0][1:] if len(rings) == 1 else np.concatenate([r[1:] for r in rings])
    out = _closed_forms(a, b, np.array([len(a)]), np.asarray(goal, float)[None, :], sigma,
                        np.array([tol]))  # fmt: skip
    return None if np.isnan(out[0, 0]) else out[0]


def _first_minimum(values: np.ndarray, cell: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(K,) the index of the first smallest value of every cell (np.argmin's, cell by cell);
    ``cell`` (E,) nondecreasing, every cell non-empty, ``starts`` (K,) where each begins."""
    low = np.minimum.reduceat(values, starts)
    hits = np.flatnonzero(values == low[cell])
    return hits[np.searchsorted(cell[hits], np.arange(len(starts)))]


def _closed_forms(a: np.ndarray, b: np.ndarray, counts: np.ndarray, goals: np.ndarray,
                  sigma: float, tols: np.ndarray) -> np.ndarray:  # fmt: skip
    """Weighted centroids of K polygons at once by the divergence theorem (module docstring):
    (K, 2), a row of NaN where the rounding error bound exceeds ``tols`` (K,) m or the mass
    underflows (the caller falls back on the quadrature).

    a, b : (E, 2) the edges' start and end points, cell k's ``counts[k]`` (>= 1) edges after
    cell k - 1's, its rings oriented (:func:`_rings`); goals : (K, 2).

    Every quantity of a cell is computed by the operations of the one-cell form in the same
    order, over the edges of all cells at once; the sums that make the centroid (the mass and
    the moments, the rule's sums in :func:`_far_pieces`) are taken cell by cell as numpy takes
    them for one cell, so a cell's centroid does not depend on the other cells, to the bit.
    The error bound, only compared with ``tols``, is summed over all cells at once (its last
    bits may differ from the one-cell sums; the comparison does not, but for a bound within
    rounding of its tolerance).
    """
    k_cells = len(counts)
    cell = np.repeat(np.arange(k_cells), counts)  # the cell of every edge
    starts = np.cumsum(counts) - counts
    # lengths in σ, relative to the vertex nearest to the goal (exponents stay accurate far away)
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    dx, dy = ax - goals[cell, 0], ay - goals[cell, 1]
    ref = a[_first_minimum(dx * dx + dy * dy, cell, starts)]  # (K, 2)
    inv = 1.0 / sigma
    ex, ey = (bx - ax) * inv, (by - ay) * inv
    length = np.hypot(ex, ey)
    if not length.all():
        ok = length > 0.0
        ax, ay, bx, by, ex, ey, length, cell = (v[ok] for v in (ax, ay, bx, by, ex, ey, length,
                                                                cell))  # fmt: skip
    counts = np.bincount(cell, minlength=k_cells)
    bounds = np.concatenate(([0], np.cumsum(counts)))
    gx, gy = (goals[:, 0] - ref[:, 0]) * inv, (goals[:, 1] - ref[:, 1]) * inv  # (K,)
    ax, ay = (ax - ref[cell, 0]) * inv, (ay - ref[cell, 1]) * inv
    bx, by = (bx - ref[cell, 0]) * inv, (by - ref[cell, 1]) * inv
    gxe, gye = gx[cell], gy[cell]
    tx, ty = ex / length, ey / length  # the outward normal is (ty, -tx) on a counter-clockwise ring
    rx, ry = ax - gxe, ay - gye
    d = ty * rx - tx * ry  # signed distance of the goal inside the edge's line
    s0 = tx * rx + ty * ry  # the edge spans s0 .. s1 from the goal's foot on its line
    s1 = s0 + length
    h = np.abs(d)
    sign = np.sign(d)
    n_edges = len(d)

    # winding number of the rings around the goal: an integer unless the goal is on an edge;
    # summed over all cells, and again cell by cell (a dot product, as for one cell) where it is
    # not an integer
    sweep = np.arctan2(s1, h) - np.arctan2(s0, h)
    turn = np.bincount(cell, sign * sweep, k_cells) / (2.0 * math.pi)
    wind = np.round(turn)
    for c in np.flatnonzero(~(np.abs(turn - wind) < 1e-6)).tolist():
        lo_c, hi_c = bounds[c], bounds[c + 1]
        t_c = float(sign[lo_c:hi_c] @ sweep[lo_c:hi_c]) / (2.0 * math.pi)
        wind[c] = float(round(t_c)) if abs(t_c - round(t_c)) < 1e-6 else t_c

    # pieces: the part s >= 0 of each edge, then the part s <= 0 mirrored, as lo .. lo + span,
    # cell by cell (a cell's pieces in the one-cell order)
    order = np.argsort(np.concatenate([cell, cell]), kind="stable")
    lo = np.concatenate([np.maximum(s0, 0.0), np.maximum(-s1, 0.0)])[order]
    span = np.concatenate(
        [np.where(s0 >= 0.0, length, np.maximum(s1, 0.0)), np.where(s1 <= 0.0, length, -s0)]
    )[order]
    piece_edge = np.concatenate([np.arange(n_edges), np.arange(n_edges)])[order]
    piece_cell = cell[piece_edge]
    # r2 = |q - g|² - |g|² at the edge's point q nearest to the goal, the nearest point of each
    # of its pieces: a vertex, or the foot of the perpendicular (|foot - g|² = |a - g|² - s0²)
    r2a = ax * (ax - 2.0 * gxe) + ay * (ay - 2.0 * gye)
    r2b = bx * (bx - 2.0 * gxe) + by * (by - 2.0 * gye)
    r2 = np.where(s0 >= 0.0, r2a, np.where(s1 <= 0.0, r2b, r2a - s0 * s0))
    # absolute rounding error of r2, common to the edge's pieces (exact 0 at the reference
    # vertex): |q|₁ (2 |g|₁ + |q|₁) for a vertex q, plus that of s0² for the foot
    g1 = (np.abs(gx) + np.abs(gy))[cell]
    qa, qb = np.abs(ax) + np.abs(ay), np.abs(bx) + np.abs(by)
    foot_err = qa * (2.0 * g1 + qa) + 4.0 * np.abs(s0) * (g1 + qa + np.abs(s0))
    exp_err = np.where(
        s0 >= 0.0, qa * (2.0 * g1 + qa), np.where(s1 <= 0.0, qb * (2.0 * g1 + qb), foot_err)
    )
    exp_err = 8.0 * _EPS * (exp_err + 1.0)
    # the goal inside (or on the boundary): absolute weights exp(-r0²/2) <= 1; outside:
    # relative to the nearest piece
    empty = counts == 0  # every edge of zero length: left to the quadrature
    r2_min = (np.minimum.reduceat(r2, np.minimum(bounds[:-1], n_edges - 1)) if n_edges
              else np.zeros(k_cells))  # fmt: skip
    r2p = r2[piece_edge]
    log_f = np.where((wind != 0.0)[piece_cell], -0.5 * (r2p + (gx * gx + gy * gy)[piece_cell]),
                     -0.5 * (r2p - r2_min[piece_cell]))  # fmt: skip
    keep = log_f > -_DROP_LOG
    dropped = np.bincount(piece_cell[~keep], np.exp(log_f[~keep]), k_cells)  # their bound
    keep &= span > 0.0
    idx = np.flatnonzero(keep)
    edge, pc = piece_edge[idx], piece_cell[idx]
    lo, span, log_f = lo[idx], span[idx], log_f[idx]
    hp = h[edge]
    f = np.exp(log_f)
    r0sq = hp * hp + lo * lo

    far = r0sq >= _NEAR * _NEAR
    mass_w = np.empty(len(lo))
    mass_mag = np.empty(len(lo))
    far_bounds = np.searchsorted(pc[far], np.arange(k_cells + 1))
    mass_w[far] = mass_mag[far] = _far_pieces(hp[far], lo[far], span[far], far_bounds)
    near = ~far
    if near.any():
        w, mag = _near_pieces(hp[near], lo[near], lo[near] + span[near])
        scale = np.exp(0.5 * r0sq[near])
        mass_w[near], mass_mag[near] = w * scale, mag * scale
    # moment: pdf(h) (Q(lo) - Q(hi)) exp(r0²/2) with Q(x) = erfcx(x/√2) exp(-x²/2) / 2
    head = erfcx(lo * _INV_SQRT_2)
    tail = erfcx((lo + span) * _INV_SQRT_2) * np.exp(-0.5 * span * (2.0 * lo + span))
    fm = (0.5 * _INV_SQRT_2PI) * f
    mom, mom_mag = fm * (head - tail), fm * (head + tail)

    m_piece = -sign[edge] * f * mass_w  # mass of each piece, with its sign
    sums = np.empty((3, len(lo)))
    sums[0] = m_piece
    sums[1], sums[2] = ty[edge] * mom, -tx[edge] * mom  # first moment: outward normal * mom
    sx, sy = sums[1], sums[2]
    piece_bounds = np.searchsorted(pc, np.arange(k_cells + 1))
    mass_l, cx_l, cy_l = [], [], []
    for w_c, p0, p1 in zip(wind.tolist(), piece_bounds[:-1].tolist(), piece_bounds[1:].tolist(),
                           strict=True):  # fmt: skip
        m_sum, sx_sum, sy_sum = np.add.reduce(sums[:, p0:p1], axis=1).tolist()
        m_c = w_c + m_sum  # wind != 0 only with absolute weights
        mass_l.append(m_c)
        if m_c > 0.0 and math.isfinite(m_c):
            cx_l.append(-sx_sum / m_c)  # centroid - goal, in σ
            cy_l.append(-sy_sum / m_c)
        else:
            cx_l.append(0.0)
            cy_l.append(0.0)
    mass, cx, cy = np.array(mass_l), np.array(cx_l), np.array(cy_l)
    # rounding error bound of the centroid: the terms (relative _TERM_RTOL), the weights (their
    # exponents carry the absolute error exp_err), the dropped pieces (each below its weight)
    c_norm = np.hypot(cx, cy)
    wx = np.bincount(edge, sx + m_piece * cx[pc], n_edges)  # ∂(S + C M)/∂(log weight), per edge
    wy = np.bincount(edge, sy + m_piece * cy[pc], n_edges)
    weight_err = np.bincount(cell, exp_err * np.hypot(wx, wy), k_cells)
    term_err = _TERM_RTOL * (
        np.abs(wind) * c_norm + c_norm * np.bincount(pc, f * mass_mag, k_cells)
        + np.bincount(pc, mom_mag, k_cells)
    )  # fmt: skip
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        err = (term_err + weight_err + dropped * (0.5 * c_norm + _INV_SQRT_2PI)) / mass
        good = (mass > 0.0) & np.isfinite(mass) & (sigma * err <= tols) & ~empty
    out = np.full((k_cells, 2), np.nan)
    out[good, 0] = goals[good, 0] + sigma * cx[good]
    out[good, 1] = goals[good, 1] + sigma * cy[good]
    return out


def _quadrature(cell, goal, sigma, rtol, size, origin) -> np.ndarray:
    """Adaptive degree-5 Gauss rule with log-space weights (module docstring)."""
    # the point of the cell nearest to the goal: the peak of φ over the cell
    anchor = np.asarray(shapely.shortest_line(cell, Point(goal)).coords[0])
    d_min = float(np.hypot(*(goal - anchor)))
    if d_min > 0.0:
        cell = _clip_far_side(cell, anchor, goal, d_min, sigma, size)
    leaves = _triangles(cell, anchor) - origin
    g = goal - origin
    inv_2s2 = 0.5 / (sigma * sigma)
    tol = rtol * size

    centroid = np.zeros(2)
    for _ in range(_MAX_PASSES):
        children = _split(leaves)
        n = len(leaves)
        p_pts, p_logw, p_area = _rule(leaves, g, inv_2s2)
        c_pts, c_logw, c_area = _rule(children.reshape(-1, 3, 2), g, inv_2s2)
        shift = max(p_logw.max(), c_logw.max())
        m_par, s_par = _moments(p_pts, p_logw, p_area, shift)
        m_ch, s_ch = _moments(c_pts, c_logw, c_area, shift)
        m_ch, s_ch = m_ch.reshape(n, 4).sum(axis=1), s_ch.reshape(n, 4, 2).sum(axis=1)
        mass = m_ch.sum()
        centroid = s_ch.sum(axis=0) / mass
        # exact change of the centroid if this triangle alone kept its parent estimate
        # (at most the cell size: both centroids lie in the cell)
        d_m = m_ch - m_par
        num = np.linalg.norm((s_ch - s_par) - np.outer(d_m, centroid), axis=1)
        den = mass - d_m
        err = np.where(num < size * den, num / np.where(den > 0.0, den, 1.0), size)
        # Triangles where log φ varies by more than _MAX_LOG_RANGE are "steep": there both
        # estimates can miss a thin layer of mass (a far goal), so they also count with a bound
        # on their mass, area * max φ, the max taken from the tangent plane of the concave
        # log φ at the triangle's centre
        centre = leaves.mean(axis=1)
        grad = (g - centre) * (2.0 * inv_2s2)
        rise = np.einsum("tkd,td->tk", leaves - centre[:, None], grad)
        r2 = np.max(np.sum((leaves - centre[:, None]) ** 2, axis=-1), axis=1)
        steep = rise.max(axis=1) - rise.min(axis=1) + r2 * inv_2s2 > _MAX_LOG_RANGE
        log_top = -(np.sum(centre**2, axis=1) - 2.0 * centre @ g) * inv_2s2 + rise.max(axis=1)
        log_bound = np.log(p_area) + log_top - shift - math.log(mass)
        err = err + np.where(steep, size * np.exp(np.minimum(log_bound, 0.0)), 0.0)
        total = err.sum()
        if total <= tol or 4 * n > _MAX_TRIANGLES:
            break
        order = np.argsort(-err)
        k = int(np.searchsorted(np.cumsum(err[order]), 0.5 * total)) + 1
        marked = np.zeros(n, dtype=bool)
        marked[order[:k]] = True
        leaves = np.concatenate([children[marked].reshape(-1, 3, 2), leaves[~marked]])
    return centroid + origin


def weighted_centroid(
    cell: BaseGeometry, goal_xy, sigma_m: float, rtol: float = 1e-3
) -> np.ndarray:
    """Centroid of the cell weighted by N(goal, σ² I) (report eq. 8).

    Parameters
    ----------
    cell : shapely Polygon (convex, as Voronoi cells are; also non-convex, with holes, or a
        MultiPolygon), m. A zero-area cell (Point, LineString, collapsed polygon) gives that
        point, or the weighted centroid along the segment it spans.
    goal_xy : (2,) centre of the Gaussian, m (any distance: weights are in log space).
    sigma_m : standard deviation σ of the Gaussian, m (report: Σ = 1e3 I, σ = 31.6 m).
    rtol : error target, relative to the diagonal of the cell's bounding box. The closed form
        (module docstring) is returned when its rounding error bound is below 1e-3 rtol times
        that diagonal; otherwise the quadrature is refined until its estimated error is below
        rtol times the diagonal.

    Returns
    -------
    (2,) the weighted centroid C, m; inside the cell: the exact C is, the closed form's is within
    its rounding error of it (bounded as above; in practice about 2e-14 times the distance to
    the goal, 2e-10 m at 10 km), the quadrature's is a convex combination of interior points.
    If the refinement reaches 100 000 triangles (not seen for rtol ≥ 1e-6) it returns its
    current estimate. One cell of :func:`weighted_centroids`.
    """
    if not isinstance(cell, BaseGeometry):
        raise TypeError(f"cell must be a shapely geometry, not {type(cell).__name__}")
    if cell.is_empty:
        raise ValueError("cell is empty")
    goal = _as_xy("goal_xy", goal_xy)
    return weighted_centroids([cell], goal[None, :], sigma_m, rtol)[0]


#: cells whose closed forms are computed together
_CELLS_AT_ONCE = 256


def weighted_centroids(cells: Sequence[BaseGeometry], goals_xy, sigma_m: float,
                       rtol: float = 1e-3) -> np.ndarray:  # fmt: skip
    """The weighted centroids (K, 2) of K cells, m: row k is
    ``weighted_centroid(cells[k], goals_xy[k], sigma_m, rtol)``, to the bit.

    cells : K shapely geometries (:func:`weighted_centroid`); goals_xy : (K, 2) m.

    The closed forms of all the cells that are valid polygons are computed at once
    (:func:`_closed_forms`: numpy over the edges of every cell, the sums cell by cell), the
    bounds, areas and validity through shapely's array functions; the other cells (points,
    segments) and those whose closed form falls back on the quadrature are done one by one.
    """
    cells = list(cells)
    k_cells = len(cells)
    geoms = np.empty(k_cells, dtype=object)
    geoms[:] = cells
    if not all(isinstance(cell, BaseGeometry) for cell in cells) or shapely.is_empty(geoms).any():
        for cell in cells:  # the first bad one, as one by one
            if not isinstance(cell, BaseGeometry):
                raise TypeError(f"cell must be a shapely geometry, not {type(cell).__name__}")
            if cell.is_empty:
                raise ValueError("cell is empty")
    goals = np.asarray(goals_xy, dtype=float)
    if goals.shape != (k_cells, 2):
        raise ValueError(f"goals_xy must have shape ({k_cells}, 2), not {goals.shape}")
    if not np.isfinite(goals).all():
        raise ValueError(f"goal_xy must be finite, got {goals[~np.isfinite(goals).all(axis=1)]}")
    sigma = _positive("sigma_m", sigma_m)
    rtol = _positive("rtol", rtol)
    out = np.empty((k_cells, 2))
    if not k_cells:
        return out
    box = shapely.bounds(geoms)
    areas = shapely.area(geoms)
    simple = (shapely.get_type_id(geoms) == 3) & (shapely.get_num_interior_rings(geoms) == 0)
    simple &= shapely.is_valid(geoms)
    sizes = np.array([math.hypot(w, h) for w, h in zip((box[:, 2] - box[:, 0]).tolist(),
                                                         (box[:, 3] - box[:, 1]).tolist(),
                                                         strict=True)])  # fmt: skip
    origins = np.empty((k_cells, 2))
    origins[:, 0] = 0.5 * (box[:, 0] + box[:, 2])
    origins[:, 1] = 0.5 * (box[:, 1] + box[:, 3])
    scale = 1.0 + np.max(np.abs(origins), axis=1)
    point = sizes <= 1e-12 * scale
    segment = ~point & (areas <= 1e-12 * sizes * sizes)  # or a polygon collapsed onto one
    out[point] = origins[point]
    for k in np.flatnonzero(segment).tolist():
        pts = shapely.get_coordinates(cells[k].convex_hull)
        d2 = np.sum((pts[:, None, :] - pts[None, :, :]) ** 2, axis=-1)
        i, j = np.unravel_index(np.argmax(d2), d2.shape)
        out[k] = _segment_centroid(pts[i], pts[j], goals[k], sigma)
    rest = ~point & ~segment
    if not (rest & ~simple).any():  # every cell left a valid polygon without holes
        batch = np.flatnonzero(rest).tolist()
        if not batch:
            return out
        a_all, b_all, counts = _simple_edges(geoms if len(batch) == k_cells else geoms[batch])
        ends = np.cumsum(counts).tolist()
    else:
        batch, rings_of, ring_of_simple = [], [], []  # cells for the closed form; their rings
        for k in np.flatnonzero(rest).tolist():
            if simple[k]:
                batch.append(k)
                ring_of_simple.append(len(rings_of))
                rings_of.append([])
                continue
            rings = _rings(cells[k])
            if rings is None:
                out[k] = _quadrature(cells[k], goals[k], sigma, rtol, sizes[k], origins[k])
            else:
                batch.append(k)
                rings_of.append(rings)
        if not batch:
            return out
        _simple_rings(geoms[[batch[r] for r in ring_of_simple]],
                      [rings_of[r] for r in ring_of_simple])  # fmt: skip
        counts = np.array([sum(len(r) - 1 for r in rings) for rings in rings_of])
        a_all = np.concatenate([r[:-1] for rings in rings_of for r in rings])
        b_all = np.concatenate([r[1:] for rings in rings_of for r in rings])
        ends = np.cumsum(counts).tolist()
    tols = 1e-3 * rtol * sizes[batch]
    centroids = np.empty((len(batch), 2))
    for lo in range(0, len(batch), _CELLS_AT_ONCE):  # the arrays of a group stay in cache
        hi = min(lo + _CELLS_AT_ONCE, len(batch))
        first, last = (ends[lo - 1] if lo else 0), ends[hi - 1]
        centroids[lo:hi] = _closed_forms(a_all[first:last], b_all[first:last], counts[lo:hi],
                                         goals[batch[lo:hi]], sigma, tols[lo:hi])  # fmt: skip
    out[batch] = centroids
    for row in np.flatnonzero(np.isnan(centroids[:, 0])).tolist():
        k = batch[row]
        out[k] = _quadrature(cells[k], goals[k], sigma, rtol, sizes[k], origins[k])
    return out


def _simple_edges(polygons: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The edges of valid polygons without holes, each ring oriented counter-clockwise as
    :func:`_simple_rings` orients it: (a, b, counts), a and b (E, 2) the edges' start and end
    points, polygon after polygon (each in its ring's order), counts (K,) the edges of each.
    The same arrays as the rings of :func:`_simple_rings` cut into edges and concatenated."""
    coords, which = shapely.get_coordinates(polygons, return_index=True)
    k_polys = len(polygons)
    ends = np.searchsorted(which, np.arange(k_polys + 1))
    x, y = coords[:, 0], coords[:, 1]
    same = which[:-1] == which[1:]  # (x[m], y[m]) -> (x[m + 1], y[m + 1]) is an edge
    cross = np.where(same, x[:-1] * y[1:] - x[1:] * y[:-1], 0.0)
    size = np.where(same, np.abs(x[:-1] * y[1:]) + np.abs(x[1:] * y[:-1]), 0.0)
    total = np.bincount(which[:-1], cross, k_polys)
    scale = np.bincount(which[:-1], size, k_polys)
    ccw = total > 0.0
    for k in np.flatnonzero(~(np.abs(total) > 1e-9 * scale)).tolist():  # the sign uncertain
        rx, ry = x[ends[k] : ends[k + 1]], y[ends[k] : ends[k + 1]]
        ccw[k] = float(np.dot(rx[:-1], ry[1:]) - np.dot(rx[1:], ry[:-1])) > 0.0
    counts = np.diff(ends) - 1  # a closed ring of L + 1 points has L edges
    if ccw.all():  # every ring read forward (the Voronoi cells' case): its edges in order
        edge = np.flatnonzero(same)
        return coords[edge], coords[edge + 1], counts
    polygon = np.repeat(np.arange(k_polys), counts)
    local = np.arange(len(polygon)) - np.repeat(np.cumsum(counts) - counts, counts)
    lo, hi = ends[:-1][polygon], ends[1:][polygon]
    forward = ccw[polygon]
    a_idx = np.where(forward, lo + local, hi - 1 - local)  # reversed: the ring read backwards
    b_idx = np.where(forward, lo + local + 1, hi - 2 - local)
    return coords[a_idx], coords[b_idx], counts


def _simple_rings(polygons: np.ndarray, into: list[list[np.ndarray]]) -> None:
    """The rings of valid polygons without holes (:func:`_rings`), appended to ``into`` (one
    list per polygon): their coordinates read at once, the orientation from their shoelace
    sums, taken at once where its sign is certain and as :func:`_rings` takes it otherwise."""
    coords, which = shapely.get_coordinates(polygons, return_index=True)
    ends = np.searchsorted(which, np.arange(len(polygons) + 1))
    x, y = coords[:, 0], coords[:, 1]
    same = which[:-1] == which[1:]  # (x[m], y[m]) -> (x[m + 1], y[m + 1]) is an edge
    cross = np.where(same, x[:-1] * y[1:] - x[1:] * y[:-1], 0.0)
    size = np.where(same, np.abs(x[:-1] * y[1:]) + np.abs(x[1:] * y[:-1]), 0.0)
    which_edge = which[:-1]
    total = np.bincount(which_edge, cross, len(polygons))
    scale = np.bincount(which_edge, size, len(polygons))
    for k, (lo, hi) in enumerate(pairwise(ends.tolist())):
        ring = coords[lo:hi]
        if abs(total[k]) > 1e-9 * scale[k]:  # far beyond any order's rounding
            ccw = total[k] > 0.0
        else:
            rx, ry = ring[:, 0], ring[:, 1]
            ccw = float(np.dot(rx[:-1], ry[1:]) - np.dot(rx[1:], ry[:-1])) > 0.0
        into[k].append(ring if ccw else ring[::-1])


def closest_point(cell: BaseGeometry, goal_xy) -> np.ndarray:
    """The point of the cell nearest to the goal: the goal itself when the cell covers it (its
    boundary included), otherwise its projection on the cell's boundary, m.

    It is the limit of eq. (8) as σ → 0 (for a convex cell the Gaussian's mass concentrates at
    the nearest point), offered by the avoidance as an alternative to the report's σ = 31.6 m
    (``AvoidanceConfig.centroid = "closest"``): with a density wider than the cell, C is close to
    the plain centroid of the cell, so a goal inside the cell is approached only a fraction of
    the way per step and a cell cut short on the goal's side (a neighbour's bisector, shifted by
    eqs 15–16) pushes the agent away from the goal (Lloyd's coverage law).
    """
    if not isinstance(cell, BaseGeometry):
        raise TypeError(f"cell must be a shapely geometry, not {type(cell).__name__}")
    if cell.is_empty:
        raise ValueError("cell is empty")
    goal = _as_xy("goal_xy", goal_xy)
    target = Point(goal)
    if cell.covers(target):
        return goal.copy()
    return np.asarray(shapely.shortest_line(cell, target).coords[0], dtype=float)


# ---------------------------------------------------------------------------------------------
# linear model (eqs 7, 22)


def linear_velocity(p_xy, target_xy, k_p: float, v_max: float, dt: float) -> np.ndarray:
    """Horizontal velocity command of the linear model (report eq. 7), m/s.

    u = -k_p (p - C) with 0 < k_p ≤ 1/dt (eq. 22, validated), scaled down so that |u| ≤ v_max.
    One step p + u dt stays on the segment [p, C]: no overshoot, displacement ≤ v_max dt.

    p_xy, target_xy : (2,) or (N, 2) position and target C (the weighted centroid), m.
    k_p : 1/s;  v_max : m/s;  dt : control step, s.  Returns the shape of ``p_xy``.
    """
    dt = _positive("dt", dt)
    k_p = _positive("k_p", k_p)
    v_max = _positive("v_max", v_max, allow_inf=True)
    if k_p * dt > 1.0 + 1e-12:
        raise ValueError(f"k_p = {k_p} 1/s exceeds 1/dt = {1.0 / dt} 1/s (report eq. 22)")
    p = np.asarray(p_xy, dtype=float)
    c = np.asarray(target_xy, dtype=float)
    if p.shape[-1:] != (2,) or p.ndim > 2 or c.shape not in (p.shape, (2,)):
        raise ValueError(f"p_xy (2,) or (N, 2) and a matching target_xy, got {p.shape}, {c.shape}")
    u = k_p * (c - p)
    speed = np.linalg.norm(u, axis=-1, keepdims=True)
    return u * np.minimum(1.0, v_max / np.maximum(speed, 1e-300))


# ---------------------------------------------------------------------------------------------
# vertical brake (eq. 9)


def vertical_brake(
    z,
    z_min,
    sink_open_mps: float,
    sink_min_mps: float,
    r_sv: float,
    brake_altitude_m: float,
    landing_brake: bool,
) -> np.ndarray:
    """Brake command (N,), m/s: reduction of the sink rate, in [0, sink_open - sink_min].

    Report eq. (9) with v̄_z = -sink_open and v_z,min = -sink_min (report: positive up):

        b = clip(sink_open (1 - (z - z_min) / r_sv), 0, sink_open - sink_min),

    and, if ``landing_brake``, b = sink_open - sink_min where z < ``brake_altitude_m``.

    z : (N,) altitude used by the agent (its estimate), m;  z_min : (N,) or scalar lowest
    allowed altitude, m (-inf: no floor);  sink_open_mps, sink_min_mps : open-sail and minimum
    sink rates, m/s (> 0);  r_sv : vertical sensing range R_sv, m.
    """
    sink_open = _positive("sink_open_mps", sink_open_mps)
    sink_min = _positive("sink_min_mps", sink_min_mps)
    r_sv = _positive("r_sv", r_sv)
    if sink_min > sink_open:
        raise ValueError(f"sink_min_mps = {sink_min} must be <= sink_open_mps = {sink_open} "
                         "(equal: no sink authority, the brake is always 0)")  # fmt: skip
    z = np.atleast_1d(np.asarray(z, dtype=float))
    z_min = np.asarray(z_min, dtype=float)
    if z.ndim != 1 or z_min.shape not in ((), z.shape):
        raise ValueError(f"z must be (N,) and z_min scalar or (N,), got {z.shape}, {z_min.shape}")
    if not np.isfinite(z).all() or np.isnan(z_min).any():
        raise ValueError("z must be finite and z_min not NaN")
    b_max = sink_open - sink_min
    k_pz = sink_open / r_sv  # report: k_pz = -v̄_z / R_sv
    brake = np.clip(sink_open - k_pz * (z - z_min), 0.0, b_max)
    if landing_brake:
        brake = np.where(z < brake_altitude_m, b_max, brake)
    return brake


# ---------------------------------------------------------------------------------------------
# unicycle model (eqs 10, 23) and the truncated ice-cream cone

#: radius of the polygon standing for a point or a segment (a degenerate cone), m
DEGENERATE_RADIUS_M = 1e-10
#: the cell is enlarged by this before the containment test of the cone, m
CONTAINS_BUFFER_M = 1e-9


@functools.lru_cache(maxsize=8)
def _unit_polygon(n: int) -> tuple[np.ndarray, np.ndarray]:
    """cos, sin of the vertex angles -π/n + 2πk/n of the regular n-gon circumscribed about the
    unit circle with an edge tangent at (1, 0), times the circumradius 1 / cos(π/n)."""
    ang = -math.pi / n + 2.0 * math.pi * np.arange(n) / n
    r = 1.0 / math.cos(math.pi / n)
    return r * np.cos(ang), r * np.sin(ang)


def _disc_vertices(centre: np.ndarray, radius: float, n: int, tangent_at: np.ndarray) -> np.ndarray:
    """(n, 2) vertices of the regular n-gon circumscribed about the disc, one edge tangent at the
    point ``tangent_at`` of its circle."""
    return _discs_vertices(centre[None, :], np.array([radius]), n, tangent_at[None, :])[0]


def _discs_vertices(centres: np.ndarray, radii: np.ndarray, n: int, tangent_at: np.ndarray
                    ) -> np.ndarray:  # fmt: skip
    """(K, n, 2): :func:`_disc_vertices` of K discs, centres (K, 2), radii (K,), tangent points
    (K, 2); the direction of each tangent point from its own numbers (math.hypot), the
    vertices for all at once."""
    cs = np.empty((len(radii), 2))
    for k, (centre, tangent) in enumerate(zip(centres.tolist(), tangent_at.tolist(), strict=True)):
        ux, uy = tangent[0] - centre[0], tangent[1] - centre[1]
        norm = math.hypot(ux, uy)
        cs[k] = (ux / norm, uy / norm) if norm > 0.0 else (1.0, 0.0)
    return _polygons_vertices(centres, radii, n, cs)


def _polygons_vertices(centres: np.ndarray, radii: np.ndarray, n: int, cs: np.ndarray
                       ) -> np.ndarray:  # fmt: skip
    """(K, n, 2): the vertices of :func:`_discs_vertices` given each disc's unit direction
    (cos, sin) (K, 2) from its centre to its tangent point."""
    cos_k, sin_k = _unit_polygon(n)
    c, s = cs[:, :1], cs[:, 1:]
    scale = radii[:, None]
    out = np.empty((len(radii), n, 2))
    out[..., 0] = centres[:, :1] + scale * (c * cos_k - s * sin_k)
    out[..., 1] = centres[:, 1:] + scale * (s * cos_k + c * sin_k)
    return out


def _disc(centre: np.ndarray, radius: float, n: int, tangent_at: np.ndarray) -> Polygon:
    """Regular n-gon circumscribed about the disc, one edge tangent at the point ``tangent_at``
    of its circle."""
    return shapely.polygons(_disc_vertices(centre, radius, n, tangent_at))


def _cone_hull(x: np.ndarray, theta: float, y: np.ndarray, n: int) -> np.ndarray:
    """Points whose convex hull contains :func:`ice_cream_cone` (x, θ, y) up to its degenerate
    buffers of DEGENERATE_RADIUS_M, minus x: x with the vertices of the disc polygon (the
    triangle's w lies on the disc's tangent edge and y at its centre), the disc alone when the
    goal is behind, or x and y for a segment. They scale about x with the goal: the hull for
    x + λ (y - x) is λ times these. One cone of :func:`_cone_hulls`."""
    return _cone_hulls(x[None, :], [theta], y[None, :], n)[0]


def _cone_hulls(xs: np.ndarray, thetas: Sequence[float], ys: np.ndarray, n: int) -> np.ndarray:
    """(K, H, 2): the points of :func:`_cone_hull` of K (x, θ, y), minus x, stacked: H = n + 1
    if any cone has its triangle, else n if any has a disc, else 2; a shorter set padded by
    repeating its last point (their maximum along any direction is the same). Each cone's shape
    from its own numbers (math.cos, math.sin, math.hypot on floats), the disc polygons'
    vertices for all at once."""
    k_poses = len(thetas)
    radii = [1.0] * k_poses  # of the discs (their centres are the goals y), and the directions
    cs = [(1.0, 0.0)] * k_poses  # from their centres to their tangent points
    kind = [0] * k_poses  # 0: a disc without x (the goal behind), 1: with x, 2: a segment
    for k, ((x0, x1), theta, (y0, y1)) in enumerate(zip(xs.tolist(), thetas, ys.tolist(),
                                                        strict=True)):  # fmt: skip
        hx, hy = math.cos(theta), math.sin(theta)
        dx, dy = y0 - x0, y1 - x1
        along = hx * dx + hy * dy
        if along <= 0.0:  # the disc about y through x: its tangent point is x
            ux, uy, norm = -dx, -dy, math.hypot(dx, dy)
        else:
            w0, w1 = x0 + along * hx, x1 + along * hy
            norm = math.hypot(y0 - w0, y1 - w1)  # = |w - y|, hypot ignores the signs
            if norm <= DEGENERATE_RADIUS_M:
                kind[k] = 2
                continue
            ux, uy = w0 - y0, w1 - y1
            kind[k] = 1
        radii[k] = norm
        if norm > 0.0:
            cs[k] = (ux / norm, uy / norm)
    size = n + 1 if 1 in kind else n if 0 in kind else 2
    out = np.empty((k_poses, size, 2))
    if 2 not in kind and 0 not in kind:  # every cone with its triangle (the usual case)
        out[:, 0] = xs
        out[:, 1:] = _polygons_vertices(ys, np.array(radii), n, np.array(cs))
    else:
        kinds = np.array(kind)
        disc = np.flatnonzero(kinds != 2)
        if len(disc):
            vertices = _polygons_vertices(ys[disc], np.array(radii)[disc], n, np.array(cs)[disc])
            with_x = kinds[disc] == 1
            first, alone = disc[with_x], disc[~with_x]
            if len(first):
                out[first, 0] = xs[first]
                out[first, 1:] = vertices[with_x]
            if len(alone):
                out[alone, :n] = vertices[~with_x]
                out[alone, n:] = vertices[~with_x][:, -1:]
        segment = np.flatnonzero(kinds == 2)
        out[segment, 0] = xs[segment]
        out[segment, 1:] = ys[segment][:, None, :]
    out -= xs[:, None, :]
    return out


def ice_cream_cone(x, theta: float, y, circle_points: int = 64) -> Polygon:
    """Truncated ice-cream cone: a set that contains the closed-loop motion of the unicycle at
    pose (x, θ) under eq. (10) toward the fixed goal y (İşleyen et al., arXiv 2209.12648).

    cone = conv{x, y, w} ∪ B(y, |y - w|), w = x + h hᵀ(y - x), if hᵀ(y - x) > 0;
    cone = B(y, |y - x|) if the goal is behind (hᵀ(y - x) ≤ 0).

    The discs are circumscribed ``circle_points``-gons. Degenerate cases: y = x (within
    DEGENERATE_RADIUS_M) gives a disc of that radius around x; y ahead on the heading line
    (|y - w| ≤ DEGENERATE_RADIUS_M) gives the segment x–y buffered by DEGENERATE_RADIUS_M.

    x, y : (2,) m;  theta : rad.
    """
    x = _as_xy("x", x)
    y = _as_xy("y", y)
    if int(circle_points) < 3:
        raise ValueError(f"circle_points must be >= 3, got {circle_points}")
    return _cone(x, float(theta), y, int(circle_points))


def _cone(x: np.ndarray, theta: float, y: np.ndarray, n: int = 64) -> Polygon:
    """:func:`ice_cream_cone` without the checks of its arguments."""
    return _cones([(x, theta, y)], n)[0]


def _cones(poses: Sequence[tuple[np.ndarray, float, np.ndarray]], n: int = 64) -> list[Polygon]:
    """The cones of :func:`_cone` for K (x, θ, y): each one's shape from its own numbers, the
    disc polygons' vertices for all at once, the polygons and the unions of the triangles with
    their discs through shapely's array functions (the same geometries, to the bit)."""
    out: list[Polygon | None] = [None] * len(poses)
    discs: list[tuple[int, np.ndarray, float, np.ndarray]] = []  # (k, centre, radius, tangent)
    triangles: list[np.ndarray] = []  # (3, 2), one per disc in ``discs`` with a triangle; or None
    with_triangle: list[bool] = []
    for k, (x, theta, y) in enumerate(poses):
        hx, hy = math.cos(theta), math.sin(theta)
        dx, dy = float(y[0] - x[0]), float(y[1] - x[1])
        dist = math.hypot(dx, dy)
        if dist <= DEGENERATE_RADIUS_M:
            out[k] = Point(x).buffer(DEGENERATE_RADIUS_M, quad_segs=2)
            continue
        along = hx * dx + hy * dy
        if along <= 0.0:
            discs.append((k, y, dist, x))
            with_triangle.append(False)
            continue
        w = np.array([x[0] + along * hx, x[1] + along * hy])
        off = math.hypot(float(y[0] - w[0]), float(y[1] - w[1]))
        if off <= DEGENERATE_RADIUS_M:
            out[k] = LineString([x, y]).buffer(DEGENERATE_RADIUS_M, quad_segs=2)
            continue
        discs.append((k, y, off, w))
        with_triangle.append(True)
        triangles.append(np.array([[x[0], x[1]], [w[0], w[1]], [y[0], y[1]]]))
    if discs:
        polygons = shapely.polygons(_discs_vertices(
            np.array([d[1] for d in discs]), np.array([d[2] for d in discs]),
            n, np.array([d[3] for d in discs])))  # fmt: skip
        union = np.array(with_triangle)
        if triangles:
            polygons[union] = shapely.union(shapely.polygons(np.stack(triangles)),
                                            polygons[union])  # fmt: skip
        for (k, *_), polygon in zip(discs, polygons.tolist(), strict=True):
            out[k] = polygon
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class UnicycleCommand:
    """Output of :func:`unicycle_command`.

    v : forward speed, m/s;  omega : turn rate, rad/s;  goal_used : (2,) the pulled-back goal
    g = x + λ (goal - x), m (x itself when not fitted);  cone : the truncated ice-cream cone of g
    (a tiny disc around x when not fitted);  iterations : number of shapely containment tests
    (0 for a convex cell: λ in closed form);
    fitted : the cone of g lies in the cell (False: x on/outside the boundary or nothing
    fits, and the command is a turn in place).
    """

    v: float
    omega: float
    goal_used: np.ndarray
    cone: Polygon
    iterations: int
    fitted: bool


def _law(x, theta, g, k_v, k_omega, v_max, omega_max) -> tuple[float, float]:
    """Eq. (10): (v, ω) toward g, v clipped to [0, v_max], ω to ±ω_max."""
    c, s = math.cos(theta), math.sin(theta)
    ex, ey = float(g[0] - x[0]), float(g[1] - x[1])
    along, across = c * ex + s * ey, -s * ex + c * ey
    v = min(k_v * max(0.0, along), v_max)
    omega = k_omega * math.atan2(across, along)
    return v, min(max(omega, -omega_max), omega_max)


def unicycle_command(
    x,
    theta: float,
    goal,
    cell: BaseGeometry,
    k_v: float = 1.0,
    k_omega: float | None = None,
    v_max: float = 13.0,
    omega_max: float = math.pi / 6,
    max_iter: int = 50,
    tol_m: float = 1e-3,
    v_min: float = 0.0,
    dt: float = 1.0,
) -> UnicycleCommand:
    """Unicycle command of eq. (10) toward the goal pulled back until its truncated ice-cream
    cone fits the cell (report §III-D.2, Fig 1b).

    g = x + λ (goal - x) with λ the largest in [0, 1] whose cone fits the cell: for a convex
    polygon in closed form from its edges' half-planes (module docstring; the cone then touches
    the cell, no containment test); otherwise λ = 1 if its cone fits ``cell.buffer(1e-9)``, or
    the largest fitting λ found by bisection (bracket narrowed to ``tol_m`` along the segment,
    at most ``max_iter`` containment tests in all). Then v = k_v max(0, hᵀ(g - x)) clipped to
    [0, v_max] and ω = k_ω atan2(nᵀ(g - x), hᵀ(g - x)) clipped to ±ω_max (automatic for the
    default k_ω = ω_max / π, eq. 23). If x is not strictly inside the cell, or no λ ≥
    ``tol_m`` / |goal - x| fits, v = 0 and ω turns toward the goal (fitted False).

    With ``v_min`` > 0 (a plant that cannot stop) the command comes from
    :func:`min_speed_command` instead (module docstring, "Minimum forward speed"), its
    prediction the held command's arc over ``dt`` and the loiter disc at its end.

    x, goal : (2,) m;  theta : rad;  cell : shapely Polygon, m;  k_v : 1/s;  k_omega : 1/s
    (default ω_max / π);  v_max : m/s;  omega_max : rad/s;  tol_m : m;  v_min : m/s;  dt : s.
    """
    x = _as_xy("x", x)
    goal = _as_xy("goal", goal)
    theta = float(theta)
    if not math.isfinite(theta):
        raise ValueError(f"theta must be finite, got {theta}")
    gains, max_iter, tol_m = _unicycle_gains(k_v, k_omega, v_max, omega_max, max_iter, tol_m)
    k_v, k_omega, v_max, omega_max = gains
    if not isinstance(cell, BaseGeometry):
        raise TypeError(f"cell must be a shapely geometry, not {type(cell).__name__}")

    v_min = float(v_min)
    if not (math.isfinite(v_min) and 0.0 <= v_min <= v_max):
        raise ValueError(f"v_min must be in [0, v_max = {v_max}], got {v_min}")
    if v_min > 0.0:
        if math.isinf(omega_max):
            raise ValueError("a minimum speed needs a finite omega_max (the loiter circle)")
        return _min_speed(x, theta, goal, cell, (k_v, k_omega, v_max, omega_max), v_min,
                          _positive("dt", dt))  # fmt: skip
    return _fitted_commands(x[None, :], [theta], goal[None, :], [cell], gains, max_iter,
                            tol_m)[0]  # fmt: skip


def _unicycle_gains(k_v, k_omega, v_max, omega_max, max_iter, tol_m):
    """((k_v, k_ω, v_max, ω_max), max_iter, tol_m) validated (:func:`unicycle_command`)."""
    k_v = _positive("k_v", k_v)
    omega_max = _positive("omega_max", omega_max, allow_inf=True)
    if k_omega is None and math.isinf(omega_max):
        raise ValueError("k_omega must be given when omega_max is inf")
    k_omega = omega_max / math.pi if k_omega is None else _positive("k_omega", k_omega)
    v_max = _positive("v_max", v_max, allow_inf=True)
    tol_m = _positive("tol_m", tol_m)
    if int(max_iter) < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    return (k_v, k_omega, v_max, omega_max), int(max_iter), tol_m


def unicycle_commands(
    x,
    theta,
    goal,
    cells: Sequence[BaseGeometry],
    k_v: float = 1.0,
    k_omega: float | None = None,
    v_max: float = 13.0,
    omega_max: float = math.pi / 6,
    max_iter: int = 50,
    tol_m: float = 1e-3,
    lazy_cones: bool = False,
) -> list[UnicycleCommand]:
    """The commands of K unicycles that can stop (v_min = 0): item k is
    ``unicycle_command(x[k], theta[k], goal[k], cells[k], ...)``, to the bit
    (``lazy_cones``: each command's cone is left as its :class:`ConePose`, for a
    :class:`LazyCones` to build when somebody reads it).

    x, goal : (K, 2) m;  theta : (K,) rad;  cells : K shapely geometries, m; the gains as
    :func:`unicycle_command`. The half-planes of the convex cells are found at once
    (:func:`_convex_halfplanes_of`) and the cones built at once (:func:`_cones`, shapely's
    array functions); the pull-back's λ stays per agent (closed form; bisection for a cell that
    is not convex).
    """
    xs = np.asarray(x, dtype=float)
    goals = np.asarray(goal, dtype=float)
    thetas = np.asarray(theta, dtype=float)
    k = len(cells)
    if xs.shape != (k, 2) or goals.shape != (k, 2) or thetas.shape != (k,):
        raise ValueError(f"x and goal (K, 2), theta (K,) for K = {k} cells, not {xs.shape}, "
                         f"{goals.shape}, {thetas.shape}")  # fmt: skip
    if not (np.isfinite(xs).all() and np.isfinite(goals).all() and np.isfinite(thetas).all()):
        for name, value in (("x", xs), ("goal", goals), ("theta", thetas)):
            if not np.isfinite(value).all():
                raise ValueError(f"{name} must be finite")
    gains, max_iter, tol_m = _unicycle_gains(k_v, k_omega, v_max, omega_max, max_iter, tol_m)
    if not all(isinstance(cell, BaseGeometry) for cell in cells):
        for cell in cells:
            if not isinstance(cell, BaseGeometry):
                raise TypeError(f"cell must be a shapely geometry, not {type(cell).__name__}")
    return _fitted_commands(xs, thetas.tolist(), goals, list(cells), gains, max_iter, tol_m,
                            lazy_cones)  # fmt: skip


class ConePose(NamedTuple):
    """The pose and goal (x, θ, y) of a cone not built yet: :class:`LazyCones` builds it."""

    x: np.ndarray
    theta: float
    y: np.ndarray


class LazyCones(Sequence):
    """A list of cones (shapely polygons, or None), the :class:`ConePose` items among them
    built with :func:`_cones`, all at once, on the first access: a step whose cones nobody
    reads (recording off, or a step the log's decimation skips) does not build them. The
    polygons are those :func:`ice_cream_cone` gives, to the bit."""

    def __init__(self, items: Sequence[Polygon | ConePose | None]) -> None:
        self._items: list = list(items)
        self._pending = any(isinstance(item, ConePose) for item in self._items)

    def _built(self) -> list:
        if self._pending:
            wanted = [k for k, item in enumerate(self._items) if isinstance(item, ConePose)]
            for k, cone in zip(wanted, _cones([self._items[k] for k in wanted]), strict=True):
                self._items[k] = cone
            self._pending = False
        return self._items

    def __getitem__(self, index):
        return self._built()[index]

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"LazyCones({len(self)} cones{', not built' if self._pending else ''})"


def _fitted_commands(xs, thetas, goals, cells, gains, max_iter, tol_m, lazy_cones=False
                     ) -> list[UnicycleCommand]:  # fmt: skip
    """:func:`unicycle_commands` without the checks of its arguments: the half-planes of the
    cells, then each agent's position in its cell, the hulls of the λ = 1 cones at once, each
    agent's λ and law, the cones at once (``lazy_cones``: each cone left as its
    :class:`ConePose`, for a :class:`LazyCones` to build)."""
    planes_of = _convex_halfplanes_of(cells)
    count = len(cells)
    done: list[tuple | None] = [None] * count  # (v, ω, goal used, cone or its (x, θ, y),
    #                                            tests, fitted)
    # the convex cells' half-planes padded into (K, E, 2) normals (zero rows past a cell's
    # edges, whose slack is +inf); the slacks and the supports are stacked matrix products,
    # each slice the product of one cell's own matrices (the same numbers as cell by cell)
    edges = [0 if planes is None else len(planes[1]) for planes in planes_of]
    width = max(edges, default=0)
    normals = np.zeros((count, max(width, 1), 2))
    room = np.full((count, max(width, 1)), np.inf)  # the slacks, then the room
    for k, planes in enumerate(planes_of):
        if planes is not None:
            normals[k, : edges[k]] = planes[0]
            room[k, : edges[k]] = planes[1]
    valid = np.isfinite(room)
    room = np.where(valid, room - (normals @ xs[:, :, None])[:, :, 0], np.inf)
    inside_planes = (room.min(axis=1) > 0.0).tolist()
    dists = np.hypot(goals[:, 0] - xs[:, 0], goals[:, 1] - xs[:, 1]).tolist()
    scale: list[int] = []  # the agents whose λ has the closed form
    for k, cell in enumerate(cells):
        x, goal, theta, planes, dist = xs[k], goals[k], thetas[k], planes_of[k], dists[k]
        if planes is not None:
            inside = inside_planes[k]  # the distances from x to the edges' lines all > 0
        else:
            inside = bool(cell.contains(Point(x)))  # strictly: False on the boundary
        if dist <= DEGENERATE_RADIUS_M:  # at the goal: stay
            done[k] = (0.0, 0.0, x.copy(), (x, theta, x), 0, inside)
        elif inside and planes is not None:  # λ in closed form, below
            scale.append(k)
        else:
            lam, cone, iterations = 0.0, None, 0
            if inside:
                region = cell.buffer(CONTAINS_BUFFER_M)
                shapely.prepare(region)
                lam, cone, iterations = _pull_back(x, theta, goal, region, dist, max_iter, tol_m)
            done[k] = _turn_or_go(x, theta, goal, lam, cone, iterations, gains)
    if scale:  # the pulled-back goals x + λ (goal - x) at once, each one's law on its floats
        if len(scale) == count:  # every agent (the usual case): no copies
            x_s, goal_s, theta_s, normals_s, room_s = xs, goals, thetas, normals, room
        else:
            x_s, goal_s, theta_s = xs[scale], goals[scale], [thetas[k] for k in scale]
            normals_s, room_s = normals[scale], room[scale]
        lams = _largest_scales(normals_s, room_s, _cone_hulls(x_s, theta_s, goal_s, 64))
        pulled = x_s + lams[:, None] * (goal_s - x_s)
        ends = pulled.copy()  # the cones' goals (arrays of their own)
        fits = [lam * dists[k] >= min(dists[k], tol_m) for k, lam in zip(scale, lams.tolist(),
                                                                          strict=True)]  # fmt: skip
        targets = [p if fit else g for p, g, fit in zip(pulled.tolist(), goal_s.tolist(), fits,
                                                          strict=True)]  # fmt: skip
        laws = _laws(x_s.tolist(), theta_s, targets, *gains)
        for j, (k, fit, (v, omega)) in enumerate(zip(scale, fits, laws, strict=True)):
            x = xs[k]
            if fit:
                done[k] = (v, omega, pulled[j], (x, thetas[k], ends[j]), 0, True)
            else:  # turn in place toward the goal: the body stays where it is
                done[k] = (0.0, omega, x.copy(), (x, thetas[k], x), 0, False)
    wanted = [k for k, item in enumerate(done) if isinstance(item[3], tuple)]
    if lazy_cones:
        return [UnicycleCommand(*item[:3], ConePose(*item[3]), *item[4:])
                if isinstance(item[3], tuple) else UnicycleCommand(*item)
                for item in done]  # fmt: skip
    cones = _cones([done[k][3] for k in wanted])
    out = [UnicycleCommand(*item) for item in done]
    for k, cone in zip(wanted, cones, strict=True):
        v, omega, g, _, iterations, fitted = done[k]
        out[k] = UnicycleCommand(v, omega, g, cone, iterations, fitted)
    return out


def _laws(xs: list, thetas: list, targets: list, k_v, k_omega, v_max, omega_max) -> list:
    """:func:`_law` of K agents, on lists of floats: [(v, ω)]."""
    out = []
    for (x0, x1), theta, (g0, g1) in zip(xs, thetas, targets, strict=True):
        c, s = math.cos(theta), math.sin(theta)
        ex, ey = g0 - x0, g1 - x1
        along, across = c * ex + s * ey, -s * ex + c * ey
        omega = k_omega * math.atan2(across, along)
        out.append((min(k_v * max(0.0, along), v_max), min(max(omega, -omega_max), omega_max)))
    return out


def _turn_or_go(x, theta, goal, lam, cone, iterations, gains) -> tuple:
    """The command's fields for the pulled-back goal x + λ (goal - x) whose cone (or its
    (x, θ, y)) fits, or, with no cone, the turn in place toward the goal."""
    if cone is None:  # turn in place toward the goal: the body stays where it is
        _, omega = _law(x, theta, goal, *gains)
        return (0.0, omega, x.copy(), (x, theta, x), iterations, False)
    g = x + lam * (goal - x)
    v, omega = _law(x, theta, g, *gains)
    return (v, omega, g, cone, iterations, True)


#: a polygon is taken as convex if no turn between consecutive edges is below -this (rad)
_CONVEX_TOL = 1e-9


def _convex_halfplanes(cell: BaseGeometry) -> tuple[np.ndarray, np.ndarray] | None:
    """(normals (K, 2), offsets (K,)) with the cell = {q : normals q <= offsets}, unit outward
    normals, one per edge, if the cell is a convex polygon without holes (turns between
    consecutive edges >= -_CONVEX_TOL, once round in all); None otherwise. For a slightly
    reflex vertex the half-planes cut a sliver off the polygon: they hold its kernel, a subset."""
    return _convex_halfplanes_of([cell])[0]


def _convex_halfplanes_of(cells: Sequence[BaseGeometry]
                          ) -> list[tuple[np.ndarray, np.ndarray] | None]:  # fmt: skip
    """:func:`_convex_halfplanes` of many cells: their edges read and turned into half-planes
    at once. The sum of the turns, which only decides (convex or not, the orientation), is
    summed over all cells at once; everything else is computed as for one cell."""
    out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(cells)
    if not cells:
        return out
    geoms = np.empty(len(cells), dtype=object)
    geoms[:] = cells
    plain = np.array([isinstance(c, Polygon) for c in cells])
    plain[plain] = ~shapely.is_empty(geoms[plain]) & (
        shapely.get_num_interior_rings(geoms[plain]) == 0)  # fmt: skip
    chosen = np.flatnonzero(plain)
    if not len(chosen):
        return out
    ring, which = shapely.get_coordinates(geoms[chosen], return_index=True)
    edge = np.flatnonzero(which[:-1] == which[1:])  # ring[m] -> ring[m + 1]
    px, py = ring[edge, 0], ring[edge, 1]
    ex, ey = ring[edge + 1, 0] - px, ring[edge + 1, 1] - py
    length = np.hypot(ex, ey)
    cell = which[edge]
    if not length.all():
        ok = length > 0.0
        px, py, ex, ey, length, cell = px[ok], py[ok], ex[ok], ey[ok], length[ok], cell[ok]
    if not len(cell):
        return out
    counts = np.bincount(cell, minlength=len(chosen))
    starts = np.cumsum(counts) - counts
    nxt = np.arange(1, len(cell) + 1)
    filled = counts > 0
    nxt[(starts + counts - 1)[filled]] = starts[filled]  # the last edge turns into the first
    fx, fy = ex[nxt], ey[nxt]
    turn = np.arctan2(ex * fy - ey * fx, ex * fx + ey * fy)
    total = np.bincount(cell, turn, len(chosen))
    orient = np.where(total > 0.0, 1.0, -1.0)  # counter-clockwise: left turns
    least = np.minimum.reduceat(orient[cell] * turn, np.minimum(starts, len(cell) - 1))
    convex = (counts >= 3) & ~(np.abs(np.abs(total) - 2.0 * math.pi) > 1e-6)
    convex &= ~(least < -_CONVEX_TOL)
    side = orient[cell]
    normals = np.empty((len(cell), 2))
    normals[:, 0] = (side * ey) / length
    normals[:, 1] = (-side * ex) / length
    offsets = normals[:, 0] * px + normals[:, 1] * py
    for j in np.flatnonzero(convex).tolist():
        lo, hi = starts[j], starts[j] + counts[j]
        out[chosen[j]] = (normals[lo:hi], offsets[lo:hi])
    return out


def _largest_scales(normals: np.ndarray, slack: np.ndarray, hulls: np.ndarray) -> np.ndarray:
    """For each of K agents, the largest λ in [0, 1] for which the cone of x + λ (goal - x)
    lies in the convex cell {q : normals (q - x) <= slack}: the cone is the λ = 1 cone scaled
    by λ about x, so its support in the direction a_k is a_k x + λ H_k, H_k = max over the hull
    points p - x of a_k (p - x) >= 0, and it fits iff λ H_k <= slack_k for every k. The margin
    2 DEGENERATE_RADIUS_M covers the buffers of degenerate cones (which do not scale).

    normals (K, E, 2) and slack (K, E) padded (zero normals and +inf slack past an agent's
    edges); ``hulls`` (K, H, 2) the hulls of :func:`_cone_hulls` minus x, padded by repeating a
    hull's last point (the maximum is the same). The supports are a stacked matrix product,
    each slice one agent's own (the same numbers as agent by agent)."""
    support = np.max(normals @ hulls.transpose(0, 2, 1), axis=2)  # (K, E) H_k
    room = slack - 2.0 * DEGENERATE_RADIUS_M
    binding = support > room
    lam = np.min(np.where(binding, room / np.where(binding, support, 1.0), np.inf), axis=1)
    lam = np.where(np.isinf(lam), 1.0, lam)
    return np.where(np.any(room < 0.0, axis=1), 0.0, lam)


def _pull_back(x, theta, goal, region, dist, max_iter, tol_m):
    """(λ, cone, tests): the largest λ in [0, 1] found by bisection whose cone of
    g = x + λ (goal - x) lies in ``region``, its cone (None if no tested λ fits) and the number
    of containment tests. The bracket [lo, hi] keeps lo fitting (λ = 0, a point, is taken to fit)
    and hi not fitting, and shrinks until (hi - lo) |goal - x| ≤ tol_m or max_iter tests."""

    def cone_at(lam: float) -> Polygon:
        return _cone(x, theta, x + lam * (goal - x))

    cone = cone_at(1.0)
    tests = 1
    if region.contains(cone):
        return 1.0, cone, tests
    lo, hi, best = 0.0, 1.0, None
    while tests < max_iter and (hi - lo) * dist > tol_m:
        mid = 0.5 * (lo + hi)
        cone = cone_at(mid)
        tests += 1
        if region.contains(cone):
            lo, best = mid, cone
        else:
            hi = mid
    return lo, best, tests


# ---------------------------------------------------------------------------------------------
# minimum forward speed (issue 15; the report's future work)

#: samples of a held command's arc over one step (the chord error is padded)
ARC_SAMPLES = 16
#: speed levels tried between the law's speed and v_min (geometric), before loitering
SPEED_LEVELS = 4


def loiter_radius(v_min: float, omega_max: float) -> float:
    """The tightest circle a plant flying at least ``v_min`` can hold: v_min / ω_max (m)."""
    return v_min / omega_max


def held_arc(x, theta: float, v: float, omega: float, dt: float, samples: int = ARC_SAMPLES
             ) -> tuple[np.ndarray, float, float]:  # fmt: skip
    """(points (samples + 1, 2), end heading, pad): the path of the unicycle from the pose
    (x, θ) with (v, ω) held for ``dt`` (a circular arc of radius v / |ω|, or a segment), sampled
    evenly, and the largest distance of the arc from the chords between samples (its sagitta)."""
    s = np.linspace(0.0, dt, samples + 1)
    x = np.asarray(x, float)
    if abs(omega) * dt < 1e-9:
        pts = x + np.outer(v * s, [math.cos(theta), math.sin(theta)])
        return pts, theta + omega * dt, 0.0
    r = v / omega
    a = theta + omega * s
    pts = np.column_stack([x[0] + r * (np.sin(a) - math.sin(theta)),
                           x[1] - r * (np.cos(a) - math.cos(theta))])  # fmt: skip
    pad = abs(r) * (1.0 - math.cos(0.5 * abs(omega) * dt / samples))
    return pts, float(a[-1]), pad


def _loiter_centre(p: np.ndarray, heading: float, side: float, radius: float) -> np.ndarray:
    """Centre of the circle of ``radius`` through p tangent to the heading, on the left
    (side +1, counter-clockwise) or the right (-1)."""
    return p + side * radius * np.array([-math.sin(heading), math.cos(heading)])


class _Region:
    """Containment of points (with a pad) and discs in a cell: exact with the half-planes of a
    convex cell (a disc fits iff aᵀc + r ≤ b on every edge), shapely otherwise (discs as
    circumscribed polygons). ``room`` is the smallest slack (m; < 0: does not fit)."""

    def __init__(self, cell: BaseGeometry):
        self.planes = _convex_halfplanes(cell)
        self.region = None
        if self.planes is None:
            self.region = cell.buffer(CONTAINS_BUFFER_M)
            shapely.prepare(self.region)

    def room(self, points: np.ndarray, pad: float, discs: list[tuple[np.ndarray, float]]) -> float:
        if self.planes is not None:
            normals, offsets = self.planes
            slack = float(np.min(offsets[:, None] - normals @ points.T)) - pad
            for c, r in discs:
                slack = min(slack, float(np.min(offsets - normals @ c)) - r)
            return slack
        shape = self.shape(points, pad, discs)
        return 0.0 if self.region.contains(shape) else -1.0

    @staticmethod
    def shape(points: np.ndarray, pad: float, discs: list[tuple[np.ndarray, float]]
              ) -> BaseGeometry:  # fmt: skip
        line = Point(points[0]) if len(points) == 1 else LineString(points)
        parts = [line.buffer(max(pad, DEGENERATE_RADIUS_M), quad_segs=2)]
        parts += [_disc(c, r, 64, tangent_at=c + np.array([r, 0.0])) for c, r in discs]
        return shapely.union_all(parts)


def _min_speed(x, theta, goal, cell, gains, v_min, dt) -> UnicycleCommand:
    """The command of a unicycle that cannot fly slower than ``v_min`` (module docstring)."""
    k_v, k_omega, v_max, omega_max = gains
    r = loiter_radius(v_min, omega_max)
    region = _Region(cell)
    tests = 0
    v_law, omega = _law(x, theta, goal, k_v, k_omega, v_max, omega_max)
    v_top = max(v_law, v_min)
    speeds = [v_top] if v_top <= v_min else list(np.geomspace(v_top, v_min, SPEED_LEVELS))
    for v in speeds:  # toward the goal, slower and slower
        pts, end_heading, pad = held_arc(x, theta, v, omega, dt)
        sides = (1.0, -1.0) if omega == 0.0 else (math.copysign(1.0, omega),)
        for side in sides:  # the loiter circle the agent can enter at the end of the step
            disc = (_loiter_centre(pts[-1], end_heading, side, r), r)
            tests += 1
            if region.room(pts, pad, [disc]) >= 0.0:
                shape = _Region.shape(pts, pad, [disc])
                return UnicycleCommand(float(v), omega, np.asarray(goal, float).copy(), shape,
                                       tests, True)  # fmt: skip
    # loiter now, on the circle through x tangent to the heading: the goal's side first
    c_, s_ = math.cos(theta), math.sin(theta)
    across = -s_ * (goal[0] - x[0]) + c_ * (goal[1] - x[1])
    first = 1.0 if across >= 0.0 else -1.0
    best = None
    for side in (first, -first):
        disc = (_loiter_centre(x, theta, side, r), r)
        tests += 1
        room = region.room(x[None, :], 0.0, [disc])
        if room >= 0.0 or best is None or room > best[0]:
            best = (room, side, disc)
        if room >= 0.0:
            break
    room, side, disc = best
    shape = _Region.shape(x[None, :], 0.0, [disc])
    return UnicycleCommand(v_min, side * omega_max, disc[0].copy(), shape, tests, room >= 0.0)


# ---------------------------------------------------------------------------------------------
# escape (the emergency rule for a unicycle; not in the report)

#: forward speeds tried per escape, from the fastest the heading allows down to the slowest
ESCAPE_LEVELS = 6
#: then bisections between the fastest level that fits and the one above it
ESCAPE_BISECTIONS = 4
#: an escape direction within 30° of right behind is turned to on the right (-ω): the side
#: does not flip with the rounding of the direction from step to step
BEHIND = 5.0 * math.pi / 6.0


def heading_error(theta: float, direction) -> float:
    """The angle from the heading θ to ``direction`` (2,), in (−π, π]; 0 for a null one."""
    d = np.asarray(direction, float)
    if float(np.hypot(d[0], d[1])) < 1e-12:
        return 0.0
    c, s = math.cos(theta), math.sin(theta)
    return math.atan2(c * d[1] - s * d[0], c * d[0] + s * d[1])


def escape_turn_rate(theta: float, direction, omega_max: float, dt: float) -> float:
    """The escape's turn rate toward ``direction``: ω = e / dt within ±ω_max, e the heading
    error, taken to the right (e = −|e|) within 30° of right behind (``BEHIND``)."""
    e = heading_error(theta, direction)
    if abs(e) > BEHIND:  # right behind: always turn right, so that it does not flip
        e = -abs(e)
    return min(max(e / dt, -omega_max), omega_max)


def escape_command(x, theta: float, direction, cell: BaseGeometry, v_max: float,
                   omega_max: float, dt: float) -> UnicycleCommand:
    """The command of a unicycle escaping along ``direction`` (the emergency rule's "away"):

    - the fastest turn toward it: ω = e / dt within ±ω_max, e the heading error (law (10)'s
      k_ω = ω_max / π needs ~3 / k_ω ≈ 18 s to turn round, while the gusts random-walk the
      agent onto its neighbours);
    - the fastest forward speed up to v_max cos(e) whose held arc over ``dt`` does not leave
      ``cell`` or, for an agent the wind has already pushed out of it, does not take it deeper
      out: a geometric ladder of ``ESCAPE_LEVELS`` speeds, then ``ESCAPE_BISECTIONS``
      bisections below the first level that does not fit;
    - v = 0 (a turn in place) when none does, and fitted False.

    The turn is :func:`escape_turn_rate`'s.
    """
    x = np.asarray(x, float)
    omega = escape_turn_rate(theta, direction, omega_max, dt)
    v_top = v_max * math.cos(heading_error(theta, direction))
    tests = 0
    if v_top > 0.0:
        region = _Region(cell)
        floor = min(0.0, region.room(x[None, :], 0.0, []))
        low = 1e-3 * v_max
        speeds = [v_top] if v_top <= low else list(np.geomspace(v_top, low, ESCAPE_LEVELS))
        def fits(v: float):
            pts, _, pad = held_arc(x, theta, v, omega, dt)
            return pts, pad, region.room(pts[1:], pad, []) >= floor - 1e-9

        above = None  # the slowest level tried that does not fit
        for v in speeds:
            pts, pad, ok = fits(float(v))
            tests += 1
            if ok:
                lo = float(v)
                if above is not None:  # then bisect toward the level above
                    hi = above
                    for _ in range(ESCAPE_BISECTIONS):
                        mid = 0.5 * (lo + hi)
                        m_pts, m_pad, m_ok = fits(mid)
                        tests += 1
                        if m_ok:
                            lo, pts, pad = mid, m_pts, m_pad
                        else:
                            hi = mid
                shape = _Region.shape(pts, pad, [])
                return UnicycleCommand(lo, omega, pts[-1].copy(), shape, tests, True)
            above = float(v)
    shape = _Region.shape(x[None, :], 0.0, [])
    return UnicycleCommand(0.0, omega, x.copy(), shape, tests, False)
