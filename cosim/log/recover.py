"""What can be read of an unfinished or damaged log, and ``cosim recover``.

A run killed hard (SIGKILL, power loss) leaves ``<log>.mcap.partial``: every chunk closed before
the kill is on disk (chunks close by size and every ``chunk_sim_ns`` of simulated time), the
chunk being written and the summary are not. :func:`scan` reads such a file front to back with
the stream reader and keeps every complete record; :func:`recover` writes those records into a
new, finished and indexed MCAP (schemas, channels, messages in their order, metadata and
attachments), with the ``cosim.log.recording`` metadata saying ``recovered`` and how much was
kept. The same works on a finished log whose tail is corrupt.
"""

from __future__ import annotations

import io
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from .outputs import LogLock
from .recorder import PARTIAL_SUFFIX, RECORDING_METADATA

__all__ = ["Scan", "RecoverError", "scan", "recover", "default_output"]


MAGIC = b"\x89MCAP0\r\n"
#: the length the writer puts on the chunk it is still writing (filled in when it closes it)
UNFINISHED_LENGTH = 2**64 - 1
UNFINISHED_CHUNK = "the chunk being written when the run stopped (unfinished)"


class RecoverError(ValueError):
    """Nothing to recover from, or nowhere to write the recovered log (exit 2)."""


@dataclass
class Scan:
    """The complete records of an MCAP file read front to back, and where reading stopped."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    chunks: int = 0
    #: chunks whose records could not be read (their time span and why); the scan goes on
    corrupt: list[str] = field(default_factory=list)
    finished: bool = False  # a footer was read: the file is a complete MCAP
    stopped: str = ""  # why reading stopped before the end, when it did

    @property
    def time_range_s(self) -> tuple[float, float] | None:
        if not self.messages:
            return None
        return self.messages[0].log_time / 1e9, max(m.log_time for m in self.messages) / 1e9

    def describe(self) -> str:
        span = self.time_range_s
        when = f", t = {span[0]:g} .. {span[1]:g} s" if span else ""
        lost = f" ({len(self.corrupt)} corrupt chunks skipped)" if self.corrupt else ""
        return (f"{len(self.messages)} messages on {len(self.channels)} channels in "
                f"{self.chunks} complete chunks{when}{lost}")  # fmt: skip


def scan(data: bytes) -> Scan:
    """Every complete record of ``data``, in file order; stops at the first unreadable one."""
    out = Scan()
    if not data.startswith(MAGIC):
        out.stopped = "not an MCAP file (it does not start with the MCAP magic bytes)"
        return out
    reader = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True)
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                try:
                    _chunk(record, out)
                except Exception as err:  # noqa: BLE001 - framing intact: skip this chunk only
                    out.corrupt.append(f"t = {record.message_start_time / 1e9:g} .. "
                                       f"{record.message_end_time / 1e9:g} s: "
                                       f"{type(err).__name__}: {err}")  # fmt: skip
            else:
                _record(record, out)
            if isinstance(record, Footer):
                out.finished = True
    except RecordLengthLimitExceeded as err:
        # the exception keeps only its text: "<OPCODE> record has length <n> that exceeds ..."
        unfinished = f"CHUNK record has length {UNFINISHED_LENGTH} " in str(err)
        out.stopped = UNFINISHED_CHUNK if unfinished else f"a corrupt record ({err})"
    except EndOfFile:
        out.stopped = "the file ends inside a record (cut short)"
    except Exception as err:  # noqa: BLE001 - the first unreadable byte ends the scan
        out.stopped = f"{type(err).__name__}: {err}".rstrip(": ")
    return out


def _chunk(chunk: Chunk, out: Scan) -> None:
    """The records of one chunk, all or nothing (a corrupt chunk adds none and raises)."""
    inner = Scan()
    data = _decompress(chunk)
    if len(data) != chunk.uncompressed_size or (
        chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc
    ):
        raise ValueError(f"chunk at t = {chunk.message_start_time / 1e9:g} s is corrupt "
                         "(size or CRC differs)")  # fmt: skip
    body = StreamReader(io.BytesIO(data), skip_magic=True)
    try:
        for record in body.records:
            _record(record, inner)
    except EndOfFile:  # a chunk's records end with its data (checked whole above)
        pass
    out.schemas.update(inner.schemas)
    out.channels.update(inner.channels)
    out.messages += inner.messages
    out.chunks += 1


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "":
        return chunk.data
    raise ValueError(f"unknown chunk compression {chunk.compression!r}")


def _record(record: object, out: Scan) -> None:
    if isinstance(record, Schema):
        out.schemas[record.id] = record
    elif isinstance(record, Channel):
        out.channels[record.id] = record
    elif isinstance(record, Message):
        out.messages.append(record)
    elif isinstance(record, Metadata):
        out.metadata.append(record)
    elif isinstance(record, Attachment):
        out.attachments.append(record)


def default_output(path: Path) -> Path:
    """``x.mcap.partial`` -> ``x.mcap``; any other ``x.mcap`` -> ``x.recovered.mcap``."""
    if path.name.endswith(PARTIAL_SUFFIX):
        return path.with_name(path.name[: -len(PARTIAL_SUFFIX)])
    return path.with_name(f"{path.stem}.recovered.mcap")


def recover(path: Path, out: Path | None = None, *, overwrite: bool = False) -> tuple[Path, Scan]:
    """Write every readable message of ``path`` into a finished, indexed MCAP ``out``.

    Its ``cosim.log.recording`` metadata has ``status = recovered``, the ``message_count``, the
    source file and why reading stopped; the other metadata and attachments are copied.

    Raises
    ------
    RecoverError
        ``path`` is missing or holds no readable message; ``out`` exists (without
        ``overwrite``) or is ``path`` itself.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise RecoverError(f"{path}: no such file")
    out = Path(out).expanduser() if out is not None else default_output(path)
    if out.resolve() == path.resolve():
        raise RecoverError(f"{out}: the recovered log cannot replace the file it is read from")
    if out.exists() and not overwrite:
        raise RecoverError(f"{out} exists; choose another --out (or --force to replace it)")
    with LogLock(out if path.name.endswith(PARTIAL_SUFFIX) else path):  # no run writes it now
        return _recover(path, out)


