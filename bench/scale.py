"""The paper chain at scale (issue 16 items 1, 3, 4): µs per agent-step of every onboard block,
and of the rest of the master, at constant density from 13 to 1000 agents.

    python bench/scale.py [--sizes 13,100,300,1000] [--steps 30] [--record] [--oracle] [--repeat 1]

Each N runs scenarios/paper_unicycle_13.toml (the report's noise, ranges and chain:
localization with consensus, guidance "ik", avoidance, low level) with N agents released in a
box whose horizontal side is 500 m sqrt(N / 13) (500 m at N = 13: the density of the paper's
scenario), 500 m deep, around the same centre; the canopies open from the release
(``plant.parameters.deploy_time = 0``, ``inflation_s = 0``), and the run lasts --steps steps
of 1 s. Recording is off (``--record``: on, with the inline writer, so that its cost is on the
run's core and in the "master" column; the log goes to a temporary folder).

The blocks are timed from outside, by wrapping their methods with perf_counter accumulators
(nothing in the blocks changes): ``Localization.step``, ``Guidance.step``, ``Avoidance.step``
and, inside the avoidance, the cells (``voronoi.cells`` and the emergency cells'
``voronoi.agent_cell``), the weighted centroid and the unicycle law (the functions the
avoidance module calls). "master" is the rest of the step (plant, sensors, network, safety,
observers): the wall time of the steps, from the first step to the last as an observer sees it,
minus the blocks. Every N runs in a fresh child process, so the peak memory (the child's peak
resident set, ``ru_maxrss``, and the growth from after the imports to the end) is that N's.

``--oracle``: every N runs twice, with the onboard code as it is and with the oracles of
tests/controllers/oracle_*.py (the avoidance's and the guidance's code before issue 16's
batching, kept verbatim) switched in by monkeypatching; the two rows side by side ("now" /
"oracle"), and whether the two runs' metrics are bit-identical.

Figures (printed, never asserted: noisy machines). 2-core machine shared with other jobs, 30
steps, recording off, 2026-12-18; µs per agent-step, (ratio to N = 100), the avoidance's parts
inside its column. Before issue 16's batching (the localization then per agent too):

    N     locali.     guidance    avoidance   master     total        cells centroid unicycle  RSS
    13    333 (1.51)  246 (1.19)  711 (1.04)  119 (1.9)  1408 (1.20)  148   277      253       137
    100   221         207         681         63         1171         133   276      245       145
    300   352 (1.60)  284 (1.37)  892 (1.31)  77 (1.23)  1605 (1.37)  172   350      335       195
    1000  376 (1.70)  229 (1.11)  843 (1.24)  67 (1.06)  1515 (1.29)  192   320      297       715

(peak resident set, MB; 1000 agents: 50 s in all. The growth is about N²: the swarm-shaped
beliefs, mean (N, N, 3) and cov (N, N, 3, 3), are 96 MB a copy at N = 1000.)

After batching the cells, the weighted centroids, the unicycle law and the guidance's inverse
kinematics over the agents, ``--oracle --repeat 3`` (best of 3, interleaved; "oracle": the
avoidance and the guidance as before, the rest as now; the run metrics bit-identical at
every N):

    N     code    locali.  guidance    avoidance   master  total        cells centroid unicycle
    13    now     140      192 (1.56)  288 (1.51)  110     728 (1.77)   52    93       120
    13    oracle  144      256 (1.19)  719 (1.02)  120     1240 (1.21)  146   281      257
    100   now     37       123         190         62      412          24    65       88
    100   oracle  37       215         706         64      1023         134   289      257
    300   now     34       110 (0.90)  182 (0.96)  56      382 (0.93)   26    57       88
    300   oracle  34       194 (0.90)  675 (0.96)  55      958 (0.94)   133   272      243
    1000  now     70       111 (0.90)  184 (0.96)  55      420 (1.02)   34    53       85
    1000  oracle  90       196 (0.91)  710 (1.01)  56      1052 (1.03)  160   274      248

(peak RSS 106 / 117 / 175 / 775 MB at N = 13 / 100 / 300 / 1000, the same with the oracle;
1000 agents: 18 s. From 100 agents up the avoidance is 3.7-3.9x faster and the guidance
1.8x; at 13, where the batches are small, 2.5x and 1.3x. The whole chain: 2.5x at 100 and
1000 agents, flat in N from 100 to 1000 but for the localization.)

After the guidance's per-agent loop was batched too (``Guidance.step`` on the guided agents'
rows at once, the IK's energies as batched BLAS dots, the gain tables' Riccati recursion
predicted and checked over the stack), ``--sizes 13,100 --oracle --repeat 3``, 2026-12-18,
the 2-core machine shared with two other jobs (load about 2.7):

    N     code    locali.  guidance    avoidance   master  total
    13    now     147      34          310         122     612
    13    oracle  155      226         762         131     1274
    100   now     39       10          209         67      324
    100   oracle  36       188         679         64      967

(the run metrics bit-identical with the oracle at both N; the guidance was 192 and 123 in the
table above. On this shared machine the 13-agent guidance figure moves by some 20 % from
run to run.)

After the cells' discs were clipped together (the k-th half-plane of every agent at once), the
polygons and Cells made with fewer numpy calls and the beliefs' finiteness checked on the known
ones only, the "cells" column, µs per agent-step, before (the code above) and after, run
alternately on the same shared 2-core machine, 2026-12-18 (``--sizes 13,100 --steps 30
--repeat 3``, nine alternations over the last commits, which moved these figures by less than
the noise; 1000 agents: ``--steps 20``, two alternations, the machine then loaded to about 3);
the range over the runs the other jobs did not visibly disturb:

    N     before  after
    13    48-53   35-39
    100   22-26   8.6-9.3
    1000  37-41   6.6-7.4

(the cells bit-identical: tests/cosim/test_golden_metrics.py unchanged. At 1000 agents two
thirds of the time before went into checking all N² beliefs for NaN, now only the known ones
gathered for the cells; at 13 agents most of what remains is the fixed cost of some 200 numpy
calls on arrays of a few dozen pairs.)

After cutting the avoidance's per-agent Python overhead (the cone hulls built stacked, the
pulled-back goals and the laws on floats, the batched commands stored at once, the checks in
fewer passes; results unchanged to the bit), ``--sizes 13,100 --repeat 3``, 2026-12-18, three
runs interleaved with runs of the code before (median of each column; the machine shared,
load about 2), µs per agent-step, "rest" the avoidance minus its parts:

    N     code    avoidance   cells  centroid  unicycle  rest
    13    before  211         49     89        51        21
    13    after   187         48     84        40        14
    100   before  119         23     53        34        10
    100   after   106         24     52        25        5

(the centroid is bound by its special functions and the far pieces' 24-point rule, numpy
calls on arrays of thousands of elements: it barely moves.)
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/ uses the tests' oracles

SCENARIO = ROOT / "scenarios" / "paper_unicycle_13.toml"
BASE_N, BASE_SIDE_M, DEPTH_M = 13, 500.0, 500.0

#: (column, module, owner class or None, attribute): what is timed; the avoidance's parts are
#: the names controllers.avoidance calls (they run inside Avoidance.step)
BLOCKS = [
    ("localization", "controllers.localization", "Localization", "step"),
    ("guidance", "controllers.guidance", "Guidance", "step"),
    ("avoidance", "controllers.avoidance", "Avoidance", "step"),
]
PARTS = [
    ("cells", "controllers.avoidance", None, "cells"),
    ("cells", "tests.controllers.oracle_avoidance", None, "cells"),
    ("emerg.cells", "controllers.avoidance", None, "agent_cell"),
    ("emerg.cells", "tests.controllers.oracle_avoidance", None, "agent_cell"),
    ("centroid", "controllers.avoidance", None, "weighted_centroids"),  # all agents at once
    ("centroid", "tests.controllers.oracle_avoidance", None, "weighted_centroid"),  # per agent
    ("unicycle", "controllers.avoidance", None, "unicycle_command"),  # per agent
    ("unicycle", "controllers.avoidance", None, "unicycle_commands"),  # all agents at once
    ("unicycle", "tests.controllers.oracle_avoidance", None, "unicycle_command"),
]

#: (module, owner class or None, attribute, oracle module): what --oracle switches in; the
#: oracle module holds the same name (a function, or the class's method as a function)
ORACLES: list[tuple[str, str | None, str, str]] = [
    ("controllers.avoidance", "Avoidance", name, "tests.controllers.oracle_avoidance")
    for name in ("step", "_unicycle", "_emergency_cell")
] + [("controllers.guidance", "Guidance", "step", "tests.controllers.oracle_guidance")]


def overrides(n: int, steps: int, record_dir: str | None) -> list[str]:
    side = BASE_SIDE_M * math.sqrt(n / BASE_N)
    out = [f"swarm.count={n}", f"swarm.spread_m=[{side},{side},{DEPTH_M}]",
           "plant.parameters.deploy_time=0.0", "plant.parameters.inflation_s=0.0",
           f"run.end_s={steps}",
           "guidance.landing=free"]  # (the guidance oracle predates the landing plan) fmt: skip
    if record_dir is None:
        out.append("record.enabled=false")
    else:
        out += ["record.enabled=true", "record.writer=inline",
                f"record.path={Path(record_dir) / f'scale-{n}.mcap'}"]  # fmt: skip
    return out


class Timers:
    """Accumulated seconds per name; ``armed`` False while the start-up runs."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.armed = False

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                if self.armed:
                    self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0

        return timed


