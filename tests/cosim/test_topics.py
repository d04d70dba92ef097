"""The flat signals of the log are dataclasses (cosim/log/topics.py): each is the source of its
topic's JSON schema and field order, and a run's log carries exactly those schemas."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cosim.log import topics
from cosim.master import run
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_a_dataclass_gives_its_schema_and_field_order() -> None:
    @dataclass(frozen=True)
    class Wind:
        speed_mps: float
        gusting: bool
        count: int

    assert topics.schema(Wind) == {
        "title": "cosim.Wind", "type": "object",
        "properties": {"speed_mps": {"type": "number"}, "gusting": {"type": "boolean"},
                       "count": {"type": "integer"}},
    }  # fmt: skip
    assert topics.names(Wind) == ("speed_mps", "gusting", "count")

    @dataclass(frozen=True)
    class Nested:
        xy: list

    with pytest.raises(TypeError, match="Nested.xy: a flat signal field"):
        topics.schema(Nested)


#: topic (of agent 0 where per agent) -> its signal
FLAT = {"/chute_00/truth": topics.Truth, "/chute_00/gps": topics.GpsFix,
        "/chute_00/compass": topics.Compass, "/swarm/centroid": topics.Centroid,
        "/chute_00/estimate": topics.Estimate, "/chute_00/estimate_fused": topics.FusedEstimate,
        "/chute_00/estimate_error": topics.EstimateError,
        "/chute_00/centroid_estimate": topics.CentroidEstimate,
        "/chute_00/avoidance": topics.Avoidance, "/swarm/metrics": topics.SwarmMetrics}  # fmt: skip


@pytest.mark.slow
def test_the_log_carries_the_dataclass_schemas_and_fields(tmp_path) -> None:
    s = load_scenario(ROOT / "scenarios" / "quick.toml", ["run.end_s=20"])
    log = run(s, log_path=tmp_path / "q.mcap").log_path
    with log.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        last = {}
        for _, channel, message in reader.iter_messages(topics=list(FLAT)):
            last[channel.topic] = json.loads(message.data)
    for topic, signal in FLAT.items():
        assert json.loads(by_topic[topic].data) == topics.schema(signal), topic
        assert by_topic[topic].name == f"cosim.{signal.__name__}"
        assert tuple(last[topic]) == topics.names(signal), topic
