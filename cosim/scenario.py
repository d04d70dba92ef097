"""The scenario file (``scenario.toml``): one strict, typed model (DESIGN §5).

Every section is optional except ``[run]``; the defaults reproduce the report (values from
``shared/reference/original-matlab-code-notes.md`` §1). Loading is strict: unknown or misspelled
keys, wrong types, NaN/inf, out-of-range values, rates that are not integer multiples of
``run.step_s`` and missing files are all reported at once, each with its key path, the value and
what would be valid, as a :class:`ScenarioError` — before any FMU is loaded.

``--set key=value`` overrides any key: the value is read as a TOML value (``3``, ``0.5``,
``[1, 2]``, ``true``, ``"text"``), and a bare word that is not TOML is taken as a string
(``--set plant.model=linear``).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from controllers.model import OnboardModel

__all__ = ["Scenario", "ScenarioError", "load_scenario", "apply_overrides", "to_ns"]

NS_PER_S = 1_000_000_000

#: the report's onboard model: the defaults of [avoidance]'s body and κ
_REPORT = OnboardModel()


class ScenarioError(ValueError):
    """A scenario that cannot run; ``problems`` lists one line per bad key."""

    def __init__(self, problems: Sequence[str], source: str = "scenario"):
        self.problems = list(problems)
        self.source = source
        super().__init__(f"{source}: " + "; ".join(self.problems))

    def __reduce__(self):  # across processes (a sweep's worker) with its problems, not the
        return type(self), (self.problems, self.source)  # message split into characters

    def report(self) -> str:
        lines = [f"{self.source}: {len(self.problems)} problem(s)"]
        lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)


def to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds (the master's time unit)."""
    return round(seconds * NS_PER_S)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Probability = Annotated[float, Field(ge=0, le=1)]
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
#: an LQR weight: a positive number (times I2) or a symmetric 2x2 matrix
Matrix2 = Annotated[
    list[Annotated[list[float], Field(min_length=2, max_length=2)]],
    Field(min_length=2, max_length=2),
]
PositiveOrMatrix = Positive | Matrix2
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


#: the smallest communication step: the onboard software runs once per step (the plant FMUs
#: integrate on their own finer grid), so a smaller one only multiplies the cost
MIN_STEP_S = 1e-3
#: the most steps one run may take (10^7 steps of a 13-agent swarm are about a day of wall time)
MAX_STEPS = 10_000_000
#: a wind or gust speed beyond this is a typing mistake, not weather (the strongest gusts
#: measured at the surface are about 110 m/s; parachutes are dropped below 20 m/s)
MAX_WIND_MPS = 100.0


class RunSection(_Section):
    step_s: Positive = Field(1.0, description="communication step (report: dt = 1 s), >= 1 ms")
    end_s: Positive = Field(600.0, description="end time; the run also ends when all have landed")
    seed: Annotated[int, Field(ge=0, lt=2**63)] = Field(1, description="root seed of the run")
    name: str | None = Field(
        None, description="run name (default: the scenario file's stem); a file name, no folder"
    )

    @field_validator("step_s")
    @classmethod
    def _step_not_tiny(cls, value: float) -> float:
        if value < MIN_STEP_S:
            raise ValueError(
                f"{value!r} is below {MIN_STEP_S:g} s: the onboard software runs once per step "
                "and the plant FMUs integrate on their own finer grid (plant.step_s), so a "
                "smaller step only multiplies the cost"
            )
        return value

    @field_validator("name")
    @classmethod
    def _name_is_a_file_name(cls, value: str | None) -> str | None:
        if value is not None and (not value.strip() or value in {".", ".."} or
                                  any(c in value for c in "/\\\0")):  # fmt: skip
            raise ValueError(
                f"{value!r} is not a file name: it names the log logs/<name>-<seed>.mcap, so it "
                "may hold no '/', '\\' or NUL and may not be '.' or '..' (use record.path to "
                "write the log elsewhere)"
            )
        return value


