"""Environment blocks (DESIGN §4 step 2, §7): GPS, compass and relative sensors, the network
graph, the master-side wind field and the events acting on them. Statistics are checked on
many independent draws with fixed seeds; each bound is Z = 5 standard errors of the sample
statistic under a correct implementation (tests/stats.py: the formulas, and why 5: a seed
picked at random fails a correct implementation with probability 5.7e-7 per bound)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.scenario import NS_PER_S, Scenario, apply_overrides, validate_data
from cosim.world.environment import Events, Network, Sensors, WindField
from tests.stats import Z, acf_se, binomial_se, mean_se, std_rel_se


def make_scenario(*overrides: str, events: list[dict[str, Any]] | None = None) -> Scenario:
    data: dict[str, Any] = {"run": {"step_s": 1.0, "end_s": 10_000.0}}
    if events:
        data["events"] = events
    return validate_data(apply_overrides(data, overrides), Path("."), "env", "test")


def _measure_many(sensors: Sensors, truth, heading, steps: int, events: Events | None = None,
                  step_ns: int = NS_PER_S):  # fmt: skip
    n = len(truth)
    frames = []
    for k in range(steps):
        outage = events.mask("gps_outage", k * step_ns) if events else np.zeros(n, bool)
        frames.append(sensors.measure(k, truth, heading, outage))
    return frames


def _binomial_ok(hits: int, trials: int, p: float) -> bool:
    """|hits/trials - p| within Z = 5 standard errors of a binomial proportion (exact for p = 0
    and p = 1, where the standard error is 0)."""
    return abs(hits / trials - p) <= Z * binomial_se(p, trials) + 1e-12


def _spread_positions(n: int, rng: np.random.Generator, side: float = 2000.0) -> np.ndarray:
    return rng.uniform(0, side, (n, 3))


# ---------------------------------------------------------------- GPS


def test_gps_noise_sigma_per_axis():
    """n = 10 000 independent fixes per axis: sample std within Z std_rel_se(n) = 3.5 % of
    σ = 2.5 m, sample mean within Z σ/√n = 0.125 m of 0."""
    s = make_scenario("swarm.count=20", "sensors.gps.sigma_m=2.5")
    truth = _spread_positions(20, np.random.default_rng(0))
    frames = _measure_many(Sensors(s), truth, np.zeros(20), 500)
    err = np.concatenate([f.gps[f.gps_valid] - truth[f.gps_valid] for f in frames])
    assert err.shape == (20 * 500, 3)  # probability 1, period 1 step: every agent every step
    sd = err.std(axis=0)
    np.testing.assert_allclose(sd, 2.5, rtol=Z * std_rel_se(len(err)))
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=Z * mean_se(2.5, len(err)))


@pytest.mark.parametrize("p", [0.0, 0.3, 0.9, 1.0])
def test_gps_fix_probability(p):
    """10 000 Bernoulli trials: the fix rate within Z binomial standard errors of p (0.023 at
    p = 0.3; exact at p = 0 and 1)."""
    s = make_scenario("swarm.count=10", f"sensors.gps.probability={p}")
    frames = _measure_many(Sensors(s), _spread_positions(10, np.random.default_rng(1)),
                           np.zeros(10), 1000)  # fmt: skip
    hits = sum(int(f.gps_valid.sum()) for f in frames)
    assert _binomial_ok(hits, 10 * 1000, p)
    for f in frames:
        assert np.all(f.gps[~f.gps_valid] == 0.0)  # no stale data where there is no fix


def test_gps_period_three_steps():
    s = make_scenario("swarm.count=4", "sensors.gps.period_s=3.0")
    frames = _measure_many(Sensors(s), _spread_positions(4, np.random.default_rng(2)),
                           np.zeros(4), 30)  # fmt: skip
    for k, f in enumerate(frames):
        assert f.gps_valid.all() == (k % 3 == 0) and f.gps_valid.any() == (k % 3 == 0), k


def test_gps_outage_removes_exactly_the_listed_agents():
    events = [{"at_s": 5.0, "kind": "gps_outage", "agents": [1, 3], "duration_s": 4.0}]
    s = make_scenario("swarm.count=5", events=events)
    frames = _measure_many(Sensors(s), _spread_positions(5, np.random.default_rng(3)),
                           np.zeros(5), 15, Events(s))  # fmt: skip
    for k, f in enumerate(frames):
        expected = np.ones(5, bool)
        if 5 <= k < 9:  # [at_s, at_s + duration_s)
            expected[[1, 3]] = False
        np.testing.assert_array_equal(f.gps_valid, expected, err_msg=f"step {k}")


def test_events_mask_interval_and_all_agents():
    events = [{"at_s": 2.0, "kind": "link_loss", "duration_s": 3.0},
              {"at_s": 4.0, "kind": "link_loss", "agents": [0], "duration_s": 3.0}]  # fmt: skip
    ev = Events(make_scenario("swarm.count=3", events=events))
    masks = [ev.mask("link_loss", k * NS_PER_S).tolist() for k in range(9)]
    assert (
        masks
        == [[False] * 3] * 2 + [[True] * 3] * 3 + [[True, False, False]] * 2 + [[False] * 3] * 2
    )
    assert not ev.mask("gps_outage", 3 * NS_PER_S).any()
    assert [k for k, _ in ev.starting(4 * NS_PER_S)] == ["link_loss"]
    assert [a.tolist() for _, a in ev.ending(5 * NS_PER_S)] == [[0, 1, 2]]


# ---------------------------------------------------------------- compass


def test_compass_sigma_and_wrap():
    """Readings in [-π, π); n = 20 000 independent errors (wrapped; σ = 0.2 rad is far from the
    wrap): sample std within Z std_rel_se(n) = 2.5 % of σ, mean within Z σ/√n = 0.007 rad."""
    s = make_scenario("swarm.count=50", "sensors.compass.sigma_rad=0.2")
    rng = np.random.default_rng(4)
    heading = rng.uniform(-3 * np.pi, 3 * np.pi, 50)  # also outside [-pi, pi)
    heading[:4] = [np.pi, -np.pi, np.pi - 1e-3, -np.pi + 1e-3]
    frames = _measure_many(Sensors(s), _spread_positions(50, rng), heading, 400)
    c = np.array([f.compass for f in frames])
    assert np.all((c >= -np.pi) & (c < np.pi))
    err = (c - heading + np.pi) % (2 * np.pi) - np.pi
    assert err.std() == pytest.approx(0.2, rel=Z * std_rel_se(err.size))
    assert abs(err.mean()) < Z * mean_se(0.2, err.size)


def test_compass_wrap_is_half_open_at_the_float_edge():
    s = make_scenario("swarm.count=3", "sensors.compass.sigma_rad=0.0")
    heading = np.array([np.nextafter(-np.pi, -np.inf), np.pi, -np.pi])
    f = Sensors(s).measure(0, np.zeros((3, 3)) + [[0, 0, 0], [100, 0, 0], [200, 0, 0]],
                           heading, np.zeros(3, bool))  # fmt: skip
    assert np.all((f.compass >= -np.pi) & (f.compass < np.pi)), f.compass


# ---------------------------------------------------------------- relative measurements


def _pairs(frame) -> set[tuple[int, int]]:
    return {(int(i), int(j)) for i, j in frame.rel_pairs}


@pytest.mark.parametrize(
    ("offset", "seen"),
    [
        ((49.9, 0.0, 0.0), True),
        ((50.1, 0.0, 0.0), False),
        ((0.0, -49.9, 0.0), True),
        ((35.0, 35.5, 0.0), True),  # 49.85 m horizontally
        ((35.5, 35.5, 0.0), False),  # 50.2 m
        ((10.0, 0.0, 39.9), True),
        ((10.0, 0.0, 40.1), False),  # within range horizontally, too far vertically
        ((10.0, 0.0, -40.1), False),
        ((49.9, 0.0, 39.9), True),  # just inside both; 64 m in 3D does not matter
        ((0.0, 0.0, 0.0), True),
    ],
)
def test_relative_range_horizontal_and_vertical(offset, seen):
    s = make_scenario("swarm.count=2", "sensors.relative.range_m=50.0",
                      "sensors.relative.vertical_range_m=40.0")  # fmt: skip
    truth = np.array([[100.0, 100.0, 300.0], [100.0, 100.0, 300.0]]) + [[0, 0, 0], offset]
    f = Sensors(s).measure(0, truth, np.zeros(2), np.zeros(2, bool))
    assert _pairs(f) == ({(0, 1), (1, 0)} if seen else set())


@pytest.mark.parametrize("seed", range(5))
def test_relative_pairs_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 40
    s = make_scenario(f"swarm.count={n}", "sensors.relative.range_m=60.0",
                      "sensors.relative.vertical_range_m=25.0")  # fmt: skip
    truth = rng.uniform(0, 200, (n, 3))
    f = Sensors(s).measure(0, truth, np.zeros(n), np.zeros(n, bool))
    d = truth[None] - truth[:, None]
    near = (np.hypot(d[..., 0], d[..., 1]) <= 60.0) & (np.abs(d[..., 2]) <= 25.0)
    expected = {(i, j) for i, j in zip(*np.nonzero(near), strict=True) if i != j}
    assert expected and _pairs(f) == expected
    assert len(f.rel_pairs) == len(expected)  # no duplicates
    # the offset is p_j - p_i (plus noise)
    np.testing.assert_allclose(f.rel_offset, truth[f.rel_pairs[:, 1]] - truth[f.rel_pairs[:, 0]],
                               atol=5.0)  # fmt: skip


def test_relative_offset_sigma_and_probability():
    """Every pair in range, probability 0.6: about 31 700 independent offset errors per axis,
    sample std within Z std_rel_se(n) = 2.0 % of σ = 0.8 m; the acceptance rate over the
    52 800 pair-steps within Z binomial standard errors (0.011) of 0.6."""
    rng = np.random.default_rng(7)
    n = 12
    s = make_scenario(f"swarm.count={n}", "sensors.relative.sigma_m=0.8",
                      "sensors.relative.probability=0.6")  # fmt: skip
    truth = rng.uniform(0, 20, (n, 3))  # everybody within range of everybody
    frames = _measure_many(Sensors(s), truth, np.zeros(n), 400)
    err = np.concatenate([f.rel_offset - (truth[f.rel_pairs[:, 1]] - truth[f.rel_pairs[:, 0]])
                          for f in frames])  # fmt: skip
    np.testing.assert_allclose(err.std(axis=0), 0.8, rtol=Z * std_rel_se(len(err)))
    assert _binomial_ok(len(err), 400 * n * (n - 1), 0.6)
    full = make_scenario(f"swarm.count={n}", "sensors.relative.probability=1.0")
    f = Sensors(full).measure(0, truth, np.zeros(n), np.zeros(n, bool))
    assert len(f.rel_pairs) == n * (n - 1)


# ---------------------------------------------------------------- network


def _brute_links(pos: np.ndarray, r: float) -> np.ndarray:
    n = len(pos)
    return np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                     if np.linalg.norm(pos[i] - pos[j]) <= r], dtype=int).reshape(-1, 2)  # fmt: skip


@pytest.mark.parametrize("seed", range(8))
def test_network_links_are_exactly_the_pairs_in_3d_range(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 60))
    s = make_scenario(f"swarm.count={n}", "network.range_m=50.0", "network.probability=1.0")
    pos = rng.uniform(0, 150, (n, 3))
    links = Network(s).links(pos, np.zeros(n, bool))
    expected = _brute_links(pos, 50.0)
    np.testing.assert_array_equal(links, expected)  # i < j, sorted, every pair once
    assert links.dtype.kind == "i" and links.shape[1] == 2


def test_network_probability_and_link_loss():
    """31 500 link draws (105 pairs in range, 300 steps): the link rate within Z binomial
    standard errors (0.013) of 0.35; a link loss removes exactly the listed agents' links."""
    rng = np.random.default_rng(11)
    n = 15
    pos = rng.uniform(0, 30, (n, 3))  # all within 50 m
    s = make_scenario(f"swarm.count={n}", "network.probability=0.35")
    net = Network(s)
    total = sum(len(net.links(pos, np.zeros(n, bool))) for _ in range(300))
    assert _binomial_ok(total, 300 * n * (n - 1) // 2, 0.35)

    events = [{"at_s": 1.0, "kind": "link_loss", "agents": [2, 7], "duration_s": 2.0}]
    s = make_scenario(f"swarm.count={n}", events=events)
    ev = Events(s)
    net = Network(s)
    for k in range(5):
        links = net.links(pos, ev.mask("link_loss", k * NS_PER_S))
        full = _brute_links(pos, 50.0)
        if 1 <= k < 3:
            keep = ~np.isin(full, [2, 7]).any(axis=1)
            np.testing.assert_array_equal(links, full[keep])
        else:
            np.testing.assert_array_equal(links, full)


def test_network_far_apart_has_no_links():
    s = make_scenario("swarm.count=3")
    pos = np.array([[0.0, 0, 0], [100, 0, 0], [0, 0, 200]])
    assert Network(s).links(pos, np.zeros(3, bool)).shape == (0, 2)


# ---------------------------------------------------------------- wind field


def test_gusts_add_their_vector_during_their_interval_only():
    events = [{"at_s": 10.0, "kind": "gust", "agents": [0, 2], "duration_s": 5.0,
               "values": [3.0, 0.0, -1.0]},
              {"at_s": 12.0, "kind": "gust", "duration_s": 1.0, "values": [0.0, 2.0, 0.0]}]  # fmt: skip
    s = make_scenario("swarm.count=3", "wind.sigma_mps=1.5", "wind.mean_mps=[1, 1, 0]",
                      events=events)  # fmt: skip
    builtin = WindField(s, Events(s), own_turbulence=False)  # the FMU models [wind] itself
    calm = make_scenario("swarm.count=3", "wind.sigma_mps=1.5", "wind.mean_mps=[1, 1, 0]")
    own = WindField(s, Events(s), own_turbulence=True)
    own_calm = WindField(calm, Events(calm), own_turbulence=True)
    for k in range(20):
        t = k * NS_PER_S
        expected = np.zeros((3, 3))
        if 10 <= k < 15:
            expected[[0, 2]] += [3.0, 0.0, -1.0]
        if k == 12:
            expected += [0.0, 2.0, 0.0]
        np.testing.assert_array_equal(builtin.step(t), expected, err_msg=f"t = {k} s")
        # with the master's own turbulence: the same gusts on top of the same turbulence
        np.testing.assert_allclose(own.step(t) - own_calm.step(t), expected, atol=1e-12)


@pytest.mark.parametrize("tau", [0.0, 5.0])
def test_own_turbulence_sigma_and_correlation(tau):
    """20 agents' independent series of 5000 steps of 1 s, AR(1) with ρ = exp(-1/τ) (0 for
    τ = 0), stationary from the start. Bounds of Z standard errors (tests/stats.py, with ρ):
    the mean over agents and steps within 0.032 m/s (τ = 0) or 0.10 m/s (τ = 5) of the
    scenario's mean, the std per axis within 1.1 % / 2.5 % of σ, and the autocorrelation
    (pooled over the 3 axes) within 0.009 of 0 at lag 1 (τ = 0), within 0.016 of exp(-1) at
    lag τ and 0.005 of exp(-1/τ) at lag 1 (τ = 5)."""
    n, steps, sigma = 20, 5000, 2.0
    rho1 = math.exp(-1 / tau) if tau > 0 else 0.0
    s = make_scenario(f"swarm.count={n}", f"wind.sigma_mps={sigma}", f"wind.tau_s={tau}",
                      "wind.mean_mps=[1.0, -2.0, 0.5]")  # fmt: skip
    w = WindField(s, Events(s), own_turbulence=True)
    series = np.array([w.step(k * NS_PER_S) for k in range(steps)])  # (steps, n, 3)
    per_axis, pooled = steps * n, steps * n * 3
    np.testing.assert_allclose(series.mean(axis=(0, 1)), [1.0, -2.0, 0.5],
                               atol=Z * mean_se(sigma, per_axis, rho1))  # fmt: skip
    x = series - series.mean(axis=0)
    np.testing.assert_allclose(x.std(axis=(0, 1)), sigma, rtol=Z * std_rel_se(per_axis, rho1))

    def rho(lag: int) -> float:  # autocorrelation at a lag of so many steps
        return float(np.mean(x[lag:] * x[:-lag]) / np.mean(x * x))

    if tau > 0:  # step 1 s: a lag of tau is round(tau) steps
        lag = round(tau)
        assert rho(lag) == pytest.approx(math.exp(-1), abs=Z * acf_se(pooled, rho1, lag))
        assert rho(1) == pytest.approx(rho1, abs=Z * acf_se(pooled, rho1, 1))
    else:  # white, held over one step: no correlation from step to step
        assert abs(rho(1)) < Z * acf_se(pooled)


def test_builtin_plant_gets_no_master_turbulence():
    s = make_scenario("swarm.count=4", "wind.sigma_mps=3.0", "wind.mean_mps=[5, 0, 0]")
    w = WindField(s, Events(s), own_turbulence=False)
    assert all(np.all(w.step(k * NS_PER_S) == 0.0) for k in range(10))


# ---------------------------------------------------------------- reproducibility


def _run_sensors(s: Scenario, truth, heading, steps=30, run_index=0, events=True):
    ev = Events(s) if events else None
    return _measure_many(Sensors(s, run_index), truth, heading, steps, ev)


def _same_frames(a, b) -> bool:
    return all(
        np.array_equal(x.gps, y.gps)
        and np.array_equal(x.gps_valid, y.gps_valid)
        and np.array_equal(x.compass, y.compass)
        and np.array_equal(x.rel_pairs, y.rel_pairs)
        and np.array_equal(x.rel_offset, y.rel_offset)
        for x, y in zip(a, b, strict=True)
    )


def test_sensors_reproducible_and_independent_per_agent():
    n = 4
    rng = np.random.default_rng(5)
    truth = rng.uniform(0, 40, (n, 3))
    heading = rng.uniform(-np.pi, np.pi, n)
    s = make_scenario(f"swarm.count={n}", "sensors.gps.probability=0.7", "run.seed=42")
    a, b = _run_sensors(s, truth, heading), _run_sensors(s, truth, heading)
    assert _same_frames(a, b)
    # another seed or another run index: other numbers
    assert not _same_frames(a, _run_sensors(make_scenario(f"swarm.count={n}",
                                                          "sensors.gps.probability=0.7",
                                                          "run.seed=43"), truth, heading))  # fmt: skip
    assert not _same_frames(a, _run_sensors(s, truth, heading, run_index=1))
    # different agents' streams differ (same truth for all agents)
    same_truth = np.zeros((n, 3)) + [10.0, 20.0, 30.0]
    f = _run_sensors(s, same_truth, np.zeros(n), steps=1)[0]
    gps_noise = f.gps[f.gps_valid] - same_truth[f.gps_valid]
    assert len({tuple(row) for row in gps_noise}) == len(gps_noise) >= 2
    assert len(set(f.compass)) == n


def test_one_agents_outage_does_not_change_the_others_draws():
    n = 4
    rng = np.random.default_rng(6)
    truth = rng.uniform(0, 40, (n, 3))
    heading = rng.uniform(-np.pi, np.pi, n)
    base = ["swarm.count=4", "sensors.gps.probability=0.8", "run.seed=9"]
    events = [{"at_s": 5.0, "kind": "gps_outage", "agents": [1], "duration_s": 10.0}]
    plain = _run_sensors(make_scenario(*base), truth, heading)
    outage = _run_sensors(make_scenario(*base, events=events), truth, heading)
    for k, (x, y) in enumerate(zip(plain, outage, strict=True)):
        others = np.array([0, 2, 3])
        np.testing.assert_array_equal(x.gps[others], y.gps[others])
        np.testing.assert_array_equal(x.gps_valid[others], y.gps_valid[others])
        np.testing.assert_array_equal(x.compass, y.compass)
        np.testing.assert_array_equal(x.rel_offset, y.rel_offset)
        if 5 <= k < 15:
            assert not y.gps_valid[1]
        else:  # agent 1 itself is back on the same numbers after the outage
            assert x.gps_valid[1] == y.gps_valid[1]
            np.testing.assert_array_equal(x.gps[1], y.gps[1])
    assert any(y.gps_valid[1] for y in outage[15:])  # the comparison after the outage is not empty
