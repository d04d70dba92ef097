"""Onboard self-localization of N parachutes: a KF (linear kind) or EKF (unicycle kind) per
agent, driven by the agent's own commands, its phase, GPS fixes and a compass
(report §III-A, §IV-B; models §II-A, §II-B; code notes §2.2, §2.3). The filters of all agents
are batched (stacked arrays, no loop over the agents) with filterpy's equations; one filterpy
filter per agent (``tests/controllers/oracle_selfloc.py``) is the reference of the tests. The
step in which every agent is open at both ends or landed before it (the common one) skips the
masks of the other phases and the duration terms, which are then exactly zero (F's wind carry
and Q's constant part are built once), and the three commands' clipped-normal moments are one
pass: the same arithmetic, to the bit.

State and shapes
----------------
Every agent i has the state ``x = [x, y, z, θ]`` (m, m, m, rad; x east, y north, z up = height
above ground, θ the heading from +x counter-clockwise, wrapped to [-π, π)) and its covariance
``P`` (4×4); with ``estimate_wind``, two wind states follow ("Wind" below). For the linear
kind θ and its row and column of P are inert (always 0). The block's
arrays are swarm-shaped: ``x (N, 4)``, ``P (N, 4, 4)``, ``position (N, 3)``,
``position_cov (N, 3, 3)``, ``heading (N,)``, commands ``(N, 3)``, phases ``(N,)`` int with the
plant contract's codes 0 free fall, 1 opening, 2 open, 3 landed (DESIGN §3).

Prediction over one communication step dt (the commands u of the step, the phases before/after)
-------------------------------------------------------------------------------------------
The plant adds actuator noise with σ = noise_fraction · bound, drawn once per step, and then
saturates; the filter uses the mean and variance of that saturated noisy command:

* linear: ``u = sat(u_cmd + σ_v n)``, ``sat`` bounding the speed by its norm to v_max; mean and
  2×2 covariance by a 7×7 Gauss–Hermite quadrature (exactly ``u_cmd``, ``σ_v² I`` away from the
  bound);
* unicycle: ``v = clip(v_cmd + σ_v n, 0, v_max)``, ``ω = clip(ω_cmd + σ_ω n, ±ω_max)``, closed
  form moments of the clipped normal;
* brake (both kinds): ``b = clip(b_cmd + σ_b n, 0, b_max)``, ``b_max = (1 - f_min) v_open``.

The horizontal commands act, as in the plant, only while the canopy is open: over the whole
step when the agent was open (phase 2) at its start; not at all when it was not open at its
end; for a step in which it opened, from the instant the onboard inflation clock gives (none
for an opening on the communication point, i.e. the rule "open at the start of the step"); in
a touchdown step until touchdown. That duration is ``τ = d·dt`` with the fraction d; its
uncertainty ``Var d`` (the two deployment hypotheses of :class:`SinkModel`, and the touchdown
fraction below) adds ``(|u| dt)² Var d`` per horizontal axis (and ``(ω dt)² Var d`` to θ).

Horizontal model, wind ``w ~ N(0, σ_w² I3)`` white and held over the step (displacement w dt):

* linear (KF):   ``x⁺ = x + u_x τ + w_x dt``, ``y⁺ = y + u_y τ + w_y dt``;
  ``F = I``, ``Q_xy = Cov(u) τ² + σ_w² dt² I2``;
* unicycle (EKF), the exact arc of the plant's continuous path (not an Euler step: over 1 s at
  0.5 rad/s an Euler step is off by metres). With ``β = ω τ`` and ``k = sin(β/2) / (β/2)``::

      Δx = v/ω (sin(θ + β) − sin θ) = v τ k cos(θ + β/2)
      Δy = −v/ω (cos(θ + β) − cos θ) = v τ k sin(θ + β/2)       (ω → 0: v τ (cos θ, sin θ))
      θ⁺ = wrap(θ + β)

  ``F = ∂f/∂x`` (``∂Δx/∂θ = −Δy``, ``∂Δy/∂θ = Δx``) and ``G = ∂(Δx, Δy, Δθ)/∂(v, ω)`` evaluated
  at the prior (the last posterior) heading, ``Q = G diag(Var v, Var ω) Gᵀ + σ_w² dt²`` on x, y.

Vertical model (:class:`SinkModel`), both kinds: the onboard copy integrates the same drag ODE as
the plant, ``m dv/dt = −m g − ½ ρ CdA(t) v|v|``, ``Δz = ∫ v dt + w_z dt`` (in closed form, the
tanh/coth solution of :func:`constant_drag_fall`, where the drag area is constant over the step;
RK4 with ``substeps`` per step where it changes inside it: inflation), with the drag area of
the phase the agent was in at the start of the step (closed; linear rise over ``inflation_s``
from the deployment; open with the brake, ``CdA = 2 m g / (ρ (v_open − b)²)``) and its own air
velocity, starting from rest. A deployment seen at the end of a step starts the inflation clock
there, unless its time is known onboard (``SinkParams.deploy_time``, the plant's scheduled
rule), which places the switch exactly. The z variance is
``σ_w² dt² + (∂Δz/∂b)² Var b + var_phase`` (``var_phase``: see :class:`SinkModel`).

Touchdown step (phase → 3): the agent knows it is on the ground, so ``z = 0`` (variance
1e-6 m²); the motion lasted the fraction ``d = z_prior / |Δz|`` of the step, ``Var d`` from
P_zz. Landed agents (phase 3 at the start of the step) do not move: x and P are unchanged.

Updates
-------
* GPS, where a fix is valid: ``z = p + v``, ``v ~ N(0, σ_gps² I3)``, ``H = [I3 0]``.
* Compass (unicycle kind), every step where the reading is finite, as its own scalar
  measurement: ``z_c = θ + v_c``, ``H = [0 0 0 1]``, innovation wrapped to [-π, π).
Textbook names: innovation ``y``, its covariance ``S``, gain ``K`` (filterpy, Joseph form), and
``NIS = yᵀ S⁻¹ y`` (3 dof for the GPS, 1 for the compass; NaN where no update this step).

Fusion (``localization.fusion = "covariance-intersection"``): covariance intersection of the
filter's position ``(p, A)`` with an external estimate ``(m, C)``,
``P_f⁻¹ = ω A⁻¹ + (1 − ω) C⁻¹``, ``p_f = P_f (ω A⁻¹ p + (1 − ω) C⁻¹ m)``, with ω ∈ [0, 1]
minimising ``tr P_f`` (vectorized golden-section search on the convex trace). The heading follows
by Gaussian conditioning on the position, ``θ_f = θ + G (p_f − p)``, ``G = P_θp A⁻¹``, which
stays consistent because the external estimate carries no heading information.

Differences from the original code (code notes §2.3, §4 bugs 6 and 8)
--------------------------------------------------------------------
* The prediction uses the drag dynamics of the phase at the start of the step. The original
  predicted with the open-canopy rate −4.87 m/s on the step in which the canopy opened while the
  dynamics still fell at free-fall speed: the ≈ 50 m z spike of the report's Fig. 3. Here the
  inflation clock starts when the phase change is observed (or at the known deployment time),
  and the covariance of the steps after a change carries the uncertainty of the moment of the
  change inside the step.
* The compass is its own measurement, every step; the original stacked it on the GPS, so the
  heading was only corrected when a fix arrived.
* The heading is wrapped to [-π, π) after every predict and update (never in the original).
* The EKF Jacobians are evaluated at the prior heading (the original used the predicted one).
* The unicycle prediction is the exact arc, not an Euler step; the process noise includes the
  turn-rate noise through the input Jacobian, the wind and the brake noise through the drag model.
* Commands are saturated like the plant's noisy commands (in expectation); the original
  predicted with the nominal, unsaturated input and the vertical rate as a known constant.
* No heading process noise of its own (the original's L_compass): the plant's heading moves
  only by the noisy turn rate.
* The estimated z is not clamped at 0 (a clamp biases the estimate); the landing sensor
  (phase 3) gives z = 0 instead.

Wind (``estimate_wind``; not in the report, which assumes still air on average)
-------------------------------------------------------------------------------
Two more states, the mean horizontal wind ``w̄ = [w_x, w_y]`` (m/s), a random walk of σ
``wind_walk_mps`` per √s with the prior σ ``wind0_sigma_mps`` per axis. It carries the agent
over the airborne part of the step, ``x⁺ = x + Δ(u) + w̄ dt end`` (F[x, w_x] = F[y, w_y] = dt end;
landed agents: no motion, the wind states held), and the GPS residuals estimate it; the white
turbulence σ_w stays in Q as above. The state is then ``[x, y, z, θ, w_x, w_y]`` (6); without
it, the report's 4. Covariance intersection conditions θ and the wind states on the fused
position alike. The estimate is shared with the neighbours (their tracks drift with it,
:mod:`controllers.localization`) and compensated by the low level
(:mod:`controllers.avoidance`). The scenario turns it on by default
(``[localization] estimate_wind``); the block's default is the report's filter.

Limits: the turbulence is assumed white over the steps (``wind_tau = 0``); a correlated
turbulence (Gauss–Markov, tau > 0) is only partly followed by the random-walk wind states. The
onboard SinkParams must match the plant's parameters (the master builds them from the plant
parameters by name).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy
import scipy.linalg
from scipy.special import ndtr

from .model import ModelNames, OnboardModel, SinkParams, of_kind

__all__ = [
    "PHASE_FREE_FALL",
    "PHASE_OPENING",
    "PHASE_OPEN",
    "PHASE_LANDED",
    "SinkParams",
    "SinkModel",
    "constant_drag_fall",
    "SelfLocConfig",
    "SelfLocalization",
    "Arc",
    "unicycle_arc",
    "wrap_angle",
    "clipped_normal_moments",
    "norm_saturated_moments",
]

PHASE_FREE_FALL, PHASE_OPENING, PHASE_OPEN, PHASE_LANDED = 0, 1, 2, 3

#: state layout of every agent's filter (the wind states only with ``estimate_wind``)
IX, IY, IZ, ITHETA, IWX, IWY = 0, 1, 2, 3, 4, 5
POS = slice(0, 3)
WIND = slice(4, 6)
N_STATE = 4  # without the wind

#: variance (m²) of z once the agent reports ground contact (the plant clamps z to 0)
LANDED_Z_VAR = 1e-6


# ---------------------------------------------------------------------------------------------
# small helpers


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to [-π, π) (rad)."""
    w = np.mod(np.asarray(a, float) + np.pi, 2 * np.pi) - np.pi
    return np.where(w >= np.pi, -np.pi, w)  # the modulo can round up to 2π


