"""Voronoi cells and lower height limits (controllers.voronoi): the report's Fig 2 (§V-A) as a
test of the geometry it describes, then properties of random swarms (bodies kept apart, cells
containing their agents, vertical filter, z_min), the fixes of code notes §4 bugs 3 and 4, and
``cells`` against ``agent_cell``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from controllers.voronoi import CellConfig, agent_cell, cells

EXACT_VAR = 1e-6  # "exact" beliefs: σ = 1 mm on every axis

# ---------------------------------------------------------------------------------------------
# helpers


def swarm_beliefs(p: np.ndarray, var: float = EXACT_VAR):
    """Every agent believes every position exactly (covariance var·I)."""
    n = len(p)
    mean = np.broadcast_to(p, (n, n, 3)).copy()
    cov = np.broadcast_to(var * np.eye(3), (n, n, 3, 3)).copy()
    return mean, cov, np.ones((n, n), dtype=bool)


def support(poly: Polygon, direction) -> float:
    """max over the (convex) polygon of direction·q."""
    return float(np.max(np.asarray(poly.exterior.coords) @ np.asarray(direction, float)))


def reach_support(poly: Polygon, center, radius: float, direction) -> float:
    """Exact max of direction·q over poly ∩ closed disc(center, radius) (poly convex, center in
    poly): the disc's own support point when the polygon covers it, otherwise the best of the
    polygon's vertices inside the disc and of its edges' crossings with the circle."""
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    c = np.asarray(center, float)
    if radius == 0.0:
        return float(n @ c)
    top = c + radius * n
    if poly.covers(Point(top)):
        return float(n @ top)
    xy = np.asarray(poly.exterior.coords)
    best = -math.inf
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        if np.linalg.norm(a - c) <= radius:
            best = max(best, float(n @ a))
        e, f = b - a, a - c
        qa, qb, qc = e @ e, 2 * (f @ e), f @ f - radius**2
        disc = qb * qb - 4 * qa * qc
        if qa > 0 and disc >= 0:
            for t in ((-qb - math.sqrt(disc)) / (2 * qa), (-qb + math.sqrt(disc)) / (2 * qa)):
                if 0.0 <= t <= 1.0:
                    best = max(best, float(n @ (a + t * e)))
    return best


def reachable(poly: Polygon | None, center, radius: float, n: int = 256):
    """A superset of cell ∩ disc(center, radius): the disc is the circumscribed n-gon. The
    collapsed cell and a zero reach give the point itself."""
    if poly is None or radius == 0.0:
        return Point(center), 0.0
    grow = 1.0 / math.cos(math.pi / n)
    angle = 2 * np.pi * (np.arange(n) + 0.5) / n
    disc = Polygon(np.column_stack((np.cos(angle), np.sin(angle))) * radius * grow + center)
    return poly.intersection(disc), radius * (grow - 1.0)


def in_vertical_filter(cfg: CellConfig, zi: float, zj: float, var: float = EXACT_VAR) -> bool:
    return abs(zi - zj) < cfg.vertical_range_m + cfg.kappa * 2 * math.sqrt(var)


def same_cell(a, b) -> bool:
    if (a.polygon is None) != (b.polygon is None):
        return False
    if a.polygon is not None and not a.polygon.equals_exact(b.polygon, 0.0):
        return False
    return (
        a.z_min == b.z_min
        and a.neighbours == b.neighbours
        and a.near == b.near
        and a.sensing_radius == b.sensing_radius
        and a.inflated_radius == b.inflated_radius
        and np.array_equal(a.generators, b.generators)
    )


# ---------------------------------------------------------------------------------------------
# Fig 2 (report §V-A): two agents in the plane, R_c1 = 2.2, R_c2 = 0.55, κ = 3.
#
# The report does not give the positions; the figure's script (voronoi_for_report.m) puts agent 1
# at (0, 0) and agent 2 at (1, 0), which makes every described situation happen: d = 1 < R_c1
# (1 sees 2) and d >= R_c2 (2 does not see 1). Radii: the cells are cut by the sensing disc
# R_s = R_c / 2 (§III-B; the script draws both circles); "the whole circle with radius R_c2" of
# the text is read as the sensing circle of agent 2, R_s2 = R_c2 / 2 = 0.275.

D = 1.0
P1, P2 = np.array([0.0, 0.0]), np.array([D, 0.0])
TOWARD_2 = np.array([1.0, 0.0])


def fig2(delta, reach, own_var=0.0, var_1_about_2=0.0, var_2_about_1=0.0):
    """(cell of agent 1, cell of agent 2) in one of the cases of Fig 2."""
    p = np.array([[*P1, 0.0], [*P2, 0.0]])
    mean, cov, known = swarm_beliefs(p, 0.0)
    cov[0, 0] = cov[1, 1] = own_var * np.eye(3)
    cov[0, 1] = var_1_about_2 * np.eye(3)
    cov[1, 0] = var_2_about_1 * np.eye(3)
    out = []
    for i, comm in enumerate((2.2, 0.55)):
        cfg = CellConfig(body_radius_m=delta[i], reach_m=reach[i], comm_range_m=comm, kappa=3.0)
        out.append(agent_cell(i, mean[i], cov[i], known[i], cfg))
    return out


CASE_A = dict(delta=(0.0, 0.0), reach=(0.0, 0.0))
CASE_B = dict(delta=(0.25, 0.15), reach=(1.0, 0.35))
# Case C: σ_1^1 = σ_2^2 = 0.05² I3 and σ_1^2 = 0.1² I3, σ_2^1 = 0. In §IV-D's notation (P_j^i: i's
# belief about j) σ_1^2 is agent 2's belief about agent 1; the figure's script gives the 0.1² to
# agent 1's belief about agent 2 instead. Both readings are tested.
CASE_C = {
    "script: 1 unsure of 2": dict(CASE_B, own_var=0.05**2, var_1_about_2=0.1**2),
    "notation: 2 unsure of 1": dict(CASE_B, own_var=0.05**2, var_2_about_1=0.1**2),
}


def test_fig2_case_a_point_agents_continuous_time():
    c1, c2 = fig2(**CASE_A)
    # agent 1 sees 2 and sets its limit at half their distance, inside its disc R_s1 = 1.1
    assert c1.neighbours == [1]
    assert c1.sensing_radius == pytest.approx(1.1)
    assert support(c1.polygon, TOWARD_2) == pytest.approx(D / 2, abs=1e-12)
    assert support(c1.polygon, -TOWARD_2) == pytest.approx(1.1, abs=1e-12)
    # agent 2 does not see 1 (d >= R_c2): its cell is the whole disc R_s2 = R_c2 / 2
    assert c2.neighbours == []
    assert c2.sensing_radius == pytest.approx(0.275)
    radii = np.linalg.norm(np.asarray(c2.polygon.exterior.coords) - P2, axis=1)
    np.testing.assert_allclose(radii, 0.275, atol=1e-12)
    assert len(radii) == 64 + 1
    for c in (c1, c2):
        assert c.inflated_radius == 0.0 and c.near == []


def test_fig2_case_b_finite_size_and_step():
    (a1, a2), (c1, c2) = fig2(**CASE_A), fig2(**CASE_B)
    # in one step both bodies can reach the limits of their old cells (s + δ beyond them) ...
    assert 1.0 + 0.25 > support(a1.polygon, TOWARD_2)
    assert 1.0 + 0.25 > support(a1.polygon, -TOWARD_2)
    assert 0.35 + 0.15 > support(a2.polygon, -TOWARD_2) - P2[0]
    # ... so they shrink their old cells by their sizes: agent 1's limit toward 2 moves in by δ1
    assert support(c1.polygon, TOWARD_2) == pytest.approx(D / 2 - 0.25, abs=1e-12)
    assert support(c1.polygon, TOWARD_2) + 0.25 == pytest.approx(support(a1.polygon, TOWARD_2))
    assert c1.sensing_radius == pytest.approx(1.1 - 0.25)
    # agent 2's limit R_s2 − δ2 = 0.125 lies inside its own encumbrance δ2 = 0.15
    assert c2.neighbours == []
    assert c2.sensing_radius == pytest.approx(0.275 - 0.15)
    assert c2.sensing_radius < 0.15
    assert c2.polygon.within(Point(P2).buffer(0.15))


@pytest.mark.parametrize("reading", list(CASE_C))
def test_fig2_case_c_uncertain_localization(reading):
    (b1, _), (c1, c2) = fig2(**CASE_B), fig2(**CASE_C[reading])
    eps = CellConfig().epsilon
    # agent 1 inflates its size (13) and shrinks its limits further ...
    assert c1.inflated_radius == pytest.approx(0.25 + 3 * 0.05)
    assert c1.sensing_radius == pytest.approx(1.1 - 0.40)
    assert support(c1.polygon, TOWARD_2) < support(b1.polygon, TOWARD_2) - 0.1
    assert c1.polygon.difference(b1.polygon).area < 1e-12
    assert c1.polygon.covers(Point(P1))
    if reading.startswith("script"):
        # ... until, toward 2, the limit reaches agent 1 itself: it cannot move toward 2
        assert support(c1.polygon, TOWARD_2) <= eps / 2 + 1e-12
        assert support(c1.polygon, -TOWARD_2) == pytest.approx(0.7)
    else:
        # (exact belief about 2: the limit is d/2 − δ̃1)
        assert support(c1.polygon, TOWARD_2) == pytest.approx(D / 2 - 0.40)
    # agent 2's inflated size 0.30 exceeds R_s2 = 0.275: the cell is a point, 2 cannot move
    assert c2.inflated_radius == pytest.approx(0.15 + 3 * 0.05)
    assert c2.polygon is None and c2.collapsed
    assert c2.sensing_radius == eps


# ---------------------------------------------------------------------------------------------
# random swarms


@st.composite
def swarms(draw, max_n=12):
    """(cfg, p (n, 3)): 2–12 agents at pairwise horizontal distances >= 2 (δ + w_s) + 0.5
    (bodies apart, also once the wind pushes them),
    random heights (sometimes equal), configurations around the report's."""
    cfg = CellConfig(
        body_radius_m=draw(st.sampled_from([5.0, 0.5, 2.0, 8.0])),
        body_height_m=draw(st.sampled_from([10.0, 2.0, 20.0])),
        comm_range_m=draw(st.sampled_from([50.0, 15.0, 20.0, 35.0, 100.0])),
        vertical_range_m=draw(st.sampled_from([50.0, 15.0, 80.0])),
        reach_m=draw(st.sampled_from([13.0, 0.0, 2.0, 6.0, 25.0])),
        wind_push_m=draw(st.sampled_from([0.0, 0.0, 3.0, 9.0])),  # κ σ_w dt: none, 1, 3 m/s
    )
    n = draw(st.integers(2, max_n))
    sep = 2 * (cfg.body_radius_m + cfg.wind_push_m) + 0.5  # bodies, pushed, still apart
    side = sep * draw(st.floats(0.8, 5.0)) * math.sqrt(n)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    xy = []
    for _ in range(50 * n):
        q = rng.uniform(0, side, 2)
        if all(np.hypot(*(q - r)) >= sep for r in xy):
            xy.append(q)
            if len(xy) == n:
                break
    assume(len(xy) >= 2)
    z = rng.uniform(0, draw(st.floats(0, 3 * cfg.vertical_range_m)), len(xy))
    if draw(st.booleans()):
        z = np.round(z / 10) * 10  # equal heights (Δz = 0) happen
    return cfg, np.column_stack((np.array(xy), z))


