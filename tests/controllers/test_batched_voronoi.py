"""The Voronoi cells batched over the agents (issue 16) are those of the per-agent code before the
batching (tests/controllers/oracle_voronoi.py): on random swarms (exact or noisy beliefs,
partly known (NaN about the unknown), landed agents, per-agent vertical reach and wind drift, with and without the
wind's push and the landed rule), every cell's polygon (its coordinates, in order), z_min,
neighbours, near and inside sets, depths, radii and generators equal to the bit; ``agent_cell``
likewise. The discs clipped together (``voronoi._clip_all``) are those clipped one at a time
by the oracle's ``_clip``, to the bit, on random polygons and half-planes (through vertices,
along the axes, padded rows, degenerate rows of 0 to 2 vertices)."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.model import OnboardModel
from controllers.voronoi import CellConfig, _clip_all, agent_cell, cells

from . import oracle_voronoi
from .test_batched_avoidance import swarm_inputs


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def assert_same_cell(mine, theirs) -> None:
    assert (mine.polygon is None) == (theirs.polygon is None)
    if mine.polygon is not None:
        assert same_bits(shapely.get_coordinates(mine.polygon),
                         shapely.get_coordinates(theirs.polygon))  # fmt: skip
    for name in ("z_min", "sensing_radius", "inflated_radius", "inside_depth"):
        assert same_bits(getattr(mine, name), getattr(theirs, name)), name
    for name in ("neighbours", "near", "inside"):
        assert getattr(mine, name) == getattr(theirs, name), name
    assert same_bits(mine.generators, theirs.generators)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 30),
    spacing=st.floats(6.0, 40.0),
    noisy=st.booleans(),
    landed=st.integers(0, 4),
    windy=st.booleans(),
    obstacles=st.booleans(),
    reach=st.booleans(),
    unknown_nan=st.booleans(),
)
def test_cells_equal_the_oracle(seed, n, spacing, noisy, landed, windy, obstacles, reach,
                                unknown_nan):  # fmt: skip
    model = OnboardModel()
    push = model.wind_drift_m(1, 1.0) if windy else 0.0
    cfg = CellConfig.of(model, 1.0, wind_push_m=push,
                        landed_push_m=model.landed_push_m(1.0) if windy else 0.0,
                        landed_obstacles=obstacles)  # fmt: skip
    b = swarm_inputs(seed, n, spacing, noisy, False, min(landed, n)).beliefs
    if unknown_nan:  # the beliefs about unknown agents may hold anything
        b.mean[~b.known] = np.nan
        b.cov[~b.known] = np.inf
    rng = np.random.default_rng(seed)
    extra = {}
    if reach:
        extra = {"vertical_reach_m": rng.uniform(0.0, 6.0, n), "drift_m": rng.uniform(0.0, 3.0, n)}
    mine = cells(b.mean, b.cov, b.known, cfg, **extra)
    theirs = oracle_voronoi.cells(b.mean, b.cov, b.known, cfg, **extra)
    assert len(mine) == len(theirs) == n
    for a, c in zip(mine, theirs, strict=True):
        assert_same_cell(a, c)
    i = int(rng.integers(n))
    drift = float(extra["drift_m"][i]) if reach else 0.0
    reach_m = extra.get("vertical_reach_m")
    assert_same_cell(
        agent_cell(i, b.mean[i], b.cov[i], b.known[i], cfg, vertical_reach_m=reach_m,
                   drift_m=drift),
        oracle_voronoi.agent_cell(i, b.mean[i], b.cov[i], b.known[i], cfg,
                                  vertical_reach_m=reach_m, drift_m=drift),
    )  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 30))
def test_clip_all_equals_the_oracle_clip(seed, rows):
    rng = np.random.default_rng(seed)
    circle = oracle_voronoi._unit_circle(64)
    polygons = []
    for _ in range(rows):
        polygon = circle * rng.uniform(0.01, 30.0)
        for _ in range(int(rng.integers(0, 5))):  # clipped a few times already
            angle = rng.uniform(0.0, 2.0 * np.pi)
            polygon = oracle_voronoi._clip(polygon, np.array([np.cos(angle), np.sin(angle)]),
                                           rng.uniform(-2.0, 20.0))  # fmt: skip
        if rng.random() < 0.2:  # any length, down to none
            polygon = polygon[: int(rng.integers(0, len(polygon) + 1))]
        polygons.append(np.ascontiguousarray(polygon))
    length = np.array([len(p) for p in polygons])
    width = int(length.max()) + int(rng.integers(0, 4))
    vertices = np.zeros((rows, width, 2)) if rng.random() < 0.5 else rng.normal(
        0.0, 1e3, (rows, width, 2))  # the padding holds anything
    for row, polygon in enumerate(polygons):
        vertices[row, : len(polygon)] = polygon
    angle = rng.uniform(0.0, 2.0 * np.pi, rows)
    normal = np.column_stack((np.cos(angle), np.sin(angle)))
    if rng.random() < 0.3:  # along the axes: products exactly zero
        normal = np.round(normal * 4.0) / 4.0
    offset = rng.uniform(-5.0, 25.0, rows)
    if rng.random() < 0.3:  # through a vertex: s exactly 0 there
        for row, polygon in enumerate(polygons):
            if len(polygon):
                offset[row] = float(polygon[int(rng.integers(len(polygon)))] @ normal[row])
    with np.errstate(divide="ignore", invalid="ignore"):
        clipped, clipped_length = _clip_all(vertices, length, normal, offset)
    for row, polygon in enumerate(polygons):
        got = clipped[row, : clipped_length[row]]
        if len(polygon) <= 1:  # a point stays one at most (and never makes a cell); its product
            assert len(got) <= 1  # is a BLAS dot, not a matrix-vector product: not compared
            continue
        assert same_bits(got, oracle_voronoi._clip(polygon, normal[row], offset[row]))
