"""MCAP recorder: every signal of a run in one self-explaining log (DESIGN §6).

A :class:`Recorder` is an observer with an explicit lifetime (a context manager, no global
registry). It writes ``<path>.partial`` and, on normal end, error or Ctrl-C, finishes the file
(summary and indexes) and renames it to ``<path>``: a file under the final name is always a
complete, indexed MCAP whose message counts match what was written.

The file is written by the Foxglove SDK's MCAP writer (``foxglove-sdk``, Rust): about 1 us per
message against about 5 us for the pure-Python ``mcap`` writer, which stays the library used to
read logs. Each recorder has its own ``foxglove.Context``, so its channels reach its file only.
JSON messages are encoded by orjson (about 15 times faster than ``json`` for floats; numbers as
the shortest text that reads back to the same float). The per-step paths are
:meth:`Recorder.write_json_rows` (one message per row of an array) and
:meth:`Recorder.write_proto_bytes` (messages serialised by the builders of :mod:`cosim.log.scene`).

Contract of the log:

- ``log_time`` is the simulation time in integer nanoseconds, non-decreasing through the whole
  file (messages and attachments); ``publish_time = log_time``; no wall clock anywhere, so the
  same run gives the same bytes. Sequence numbers count from 1 per channel.
- One schema per topic, registered lazily on the first write. JSON channels (schema encoding
  ``jsonschema``, message encoding ``json``) for the project's own signals; protobuf channels for
  the Foxglove well-known schemas (schema name e.g. ``foxglove.SceneUpdate``, data the message's
  ``FileDescriptorSet``).
- NaN/inf is never logged as data: writing one raises ``ValueError`` naming the topic and key.
- A hard kill loses at most the open chunk. Chunks are closed by size (``chunk_size`` bytes of
  uncompressed records) and by simulated time: when a message is more than ``chunk_sim_ns`` after
  the first message of the open chunk, the open chunk is written and the file flushed first.
  A metadata record or an attachment also closes the open chunk.
- Closing adds a metadata record ``cosim.log.recording`` with ``status`` (``complete`` or
  ``aborted``), the abort ``reason`` and the ``message_count``, so a reader can tell a finished
  run from an aborted one.

Topic paths used by the shipped Foxglove layout (``cosim/data/foxglove_layout.json``):
``/chute_XX/truth`` (JSON with the plant outputs ``x y z vx vy vz heading phase``),
``/chute_XX/estimate_error`` (JSON ``horizontal`` and ``vertical``: |EKF estimate - truth|, m),
``/chute_XX/location`` (``foxglove.LocationFix``), ``/swarm/scene`` (``foxglove.SceneUpdate``),
``/tf`` (``foxglove.FrameTransforms``), ``/events`` (``foxglove.Log``).
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import foxglove
import numpy as np
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from google.protobuf.message import Message as ProtoMessage
from mcap.writer import CompressionType
from mcap_protobuf.schema import build_file_descriptor_set
from numpy.typing import ArrayLike

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_CHUNK_SIM_NS",
    "PARTIAL_SUFFIX",
    "RECORDING_METADATA",
    "CompressionType",
    "Recorder",
    "default_compression",
    "layout_path",
    "write_layout",
]

DEFAULT_CHUNK_SIZE = 1024 * 1024
#: default bound of the simulated time spanned by one chunk: 10 s
DEFAULT_CHUNK_SIM_NS = 10_000_000_000
PARTIAL_SUFFIX = ".partial"
#: name of the metadata record the recorder adds when it closes
RECORDING_METADATA = "cosim.log.recording"
_MAX_TIME_NS = 2**64 - 1
#: bytes of an MCAP Message record besides its data (opcode, length, channel id, sequence, times)
_MESSAGE_RECORD_BYTES = 1 + 8 + 2 + 4 + 8 + 8
#: bytes of a Schema or Channel record besides its name, encoding and data fields (a bound)
_RECORD_BYTES = 64
_COMPRESSION = {
    CompressionType.NONE: None,
    CompressionType.LZ4: MCAPCompression.Lz4,
    CompressionType.ZSTD: MCAPCompression.Zstd,
}
#: zstd level: 1 compresses the logs as well as the default 3 (within 5 %), about 30 % faster
_ZSTD_LEVEL = 1
#: topic lists of :meth:`Recorder.write_json_rows` whose channels are kept at hand
_MAX_TOPIC_LISTS = 64
#: JSON scalars besides float (checked for NaN/inf separately)
_SCALAR_TYPES = frozenset({int, str, bool, type(None)})


def default_compression() -> CompressionType:
    """Chunk compression: zstd if ``zstandard`` is installed, else lz4, else none.

    The writer supports all three; the choice is about the Python ``mcap`` reader, which needs
    ``zstandard`` or ``lz4`` to read compressed chunks.
    """
    if importlib.util.find_spec("zstandard") is not None:
        return CompressionType.ZSTD
    if importlib.util.find_spec("lz4") is not None:
        return CompressionType.LZ4
    return CompressionType.NONE


def _create_channel(
    context: foxglove.Context, topic: str, schema: foxglove.Schema, message_encoding: str
) -> Any:
    """A channel of ``context`` only, outside the SDK's process-wide table of channels.

    The one place that uses the SDK's private ``Context._create_channel``: the public
    ``foxglove.Channel`` calls it too, but also keeps every channel in a module-level dict
    for ``foxglove.log``, which would keep each recorder's channels alive for the life of the
    process. ``tests/cosim/test_recorder.py`` checks it, so a change of the SDK fails a test.
    """
    return context._create_channel(topic, message_encoding=message_encoding, schema=schema)


class _Channel:
    """A topic's channel: the SDK channel, its schema and the messages written to it."""

    __slots__ = ("base", "schema_name", "json_schema", "schema_key", "count")

    def __init__(
        self, base: Any, schema_name: str, json_schema: Mapping[str, Any] | None, key: Any
    ) -> None:
        self.base = base
        self.schema_name = schema_name
        self.json_schema = json_schema  # a copy of the JSON schema registered (json channels)
        # the JSON schema or message class passed at registration: the cheap check, by identity
        self.schema_key = key
        self.count = 0