@settings(max_examples=60, deadline=None)
@given(swarms())
def test_exact_beliefs_keep_bodies_apart(case):
    cfg, p = case
    n = len(p)
    out = cells(*swarm_beliefs(p), cfg)
    r_s, s = cfg.sensing_range_m, cfg.reach_m
    for i, ci in enumerate(out):
        # every cell contains its agent (or collapsed to it)
        if ci.polygon is not None:
            assert ci.polygon.covers(Point(p[i, :2]))
            # every point within s_i of p_i in the cell keeps the body inside the unshrunk
            # Voronoi region (bisectors of the true positions, and the disc R_s)
            far = min(
                s, max(np.linalg.norm(np.asarray(ci.polygon.exterior.coords) - p[i, :2], axis=1))
            )
            assert far + ci.inflated_radius <= r_s + 1e-9
            for j in range(n):
                if j == i or not in_vertical_filter(cfg, p[i, 2], p[j, 2]):
                    continue
                normal = p[j, :2] - p[i, :2]
                bisector = float(normal @ (p[i, :2] + p[j, :2]) / 2) / np.linalg.norm(normal)
                top = reach_support(ci.polygon, p[i, :2], s, normal)
                assert top + ci.inflated_radius <= bisector + 1e-9
        for j in range(i + 1, n):
            if not in_vertical_filter(cfg, p[i, 2], p[j, 2]):
                continue
            cj = out[j]
            # the cells are disjoint (at most touching) ...
            if ci.polygon is not None and cj.polygon is not None:
                assert ci.polygon.intersection(cj.polygon).area <= 1e-9
            # ... and what each can reach in one step keeps the two bodies apart
            ri, tol_i = reachable(ci.polygon, p[i, :2], s)
            rj, tol_j = reachable(cj.polygon, p[j, :2], s)
            gap = ri.distance(rj) - ci.inflated_radius - cj.inflated_radius
            assert gap >= -(tol_i + tol_j) - 1e-9
        # z_min never lets the agent climb, and keeps it above every agent below in range
        assert ci.z_min <= p[i, 2]
        for j in ci.neighbours:
            if p[j, 2] <= p[i, 2]:
                # with the wind's push on i (down) and on j (up, unless it landed)
                landed = p[j, 2] <= cfg.landed_altitude_m + cfg.kappa * math.sqrt(EXACT_VAR)
                margin = (cfg.body_height_m + cfg.kappa * 2 * math.sqrt(EXACT_VAR)
                          + cfg.wind_push_m * (1 if landed else 2))  # fmt: skip
                assert ci.z_min >= min(p[i, 2], p[j, 2] + margin) - 1e-9


