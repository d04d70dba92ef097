"""The low level batched over the cells (issue 16) gives what the one-cell code gave before the
batching (tests/controllers/oracle_lowlevel.py), within 1e-9 m:

- ``weighted_centroids`` and the one-cell ``weighted_centroid`` built on it, on random
  Voronoi-like cells with goals near and far, and on every other kind of cell (points,
  segments, holes, several parts, not convex, clockwise, invalid) mixed in one batch;
- ``unicycle_commands`` and the one-agent ``unicycle_command`` built on it (the cone fitted by
  the closed form or the bisection, the cone itself), agents inside and outside their cells,
  goals at the agent and straight ahead; the minimum-speed command, the cone and the
  half-planes of a cell, which share its code; the stacked hulls of the cones the pull-back
  scales, to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, MultiPolygon, Point, Polygon

from controllers.lowlevel import (
    LazyCones,
    _convex_halfplanes,
    ice_cream_cone,
    unicycle_command,
    unicycle_commands,
    weighted_centroid,
    weighted_centroids,
)
from controllers.voronoi import _clip, _unit_circle

from . import oracle_lowlevel
from .oracle_lowlevel import weighted_centroid as oracle_centroid

TOL_M = 1e-9

#: a half-plane cut of the sensing disc: (direction, rad; distance from the centre, m)
cut = st.tuples(st.floats(0.0, 2.0 * math.pi), st.floats(0.05, 30.0))
#: a Voronoi-like cell: (radius m, centre x m, centre y m, cuts, goal distance m, goal angle)
voronoi_cell = st.tuples(
    st.floats(0.5, 25.0),
    st.floats(-5000.0, 5000.0),
    st.floats(-5000.0, 5000.0),
    st.lists(cut, max_size=7),
    st.one_of(st.just(0.0), st.floats(1e-3, 20.0), st.floats(20.0, 1e4)),
    st.floats(0.0, 2.0 * math.pi),
)


def build(spec) -> tuple[Polygon, np.ndarray]:
    """The cell of ``spec`` (the disc 64-gon clipped as voronoi.py clips it) and its goal."""
    radius, x, y, cuts, dist, ang = spec
    v = _unit_circle(64) * radius
    for direction, offset in cuts:
        clipped = _clip(v, np.array([math.cos(direction), math.sin(direction)]), offset)
        if len(clipped) >= 3:
            v = clipped
    centre = np.array([x, y])
    return Polygon(v + centre), centre + dist * np.array([math.cos(ang), math.sin(ang)])


def assert_matches_the_oracle(cells, goals, sigma) -> None:
    batched = weighted_centroids(cells, goals, sigma)
    assert batched.shape == (len(cells), 2)
    for k, (cell, goal) in enumerate(zip(cells, goals, strict=True)):
        expected = oracle_centroid(cell, goal, sigma)
        assert np.abs(batched[k] - expected).max() <= TOL_M, (k, batched[k], expected)
        one = weighted_centroid(cell, goal, sigma)
        assert np.abs(one - expected).max() <= TOL_M, (k, one, expected)


@settings(max_examples=60, deadline=None)
@given(st.lists(voronoi_cell, min_size=1, max_size=12), st.floats(1.0, 100.0))
def test_batched_centroids_of_voronoi_cells_equal_the_oracle(specs, sigma):
    cells, goals = zip(*(build(s) for s in specs), strict=True)
    assert_matches_the_oracle(list(cells), np.array(goals), sigma)


def odd_cells() -> list[tuple[object, list[float]]]:
    square = [(0, 0), (10, 0), (10, 10), (0, 10)]
    return [
        (Point(4.0, 5.0), [100.0, 0.0]),
        (LineString([(0, 0), (10, 0)]), [5.0, 30.0]),
        (Polygon([(0, 0), (10, 0), (10, 1e-14)]), [3.0, 40.0]),  # collapsed onto a segment
        (Polygon(square, [[(2, 2), (4, 2), (4, 4), (2, 4)]]), [3.0, 3.0]),  # a hole
        (MultiPolygon([Polygon([(0, 0), (1, 0), (1, 1)]), Polygon([(5, 5), (6, 5), (6, 6)])]),
         [2.0, 2.0]),  # fmt: skip
        (Polygon([(0, 0), (10, 0), (10, 10), (5, 2), (0, 10)]), [5.0, 5.0]),  # not convex
        (Polygon(square[::-1]), [1.0, 2.0]),  # clockwise
        (Polygon([(0, 0), (10, 10), (10, 0), (0, 10)]), [5.0, 1.0]),  # a bow-tie (invalid)
        (Polygon(square), [10.0, 5.0]),  # the goal on the boundary
        (Polygon(square), [0.0, 0.0]),  # ... on a vertex
        (Polygon(square), [1e5, 3.0]),  # far
    ]


@settings(max_examples=30, deadline=None)
@given(st.lists(voronoi_cell, max_size=5), st.permutations(range(len(odd_cells()))),
       st.floats(1.0, 100.0))  # fmt: skip
def test_every_kind_of_cell_in_one_batch_equals_the_oracle(specs, order, sigma):
    odd = odd_cells()
    pairs = [build(s) for s in specs] + [(odd[k][0], np.array(odd[k][1])) for k in order]
    cells, goals = zip(*pairs, strict=True)
    assert_matches_the_oracle(list(cells), np.array(goals, float), sigma)


def test_an_empty_batch_and_bad_input():
    assert weighted_centroids([], np.zeros((0, 2)), 10.0).shape == (0, 2)
    square = Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    with pytest.raises(ValueError, match="shape"):
        weighted_centroids([square], np.zeros((2, 2)), 10.0)
    with pytest.raises(ValueError, match="finite"):
        weighted_centroids([square], [[np.nan, 0.0]], 10.0)
    with pytest.raises(ValueError, match="empty"):
        weighted_centroids([square, Polygon()], np.zeros((2, 2)), 10.0)
    with pytest.raises(TypeError):
        weighted_centroids([square, [(0, 0)]], np.zeros((2, 2)), 10.0)
    with pytest.raises(ValueError, match="sigma"):
        weighted_centroids([square], np.zeros((1, 2)), 0.0)


# the unicycle law (eq. 10) and its cone, batched over the agents

#: an agent in a Voronoi-like cell: the cell's spec, its position as (fraction of the radius,
#: angle) from the centre (beyond 1: outside), its heading, the goal (voronoi_cell's)
agent = st.tuples(voronoi_cell, st.floats(0.0, 1.3), st.floats(0.0, 2.0 * math.pi),
                  st.floats(-4.0, 4.0))  # fmt: skip


def place(spec):
    (radius, *_), frac, ang, heading = spec
    cell, goal = build(spec[0])
    centre = np.array([spec[0][1], spec[0][2]])
    x = centre + frac * radius * np.array([math.cos(ang), math.sin(ang)])
    return cell, x, heading, goal


def same_command(cmd, ref) -> None:
    assert abs(cmd.v - ref.v) <= TOL_M and abs(cmd.omega - ref.omega) <= TOL_M
    assert np.abs(cmd.goal_used - ref.goal_used).max() <= TOL_M
    assert cmd.iterations == ref.iterations and cmd.fitted == ref.fitted
    assert cmd.cone.equals_exact(ref.cone, TOL_M)


@settings(max_examples=60, deadline=None)
@given(st.lists(agent, min_size=1, max_size=10), st.data())
def test_batched_unicycle_commands_equal_the_oracle(agents, data):
    placed = [place(a) for a in agents]
    odd = odd_cells()
    for _ in range(data.draw(st.integers(0, 3))):  # not convex, holes, parts, points
        cell, goal = odd[data.draw(st.integers(0, len(odd) - 1))]
        placed.append((cell, np.array(goal, float) * 0.5, data.draw(st.floats(-4.0, 4.0)),
                       np.array(goal, float)))  # fmt: skip
    for k in range(len(placed)):  # some goals at the agent, or straight ahead of it
        cell, x, heading, goal = placed[k]
        kind = data.draw(st.sampled_from(["as drawn", "as drawn", "at x", "ahead"]))
        if kind == "at x":
            goal = x.copy()
        elif kind == "ahead":
            goal = x + data.draw(st.floats(0.1, 30.0)) * np.array([math.cos(heading),
                                                                   math.sin(heading)])  # fmt: skip
        placed[k] = (cell, x, heading, goal)
    cells, xs, headings, goals = (list(v) for v in zip(*placed, strict=True))
    gains = {"k_v": data.draw(st.floats(0.2, 2.0)), "v_max": 13.0,
             "omega_max": data.draw(st.floats(0.1, 1.0))}  # fmt: skip
    batched = unicycle_commands(np.array(xs), np.array(headings), np.array(goals), cells,
                                **gains)  # fmt: skip
    for k, cmd in enumerate(batched):
        ref = oracle_lowlevel.unicycle_command(xs[k], headings[k], goals[k], cells[k], **gains)
        same_command(cmd, ref)
        same_command(unicycle_command(xs[k], headings[k], goals[k], cells[k], **gains), ref)
    # the cones left to a LazyCones: the same commands, and the same polygons once read
    lazy = unicycle_commands(np.array(xs), np.array(headings), np.array(goals), cells,
                             lazy_cones=True, **gains)  # fmt: skip
    cones = LazyCones([cmd.cone for cmd in lazy])
    assert len(cones) == len(batched)
    for cmd, eager, cone in zip(lazy, batched, cones, strict=True):
        assert (cmd.v, cmd.omega, cmd.iterations, cmd.fitted) == (eager.v, eager.omega,
                                                                  eager.iterations, eager.fitted)
        assert np.array_equal(cmd.goal_used, eager.goal_used)
        assert cone.equals_exact(eager.cone, 0.0)  # to the bit


@settings(max_examples=40, deadline=None)
@given(agent, st.floats(0.5, 6.0))
def test_the_minimum_speed_command_and_the_cone_equal_the_oracle(spec, v_min):
    cell, x, heading, goal = place(spec)
    gains = {"v_max": 13.0, "omega_max": math.pi / 6, "v_min": v_min, "dt": 1.0}
    same_command(unicycle_command(x, heading, goal, cell, **gains),
                 oracle_lowlevel.unicycle_command(x, heading, goal, cell, **gains))  # fmt: skip
    assert ice_cream_cone(x, heading, goal).equals_exact(
        oracle_lowlevel.ice_cream_cone(x, heading, goal), TOL_M)  # fmt: skip
    mine, theirs = _convex_halfplanes(cell), oracle_lowlevel._convex_halfplanes(cell)
    assert (mine is None) == (theirs is None)
    if mine is not None:
        assert np.array_equal(mine[0], theirs[0]) and np.array_equal(mine[1], theirs[1])


def test_a_batch_larger_than_one_group_equals_the_oracle():
    """More cells than are computed together (lowlevel._CELLS_AT_ONCE), goals out to 2 km."""
    rng = np.random.default_rng(16)
    specs = [(rng.uniform(2.0, 25.0), *rng.uniform(-3000.0, 3000.0, 2),
              [(rng.uniform(0.0, 2.0 * math.pi), rng.uniform(1.0, 20.0))
               for _ in range(rng.integers(0, 6))],
              rng.uniform(0.0, 2000.0), rng.uniform(0.0, 2.0 * math.pi))
             for _ in range(600)]  # fmt: skip
    cells, goals = zip(*(build(s) for s in specs), strict=True)
    batched = weighted_centroids(list(cells), np.array(goals), 31.6)
    expected = np.array([oracle_centroid(c, g, 31.6) for c, g in zip(cells, goals, strict=True)])
    assert np.abs(batched - expected).max() <= TOL_M


def test_the_stacked_cone_hulls_equal_the_oracle_to_the_bit():
    """lowlevel._cone_hulls (the hulls of the λ = 1 cones, minus x, stacked and padded by their
    last point) against the oracle's one-pose hulls: goals ahead of the agent, behind it, and
    straight ahead (a segment), mixed in one batch and alone, to the bit."""
    from controllers.lowlevel import _cone_hulls

    rng = np.random.default_rng(17)
    for trial in range(200):
        k = int(rng.integers(1, 12))
        xs = rng.uniform(-3000.0, 3000.0, (k, 2))
        thetas = rng.uniform(-4.0, 4.0, k)
        ahead = np.column_stack([np.cos(thetas), np.sin(thetas)]) * rng.uniform(0.1, 40.0, (k, 1))
        goals = xs + rng.normal(0.0, 30.0, (k, 2))
        kinds = rng.choice(["drawn", "ahead", "behind"], k) if trial % 4 else np.full(k, "ahead")
        goals[kinds == "ahead"] = (xs + ahead)[kinds == "ahead"]
        goals[kinds == "behind"] = (xs - ahead)[kinds == "behind"]
        hulls = _cone_hulls(xs, thetas.tolist(), goals, 64)
        for j in range(k):
            expected = oracle_lowlevel._cone_hull(xs[j], float(thetas[j]), goals[j], 64) - xs[j]
            got = hulls[j]
            assert np.array_equal(got[: len(expected)], expected)
            assert (got[len(expected) :] == expected[-1]).all()  # the padding: the last point