def _recover(path: Path, out: Path) -> tuple[Path, Scan]:
    from mcap.writer import Writer

    from .recorder import default_compression

    found = scan(path.read_bytes())
    if not found.messages:
        why = f" ({found.stopped})" if found.stopped else ""
        raise RecoverError(f"{path}: no readable message to recover{why}")
    # not <out>.partial: that is, most often, the file being recovered
    partial = out.with_name(out.name + ".recovering")
    compression = default_compression()
    with partial.open("wb") as stream:
        writer = Writer(stream, compression=compression)
        writer.start(profile="", library="parachute-cosim recover")
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                      for sid, s in found.schemas.items()}  # fmt: skip
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                    schema_ids.get(c.schema_id, 0), c.metadata)
                       for cid, c in found.channels.items()}  # fmt: skip
        for meta in found.metadata:  # first, as a run writes them
            if meta.name != RECORDING_METADATA:
                writer.add_metadata(meta.name, meta.metadata)
        for a in found.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in found.messages:
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time,
                               m.sequence)  # fmt: skip
        before = next((m.metadata for m in found.metadata if m.name == RECORDING_METADATA), {})
        writer.add_metadata(RECORDING_METADATA, {
            "status": "recovered",
            "reason": before.get("reason") or ("the run ended without finishing the log"
                                               if not found.finished else ""),
            "recovered_from": str(path),
            "stopped": found.stopped,
            "corrupt_chunks": "; ".join(found.corrupt),
            "message_count": str(len(found.messages)),
        })  # fmt: skip
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(partial, out)
    return out, found