class SwarmSection(_Section):
    count: Annotated[int, Field(ge=1, le=2000)] = 9
    release_m: Vec3 = [500.0, 500.0, 1000.0]
    spread_m: Annotated[list[NonNegative], Field(min_length=3, max_length=3)] = Field(
        [500.0, 500.0, 500.0], description="side of the uniform release box per axis"
    )
    min_separation_m: NonNegative = Field(
        46.0, description="minimum 3D distance between release points (report: 2δ + 2s + 2κσ)"
    )
    target_m: Vec2 = [0.0, 0.0]
    origin_lla: Vec3 = Field(
        [46.0679, 11.1211, 200.0], description="geodetic origin of the local frame [deg, deg, m]"
    )

    @model_validator(mode="after")
    def _release_above_ground(self) -> SwarmSection:
        lat, lon, _ = self.origin_lla
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(
                f"origin_lla = {self.origin_lla}: latitude in [-90, 90], longitude in [-180, 180]"
            )
        if self.release_m[2] - self.spread_m[2] / 2 < 0:
            raise ValueError(
                f"release box reaches below ground: release_m[2] - spread_m[2] / 2 = "
                f"{self.release_m[2] - self.spread_m[2] / 2:g} (must be >= 0)"
            )
        return self


FmiInteger = Annotated[int, Field(ge=-(2**31), lt=2**31)]


class PhaseValues(_Section):
    """``[plant.phase_values]``: the FMU's value of each contract phase (the keys are the
    contract's phase names, cosim.plant.contract.PHASES), for an FMU that does not number its phases
    0..3. The master translates them; any other value at run time is a plant failure."""

    free_fall: FmiInteger = Field(description="the FMU's value for phase 0, free fall")
    opening: FmiInteger = Field(description="the FMU's value for phase 1, canopy opening")
    open: FmiInteger = Field(description="the FMU's value for phase 2, open and steerable")
    landed: FmiInteger = Field(description="the FMU's value for phase 3, landed")

    @model_validator(mode="after")
    def _distinct(self) -> PhaseValues:
        values = self.model_dump()
        shared = {v: [k for k, w in values.items() if w == v] for v in values.values()}
        twice = [f"{', '.join(keys[:-1])} and {keys[-1]} share the value {v}"
                 for v, keys in shared.items() if len(keys) > 1]  # fmt: skip
        if twice:
            raise ValueError(
                f"duplicate values: {'; '.join(twice)} (each phase needs its own value)"
            )
        return self


class PlantSection(_Section):
    model: Literal["linear", "unicycle", "parafoil"] = Field(
        "unicycle", description="the built-in plant: linear, unicycle, or parafoil (a 6-DOF "
        "parafoil steered by its brakes; needs onboard.adapter = \"parafoil-brakes\")"
    )  # fmt: skip
    fmu: str | None = Field(None, description="path of a plant FMU; replaces the built-in model")
    kind: Literal["linear", "unicycle", "brakes"] | None = Field(
        None, description="kind of a third-party FMU (default: from its command inputs)"
    )
    step_s: Positive = Field(0.01, description="internal integration step of built-in plants")
    parameters: dict[str, float | int | bool] = Field(default_factory=dict)
    map: dict[str, str] = Field(default_factory=dict, description="contract name -> FMU name")
    phase_values: PhaseValues | None = Field(
        None, description="the FMU's value of each phase, when it does not number them 0..3"
    )
    isolation: Literal["none", "process"] = Field(
        "none", description="'process': the plant instances step in worker processes, so that "
        "a crash or hang of the FMU ends the run with a plant failure (exit 3), not the tool"
    )  # fmt: skip
    step_timeout_s: Positive = Field(
        30.0, description="with isolation 'process': a plant call (a step of every instance) "
        "not answered within this wall time is a hang; the run ends with a plant failure"
    )  # fmt: skip

    @field_validator("phase_values")
    @classmethod
    def _phase_values_need_fmu(cls, value: Any, info: ValidationInfo) -> Any:
        if value is not None and "fmu" in info.data and info.data["fmu"] is None:
            raise ValueError("only for plant.fmu (the built-in plants number their phases 0..3)")
        return value


def _wind_bound(value: float, what: str) -> None:
    if abs(value) > MAX_WIND_MPS:
        raise ValueError(
            f"{what} {value:g} m/s is beyond {MAX_WIND_MPS:g} m/s, stronger than any measured "
            "surface gust (about 110 m/s): a typing mistake?"
        )


