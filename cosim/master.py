"""The co-simulation master (DESIGN §4): integer-nanosecond time, Jacobi sample-and-hold steps.

One step k -> k+1:
  1. every plant instance steps from t_k to t_k+1 with the commands computed at t_k;
  2. truth is read; sensors produce GPS fixes, compass and relative measurements; the network
     produces this step's communication graph;
  3-6. the onboard software computes the commands for the next step (for now the ``direct``
     baseline of :mod:`controllers.direct`; the report's chain plugs in here);
  7. observers (recorder, safety monitor, metrics, progress) see everything of this step.
Roles (libcosim's vocabulary): members are stepped (plants, environment, onboard blocks),
observers only read, events (manipulators) only change the environment at scheduled times.
The run ends when every agent has landed or at ``run.end_s``.
"""

from __future__ import annotations

import difflib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from .onboard import ModelReport, build_blocks, model_for
from .plant.build import ensure_fmu
from .plant.contract import (
    KIND_INPUTS,
    OUTPUTS,
    WIND_INPUTS,
    ContractError,
    PhaseMap,
    check_contract,
)
from .plant.fmu import FmuFile, PlantArray, PlantError
from .scenario import Scenario, ScenarioError, to_ns
from .world.environment import Events, Network, SensorFrame, Sensors, WindField
from .world.landing import landing_errors
from .world.randomness import fmu_seed, generator
from .world.safety import Encounter, SafetyMonitor

__all__ = ["RunResult", "StepView", "Observer", "Plant", "place_release", "run"]

NS = 1_000_000_000
TRUTH_FIELDS = OUTPUTS  # x y z vx vy vz heading phase


@dataclass
class StepView:
    """Everything of one step, as the observers see it (arrays are read-only views)."""

    k: int
    t_ns: int
    truth: np.ndarray  # (N, 8): x y z vx vy vz heading phase
    previous: np.ndarray  # (N, 3) positions at the previous step
    commands: np.ndarray  # (N, 3) commands computed at this step for the next one
    wind: np.ndarray  # (N, 3) wind inputs applied over the step that ended here
    sensors: SensorFrame
    links: np.ndarray  # (E, 2)
    encounters: list[Encounter]
    events: list[tuple[str, str, int | None]]  # (level, text, agent)
    beliefs: Any = None  # controllers.localization.LocalizationOutput, when localization runs
    avoidance: Any = None  # controllers.avoidance.AvoidanceOutput, when avoidance runs
    guidance: Any = None  # controllers.guidance.GuidanceOutput, when a guidance mode runs
    safety: SafetyFigures = None  # type: ignore[assignment]  # the safety monitor's, so far


class SafetyFigures(NamedTuple):
    """The safety monitor's figures so far (read by the observers, never the monitor)."""

    min_separation_m: float  # inf until two agents have been seen
    collisions: int
    near_misses: int


@dataclass(frozen=True)
class RunInfo:
    """What the observers know of a run besides its steps: never the master itself."""

    scenario: Scenario
    n: int
    run_index: int
    end_ns: int
    step_ns: int
    kind: str  # "linear" | "unicycle"
    model: Any  # controllers.model.OnboardModel
    model_report: Any  # cosim.onboard.ModelReport
    fmu: dict[str, str]  # name, guid, generation tool and FMI version of the plant FMU


class Observer(Protocol):
    def start(self, info: RunInfo) -> None: ...
    def observe(self, view: StepView) -> None: ...
    def finish(self, result: RunResult) -> None: ...


@dataclass
class RunResult:
    """What a run produced. ``status``: "ok", "plant_failure" or "interrupted"."""

    status: str
    metrics: dict[str, Any]
    log_path: Path | None = None
    error: str | None = None
    encounters: list[Encounter] = field(default_factory=list)
    steps: int = 0
    end_ns: int = 0  # the simulation time the run ended at
    #: what the user should know of the run (e.g. an onboard model that differs from the plant)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # e.g. the identified onboard model

    @property
    def collided(self) -> bool:
        return self.metrics.get("collisions", 0) > 0


