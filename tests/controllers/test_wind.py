"""Wind onboard (issue 13): the self-localization's wind states against the plant's true mean
wind, the low level's compensation, the tracking of the others with the wind they share, and
covariance intersection with the wind states."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from controllers.avoidance import Avoidance, AvoidanceConfig
from controllers.direct import DirectGuidance
from controllers.localization import Localization, LocalizationConfig
from controllers.lowlevel import unicycle_command
from controllers.model import OnboardModel
from controllers.selfloc import SelfLocalization, SelfLocConfig
from controllers.signals import AvoidanceInputs, Beliefs, DirectInputs, LocalizationInputs
from controllers.voronoi import CellConfig

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------ the filter


def _kinematic_filter_run(wind, sigma_w, steps, rng, estimate=True):
    """A linear KF over a kinematic agent (truth x+ = x + u dt + (w̄ + σ_w n) dt, with the
    mean wind w̄ a random walk of the filter's σ, GPS each step) with the filter's own vertical
    model for z; returns the filter and the final true mean wind."""
    model = OnboardModel(kind="linear", noise_fraction=0.0, wind_sigma_mps=sigma_w)
    cfg = SelfLocConfig(kind="linear", model=model, estimate_wind=estimate)
    x = np.array([[0.0, 0.0, 3000.0]])
    f = SelfLocalization(cfg, x.copy(), np.zeros(1))
    phase = np.full(1, 2)
    u = np.array([[2.0, -1.0, 0.0]])
    wind = np.array(wind, float)
    for _ in range(steps):
        f.predict(u, phase, phase)
        z_model = f.x_prior[0, 2]  # the onboard sink model is the truth of z here
        wind += cfg.wind_walk_mps * math.sqrt(cfg.dt) * rng.standard_normal(2)
        x[0, :2] += (u[0, :2] + wind + sigma_w * rng.standard_normal(2)) * cfg.dt
        x[0, 2] = z_model + sigma_w * cfg.dt * rng.standard_normal()
        gps = x + cfg.gps_sigma_m * rng.standard_normal((1, 3))
        f.update(gps, np.ones(1, bool), np.zeros(1))
    return f, wind


def test_the_wind_states_converge_to_the_mean_wind_consistently():
    """Over 40 runs of an agent in a wind that follows the filter's model, the wind estimate's
    error is within its σ: the normalized squared error has the mean 2 of a χ² with 2 dof, and
    the σ has shrunk from the prior's 5 m/s."""
    rng = np.random.default_rng(7)
    wind = np.array([3.0, -2.0])
    nees = []
    for _ in range(40):
        f, true_wind = _kinematic_filter_run(wind, 1.0, 150, rng)
        e = f.wind[0] - true_wind
        nees.append(float(e @ np.linalg.solve(f.wind_cov[0], e)))
        assert np.sqrt(np.diag(f.wind_cov[0])).max() < 0.25
    # χ²(2) over 40 runs: mean 2, standard error 2/√40 ≈ 0.32
    assert 2.0 - 3 * 0.32 < np.mean(nees) < 2.0 + 3 * 0.32


def test_without_the_wind_states_the_filter_lags_the_mean_wind():
    """The report's filter (still air) trails a 3.6 m/s wind: its position error is biased;
    with the wind states it is not."""
    rng = np.random.default_rng(3)
    wind = np.array([3.0, -2.0])
    model = OnboardModel(kind="linear", noise_fraction=0.0, wind_sigma_mps=1.0)
    errors = {}
    for estimate in (False, True):
        cfg = SelfLocConfig(kind="linear", model=model, estimate_wind=estimate)
        f = SelfLocalization(cfg, np.array([[0.0, 0.0, 3000.0]]), np.zeros(1))
        x = np.array([[0.0, 0.0, 3000.0]])
        err = []
        for k in range(200):
            f.predict(np.zeros((1, 3)), np.full(1, 2), np.full(1, 2))
            x[0, :2] += wind + rng.standard_normal(2)
            x[0, 2] = f.x_prior[0, 2]
            f.update(x + cfg.gps_sigma_m * rng.standard_normal((1, 3)), np.ones(1, bool),
                     np.zeros(1))  # fmt: skip
            if k >= 50:
                err.append(f.position[0, :2] - x[0, :2])
        errors[estimate] = np.mean(err, axis=0)
    assert np.linalg.norm(errors[False]) > 1.0  # behind, downwind side
    assert np.linalg.norm(errors[True]) < 0.3


def test_the_wind_states_are_off_by_default_and_the_state_keeps_the_report_layout():
    f = SelfLocalization(SelfLocConfig(kind="unicycle"), np.zeros((2, 3)), np.zeros(2))
    assert f.x.shape == (2, 4) and f.P.shape == (2, 4, 4)
    assert np.array_equal(f.wind, np.zeros((2, 2)))
    g = SelfLocalization(SelfLocConfig(kind="unicycle", estimate_wind=True), np.zeros((2, 3)),
                         np.zeros(2))  # fmt: skip
    assert g.x.shape == (2, 6) and g.P.shape == (2, 6, 6)
    assert g.wind_cov[0] == pytest.approx(25.0 * np.eye(2))


def test_covariance_intersection_keeps_the_wind_conditioned_on_the_position():
    """After CI the state stays symmetric positive semi-definite, and a wind uncorrelated with
    the position is left as it was."""
    cfg = SelfLocConfig(kind="unicycle", estimate_wind=True)
    f = SelfLocalization(cfg, np.zeros((1, 3)), np.zeros(1))
    f.filters[0].x[4:] = [2.0, -1.0]
    before = f.x.copy(), f.P.copy()
    f.fuse(np.array([[1.0, 1.0, 0.0]]), np.eye(3)[None], np.ones(1, bool))
    x, P = f.x, f.P
    assert np.allclose(P, np.swapaxes(P, 1, 2)) and np.linalg.eigvalsh(P[0]).min() > -1e-12
    assert np.array_equal(x[0, 4:], before[0][0, 4:])
    assert np.allclose(P[0, 4:, 4:], before[1][0, 4:, 4:])


# ------------------------------------------------------------------------ the low level


def test_the_linear_low_level_lands_on_its_point_in_a_known_wind():
    """k_p = 1/dt: without wind the agent reaches C in one step (eq. 7); with a wind ŵ it
    commands u = k_p (C - p) - ŵ, so that its ground motion (u + ŵ) dt still ends on C."""
    cfg = AvoidanceConfig(kind="linear", cell=CellConfig(), k_p=1.0, brake_altitude_m=0.0,
                          centroid="goal")  # fmt: skip
    pos = np.array([[0.0, 0.0, 500.0]])
    goals = np.array([[6.0, 3.0]])
    wind = np.array([[2.5, -1.5]])
    out = Avoidance(cfg).step(0.0, AvoidanceInputs(goals, np.zeros(1), np.full(1, 2),
                                                   Beliefs.exact(pos), wind))  # fmt: skip
    ground = pos[0, :2] + (out.commands[0, :2] + wind[0]) * cfg.dt
    assert ground == pytest.approx(goals[0])
    still = Avoidance(cfg).step(0.0, AvoidanceInputs(goals, np.zeros(1), np.full(1, 2),
                                                     Beliefs.exact(pos)))  # fmt: skip
    assert still.commands[0, :2] == pytest.approx(goals[0])


def test_the_unicycle_aims_upwind_of_its_point():
    """The unicycle law is aimed at C - ŵ dt: facing the wind at its point it flies at the
    wind's speed (holding station); downwind of its goal it flies faster."""
    cfg = AvoidanceConfig(kind="unicycle", cell=CellConfig(), brake_altitude_m=0.0,
                          centroid="goal")  # fmt: skip
    pos = np.array([[0.0, 0.0, 500.0]])
    heading = np.array([math.pi])  # facing -x, into a +x wind
    wind = np.array([[3.0, 0.0]])
    at_goal = pos[:, :2].copy()
    out = Avoidance(cfg).step(0.0, AvoidanceInputs(at_goal, heading, np.full(1, 2),
                                                   Beliefs.exact(pos), wind))  # fmt: skip
    ref = unicycle_command(pos[0, :2], math.pi, at_goal[0] - wind[0], out.cells[0].polygon)
    assert out.commands[0, :2] == pytest.approx([ref.v, ref.omega])
    assert out.commands[0, 0] == pytest.approx(3.0)  # v = k_v h·(C - ŵ dt - p) = |ŵ|
    d = DirectGuidance(kind="unicycle", target_xy=(0.0, 0.0), brake_altitude_m=0.0)
    v = d.step(0.0, DirectInputs(pos, heading, at_goal, wind)).commands[0, 0]
    assert v == pytest.approx(3.0)
    lin = DirectGuidance(kind="linear", target_xy=(0.0, 0.0), brake_altitude_m=0.0)
    u = lin.step(0.0, DirectInputs(pos, heading, at_goal, wind)).commands[0, :2]
    assert u == pytest.approx(-wind[0])


# ------------------------------------------------------------------------ the others


def test_a_tracked_agent_drifts_with_the_wind_it_shared():
    """Agent 0 measures agent 1 once, then loses it: its track of 1 moves by the wind 1
    estimates (shared at the contact), not only by 1's commands."""
    model = OnboardModel(kind="linear", noise_fraction=0.0)
    selfloc = SelfLocConfig(kind="linear", model=model, estimate_wind=True)
    cfg = LocalizationConfig(selfloc=selfloc)
    x0 = np.array([[0.0, 0.0, 500.0], [30.0, 0.0, 500.0]])
    loc = Localization(cfg, x0.copy(), np.zeros(2))
    loc.filters.filters[1].x[4:] = [4.0, 0.0]  # agent 1 believes in a 4 m/s east wind
    phase = np.full(2, 2)
    zero = np.zeros((2, 3))
    seen = LocalizationInputs(zero, phase, phase, x0, np.zeros(2, bool), np.zeros(2),
                              np.array([[0, 1]]), (x0[1] - x0[0])[None], np.zeros((0, 2), int))
    first = loc.step(1.0, seen)
    lost = LocalizationInputs(zero, phase, phase, x0, np.zeros(2, bool), np.zeros(2),
                              np.zeros((0, 2), int), np.zeros((0, 3)), np.zeros((0, 2), int))
    second = loc.step(2.0, lost)
    moved = second.mean_pre[0, 1, :2] - first.mean_pre[0, 1, :2]
    assert moved == pytest.approx([4.0 * selfloc.dt, 0.0], abs=0.05)
    assert first.wind.shape == (2, 2) and first.wind[1] == pytest.approx([4.0, 0.0], abs=0.1)


# ------------------------------------------------------------------------ end to end


@pytest.mark.slow
def test_the_swarm_estimates_the_plant_wind_and_logs_it(tmp_path):
    """On the linear plant FMU with a 3.6 m/s mean wind and 1 m/s turbulence, the agents'
    estimates converge on the plant's mean wind (the scenario's), the run reports their
    error, and /chute_XX/wind carries the estimate, its σ and the wind acting on the agent."""
    from cosim.master import run
    from cosim.scenario import load_scenario

    s = load_scenario(ROOT / "scenarios" / "paper_linear_9.toml",
                      ["run.end_s=120", "wind.mean_mps=[3.0, -2.0, 0.0]",
                       "record.writer=inline"])  # fmt: skip
    result = run(s, log_path=tmp_path / "w.mcap")
    assert 0.0 < result.metrics["wind_error_mps"] < 0.5
    with result.log_path.open("rb") as f:
        rows = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(
            topics=["/chute_00/wind"])]  # fmt: skip
    assert len(rows) > 100
    last = rows[-1]
    assert last["x"] == pytest.approx(3.0, abs=0.5) and last["y"] == pytest.approx(-2.0, abs=0.5)
    assert last["sigma_x"] < 0.3 and last["error_mps"] < 0.5
    acting = np.array([[r["acting_x"], r["acting_y"]] for r in rows])
    # the plant's own wind: the mean plus white turbulence of σ 1 m/s
    assert acting.mean(axis=0) == pytest.approx([3.0, -2.0], abs=0.3)
    assert acting.std(axis=0) == pytest.approx([1.0, 1.0], abs=0.25)
    off = load_scenario(ROOT / "scenarios" / "paper_linear_9.toml",
                        ["run.end_s=30", "localization.estimate_wind=false"])
    assert run(off).metrics["wind_error_mps"] is None