class WindSection(_Section):
    mean_mps: Vec3 = [0.0, 0.0, 0.0]
    sigma_mps: NonNegative = Field(1.0, description="turbulence σ per axis (report: 1 m per step)")
    tau_s: NonNegative = Field(0.0, description="correlation time; 0 = white, held over a step")

    @field_validator("mean_mps")
    @classmethod
    def _mean_bounded(cls, value: list[float]) -> list[float]:
        for v in value:
            _wind_bound(v, "a mean wind of")
        return value

    @field_validator("sigma_mps")
    @classmethod
    def _sigma_bounded(cls, value: float) -> float:
        _wind_bound(value, "a turbulence σ of")
        return value


class GpsSection(_Section):
    sigma_m: NonNegative = Field(5.0 / 3.0, description="per axis (report: 5 m at coverage 3)")
    probability: Probability = 1.0
    period_s: Positive = 1.0


class CompassSection(_Section):
    sigma_rad: NonNegative = 0.018 / 3.0


class RelativeSection(_Section):
    range_m: Positive = 50.0
    vertical_range_m: Positive = 50.0
    sigma_m: NonNegative = Field(1.0 / 3.0, description="per axis (report: 1 m at coverage 3)")
    probability: Probability = 1.0


class SensorsSection(_Section):
    gps: GpsSection = GpsSection()
    compass: CompassSection = CompassSection()
    relative: RelativeSection = RelativeSection()


class NetworkSection(_Section):
    range_m: Positive = Field(50.0, description="bidirectional links within this 3D distance")
    probability: Probability = Field(1.0, description="per-step probability that a link is up")


class LocalizationSection(_Section):
    enabled: bool = Field(
        True, description="estimate positions onboard; false: guidance uses the true states"
    )
    consensus_iterations: Annotated[int, Field(ge=0, le=100_000)] = Field(
        0, description="WLS consensus rounds per step; 0 = to convergence (report: 999)"
    )
    fusion: Literal["pre-consensus", "covariance-intersection"] = Field(
        "pre-consensus", description="what the next KF/EKF step starts from"
    )
    drop_ratio: Positive = Field(
        3.0, description="drop a tracked agent when its σ exceeds this times one's own σ"
    )
    p0_sigma_m: NonNegative = Field(
        math.sqrt(3.0), description="initial own-position uncertainty per axis (report: P = 3 I)"
    )
    estimate_wind: bool = Field(
        True, description="estimate the mean horizontal wind onboard (two more filter states), "
        "share it and compensate it; false: the report's filter, which assumes still air"
    )
    wind_walk_mps: NonNegative = Field(
        0.02, description="random walk of the estimated wind, m/s per √s"
    )
    wind0_sigma_mps: Positive = Field(
        5.0, description="prior σ of the mean wind per axis, m/s"
    )


class AvoidanceSection(_Section):
    enabled: bool = Field(
        True,
        description="Voronoi cells and motion prediction; false: "
        "the direct guidance flies straight at the goal (comparisons)",
    )
    kappa: NonNegative = Field(_REPORT.kappa,
                               description="coverage factor of the uncertainty margins")
    epsilon_m: Positive = Field(1e-2, description="small guard distance of the cell margins")
    emergency: bool = Field(True, description="the emergency rule of report §IV-E.4")
    landed_obstacles: bool = Field(
        True,
        description="a landed agent is an obstacle (keep out of its body) rather than a peer "
        "(the bisector, with the one-step shift); false: the report's cells",
    )
    wind_margin: bool = Field(
        True, description="the cells keep κ σ_w dt more room, for the wind's push over a step "
        "(σ_w: the onboard model's wind), and landed canopies the push over the agent's "
        "response time; false: the report's cells"
    )
    escape_landed: bool = Field(
        True, description="an agent the wind carried inside a landed canopy's keep-out flies "
        "out of it, like the emergency rule (needs landed_obstacles); false: it holds its cell"
    )
    escape_turn: bool = Field(
        True, description="a unicycle in the emergency turns toward its escape at full rate and "
        "flies away as fast as its emergency cell allows; false: the report's law (10), which "
        "turns on the spot at ω_max/π per radian of heading error"
    )
    escape_clear: bool = Field(
        True, description="the escape out of landed canopies' keep-outs heads for the nearest "
        "point clear of all of them (a stable way out of a ring of canopies); false: along the "
        "depth-weighted sum of the directions away from them, which swings as the agent moves"
    )
    emergency_release_m: NonNegative = Field(
        0.0, description="below this altitude an agent in the emergency releases the landing "
        "brake and lands at the open sink rate (a harder landing instead of hanging in the "
        "gusts beside the others); 0: never, the report's brake"
    )
    body_radius_m: Positive = Field(_REPORT.body_radius_m,
                                    description="horizontal radius δ of a parachute")
    body_height_m: Positive = Field(_REPORT.body_height_m, description="height δ_z of a parachute")
    near_miss_m: NonNegative = Field(
        5.0, description="a near miss: within this margin of a collision, both ways"
    )