class _NoFile:
    """The MCAP writer of a recorder without a file: every call does nothing."""

    def write_metadata(self, name: str, data: dict[str, str]) -> None: ...
    def attach(self, **kwargs: Any) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


class Recorder:
    """Writes one run's MCAP log; finished and renamed from ``.partial`` when it ends.

    Use as a context manager: a normal exit calls :meth:`close`, an exception (including
    ``KeyboardInterrupt``) calls :meth:`abort` with the exception text and re-raises. Either way
    the file is finished, indexed and renamed. SIGTERM must be turned into an exception by the
    caller (e.g. a handler raising ``SystemExit``) to take the same path.

    Parameters
    ----------
    path : str or Path
        Final file name, e.g. ``logs/drop-7.mcap``; the data go to ``<path>.partial`` until the
        recorder ends. Parent folders are created; an existing file is replaced on close.
    chunk_size : int, optional
        Close a chunk when its uncompressed records exceed this many bytes.
    chunk_sim_ns : int, optional
        Close a chunk (and flush the file) before a message more than this many simulated ns
        after the chunk's first message: a hard kill loses at most this much simulated time.
    compression : CompressionType, optional
        Chunk compression (``mcap.writer.CompressionType``); default
        :func:`default_compression`.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        chunk_sim_ns: int = DEFAULT_CHUNK_SIM_NS,
        compression: CompressionType | None = None,
    ) -> None:
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if isinstance(chunk_sim_ns, bool) or not isinstance(chunk_sim_ns, int) or chunk_sim_ns <= 0:
            raise ValueError(f"chunk_sim_ns must be a positive integer, got {chunk_sim_ns!r}")
        compression = default_compression() if compression is None else compression
        if compression not in _COMPRESSION:
            raise ValueError(f"unknown compression {compression!r}")
        #: None: no file, the messages go to the context's other sinks alone (a live view)
        self._file = path is not None
        self._path = Path(path) if path is not None else Path("(no file)")
        self._partial = self._path.with_name(self._path.name + PARTIAL_SUFFIX)
        self._server: Any = None
        self._chunk_size = int(chunk_size)
        self._chunk_sim_ns = chunk_sim_ns
        self._channels: dict[str, _Channel] = {}
        self._schemas: dict[tuple[str, str], bytes] = {}
        self._integers: dict[tuple[str, tuple[str, ...]], tuple[int, ...]] = {}
        self._topic_lists: dict[tuple[str, tuple[str, ...]], tuple[Any, list[_Channel]]] = {}
        self._last_ns = 0
        self._chunk_start_ns: int | None = None
        self._chunk_bytes = 0
        self._closed = False
        self._status = "open"
        self._context = foxglove.Context()
        if not self._file:
            self._writer: Any = _NoFile()
            return
        self._path.parent.mkdir(parents=True, exist_ok=True)
        # Chunks are closed here (by size and simulated time), not by the SDK: chunk_size=None.
        # One compression thread: multi-threaded zstd only adds hand-over costs at these sizes.
        self._writer = foxglove.open_mcap(
            self._partial,
            allow_overwrite=True,
            context=self._context,
            writer_options=MCAPWriteOptions(
                compression=_COMPRESSION[compression],
                profile="",
                chunk_size=None,
                compression_threads=0,
                compression_level=_ZSTD_LEVEL if compression is CompressionType.ZSTD else 0,
            ),
        )

    # ------------------------------------------------------------------ lifetime

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}")

    def close(self) -> dict[str, int]:
        """Finish the log (status ``complete``) and rename it; idempotent.

        Returns
        -------
        dict of str to int
            Messages written per topic.
        """
        if not self._closed:
            self._finish("complete", "")
        return self.counts

    def abort(self, reason: str) -> dict[str, int]:
        """Finish the log with status ``aborted`` and ``reason``, and rename it; idempotent.

        Returns
        -------
        dict of str to int
            Messages written per topic.
        """
        if not self._closed:
            self._finish("aborted", reason)
        return self.counts

    def _finish(self, status: str, reason: str) -> None:
        # Marked closed first: a failure below leaves the ``.partial`` file (visibly unfinished)
        # and a second close() does not try again.
        self._closed = True
        try:
            self._writer.write_metadata(
                RECORDING_METADATA,
                {
                    "status": status,
                    "reason": reason,
                    "message_count": str(sum(c.count for c in self._channels.values())),
                },
            )
        finally:
            self._writer.close()  # summary and indexes; the SDK closes the file
            for channel in self._channels.values():
                channel.base.close()
            if self._server is not None:
                self._server.stop()
                self._server = None
        if self._file:
            with open(self._partial, "rb") as f:
                os.fsync(f.fileno())
            os.replace(self._partial, self._path)
        self._status = status

    def serve(self, host: str, port: int) -> int:
        """Serve every message written from now on, live, on Foxglove's WebSocket protocol
        (foxglove-sdk's server, on this recorder's own context); returns the port. Stopped
        when the recorder ends."""
        self._check_open()
        try:
            self._server = foxglove.start_server(name="cosim", host=host, port=port,
                                                 context=self._context)  # fmt: skip
        except Exception as err:  # noqa: BLE001 - the SDK raises its own kinds: one answer
            from cosim.log.outputs import OutputError

            raise OutputError(f"cannot serve the live view on {host}:{port}: {err} (another "
                              "--live run? choose --live-port)") from None  # fmt: skip
        return int(self._server.port)

    @property
    def path(self) -> Path:
        """Final path of the log (exists once the recorder has ended)."""
        return self._path

    @property
    def partial_path(self) -> Path:
        """Path written while the recorder is open: ``<path>.partial``."""
        return self._partial

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def status(self) -> str:
        """``open``, then ``complete`` or ``aborted``."""
        return self._status

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic (a copy), in the order the topics first appeared."""
        return {topic: c.count for topic, c in self._channels.items()}

    # ------------------------------------------------------------------ writing

    def write_json(
        self,
        topic: str,
        schema_name: str,
        json_schema: Mapping[str, Any],
        message: Mapping[str, Any],
        log_time_ns: int,
    ) -> None:
        """Write a JSON message; the topic's schema is registered on its first message.

        Parameters
        ----------
        topic : str
            Topic, e.g. ``/chute_03/truth``.
        schema_name : str
            Schema name, e.g. ``cosim.Truth``; a name stands for one JSON schema in the file.
        json_schema : Mapping
            JSON Schema of the message (stored once per schema name).
        message : Mapping
            The message: str keys; values may be numbers, str, bool, None, lists, mappings,
            numpy scalars and arrays (converted with ``tolist``). A flat dict of Python
            numbers, str, bool, None, lists of them (up to two levels) and dicts of them (one
            level) takes a fast path
            (about 1 us for 8 floats). Numbers are written with the shortest text that reads
            back to the same float (orjson).
        log_time_ns : int
            Simulation time, integer ns, >= the previous record's.

        Raises
        ------
        ValueError
            A non-finite number (naming topic and key), a bad or decreasing time, or a schema
            that differs from the one registered for the topic or schema name.
        """
        if self._closed:
            self._check_open()
        t = log_time_ns
        if type(t) is not int or not self._last_ns <= t <= _MAX_TIME_NS:
            t = self._check_time(topic, t)
        data = _flat_json(message)
        if data is None:
            if not isinstance(message, Mapping):
                raise TypeError(f"{topic}: a JSON message must be a mapping, got {type(message)}")
            data = _dumps(_jsonable(message, topic, ""))
        channel = self._json_channel(topic, schema_name, json_schema)
        self._log(channel, data, t)

    def write_json_rows(
        self,
        topics: Sequence[str],
        schema_name: str,
        json_schema: Mapping[str, Any],
        fields: Sequence[str],
        values: ArrayLike,
        log_time_ns: int,
    ) -> None:
        """Write one flat JSON message per row: ``{fields[j]: values[k, j]}`` on ``topics[k]``.

        The same messages as :meth:`write_json` with ``dict(zip(fields, values[k]))``, with one
        numpy call to check for NaN/inf. A field whose type in ``json_schema["properties"]`` is
        ``"integer"`` is written as an integer; its values must be integral.

        Parameters
        ----------
        topics : sequence of str
            One topic per row, e.g. ``/chute_00/truth`` .. ``/chute_12/truth``.
        schema_name, json_schema
            As for :meth:`write_json`; the same for every topic.
        fields : sequence of str
            The keys, in order.
        values : array_like, shape (len(topics), len(fields))
            The numbers.
        log_time_ns : int
            Simulation time, integer ns, >= the previous record's.

        Raises
        ------
        ValueError
            A wrong shape, a non-finite number or a non-integral value of an integer field
            (naming topic and key), a bad or decreasing time, or a schema mismatch.
        """
        if self._closed:
            self._check_open()
        fields = tuple(fields)
        what = topics[0] if len(topics) else schema_name
        t = log_time_ns
        if type(t) is not int or not self._last_ns <= t <= _MAX_TIME_NS:
            t = self._check_time(what, t)
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape != (len(topics), len(fields)):
            raise ValueError(
                f"{what}: values must have shape ({len(topics)}, {len(fields)}) (topics, fields), "
                f"got {arr.shape}"
            )
        finite = np.isfinite(arr)
        if not finite.all():
            k, j = (int(i) for i in np.argwhere(~finite)[0])
            raise _non_finite(topics[k], fields[j], float(arr[k, j]))
        integer_columns = self._integer_columns(schema_name, json_schema, fields)
        rows = arr.tolist()
        for j in integer_columns:
            column = arr[:, j]
            bad = np.flatnonzero(column != np.trunc(column))
            if bad.size:
                k = int(bad[0])
                raise ValueError(
                    f"{topics[k]}: key {fields[j]!r} is an integer in the schema, got {column[k]!r}"
                )
            for row in rows:
                row[j] = int(row[j])
        channels = self._row_channels(topics, schema_name, json_schema)
        if not channels:
            return
        self._log_many(channels, [_dumps(dict(zip(fields, row, strict=True))) for row in rows], t)

    def write_proto(
        self, topic: str, message: ProtoMessage, log_time_ns: int, *, check_finite: bool = True
    ) -> None:
        """Write a protobuf message (a Foxglove well-known schema such as SceneUpdate).

        The schema (name ``message.DESCRIPTOR.full_name``, e.g. ``foxglove.SceneUpdate``, data
        the ``FileDescriptorSet`` of its file and dependencies) is registered on the topic's
        first message. Serialisation is deterministic.

        Parameters
        ----------
        topic : str
            Topic, e.g. ``/swarm/scene``.
        message : google.protobuf.message.Message
            The message.
        log_time_ns : int
            Simulation time, integer ns, >= the previous record's.
        check_finite : bool, optional
            Walk the message and reject NaN/inf in float fields. Costs about 4 us per
            sub-message (a SceneUpdate with 10 000 trail points: ~40 ms against ~1 ms to
            serialise); the builders in :mod:`cosim.log.scene` already check their inputs, so a
            caller logging their output at a high rate may pass False.
        """
        if self._closed:
            self._check_open()
        t = log_time_ns
        if type(t) is not int or not self._last_ns <= t <= _MAX_TIME_NS:
            t = self._check_time(topic, t)
        if not isinstance(message, ProtoMessage):
            raise TypeError(f"{topic}: expected a protobuf message, got {type(message)}")
        name = message.DESCRIPTOR.full_name
        if check_finite:
            bad = _non_finite_field(message, "")
            if bad is not None:
                raise ValueError(
                    f"{topic}: non-finite value in {name} field {bad!r}; "
                    "NaN/inf must never be logged as data"
                )
        self._write_encoded(topic, type(message), message.SerializeToString(deterministic=True), t)

    def write_proto_bytes(
        self, topic: str, message_type: type[ProtoMessage], data: bytes, log_time_ns: int
    ) -> None:
        """Write a serialised protobuf message (e.g. from
        :func:`cosim.log.scene.scene_update_bytes`).

        Like :meth:`write_proto` with ``check_finite=False``, without building the message:
        ``data`` is logged as it is. For the ``*_bytes`` builders of :mod:`cosim.log.scene`, which
        check their inputs (no NaN/inf reaches the encoding).

        Parameters
        ----------
        topic : str
            Topic, e.g. ``/swarm/scene``.
        message_type : type of google.protobuf.message.Message
            The message's class (e.g. ``SceneUpdate``): the topic's schema.
        data : bytes
            The message in the protobuf wire format.
        log_time_ns : int
            Simulation time, integer ns, >= the previous record's.
        """
        if self._closed:
            self._check_open()
        t = log_time_ns
        if type(t) is not int or not self._last_ns <= t <= _MAX_TIME_NS:
            t = self._check_time(topic, t)
        if not (isinstance(message_type, type) and issubclass(message_type, ProtoMessage)):
            raise TypeError(f"{topic}: expected a protobuf message class, got {message_type!r}")
        if type(data) is not bytes:
            raise TypeError(f"{topic}: data must be bytes, got {type(data)}")
        self._write_encoded(topic, message_type, data, t)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record (e.g. seed, resolved scenario, versions); str keys and values.

        The record closes the open chunk. An empty mapping writes nothing.
        """
        self._check_open()
        if name == RECORDING_METADATA:
            raise ValueError(f"metadata name {name!r} is reserved for the recorder")
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise TypeError(f"metadata {name!r}: keys and values must be str, not at {bad}")
        self._writer.write_metadata(name, dict(data))
        self._chunk_closed()

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        """Attach a file (e.g. the scenario TOML) at simulation time ``log_time_ns``.

        ``log_time_ns`` takes part in the non-decreasing order of the file; ``create_time`` is 0
        (unknown: never the wall clock). The attachment closes the open chunk.
        """
        self._check_open()
        t = self._check_time(f"attachment {name!r}", log_time_ns)
        if not isinstance(data, bytes | bytearray | memoryview):
            raise TypeError(f"attachment {name!r}: data must be bytes, got {type(data)}")
        self._writer.attach(
            log_time=t, create_time=0, name=name, media_type=media_type, data=bytes(data)
        )
        self._chunk_closed()
        self._last_ns = t

    def flush(self) -> None:
        """Write the open chunk and flush the file to the OS (no fsync)."""
        self._check_open()
        self._end_chunk()

    # ------------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self._path} is closed")

    def _check_time(self, what: str, log_time_ns: int) -> int:
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int | np.integer):
            raise ValueError(
                f"{what}: log_time_ns must be an integer number of nanoseconds, got "
                f"{type(log_time_ns).__name__} {log_time_ns!r}"
            )
        t = int(log_time_ns)
        if not 0 <= t <= _MAX_TIME_NS:
            raise ValueError(f"{what}: log_time_ns must lie in [0, 2**64), got {t}")
        if t < self._last_ns:
            raise ValueError(
                f"{what}: log_time_ns {t} is before the previous record's {self._last_ns}; "
                "log times must be non-decreasing"
            )
        return t

    def _json_channel(
        self, topic: str, schema_name: str, json_schema: Mapping[str, Any]
    ) -> _Channel:
        """The topic's JSON channel, registered on first use; ValueError on a schema mismatch.

        The schema is compared by identity with the object registered first, then by value.
        """
        channel = self._channels.get(topic)
        if (
            channel is not None
            and channel.schema_name == schema_name
            and channel.json_schema is not None
            and (json_schema is channel.schema_key or json_schema == channel.json_schema)
        ):
            return channel
        if channel is not None:
            raise ValueError(
                f"{topic}: topic already has schema {channel.schema_name!r} (with another JSON "
                "schema or name); one schema per topic"
            )
        schema_data = json.dumps(
            _jsonable(json_schema, topic, "<schema>"), sort_keys=True, separators=(",", ":")
        ).encode()
        return self._register(
            topic,
            schema_name,
            "jsonschema",
            schema_data,
            "json",
            copy.deepcopy(json_schema),
            json_schema,
        )

    def _row_channels(
        self, topics: Sequence[str], schema_name: str, json_schema: Mapping[str, Any]
    ) -> list[_Channel]:
        """The JSON channels of ``topics`` (see :meth:`_json_channel`), cached per topic list.

        A hit needs the same schema object as the cached list's; the cache holds few lists.
        """
        key = (schema_name, tuple(topics))
        cached = self._topic_lists.get(key)
        if cached is not None and cached[0] is json_schema:
            return cached[1]
        channels = [self._json_channel(topic, schema_name, json_schema) for topic in topics]
        if len(self._topic_lists) >= _MAX_TOPIC_LISTS:
            self._topic_lists.clear()
        self._topic_lists[key] = (json_schema, channels)
        return channels

    def _integer_columns(
        self, schema_name: str, json_schema: Mapping[str, Any], fields: tuple[str, ...]
    ) -> tuple[int, ...]:
        """Columns of ``fields`` typed ``"integer"`` in the schema; TypeError for a non-str key.

        Cached per schema name (one JSON schema per name in a file) and fields.
        """
        key = (schema_name, fields)
        cached = self._integers.get(key)
        if cached is not None:
            return cached
        bad = [f for f in fields if not isinstance(f, str)]
        if bad:
            raise TypeError(f"{schema_name}: JSON object keys must be str, got {bad[0]!r}")
        properties = json_schema.get("properties", {})
        integers = tuple(
            j
            for j, field in enumerate(fields)
            if isinstance(properties.get(field), Mapping)
            and properties[field].get("type") == "integer"
        )
        self._integers[key] = integers
        return integers

    def _register(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        data: bytes,
        msg_encoding: str,
        json_schema: Mapping[str, Any] | None,
        schema_key: Any,
    ) -> _Channel:
        """Register the topic's channel; one schema record per distinct schema.

        The writer shares the schema record of an equal schema (name, encoding and data); a
        name registered with other data is an error.
        """
        key = (schema_encoding, schema_name)
        known = self._schemas.get(key)
        if known is None:
            self._schemas[key] = data
            self._chunk_bytes += _RECORD_BYTES + len(schema_name) + len(data)
        elif known != data:
            raise ValueError(
                f"{topic}: schema name {schema_name!r} is already registered with a different "
                "schema"
            )
        schema = foxglove.Schema(name=schema_name, encoding=schema_encoding, data=data)
        base = _create_channel(self._context, topic, schema, msg_encoding)
        self._chunk_bytes += _RECORD_BYTES + len(topic)
        channel = _Channel(base, schema_name, json_schema, schema_key)
        self._channels[topic] = channel
        return channel

    def _write_encoded(
        self, topic: str, message_type: type[ProtoMessage], data: bytes, t: int
    ) -> None:
        channel = self._channels.get(topic)
        if channel is None or channel.schema_key is not message_type:
            name = message_type.DESCRIPTOR.full_name
            if channel is not None:
                if channel.json_schema is None and channel.schema_name == name:
                    self._log(channel, data, t)  # another class of the same message
                    return
                raise ValueError(
                    f"{topic}: topic has schema {channel.schema_name!r}, cannot write a {name}"
                )
            schema_data = build_file_descriptor_set(message_type).SerializeToString()
            channel = self._register(
                topic, name, "protobuf", schema_data, "protobuf", None, message_type
            )
        self._log(channel, data, t)

    def _log(self, channel: _Channel, data: bytes, t: int) -> None:
        self._log_many((channel,), (data,), t)

    def _log_many(self, channels: Sequence[_Channel], data: Sequence[bytes], t: int) -> None:
        """Log ``data[k]`` on ``channels[k]`` at ``t`` (checked), closing chunks as due.

        Before the messages, the open chunk is closed if it began more than ``chunk_sim_ns``
        before ``t``; after a message, if its records exceed ``chunk_size`` bytes.
        """
        if self._chunk_start_ns is not None and t - self._chunk_start_ns > self._chunk_sim_ns:
            self._end_chunk()
        size, limit = self._chunk_bytes, self._chunk_size
        for channel, payload in zip(channels, data, strict=True):
            channel.base.log(payload, t)
            channel.count += 1
            size += len(payload) + _MESSAGE_RECORD_BYTES
            if size > limit:
                self._end_chunk()
                size = 0
        self._chunk_bytes = size
        self._last_ns = t
        if self._chunk_start_ns is None and size:
            self._chunk_start_ns = t

    def _end_chunk(self) -> None:
        """Write the open chunk (if any) and flush the file to the OS."""
        self._writer.flush()
        self._chunk_closed()

    def _chunk_closed(self) -> None:
        self._chunk_start_ns = None
        self._chunk_bytes = 0


def _flat_json(message: Any) -> bytes | None:
    """JSON of a flat message, or None for the general path (which also names a NaN's key).

    Flat: a dict whose values are Python numbers, str, bool or None, or lists of those or of
    lists of those (what ``ndarray.tolist()`` gives for 1-D and 2-D arrays), or dicts of those
    (one level, as ``{"x": .., "y": ..}``), with no NaN/inf.
    orjson raises TypeError for a key that is not a str and an integer beyond 64 bits.
    """
    if type(message) is not dict:
        return None
    isfinite = math.isfinite
    for value in message.values():
        kind = type(value)
        if kind is float:
            if not isfinite(value):
                return None
        elif kind is list:
            for item in value:
                kind = type(item)
                if kind is float:
                    if not isfinite(item):
                        return None
                elif kind is list:
                    for x in item:
                        if type(x) is float:
                            if not isfinite(x):
                                return None
                        elif type(x) not in _SCALAR_TYPES:
                            return None
                elif kind not in _SCALAR_TYPES:
                    return None
        elif kind is dict:  # one level of nesting, e.g. {"x": 1.0, "y": 2.0}
            for x in value.values():
                if type(x) is float:
                    if not isfinite(x):
                        return None
                elif type(x) not in _SCALAR_TYPES:
                    return None
        elif kind not in _SCALAR_TYPES:
            return None
    try:
        return orjson.dumps(message)
    except TypeError:
        return None


def _dumps(value: Any) -> bytes:
    """Compact JSON of plain Python values without NaN/inf (as :func:`_jsonable` returns)."""
    try:
        return orjson.dumps(value)
    except TypeError:  # an integer beyond 64 bits
        return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def _jsonable(value: Any, topic: str, key: str) -> Any:
    """``value`` with numpy scalars/arrays as Python objects; ValueError on NaN/inf at ``key``."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise _non_finite(topic, key, value)
        return float(value)
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            finite = np.isfinite(value)
            if not finite.all():
                index = "".join(f"[{int(i)}]" for i in np.argwhere(~finite)[0])
                raise _non_finite(topic, key + index, value[~finite][0])
            return value.tolist()
        if value.dtype.kind in "biu":
            return value.tolist()
        raise TypeError(f"{topic}: key {key!r}: cannot log a numpy array of dtype {value.dtype}")
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{topic}: key {key!r}: JSON object keys must be str, got {k!r}")
            out[k] = _jsonable(v, topic, f"{key}.{k}" if key else k)
        return out
    if isinstance(value, list | tuple):
        return [_jsonable(v, topic, f"{key}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"{topic}: key {key!r}: cannot log a {type(value).__name__} as JSON")


def _non_finite(topic: str, key: str, value: Any) -> ValueError:
    return ValueError(
        f"{topic}: non-finite value {value!r} at key {key!r}; NaN/inf must never be logged as data"
    )


def _non_finite_field(message: ProtoMessage, prefix: str) -> str | None:
    """Path of the first NaN/inf float field in ``message``, or None."""
    for field, value in message.ListFields():
        found = _non_finite_value(value, prefix + field.name)
        if found is not None:
            return found
    return None


def _non_finite_value(value: Any, path: str) -> str | None:
    if isinstance(value, float):
        return None if math.isfinite(value) else path
    if isinstance(value, ProtoMessage):
        return _non_finite_field(value, path + ".")
    if isinstance(value, str | bytes | int):
        return None
    items = value.items() if hasattr(value, "items") else enumerate(value)  # map / repeated
    for index, item in items:
        found = _non_finite_value(item, f"{path}[{index!r}]")
        if found is not None:
            return found
    return None


# ---------------------------------------------------------------------- Foxglove layout

from .layout import layout_path, write_layout  # noqa: E402  (the layout lives in its module)
