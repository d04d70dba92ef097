"""The wiring layer (DESIGN §4, "Onboard model"): the onboard model of the plant and every
onboard block, built from the scenario in one place and one way.

**The onboard model** (:class:`controllers.model.OnboardModel`) is what the onboard software
believes about its parachute. It is built once per run and handed to every block:

- built-in plants: from the FMU's own parameters (their start values in its model description,
  after ``[plant.parameters]``): the open sink rate sqrt(2 m g / (ρ Cd A)), the braked one
  (``brake_min_fraction`` of it), the command bounds ``v_max`` / ``omega_max``, the actuator
  noise, and the drag model of the filters;
- a third-party FMU: what ``[onboard]`` declares; with ``onboard.identify = true``, what a probe
  instance of the FMU shows (:mod:`cosim.plant.identify`); otherwise the report's values, with a
  warning that says so;
- a plant steered by its brakes (the ``brakes`` kind: ``plant.model = "parafoil"``, or a
  third-party FMU with ``brake_left``/``brake_right``): flown as a unicycle through the brake
  adapter (``[onboard] adapter = "parafoil-brakes"``, :mod:`controllers.brakes`); the
  adapter's gains and the unicycle's bounds (v_min, v_max, ω_max, the sink rates) are
  identified from the FMU before the run (:mod:`cosim.plant.identify_brakes`), the drag model
  scaled to the sink rates; ``noise_fraction`` is the FMU's own brake noise where it has one;
- every run: the wind σ and correlation time of ``[wind]`` (unless ``onboard.wind_sigma_mps``
  / ``onboard.wind_tau_s`` say otherwise), the body size and κ of ``[avoidance]``.

A value declared in ``[onboard]`` wins; where it differs by more than 10 % from the plant's own
(the FMU's parameters, or the probe), a warning names both, unless ``onboard.mismatch =
"allow"`` (to study a model mismatch on purpose).

**The blocks** are built field by field from the scenario's sections: a config field takes the
value of the section key of the same name (``[guidance]`` for the guidance, ``[lowlevel]`` and
``[avoidance]`` for the avoidance, ...), the few keys named otherwise in the scenario are given
explicitly here, and the onboard model goes whole. Nothing is copied by hand field by field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.model import OnboardModel, SinkParams

from .plant.contract import HEADING, PHASE, POS
from .scenario import Scenario
from .world.randomness import generator

if TYPE_CHECKING:
    from controllers.avoidance import Avoidance, AvoidanceOutput
    from controllers.brakes import BrakeAdapter, BrakeAdapterConfig
    from controllers.direct import DirectGuidance, DirectOutput
    from controllers.guidance import Guidance, GuidanceOutput
    from controllers.localization import Localization, LocalizationOutput
    from controllers.signals import DirectInputs

__all__ = ["ModelReport", "Onboard", "onboard_model", "model_for", "brakes_model", "build_blocks",
           "config_of"]

#: a declared value further than this (relative) from the plant's own gives a warning
MISMATCH = 0.10

#: the OnboardModel fields that [onboard] may declare
DECLARABLE = ("sink_open_mps", "sink_min_mps", "v_max_mps", "omega_max_radps", "v_min_mps",
              "response_s", "noise_fraction", "wind_sigma_mps", "wind_tau_s")  # fmt: skip


@dataclass
class ModelReport:
    """Where each value of the onboard model came from, and the warnings about it."""

    model: OnboardModel
    source: dict[str, str] = field(default_factory=dict)  # field -> "fmu" | "onboard" | ...
    warnings: list[str] = field(default_factory=list)
    identified: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what the user is told, not warned of
    #: the brake adapter's configuration (controllers.brakes.BrakeAdapterConfig) of a plant
    #: of the brakes kind; None: the plant takes the onboard commands itself
    adapter: Any = None

    def metadata(self) -> dict[str, str]:
        """For the log's ``cosim.onboard`` metadata record: every value and its source."""
        out = {}
        for f in dataclasses.fields(self.model):
            value = getattr(self.model, f.name)
            if f.name == "drag":
                value = dataclasses.asdict(value)
            out[f.name] = f"{value} ({self.source.get(f.name, 'default')})"
        for key, value in self.identified.items():
            out[f"identified.{key}"] = repr(value)
        if self.adapter is not None:
            for f in dataclasses.fields(self.adapter):
                out[f"adapter.{f.name}"] = repr(getattr(self.adapter, f.name))
        if self.warnings:
            out["warnings"] = " | ".join(self.warnings)
        return out