class GuidanceSection(_Section):
    mode: Literal["ik", "same", "direct", "none"] = Field(
        "ik",
        description="ik: LQR on the centroid + inverse kinematics with a postural task (the "
        "report's chain); same: every agent applies the centroid's input; direct: the goal of "
        "every agent is the target itself (the baseline); none: no commands (a ballistic drop)",
    )
    horizon: Literal["to-ground", "infinite"] = Field(
        "to-ground",
        description="LQR horizon: the time to reach the ground at the current sink rate "
        "(report eq. 5-6), or the steady-state gain (the original's dlqr)",
    )
    state_weight: PositiveOrMatrix = Field(50.0, description="LQR S: a number (times I2) or 2x2")
    input_weight: PositiveOrMatrix = Field(0.1, description="LQR R: a number (times I2) or 2x2")
    postural_target: Literal["centroid", "target"] = Field(
        "centroid",
        description="IK postural task: each agent toward the desired centroid or the target",
    )
    postural_schedule: Literal["distance", "time"] = Field(
        "distance",
        description="postural weight w = w_max exp(-d / L) in the centroid's distance d to the "
        "target (the report), or the original's logistic in the time since opening",
    )
    postural_weight: NonNegative = Field(1e-3, description="w_max of the postural weight")
    postural_distance_m: Positive = Field(100.0, description="L of the distance schedule")
    postural_rate_per_s: NonNegative = Field(0.05, description="rate of the time schedule")
    damping: Positive = Field(
        1e-3,
        description="IK damping β; in the formation's shape an agent moves the fraction "
        "w²/(w² + β²) toward its postural target per step",
    )
    ik_max_iterations: Annotated[int, Field(ge=1, le=10_000)] = 50
    ik_tolerance_m: Positive = Field(1e-6, description="IK stops when a step moves less")
    landed_clearance_m: NonNegative = Field(
        15.0, description="goals are kept this far from agents believed landed (0: off)"
    )
    landing: Literal["free", "slots"] = Field(
        "free",
        description="free: the report's guidance, the agents land where the centroid law and "
        "the cells put them; slots: a landing plan made before the release, one slot per agent "
        "on a hexagonal lattice centred on the target (assigned to keep the release layout), "
        "and the guidance steers each agent's position less its slot (ik and direct modes)",
    )
    slot_spacing_m: Positive | None = Field(
        None,
        description="spacing of the landing slots; unset: landed_clearance_m + the wind's "
        "push over the response time + 2 body radii (the keep-out of a landed canopy plus a "
        "body, so that a slot is clear of its neighbours' canopies), + 4 v_min / ω_max for an "
        "agent that cannot stop (two neighbours' tightest loiter circles)",
    )
    ik_share: Literal["time-to-ground", "uniform"] = Field(
        "time-to-ground",
        description="IK: the agents share the centroid's correction in proportion to their time "
        "left to the ground, or equally (the report)",
    )

    @field_validator("state_weight", "input_weight", mode="before")
    @classmethod
    def _weight(cls, value: Any, info: ValidationInfo) -> Any:
        from controllers.guidance import weight_matrix

        what = "a positive number (times I2) or a symmetric positive definite 2x2 matrix"
        number = isinstance(value, int | float) and not isinstance(value, bool)
        rows = isinstance(value, list) and all(
            isinstance(row, list)
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            for row in value
        )  # fmt: skip
        if not (number and value > 0) and not rows:
            raise ValueError(f"{value!r} is not {what}")
        if rows:
            weight_matrix(value, info.field_name)  # shape, symmetric, positive definite
        return value


class LowLevelSection(_Section):
    brake_altitude_m: NonNegative = Field(100.0, description="full landing brake below this")
    k_v: Positive = Field(1.0, description="unicycle forward-speed gain (report eq. 10)")
    k_p: Positive = Field(1.0, description="linear gain, k_p <= 1/dt (report eq. 22)")
    pdf_sigma_m: Positive = Field(
        math.sqrt(1e3), description="σ of the Gaussian on the goal for the weighted centroid"
    )
    centroid: Literal["weighted", "goal", "closest"] = Field(
        "weighted",
        description="the point steered to: the weighted centroid of the cell (report eq. 8); "
        "goal: the goal itself when the cell contains it; closest: the cell's point closest to "
        "the goal (experimental: both collide in dense landings)",
    )


