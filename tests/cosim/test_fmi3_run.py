"""The master runs FMI 3.0 plant FMUs: scenarios/quick.toml with ``plant.fmu`` set to the FMI 3.0
variant gives the same metrics and trajectory as with the FMI 2.0 FMU (both through plant.fmu,
so that both take the same path: no builtin-only parameters)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.master import run
from cosim.plant.build import ensure_fmu
from cosim.scenario import load_scenario

pytestmark = pytest.mark.slow


class Trajectory:
    """Observer keeping the truth of every step."""

    def __init__(self) -> None:
        self.truth: list[np.ndarray] = []
        self.commands: list[np.ndarray] = []

    def start(self, info) -> None:
        self.fmu = info.fmu

    def observe(self, view) -> None:
        self.truth.append(np.array(view.truth))
        self.commands.append(np.array(view.commands))

    def finish(self, result) -> None:
        pass


def _run(model: str, fmi_version: str, seed: int):
    path = ensure_fmu(model, fmi_version=fmi_version)
    overrides = [f"plant.fmu={json.dumps(str(path))}", f"run.seed={seed}"]
    if model == "linear":
        overrides.append('plant.model="linear"')
    trajectory = Trajectory()
    result = run(load_scenario("scenarios/quick.toml", overrides), observers=[trajectory],
                 record=False)  # fmt: skip
    return result, trajectory


@pytest.mark.parametrize(("model", "seed"), [("unicycle", 1), ("unicycle", 4), ("linear", 1)])
def test_fmi3_fmu_runs_like_the_fmi2_fmu(model, seed):
    r2, t2 = _run(model, "2.0", seed)
    r3, t3 = _run(model, "3.0", seed)
    assert t2.fmu["fmi_version"] == "2.0" and t3.fmu["fmi_version"] == "3.0"
    assert r3.status == r2.status == "ok", r3.error
    assert r3.steps == r2.steps > 0
    assert r3.metrics["landed"] == r3.metrics["agents"] == 3
    without_wall = {k: v for k, v in r2.metrics.items() if k != "wall_s"}
    assert {k: v for k, v in r3.metrics.items() if k != "wall_s"} == without_wall
    assert len(t3.truth) == len(t2.truth) == r2.steps + 1
    assert np.array(t3.truth).tobytes() == np.array(t2.truth).tobytes()
    assert np.array(t3.commands).tobytes() == np.array(t2.commands).tobytes()
