"""The avoidance step with its weighted centroids batched over the agents (issue 16) gives what
the step gave before (tests/controllers/oracle_avoidance.py, one ``weighted_centroid`` per
agent): on random swarms (dense enough for neighbours, emergencies and landed canopies; exact
or noisy beliefs, partly known; with and without the estimated wind; both kinds, a minimum
forward speed, every centroid rule), one step's commands, points C, goals, z_min, emergency
and fit flags within 1e-9, and the same cells and cones."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.avoidance import Avoidance, AvoidanceConfig
from controllers.model import OnboardModel
from controllers.signals import AvoidanceInputs, Beliefs
from controllers.voronoi import CellConfig

from .oracle_avoidance import OracleAvoidance

TOL = 1e-9


def swarm_inputs(seed: int, n: int, spacing: float, noisy: bool, windy: bool, landed: int
                 ) -> AvoidanceInputs:  # fmt: skip
    """N agents on a jittered grid ``spacing`` m apart in a 60 m deep layer (with ``landed``:
    the first ``landed`` of them on the ground, the others below 40 m), goals 0-600 m away,
    and their beliefs (noisy: σ up to 3 m, 9 m on some own positions, 80 % known)."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    xy = grid * spacing + rng.uniform(-0.4, 0.4, (n, 2)) * spacing
    z = rng.uniform(200.0, 260.0, n)
    if landed:  # the others come down onto them
        z = rng.uniform(2.0, 40.0, n)
        z[:landed] = 0.0
    pos = np.column_stack([xy, z])
    phase = np.where(np.arange(n) < landed, 3, 2)
    phase[rng.random(n) < 0.1] = 1  # a few not open yet
    if noisy:
        sigma = rng.uniform(1e-3, 3.0, (n, n, 3))
        mean = pos[None, :, :] + sigma * rng.standard_normal((n, n, 3))
        idx = np.arange(n)
        sigma[idx, idx] *= np.where(rng.random(n) < 0.2, 3.0, 1.0)[:, None]  # some collapse
        mean[idx, idx] = pos + 0.5 * rng.standard_normal((n, 3))
        cov = np.zeros((n, n, 3, 3))
        cov[..., 0, 0], cov[..., 1, 1], cov[..., 2, 2] = sigma[..., 0] ** 2, sigma[..., 1] ** 2, \
            sigma[..., 2] ** 2  # fmt: skip
        cov[..., 0, 1] = cov[..., 1, 0] = 0.3 * sigma[..., 0] * sigma[..., 1]
        known = rng.random((n, n)) < 0.8
        known[idx, idx] = True
        beliefs = Beliefs(mean, known, cov)
    else:
        beliefs = Beliefs.exact(pos)
    ang = rng.uniform(-math.pi, math.pi, n)
    goals = xy + rng.uniform(0.0, 600.0, n)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    heading = rng.uniform(-math.pi, math.pi, n)
    wind = rng.uniform(-3.0, 3.0, (n, 2)) if windy else None
    return AvoidanceInputs(goals, heading, phase, beliefs, wind)


def assert_same(out, ref) -> None:
    for name in ("commands", "centroids", "goals", "z_min"):
        a, b = getattr(out, name), getattr(ref, name)
        assert a.shape == b.shape and np.abs(a - b).max(initial=0.0) <= TOL, name
    assert np.array_equal(out.emergency, ref.emergency)
    assert np.array_equal(out.fitted, ref.fitted)
    for mine, theirs in zip(out.cells, ref.cells, strict=True):
        assert mine.neighbours == theirs.neighbours and mine.near == theirs.near
        assert (mine.polygon is None) == (theirs.polygon is None)
        if mine.polygon is not None:
            assert mine.polygon.equals_exact(theirs.polygon, TOL)
    for mine, theirs in zip(out.cones, ref.cones, strict=True):
        assert (mine is None) == (theirs is None)
        if mine is not None:
            assert mine.equals_exact(theirs, TOL)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 30),
    spacing=st.floats(6.0, 40.0),
    noisy=st.booleans(),
    windy=st.booleans(),
    landed=st.integers(0, 4),
    kind=st.sampled_from(["linear", "unicycle"]),
    v_min=st.sampled_from([0.0, 4.0]),
    centroid=st.sampled_from(["weighted", "weighted", "goal", "closest"]),
    emergency=st.booleans(),
    obstacles=st.booleans(),
)
def test_one_step_equals_the_oracle(seed, n, spacing, noisy, windy, landed, kind, v_min,
                                    centroid, emergency, obstacles):  # fmt: skip
    model = OnboardModel(kind=kind, v_min_mps=v_min if kind == "unicycle" else 0.0)
    cell = CellConfig.of(model, 1.0, wind_push_m=model.wind_drift_m(1, 1.0),
                         landed_push_m=model.landed_push_m(1.0),
                         landed_obstacles=obstacles)  # fmt: skip
    cfg = AvoidanceConfig(kind=kind, cell=cell, model=model, centroid=centroid,
                          emergency=emergency, escape_landed=obstacles,
                          escape_turn=False, escape_clear=False)  # the oracle predates both  # fmt: skip
    inputs = swarm_inputs(seed, n, spacing, noisy, windy, min(landed, n))
    assert_same(Avoidance(cfg).step(0.0, inputs), OracleAvoidance(cfg).step(0.0, inputs))