@settings(max_examples=60, deadline=None)
@given(swarms(max_n=6), swarms(max_n=6), st.floats(1.0, 200.0))
def test_agents_beyond_the_vertical_filter_do_not_shape_cells(low, high, extra_gap):
    """Two layers, horizontally anywhere (bodies may overlap in the plane), vertically further
    apart than the filter: each layer's cells are those of the layer alone."""
    cfg, p_low = low
    _, p_high = high
    p_high = p_high.copy()
    p_high[:, 2] += p_low[:, 2].max() - p_high[:, 2].min() + cfg.vertical_range_m + extra_gap
    together = cells(*swarm_beliefs(np.vstack((p_low, p_high))), cfg)
    alone_low = cells(*swarm_beliefs(p_low), cfg)
    alone_high = cells(*swarm_beliefs(p_high), cfg)
    k = len(p_low)
    for c_all, c_alone in zip(together[:k], alone_low, strict=True):
        assert same_cell(c_all, c_alone)
    for c_all, c_alone in zip(together[k:], alone_high, strict=True):
        c_alone.neighbours = [j + k for j in c_alone.neighbours]
        c_alone.near = [j + k for j in c_alone.near]
        assert same_cell(c_all, c_alone)


def random_spd(rng, n, scale):
    a = rng.normal(size=(n, 3, 3)) * scale
    return a @ np.swapaxes(a, -1, -2)


