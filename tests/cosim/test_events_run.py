"""Scheduled events in a whole run of scenarios/quick.toml (DESIGN §4 "Events", §6): a GPS
outage removes exactly one agent's fixes from the log and is announced on /events; a gust
drifts the swarm downwind compared to the same run (same seed) without it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from cosim.master import run
from cosim.scenario import load_scenario

pytestmark = pytest.mark.slow

QUICK = Path(__file__).resolve().parents[2] / "scenarios" / "quick.toml"
NS = 1_000_000_000


def _event(**fields) -> str:
    """An ``events=[{...}]`` override (a TOML inline table)."""
    return "events=[{" + ", ".join(f"{k} = {json.dumps(v)}" for k, v in fields.items()) + "}]"


class TruthRecorder:
    """An observer that keeps the true state and the applied wind of every step."""

    def start(self, info) -> None:
        self.t: list[int] = []
        self.truth: list[np.ndarray] = []
        self.wind: list[np.ndarray] = []

    def observe(self, view) -> None:
        self.t.append(view.t_ns)
        self.truth.append(view.truth.copy())
        self.wind.append(view.wind.copy())

    def finish(self, result) -> None:
        pass


@pytest.fixture(scope="module")
def outage_log(tmp_path_factory) -> Path:
    s = load_scenario(QUICK, [_event(at_s=20.0, kind="gps_outage", agents=[1], duration_s=20.0)])
    result = run(s, log_path=tmp_path_factory.mktemp("events") / "outage.mcap")
    assert result.status == "ok", result.error
    assert result.metrics["sim_s"] > 45  # the run outlasts the outage
    return result.log_path


def test_gps_outage_in_the_log(outage_log):
    gps: dict[int, list[int]] = {0: [], 1: [], 2: []}
    events: list[tuple[int, str]] = []
    decoder = DecoderFactory()
    with outage_log.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/gps"):
                gps[int(channel.topic.split("/")[1].removeprefix("chute_"))].append(
                    message.log_time
                )
            elif channel.topic == "/events":
                log = decoder.decoder_for(channel.message_encoding, schema)(message.data)
                events.append((message.log_time, log.message))
    during = range(20 * NS, 40 * NS)
    assert not [t for t in gps[1] if t in during]
    assert 19 * NS in gps[1] and 40 * NS in gps[1]  # fixes right before and right after
    for i in (0, 2):  # the others keep their fixes (probability 1, every step)
        assert [t for t in gps[i] if t in during] == list(range(20 * NS, 40 * NS, NS))
    assert (20 * NS, "chute_01: GPS lost") in events
    assert (40 * NS, "chute_01: GPS back") in events
    assert not [e for e in events if "GPS" in e[1] and "chute_01" not in e[1]]


def _positions(*overrides: str) -> TruthRecorder:
    obs = TruthRecorder()
    result = run(load_scenario(QUICK, list(overrides)), observers=[obs], record=False)
    assert result.status == "ok", result.error
    return obs


def test_gust_drifts_the_agents_downwind():
    gust = _event(at_s=20.0, kind="gust", values=[20.0, 0.0, 0.0], duration_s=10.0)
    calm, gusty = _positions(), _positions(gust)
    t = np.array(gusty.t)
    assert t[: len(calm.t)].tolist() == calm.t[: len(t)]
    m = min(len(calm.truth), len(gusty.truth))  # the runs may land at different times
    a, b, t = np.array(calm.truth)[:m], np.array(gusty.truth)[:m], t[:m]
    before = t <= 20 * NS
    np.testing.assert_array_equal(a[before], b[before])  # same seed: identical until the gust
    at30 = int(np.flatnonzero(t == 30 * NS)[0])
    drift = b[at30, :, 0] - a[at30, :, 0]
    assert np.all(drift > 100.0), drift  # 20 m/s for 10 s, partly steered against
    assert np.all(np.abs(b[at30, :, 1] - a[at30, :, 1]) < 0.5 * drift)  # mostly east
    # the wind input of each step: the gust over the steps that start in [20 s, 30 s)
    wind = np.array(gusty.wind)[:m]
    in_gust = (t > 20 * NS) & (t <= 30 * NS)
    assert np.all(wind[in_gust] == [20.0, 0.0, 0.0])
    assert np.all(wind[~in_gust] == 0.0)
