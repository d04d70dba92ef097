"""Self-localization (controllers.selfloc): KF/EKF consistency against the real plant FMUs
(NEES/NIS over Monte-Carlo runs), no opening spike (code notes §4 bug 6), GPS outage, error
against GPS probability (report Fig. 7), and unit checks of the exact arc, the compass wrap,
landed agents, the onboard sink model, the command moments and covariance intersection.

Truth: one ``cosim.plant.fmu.PlantArray`` of M instances of the built-in plant FMU, each with its own
seed, white wind (sigma 1 m/s, tau 0) and the default actuator noise (10 % of the bound at
coverage 3). GPS fixes, compass readings and the initial estimate errors are drawn here with
numpy generators. Commands are mid-range (no saturation bias): linear (5 m/s along a slowly
turning direction, brake 1.5 m/s), unicycle (v 6.5 m/s, ω = 0.2 sin(0.1 t + φ) rad/s, brake 1.5).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar
from scipy.stats import chi2
from scipy.stats import t as student_t

from controllers.model import OnboardModel
from controllers.selfloc import (
    PHASE_LANDED,
    PHASE_OPEN,
    SelfLocalization,
    SelfLocConfig,
    SinkModel,
    SinkParams,
    clipped_normal_moments,
    constant_drag_fall,
    norm_saturated_moments,
    unicycle_arc,
    wrap_angle,
)
from cosim.plant.build import ensure_fmu
from cosim.plant.fmu import FmuFile, PlantArray
from tests.stats import Z, binomial_se

OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "heading", "phase"]
INPUTS = {
    "linear": ["vx_cmd", "vy_cmd", "brake_cmd", "wind_x", "wind_y", "wind_z"],
    "unicycle": ["v_cmd", "omega_cmd", "brake_cmd", "wind_x", "wind_y", "wind_z"],
}
KINDS = ["linear", "unicycle"]


# ---------------------------------------------------------------------------------------------
# Monte-Carlo driver: M plant instances = M independent runs of one agent


@dataclass
class Runs:
    """Per step k = 0..T (k = 0: the initial estimate) and run m."""

    n: int  # NEES dimension
    nees: np.ndarray  # (T+1, M)
    err: np.ndarray  # (T+1, M, 3) truth - posterior position, m
    cov: np.ndarray  # (T+1, M, 3, 3) posterior position covariance
    prior_err: np.ndarray  # (T+1, M, 3) truth - predicted position
    prior_cov: np.ndarray  # (T+1, M, 3, 3)
    post_z_prev: np.ndarray  # (T+1, M) posterior z of the previous step
    truth_z: np.ndarray  # (T+1, M)
    phase: np.ndarray  # (T+1, M)
    gps_nis: np.ndarray  # (T+1, M), NaN where no fix
    compass_nis: np.ndarray  # (T+1, M)
    heading_err: np.ndarray  # (T+1, M)
    heading_var: np.ndarray  # (T+1, M)


def commands(kind: str, t: float, phi: np.ndarray) -> np.ndarray:
    m = len(phi)
    if kind == "linear":
        return np.column_stack([5 * np.cos(0.05 * t + phi), 5 * np.sin(0.05 * t + phi),
                                np.full(m, 1.5)])  # fmt: skip
    return np.column_stack([np.full(m, 6.5), 0.2 * np.sin(0.1 * t + phi), np.full(m, 1.5)])


@functools.cache
def monte_carlo(kind: str, runs: int, steps: int, gps_prob: float, seed: int,
                deploy_time: float = 0.0, inflation_s: float = 0.0, known_deploy: bool = True,
                outage: tuple[int, int] | None = None, z0: float = 1000.0) -> Runs:  # fmt: skip
    """M = runs instances of the plant, each its own run; the filter of agent m only sees its
    own plant. outage = (first, last) step indices k with no GPS fix."""
    rng = np.random.default_rng(seed)
    file = FmuFile(ensure_fmu(kind))
    m = runs
    xy0 = rng.uniform(-300, 300, (m, 2))
    h0 = rng.uniform(-np.pi, np.pi, m)
    params = [dict(x0=xy0[i, 0], y0=xy0[i, 1], z0=z0, heading0=h0[i],
                   seed=int(rng.integers(1, 2**31 - 1)), deploy_time=deploy_time,
                   inflation_s=inflation_s, wind_sigma=1.0, wind_tau=0.0, step_s=0.01)
              for i in range(m)]  # fmt: skip
    plant = PlantArray(file, OUTPUTS, INPUTS[kind], params)
    try:
        sink = SinkParams(inflation_s=inflation_s, deploy_time=deploy_time if known_deploy else -1)
        cfg = SelfLocConfig(kind=kind, model=OnboardModel(kind=kind, drag=sink))
        truth = plant.read().copy()
        est = truth[:, :3] + cfg.p0_sigma_m * rng.standard_normal((m, 3))
        est_h = wrap_angle(truth[:, 6] + cfg.p0_heading_sigma_rad * rng.standard_normal(m))
        sl = SelfLocalization(cfg, est, est_h)
        phi = rng.uniform(0, 2 * np.pi, m)
        shape = (steps + 1, m)
        out = Runs(n=cfg.n_state, nees=np.zeros(shape), err=np.zeros((*shape, 3)),
                   cov=np.zeros((*shape, 3, 3)), prior_err=np.zeros((*shape, 3)),
                   prior_cov=np.zeros((*shape, 3, 3)), post_z_prev=np.zeros(shape),
                   truth_z=np.zeros(shape), phase=np.zeros(shape, int),
                   gps_nis=np.full(shape, np.nan), compass_nis=np.full(shape, np.nan),
                   heading_err=np.zeros(shape), heading_var=np.zeros(shape))  # fmt: skip

        def record(k: int) -> None:
            out.nees[k] = sl.nees(truth[:, :3], truth[:, 6])
            out.err[k] = truth[:, :3] - sl.position
            out.cov[k] = sl.position_cov
            out.truth_z[k] = truth[:, 2]
            out.phase[k] = truth[:, 7]
            out.heading_err[k] = wrap_angle(truth[:, 6] - sl.heading)
            out.heading_var[k] = sl.P[:, 3, 3]

        record(0)
        u = np.zeros((m, 6))
        for k in range(1, steps + 1):
            t = k - 1.0
            cmd = commands(kind, t, phi)
            before = truth[:, 7].astype(int)
            u[:, :3] = cmd
            plant.write(u)
            plant.step(t, 1.0)
            truth = plant.read().copy()
            out.post_z_prev[k] = sl.position[:, 2]
            sl.predict(cmd, before, truth[:, 7].astype(int))
            out.prior_err[k] = truth[:, :3] - sl.position
            out.prior_cov[k] = sl.position_cov
            valid = rng.random(m) < gps_prob
            if outage is not None and outage[0] <= k <= outage[1]:
                valid[:] = False
            gps = truth[:, :3] + cfg.gps_sigma_m * rng.standard_normal((m, 3))
            compass = wrap_angle(truth[:, 6] + cfg.compass_sigma_rad * rng.standard_normal(m))
            sl.update(gps, valid, compass)
            out.gps_nis[k] = sl.gps_nis
            out.compass_nis[k] = sl.compass_nis
            record(k)
        return out
    finally:
        plant.close()
        file.close()


def step_bounds(m: int, n: int) -> tuple[float, float]:
    """Two-sided 95 % bounds of the M-run average NEES of one step (n dof each)."""
    return chi2.ppf(0.025, m * n) / m, chi2.ppf(0.975, m * n) / m


# ---------------------------------------------------------------------------------------------
# consistency (the criterion)


@pytest.mark.slow
@pytest.mark.parametrize("gps_prob", [1.0, 0.5])
@pytest.mark.parametrize("kind", KINDS)
def test_filter_is_consistent_against_the_plant(kind, gps_prob):
    """NEES over M = 200 Monte-Carlo runs of T = 200 steps (open from the start), n = 3 (linear:
    position; the heading is inert) or 4 (unicycle: position and heading).

    Criterion, exactly:
    1. per step: the run-averaged NEES ε̄_k = (1/M) Σ_m ε_mk lies inside
       [chi2.ppf(0.025, M n) / M, chi2.ppf(0.975, M n) / M] at >= 90 % of the steps k = 1..T
       (the issue's criterion; a consistent filter is inside at 95 % of the steps on average,
       the margin to 90 % allows for the spread of that fraction, wider than a binomial's
       because ε̄_k is correlated from step to step);
    2. time-and-run average: ε̄ = (1/(M T)) Σ_k Σ_m ε_mk lies inside n ± t_0.975(M−1) s / √M,
       s = the sample standard deviation over the M (independent) runs of each run's time
       average (the issue's criterion: a 95 % interval, so a consistent filter fails it at 5 %
       of the seeds). (chi2(M T n) bounds would assume M·T independent samples; the NEES of
       one run is correlated from step to step, so they are too narrow and not used);
    3. NIS: the average GPS NIS over all updates lies inside the two-sided 99 % chi-square
       bounds of its count times 3 dof (the innovations of a consistent filter are white, so
       here the chi-square bounds are valid; 99 % because this check comes on top of the
       issue's), and the same for the compass (1 dof, unicycle);
    4. the number of GPS updates: all M T at probability 1, within Z = 5 binomial standard
       errors (0.0125 M T) of half of them at 0.5.

    Measured at these seeds (margin to the bound): 1. 92-95.5 % of the steps inside;
    2. |ε̄ - n| is 0.03 of a 0.034-0.039 half-width (unicycle at probability 1: 0.034 of
    0.037, the closest); 3. the GPS NIS mean 2.990-2.999 inside about [2.96, 3.04].
    """
    runs, steps = 200, 200
    r = monte_carlo(kind, runs, steps, gps_prob, seed=101 if gps_prob == 1.0 else 102)
    lo, hi = step_bounds(runs, r.n)
    per_step = r.nees[1:].mean(axis=1)
    inside = np.mean((per_step >= lo) & (per_step <= hi))
    assert inside >= 0.90, (inside, lo, hi, per_step.min(), per_step.max())

    per_run = r.nees[1:].mean(axis=0)
    grand = per_run.mean()
    half = student_t.ppf(0.975, runs - 1) * per_run.std(ddof=1) / math.sqrt(runs)
    assert abs(grand - r.n) <= half, (grand, r.n, half)

    nis = r.gps_nis[np.isfinite(r.gps_nis)]
    updates = runs * steps
    assert abs(len(nis) / updates - gps_prob) <= Z * binomial_se(gps_prob, updates), len(nis)
    c = len(nis)
    assert chi2.ppf(0.005, 3 * c) / c <= nis.mean() <= chi2.ppf(0.995, 3 * c) / c, nis.mean()
    if kind == "unicycle":
        cn = r.compass_nis[1:].ravel()
        assert np.all(np.isfinite(cn))  # the compass every step, whatever the GPS
        c = len(cn)
        assert chi2.ppf(0.005, c) / c <= cn.mean() <= chi2.ppf(0.995, c) / c, cn.mean()
    else:
        assert np.all(np.isnan(r.compass_nis))


@pytest.mark.slow
@pytest.mark.parametrize("known_deploy", [True, False])
@pytest.mark.parametrize("kind", KINDS)
def test_no_spike_at_the_opening(kind, known_deploy):
    """Free fall from rest, deployment at 7 s, 3 s inflation, GPS probability 0.5 (Fig. 3).

    On the opening step (the step that ends at t = 7 s, when phase 1 is first seen) and the
    five steps after it (inflation until 10 s, then open), the z error before and after the
    update is within 3 σ of the filter's covariance for >= 99 % of these run-steps and below
    12 m for all of them, whether the deployment time is known onboard
    (SinkParams.deploy_time) or only seen through the phase. The original rule (predict the
    opening step with the open sink rate, code notes §4 bug 6) is off by ≈ 40 m on the same
    data (45 m of fall in that step from rest, against 4.87 m). With the deployment time
    known, the run-averaged NEES is inside its 95 % bounds at >= 90 % of the steps over the
    whole run, free fall included (criterion 1 of the consistency test).

    Why these bounds: a consistent Gaussian error is outside 3 σ with probability 0.27 %, so
    of the 6 M = 1200 run-steps about 3 are; >= 99 % allows 12. With independent run-steps
    (binomial) a consistent filter exceeds that with probability 3.4e-5; the 6 steps of a run
    are correlated, and in the extreme (a run outside at all 6 steps or none, the 200 runs
    the independent units) failing takes 3 runs outside, probability P(Poisson(0.54) >= 3) =
    1.8 %. The spike puts nearly every run-step of the opening outside 3 σ. 12 m is a bound on
    the error itself, under a third of the ≈ 40 m spike; σ_z on these steps is 1.1-3.7 m with
    the deployment time known and up to 16 m without it (the early-deployment hypothesis), so
    12 m is not a σ bound. Measured at these seeds: 4-6 run-steps outside 3 σ, at most 8.6 m.
    """
    runs = 200
    r = monte_carlo(kind, runs, 40, 0.5, seed=7 + known_deploy, deploy_time=7.0,
                    inflation_s=3.0, known_deploy=known_deploy, z0=2000.0)  # fmt: skip
    assert np.all(r.phase[:7] == 0) and np.all(r.phase[7] == 1) and np.all(r.phase[10] == 2)
    for e, c in ((r.prior_err[7:13], r.prior_cov[7:13]), (r.err[7:13], r.cov[7:13])):
        ratio = np.abs(e[..., 2]) / np.sqrt(c[..., 2, 2])  # (6 steps, M)
        assert np.mean(ratio <= 3) >= 0.99, ratio.max(axis=1)
        assert np.max(np.abs(e[..., 2])) < 12.0, np.max(np.abs(e[..., 2]), axis=1)
    naive = r.truth_z[7] - (r.post_z_prev[7] - SinkParams().v_open * 1.0)
    assert np.mean(np.abs(naive)) > 35.0
    if known_deploy:
        lo, hi = step_bounds(runs, r.n)
        per_step = r.nees[1:].mean(axis=1)
        assert np.mean((per_step >= lo) & (per_step <= hi)) >= 0.90


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_gps_outage(kind):
    """No fixes for the 20 steps k = 11..30: every position variance grows at every step of
    the outage, and the error stays inside the 3-sigma ellipsoid of the position covariance
    (NEES_pos <= chi2.ppf(0.9973, 3), the 3-sigma probability) for >= 99 % of the agent-steps;
    the first fix after the outage shrinks the covariance again.

    Why 99 %: a consistent filter is outside the ellipsoid at 0.27 % of the 4000 agent-steps,
    about 11; 99 % allows 40. Were the agent-steps independent, a consistent filter would
    exceed that with probability about 1e-11; the 20 steps of one run's outage are strongly
    correlated, and in the extreme (a run is outside at all 20 or none) the 200 runs are the
    independent units and failing takes 3 runs outside, probability 1.8 %."""
    r = monte_carlo(kind, 200, 40, 1.0, seed=31, outage=(11, 30))
    var = np.diagonal(r.cov, axis1=2, axis2=3)  # (T+1, M, 3)
    for k in range(11, 31):
        assert np.all(var[k] > var[k - 1]), k
    assert np.all(var[31] < var[30])
    e = r.err[11:31]
    c = r.cov[11:31]
    nees_pos = np.einsum("kmi,kmi->km", e, np.linalg.solve(c, e[..., None])[..., 0])
    assert np.mean(nees_pos <= chi2.ppf(0.9973, 3)) >= 0.99
    assert np.isnan(r.gps_nis[11:31]).all() and np.isfinite(r.gps_nis[31]).all()


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_error_rises_as_gps_probability_falls(kind):
    """Mean 3D self error over all steps and runs (M = 100, T = 60): with every fix, below the
    mean 3D error of a raw fix, 2 sqrt(2/π) σ_gps = 1.60 σ_gps (a filter must beat its own
    measurement; the bound was sqrt(3) σ_gps = 1.73 σ_gps, the RMS of a fix, which a filter
    returning the raw fix would pass), and strictly rising for GPS probabilities 1, 0.6, 0.2
    (report Fig. 7). Measured: 1.08, 1.38, 2.28 σ_gps; the standard error of each mean over
    the 100 independent runs is 0.045-0.14 σ_gps, so the margins are 11, 4 and 6 of them
    (the three sweeps share the seed, which correlates them and only narrows the gaps' SE)."""
    sigma = SelfLocConfig(kind=kind).gps_sigma_m
    means = []
    for p in (1.0, 0.6, 0.2):
        r = monte_carlo(kind, 100, 60, p, seed=61)
        means.append(float(np.mean(np.linalg.norm(r.err[1:], axis=2))))
    assert means[0] < 2 * math.sqrt(2 / math.pi) * sigma, means
    assert means[0] < means[1] < means[2], means


# ---------------------------------------------------------------------------------------------
# unit checks: prediction


def _fine_unicycle(theta, v, omega, dt):
    sol = solve_ivp(lambda t, s: [v * np.cos(s[2]), v * np.sin(s[2]), omega], (0, dt),
                    [0.0, 0.0, theta], rtol=1e-12, atol=1e-12, method="DOP853")  # fmt: skip
    return sol.y[0, -1], sol.y[1, -1]


@pytest.mark.parametrize("omega", [-np.pi / 6, -0.2, -1e-7, 0.0, 1e-9, 0.3, 0.5, np.pi / 6])
@pytest.mark.parametrize("theta", [-3.1, -1.0, 0.4, 3.1])
def test_exact_arc_matches_fine_integration(theta, omega):
    for v in (0.0, 6.5, 13.0):
        arc = unicycle_arc(theta, v, omega, 1.0)
        fx, fy = _fine_unicycle(theta, v, omega, 1.0)
        assert abs(arc.dx - fx) < 1e-9 and abs(arc.dy - fy) < 1e-9


def test_euler_step_would_be_off_by_metres():
    arc = unicycle_arc(0.0, 13.0, 0.5, 1.0)
    fx, fy = _fine_unicycle(0.0, 13.0, 0.5, 1.0)
    assert math.hypot(arc.dx - fx, arc.dy - fy) < 1e-9
    assert math.hypot(13.0 - fx, 0.0 - fy) > 3.0  # Euler: x += v cos θ dt, y += v sin θ dt


@pytest.mark.parametrize("omega", [-0.5, -1e-6, 0.0, 2e-5, 0.3])
def test_arc_jacobians_match_finite_differences(omega):
    theta, v, dt, h = 0.7, 6.5, 1.0, 1e-6
    a = unicycle_arc(theta, v, omega, dt)

    def num(dth=0.0, dv=0.0, dw=0.0):
        p = unicycle_arc(theta + dth, v + dv, omega + dw, dt)
        q = unicycle_arc(theta - dth, v - dv, omega - dw, dt)
        return (p.dx - q.dx) / (2 * max(dth, dv, dw)), (p.dy - q.dy) / (2 * max(dth, dv, dw))

    for got, want in (((a.dx_dtheta, a.dy_dtheta), num(dth=h)), ((a.dx_dv, a.dy_dv), num(dv=h)),
                      ((a.dx_domega, a.dy_domega), num(dw=h))):  # fmt: skip
        assert np.allclose(got, want, atol=1e-6), (got, want)


@pytest.mark.parametrize("kind", KINDS)
def test_noise_free_prediction_matches_the_plant(kind):
    """With noise and wind off, the filter's prediction is the plant's path: the exact arc and
    the onboard drag model (free fall from rest, deployment at 2 s, 3 s inflation, braking)."""
    file = FmuFile(ensure_fmu(kind))
    params = [dict(x0=10.0, y0=-5.0, z0=800.0, heading0=2.9, seed=3, deploy_time=2.0,
                   inflation_s=3.0, noise_fraction=0.0, wind_sigma=0.0)]  # fmt: skip
    plant = PlantArray(file, OUTPUTS, INPUTS[kind][:3], params)
    try:
        cfg = SelfLocConfig(kind=kind, model=OnboardModel(
            kind=kind, noise_fraction=0.0, wind_sigma_mps=0.0, drag=SinkParams(deploy_time=2.0)
        ))  # fmt: skip
        truth = plant.read().copy()
        sl = SelfLocalization(cfg, truth[:, :3], truth[:, 6])
        for k in range(30):
            if kind == "linear":
                cmd = np.array([[8 * math.cos(0.3 * k), 8 * math.sin(0.3 * k), 0.1 * k]])
            else:
                cmd = np.array([[13.0, 0.5 * math.sin(0.4 * k), 0.1 * k]])
            before = truth[:, 7].astype(int)
            plant.write(cmd)
            plant.step(float(k), 1.0)
            truth = plant.read().copy()
            sl.predict(cmd, before, truth[:, 7].astype(int))
            assert np.allclose(sl.position, truth[:, :3], atol=1e-6), (k, sl.position - truth)
            if kind == "unicycle":
                assert abs(wrap_angle(sl.heading - truth[:, 6])[0]) < 1e-9
                assert -np.pi <= sl.heading[0] < np.pi
        assert truth[0, 7] == PHASE_OPEN
    finally:
        plant.close()
        file.close()


def test_heading_wrapped_and_compass_innovation_wrapped():
    """Truth just across ±π from the estimate: the innovation is the short way round."""
    cfg = SelfLocConfig(kind="unicycle")
    sl = SelfLocalization(cfg, np.zeros((2, 3)), np.array([np.pi - 0.005, -np.pi + 0.005]))
    truth = np.array([-np.pi + 0.005, np.pi - 0.005])  # 0.01 rad away, across the cut
    sl.update(np.zeros((2, 3)), np.zeros(2, bool), truth)
    assert np.allclose(sl.compass_innovation, [0.01, -0.01], atol=1e-12)
    assert np.all(sl.compass_nis < 3.0)
    assert np.all((sl.heading >= -np.pi) & (sl.heading < np.pi))
    assert np.all(np.abs(wrap_angle(sl.heading - truth)) < 0.006)
    # predict across the cut: θ = π - 0.005 turning left at 0.5 rad/s ends near -π + 0.495
    phases = np.full(2, PHASE_OPEN)
    sl.predict(np.array([[6.5, 0.5, 0.0], [6.5, -0.5, 0.0]]), phases, phases)
    assert np.all((sl.heading >= -np.pi) & (sl.heading < np.pi))
    assert np.allclose(np.abs(sl.heading), np.pi - 0.5, atol=0.02)
    assert np.isnan(sl.gps_nis).all()


def test_landed_agents_do_not_move():
    cfg = SelfLocConfig(kind="unicycle")
    sl = SelfLocalization(cfg, np.array([[1.0, 2.0, 0.0], [5.0, 5.0, 300.0]]), np.zeros(2))
    x, P = sl.x, sl.P
    cmd = np.array([[13.0, 0.5, 3.0], [13.0, 0.5, 3.0]])
    sl.predict(cmd, np.array([PHASE_LANDED, PHASE_OPEN]), np.array([PHASE_LANDED, PHASE_OPEN]))
    assert np.array_equal(sl.x[0], x[0]) and np.array_equal(sl.P[0], P[0])
    assert not np.allclose(sl.x[1], x[1]) and np.all(np.diag(sl.P[1]) > np.diag(P[1]))


@pytest.mark.parametrize(("inflation_s", "moved"), [(1.0, 0.0), (0.5, 5.0), (0.0, 10.0)])
def test_commands_act_only_while_open(inflation_s, moved):
    """Deployment at t = 0 (known): the canopy opens at t = inflation_s. A 10 m/s command over
    the first step moves the agent only for the part of the step after the opening (none for
    an opening on the communication point: the plant's phase-2 rule)."""
    drag = SinkParams(deploy_time=0.0, inflation_s=inflation_s)
    cfg = SelfLocConfig(kind="linear", model=OnboardModel(kind="linear", wind_sigma_mps=0.0,
                                                          drag=drag))  # fmt: skip
    sl = SelfLocalization(cfg, np.zeros((1, 3)), np.zeros(1))
    before = np.array([PHASE_OPEN if inflation_s == 0 else 1])
    sl.predict(np.array([[10.0, 0.0, 0.0]]), before, np.array([PHASE_OPEN]))
    assert sl.position[0, 0] == pytest.approx(moved, abs=1e-9)
    sigma_u = cfg.noise_fraction * cfg.v_max
    assert sl.P[0, 0, 0] == pytest.approx(cfg.p0_sigma_m**2 + (sigma_u * moved / 10) ** 2)


@pytest.mark.parametrize("kind", KINDS)
def test_touchdown_step_puts_the_agent_on_the_ground(kind):
    cfg = SelfLocConfig(kind=kind)
    sl = SelfLocalization(cfg, np.array([[0.0, 0.0, 2.0]]), np.zeros(1))
    sl.predict(np.array([[6.0, 0.0, 0.0]]), np.array([PHASE_OPEN]), np.array([PHASE_LANDED]))
    assert sl.position[0, 2] == 0.0 and sl.position_cov[0, 2, 2] <= 1e-6
    # about 2 m of the 4.87 m fall: the horizontal motion lasted about 40 % of the step
    assert 0.5 < sl.position[0, 0] < 4.5
    x, P = sl.x, sl.P
    sl.predict(np.array([[6.0, 0.0, 0.0]]), np.array([PHASE_LANDED]), np.array([PHASE_LANDED]))
    assert np.array_equal(sl.x, x) and np.array_equal(sl.P, P)


# ---------------------------------------------------------------------------------------------
# unit checks: the onboard sink model


def test_sink_model_matches_the_plant_and_brackets_unknown_deployments():
    """Noise-free linear plants from rest: deployment at 7 s (on the grid), at 7.5 s (inside
    a step) and by the default settle rule; inflation 3 s; then braking. With the deployment
    time known the sink model is the plant (1e-6 m per step, no extra variance); unknown, the
    on-grid case is still exact and an off-grid truth lies between the two hypotheses, inside
    sqrt(3 var). The plant integrates at 1 ms here: the sink model solves the constant-drag
    steps exactly, and the plant's RK4 at its default 10 ms is off by up to 3e-5 m in the step
    of the jump to full brake."""
    file = FmuFile(ensure_fmu("linear"))
    cases = [dict(deploy_time=7.0), dict(deploy_time=7.5), dict(deploy_time=-1.0)]
    params = [dict(x0=0.0, y0=0.0, z0=2000.0, seed=1, noise_fraction=0.0, wind_sigma=0.0,
                   inflation_s=3.0, step_s=1e-3) | c for c in cases]  # fmt: skip
    plant = PlantArray(file, ["z", "vz", "phase"], ["vx_cmd", "vy_cmd", "brake_cmd"], params)
    try:
        known = [SinkModel(SinkParams(deploy_time=c["deploy_time"]), 1) for c in cases[:2]]
        unknown = SinkModel(SinkParams(), len(cases))
        out = plant.read().copy()
        saw_var = False
        for k in range(45):
            b = 1.5 if 25 <= k < 35 else (SinkParams().brake_max if k >= 40 else 0.0)
            plant.write(np.array([[0.0, 0.0, b]] * len(cases)))
            plant.step(float(k), 1.0)
            new = plant.read().copy()
            true_dz = new[:, 0] - out[:, 0]
            for i, sm in enumerate(known):
                dz, var = sm.predict(out[i : i + 1, 2], new[i : i + 1, 2], np.array([b]), 1.0)
                assert abs(dz[0] - true_dz[i]) < 1e-6 and var[0] == 0.0, (k, i)
            dz, var = unknown.predict(out[:, 2], new[:, 2], np.full(len(cases), b), 1.0)
            assert abs(dz[0] - true_dz[0]) < 1e-6
            lo, hi = np.minimum(dz, unknown.dz_early), np.maximum(dz, unknown.dz_early)
            assert np.all((true_dz >= lo - 1e-6) & (true_dz <= hi + 1e-6)), k
            assert np.all(np.abs(true_dz - dz) <= np.sqrt(3 * var) + 1e-6), k
            saw_var |= bool(var[1] > 1.0)
            out = new
        assert saw_var
        assert np.all(out[:, 2] == PHASE_OPEN)
        assert out[0, 1] == pytest.approx(-0.25 * SinkParams().v_open, rel=1e-3)
    finally:
        plant.close()
        file.close()


def test_sink_model_terminal_speeds_brake_sensitivity_and_landed():
    """Closed: 55 m/s terminal; open at full brake: 25 % of 4.87 m/s, and one more m/s of brake
    held over the step saves one metre of fall (∂Δz/∂b = dt); landed: no motion."""
    p = SinkParams()
    assert p.v_open == pytest.approx(4.871, abs=1e-3)
    sm = SinkModel(p, 4)
    phases = np.array([0, 2, 2, 3])
    brake = np.array([0.0, p.brake_max, 1.5, 1.0])
    for _ in range(60):
        dz, var = sm.predict(phases, phases, brake, 1.0)
    assert sm.air_velocity[0] == pytest.approx(-55.0, abs=0.05)
    assert dz[1] == pytest.approx(-p.brake_min_fraction * p.v_open, rel=1e-6)
    assert dz[2] == pytest.approx(-(p.v_open - 1.5), rel=1e-6)
    assert sm.dz_dbrake[0] == 0.0 and sm.dz_dbrake[3] == 0.0
    assert sm.dz_dbrake[1:3] == pytest.approx([1.0, 1.0], rel=1e-3)
    assert dz[3] == 0.0 and np.all(var == 0.0)


def _fine_fall(vz0: float, k: float, g: float, t: float) -> tuple[float, float]:
    """DOP853 reference of dv/dt = -g - k v|v|, dz/dt = v over t s: (v(t), Δz)."""
    sol = solve_ivp(lambda _, y: [-g - k * y[0] * abs(y[0]), y[0]], (0.0, t), [vz0, 0.0],
                    method="DOP853", rtol=1e-13, atol=1e-13)  # fmt: skip
    return float(sol.y[0, -1]), float(sol.y[1, -1])


def test_constant_drag_fall_matches_fine_integration():
    """The closed form (tanh below the terminal speed, coth above, v_t at it) against DOP853 on
    random speeds (at rest, below, at and far above v_t), drag areas (closed canopy to open at
    full brake) and durations: 1e-8 m; no overflow for long steps; an upward start is refused."""
    p = SinkParams()
    rng = np.random.default_rng(11)
    cda_max = 2 * p.mass * p.g / (p.rho * (p.brake_min_fraction * p.v_open) ** 2)
    cases = []
    for _ in range(40):
        cda = math.exp(rng.uniform(math.log(p.cda_closed), math.log(cda_max)))
        k = p.rho * cda / (2 * p.mass)
        v_t = math.sqrt(p.g / k)
        w = rng.choice([0.0, 1.0, rng.uniform(0, 1), rng.uniform(1, 3), rng.uniform(3, 60)])
        cases.append((-w * v_t, k, rng.choice([rng.uniform(0.01, 5.0), 1.0])))
    vz0, k, dt = (np.array(c) for c in zip(*cases, strict=True))
    for t in np.unique(dt):  # one duration per call, as in SinkModel.predict
        sel = dt == t
        v, dz = constant_drag_fall(vz0[sel], k[sel], p.g, t)
        for vi, dzi, v0, ki in zip(v, dz, vz0[sel], k[sel], strict=True):
            v_ref, dz_ref = _fine_fall(v0, ki, p.g, t)
            assert abs(dzi - dz_ref) < 1e-8 and abs(vi - v_ref) < 1e-9, (v0, ki, t)
    # at the terminal speed exactly: uniform motion
    k_open = p.rho * p.cda_open / (2 * p.mass)
    v_t = math.sqrt(p.g / k_open)
    v, dz = constant_drag_fall(np.array([-v_t]), k_open, p.g, 1.0)
    assert v[0] == pytest.approx(-v_t, rel=1e-15) and dz[0] == pytest.approx(-v_t, rel=1e-14)
    # long steps (g t / v_t ~ 1e5) and huge speeds stay finite and exact
    k_brk = p.g / (p.brake_min_fraction * p.v_open) ** 2
    v_t = math.sqrt(p.g / k_brk)
    w = np.array([0.0, 0.5, 2.0, 1e6])
    v, dz = constant_drag_fall(-w * v_t, k_brk, p.g, 1e4)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(dz))
    assert v == pytest.approx(np.full(4, -v_t), rel=1e-14)
    assert dz == pytest.approx(-(v_t * 1e4 + v_t**2 / p.g * np.log((1 + w) / 2)), rel=1e-14)
    with pytest.raises(ValueError, match="vz0 <= 0"):
        constant_drag_fall(np.array([0.1]), k_open, p.g, 1.0)


def test_sink_model_rising_air_velocity_uses_the_substeps():
    """An agent rising relative to the air (vz0 > 0, outside the closed form) is integrated by
    the RK4 substeps through the apex, then in closed form: both against DOP853."""
    p = SinkParams()
    sm = SinkModel(p, 2, vz0=np.array([3.0, 0.0]))
    k = p.rho * p.cda_closed / (2 * p.mass)
    phases = np.zeros(2, int)
    vz = np.array([3.0, 0.0])
    for _ in range(3):
        dz, _ = sm.predict(phases, phases, np.zeros(2), 1.0)
        for i in range(2):
            v_ref, dz_ref = _fine_fall(vz[i], k, p.g, 1.0)
            assert abs(dz[i] - dz_ref) < 1e-8 and abs(sm.air_velocity[i] - v_ref) < 1e-8
            vz[i] = v_ref


def _sink_run(params: SinkParams, closed_form: bool, steps: int = 30) -> np.ndarray:
    """12 agents through deployments (seen early, late or with the known time), inflations of
    0 to 4 steps as reported, brake changes (also next to brake_max, flipping the sign of the
    brake shift), landings and rising or fast initial air velocities; per step the outputs
    (dz, |Δ| = sqrt(3 var), dz_dbrake, dz_early, the air velocity of the three lanes, open_from,
    open_from_early)."""
    rng = np.random.default_rng(3)
    n = 12
    kd = np.array([3, 4, 5, 5, 5, 6, 7, 7, 100, 4, 5, 6])  # deployment seen at the end of step
    ni = np.array([3, 2, 4, 3, 3, 1, 3, 0, 0, 3, 4, 2])  # steps reported opening
    kl = np.array([100, 100, 100, 22, 28, 100, 100, 25, 100, 100, 19, 100])  # landed from
    vz0 = np.zeros(n)
    vz0[[1, 8]] = 3.0
    vz0[5] = -60.0
    levels = np.array([0.0, 1.5, params.brake_max, params.brake_max - 5e-4, 0.7])
    brakes = levels[rng.integers(0, len(levels), (steps, n))]
    brakes[:12] = 0.0
    sm = SinkModel(params, n, vz0=vz0)
    sm.closed_form = closed_form

    def phase(k: int) -> np.ndarray:
        return np.where(k >= kl, 3, np.where(k < kd, 0, np.where(k < kd + ni, 1, 2)))

    out = []
    for k in range(steps):
        dz, var = sm.predict(phase(k), phase(k + 1), brakes[k], 1.0)
        out.append([dz, np.sqrt(3 * var), sm.dz_dbrake, sm.dz_early, *sm.vz.T, sm.open_from,
                    sm.open_from_early])  # fmt: skip
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("inflation_s, deploy_time", [(3.0, -1.0), (2.5, 5.3), (0.0, 4.6)])
def test_sink_model_closed_form_matches_the_substeps(inflation_s, deploy_time):
    """Every output of the sink model with the closed form for the constant-drag lanes equals
    the all-RK4 model (closed_form = False) on a mixed scenario, 1e-8 m per step, with 1000
    substeps so that the RK4 truncation error (up to 1e-4 m per step at the default 100 after a
    jump to full brake or an instant opening) is below that: the lanes are classified right."""
    params = SinkParams(inflation_s=inflation_s, deploy_time=deploy_time, substeps=1000)
    exact, rk4 = _sink_run(params, True), _sink_run(params, False)
    for j, tol in enumerate([2e-8, 2e-8, 3e-8, 2e-8, 1e-9, 1e-9, 1e-9]):
        assert np.max(np.abs(exact[:, j] - rk4[:, j])) < tol, j
    assert np.array_equal(exact[:, 7:], rk4[:, 7:])


# ---------------------------------------------------------------------------------------------
# unit checks: command moments, fusion, configuration


def test_command_moments_match_monte_carlo():
    """The moments of a clipped normal command (closed form) and of a norm-saturated 2D command
    against n = 200 000 samples each. Clipped: every mean within Z = 5 standard errors of the
    sample mean, s/√n, and every variance within 5 of the sample variance, sqrt((m4 - s⁴)/n)
    with m4 the sample fourth central moment (standard errors estimated from the same samples;
    0 where every sample is clipped to the bound, so exact there, up to 1e-12 for rounding).
    Norm-saturated: the mean within 5 standard errors plus gh_err = 0.02 m/s, the error of the
    7×7 Gauss-Hermite rule the code uses near the bound (its integrand has a kink at the
    circle |u| = v_max; against the exact mean, a Bessel-function quadrature, the rule is off
    by up to 0.019 m/s for |u| within 5 σ of v_max, 0.003 m/s at |u| = 12.9 m/s)."""
    rng = np.random.default_rng(5)
    n = 200_000
    mu = np.array([-0.5, 0.0, 1.5, 3.6, 13.0])
    m, v = clipped_normal_moments(mu, 0.4, 0.0, 3.65)
    x = np.clip(mu[:, None] + 0.4 * rng.standard_normal((5, n)), 0.0, 3.65)
    dev = x - x.mean(axis=1, keepdims=True)
    var = np.mean(dev**2, axis=1)
    se_var = np.sqrt((np.mean(dev**4, axis=1) - var**2) / n)
    assert np.all(np.abs(m - x.mean(axis=1)) <= Z * np.sqrt(var / n) + 1e-12)
    assert np.all(np.abs(v - var) <= Z * se_var + 1e-12)
    u = np.array([[3.0, 4.0], [12.9, 0.0], [20.0, 0.0]])
    m2, c2 = norm_saturated_moments(u, 0.433, 13.0)
    assert np.allclose(m2[0], u[0]) and np.allclose(c2[0], 0.433**2 * np.eye(2))
    s = u[:, None] + 0.433 * rng.standard_normal((3, n, 2))
    s *= np.minimum(1.0, 13.0 / np.linalg.norm(s, axis=2, keepdims=True))
    gh_err = 0.02
    assert np.all(np.abs(m2 - s.mean(axis=1)) <= Z * s.std(axis=1) / math.sqrt(n) + gh_err)
    assert np.all(np.linalg.norm(m2, axis=1) <= 13.0 + 1e-9)


def test_covariance_intersection():
    cfg = SelfLocConfig(kind="unicycle")
    rng = np.random.default_rng(2)
    n = 6
    sl = SelfLocalization(cfg, rng.normal(0, 10, (n, 3)), rng.uniform(-3, 3, n))
    phases = np.full(n, PHASE_OPEN)
    for _ in range(3):  # build some position-heading correlation
        sl.predict(np.tile([10.0, 0.3, 0.0], (n, 1)), phases, phases)
    x, P = sl.x, sl.P
    a = rng.normal(size=(n, 3, 3))
    cov = np.einsum("nij,nkj->nik", a, a) + 0.5 * np.eye(3)
    mean = x[:, :3] + rng.normal(0, 1, (n, 3))
    mask = np.array([True, True, True, True, True, False])
    sl.fuse(mean, cov, mask)
    assert np.array_equal(sl.x[5], x[5]) and np.array_equal(sl.P[5], P[5])
    for i in range(5):
        ia, ic = np.linalg.inv(P[i, :3, :3]), np.linalg.inv(cov[i])
        best = minimize_scalar(lambda w, ia=ia, ic=ic: np.trace(np.linalg.inv(w * ia + (1 - w) * ic)),
                               bounds=(0, 1), method="bounded", options={"xatol": 1e-10})  # fmt: skip
        assert sl.last_ci_weight[i] == pytest.approx(best.x, abs=1e-4)
        fused = sl.P[i]
        assert np.trace(fused[:3, :3]) <= min(np.trace(P[i, :3, :3]), np.trace(cov[i])) + 1e-9
        assert np.all(np.linalg.eigvalsh(fused) > 0)
        assert -np.pi <= sl.heading[i] < np.pi
    # the linear kind: the inert heading stays inert
    lin = SelfLocalization(SelfLocConfig(kind="linear"), np.zeros((1, 3)), np.zeros(1))
    lin.fuse(np.ones((1, 3)), np.eye(3)[None], np.ones(1, bool))  # better in every direction
    assert lin.last_ci_weight[0] == 0.0
    assert np.allclose(lin.position, 1.0) and np.allclose(lin.position_cov, np.eye(3))
    assert lin.x[0, 3] == 0.0 and np.all(lin.P[0, 3] == 0.0)
    # fusing an estimate with itself changes nothing
    sl2 = SelfLocalization(cfg, np.zeros((1, 3)), np.zeros(1))
    x2, P2 = sl2.x, sl2.P
    sl2.fuse(x2[:, :3], P2[:, :3, :3], np.ones(1, bool))
    assert np.allclose(sl2.x, x2) and np.allclose(sl2.P, P2)


def test_configuration_and_shapes_are_validated():
    with pytest.raises(ValueError, match="kind"):
        SelfLocConfig(kind="quadrotor")
    with pytest.raises(ValueError, match="gps_sigma_m"):
        SelfLocConfig(kind="linear", gps_sigma_m=0.0)
    with pytest.raises(ValueError, match="deploy_time"):
        SinkParams(deploy_time=-3.0)
    with pytest.raises(ValueError, match="cd_open"):
        SinkParams(area_open=0.1)
    sl = SelfLocalization(SelfLocConfig(kind="linear"), np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="commands"):
        sl.predict(np.zeros((3, 3)), np.full(2, 2), np.full(2, 2))
    with pytest.raises(ValueError, match="phase"):
        sl.predict(np.zeros((2, 3)), np.full(2, 5), np.full(2, 2))
    with pytest.raises(ValueError, match="finite"):
        sl.update(np.full((2, 3), np.nan), np.ones(2, bool), np.zeros(2))
    sl.update(np.full((2, 3), np.nan), np.zeros(2, bool), np.full(2, np.nan))  # nothing valid
    assert np.isnan(sl.gps_nis).all() and np.all(sl.x[:, 3] == 0.0) and np.all(sl.P[:, 3] == 0)
    with pytest.raises(ValueError, match="x0"):
        SelfLocalization(SelfLocConfig(kind="linear"), np.zeros(3), np.zeros(1))