@settings(max_examples=60, deadline=None)
@given(swarms(), st.integers(0, 2**32 - 1))
def test_more_uncertainty_never_enlarges_the_cell(case, seed):
    cfg, p = case
    rng = np.random.default_rng(seed)
    n = len(p)
    mean, _, known = swarm_beliefs(p)
    mean += rng.normal(size=mean.shape)
    small = random_spd(rng, n * n, rng.uniform(0, 2)).reshape(n, n, 3, 3)
    big = small + random_spd(rng, n * n, rng.uniform(0, 2)).reshape(n, n, 3, 3)
    for cs, cb in zip(cells(mean, small, known, cfg), cells(mean, big, known, cfg), strict=True):
        if cb.polygon is not None:
            assert cs.polygon is not None
            assert cb.polygon.difference(cs.polygon).area <= 1e-9
        assert cb.z_min >= cs.z_min
        assert set(cs.neighbours) <= set(cb.neighbours)
        assert set(cs.near) <= set(cb.near)


@settings(max_examples=60, deadline=None)
@given(swarms(), st.integers(0, 2**32 - 1))
def test_cells_equals_agent_cell(case, seed):
    """Arbitrary per-agent beliefs (noisy, correlated, some unknown and filled with garbage, some
    so wide that agents far beyond R_c are projected into range) and per-agent vertical reach."""
    cfg, p = case
    rng = np.random.default_rng(seed)
    n = len(p)
    mean, _, known = swarm_beliefs(p)
    mean += rng.normal(size=mean.shape) * rng.uniform(0, 5)
    cov = random_spd(rng, n * n, 1.0).reshape(n, n, 3, 3) * rng.uniform(0, 4)
    cov[rng.uniform(size=(n, n)) < 0.2] *= 1e4
    known &= rng.uniform(size=(n, n)) < 0.8
    known[np.arange(n), np.arange(n)] = True
    mean[~known] = np.nan  # unknown beliefs are never used
    cov[~known] = np.inf
    s_z = rng.choice([4.87, 1.22], size=n)
    swarm = cells(mean, cov, known, cfg, vertical_reach_m=s_z)
    for i in range(n):
        assert same_cell(
            swarm[i], agent_cell(i, mean[i], cov[i], known[i], cfg, vertical_reach_m=s_z)
        )


