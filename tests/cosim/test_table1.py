"""The report's Table I (§V-E) reproduced by ``cosim.experiments.table1.run_table`` and held against the
report's numbers directly (not through ``cosim.experiments.table1.check``): the targets of README "The
report's Table I", for N = 3, 7 and 13, both models, IK and same control ("No IK").

- the centroid distance, mean over the seeds, <= the report's, in every (model, N, mode) cell;
- the RMS distance to the target with IK < without, for every (model, N);
- every agent landed and no collision, in every run.

Seeds 1-4: the report's cells are means over several rounds and the README states the targets
for the means over seeds 1-4 (``python -m cosim.experiments.table1``). Fewer seeds test a different
claim: over seeds 1-2 alone, linear N = 7 with IK averages 3.28 m against the report's 3.07 m
(seeds 1-4: 2.64 m). 48 runs, about 75 s with the two worker processes of ``jobs=2``.
"""

from __future__ import annotations

import statistics
from itertools import product
from typing import Any

import pytest

from cosim.experiments.table1 import REPORT, run_table
from cosim.plant.build import ensure_fmu

pytestmark = pytest.mark.slow

SEEDS = (1, 2, 3, 4)
COUNTS = (3, 7, 13)
MODELS = ("linear", "unicycle")
MODES = ("ik", "no_ik")  # the report's "IK" and "No IK" (guidance.mode = "same")

Cells = dict[tuple[str, int, str], list[dict[str, Any]]]


@pytest.fixture(scope="module")
def cells() -> Cells:
    """Every run of the table, grouped by (model, N, mode); each group holds one run per seed.

    The FMUs are built here first: run_table's workers would otherwise each build a stale FMU
    at the same time, in the same build folder. The pool forks this process (Linux); the
    runs share nothing but the FMU files, which they only read."""
    for model in MODELS:
        ensure_fmu(model)
    rows = run_table(list(SEEDS), list(COUNTS), list(MODELS), jobs=2)
    out: Cells = {}
    for r in rows:
        out.setdefault((r["model"], r["count"], r["mode"]), []).append(r)
    assert sorted(out) == sorted(product(MODELS, COUNTS, MODES))
    for key, runs in out.items():
        assert sorted(r["seed"] for r in runs) == list(SEEDS), key
    return out


def _mean(runs: list[dict[str, Any]], key: str) -> float:
    return statistics.fmean(r[key] for r in runs)


def _per_seed(runs: list[dict[str, Any]], key: str) -> str:
    return ", ".join(f"{r[key]:.2f}" for r in sorted(runs, key=lambda r: r["seed"]))


def test_every_agent_lands_and_no_run_collides(cells: Cells) -> None:
    bad = [f"{model} N={n} {mode} seed {r['seed']}: {r['landed']}/{n} landed, "
           f"{r['collisions']} collisions"
           for (model, n, mode), runs in sorted(cells.items()) for r in runs
           if r["collisions"] != 0 or not r["landed"] == r["agents"] == n]  # fmt: skip
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("count", COUNTS)
@pytest.mark.parametrize("model", MODELS)
def test_centroid_distance_is_at_most_the_reports(cells: Cells, model: str, count: int,
                                                  mode: str) -> None:  # fmt: skip
    runs = cells[(model, count, mode)]
    ours = _mean(runs, "centroid_error_m")
    report = REPORT[model][count][0 if mode == "ik" else 1]
    assert ours <= report, (
        f"{model} N={count} {mode}: mean centroid distance ours {ours:.2f} m > report "
        f"{report:.2f} m (seeds {list(SEEDS)}: {_per_seed(runs, 'centroid_error_m')} m)"
    )


@pytest.mark.parametrize("count", COUNTS)
@pytest.mark.parametrize("model", MODELS)
def test_rms_with_ik_is_below_same_control(cells: Cells, model: str, count: int) -> None:
    ik, same = cells[(model, count, "ik")], cells[(model, count, "no_ik")]
    rms_ik, rms_same = _mean(ik, "rms_to_target_m"), _mean(same, "rms_to_target_m")
    assert rms_ik < rms_same, (
        f"{model} N={count}: mean RMS to the target with IK {rms_ik:.2f} m >= without "
        f"{rms_same:.2f} m (report {REPORT[model][count][2]:.2f} < "
        f"{REPORT[model][count][3]:.2f} m; per seed IK {_per_seed(ik, 'rms_to_target_m')}, "
        f"no IK {_per_seed(same, 'rms_to_target_m')} m)"
    )
