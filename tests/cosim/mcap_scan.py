"""Reading what a run has written so far: the records of a possibly unfinished MCAP file."""

from __future__ import annotations

import io
from pathlib import Path

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader


def chunks_in(data: bytes) -> tuple[list[Chunk], list[Message]]:
    """Chunk and message records of a (possibly truncated) MCAP byte string, by linear scan.

    An unfinished file ends inside or after the last complete record (EndOfFile), or with the
    chunk being written: the SDK's writer streams a chunk's compressed data to the file behind
    a placeholder length (2**64 - 1) that it fills in when the chunk is closed.
    """
    chunks, messages = [], []
    reader = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True)
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                chunks.append(record)
    except (EndOfFile, RecordLengthLimitExceeded):
        pass
    reader = StreamReader(io.BytesIO(data), skip_magic=False)
    try:
        for record in reader.records:
            if isinstance(record, Message):
                messages.append(record)
    except (EndOfFile, RecordLengthLimitExceeded):
        pass
    return chunks, messages


def messages_on_disk(path: Path) -> int:
    """How many messages of the (possibly unfinished, possibly absent) file can be read now."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return 0
    return len(chunks_in(data)[1])
