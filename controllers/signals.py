"""The typed inputs of the onboard blocks (DESIGN §4): every block has the shape

    block = Block(config)                # a frozen, validated config
    out = block.step(t_s, inputs)        # inputs, outputs: dataclasses of arrays over the agents

with named fields, one call for all N agents. The outputs live beside their blocks
(:class:`controllers.localization.LocalizationOutput`, :class:`controllers.guidance.
GuidanceOutput`, :class:`controllers.avoidance.AvoidanceOutput`, :class:`controllers.direct.
DirectOutput`); the inputs are here, with the beliefs they share.

Swarm-shaped arrays are indexed ``[i, j]``: what agent i believes about agent j; agent i's own
position is ``mean[i, i]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

__all__ = ["Block", "Beliefs", "LocalizationInputs", "GuidanceInputs", "AvoidanceInputs",
           "DirectInputs"]  # fmt: skip

I = TypeVar("I", contravariant=True)  # noqa: E741
O = TypeVar("O", covariant=True)  # noqa: E741


class Block(Protocol[I, O]):
    """The shape of every onboard block: one call for all agents, at time ``t_s``."""

    def step(self, t_s: float, inputs: I) -> O: ...


@dataclass(frozen=True)
class Beliefs:
    """What each agent believes about the swarm: means (N, N, 3), which of them it knows
    (N, N) bool, and their covariances (N, N, 3, 3), None where a block does not need them."""

    mean: np.ndarray
    known: np.ndarray
    cov: np.ndarray | None = None

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, float)
        known = np.asarray(self.known, bool)
        n = len(known)
        if mean.shape != (n, n, 3) or known.shape != (n, n):
            raise ValueError(f"beliefs of {n} agents: mean (N, N, 3) and known (N, N), not "
                             f"{mean.shape} and {known.shape}")  # fmt: skip
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "known", known)
        if self.cov is not None:
            cov = np.asarray(self.cov, float)
            if cov.shape != (n, n, 3, 3):
                raise ValueError(f"cov must have shape {(n, n, 3, 3)}, not {cov.shape}")
            object.__setattr__(self, "cov", cov)

    @property
    def n(self) -> int:
        return len(self.known)

    @property
    def own(self) -> np.ndarray:
        """(N, 3) each agent's own position."""
        return np.einsum("iik->ik", self.mean)

    @classmethod
    def exact(cls, pos: np.ndarray, sigma_m: float = 1e-3) -> Beliefs:
        """Beliefs equal to the positions ``pos`` (N, 3), every agent known, a tiny covariance:
        for running the avoidance without the localization and for tests."""
        pos = np.asarray(pos, float)
        n = len(pos)
        mean = np.broadcast_to(pos, (n, n, 3)).copy()
        cov = np.broadcast_to(sigma_m**2 * np.eye(3), (n, n, 3, 3)).copy()
        return cls(mean, np.ones((n, n), bool), cov)

    @classmethod
    def own_only(cls, pos: np.ndarray, cov: np.ndarray) -> Beliefs:
        """Each agent knows only itself, at ``pos`` (N, 3) with covariance ``cov`` (N, 3, 3)."""
        n = len(pos)
        idx = np.arange(n)
        mean, full = np.zeros((n, n, 3)), np.zeros((n, n, 3, 3))
        mean[idx, idx] = pos
        full[idx, idx] = cov
        return cls(mean, np.eye(n, dtype=bool), full)


@dataclass(frozen=True)
class LocalizationInputs:
    """A step's inputs of the localization.

    commands : (N, 3) the commands applied over the step that just ended;
    phase_before, phase_after : (N,) the agents' phases at its start and end;
    gps (N, 3), gps_valid (N,) bool, compass (N,) rad : this step's fixes;
    rel_pairs (M, 2) int, rel_offset (M, 3) : agent rel_pairs[m, 0] measured p_j - p_i;
    links : (E, 2) int, this step's communication graph.
    """

    commands: np.ndarray
    phase_before: np.ndarray
    phase_after: np.ndarray
    gps: np.ndarray
    gps_valid: np.ndarray
    compass: np.ndarray
    rel_pairs: np.ndarray
    rel_offset: np.ndarray
    links: np.ndarray


@dataclass(frozen=True)
class GuidanceInputs:
    """A step's inputs of the guidance.

    phase : (N,) the agents' own phases (2 = canopy open); beliefs : their beliefs (with the
    covariances, an agent is believed landed when its altitude is below the onboard model's
    ``landed_altitude_m`` + κ σ_z); sink_mps : (N,) each agent's current sink rate, for the
    to-ground horizon (None: the onboard model's open-canopy rate).
    """

    phase: np.ndarray
    beliefs: Beliefs
    sink_mps: np.ndarray | None = None


@dataclass(frozen=True)
class AvoidanceInputs:
    """A step's inputs of the avoidance and low level.

    goals : (N, 2) m, the guidance's goals; heading : (N,) rad, each agent's estimate;
    phase : (N,) the agents' phases; beliefs : with their covariances; wind : (N, 2) m/s each
    agent's estimate of the mean horizontal wind, compensated by the low level (None: still
    air, the report's).
    """

    goals: np.ndarray
    heading: np.ndarray
    phase: np.ndarray
    beliefs: Beliefs
    wind: np.ndarray | None = None


@dataclass(frozen=True)
class DirectInputs:
    """A step's inputs of the direct baseline: pos (N, 3) m and heading (N,) rad, the agents'
    own (estimates, or the truth without localization); goals (N, 2) m, None for the target."""

    pos: np.ndarray
    heading: np.ndarray
    goals: np.ndarray | None = None
    wind: np.ndarray | None = None  # (N, 2) m/s the estimated wind, compensated (None: still)