# ---------------------------------------------------------------------------------------------
# the vertical extension, and the fixes of code notes §4


CFG = CellConfig()


@pytest.mark.parametrize("offset", [0.0, 0.5, 7.0])
def test_agent_directly_below_forces_z_min(offset):
    """j below i within range (horizontal offset 0 to 7 m < δ̃_i + δ_j): i must stay δ_z plus
    the margin of both height uncertainties above it; j is an emergency candidate."""
    p = np.array([[0.0, 0.0, 100.0], [offset, 0.0, 70.0]])
    mean, cov, known = swarm_beliefs(p)
    cov[0, 0, 2, 2], cov[0, 1, 2, 2] = 1.5**2, 0.5**2
    c = agent_cell(0, mean[0], cov[0], known[0], CFG)
    assert c.neighbours == [1] and c.near == [1]
    assert c.z_min == pytest.approx(70.0 + CFG.body_height_m + CFG.kappa * (1.5 + 0.5))
    if offset == 0.0:
        assert c.polygon is None  # no direction keeps away from an agent straight below


def test_z_min_without_anybody_below():
    """Nobody below: descend at most R_sv − κσ_z (the code's sign, the safe one); never below
    the ground; an agent too unsure of its height may not descend at all."""
    for z, sigma_z, expected in [(100.0, 0.0, 75.0), (100.0, 2.0, 81.0), (10.0, 0.0, 0.0),
                                 (100.0, 9.0, 100.0)]:  # fmt: skip
        cov = np.diag([1.0, 1.0, sigma_z**2])[None]
        c = agent_cell(0, np.array([[0.0, 0.0, z]]), cov, np.array([True]), CFG)
        assert c.z_min == pytest.approx(expected)
    # agents above (within the filter) do not limit the descent
    p = np.array([[0.0, 0.0, 100.0], [20.0, 0.0, 120.0]])
    c = agent_cell(0, *(a[0] for a in swarm_beliefs(p, 0.0)), CFG)
    assert c.neighbours == [1] and c.z_min == pytest.approx(75.0)


