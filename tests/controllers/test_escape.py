"""The escape command of a unicycle in the emergency (controllers.lowlevel.escape_command, wired
in controllers.avoidance as ``escape_turn``): the fastest turn toward the escape direction and
the fastest forward speed whose held arc stays in the cell. Checked against the geometry (the
arc, sampled far more finely than the command samples it, lies in the cell), the turn law
written out; tests/cosim/test_avoidance_run.py flies it in the report's Fig 4 wind."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from controllers.lowlevel import escape_command

V_MAX, W_MAX = 13.0, math.pi / 6


def _arc(x, theta, v, omega, dt, n=2000):
    """The held arc, integrated independently (small Euler-midpoint steps)."""
    pts = [np.asarray(x, float)]
    th = theta
    h = dt / n
    for _ in range(n):
        mid = th + 0.5 * omega * h
        pts.append(pts[-1] + v * h * np.array([math.cos(mid), math.sin(mid)]))
        th += omega * h
    return np.array(pts)


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@settings(max_examples=200, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), phi=st.floats(-math.pi, math.pi),
       r=st.floats(2.0, 60.0), sides=st.integers(3, 9), jitter=st.floats(0.0, 0.9),
       dt=st.sampled_from([0.5, 1.0]))
def test_the_turn_is_the_fastest_and_the_arc_stays_in_the_cell(theta, phi, r, sides, jitter, dt):
    rng = np.random.default_rng(abs(hash((theta, phi, r, sides))) % 2**32)
    ang = np.sort(rng.uniform(0, 2 * math.pi, sides))
    rad = r * (1 - jitter * rng.random(sides))
    cell = Polygon(np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])).convex_hull
    x = np.zeros(2)
    if not cell.contains(Point(x)):
        return
    direction = np.array([math.cos(phi), math.sin(phi)])
    cmd = escape_command(x, theta, 7.0 * direction, cell, V_MAX, W_MAX, dt)
    e = _wrap(phi - theta)
    if abs(e) > 5 * math.pi / 6 - 1e-9:  # nearly behind: to the right
        e = -abs(e)
    assert cmd.omega == pytest.approx(max(-W_MAX, min(W_MAX, e / dt)), abs=1e-6)
    assert 0.0 <= cmd.v <= V_MAX * max(0.0, math.cos(e)) + 1e-9
    if math.cos(e) <= 0.0:
        assert cmd.v == 0.0
    if cmd.v > 0.0:
        arc = _arc(x, theta, cmd.v, cmd.omega, dt)
        grown = cell.buffer(1e-6)
        assert all(grown.contains(Point(p)) for p in arc[::20])
    # nothing faster along the same turn fits (the speed levels are a geometric ladder)
    if 0.0 < cmd.v < V_MAX * math.cos(e) - 1e-9:  # within the bisection of the fastest
        faster = cmd.v * 1.25
        arc = _arc(x, theta, min(faster, V_MAX * math.cos(e)), cmd.omega, dt, n=400)
        assert not all(cell.contains(Point(p)) for p in arc)


def test_in_open_air_it_flies_at_full_speed_along_its_heading():
    cell = Point(0, 0).buffer(500.0)
    cmd = escape_command([0.0, 0.0], 0.3, [math.cos(0.3), math.sin(0.3)], cell, V_MAX, W_MAX, 1.0)
    assert cmd.v == pytest.approx(V_MAX) and cmd.omega == pytest.approx(0.0, abs=1e-12)
    assert cmd.fitted


def test_facing_away_it_turns_at_full_rate_on_the_spot():
    cell = Point(0, 0).buffer(500.0)
    cmd = escape_command([0.0, 0.0], 0.0, [-1.0, 0.1], cell, V_MAX, W_MAX, 1.0)
    assert cmd.v == 0.0 and cmd.omega == pytest.approx(-W_MAX)  # to the right
    cmd = escape_command([0.0, 0.0], 0.0, [-1.0, 1.0], cell, V_MAX, W_MAX, 1.0)
    assert cmd.v == 0.0 and cmd.omega == pytest.approx(W_MAX)  # 135°: the short way


def test_pushed_out_of_its_cell_it_does_not_go_deeper_out():
    cell = Polygon([(0, 0), (20, 0), (20, 20), (0, 20)])
    x = np.array([-3.0, 10.0])  # 3 m outside the left edge
    toward = escape_command(x, 0.0, [1.0, 0.0], cell, V_MAX, W_MAX, 1.0)  # into the cell
    assert toward.v > 0.0
    away = escape_command(x, math.pi, [-1.0, 0.0], cell, V_MAX, W_MAX, 1.0)  # out of it
    assert away.v == 0.0 and not away.fitted


def _block():
    from controllers.avoidance import Avoidance, AvoidanceConfig
    from controllers.model import OnboardModel
    from controllers.voronoi import CellConfig

    model = OnboardModel(kind="unicycle")
    return Avoidance(AvoidanceConfig(kind="unicycle", cell=CellConfig.of(model, 1.0),
                                     model=model))  # fmt: skip


def test_with_no_room_it_moves_only_to_gain_clearance():
    """The fallback of an escape whose cell has no room (collapsed, or no arc fits): the speed
    whose held arc ends farthest from the nearest neighbour, 0 unless moving gains clearance."""
    block = _block()
    p = np.zeros(2)
    behind = np.array([[-6.7, 0.0], [-20.0, 15.0]])  # a canopy right behind, another beyond
    v, omega = block._clear_away(p, 0.0, np.array([1.0, 0.0]), behind)
    assert v == pytest.approx(V_MAX) and omega == pytest.approx(0.0)
    ahead = np.array([[0.0, 12.0]])  # going on (north) would close on it: stay, and turn
    v, omega = block._clear_away(p, math.pi / 2, np.array([-1.0, 0.2]), ahead)
    assert v == 0.0 and omega == pytest.approx(W_MAX)
    v, _ = block._clear_away(p, 0.0, np.array([1.0, 0.0]), np.zeros((0, 2)))
    assert v == 0.0  # nobody known: nothing to gain
