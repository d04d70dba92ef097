"""Guidance (controllers.guidance): the LQR gains on the fictitious centroid against scipy's
discrete Riccati solver and against a brute-force solution of the finite-horizon quadratic
program; the inverse kinematics against the closed-form minimizer of its energy (least squares
on the stacked system) and its properties (centroid reached, formation contracted by
w^2/(w^2+beta^2) in the null space); the postural weight schedules; the goals of Guidance.step
for the modes same, direct and ik on hand-built beliefs; the configuration's validation
(report §III-C, §IV-E.1-3, Algorithm 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.guidance import (
    Guidance,
    GuidanceConfig,
    dlqr_gain,
    finite_horizon_gains,
    ik_solve,
    postural_weight,
)
from controllers.signals import Beliefs, GuidanceInputs

I2 = np.eye(2)
S_REPORT, R_REPORT = 50.0 * I2, 0.1 * I2  # report §IV-E.1 / original


def spd(eigenvalues, angle) -> np.ndarray:
    """A symmetric positive definite 2x2 matrix with the given eigenvalues, rotated by angle."""
    c, s = math.cos(angle), math.sin(angle)
    Q = np.array([[c, -s], [s, c]])
    M = Q @ np.diag(eigenvalues) @ Q.T
    return 0.5 * (M + M.T)  # exactly symmetric (python-control checks it to the last bit)


# ---------------------------------------------------------------------------------------------
# references


def dare_gain(dt, S, R) -> np.ndarray:
    """Steady-state gain of x+ = x + dt u from scipy's DARE: K = (R + B'PB)^-1 B'PA."""
    A, B = I2, dt * I2
    P = scipy.linalg.solve_discrete_are(A, B, S, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def brute_force_gains(dt, S, R, steps, terminal=None) -> np.ndarray:
    """Time-varying gains from the quadratic program itself (no Riccati recursion).

    Unknowns U = (u_0, ..., u_{N-1}) (2N); x_k = x_0 + M_k U with M_k = dt [I .. I (k) 0 .. 0];
    cost sum_{k<N} x_k'S x_k + u_k'R u_k + x_N'S_N x_N. The normal equations give U = G x_0
    (solved for x_0 = e1, e2), so u_k = G_k x_0 and x_k = H_k x_0 = (I + M_k G) x_0; the gain
    at time k (N - k inputs to go) is -G_k H_k^-1, stored at index N - k - 1."""
    N = steps
    SN = S if terminal is None else terminal
    M = [
        np.hstack([dt * I2 if j < k else np.zeros((2, 2)) for j in range(N)]) for k in range(N + 1)
    ]
    W = [S] * N + [SN]
    hessian = np.kron(np.eye(N), R) + sum(M[k].T @ W[k] @ M[k] for k in range(N + 1))
    linear = sum(M[k].T @ W[k] for k in range(N + 1))  # (2N, 2): times x_0
    G = -np.linalg.solve(hessian, linear)
    out = np.empty((N, 2, 2))
    for k in range(N):
        Hk = I2 + M[k] @ G
        out[N - k - 1] = -G[2 * k : 2 * k + 2] @ np.linalg.inv(Hk)
    return out


def ik_reference(x0, fixed, desired, postural, w, beta) -> np.ndarray:
    """Minimizer of E(x) = |c_d - f(x)|^2 + w^2 |x_d - x|^2 + beta^2 |x - x0|^2 by least squares
    on the stacked system [J; w I; beta I] x = [c_d - sum(fixed)/n; w x_d; beta x0]."""
    x0 = np.asarray(x0, float)
    fixed = np.asarray(fixed, float).reshape(-1, 2)
    m, n = len(x0), len(x0) + len(fixed)
    J = np.kron(np.ones((1, m)), I2) / n
    A = np.vstack([J, w * np.eye(2 * m), beta * np.eye(2 * m)])
    b = np.concatenate([
        np.asarray(desired, float) - fixed.sum(axis=0) / n,
        w * np.broadcast_to(postural, x0.shape).ravel(),
        beta * x0.ravel(),
    ])  # fmt: skip
    return np.linalg.lstsq(A, b, rcond=None)[0].reshape(m, 2)


def rms_to_centroid(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))


# ---------------------------------------------------------------------------------------------
# strategies

eigen = st.floats(0.01, 100.0)
angles = st.floats(-math.pi, math.pi)


@st.composite
def spd_matrices(draw):
    return spd([draw(eigen), draw(eigen)], draw(angles))


@st.composite
def swarms(draw, min_size=2, max_size=15, span=500.0):
    m = draw(st.integers(min_size, max_size))
    xy = st.floats(-span, span, allow_nan=False)
    return np.array([[draw(xy), draw(xy)] for _ in range(m)])


# ---------------------------------------------------------------------------------------------
# dlqr_gain


@settings(max_examples=50, deadline=None)
@given(dt=st.floats(0.1, 5.0), S=spd_matrices(), R=spd_matrices())
def test_dlqr_gain_matches_scipy_dare(dt, S, R):
    np.testing.assert_allclose(dlqr_gain(dt, S, R), dare_gain(dt, S, R), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "dt, S, R",
    [
        (1.0, S_REPORT, R_REPORT),
        (0.5, np.array([[4.0, 1.0], [1.0, 3.0]]), np.array([[2.0, -0.5], [-0.5, 1.0]])),
        (2.0, np.array([[10.0, -3.0], [-3.0, 2.0]]), np.array([[0.3, 0.1], [0.1, 0.2]])),
        (0.1, I2, 5.0 * I2),
    ],
)
def test_dlqr_gain_matches_scipy_dare_cases(dt, S, R):
    np.testing.assert_allclose(dlqr_gain(dt, S, R), dare_gain(dt, S, R), rtol=1e-9, atol=1e-12)


