"""Collision avoidance and low-level control of the swarm (report §III-B, §III-D, §IV-D, §IV-E.4,
§IV-F): from each agent's beliefs and its guidance goal to the plant commands.

For every agent i with the canopy open:

1. its cell and lower height limit z_min from its own beliefs (:mod:`controllers.voronoi`);
2. the emergency rule (§IV-E.4): when agents that matter in height are close enough that the
   bodies overlap horizontally (``Cell.near``; the cell has then collapsed or shrunk to a
   sliver, as in the original code's trigger), the goal becomes a point away from them along
   the sum of the vectors from them to i, taken relative to i's own position (the original
   built the point in absolute coordinates, mixing "away from j" with "toward the origin"),
   and the cell is rebuilt without the uncertainty margins (the largest cell available); right
   above (or below) them, where that sum is rounding noise that flips from step to step (a
   unicycle would turn back and forth on the spot and sink onto them), the agent escapes along
   its heading (unicycle) or toward its goal (linear), the agents under it taken as lying just
   behind;
3. the goal is clipped to ``goal_clip_m`` from the agent (the original's 1000 m);
4. the weighted centroid C of the cell with a Gaussian of σ ``pdf_sigma_m`` on the goal, eq. (8)
   (:func:`controllers.lowlevel.weighted_centroid`), or one of its alternatives (``centroid``,
   below);
5. the horizontal command: the linear law (7) toward C with the speed bounded by its norm, or
   the unicycle law (10) toward C pulled back until its truncated ice-cream cone fits the cell;
6. the vertical command (9) from z_min, and the landing brake below ``brake_altitude_m``.

A collapsed cell with nobody close holds the agent still horizontally (the cell is the point
p_i). Agents not yet open, or landed, get zero commands.

Minimum forward speed (``model.v_min_mps`` > 0, issue 15). The unicycle command keeps the held
command's arc and a loiter circle inside the cell (:mod:`controllers.lowlevel`, "Minimum
forward speed"). An agent that cannot stop cannot hold still either: when its cell is collapsed,
or no loiter circle fits it, the emergency rule applies (the cell rebuilt without the
uncertainty margins, as above, the goal unchanged) and the command is recomputed in it; if even
that cell is too small, or collapsed, the agent loiters on its tightest circle (v_min, ±ω_max),
turning toward its goal.

Escape at full rate (``escape_turn``, not in the report; issue 17). Law (10) with the report's
k_ω = ω_max / π turns a unicycle whose goal is behind it at ω_max / 2 at first and ever slower
(a time constant of π / ω_max ≈ 6 s), with v = 0 until it faces the goal: an agent in the
emergency spends 10-20 s turning on the spot. In the report's Fig 4 wind (σ = 3 m/s on every
axis, white from step to step) two such agents random-walk toward each other by ~4.2 m per
axis per step, and 4-6 % of the 13-agent runs ended in a collision at low altitude, with both
agents in the emergency, 25 m apart three steps before and still turning. So a unicycle in
the emergency (v_min = 0) takes :func:`controllers.lowlevel.escape_command` instead of law
(10): the fastest turn toward its escape goal (ω = e / dt within ±ω_max, to the right when the
goal is within 30° of right behind, so that the side does not flip from step to step) and the
fastest forward speed up to v_max cos(e) whose held arc stays in its emergency cell (pushed
out of it by the gusts: does not go deeper out). When no arc fits, or the cell has collapsed,
it takes the forward speed whose arc ends farthest from its nearest neighbour, and stays only
if moving gains no clearance (held still right above a landed canopy, boxed in by it and the
others round it, an agent sank onto it: Table I, unicycle N = 11, seed 2). Better, not yet
safe: README, "Landing safety under wind", has the measured rates.

Escape from a landed canopy's keep-out (``escape_landed``, not in the report; issue 13). The
wind can carry an agent inside the keep-out of a landed canopy (``Cell.inside``) long before
the bodies overlap. Its cell then only lets it move away from that canopy, and inside the
keep-outs of several (a ring of landed canopies round the target) it shrinks to nothing: the
agent holds still while the gusts random-walk it onto one of them. So an agent inside a
keep-out, with no body overlapping (``near`` takes precedence), escapes like the emergency: its
goal is ``goal_clip_m`` away along the sum of the unit vectors from those canopies weighted by
how deep it is inside each (the deepest when they cancel exactly; never the heading rule), and
its cell is rebuilt without the uncertainty margins. Every emergency cell keeps the wind's
one-step push w_s, for peers and landed canopies alike (a cell rebuilt without it let two
escaping agents be carried into each other). With ``escape_clear`` (default; issue 17) the way
out is toward the nearest point clear of every landed keep-out the agent knows
(:func:`controllers.clearance.nearest_clear`; the keep-outs it is inside have the radius their
depth tells, the others the largest of those) instead of along the depth-weighted sum: inside
a ring of canopies that sum swung by up to 180° from step to step as the agent moved, so a
unicycle turned back and forth on the spot until a gust carried it onto one (the 13-agent
windy case, seed 149 with a landing plan); the nearest clear point stays put, through the
ring's widest gap.

Wind (not in the report; issue 13). With the agents' estimates ŵ of the mean wind
(``localization.estimate_wind``), the low level aims where the wind carries the agent onto C
by the end of the step: the linear law (7) commands ``k_p (C − p) − ŵ``, the unicycle law (10)
is aimed at ``C − ŵ dt``. What the agent cannot cancel over the step (:func:`uncancelled_wind`:
a unicycle facing away from the wind drifts by all of it) is added to its cell's margin, like
the push κ σ_w dt of the turbulence (:class:`controllers.voronoi.CellConfig`), so that a
unicycle turning round in a 3 m/s wind is not carried onto a canopy below it.

The point C (``AvoidanceConfig.centroid``)
------------------------------------------
* ``"weighted"`` (default, the report's eq. 8 with Σ = 1e3 I): with σ = 31.6 m wider than the
  cell (R_s = 25 m), C stays close to the plain centroid of the cell, shifted toward the goal by
  only about (R²/4)/σ² ≈ 16 % of the goal's distance (code notes §2.9). It is Lloyd's coverage law
  more than goal seeking: a cell cut short on the goal's side is a repulsion. A neighbour within
  2(s_i + δ̃_i) ≈ 36 m gets its generator shifted by eqs 15–16 and the cell becomes roughly the
  half-disc away from it, whose centroid lies ~8–10 m further away: an agent whose goal is
  beside a landed agent is pushed out to ~36 m from it (where the shift switches off) and
  hovers there (a limit cycle of the shift's switch) instead of reaching its goal, even a goal
  inside its cell.
* ``"goal"``: C is the goal when the cell covers it, eq. (8) otherwise (discontinuous at the
  cell's boundary).
* ``"closest"``: C is the point of the cell nearest to the goal (the σ → 0 limit of eq. 8,
  :func:`controllers.lowlevel.closest_point`): the goal when inside, its projection on the cell
  otherwise. Continuous; every point of the cell is safe to head for (the cell has the margins
  of eqs 13–17), and the linear law (7) with k_p dt ≤ 1 never overshoots it.

Not the default: measured on Table I (N = 3, 5; 4 seeds) both alternatives cut the no-IK
centroid error to 0–2 m but cause collisions (N = 5, seed 2). Landed agents then pack ~10 m
apart around the target, and a late agent descending straight onto them, which learns of them
only R_cv = 50 m above (~10 s before touch-down), finds its (emergency) cell collapsed inside
the ring and cannot leave it. The report's wide density spreads the landed agents to ~36 m and
leaves room. ``pdf_sigma_m`` ≈ 10 m (eq. 8 unchanged) is a middle ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from shapely.geometry import Point, Polygon

from .clearance import nearest_clear
from .lowlevel import (  # noqa: F401 - weighted_centroid: bench/closed_loop.py times the name
    LazyCones,
    UnicycleCommand,
    closest_point,
    escape_command,
    escape_turn_rate,
    heading_error,
    held_arc,
    linear_velocity,
    unicycle_command,
    unicycle_commands,
    vertical_brake,
    weighted_centroid,
    weighted_centroids,
)
from .model import ModelNames, OnboardModel, of_kind
from .signals import AvoidanceInputs, Beliefs
from .voronoi import Cell, CellConfig, agent_cell, believed_landed, cells


def _matmul_dots(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """np.vecdot for numpy < 2: a row times a column in matmul is the same dot."""
    return np.matmul(u[..., None, :], v[..., :, None])[..., 0, 0]


#: the dot of every row of u with v's: for 2-vectors the bits of np.linalg.norm(row)**2
#: (numpy's vecdot, or matmul, checked bit for bit on random rows over seven decades)
_dots = getattr(np, "vecdot", _matmul_dots)

__all__ = ["AvoidanceConfig", "AvoidanceOutput", "Avoidance", "exact_beliefs", "uncancelled_wind"]


@dataclass(frozen=True)
class AvoidanceConfig(ModelNames):
    """Parameters of the avoidance and low-level control (validated once)."""

    kind: str  # "linear" | "unicycle"
    cell: CellConfig
    dt: float = 1.0
    pdf_sigma_m: float = math.sqrt(1e3)  # report: Σ = 1e3 I
    k_p: float = 1.0  # linear gain, <= 1/dt (eq. 22)
    k_v: float = 1.0
    brake_altitude_m: float = 100.0
    emergency: bool = True
    #: an agent inside a landed canopy's keep-out (the wind carried it in) escapes out of it,
    #: like the emergency rule (module docstring)
    escape_landed: bool = True
    goal_clip_m: float = 1000.0
    centroid: str = "weighted"  # "weighted" (eq. 8) | "goal" | "closest" (module docstring)
    #: a unicycle in the emergency escapes at full turn rate and speed (module docstring)
    escape_turn: bool = True
    #: the escape out of landed keep-outs heads for the nearest point clear of all of them
    #: (module docstring); false: along the depth-weighted sum of the directions away
    escape_clear: bool = True
    #: below this altitude (m) an agent in the emergency releases the landing brake and lands
    #: at the open sink rate instead of hanging in the gusts beside the others (0: never)
    emergency_release_m: float = 0.0
    #: the onboard model (command bounds, sink rates; its body, κ and landed rule are the
    #: cell's); default the report's, of this kind
    model: OnboardModel | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "unicycle"):
            raise ValueError(f"kind must be linear or unicycle, not {self.kind!r}")
        object.__setattr__(self, "model", of_kind(self.model, self.kind, "AvoidanceConfig"))
        m, c = self.model, self.cell
        shared = ("body_radius_m", "body_height_m", "kappa", "landed_altitude_m")
        differ = [k for k in shared if getattr(m, k) != getattr(c, k)]
        if differ:
            raise ValueError(f"the cell and the onboard model disagree on {differ}: build the "
                             "cell from the model (CellConfig.of)")  # fmt: skip
        if self.centroid not in ("weighted", "goal", "closest"):
            raise ValueError(f"centroid must be weighted, goal or closest, not {self.centroid!r}")
        if self.k_p * self.dt > 1 + 1e-12:
            raise ValueError(f"k_p = {self.k_p} must be <= 1/dt = {1 / self.dt} (report eq. 22)")
        for name in ("dt", "pdf_sigma_m", "k_p", "k_v", "goal_clip_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if not self.emergency_release_m >= 0:  # also NaN
            raise ValueError("emergency_release_m must be >= 0")


@dataclass
class AvoidanceOutput:
    """The step's avoidance outputs; N agents."""

    commands: np.ndarray  # (N, 3) (vx, vy, brake) or (v, omega, brake)
    cells: list[Cell]
    centroids: np.ndarray  # (N, 2) weighted cell centroids C (own position when none)
    goals: np.ndarray  # (N, 2) the goals after the emergency rule and the clip
    #: unicycle motion predictions (None: linear or not computed), built on first access
    cones: Sequence[Polygon | None]
    z_min: np.ndarray  # (N,)
    emergency: np.ndarray  # (N,) bool
    fitted: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # unicycle cone fit


