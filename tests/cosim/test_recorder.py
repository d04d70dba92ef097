"""Round trips of the MCAP recorder (cosim/log/recorder.py) and checks of the Foxglove builders
(cosim/log/scene.py): write to a temporary folder, read back with the mcap reader, compare."""

from __future__ import annotations

import json
import math
from pathlib import Path

import foxglove
import foxglove.channel
import numpy as np
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_protobuf.decoder import DecoderFactory

from cosim.log import scene
from cosim.log.recorder import (
    RECORDING_METADATA,
    Recorder,
    _create_channel,
    default_compression,
    layout_path,
    write_layout,
)
from tests.cosim.mcap_scan import chunks_in

S = 1_000_000_000  # ns per second
ORIGIN_LLA = (43.6, 1.44, 150.0)
TRUTH_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "vx", "vy", "vz")},
}
METRICS_SCHEMA = {"type": "object", "properties": {"min_separation_m": {"type": "number"}}}


def _swarm(n: int = 4, seed: int = 0):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-200.0, 200.0, size=(n, 3)) + (0.0, 0.0, 1000.0)
    trails = [positions[i] + rng.normal(size=(5 + i, 3)) for i in range(n)]
    phases = np.arange(n) % 4
    links = np.array([[0, 1], [1, 2]]) if n >= 3 else np.empty((0, 2), dtype=int)
    return positions, phases, trails, links


def _write_demo(rec: Recorder, steps: int = 5, n: int = 4) -> dict[str, list]:
    """Write a little of everything; return the written payloads per topic."""
    written: dict[str, list] = {}
    rec.add_metadata("run", {"seed": "7", "scenario": "[run]\nend_s = 5\n"})
    rec.add_attachment("scenario.toml", "application/toml", b"[run]\nend_s = 5\n", 0)
    for k in range(steps):
        t = k * S // 2
        positions, phases, trails, links = _swarm(n, seed=k)
        for i in range(n):
            truth = dict(zip(("x", "y", "z"), positions[i], strict=True))
            truth.update(vx=np.float32(1.5), vy=0.0, vz=-4.87)
            rec.write_json(scene.agent_topic(i, "truth"), "cosim.Truth", TRUTH_SCHEMA, truth, t)
            written.setdefault(scene.agent_topic(i, "truth"), []).append(truth)
        protos = {
            scene.SCENE_TOPIC: scene.scene_update(t, positions, phases, trails, (0, 0), links),
            scene.TRANSFORMS_TOPIC: scene.frame_transforms(t, positions, np.zeros(n)),
            scene.agent_topic(0, "location"): scene.location_fix(
                t, ORIGIN_LLA, positions[0], scene.agent_name(0)
            ),
        }
        for topic, msg in protos.items():
            rec.write_proto(topic, msg, t)
            written.setdefault(topic, []).append(msg)
        rec.write_json(
            "/swarm/metrics", "cosim.Metrics", METRICS_SCHEMA, {"min_separation_m": 12.5}, t
        )
        written.setdefault("/swarm/metrics", []).append({"min_separation_m": 12.5})
    event = scene.log_message(steps * S, "INFO", "chute_00 landed", scene.agent_name(0))
    rec.write_proto(scene.EVENTS_TOPIC, event, steps * S)
    written[scene.EVENTS_TOPIC] = [event]
    return written


class _JsonDecoderFactory(McapDecoderFactory):
    """Decodes the recorder's JSON channels with json.loads."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json" and schema is not None and schema.encoding == "jsonschema":
            return json.loads
        return None


def _read(path: Path):
    """(summary, metadata, attachments, [(schema, channel, message, decoded)]) of a log."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoderFactory()])
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
        rows = [
            (d.schema, d.channel, d.message, d.decoded_message)
            for d in reader.iter_decoded_messages(log_time_order=False)
        ]
    return summary, metadata, attachments, rows


# --------------------------------------------------------------------------- recorder


