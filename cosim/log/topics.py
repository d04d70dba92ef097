"""The flat per-agent and swarm signals of the log, one dataclass each: the dataclass is the
source of the topic's JSON schema (:func:`schema`, titled ``cosim.<ClassName>``) and of the
order of its fields in each message (:func:`names`). A new flat signal is one dataclass here
and one ``write_json_rows`` call in :class:`cosim.log.recording.LogWriter` (README, "Adding a
recorded signal")."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

__all__ = ["schema", "names", "Truth", "GpsFix", "Compass", "Centroid", "Estimate",
           "FusedEstimate", "EstimateError", "CentroidEstimate", "Avoidance", "SwarmMetrics"]

#: JSON-schema types of the annotations a signal may use
_JSON = {"float": "number", "int": "integer", "bool": "boolean", "str": "string"}


def schema(signal: type) -> dict[str, Any]:
    """The JSON schema of a signal's messages: an object with one property per field."""
    props = {}
    for f in fields(signal):
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        if kind not in _JSON:
            raise TypeError(f"{signal.__name__}.{f.name}: a flat signal field is one of "
                            f"{sorted(_JSON)}, not {kind}")  # fmt: skip
        props[f.name] = {"type": _JSON[kind]}
    return {"title": f"cosim.{signal.__name__}", "type": "object", "properties": props}


def names(signal: type) -> tuple[str, ...]:
    """The field names of a signal, in message order (the columns of its rows)."""
    return tuple(f.name for f in fields(signal))


@dataclass(frozen=True)
class Truth:
    """``/chute_XX/truth``: the plant's outputs (m, m/s, rad; phase 0..3)."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    heading: float
    phase: int


@dataclass(frozen=True)
class GpsFix:
    """``/chute_XX/gps``: a GPS fix (m), only on the steps it arrives."""

    x: float
    y: float
    z: float


@dataclass(frozen=True)
class Compass:
    """``/chute_XX/compass``: the heading measurement (rad)."""

    heading: float


@dataclass(frozen=True)
class Centroid:
    """``/swarm/centroid``: the true centroid (m) and its horizontal distance to the target."""

    x: float
    y: float
    z: float
    target_error_m: float


@dataclass(frozen=True)
class Estimate:
    """``/chute_XX/estimate``: the KF/EKF estimate before consensus, its σ, the NIS (-1: none)."""

    x: float
    y: float
    z: float
    heading: float
    sigma_x: float
    sigma_y: float
    sigma_z: float
    gps_nis: float
    compass_nis: float


@dataclass(frozen=True)
class FusedEstimate:
    """``/chute_XX/estimate_fused``: the own position after consensus and its σ (m)."""

    x: float
    y: float
    z: float
    sigma_x: float
    sigma_y: float
    sigma_z: float


@dataclass(frozen=True)
class EstimateError:
    """``/chute_XX/estimate_error``: |estimate − truth| (m)."""

    horizontal: float
    vertical: float
    total: float
    pre_consensus_total: float


@dataclass(frozen=True)
class CentroidEstimate:
    """``/chute_XX/centroid_estimate``: an agent's estimate of the swarm centroid (m)."""

    x: float
    y: float
    z: float
    target_error_m: float


@dataclass(frozen=True)
class Avoidance:
    """``/chute_XX/avoidance``: z_min, weighted centroid, goal (m), emergency, cell area (m²)."""

    z_min: float
    centroid_x: float
    centroid_y: float
    goal_x: float
    goal_y: float
    emergency: int
    cell_area_m2: float


@dataclass(frozen=True)
class SwarmMetrics:
    """``/swarm/metrics``: the running safety figures and the landing errors."""

    landed: int
    min_separation_m: float
    collisions: int
    near_misses: int
    centroid_error_m: float
    rms_to_target_m: float