def test_what_the_wind_leaves_uncancelled():
    """A unicycle into the wind cancels its along-heading part, not the cross part; facing away
    it cancels nothing; the linear kind cancels up to v_max."""
    from controllers.avoidance import uncancelled_wind

    wind = np.array([[3.0, 0.0]] * 4)
    heading = np.array([math.pi, 0.0, math.pi / 2, 3 * math.pi / 4])
    got = uncancelled_wind("unicycle", heading, wind, 13.0)
    assert got == pytest.approx([0.0, 3.0, 3.0, 3.0 / math.sqrt(2)])
    assert uncancelled_wind("linear", heading, wind, 13.0) == pytest.approx([0.0] * 4)
    assert uncancelled_wind("linear", heading, 5 * wind, 13.0) == pytest.approx([2.0] * 4)


def test_a_unicycle_facing_downwind_keeps_more_room():
    """The cell of a unicycle facing away from a 3 m/s wind keeps 3 m more from a neighbour
    (its δ̃ grows by the drift it cannot cancel); facing into it, nothing changes."""
    cfg = AvoidanceConfig(kind="unicycle", cell=CellConfig(), brake_altitude_m=0.0)
    pos = np.array([[0.0, 0.0, 300.0], [30.0, 0.0, 300.0]])
    goals = pos[:, :2].copy()
    wind = np.array([[3.0, 0.0], [3.0, 0.0]])
    radius = {}
    for name, heading in (("away", 0.0), ("into", math.pi)):
        out = Avoidance(cfg).step(0.0, AvoidanceInputs(goals, np.full(2, heading), np.full(2, 2),
                                                       Beliefs.exact(pos), wind))  # fmt: skip
        radius[name] = out.cells[0].inflated_radius
    still = Avoidance(cfg).step(0.0, AvoidanceInputs(goals, np.zeros(2), np.full(2, 2),
                                                     Beliefs.exact(pos)))  # fmt: skip
    assert radius["into"] == pytest.approx(still.cells[0].inflated_radius)
    assert radius["away"] == pytest.approx(still.cells[0].inflated_radius + 3.0)