def place_release(
    scenario: Scenario, rng: np.random.Generator, max_tries: int = 10_000
) -> np.ndarray:
    """Release points (N, 3) uniform in the release box, every pair at least
    ``min_separation_m`` apart in 3D. Sequential rejection sampling: a point is accepted only
    when it is clear of every point accepted before, so no later move can create a conflict."""
    s = scenario.swarm
    centre, side = np.array(s.release_m), np.array(s.spread_m)
    points = np.zeros((s.count, 3))
    for i in range(s.count):
        for _ in range(max_tries):
            p = centre + (rng.random(3) - 0.5) * side
            if i == 0 or np.min(np.linalg.norm(points[:i] - p, axis=1)) >= s.min_separation_m:
                points[i] = p
                break
        else:
            raise ScenarioError(
                [f"swarm: cannot place {s.count} agents {s.min_separation_m:g} m apart in a "
                 f"{side[0]:g} x {side[1]:g} x {side[2]:g} m box (placed {i}); enlarge "
                 "swarm.spread_m or lower swarm.min_separation_m"]
            )  # fmt: skip
    return points


#: the contract parameters the master sets for every agent, and what the user sets instead
MASTER_PARAMETERS = {
    "x0": "swarm.release_m and swarm.spread_m (the release box)",
    "y0": "swarm.release_m and swarm.spread_m (the release box)",
    "z0": "swarm.release_m and swarm.spread_m (the release box)",
    "heading0": "nothing: every agent is released heading along +x (0 rad)",
    "seed": "run.seed (each agent's plant seed is derived from it)",
}
#: the built-in plants' parameters that come from other sections of the scenario
BUILTIN_FROM_SCENARIO = {
    "step_s": "plant.step_s", "wind_sigma": "wind.sigma_mps", "wind_tau": "wind.tau_s",
    "wind_mean_x": "wind.mean_mps", "wind_mean_y": "wind.mean_mps", "wind_mean_z": "wind.mean_mps",
}  # fmt: skip


def _builtin_values(scenario: Scenario) -> dict[str, float]:
    """The values of BUILTIN_FROM_SCENARIO for one scenario."""
    w = scenario.wind
    return {"step_s": scenario.plant.step_s, "wind_sigma": w.sigma_mps, "wind_tau": w.tau_s,
            "wind_mean_x": w.mean_mps[0], "wind_mean_y": w.mean_mps[1],
            "wind_mean_z": w.mean_mps[2]}  # fmt: skip