def test_round_trip_schemas_times_counts_metadata_attachment(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        written = _write_demo(rec)
    counts = rec.counts
    assert counts == {topic: len(msgs) for topic, msgs in written.items()}

    summary, metadata, attachments, rows = _read(path)
    # every channel has a schema; Foxglove schema names are exact
    for channel in summary.channels.values():
        assert channel.schema_id != 0
        assert channel.schema_id in summary.schemas
    names = {
        summary.channels[cid].topic: summary.schemas[summary.channels[cid].schema_id].name
        for cid in summary.channels
    }
    assert names[scene.SCENE_TOPIC] == "foxglove.SceneUpdate"
    assert names[scene.TRANSFORMS_TOPIC] == "foxglove.FrameTransforms"
    assert names["/chute_00/location"] == "foxglove.LocationFix"
    assert names[scene.EVENTS_TOPIC] == "foxglove.Log"
    assert names["/chute_00/truth"] == "cosim.Truth"
    truth_schema = next(s for s in summary.schemas.values() if s.name == "cosim.Truth")
    assert truth_schema.encoding == "jsonschema"
    assert json.loads(truth_schema.data) == TRUTH_SCHEMA
    # one schema record per schema, shared by the topics that use it
    assert len(summary.schemas) == len({s.name for s in summary.schemas.values()}) == 6

    # integer, non-decreasing log times; publish time = log time
    times = [m.log_time for _, _, m, _ in rows]
    assert all(isinstance(t, int) for t in times)
    assert times == sorted(times)
    assert all(m.publish_time == m.log_time for _, _, m, _ in rows)

    # counts match what was written, in the file statistics and in the messages
    by_topic: dict[str, list] = {}
    for _, channel, _, decoded in rows:
        by_topic.setdefault(channel.topic, []).append(decoded)
    assert {t: len(v) for t, v in by_topic.items()} == counts
    stats = summary.statistics.channel_message_counts
    assert {summary.channels[c].topic: n for c, n in stats.items()} == counts

    # contents decode with their schema and equal what was written
    for topic, originals in written.items():
        for original, decoded in zip(originals, by_topic[topic], strict=True):
            if isinstance(original, dict):
                assert decoded == pytest.approx({k: float(v) for k, v in original.items()})
            else:
                assert type(decoded).DESCRIPTOR.full_name == original.DESCRIPTOR.full_name
                assert decoded.SerializeToString(deterministic=True) == original.SerializeToString(
                    deterministic=True
                )

    assert metadata["run"] == {"seed": "7", "scenario": "[run]\nend_s = 5\n"}
    assert metadata[RECORDING_METADATA]["status"] == "complete"
    assert metadata[RECORDING_METADATA]["message_count"] == str(sum(counts.values()))
    (attachment,) = attachments
    assert (attachment.name, attachment.media_type) == ("scenario.toml", "application/toml")
    assert attachment.data == b"[run]\nend_s = 5\n"
    assert (attachment.log_time, attachment.create_time) == (0, 0)


def test_partial_while_writing_renamed_on_close(tmp_path):
    path = tmp_path / "sub" / "run.mcap"
    rec = Recorder(path)
    assert rec.partial_path == tmp_path / "sub" / "run.mcap.partial"
    rec.write_json("/swarm/metrics", "cosim.Metrics", METRICS_SCHEMA, {"min_separation_m": 3}, 0)
    assert rec.partial_path.exists() and not path.exists()
    assert rec.status == "open"
    assert rec.close() == {"/swarm/metrics": 1}
    assert path.exists() and not rec.partial_path.exists()
    assert rec.closed and rec.status == "complete"
    assert rec.close() == {"/swarm/metrics": 1}  # idempotent
    assert rec.abort("late") == {"/swarm/metrics": 1}  # no effect once closed
    with pytest.raises(RuntimeError, match="closed"):
        rec.write_json("/swarm/metrics", "cosim.Metrics", METRICS_SCHEMA, {}, 1)
    _, metadata, _, _ = _read(path)
    assert metadata[RECORDING_METADATA]["status"] == "complete"


@pytest.mark.parametrize("error", [RuntimeError("plant diverged"), KeyboardInterrupt()])
def test_exception_in_with_block_leaves_finished_readable_file(tmp_path, error):
    path = tmp_path / "run.mcap"
    with pytest.raises(type(error)):
        with Recorder(path) as rec:
            written = _write_demo(rec, steps=3)
            raise error
    assert path.exists() and not rec.partial_path.exists()
    assert rec.status == "aborted"
    summary, metadata, _, rows = _read(path)
    counts = {topic: len(msgs) for topic, msgs in written.items()}
    assert rec.counts == counts
    got: dict[str, int] = {}
    for _, channel, _, _ in rows:
        got[channel.topic] = got.get(channel.topic, 0) + 1
    assert got == counts
    assert summary.statistics.message_count == sum(counts.values())
    assert metadata[RECORDING_METADATA]["status"] == "aborted"
    assert metadata[RECORDING_METADATA]["reason"] == f"{type(error).__name__}: {error}"


def test_abort_records_reason(tmp_path):
    rec = Recorder(tmp_path / "run.mcap")
    rec.write_proto(scene.EVENTS_TOPIC, scene.log_message(0, "ERROR", "GPS lost", "chute_01"), 0)
    rec.abort("SIGTERM")
    _, metadata, _, rows = _read(rec.path)
    assert metadata[RECORDING_METADATA] == {
        "status": "aborted",
        "reason": "SIGTERM",
        "message_count": "1",
    }
    assert len(rows) == 1


def test_decreasing_or_non_integer_time_raises(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write_json("/a", "cosim.A", {}, {"v": 1}, 5 * S)
        with pytest.raises(ValueError, match="non-decreasing"):
            rec.write_json("/a", "cosim.A", {}, {"v": 1}, 5 * S - 1)
        with pytest.raises(ValueError, match="non-decreasing"):
            rec.write_proto("/b", scene.log_message(0, "INFO", "x", "y"), 4 * S)
        with pytest.raises(ValueError, match="non-decreasing"):
            rec.add_attachment("late.txt", "text/plain", b"", 0)
        for bad in (5.0 * S, True, -1, 2**64, "5"):
            with pytest.raises(ValueError, match="log_time_ns"):
                rec.write_json("/a", "cosim.A", {}, {"v": 1}, bad)
        rec.write_json("/a", "cosim.A", {}, {"v": 2}, np.int64(5 * S))  # equal time is fine
        assert rec.counts == {"/a": 2}


def test_nan_is_rejected_naming_topic_and_key(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec:
        with pytest.raises(ValueError, match=r"/chute_02/estimate.*'mean\[1\]'"):
            rec.write_json(
                "/chute_02/estimate", "cosim.Estimate", {}, {"mean": np.array([1.0, np.nan])}, 0
            )
        with pytest.raises(ValueError, match=r"/chute_02/estimate.*'cov\.xy'"):
            rec.write_json(
                "/chute_02/estimate", "cosim.Estimate", {}, {"cov": {"xy": float("inf")}}, 0
            )
        with pytest.raises(ValueError, match=r"'list\[2\]\[0\]'"):
            rec.write_json("/x", "cosim.X", {}, {"list": [1, 2, [np.float32("nan")]]}, 0)
        bad_entity = SceneEntity(id="bad", frame_id="world")
        bad_entity.lines.add().points.append(Point3(x=0.0, y=math.nan, z=0.0))
        with pytest.raises(ValueError, match=r"/swarm/scene.*entities\[0\]\.lines\[0\]"):
            rec.write_proto("/swarm/scene", scene.SceneUpdate(entities=[bad_entity]), 0)
        with pytest.raises(ValueError, match="positions"):
            scene.scene_update(0, [[0.0, math.nan, 1.0]], [0], [np.zeros((0, 3))], (0, 0), [])
        assert rec.counts == {}
    _, _, _, rows = _read(rec.path)
    assert rows == []


def test_numpy_values_are_serialised(tmp_path):
    msg = {
        "i": np.int32(3),
        "f": np.float32(0.5),
        "b": np.bool_(True),
        "a": np.arange(4.0).reshape(2, 2),
        "k": np.array([1, 2], dtype=np.uint8),
        "t": (1, "x", None),
    }
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write_json("/x", "cosim.X", {}, msg, 0)
        with pytest.raises(TypeError, match="'o'"):
            rec.write_json("/x", "cosim.X", {}, {"o": object()}, 0)
    (row,) = _read(rec.path)[3]
    assert row[3] == {
        "i": 3,
        "f": 0.5,
        "b": True,
        "a": [[0, 1], [2, 3]],
        "k": [1, 2],
        "t": [1, "x", None],
    }


def test_flat_messages_take_the_fast_path_with_the_same_checks(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec:
        with pytest.raises(ValueError, match=r"/m.*'v'"):
            rec.write_json("/m", "cosim.M", {}, {"u": 1.0, "v": float("nan")}, 0)
        with pytest.raises(ValueError, match=r"/m.*'w\[1\]'"):
            rec.write_json("/m", "cosim.M", {}, {"w": [1.0, float("inf")]}, 0)
        with pytest.raises(ValueError, match=r"/m.*'o\[0\]\[2\]'"):
            rec.write_json("/m", "cosim.M", {}, {"o": [[1.0, 2.0, -math.inf]]}, 0)
        with pytest.raises(TypeError, match="keys must be str"):
            rec.write_json("/m", "cosim.M", {}, {1: 2.0}, 0)
        assert rec.counts == {}
        msg = {"f": 0.1, "i": 2**70, "b": False, "n": None, "s": "é", "l": [[1, 2.5]], "e": []}
        rec.write_json("/m", "cosim.M", {}, msg, 0)
    (row,) = _read(rec.path)[3]
    assert row[3] == msg


def test_json_rows_equal_one_message_per_row(tmp_path):
    schema = {
        "type": "object",
        "properties": {"x": {"type": "number"}, "phase": {"type": "integer"}},
    }
    topics = [scene.agent_topic(i, "truth") for i in range(3)]
    values = np.array([[1.5, 0.0], [-2.25e-7, 2.0], [1e300, 3e20]])  # 3e20: beyond 64 bits
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write_json_rows(topics, "cosim.T", schema, ("x", "phase"), values, 0)
        rec.write_json_rows(topics[:0], "cosim.T", schema, ("x", "phase"), np.empty((0, 2)), 1)
        for bad, match in [
            (np.array([[1.0, 0.0], [np.nan, 1.0], [0.0, 0.0]]), r"/chute_01/truth.*'x'"),
            (np.array([[1.0, 0.5], [0.0, 1.0], [0.0, 0.0]]), r"/chute_00/truth.*'phase'.*integer"),
            (np.zeros((2, 2)), r"shape \(3, 2\)"),
        ]:
            with pytest.raises(ValueError, match=match):
                rec.write_json_rows(topics, "cosim.T", schema, ("x", "phase"), bad, 2)
        with pytest.raises(ValueError, match="one schema per topic"):
            rec.write_json_rows(topics, "cosim.Other", schema, ("x", "phase"), values, 2)
        rec.write_json_rows(topics, "cosim.T", dict(schema), ("x", "phase"), values + 1, 2)
        with pytest.raises(ValueError, match="non-decreasing"):
            rec.write_json_rows(topics, "cosim.T", schema, ("x", "phase"), values, 1)
        rec.write_json(topics[0], "cosim.T", schema, {"x": 4.0, "phase": 1}, 3)
        assert rec.counts == {topic: 2 for topic in topics} | {topics[0]: 3}
    rows = _read(rec.path)[3]
    decoded = [(c.topic, m.log_time, d) for _, c, m, d in rows]
    assert decoded == [
        (topics[0], 0, {"x": 1.5, "phase": 0}),
        (topics[1], 0, {"x": -2.25e-7, "phase": 2}),
        (topics[2], 0, {"x": 1e300, "phase": 3 * 10**20}),
        (topics[0], 2, {"x": 2.5, "phase": 1}),
        (topics[1], 2, {"x": 1 - 2.25e-7, "phase": 3}),
        (topics[2], 2, {"x": 1e300, "phase": 3 * 10**20}),  # 3e20 + 1 == 3e20
        (topics[0], 3, {"x": 4.0, "phase": 1}),
    ]
    assert all(type(d["phase"]) is int for _, _, d in decoded)
    assert rows[0][2].data == b'{"x":1.5,"phase":0}'


def test_serialised_protobuf_is_logged_as_given(tmp_path):
    positions, phases, trails, links = _swarm(3)
    data = scene.scene_update_bytes(S, positions, phases, trails, (0, 0), links)
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write_proto_bytes(scene.SCENE_TOPIC, scene.SceneUpdate, data, S)
        rec.write_proto(scene.SCENE_TOPIC, scene.SceneUpdate.FromString(data), S)
        with pytest.raises(ValueError, match="foxglove.SceneUpdate"):
            rec.write_proto_bytes(scene.SCENE_TOPIC, scene.FrameTransforms, b"", S)
        with pytest.raises(TypeError, match="bytes"):
            rec.write_proto_bytes(scene.SCENE_TOPIC, scene.SceneUpdate, bytearray(data), S)
        with pytest.raises(TypeError, match="message class"):
            rec.write_proto_bytes(scene.SCENE_TOPIC, scene.SceneUpdate(), data, S)
        with pytest.raises(ValueError, match="one schema per topic"):
            rec.write_json(scene.SCENE_TOPIC, "foxglove.SceneUpdate", {}, {}, S)
    summary, _, _, rows = _read(rec.path)
    assert rows[0][2].data == data
    expected = scene.scene_update(S, positions, phases, trails, (0, 0), links)
    for row in rows:  # decoded with the schema in the file
        assert row[3].SerializeToString(deterministic=True) == expected.SerializeToString(
            deterministic=True
        )
    (schema,) = summary.schemas.values()
    assert (schema.name, schema.encoding) == ("foxglove.SceneUpdate", "protobuf")


def test_one_schema_per_topic(tmp_path):
    other = {"type": "object", "properties": {"q": {"type": "number"}}}
    with Recorder(tmp_path / "run.mcap") as rec:
        rec.write_json("/chute_00/truth", "cosim.Truth", TRUTH_SCHEMA, {"z": 1.0}, 0)
        rec.write_json("/chute_01/truth", "cosim.Truth", dict(TRUTH_SCHEMA), {"z": 1.0}, 0)
        with pytest.raises(ValueError, match="one schema per topic"):
            rec.write_json("/chute_00/truth", "cosim.Other", other, {"q": 1.0}, 0)
        with pytest.raises(ValueError, match="one schema per topic"):
            rec.write_json("/chute_00/truth", "cosim.Truth", other, {"q": 1.0}, 0)
        with pytest.raises(ValueError, match="different schema"):
            rec.write_json("/chute_02/truth", "cosim.Truth", other, {"q": 1.0}, 0)
        rec.write_proto("/events", scene.log_message(0, "INFO", "x", "y"), 0)
        with pytest.raises(ValueError, match="foxglove.Log"):
            rec.write_proto("/events", scene.frame_transforms(0, np.zeros((1, 3)), [0.0]), 0)
        with pytest.raises(TypeError):
            rec.write_proto("/events", {"not": "proto"}, 0)
    summary = _read(rec.path)[0]
    assert len(summary.schemas) == 2
    assert sorted(c.topic for c in summary.channels.values()) == [
        "/chute_00/truth",
        "/chute_01/truth",
        "/events",
    ]


def test_metadata_and_attachment_checks(tmp_path):
    with Recorder(tmp_path / "run.mcap") as rec:
        with pytest.raises(ValueError, match="reserved"):
            rec.add_metadata(RECORDING_METADATA, {})
        with pytest.raises(TypeError, match="str"):
            rec.add_metadata("run", {"seed": 7})
        with pytest.raises(TypeError, match="bytes"):
            rec.add_attachment("a.txt", "text/plain", "text", 0)


def test_chunks_bounded_by_simulated_time_and_readable_before_close(tmp_path):
    step = S // 10
    chunk_sim_ns = S
    rec = Recorder(tmp_path / "run.mcap", chunk_sim_ns=chunk_sim_ns)
    last = 0
    for k in range(51):  # 0 .. 5 s
        last = k * step
        rec.write_json("/chute_00/truth", "cosim.Truth", TRUTH_SCHEMA, {"z": float(k)}, last)

    # what a hard kill would leave now: every chunk older than chunk_sim_ns is on disk
    chunks, messages = chunks_in(rec.partial_path.read_bytes())
    assert len(chunks) >= 4
    assert all(c.message_end_time - c.message_start_time <= chunk_sim_ns for c in chunks)
    assert max(m.log_time for m in messages) >= last - chunk_sim_ns - step
    assert [m.log_time for m in messages] == [k * step for k in range(len(messages))]

    rec.flush()  # forced: now everything written so far is readable
    chunks, messages = chunks_in(rec.partial_path.read_bytes())
    assert len(messages) == 51
    rec.close()

    summary = _read(rec.path)[0]
    assert len(summary.chunk_indexes) == len(chunks) >= 5
    assert summary.statistics.chunk_count == len(chunks)
    for index in summary.chunk_indexes:
        assert index.message_end_time - index.message_start_time <= chunk_sim_ns


def test_chunks_bounded_by_size(tmp_path):
    with Recorder(tmp_path / "run.mcap", chunk_size=2048, chunk_sim_ns=10**6 * S) as rec:
        for k in range(200):
            rec.write_json("/x", "cosim.X", {}, {"payload": "y" * 100, "k": k}, k)
        # chunks closed by size are on disk at once (what a hard kill would leave)
        on_disk, messages = chunks_in(rec.partial_path.read_bytes())
        assert len(on_disk) >= 10
        assert len(messages) >= 200 - 2048 // 100
    summary = _read(rec.path)[0]
    assert len(summary.chunk_indexes) >= 10
    assert all(i.uncompressed_size < 2048 + 400 for i in summary.chunk_indexes)


def test_sdk_writer_behaviour_the_recorder_relies_on(tmp_path):
    """Guards cosim.log.recorder against changes of foxglove-sdk: the private
    ``Context._create_channel`` (outside the SDK's process-wide channel table), the context
    keeping a recorder's channels to its own file, ``flush()`` writing the open chunk to the
    file, a metadata record or an attachment closing the open chunk, and ``publish_time``."""
    writer_options = foxglove.mcap.MCAPWriteOptions(compression=None, chunk_size=None)
    ctx, other = foxglove.Context(), foxglove.Context()
    path, other_path = tmp_path / "a.mcap", tmp_path / "b.mcap"
    writer = foxglove.open_mcap(path, context=ctx, writer_options=writer_options)
    other_writer = foxglove.open_mcap(other_path, context=other, writer_options=writer_options)
    schema = foxglove.Schema(name="cosim.X", encoding="jsonschema", data=b"{}")
    channel = _create_channel(ctx, "/x", schema, "json")
    assert channel.id() not in foxglove.channel._channels_by_id
    channel.log(b"{}", 7)
    assert chunks_in(path.read_bytes())[0] == []  # still open
    writer.flush()
    chunks, messages = chunks_in(path.read_bytes())
    assert len(chunks) == 1 and chunks[0].message_start_time == 7
    assert [(m.log_time, m.publish_time) for m in messages] == [(7, 7)]
    size = path.stat().st_size
    writer.flush()  # nothing open: nothing written
    assert path.stat().st_size == size
    channel.log(b"{}", 8)
    writer.write_metadata("m", {"k": "v"})
    channel.log(b"{}", 9)
    writer.attach(log_time=9, create_time=0, name="a", media_type="text/plain", data=b"")
    assert [c.message_start_time for c in chunks_in(path.read_bytes())[0]] == [7, 8, 9]
    writer.close()
    other_writer.close()
    channel.close()
    assert _read(other_path)[3] == []


@pytest.mark.parametrize("compression", list(CompressionType))
def test_every_compression_round_trips(tmp_path, compression):
    with Recorder(tmp_path / "run.mcap", compression=compression) as rec:
        written = _write_demo(rec, steps=2)
    summary, _, _, rows = _read(rec.path)
    assert len(rows) == sum(len(v) for v in written.values())
    expected = "" if compression is CompressionType.NONE else compression.name.lower()
    assert {i.compression for i in summary.chunk_indexes} == {expected}


def test_default_compression_prefers_zstd():
    pytest.importorskip("zstandard")
    assert default_compression() is CompressionType.ZSTD


def test_same_writes_give_identical_bytes(tmp_path):
    for name in ("a.mcap", "b.mcap"):
        with Recorder(tmp_path / name, chunk_sim_ns=S) as rec:
            _write_demo(rec)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_invalid_recorder_arguments(tmp_path):
    with pytest.raises(ValueError, match="chunk_sim_ns"):
        Recorder(tmp_path / "a.mcap", chunk_sim_ns=0.5)
    with pytest.raises(ValueError, match="chunk_size"):
        Recorder(tmp_path / "a.mcap", chunk_size=0)


# --------------------------------------------------------------------------- layout


def test_layout_written_next_to_log(tmp_path):
    log = tmp_path / "drop-7.mcap"
    out = write_layout(log)
    assert out == layout_path(log) == tmp_path / "drop-7.layout.json"
    layout = json.loads(out.read_text())
    configs = layout["configById"]
    kinds = {panel_id.split("!")[0] for panel_id in configs}
    assert kinds == {"3D", "Plot", "map", "RosOut"}
    three_d = next(c for p, c in configs.items() if p.startswith("3D!"))
    assert three_d["followTf"] == scene.FRAME_ID
    assert scene.SCENE_TOPIC in three_d["topics"]
    (map_config,) = (c for p, c in configs.items() if p.startswith("map!"))
    assert map_config["followTopic"] == scene.agent_topic(0, "location")
    (log_config,) = (c for p, c in configs.items() if p.startswith("RosOut!"))
    assert log_config["topicToRender"] == scene.EVENTS_TOPIC
    paths = {s["value"] for p, c in configs.items() if p.startswith("Plot!") for s in c["paths"]}
    assert {
        "/chute_00/truth.z",
        "/chute_00/truth.vz",
        "/chute_00/estimate_error.horizontal",
    } <= paths

    # every panel named in the tree has a config, and the other way round
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(configs)
    assert not list(tmp_path.glob("*.partial"))


def test_layout_for_several_agents(tmp_path):
    out = write_layout(tmp_path / "run.mcap", n_agents=3)
    configs = json.loads(out.read_text())["configById"]
    values = [s["value"] for s in configs["Plot!altitude"]["paths"]]
    assert values == ["/chute_00/truth.z", "/chute_01/truth.z", "/chute_02/truth.z"]
    labels = [s["label"] for s in configs["Plot!altitude"]["paths"]]
    assert labels == ["chute_00 z", "chute_01 z", "chute_02 z"]


# --------------------------------------------------------------------------- scene builders


def test_names_and_timestamps():
    assert scene.agent_name(0) == "chute_00"
    assert scene.agent_name(3) == "chute_03"
    assert scene.agent_name(123) == "chute_123"
    assert scene.agent_topic(3, "truth") == "/chute_03/truth"
    for bad in (-1, 1.0, True):
        with pytest.raises(ValueError):
            scene.agent_name(bad)
    ts = scene.timestamp(12 * S + 345)
    assert (ts.seconds, ts.nanos) == (12, 345)
    with pytest.raises(ValueError):
        scene.timestamp(0.5)


def test_scene_update_entities_are_stable_and_complete():
    n = 5
    positions, phases, trails, links = _swarm(n)
    first = scene.scene_update(3 * S, positions, phases, trails, (10.0, -5.0), links)
    second = scene.scene_update(4 * S, positions + 1.0, phases, trails, (10.0, -5.0), links)
    ids = [e.id for e in first.entities]
    assert ids == [e.id for e in second.entities]
    canopies = [e for e in first.entities if e.cylinders and e.id.startswith("chute_")]
    assert [e.id for e in canopies] == [scene.agent_name(i) for i in range(n)]
    for e in first.entities:
        assert e.frame_id == "world"
        assert (e.timestamp.seconds, e.timestamp.nanos) == (3, 0)
        assert (e.lifetime.seconds, e.lifetime.nanos) == (0, 0)
    for i, e in enumerate(canopies):
        (cyl,) = e.cylinders
        assert (cyl.size.x, cyl.size.y, cyl.size.z) == (10.0, 10.0, 1.0)
        assert (cyl.bottom_scale, cyl.top_scale) == (1.0, 1.0)
        p = cyl.pose.position
        assert (p.x, p.y, p.z) == tuple(positions[i])
        assert cyl.pose.orientation.w == 1.0
        c = cyl.color
        assert (c.r, c.g, c.b, c.a) == pytest.approx(scene.PHASE_COLORS[phases[i]])
        assert e.texts[0].text == scene.agent_name(i)
    assert len(set(scene.PHASE_COLORS)) == 4
    by_id = {e.id: e for e in first.entities}
    for i in range(n):
        (trail,) = by_id[f"{scene.agent_name(i)}/trail"].lines
        assert trail.type == trail.LINE_STRIP
        assert len(trail.points) == len(trails[i])
    (link_lines,) = by_id["links"].lines
    assert link_lines.type == link_lines.LINE_LIST
    assert len(link_lines.points) == 2 * len(links)
    assert link_lines.points[1].x == positions[links[0, 1], 0]
    target = by_id["target"]
    assert (target.cylinders[0].pose.position.x, target.cylinders[0].pose.position.y) == (10, -5)
    assert target.cylinders[0].pose.position.z == 0.0
    assert target.lines[0].type == target.lines[0].LINE_LIST


def _reference_scene(t_ns, positions, phases, trails, target_xy, links, radius=5.0, height=1.0):
    """scene.scene_update built field by field with the protobuf library: the reference of the
    hand-written wire encoding."""
    from foxglove_schemas_protobuf.Color_pb2 import Color
    from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
    from google.protobuf.duration_pb2 import Duration

    STRIP, LIST = LinePrimitive.LINE_STRIP, LinePrimitive.LINE_LIST

    def pose(x, y, z):
        return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(w=1.0))

    def color(rgba):
        return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])

    def line(points, rgba, kind):
        return LinePrimitive(
            type=kind, pose=pose(0.0, 0.0, 0.0), thickness=2.0, scale_invariant=True,
            points=[Point3(x=p[0], y=p[1], z=p[2]) for p in points], color=color(rgba),
        )  # fmt: skip

    def entity(entity_id, **primitives):
        return SceneEntity(
            timestamp=scene.timestamp(t_ns), frame_id="world", id=entity_id,
            lifetime=Duration(), **primitives,
        )  # fmt: skip

    entities = []
    for i, ((x, y, z), phase) in enumerate(zip(positions.tolist(), phases, strict=True)):
        name, rgba = scene.agent_name(i), scene.PHASE_COLORS[phase]
        entities.append(entity(
            name,
            cylinders=[CylinderPrimitive(pose=pose(x, y, z), size=Vector3(x=2 * radius,
                       y=2 * radius, z=height), bottom_scale=1.0, top_scale=1.0,
                       color=color(rgba))],
            texts=[TextPrimitive(pose=pose(x, y, z + height + 2.0), billboard=True,
                   font_size=14.0, scale_invariant=True, color=color((1, 1, 1, 1)), text=name)],
            metadata=[KeyValuePair(key="phase", value=scene.PHASE_NAMES[phase])],
        ))  # fmt: skip
        trail_color = (*rgba[:3], 0.7)
        entities.append(entity(f"{name}/trail", lines=[line(trails[i], trail_color, STRIP)]))
    cx, cy = target_xy
    disc = CylinderPrimitive(
        pose=pose(cx, cy, 0.0), size=Vector3(x=20.0, y=20.0, z=0.2), bottom_scale=1.0,
        top_scale=1.0, color=color((0.9, 0.1, 0.1, 0.5)),
    )  # fmt: skip
    cross = [[cx - 15, cy, 0.0], [cx + 15, cy, 0.0], [cx, cy - 15, 0.0], [cx, cy + 15, 0.0]]
    entities.append(
        entity("target", cylinders=[disc], lines=[line(cross, scene.TARGET_COLOR, LIST)])
    )
    segments = [positions[j] for pair in links for j in pair]
    entities.append(entity("links", lines=[line(segments, scene.LINK_COLOR, LIST)]))
    return scene.SceneUpdate(entities=entities)


def test_wire_encoding_equals_messages_built_field_by_field():
    positions, phases, trails, links = _swarm(4)
    positions[1] = (0.0, -0.0, 250.0)  # zeros: omitted by the protobuf library, not by hand
    t = 12 * S + 7
    expected = _reference_scene(t, positions, phases, trails, (3.0, -4.0), links)
    data = scene.scene_update_bytes(t, positions, phases, trails, (3.0, -4.0), links)
    assert scene.SceneUpdate.FromString(data) == expected
    assert scene.scene_update(t, positions, phases, trails, (3.0, -4.0), links) == expected
    same_k = np.stack([positions + k for k in range(3)], axis=1)  # (N, K, 3): one array
    assert scene.scene_update(t, positions, phases, same_k, (3.0, -4.0), links) == (
        _reference_scene(t, positions, phases, list(same_k), (3.0, -4.0), links)
    )

    headings = np.array([0.0, 1.0, -2.5, np.pi])
    tf = scene.FrameTransforms.FromString(scene.frame_transforms_bytes(t, positions, headings))
    for i, (transform, p, h) in enumerate(zip(tf.transforms, positions, headings, strict=True)):
        assert transform == scene.FrameTransform(
            timestamp=scene.timestamp(t), parent_frame_id="world",
            child_frame_id=scene.agent_name(i), translation=scene.Vector3(x=p[0], y=p[1], z=p[2]),
            rotation=scene.Quaternion(x=0.0, y=0.0, z=math.sin(h / 2), w=math.cos(h / 2)),
        )  # fmt: skip

    names = [scene.agent_name(i) for i in range(4)]
    fixes = scene.location_fixes_bytes(t, ORIGIN_LLA, positions, names)
    for i, data in enumerate(fixes):
        fix = scene.LocationFix.FromString(data)
        single = scene.location_fix(t, ORIGIN_LLA, positions[i], names[i])
        assert fix == single and fix.frame_id == names[i] and fix.timestamp == scene.timestamp(t)
        assert list(fix.position_covariance) == [0.0] * 9
    cov = np.arange(36.0).reshape(4, 3, 3)
    fixes = scene.location_fixes_bytes(t, ORIGIN_LLA, positions, names, position_covariances=cov)
    for c, data in zip(cov, fixes, strict=True):
        fix = scene.LocationFix.FromString(data)
        assert list(fix.position_covariance) == c.reshape(-1).tolist()
        assert fix.position_covariance_type == fix.KNOWN
    with pytest.raises(ValueError, match="frame_ids"):
        scene.location_fixes_bytes(t, ORIGIN_LLA, positions, names[:3])


def test_scene_update_extra_entities_and_checks():
    positions, phases, trails, links = _swarm(3)
    cell = scene.polygon_entity("chute_00/cell", [[0, 0], [1, 0], [0, 1]], 900.0, (1, 1, 1, 1))
    update = scene.scene_update(S, positions, phases, trails, (0, 0), [], extra_entities=[cell])
    assert update.entities[-1].id == "chute_00/cell"
    assert update.entities[-1].timestamp.seconds == 1
    assert cell.timestamp.seconds == 0  # the input is not modified
    assert len(next(e for e in update.entities if e.id == "links").lines[0].points) == 0
    with pytest.raises(ValueError, match="phase"):
        scene.scene_update(0, positions, [0, 1, 4], trails, (0, 0), links)
    with pytest.raises(ValueError, match="links"):
        scene.scene_update(0, positions, phases, trails, (0, 0), [[0, 3]])
    with pytest.raises(ValueError, match="trails"):
        scene.scene_update(0, positions, phases, trails[:2], (0, 0), links)
    with pytest.raises(ValueError, match="unique"):
        scene.scene_update(0, positions, phases, trails, (0, 0), links, extra_entities=[cell, cell])


def test_polygon_and_line_entities():
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]])
    (line,) = scene.polygon_entity("cell", xy, 250.0, (0, 1, 0, 1), t_ns=7).lines
    pts = np.array([[p.x, p.y, p.z] for p in line.points])
    assert line.type == line.LINE_STRIP
    np.testing.assert_array_equal(pts[0], pts[-1])
    np.testing.assert_array_equal(pts[:-1, :2], xy)
    assert np.all(pts[:, 2] == 250.0)
    cone = scene.line_entity("cone", [[0, 0, 0], [1, 2, 3]], (1, 0, 0, 1))
    assert [(p.x, p.y, p.z) for p in cone.lines[0].points] == [(0, 0, 0), (1, 2, 3)]
    with pytest.raises(ValueError, match="color"):
        scene.line_entity("cone", [[0, 0, 0]], (2, 0, 0, 1))