@contextmanager
def patched(owner, attribute: str, value):
    before = owner.__dict__[attribute] if isinstance(owner, type) else getattr(owner, attribute)
    setattr(owner, attribute, value)
    try:
        yield
    finally:
        setattr(owner, attribute, before)


def _owner(module: str, cls: str | None):
    mod = importlib.import_module(module)
    return getattr(mod, cls) if cls else mod


class Clock:
    """Observer: the wall time of every step; arms the timers at step 0 (the start-up done)."""

    def __init__(self, timers: Timers) -> None:
        self.timers = timers
        self.times: list[float] = []

    def start(self, info) -> None:
        pass

    def observe(self, view) -> None:
        self.times.append(time.perf_counter())
        self.timers.armed = True

    def finish(self, result) -> None:
        pass


def one(n: int, steps: int, record: bool, oracle: bool) -> dict:
    """One run of N agents in this process: seconds per column, steps, memory."""
    from cosim.master import run
    from cosim.scenario import load_scenario

    timers = Timers()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        if oracle:  # first: the timers wrap what runs
            for module, cls, attribute, oracle_module in ORACLES:
                stack.enter_context(patched(_owner(module, cls), attribute,
                                            getattr(importlib.import_module(oracle_module),
                                                    attribute)))  # fmt: skip
        for name, module, cls, attribute in BLOCKS + PARTS:
            owner = _owner(module, cls)
            stack.enter_context(patched(owner, attribute,
                                        timers.wrap(name, getattr(owner, attribute))))  # fmt: skip
        s = load_scenario(str(SCENARIO), overrides(n, steps, tmp if record else None))
        clock = Clock(timers)
        result = run(s, observers=[clock], record=record)
    assert result.status == "ok", (result.status, result.error)
    wall = clock.times[-1] - clock.times[0]
    blocks = sum(timers.seconds.get(name, 0.0) for name, *_ in BLOCKS)
    seconds = dict(timers.seconds, master=wall - blocks, total=wall)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"n": n, "steps": len(clock.times) - 1, "seconds": seconds,
            "peak_rss_mb": rss / 1024, "rss_growth_mb": (rss - rss0) / 1024,
            "metrics": {k: v for k, v in result.metrics.items() if k != "wall_s"}}  # fmt: skip


