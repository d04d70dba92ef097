"""Localization cost per agent-step at N = 13, 100 and 300 (issue [localization]).

    python bench/localization.py [--steps 60]

The swarm flies at the same density at every N (a jittered grid with 35 m spacing, so that
each agent has a handful of neighbours within the 50 m ranges), with GPS, compass, relative
measurements and the communication graph drawn like the master's sensors; only
``Localization.step`` is timed (KF/EKF, relative measurements, tracking, WLS consensus to
convergence, centroid estimate). Target: the per-agent cost at N = 100 at most 2x that at N = 13
(beliefs limited to the agents one knows).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from controllers.localization import Localization, LocalizationConfig
from controllers.model import OnboardModel
from controllers.selfloc import SelfLocConfig
from controllers.signals import LocalizationInputs

SINK_OPEN_MPS = OnboardModel().sink_open_mps


def swarm(n: int, rng: np.random.Generator) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 35.0
    z = 800.0 + rng.uniform(-20, 20, n)
    return np.column_stack([g + rng.uniform(-5, 5, (n, 2)), z])


def time_localization(n: int, steps: int, kind: str = "unicycle") -> float:
    rng = np.random.default_rng(n)
    pos = swarm(n, rng)
    heading = rng.uniform(-np.pi, np.pi, n)
    cfg = LocalizationConfig(selfloc=SelfLocConfig(kind=kind))
    loc = Localization(cfg, pos + rng.normal(0, 1.7, (n, 3)), heading)
    phase = np.full(n, 2)
    commands = np.column_stack([np.full(n, 3.0), np.full(n, 0.05), np.zeros(n)])
    total = 0.0
    for _ in range(steps):
        dxy = 3.0 * np.column_stack([np.cos(heading), np.sin(heading)])
        pos[:, :2] += dxy + rng.normal(0, 1.0, (n, 2))
        pos[:, 2] -= SINK_OPEN_MPS
        heading = (heading + 0.05 + np.pi) % (2 * np.pi) - np.pi
        gps = pos + rng.normal(0, 5 / 3, (n, 3))
        compass = heading + rng.normal(0, 0.006, n)
        pairs = cKDTree(pos[:, :2]).query_pairs(50.0, output_type="ndarray")
        pairs = np.vstack([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), int)
        offsets = pos[pairs[:, 1]] - pos[pairs[:, 0]] + rng.normal(0, 1 / 3, (len(pairs), 3))
        links = cKDTree(pos).query_pairs(50.0, output_type="ndarray")
        t0 = time.perf_counter()
        inputs = LocalizationInputs(commands, phase, phase, gps, np.ones(n, bool), compass, pairs,
                                    offsets, links)  # fmt: skip
        loc.step(0.0, inputs)
        total += time.perf_counter() - t0
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=60)
    args = parser.parse_args()
    rows = []
    for n in (13, 100, 300):
        steps = args.steps if n <= 100 else max(10, args.steps // 3)
        rows.append((n, steps, time_localization(n, steps)))
    base = rows[0][2] / (rows[0][0] * rows[0][1])
    print("Localization.step, unicycle EKF, consensus to convergence")
    print(f"{'agents':>6} {'steps':>6} {'µs/agent-step':>14} {'vs N=13':>8}")
    for n, steps, total in rows:
        per = total / (n * steps)
        print(f"{n:>6} {steps:>6} {1e6 * per:>14.1f} {per / base:>8.2f}")
    print("target: N=100 at most 2.00x N=13")


if __name__ == "__main__":
    main()