def test_dlqr_gain_report_values():
    """Scalar Riccati for S = 50, R = 0.1, dt = 1: P = (S + sqrt(S^2 + 4 S R)) / 2, K = P/(R+P)."""
    P = (50.0 + math.sqrt(50.0**2 + 4 * 50.0 * 0.1)) / 2
    K = dlqr_gain(1.0, S_REPORT, R_REPORT)
    np.testing.assert_allclose(K, P / (0.1 + P) * I2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(K, 0.99801 * I2, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# finite_horizon_gains

# moderate S dt^2 / R so that the brute force's H_k (the optimal states) stays well conditioned
FINITE_CASES = [
    (1.0, I2, I2),
    (0.5, np.array([[4.0, 1.0], [1.0, 3.0]]), np.array([[2.0, -0.5], [-0.5, 1.0]])),
    (2.0, np.array([[1.0, -0.3], [-0.3, 0.5]]), np.array([[3.0, 0.4], [0.4, 2.0]])),
    (0.2, spd([10.0, 2.0], 0.7), spd([0.5, 0.2], -1.1)),
]


@pytest.mark.parametrize("steps", range(1, 7))
@pytest.mark.parametrize("dt, S, R", FINITE_CASES)
def test_finite_horizon_gains_match_brute_force(dt, S, R, steps):
    np.testing.assert_allclose(
        finite_horizon_gains(dt, S, R, steps), brute_force_gains(dt, S, R, steps),
        rtol=1e-9, atol=1e-12,
    )  # fmt: skip


@pytest.mark.parametrize("steps", range(1, 7))
def test_finite_horizon_gains_match_brute_force_report(steps):
    """The report's weights: the optimal states shrink 500-fold per step, so H_k^-1 is
    ill-conditioned late in a long horizon; by time invariance the gain with r inputs to go is
    also the first gain of an r-input program (H_0 = I), which stays exact."""
    K = finite_horizon_gains(1.0, S_REPORT, R_REPORT, steps)
    first = np.array(
        [brute_force_gains(1.0, S_REPORT, R_REPORT, r)[r - 1] for r in range(1, steps + 1)]
    )
    np.testing.assert_allclose(K, first, rtol=1e-9, atol=1e-12)
    if steps <= 3:  # the full trajectory of one program, as for the other weights
        np.testing.assert_allclose(
            K, brute_force_gains(1.0, S_REPORT, R_REPORT, steps), rtol=1e-9, atol=1e-12
        )


@pytest.mark.parametrize("steps", range(1, 7))
@pytest.mark.parametrize(
    "terminal", [0.0 * I2, 7.0 * I2, np.array([[3.0, 1.0], [1.0, 2.0]])], ids=["zero", "7I", "full"]
)
def test_finite_horizon_gains_explicit_terminal(terminal, steps):
    dt, S, R = FINITE_CASES[1]
    np.testing.assert_allclose(
        finite_horizon_gains(dt, S, R, steps, terminal=terminal),
        brute_force_gains(dt, S, R, steps, terminal=terminal), rtol=1e-9, atol=1e-12,
    )  # fmt: skip


def test_finite_horizon_zero_terminal_last_input_is_zero():
    """Without the landing error the last input has nothing to gain: K_1 = 0."""
    dt, S, R = FINITE_CASES[1]
    assert np.all(finite_horizon_gains(dt, S, R, 4, terminal=np.zeros((2, 2)))[0] == 0.0)


@pytest.mark.parametrize("dt, S, R", [*FINITE_CASES, (1.0, S_REPORT, R_REPORT)])
def test_finite_horizon_gains_converge_to_dlqr(dt, S, R):
    K = finite_horizon_gains(dt, S, R, 200)
    np.testing.assert_allclose(K[-1], dlqr_gain(dt, S, R), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("steps", [0, -1])
def test_finite_horizon_gains_rejects_empty_horizon(steps):
    with pytest.raises(ValueError, match="steps"):
        finite_horizon_gains(1.0, S_REPORT, R_REPORT, steps)


def test_finite_horizon_gains_scalar_weights_mean_times_identity():
    np.testing.assert_allclose(
        finite_horizon_gains(1.0, 50.0, 0.1, 2), finite_horizon_gains(1.0, S_REPORT, R_REPORT, 2),
        rtol=1e-12,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# ik_solve


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n_fixed", [0, 1, 3])
def test_ik_matches_least_squares_minimizer(seed, n_fixed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 12))
    x0 = rng.uniform(-500, 500, (m, 2))
    fixed = rng.uniform(-500, 500, (n_fixed, 2))
    desired = rng.uniform(-500, 500, 2)
    post = rng.uniform(-500, 500, (m, 2)) if seed % 2 else np.broadcast_to(desired, (m, 2))
    w, beta = 10 ** rng.uniform(-4, -2), 10 ** rng.uniform(-4, -2)
    res = ik_solve(x0, fixed, desired, post, w, beta)
    ref = ik_reference(x0, fixed, desired, post, w, beta)
    assert res.converged
    assert res.x.shape == (m, 2)
    assert np.max(np.abs(res.x - ref)) < 1e-6


@settings(max_examples=50, deadline=None)
@given(
    x0=swarms(),
    desired=st.tuples(st.floats(-500, 500), st.floats(-500, 500)).map(np.array),
    w=st.floats(1e-4, 1e-2),
    beta=st.floats(1e-4, 1e-2),
)
def test_ik_reaches_centroid_and_contracts_formation(x0, desired, w, beta):
    m = len(x0)
    res = ik_solve(x0, np.zeros((0, 2)), desired, np.broadcast_to(desired, x0.shape), w, beta)
    err = np.linalg.norm(desired - res.x.mean(axis=0))
    assert res.centroid_error_m == pytest.approx(err, rel=1e-9, abs=1e-12)
    # along the centroid E reduces to |c_d - s|^2 (1 + m w^2) + m beta^2 |s - s0|^2:
    # the residual is m beta^2 |c_d - s0| / (1 + m (w^2 + beta^2)), below m (w^2 + beta^2) |.|
    miss = float(np.linalg.norm(desired - x0.mean(axis=0)))
    expected = m * beta**2 * miss / (1 + m * (w**2 + beta**2))
    assert err == pytest.approx(expected, rel=1e-6, abs=1e-9)
    assert err <= m * (w**2 + beta**2) * miss + 1e-9
    spread = float(np.max(np.linalg.norm(x0 - desired, axis=1)))
    if m * beta**2 <= 1e-3:  # the bound 1e-3 (1 + spread) needs the damping small enough
        assert err <= 1e-3 * (1 + spread)
    rms0 = rms_to_centroid(x0)
    if rms0 > 1.0:
        same = x0 + (desired - x0.mean(axis=0))  # same control: the formation translated
        assert rms_to_centroid(res.x) < rms_to_centroid(same)


def test_ik_centroid_bound_of_the_brief_needs_small_damping():
    """15 agents, beta = 1e-2: the residual (about 1.5e-3 of the distance) exceeds 1e-3 (1 +
    spread); this is the math of E, not a defect (see the closed form in the property test)."""
    x0 = np.array([[500.0, 500.0]] * 14 + [[499.0, 499.0]])
    desired = np.array([-500.0, -500.0])
    res = ik_solve(x0, np.zeros((0, 2)), desired, np.broadcast_to(desired, x0.shape), 1e-4, 1e-2)
    spread = float(np.max(np.linalg.norm(x0 - desired, axis=1)))
    assert res.centroid_error_m > 1e-3 * (1 + spread)


@pytest.mark.parametrize("seed", range(8))
def test_ik_null_space_moves_fraction_toward_postural(seed):
    rng = np.random.default_rng(100 + seed)
    m = int(rng.integers(2, 15))
    x0 = rng.uniform(-500, 500, (m, 2))
    desired = rng.uniform(-500, 500, 2)
    w, beta = 10 ** rng.uniform(-4, -2), 10 ** rng.uniform(-4, -2)
    res = ik_solve(x0, np.zeros((0, 2)), desired, np.broadcast_to(desired, x0.shape), w, beta)
    dev0 = x0 - x0.mean(axis=0)
    dev = res.x - res.x.mean(axis=0)
    frac = w**2 / (w**2 + beta**2)
    np.testing.assert_allclose(dev, (1 - frac) * dev0, rtol=0, atol=1e-3 * np.abs(dev0).max())
    shrink = 1 - np.linalg.norm(dev, axis=1) / np.linalg.norm(dev0, axis=1)
    np.testing.assert_allclose(shrink, frac, rtol=1e-3, atol=1e-9)


@pytest.mark.parametrize("start", [(0.0, 0.0), (300.0, -400.0), (-250.0, 120.0)])
def test_ik_lone_agent_reaches_desired_centroid(start):
    desired = np.array([40.0, 75.0])
    res = ik_solve(np.array([start]), np.zeros((0, 2)), desired, desired[None], 1e-3, 1e-3)
    assert np.linalg.norm(res.x[0] - desired) < 1e-3
    assert res.centroid_error_m < 1e-3


def test_ik_convergence_flag():
    rng = np.random.default_rng(7)
    x0 = rng.uniform(-300, 300, (6, 2))
    desired = np.array([50.0, -20.0])
    post = np.broadcast_to(desired, x0.shape)
    capped = ik_solve(x0, np.zeros((0, 2)), desired, post, 1e-3, 1e-3, alpha=0.5, max_iterations=3)
    assert not capped.converged
    assert capped.iterations == 3
    full = ik_solve(x0, np.zeros((0, 2)), desired, post, 1e-3, 1e-3)
    assert full.converged
    assert full.iterations <= 50


def test_ik_rejects_no_movable_agent():
    with pytest.raises(ValueError, match="movable"):
        ik_solve(np.zeros((0, 2)), np.ones((2, 2)), np.zeros(2), np.zeros((0, 2)), 1e-3, 1e-3)


@pytest.mark.parametrize("beta", [0.0, -1e-3, float("nan")])
def test_ik_rejects_non_positive_damping(beta):
    with pytest.raises(ValueError, match="beta"):
        ik_solve(np.ones((2, 2)), np.zeros((0, 2)), np.zeros(2), np.zeros((2, 2)), 1e-3, beta)


# ---------------------------------------------------------------------------------------------
# postural_weight


def test_postural_weight_distance_schedule():
    w_max, L = 1e-3, 100.0
    assert postural_weight("distance", w_max, 0.0, L, 0.0, 0.05) == w_max
    assert postural_weight("distance", w_max, L, L, 0.0, 0.05) == pytest.approx(
        w_max / math.e, rel=1e-12
    )
    ws = [postural_weight("distance", w_max, d, L, 0.0, 0.05) for d in np.linspace(0, 1000, 101)]
    assert all(a > b for a, b in zip(ws[:-1], ws[1:], strict=True))


def test_postural_weight_time_schedule():
    w_max, r = 1e-3, 0.05
    assert postural_weight("time", w_max, 0.0, 100.0, 0.0, r) == 0.0
    assert postural_weight("time", w_max, 0.0, 100.0, 1e3, r) == pytest.approx(w_max, rel=1e-12)
    for t in [0.5, 1.0, 10.0, 37.0, 100.0, 250.0]:
        matlab = 2e-3 * (1 / (1 + math.exp(-0.05 * t)) - 0.5)
        assert postural_weight("time", w_max, 0.0, 100.0, t, r) == pytest.approx(matlab, rel=1e-12)
    ws = [postural_weight("time", w_max, 0.0, 100.0, t, r) for t in np.linspace(0, 300, 61)]
    assert all(a < b for a, b in zip(ws[:-1], ws[1:], strict=True))


def test_postural_weight_unknown_schedule():
    with pytest.raises(ValueError, match="postural_schedule"):
        postural_weight("logistic", 1e-3, 0.0, 100.0, 0.0, 0.05)


# ---------------------------------------------------------------------------------------------
# Guidance.step on hand-built beliefs


def beliefs(positions, known=None):
    """Every agent believes the same positions (N, 3); known defaults to everyone."""
    p = np.asarray(positions, float)
    n = len(p)
    mean = np.broadcast_to(p, (n, n, 3)).copy()
    return mean, np.ones((n, n), bool) if known is None else np.asarray(known, bool)


def step(block, t_s, phase, mean, known, sink_mps=None, cov=None):
    """One Guidance.step on the beliefs (mean, known, cov)."""
    return block.step(t_s, GuidanceInputs(phase, Beliefs(mean, known, cov), sink_mps))


TARGET = np.array([10.0, -20.0])


def test_step_same_control():
    rng = np.random.default_rng(3)
    n = 6
    truth = np.column_stack([rng.uniform(-400, 400, (n, 2)), rng.uniform(50, 600, n)])
    mean = truth[None] + rng.normal(0, 5, (n, n, 3))  # every agent has its own beliefs
    known = rng.random((n, n)) < 0.5
    np.fill_diagonal(known, True)
    phase = np.array([2, 2, 1, 2, 3, 2])
    S = np.array([[40.0, 5.0], [5.0, 20.0]])
    R = np.array([[0.2, 0.05], [0.05, 0.1]])
    cfg = GuidanceConfig(mode="same", target_xy=tuple(TARGET), dt=1.0, horizon="infinite",
                         state_weight=S, input_weight=R)  # fmt: skip
    out = step(Guidance(cfg), 0.0, phase, mean, known)
    K = dare_gain(1.0, S, R)
    for i in range(n):
        own = mean[i, i, :2]
        if phase[i] != 2:
            assert not out.guided[i]
            np.testing.assert_array_equal(out.goals[i], own)
            continue
        assert out.guided[i]
        c = mean[i, known[i], :2].mean(axis=0)
        u = -K @ (c - TARGET)
        np.testing.assert_allclose(out.centroid[i], c, rtol=1e-12)
        np.testing.assert_allclose(out.input[i], u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.desired_centroid[i], c + u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.goals[i], own + u, rtol=1e-9, atol=1e-9)
    assert out.horizon_steps.tolist() == [0] * n


def test_step_direct():
    pos = [[100.0, 0.0, 300.0], [0.0, 200.0, 300.0], [-50.0, -50.0, 300.0]]
    mean, known = beliefs(pos)
    phase = np.array([2, 0, 2])
    out = step(
        Guidance(GuidanceConfig(mode="direct", target_xy=tuple(TARGET))), 0.0, phase, mean, known
    )
    np.testing.assert_array_equal(out.goals[[0, 2]], [TARGET, TARGET])
    np.testing.assert_array_equal(out.goals[1], pos[1][:2])
    assert out.guided.tolist() == [True, False, True]


def fully_connected_swarm():
    """Five agents around (90, 20) (about 100 m from the target), 300 m up."""
    xy = np.array([[60.0, 0.0], [130.0, 40.0], [90.0, 70.0], [50.0, 50.0], [120.0, -60.0]])
    return np.column_stack([xy, np.full(len(xy), 300.0)])


@pytest.mark.parametrize("horizon", ["infinite", "to-ground"])
def test_step_ik_fully_connected(horizon):
    pos = fully_connected_swarm()
    mean, known = beliefs(pos)
    phase = np.full(len(pos), 2)
    cfg = GuidanceConfig(mode="ik", target_xy=tuple(TARGET), horizon=horizon)
    out = step(Guidance(cfg), 0.0, phase, mean, known)
    same = step(
        Guidance(GuidanceConfig(mode="same", target_xy=tuple(TARGET), horizon=horizon)),
        0.0,
        phase,
        mean,
        known,
    )
    c_d = out.desired_centroid[0]
    np.testing.assert_allclose(
        out.desired_centroid, np.broadcast_to(c_d, (len(pos), 2)), rtol=1e-12
    )
    assert np.linalg.norm(out.goals.mean(axis=0) - c_d) < 1e-3
    assert rms_to_centroid(out.goals) < rms_to_centroid(same.goals)
    # the goals are the minimizer of E with w from the distance schedule
    c = pos[:, :2].mean(axis=0)
    w = 1e-3 * math.exp(-np.linalg.norm(c - TARGET) / 100.0)
    np.testing.assert_allclose(out.weight, w, rtol=1e-12)
    ref = ik_reference(pos[:, :2], np.zeros((0, 2)), c_d, c_d, w, 1e-3)
    assert np.max(np.abs(out.goals - ref)) < 1e-6
    np.testing.assert_allclose(out.ik_error_m, np.linalg.norm(c_d - ref.mean(axis=0)), atol=1e-6)


def test_step_ik_lone_agent_heads_for_target():
    pos = np.array([[300.0, -200.0, 200.0], [-400.0, 100.0, 250.0]])
    mean, _ = beliefs(pos)
    known = np.eye(2, dtype=bool)  # nobody knows anybody else
    cfg = GuidanceConfig(mode="ik", target_xy=tuple(TARGET), dt=1.0, state_weight=50.0,
                         input_weight=0.1)  # fmt: skip
    out = step(Guidance(cfg), 0.0, np.array([2, 2]), mean, known)
    for i in range(2):
        p = pos[i, :2]
        np.testing.assert_allclose(out.centroid[i], p)
        assert np.linalg.norm(out.goals[i] - (p + out.input[i])) < 1e-3
        assert np.linalg.norm(out.goals[i] - TARGET) < 0.01 * np.linalg.norm(p - TARGET)


def test_step_ik_landed_agent_stays_fixed():
    pos = np.array([[150.0, 80.0, 200.0], [-60.0, 40.0, 0.0]])  # agent 1 believed landed
    mean, known = beliefs(pos)
    cfg = GuidanceConfig(mode="ik", target_xy=tuple(TARGET))
    out = step(Guidance(cfg), 0.0, np.array([2, 3]), mean, known)
    c_d = out.desired_centroid[0]
    np.testing.assert_allclose(out.centroid[0], pos[:, :2].mean(axis=0))
    assert np.linalg.norm(np.mean([out.goals[0], pos[1, :2]], axis=0) - c_d) < 1e-3
    np.testing.assert_array_equal(out.goals[1], pos[1, :2])  # not guided: its own position
    # with agent 1 airborne, both move and agent 0 alone no longer compensates
    pos_air = pos.copy()
    pos_air[1, 2] = 200.0
    mean_air, _ = beliefs(pos_air)
    out_air = step(Guidance(cfg), 0.0, np.array([2, 3]), mean_air, known)
    assert np.linalg.norm(np.mean([out_air.goals[0], pos[1, :2]], axis=0) - c_d) > 1.0


@pytest.mark.parametrize(
    "z, sink, steps",
    [(100.0, None, 21), (100.0, 2.0, 50), (10 * 4.871, None, 10), (0.0, None, 1), (3.0, None, 1)],
)
def test_step_to_ground_horizon(z, sink, steps):
    pos = np.array([[200.0, -100.0, z]])
    mean, known = beliefs(pos)
    cfg = GuidanceConfig(mode="same", target_xy=tuple(TARGET), horizon="to-ground")
    sink_mps = None if sink is None else np.array([sink])
    out = step(Guidance(cfg), 0.0, np.array([2]), mean, known, sink_mps=sink_mps)
    assert out.horizon_steps[0] == steps
    K = finite_horizon_gains(1.0, S_REPORT, R_REPORT, steps)[steps - 1]
    assert out.gain[0] == pytest.approx(K[0, 0], rel=1e-12)
    np.testing.assert_allclose(out.input[0], -K @ (pos[0, :2] - TARGET), rtol=1e-12)


def test_step_to_ground_gain_cache_grows():
    """A long horizon after a short one (the gain table is extended, not reused stale)."""
    g = Guidance(GuidanceConfig(mode="same", target_xy=tuple(TARGET), dt=0.5, state_weight=1.0,
                                input_weight=1.0))  # fmt: skip
    ref = finite_horizon_gains(0.5, I2, I2, 300)
    for steps in [3, 70, 300, 5]:
        np.testing.assert_allclose(g.gain(steps), ref[steps - 1], rtol=1e-12)


def test_step_infinite_horizon():
    pos = np.array([[200.0, -100.0, 100.0]])
    mean, known = beliefs(pos)
    cfg = GuidanceConfig(mode="same", target_xy=tuple(TARGET), horizon="infinite")
    out = step(Guidance(cfg), 0.0, np.array([2]), mean, known)
    assert out.horizon_steps[0] == 0
    assert out.gain[0] == pytest.approx(dare_gain(1.0, S_REPORT, R_REPORT)[0, 0], rel=1e-9)


def test_step_time_schedule_counts_from_opening():
    """Time schedule: w = 0 at the opening step (formation kept), then grows with t - t_open."""
    pos = fully_connected_swarm()
    mean, known = beliefs(pos)
    phase = np.full(len(pos), 2)
    g = Guidance(GuidanceConfig(mode="ik", target_xy=tuple(TARGET), postural_schedule="time"))
    first = step(g, 40.0, phase, mean, known)
    assert np.all(first.weight == 0.0)
    assert rms_to_centroid(first.goals) == pytest.approx(rms_to_centroid(pos[:, :2]), rel=1e-9)
    later = step(g, 60.0, phase, mean, known)
    np.testing.assert_allclose(later.weight, 2e-3 * (1 / (1 + math.exp(-0.05 * 20.0)) - 0.5))


# ---------------------------------------------------------------------------------------------
# GuidanceConfig validation


@pytest.mark.parametrize(
    "field, value",
    [
        ("mode", "none"),
        ("horizon", "finite"),
        ("postural_target", "goal"),
        ("postural_schedule", "logistic"),
        ("dt", 0.0),
        ("dt", -1.0),
        ("dt", float("nan")),
        ("state_weight", -1.0),
        ("state_weight", ((1.0, 0.0), (0.0, -2.0))),
        ("state_weight", ((1.0, 0.5), (0.0, 1.0))),
        ("input_weight", 0.0),
        ("input_weight", ((1.0, 2.0), (2.0, 1.0))),
        ("input_weight", ((1.0, 0.3), (-0.3, 1.0))),
        ("damping", 0.0),
        ("ik_tolerance_m", -1e-6),
        ("ik_max_iterations", 0),
        ("postural_weight", -1e-3),
    ],
)
def test_config_rejects(field, value):
    kwargs = {"mode": "ik", "target_xy": (0.0, 0.0), field: value}
    with pytest.raises(ValueError, match=field):
        GuidanceConfig(**kwargs)


def test_config_accepts_defaults_and_matrices():
    cfg = GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), state_weight=((2.0, 1.0), (1.0, 2.0)))
    np.testing.assert_array_equal(cfg.S, [[2.0, 1.0], [1.0, 2.0]])
    np.testing.assert_array_equal(cfg.R, 0.1 * I2)


def test_config_rejects_nan_postural_weight():
    with pytest.raises(ValueError, match="postural_weight"):
        GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), postural_weight=float("nan"))