class Plant:
    """The plant FMU of a scenario, instantiated once per agent, with the contract resolved.

    Everything a run checks before its first step happens here, in one place that
    ``cosim validate`` runs too (:meth:`check`): the FMU opened, the contract checked with
    ``[plant.map]``, the kind and ``[plant.phase_values]``, the ``[plant.parameters]`` names,
    the instances initialized. :meth:`truth` translates the FMU's phase values to the
    contract's 0..3; a value outside the map is a :class:`PlantError`.
    """

    def __init__(self, scenario: Scenario, release: np.ndarray, run_index: int = 0):
        builtin = scenario.plant.fmu is None
        path = ensure_fmu(scenario.plant.model) if builtin else scenario.fmu_file()
        self.file = FmuFile(path)
        try:
            self._bind(scenario, builtin)
        except BaseException:
            self.file.close()
            raise
        names = self.names
        extra = dict(scenario.plant.parameters)
        params = []
        for i, p in enumerate(release):
            values: dict[str, float | int | bool] = {names["x0"]: p[0], names["y0"]: p[1],
                                                     names["z0"]: p[2]}  # fmt: skip
            if "heading0" in names:
                values[names["heading0"]] = 0.0
            if "seed" in names:
                values[names["seed"]] = fmu_seed(scenario.run.seed, run_index, i)
            if builtin:
                values.update(_builtin_values(scenario))
            values.update(extra)
            params.append(values)
        try:
            self.array = PlantArray(self.file, self.output_names, self.input_names, params)
        except BaseException:  # e.g. the library does not load: remove the extracted copies
            self.file.close()
            raise
        self.n = len(release)
        self._inputs = np.zeros((self.n, len(self.input_names)))

    def _bind(self, scenario: Scenario, builtin: bool) -> None:
        """The contract names, the kind and the phase map from the FMU's model description and
        the scenario; raises ContractError or ScenarioError listing what does not fit."""
        plant = scenario.plant
        phase_values = None if plant.phase_values is None else plant.phase_values.model_dump()
        report = check_contract(self.file.md, plant.map,
                                kind=plant.model if builtin else plant.kind,
                                phase_values=phase_values)  # fmt: skip
        if not report.fits:
            raise ContractError(report.problems, self.file.name)
        self.kind = report.kind
        self.builtin = builtin
        self.names = names = report.names
        self.phases = PhaseMap(phase_values)
        self.has_heading = "heading" in names
        self.has_wind = all(w in names for w in WIND_INPUTS)
        self.output_names = [names[o] for o in OUTPUTS if o in names]
        self.input_names = [names[i] for i in KIND_INPUTS[self.kind]]
        if self.has_wind:
            self.input_names += [names[w] for w in WIND_INPUTS]
        unknown = [k for k in plant.parameters if k not in self.file.variables]
        if unknown:
            problems = []
            for k in unknown:
                close = difflib.get_close_matches(k, list(self.file.variables), n=3)
                hint = f" (closest: {', '.join(close)})" if close else ""
                problems.append(f"plant.parameters.{k}: {self.file.name} has no {k!r}{hint}")
            raise ScenarioError(problems)
        owned = {names[c]: (c, where) for c, where in MASTER_PARAMETERS.items() if c in names}
        if builtin:
            owned |= {k: (k, where) for k, where in BUILTIN_FROM_SCENARIO.items()}
        clash = [k for k in plant.parameters if k in owned]
        if clash:
            problems = []
            for k in clash:
                contract, where = owned[k]
                what = k if contract == k else f"{k} (the contract's {contract})"
                problems.append(f"plant.parameters.{k}: {what} is set by the master for every "
                                f"agent; set {where} instead")  # fmt: skip
            raise ScenarioError(problems)

    @classmethod
    def check(cls, scenario: Scenario, run_index: int = 0) -> tuple[Plant, np.ndarray]:
        """What a run does before its first step, for agent 0 alone (``cosim validate``): the
        release points placed, the plant built by the same code as a run's, agent 0
        initialized at its release point and its outputs read once (the phase through the
        phase map). Raises what the run would: ScenarioError, ContractError, FmuLoadError,
        PlantError. Returns the (closed) plant and agent 0's truth row (8,)."""
        release = place_release(scenario, generator(scenario.run.seed, run_index, "dispersion"))
        plant = cls(scenario, release[:1], run_index)
        try:
            truth = plant.truth()
        finally:
            plant.close()
        return plant, truth[0]

    def truth(self) -> np.ndarray:
        """(N, 8) x y z vx vy vz heading phase (heading 0 for a plant without one; phase in
        the contract's numbering 0..3)."""
        out = self.array.read()
        truth = out.copy() if self.has_heading else np.insert(out, 6, 0.0, axis=1)
        phase = self.phases.to_contract(truth[:, 7])
        if np.isnan(phase).any():
            self._unknown_phase(truth[:, 7], phase)
        truth[:, 7] = phase
        return truth

    def _unknown_phase(self, values: np.ndarray, phase: np.ndarray) -> None:
        bad = np.flatnonzero(np.isnan(phase))
        i = int(bad[0])
        others = f" ({len(bad)} agents alike)" if len(bad) > 1 else ""
        raise PlantError(self.phases.unknown(values[i], self.names["phase"]) + others,
                         agent=i, fmu=self.file.name, function=f"get {self.names['phase']}",
                         time_s=self.array.t_s,
                         last_log=self.array.instances[i].last_log())  # fmt: skip

    def set_inputs(self, commands: np.ndarray, wind: np.ndarray) -> None:
        self._inputs[:, :3] = commands
        if self.has_wind:
            self._inputs[:, 3:6] = wind
        self.array.write(self._inputs)

    def step(self, t_ns: int, h_ns: int) -> None:
        # time in seconds only at the FMPy boundary; t and h from integer ns, never accumulated
        self.array.step(t_ns / NS, ((t_ns + h_ns) - t_ns) / NS)

    def close(self) -> None:
        self.array.close()
        self.file.close()


