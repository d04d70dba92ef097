"""Behaviour unchanged by refactoring (issue [wiring]): the metrics of fixed runs are
bit-identical (equal floats, equal counts) to those recorded before the wiring layer was
rebuilt, in ``tests/cosim/data/golden_metrics.json``. Since issue [robust-landing] the defaults
add the wind to the cells and estimate it onboard; with both switched off
(:data:`REPORT_WIND`) the runs are still those of the recording, to the bit: the report's
behaviour stays available.

Re-record only for a change that is meant to move them, and say so in the commit:
``python -m tests.cosim.test_golden_metrics --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from cosim.master import run
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).with_name("data") / "golden_metrics.json"

#: name -> (scenario, overrides)
CASES: dict[str, tuple[str, list[str]]] = {
    "quick-unicycle-1": ("quick", ["run.seed=1"]),
    "quick-unicycle-2": ("quick", ["run.seed=2"]),
    "quick-linear-1": ("quick", ["run.seed=1", "plant.model=linear"]),
    "quick-linear-2": ("quick", ["run.seed=2", "plant.model=linear"]),
    "paper_unicycle_13-2": ("paper_unicycle_13", ["run.seed=2"]),
    "paper_linear_9-3": ("paper_linear_9", ["run.seed=3"]),
    "crossing_13-1": ("crossing_13", ["run.seed=1"]),
    "table1-linear-7-ik-5": ("table1", ["plant.model=linear", "swarm.count=7", "run.seed=5",
                                        "guidance.mode=ik"]),
    "table1-unicycle-13-same-6": ("table1", ["plant.model=unicycle", "swarm.count=13",
                                             "run.seed=6", "guidance.mode=same"]),
}  # fmt: skip

#: wall time is the machine's, not the run's
NOT_COMPARED = {"wall_s"}

#: what the onboard software believed before the onboard model (cosim/onboard.py) derived it
#: from the FMU's parameters: the report's rounded 4.871 / 1.218 m/s, and 0.1 / 3 for the
#: actuator noise (the FMU's own start value is 0.0333333333333333). The wiring itself must
#: change nothing: with these beliefs declared, every metric is bit-identical.
BELIEFS_BEFORE = ["onboard.sink_open_mps=4.871", "onboard.sink_min_mps=1.218"]
#: ... and the noise, where the scenario leaves the FMU's (table1.toml sets it to 0: then the
#: onboard software believed 0 before as now)
NOISE_BEFORE = f"onboard.noise_fraction={0.1 / 3!r}"


#: the report's still air: no wind margin in the cells (nor the guidance), no wind estimation
REPORT_WIND = ["avoidance.wind_margin=false", "avoidance.escape_landed=false",
               "avoidance.escape_turn=false", "avoidance.escape_clear=false",
               "guidance.landing=free",
               "localization.estimate_wind=false"]
#: metrics added since the recording (None with REPORT_WIND)
ADDED = {"wind_error_mps"}


def metrics(name: str) -> dict:
    scenario, overrides = CASES[name]
    path = ROOT / "scenarios" / f"{scenario}.toml"
    beliefs = list(BELIEFS_BEFORE)
    if "noise_fraction" not in load_scenario(path).plant.parameters:
        beliefs.append(NOISE_BEFORE)
    s = load_scenario(path, ["record.enabled=false", *beliefs, *REPORT_WIND, *overrides])
    result = run(s)
    assert result.status == "ok", result.error
    assert all(result.metrics[k] is None for k in ADDED)
    return {k: v for k, v in result.metrics.items() if k not in NOT_COMPARED | ADDED}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_metrics_are_bit_identical_to_the_recorded_ones(name: str) -> None:
    golden = json.loads(GOLDEN.read_text())[name]
    assert metrics(name) == golden  # floats compared exactly (JSON keeps every bit)


if __name__ == "__main__":  # pragma: no cover
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python -m tests.cosim.test_golden_metrics --record")
    out = {name: metrics(name) for name in sorted(CASES)}
    GOLDEN.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