# ---------------------------------------------------------------------------------------------
# the drift before the agent can respond, and the escape from a landed canopy's keep-out


@pytest.mark.parametrize("tau", [0.0, 0.7, 3.0, 20.0])
def test_the_drift_over_n_steps_is_that_of_the_plants_wind(tau):
    """OnboardModel.wind_drift_m against a simulation of the plants' turbulence (chute.c:
    one draw held over each step, first-order Gauss–Markov from step to step, stationary
    start): κ × the σ of the summed displacement, per axis."""
    model = OnboardModel(wind_sigma_mps=3.0, wind_tau_s=tau, kappa=3.0)
    dt, n, runs = 1.0, 7, 200_000
    rho = math.exp(-dt / tau) if tau > 0 else 0.0
    rng = np.random.default_rng(13)
    w = 3.0 * rng.standard_normal(runs)
    total = np.zeros(runs)
    for _ in range(n):
        total += w * dt
        w = rho * w + 3.0 * math.sqrt(1 - rho * rho) * rng.standard_normal(runs)
    assert model.wind_drift_m(n, dt) == pytest.approx(3.0 * total.std(), rel=0.01)


def test_the_drift_limits_and_the_response_time():
    """White wind: κσ dt √n; a frozen gust: κσ dt n; one step: the cells' push w_s. A linear
    agent answers a push at the next step, a unicycle after its worst turn (π / ω_max)."""
    white = OnboardModel(wind_sigma_mps=3.0)
    assert white.wind_drift_m(0, 1.0) == 0.0
    assert white.wind_drift_m(1, 0.5) == pytest.approx(3.0 * 3.0 * 0.5)
    assert white.wind_drift_m(9, 1.0) == pytest.approx(9.0 * 3.0)
    frozen = OnboardModel(wind_sigma_mps=3.0, wind_tau_s=1e12)
    assert frozen.wind_drift_m(9, 1.0) == pytest.approx(9.0 * 9.0, rel=1e-6)
    assert OnboardModel(kind="linear").response_steps(1.0) == 1
    assert white.response_steps(1.0) == 1 + 6  # π / (π/6) s of turning at dt = 1 s
    assert white.response_steps(0.5) == 1 + 12
    assert white.landed_push_m(1.0) == pytest.approx(9.0 * math.sqrt(7.0))
    assert OnboardModel(kind="linear", wind_sigma_mps=3.0).landed_push_m(1.0) == 9.0
    with pytest.raises(ValueError, match="steps"):
        white.wind_drift_m(-1, 1.0)


