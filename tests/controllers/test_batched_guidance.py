"""The guidance with its inverse kinematics batched over the agents (issue 16) gives what the
per-agent code gave (tests/controllers/oracle_guidance.py): ``ik_solves`` and the one-problem
``ik_solve`` on random problems (movable and fixed agents, one postural target or one each,
scalar or per-agent damping, tolerances and iteration caps that stop some problems early), and
``Guidance.step`` over a few steps of random swarms with landed agents (every mode, horizon,
postural rule and share; each agent knowing most others, or a few), all to the bit: the batched code does the oracle's floating-point
operations one for one (the same sums in the same order, the same BLAS dots and products, the
same libm exp), so the tolerance is zero. The finite-horizon gains (predicted, then checked by
the recursion over the stack) and the gain tables grown from their last P are those of the
plain recursion, to the bit too."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.guidance import (
    Guidance,
    GuidanceConfig,
    finite_horizon_gains,
    ik_solve,
    ik_solves,
    weight_matrix,
)
from controllers.signals import Beliefs, GuidanceInputs

from . import oracle_guidance
from .test_batched_avoidance import swarm_inputs

TOL = 0.0  # bit-identical (was 1e-9)

problem = st.tuples(
    st.integers(0, 2**32 - 1),  # seed of its numbers
    st.integers(1, 25),  # movable agents
    st.integers(0, 5),  # fixed agents
    st.booleans(),  # one postural target for all
    st.booleans(),  # per-agent damping
    st.sampled_from([0.0, 1e-4, 1e-3, 1e-2]),  # w
)


def make(spec):
    seed, m, f, one, per_agent, w = spec
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-300.0, 300.0, (m, 2))
    fixed = rng.uniform(-300.0, 300.0, (f, 2))
    desired = rng.uniform(-300.0, 300.0, 2)
    postural = desired if one else rng.uniform(-300.0, 300.0, (m, 2))
    beta = 1e-3 * rng.uniform(0.2, 3.0, m) if per_agent else 1e-3
    return x0, fixed, desired, postural, w, beta


def same_result(mine, theirs) -> None:
    assert mine.x.shape == theirs.x.shape and np.abs(mine.x - theirs.x).max() <= TOL
    assert abs(mine.centroid_error_m - theirs.centroid_error_m) <= TOL
    assert mine.iterations == theirs.iterations and mine.converged == theirs.converged


@settings(max_examples=60, deadline=None)
@given(st.lists(problem, min_size=1, max_size=10), st.sampled_from([1e-9, 1e-6, 1e-3]),
       st.integers(1, 50))  # fmt: skip
def test_ik_solves_equal_the_oracle(specs, tolerance, max_iterations):
    problems = [make(s) for s in specs]
    batched = ik_solves(*(list(c) for c in zip(*problems, strict=True)), tolerance,
                        max_iterations)  # fmt: skip
    for args, mine in zip(problems, batched, strict=True):
        theirs = oracle_guidance.ik_solve(*args, tolerance, max_iterations)
        same_result(mine, theirs)
        same_result(ik_solve(*args, tolerance, max_iterations), theirs)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),  # from 32 up, a landed memory of few beliefs kept pair by pair
    spacing=st.floats(6.0, 40.0),
    noisy=st.booleans(),
    landed=st.integers(0, 4),
    mode=st.sampled_from(["ik", "ik", "same", "direct"]),
    horizon=st.sampled_from(["to-ground", "infinite"]),
    postural_target=st.sampled_from(["centroid", "target"]),
    schedule=st.sampled_from(["distance", "time"]),
    share=st.sampled_from(["time-to-ground", "uniform"]),
    clearance=st.sampled_from([0.0, 15.0]),
    few=st.booleans(),
)
def test_guidance_steps_equal_the_oracle(seed, n, spacing, noisy, landed, mode, horizon,
                                         postural_target, schedule, share, clearance, few):  # fmt: skip
    cfg = GuidanceConfig(mode=mode, target_xy=(120.0, -80.0), horizon=horizon,
                         postural_target=postural_target, postural_schedule=schedule,
                         ik_share=share, landed_clearance_m=clearance, landed_push_m=2.0)  # fmt: skip
    mine, theirs = Guidance(cfg), oracle_guidance.OracleGuidance(cfg)
    rng = np.random.default_rng(seed)
    for k in range(5):  # the landed memory and the opening times carry over
        inputs = swarm_inputs(seed + k, n, spacing, noisy, False, min(landed, n))
        beliefs = inputs.beliefs
        if few:  # each agent knows a few others (as out of sensing range), itself always
            known = beliefs.known & (rng.random((n, n)) < 0.06)
            np.fill_diagonal(known, True)
            beliefs = Beliefs(beliefs.mean, known, beliefs.cov)
        sink = rng.uniform(1.0, 5.0, n) if k else None
        step = GuidanceInputs(inputs.phase, beliefs, sink)
        a, b = mine.step(float(k), step), theirs.step(float(k), step)
        for name in ("goals", "centroid", "desired_centroid", "input", "gain", "weight",
                     "ik_error_m", "share"):  # fmt: skip
            assert np.abs(getattr(a, name) - getattr(b, name)).max(initial=0.0) <= TOL, name
        for name in ("horizon_steps", "iterations", "guided"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name


def recursion(dt, S, R, steps, terminal=None):
    """finite_horizon_gains as it was: the Riccati recursion one step at a time."""
    S, R = weight_matrix(S, "S", definite=False), weight_matrix(R, "R")
    A, B = np.eye(2), dt * np.eye(2)
    P = S if terminal is None else weight_matrix(terminal, "terminal", definite=False)
    out = np.empty((steps, 2, 2))
    for r in range(steps):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = S + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
        out[r] = K
    return out


def bits(a):
    return np.ascontiguousarray(a).view(np.int64)


weight = st.one_of(
    st.floats(0.01, 200.0),  # times I: the predicted recursion
    st.tuples(st.floats(0.01, 200.0), st.floats(0.01, 200.0)).map(np.diag),  # diagonal: too
    st.tuples(st.floats(1.0, 200.0), st.floats(-0.5, 0.5)).map(  # not diagonal: step by step
        lambda v: np.array([[v[0], v[1]], [v[1], v[0]]])),
)


@settings(max_examples=80, deadline=None)
@given(dt=st.floats(0.01, 5.0), S=weight, R=weight, steps=st.integers(1, 400),
       terminal=st.one_of(st.none(), weight), grow=st.integers(1, 3))  # fmt: skip
def test_gains_equal_the_recursion(dt, S, R, steps, terminal, grow):
    assert np.array_equal(bits(finite_horizon_gains(dt, S, R, steps, terminal)),
                          bits(recursion(dt, S, R, steps, terminal)))  # fmt: skip
    # a guidance's gain table, grown (doubling) from its last P, is the recursion's too
    cfg = GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), dt=dt, state_weight=S, input_weight=R)
    guidance = Guidance(cfg)
    for k in range(grow):
        guidance.gain(steps * (k + 1), 0.5)
    table = guidance._gains[0.5]
    assert np.array_equal(bits(table), bits(recursion(dt * 0.5, S, R, len(table))))