def test_vertical_filter_is_applied():
    """Code notes §4 bug 3: an agent 60 m below, 20 m away, does not cut the cell."""
    p = np.array([[0.0, 0.0, 100.0], [20.0, 0.0, 40.0]])
    c = agent_cell(0, *(a[0] for a in swarm_beliefs(p)), CFG)
    lone = agent_cell(0, p[:1], EXACT_VAR * np.eye(3)[None], np.array([True]), CFG)
    assert c.neighbours == [] and same_cell(c, lone)
    # the filter widens by the height uncertainties (κσ_z) and by the faster fall of the upper
    # agent (sign(Δz) Δs_z)
    mean, cov, known = swarm_beliefs(p)
    cov[0, 1, 2, 2] = 4.0**2
    assert agent_cell(0, mean[0], cov[0], known[0], CFG).neighbours == [1]
    s_z = np.array([12.0, 1.22])
    assert agent_cell(0, mean[0], *(a[0] for a in swarm_beliefs(p)[1:]), CFG,
                      vertical_reach_m=s_z).neighbours == [1]  # fmt: skip


def test_sensing_range_shrinks_once():
    """Code notes §4 bug 4: R̃_s = R_s − δ̃_i whatever the number of neighbours, also none."""
    ring = [[30 * math.cos(a), 30 * math.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 8, False)]
    for p in (np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0], *ring])):
        mean, cov, known = swarm_beliefs(p, 2.5**2)
        c = agent_cell(0, mean[0], cov[0], known[0], CFG)
        assert c.inflated_radius == pytest.approx(5.0 + 3 * 2.5)
        assert c.sensing_radius == pytest.approx(25.0 - 12.5)
        assert c.polygon is not None
    # no shrink when the agent cannot reach the rim in one step
    slow = dataclasses.replace(CFG, reach_m=2.0)
    assert (
        agent_cell(0, np.zeros((1, 3)), np.zeros((1, 3, 3)), np.array([True]), slow).sensing_radius
        == 25.0
    )


def test_single_neighbour_cell_is_the_disc_cut_by_the_shifted_bisector():
    p = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    c = agent_cell(0, *(a[0] for a in swarm_beliefs(p, 0.0)), CFG)
    # Δ_i = 13 + 5 > 15 = d/2: generator shifted by 2δ, limit at d/2 − δ = 10
    np.testing.assert_allclose(c.generators, [[20.0, 0.0]])
    assert support(c.polygon, [1, 0]) == pytest.approx(10.0)
    assert c.sensing_radius == 25.0  # s_i = 13 < R_s − δ = 20: the agent cannot reach the rim
    assert c.near == []


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(body_radius_m=-1.0),
        dict(comm_range_m=0.0),
        dict(epsilon=30.0),
        dict(kappa=math.nan),
        dict(circle_points=4),
        dict(circle_points=True),
        dict(reach_m="13"),
    ],  # fmt: skip
)
def test_config_is_validated(kwargs):
    with pytest.raises((ValueError, TypeError)):
        CellConfig(**kwargs)


