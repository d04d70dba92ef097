"""Actuator noise, wind turbulence and reproducibility of the plant FMUs (issue [plant] §3).

The statistics are bounded by Z = 5 standard errors of the sample statistic under a correct
implementation (tests/stats.py: formulas, and why 5), with fixed seeds; N = 5000 samples make
5 standard errors of a sample standard deviation 5 % of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.stats import Z, acf_se, mean_se, std_rel_se

from .conftest import OPEN_NOW, run

N = 5000  # steps of 1 s, one independent draw each


def test_linear_actuator_noise_sigma(make_chute):
    """Zero commands, no wind: vx and vy are the noise alone, N(0, σ²) with σ = 10 % of
    v_max = 13 m/s at coverage 3, one draw per step. Sample std within Z std_rel_se(N) = 5.0 %
    of σ, sample mean within Z σ/√N = 0.031 m/s of 0."""
    chute = make_chute("linear").start(**OPEN_NOW, wind_sigma=0.0, z0=1e6, seed=11)
    r = run(chute, N, 1.0)  # zero commands: the velocity is the noise alone
    sigma = 13.0 * 0.1 / 3
    for name in ("vx", "vy"):
        assert np.std(r[name][1:]) == pytest.approx(sigma, rel=Z * std_rel_se(N))
        assert abs(np.mean(r[name][1:])) < Z * mean_se(sigma, N)


def test_unicycle_actuator_noise_sigma(make_chute):
    """Mid-range commands (v 6.5 m/s, ω 0; the clips at 0, v_max and ±ω_max are 15 σ and 30 σ
    away): the speed and the turn per 1 s step have the actuator σ (10 % of the bound at
    coverage 3), sample std within Z std_rel_se(N) = 5.0 %."""
    chute = make_chute("unicycle").start(**OPEN_NOW, wind_sigma=0.0, z0=1e6, seed=12)
    r = run(chute, N, 1.0, inputs=lambda k, t: {"v_cmd": 6.5, "omega_cmd": 0.0})
    speed = np.hypot(r["vx"][1:], r["vy"][1:])
    assert np.std(speed) == pytest.approx(13.0 * 0.1 / 3, rel=Z * std_rel_se(N))
    turn = np.angle(np.exp(1j * np.diff(r["heading"])))
    assert np.std(turn) == pytest.approx(0.5235987755982988 * 0.1 / 3, rel=Z * std_rel_se(N))


@pytest.mark.parametrize("model", ["linear", "unicycle"])
def test_white_wind_sigma_held_over_the_step(make_chute, model):
    """tau = 0: sigma = 1 m/s gives a 1 m standard deviation per 1 s step (report's L): sample
    std within Z std_rel_se(N) = 5.0 %, and no correlation from step to step: the lag-1
    autocorrelation within Z acf_se(N) = Z/√N = 0.071 of 0."""
    chute = make_chute(model).start(
        noise_fraction=0.0, wind_sigma=1.0, z0=1e6, seed=3, deploy_time=1e7
    )
    r = run(chute, N, 1.0)
    for axis in ("x", "y"):
        assert np.std(np.diff(r[axis])) == pytest.approx(1.0, rel=Z * std_rel_se(N))
        assert np.std(r["wind_total_" + axis][1:]) == pytest.approx(1.0, rel=Z * std_rel_se(N))
    # one draw per communication step, held: the displacement equals the step's wind exactly
    assert np.allclose(np.diff(r["x"]), r["wind_total_x"][1:], atol=1e-9)
    lag1 = np.corrcoef(r["wind_total_x"][1:-1], r["wind_total_x"][2:])[0, 1]
    assert abs(lag1) < Z * acf_se(N)


def test_gauss_markov_turbulence_autocorrelation(make_chute):
    """First-order Gauss-Markov turbulence, τ = 5 s, σ = 2 m/s, sampled every h = 1 s: an AR(1)
    series with ρ = exp(-h/τ) = 0.82 (stationary from the start). Per axis, the sample std
    within Z std_rel_se(n, ρ) = 4.4 % of σ and the autocorrelation at lag τ within
    Z acf_se(n, ρ, 5) = 0.049 of exp(-1) (Bartlett's variance; n = 32 000 so that both are
    below the 5 % these bounds had before they were derived)."""
    tau, h, n = 5.0, 1.0, 32_000
    chute = make_chute("linear").start(
        noise_fraction=0.0, wind_sigma=2.0, wind_tau=tau, z0=1e8, seed=5, deploy_time=1e7
    )
    r = run(chute, n, h, outputs=("wind_total_x", "wind_total_y", "wind_total_z"))
    lag = int(tau / h)
    rho1 = math.exp(-h / tau)
    for axis in "xyz":
        w = r["wind_total_" + axis][1:]
        assert np.std(w) == pytest.approx(2.0, rel=Z * std_rel_se(n, rho1))
        w = w - w.mean()
        rho = np.dot(w[:-lag], w[lag:]) / np.dot(w, w)
        assert rho == pytest.approx(math.exp(-1.0), abs=Z * acf_se(n, rho1, lag))


def _trajectory(make_chute, model, seed, name="chute"):
    cmd = {"vx_cmd": 4.0, "vy_cmd": 1.0} if model == "linear" else {"v_cmd": 8.0, "omega_cmd": 0.1}
    chute = make_chute(model, name=name).start(seed=seed, wind_sigma=1.0, wind_tau=3.0, z0=600.0)
    r = run(chute, 250, 1.0, inputs=lambda k, t: cmd)
    return np.stack([r[k] for k in ("x", "y", "z", "vz", "heading", "wind_total_x")])


@pytest.mark.parametrize("model", ["linear", "unicycle"])
def test_same_seed_bit_identical_other_seed_differs(make_chute, model):
    a = _trajectory(make_chute, model, seed=7)
    b = _trajectory(make_chute, model, seed=7)
    c = _trajectory(make_chute, model, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("model", ["linear", "unicycle"])
def test_instances_stepped_together_equal_each_alone(make_chute, model):
    seeds = [1, 2, 3, 4, 5]
    alone = [_trajectory(make_chute, model, seed=s, name=f"alone{s}") for s in seeds]
    cmd = {"vx_cmd": 4.0, "vy_cmd": 1.0} if model == "linear" else {"v_cmd": 8.0, "omega_cmd": 0.1}
    chutes = [
        make_chute(model, name=f"together{s}").start(seed=s, wind_sigma=1.0, wind_tau=3.0, z0=600.0)
        for s in seeds
    ]
    names = ("x", "y", "z", "vz", "heading", "wind_total_x")
    rows = [[c.get(*names) for c in chutes]]
    for _ in range(250):
        for c in chutes:  # interleaved: each instance steps once per round
            c.set(**cmd)
            c.step(1.0)
        rows.append([c.get(*names) for c in chutes])
    together = np.array(rows)  # (steps, agents, signals)
    for i in range(len(seeds)):
        assert np.array_equal(together[:, i, :].T, alone[i])