class OnboardSection(_Section):
    """What the onboard software believes about its plant, where the plant does not say it
    itself (cosim/onboard.py): unset values come from the built-in FMU's parameters, from the
    probe (identify), or the report's."""

    identify: bool = Field(
        False, description="fly a probe instance of the FMU before the run and take the sink "
        "rates, bounds and response time it shows"
    )
    mismatch: Literal["warn", "allow"] = Field(
        "warn", description="warn when a declared value is more than 10 % off the plant's own"
    )
    adapter: Literal["none", "parafoil-brakes"] = Field(
        "none", description="parafoil-brakes: the unicycle commands of the onboard software "
        "turned into brake deflections for a plant steered by its brakes (the brakes kind; "
        "controllers/brakes.py), its gains and the onboard model identified from the FMU"
    )  # fmt: skip
    sink_open_mps: Positive | None = Field(None, description="open-canopy sink rate")
    sink_min_mps: Positive | None = Field(None, description="sink rate at full brake")
    v_max_mps: Positive | None = Field(None, description="largest forward (horizontal) speed")
    omega_max_radps: Positive | None = Field(None, description="largest turn rate (unicycle)")
    v_min_mps: NonNegative | None = Field(None, description="smallest forward speed (unicycle)")
    response_s: NonNegative | None = Field(None, description="time constant of the commands")
    noise_fraction: NonNegative | None = Field(
        None, description="actuator noise σ as a fraction of each command bound"
    )
    wind_sigma_mps: NonNegative | None = Field(
        None, description="the wind σ the onboard software assumes (default [wind] sigma_mps)"
    )
    wind_tau_s: NonNegative | None = Field(
        None, description="the wind correlation time the onboard software assumes (default "
        "[wind] tau_s)"
    )


#: keys that moved out of a section, and where to
MOVED = {("lowlevel", k): f"onboard.{k}" for k in ("sink_open_mps", "sink_min_mps", "v_max_mps",
                                                    "omega_max_radps")}  # fmt: skip


SceneLayer = Literal["canopies", "labels", "trails", "links", "cells", "cones", "ellipses",
                     "guidance"]
TopicGroup = Literal[
    "truth",
    "commands",
    "sensors",
    "estimates",
    "avoidance",
    "guidance",
    "graph",
    "scene",
    "metrics",
]


class RecordSection(_Section):
    enabled: bool = True
    path: str | None = Field(None, description="default logs/<name>-<seed>.mcap")
    groups: list[TopicGroup] = [
        "truth", "commands", "sensors", "estimates", "avoidance", "guidance", "graph", "scene",
        "metrics",
    ]  # fmt: skip
    decimation: Annotated[int, Field(ge=1)] = Field(1, description="record every k-th step")
    trail_s: NonNegative = Field(60.0, description="length of the trails in the 3D scene")
    per_agent_topics: Annotated[int, Field(ge=0)] = Field(
        50, description="up to this many agents, every agent has its own topics "
        "(/chute_XX/truth, ...); above, each per-agent signal is one /swarm/<signal> topic "
        "holding all agents (/swarm/truth.agents[7].z), so the log keeps under 100 channels")
    scene_detail_agents: Annotated[int, Field(ge=0)] = Field(
        50, description="the 3D scene draws the trail, cell, cone and ellipse of the first this "
        "many agents (every canopy and label whatever the count): they are most of a large "
        "swarm's log")
    belief_agents: Annotated[int, Field(ge=0)] = Field(
        16, description="in a large swarm (above per_agent_topics), /swarm/beliefs holds the "
        "beliefs of the first this many agents only: each agent's beliefs about every agent it "
        "knows are up to N numbers, N² for the swarm, most of a 1000-agent log")
    significant_digits: Annotated[int, Field(ge=0, le=17)] = Field(
        7, description="significant digits of the floats of the JSON topics (7: the precision "
        "of a float32, 0.1 mm at 1 km); 0 writes every digit (the float as computed)")
    plot_series: Annotated[int, Field(ge=1)] = Field(
        16, description="per-agent series in a plot of the layout at most; a larger swarm is "
        "plotted as its min / mean / max")
    scene_decimation: dict[SceneLayer, Annotated[int, Field(ge=1)]] = Field(
        default_factory=dict,
        description="scene layer -> k: write that layer of the 3D scene every k-th recorded "
        "step (canopies, labels, trails, links, cells, cones, ellipses, guidance; default 1)")
    writer: Literal["process", "inline"] = Field(
        "process",
        description='"process" records in a child process (the run uses a second core); '
        '"inline" records in the run\'s own process, for sweeps that give every run one core',
    )


