"""Avoidance cost per agent-step at N = 13 and 100 (issue [avoidance]).

    python bench/avoidance.py [--steps 20] [--repeat 3]

The swarm flies at the same density at every N (a jittered grid with 35 m spacing, so that each
agent has a handful of neighbours within the 50 m ranges), with exact beliefs
(``controllers.signals.Beliefs.exact``) and one goal for everybody, a target 300 m from the
swarm's centre; a simple kinematic plant moves it for --steps steps of 1 s (linear: p += u dt;
unicycle: θ += ω dt, p += v dt h(θ)). Only ``Avoidance.step`` is timed (the beliefs are built
outside the timer); each configuration runs --repeat times and the best is kept.

The split is timed separately on the same inputs, after each step: ``voronoi.cells`` (all
agents), ``lowlevel.weighted_centroid`` and the control law (``linear_velocity`` or
``unicycle_command``) for every agent that has a cell; the rest of the step (emergency cells,
vertical brake, bookkeeping) is what the total has beyond their sum.

Targets: cells + centroid + control ≤ 1 ms per agent-step at N = 13, and the per-agent cost
at N = 100 at most 1.5x that at N = 13.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controllers.avoidance import Avoidance, AvoidanceConfig
from controllers.lowlevel import linear_velocity, unicycle_command, weighted_centroid
from controllers.signals import AvoidanceInputs, Beliefs
from controllers.voronoi import CellConfig, cells

SPACING_M = 35.0
TARGET_M = 300.0


def swarm(n: int, rng: np.random.Generator) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * SPACING_M
    z = 800.0 + rng.uniform(-20, 20, n)
    return np.column_stack([g + rng.uniform(-5, 5, (n, 2)), z])


def run(n: int, kind: str, steps: int) -> dict[str, float]:
    """Seconds spent in the step and in its parts over ``steps`` steps of an N-agent swarm."""
    rng = np.random.default_rng(n)
    pos = swarm(n, rng)
    heading = rng.uniform(-np.pi, np.pi, n)
    target = pos[:, :2].mean(axis=0) + TARGET_M * np.array([np.cos(0.4), np.sin(0.4)])
    goals = np.broadcast_to(target, (n, 2)).copy()
    phase = np.full(n, 2)
    cfg = AvoidanceConfig(kind=kind, cell=CellConfig(), brake_altitude_m=0.0)
    block = Avoidance(cfg)
    t = dict(step=0.0, cells=0.0, centroid=0.0, control=0.0, agents=0)
    for _ in range(steps):
        beliefs = Beliefs.exact(pos)
        t0 = time.perf_counter()
        out = block.step(0.0, AvoidanceInputs(goals, heading, phase, beliefs))
        t["step"] += time.perf_counter() - t0
        # the parts, on the same inputs
        t0 = time.perf_counter()
        cells(beliefs.mean, beliefs.cov, beliefs.known, cfg.cell)
        t["cells"] += time.perf_counter() - t0
        todo = [i for i in range(n) if out.cells[i].polygon is not None]
        t0 = time.perf_counter()
        for i in todo:
            weighted_centroid(out.cells[i].polygon, out.goals[i], cfg.pdf_sigma_m)
        t["centroid"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        for i in todo:
            if kind == "linear":
                linear_velocity(pos[i, :2], out.centroids[i], cfg.k_p, cfg.v_max, cfg.dt)
            else:
                unicycle_command(pos[i, :2], float(heading[i]), out.centroids[i],
                                 out.cells[i].polygon, k_v=cfg.k_v, v_max=cfg.v_max,
                                 omega_max=cfg.omega_max)  # fmt: skip
        t["control"] += time.perf_counter() - t0
        t["agents"] += n
        # kinematic plant, 1 s
        cmd = out.commands
        if kind == "linear":
            pos[:, :2] += cfg.dt * cmd[:, :2]
        else:
            heading = heading + cfg.dt * cmd[:, 1]
            pos[:, :2] += cfg.dt * cmd[:, :1] * np.column_stack([np.cos(heading), np.sin(heading)])
        pos[:, 2] -= cfg.dt * (cfg.sink_open_mps - cmd[:, 2])
    return t


def best(n: int, kind: str, steps: int, repeat: int) -> dict[str, float]:
    runs = [run(n, kind, steps) for _ in range(repeat)]
    out = {k: min(r[k] for r in runs) for k in ("step", "cells", "centroid", "control")}
    out["agents"] = runs[0]["agents"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"Avoidance.step, exact beliefs, {SPACING_M:g} m grid, goal {TARGET_M:g} m away")
    head = ("kind", "agents", "step", "cells", "centroid", "control", "c+c+c", "vs N=13")
    print(f"{head[0]:>9} {head[1]:>6}" + "".join(f" {h:>9}" for h in head[2:]))
    print(f"{'':>16}" + f" {'µs per agent-step':>39}")
    for kind in ("linear", "unicycle"):
        base = None
        for n in (13, 100):
            t = best(n, kind, args.steps, args.repeat)
            us = {k: 1e6 * t[k] / t["agents"] for k in ("step", "cells", "centroid", "control")}
            parts = us["cells"] + us["centroid"] + us["control"]
            base = us["step"] if base is None else base
            row = [us["step"], us["cells"], us["centroid"], us["control"], parts]
            print(f"{kind:>9} {n:>6}" + "".join(f" {v:>9.1f}" for v in row)
                  + f" {us['step'] / base:>9.2f}")  # fmt: skip
    print("targets: cells + centroid + control <= 1000 µs per agent-step at N = 13;")
    print("         step per agent at N = 100 at most 1.50x N = 13")


if __name__ == "__main__":
    main()
