"""Random streams of a run (DESIGN §7).

One root seed per run. Every stream is a child of it through ``numpy.random.SeedSequence``
spawn keys ``(run index, stream, agent)``, never ``seed + i``, so that a run's numbers do not
depend on how many runs or workers there are.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAMS", "generator", "fmu_seed"]

#: stream identifiers (part of the spawn key; never renumber)
STREAMS = {
    "dispersion": 0,  # initial placement (swarm level)
    "plant": 1,  # seed parameter of each plant FMU instance
    "gps": 2,
    "compass": 3,
    "relative": 4,
    "network": 5,  # link drops (swarm level)
    "controller": 6,  # randomness an onboard block may need (passed in, never global)
    "wind": 7,  # master-side turbulence for plant FMUs without their own wind model
}


def _sequence(
    root_seed: int, run_index: int, stream: str, agent: int | None
) -> np.random.SeedSequence:
    key = (run_index, STREAMS[stream]) if agent is None else (run_index, STREAMS[stream], agent)
    return np.random.SeedSequence(entropy=root_seed, spawn_key=key)


def generator(
    root_seed: int, run_index: int, stream: str, agent: int | None = None
) -> np.random.Generator:
    """The Generator of one stream (of one agent, or swarm level when agent is None)."""
    return np.random.Generator(np.random.PCG64(_sequence(root_seed, run_index, stream, agent)))


def fmu_seed(root_seed: int, run_index: int, agent: int) -> int:
    """The ``seed`` parameter (a non-negative int32) of agent's plant FMU instance."""
    return int(_sequence(root_seed, run_index, "plant", agent).generate_state(1)[0] & 0x7FFFFFFF)