class EventSection(_Section):
    at_s: NonNegative
    kind: Literal["gps_outage", "link_loss", "gust"]
    agents: list[Annotated[int, Field(ge=0)]] | Literal["all"] = "all"
    duration_s: Positive = 1.0
    values: list[float] = Field(default_factory=list, description="gust: wind [x, y, z] m/s")

    @model_validator(mode="after")
    def _values_fit_kind(self) -> EventSection:
        if self.kind == "gust" and len(self.values) != 3:
            raise ValueError(f"a gust needs values = [wx, wy, wz] in m/s, got {self.values}")
        if self.kind != "gust" and self.values:
            raise ValueError(f"{self.kind} takes no values, got {self.values}")
        for v in self.values:
            _wind_bound(v, "a gust of")
        return self


class Scenario(_Section):
    run: RunSection
    swarm: SwarmSection = SwarmSection()
    plant: PlantSection = PlantSection()
    wind: WindSection = WindSection()
    sensors: SensorsSection = SensorsSection()
    network: NetworkSection = NetworkSection()
    localization: LocalizationSection = LocalizationSection()
    avoidance: AvoidanceSection = AvoidanceSection()
    guidance: GuidanceSection = GuidanceSection()
    lowlevel: LowLevelSection = LowLevelSection()
    onboard: OnboardSection = OnboardSection()
    record: RecordSection = RecordSection()
    events: list[EventSection] = Field(default_factory=list)
    #: folder that relative paths are resolved against (not a TOML key)
    base_dir: Path = Field(default=Path("."), exclude=True)
    #: the scenario file's stem, for default names (not a TOML key)
    stem: str = Field(default="scenario", exclude=True)

    @model_validator(mode="after")
    def _adapter_fits_the_builtin_plant(self) -> Scenario:
        if self.plant.fmu is not None:  # a third-party FMU's kind is known once it is opened
            return self
        brakes = self.plant.model == "parafoil"
        if brakes and self.onboard.adapter != "parafoil-brakes":
            raise ValueError("plant.model = \"parafoil\" is steered by its brakes: set "
                             "onboard.adapter = \"parafoil-brakes\"")  # fmt: skip
        if not brakes and self.onboard.adapter != "none":
            raise ValueError(f"onboard.adapter = \"{self.onboard.adapter}\" is for a plant "
                             f"steered by its brakes, not plant.model = "
                             f"\"{self.plant.model}\"")  # fmt: skip
        return self

    @property
    def name(self) -> str:
        return self.run.name or self.stem

    @property
    def step_ns(self) -> int:
        return to_ns(self.run.step_s)

    def fmu_file(self) -> Path | None:
        """``plant.fmu`` with ``~`` expanded, relative to the scenario file's folder."""
        if self.plant.fmu is None:
            return None
        path = Path(self.plant.fmu).expanduser()
        return path if path.is_absolute() else (self.base_dir / path)

    def log_path(self) -> Path:
        """``record.path`` with ``~`` expanded, relative to the working directory; by default
        ``logs/<name>-<seed>.mcap``."""
        if self.record.path:
            path = Path(self.record.path).expanduser()
            return path if path.is_absolute() else Path.cwd() / path
        return Path.cwd() / "logs" / f"{self.name}-{self.run.seed}.mcap"

    def resolved(self) -> dict[str, Any]:
        """The scenario with every default filled in, as plain TOML-compatible data.

        Without ``record.writer``: it says how the log is written, not what it holds (both
        writers write the same bytes), and the log keeps this.
        """
        return self.model_dump(mode="json", exclude_none=True, exclude={"record": {"writer"}})


