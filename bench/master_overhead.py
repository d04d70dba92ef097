"""Master overhead: cosim vs a plain FMPy loop vs libcosim on the same plant FMUs, and recording
on vs off (issue [master]).

    python bench/master_overhead.py [--steps 1000] [--repeat 3]

Every runner steps N UnicycleChute instances for --steps communication steps of 1 s (the
report's dt, 100 internal RK4 steps each): set the commands, doStep, read the outputs.
- "FMPy loop": the leanest possible loop over FMPy's low-level API
  (tests.plant.libcosim_ref.FmpySwarm).
- "libcosim": the Open Simulation Platform's master through libcosimpy (LibcosimSwarm).
- "cosim": cosim.master.run with guidance mode "none" and localization off (no controllers) and
  no recording; this
  includes what the master adds per step: sensors (GPS, compass, relative measurements), the
  communication graph, the safety monitor with closest approach, events.
- "cosim + log": the same with the full recording (every topic, the 3D scene) at 13 agents,
  with the default ``[record] writer = "process"`` (the log is written by a child process, on
  the second core); "inline log": the same recording in the run's own process.
- "chain" / "chain + log": 13 agents with the onboard chain (localization, avoidance and
  low-level control toward the target).
The cosim rows are timed around ``run()``, so they include starting and joining the writer
process and its writing of the steps still in flight at the end. Each configuration is timed
--repeat times, interleaved, and the best time is kept (the machines are noisy); the table
prints ratios measured side by side in this run. The writer process needs an idle second core:
where the other core is busy (other jobs), "cosim + log" is no faster than "inline log".
Targets: cosim within 1.5x of libcosim; recording on vs off <= 1.3x at 13 agents.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.master import run
from cosim.plant.build import ensure_fmu
from cosim.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ uses the tests' references
from tests.plant.libcosim_ref import FmpySwarm, LibcosimSwarm  # noqa: E402

OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "heading"]
INPUTS = ["v_cmd", "omega_cmd", "brake_cmd"]


def _params(n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    return [
        {"x0": float(x), "y0": float(y), "z0": 1e5, "seed": i + 1, "deploy_time": 0.0,
         "inflation_s": 0.0}
        for i, (x, y) in enumerate(rng.uniform(0, 5000, size=(n, 2)))
    ]  # fmt: skip


def time_swarm(cls, fmu: Path, n: int, steps: int) -> float:
    swarm = cls(fmu, n, 1.0, _params(n))
    try:
        cmd = np.tile([6.0, 0.1, 0.0], (n, 1))
        t0 = time.perf_counter()
        for _ in range(steps):
            swarm.set_inputs(INPUTS, cmd)
            swarm.step()
            swarm.get_real(OUTPUTS)
            swarm.get_integer(["phase"])
        return time.perf_counter() - t0
    finally:
        swarm.close()


def time_cosim(n: int, steps: int, record: bool, out: Path, onboard: bool = False,
               writer: str = "process") -> float:  # fmt: skip
    mode = ["guidance.mode=direct", "localization.enabled=true"] if onboard else [
        "guidance.mode=none", "localization.enabled=false"]  # fmt: skip
    s = load_scenario(
        "scenarios/paper_unicycle_13.toml",
        [f"swarm.count={n}", *mode, f"run.end_s={steps}",
         "swarm.release_m=[2500,2500,100000]", "swarm.spread_m=[5000,5000,0]",
         "plant.parameters.deploy_time=0.0", "plant.parameters.inflation_s=0.0",
         f"record.writer={writer}"],
    )  # fmt: skip
    t0 = time.perf_counter()
    result = run(s, record=record, log_path=out / f"bench-{n}.mcap")
    wall = time.perf_counter() - t0
    assert result.status == "ok" and result.steps == steps, result
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    fmu = ensure_fmu("unicycle")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for n in (13, 100):
            steps = args.steps
            best: dict[str, float] = {}
            runners = {
                "fmpy": (time_swarm, (FmpySwarm, fmu, n, steps)),
                "libcosim": (time_swarm, (LibcosimSwarm, fmu, n, steps)),
                "cosim": (time_cosim, (n, steps, False, out)),
            }
            if n == 13:
                runners["cosim+log"] = (time_cosim, (n, steps, True, out))
                runners["inline log"] = (time_cosim, (n, steps, True, out, False, "inline"))
                runners["chain"] = (time_cosim, (n, steps, False, out, True))
                runners["chain+log"] = (time_cosim, (n, steps, True, out, True))
                runners["chain+inline"] = (time_cosim, (n, steps, True, out, True, "inline"))
            for _ in range(args.repeat):
                for name, (fn, fn_args) in runners.items():
                    best[name] = min(best.get(name, np.inf), fn(*fn_args))
            rows.append((n, steps, best))
    print(f"UnicycleChute, 1 s steps, best of {args.repeat}; µs per agent-step")
    print(
        f"{'agents':>6} {'steps':>6} | {'FMPy loop':>9} {'libcosim':>9} {'cosim':>9} "
        f"{'cosim+log':>9} {'inline log':>10} | {'cosim/libcosim':>14} {'cosim/FMPy':>10} "
        f"{'log on/off':>10} {'inline on/off':>13}"
    )
    for n, steps, best in rows:
        us = {k: 1e6 * v / (n * steps) for k, v in best.items()}
        cells, ratios = [], []
        for key, width, ratio_width in (("cosim+log", 9, 10), ("inline log", 10, 13)):
            value = us.get(key)
            cells.append(f"{value:{width}.1f}" if value else f"{'-':>{width}}")
            ratios.append(f"{value / us['cosim']:{ratio_width}.2f}" if value else
                          f"{'-':>{ratio_width}}")  # fmt: skip
        print(
            f"{n:>6} {steps:>6} | {us['fmpy']:>9.1f} {us['libcosim']:>9.1f} {us['cosim']:>9.1f} "
            f"{cells[0]} {cells[1]} | {us['cosim'] / us['libcosim']:>14.2f} "
            f"{us['cosim'] / us['fmpy']:>10.2f} {ratios[0]} {ratios[1]}"
        )
    chain = rows[0][2]
    per = 1e6 / (13 * rows[0][1])
    print(
        f"with the onboard chain (localization, avoidance, low level), 13 "
        f"agents: {per * chain['chain']:.1f} µs per agent-step without the log, "
        f"{per * chain['chain+log']:.1f} with it (writer process), "
        f"{per * chain['chain+inline']:.1f} inline: log on/off "
        f"{chain['chain+log'] / chain['chain']:.2f}, inline "
        f"{chain['chain+inline'] / chain['chain']:.2f}"
    )
    print("targets: cosim/libcosim <= 1.5; log on/off <= 1.3 (13 agents)")


if __name__ == "__main__":
    main()
