"""The onboard model: what the onboard software believes about its parachute, one frozen
object built once per run (by ``cosim/onboard.py``) and handed to every block that needs it
(DESIGN §4, "Onboard model"). No block holds its own copy of a plant constant.

- the sink rates open and fully braked, the speed and turn bounds, a minimum forward speed (a
  parafoil cannot stop), the command response time, the actuator noise;
- the vertical drag model used by the filters to predict the sink rate through the phases
  (:class:`SinkParams`, the plant's own parameter names);
- the margins the avoidance and the guidance use: body size, κ (coverage factor of every
  uncertainty margin), the landed rule (an agent believed at or below ``landed_altitude_m``
  + κ σ_z is on the ground), and the wind σ believed.

The defaults are the report's values (and the built-in plants' at their defaults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["OnboardModel", "SinkParams", "ModelNames", "of_kind"]


@dataclass(frozen=True)
class SinkParams:
    """Onboard copy of the plant's vertical model (defaults = the plant FMU defaults; the field
    names are the plant's parameter names).

    mass kg, rho kg/m³, g m/s², cda_closed m² (55 m/s terminal), cd_open -, area_open m²
    (4.87 m/s open sink rate), inflation_s s, brake_min_fraction - (minimum sink rate as a
    fraction of the open one), deploy_time s after the start when the deployment is scheduled
    (the plant's rule; -1 = not known onboard, e.g. the settle or altitude rule), substeps: RK4
    substeps per communication step, for the steps in which the drag area changes (inflation,
    a known deployment inside the step); the other steps are integrated in closed form.
    """

    mass: float = 100.0
    rho: float = 1.225
    g: float = 9.81
    cda_closed: float = 0.5294653
    cd_open: float = 1.5
    area_open: float = 45.0
    inflation_s: float = 3.0
    brake_min_fraction: float = 0.25
    deploy_time: float = -1.0
    substeps: int = 100

    def __post_init__(self) -> None:
        for name in ("mass", "rho", "g", "cda_closed", "cd_open", "area_open"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SinkParams.{name} must be finite and > 0, not {value!r}")
        if self.cda_open <= self.cda_closed:
            raise ValueError("SinkParams: cd_open * area_open must exceed cda_closed")
        if not (np.isfinite(self.inflation_s) and self.inflation_s >= 0):
            raise ValueError(f"SinkParams.inflation_s must be >= 0, not {self.inflation_s!r}")
        if not 0 < self.brake_min_fraction <= 1:
            raise ValueError("SinkParams.brake_min_fraction must be in (0, 1]")
        dt = self.deploy_time
        if not (dt == -1 or (np.isfinite(dt) and dt >= 0)):
            raise ValueError(f"SinkParams.deploy_time must be -1 or >= 0, not {self.deploy_time!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"SinkParams.substeps must be an integer >= 1, not {self.substeps!r}")

    @property
    def cda_open(self) -> float:
        """Drag area of the open canopy without braking (m²)."""
        return self.cd_open * self.area_open

    @property
    def v_open(self) -> float:
        """Open-canopy sink rate (m/s), sqrt(2 m g / (rho Cd A)) = 4.871 at the defaults."""
        return float(np.sqrt(2 * self.mass * self.g / (self.rho * self.cda_open)))

    @property
    def brake_max(self) -> float:
        """Largest brake command (m/s): the sink rate falls to brake_min_fraction · v_open."""
        return self.v_open * (1.0 - self.brake_min_fraction)


@dataclass(frozen=True)
class OnboardModel:
    """What the onboard software believes about its plant (validated once; units in the names).

    kind "linear" | "unicycle"; sink_open_mps: sink rate of the open canopy unbraked;
    sink_min_mps: the sink rate at full brake; v_max_mps, omega_max_radps: command bounds;
    v_min_mps: the lowest forward speed the plant flies (0: it can stop); response_s: time
    constant of the commands (0: applied at once); noise_fraction: actuator noise σ as a
    fraction of each command bound; wind_sigma_mps: the wind's σ per axis; wind_tau_s: its
    correlation time (0: white from step to step, as the plants draw it); body_radius_m,
    body_height_m: the body (δ, δ_z); kappa: coverage factor κ of the margins;
    landed_altitude_m: the landed rule; drag: the vertical drag model of the filters.
    """

    kind: str = "unicycle"
    sink_open_mps: float = 4.871  # the report's 4.87 m/s: sqrt(2 m g / (ρ Cd A)) at its values
    sink_min_mps: float = 1.218  # 25 % of it, full brake
    v_max_mps: float = 13.0
    omega_max_radps: float = math.pi / 6
    v_min_mps: float = 0.0
    response_s: float = 0.0
    noise_fraction: float = 0.1 / 3.0  # report: 10 % of the bound at coverage 3
    wind_sigma_mps: float = 1.0
    wind_tau_s: float = 0.0
    body_radius_m: float = 5.0
    body_height_m: float = 10.0
    kappa: float = 3.0
    landed_altitude_m: float = 0.5
    drag: SinkParams = field(default_factory=lambda: SinkParams())

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "unicycle"):
            raise ValueError(f"OnboardModel.kind must be linear or unicycle, not {self.kind!r}")
        if not isinstance(self.drag, SinkParams):
            raise ValueError("OnboardModel.drag must be a SinkParams")
        for f in fields(self):
            if f.name in ("kind", "drag"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise TypeError(f"OnboardModel.{f.name} must be a number, not {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"OnboardModel.{f.name} must be finite and >= 0, not {value!r}")
        for name in ("sink_open_mps", "sink_min_mps", "v_max_mps", "omega_max_radps",
                     "body_radius_m", "body_height_m"):  # fmt: skip
            if getattr(self, name) <= 0:
                raise ValueError(f"OnboardModel.{name} must be > 0, not {getattr(self, name)!r}")
        if self.sink_min_mps > self.sink_open_mps:
            raise ValueError(f"OnboardModel: sink_min_mps {self.sink_min_mps} exceeds "
                             f"sink_open_mps {self.sink_open_mps}")  # fmt: skip
        if self.v_min_mps > self.v_max_mps:
            raise ValueError(f"OnboardModel: v_min_mps {self.v_min_mps} exceeds v_max_mps "
                             f"{self.v_max_mps}")  # fmt: skip

    @property
    def brake_max_mps(self) -> float:
        """The largest useful brake command: the sink rate falls to sink_min_mps."""
        return self.sink_open_mps - self.sink_min_mps

    def wind_drift_m(self, steps: int, dt: float) -> float:
        """κ times the σ (per axis) of the displacement the wind's turbulence causes over
        ``steps`` steps of ``dt`` s, as the plants draw it: constant over a step, a first-order
        Gauss–Markov sequence between steps (ρ = exp(−dt/τ); white for τ = 0), so

            Var = σ² dt² (n + 2 Σ_{m=1}^{n−1} (n − m) ρ^m),

        κ σ dt √n for white wind, κ σ dt n for a frozen gust (τ → ∞). One step gives the push
        w_s = κ σ dt of the cells."""
        n = int(steps)
        if n < 0:
            raise ValueError(f"steps must be >= 0, not {steps}")
        if n == 0:
            return 0.0
        rho = math.exp(-dt / self.wind_tau_s) if self.wind_tau_s > 0 else 0.0
        lags = np.arange(1, n)
        var = n + 2.0 * float(np.sum((n - lags) * rho ** lags))
        return self.kappa * self.wind_sigma_mps * dt * math.sqrt(var)

    def response_steps(self, dt: float) -> int:
        """Steps before the agent can fly against a push from any direction: one for the
        linear kind (any velocity, at once); for a unicycle, which flies forward only, one more
        per step of the worst turn, ⌈π / (ω_max dt)⌉ (facing away, it turns round first)."""
        if self.kind == "linear":
            return 1
        return 1 + math.ceil(math.pi / (self.omega_max_radps * dt) - 1e-9)

    def landed_push_m(self, dt: float) -> float:
        """The wind's push a landed canopy is kept clear by: the drift over
        :meth:`response_steps` (a landed canopy does not move, so the agent, not the pair, must
        get away from it; 6 steps of turning at ω_max = π/6 rad/s and dt = 1 s: √7 w_s)."""
        return self.wind_drift_m(self.response_steps(dt), dt)


def of_kind(model: OnboardModel | None, kind: str, owner: str) -> OnboardModel:
    """``model``, or the report's of this ``kind`` when None; checked to be of ``kind`` (for the
    configs that take the onboard model: ``owner`` names them in the error)."""
    if model is None:
        return OnboardModel(kind=kind)
    if not isinstance(model, OnboardModel) or model.kind != kind:
        raise ValueError(f"{owner}.model must be an OnboardModel of kind {kind}, not {model!r}")
    return model


class ModelNames:
    """The onboard model's values under the names of the control laws and filter equations,
    for a config that holds it as ``model``."""

    model: OnboardModel

    @property
    def v_max(self) -> float:
        return self.model.v_max_mps

    @property
    def omega_max(self) -> float:
        return self.model.omega_max_radps

    @property
    def sink_open_mps(self) -> float:
        return self.model.sink_open_mps

    @property
    def sink_min_mps(self) -> float:
        return self.model.sink_min_mps

    @property
    def noise_fraction(self) -> float:
        return self.model.noise_fraction

    @property
    def wind_sigma_mps(self) -> float:
        return self.model.wind_sigma_mps

    @property
    def sink(self) -> SinkParams:
        return self.model.drag