def test_config_nearly_symmetric_weight_is_usable():
    S = ((1.0, 0.5), (0.5 + 1e-9, 1.0))  # accepted by the validation
    g = Guidance(GuidanceConfig(mode="same", target_xy=(0.0, 0.0), horizon="infinite",
                                state_weight=S))  # fmt: skip
    np.testing.assert_allclose(g.gain(0), dare_gain(1.0, np.array([[1.0, 0.5], [0.5, 1.0]]),
                                                    0.1 * I2), rtol=1e-6)  # fmt: skip


# ---------------------------------------------------------------- landing spots already taken


@settings(max_examples=50, deadline=None)
@given(
    gx=st.floats(-50, 50),
    gy=st.floats(-50, 50),
    sx=st.floats(-50, 50),
    sy=st.floats(-50, 50),
    clearance=st.floats(1.0, 30.0),
)
def test_keep_clear_leaves_the_goal_outside_a_taken_spot(gx, gy, sx, sy, clearance) -> None:
    from controllers.guidance import keep_clear

    goal, spot = np.array([gx, gy]), np.array([sx, sy])
    out = keep_clear(goal, np.array([60.0, 60.0]), spot[None], clearance)
    if np.linalg.norm(goal - spot) >= clearance:
        np.testing.assert_array_equal(out, goal)  # a free goal is not touched
    else:
        assert np.linalg.norm(out - spot) == pytest.approx(clearance, rel=1e-9)
        if np.linalg.norm(goal - spot) > 1e-6:  # pushed radially, on the goal's side
            u = (goal - spot) / np.linalg.norm(goal - spot)
            np.testing.assert_allclose((out - spot) / clearance, u, atol=1e-9)