_SQRT_2PI = np.sqrt(2 * np.pi)


def clipped_normal_moments(mu: np.ndarray, sigma: np.ndarray | float,
                           lo: np.ndarray | float, hi: np.ndarray | float
                           ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Mean and variance of ``clip(mu + sigma n, lo, hi)``, ``n ~ N(0, 1)`` (closed form).

    mu : (...) ; sigma >= 0 scalar or (...); lo < hi finite, scalars or broadcasting with mu
    (e.g. one bound per column). With sigma = 0: (clip(mu), 0).
    """
    mu = np.asarray(mu, float)
    sigma = np.broadcast_to(np.asarray(sigma, float), mu.shape)
    pos = sigma > 0
    if pos.all():  # no subsetting
        m, s, lo_p, hi_p = mu, sigma, lo, hi
    elif not pos.any():
        return np.clip(mu, lo, hi), np.zeros_like(mu)
    else:
        m, s = mu[pos], sigma[pos]
        lo_p, hi_p = (np.broadcast_to(np.asarray(b, float), mu.shape)[pos] for b in (lo, hi))
    lohi = np.array(np.broadcast_arrays(np.asarray(lo_p, float), np.asarray(hi_p, float)))
    mean, var = _clipped_moments(m, s, lohi.reshape((2,) + (1,) * (m.ndim + 1 - lohi.ndim)
                                                    + lohi.shape[1:]))  # fmt: skip
    if pos.all():
        return mean, var
    out_mean = np.clip(mu, lo, hi)
    out_var = np.zeros_like(mu)
    out_mean[pos] = mean
    out_var[pos] = var
    return out_mean, out_var


def _clipped_moments(m: np.ndarray, s: np.ndarray, lohi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`clipped_normal_moments` where every s > 0, the bounds ``lohi = [lo, hi]``
    stacked on a first axis (and broadcasting with m)."""
    # both tails at once: [a, b] = ([lo, hi] - m) / s, their Φ and φ
    ab = (lohi - m) / s
    pab = ndtr(ab)
    fab = np.exp(-0.5 * ab * ab) / _SQRT_2PI
    (lo, hi), (a, b), (pa, pb), (fa, fb) = lohi, ab, pab, fab
    inside = pb - pa
    above = 1 - pb
    df = fa - fb
    mean = lo * pa + hi * above + m * inside + s * df
    # E[(m + s z)^2 ; a < z < b] with ∫ z² φ = [Φ − z φ]
    second = (lo * lo * pa + hi * hi * above + m * m * inside + 2 * m * s * df
              + s * s * (inside + a * fa - b * fb))  # fmt: skip
    return mean, np.maximum(second - mean * mean, 0.0)


_GH_NODES, _GH_WEIGHTS = np.polynomial.hermite_e.hermegauss(7)
_GH_WEIGHTS = _GH_WEIGHTS / _GH_WEIGHTS.sum()
_GH2 = np.stack(np.meshgrid(_GH_NODES, _GH_NODES, indexing="ij"), axis=-1).reshape(-1, 2)
_GH2_W = np.outer(_GH_WEIGHTS, _GH_WEIGHTS).reshape(-1)


def norm_saturated_moments(u: np.ndarray, sigma: float, v_max: float
                           ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Mean (N, 2) and covariance (N, 2, 2) of ``sat(u + sigma n)``, ``n ~ N(0, I2)``, where
    ``sat`` bounds the speed by its norm to v_max (the linear plant's saturation).

    Exact (u, sigma² I) when the 5-sigma disc stays inside the bound; otherwise a 7×7
    Gauss–Hermite quadrature.
    """
    u = np.asarray(u, float)
    mean = u * np.minimum(1.0, v_max / np.maximum(np.linalg.norm(u, axis=1), 1e-300))[:, None]
    cov = np.zeros((len(u), 2, 2))
    if sigma <= 0:
        return mean, cov
    cov[:] = sigma**2 * np.eye(2)
    near = np.linalg.norm(u, axis=1) + 5 * sigma > v_max
    if np.any(near):
        pts = u[near][:, None, :] + sigma * _GH2[None]  # (M, 49, 2)
        speed = np.linalg.norm(pts, axis=2, keepdims=True)
        pts = pts * np.minimum(1.0, v_max / np.maximum(speed, 1e-300))
        m = np.einsum("q,mqk->mk", _GH2_W, pts)
        d = pts - m[:, None, :]
        mean[near] = m
        cov[near] = np.einsum("q,mqk,mql->mkl", _GH2_W, d, d)
    return mean, cov


class Arc(NamedTuple):
    """Exact unicycle displacement over dt and its partial derivatives (all arrays alike)."""

    dx: np.ndarray  # m
    dy: np.ndarray  # m
    dx_dtheta: np.ndarray  # m/rad
    dy_dtheta: np.ndarray
    dx_dv: np.ndarray  # s
    dy_dv: np.ndarray
    dx_domega: np.ndarray  # m s/rad
    dy_domega: np.ndarray


def unicycle_arc(theta: np.ndarray, v: np.ndarray, omega: np.ndarray,
                 dt: float | np.ndarray) -> Arc:  # fmt: skip
    """Exact displacement of ``dx/dt = v cos θ, dy/dt = v sin θ, dθ/dt = ω`` over dt at constant
    v (m/s) and ω (rad/s), from heading θ (rad), and its Jacobians; smooth through ω = 0.
    All arguments broadcast (dt in s may be per agent).

    ``Δx = v dt k cos(θ + β/2)``, ``Δy = v dt k sin(θ + β/2)``, ``β = ω dt``,
    ``k = sin(β/2)/(β/2)`` (= v/ω (sin(θ+β) − sin θ), −v/ω (cos(θ+β) − cos θ)).
    """
    theta, v, omega, dt = np.broadcast_arrays(
        *(np.asarray(a, float) for a in (theta, v, omega, dt))
    )
    half = 0.5 * omega * dt
    k = np.sinc(half / np.pi)  # sin(half)/half
    small = np.abs(half) < 1e-4
    safe = np.where(small, 1.0, half)
    # dk/dhalf = (half cos half − sin half) / half², series −half/3 + half³/30 near 0
    dk = np.where(small, -half / 3 + half**3 / 30, (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    c, s = np.cos(theta + half), np.sin(theta + half)
    dx = v * dt * k * c
    dy = v * dt * k * s
    return Arc(
        dx=dx, dy=dy, dx_dtheta=-dy, dy_dtheta=dx, dx_dv=dt * k * c, dy_dv=dt * k * s,
        dx_domega=0.5 * v * dt * dt * (dk * c - k * s),
        dy_domega=0.5 * v * dt * dt * (dk * s + k * c),
    )  # fmt: skip


_EPS = np.finfo(float).eps


def _arc(theta: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: np.ndarray) -> Arc:
    """:func:`unicycle_arc` of arrays of one shape (no broadcasting), with np.sinc inlined
    (its arithmetic: sin(π x) / (π x), eps where π x = 0)."""
    half = 0.5 * omega * dt
    y = np.pi * (half / np.pi)
    y = np.where(y, y, _EPS)
    k = np.sin(y) / y  # sin(half)/half
    small = np.abs(half) < 1e-4
    # dk/dhalf = (half cos half − sin half) / half², series −half/3 + half³/30 near 0
    if small.any():
        safe = np.where(small, 1.0, half)
        dk = np.where(small, -half / 3 + half**3 / 30,
                      (safe * np.cos(safe) - np.sin(safe)) / safe**2)  # fmt: skip
    else:
        dk = (half * np.cos(half) - np.sin(half)) / half**2
    mid = theta + half
    c, s = np.cos(mid), np.sin(mid)
    vdk = v * dt * k
    dx = vdk * c
    dy = vdk * s
    dtk = dt * k
    w = 0.5 * v * dt * dt
    kc, ks = k * c, k * s
    return Arc(
        dx=dx, dy=dy, dx_dtheta=-dy, dy_dtheta=dx, dx_dv=dtk * c, dy_dv=dtk * s,
        dx_domega=w * (dk * c - ks), dy_domega=w * (dk * s + kc),
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# vertical model


def constant_drag_fall(vz0: np.ndarray, k: np.ndarray | float, g: float, t: float
                       ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Closed-form fall over t seconds with a constant drag coefficient.

    Solves ``dv/dt = −g − k v|v|`` (v the vertical air velocity, m/s, negative down;
    ``k = ρ CdA / (2 m)``, 1/m) from ``v(0) = vz0 <= 0`` (falling or at rest: the speed
    ``u = −v`` stays >= 0, where the ODE is the Riccati ``du/dt = g − k u²``). With the terminal
    speed ``v_t = sqrt(g / k)``, ``τ = g t / v_t`` and ``w = u0 / v_t``:

    * ``w < 1``: ``u = v_t tanh(a + τ)``, ``a = atanh w``, fall ``s = v_t²/g ln(cosh(a + τ) /
      cosh a)``;
    * ``w > 1``: ``u = v_t coth(b + τ)``, ``b = acoth w``, ``s = v_t²/g ln(sinh(b + τ) / sinh b)``;
    * ``w = 1``: ``u = v_t``, ``s = v_t t``.

    All three are, with ``E = exp(−2τ)`` (no overflow: E <= 1, and no atanh of w near 1),

        u = v_t (1 − 2 (1 − w) E / ((1 + w) + (1 − w) E))
        s = v_t²/g (τ + log1p(−(1 − E)(1 − w) / 2))

    (``cosh(a + τ)/cosh a = e^τ (1 + r E)/(1 + r)`` with ``r = e^{−2a} = (1 − w)/(1 + w)``, and
    the same with ``r = −e^{−2b}`` for sinh). Returns ``(v(t), Δz = −s)`` (m/s, m).
    """
    if np.any(np.asarray(vz0, float) > 0):
        raise ValueError("constant_drag_fall needs vz0 <= 0 (falling or at rest)")
    return _drag_fall(vz0, k, g, t)


def _drag_fall(vz0: np.ndarray, k: np.ndarray | float, g: float, t: float
               ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`constant_drag_fall` without the check of vz0."""
    u0 = -np.asarray(vz0, float)
    v_t = np.sqrt(g / np.asarray(k, float))
    w = u0 / v_t
    tau = g * t / v_t
    m2tau = -2.0 * tau
    e = np.exp(m2tau)
    one_minus_w = 1.0 - w
    u = v_t * (1.0 - 2.0 * one_minus_w * e / ((1.0 + w) + one_minus_w * e))
    s = v_t * v_t / g * (tau + np.log1p(np.expm1(m2tau) * one_minus_w / 2.0))
    return -u, -s


#: lanes of the sink model: the nominal hypothesis (a phase change happened at the end of the
#: step in which it was observed), the early hypothesis (at its start), and the nominal one run
#: with a slightly different brake (for the brake sensitivity)
LATE, EARLY, BRAKED = 0, 1, 2
_N_LANES = 3
_BRAKE_STEP = 1e-3  # m/s
_FLOAT_MAX = np.finfo(float).max


class SinkModel:
    """Per agent vertical velocity relative to the air, integrated onboard (all agents at once).

    Each agent's air velocity ``vz`` (m/s) follows the plant's drag ODE with the drag area of
    its phase, and a clock ``age`` (s since deployment; NaN or negative = canopy closed) drives
    the linear inflation. The plant reports the phase only at communication points, so a
    deployment seen at the end of a step happened somewhere inside it:

    * when the deployment time is known onboard (``SinkParams.deploy_time`` >= 0, the plant's
      scheduled rule) and falls inside the step, the step is integrated with the switch at
      that instant: no extra variance;
    * otherwise two hypotheses ("lanes") bracket the truth, each with its own ``vz`` and
      ``age``. LATE, the prediction: the change happened at the end of the step, so the step
      is integrated with the phase at its start (exact for a deployment on a communication
      point, like the report's opening at t = 7 s) and the inflation clock starts at its end.
      EARLY: the change happened at the start of the step. The fall is monotone in the
      deployment time, so the truth lies between the lanes; with the switching time uniform in
      the step the LATE error is about uniform on [0, Δ], ``Δ = Δz_early − Δz_late``, and its
      mean square ``var = Δ² / 3`` is the extra z variance returned, for the step of the change
      and the following ones until the lanes agree again (a few seconds after inflation).
      Δ²/3 rather than Δ²/12 (the spread about the midpoint) keeps the on-grid case unbiased
      and covers the bias of an off-grid one.

    A third lane integrates LATE with the brake shifted by 1e-3 m/s, for ``dz_dbrake``
    (∂Δz/∂b, s), which includes the carry-over of earlier brake changes through ``vz``.

    Phases: 0 closed canopy; 1 drag area rising linearly from ``cda_closed`` to
    ``cd_open · area_open`` over ``inflation_s`` (onboard clock); 2 open with the brake,
    ``CdA = 2 m g / (ρ max(v_open − b, f_min v_open)²)``; 3 landed: ``dz = 0``. The phase the
    plant reports overrides the clock (2 = fully inflated, 0 = not deployed). Like the plant,
    whether the canopy is open is decided at the start of each RK4 substep.

    Lanes with a constant drag area over the step (closed all of it, open from its start, or
    landed) and a falling or resting air velocity use the exact :func:`constant_drag_fall`;
    the others (inflating, a deployment at a known instant inside the step, an upward air
    velocity) the RK4 substeps. A step in which every agent is open or landed at both ends (the
    common one) skips the masks of the other phases (the same arithmetic).

    Parameters
    ----------
    params : the vertical model
    n : number of agents
    vz0 : (n,) initial air velocity (m/s, negative down); default 0 (released from rest)
    t0 : time of the first step's start, s after the plant's start (for ``deploy_time``)
    """

    def __init__(self, params: SinkParams, n: int, vz0: np.ndarray | None = None,
                 t0: float = 0.0):  # fmt: skip
        self.params = params
        self.n = int(n)
        self.t = float(t0)
        self.vz = np.zeros((self.n, _N_LANES))
        if vz0 is not None:
            vz0 = np.asarray(vz0, float)
            if vz0.shape != (self.n,):
                raise ValueError(f"vz0 of shape {vz0.shape}, expected ({self.n},)")
            self.vz[:] = vz0[:, None]
        self.age = np.full((self.n, _N_LANES), np.nan)
        #: ∂Δz/∂b of the last step (s): Δz changes by dz_dbrake · δb for a brake change δb (m/s)
        self.dz_dbrake = np.zeros(self.n)
        #: Δz of the EARLY lane in the last step (m), for diagnostics
        self.dz_early = np.zeros(self.n)
        #: fraction of the last step after which the canopy was open by the onboard clock
        #: (0: open all the step, 1: opened at its end, > 1: not within it), LATE and EARLY
        self.open_from = np.ones(self.n)
        self.open_from_early = np.ones(self.n)
        self._shift = np.full(self.n, _BRAKE_STEP)
        #: solve the constant-drag lanes in closed form (False: RK4 substeps for every lane,
        #: the reference of the tests)
        self.closed_form = True
        self._inflation_s, self._brake_max = float(params.inflation_s), params.brake_max
        self._v_open = params.v_open
        self._v_min = params.brake_min_fraction * params.v_open

    @property
    def air_velocity(self) -> np.ndarray:
        """(N,) the predicted vertical air velocity at the last communication point (m/s)."""
        return self.vz[:, LATE].copy()

    def _ramp(self, a: np.ndarray) -> np.ndarray:
        """Drag area during inflation at ages a (s; -inf or negative = closed)."""
        p = self.params
        f = np.clip(a / p.inflation_s, 0.0, 1.0) if p.inflation_s > 0 else (a >= 0).astype(float)
        return p.cda_closed + f * (p.cda_open - p.cda_closed)

    def _accel(self, cda: np.ndarray, vz: np.ndarray) -> np.ndarray:
        p = self.params
        return -p.g - p.rho * cda / (2.0 * p.mass) * vz * np.abs(vz)

    def _rk4(self, base: np.ndarray, braked: np.ndarray, open_now: np.ndarray, vz: np.ndarray,
             dt: float, eps: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """RK4 over one step of ``substeps`` substeps for lanes (flat arrays) with the ages
        ``base`` at the step start (-inf: closed), open drag areas ``braked``, the reported
        open flag and the air velocities ``vz``. Returns the air velocity at the end and Δz."""
        p = self.params
        m = int(p.substeps)
        h = dt / m
        vz = vz.copy()
        z = np.zeros_like(vz)
        # the drag coefficients ρ CdA / (2 m) of every substep (rows) at its start, middle and
        # end, all at once (the arithmetic of _ramp and _accel, per substep)
        a0 = (np.arange(m) * h)[:, None] + base[None, :]  # base + j h
        # like the plant, whether the canopy is open is decided at each substep start
        is_open = open_now[None, :] | (a0 >= p.inflation_s - eps)
        k0, kh, k1 = (p.rho * np.where(is_open, braked, self._ramp(a)) / (2.0 * p.mass)
                      for a in (a0, a0 + 0.5 * h, a0 + h))  # fmt: skip
        g = -p.g
        for j in range(m):
            k1v = g - k0[j] * vz * np.abs(vz)
            k2z = vz + 0.5 * h * k1v
            k2v = g - kh[j] * k2z * np.abs(k2z)
            k3z = vz + 0.5 * h * k2v
            k3v = g - kh[j] * k3z * np.abs(k3z)
            k4z = vz + h * k3v
            k4v = g - k1[j] * k4z * np.abs(k4z)
            z += h / 6.0 * (vz + 2 * k2z + 2 * k3z + k4z)
            vz += h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return vz, z

    def predict(self, phase_before: np.ndarray, phase_after: np.ndarray, brake: np.ndarray,
                dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Advance every agent by one step of dt seconds.

        phase_before, phase_after : (N,) int, the phases at the start and end of the step
        brake : (N,) applied brake (m/s; clipped to [0, brake_max]); acts only when open
        Returns ``dz`` (N,) the predicted height change (m, without wind) and ``var`` (N,) the
        extra z variance (m²) from the unknown moment of a deployment inside the step.
        """
        n = self.n
        before = np.asarray(phase_before).astype(int).reshape(-1)
        after = np.asarray(phase_after).astype(int).reshape(-1)
        brake = np.asarray(brake, float).reshape(-1)
        if before.shape != (n,) or after.shape != (n,) or brake.shape != (n,):
            raise ValueError(f"phase_before, phase_after and brake must have shape ({n},)")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, not {dt!r}")
        return self._predict(before, after, brake, dt)

    def _predict(self, before: np.ndarray, after: np.ndarray, brake: np.ndarray, dt: float,
                 all_open: bool | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """:meth:`predict` on validated arguments (int phases (N,), brake (N,), dt > 0;
        ``all_open``: whether every agent is open at both ends, if the caller knows)."""
        p = self.params
        inflation_s, brake_max = self._inflation_s, self._brake_max
        brake = np.clip(brake, 0.0, brake_max)
        eps = 1e-9 * (1.0 + abs(self.t) + dt)
        known_at = p.deploy_time if p.deploy_time >= 0 else None  # s after the plant's start
        if all_open is None:
            all_open = (before == PHASE_OPEN).all() and (after == PHASE_OPEN).all()
        if all_open:
            return self._predict_open(brake, dt, eps)
        landed = before == PHASE_LANDED
        if ((before == after) & (landed | (before == PHASE_OPEN))).all():  # open or landed
            return self._predict_open(brake, dt, eps, landed)
        age = self.age
        # the reported phase overrides the onboard clock
        age[before == PHASE_FREE_FALL] = np.nan
        opening, open_now = before == PHASE_OPENING, before == PHASE_OPEN
        unseen = np.isnan(age[:, LATE]) & (opening | open_now)
        if unseen.any():
            since = self.t - known_at if known_at is not None and known_at <= self.t + eps else 0.0
            age[unseen & opening] = since  # deployment not seen: known, or now
            age[unseen & open_now] = inflation_s
        if open_now.any():
            a = age[open_now]
            age[open_now] = np.maximum(np.where(np.isnan(a), inflation_s, a), inflation_s)
        deploying = (before == PHASE_FREE_FALL) & ((after == PHASE_OPENING) | (after == PHASE_OPEN))
        scheduled = (known_at is not None) and (self.t - eps < known_at <= self.t + dt + eps)
        guess = np.zeros(self.n, bool) if scheduled else deploying
        if scheduled and deploying.any():
            # the switch at the known instant inside the step (negative age = still closed)
            age[deploying] = -min(max(known_at - self.t, 0.0), dt)
        guessed = guess.any()
        if guessed:
            age[guess, EARLY] = 0.0  # the EARLY hypothesis: deployed at the start of this step
        landed = before == PHASE_LANDED

        braked, shift = self._braked_lanes(brake)
        m = int(p.substeps)
        h = dt / m
        base = np.where(np.isnan(age), -np.inf, age)  # -inf: closed for the whole step
        open_now2 = open_now[:, None].repeat(_N_LANES, axis=1)
        # first substep at whose start the canopy is open (the plant's open flag), as a
        # fraction of the step (never NaN: base is finite or -inf; +inf -> the largest float,
        # as nan_to_num gives it)
        first = np.ceil((inflation_s - eps - base) / h)
        first = np.where(open_now2, 0.0, np.maximum(np.minimum(first, _FLOAT_MAX), 0.0))
        opens = first / m  # > 1: not within this step
        vz = self.vz.copy()
        # lanes whose drag area is the same through the step: open (by the phase or by the
        # clock from the first substep on), or closed and staying so; landed lanes do not move
        open_all = open_now2 | (base >= inflation_s - eps)
        steady = open_all | (base + dt < 0)
        moving = ~landed[:, None]
        exact_lanes = moving & steady & (vz <= 0.0) & self.closed_form  # falling or at rest
        if exact_lanes.all():  # the common step: every lane in closed form, no mask
            k = p.rho * np.where(open_all, braked, p.cda_closed) / (2.0 * p.mass)
            vz, z = _drag_fall(vz, k, p.g, dt)
        else:
            z = np.zeros_like(vz)
            if exact_lanes.any():
                cda = np.where(open_all, braked, p.cda_closed)[exact_lanes]
                k = p.rho * cda / (2.0 * p.mass)
                vz[exact_lanes], z[exact_lanes] = _drag_fall(vz[exact_lanes], k, p.g, dt)
            # RK4 substeps for the rest: a drag area that changes inside the step (inflation, a
            # deployment at a known instant), or a lane rising relative to the air
            rk4 = moving & ~exact_lanes
            if rk4.any():
                vz[rk4], z[rk4] = self._rk4(base[rk4], braked[rk4], open_now2[rk4], vz[rk4], dt,
                                            eps)  # fmt: skip
            # (landed lanes are not moved: their z stays 0)
        age += dt
        if guessed:
            age[guess, LATE] = 0.0  # the clock of the nominal hypothesis starts now
            age[guess, BRAKED] = 0.0
        vz[landed | (after == PHASE_LANDED)] = 0.0
        return self._finish(vz, age, z, shift, dt, opens[:, LATE].copy(),
                            opens[:, EARLY].copy())  # fmt: skip

    def _predict_open(self, brake: np.ndarray, dt: float, eps: float,
                      landed: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """:meth:`_predict` of a step in which every agent is open (phase 2) at both ends, or
        landed at both ends (``landed``, None: none), the common steps: the same arithmetic,
        without the masks of the other phases (every open lane open all the step, in closed
        form unless it rises relative to the air; the landed ones do not move)."""
        p = self.params
        inflation_s = self._inflation_s
        age = self.age
        if landed is None:
            nan = np.isnan(age)
            if nan.any():  # (an open agent's clock is known after its first open step)
                age[nan[:, LATE]] = inflation_s
                age = np.where(np.isnan(age), inflation_s, age)
            age = np.maximum(age, inflation_s)
        else:
            airborne = ~landed
            a = age[airborne]
            nan = np.isnan(a)
            if nan.any():
                a[nan[:, LATE]] = inflation_s
                a = np.where(np.isnan(a), inflation_s, a)
            age[airborne] = np.maximum(a, inflation_s)
        braked, shift = self._braked_lanes(brake)
        vz = self.vz
        exact_lanes = (vz <= 0.0) & self.closed_form  # falling or at rest
        if landed is None and exact_lanes.all():
            vz, z = _drag_fall(vz, p.rho * braked / (2.0 * p.mass), p.g, dt)
        else:
            vz = vz.copy()
            z = np.zeros_like(vz)
            if landed is not None:
                exact_lanes &= airborne[:, None]
            if exact_lanes.any():
                k = p.rho * braked[exact_lanes] / (2.0 * p.mass)
                vz[exact_lanes], z[exact_lanes] = _drag_fall(vz[exact_lanes], k, p.g, dt)
            rk4 = ~exact_lanes if landed is None else ~exact_lanes & airborne[:, None]
            if rk4.any():
                vz[rk4], z[rk4] = self._rk4(age[rk4], braked[rk4], np.ones(rk4.sum(), bool),
                                            vz[rk4], dt, eps)  # fmt: skip
        if landed is None:
            opens = None
        else:  # the landed agents' clocks, as the general step reads them (open: 0)
            opens = np.zeros((self.n, _N_LANES))
            base = age[landed]
            base = np.where(np.isnan(base), -np.inf, base)
            first = np.ceil((inflation_s - eps - base) / (dt / int(p.substeps)))
            opens[landed] = np.maximum(np.minimum(first, _FLOAT_MAX), 0.0) / int(p.substeps)
            vz[landed] = 0.0
        age += dt
        if opens is None:  # open from the start of the step
            return self._finish(vz, age, z, shift, dt, np.zeros(self.n), np.zeros(self.n))
        return self._finish(vz, age, z, shift, dt, opens[:, LATE].copy(),
                            opens[:, EARLY].copy())  # fmt: skip

    def _braked_lanes(self, brake: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the drag area of every lane (N, lanes) at its brake, the BRAKED lane's brake shift
        (N,)): the BRAKED lane's brake is shifted by ±_BRAKE_STEP (down where up is out of
        range); its velocity memory is mirrored about the LATE lane's where the sign of the
        shift flips, so that it stays consistent."""
        p = self.params
        lane_brake = brake[:, None].repeat(_N_LANES, axis=1)
        shift = np.where(brake + _BRAKE_STEP <= self._brake_max, _BRAKE_STEP, -_BRAKE_STEP)
        lane_brake[:, BRAKED] += shift
        flip = shift != self._shift
        if flip.any():
            self.vz[flip, BRAKED] = 2 * self.vz[flip, LATE] - self.vz[flip, BRAKED]
        self._shift = shift
        v_t = np.maximum(self._v_open - lane_brake, self._v_min)
        return 2.0 * p.mass * p.g / (p.rho * v_t * v_t), shift

    def _finish(self, vz, age, z, shift, dt, open_from, open_from_early
                ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Store the step's lanes and what the filter reads of them; (dz, var) of the LATE
        lane, var from the spread to the EARLY one (uniform between them)."""
        self.vz = vz
        self.age = age
        self.t += dt
        self.dz_dbrake = (z[:, BRAKED] - z[:, LATE]) / shift
        self.open_from = open_from
        self.open_from_early = open_from_early
        self.dz_early = z[:, EARLY].copy()
        dz = z[:, LATE].copy()
        var = (z[:, EARLY] - dz) ** 2 / 3.0
        return dz, var


# ---------------------------------------------------------------------------------------------
# the self-localization block


@dataclass(frozen=True)
class SelfLocConfig(ModelNames):
    """Parameters of the self-localization (validated once).

    kind "linear" | "unicycle"; dt s; gps_sigma_m m per axis; compass_sigma_rad rad;
    p0_sigma_m m per axis (report: P = 3 I); p0_heading_sigma_rad rad; model: the onboard
    model (command bounds, actuator noise, the wind σ, white and held over the step, and the
    vertical drag model); default the report's, of this kind.
    """

    kind: str
    dt: float = 1.0
    gps_sigma_m: float = 5.0 / 3.0
    compass_sigma_rad: float = 0.006
    p0_sigma_m: float = float(np.sqrt(3.0))
    p0_heading_sigma_rad: float = 0.006
    model: OnboardModel | None = None
    #: estimate the mean horizontal wind as two more states (module docstring, "Wind")
    estimate_wind: bool = False
    wind_walk_mps: float = 0.02  # σ of the wind states' random walk, m/s per √s
    wind0_sigma_mps: float = 5.0  # prior σ of the mean wind per axis, m/s

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "unicycle"):
            raise ValueError(f"kind must be linear or unicycle, not {self.kind!r}")
        object.__setattr__(self, "model", of_kind(self.model, self.kind, "SelfLocConfig"))
        for name in ("dt", "gps_sigma_m", "p0_sigma_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SelfLocConfig.{name} must be finite and > 0, not {value!r}")
        if not isinstance(self.estimate_wind, bool | np.bool_):
            raise TypeError("SelfLocConfig.estimate_wind must be a bool")
        for name in ("compass_sigma_rad", "p0_heading_sigma_rad", "wind_walk_mps",
                     "wind0_sigma_mps"):  # fmt: skip
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"SelfLocConfig.{name} must be finite and >= 0, not {value!r}")
        if self.kind == "unicycle":
            for name in ("compass_sigma_rad", "p0_heading_sigma_rad"):
                if getattr(self, name) <= 0:
                    raise ValueError(f"SelfLocConfig.{name} must be > 0 for the unicycle")

    @property
    def n_state(self) -> int:
        """Dimension of the estimated state used for NEES: 3 (linear) or 4 (unicycle)."""
        return 3 if self.kind == "linear" else 4

    @property
    def dim(self) -> int:
        """Dimension of every filter's state: 4, or 6 with the wind."""
        return N_STATE + (2 if self.estimate_wind else 0)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-π, π) elementwise: fmod, then + 2π where negative (the arithmetic of
    the scalar wrap the per-agent filters used, so that the batched filter wraps alike)."""
    w = np.fmod(np.asarray(a, float) + math.pi, 2 * math.pi)
    w = np.where(w < 0, w + 2 * math.pi, w) - math.pi
    return np.where(w >= math.pi, -math.pi, w)


#: scipy.linalg.inv takes stacks of matrices from scipy 1.15 on
_SCIPY_BATCHED = np.lib.NumpyVersion(scipy.__version__) >= "1.15.0"


def _scipy_inv(a: np.ndarray) -> np.ndarray:
    """(n, m, m) inverses by scipy.linalg.inv (what filterpy's EKF uses), one call when scipy
    takes the stack."""
    if _SCIPY_BATCHED:
        return scipy.linalg.inv(a)
    return np.stack([scipy.linalg.inv(m) for m in a]) if len(a) else np.linalg.inv(a)


def _symmetrize(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.swapaxes(-1, -2))


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Stacked matrix-vector products ``A[n] @ v[n]``: (n, a, b), (n, b) -> (n, a)."""
    return (A @ v[..., None])[..., 0]


def _joseph(P: np.ndarray, K: np.ndarray, cols: slice, R: np.ndarray,
            eye: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Joseph-form posterior covariance ``(I − K H) P (I − K H)ᵀ + K R Kᵀ`` of stacked filters
    (n, d, d) with gains K (n, d, m) and a selection ``H = I[cols]`` (m rows of the identity),
    as filterpy's KalmanFilter / ExtendedKalmanFilter update computes it (``eye``: the stacked
    identity of P's shape, if the caller holds one)."""
    d = P.shape[-1]
    i_kh = (np.broadcast_to(np.eye(d), P.shape) if eye is None else eye).copy()
    i_kh[:, :, cols] -= K  # I − K H, with K H = K in the selected columns, 0 elsewhere
    return i_kh @ P @ i_kh.swapaxes(1, 2) + (K @ R) @ K.swapaxes(1, 2)


class _AgentFilter:
    """One agent's rows of the batched filter: ``x`` (d,) and ``P`` (d, d) are views into the
    block's arrays (writing to them writes the agent's state), for inspection and tests."""

    __slots__ = ("_block", "_i")

    def __init__(self, block: SelfLocalization, i: int):
        self._block, self._i = block, i

    @property
    def x(self) -> np.ndarray:
        return self._block._x[self._i]

    @property
    def P(self) -> np.ndarray:  # textbook name
        return self._block._P[self._i]


class SelfLocalization:
    """Self-localization of N agents: the KF / EKF of every agent, batched over the agents
    (stacked ``(N, d)`` states and ``(N, d, d)`` covariances, see the module docstring).

    The predictions and updates are filterpy's equations (``KalmanFilter.predict/update``,
    ``ExtendedKalmanFilter.predict/update`` with the Joseph form) applied to all agents at once;
    ``tests/controllers/test_batched_localization.py`` checks them against one filterpy filter
    per agent (the implementation before the batching, ``tests/controllers/oracle_selfloc.py``).

    Parameters
    ----------
    cfg : the configuration
    x0 : (N, 3) initial position estimates (m), with covariance p0_sigma_m² I3
    heading0 : (N,) initial heading estimates (rad), variance p0_heading_sigma_rad²
        (ignored for the linear kind)
    """

    def __init__(self, cfg: SelfLocConfig, x0: np.ndarray, heading0: np.ndarray):
        x0 = np.asarray(x0, float)
        heading0 = np.asarray(heading0, float)
        if x0.ndim != 2 or x0.shape[1] != 3:
            raise ValueError(f"x0 of shape {x0.shape}, expected (N, 3)")
        n = len(x0)
        if heading0.shape != (n,):
            raise ValueError(f"heading0 of shape {heading0.shape}, expected ({n},)")
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(heading0))):
            raise ValueError("x0 and heading0 must be finite")
        self.cfg = cfg
        self.n = n
        self.unicycle = cfg.kind == "unicycle"
        self.sink = SinkModel(cfg.sink, n)
        self.dim = d = cfg.dim
        p0 = np.diag([cfg.p0_sigma_m**2] * 3
                     + [cfg.p0_heading_sigma_rad**2 if self.unicycle else 0.0]
                     + [cfg.wind0_sigma_mps**2] * (d - N_STATE))  # fmt: skip
        self._x = np.zeros((n, d))
        self._x[:, POS] = x0
        if self.unicycle:
            self._x[:, ITHETA] = wrap_angle(heading0)
        self._P = np.broadcast_to(p0, (n, d, d)).copy()
        self._x_prior, self._P_prior = self._x.copy(), self._P.copy()
        #: per-agent views (``filters[i].x``, ``filters[i].P``) into the batched state
        self.filters = [_AgentFilter(self, i) for i in range(n)]
        self._eye = np.eye(d)
        self._eye_stack = np.broadcast_to(self._eye, (n, d, d)).copy()  # copied, never written
        # the step in which every agent is open all of it: dt_eff = dt, the constant parts of
        # F (the wind's carry) and Q (the wind σ on x and y, the wind states' walk)
        dt = cfg.dt
        self._dt_n = np.full(n, dt * 1.0)
        self._F_steady = self._eye_stack.copy()
        q_steady = np.zeros((d, d))
        q_steady[IX, IX] = q_steady[IY, IY] = (cfg.wind_sigma_mps * dt * 1.0) ** 2
        self._q_z_wind = (cfg.wind_sigma_mps * dt) ** 2
        if d > N_STATE:
            self._F_steady[:, IX, IWX] = self._F_steady[:, IY, IWY] = dt * 1.0
            q_steady[IWX, IWX] = q_steady[IWY, IWY] = cfg.wind_walk_mps**2 * dt
        self._Q_steady = np.broadcast_to(q_steady, (n, d, d)).copy()
        # the commands' noise σ and bounds: (v, ω, brake) for the unicycle, the brake for both
        sink = cfg.sink
        self._cmd_sigma = np.array([cfg.noise_fraction * cfg.v_max,
                                    cfg.noise_fraction * cfg.omega_max,
                                    cfg.noise_fraction * sink.brake_max])  # fmt: skip
        self._cmd_lo = np.array([0.0, -cfg.omega_max, 0.0])
        self._cmd_hi = np.array([cfg.v_max, cfg.omega_max, sink.brake_max])
        # ... per agent (contiguous (N, 3) and (2, N, 3): no broadcasting in the hot path)
        self._cmd_noisy = bool(np.all(self._cmd_sigma > 0))
        self._cmd_sigma_n = np.tile(self._cmd_sigma, (n, 1))
        self._cmd_lohi_n = np.stack([np.tile(self._cmd_lo, (n, 1)), np.tile(self._cmd_hi, (n, 1))])
        self._r_gps = cfg.gps_sigma_m**2 * np.eye(3)
        self._r_compass = np.array([[cfg.compass_sigma_rad**2]])
        nan = np.full(n, np.nan)
        #: NIS yᵀ S⁻¹ y of the last update (NaN where no update at the last call)
        self.gps_nis = nan.copy()
        self.compass_nis = nan.copy()
        #: innovations y of the last update (m; rad), NaN where none
        self.gps_innovation = np.full((n, 3), np.nan)
        self.compass_innovation = nan.copy()
        #: the covariance-intersection weight ω of the last fuse (NaN where not fused)
        self.last_ci_weight = nan.copy()

    # ------------------------------------------------------------------------- state access

    @property
    def x(self) -> np.ndarray:
        """(N, d) states [x, y, z, θ] (m, m, m, rad), then [w_x, w_y] (m/s) with the wind."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:  # textbook name
        """(N, d, d) state covariances."""
        return self._P.copy()

    @property
    def x_prior(self) -> np.ndarray:
        """(N, d) the states after the last predict (before its updates)."""
        return self._x_prior.copy()

    @property
    def P_prior(self) -> np.ndarray:
        return self._P_prior.copy()

    @property
    def wind(self) -> np.ndarray:
        """(N, 2) the estimated mean horizontal wind (m/s); zeros without ``estimate_wind``."""
        if self.dim == N_STATE:
            return np.zeros((self.n, 2))
        return self._x[:, WIND].copy()

    @property
    def wind_cov(self) -> np.ndarray:
        """(N, 2, 2) the covariance of :attr:`wind` (m²/s²); zeros without the wind."""
        if self.dim == N_STATE:
            return np.zeros((self.n, 2, 2))
        return self._P[:, WIND, WIND].copy()

    @property
    def position(self) -> np.ndarray:
        """(N, 3) position estimates (m)."""
        return self._x[:, POS].copy()

    @property
    def position_cov(self) -> np.ndarray:
        """(N, 3, 3) position covariances (m²)."""
        return self._P[:, POS, POS].copy()

    @property
    def heading(self) -> np.ndarray:
        """(N,) heading estimates (rad, [-π, π); 0 for the linear kind)."""
        return self._x[:, ITHETA].copy()

    @property
    def heading_var(self) -> np.ndarray:
        """(N,) variances of the heading estimates (rad²), for who tracks these agents."""
        return self._P[:, ITHETA, ITHETA].copy()

    def _set(self, rows: np.ndarray | slice, x: np.ndarray, P: np.ndarray,
             own: bool = False) -> None:  # fmt: skip
        """Store the states of ``rows`` with the heading wrapped (0 for the linear kind) and
        the covariances symmetrized (``own``: x is the caller's scratch, wrapped in place)."""
        if not own:
            x = x.copy()
        x[:, ITHETA] = _wrap(x[:, ITHETA]) if self.unicycle else 0.0
        self._x[rows] = x
        self._P[rows] = _symmetrize(P)

    # ------------------------------------------------------------------------- predict

    def _check_phases(self, phase: np.ndarray, name: str) -> np.ndarray:
        phase = np.asarray(phase)
        if phase.shape != (self.n,):
            raise ValueError(f"{name} of shape {phase.shape}, expected ({self.n},)")
        phase = phase.astype(int)
        if (phase & -4).any():  # some bit other than the two of 0..3: outside 0..3
            raise ValueError(f"{name} must hold phases 0..3")
        return phase

    def predict(self, commands: np.ndarray, phase_before: np.ndarray,
                phase_after: np.ndarray) -> None:  # fmt: skip
        """Predict every agent over one step.

        commands : (N, 3) what the agent commanded over the step: (vx_cmd, vy_cmd, brake) m/s
            for the linear kind, (v_cmd m/s, omega_cmd rad/s, brake m/s) for the unicycle
        phase_before, phase_after : (N,) the phases at the start and the end of the step

        The horizontal commands act for the part of the step in which the canopy was open:
        all of it when it was open at the start (phase 2); none when it was not open at the
        end; when it opened during the step, from the instant the onboard inflation clock
        gives (none for an opening on the communication point: the plant's phase-2 rule),
        with the variance of the two deployment hypotheses when that clock is uncertain; until
        touchdown in a landing step.
        """
        cfg, n, dt = self.cfg, self.n, self.cfg.dt
        u = np.asarray(commands, float)
        if u.shape != (n, 3):
            raise ValueError(f"commands of shape {u.shape}, expected ({n}, 3)")
        if not np.isfinite(u).all():
            raise ValueError("commands must be finite")
        before = self._check_phases(phase_before, "phase_before")
        after = self._check_phases(phase_after, "phase_after")
        # the common step: every agent open at both ends (no masks of the other phases)
        all_open = bool((before == PHASE_OPEN).all() and (after == PHASE_OPEN).all())
        if all_open:
            landed = landing = None
            any_landed = any_landing = False
        else:
            landed = before == PHASE_LANDED
            landing = ~landed & (after == PHASE_LANDED)
            any_landed, any_landing = landed.any(), landing.any()

        # the mean and variance of the applied (noisy, saturated) commands: v, ω and the brake
        # at once for the unicycle, the brake for the linear kind
        if self.unicycle:
            if self._cmd_noisy:
                u_mean, u_var = _clipped_moments(u, self._cmd_sigma_n, self._cmd_lohi_n)
            else:
                u_mean, u_var = clipped_normal_moments(u, self._cmd_sigma, self._cmd_lo,
                                                       self._cmd_hi)  # fmt: skip
            b_mean, b_var = u_mean[:, 2], u_var[:, 2]
        elif self._cmd_noisy:
            b_mean, b_var = _clipped_moments(u[:, 2], self._cmd_sigma_n[:, 2],
                                             self._cmd_lohi_n[:, :, 2])  # fmt: skip
        else:
            b_mean, b_var = clipped_normal_moments(u[:, 2], self._cmd_sigma[2], 0.0,
                                                   self._cmd_hi[2])  # fmt: skip
        # vertical: the onboard drag model with the mean applied brake
        dz, var_phase = self.sink._predict(before, after, b_mean, dt, all_open)
        var_z = var_phase + self.sink.dz_dbrake**2 * b_var

        # the part [start, end] of the step (fractions) with the canopy open
        was_open = None if all_open else before == PHASE_OPEN
        # the common step: every agent open all of it (start 0, end 1, no duration variance)
        # or landed before it (not moved), whose constant parts of F and Q are built once
        steady = all_open or (not any_landing and (was_open | landed).all())
        x = self._x
        P = self._P
        if steady:
            end = duration_var = None
            dt_eff = self._dt_n
        else:
            opened = ~was_open & (after == PHASE_OPEN)
            if opened.any():
                late, early = self.sink.open_from, self.sink.open_from_early
                unknown = opened & (late > 1.0 + 1e-9)  # opened although the clock says not yet
                start = np.where(was_open, 0.0, np.where(opened, np.minimum(late, 1.0), 1.0))
                start_early = np.where(opened, np.minimum(early, 1.0), start)
                start_early = np.where(unknown, 0.0, start_early)
            else:
                start = np.where(was_open, 0.0, 1.0)
                start_early = start
            end = np.ones(n)
            # variance of the duration (fraction²): the deployment hypotheses and the touchdown
            duration_var = (start_early - start) ** 2 / 3.0
            if any_landing:  # the fall stopped at the ground: the fraction z_prior / |Δz|
                end_var = np.zeros(n)
                fall = np.maximum(-dz[landing], 1e-9)
                end[landing] = np.clip(x[landing, IZ] / fall, 0.0, 1.0)
                end_var[landing] = P[landing, IZ, IZ] / fall**2
                duration = np.maximum(end - start, 0.0)
                duration_var = duration_var + np.where((duration > 0) | landing, end_var, 0.0)
            else:
                duration = np.maximum(end - start, 0.0)
            dt_eff = dt * duration

        d = self.dim
        delta = np.zeros((n, d))
        if steady and not self.unicycle and not any_landed:
            F = self._F_steady  # not written
        else:
            F = (self._F_steady if steady else self._eye_stack).copy()
        if self.unicycle:
            v_mean, w_mean = u_mean[:, 0], u_mean[:, 1]
            arc = _arc(x[:, ITHETA], v_mean, w_mean, dt_eff)
            delta[:, IX], delta[:, IY] = arc.dx, arc.dy
            delta[:, ITHETA] = w_mean * dt_eff
            F[:, IX, ITHETA] = arc.dx_dtheta
            F[:, IY, ITHETA] = arc.dy_dtheta
            G = np.zeros((n, d, 2))
            G[:, IX, 0], G[:, IY, 0] = arc.dx_dv, arc.dy_dv
            G[:, IX, 1], G[:, IY, 1] = arc.dx_domega, arc.dy_domega
            G[:, ITHETA, 1] = dt_eff
            Q = np.einsum("nik,nk,njk->nij", G, np.ascontiguousarray(u_var[:, :2]), G)
            speed = v_mean
            if not steady:
                Q[:, ITHETA, ITHETA] += (w_mean * dt) ** 2 * duration_var
        else:
            Q = np.zeros((n, d, d))
            sv = cfg.noise_fraction * cfg.v_max
            u_mean, u_cov = norm_saturated_moments(u[:, :2], sv, cfg.v_max)
            delta[:, :2] = u_mean * dt_eff[:, None]
            Q[:, :2, :2] += u_cov * (dt_eff**2)[:, None, None]
            speed = np.linalg.norm(u_mean, axis=1)
        delta[:, IZ] = dz
        if steady:
            # the wind and walk terms (q_xy = (σ_w dt)², the duration variance being 0)
            Q += self._Q_steady
            Q[:, IZ, IZ] += self._q_z_wind + var_z
            if d > N_STATE and self.unicycle:
                delta[:, IX:IY + 1] += dt * x[:, WIND]
            if any_landed:  # (what the landed agents got above is discarded)
                delta[landed] = 0.0
                Q[landed] = 0.0
                F[landed] = self._eye
        else:
            q_xy = (cfg.wind_sigma_mps * dt * end) ** 2 + (speed * dt) ** 2 * duration_var
            Q[:, IX, IX] += q_xy
            Q[:, IY, IY] += q_xy
            Q[:, IZ, IZ] += self._q_z_wind + var_z
            if d > N_STATE:  # the mean wind carries the agent over the airborne part of the step
                F[:, IX, IWX] = F[:, IY, IWY] = dt * end
                if self.unicycle:  # the EKF applies the increment (the KF applies F to x)
                    delta[:, IX:IY + 1] += (dt * end)[:, None] * x[:, WIND]
                Q[:, IWX, IWX] = Q[:, IWY, IWY] = cfg.wind_walk_mps**2 * dt
            if any_landed:
                delta[landed] = 0.0
                Q[landed] = 0.0
                F[landed] = self._eye

        # filterpy's predict for every agent at once: x = F x + B u (KF, B = I) or x + u (the
        # EKF's exact increment), P = F P Fᵀ + Q
        x_new = x + delta if self.unicycle else _mv(F, x) + delta
        P_new = F @ P @ F.swapaxes(1, 2) + Q
        if any_landing:  # on the ground: z = 0, known
            x_new[landing, IZ] = 0.0
            P_new[landing, IZ, :] = 0.0
            P_new[landing, :, IZ] = 0.0
            P_new[landing, IZ, IZ] = LANDED_Z_VAR
        self._set(slice(None), x_new, P_new, own=True)
        self._x_prior, self._P_prior = self._x.copy(), self._P.copy()

    # ------------------------------------------------------------------------- update

    def update(self, gps: np.ndarray, gps_valid: np.ndarray, compass: np.ndarray) -> None:
        """GPS update where ``gps_valid`` (R = σ² I3), then (unicycle) the compass as a scalar
        measurement where it is finite, with the innovation wrapped to [-π, π).

        gps : (N, 3) fixes (m; rows where not valid are ignored and may be NaN)
        gps_valid : (N,) bool
        compass : (N,) heading readings (rad; NaN = no reading; ignored for the linear kind)

        filterpy's update for all agents at once, with ``H`` a selection of the state (its
        products are the selected rows and columns): ``y = z − H x``, ``S = H P Hᵀ + R``,
        ``K = P Hᵀ S⁻¹``, ``x⁺ = x + K y``, ``P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ``.
        """
        n = self.n
        gps = np.asarray(gps, float)
        valid = np.asarray(gps_valid, bool)
        compass = np.asarray(compass, float)
        if gps.shape != (n, 3) or valid.shape != (n,) or compass.shape != (n,):
            raise ValueError(f"gps (N, 3), gps_valid (N,) and compass (N,) expected, N = {n}")
        # the agents updated: a slice when all are (views instead of gathered copies)
        g = slice(None) if valid.all() else np.flatnonzero(valid)
        if not np.isfinite(gps[g]).all():
            raise ValueError("valid GPS fixes must be finite")
        if not isinstance(g, slice):  # (else all overwritten below)
            self.gps_nis.fill(np.nan)
            self.gps_innovation.fill(np.nan)
        if n and (isinstance(g, slice) or g.size):
            x, P = self._x[g], self._P[g]
            pht = P[:, :, POS]  # P Hᵀ, H = [I3 0]
            S = pht[:, POS, :] + self._r_gps
            # numpy's inverse for the KF, scipy's for the EKF: the per-agent filters' own
            SI = _scipy_inv(S) if self.unicycle else np.linalg.inv(S)
            K = pht @ SI
            y = gps[g] - x[:, POS]
            self._set(g, x + _mv(K, y), self._joseph(P, K, POS, self._r_gps), own=True)
            self.gps_innovation[g] = y
            self.gps_nis[g] = ((y[:, None, :] @ SI)[:, 0, :] * y).sum(axis=1)  # (yᵀ S⁻¹) y
        if self.unicycle:
            finite = np.isfinite(compass)
            c = slice(None) if finite.all() else np.flatnonzero(finite)
            if not isinstance(c, slice):
                self.compass_nis.fill(np.nan)
                self.compass_innovation.fill(np.nan)
            if n and (isinstance(c, slice) or c.size):
                x, P = self._x[c], self._P[c]
                pht = P[:, :, ITHETA:ITHETA + 1]  # P Hᵀ, H = [0 0 0 1 (0 0)]
                SI = 1.0 / (pht[:, ITHETA, :] + self._r_compass[0])  # (n, 1)
                K = pht * SI[:, None, :]
                y = _wrap(compass[c] - x[:, ITHETA])
                x_new = x + K[:, :, 0] * y[:, None]
                self._set(c, x_new, self._joseph(P, K, slice(ITHETA, ITHETA + 1),
                                                 self._r_compass), own=True)  # fmt: skip
                self.compass_innovation[c] = y
                self.compass_nis[c] = y * y * SI[:, 0]
        else:
            self.compass_nis.fill(np.nan)
            self.compass_innovation.fill(np.nan)

    def _joseph(self, P: np.ndarray, K: np.ndarray, cols: slice, R: np.ndarray) -> np.ndarray:
        """:func:`_joseph` with the stacked identity of the block when every agent updates."""
        eye = self._eye_stack if len(P) == self.n else None
        return _joseph(P, K, cols, R, eye)

    # ------------------------------------------------------------------------- fusion

    def fuse(self, mean: np.ndarray, cov: np.ndarray, mask: np.ndarray) -> None:
        """Covariance intersection of each filter's position with ``(mean, cov)`` where mask.

        mean : (N, 3) m, cov : (N, 3, 3) m² (positive definite where mask), mask : (N,) bool.
        ω ∈ [0, 1] minimises the trace of the fused position covariance (golden section, to
        1e-10); the heading is conditioned on the fused position (module docstring).
        """
        n = self.n
        mean = np.asarray(mean, float)
        cov = np.asarray(cov, float)
        mask = np.asarray(mask, bool)
        if mean.shape != (n, 3) or cov.shape != (n, 3, 3) or mask.shape != (n,):
            raise ValueError(f"mean (N, 3), cov (N, 3, 3) and mask (N,) expected, N = {n}")
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return
        m, c = mean[idx], 0.5 * (cov[idx] + np.swapaxes(cov[idx], 1, 2))
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
            raise ValueError("fused mean and cov must be finite where mask")
        if np.any(np.linalg.eigvalsh(c)[:, 0] <= 0):
            raise ValueError("fused cov must be positive definite where mask")
        x, P = self.x[idx], self.P[idx]
        a = P[:, POS, POS]
        ia, ic = np.linalg.inv(a), np.linalg.inv(c)
        omega = _min_trace_weight(ia, ic)
        info = omega[:, None, None] * ia + (1 - omega)[:, None, None] * ic
        pf = np.linalg.inv(info)
        pf = 0.5 * (pf + np.swapaxes(pf, 1, 2))
        vec = (omega[:, None] * np.einsum("nij,nj->ni", ia, x[:, POS])
               + (1 - omega)[:, None] * np.einsum("nij,nj->ni", ic, m))  # fmt: skip
        pos_f = np.einsum("nij,nj->ni", pf, vec)
        # the other states (heading, wind) conditioned on the position: r = r̂ + G (p − p̂) + e,
        # e independent of p, G = P_rp A⁻¹
        d = self.dim
        rest = np.arange(ITHETA, d)
        g = np.einsum("nri,nij->nrj", P[:, rest][:, :, POS], ia)  # (n, d - 3, 3)
        resid = P[:, rest][:, :, rest] - np.einsum("nri,nsi->nrs", g, P[:, rest][:, :, POS])
        # the fused states and covariances, all fused agents at once
        x_new = x.copy()
        x_new[:, POS] = pos_f
        x_new[:, rest] = x[:, rest] + _mv(g, pos_f - x[:, POS])
        P_new = np.zeros((len(idx), d, d))
        P_new[:, POS, POS] = pf
        cross = g @ pf  # (n, d - 3, 3)
        P_new[:, 3:, POS] = cross
        P_new[:, POS, 3:] = np.swapaxes(cross, 1, 2)
        P_new[:, 3:, 3:] = cross @ np.swapaxes(g, 1, 2) + resid
        if self.unicycle:
            P_new[:, ITHETA, ITHETA] = (np.einsum("ni,ni->n", cross[:, 0], g[:, 0])
                                        + np.maximum(resid[:, 0, 0], 0.0))  # fmt: skip
        else:
            P_new[:, ITHETA, :] = 0.0
            P_new[:, :, ITHETA] = 0.0
        self._set(idx, x_new, P_new)
        self.last_ci_weight[:] = np.nan
        self.last_ci_weight[idx] = omega

    # ------------------------------------------------------------------------- diagnostics

    def nees(self, truth_pos: np.ndarray, truth_heading: np.ndarray) -> np.ndarray:
        """(N,) normalized estimation error squared ``eᵀ P⁻¹ e``: position only (3 dof) for
        the linear kind, position and wrapped heading (4 dof) for the unicycle."""
        truth_pos = np.asarray(truth_pos, float)
        truth_heading = np.asarray(truth_heading, float)
        if truth_pos.shape != (self.n, 3) or truth_heading.shape != (self.n,):
            raise ValueError(f"truth_pos (N, 3) and truth_heading (N,) expected, N = {self.n}")
        x, P = self.x, self.P
        e = np.zeros((self.n, N_STATE))
        e[:, POS] = truth_pos - x[:, POS]
        if self.unicycle:
            e[:, ITHETA] = wrap_angle(truth_heading - x[:, ITHETA])
            return np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])
        ep = e[:, POS]
        return np.einsum("ni,ni->n", ep, np.linalg.solve(P[:, POS, POS], ep[..., None])[..., 0])


def _min_trace_weight(ia: np.ndarray, ic: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """ω ∈ [0, 1] minimising tr((ω A⁻¹ + (1 − ω) C⁻¹)⁻¹) for each of (n, 3, 3) ia, ic: golden
    section on the convex trace, compared with both ends."""

    def trace(w: np.ndarray) -> np.ndarray:
        info = w[:, None, None] * ia + (1 - w)[:, None, None] * ic
        return np.trace(np.linalg.inv(info), axis1=1, axis2=2)

    k = len(ia)
    lo, hi = np.zeros(k), np.ones(k)
    ratio = (np.sqrt(5.0) - 1) / 2
    for _ in range(int(np.ceil(np.log(tol) / np.log(ratio)))):
        c1 = hi - ratio * (hi - lo)
        c2 = lo + ratio * (hi - lo)
        left = trace(c1) < trace(c2)
        hi = np.where(left, c2, hi)
        lo = np.where(left, lo, c1)
    w = 0.5 * (lo + hi)
    best = trace(w)
    for end in (0.0, 1.0):
        e = np.full(k, end)
        te = trace(e)
        take = te < best
        w, best = np.where(take, e, w), np.where(take, te, best)
    return w