def _drag_for(sink_open: float, sink_min: float, base: SinkParams) -> SinkParams:
    """A drag model with ``base``'s mass and air whose open canopy sinks at ``sink_open`` and
    whose full brake at ``sink_min`` (for a plant known by its sink rates alone)."""
    area = 2 * base.mass * base.g / (base.rho * base.cd_open * sink_open**2)
    cda_closed = min(base.cda_closed, 0.5 * base.cd_open * area)
    return dataclasses.replace(base, area_open=area, cda_closed=cda_closed,
                               brake_min_fraction=sink_min / sink_open)  # fmt: skip


def fmu_parameters(variables: Mapping[str, Any], scenario: Scenario) -> dict[str, float]:
    """The plant's parameters as the run sets them: start values, after [plant.parameters]."""
    out: dict[str, float] = {}
    for name, var in variables.items():
        if var.causality == "parameter" and var.start is not None:
            try:
                out[name] = float(var.start)
            except ValueError:
                continue
    out.update({k: float(v) for k, v in scenario.plant.parameters.items()})
    return out


def onboard_model(scenario: Scenario, kind: str, parameters: Mapping[str, float] | None,
                  identified: Mapping[str, float] | None = None) -> ModelReport:  # fmt: skip
    """The onboard model of a run.

    parameters : the built-in plant's parameter values (:func:`fmu_parameters`); None for a
        third-party FMU. identified : what the probe measured (:mod:`cosim.plant.identify`).
    """
    report_default = OnboardModel(kind=kind)
    own: dict[str, float] = {}  # the plant's own values, with their source
    source: dict[str, str] = {}
    drag = report_default.drag
    if parameters is not None:  # built-in: its parameters are the truth of its model
        names = {f.name for f in dataclasses.fields(SinkParams)}
        drag = SinkParams(**{k: v for k, v in parameters.items() if k in names and k != "substeps"})
        own = {"sink_open_mps": drag.v_open, "sink_min_mps": drag.brake_min_fraction * drag.v_open,
               "v_max_mps": parameters["v_max"], "noise_fraction": parameters["noise_fraction"]}
        if "omega_max" in parameters:
            own["omega_max_radps"] = parameters["omega_max"]
        if "v_min" in parameters:
            own["v_min_mps"] = parameters["v_min"]
        source.update(dict.fromkeys(own, "fmu parameters"))
        source["drag"] = "fmu parameters"
    elif identified:
        own = {k: v for k, v in identified.items() if k in DECLARABLE}
        source.update(dict.fromkeys(own, "identified"))
    declared = {k: getattr(scenario.onboard, k) for k in DECLARABLE
                if getattr(scenario.onboard, k) is not None}  # fmt: skip
    warnings = []
    for key, value in declared.items():
        if key in own and not _close(value, own[key]) and scenario.onboard.mismatch == "warn":
            warnings.append(
                f"onboard.{key} = {value:g} differs from the plant's {own[key]:g} "
                f"({source[key]}) by more than {MISMATCH:.0%}; the onboard software flies with "
                f"{value:g} (onboard.mismatch = \"allow\" silences this)"
            )
    values = {**own, **declared}
    source.update(dict.fromkeys(declared, "[onboard]"))
    if parameters is None and not own and not declared:
        r = report_default
        warnings.append(
            f"the onboard model of this third-party plant is the report's ({r.sink_open_mps:g} "
            f"m/s open sink, {r.v_max_mps:g} m/s, {r.omega_max_radps:g} rad/s): declare it in "
            "[onboard] or set onboard.identify = true"
        )
    if parameters is None and ("sink_open_mps" in values or "sink_min_mps" in values):
        drag = _drag_for(values.get("sink_open_mps", report_default.sink_open_mps),
                         values.get("sink_min_mps", report_default.sink_min_mps),
                         report_default.drag)  # fmt: skip
        source["drag"] = "scaled to the sink rates"
    if "wind_sigma_mps" not in values:
        values["wind_sigma_mps"] = scenario.wind.sigma_mps
        source["wind_sigma_mps"] = "[wind]"
    if "wind_tau_s" not in values:
        values["wind_tau_s"] = scenario.wind.tau_s
        source["wind_tau_s"] = "[wind]"
    a = scenario.avoidance
    values.update(body_radius_m=a.body_radius_m, body_height_m=a.body_height_m, kappa=a.kappa)
    source.update(body_radius_m="[avoidance]", body_height_m="[avoidance]", kappa="[avoidance]")
    model = OnboardModel(kind=kind, drag=drag, **values)
    report = ModelReport(model, source, warnings, dict(identified or {}))
    if identified:
        report.notes.append("identified by the probe: " + ", ".join(
            f"{k} = {v:.4g}" for k, v in identified.items()))  # fmt: skip
    return report


