"""The localization block (controllers.localization): relative measurements, tracking, dropping,
and, end to end on the plant FMUs, the report's Fig 6/7 trends and a GPS outage."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.localization import Localization, LocalizationConfig
from controllers.selfloc import SelfLocConfig
from controllers.signals import LocalizationInputs


def _block(n=3, kind="linear", **kw):
    cfg = LocalizationConfig(selfloc=SelfLocConfig(kind=kind), **kw)
    x0 = np.array([[0.0, 0.0, 500.0], [30.0, 0.0, 500.0], [400.0, 0.0, 500.0]])[:n]
    return Localization(cfg, x0.copy(), np.zeros(n)), x0


def _step(loc, truth, rel_pairs, links, rng, commands=None, gps_valid=None):
    n = len(truth)
    commands = np.zeros((n, 3)) if commands is None else commands
    phase = np.full(n, 2)
    gps = truth + rng.normal(0, 5 / 3, (n, 3))
    valid = np.ones(n, bool) if gps_valid is None else gps_valid
    rel_pairs = np.asarray(rel_pairs, int).reshape(-1, 2)
    offsets = truth[rel_pairs[:, 1]] - truth[rel_pairs[:, 0]]
    inputs = LocalizationInputs(commands, phase, phase, gps, valid, np.zeros(n), rel_pairs,
                                offsets, np.asarray(links, int).reshape(-1, 2))  # fmt: skip
    return loc.step(0.0, inputs)


def test_relative_measurement_is_projected_into_the_world_frame():
    loc, truth = _block()
    out = _step(loc, truth, [(0, 1)], [], np.random.default_rng(0))
    assert out.known_pre[0, 1] and not out.known_pre[1, 0] and not out.known_pre[0, 2]
    assert np.allclose(out.mean_pre[0, 1], out.self_pre[0] + (truth[1] - truth[0]))
    assert np.allclose(out.cov_pre[0, 1], out.self_pre_cov[0] + (1 / 3) ** 2 * np.eye(3))


def test_tracking_propagates_grows_and_drops():
    loc, truth = _block(drop_ratio=3.0, track_maneuver=0.0)  # actuator noise and wind only
    rng = np.random.default_rng(1)
    cmd = np.zeros((3, 3))
    cmd[1, :2] = [4.0, -2.0]  # agent 1 moves; agent 0 measures it once, then loses it
    _step(loc, truth, [(0, 1)], [], rng, commands=cmd)
    before = loc.mean[0, 1].copy()
    sigma = []
    for k in range(30):
        truth[1, :2] += [4.0, -2.0]
        out = _step(loc, truth, [], [], rng, commands=cmd)
        if not out.known_pre[0, 1]:
            break
        sigma.append(np.sqrt(out.cov_pre[0, 1, 0, 0]))
        if k == 0:  # propagated with the input it shared
            assert np.allclose(out.mean_pre[0, 1, :2] - before[:2], [4.0, -2.0], atol=1e-9)
    assert len(sigma) >= 2 and np.all(np.diff(sigma) > 0)
    own = np.sqrt(np.max(np.diagonal(out.self_pre_cov[0])))
    assert not out.known_pre[0, 1] and not out.known[0, 1]  # dropped: unknown, no placeholder
    assert sigma[-1] <= 3.0 * own * 1.5  # dropped once past about 3x its own sigma
    assert np.all(out.mean[0, 1] == 0.0)


def test_maneuver_uncertainty_widens_tracks():
    sig = []
    for maneuver in (0.0, 0.5):
        loc, truth = _block(drop_ratio=100.0, track_maneuver=maneuver)
        rng = np.random.default_rng(4)
        _step(loc, truth, [(0, 1)], [], rng)
        out = _step(loc, truth, [], [], rng)
        sig.append(out.cov_pre[0, 1, 0, 0])
    assert sig[1] > sig[0] + (0.5 * 13.0) ** 2 * 0.99  # the input may have changed by 0.5 v_max


def test_consensus_shares_what_a_neighbour_measured():
    loc, truth = _block()
    out = _step(loc, truth, [(0, 1), (1, 0)], [(0, 1)], np.random.default_rng(2))
    assert out.known[0, 1] and out.known[1, 0] and not out.known[0, 2]
    # both ends hold the same centralized estimate of each other at convergence
    assert np.allclose(out.mean[0, 1], out.mean[1, 1]) and np.allclose(out.cov[0, 0], out.cov[1, 0])
    # the fused self estimate is at least as certain as the KF alone
    assert np.trace(out.cov[0, 0]) <= np.trace(out.self_pre_cov[0]) + 1e-12


def test_centroid_is_own_position_when_knowing_nobody():
    loc, truth = _block()
    out = _step(loc, truth, [], [], np.random.default_rng(3))
    assert np.allclose(out.centroid, out.self_post)


# ---------------------------------------------------------------- end to end on the FMUs


class Capture:
    def __init__(self):
        self.rows = []

    def start(self, info):
        pass

    def observe(self, view):
        if view.beliefs is not None:
            b = view.beliefs
            self.rows.append((view.truth.copy(), b.self_pre.copy(), b.self_pre_cov.copy(),
                              b.self_post.copy(), b.mean_pre.copy(), b.known_pre.copy(),
                              b.mean.copy(), b.known.copy()))  # fmt: skip

    def finish(self, result):
        pass


#: the report's configuration: no wind states in the filters, no wind margin in the cells
REPORT_WIND = ["localization.estimate_wind=false", "avoidance.wind_margin=false",
               "avoidance.escape_landed=false", "avoidance.escape_turn=false"]


def _run(overrides):
    from cosim.master import run
    from cosim.scenario import load_scenario

    s = load_scenario("scenarios/paper_unicycle_9.toml", ["run.end_s=150", *overrides])
    cap = Capture()
    result = run(s, observers=[cap], record=False)
    assert result.status == "ok"
    return cap.rows, result


@pytest.mark.slow
def test_self_error_below_gps_sigma_and_rising_as_gps_fails():
    """Report Fig 7 on one run of the 9-agent scenario (seed 6): the per-axis standard
    deviation of the fused own-position error, over the 9 agents and the steps after the
    first 5, is below the GPS σ = 5/3 m with every fix (fusion beats the raw fix) and rises
    strictly as the fix probability falls 1 -> 0.6 -> 0.2. These are the report's claims, not
    sampling tolerances; measured 1.12, 1.45, 2.57 m: 33 % below the bound, then rising by
    30 % and 77 %. The 1305 agent-steps per estimate are correlated from step to step, the
    more so the rarer the fixes, so no standard error is claimed; for scale, 1305
    independent samples would give the std a relative SE of 2 %."""
    stds = []
    for p in (1.0, 0.6, 0.2):
        rows, _ = _run([f"sensors.gps.probability={p}"])
        err = np.concatenate([r[3] - r[0][:, :3] for r in rows[5:]])  # fused own position
        stds.append(float(np.mean(np.std(err, axis=0))))
    assert stds[0] < 5 / 3  # below the GPS sigma per axis (report Fig 7 at probability 1)
    assert stds[0] < stds[1] < stds[2]


@pytest.mark.slow
def test_error_on_others_after_consensus_no_larger_than_before():
    """Report Fig 6 (§V-D, one run, agent 7): "after the WLS, the error in the localization is
    reduced for all the agents". Here, for every agent, the RMS error of its estimates of the
    others after the consensus is no larger than before it, on the same samples. The only
    tolerance is rounding, 1e-12 relative: where the consensus leaves an agent's estimates
    unchanged the two RMS agree to a few ulps (at this seed 1 - 1.7e-15; at seed 2, 1 + 9e-16).

    The inequality is a property of this run, not a theorem: the fused estimate has the smaller
    covariance, its realized error is smaller in expectation only. Over seeds 2-8 it holds at
    2, 6 (this scenario's seed) and 8, and at 3, 4, 5, 7 one agent's RMS after exceeds its
    before by 0.45 %, 0.71 %, 1.09 %, 0.17 % (the error pooled over all agents drops at every
    seed tried, by 0.4-2.1 %). A change that moves the random streams can therefore fail this
    test without a bug; check a few seeds before concluding either way. It runs the report's
    configuration (still air onboard, :data:`REPORT_WIND`); with the wind estimated and the
    wind margins (the defaults since issue 13) one agent's RMS after exceeds its before by
    1.2 % at this seed."""
    rows, _ = _run(REPORT_WIND)  # the report's run: still air onboard (no wind states)
    n = rows[0][0].shape[0]
    for i in range(n):
        before, after = [], []
        for truth, *_, mean_pre, known_pre, mean, _known in rows:
            for j in range(n):
                if j == i:
                    continue
                if known_pre[i, j]:  # the same samples before and after (report Fig 6)
                    before.append(mean_pre[i, j] - truth[j, :3])
                    after.append(mean[i, j] - truth[j, :3])
        if len(before) < 10:
            continue
        rms_before = np.sqrt(np.mean(np.square(before)))
        rms_after = np.sqrt(np.mean(np.square(after)))
        assert rms_after <= rms_before * (1 + 1e-12), (i, rms_before, rms_after)


@pytest.mark.slow
def test_gps_outage_grows_the_covariance_and_stays_within_3_sigma():
    """Agent 2 without GPS for 20 s: its position σ grows at every step of the outage and
    shrinks at the first fix, and its error stays inside the 3-sigma ellipsoid (NEES <=
    chi2.ppf(0.9973, 3) = 14.16) at >= 19 of the 20 steps. A consistent filter is outside at
    0.27 % of the steps: with independent steps 2 or more of 20 are outside with probability
    1.4e-3; the steps of one outage are correlated, and with full correlation (all 20 or
    none) the failure probability is 0.27 %. Measured: NEES at most 5.1."""
    rows, _ = _run(['events=[{at_s = 30.0, kind = "gps_outage", agents = [2], duration_s = 20.0}]'])
    # rows[k] is the step ending at t = k + 1 s; no fix at t = 30 .. 49 s
    sig = [np.sqrt(np.trace(r[2][2])) for r in rows]
    outage = sig[29:49]
    assert np.all(np.diff(outage) > 0)  # grows every step without GPS
    assert sig[49] < outage[-1]  # and recovers at the first fix
    inside = 0
    for truth, pre, cov, *_ in rows[29:49]:
        e = pre[2] - truth[2, :3]
        inside += float(e @ np.linalg.solve(cov[2], e)) <= 14.16  # chi2(3) 99.73 %
    assert inside >= 19
