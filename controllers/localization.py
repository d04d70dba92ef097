"""Onboard localization of the swarm (report §III-A, §IV-B, §IV-C): what every agent believes
about itself and the others, one step at a time.

Per step, for every agent i (all agents at once, swarm-shaped arrays ``[i, j]`` = what agent i
believes about agent j):

1. **Self-localization** (:mod:`controllers.selfloc`): KF (linear) / EKF (unicycle) predict with
   the agent's own commands and the sink rate of its phase, GPS and compass updates.
2. **Relative measurements** projected into the world frame: x_ij = x̂_ii + r_ij with covariance
   P_ii + R_rel (the correlation with i's own estimate is ignored, as in the report).
3. **Tracking** of agents known but not measured this step: propagate the previous local
   (pre-consensus) belief with
   the last input, heading, sink rate and wind estimate j shared, grow the covariance by the
   process model
   (actuator noise, wind, heading uncertainty, and a change of j's inputs since it shared them,
   σ = ``track_maneuver`` times their bounds); drop j when its largest σ exceeds
   ``drop_ratio`` times i's own. A dropped agent is unknown: no placeholder position.
4. **Distributed WLS consensus** (:mod:`controllers.consensus`) over the step's graph, scaled so
   that at convergence it is the centralized WLS (the original returned n_c times the
   covariance).
5. **Fusion**: by default the next KF/EKF step starts from the pre-consensus estimate, as the
   report does (a KF cannot take the consensus output, which already contains its own estimate,
   as a new measurement); ``fusion = "covariance-intersection"`` fuses the consensus self
   estimate back into the filter with covariance intersection, which stays consistent whatever
   the unknown correlation (the report's future work).
6. **Centroid estimate**: the inverse-covariance-weighted mean of the agent's post-consensus
   beliefs (§IV-C), its own position when it knows nobody.

No step loops over the agents or the components (issue 16): the filters are stacked, the
tracking, the drop test and the information blocks work on the index arrays of the tracked /
known pairs (what j shared with i is packed in one (N, N, 8) array: one gather and one scatter a
step), and the consensus and the centroid are computed per component from the known
information blocks only (:func:`controllers.consensus.wls_consensus_centroid_blocks`, no dense
N × N × 3 × 3 information arrays). The fixed cost of a step (numpy calls on small arrays, which
dominates up to a few tens of agents) is kept down by building the constants once (identities,
process-noise terms, index masks) and by paths for the common step (every agent open, every
agent updated, no links) with the same arithmetic: the results are those of the general code to
the bit. The per-agent code this replaced is the reference of the equivalence tests
(``tests/controllers/oracle_localization.py``).

Differences from the original code: tracking uses j's shared heading and sink rate (the original
used the agent's own index as j's heading and i's own fall speed), the covariance grows by the
process model instead of an ad hoc ×5, dropped agents become unknown instead of a placeholder at
50·(x_i + 10), and tracking continues from the agent's own pre-consensus beliefs, not from the
consensus output: the original tracked the post-WLS beliefs, so at the next consensus every agent
of a component re-injected the same information as if independent (its n_c-times covariance
partly hid this double counting; with the covariance fixed it would make the estimates
over-confident and biased).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .consensus import wls_consensus_centroid_blocks
from .selfloc import SelfLocalization, SelfLocConfig
from .signals import Beliefs, LocalizationInputs

__all__ = ["LocalizationConfig", "Localization", "LocalizationOutput"]

#: the packed data agent i last received from j (Localization._shared[i, j, ...])
_U, _HEADING, _VZ, _HEADING_VAR, _WIND = slice(0, 3), 3, 4, 5, slice(6, 8)
_SHARED = 8


@dataclass(frozen=True)
class LocalizationConfig:
    """Parameters of the localization of a swarm (validated once)."""

    selfloc: SelfLocConfig
    rel_sigma_m: float = 1.0 / 3.0
    consensus_iterations: int = 0  # 0 = to convergence
    fusion: str = "pre-consensus"  # or "covariance-intersection"
    drop_ratio: float = 3.0  # drop a tracked agent once its σ exceeds this times one's own
    track_maneuver: float = 0.5  # σ of a tracked agent's input change, fraction of the bounds

    def __post_init__(self) -> None:
        if self.fusion not in ("pre-consensus", "covariance-intersection"):
            raise ValueError(
                f"fusion must be pre-consensus or covariance-intersection, not {self.fusion!r}"
            )
        if self.consensus_iterations < 0:
            raise ValueError("consensus_iterations must be >= 0 (0 = to convergence)")
        if self.drop_ratio <= 0 or self.rel_sigma_m < 0 or self.track_maneuver < 0:
            raise ValueError("drop_ratio must be > 0, rel_sigma_m and track_maneuver >= 0")


@dataclass
class LocalizationOutput:
    """The step's beliefs. Shapes: N agents; ``[i, j]`` is agent i's belief about agent j."""

    self_pre: np.ndarray  # (N, 3) KF/EKF position before consensus
    self_pre_cov: np.ndarray  # (N, 3, 3)
    heading: np.ndarray  # (N,) rad, the filter's heading (0 for the linear kind)
    mean_pre: np.ndarray  # (N, N, 3) before consensus (measured or tracked)
    cov_pre: np.ndarray  # (N, N, 3, 3)
    known_pre: np.ndarray  # (N, N) bool
    mean: np.ndarray  # (N, N, 3) after consensus
    cov: np.ndarray  # (N, N, 3, 3)
    known: np.ndarray  # (N, N) bool
    centroid: np.ndarray  # (N, 3) each agent's estimate of the swarm centroid
    centroid_cov: np.ndarray  # (N, 3, 3)
    gps_nis: np.ndarray  # (N,) NaN where no GPS update
    compass_nis: np.ndarray  # (N,)
    #: (N, 2) m/s each agent's estimate of the mean horizontal wind (zeros: not estimated)
    wind: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    wind_cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))  # (N, 2, 2)

    @property
    def self_post(self) -> np.ndarray:
        """(N, 3) each agent's own position after consensus."""
        return np.einsum("iik->ik", self.mean)

    @property
    def beliefs(self) -> Beliefs:
        """The post-consensus beliefs, as the guidance and the avoidance take them."""
        return Beliefs(self.mean, self.known, self.cov)

    @property
    def self_post_cov(self) -> np.ndarray:
        return np.einsum("iikl->ikl", self.cov)


