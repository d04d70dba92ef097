"""The nearest point clear of a set of discs (controllers/clearance.py): clear of every disc,
and no clear point nearer (checked against random and ray-sampled points, an independent
search), for random discs; exact in the one- and two-disc cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.clearance import MAX_DISCS, nearest_clear

coord = st.floats(-100.0, 100.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=9), st.floats(1.0, 60.0),
       st.tuples(coord, coord), st.integers(0, 2**32 - 1))  # fmt: skip
def test_the_point_is_clear_and_no_clear_point_is_nearer(centres, radius, point, seed) -> None:
    c = np.array(centres, float)
    g = np.array(point, float)
    q = nearest_clear(g, c, radius)
    gaps = np.hypot(*(q - c).T) - radius
    assert gaps.min() >= -1e-9 * radius
    if np.all(np.hypot(*(g - c).T) >= radius):
        np.testing.assert_array_equal(q, g)  # a clear point is not moved
        return
    best = float(np.linalg.norm(q - g))
    # an independent search: random points in a disc round g, and points along rays from g
    rng = np.random.default_rng(seed)
    span = best + 1.0
    ang = rng.uniform(0, 2 * math.pi, 4000)
    rad = span * np.sqrt(rng.uniform(0, 1, 4000))
    rays = np.linspace(0, 2 * math.pi, 720, endpoint=False)
    steps = np.linspace(0, span, 400)
    pts = np.concatenate([
        g + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]),
        (g[None, None, :] + steps[None, :, None] * np.stack([np.cos(rays), np.sin(rays)], 1)
         [:, None, :]).reshape(-1, 2),
    ])  # fmt: skip
    d_c = np.hypot(pts[:, None, 0] - c[None, :, 0], pts[:, None, 1] - c[None, :, 1])
    clear = (d_c >= radius).all(axis=1)
    if clear.any():
        assert np.hypot(*(pts[clear] - g).T).min() >= best - 1e-9 * (1 + best)


def test_one_disc_radial_and_on_its_centre_toward_the_agent() -> None:
    np.testing.assert_allclose(nearest_clear([3.0, 4.0], [[0.0, 0.0]], 10.0), [6.0, 8.0])
    np.testing.assert_allclose(nearest_clear([0.0, 0.0], [[0.0, 0.0]], 10.0, toward=[0, -5.0]),
                               [0.0, -10.0])  # fmt: skip
    np.testing.assert_allclose(nearest_clear([0.0, 0.0], [[0.0, 0.0]], 10.0), [10.0, 0.0])


def test_per_disc_radii_and_no_discs() -> None:
    q = nearest_clear([0.0, 0.0], [[-5.0, 0.0], [30.0, 0.0]], [10.0, 1.0])
    np.testing.assert_allclose(q, [5.0, 0.0])
    np.testing.assert_array_equal(nearest_clear([1.0, 2.0], np.zeros((0, 2)), 5.0), [1.0, 2.0])


def test_a_crowd_beyond_the_cap_is_cleared_of_its_nearest_discs() -> None:
    """More than MAX_DISCS discs, all overlapping round the point: the result is clear of the
    MAX_DISCS nearest (the cap of the module docstring)."""
    rng = np.random.default_rng(0)
    c = rng.uniform(-300.0, 300.0, (3 * MAX_DISCS, 2))
    q = nearest_clear([0.0, 0.0], c, 40.0)
    near = np.argsort(np.hypot(*c.T))[:MAX_DISCS]
    assert (np.hypot(*(q - c[near]).T) >= 40.0 * (1 - 1e-9)).all()


@pytest.mark.parametrize("s", [10.0, 30.0, 49.0])
def test_two_equal_discs_clear_at_their_crossing(s: float) -> None:
    r = 25.0
    q = nearest_clear([0.0, 0.1], [[-s / 2, 0.0], [s / 2, 0.0]], r)
    np.testing.assert_allclose(q, [0.0, math.sqrt(r * r - s * s / 4)], atol=1e-9)