def test_a_landed_canopy_is_kept_clear_by_the_push_over_the_response_time():
    """The landed keep-out counts landed_push_m instead of the one-step w_s (CellConfig.of
    takes it from the model); an agent the wind carried inside is told so, with its depth."""
    from shapely.geometry import Point

    from controllers.voronoi import agent_cell

    model = OnboardModel(wind_sigma_mps=3.0)
    cfg = CellConfig.of(model, 1.0, landed_obstacles=True)
    assert cfg.wind_push_m == pytest.approx(9.0)
    assert cfg.landed_push_m == pytest.approx(model.landed_push_m(1.0))
    assert CellConfig(wind_push_m=4.0).landed_push_m == 4.0  # None: w_s
    keep_out = cfg.body_radius_m + cfg.landed_push_m + cfg.body_radius_m  # exact beliefs
    for d in (keep_out + 5.0, keep_out - 5.0):
        b = Beliefs.exact(np.array([[d, 0.0, 20.0], [0.0, 0.0, 0.0]]), 1e-9)
        cell = agent_cell(0, b.mean[0], b.cov[0], b.known[0], cfg)
        gap = cell.polygon.distance(Point(0.0, 0.0))
        if d > keep_out:
            assert gap == pytest.approx(keep_out, abs=1e-3) and cell.inside == []
        else:  # inside: the half-plane passes (ε/2) beside the agent, it may only move away
            assert gap == pytest.approx(d, abs=0.01)
            assert cell.inside == [1] and cell.inside_depth == pytest.approx([5.0], abs=1e-3)