# ---------------------------------------------------------------- overrides


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``key.path=value`` overrides to a TOML document (a new dict is returned)."""
    import copy

    out = copy.deepcopy(data)
    problems = []
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            problems.append(f"--set {item!r}: expected key.path=value")
            continue
        if "\n" in item or "\r" in item:
            problems.append(f"--set {item!r}: a line break in a value (TOML reads only up to "
                            "it); give the value on one line")  # fmt: skip
            continue
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            if part.isdigit() and isinstance(node, list) and int(part) < len(node):
                node = node[int(part)]
                continue
            child = node.setdefault(part, {}) if isinstance(node, dict) else None
            if not isinstance(child, dict):
                problems.append(f"--set {key}: {part} is not a table")
                break
            node = child
        else:
            last = parts[-1]
            if isinstance(node, list) and last.isdigit() and int(last) < len(node):
                node[int(last)] = _parse_value(value.strip())
            elif isinstance(node, dict):
                node[last] = _parse_value(value.strip())
            else:
                problems.append(f"--set {key}: cannot set {last}")
    if problems:
        raise ScenarioError(problems, "command line")
    return out


# ---------------------------------------------------------------- validation messages


def _fields_at(loc: Sequence[Any]) -> list[str]:
    """Field names of the model section at loc (for 'did you mean')."""
    model: Any = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return []
        annotation = field.annotation
        candidates = [annotation, *getattr(annotation, "__args__", ())]
        for c in candidates:
            if isinstance(c, type) and issubclass(c, BaseModel):
                model = c
                break
            for inner in getattr(c, "__args__", ()):
                if isinstance(inner, type) and issubclass(inner, BaseModel):
                    model = inner
                    break
        else:
            return []
    fields = getattr(model, "model_fields", {})
    return [k for k in fields if k not in {"base_dir", "stem"}]


#: the names pydantic gives the branches of a union in an error's location
_BRANCHES = {"float": "a number", "int": "an integer", "bool": "true or false", "str": "a string",
             "list": "a list", "dict": "a table", "none": "nothing"}  # fmt: skip


def _is_branch(part: Any) -> bool:
    text = str(part)
    return text.startswith("function-") or "[" in text or text in _BRANCHES


def _key(error: dict[str, Any]) -> str:
    """The key path of an error, without the union branches pydantic adds to it."""
    return ".".join(str(p) for p in error["loc"] if not _is_branch(p)) or "(top level)"


def _rank(error: dict[str, Any]) -> int:
    """Which of one key's errors (one per branch of a union) says most about the mistake."""
    kind = error["type"]
    if kind == "finite_number":
        return 0
    if kind == "value_error":
        return 1
    if kind.endswith(("_type", "_parsing")) or kind in {"literal_error", "is_instance_of"}:
        return 3  # only says the value is not of that branch
    return 2  # a bound of the right type (e.g. greater_than)


