"""Identifying the onboard model of a third-party plant FMU (``[onboard] identify = true``).

Before the run, one probe instance of the FMU (the run's own plant binding: ``[plant.map]``,
``[plant.phase_values]``, ``[plant.parameters]``) is released high above agent 0's release
point, with no external wind, and flown with fixed commands on a fine step:

1. nothing until the canopy is open and has settled (at most ``OPEN_WITHIN_S``);
2. the slowest forward command for ``HOLD_S``: the minimum forward speed (unicycle kind);
3. the fastest forward command for ``HOLD_S``: the speed bound, the open sink rate, and the
   command response time (the time the speed takes to cover 63 % of the step, a first-order
   lag's time constant);
4. the full brake: the braked sink rate;
5. the full turn: the turn-rate bound (unicycle kind).

Each value is the mean over the last ``AVERAGE_S`` of its segment, so the FMU's own turbulence
and actuator noise average out. The commands asked are far beyond any bound (the plant clips
them, as the contract expects).
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario import Scenario

__all__ = ["identify", "IdentifyError", "replace_wind"]

OPEN_WITHIN_S = 300.0
HOLD_S = 15.0
AVERAGE_S = 5.0
PROBE_STEP_S = 0.1
#: above the release point, so that the probe never reaches the ground
PROBE_HEIGHT_M = 5000.0
FAR = {"speed": 1e3, "turn": 1e2, "brake": 1e3}  # beyond any bound: the plant clips them
NS = 1_000_000_000


class IdentifyError(RuntimeError):
    """The probe could not measure the plant (it never opened, or landed during the probe)."""


def identify(scenario: Scenario, release: np.ndarray, run_index: int = 0) -> dict[str, float]:
    """The onboard model's values as the probe measures them (see the module docstring)."""
    from .adapter import Plant

    start = np.array(release[:1], float)
    start[0, 2] = max(start[0, 2], 0.0) + PROBE_HEIGHT_M
    quiet = scenario.model_copy(update={"wind": replace_wind(scenario)})
    plant = Plant(quiet, start, run_index)
    try:
        return _probe(plant)
    finally:
        plant.close()


def replace_wind(scenario: Scenario):
    """No turbulence from the master's wind field (the FMU's own model stays)."""
    return scenario.wind.model_copy(update={"sigma_mps": 0.0, "mean_mps": [0.0, 0.0, 0.0]})


class _Probe:
    def __init__(self, plant):
        self.plant, self.t_ns, self.h_ns = plant, 0, round(PROBE_STEP_S * NS)
        self.zero_wind = np.zeros((1, 3))
        self.rows: list[np.ndarray] = []

    def fly(self, command: tuple[float, float, float], seconds: float) -> np.ndarray:
        """Hold ``command`` for ``seconds``; the truth rows (k, 8) of those steps."""
        rows = []
        cmd = np.array([command], float)
        for _ in range(round(seconds / PROBE_STEP_S)):
            self.plant.set_inputs(cmd, self.zero_wind)
            self.plant.step(self.t_ns, self.h_ns)
            self.t_ns += self.h_ns
            row = self.plant.truth()[0].copy()
            if row[7] == 3:
                raise IdentifyError("the probe reached the ground during the identification")
            rows.append(row)
        return np.array(rows)


def _tail(rows: np.ndarray) -> np.ndarray:
    return rows[-max(1, round(AVERAGE_S / PROBE_STEP_S)):]


def _speed(rows: np.ndarray) -> np.ndarray:
    return np.hypot(rows[:, 3], rows[:, 4])


def _probe(plant) -> dict[str, float]:
    probe = _Probe(plant)
    unicycle = plant.kind == "unicycle"
    slow = (0.0, 0.0, 0.0)
    fast = (FAR["speed"], 0.0, 0.0)
    waited = 0.0
    settled = 0
    while settled < round(2.0 / PROBE_STEP_S):  # open, and 2 s after
        rows = probe.fly(slow, PROBE_STEP_S)
        waited += PROBE_STEP_S
        settled = settled + 1 if rows[-1, 7] == 2 else 0
        if waited > OPEN_WITHIN_S:
            raise IdentifyError(f"the probe's canopy did not open within {OPEN_WITHIN_S:g} s")
    out: dict[str, float] = {}
    rows = probe.fly(slow, HOLD_S)
    v_slow = float(np.mean(_speed(_tail(rows))))
    if unicycle:
        out["v_min_mps"] = v_slow
    rows = probe.fly(fast, HOLD_S)
    speed = _speed(rows)
    out["v_max_mps"] = v_fast = float(np.mean(_speed(_tail(rows))))
    out["sink_open_mps"] = float(np.mean(-_tail(rows)[:, 5]))
    reached = np.flatnonzero(speed >= v_slow + (1 - math.exp(-1)) * (v_fast - v_slow))
    # the time after which the speed has covered 63 % of the step; the probe's step is its
    # resolution (a plant without lag reads as one step)
    out["response_s"] = float(((reached[0] if len(reached) else len(speed)) + 1) * PROBE_STEP_S)
    rows = probe.fly((FAR["speed"], 0.0, FAR["brake"]), HOLD_S)
    out["sink_min_mps"] = float(np.mean(-_tail(rows)[:, 5]))
    if unicycle:
        rows = probe.fly((FAR["speed"], FAR["turn"], 0.0), HOLD_S)
        heading = np.unwrap(_tail(rows)[:, 6])
        out["omega_max_radps"] = float(abs(heading[-1] - heading[0]) /
                                       (PROBE_STEP_S * (len(heading) - 1)))  # fmt: skip
    return out

