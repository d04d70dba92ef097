"""Collision avoidance: each agent's Voronoi cell in the plane and its lower height limit, from the
agent's own beliefs (report §III-B, §IV-D eqs 3 and 13–21, §V-A Fig 2; original code
``voronoi_chutes.m``, code notes §2.7).

Agent i holds beliefs about every agent j (DESIGN §4, row i of the swarm arrays): the mean
``p_j = [x_j, y_j, z_j]`` (m), the covariance ``P_j`` (3×3, m²) and whether it knows j at all.
Its own belief ``p_i, P_i`` is the diagonal entry. All agents share one :class:`CellConfig`
(δ, δ_z, κ, R_c, R_cv, s_i, ε); the vertical reach s_z may differ per agent (landing agents
brake). Horizontal vectors below are the x, y parts; ``σ_xy(P)`` is the largest standard
deviation of the horizontal block, ``sqrt(λ_max(P[:2, :2]))``, and ``σ_z(P) = sqrt(P[2, 2])``.

Algorithm (agent i)
-------------------
1. Own size inflated by its uncertainty (13) and by the wind's push over the step,
   ``w_s = κ σ_w dt`` (``wind_push_m``, from the wind σ the onboard model believes in; 0 gives
   the report's cells): ``δ̃_i = δ + κ σ_xy(P_i) + w_s``. The agent ends the step where it
   commanded plus the wind's displacement, within w_s per axis at the κ of the other margins,
   so every use of δ̃_i below (the shrunk range 17, the shift 15–16, the landed keep-out)
   keeps the pushed body on i's side.
2. Sensing range shrunk once for i's size (17), when the agent can reach its rim in one step::

       R̃_s = max(ε, R_s − δ̃_i)  if s_i ≥ R_s − δ̃_i,   R̃_s = R_s otherwise,   R_s = R_c / 2.

   When the floor ε is active (``R_s − δ̃_i < ε``) the inflated body does not fit inside the
   sensing disc: the cell **collapses to the point p_i** (``polygon is None``; the agent must
   hold its horizontal position).
3. For every other known agent j, with ``d = ‖p_i − p_j‖`` and ``u = (p_i − p_j) / d``:
   projection toward i by the uncertainty on j (14), with the ε guard of the code::

       p̃_j = p_j + max(0, min(d − ε, κ σ_xy(P_j))) u,     d̃ = ‖p_i − p̃_j‖.

4. Neighbour sets. Horizontal (18): ``d̃ < R_c``. Vertical (20), with ``Δz = z_i − z_j``,
   ``σ_z = σ_z(P_i) + σ_z(P_j)`` and ``Δs_z = s_z,i − s_z,j``::

       |Δz| < R_cv + κ σ_z + sign(Δz) Δs_z       (sign(0) = 0).

   ``Ñ_i`` = the agents passing both (``Cell.neighbours``).
5. Finite size and discrete time (15–16), with ``Δ_i = s_i + δ̃_i``: when the agent can reach
   the bisector in one step (``Δ_i > d̃ / 2``) the generator moves toward i by twice the
   inflated radius, so that the bisector moves by δ̃_i::

       p̂_j = p̃_j + max(0, min(2 δ̃_i, d̃ − ε)) u      if Δ_i > d̃ / 2,   p̂_j = p̃_j otherwise.

6. The cell (3, 19) is the closed sensing disc intersected with the half-planes
   ``{q : ‖q − p_i‖ ≤ ‖q − p̂_j‖}``, j ∈ Ñ_i. It is built by clipping the disc polygon
   (``circle_points`` vertices on the circle, so inscribed: on the safe side) by each half-plane
   (exact, Sutherland–Hodgman on a convex polygon; in :func:`cells` the discs of all agents are
   clipped together, each one's k-th half-plane at once, with the bits and the vertex order of
   one disc at a time: see :func:`_clip_all`). Every generator is at least ``min(d, ε)``
   from p_i, so the cell always contains p_i; a neighbour believed at exactly p_i (d = 0, no
   direction to keep away from) collapses the cell.
7. Lower height limit (21): the agents of Ñ_i below i (``Δz ≥ 0``) each give
   ``z_j + δ_z + κ σ_z`` (i keeps its body δ_z above j's, with the 3σ margin of both beliefs);
   nobody below allows a descent of at most ``R_sv − κ σ_z(P_i)`` (R_sv = R_cv / 2)::

       z_min = min(z_i, max(0, z_i − max(0, R_sv − κ σ_z(P_i) − w_s),
                                max_j (z_j + δ_z + κ σ_z + w_s,j))).

   with the wind's push: i may be pushed w_s further down than it commands, and an airborne j
   w_s up (w_s,j = 2 w_s; w_s for a j believed landed).

8. ``Cell.near``: the agents of Ñ_i whose bodies already overlap i's horizontally,
   ``d ≤ δ + κ σ_xy(P_i) + δ + κ σ_xy(P_j)`` (no wind push: an overlap now, not a reach;
   candidates for the emergency rule of §IV-E4, which belongs to guidance). They passed the
   vertical filter: agents far above or below are not near.

Safety argument (exact beliefs, bodies initially apart): when the generator is shifted the cell
stays δ̃_i inside i's side of the bisector of p_i and p̃_j; when it is not, every point the agent
can reach in one step (within s_i of p_i) is at least ``d̃/2 − s_i ≥ δ̃_i`` from that bisector;
and the reachable points stay ``δ̃_i`` inside the R_s disc. j does the same on its side (its
projected p̃_i only moves its own bisector further away from i), so the bodies at the end of the
step cannot overlap, and agents not seen (``d̃ ≥ R_c = 2 R_s``) cannot either. Filtering (18) on
p̃_j only prunes: such an agent's bisector lies at or beyond the disc edge whatever the shift.

Ambiguities of the report, and differences from the original code
-----------------------------------------------------------------
* Eq. 20's vertical filter is really applied (code notes §4 bug 3: the original's test was
  always true, so every known agent shrank the cell whatever its height).
* Eq. 17 is applied once, for i's own size, also without neighbours (bug 4: the original shrank
  R_s again inside the loop over neighbours, collapsing it to ε, and never without one). The
  report's case split is inverted; the code's (shrink when ``s_i ≥ R_s − δ̃_i``) is used.
* δ̃_i is used consistently in Δ_i (15), in the shift (16) and in (17); the report writes δ_i in
  (15–16), which would let an uncertain agent's true body cross the bisector. The original used
  δ̃_i with a shift of ``2(δ̃_i + ε)``; here ``2 δ̃_i`` (ε is only a guard against degenerate
  generators).
* Eq. 21, "otherwise" branch: the report writes ``R_sv + κσ_z,i``, the code ``R_sv − κσ_z,i``.
  The code's is the safe one and is used: an agent unsure of its own height descends less, so
  its true lowest point stays at least R_sv (> δ_z) above any agent beyond the vertical filter
  (true gap ≥ R_cv = 2 R_sv), whatever σ; the report's sign would let it go 2κσ_z,i further down.
  In the j-branch both put the margin on the safe side, above j. ``z_min`` is clamped to
  ``[0, z_i]`` (the original skipped the ground clamp when N = 1).
* (18) is tested on p̃_j (after the uncertainty projection, before the discrete-time shift); the
  report writes p̂_j. The cell is the same (see the safety argument), only ``neighbours`` differs:
  the shift would otherwise make agents beyond R_c "neighbours" (Fig 2: agent 2 seeing 1).
* ``σ_xy`` is ``sqrt(λ_max)`` of the horizontal block instead of the largest diagonal entry: the
  same for the diagonal covariances of the report, never smaller when x and y are correlated
  (consensus outputs are not diagonal).
* The emergency test (``near``) requires the vertical filter and inflates j's body by i's
  uncertainty about it (the original ignored altitude and used δ_j). The emergency cell itself
  (recomputed without uncertainties) is left to guidance.
* The original's z_min candidates needed ``d̃ ≤ R_c + κ(σ_j + σ_i)``; here they are the agents of
  Ñ_i below i. sign(0) = 0 where the original divided by zero (NaN).
* The wind's push w_s is not in the report: its cells count the agent's commanded reach and the
  uncertainty of the beliefs, not the displacement the wind causes over the next step, so with
  a 3 m/s gust an agent arriving next to a landed canopy is carried onto it (issue 13: 5
  collisions in 6 runs of the paper's windy case). ``CellConfig.of`` sets w_s = κ σ_w dt.
* Landed agents (``CellConfig.landed_obstacles``, off by default here, on in scenarios:
  ``[avoidance] landed_obstacles``): an agent believed on the ground (``z_j ≤
  landed_altitude_m + κ σ_z(P_j)``) no longer moves, so it is an obstacle, not a peer: its
  half-plane is tangent to its inflated body, ``(q − p̃_j)·u ≥ δ̃_i + δ``, with no one-step shift
  (that shift, for a neighbour that may move toward i, kept an arriving agent about
  2 (s_i + δ̃_i) ≈ 36 m from a landed one, beyond where the guidance wanted it). Safe by the same
  argument: the landed body lies within κσ_j of its belief and i's next position is in the cell.
  With wind, the keep-out counts the push over the agent's response time, ``landed_push_m``
  (``OnboardModel.landed_push_m``), instead of the one-step w_s: a landed canopy does not move,
  so it is the agent alone that must get away from it, and a unicycle facing the wrong way
  first turns round (π / ω_max, 6 s at the report's π/6 rad/s) while the gusts carry it; at
  σ_w = 3 m/s that is κ σ_w √7 = 23.8 m instead of 9 m (issue 13: with the one-step push, 10
  of 100 runs of the paper's windy case had a collision, every one onto a landed canopy). An
  agent already inside a keep-out (its half-plane is then moved to pass ε/2 beside p_i, so the
  cell only lets it move away) is listed in ``Cell.inside`` with its depth, for the escape of
  :mod:`controllers.avoidance`.
* A collapsed cell is ``None`` (the original kept a 62-gon of radius ε). The disc is a regular
  ``circle_points``-gon (the original: 62 vertices). Half-plane clipping replaces
  ``voronoiPolyhedrons`` in a bounding box plus convex hull; the one-neighbour case needs no
  separate branch.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from .model import OnboardModel

__all__ = ["Cell", "CellConfig", "agent_cell", "believed_landed", "cells"]


#: the report's onboard model: the defaults of a cell built without one
_REPORT = OnboardModel()


@dataclass(frozen=True)
class CellConfig:
    """Parameters of the cell of one agent (code notes §1 defaults; validated once).

    ``sensing_range_m`` R_s = R_c / 2 and ``vertical_sensing_range_m`` R_sv = R_cv / 2 follow.
    """

    body_radius_m: float = _REPORT.body_radius_m  # δ, horizontal radius of the body
    body_height_m: float = _REPORT.body_height_m  # δ_z, height of the body (z_th of the code)
    kappa: float = _REPORT.kappa  # κ, coverage factor
    comm_range_m: float = 50.0  # R_c
    vertical_range_m: float = 50.0  # R_cv
    reach_m: float = _REPORT.v_max_mps  # s_i = v_max dt, largest horizontal move in one step
    vertical_reach_m: float = _REPORT.sink_open_mps  # s_z = open sink rate · dt (every agent)
    epsilon: float = 1e-2  # ε, guard of the projections and floor of R̃_s
    circle_points: int = 64  # vertices of the sensing-disc polygon
    #: landed agents (believed at or below landed_altitude_m + κ σ_z) are obstacles, not peers
    landed_obstacles: bool = False
    landed_altitude_m: float = _REPORT.landed_altitude_m
    #: w_s = κ σ_w dt: how far the wind can push the agent over one step, per axis, at κ
    #: (0: the report's cells, which count no disturbance)
    wind_push_m: float = 0.0
    #: the push a landed canopy is kept clear by: the drift before the agent can fly away from
    #: it (OnboardModel.landed_push_m: √7 w_s for a unicycle turning at π/6 rad/s, w_s for the
    #: linear kind); None: w_s
    landed_push_m: float | None = None

    @classmethod
    def of(cls, model: OnboardModel, dt: float, **rest: Any) -> CellConfig:
        """The cell of an agent flying ``model`` with a step of ``dt`` s: its body, κ and
        landed rule, the one-step reaches s = v_max dt and s_z = sink_open dt, the wind's
        push over a step w_s = κ σ_w dt (σ_w: the wind the model believes in) and over the
        agent's response time for the landed keep-out; ``rest``: the other fields (ranges,
        ε, ...)."""
        rest.setdefault("wind_push_m", model.wind_drift_m(1, dt))
        rest.setdefault("landed_push_m", model.landed_push_m(dt))
        return cls(body_radius_m=model.body_radius_m, body_height_m=model.body_height_m,
                   kappa=model.kappa, landed_altitude_m=model.landed_altitude_m,
                   reach_m=model.v_max_mps * dt, vertical_reach_m=model.sink_open_mps * dt,
                   **rest)  # fmt: skip

    def __post_init__(self) -> None:
        if self.landed_push_m is None:
            object.__setattr__(self, "landed_push_m", self.wind_push_m)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "landed_obstacles":
                if not isinstance(value, bool | np.bool_):
                    raise TypeError(f"landed_obstacles must be a bool, not {type(value).__name__}")
                continue
            if f.name == "circle_points":
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise TypeError(f"circle_points must be an int, not {type(value).__name__}")
                if value < 8:
                    raise ValueError(f"circle_points must be >= 8, not {value}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise TypeError(f"{f.name} must be a number, not {type(value).__name__}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, not {value}")
        for name in (
            "body_radius_m",
            "body_height_m",
            "kappa",
            "reach_m",
            "vertical_reach_m",
            "landed_altitude_m",
            "wind_push_m",
            "landed_push_m",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")
        for name in ("comm_range_m", "vertical_range_m", "epsilon"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, not {getattr(self, name)}")
        if self.epsilon >= self.sensing_range_m:
            raise ValueError(
                f"epsilon ({self.epsilon}) must be smaller than the sensing range R_c/2 "
                f"({self.sensing_range_m})"
            )

    @property
    def sensing_range_m(self) -> float:
        """R_s = R_c / 2."""
        return self.comm_range_m / 2.0

    @property
    def vertical_sensing_range_m(self) -> float:
        """R_sv = R_cv / 2."""
        return self.vertical_range_m / 2.0


@dataclass
class Cell:
    """Agent i's cell. Agent indices are swarm indices; ``generators[k]`` belongs to
    ``neighbours[k]``."""

    polygon: Polygon | None  # horizontal cell (m), None when it collapsed to the point p_i
    z_min: float  # lower height limit (m)
    neighbours: list[int]  # Ñ_i, eqs 18 and 20, sorted: the generators of the cell
    near: list[int]  # agents of Ñ_i whose bodies overlap i's horizontally (emergency)
    sensing_radius: float  # R̃_s (m), eq. 17
    generators: np.ndarray  # (K, 2) p̂_j (m), eqs 14–16
    inflated_radius: float  # δ̃_i (m), eq. 13
    #: landed agents of Ñ_i whose keep-out i is inside (the wind carried it in): their
    #: half-planes pass through p_i
    inside: list[int] = field(default_factory=list)
    inside_depth: list[float] = field(default_factory=list)  # how deep, m, per ``inside``

    @property
    def collapsed(self) -> bool:
        """True when the cell is the point p_i (the agent must not move horizontally)."""
        return self.polygon is None


def _sigma_xy(cov: np.ndarray) -> np.ndarray:
    """Largest standard deviation of the horizontal block, sqrt(λ_max(P[:2, :2])), (...)."""
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    lam = 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)
    return np.sqrt(np.maximum(lam, 0.0))


def _sigma_z(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(cov[..., 2, 2], 0.0))


def believed_landed(z: np.ndarray, cov: np.ndarray | None, altitude_m: float,
                    kappa: float) -> np.ndarray:  # fmt: skip
    """Which beliefs put their agent on the ground: ``z ≤ altitude_m + κ σ_z``.

    z : (...) believed altitudes, m; cov : (..., 3, 3) their covariances, m² (None: σ_z = 0).
    Shared by the cells (a landed agent is an obstacle) and the guidance (it is fixed).
    """
    limit = altitude_m if cov is None else altitude_m + kappa * _sigma_z(np.asarray(cov))
    return np.asarray(z) <= limit


@functools.lru_cache(maxsize=8)
def _unit_circle(n: int) -> np.ndarray:
    """(n, 2) counter-clockwise vertices of the regular n-gon inscribed in the unit circle
    (made once per n; read-only)."""
    angle = 2.0 * np.pi * np.arange(n) / n
    circle = np.column_stack((np.cos(angle), np.sin(angle)))
    circle.setflags(write=False)
    return circle


def _clip(vertices: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Convex polygon (M, 2) counter-clockwise, clipped to {q : normal·q ≤ offset}."""
    s = vertices @ normal - offset
    inside = s <= 0.0
    if inside.all():
        return vertices
    if not inside.any():
        return vertices[:0]
    nxt = np.arange(1, len(s) + 1)
    nxt[-1] = 0
    crossing = np.flatnonzero(inside != inside[nxt])  # s and s[nxt] differ in sign there
    out = np.concatenate((vertices, np.empty_like(vertices)), axis=1)  # (M, 4): vertex, cut
    t = s[crossing] / (s[crossing] - s[nxt[crossing]])
    a = vertices[crossing]
    out[crossing, 2:] = a + t[:, None] * (vertices[nxt[crossing]] - a)
    keep = np.zeros((len(s), 2), dtype=bool)
    keep[:, 0] = inside
    keep[crossing, 1] = True
    return out.reshape(-1, 2)[keep.ravel()]