def model_for(scenario: Scenario, plant: Any, release: np.ndarray,
              run_index: int = 0) -> ModelReport:  # fmt: skip
    """The onboard model of a run on ``plant`` (a cosim.master.Plant, open or closed): from
    the built-in FMU's parameters; for a third-party FMU from [onboard], and from the probe
    when ``onboard.identify`` is set; for a plant of the brakes kind, identified from the FMU
    with the brake adapter's gains (:func:`brakes_model`)."""
    if plant.kind == "brakes":  # the plant checked that onboard.adapter fits its kind
        return brakes_model(scenario, plant, release, run_index)
    variables = getattr(getattr(plant, "file", None), "variables", None)
    parameters = fmu_parameters(variables, scenario) if plant.builtin and variables else None
    identified = None
    if not plant.builtin and scenario.onboard.identify:
        from .plant.identify import identify

        identified = identify(scenario, release, run_index)
    return onboard_model(scenario, plant.kind, parameters, identified)


#: identifications already made in this process: (FMU file, its stamp, the plant binding, the
#: probe's height) -> identify_brakes' result (a sweep's runs share their plant)
_IDENTIFIED: dict[tuple, dict[str, Any]] = {}


def brakes_model(scenario: Scenario, plant: Any, release: np.ndarray,
                 run_index: int = 0) -> ModelReport:  # fmt: skip
    """The onboard model of a plant of the brakes kind, flown as a unicycle through the brake
    adapter: the bounds and sink rates identified from the FMU (declared [onboard] values win,
    with a warning where they differ), the drag model scaled to the sink rates, and the
    adapter's configuration (``report.adapter``)."""
    from controllers.brakes import BrakeAdapterConfig

    from .plant.identify_brakes import identify_brakes_for

    path = plant.file.path
    stat = path.stat()
    p = scenario.plant
    key = (str(path), stat.st_mtime_ns, stat.st_size, repr(sorted(p.parameters.items())),
           repr(sorted(p.map.items())), repr(p.phase_values), float(release[0, 2]))  # fmt: skip
    if key not in _IDENTIFIED:
        _IDENTIFIED[key] = identify_brakes_for(scenario, release, run_index)
    ident = _IDENTIFIED[key]
    bounds = {k: float(ident[k]) for k in ("v_min_mps", "v_max_mps", "omega_max_radps",
                                          "sink_open_mps", "sink_min_mps")}  # fmt: skip
    noise = None
    name = p.map.get("noise_fraction", "noise_fraction")
    if plant.builtin and name in plant.file.variables:
        noise = fmu_parameters(plant.file.variables, scenario).get(name)
    if noise is not None:
        bounds["noise_fraction"] = noise
    report = onboard_model(scenario, "unicycle", None, bounds)
    if noise is not None:
        report.source["noise_fraction"] = "fmu parameters (the brake noise)"
    report.adapter = BrakeAdapterConfig(
        turn_gain=float(ident["turn_gain"]), speeds=tuple(ident["speeds"]),
        symmetric=tuple(ident["symmetric"]), dt=scenario.run.step_s,
        delta_a_max=float(ident["delta_a_max"]), brake_max=float(ident["brake_max"]))
    report.notes.append(
        f"brake adapter (onboard.adapter = \"parafoil-brakes\"): turn gain "
        f"{report.adapter.turn_gain:.4g} rad/s per rad, |δa| <= {report.adapter.delta_a_max:.3g} "
        f"rad, symmetric brake for {min(ident['speeds']):.3g}-{max(ident['speeds']):.3g} m/s; "
        "brake_cmd is not honoured (the canopy has no sink authority)")  # fmt: skip
    return report


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=MISMATCH, abs_tol=1e-9)


# ---------------------------------------------------------------- the blocks