def test_inputs_are_validated():
    mean, cov, known = swarm_beliefs(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="know itself"):
        agent_cell(0, mean[0], cov[0], np.array([False, True]), CFG)
    with pytest.raises(ValueError, match="shape"):
        agent_cell(0, mean[0, :, :2], cov[0], known[0], CFG)
    with pytest.raises(ValueError, match="shape"):
        cells(mean, cov, known, CFG, vertical_reach_m=np.ones(3))
    mean[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        cells(mean, cov, known, CFG)


# ---------------------------------------------------------------------------------------------
# the wind's push over a step (issue 13)


@settings(max_examples=60, deadline=None)
@given(st.floats(12.0, 60.0), st.floats(0.0, 2 * math.pi), st.floats(0.0, 12.0),
       st.floats(0.0, 3.0), st.booleans())
def test_the_pushed_body_stays_clear_of_a_landed_canopy(d, angle, push, sigma, report_reach):
    """Every point of the cell, off by up to κσ_i (i's own error) and pushed by up to w_s in
    any direction, keeps i's body clear of the landed body (within κσ_j of its belief): the
    cell keeps 2δ + κσ_i + w_s + κσ_j from the landed belief (bodies apart at the start)."""
    cfg = CellConfig(landed_obstacles=True, wind_push_m=push,
                     reach_m=13.0 if report_reach else 30.0)  # fmt: skip
    sigma_m = math.sqrt(sigma**2 + EXACT_VAR)
    need = 2 * cfg.body_radius_m + 2 * cfg.kappa * sigma_m + push
    assume(d > need + 0.1)
    p = np.array([[d * math.cos(angle), d * math.sin(angle), 20.0], [0.0, 0.0, 0.0]])
    mean, cov, known = swarm_beliefs(p, sigma_m**2)
    cell = agent_cell(0, mean[0], cov[0], known[0], cfg)
    assert cell.inflated_radius == pytest.approx(cfg.body_radius_m + cfg.kappa * sigma_m + push)
    if cell.polygon is not None:  # None: collapsed, the agent holds still
        assert cell.polygon.distance(Point(0.0, 0.0)) >= need - 1e-6


def test_the_push_shrinks_the_cell_and_raises_z_min():
    """w_s moves the bisector by w_s more (eq. 16 with δ̃_i + w_s), z_min by w_s above a landed
    agent and 2 w_s above an airborne one, and shortens the free descent by w_s."""
    still, windy = CellConfig(), CellConfig(wind_push_m=9.0)
    p = np.array([[0.0, 0.0, 300.0], [30.0, 0.0, 300.0]])
    a = agent_cell(0, *(x[0] for x in swarm_beliefs(p)), still)
    b = agent_cell(0, *(x[0] for x in swarm_beliefs(p)), windy)
    assert support(a.polygon, [1, 0]) - support(b.polygon, [1, 0]) == pytest.approx(9.0, abs=1e-3)
    assert b.polygon.area < a.polygon.area
    for z_j, pushes in ((0.0, 1), (270.0, 2)):  # landed below, airborne below
        p = np.array([[0.0, 0.0, 300.0], [8.0, 0.0, z_j]])
        a = agent_cell(0, *(x[0] for x in swarm_beliefs(p)), still)
        b = agent_cell(0, *(x[0] for x in swarm_beliefs(p)), windy)
        assert b.z_min - a.z_min == pytest.approx(9.0 * pushes, abs=1e-6)
    alone = np.array([[0.0, 0.0, 300.0]])
    a = agent_cell(0, *(x[0] for x in swarm_beliefs(alone)), still)
    b = agent_cell(0, *(x[0] for x in swarm_beliefs(alone)), windy)
    assert b.z_min - a.z_min == pytest.approx(9.0, abs=1e-6)


def test_the_model_gives_the_push():
    from controllers.model import OnboardModel

    cfg = CellConfig.of(OnboardModel(wind_sigma_mps=3.0, kappa=2.0), 0.5)
    assert cfg.wind_push_m == pytest.approx(2.0 * 3.0 * 0.5)
    assert CellConfig.of(OnboardModel(wind_sigma_mps=3.0), 1.0, wind_push_m=0.0).wind_push_m == 0