class Master:
    """One run of a scenario: members, observers and the stepping algorithm."""

    def __init__(self, scenario: Scenario, observers: list[Observer], run_index: int = 0,
                 plant_factory: Any = None, stop: Any = None):  # fmt: skip
        self.scenario = scenario
        #: an object with is_set() (threading.Event): when set, the run stops between two steps
        self.stop = stop
        #: builds the plant member: (scenario, release (N, 3), run_index) -> Plant-like object
        self.plant_factory = plant_factory or Plant
        self.run_index = run_index
        self.observers = observers
        self.n = scenario.swarm.count
        self.step_ns = scenario.step_ns
        self.end_ns = to_ns(scenario.run.end_s)
        self.release = place_release(
            scenario, generator(scenario.run.seed, run_index, "dispersion")
        )
        self.events = Events(scenario)
        self.sensors = Sensors(scenario, run_index)
        self.network = Network(scenario, run_index)
        self.plant: Plant | None = None
        self.model_report: ModelReport | None = None
        self.model: Any = None  # controllers.model.OnboardModel, once the plant is known
        self.wind: WindField | None = None
        a = scenario.avoidance
        self.safety = SafetyMonitor(self.n, a.body_radius_m, a.body_height_m, a.near_miss_m)
        self.k = 0
        self.t_ns = 0
        self.truth = np.zeros((self.n, 8))
        self.wall_s = 0.0
        self._self_sq = self._others_sq = 0.0
        self._self_count = self._others_count = 0

    def _info(self) -> RunInfo:
        md = getattr(getattr(self.plant, "file", None), "md", None)
        fmu = {} if md is None else {
            "fmu": self.plant.file.name,
            "fmu_guid": str(getattr(md, "guid", None) or getattr(md, "instantiationToken", "")),
            "fmu_generation_tool": str(md.generationTool or ""), "fmi_version": md.fmiVersion,
        }  # fmt: skip
        return RunInfo(self.scenario, self.n, self.run_index, self.end_ns, self.step_ns,
                       self.plant.kind, self.model, self.model_report, fmu)  # fmt: skip

    def _safety(self) -> SafetyFigures:
        m = self.safety
        return SafetyFigures(float(m.min_separation_m), int(m.collisions), int(m.near_misses))

    def _model(self) -> ModelReport:
        """The onboard model of the run (cosim/onboard.py); its warnings are this run's."""
        return model_for(self.scenario, self.plant, self.release, self.run_index)

    def _commands(self, onboard: Any, guidance: Any, avoidance: Any, localization: Any,
                  beliefs: Any, previous: np.ndarray | None
                  ) -> tuple[np.ndarray, Any, Any]:  # fmt: skip
        """The commands for the next step, the avoidance outputs and the guidance outputs.

        previous : (N, 3) the commands being applied (their brake gives the current sink rate).
        """
        if localization is None:
            pos, heading = self.truth[:, :3], self.truth[:, 6]
        elif beliefs is None:  # before the first step: each agent knows only itself
            pos, heading = localization.filters.position, localization.filters.heading
        else:
            pos, heading = beliefs.self_post, beliefs.heading
        if guidance is None or (guidance.cfg.mode == "direct" and avoidance is None):
            return onboard.step(pos, heading), None, None
        from controllers.avoidance import exact_beliefs

        if localization is None:
            mean, cov, known = exact_beliefs(self.truth[:, :3])
        elif beliefs is None:
            n = self.n
            mean, cov, known = np.zeros((n, n, 3)), np.zeros((n, n, 3, 3)), np.eye(n, dtype=bool)
            mean[np.arange(n), np.arange(n)] = pos
            cov[np.arange(n), np.arange(n)] = localization.filters.position_cov
        else:
            mean, cov, known = beliefs.mean, beliefs.cov, beliefs.known
        phase = self.truth[:, 7].astype(int)
        sink = self.model.sink_open_mps - (0.0 if previous is None else previous[:, 2])
        guided = guidance.step(self.t_ns / NS, phase, mean, known, sink, cov)
        if avoidance is None:
            return onboard.step(pos, heading, guided.goals), None, guided
        out = avoidance.step(guided.goals, heading, phase, mean, cov, known)
        return out.commands, out, guided

    def _accumulate_errors(self, out: Any) -> None:
        """Running sums for self_loc_rmse_m and others_loc_rmse_m."""
        truth = self.truth[:, :3]
        open_ = self.truth[:, 7] == 2
        err = out.self_post - truth
        self._self_sq += float(np.sum(err[open_] ** 2))
        self._self_count += int(open_.sum())
        others = out.known & ~np.eye(self.n, dtype=bool)
        i, j = np.nonzero(others)
        if len(i):
            self._others_sq += float(np.sum((out.mean[i, j] - truth[j]) ** 2))
            self._others_count += len(i)

    def _environment(self, k: int, t_ns: int) -> tuple[SensorFrame, np.ndarray]:
        pos = self.truth[:, :3]
        frame = self.sensors.measure(k, pos, self.truth[:, 6], self.events.mask("gps_outage", t_ns))
        links = self.network.links(pos, self.events.mask("link_loss", t_ns))
        return frame, links

    def _event_log(self, t_ns: int, before: np.ndarray | None) -> list[tuple[str, str, int | None]]:
        log: list[tuple[str, str, int | None]] = []
        phase = self.truth[:, 7].astype(int)
        names = {0: "free fall", 1: "canopy opening", 2: "canopy open", 3: "landed"}
        if before is not None:
            for i in np.flatnonzero(phase != before):
                log.append(("INFO", f"chute_{i:02d}: {names.get(phase[i], phase[i])}", int(i)))
        for kind, agents in self.events.starting(t_ns):
            text = {"gps_outage": "GPS lost", "link_loss": "links lost", "gust": "gust"}[kind]
            for i in agents:
                log.append(("WARNING", f"chute_{i:02d}: {text}", int(i)))
        for kind, agents in self.events.ending(t_ns):
            if kind == "gps_outage":
                for i in agents:
                    log.append(("INFO", f"chute_{i:02d}: GPS back", int(i)))
        return log

    def run(self) -> RunResult:
        started = time.perf_counter()
        status, error = "ok", None
        unexpected: BaseException | None = None
        try:
            self.plant = self.plant_factory(self.scenario, self.release, self.run_index)
            self.wind = WindField(self.scenario, self.events, own_turbulence=not self.plant.builtin,
                                  run_index=self.run_index)  # fmt: skip
            self.model_report = self._model()
            self.model = self.model_report.model
            self.info = self._info()
            for obs in self.observers:
                obs.start(self.info)
            self.truth = self.plant.truth()
            previous = self.truth[:, :3].copy()
            wind = np.zeros((self.n, 3))
            frame, links = self._environment(0, 0)
            blocks = build_blocks(self.scenario, self.model, self.truth, self.run_index)
            onboard, localization = blocks.direct, blocks.localization
            avoidance, guidance = blocks.avoidance, blocks.guidance
            beliefs = None
            commands, avoid, guided = self._commands(onboard, guidance, avoidance, localization,
                                                     None, None)  # fmt: skip
            emergency_before = np.zeros(self.n, bool) if avoid is None else avoid.emergency
            view = StepView(0, 0, self.truth, previous, commands, wind, frame, links, [],
                            self._event_log(0, None), beliefs, avoid, guided,
                            self._safety())  # fmt: skip
            for obs in self.observers:
                obs.observe(view)
            while self.t_ns < self.end_ns and not np.all(self.truth[:, 7] == 3):
                if self.stop is not None and self.stop.is_set():
                    raise KeyboardInterrupt
                t0 = self.t_ns
                wind = self.wind.step(t0)
                self.plant.set_inputs(commands, wind)  # 1. step with the commands of t_k
                self.plant.step(t0, self.step_ns)
                self.k += 1
                self.t_ns = t0 + self.step_ns
                phase_before = self.truth[:, 7].astype(int)
                previous = self.truth[:, :3].copy()
                self.truth = self.plant.truth()  # 2. truth, sensors, graph
                frame, links = self._environment(self.k, self.t_ns)
                if localization is not None:  # 3. localization
                    phase_after = self.truth[:, 7].astype(int)
                    beliefs = localization.step(commands, phase_before, phase_after, frame.gps,
                                                frame.gps_valid, frame.compass, frame.rel_pairs,
                                                frame.rel_offset, links)  # fmt: skip
                    self._accumulate_errors(beliefs)
                # 4-6. avoidance, guidance, low level
                commands, avoid, guided = self._commands(
                    onboard, guidance, avoidance, localization, beliefs, commands
                )
                encounters = self.safety.observe(self.t_ns, previous, self.truth[:, :3])
                events = self._event_log(self.t_ns, phase_before)
                if avoid is not None:
                    for i in np.flatnonzero(avoid.emergency & ~emergency_before):
                        events.append(("WARNING", f"chute_{i:02d}: emergency", int(i)))
                    emergency_before = avoid.emergency
                view = StepView(self.k, self.t_ns, self.truth, previous, commands, wind, frame,
                                links, encounters, events, beliefs, avoid, guided,
                                self._safety())  # fmt: skip
                for obs in self.observers:  # 7. observers
                    obs.observe(view)
        except PlantError as err:
            status, error = "plant_failure", str(err)
        except KeyboardInterrupt:
            status, error = "interrupted", "interrupted by the user (SIGINT/SIGTERM)"
        except BaseException as err:  # a bug or bad input found late: finish the log, re-raise
            status, error, unexpected = "error", f"{type(err).__name__}: {err}", err
        finally:
            self.wall_s = time.perf_counter() - started
            if self.plant is not None:
                self.plant.close()
        result = RunResult(status=status, metrics=self.metrics(), error=error,
                           encounters=list(self.safety.encounters), steps=self.k,
                           end_ns=self.t_ns,
                           warnings=list(self.model_report.warnings if self.model_report
                                         else []),
                           notes=list(self.model_report.notes if self.model_report
                                      else []))  # fmt: skip
        failed: BaseException | None = None
        for obs in self.observers:
            try:
                obs.finish(result)
            except Exception as err:  # noqa: BLE001 - the others must still finish
                failed = failed or err
        if unexpected is not None:
            raise unexpected
        if failed is not None:
            raise failed
        return result

    def metrics(self) -> dict[str, Any]:
        s = self.scenario
        pos = self.truth[:, :3]
        landed = self.truth[:, 7] == 3
        centroid_error, rms = landing_errors(pos[:, :2], landed, np.array(s.swarm.target_m))
        return {
            "agents": self.n,
            "landed": int(landed.sum()),
            "steps": self.k,
            "sim_s": self.t_ns / NS,
            "wall_s": self.wall_s,
            "centroid_error_m": centroid_error,
            "rms_to_target_m": rms,
            "min_separation_m": None
            if not np.isfinite(self.safety.min_separation_m)
            else float(self.safety.min_separation_m),
            "collisions": self.safety.collisions,
            "near_misses": self.safety.near_misses,
            "self_loc_rmse_m": float(np.sqrt(self._self_sq / self._self_count))
            if self._self_count
            else None,
            "others_loc_rmse_m": float(np.sqrt(self._others_sq / self._others_count))
            if self._others_count
            else None,
            "seed": s.run.seed,
            "run_index": self.run_index,
        }


