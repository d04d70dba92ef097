"""A closed-loop simulator of the unicycle law (report eq. 10), the test reference of the
truncated ice-cream cone (tests/controllers/test_lowlevel.py): not onboard software."""

from __future__ import annotations

import math

import numpy as np

from controllers.lowlevel import _as_xy, _positive

__all__ = ["simulate_unicycle"]


def simulate_unicycle(
    x,
    theta: float,
    goal,
    k_v: float,
    k_omega: float,
    v_max: float,
    omega_max: float,
    duration_s: float,
    dt: float = 1e-3,
    stop_radius_m: float = 0.0,
) -> np.ndarray:
    """Closed loop of eq. (10) toward a fixed goal: the law is re-evaluated every ``dt`` and held
    over the step, integrated exactly (an arc of a circle per step). No noise, no wind.

    v_max, omega_max may be ``inf`` (the unclipped law of the cone theorem). Stops early once the
    goal is within ``stop_radius_m``. Returns the positions (K, 2), m, starting with x.
    """
    px, py = (float(c) for c in _as_xy("x", x))
    gx, gy = (float(c) for c in _as_xy("goal", goal))
    th = float(theta)
    dt = _positive("dt", dt)
    n_steps = int(math.ceil(_positive("duration_s", duration_s) / dt - 1e-9))
    k_v, k_omega = _positive("k_v", k_v), _positive("k_omega", k_omega)
    v_max = _positive("v_max", v_max, allow_inf=True)
    omega_max = _positive("omega_max", omega_max, allow_inf=True)
    out = [(px, py)]
    cos, sin, atan2, hypot = math.cos, math.sin, math.atan2, math.hypot
    for _ in range(n_steps):
        ex, ey = gx - px, gy - py
        if hypot(ex, ey) <= stop_radius_m:
            break
        c, s = cos(th), sin(th)
        along, across = c * ex + s * ey, -s * ex + c * ey
        v = min(k_v * max(0.0, along), v_max)
        om = min(max(k_omega * atan2(across, along), -omega_max), omega_max)
        half = 0.5 * om * dt
        chord = v * dt * (sin(half) / half if abs(half) > 1e-12 else 1.0)
        mid = th + half
        px += chord * cos(mid)
        py += chord * sin(mid)
        th += om * dt
        out.append((px, py))
    return np.asarray(out)