def config_of(cls: type, *sections: Any, **explicit: Any) -> Any:
    """An instance of the dataclass ``cls`` whose fields take, by name, ``explicit`` values
    first, then the keys of the scenario ``sections`` (pydantic models or mappings), then the
    class's defaults. Two sections that both hold a field must agree on it."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(explicit) - names
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
    values = dict(explicit)
    for section in sections:
        data = section.model_dump() if hasattr(section, "model_dump") else dict(section)
        for key in names & set(data) - set(explicit):
            if key in values and values[key] != data[key]:
                raise ValueError(f"{cls.__name__}.{key}: two sections disagree "
                                 f"({values[key]!r}, {data[key]!r})")  # fmt: skip
            values[key] = data[key]
    return cls(**values)


@dataclass
class Onboard:
    """The onboard blocks of a run (None where switched off)."""

    model: OnboardModel
    direct: DirectGuidance | NoCommands  # NoCommands: guidance mode "none"
    localization: Localization | None = None
    guidance: Guidance | None = None
    avoidance: Avoidance | None = None
    adapter: BrakeAdapter | None = None  # a plant of the brakes kind

    def plant_inputs(self, commands: np.ndarray, heading: np.ndarray,
                     phase: np.ndarray) -> np.ndarray | None:  # fmt: skip
        """The plant's own inputs for the commands (N, 3) just computed: through the brake
        adapter, the brake deflections (N, 2) from the measured headings (N,) and the phases
        (N,) (steerable: open); None without an adapter (the plant takes the commands)."""
        if self.adapter is None:
            return None
        from .plant.contract import OPEN

        return self.adapter.step(commands, heading, np.asarray(phase) == OPEN)

    def commands(self, t_s: float, truth: np.ndarray, beliefs: LocalizationOutput | None,
                 previous: np.ndarray | None
                 ) -> tuple[np.ndarray, AvoidanceOutput | None, GuidanceOutput | None]:  # fmt: skip
        """Steps 4-6 (avoidance, guidance, low level): the commands (N, 3) for the next step,
        the avoidance outputs and the guidance outputs (None where off).

        truth : (N, 8), used only without localization; beliefs : this step's localization
        output (None before the first step: each agent knows only itself); previous : (N, 3)
        the commands being applied (their brake gives the current sink rate).
        """
        from controllers.signals import AvoidanceInputs, Beliefs, DirectInputs, GuidanceInputs

        localization, guidance, avoidance = self.localization, self.guidance, self.avoidance
        wind = None
        if localization is None:
            pos, heading = truth[:, POS], truth[:, HEADING]
        elif beliefs is None:
            pos, heading = localization.filters.position, localization.filters.heading
        else:
            pos, heading = beliefs.self_post, beliefs.heading
            if localization.cfg.selfloc.estimate_wind:
                wind = beliefs.wind
        if guidance is None or (guidance.cfg.mode == "direct" and avoidance is None):
            direct = self.direct.step(t_s, DirectInputs(pos, heading, None, wind))
            return direct.commands, None, None
        if localization is None:
            believed = Beliefs.exact(truth[:, POS])
        elif beliefs is None:
            believed = Beliefs.own_only(pos, localization.filters.position_cov)
        else:
            believed = beliefs.beliefs
        phase = truth[:, PHASE].astype(int)
        sink = self.model.sink_open_mps - (0.0 if previous is None else previous[:, 2])
        guided = guidance.step(t_s, GuidanceInputs(phase, believed, sink))
        if avoidance is None:
            direct = self.direct.step(t_s, DirectInputs(pos, heading, guided.goals, wind))
            return direct.commands, None, guided
        out = avoidance.step(t_s, AvoidanceInputs(guided.goals, heading, phase, believed, wind))
        return out.commands, out, guided


class NoCommands:
    """Guidance mode "none": zero commands (no steering, no braking)."""

    def step(self, t_s: float, inputs: DirectInputs) -> DirectOutput:
        from controllers.direct import DirectOutput

        return DirectOutput(np.zeros((len(inputs.pos), 3)))


def slot_spacing(scenario: Scenario, model: OnboardModel, landed_push_m: float) -> float:
    """The landing slots' spacing: ``[guidance] slot_spacing_m``, or by default the guidance's
    clearance round a landed canopy (``landed_clearance_m`` + the wind's push over the response
    time) plus two body radii, plus, for an agent that cannot stop (``v_min_mps`` > 0), twice
    the diameter of its tightest loiter circle v_min / ω_max (two neighbours loiter round their
    slots until they land)."""
    g = scenario.guidance
    if g.slot_spacing_m is not None:
        return float(g.slot_spacing_m)
    loiter = model.v_min_mps / model.omega_max_radps if model.kind == "unicycle" else 0.0
    return g.landed_clearance_m + landed_push_m + 2.0 * model.body_radius_m + 4.0 * loiter


def landing_plan(scenario: Scenario, model: OnboardModel, truth: np.ndarray,
                 landed_push_m: float) -> np.ndarray:
    """(N, 2): every agent's landing slot, an offset from the target, made before the release
    from the release positions ``truth`` (N, 8) (:func:`controllers.guidance.assign_slots`)."""
    from controllers.guidance import assign_slots, landing_slots

    spacing = slot_spacing(scenario, model, landed_push_m)
    return assign_slots(truth[:, POS][:, :2], landing_slots(len(truth), spacing))


def build_blocks(scenario: Scenario, model: OnboardModel, truth: np.ndarray,
                 run_index: int = 0, adapter: BrakeAdapterConfig | None = None
                 ) -> Onboard:  # fmt: skip
    """Every onboard block of ``scenario``, flying ``model``; ``truth`` (N, 8) at the start
    (the localization starts from it, perturbed by its initial uncertainty); ``adapter``: the
    brake adapter of a plant of the brakes kind (:attr:`ModelReport.adapter`)."""
    from controllers.avoidance import Avoidance, AvoidanceConfig
    from controllers.direct import DirectGuidance
    from controllers.guidance import Guidance, GuidanceConfig
    from controllers.localization import Localization, LocalizationConfig
    from controllers.selfloc import SelfLocConfig
    from controllers.voronoi import CellConfig

    s = scenario
    kind, dt, target = model.kind, s.run.step_s, tuple(s.swarm.target_m)
    mode = s.guidance.mode
    direct = (NoCommands() if mode == "none" else
              config_of(DirectGuidance, s.lowlevel, kind=kind, target_xy=target, model=model,
                        dt=dt))
    out = Onboard(model=model, direct=direct)
    if adapter is not None:
        from controllers.brakes import BrakeAdapter

        out.adapter = BrakeAdapter(adapter, len(truth))
    if s.localization.enabled:
        selfloc = config_of(SelfLocConfig, s.localization, kind=kind, dt=dt, model=model,
                            gps_sigma_m=s.sensors.gps.sigma_m,
                            compass_sigma_rad=s.sensors.compass.sigma_rad,
                            p0_heading_sigma_rad=s.sensors.compass.sigma_rad)  # fmt: skip
        cfg = config_of(LocalizationConfig, s.localization, selfloc=selfloc,
                        rel_sigma_m=s.sensors.relative.sigma_m)  # fmt: skip
        rng = generator(s.run.seed, run_index, "controller")
        n = len(truth)
        x0 = truth[:, POS] + s.localization.p0_sigma_m * rng.standard_normal((n, 3))
        x0[:, 2] = np.maximum(x0[:, 2], 0.0)
        h0 = truth[:, HEADING] + s.sensors.compass.sigma_rad * rng.standard_normal(n)
        out.localization = Localization(cfg, x0, h0)
    margin = s.avoidance.enabled and s.avoidance.wind_margin
    push = model.wind_drift_m(1, dt) if margin else 0.0  # the wind's push over a step
    landed_push = model.landed_push_m(dt) if margin else 0.0  # ... before it can fly away
    if mode != "none":
        slots: tuple = ()
        if s.guidance.landing == "slots":
            slots = tuple(map(tuple, landing_plan(s, model, truth, landed_push).tolist()))
        out.guidance = Guidance(config_of(GuidanceConfig, s.guidance, target_xy=target, dt=dt,
                                          model=model, landed_push_m=landed_push,
                                          slots=slots))  # fmt: skip
    if s.avoidance.enabled and mode != "none":
        cell = CellConfig.of(model, dt, comm_range_m=s.sensors.relative.range_m,
                             vertical_range_m=s.sensors.relative.vertical_range_m,
                             epsilon=s.avoidance.epsilon_m,
                             landed_obstacles=s.avoidance.landed_obstacles,
                             wind_push_m=push, landed_push_m=landed_push)  # fmt: skip
        out.avoidance = Avoidance(config_of(AvoidanceConfig, s.lowlevel, s.avoidance, kind=kind,
                                            cell=cell, dt=dt, model=model))  # fmt: skip
    return out
