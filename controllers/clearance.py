"""The nearest point clear of a set of discs (not in the report; issues 16 and 17).

Used for the goals kept off landed canopies (:func:`controllers.guidance.keep_clear`) and for
the escape out of landed canopies' keep-outs (:mod:`controllers.avoidance`). The set of points
clear of finitely many open discs is closed and unbounded, so a nearest one to any point ``g``
exists; it is ``g`` itself when ``g`` is clear, and otherwise lies on the boundary of the
union of the discs: either inside an arc of one circle, where the nearest point of that circle
is the radial projection of ``g`` (the only point of the circle where the distance to ``g`` is
smallest), or at a corner, where two circles cross. So the nearest clear point is the nearest
clear one of: the radial projections of ``g`` on every circle and the crossings of every pair
of circles. That is exact, where pushing ``g`` out of one disc after another is not: in a field
of overlapping discs (a ring of landed canopies round the target, a 1000-agent landing) the
pushes bounce between them and may stop inside one.

Only discs near ``g`` can matter: with the discs taken nearest first, once the nearest clear
point q of the first K is closer to ``g`` than the (K+1)-th disc's near edge, no further disc
covers q. K starts at 16 and doubles up to ``MAX_DISCS`` (128); beyond that the point clear of
the 128 nearest discs is returned (inside a landed crowd of more than 128 canopies, 128 of
them close round the goal; the avoidance's keep-outs still hold).
"""

from __future__ import annotations

import numpy as np

__all__ = ["nearest_clear", "MAX_DISCS"]

#: the most discs looked at, nearest first (module docstring)
MAX_DISCS = 128


def _candidates(g: np.ndarray, c: np.ndarray, r: np.ndarray, side: np.ndarray) -> np.ndarray:
    """(P, 2): the radial projections of g on every circle (along ``side`` where g is on the
    centre) and the crossings of every pair of circles that cross."""
    v = g - c
    d = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
    on = d < 1e-9
    if on.any():
        v = np.where(on[:, None], side, v)
        d = np.where(on, np.hypot(v[:, 0], v[:, 1]), d)
    radial = c + r[:, None] * v / d[:, None]  # (as c + r v / |v| per component)
    m = len(c)
    if m < 2:
        return radial
    i, j = np.triu_indices(m, 1)
    w = c[j] - c[i]
    s = np.hypot(w[:, 0], w[:, 1])
    ok = (s < r[i] + r[j]) & (s > np.abs(r[i] - r[j])) & (s > 1e-12)
    i, j, w, s = i[ok], j[ok], w[ok], s[ok]
    a = (s * s + r[i] * r[i] - r[j] * r[j]) / (2.0 * s)
    h = np.sqrt(np.maximum(r[i] * r[i] - a * a, 0.0))
    u = w / s[:, None]
    base = c[i] + a[:, None] * u
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    return np.concatenate([radial, base + h[:, None] * normal, base - h[:, None] * normal])


def nearest_clear(point, centres, radius, toward=None) -> np.ndarray:
    """The point nearest to ``point`` (2,) at least ``radius`` (a number, or one per disc)
    from every one of ``centres`` (M, 2); ``point`` itself when it is already. ``toward`` (2,):
    where ``point`` lies on a centre, it leaves that disc on the side of ``toward`` (the
    agent's position: no need to fly over the canopy), +x when that is the centre too.

    Exact for up to ``MAX_DISCS`` discs near ``point`` (module docstring)."""
    g = np.asarray(point, float).reshape(2)
    c = np.asarray(centres, float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radius, float), (len(c),)).astype(float)
    if len(c) == 0:
        return g.copy()
    dx, dy = g[0] - c[:, 0], g[1] - c[:, 1]
    if np.all(dx * dx + dy * dy >= r * r):
        return g.copy()
    gap = np.sqrt(dx * dx + dy * dy) - r
    side = np.array([1.0, 0.0])
    if toward is not None:
        t = np.asarray(toward, float).reshape(2)
        # each centre's own side: from the centre toward the agent
        side_all = t - c
        far = np.hypot(side_all[:, 0], side_all[:, 1]) >= 1e-9
        side_all[~far] = side
    else:
        side_all = np.broadcast_to(side, c.shape)
    order = np.argsort(gap, kind="stable")
    k = min(16, len(c))
    while True:
        sub = order[:k]
        cand = _candidates(g, c[sub], r[sub], side_all[sub])
        # clear of the discs looked at (a small tolerance: the corners lie on two circles)
        dx = cand[:, None, 0] - c[sub][None, :, 0]
        dy = cand[:, None, 1] - c[sub][None, :, 1]
        slack = np.hypot(dx, dy) - r[sub][None, :]
        tol = 1e-9 * max(1.0, float(r[sub].max()))
        clear = slack.min(axis=1) >= -tol
        dist = np.hypot(cand[:, 0] - g[0], cand[:, 1] - g[1])
        dist = np.where(clear, dist, np.inf)
        best = int(np.argmin(dist))
        if k >= len(c) or k >= MAX_DISCS:
            return cand[best].copy()
        # every disc not looked at has its near edge beyond the point found: done
        if dist[best] <= gap[order[k]]:
            return cand[best].copy()
        k = min(2 * k, len(c), MAX_DISCS)
