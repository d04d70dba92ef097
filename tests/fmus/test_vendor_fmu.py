"""VendorChute (tests/fmus/vendor): valid FMI, UnicycleChute under another tool's names and units,
its flight mode numbered 10 * (phase + 1)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu

from cosim.plant.build import ensure_fmu
from tests.plant.conftest import OUTPUTS, Chute, run

#: UnicycleChute name -> VendorChute name (every other variable keeps its name)
VENDOR = {
    "x": "east",
    "y": "north",
    "z": "alt",
    "vx": "v_east",
    "vy": "v_north",
    "vz": "v_up",
    "heading": "psi",
    "phase": "mode",
    "wind_total_x": "wind_east",
    "wind_total_y": "wind_north",
    "wind_total_z": "wind_up",
    "touchdown_time": "t_touchdown",
    "v_cmd": "speed_cmd",
    "omega_cmd": "turn_rate_cmd",
    "brake_cmd": "flare",
    "wind_x": "gust_east",
    "wind_y": "gust_north",
    "wind_z": "gust_up",
    "x0": "init_east",
    "y0": "init_north",
    "z0": "init_alt",
    "heading0": "init_psi",
    "seed": "rng",
}

PARAMS = {"x0": 10.0, "y0": -20.0, "z0": 400.0, "heading0": 0.3, "seed": 7, "deploy_time": 5.0,
          "inflation_s": 2.0, "wind_mean_x": 1.5}  # fmt: skip
QUIET = {"noise_fraction": 0.0, "wind_sigma": 0.0}
NOISY = {"noise_fraction": 0.1, "wind_sigma": 0.8, "wind_tau": 5.0}


def inputs(k: int, t: float) -> dict[str, float]:
    return {
        "v_cmd": 15.0 if k % 20 < 10 else 4.0,  # beyond the bound, then within
        "omega_cmd": 0.8 * math.sin(0.1 * k),
        "brake_cmd": 0.5 * (k % 7),
        "wind_x": 0.5 * math.sin(0.2 * t),
        "wind_y": -1.0 if k > 30 else 0.0,
        "wind_z": 0.1 * (k % 3),
    }


def vendor(values: dict) -> dict:
    return {VENDOR.get(name, name): value for name, value in values.items()}


@pytest.fixture(scope="module")
def unzipped(test_fmu, tmp_path_factory) -> dict[str, tuple[Path, object]]:
    out = {}
    for name, path in {"unicycle": ensure_fmu("unicycle"), "vendor": test_fmu("vendor")}.items():
        d = tmp_path_factory.mktemp(name)
        out[name] = (Path(extract(str(path), unzipdir=str(d))), read_model_description(str(path)))
    return out


@pytest.fixture
def make_chute(unzipped):
    made: list[Chute] = []

    def factory(name: str) -> Chute:
        made.append(Chute(*unzipped[name], name=name))
        return made[-1]

    yield factory
    for chute in made:
        if chute.fmu.component is not None:
            chute.close()


def test_validate_fmu_finds_no_problem(test_fmu):
    assert validate_fmu(str(test_fmu("vendor"))) == []


def test_the_variable_table(unzipped):
    unicycle = {v.name: v for v in unzipped["unicycle"][1].modelVariables}
    own = {v.name: v for v in unzipped["vendor"][1].modelVariables}
    assert unzipped["vendor"][1].coSimulation.modelIdentifier == "VendorChute"
    # the same variables under the vendor's names, none of the contract's names left
    assert {VENDOR.get(n, n) for n in unicycle} == set(own)
    assert not set(VENDOR) & set(own)
    for name, var in unicycle.items():
        other = own[VENDOR.get(name, name)]
        assert (var.causality, var.type, var.unit) == (other.causality, other.type, other.unit)
        if var.causality != "output":
            assert var.start == other.start, name
    assert "10 free fall, 20 canopy inflating, 30 canopy open" in own["mode"].description


@pytest.mark.parametrize("noise", [False, True], ids=["quiet", "noisy"])
def test_vendor_chute_is_unicycle_chute_with_its_own_mode_numbers(make_chute, noise):
    params = {**PARAMS, **(NOISY if noise else QUIET)}
    reference = run(make_chute("unicycle").start(**params), 150, 1.0, inputs)
    result = run(make_chute("vendor").start(**vendor(params)), 150, 1.0,
                 lambda k, t: vendor(inputs(k, t)),
                 outputs=tuple(VENDOR.get(n, n) for n in OUTPUTS))  # fmt: skip
    assert reference["phase"][-1] == 3  # landed: the whole flight is compared
    assert set(reference["phase"]) == {0, 1, 2, 3}
    for name in OUTPUTS:
        expected = reference[name] if name != "phase" else 10 * (reference[name] + 1)
        assert np.array_equal(expected, result[VENDOR.get(name, name)]), name
    assert set(result["mode"]) == {10, 20, 30, 40}
