"""Baseline guidance ``"direct"`` without avoidance: every agent steers straight toward the
target (or the goal a guidance mode gives it) from the position it is given (its estimate, or
the truth when localization is off). It made the loop fly before the report's chain existed
and stays for comparisons
(``[avoidance] enabled = false``); with avoidance on, the target is the goal of the cells.

Linear kind, report eq. (7) with the target as goal, speed bounded by its norm:
    u = k_p (target - p_xy),  u <- u min(1, v_max / |u|)
Unicycle kind, report eq. (10) with the target as goal and k_ω = ω_max / π (eq. 23):
    v = k_v max(0, h·d),  ω = k_ω atan2(n·d, h·d),  d = target - p_xy,
    h = (cos θ, sin θ), n = (-sin θ, cos θ); v clipped to [0, v_max]
Landing brake (report §IV-A.4): below ``brake_altitude_m`` the sink rate is braked to its
minimum, ``brake = sink_open - sink_min``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import OnboardModel, of_kind
from .signals import DirectInputs

__all__ = ["DirectGuidance", "DirectOutput"]


@dataclass(frozen=True)
class DirectOutput:
    """The step's commands (N, 3)."""

    commands: np.ndarray


@dataclass(frozen=True)
class DirectGuidance:
    """Factory-validated parameters; :meth:`step` is pure."""

    kind: str
    target_xy: tuple[float, float]
    k_p: float = 1.0
    k_v: float = 1.0
    brake_altitude_m: float = 100.0
    dt: float = 1.0  # the step, s (how far one step of wind carries the agent)
    #: the onboard model (command bounds, sink rates); default the report's, of this kind
    model: OnboardModel | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "unicycle"):
            raise ValueError(f"kind must be linear or unicycle, not {self.kind!r}")
        object.__setattr__(self, "model", of_kind(self.model, self.kind, "DirectGuidance"))
        if min(self.k_p, self.k_v) <= 0:
            raise ValueError("k_p and k_v must be > 0")

    def step(self, t_s: float, inputs: DirectInputs) -> DirectOutput:
        """Commands for the next step: (vx_cmd, vy_cmd, brake_cmd) or (v_cmd, omega_cmd,
        brake_cmd), toward ``inputs.goals`` (default the target)."""
        pos, heading, goals = inputs.pos, inputs.heading, inputs.goals
        wind = None if inputs.wind is None else np.asarray(inputs.wind, float)
        m = self.model
        pos = np.asarray(pos, float)
        assert pos.ndim == 2 and pos.shape[1] == 3, pos.shape
        goal = np.asarray(self.target_xy if goals is None else goals, float)
        d = goal - pos[:, :2]
        out = np.zeros((len(pos), 3))
        if self.kind == "linear":
            u = self.k_p * d if wind is None else self.k_p * d - wind  # ground: u + w
            speed = np.linalg.norm(u, axis=1)
            scale = np.minimum(1.0, m.v_max_mps / np.maximum(speed, 1e-300))
            out[:, :2] = u * scale[:, None]
        else:
            if wind is not None:  # aim upwind of the goal by one step of wind
                d = d - wind * self.dt
            h = np.stack([np.cos(heading), np.sin(heading)], axis=1)
            along = np.einsum("ij,ij->i", h, d)
            across = h[:, 0] * d[:, 1] - h[:, 1] * d[:, 0]
            out[:, 0] = np.clip(self.k_v * np.maximum(0.0, along), 0.0, m.v_max_mps)
            out[:, 1] = m.omega_max_radps / np.pi * np.arctan2(across, along)
        out[:, 2] = np.where(pos[:, 2] < self.brake_altitude_m,
                             m.brake_max_mps, 0.0)  # fmt: skip
        return DirectOutput(out)