def _escape_step(escape: bool, landed_xy: np.ndarray, heading: float = 0.0,
                 clear: bool = False):  # fmt: skip
    model = OnboardModel(wind_sigma_mps=3.0)
    cfg = AvoidanceConfig(kind="unicycle", cell=CellConfig.of(model, 1.0, landed_obstacles=True),
                          model=model, brake_altitude_m=0.0, escape_landed=escape,
                          escape_clear=clear)  # fmt: skip
    pos = np.vstack([[0.0, 0.0, 30.0], np.column_stack([landed_xy, np.zeros(len(landed_xy))])])
    n = len(pos)
    goals = np.zeros((n, 2))
    phase = np.array([2] + [3] * (n - 1))
    heading = np.full(n, heading)
    return Avoidance(cfg).step(0.0, AvoidanceInputs(goals, heading, phase,
                                                    Beliefs.exact(pos, 1e-6)))  # fmt: skip


def test_an_agent_inside_a_landed_keep_out_escapes_away_from_the_deepest():
    """Inside the keep-outs of two landed canopies on either side (bodies apart: not the
    emergency's overlap), the agent escapes away from the one it is deepest inside, and its
    escape cell keeps the wind's push; with escape_landed off it holds its (clamped) cell
    (escape_clear off: the depth-weighted way out)."""
    landed = np.array([[-20.0, 0.0], [30.0, 0.0]])  # 20 m and 30 m away, keep-out ≈ 33.8 m
    out = _escape_step(True, landed)
    assert out.emergency[0]
    direction = (out.goals[0] - 0.0) / np.linalg.norm(out.goals[0])
    assert direction @ np.array([1.0, 0.0]) > 0.99  # away from the nearer (deeper) one
    cfg = CellConfig.of(OnboardModel(wind_sigma_mps=3.0), 1.0)
    assert out.cells[0].inflated_radius == pytest.approx(cfg.body_radius_m + cfg.wind_push_m,
                                                         abs=1e-3)  # fmt: skip
    held = _escape_step(False, landed)
    assert not held.emergency[0] and np.allclose(held.goals[0], 0.0)