def _problems(errors: list[dict[str, Any]]) -> list[str]:
    """One problem per mistake: the errors a union gives for one key become one line."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for error in errors:
        groups.setdefault(_key(error), []).append(error)
    out = []
    for key, group in groups.items():
        best = min(group, key=_rank)
        if len(group) == 1 or _rank(best) < 3:
            out.append(_describe(best))
            continue
        kinds = []
        for error in group:
            branch = next((str(p) for p in reversed(error["loc"]) if _is_branch(p)), "")
            if branch.startswith("literal["):
                name = branch.removeprefix("literal[").removesuffix("]").replace(",", " or")
            else:
                name = _BRANCHES.get(branch.split("[")[0], branch)
            if name not in kinds:
                kinds.append(name)
        if "a number" in kinds and "an integer" in kinds:
            kinds.remove("an integer")
        out.append(f"{key} = {best.get('input')!r}: expected {' or '.join(kinds)}")
    return out


def _describe(error: dict[str, Any]) -> str:
    key = _key(error)
    value = error.get("input")
    if error["type"] == "extra_forbidden" and tuple(map(str, error["loc"])) in MOVED:
        return (f"{key}: moved to {MOVED[tuple(map(str, error['loc']))]} (the onboard model; "
                "for the built-in plants it comes from the FMU's parameters)")
    if error["type"] == "extra_forbidden":
        parent = [p for p in error["loc"][:-1]]
        choices = _fields_at(parent)
        close = difflib.get_close_matches(str(error["loc"][-1]), choices, n=1)
        hint = f" (did you mean {'.'.join([*map(str, parent), close[0]])}?)" if close else ""
        return f"{key}: unknown key{hint}; valid keys here: {', '.join(choices)}"
    if error["type"] == "missing":
        return f"{key}: required key is missing"
    message = error["msg"]
    if error["type"] == "value_error":
        return f"{key}: {message.removeprefix('Value error, ')}"
    shown = repr(value) if not isinstance(value, dict) else "a table"
    if error["type"] in {"finite_number"}:
        message = "must be a finite number (no nan or inf)"
    return f"{key} = {shown}: {message}"


def _on_grid(seconds: float, step: float) -> bool:
    ratio = seconds / step
    return abs(ratio - round(ratio)) <= 1e-9 * max(1.0, abs(ratio))


def _check_rates(s: Scenario) -> list[str]:
    step = s.run.step_s
    problems = []
    rates = {"sensors.gps.period_s": s.sensors.gps.period_s, "run.end_s": s.run.end_s}
    for i, event in enumerate(s.events):
        rates[f"events.{i}.at_s"] = event.at_s
        rates[f"events.{i}.duration_s"] = event.duration_s
    for key, value in rates.items():
        if not _on_grid(value, step):
            below = math.floor(value / step) * step
            problems.append(
                f"{key} = {value!r}: not an integer multiple of run.step_s = {step!r} "
                f"(e.g. {max(below, step):g} or {below + step:g})"
            )
    steps = s.run.end_s / step
    if steps > MAX_STEPS:
        problems.append(
            f"run.end_s = {s.run.end_s!r}: {steps:.3g} steps of run.step_s = {step!r}; at most "
            f"{MAX_STEPS:.0e} (about a day of wall time for a small swarm): lower run.end_s or "
            "raise run.step_s"
        )
    for i, event in enumerate(s.events):
        if event.at_s >= s.run.end_s:
            problems.append(
                f"events.{i}.at_s = {event.at_s!r}: the run ends at run.end_s = {s.run.end_s!r}, "
                "so this event would never happen (events start in [0, end_s))"
            )
        if event.agents != "all":
            bad = [a for a in event.agents if a >= s.swarm.count]
            if bad:
                problems.append(
                    f"events.{i}.agents = {event.agents}: agents {bad} do not exist "
                    f"(swarm.count = {s.swarm.count}: valid 0..{s.swarm.count - 1})"
                )
    fmu = s.fmu_file()
    if fmu is not None and not fmu.is_file():
        problems.append(f"plant.fmu = {s.plant.fmu!r}: no such file ({fmu})")
    if s.plant.fmu is None and s.plant.map:
        problems.append("plant.map: only for plant.fmu (the built-in plants fit the contract)")
    return problems


def _attribute(problems: list[str], overrides: Sequence[str]) -> list[str]:
    """Name the ``--set`` a problem comes from: a problem line starts with its key path, and a
    key set on the command line (or a table above it) is the user's word, not the file's."""
    keys = [(item.partition("=")[0].strip(), item) for item in overrides]
    out = []
    for problem in problems:
        key = problem.split(" ", 1)[0].rstrip(":")
        origin = next((item for k, item in reversed(keys)
                       if key == k or key.startswith(k + ".")), None)  # fmt: skip
        out.append(problem if origin is None else f"{problem} (from --set {origin})")
    return out


def validate_data(data: dict[str, Any], base_dir: Path, stem: str, source: str,
                  overrides: Sequence[str] = ()) -> Scenario:  # fmt: skip
    """Validate a TOML document; raise ScenarioError listing every problem.

    overrides : the ``--set`` items already applied to ``data``; the problems they caused say so.
    """
    try:
        scenario = Scenario.model_validate({**data, "base_dir": base_dir, "stem": stem})
    except ValidationError as err:
        problems = _problems(err.errors())
        raise ScenarioError(_attribute(problems, overrides), source) from None
    problems = _check_rates(scenario)
    if problems:
        raise ScenarioError(_attribute(problems, overrides), source)
    return scenario


def load_scenario(path: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Read, override and validate a scenario file (``~`` in its path is expanded)."""
    path = Path(path).expanduser()
    overrides = list(overrides)
    if not path.is_file():
        raise ScenarioError([f"no such scenario file: {path}"], str(path))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError([f"not valid TOML: {err}"], str(path)) from None
    except UnicodeDecodeError:
        raise ScenarioError(["not a text file"], str(path)) from None
    data = apply_overrides(data, overrides)
    return validate_data(data, path.resolve().parent, path.stem, str(path), overrides)
