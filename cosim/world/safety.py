"""Safety monitor (observer): pairwise separation on the true states, at every step and at the
closest approach between steps (positions interpolated linearly over the step).

A collision (report §V, impact_detection): horizontal distance below two body radii AND vertical
gap below the body height, at the same instant. A near miss: the same with both thresholds
widened by ``near_miss_m``. Unlike the original code, two landed agents (Δz = 0) do count.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SafetyMonitor", "Encounter", "overlap_in_step"]


def _interval_quadratic(a: np.ndarray, b: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pair, the s-interval where |a + s b| < r (a, b: (M, 2)); empty as (1, 0)."""
    A = np.einsum("ij,ij->i", b, b)
    B = 2 * np.einsum("ij,ij->i", a, b)
    C = np.einsum("ij,ij->i", a, a) - r * r
    lo = np.full(len(a), 1.0)
    hi = np.zeros(len(a))
    still = A < 1e-15
    lo[still & (C < 0)] = -np.inf
    hi[still & (C < 0)] = np.inf
    moving = ~still
    disc = B[moving] ** 2 - 4 * A[moving] * C[moving]
    ok = disc > 0
    idx = np.flatnonzero(moving)[ok]
    sq = np.sqrt(disc[ok])
    lo[idx] = (-B[idx] - sq) / (2 * A[idx])
    hi[idx] = (-B[idx] + sq) / (2 * A[idx])
    return lo, hi


def _interval_linear(c: np.ndarray, e: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pair, the s-interval where |c + s e| < h."""
    lo = np.full(len(c), -np.inf)
    hi = np.full(len(c), np.inf)
    moving = np.abs(e) > 1e-15
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s1 = (-h - c) / e
        s2 = (h - c) / e
    lo[moving] = np.minimum(s1, s2)[moving]
    hi[moving] = np.maximum(s1, s2)[moving]
    still = ~moving & (np.abs(c) >= h)
    lo[still], hi[still] = 1.0, 0.0
    return lo, hi


def overlap_in_step(d0: np.ndarray, d1: np.ndarray, radius: float, height: float) -> np.ndarray:
    """For relative positions d0 -> d1 (M, 3) moving linearly over a step, whether at some
    instant s in [0, 1] the horizontal distance is < radius and the vertical gap < height."""
    a, b = d0[:, :2], (d1 - d0)[:, :2]
    h_lo, h_hi = _interval_quadratic(a, b, radius)
    v_lo, v_hi = _interval_linear(d0[:, 2], (d1 - d0)[:, 2], height)
    lo = np.maximum(np.maximum(h_lo, v_lo), 0.0)
    hi = np.minimum(np.minimum(h_hi, v_hi), 1.0)
    return lo < hi


def _closest_distance(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Minimum 3D distance over the step for linear relative motion, shape (M,)."""
    e = d1 - d0
    ee = np.einsum("ij,ij->i", e, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ee > 1e-15, -np.einsum("ij,ij->i", d0, e) / ee, 0.0)
    s = np.clip(s, 0.0, 1.0)
    return np.linalg.norm(d0 + s[:, None] * e, axis=1)


@dataclass(frozen=True)
class Encounter:
    kind: str  # "collision" | "near_miss"
    t_ns: int
    i: int
    j: int


@dataclass
class SafetyMonitor:
    """Observer of the true positions; counts collisions and near misses (new encounters only:
    a pair that stays in contact counts once until it separates; a near miss is an entry into
    the widened zone without contact, so leaving a contact through the margin is not one)."""

    n: int
    body_radius_m: float
    body_height_m: float
    near_miss_m: float
    min_separation_m: float = np.inf
    separation_m: float = np.inf  # the closest approach of two agents over the last step
    collisions: int = 0
    near_misses: int = 0
    encounters: list[Encounter] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._i, self._j = np.triu_indices(self.n, k=1)
        self._in_collision = np.zeros(len(self._i), bool)
        self._in_near = np.zeros(len(self._i), bool)

    def observe(self, t_ns: int, before: np.ndarray, after: np.ndarray) -> list[Encounter]:
        """Positions (N, 3) at the start and the end of the step ending at t_ns."""
        if len(self._i) == 0:
            return []
        d0 = before[self._j] - before[self._i]
        d1 = after[self._j] - after[self._i]
        self.separation_m = float(_closest_distance(d0, d1).min())
        self.min_separation_m = min(self.min_separation_m, self.separation_m)
        collide = overlap_in_step(d0, d1, 2 * self.body_radius_m, self.body_height_m)
        wide = overlap_in_step(d0, d1, 2 * self.body_radius_m + self.near_miss_m,
                               self.body_height_m + self.near_miss_m) | collide  # fmt: skip
        near = wide & ~collide
        new: list[Encounter] = []
        for kind, now, state, zone in (("collision", collide, self._in_collision, collide),
                                       ("near_miss", near, self._in_near, wide)):  # fmt: skip
            for p in np.flatnonzero(now & ~state):
                new.append(Encounter(kind, t_ns, int(self._i[p]), int(self._j[p])))
            state[:] = zone  # _in_near: inside the widened zone, contact included
        self.collisions += sum(e.kind == "collision" for e in new)
        self.near_misses += sum(e.kind == "near_miss" for e in new)
        self.encounters.extend(new)
        return new
