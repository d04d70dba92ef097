"""Whole runs of the batched onboard chain against the per-agent code it replaced (issue 16 item
3): the distributions of the centroid error, the RMS distance to the target and the minimum
separation over seeds of ``scenarios/paper_unicycle_13.toml``, compared with two-sample tests.

    python bench/equivalence.py [--seeds 20] [--jobs 2] [--escape] [--set KEY=VALUE ...]

Every seed is flown twice, whole (to the last landing, no recording): with the onboard code as
it is, and with the oracles of ``tests/controllers/oracle_*.py`` (the avoidance's and the
guidance's code before issue 16's batching, kept verbatim) switched in by monkeypatching, as
``bench/scale.py --oracle`` does. The oracle avoidance predates the escape at full rate
(``avoidance.escape_turn``, issue 17), its way out of landed keep-outs
(``avoidance.escape_clear``) and the guidance oracle the landing plan (``guidance.landing``),
so both fly with those off (with ``--escape`` they keep the defaults, and the runs with an
emergency or a plan differ by design). It prints
per seed whether the two runs' metrics are bit-identical, then per metric the two means, the
Kolmogorov–Smirnov and Mann–Whitney U p-values (scipy.stats; identical samples give p = 1),
and the largest per-seed difference.
One step of every batched block is checked against its oracle within 1e-9 m by the tests
(``tests/controllers/test_batched_*.py``); whole runs may part ways through rounding at a
discrete decision, which this measures.
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import sys
import time
import warnings
from contextlib import ExitStack
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/ uses the tests' oracles

SCENARIO = ROOT / "scenarios" / "paper_unicycle_13.toml"
METRICS = ("centroid_error_m", "rms_to_target_m", "min_separation_m")


def fly(args: tuple[int, bool, tuple[str, ...]]) -> tuple[int, bool, dict, float]:
    """One whole run: (seed, oracle?, metrics without the wall time, wall s)."""
    seed, oracle, sets = args
    warnings.filterwarnings("ignore")
    from bench.scale import ORACLES, _owner, patched
    from cosim.master import run
    from cosim.scenario import load_scenario

    t0 = time.perf_counter()
    with ExitStack() as stack:
        if oracle:
            for module, cls, attribute, oracle_module in ORACLES:
                stack.enter_context(patched(_owner(module, cls), attribute,
                                            getattr(importlib.import_module(oracle_module),
                                                    attribute)))  # fmt: skip
        s = load_scenario(str(SCENARIO), [f"run.seed={seed}", "record.enabled=false", *sets])
        result = run(s, record=False)
    if result.status != "ok":
        raise SystemExit(f"seed {seed}{' (oracle)' if oracle else ''}: {result.status} "
                         f"{result.error}")  # fmt: skip
    metrics = {k: v for k, v in result.metrics.items() if k != "wall_s"}
    return seed, oracle, metrics, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..S (default 20)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a key of the scenario (repeatable)")  # fmt: skip
    parser.add_argument("--escape", action="store_true",
                        help="keep the escape at full rate on (the oracle has none)")  # fmt: skip
    args = parser.parse_args(argv)
    if not args.escape:
        args.set = ["avoidance.escape_turn=false", "avoidance.escape_clear=false",
                    "guidance.landing=free", *args.set]
    from scipy.stats import ks_2samp, mannwhitneyu

    tasks = [(seed, oracle, tuple(args.set)) for seed in range(1, args.seeds + 1)
             for oracle in (False, True)]  # fmt: skip
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        done = pool.map(fly, tasks, chunksize=1)
    runs = {(seed, oracle): (m, wall) for seed, oracle, m, wall in done}
    seeds = range(1, args.seeds + 1)
    same = [s for s in seeds if runs[s, False][0] == runs[s, True][0]]
    wall_now = sum(runs[s, False][1] for s in seeds)
    wall_oracle = sum(runs[s, True][1] for s in seeds)
    print(f"{args.seeds} seeds of {SCENARIO.name}, flown twice ({time.perf_counter() - t0:.0f} s; "
          f"run wall time now {wall_now:.0f} s, oracle {wall_oracle:.0f} s: "
          f"{wall_oracle / wall_now:.2f}x)")  # fmt: skip
    print(f"metrics bit-identical on {len(same)} of {args.seeds} seeds"
          + ("" if len(same) == args.seeds
             else f" (they differ on {[s for s in seeds if s not in same]})"))  # fmt: skip
    print(f"{'metric':>18} {'mean now':>10} {'mean oracle':>12} {'KS p':>7} {'MWU p':>7} "
          f"{'max |diff|':>11}")  # fmt: skip
    for name in METRICS:
        now = [runs[s, False][0][name] for s in seeds]
        ref = [runs[s, True][0][name] for s in seeds]
        ks = ks_2samp(now, ref).pvalue
        mwu = mannwhitneyu(now, ref).pvalue
        diff = max(abs(a - b) for a, b in zip(now, ref, strict=True))
        print(f"{name:>18} {sum(now) / len(now):>10.3f} {sum(ref) / len(ref):>12.3f} "
              f"{ks:>7.3f} {mwu:>7.3f} {diff:>11.3g}")  # fmt: skip
    collisions = sum(runs[s, o][0]["collisions"] for s in seeds for o in (False, True))
    print(f"collisions over both: {collisions}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
