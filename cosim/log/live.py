"""The live view (``cosim run --live``): the run's topics served on Foxglove's WebSocket
protocol while it flies, paced to a multiple of real time.

The topics, schemas and messages are the log's: the same :class:`cosim.log.recording.LogWriter`
writes them, in the run's own process, to a foxglove-sdk context that feeds the WebSocket
server (and the MCAP file, when the run records). :class:`Pacer` is an observer that holds each
step back until ``t_sim / speed`` of wall time has passed since the first step (``speed`` 0:
as fast as the run goes). Connect Foxglove to ``ws://localhost:8765`` (*Open connection* →
*Foxglove WebSocket*).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from ..signals import RunInfo, RunResult, StepView

__all__ = ["LiveView", "Pacer"]


@dataclass(frozen=True)
class LiveView:
    """Where to serve the live view and how fast to fly: ``speed`` x real time (0: unpaced)."""

    host: str = "127.0.0.1"
    port: int = 8765
    speed: float = 1.0

    def __post_init__(self) -> None:
        if not (self.speed >= 0 and self.speed < float("inf")):
            raise ValueError(f"the live speed must be >= 0 (0: as fast as possible), not "
                             f"{self.speed!r}")  # fmt: skip
        if not 0 <= self.port < 65536:
            raise ValueError(f"the live port must be in 0..65535, not {self.port}")


class Pacer:
    """Observer: each step waits until its simulated time, divided by ``speed``, has passed."""

    def __init__(self, speed: float):
        self.speed = speed
        self.started: float | None = None

    def start(self, info: RunInfo) -> None:
        self.started = None

    def observe(self, view: StepView) -> None:
        if self.speed <= 0:
            return
        now = time.perf_counter()
        if self.started is None:
            self.started = now - view.t_ns / 1e9 / self.speed
        wait = self.started + view.t_ns / 1e9 / self.speed - now
        if wait > 0:
            time.sleep(wait)

    def finish(self, result: RunResult) -> None:
        pass
