"""The progress of a run, for the person waiting on it (an observer: it only reads).

A run ends when every agent has landed or at ``run.end_s``, whichever comes first, so the
fraction done is the larger of two: the share of the swarm's starting mean altitude already
descended (an agent on the ground counts as descended), and the share of ``run.end_s`` elapsed.
Against ``end_s`` alone the bar of a run that lands early would jump from 10 % to done.

On a terminal the bar is drawn by tqdm and shows the simulated time, the agents landed, the
mean altitude and the collisions so far. Elsewhere (a CI log, a file) it writes one plain line
per tenth of the way, and a last line that says where the run ended.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from ..plant.contract import LANDED, OUTPUTS, PHASE

if TYPE_CHECKING:  # pragma: no cover
    from ..signals import RunInfo, RunResult, StepView

__all__ = ["ProgressObserver", "fraction_done"]

Z = OUTPUTS.index("z")  # the truth column of the altitude


def fraction_done(z0_mean: float, z_mean: float, t_ns: int, end_ns: int) -> float:
    """The larger of the altitude share descended and the time share elapsed, in [0, 1]."""
    by_altitude = 1.0 - z_mean / z0_mean if z0_mean > 0 else 0.0
    return float(min(1.0, max(0.0, by_altitude, t_ns / end_ns)))


class ProgressObserver:
    """Progress on ``stream`` (default stderr): a tqdm bar on a terminal, lines otherwise."""

    def __init__(self, stream: Any = None):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.bar: Any = None
        self.started = False

    def start(self, info: RunInfo) -> None:
        self.started = True
        self.end_ns = info.end_ns
        self.z0_mean: float | None = None
        self.done = 0.0
        self._tenth = -1
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=100, file=self.stream, unit="%", mininterval=0.25,
                            bar_format="{l_bar}{bar}| {elapsed}<{remaining}{postfix}",
                            desc="run", leave=True)  # fmt: skip

    def _state(self, view: StepView) -> tuple[int, int, float]:
        truth = view.truth
        landed = int(np.count_nonzero(truth[:, PHASE] == LANDED))
        return landed, len(truth), float(np.mean(np.maximum(truth[:, Z], 0.0)))

    def observe(self, view: StepView) -> None:
        landed, n, z_mean = self._state(view)
        if self.z0_mean is None:
            self.z0_mean = z_mean
        # the larger so far: an updraft may lift the swarm, the bar never goes back
        self.done = max(self.done, fraction_done(self.z0_mean, z_mean, view.t_ns, self.end_ns))
        t_s = view.t_ns / 1e9
        if self.bar is not None:
            self.bar.set_postfix_str(
                f"t = {t_s:.0f} s, landed {landed}/{n}, mean altitude {z_mean:.0f} m, "
                f"collisions {view.safety.collisions}", refresh=False,
            )  # fmt: skip
            self.bar.update(round(100 * self.done) - self.bar.n)
        elif int(10 * self.done) > self._tenth:
            self._tenth = int(10 * self.done)
            self.stream.write(f"t = {t_s:.0f} s ({100 * self.done:.0f} %): landed {landed}/{n}, "
                              f"mean altitude {z_mean:.0f} m\n")  # fmt: skip
            self.stream.flush()

    def finish(self, result: RunResult) -> None:
        if not self.started:  # the run failed before its first step: the caller says why
            return
        if self.bar is not None:
            self.bar.close()
        if result.status == "error":  # an unexpected error: the caller reports it
            return
        m = result.metrics
        self.stream.write(f"t = {m['sim_s']:.0f} s: {result.status.replace('_', ' ')}, landed "
                          f"{m['landed']}/{m['agents']}\n")  # fmt: skip
        self.stream.flush()