def test_keep_clear_goal_on_the_spot_moves_toward_the_agent_side() -> None:
    from controllers.guidance import keep_clear

    out = keep_clear(np.zeros(2), np.array([0.0, 40.0]), np.zeros((1, 2)), 15.0)
    np.testing.assert_allclose(out, [0.0, 15.0])


def test_guidance_keeps_goals_off_landed_agents() -> None:
    """Agent 1 believed landed at the target: agent 0's goal is not on top of it."""
    cfg = GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), landed_clearance_m=15.0)
    mean = np.zeros((2, 2, 3))
    mean[:, 0] = [30.0, 0.0, 200.0]
    mean[:, 1] = [0.0, 0.0, 0.0]
    out = step(Guidance(cfg), 0.0, np.array([2, 3]), mean, np.ones((2, 2), bool))
    assert np.linalg.norm(out.goals[0]) == pytest.approx(15.0, rel=1e-9)
    # the nearest point off the landed canopy: on the agent's side, no need to fly over it
    assert out.goals[0][0] > 0


# ------------------------------------------------------ landed agents in the centroid model


def test_same_control_makes_up_for_the_landed_agents() -> None:
    """One of two agents landed: the centroid model's input matrix is dt m/n, so the airborne
    agent's same-control goal puts the pair's centroid on the target (dead-beat LQR)."""
    cfg = GuidanceConfig(mode="same", target_xy=(0.0, 0.0), horizon="infinite",
                         landed_clearance_m=0.0)  # fmt: skip
    mean = np.zeros((2, 2, 3))
    mean[:, 0] = [30.0, 0.0, 200.0]
    mean[:, 1] = [10.0, 0.0, 0.0]
    out = step(Guidance(cfg), 0.0, np.array([2, 3]), mean, np.ones((2, 2), bool))
    assert out.share[0] == pytest.approx(0.5)
    K = dlqr_gain(0.5, cfg.S, cfg.R)
    np.testing.assert_allclose(out.gain[0], K[0, 0], rtol=1e-12)
    pair = 0.5 * (out.goals[0] + mean[0, 1, :2])
    assert np.linalg.norm(pair) < 0.01 * 20.0  # the centroid was 20 m off
    np.testing.assert_allclose(out.desired_centroid[0],
                               out.centroid[0] + 0.5 * out.input[0], atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("share, ratio", [("time-to-ground", 4.0), ("uniform", 1.0)])
def test_ik_shares_the_correction_by_time_to_ground(share: str, ratio: float) -> None:
    """Two airborne agents (100 m and 400 m up) and a landed one; without posture the one with
    four times the time left takes four times the correction (uniform: equal shares)."""
    cfg = GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), postural_weight=0.0, ik_share=share,
                         landed_clearance_m=0.0, horizon="infinite")  # fmt: skip
    pos = np.array([[30.0, 0.0, 100.0], [30.0, 10.0, 400.0], [30.0, -10.0, 0.0]])
    mean = np.broadcast_to(pos, (3, 3, 3)).copy()
    out = step(Guidance(cfg), 0.0, np.array([2, 2, 3]), mean, np.ones((3, 3), bool))
    # agent 0's own IK solution for both airborne agents is not returned, only its goal; the
    # shares follow from the goals of agents 0 and 1 (same beliefs, same problem)
    d0 = np.linalg.norm(out.goals[0] - pos[0, :2])
    d1 = np.linalg.norm(out.goals[1] - pos[1, :2])
    assert d1 / d0 == pytest.approx(ratio, rel=1e-3)
    c_new = (out.goals[0] + out.goals[1] + pos[2, :2]) / 3
    assert np.linalg.norm(c_new - out.desired_centroid[0]) < 1e-3


