"""The run's figures, beside the safety monitor: the localization errors accumulated over the
run, the metrics of a run (``--metrics``), and the texts of the events a step shows on
``/events``."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..plant.contract import LANDED, PHASE, PHASES, POS
from .landing import landing_errors
from .safety import SafetyMonitor

__all__ = ["LocalizationErrors", "run_metrics", "event_texts"]

NS = 1_000_000_000
OPEN = PHASES.index("open")


class LocalizationErrors:
    """Running sums of the squared localization errors: of each agent's own position while its
    canopy is open, and of every belief about another agent."""

    def __init__(self, n: int, mean_wind: np.ndarray | None = None):
        """mean_wind : (2,) m/s the [wind] mean the onboard wind estimates are held against
        (None: the wind is not estimated)."""
        self.n = n
        self.self_sq = self.others_sq = self.wind_sq = 0.0
        self.self_count = self.others_count = self.wind_count = 0
        self.mean_wind = None if mean_wind is None else np.asarray(mean_wind, float)[:2]

    def add(self, out: Any, truth: np.ndarray) -> None:
        """out : a LocalizationOutput (self_post, known, mean); truth : (N, 8)."""
        pos = truth[:, POS]
        open_ = truth[:, PHASE] == OPEN
        self.self_sq += float(np.sum((out.self_post - pos)[open_] ** 2))
        self.self_count += int(open_.sum())
        if self.mean_wind is not None and len(out.wind) == self.n:
            self.wind_sq += float(np.sum((out.wind - self.mean_wind)[open_] ** 2))
            self.wind_count += int(open_.sum())
        i, j = np.nonzero(out.known & ~np.eye(self.n, dtype=bool))
        if len(i):
            self.others_sq += float(np.sum((out.mean[i, j] - pos[j]) ** 2))
            self.others_count += len(i)

    def rmse(self) -> tuple[float | None, float | None]:
        """(self_loc_rmse_m, others_loc_rmse_m); None where nothing was accumulated."""
        own = float(np.sqrt(self.self_sq / self.self_count)) if self.self_count else None
        others = (float(np.sqrt(self.others_sq / self.others_count)) if self.others_count
                  else None)  # fmt: skip
        return own, others

    def wind_rmse(self) -> float | None:
        """RMS of |ŵ − mean wind| (m/s) over the open-canopy agent-steps; None if not estimated."""
        return float(np.sqrt(self.wind_sq / self.wind_count)) if self.wind_count else None


def run_metrics(truth: np.ndarray, target_xy: np.ndarray, safety: SafetyMonitor,
                errors: LocalizationErrors, *, steps: int, t_ns: int, wall_s: float, seed: int,
                run_index: int) -> dict[str, Any]:  # fmt: skip
    """The metrics of a run (the README's ``--metrics`` keys)."""
    landed = truth[:, PHASE] == LANDED
    centroid_error, rms = landing_errors(truth[:, :2], landed, target_xy)
    own, others = errors.rmse()
    min_sep = float(safety.min_separation_m) if np.isfinite(safety.min_separation_m) else None
    return {
        "agents": len(truth), "landed": int(landed.sum()), "steps": steps, "sim_s": t_ns / NS,
        "wall_s": wall_s, "centroid_error_m": centroid_error, "rms_to_target_m": rms,
        "min_separation_m": min_sep, "collisions": safety.collisions,
        "near_misses": safety.near_misses, "self_loc_rmse_m": own, "others_loc_rmse_m": others,
        "wind_error_mps": errors.wind_rmse(), "seed": seed, "run_index": run_index,
    }  # fmt: skip


#: what /events says of a phase change
PHASE_TEXTS = {0: "free fall", 1: "canopy opening", 2: "canopy open", 3: "landed"}
EVENT_TEXTS = {"gps_outage": "GPS lost", "link_loss": "links lost", "gust": "gust"}


def event_texts(phase: np.ndarray, before: np.ndarray | None, starting: list, ending: list
                ) -> list[tuple[str, str, int | None]]:  # fmt: skip
    """The (level, text, agent) of a step's events: phase changes, scheduled events starting
    and GPS coming back (``starting`` / ``ending``: (kind, agents) of Events)."""
    from ..log.scene import agent_name

    n = len(phase)
    log: list[tuple[str, str, int | None]] = []
    if before is not None:
        for i in np.flatnonzero(phase != before):
            log.append(("INFO", f"{agent_name(int(i), n)}: "
                                f"{PHASE_TEXTS.get(phase[i], phase[i])}", int(i)))  # fmt: skip
    for kind, agents in starting:
        log += [("WARNING", f"{agent_name(int(i), n)}: {EVENT_TEXTS[kind]}", int(i))
                for i in agents]  # fmt: skip
    for kind, agents in ending:
        if kind == "gps_outage":
            log += [("INFO", f"{agent_name(int(i), n)}: GPS back", int(i)) for i in agents]
    return log
