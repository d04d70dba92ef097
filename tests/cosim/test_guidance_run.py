"""End-to-end guidance runs: one agent without noise lands on the target (issue [guidance]),
the Table I runner (IK and same control from the same release points), guidance options."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.experiments.table1 import REPORT, SCENARIO, check, format_table, run_table
from cosim.master import Master
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _run(*overrides: str) -> dict:
    sc = load_scenario(SCENARIO, ["record.enabled=false", *overrides])
    result = Master(sc, []).run()
    assert result.status == "ok", result.error
    return result.metrics


@pytest.mark.parametrize("model", ["linear", "unicycle"])
@pytest.mark.parametrize("mode", ["ik", "same"])
def test_one_agent_without_noise_lands_within_1_m_of_the_target(model: str, mode: str) -> None:
    m = _run("swarm.count=1", f"plant.model={model}", f"guidance.mode={mode}")
    assert m["landed"] == 1
    assert m["centroid_error_m"] < 1.0
    # far better than the original's IK, which stopped about 3 m short (Table I row 1)
    assert m["centroid_error_m"] < 0.05


@pytest.mark.parametrize("horizon", ["to-ground", "infinite"])
@pytest.mark.parametrize("schedule", ["distance", "time"])
def test_one_unicycle_lands_with_every_horizon_and_schedule(horizon: str, schedule: str) -> None:
    m = _run(
        "swarm.count=1",
        "plant.model=unicycle",
        f"guidance.horizon={horizon}",
        f"guidance.postural_schedule={schedule}",
        "guidance.postural_target=target",
    )
    assert m["centroid_error_m"] < 0.05


def test_ik_and_same_control_start_from_the_same_release_points() -> None:
    releases = []
    for mode in ("ik", "same"):
        sc = load_scenario(SCENARIO, ["swarm.count=7", f"guidance.mode={mode}", "run.seed=3"])
        releases.append(Master(sc, []).release.copy())
    np.testing.assert_array_equal(releases[0], releases[1])


def test_table_runner_prints_ours_next_to_the_report() -> None:
    """One seed, linear, N = 1 and 3: a run per (N, mode), printed next to the report's numbers.
    The targets over the seeds are tests/cosim/test_table1.py; here only N = 1, directly: one
    agent lands on the target with IK and with same control, at or below the report's
    2.99 m / 0.01 m (the original's IK stopped 3 m short)."""
    rows = run_table([1], [1, 3], ["linear"], jobs=1)
    assert {(r["count"], r["mode"]) for r in rows} == {(1, "ik"), (1, "no_ik"), (3, "ik"),
                                                       (3, "no_ik")}  # fmt: skip
    assert all(r["collisions"] == 0 and r["landed"] == r["count"] for r in rows)
    text = format_table(rows)
    for value in REPORT["linear"][3]:
        assert f"{value:.2f})" in text
    for r in rows:  # ours, in the cell of its mode
        assert f"{r['centroid_error_m']:.2f} (" in text and f"{r['rms_to_target_m']:.2f} (" in text
    for r in (r for r in rows if r["count"] == 1):
        report = REPORT["linear"][1][0 if r["mode"] == "ik" else 1]
        assert r["centroid_error_m"] <= report, (r["mode"], r["centroid_error_m"], report)


def test_paper_scenarios_default_to_the_report_chain() -> None:
    for name in ("paper_unicycle_13", "paper_linear_9", "paper_unicycle_9"):
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        assert sc.guidance.mode == "ik" and sc.guidance.horizon == "to-ground"
        assert sc.avoidance.enabled and sc.localization.enabled


def _row(model: str, n: int, mode: str, seed: int, dist: float, rms: float, col: int = 0) -> dict:
    return {"model": model, "count": n, "mode": mode, "seed": seed, "centroid_error_m": dist,
            "rms_to_target_m": rms, "collisions": col, "near_misses": 0,
            "min_separation_m": 20.0}  # fmt: skip


def test_table_check_flags_each_target() -> None:
    ref = REPORT["linear"][3]  # dist IK 6.21, dist no IK 3.05
    good = [_row("linear", 3, "ik", s, 1.0, 20.0) for s in (1, 2)]
    good += [_row("linear", 3, "no_ik", s, 1.0, 30.0) for s in (1, 2)]
    assert check(good) == []
    # the mean over seeds decides: one seed above the report is fine if the mean is not
    above = [dict(r) for r in good]
    above[2]["centroid_error_m"] = ref[1] + 1.0  # mean (ref + 2) / 2 < ref
    assert check(above) == []
    above[3]["centroid_error_m"] = ref[1] + 1.0
    assert any("no_ik: centroid distance" in f for f in check(above))
    worse = [dict(r) for r in good]
    for r in worse:
        if r["mode"] == "ik":
            r["rms_to_target_m"] = 30.0
    assert any("RMS with IK 30.00 m >= without 30.00 m" in f for f in check(worse))
    crash = [dict(r) for r in good]
    crash[0]["collisions"] = 1
    assert any("1 collisions" in f for f in check(crash))
    assert "safety: 1 collisions" in format_table(crash)


@pytest.mark.parametrize(("name", "seed"), [("paper_linear_9", 1), ("paper_linear_9", 2),
                                            ("paper_unicycle_13", 1)])  # fmt: skip
def test_paper_scenarios_land_the_centroid_with_the_whole_chain(name: str, seed: int) -> None:
    """Noise on (report levels), localization, IK guidance, avoidance: every agent lands, no
    collision, the centroid near the target. Measured with the wind margins of issue 13 (the
    landed keep-out counts the gusts over a unicycle's turn, and an agent carried inside it
    escapes), seeds 1-12: linear centroid median 3.4 m, largest 6.8 m, RMS 37-44 m; unicycle
    median 5.6 m, largest 17.2 m, RMS 49-62 m (the landing spots are kept further apart; seed
    1: 10.3 m, against 1.0 m with the report's still-air cells). The bounds, about 1.2-1.5
    times the largest measured (linear 8 m and 60 m, unicycle 25 m and 75 m; the report's RMS
    for N = 13 is 47-58 m), are a regression check on three fixed seeds, no distribution over
    seeds is claimed."""
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml", ["record.enabled=false",
                                                              f"run.seed={seed}"])  # fmt: skip
    m = Master(sc, []).run().metrics
    assert m["landed"] == m["agents"]
    assert m["collisions"] == 0
    unicycle = "unicycle" in name
    assert m["centroid_error_m"] < (25.0 if unicycle else 8.0)
    assert m["rms_to_target_m"] < (75.0 if unicycle else 60.0)
