"""Appending a message record to an open MCAP chunk at a fraction of
``mcap.writer.Writer.add_message``'s cost, with the same bytes in the file."""

from __future__ import annotations

import struct

from mcap.records import MessageIndex
from mcap.writer import Writer

__all__ = ["MessageAppender"]

_MESSAGE_HEADER = struct.Struct("<BQHIQQ")  # opcode, record length, channel, seq, log, publish
_OPCODE_MESSAGE = 0x05
_MESSAGE_FIXED = 2 + 4 + 8 + 8  # the record's bytes before the data


class MessageAppender:
    """``Writer.add_message`` with the same effect on the file, at a fraction of its cost.

    mcap's ``add_message`` builds a record dataclass and writes it field by field
    (a ``struct.pack`` and a ``BytesIO.write`` each, plus a seek back for the
    length): ~25 µs a message here, a third of the recorder's time at 1 kHz. This
    writes the same bytes with one ``pack`` and updates the same statistics, chunk
    index and chunk bounds the writer keeps, so the file is byte-identical (a test
    writes one file each way and compares them). It reaches into the writer's
    private state, so it checks that state's shape once and otherwise (another mcap
    version, chunking off) calls ``add_message`` itself.
    """

    def __init__(self, writer: Writer, chunk_size: int) -> None:
        self._writer = writer
        self._chunk_size = chunk_size
        stats = getattr(writer, "_Writer__statistics", None)
        chunks = getattr(writer, "_Writer__chunk_builder", None)
        finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        self.fast = (
            stats is not None and chunks is not None and finalize is not None
            and all(hasattr(stats, a) for a in (
                "message_count", "message_start_time", "message_end_time",
                "channel_message_counts"))
            and all(hasattr(chunks, a) for a in (
                "num_messages", "message_start_time", "message_end_time",
                "message_indices", "record_writer"))
            and hasattr(chunks.record_writer, "_buffer")
            and getattr(writer, "_Writer__chunk_size", None) == chunk_size
        )
        self._stats = stats
        self._chunks = chunks
        self._finalize = finalize

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
            sequence: int) -> None:
        if not self.fast:
            self._writer.add_message(channel_id=channel_id, log_time=log_time, data=data,
                                     publish_time=publish_time, sequence=sequence)
            return
        st = self._stats
        cb = self._chunks
        assert st is not None and cb is not None and self._finalize is not None
        # Writer.add_message: file statistics.
        if st.message_count == 0:
            st.message_start_time = log_time
        elif log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        # ChunkBuilder.add_message: chunk bounds, message index, the record.
        if cb.num_messages == 0:
            cb.message_start_time = log_time
        elif log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = cb.record_writer._buffer  # replaced at every chunk end: read it each time
        offset = buf.tell()
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                  records=[])
        index.records.append((log_time, offset))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEADER.pack(_OPCODE_MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                                       sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()