def _clip_all(vertices: np.ndarray, length: np.ndarray, normal: np.ndarray,
              offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """A convex polygons at once, each clipped to its half-plane {q : normal[a]·q ≤ offset[a]}:
    row a of ``vertices`` (A, M, 2) holds polygon a's ``length[a]`` vertices counter-clockwise
    (the rest is padding). Returns the clipped polygons the same way, (A, M', 2) and (A,).

    Row a is what :func:`_clip` makes of ``vertices[a, :length[a]]``, to the bit and in the same
    order (but for a single vertex, which stays one at most: never a cell): the products are
    one BLAS matrix-vector product per row (a stacked matmul), as ``vertices @ normal`` for one
    polygon (each product row depends on its own vertex only, not on the padding); the
    crossing points are the same elementwise operations, made on every edge and kept on the
    crossing ones (the others may divide by zero: call it under
    ``np.errstate(divide="ignore", invalid="ignore")``)."""
    n_poly, m = vertices.shape[:2]
    if m == 0:
        return vertices, length
    s = np.matmul(vertices, normal[:, :, None]).reshape(n_poly, m)
    s -= offset[:, None]
    # the next vertex on the ring, as a flat index: i + 1, and 0 after the last (padding: any)
    start = np.arange(0, n_poly * m, m)
    nxt = np.arange(1, n_poly * m + 1)
    nxt[start + np.maximum(length, 1) - 1] = start
    inside = s <= 0.0
    inside &= np.arange(m) < length[:, None]  # padding: outside, and its next vertex too
    kept = np.empty((n_poly, m, 2), bool)  # the vertex, then the cut on the edge to the next
    kept[:, :, 0] = inside
    np.not_equal(inside, inside.take(nxt, mode="clip").reshape(n_poly, m), out=kept[:, :, 1])
    kept[:, -1, 1] &= length == m  # the padding's last edge, to the next row
    t = s / (s - s.take(nxt, mode="clip").reshape(n_poly, m))
    both = np.empty((n_poly, m, 2, 2))  # the points moved as complex numbers: 1-d gathers
    both[:, :, 0] = vertices
    np.add(vertices, t[:, :, None] * (_as_points(vertices).take(nxt, mode="clip").view(float)
                                      .reshape(n_poly, m, 2) - vertices), out=both[:, :, 1])
    # compacted row by row, in order
    new_length = np.add.reduce(kept.reshape(n_poly, 2 * m), axis=1)
    m_new = int(new_length.max())
    clipped = np.zeros((n_poly, m_new, 2))
    if m_new:
        _as_points(clipped)[(np.arange(m_new) < new_length[:, None]).reshape(-1)] = (
            _as_points(both).compress(kept.reshape(-1)))
    return clipped, new_length


def _as_points(xy: np.ndarray) -> np.ndarray:
    """The points of a C-contiguous (..., 2) float array as a flat complex view (the same
    memory: a gather or a scatter of points moves both coordinates at once, bit for bit)."""
    return xy.reshape(-1).view(np.complex128)


def _clipped_discs(centre: np.ndarray, radius: np.ndarray, blocked: np.ndarray,
                   owner: np.ndarray, cutting: np.ndarray, normal: np.ndarray,
                   offset: np.ndarray, circle: np.ndarray) -> list[Polygon | None]:  # fmt: skip
    """Every agent's cell polygon (None: blocked, or clipped to less than a triangle or to no
    area): the disc ``circle * radius[a]`` clipped by the half-planes {q : normal[m]·q ≤
    offset[m]} of its ``cutting`` pairs m (``owner[m] = a``), in the pairs' order, then moved to
    ``centre[a]``. The agents are clipped together, the k-th half-plane of all those that have
    one at once (:func:`_clip_all`; the agents sorted by their number of half-planes, so that
    those still cutting are the first rows); the polygons are made at once."""
    polygons: list[Polygon | None] = [None] * len(centre)
    free = (~blocked).nonzero()[0]
    if not len(free):
        return polygons
    cuts = cutting.nonzero()[0]  # grouped by owner, in the pairs' order within each
    m = len(circle)
    agents, rows, width = free, len(cuts), m + 1
    if rows:
        n_cuts = np.bincount(owner[cuts], minlength=len(centre))
        first = n_cuts.cumsum() - n_cuts  # where each agent's half-planes start in ``cuts``
        agents = free[(-n_cuts[free]).argsort(kind="stable")]  # the most half-planes first
        n_cuts = n_cuts[agents]
        rows, width = int(np.count_nonzero(n_cuts)), width + int(n_cuts[0])
    # every agent's polygon, padded; a clipping adds one vertex at most, the ring's end one more
    rings = np.zeros((len(agents), width, 2))
    discs = circle * radius.take(agents)[:, None, None]
    rings[:, :m] = discs
    length = np.full(len(agents), m)
    if rows:
        first = first.take(agents[:rows])
        vertices, clipped = discs[:rows], length[:rows]  # C-contiguous: the fast gathers
        k = 0
        with np.errstate(divide="ignore", invalid="ignore"):
            while rows:
                pair = cuts[first[:rows] + k]
                if rows == 1:  # one polygon: the plain clipping is cheaper
                    one = _clip(vertices[0, : clipped[0]], normal[pair[0]], offset[pair[0]])
                    vertices, clipped = one[None], np.array([len(one)])
                else:
                    vertices, clipped = _clip_all(vertices, clipped, normal.take(pair, axis=0),
                                                  offset.take(pair))  # fmt: skip
                k += 1
                done, rows = rows, int(np.count_nonzero(n_cuts[:rows] > k))
                if vertices.shape[1] >= rings.shape[1]:  # more cuts than half-planes: degenerate
                    rings = np.concatenate((rings, np.zeros(
                        (len(rings), vertices.shape[1] + 1 - rings.shape[1], 2))), axis=1)
                rings[rows:done, : vertices.shape[1]] = vertices[rows:]
                length[rows:done] = clipped[rows:]
                vertices, clipped = vertices[:rows], clipped[:rows]
    # moved to the centres and closed as shapely.linearrings closes them (the first vertex
    # repeated at the end, unless the ring is closed already and not a triangle); less than a
    # triangle: no polygon
    points = _as_points(rings).reshape(rings.shape[:2])
    points += _as_points(np.ascontiguousarray(centre)).take(agents)[:, None]  # x + x, y + y
    each = np.arange(len(agents))
    points[each, length] = points[:, 0]
    length += (length == 3) | (points[each, np.maximum(length - 1, 0)] != points[:, 0])
    length[length < 4] = 0
    made_ = length > 0
    ends = length[made_].cumsum()
    made = shapely.from_ragged_array(
        shapely.GeometryType.POLYGON,
        points.reshape(-1).compress((np.arange(points.shape[1]) < length[:, None]).reshape(-1))
        .view(float).reshape(-1, 2),
        (np.concatenate(([0], ends)), np.arange(len(ends) + 1)))  # fmt: skip
    for a, polygon, area in zip(agents[made_].tolist(), made.tolist(),
                                shapely.area(made).tolist(), strict=True):  # fmt: skip
        if area > 0.0:
            polygons[a] = polygon
    return polygons


def _cell_from_candidates(
    p_i: np.ndarray,
    cov_ii: np.ndarray,
    idx: np.ndarray,
    p_j: np.ndarray,
    cov_j: np.ndarray,
    s_z_i: float,
    s_z_j: np.ndarray,
    cfg: CellConfig,
    circle: np.ndarray,
    drift_i: float = 0.0,
) -> Cell:
    """The cell from i's own belief and those about candidate agents ``idx`` (sorted, K)."""
    return _cells_from_candidates(
        p_i[None, :], cov_ii[None, :, :], np.zeros(len(idx), int), idx, p_j, cov_j,
        np.array([s_z_i]), s_z_j, cfg, circle, np.array([drift_i]),
    )[0]  # fmt: skip


def _cells_from_candidates(
    p_i: np.ndarray,
    cov_ii: np.ndarray,
    owner: np.ndarray,
    idx: np.ndarray,
    p_j: np.ndarray,
    cov_j: np.ndarray,
    s_z_i: np.ndarray,
    s_z_j: np.ndarray,
    cfg: CellConfig,
    circle: np.ndarray,
    drift_i: np.ndarray,
    sigma_j: np.ndarray | None = None,
    sigma_i: np.ndarray | None = None,
) -> list[Cell]:
    """The cells of A agents from their own beliefs, ``p_i`` (A, 3), ``cov_ii`` (A, 3, 3),
    ``s_z_i`` (A,), ``drift_i`` (A,), and the P candidate pairs: agent ``owner[m]`` (sorted)
    about agent ``idx[m]`` (sorted within each owner), ``p_j`` (P, 3), ``cov_j`` (P, 3, 3),
    ``s_z_j`` (P,), and optionally σ_xy(``cov_j``) (P,) and σ_xy(``cov_ii``) (A,). Every step of the
    module docstring runs over all agents or all pairs at once, as for one agent elementwise;
    the discs are clipped by the k-th half-plane of every agent at once and the polygons made
    at once (:func:`_clipped_discs`), with the bits of the clipping of one disc at a time."""
    n_agents = len(p_i)
    kappa, eps, push = cfg.kappa, cfg.epsilon, cfg.wind_push_m
    body_i = cfg.body_radius_m + kappa * (_sigma_xy(cov_ii) if sigma_i is None else sigma_i)  # (13)
    delta_i = body_i + push + drift_i  # (13) with the wind's push over the step
    sigma_z_i = _sigma_z(cov_ii)

    shrunk = cfg.sensing_range_m - delta_i  # (17), once, for i's own size
    reaches = cfg.reach_m >= shrunk
    collapsed = reaches & (shrunk < eps)
    r_s = np.where(reaches, np.maximum(eps, shrunk), cfg.sensing_range_m)

    # (14) projection of the neighbours toward i by i's uncertainty about them
    p_o = p_i.take(owner, axis=0)  # the owner's own belief, per pair
    v = p_o[:, :2] - p_j[:, :2]
    d = np.hypot(v[:, 0], v[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(d[:, None] > 0.0, v / d[:, None], 0.0)
    if sigma_j is None:
        sigma_j = _sigma_xy(cov_j)
    proj = np.maximum(0.0, np.minimum(d - eps, kappa * sigma_j))
    d_tilde = d - proj

    # (18) horizontal and (20) vertical neighbour filters
    dz = p_o[:, 2] - p_j[:, 2]
    sigma_z_j = _sigma_z(cov_j)
    sigma_z = sigma_z_i[owner] + sigma_z_j
    vertical = np.abs(dz) < (cfg.vertical_range_m + kappa * sigma_z
                             + np.sign(dz) * (s_z_i[owner] - s_z_j))  # fmt: skip
    keep = (d_tilde < cfg.comm_range_m) & vertical

    # (15–16) finite size and discrete time
    shifted = (cfg.reach_m + delta_i)[owner] > d_tilde / 2.0
    shift = np.where(shifted, np.maximum(0.0, np.minimum((2.0 * delta_i)[owner], d_tilde - eps)),
                     0.0)  # fmt: skip
    gen_dist = d_tilde - shift  # ‖p_i − p̂_j‖
    generators = p_j[:, :2] + (proj + shift)[:, None] * u

    near = keep & (d <= (body_i + cfg.body_radius_m)[owner] + kappa * sigma_j)

    # (21) lower height limit, with the wind's push on i (down) and on an airborne j (up)
    z_i = p_i[:, 2]
    floor = z_i - np.maximum(0.0, cfg.vertical_sensing_range_m - kappa * sigma_z_i - push)
    below = keep & (dz >= 0.0)
    pushes = push
    landed = None
    if push > 0.0 or cfg.landed_obstacles:
        landed = p_j[:, 2] <= cfg.landed_altitude_m + kappa * sigma_z_j  # believed_landed
    some_landed = landed is not None and bool(landed.any())
    if push > 0.0:  # (the same products as an array of 2's would give, without a landed one)
        pushes = push * np.where(landed, 1.0, 2.0) if some_landed else push * 2.0
    top = np.full(n_agents, -np.inf)  # (stays -inf, so leaves the floor, without one below)
    np.maximum.at(top, owner[below], (p_j[:, 2] + cfg.body_height_m + kappa * sigma_z
                                      + pushes)[below])  # fmt: skip
    floor = np.maximum(floor, top)
    z_min = np.minimum(z_i, np.maximum(0.0, floor))

    # (3, 19) the disc clipped by the half-planes n·(q − p_i) ≤ ‖p_i − p̂_j‖ / 2, n = −u; a
    # landed agent is an obstacle, not a peer: the half-plane is tangent to its inflated body
    offset = gen_dist / 2.0
    inside = np.zeros(len(idx), bool)
    gap = None
    if cfg.landed_obstacles and some_landed:  # (else nothing would change)
        gap = d_tilde - delta_i[owner] - cfg.body_radius_m - (cfg.landed_push_m - push)
        body = np.maximum(gap, 0.5 * np.minimum(d_tilde, eps))
        inside = keep & landed & (gap < 0.0)
        offset = np.where(landed, body, offset)
        generators = np.where(landed[:, None], p_o[:, :2] - 2.0 * offset[:, None] * u,
                              generators)  # fmt: skip
    blocked = collapsed | (np.bincount(owner[keep & (d <= 0.0)], minlength=n_agents) > 0)
    cutting = keep & (offset < r_s[owner]) & ~blocked[owner]
    polygons = _clipped_discs(p_i[:, :2], r_s, blocked, owner, cutting, -u, offset, circle)

    # the cells: every agent's share of the pairs' lists, by slicing lists made at once
    counts = np.zeros((3, len(idx) + 1), np.intp)  # how many pairs kept, near, inside so far
    flags = np.empty((3, len(idx)), bool)
    flags[0], flags[1], flags[2] = keep, near, inside
    flags.cumsum(axis=1, out=counts[:, 1:])
    keep_at, near_at, inside_at = counts[:, owner.searchsorted(np.arange(n_agents + 1))].tolist()
    neighbours, near_all, inside_all = idx[keep].tolist(), idx[near].tolist(), idx[inside].tolist()
    depth = (-gap[inside]).tolist() if gap is not None else []
    kept_generators = generators.compress(keep, axis=0)
    out = [  # (positional: the fields' order, the cheaper call)
        Cell(polygon, z, neighbours[lo:hi], near_all[near_lo:near_hi], radius,
             kept_generators[lo:hi], inflated, inside_all[in_lo:in_hi], depth[in_lo:in_hi])
        for polygon, z, radius, inflated, lo, hi, near_lo, near_hi, in_lo, in_hi in zip(
            polygons, z_min.tolist(), r_s.tolist(), delta_i.tolist(), keep_at[:-1], keep_at[1:],
            near_at[:-1], near_at[1:], inside_at[:-1], inside_at[1:], strict=True)
    ]  # fmt: skip
    return out


def _vertical_reach(n: int, cfg: CellConfig, vertical_reach_m: np.ndarray | None) -> np.ndarray:
    if vertical_reach_m is None:
        return np.full(n, cfg.vertical_reach_m)
    s_z = np.asarray(vertical_reach_m, dtype=float)
    if s_z.shape != (n,):
        raise ValueError(f"vertical_reach_m must have shape ({n},), not {s_z.shape}")
    if not np.all(np.isfinite(s_z)) or np.any(s_z < 0):
        raise ValueError("vertical_reach_m must be finite and >= 0")
    return s_z


def _check_beliefs(mean: np.ndarray, cov: np.ndarray, known: np.ndarray, lead: tuple,
                   finite: bool = True) -> None:  # fmt: skip
    """The shapes, and (``finite``) that the beliefs about known agents are finite."""
    if mean.shape != (*lead, 3):
        raise ValueError(f"mean must have shape {(*lead, 3)}, not {mean.shape}")
    if cov.shape != (*lead, 3, 3):
        raise ValueError(f"cov must have shape {(*lead, 3, 3)}, not {cov.shape}")
    if known.shape != lead or known.dtype != bool:
        raise ValueError(
            f"known must be a bool array of shape {lead}, not {known.dtype} {known.shape}"
        )
    if not finite:
        return
    for name, a in (("mean", mean), ("cov", cov)):
        if not np.isfinite(a).all() and not np.isfinite(a[known]).all():
            raise ValueError(f"{name}: the beliefs about known agents must be finite")


def agent_cell(
    i: int,
    mean_i: np.ndarray,
    cov_i: np.ndarray,
    known_i: np.ndarray,
    cfg: CellConfig,
    *,
    vertical_reach_m: np.ndarray | None = None,
    drift_m: float = 0.0,
) -> Cell:
    """Agent i's cell and lower height limit from its own beliefs (module docstring, eqs 13–21).

    Parameters
    ----------
    i : agent index.
    mean_i : (N, 3) m, what i believes about every agent (row i of the swarm's ``mean``).
    cov_i : (N, 3, 3) m², the covariances of those beliefs.
    known_i : (N,) bool, which agents i knows; ``known_i[i]`` must be True.
    cfg : the swarm's :class:`CellConfig`.
    vertical_reach_m : optional (N,) m, s_z of every agent (default ``cfg.vertical_reach_m``).
    drift_m : m, how far the mean wind carries i over the step beyond what its command can
        cancel (the low level's; added to δ̃_i like the push w_s).
    """
    mean_i = np.asarray(mean_i, dtype=float)
    cov_i = np.asarray(cov_i, dtype=float)
    known_i = np.asarray(known_i)
    n = len(mean_i)
    _check_beliefs(mean_i, cov_i, known_i, (n,))
    i = operator.index(i)
    if not 0 <= i < n:
        raise ValueError(f"i must be in [0, {n}), not {i}")
    if not known_i[i]:
        raise ValueError(f"agent {i} must know itself (known_i[{i}] is False)")
    s_z = _vertical_reach(n, cfg, vertical_reach_m)
    idx = np.flatnonzero(known_i)
    idx = idx[idx != i]
    return _cell_from_candidates(
        mean_i[i], cov_i[i], idx, mean_i[idx], cov_i[idx], float(s_z[i]), s_z[idx], cfg,
        _unit_circle(cfg.circle_points), _drift(drift_m),
    )  # fmt: skip


def cells(
    mean: np.ndarray,
    cov: np.ndarray,
    known: np.ndarray,
    cfg: CellConfig,
    *,
    vertical_reach_m: np.ndarray | None = None,
    drift_m: np.ndarray | None = None,
) -> list[Cell]:
    """Every agent's cell, ``cells(...)[i] == agent_cell(i, mean[i], cov[i], known[i], cfg)``.

    Shapes (DESIGN §4): ``mean (N, N, 3)`` m, ``cov (N, N, 3, 3)`` m², ``known (N, N)`` bool,
    ``[i, j]`` = agent i's belief about agent j; ``vertical_reach_m`` optional (N,) m;
    ``drift_m`` optional (N,) m, each agent's uncancelled wind drift (:func:`agent_cell`).

    Candidates: a belief can pass (18) only if ``d − κσ_xy(P_j) < R_c``. That test runs once,
    vectorized over the known beliefs of the swarm only (the pairs of ``known``, not all N²),
    then the cells of all agents are built from their candidates at once
    (:func:`_cells_from_candidates`), so the work per agent depends on its neighbours, not on
    N (but for finding the known pairs in ``known``).
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    known = np.asarray(known)
    n = len(mean)
    _check_beliefs(mean, cov, known, (n, n), finite=False)
    # the known beliefs, row-major (grouped by row) and gathered by flat index: only those are
    # read, and checked (the N² others may hold anything)
    flat = np.flatnonzero(known)
    rows = flat // n
    cols = flat - rows * n
    other = rows != cols
    flat, rows, cols = flat[other], rows[other], cols[other]
    beliefs = np.concatenate((np.arange(0, n * n, n + 1), flat))  # own ones, then the pairs'
    means, covs = _gather(mean, beliefs), _gather(cov, beliefs)
    own_known = known.diagonal()
    for name, a in (("mean", means), ("cov", covs)):  # as _check_beliefs: the known ones
        if not np.isfinite(a).all() and not (np.isfinite(a[n:]).all()
                                             and np.isfinite(a[:n][own_known]).all()):  # fmt: skip
            raise ValueError(f"{name}: the beliefs about known agents must be finite")
    if not own_known.all():
        raise ValueError("every agent must know itself (known[i, i] must be True)")
    s_z = _vertical_reach(n, cfg, vertical_reach_m)
    circle = _unit_circle(cfg.circle_points)
    drift = np.zeros(n) if drift_m is None else np.asarray(drift_m, float)
    if drift.shape != (n,) or not (drift.min(initial=0.0) >= 0.0  # NaN fails both tests
                                   and drift.max(initial=0.0) < np.inf):  # fmt: skip
        raise ValueError(f"drift_m must be (N,) finite and >= 0, N = {n}")

    sigmas = _sigma_xy(covs)
    p, pair_mean, pair_cov, sigma = means[:n], means[n:], covs[n:], sigmas[n:]
    d = np.hypot(pair_mean[:, 0] - p[rows, 0], pair_mean[:, 1] - p[rows, 1])
    candidate = d < (cfg.comm_range_m + cfg.kappa * sigma) * (1.0 + 1e-9) + 1e-9  # (18) can hold
    cols = cols[candidate]

    return _cells_from_candidates(
        p, covs[:n], rows[candidate], cols, pair_mean.compress(candidate, axis=0),
        pair_cov.compress(candidate, axis=0), s_z, s_z[cols], cfg, circle, drift,
        sigma[candidate], sigmas[:n],
    )  # fmt: skip


def _gather(beliefs: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """The beliefs (N, N, ...) ``[i, j]`` at the flat indices ``i N + j``."""
    n = len(beliefs)
    if beliefs.flags.c_contiguous:
        return beliefs.reshape(n * n, *beliefs.shape[2:]).take(flat, axis=0)
    return beliefs[flat // n, flat % n]


def _drift(value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"drift_m must be finite and >= 0, not {value}")
    return value