def test_guidance_is_local_to_each_agents_row() -> None:
    """DESIGN §4: agent i's goal depends only on row i of the beliefs (and its own phase)."""
    rng = np.random.default_rng(7)
    n = 6
    mean = rng.uniform(-200, 200, (n, n, 3))
    mean[..., 2] = rng.uniform(50, 500, (n, n))
    known = rng.random((n, n)) < 0.6
    np.fill_diagonal(known, True)
    phase = np.full(n, 2)
    for mode in ("ik", "same"):
        cfg = GuidanceConfig(mode=mode, target_xy=(0.0, 0.0))
        base = step(Guidance(cfg), 3.0, phase, mean, known)
        other = mean.copy()
        other[1:] = rng.uniform(-200, 200, other[1:].shape)  # every row but agent 0's
        known2 = known.copy()
        known2[1:] = rng.random((n - 1, n)) < 0.5
        np.fill_diagonal(known2, True)
        moved = step(Guidance(cfg), 3.0, phase, other, known2)
        np.testing.assert_array_equal(base.goals[0], moved.goals[0])
        np.testing.assert_array_equal(base.desired_centroid[0], moved.desired_centroid[0])


def test_step_rejects_beliefs_of_the_wrong_shape() -> None:
    g = Guidance(GuidanceConfig(mode="ik", target_xy=(0.0, 0.0)))
    with pytest.raises(ValueError, match="mean"):
        step(g, 0.0, np.full(3, 2), np.zeros((3, 2, 3)), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="cov"):
        step(
            g,
            0.0,
            np.full(2, 2),
            np.zeros((2, 2, 3)),
            np.ones((2, 2), bool),
            cov=np.zeros((2, 3, 3)),
        )