def run(scenario: Scenario, *, observers: list[Observer] | None = None, run_index: int = 0,
        record: bool | None = None, log_path: Path | None = None,
        scenario_text: str | None = None, stop: Any = None,
        live: Any = None) -> RunResult:  # fmt: skip
    """Run one scenario; the library function the CLI is a thin layer on.

    record : None = as ``[record] enabled`` says; log_path : overrides ``[record] path``;
    stop : a threading.Event; setting it ends the run cleanly between two steps;
    live : a :class:`cosim.log.live.LiveView`: serve the topics live, paced to its speed.
    """
    from .log.outputs import LogLock, check_writable
    from .log.recorder import layout_path
    from .log.recording import LogObserver

    observers = list(observers or [])
    lock = None
    recording = record if record is not None else scenario.record.enabled
    if live is not None:
        from .log.live import Pacer

        observers.append(Pacer(live.speed))
        if not recording:  # the live view alone, no file
            observers.insert(0, LogObserver(None, scenario_text=scenario_text,
                                            live=(live.host, live.port)))  # fmt: skip
    if recording:
        path = log_path or scenario.log_path()
        # the log claimed and every output checked before anything runs (OutputError)
        lock = LogLock(path).acquire()
        try:
            check_writable(path, "log")
            check_writable(layout_path(path), "layout")
        except BaseException:
            lock.release()
            raise
        observers.insert(0, LogObserver(path, scenario_text=scenario_text,
                                        live=None if live is None else (live.host, live.port)))
    try:
        master = Master(scenario, observers, run_index, stop=stop)
        result = master.run()
    finally:
        if lock is not None:
            lock.release()
    for obs in observers:
        if isinstance(obs, LogObserver) and obs.path is not None:
            result.log_path = obs.path
    return result