def test_opposite_keep_outs_of_equal_depth_send_the_agent_out_of_the_deepest_anyway():
    """Right between two landed canopies at the same depth the weighted direction cancels; the
    escape still picks one side (never the heading's "right above" rule of the emergency;
    escape_clear off: the depth-weighted way out)."""
    out = _escape_step(True, np.array([[-20.0, 0.0], [20.0, 0.0]]), heading=math.pi / 2)
    assert out.emergency[0]
    direction = out.goals[0] / np.linalg.norm(out.goals[0])
    assert abs(direction[0]) > 0.99  # along the line between them, not along the heading


def test_the_escape_heads_for_the_nearest_point_clear_of_every_keep_out():
    """escape_clear (default): between two canopies 20 m and 30 m away whose keep-outs
    (≈ 33.8 m) overlap, moving straight away from the deeper one runs into the other's; the
    nearest clear point is where the two keep-outs' circles cross, to the side."""
    landed = np.array([[-20.0, 0.0], [30.0, 0.0]])
    out = _escape_step(True, landed, clear=True)
    assert out.emergency[0]
    cell = CellConfig.of(OnboardModel(wind_sigma_mps=3.0), 1.0)
    r = 2 * cell.body_radius_m + cell.landed_push_m  # the keep-out (exact beliefs)
    a = (50.0**2 + r * r - r * r) / (2 * 50.0)
    corner = np.array([-20.0 + a, math.sqrt(r * r - a * a)])
    direction = out.goals[0] / np.linalg.norm(out.goals[0])
    want = corner / np.linalg.norm(corner)
    assert abs(direction[0] - want[0]) < 1e-3 and abs(abs(direction[1]) - want[1]) < 1e-3


def test_the_escape_from_a_ring_of_canopies_goes_out_through_its_gap():
    """Three landed canopies round the agent 28 m away, at 90°, 210° and 330° apart but for a
    wider gap toward +x: every keep-out overlaps the next; the way out is through the gap."""
    angles = np.radians([100.0, 180.0, 260.0])
    landed = 28.0 * np.column_stack([np.cos(angles), np.sin(angles)])
    out = _escape_step(True, landed, clear=True)
    assert out.emergency[0]
    direction = out.goals[0] / np.linalg.norm(out.goals[0])
    assert direction[0] > 0.9  # toward +x, where the canopies leave room


@pytest.mark.parametrize(("z", "release", "released"), [(10.0, 20.0, True), (30.0, 20.0, False),
                                                        (10.0, 0.0, False)])  # fmt: skip
def test_an_agent_in_the_emergency_near_the_ground_releases_the_landing_brake(z, release,
                                                                              released):
    """avoidance.emergency_release_m: below it an agent in the emergency (here inside a landed
    canopy's keep-out) lands at the open sink rate (brake 0) instead of the landing brake's
    slowest sink; above it, or with 0 (the default), the landing brake holds."""
    model = OnboardModel(wind_sigma_mps=3.0)
    cfg = AvoidanceConfig(kind="unicycle", cell=CellConfig.of(model, 1.0, landed_obstacles=True),
                          model=model, brake_altitude_m=100.0, emergency_release_m=release)
    pos = np.array([[0.0, 0.0, z], [20.0, 0.0, 0.0]])
    out = Avoidance(cfg).step(0.0, AvoidanceInputs(np.zeros((2, 2)), np.zeros(2),
                                                   np.array([2, 3]), Beliefs.exact(pos, 1e-6)))
    assert out.emergency[0]
    assert out.commands[0, 2] == (0.0 if released else pytest.approx(model.brake_max_mps))


def test_emergency_release_must_be_non_negative():
    model = OnboardModel()
    with pytest.raises(ValueError, match="emergency_release_m"):
        AvoidanceConfig(kind="unicycle", cell=CellConfig.of(model, 1.0), model=model,
                        emergency_release_m=-1.0)