def _nearest_clear_by_search(goal, spots, clearance, span, steps=801):
    """The nearest point of a fine grid (and of the rays from the goal) that is clear of every
    disc: an independent upper bound on the distance to the nearest clear point."""
    xs = np.linspace(goal[0] - span, goal[0] + span, steps)
    ys = np.linspace(goal[1] - span, goal[1] + span, steps)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    clear = np.ones(len(pts), bool)
    for s in spots:
        clear &= np.hypot(pts[:, 0] - s[0], pts[:, 1] - s[1]) >= clearance
    d = np.hypot(pts[:, 0] - goal[0], pts[:, 1] - goal[1])
    return float(d[clear].min()) if clear.any() else np.inf


@pytest.mark.parametrize("seed", range(12))
def test_keep_clear_is_the_nearest_clear_point(seed) -> None:
    """In a field of overlapping discs: the goal kept clear is clear of every disc, and no point
    of a fine grid round the goal that is clear is nearer (within the grid's resolution)."""
    from controllers.guidance import keep_clear

    rng = np.random.default_rng(seed)
    spots = rng.uniform(-80.0, 80.0, (int(rng.integers(2, 30)), 2))
    clearance = float(rng.uniform(10.0, 40.0))
    goal = rng.uniform(-60.0, 60.0, 2)
    out = keep_clear(goal, rng.uniform(-100, 100, 2), spots, clearance)
    assert np.min(np.hypot(*(out - spots).T)) >= clearance * (1 - 1e-9)
    span = 200.0
    found = _nearest_clear_by_search(goal, spots, clearance, span)
    cell = 2 * span / 800
    assert np.linalg.norm(out - goal) <= found + 1e-9
    assert np.linalg.norm(out - goal) >= found - cell * math.sqrt(2)