@dataclass
class Localization:
    """The localization block of N agents. :meth:`step` advances every agent by one step."""

    cfg: LocalizationConfig
    x0: np.ndarray  # (N, 3) initial own position estimates
    heading0: np.ndarray  # (N,)
    filters: SelfLocalization = field(init=False)

    def __post_init__(self) -> None:
        self.x0 = np.asarray(self.x0, float)
        n = len(self.x0)
        assert self.x0.shape == (n, 3)
        self.n = n
        self.filters = SelfLocalization(self.cfg.selfloc, self.x0, np.asarray(self.heading0, float))
        self.mean = np.zeros((n, n, 3))
        self.cov = np.zeros((n, n, 3, 3))
        self.known = np.eye(n, dtype=bool)
        idx = np.arange(n)
        self.mean[idx, idx] = self.filters.position
        self.cov[idx, idx] = self.filters.position_cov
        # what agent i last received from j, packed [i, j, k] (one gather / scatter per step;
        # the named views below): input (3), heading, vertical rate (m/s), the variance of
        # the tracked heading of j (rad²), j's wind estimate (2, m/s; 0 once j landed)
        self._shared = np.zeros((n, n, _SHARED))
        self._prev_self = self.filters.position.copy()
        self._off_diagonal = ~np.eye(n, dtype=bool)
        # the constants of the tracking's process model and of the relative measurements
        cfg, maneuver = self.cfg.selfloc, self.cfg.track_maneuver
        dt = cfg.dt
        sigma_v = np.hypot(cfg.noise_fraction, maneuver) * cfg.v_max * dt
        self._sigma_omega2 = (np.hypot(cfg.noise_fraction, maneuver) * cfg.omega_max * dt) ** 2
        sigma_w = cfg.wind_sigma_mps * dt
        self._q_xy0 = sigma_v**2 + sigma_w**2
        sink = cfg.sink
        v_open = np.sqrt(2 * sink.mass * sink.g / (sink.rho * sink.cd_open * sink.area_open))
        sigma_brake = cfg.noise_fraction * v_open * (1 - sink.brake_min_fraction) * dt
        self._q_z = sigma_w**2 + sigma_brake**2
        self._rel_cov = self.cfg.rel_sigma_m**2 * np.eye(3)

    # the packed shared data, by name (views; assigning writes into the pack)
    shared_u = property(lambda self: self._shared[:, :, _U],
                        lambda self, v: self._shared.__setitem__((Ellipsis, _U), v))
    shared_heading = property(lambda self: self._shared[:, :, _HEADING],
                              lambda self, v: self._shared.__setitem__((Ellipsis, _HEADING), v))
    shared_vz = property(lambda self: self._shared[:, :, _VZ],
                         lambda self, v: self._shared.__setitem__((Ellipsis, _VZ), v))
    heading_var = property(lambda self: self._shared[:, :, _HEADING_VAR],
                           lambda self, v: self._shared.__setitem__((Ellipsis, _HEADING_VAR), v))
    shared_wind = property(lambda self: self._shared[:, :, _WIND],
                           lambda self, v: self._shared.__setitem__((Ellipsis, _WIND), v))

    # ---------------------------------------------------------------- tracking

    def _track(self, mask: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Propagate the previous beliefs [i, j] where mask with j's shared data: the new
        means and covariances (N, N, ...), the tracked pairs (i, j) and their covariances."""
        cfg = self.cfg.selfloc
        dt = cfg.dt
        mean = self.mean.copy()
        cov = self.cov.copy()
        i, j = np.nonzero(mask)
        if not len(i):
            return mean, cov, i, j, np.zeros((0, 3, 3))
        shared = self._shared[i, j]  # (k, _SHARED)
        u = shared[:, _U]
        # the inputs j applies may have changed since it shared them: their change is modelled
        # as noise of sigma track_maneuver times the input bounds, on top of the actuator noise
        if cfg.kind == "linear":
            v = u[:, :2]
            speed = np.linalg.norm(v, axis=1)
            v = v * np.minimum(1.0, cfg.v_max / np.maximum(speed, 1e-300))[:, None]
            dxy = v * dt
            q_xy = self._q_xy0 + np.zeros(len(i))
        else:
            speed = np.clip(u[:, 0], 0.0, cfg.v_max)
            omega = np.clip(u[:, 1], -cfg.omega_max, cfg.omega_max)
            theta = shared[:, _HEADING]
            small = np.abs(omega) < 1e-9
            any_small = small.any()
            w = np.where(small, 1.0, omega) if any_small else omega
            c0, s0 = np.cos(theta), np.sin(theta)
            w_dt = theta + w * dt
            s_dt = speed * dt
            s_w = speed / w
            dxy = np.empty((len(i), 2))
            dxy[:, 0] = s_w * (np.sin(w_dt) - s0)
            dxy[:, 1] = -s_w * (np.cos(w_dt) - c0)
            if any_small:  # a straight line
                dxy[small, 0] = (s_dt * c0)[small]
                dxy[small, 1] = (s_dt * s0)[small]
            # j's heading moves on; its uncertainty grows with the turn-rate noise and change
            shared[:, _HEADING] = theta + omega * dt
            shared[:, _HEADING_VAR] += self._sigma_omega2
            self._shared[i, j] = shared
            q_xy = self._q_xy0 + s_dt**2 * shared[:, _HEADING_VAR]
        block_mean = mean[i, j]
        block_cov = cov[i, j]
        block_mean[:, :2] += dxy + shared[:, _WIND] * dt
        block_mean[:, 2] = np.maximum(0.0, block_mean[:, 2] + shared[:, _VZ] * dt)
        block_cov[:, 0, 0] += q_xy
        block_cov[:, 1, 1] += q_xy
        block_cov[:, 2, 2] += self._q_z
        mean[i, j] = block_mean
        cov[i, j] = block_cov
        return mean, cov, i, j, block_cov

    # ---------------------------------------------------------------- one step

    def step(self, t_s: float, inputs: LocalizationInputs) -> LocalizationOutput:
        """Advance every agent by one step, to time ``t_s`` (the inputs: :class:`controllers.
        signals.LocalizationInputs`)."""
        commands, gps, compass = inputs.commands, inputs.gps, inputs.compass
        rel_pairs, rel_offset = inputs.rel_pairs, inputs.rel_offset
        n, cfg = self.n, self.cfg
        f = self.filters
        f.predict(commands, inputs.phase_before, inputs.phase_after)
        f.update(gps, inputs.gps_valid, compass)
        own = f.position
        own_cov = f.position_cov
        vz_own = (own[:, 2] - self._prev_self[:, 2]) / cfg.selfloc.dt
        self._prev_self = own.copy()
        heading = f.heading

        measured = np.zeros((n, n), bool)
        if len(rel_pairs):
            measured[rel_pairs[:, 0], rel_pairs[:, 1]] = True
        # 3. tracking of the known, unmeasured others (from the previous local belief)
        mean, cov, ti, tj, tracked_cov = self._track(self.known & ~measured & self._off_diagonal)
        # drop the tracks that became too uncertain relative to one's own uncertainty
        sigma_own = np.sqrt(own_cov.diagonal(axis1=1, axis2=2).max(axis=1))
        sigma = np.sqrt(tracked_cov.diagonal(axis1=1, axis2=2).max(axis=1))
        known = np.zeros((n, n), bool)
        known[ti, tj] = sigma <= cfg.drop_ratio * sigma_own[ti]
        # 2. relative measurements, projected into the world frame
        if len(rel_pairs):
            i, j = rel_pairs[:, 0], rel_pairs[:, 1]
            mean[i, j] = own[i] + rel_offset
            cov[i, j] = own_cov[i] + self._rel_cov
            known[i, j] = True
            # what j shares with i when they are in contact
            shares = np.empty((n, _SHARED))
            shares[:, _U] = commands
            shares[:, _HEADING] = heading
            shares[:, _VZ] = vz_own
            shares[:, _HEADING_VAR] = f.heading_var
            shares[:, _WIND] = np.where((inputs.phase_after == 3)[:, None], 0.0, f.wind)
            self._shared[i, j] = shares[j]
        # the diagonals (views of the flat arrays): one's own estimate
        mean.reshape(n * n, 3)[:: n + 1] = own
        cov.reshape(n * n, 3, 3)[:: n + 1] = own_cov
        known.reshape(n * n)[:: n + 1] = True
        mean_pre, cov_pre, known_pre = mean, cov, known.copy()

        # 4. distributed WLS consensus in information form (only the known blocks are used)
        kr, kc = np.nonzero(known)
        blocks = np.linalg.inv(cov[kr, kc])
        info_vec = np.einsum("pkl,pl->pk", blocks, mean[kr, kc])
        consensus = wls_consensus_centroid_blocks(blocks, info_vec, known, inputs.links,
                                                  cfg.consensus_iterations)  # fmt: skip
        mean_post, cov_post, known_post = consensus.mean, consensus.cov, consensus.known
        # 5. fusion rule
        if cfg.fusion == "covariance-intersection":
            idx = np.arange(n)
            f.fuse(mean_post[idx, idx], cov_post[idx, idx], np.ones(n, bool))
        # the local beliefs that the next step tracks are the pre-consensus ones: feeding the
        # consensus output back would make every agent of a component re-inject the same
        # information as if it were independent (counted n_c times at the next consensus)
        self.mean, self.cov, self.known = mean_pre, cov_pre, known_pre
        # 6. local estimate of the swarm centroid (with the consensus: once per component at
        # convergence, where its agents hold the same beliefs)
        centroid, centroid_cov = consensus.centroid, consensus.centroid_cov
        return LocalizationOutput(
            self_pre=own, self_pre_cov=own_cov, heading=f.heading, mean_pre=mean_pre,
            cov_pre=cov_pre, known_pre=known_pre, mean=mean_post, cov=cov_post,
            known=known_post, centroid=centroid, centroid_cov=centroid_cov,
            gps_nis=f.gps_nis.copy(), compass_nis=f.compass_nis.copy(), wind=f.wind,
            wind_cov=f.wind_cov,
        )  # fmt: skip
