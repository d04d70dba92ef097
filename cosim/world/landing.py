"""The landing figures of a swarm (report §V-E, Table I): how far its centroid and its agents are
from the target.

- ``centroid_error_m``: horizontal distance from the target to the mean position of the agents
  on the ground (of all agents while none has landed);
- ``rms_to_target_m``: root mean square of every agent's horizontal distance to the target.

One definition, used by the run's metrics and by the log's ``/swarm/metrics`` topic.
"""

from __future__ import annotations

import numpy as np

__all__ = ["landing_errors"]


def landing_errors(xy: np.ndarray, landed: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(centroid_error_m, rms_to_target_m) of positions ``xy`` (N, 2), ``landed`` (N,) bool."""
    group = xy[landed] if landed.any() else xy
    centroid = group.mean(axis=0)
    rms = np.sqrt(np.mean(np.sum((xy - target) ** 2, axis=1)))
    return float(np.linalg.norm(centroid - target)), float(rms)
