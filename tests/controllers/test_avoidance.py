"""The avoidance block on a kinematic swarm (no FMU): agents converging on one target never
come closer than two body radii with avoidance, and do without; the emergency rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point

from controllers.avoidance import Avoidance, AvoidanceConfig, exact_beliefs
from controllers.signals import AvoidanceInputs, Beliefs
from controllers.voronoi import CellConfig


def _converge(kind: str, n: int = 13, steps: int = 60, avoid: bool = True):
    cfg = AvoidanceConfig(kind=kind, cell=CellConfig(), brake_altitude_m=0.0)
    block = Avoidance(cfg)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.column_stack([150 * np.cos(ang), 150 * np.sin(ang), np.full(n, 600.0)])
    heading = ang + np.pi  # facing the target
    goals = np.zeros((n, 2))
    phase = np.full(n, 2)
    min_d = np.inf
    for _ in range(steps):
        if avoid:
            out = block.step(0.0, AvoidanceInputs(goals, heading, phase, Beliefs.exact(pos)))
            cmd = out.commands
        else:
            d = -pos[:, :2]
            cmd = np.zeros((n, 3))
            cmd[:, :2] = (
                d * np.minimum(1.0, 13.0 / np.maximum(np.linalg.norm(d, axis=1), 1e-9))[:, None]
            )
            if kind == "unicycle":
                cmd[:, 0], cmd[:, 1] = np.linalg.norm(cmd[:, :2], axis=1), 0.0
        # kinematic plant: 1 s steps, exact arcs, sampled finely to catch crossings
        for _ in range(10):
            if kind == "linear":
                pos[:, :2] += 0.1 * cmd[:, :2]
            else:
                heading = heading + 0.1 * cmd[:, 1]
                pos[:, 0] += 0.1 * cmd[:, 0] * np.cos(heading)
                pos[:, 1] += 0.1 * cmd[:, 0] * np.sin(heading)
            pos[:, 2] -= 0.1 * (4.871 - cmd[:, 2])
            i, j = np.triu_indices(n, 1)
            min_d = min(min_d, np.min(np.linalg.norm(pos[i, :2] - pos[j, :2], axis=1)))
    return min_d, pos


@pytest.mark.parametrize("kind", ["linear", "unicycle"])
def test_converging_swarm_keeps_its_bodies_apart(kind):
    min_d, pos = _converge(kind)
    assert min_d >= 2 * 5.0  # never a collision (bodies of radius 5 m)
    centroid = pos[:, :2].mean(axis=0)
    assert np.linalg.norm(centroid) < 60.0  # and they still gathered around the target
    min_off, _ = _converge(kind, avoid=False)
    assert min_off < 2 * 5.0  # the same swarm without avoidance collides


def test_emergency_moves_away_from_the_agents_close_by():
    cfg = AvoidanceConfig(kind="linear", cell=CellConfig(), brake_altitude_m=0.0)
    pos = np.array([[0.0, 0.0, 500.0], [6.0, 0.0, 502.0], [0.0, 7.0, 501.0]])
    out = Avoidance(cfg).step(
        0.0, AvoidanceInputs(np.zeros((3, 2)), np.zeros(3), np.full(3, 2), Beliefs.exact(pos))
    )
    assert out.emergency[0]
    away = out.goals[0] - pos[0, :2]
    expected = -(pos[1, :2] + pos[2, :2])  # the sum of the vectors from them to agent 0
    assert math.isclose(
        float(np.dot(away, expected) / np.linalg.norm(away) / np.linalg.norm(expected)),
        1.0,
        abs_tol=1e-9,
    )
    assert np.all(out.commands[0, :2] @ expected > 0)


def _beside_a_landed_agent(centroid: str):
    """Agent 1, 20 m up and 15 m from agent 0 landed at the origin, its goal 2 m further out:
    inside its cell (the generator shifted by eqs 15-16 puts the bisector at x = 12.5 m)."""
    cfg = AvoidanceConfig(kind="linear", cell=CellConfig(), brake_altitude_m=0.0,
                          centroid=centroid)  # fmt: skip
    pos = np.array([[0.0, 0.0, 0.0], [15.0, 0.0, 20.0]])
    goals = np.array([[0.0, 0.0], [17.0, 0.0]])
    out = Avoidance(cfg).step(
        0.0, AvoidanceInputs(goals, np.zeros(2), np.array([3, 2]), Beliefs.exact(pos))
    )
    assert out.cells[1].neighbours == [0] and not out.emergency[1]
    assert out.cells[1].polygon.covers(Point(17.0, 0.0))
    return out


def test_report_centroid_pushes_away_from_a_goal_inside_the_cell():
    """Eq. (8) with σ = 31.6 m: C is near the plain centroid of the (half-disc) cell, ~9 m out,
    not the goal 2 m out (the Lloyd-like behaviour documented in controllers.avoidance)."""
    out = _beside_a_landed_agent("weighted")
    assert out.centroids[1, 0] > 15.0 + 5.0
    assert out.commands[1, 0] > 5.0


@pytest.mark.parametrize("centroid", ["closest", "goal"])
def test_goal_inside_the_cell_is_reached_in_one_step(centroid):
    out = _beside_a_landed_agent(centroid)
    assert np.allclose(out.centroids[1], [17.0, 0.0])
    assert np.allclose(out.commands[1, :2], [2.0, 0.0])


def test_closest_centroid_outside_the_cell_is_its_nearest_point():
    cfg = AvoidanceConfig(kind="linear", cell=CellConfig(), brake_altitude_m=0.0,
                          centroid="closest")  # fmt: skip
    pos = np.array([[0.0, 0.0, 0.0], [15.0, 0.0, 20.0]])
    goals = np.array([[0.0, 0.0], [0.0, 0.0]])  # beyond the bisector, on the landed agent
    out = Avoidance(cfg).step(
        0.0, AvoidanceInputs(goals, np.zeros(2), np.array([3, 2]), Beliefs.exact(pos))
    )
    assert np.allclose(out.centroids[1], [12.5, 0.0], atol=0.01)  # the shifted bisector
    assert out.cells[1].polygon.buffer(1e-9).covers(Point(out.centroids[1]))


def test_centroid_option_is_validated():
    with pytest.raises(ValueError, match="centroid"):
        AvoidanceConfig(kind="linear", cell=CellConfig(), centroid="nearest")
    assert AvoidanceConfig(kind="linear", cell=CellConfig()).centroid == "weighted"


# ------------------------------------------------------------- landed agents as obstacles


def _landed_pair(d: float, landed_obstacles: bool, z_air: float = 30.0):
    """Agent 0 airborne at (d, 0, z_air), agent 1 landed at the origin; exact beliefs."""
    pos = np.array([[d, 0.0, z_air], [0.0, 0.0, 0.0]])
    mean, cov, known = exact_beliefs(pos)
    cell_cfg = CellConfig(landed_obstacles=landed_obstacles)
    from controllers.voronoi import cells

    return cells(mean, cov, known, cell_cfg)[0], cell_cfg


@pytest.mark.parametrize("d", [16.0, 20.0, 30.0, 40.0])
def test_a_landed_agent_is_an_obstacle_not_a_peer(d: float) -> None:
    """With landed_obstacles the cell reaches the landed body (δ̃_i + δ from it); the report's
    peer cell stops at the (shifted) bisector, far short of it."""
    obstacle, cfg = _landed_pair(d, True)
    peer, _ = _landed_pair(d, False)
    x_min = obstacle.polygon.bounds[0]
    reach = obstacle.inflated_radius + cfg.body_radius_m
    assert x_min >= reach - 1e-9  # never into the landed body
    if d - reach < obstacle.sensing_radius:  # the tangent half-plane cuts the disc
        assert x_min == pytest.approx(reach, abs=0.01)  # + the 3σ projection of the belief
    assert peer.polygon.bounds[0] >= x_min - 1e-9
    if d < 36.0:  # the one-step shift of the peer cell applies: much smaller
        assert peer.polygon.bounds[0] > x_min + 2.0


def test_obstacle_cell_keeps_every_point_out_of_the_landed_body() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 6))
        pos = np.column_stack([rng.uniform(-40, 40, (n, 2)), np.zeros(n)])
        pos[0] = [rng.uniform(-40, 40), rng.uniform(-40, 40), 20.0]
        gaps = np.linalg.norm(pos[1:, :2] - pos[0, :2], axis=1)
        if gaps.min() < 11.0:
            continue
        mean, cov, known = exact_beliefs(pos)
        from controllers.voronoi import cells

        cell = cells(mean, cov, known, CellConfig(landed_obstacles=True))[0]
        if cell.polygon is None:
            continue
        for j in range(1, n):
            assert cell.polygon.distance(Point(pos[j, :2])) >= cell.inflated_radius + 5.0 - 1e-6


@pytest.mark.parametrize("kind", ["linear", "unicycle"])
def test_emergency_right_above_a_landed_agent_escapes_at_once(kind: str) -> None:
    """Directly above a landed canopy the "away" vector is rounding noise; the agent escapes
    along its heading (unicycle) or toward its goal (linear) and actually moves."""
    cfg = AvoidanceConfig(kind=kind, cell=CellConfig(landed_obstacles=True), brake_altitude_m=0.0)
    pos = np.array([[1e-7, -1e-7, 20.0], [0.0, 0.0, 0.0]])
    heading = np.array([0.3, 0.0])
    goals = np.array([[0.0, 30.0], [0.0, 0.0]])
    out = Avoidance(cfg).step(
        0.0, AvoidanceInputs(goals, heading, np.array([2, 3]), Beliefs.exact(pos))
    )
    assert out.emergency[0]
    if kind == "unicycle":
        assert out.commands[0, 0] > 1.0  # forward speed, not turning on the spot
        direction = np.array([math.cos(0.3), math.sin(0.3)])
    else:
        assert np.linalg.norm(out.commands[0, :2]) > 1.0
        direction = np.array([0.0, 1.0])
    away = out.goals[0] - pos[0, :2]
    np.testing.assert_allclose(away / np.linalg.norm(away), direction, atol=1e-6)
