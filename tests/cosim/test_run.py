"""End to end: scenarios/quick.toml on the built-in FMUs, its log read back (issue [master])."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from cosim.cli import main
from cosim.master import place_release, run
from cosim.scenario import load_scenario
from cosim.world.randomness import generator

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def quick_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "quick.mcap"
    metrics = out.with_suffix(".json")
    assert main(["run", "scenarios/quick.toml", "--out", str(out), "--metrics", str(metrics),
                 "--quiet"]) == 0  # fmt: skip
    return out, json.loads(metrics.read_text())


def test_log_is_complete_and_decodes(quick_log):
    path, metrics = quick_log
    assert not path.with_name(path.name + ".partial").exists()
    assert path.with_name("quick.layout.json").is_file()
    with path.open("rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        summary = reader.get_summary()
        for channel in summary.channels.values():
            assert channel.schema_id in summary.schemas, channel.topic
        times = []
        counts: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            times.append(message.log_time)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.encoding == "protobuf":
                assert schema.name.startswith("foxglove.")
                decoded = factory.decoder_for(channel.message_encoding, schema)(message.data)
                assert type(decoded).DESCRIPTOR.full_name == schema.name
            else:
                json.loads(message.data)
        assert all(isinstance(t, int) for t in times) and times == sorted(times)
        assert counts == {
            summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()
        }
        steps = metrics["steps"] + 1
        for i in range(3):
            assert counts[f"/chute_{i:02d}/truth"] == steps
            assert counts[f"/chute_{i:02d}/location"] == steps
        assert counts["/swarm/scene"] == steps and counts["/tf"] == steps
        for i in range(3):  # the localization's outputs, from the first step on
            for signal in ("estimate", "estimate_fused", "estimate_error", "beliefs",
                           "centroid_estimate"):  # fmt: skip
                assert counts[f"/chute_{i:02d}/{signal}"] == steps - 1, signal
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["cosim.run"]["seed"] == "1"
        assert json.loads(meta["cosim.run"]["scenario"])["swarm"]["count"] == 3
        assert (
            "fmpy" in meta["cosim.versions"]
            and meta["cosim.versions"]["fmu"] == "UnicycleChute.fmu"
        )
        names = {a.name for a in reader.iter_attachments()}
        assert {"scenario.toml", "scenario.resolved.toml"} <= names
    assert metrics["landed"] == 3 and metrics["agents"] == 3
    assert 0 < metrics["self_loc_rmse_m"] < 3 and 0 < metrics["others_loc_rmse_m"] < 5
    for key in ("steps", "sim_s", "wall_s", "centroid_error_m", "rms_to_target_m",
                "min_separation_m", "collisions", "near_misses"):  # fmt: skip
        assert key in metrics
    assert metrics["centroid_error_m"] < 10.0  # the direct baseline reaches the target


def _payloads(path):
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def test_same_seed_identical_payloads(tmp_path):
    s = load_scenario("scenarios/quick.toml", ["run.end_s=60"])
    a = run(s, log_path=tmp_path / "a.mcap")
    b = run(s, log_path=tmp_path / "b.mcap")
    assert a.status == b.status == "ok"
    assert _payloads(a.log_path) == _payloads(b.log_path)
    c = run(load_scenario("scenarios/quick.toml", ["run.end_s=60", "run.seed=2"]),
            log_path=tmp_path / "c.mcap")  # fmt: skip
    assert _payloads(c.log_path) != _payloads(a.log_path)


@pytest.mark.parametrize("seed", range(5))
def test_release_points_keep_the_minimum_separation(seed):
    s = load_scenario("scenarios/paper_unicycle_13.toml", ["swarm.count=60"])
    p = place_release(s, generator(seed, 0, "dispersion"))
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= s.swarm.min_separation_m
    lo = np.array(s.swarm.release_m) - np.array(s.swarm.spread_m) / 2
    assert np.all(p >= lo) and np.all(p <= lo + np.array(s.swarm.spread_m))


def test_scene_carries_the_covariance_ellipses(quick_log):
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    path, _ = quick_log
    with path.open("rb") as f:
        last = None
        for _, _, message in make_reader(f).iter_messages(topics=["/swarm/scene/ellipses"]):
            last = message
    scene = SceneUpdate.FromString(last.data)
    ids = {e.id for e in scene.entities}
    assert {f"chute_{i:02d}/ellipse" for i in range(3)} <= ids
    ring = next(e for e in scene.entities if e.id == "chute_00/ellipse").lines[0].points
    assert len(ring) == 25 and (ring[0].x, ring[0].y) == (ring[-1].x, ring[-1].y)


def test_log_carries_cells_cones_and_the_avoidance_topic(quick_log):
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    path, metrics = quick_log
    kinds: set[str] = set()
    rows, own_z = [], {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
            topics=["/swarm/scene/cells", "/swarm/scene/cones", "/swarm/scene/ellipses",
                    "/chute_00/avoidance", "/chute_00/estimate_fused"]
        ):
            if channel.topic.startswith("/swarm/scene"):
                kinds |= {
                    e.id.split("/")[-1] for e in SceneUpdate.FromString(message.data).entities
                }
            elif channel.topic == "/chute_00/avoidance":
                rows.append((message.log_time, json.loads(message.data)))
            else:
                own_z[message.log_time] = json.loads(message.data)["z"]
    assert {"cell", "cone", "ellipse"} <= kinds
    assert len(rows) == metrics["steps"] + 1
    # z_min lies in [0, z] (eq. 21, clamped), or is the own estimate z where that is below the
    # ground (the estimate is not clamped; just before touchdown it can be)
    for t, r in rows:
        if t not in own_z:  # the first step: no estimate logged yet
            assert r["z_min"] >= 0.0
            continue
        z = own_z[t]
        assert min(0.0, z) - 1e-9 <= r["z_min"] <= max(z, 0.0) + 1e-9
    rows = [r for _, r in rows]
    assert any(r["cell_area_m2"] > 0 for r in rows)