def test_ellipse_points_lie_on_the_kappa_sigma_contour():
    rng = np.random.default_rng(42)
    for _ in range(10):
        a = rng.normal(size=(2, 2)) * 20.0
        cov = a @ a.T + 0.1 * np.eye(2)
        center = rng.normal(size=3) * 100.0
        entity = scene.ellipse_entity("chute_01/cov", center, cov, kappa=3.0, n_points=48)
        pts = np.array([[p.x, p.y, p.z] for p in entity.lines[0].points])
        assert len(pts) == 49
        np.testing.assert_array_equal(pts[0], pts[-1])
        d = pts[:, :2] - center[:2]
        mahalanobis2 = np.einsum("ki,ij,kj->k", d, np.linalg.inv(cov), d)
        np.testing.assert_allclose(mahalanobis2, 9.0, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(pts[:, 2], center[2])
    with pytest.raises(ValueError, match="semi-definite"):
        scene.ellipse_entity("e", (0, 0, 0), [[1.0, 0.0], [0.0, -1.0]], 3.0)
    with pytest.raises(ValueError, match="symmetric"):
        scene.ellipse_entity("e", (0, 0, 0), [[1.0, 0.5], [0.0, 1.0]], 3.0)


def test_frame_transforms_rotate_by_heading():
    positions = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    headings = np.array([0.0, np.pi / 3])
    msg = scene.frame_transforms(2 * S, positions, headings)
    assert [t.child_frame_id for t in msg.transforms] == ["chute_00", "chute_01"]
    for tf, p, h in zip(msg.transforms, positions, headings, strict=True):
        assert tf.parent_frame_id == "world"
        assert (tf.translation.x, tf.translation.y, tf.translation.z) == tuple(p)
        q = tf.rotation
        # forward axis +x of the child frame, rotated into world: (cos h, sin h, 0)
        fx = 1.0 - 2.0 * (q.y**2 + q.z**2)
        fy = 2.0 * (q.x * q.y + q.w * q.z)
        assert (fx, fy) == pytest.approx((math.cos(h), math.sin(h)))
        assert tf.timestamp.seconds == 2
    with pytest.raises(ValueError, match="headings"):
        scene.frame_transforms(0, positions, [0.0])


def test_location_fix_flat_earth():
    at_origin = scene.location_fix(0, ORIGIN_LLA, (0, 0, 0), "chute_00")
    assert (at_origin.latitude, at_origin.longitude, at_origin.altitude) == ORIGIN_LLA
    assert at_origin.frame_id == "chute_00"
    north = scene.location_fix(0, ORIGIN_LLA, (0, 1000, 0), "chute_00")
    assert north.latitude - ORIGIN_LLA[0] == pytest.approx(1000 / 111320, rel=0.01)
    assert north.longitude == ORIGIN_LLA[1]
    east = scene.location_fix(0, ORIGIN_LLA, (1000, 0, 25), "chute_00")
    expected_dlon = 1000 / (111320 * math.cos(math.radians(ORIGIN_LLA[0])))
    assert east.longitude - ORIGIN_LLA[1] == pytest.approx(expected_dlon, rel=0.01)
    assert east.altitude == ORIGIN_LLA[2] + 25
    assert east.position_covariance_type == east.UNKNOWN
    fix = scene.location_fix(0, ORIGIN_LLA, (0, 0, 0), "gps", position_covariance=np.eye(3) * 4)
    assert fix.position_covariance_type == fix.KNOWN
    assert list(fix.position_covariance) == [4, 0, 0, 0, 4, 0, 0, 0, 4]
    with pytest.raises(ValueError, match="latitude"):
        scene.location_fix(0, (90.0, 0.0, 0.0), (0, 0, 0), "x")


def test_log_message_levels():
    msg = scene.log_message(5 * S + 1, "WARNING", "near miss 4.2 m", "safety")
    assert msg.level == Log.WARNING
    assert (msg.message, msg.name) == ("near miss 4.2 m", "safety")
    assert (msg.timestamp.seconds, msg.timestamp.nanos) == (5, 1)
    assert scene.log_message(0, "INFO", "", "").level == Log.INFO
    assert scene.log_message(0, "ERROR", "", "").level == Log.ERROR
    with pytest.raises(ValueError, match="level"):
        scene.log_message(0, "info", "x", "y")


def test_one_level_of_dicts_takes_the_fast_path_with_the_same_bytes():
    from cosim.log.recorder import _dumps, _flat_json, _jsonable

    message = {"mode": "ik", "c": {"x": 1.5, "y": -2.0}, "n": 3, "ok": True}
    fast = _flat_json(message)
    assert fast is not None
    assert fast == _dumps(_jsonable(message, "/t", ""))
    assert _flat_json({"c": {"x": float("nan")}}) is None  # NaN: the general path names it
    assert _flat_json({"c": {"x": {"deep": 1.0}}}) is None  # two levels: general path
