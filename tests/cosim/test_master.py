"""The master with fake members (no FMU): order of calls and what each member saw."""

from __future__ import annotations

import numpy as np

from cosim.master import Master
from cosim.scenario import load_scenario


class FakePlant:
    """Moves each agent by its commanded (vx, vy) over the step and sinks 10 m per step."""

    kind = "linear"
    builtin = True
    last_wind = None  # no wind outputs

    def __init__(self, scenario, release, run_index, calls):
        self.calls = calls
        self.state = np.zeros((len(release), 8))
        self.state[:, :3] = release
        self.state[:, 7] = 2
        self.inputs = None
        calls.append(("init", release.copy()))

    def truth(self):
        self.calls.append(("truth", self.state.copy()))
        return self.state.copy()

    def set_inputs(self, commands, wind):
        self.calls.append(("set_inputs", commands.copy()))
        self.inputs = commands.copy()

    def step(self, t_ns, h_ns):
        self.calls.append(("step", t_ns, h_ns))
        h = h_ns / 1e9
        self.state[:, :2] += h * self.inputs[:, :2]
        self.state[:, 2] = np.maximum(0.0, self.state[:, 2] - 10.0 * h)
        self.state[self.state[:, 2] == 0, 7] = 3

    def close(self):
        self.calls.append(("close",))


class Spy:
    def __init__(self, calls):
        self.calls = calls

    def start(self, info):
        self.calls.append(("observer.start",))

    def observe(self, view):
        self.calls.append(("observe", view.k, view.t_ns, view.truth.copy(), view.commands.copy()))

    def finish(self, result):
        self.calls.append(("observer.finish", result.status))


def test_jacobi_sample_and_hold_order_with_fake_members():
    s = load_scenario("scenarios/quick.toml", ["run.step_s=0.5", "swarm.release_m=[200,150,40]",
                                               "swarm.spread_m=[150,150,0]"])  # fmt: skip
    calls: list = []
    master = Master(s, [Spy(calls)], plant_factory=lambda *a: FakePlant(*a, calls))
    result = master.run()
    kinds = [c[0] for c in calls]
    assert kinds[:4] == ["init", "observer.start", "truth", "observe"]
    # every step: inputs computed at t_k are set, then the plant steps from t_k, then truth is read
    # and the observers see the step; time is integer ns on the grid
    steps = [c for c in calls if c[0] == "step"]
    assert [c[1] for c in steps] == [k * 500_000_000 for k in range(len(steps))]
    assert all(c[2] == 500_000_000 for c in steps)
    body = kinds[kinds.index("observe") + 1 : kinds.index("close")]
    assert body == ["set_inputs", "step", "truth", "observe"] * len(steps)
    observed = [c for c in calls if c[0] == "observe"]
    applied = [c[1] for c in calls if c[0] == "set_inputs"]
    for k, commands in enumerate(applied):  # the commands applied over step k are those of t_k
        assert np.array_equal(commands, observed[k][4])
    assert kinds[-2:] == ["close", "observer.finish"]
    # the run ends when every agent has landed (40 m at 10 m/s: 4 s, 8 steps)
    assert result.status == "ok" and result.steps == 8 and np.all(master.truth[:, 7] == 3)
    # the direct baseline steered toward the target from the true positions it was given
    first = observed[0]
    d0 = np.linalg.norm(first[3][:, :2], axis=1)
    d1 = np.linalg.norm(observed[1][3][:, :2], axis=1)
    assert np.all(d1 < d0)
