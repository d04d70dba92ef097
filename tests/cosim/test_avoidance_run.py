"""End to end on the plant FMUs: 13 parachutes on crossing courses (scenarios/crossing_13.toml)
never collide or nearly collide with avoidance on; the same scenario collides with it off."""

from __future__ import annotations

import pytest

from cosim.master import run
from cosim.scenario import load_scenario

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("model", ["unicycle", "linear"])
def test_crossing_courses_without_collision(model, seed):
    s = load_scenario("scenarios/crossing_13.toml", [f"plant.model={model}", f"run.seed={seed}"])
    result = run(s, record=False)
    m = result.metrics
    assert result.status == "ok" and m["landed"] == 13
    assert m["collisions"] == 0 and m["near_misses"] == 0, m
    assert m["min_separation_m"] > 2 * s.avoidance.body_radius_m
    assert m["centroid_error_m"] < 15.0  # the swarm still lands around the target


def test_the_same_crossing_collides_without_avoidance():
    s = load_scenario("scenarios/crossing_13.toml", ["avoidance.enabled=false"])
    m = run(s, record=False).metrics
    assert m["collisions"] > 0


@pytest.mark.parametrize(("name", "seed"), [("crossing_13", 3), ("crossing_13", 4),
                                            ("paper_unicycle_13", 1), ("paper_unicycle_13", 2)])
def test_a_swarm_that_cannot_stop_lands_without_collision(name, seed):
    """The kinematic unicycle with v_min = 4 m/s (plant and onboard model): the low level
    keeps the held step and a loiter circle in every cell (issue 15); 0 collisions, every
    agent lands."""
    s = load_scenario(f"scenarios/{name}.toml", [f"run.seed={seed}",
                                                  "plant.parameters.v_min=4.0"])  # fmt: skip
    result = run(s, record=False)
    m = result.metrics
    assert result.status == "ok" and m["landed"] == 13
    assert m["collisions"] == 0, m
    assert m["min_separation_m"] > 2 * s.avoidance.body_radius_m


FIG4_WIND = ["wind.sigma_mps=3.0", "sensors.gps.probability=1.0",
             "sensors.relative.probability=1.0", "network.probability=1.0"]
#: the report's guidance, without the scenario's landing plan (the escape was made for it)
FREE = ["guidance.landing=free"]


@pytest.mark.parametrize("seed", [1, 70])
def test_the_escape_keeps_apart_two_agents_the_gusts_bring_together(seed):
    """The report's Fig 4 wind (σ = 3 m/s on every axis): in these runs two agents in the
    emergency, turning on the spot under law (10), were random-walked into each other at low
    altitude (sweeps/safety.toml before the escape); escaping at full rate they stay apart
    (without the landing plan, and against the escape of before the nearest clear way out)."""
    base = load_scenario("scenarios/paper_unicycle_13.toml",
                         FIG4_WIND + FREE + [f"run.seed={seed}"])  # fmt: skip
    assert base.avoidance.escape_turn  # the default
    m = run(base, record=False).metrics
    assert m["collisions"] == 0 and m["min_separation_m"] > 2 * base.avoidance.body_radius_m, m
    report = load_scenario("scenarios/paper_unicycle_13.toml",
                           FIG4_WIND + FREE + [f"run.seed={seed}", "avoidance.escape_turn=false",
                                               "avoidance.escape_clear=false"])  # fmt: skip
    assert run(report, record=False).metrics["collisions"] > 0


def test_the_landing_plan_keeps_the_late_agents_out_of_the_crowd():
    """The report's Fig 4 wind, seed 488: with the report's guidance (every agent steers its
    neighbourhood's centroid onto the target) a late agent comes down among the landed canopies
    it sees only 50 m up, and collides; with the scenario's landing plan (guidance.landing =
    "slots") every agent lands on its own slot, apart."""
    s = load_scenario("scenarios/paper_unicycle_13.toml", FIG4_WIND + ["run.seed=488"])
    assert s.guidance.landing == "slots"
    m = run(s, record=False).metrics
    assert m["landed"] == 13 and m["collisions"] == 0 and m["near_misses"] == 0, m
    assert m["min_separation_m"] > 20.0, m
    free = load_scenario("scenarios/paper_unicycle_13.toml", FIG4_WIND + FREE + ["run.seed=488"])
    assert run(free, record=False).metrics["collisions"] > 0