def test_keep_clear_between_two_overlapping_discs_takes_the_corner() -> None:
    """Two discs of 25 m round (±20, 0) and a goal at the origin: the nearest clear points are
    the crossings (0, ±15); pushing out of one disc would land in the other."""
    from controllers.guidance import keep_clear

    out = keep_clear(np.array([0.0, 1.0]), np.array([0.0, 50.0]),
                     np.array([[-20.0, 0.0], [20.0, 0.0]]), 25.0)  # fmt: skip
    np.testing.assert_allclose(out, [0.0, 15.0], atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_keep_clear_in_a_landed_crowd_is_clear_of_every_canopy(seed) -> None:
    """A 1000-agent landing: hundreds of overlapping discs; the goal found is clear of all of
    them when the crowd's nearest 128 discs round the goal are enough to decide it, and clear of
    those 128 at least."""
    from controllers.clearance import MAX_DISCS
    from controllers.guidance import keep_clear

    rng = np.random.default_rng(seed)
    spots = rng.uniform(-250.0, 250.0, (int(rng.integers(50, 400)), 2))
    clearance = float(rng.uniform(25.0, 45.0))
    for goal in rng.uniform(-120.0, 120.0, (4, 2)):
        out = keep_clear(goal, rng.uniform(-250.0, 250.0, 2), spots, clearance)
        d = np.hypot(*(out - spots).T)
        near = np.argsort(np.hypot(*(goal - spots).T) - clearance)[:MAX_DISCS]
        assert d[near].min() >= clearance * (1 - 1e-9)
        if len(spots) <= MAX_DISCS:
            assert d.min() >= clearance * (1 - 1e-9)


# ---------------------------------------------------------------- the landing plan (slots)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400), st.floats(1.0, 200.0))
def test_landing_slots_are_spaced_and_centred(n, spacing) -> None:
    """n slots, no two closer than the spacing, summing to zero, as compact as the lattice
    allows: the farthest is within the radius of a disc of n hexagonal cells (area √3/2 s²
    each) plus two spacings."""
    from controllers.guidance import landing_slots

    s = landing_slots(n, spacing)
    assert s.shape == (n, 2)
    np.testing.assert_allclose(s.sum(axis=0), 0.0, atol=1e-9 * spacing * n)
    if n > 1:
        d = np.linalg.norm(s[:, None] - s[None], axis=2)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= spacing * (1 - 1e-9)
    radius = spacing * math.sqrt(n * math.sqrt(3) / 2 / math.pi)
    assert np.linalg.norm(s, axis=1).max() <= radius + 2 * spacing


def test_landing_slots_of_the_13_agent_plan_are_two_whole_rings() -> None:
    from controllers.guidance import landing_slots

    r = np.sort(np.linalg.norm(landing_slots(13, 50.0), axis=1))
    np.testing.assert_allclose(r, [0.0] + [50.0] * 6 + [50.0 * math.sqrt(3)] * 6, atol=1e-9)


@pytest.mark.parametrize("bad", [(0, 10.0), (2.5, 10.0), (3, 0.0), (3, float("nan"))])
def test_landing_slots_reject(bad) -> None:
    from controllers.guidance import landing_slots

    with pytest.raises(ValueError):
        landing_slots(*bad)


@pytest.mark.parametrize("seed", range(6))
def test_assign_slots_is_the_optimal_assignment(seed) -> None:
    """Against every permutation (n = 6): the least sum of squared distances between the
    release offsets and the slots."""
    import itertools

    from controllers.guidance import assign_slots, landing_slots

    rng = np.random.default_rng(seed)
    release = rng.uniform(-250, 250, (6, 2)) + [500.0, 500.0]
    slots = landing_slots(6, 40.0)
    got = assign_slots(release, slots)
    a = release - release.mean(axis=0)
    best = min(itertools.permutations(range(6)),
               key=lambda p: float(((a - slots[list(p)]) ** 2).sum()))  # fmt: skip
    assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, slots.tolist()))
    np.testing.assert_allclose(((a - got) ** 2).sum(), ((a - slots[list(best)]) ** 2).sum())


