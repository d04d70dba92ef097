"""Cost of one plant-FMU step per agent: FMPy's low-level loop vs libcosim (libcosimpy).

Run ``python bench/plant_step.py [--steps 1000]``. For 13 and 100 instances of each plant FMU,
both runners are built with the same parameters and then timed in the same process, one after
the other, on the same work:

- *loop*: what a co-simulation master does every communication step: set the commands of every
  agent (FMPy ``setReal`` / libcosim override manipulator), one step, read 7 Real outputs of
  every agent (FMPy ``getReal`` / libcosim last-value observer). Reported in microseconds per
  agent-step (wall time / (steps * agents)) and as the ratio FMPy / libcosim (< 1: FMPy is
  faster).
- *step only*: the stepping alone, no Python I/O: FMPy ``doStep`` of every instance in a Python
  loop, libcosim ``execution.step(n)`` (one C call for all ``n`` steps).

Actuator noise stays on (the FMU default, instance ``i`` has seed ``i + 1``), wind off, default
deployment (free fall, then the canopy opens); the release height is 3000 m so that nobody lands
during the run (a landed FMU steps for free). The first step of each runner (libcosim initializes
inside it) is not timed. After the loops both runners have seen the same inputs, so their states
are compared too ("max diff"). Nothing is asserted about timing.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from cosim.plant.build import ensure_fmu

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ uses the tests' references
from tests.plant.libcosim_ref import FmpySwarm, LibcosimSwarm  # noqa: E402

COMMANDS = {"linear": {"vx_cmd": 3.0, "vy_cmd": -2.0}, "unicycle": {"v_cmd": 8.0, "omega_cmd": 0.1}}
OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "heading"]
SIZES = (13, 100)
Z0 = 3000.0  # m


def loop_seconds(swarm, n_steps: int, names: list[str], commands: np.ndarray) -> float:
    """Wall time of ``n_steps`` x (set commands, step, read outputs), s."""
    t0 = time.perf_counter()
    for _ in range(n_steps):
        swarm.set_inputs(names, commands)
        swarm.step()
        swarm.get_real(OUTPUTS)
    return time.perf_counter() - t0


def step_only_seconds(swarm, n_steps: int) -> float:
    """Wall time of ``n_steps`` steps with no input or output, s."""
    t0 = time.perf_counter()
    swarm.step(n_steps)
    return time.perf_counter() - t0


def bench(model: str, n_agents: int, n_steps: int, step_s: float) -> dict:
    """Time both runners on one model and swarm size; times in microseconds per agent-step."""
    fmu = ensure_fmu(model)
    params = [{"seed": i + 1, "z0": Z0} for i in range(n_agents)]
    names = list(COMMANDS[model])
    commands = np.tile([COMMANDS[model][n] for n in names], (n_agents, 1))
    per_agent_step = 1e6 / (n_steps * n_agents)
    row = {"model": model, "agents": n_agents, "steps": n_steps}
    fmpy = FmpySwarm(fmu, n_agents, step_s, params)
    lcs = LibcosimSwarm(fmu, n_agents, step_s, params)
    try:
        for swarm in (fmpy, lcs):  # untimed first step (libcosim initializes here)
            swarm.set_inputs(names, commands)
            swarm.step()
        row["fmpy"] = loop_seconds(fmpy, n_steps, names, commands) * per_agent_step
        row["libcosim"] = loop_seconds(lcs, n_steps, names, commands) * per_agent_step
        row["diff"] = float(np.abs(fmpy.get_real(OUTPUTS) - lcs.get_real(OUTPUTS)).max())
        row["fmpy_step"] = step_only_seconds(fmpy, n_steps) * per_agent_step
        row["libcosim_step"] = step_only_seconds(lcs, n_steps) * per_agent_step
        row["landed"] = bool((fmpy.get_real(["z"]) <= 0).any() or (lcs.get_real(["z"]) <= 0).any())
    finally:
        fmpy.close()
        lcs.close()
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000, help="timed steps per run (1000)")
    parser.add_argument(
        "--steps-100",
        type=int,
        default=None,
        help="timed steps for the 100-agent runs (default: --steps)",
    )
    parser.add_argument("--step-s", type=float, default=0.1, help="communication step, s (0.1)")
    args = parser.parse_args(argv)

    from importlib.metadata import version

    import fmpy

    print(
        f"plant FMU step cost: communication step {args.step_s} s (internal RK4 0.01 s), "
        f"noise on, release at {Z0:g} m"
    )
    print(
        f"python {platform.python_version()}, fmpy {fmpy.__version__}, libcosimpy "
        f"{version('libcosimpy')}, {os.cpu_count()} CPUs ({platform.machine()})"
    )
    steps_100 = args.steps if args.steps_100 is None else args.steps_100
    if steps_100 != args.steps:
        print(f"note: the 100-agent runs time {steps_100} steps instead of {args.steps}")
    print()
    head = (
        f"{'model':<9} {'agents':>6} {'steps':>6} | {'FMPy':>8} {'libcosim':>9} "
        f"{'FMPy/lc':>8} | {'FMPy':>8} {'libcosim':>9} | {'max diff':>8}"
    )
    print("times in microseconds per agent-step")
    print(f"{'':<23} | {'loop':^28} | {'step only':^18} |")
    print(head)
    print("-" * len(head))
    landed = False
    t_start = time.perf_counter()
    for model in ("linear", "unicycle"):
        for n_agents in SIZES:
            n_steps = steps_100 if n_agents == 100 else args.steps
            r = bench(model, n_agents, n_steps, args.step_s)
            landed |= r["landed"]
            print(
                f"{r['model']:<9} {r['agents']:>6} {r['steps']:>6} | {r['fmpy']:>8.1f} "
                f"{r['libcosim']:>9.1f} {r['fmpy'] / r['libcosim']:>8.2f} | "
                f"{r['fmpy_step']:>8.1f} {r['libcosim_step']:>9.1f} | {r['diff']:>8.1e}",
                flush=True,
            )
    print()
    print(
        "loop = set commands + step + read 7 outputs per agent; FMPy/lc < 1: FMPy is faster. "
        f"total {time.perf_counter() - t_start:.0f} s"
    )
    if landed:
        print("warning: some agents landed during the run, later steps were cheaper")
    return 0


if __name__ == "__main__":
    sys.exit(main())
