"""Landing safety under wind: a Monte-Carlo campaign of the report's windy cases, until sweeps
exist (issue 13).

    python bench/landing_safety.py [--runs 100] [--conditions sigma3 mean3 mean6]
                                   [--scenarios paper_unicycle_13 paper_linear_9]
                                   [--first-seed 1000] [--workers 2] [--set key=value ...]

Conditions (on top of the scenario):
- ``sigma3``: the report's Fig 4 case, wind σ = 3 m/s per axis, white;
- ``mean3`` / ``mean6``: a mean horizontal wind of 3 / 6 m/s from a random direction (one per
  run, drawn from the run's seed), the scenario's σ otherwise;
- ``calm``: the scenario as it is.

Run k of a condition uses seed ``first_seed + k``, the same for every condition and scenario,
so two invocations that differ by a ``--set`` (``localization.estimate_wind=false``) fly the
same releases and draws. For each scenario and condition it prints: collisions, runs with a
collision, the 95 % upper bound on the collision rate per run (Clopper–Pearson; 3/N when none),
near misses, the 5 % and 50 % quantiles of the minimum separation, and the median and 90 %
quantile of the centroid error, and, with the wind estimated (``localization.estimate_wind``,
the default), the median of the runs' ``wind_error_mps`` (RMS of |ŵ − mean wind| over the
open-canopy agent-steps). Nothing is asserted: this script reports what the tests cannot afford
to run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import beta

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CONDITIONS = ("calm", "sigma3", "mean3", "mean6")


def overrides(condition: str, seed: int) -> list[str]:
    """The scenario keys a condition sets, for the run of ``seed``."""
    if condition == "calm":
        return []
    if condition == "sigma3":
        return ["wind.sigma_mps=3.0"]
    speed = {"mean3": 3.0, "mean6": 6.0}[condition]
    angle = np.random.default_rng([seed, 13]).uniform(0.0, 2.0 * math.pi)
    return [f"wind.mean_mps=[{speed * math.cos(angle)!r}, {speed * math.sin(angle)!r}, 0.0]"]


def one_run(job: tuple[str, str, int, tuple[str, ...]]) -> dict:
    from cosim.master import run
    from cosim.scenario import load_scenario

    name, condition, seed, extra = job
    keys = [f"run.seed={seed}", "record.enabled=false", *overrides(condition, seed), *extra]
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml", keys)
    result = run(s)
    m = dict(result.metrics)
    m.update(scenario=name, condition=condition, status=result.status)
    return m


def q(a: np.ndarray, x: float) -> float:
    return float(np.quantile(a, x)) if len(a) else math.nan


def upper_bound(failures: int, runs: int, level: float = 0.95) -> float:
    """One-sided Clopper–Pearson upper bound on a rate from ``failures`` of ``runs``."""
    if failures >= runs:
        return 1.0
    return float(beta.ppf(level, failures + 1, runs - failures))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--conditions", nargs="+", default=["sigma3", "mean3"], choices=CONDITIONS)
    p.add_argument("--scenarios", nargs="+", default=["paper_unicycle_13", "paper_linear_9"])
    p.add_argument("--first-seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2, help="processes (1: in this one)")
    p.add_argument("--set", dest="extra", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    jobs = [(name, cond, args.first_seed + k, tuple(args.extra))
            for name in args.scenarios for cond in args.conditions for k in range(args.runs)]
    started = time.perf_counter()
    results: list[dict] = []
    pool = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        done = pool.map(one_run, jobs, chunksize=1) if pool else map(one_run, jobs)
        for k, m in enumerate(done, 1):
            results.append(m)
            if k % 10 == 0 or k == len(jobs):
                print(f"  {k}/{len(jobs)} runs, {time.perf_counter() - started:.0f} s",
                      file=sys.stderr, flush=True)  # fmt: skip
    finally:
        if pool:
            pool.shutdown(cancel_futures=True)
    print(f"landing safety: {args.runs} runs per cell, seeds {args.first_seed}.."
          f"{args.first_seed + args.runs - 1}, extra {args.extra or 'none'}")  # fmt: skip
    head = (f"{'scenario':<18} {'condition':<9} {'coll':>4} {'runs':>5} {'95% ub':>7} "
            f"{'near':>5} {'sep p5':>7} {'sep p50':>7} {'err p50':>7} {'err p90':>7} {'wind':>5} "
            f"{'fail':>4}")
    print(head)
    for name in args.scenarios:
        for cond in args.conditions:
            rows = [m for m in results if m["scenario"] == name and m["condition"] == cond]
            ok = [m for m in rows if m["status"] == "ok"]
            coll = sum(m["collisions"] for m in ok)
            with_coll = sum(m["collisions"] > 0 for m in ok)
            near = sum(m["near_misses"] for m in ok)
            sep = np.array([m["min_separation_m"] for m in ok])
            err = np.array([m["centroid_error_m"] for m in ok], float)
            err = err[np.isfinite(err)]
            wind = np.array([m["wind_error_mps"] for m in ok
                             if m.get("wind_error_mps") is not None], float)  # fmt: skip
            print(f"{name:<18} {cond:<9} {coll:>4} {with_coll:>5} "
                  f"{upper_bound(with_coll, len(ok)):>7.3f} {near:>5} {q(sep, 0.05):>7.1f} "
                  f"{q(sep, 0.5):>7.1f} {q(err, 0.5):>7.2f} {q(err, 0.9):>7.2f} "
                  f"{q(wind, 0.5):>5.2f} {len(rows) - len(ok):>4}")  # fmt: skip
    print(f"wall time {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