def child(n: int, steps: int, record: bool, oracle: bool) -> dict:
    """:func:`one` in a fresh process (its own peak memory)."""
    cmd = [sys.executable, __file__, "--child", str(n), "--steps", str(steps)]
    cmd += ["--record"] * record + ["--oracle"] * oracle
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"N = {n}: the child failed\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


COLUMNS = [name for name, *_ in BLOCKS] + ["master", "total"]
SUB = list(dict.fromkeys(name for name, *_ in PARTS))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="13,100,300,1000",
                        help="agent counts, comma-separated")  # fmt: skip
    parser.add_argument("--steps", type=int, default=30, help="steps of 1 s after the release")
    parser.add_argument("--record", action="store_true", help="record the runs (inline writer)")
    parser.add_argument("--oracle", action="store_true",
                        help="also run with the oracles switched in, side by side")  # fmt: skip
    parser.add_argument("--repeat", type=int, default=1,
                        help="runs per N (and code); the least total is kept")  # fmt: skip
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(one(args.child, args.steps, args.record, args.oracle)))
        return 0
    sizes = [int(v) for v in args.sizes.split(",")]
    variants = [False, True] if args.oracle else [False]
    rows = {}
    for n in sizes:
        for _ in range(args.repeat):  # interleaved; the run with the least total is kept
            for oracle in variants:
                t0 = time.perf_counter()
                r = child(n, args.steps, args.record, oracle)
                r["wall_s"] = time.perf_counter() - t0
                best = rows.get((n, oracle))
                if best is None or r["seconds"]["total"] < best["seconds"]["total"]:
                    rows[n, oracle] = r
                print(f"  N = {n}{' (oracle)' if oracle else ''}: {r['wall_s']:.1f} s",
                      flush=True)  # fmt: skip
    print(f"\nµs per agent-step, {args.steps} steps, recording {'on' if args.record else 'off'}; "
          f"avoidance's parts {', '.join(SUB)} are inside it")  # fmt: skip
    head = f"{'N':>5} {'code':>6} | " + " ".join(f"{c:>12}" for c in COLUMNS) + " | "
    head += " ".join(f"{c:>11}" for c in SUB) + f" | {'peak MB':>8} {'growth MB':>9}"
    print(head)
    for (n, oracle), r in rows.items():
        us = {k: 1e6 * v / (n * r["steps"]) for k, v in r["seconds"].items()}
        print(f"{n:>5} {'oracle' if oracle else 'now':>6} | "
              + " ".join(f"{us.get(c, 0.0):>12.1f}" for c in COLUMNS) + " | "
              + " ".join(f"{us.get(c, 0.0):>11.1f}" for c in SUB)
              + f" | {r['peak_rss_mb']:>8.0f} {r['rss_growth_mb']:>9.0f}")  # fmt: skip
    if args.oracle:
        same = [n for n in sizes if rows[n, False]["metrics"] == rows[n, True]["metrics"]]
        print(f"run metrics bit-identical with the oracle at N = {same or 'none'} "
              f"(of {sizes})")  # fmt: skip
    ref = 100 if 100 in sizes else sizes[0]
    print(f"\nratio of the µs per agent-step to N = {ref}'s")
    print(f"{'N':>5} {'code':>6} | " + " ".join(f"{c:>12}" for c in COLUMNS + SUB))
    for (n, oracle), r in rows.items():
        base = rows[ref, oracle]

        def per(row, c):
            return row["seconds"].get(c, 0.0) / (row["n"] * row["steps"])

        print(f"{n:>5} {'oracle' if oracle else 'now':>6} | " + " ".join(
            f"{per(r, c) / per(base, c):>12.2f}" if per(base, c) > 0 else f"{'-':>12}"
            for c in COLUMNS + SUB))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
