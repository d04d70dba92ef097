"""Fixtures for the plant FMU tests: the built FMUs and a small FMPy driver that captures the
FMU's log messages."""

from __future__ import annotations

import shutil
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.logging import addLoggerProxy

from cosim.plant.build import MODELS, ensure_fmu

#: parameters that make a run deterministic and open the canopy at once
QUIET = {"noise_fraction": 0.0, "wind_sigma": 0.0}
OPEN_NOW = {"deploy_time": 0.0, "inflation_s": 0.0}


@pytest.fixture(scope="session")
def fmu_paths() -> dict[str, Path]:
    return {model: ensure_fmu(model) for model in MODELS}


@pytest.fixture(scope="session")
def unzipped(fmu_paths, tmp_path_factory) -> dict[str, tuple[Path, object]]:
    out = {}
    for model, path in fmu_paths.items():
        d = tmp_path_factory.mktemp(model)
        out[model] = (Path(extract(str(path), unzipdir=str(d))), read_model_description(str(path)))
    yield out
    for d, _ in out.values():
        shutil.rmtree(d, ignore_errors=True)


class Chute:
    """One FMU instance driven through FMPy's FMI 2.0 API, with its log messages captured."""

    def __init__(self, unzipdir: Path, md, name: str = "chute", guid: str | None = None):
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        self.fmu = FMU2Slave(
            guid=guid or md.guid,
            unzipDirectory=str(unzipdir),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.time = 0.0

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def log_text(self) -> str:
        return "\n".join(m for _, _, m in self.messages)

    def set(self, **values) -> None:
        for name, value in values.items():
            if self.types[name] == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names) -> list[float]:
        return [
            self.fmu.getInteger([self.vr[n]])[0]
            if self.types[n] == "Integer"
            else self.fmu.getReal([self.vr[n]])[0]
            for n in names
        ]

    def start(self, **params) -> Chute:
        self.fmu.instantiate(callbacks=self._callbacks)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**params)
        self.fmu.exitInitializationMode()
        return self

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=h)
        self.time += h

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except Exception:  # noqa: BLE001 - an instance in the error state cannot terminate
            pass
        self.fmu.freeInstance()


@pytest.fixture
def make_chute(unzipped):
    """make_chute(model, name=..., guid=...) -> Chute, freed at the end of the test."""
    made: list[Chute] = []

    def factory(model: str, name: str = "chute", guid: str | None = None) -> Chute:
        unzipdir, md = unzipped[model]
        chute = Chute(unzipdir, md, name=name, guid=guid)
        made.append(chute)
        return chute

    yield factory
    for chute in made:
        if chute.fmu.component is not None:
            chute.close()


OUTPUTS = (
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "heading",
    "phase",
    "wind_total_x",
    "wind_total_y",
    "wind_total_z",
    "touchdown_time",
)


def run(
    chute: Chute, n_steps: int, h: float, inputs=None, outputs=OUTPUTS
) -> dict[str, np.ndarray]:
    """Step n_steps of h seconds; inputs(k, t) -> dict of inputs applied before step k.
    Returns each output as an array of n_steps + 1 samples (the first one at t = 0)."""
    rows = [chute.get(*outputs)]
    for k in range(n_steps):
        if inputs is not None:
            chute.set(**inputs(k, chute.time))
        chute.step(h)
        rows.append(chute.get(*outputs))
    data = np.array(rows, dtype=float)
    result = {name: data[:, i] for i, name in enumerate(outputs)}
    result["t"] = np.arange(n_steps + 1) * h
    return result