def test_assign_slots_keeps_a_layout_that_is_the_plan_scaled() -> None:
    """Released in the plan's own layout, three times larger, shuffled and far away: every
    agent gets the slot it is released at."""
    from controllers.guidance import assign_slots, landing_slots

    slots = landing_slots(19, 30.0)
    order = np.random.default_rng(1).permutation(19)
    release = 3.0 * slots[order] + [800.0, -300.0]
    np.testing.assert_allclose(assign_slots(release, slots), slots[order], atol=1e-9)


def _slot_case(mode: str, seed: int = 4):
    rng = np.random.default_rng(seed)
    n = 7
    truth = np.column_stack([rng.uniform(-300, 300, (n, 2)), rng.uniform(100, 500, n)])
    mean = truth[None] + rng.normal(0, 3, (n, n, 3))
    known = rng.random((n, n)) < 0.6
    np.fill_diagonal(known, True)
    slots = np.round(rng.uniform(-80, 80, (n, 2)), 3)
    cfg = dict(mode=mode, target_xy=tuple(TARGET), landed_clearance_m=0.0)
    return n, mean, known, slots, cfg


@pytest.mark.parametrize("mode", ["ik", "direct"])
def test_slots_are_the_report_guidance_of_the_positions_less_the_slots(mode) -> None:
    """The landing plan is a change of coordinates: the goals with slots equal the report's
    goals (no plan) computed on the beliefs x_j - slot_j, plus the agent's own slot."""
    n, mean, known, slots, cfg = _slot_case(mode)
    phase = np.full(n, 2)
    planned = step(Guidance(GuidanceConfig(**cfg, slots=tuple(map(tuple, slots.tolist())))),
                   0.0, phase, mean, known)  # fmt: skip
    shifted = mean.copy()
    shifted[:, :, :2] -= slots[None, :, :]
    plain = step(Guidance(GuidanceConfig(**cfg)), 0.0, phase, shifted, known)
    np.testing.assert_allclose(planned.goals, plain.goals + slots, atol=1e-9)
    np.testing.assert_allclose(planned.centroid, plain.centroid, atol=1e-9)


def test_a_lone_agent_with_a_slot_heads_for_it() -> None:
    pos = np.array([[300.0, -200.0, 200.0], [-400.0, 100.0, 250.0]])
    mean, _ = beliefs(pos)
    slots = ((40.0, 0.0), (-40.0, 0.0))
    cfg = GuidanceConfig(mode="ik", target_xy=tuple(TARGET), slots=slots)
    out = step(Guidance(cfg), 0.0, np.array([2, 2]), mean, np.eye(2, dtype=bool))
    for i in range(2):
        slot = TARGET + slots[i]
        p = pos[i, :2]
        assert np.linalg.norm(out.goals[i] - slot) < 0.01 * np.linalg.norm(p - slot)


def test_slots_keep_the_goals_off_landed_agents_where_they_are() -> None:
    """keep_clear works on the canopies' true places, not on their slot coordinates."""
    cfg = GuidanceConfig(mode="direct", target_xy=(0.0, 0.0), landed_clearance_m=15.0,
                         slots=((0.0, 0.0), (100.0, 0.0)))  # fmt: skip
    mean = np.zeros((2, 2, 3))
    mean[:, 0] = [30.0, 0.0, 200.0]
    mean[:, 1] = [5.0, 0.0, 0.0]  # agent 1 landed 5 m from agent 0's slot, far off its own
    out = step(Guidance(cfg), 0.0, np.array([2, 3]), mean, np.ones((2, 2), bool))
    assert np.linalg.norm(out.goals[0] - [5.0, 0.0]) == pytest.approx(15.0, rel=1e-9)


def test_slots_of_the_wrong_size_or_shape_are_rejected() -> None:
    with pytest.raises(ValueError, match="slots"):
        GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), slots=((1.0, 2.0, 3.0),))
    cfg = GuidanceConfig(mode="ik", target_xy=(0.0, 0.0), slots=((1.0, 2.0),))
    mean, known = beliefs([[0.0, 0.0, 100.0], [10.0, 0.0, 100.0]])
    with pytest.raises(ValueError, match="landing plan of 1 slots for 2 agents"):
        step(Guidance(cfg), 0.0, np.array([2, 2]), mean, known)