def exact_beliefs(truth_pos: np.ndarray, sigma_m: float = 1e-3
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """(mean, cov, known) of :meth:`controllers.signals.Beliefs.exact`: beliefs equal to the
    true positions, every agent known, tiny covariance."""
    b = Beliefs.exact(truth_pos, sigma_m)
    return b.mean, b.cov, b.known


def uncancelled_wind(kind: str, heading: np.ndarray, wind: np.ndarray, v_max: float
                     ) -> np.ndarray:  # fmt: skip
    """(N,) m/s: the part of the estimated wind ``wind`` (N, 2) an agent cannot cancel over the
    next step. A unicycle flies forward only (v >= 0 along its heading h): facing into the
    wind (h·w < 0) it can cancel the along-heading part and drifts by the cross part
    ``|w - (h·w) h|``; facing away it drifts by all of ``|w|``. The linear kind flies any
    velocity up to v_max: only ``max(0, |w| - v_max)`` is left."""
    wind = np.asarray(wind, float)
    speed = np.hypot(wind[:, 0], wind[:, 1])
    if kind == "linear":
        return np.maximum(0.0, speed - v_max)
    h = np.column_stack([np.cos(heading), np.sin(heading)])
    along = np.einsum("ij,ij->i", h, wind)
    cross = np.abs(h[:, 0] * wind[:, 1] - h[:, 1] * wind[:, 0])
    return np.where(along < 0.0, np.maximum(cross, speed - v_max), speed)


def _escape_direction(kind: str, heading: float, to_goal: np.ndarray) -> np.ndarray:
    """Unit vector: the heading of a unicycle (it can go at once), else toward the goal (+x when
    the goal is here too)."""
    if kind == "unicycle":
        return np.array([math.cos(heading), math.sin(heading)])
    norm = float(np.linalg.norm(to_goal))
    return to_goal / norm if norm > 1e-9 else np.array([1.0, 0.0])


@dataclass
class Avoidance:
    """The avoidance and low-level block of N agents; :meth:`step` is pure given its inputs."""

    cfg: AvoidanceConfig

    def _emergency_cell(self, i: int, beliefs: np.ndarray, cov: np.ndarray, known: np.ndarray
                        ) -> Cell:  # fmt: skip
        """Agent i's cell without the uncertainty margins (κ = 0), the wind's push kept."""
        c = self.cfg.cell
        return agent_cell(i, beliefs, np.zeros_like(cov), known,
                          replace(c, kappa=0.0, landed_push_m=c.wind_push_m))

    def _way_clear(self, i: int, p: np.ndarray, cell: Cell, beliefs: np.ndarray,
                   cov: np.ndarray) -> np.ndarray | None:  # fmt: skip
        """From ``p`` to the nearest point clear of the keep-outs of the landed canopies agent i
        knows (:func:`controllers.clearance.nearest_clear`); None when that is ``p`` itself.

        A keep-out i is inside has the radius its depth tells, ‖p − p̂_j‖ + depth; the others
        (i outside them) the largest of those: the same margins but the canopy's own σ."""
        c = self.cfg.cell
        inside = np.asarray(cell.inside, int)
        radius = np.hypot(*(p - beliefs[inside, :2]).T) + np.asarray(cell.inside_depth)
        skip = set(cell.inside)
        others = np.asarray([j for j in cell.neighbours if j not in skip], int)
        if len(others):
            down = believed_landed(beliefs[others, 2], cov[others], c.landed_altitude_m, c.kappa)
            others = others[down]
        centres = np.concatenate([beliefs[inside, :2], beliefs[others, :2]])
        radii = np.concatenate([radius, np.full(len(others), float(radius.max()))])
        q = nearest_clear(p, centres, radii)
        way = q - p
        return way if float(np.hypot(way[0], way[1])) > 1e-9 else None

    def _unicycle(self, p: np.ndarray, heading: float, aim: np.ndarray, cell: Cell,
                  v_min: float):  # fmt: skip
        """The unicycle law (10) toward ``aim`` in ``cell`` with the model's bounds."""
        cfg = self.cfg
        return unicycle_command(p, heading, aim, cell.polygon, k_v=cfg.k_v, v_max=cfg.v_max,
                                omega_max=cfg.omega_max, v_min=v_min, dt=cfg.dt)

    def _clear_away(self, p: np.ndarray, heading: float, way: np.ndarray,
                    others: np.ndarray) -> tuple[float, float]:  # fmt: skip
        """(v, ω) of a unicycle in the emergency whose cell has collapsed: the escape's turn
        toward ``way`` and, of the forward speeds up to v_max cos(e), the one whose held arc
        ends farthest from the nearest of ``others`` (its neighbours' believed positions,
        (K, 2)); 0 unless moving gains clearance. Holding still right above a landed canopy,
        its cell collapsed by it and the others round it, it would sink onto it."""
        cfg = self.cfg
        omega = escape_turn_rate(heading, way, cfg.omega_max, cfg.dt)
        v_top = cfg.v_max * math.cos(heading_error(heading, way))
        if v_top <= 0.0 or len(others) == 0:
            return 0.0, omega
        best_v, best = 0.0, float(np.min(np.linalg.norm(others - p, axis=1)))
        for v in np.geomspace(v_top, 1e-2 * v_top, 6):
            end = held_arc(p, heading, float(v), omega, cfg.dt)[0][-1]
            clear = float(np.min(np.linalg.norm(others - end, axis=1)))
            if clear > best + 1e-9:
                best_v, best = float(v), clear
        return best_v, omega

    def _escape(self, p: np.ndarray, heading: float, goal: np.ndarray, cell: Cell,
                beliefs: np.ndarray) -> UnicycleCommand:  # fmt: skip
        """The command of a unicycle in the emergency that can stop: the escape toward its
        goal, away from them (along the heading right above), or, when no arc stays in its
        cell, the one that gains room (its neighbours' believed positions from ``beliefs``)."""
        cfg = self.cfg
        way = goal - p
        cmd = escape_command(p, heading, way, cell.polygon, cfg.v_max, cfg.omega_max, cfg.dt)
        if not cmd.fitted:  # no arc stays in the cell: the one that gains room
            v, omega = self._clear_away(p, heading, way, beliefs[cell.neighbours, :2])
            cmd = replace(cmd, v=v, omega=omega)
        return cmd

    def step(self, t_s: float, inputs: AvoidanceInputs) -> AvoidanceOutput:
        """Commands for the next step, at time ``t_s`` (the inputs: :class:`controllers.
        signals.AvoidanceInputs`; the beliefs must carry their covariances)."""
        goals, heading, phase = inputs.goals, inputs.heading, np.asarray(inputs.phase)
        mean, cov, known = inputs.beliefs.mean, inputs.beliefs.cov, inputs.beliefs.known
        if cov is None:
            raise ValueError("the avoidance needs the beliefs' covariances")
        wind = None if inputs.wind is None else np.asarray(inputs.wind, float)
        cfg = self.cfg
        n = len(goals)
        own = np.einsum("iik->ik", mean)
        active = phase == 2
        drift = None
        if wind is not None:  # the cell also keeps room for the wind the agent cannot cancel
            drift = np.where(active, uncancelled_wind(cfg.kind, heading, wind, cfg.v_max), 0.0)
            drift = drift * cfg.dt
        all_cells = cells(mean, cov, known, cfg.cell, drift_m=drift)
        commands = np.zeros((n, 3))
        centroids = own[:, :2].copy()
        used = np.asarray(goals, float).copy()
        cones: list[Polygon | None] = [None] * n
        emergency = np.zeros(n, bool)
        fitted = np.zeros(n, bool)
        z_min = np.array([c.z_min for c in all_cells])
        v_min = cfg.model.v_min_mps if cfg.kind == "unicycle" else 0.0
        # each agent's cell and goal (the emergency rule, the clip); the weighted centroids of
        # them all at once (eq. 8); then each agent's command toward its point C
        steer: list[tuple[int, Cell, np.ndarray]] = []  # (agent, its cell, its goal)
        weighted: list[int] = []  # the entries of steer whose C is the weighted centroid
        # the goals' distances, all at once (the same dot as np.linalg.norm's, row by row); an
        # agent whose goal the emergency rule moves measures its own
        off = used - own[:, :2]
        dists = np.sqrt(_dots(off, off)).tolist()
        for i in np.flatnonzero(active).tolist():
            cell = all_cells[i]
            p = own[i, :2]
            goal = used[i]
            escape = cfg.escape_landed and bool(cell.inside) and not cell.near
            close = cell.near if not escape else cell.inside
            dist = dists[i]
            if close and cfg.emergency:
                beliefs_i = mean[i]
                if escape:  # out of the keep-outs, the deepest first
                    v = p - mean[i, close, :2]
                    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
                    depth = np.asarray(cell.inside_depth)
                    away = None
                    if cfg.escape_clear:
                        away = self._way_clear(i, p, cell, mean[i], cov[i])
                    if away is None:
                        away = np.sum(depth[:, None] * v, axis=0)
                    if float(np.linalg.norm(away)) < 1e-6 * float(depth.max()):
                        away = v[int(np.argmax(depth))]  # opposite ones cancel: the deepest
                else:
                    away = np.sum(p - mean[i, close, :2], axis=0)
                norm = float(np.linalg.norm(away))
                if not escape and norm < 0.5 * cfg.cell.body_radius_m:
                    # right above (or below) them: "away" is rounding noise and would flip from
                    # step to step; escape along the heading (unicycle) or toward the goal, and
                    # take the agents under it as lying just behind that direction
                    away = _escape_direction(cfg.kind, float(heading[i]), goal - p)
                    norm = 1.0
                    beliefs_i = mean[i].copy()
                    under = [
                        j
                        for j in close
                        if np.linalg.norm(p - mean[i, j, :2]) < 0.5 * cfg.cell.body_radius_m
                    ]
                    beliefs_i[under, :2] = p - 0.5 * cfg.cell.body_radius_m * away
                goal = p + cfg.goal_clip_m * away / norm
                emergency[i] = True
                cell = self._emergency_cell(i, beliefs_i, cov[i], known[i])
                all_cells[i] = cell
                dist = float(np.linalg.norm(goal - p))
            if dist > cfg.goal_clip_m:
                goal = p + cfg.goal_clip_m * (goal - p) / dist
                used[i] = goal
            elif emergency[i]:
                used[i] = goal
            if cell.collapsed and v_min > 0.0 and cfg.emergency and not emergency[i]:
                cell = self._emergency_cell(i, mean[i], cov[i], known[i])
                all_cells[i] = cell
                emergency[i] = True
            if cell.collapsed:
                if v_min > 0.0:  # it cannot stop: the tightest circle, toward the goal
                    rel = goal - p
                    h = float(heading[i])
                    across = -math.sin(h) * rel[0] + math.cos(h) * rel[1]
                    commands[i, :2] = (v_min, math.copysign(cfg.omega_max, across))
                elif cfg.kind == "unicycle" and emergency[i] and cfg.escape_turn:
                    commands[i, :2] = self._clear_away(p, float(heading[i]), goal - p,
                                                       mean[i, cell.neighbours, :2])
                continue  # hold still horizontally: the cell is the point p_i
            if cfg.centroid == "closest":
                centroids[i] = closest_point(cell.polygon, goal)
            elif cfg.centroid == "goal" and cell.polygon.covers(Point(goal)):
                centroids[i] = goal.copy()
            else:
                weighted.append(len(steer))
            steer.append((i, cell, goal))
        if weighted:
            agents = [steer[k][0] for k in weighted]
            centroids[agents] = weighted_centroids([steer[k][1].polygon for k in weighted],
                                                   used[agents], cfg.pdf_sigma_m)  # their goals
        if cfg.kind == "unicycle" and v_min == 0.0 and steer:
            # the unicycle law of every agent that can stop, at once; then the escapes
            agents = [i for i, _, _ in steer]
            aims = centroids[agents] if wind is None else centroids[agents] - wind[agents] * cfg.dt
            batched = unicycle_commands(own[agents, :2], heading[agents], aims,
                                        [cell.polygon for _, cell, _ in steer], k_v=cfg.k_v,
                                        v_max=cfg.v_max, omega_max=cfg.omega_max,
                                        lazy_cones=True)  # fmt: skip
            if cfg.escape_turn:
                for k, (i, cell, goal) in enumerate(steer):
                    if emergency[i]:
                        batched[k] = self._escape(own[i, :2], float(heading[i]), goal, cell,
                                                  mean[i])  # fmt: skip
            commands[agents, 0] = [cmd.v for cmd in batched]
            commands[agents, 1] = [cmd.omega for cmd in batched]
            fitted[agents] = [cmd.fitted for cmd in batched]
            for i, cmd in zip(agents, batched, strict=True):
                cones[i] = cmd.cone
        for i, cell, _goal in steer if cfg.kind == "linear" or v_min > 0.0 else ():
            p = own[i, :2]
            c = centroids[i]
            if cfg.kind == "linear":  # ground motion u + w: u = k_p (C - p) - w
                aim = c if wind is None else c - wind[i] / cfg.k_p
                commands[i, :2] = linear_velocity(p, aim, cfg.k_p, cfg.v_max, cfg.dt)
            else:  # aim where the wind carries the agent onto C by the end of the step
                aim = c if wind is None else c - wind[i] * cfg.dt
                cmd = self._unicycle(p, float(heading[i]), aim, cell, v_min)
                if not cmd.fitted and cfg.emergency and not emergency[i]:
                    emergency[i] = True  # no loiter circle fits: the emergency cell
                    cell = self._emergency_cell(i, mean[i], cov[i], known[i])
                    all_cells[i] = cell
                    if not cell.collapsed:
                        cmd = self._unicycle(p, float(heading[i]), aim, cell, v_min)
                commands[i, :2] = (cmd.v, cmd.omega)
                cones[i] = cmd.cone
                fitted[i] = cmd.fitted
        brake = vertical_brake(own[:, 2], z_min, cfg.sink_open_mps, cfg.sink_min_mps,
                               cfg.cell.vertical_sensing_range_m, cfg.brake_altitude_m,
                               cfg.brake_altitude_m > 0)  # fmt: skip
        if cfg.emergency_release_m > 0.0:  # in the emergency close to the ground: land now
            brake = np.where(emergency & (own[:, 2] < cfg.emergency_release_m), 0.0, brake)
        commands[:, 2] = np.where(active, brake, 0.0)
        return AvoidanceOutput(commands=commands, cells=all_cells, centroids=centroids,
                               goals=used, cones=LazyCones(cones), z_min=z_min,
                               emergency=emergency, fitted=fitted)  # fmt: skip
