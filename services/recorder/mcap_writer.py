"""MCAP recording of protocol messages, readable by Foxglove and by ``mcap``.

Layout of a recording:

- one channel per Zenoh key expression (topic = the full key, e.g.
  ``forcehil/default/ft/wrench``), message encoding ``protobuf`` (default) or
  ``json`` (``McapRecorder(..., encoding="json")``);
- one schema per message type (name ``forcehil.<ClassName>``), generated from the
  protocol dataclasses' wire types: a protobuf ``FileDescriptorSet``
  (``proto_codec``) or a JSON schema (``json_codec``), so Foxglove knows every
  field and can plot it (``/forcehil/default/ft/wrench.force_N[2]``);
- ``publish_time`` = the message's ``stamp_ns``; ``log_time`` = when the
  recorder got it, on the rig's clock (the caller says; in simulated time it is
  the stamp of the rig's own messages, and the rig's receive time of a swapped
  controller's: ``services/recorder/rig_clock.py``);
- a metadata record ``forcehil.scenario`` with the scenario, seed, runtime and
  config dump, written first so that it survives a crash.

Crash safety: data lives in small zstd chunks, and the current chunk is closed
and handed to the OS every ``flush_interval_ns`` of *log time* (default 0.25 s)
and whenever it exceeds ``chunk_size`` bytes. A process killed with SIGKILL
therefore leaves a file whose complete chunks hold everything up to at most one
flush interval before the kill (the OS keeps written pages of a killed
process). Such a file has no summary or footer; :func:`read_recording` reads
it record by record and stops cleanly at the torn tail.
"""

from __future__ import annotations

import io
import json
import os
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

import protocol
from protocol.codec import wire_fields
from services.recorder import proto_codec
from services.recorder.json_codec import (
    BY_SCHEMA_NAME,
    MESSAGE_CLASSES,
    json_schema,
    message_from_json,
    message_to_json,
    schema_name,
)
from services.recorder.mcap_append import MessageAppender
from services.recorder.rig_clock import is_rig_message, is_rig_topic, topic_of_key

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_ENCODING",
    "DEFAULT_FLUSH_INTERVAL_NS",
    "ENCODINGS",
    "SCENARIO_METADATA",
    "McapRecorder",
    "RecordedMessage",
    "Recording",
    "json_schema",
    "message_from_json",
    "message_to_json",
    "read_recording",
    "schema_name",
    "wire_fields",
]


@dataclass(frozen=True)
class _Encoding:
    """How one message encoding writes schemas and messages and reads them back."""

    schema_encoding: str
    schema: Callable[[type[protocol.Message]], bytes]
    encode: Callable[[protocol.Message], bytes]
    decode: Callable[..., protocol.Message]


def _json_schema_bytes(cls: type[protocol.Message]) -> bytes:
    return json.dumps(json_schema(cls), separators=(",", ":")).encode()


#: Message encoding (the channels' ``message_encoding``) -> how to write and read it.
ENCODINGS: dict[str, _Encoding] = {
    proto_codec.MESSAGE_ENCODING: _Encoding(
        proto_codec.SCHEMA_ENCODING, proto_codec.file_descriptor_set,
        proto_codec.message_to_proto, proto_codec.message_from_proto),
    "json": _Encoding("jsonschema", _json_schema_bytes, message_to_json, message_from_json),
}
#: Protobuf: a tenth of JSON's cost a float (no shortest-repr formatting), same values.
DEFAULT_ENCODING = proto_codec.MESSAGE_ENCODING
#: Name of the metadata record carrying scenario, seed, runtime and config.
SCENARIO_METADATA = "forcehil.scenario"
#: Close the open chunk at least this often in log time (crash-loss bound).
DEFAULT_FLUSH_INTERVAL_NS = 250_000_000
#: Close the open chunk once it holds this many uncompressed bytes.
DEFAULT_CHUNK_SIZE = 256 * 1024



# -- writer -----------------------------------------------------------------------
def _metadata_strings(values: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata is str -> str: strings stay, everything else becomes JSON."""
    return {
        str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
        for k, v in values.items()
    }


class McapRecorder:
    """Writes protocol messages to an MCAP file; see the module docstring.

    ``metadata`` (scenario, seed, runtime, config, ...) is written at once as
    the ``forcehil.scenario`` metadata record; non-string values are stored as
    JSON. ``fsync=True`` additionally fsyncs at every flush (survives power
    loss, not only a killed process; costs a disk round trip per flush).
    ``encoding``: the messages' encoding, a key of :data:`ENCODINGS`.
    ``keep=True``: also keep what is written, as :func:`read_recording` would give it
    back (``kept``), so that the run's own outputs need not read the file again.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Any] | None = None,
        flush_interval_ns: int = DEFAULT_FLUSH_INTERVAL_NS,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: CompressionType = CompressionType.ZSTD,
        fsync: bool = False,
        encoding: str = DEFAULT_ENCODING,
        keep: bool = False,
    ) -> None:
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding: {encoding!r} is not one of {sorted(ENCODINGS)}")
        if flush_interval_ns <= 0:
            raise ValueError("flush_interval_ns: must be > 0")
        if chunk_size <= 0:
            raise ValueError("chunk_size: must be > 0")
        self._encoding = encoding
        self._enc = ENCODINGS[encoding]
        self._encode = self._enc.encode
        self.path = Path(path)
        self._file = open(self.path, "wb")  # closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile="", library="forcehil recorder")
        self._append = MessageAppender(self._writer, chunk_size).add
        self._flush_interval_ns = flush_interval_ns
        self._fsync = fsync
        self._schemas: dict[type[protocol.Message], int] = {}
        self._channels: dict[tuple[str, type[protocol.Message]], int] = {}
        self._counts: Counter[str] = Counter()
        self._max_seq: dict[str, int] = {}
        self._pending = 0
        self._last_flush_log_ns: int | None = None
        self._closed = False
        #: With ``keep``: every message and metadata record written, in file order.
        self.kept: Recording | None = Recording() if keep else None
        if metadata is not None:
            self.add_metadata(SCENARIO_METADATA, metadata)
        # Header and metadata reach the OS before any message is recorded.
        self.flush()

    @property
    def closed(self) -> bool:
        return self._closed

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Write an MCAP metadata record now (between chunks)."""
        self._check_open()
        strings = _metadata_strings(values)
        self._writer.add_metadata(name, strings)
        if self.kept is not None:
            self.kept.metadata[name] = strings

    def _channel(self, key: str, cls: type[protocol.Message]) -> int:
        # A key carries one message type; if a misbehaving publisher puts another
        # type on it, that pair gets its own channel (same topic) rather than
        # messages that contradict their channel's schema.
        ch = self._channels.get((key, cls))
        if ch is not None:
            return ch
        sid = self._schemas.get(cls)
        if sid is None:
            sid = self._writer.register_schema(schema_name(cls), self._enc.schema_encoding,
                                               self._enc.schema(cls))
            self._schemas[cls] = sid
        ch = self._writer.register_channel(
            key,
            self._encoding,
            sid,
            metadata={
                "message_type": cls.TYPE,
                "protocol_version": ".".join(map(str, protocol.PROTOCOL_VERSION)),
            },
        )
        self._channels[(key, cls)] = ch
        return ch

    def record(self, key: str, message: protocol.Message, log_time_ns: int) -> None:
        """Append ``message`` as received on Zenoh key ``key`` at ``log_time_ns``."""
        self._check_open()
        if log_time_ns < 0:
            raise ValueError(f"log_time_ns: {log_time_ns} is negative (MCAP times are unsigned)")
        if type(message) not in MESSAGE_CLASSES:
            # Only protocol types: anything else could not be read back.
            raise TypeError(f"{type(message).__name__} is not a protocol message type")
        try:
            data = self._encode(message)
        except ValueError as exc:
            raise ValueError(
                f"{key}: {message.TYPE} seq {message.seq} not recorded: {exc} "
                "(a NaN or infinite value)"
            ) from exc
        ch = self._channel(key, type(message))
        # MCAP's sequence is uint32; the full seq is in the JSON.
        publish_ns = max(message.stamp_ns, 0)
        self._append(ch, log_time_ns, data, publish_ns, message.seq & 0xFFFFFFFF)
        if self.kept is not None:
            # The object itself: every field is a double, an int or a string, which the
            # encodings give back exactly (tests/recorder: kept equals read back).
            self.kept.append(RecordedMessage(key, message, log_time_ns, publish_ns))
        self._counts[key] += 1
        prev = self._max_seq.get(key)
        if prev is None or message.seq > prev:
            self._max_seq[key] = message.seq
        self._pending += 1
        self.maybe_flush(log_time_ns)

    def maybe_flush(self, now_ns: int) -> bool:
        """Flush if a flush interval of log time has passed since the last one.

        A service host should also call this from a timer, so that a quiet rig
        does not keep its last messages in memory.
        """
        if self._closed:
            return False
        if self._last_flush_log_ns is None:
            self._last_flush_log_ns = now_ns
        if self._pending and now_ns - self._last_flush_log_ns >= self._flush_interval_ns:
            self.flush()
            self._last_flush_log_ns = now_ns
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk and hand all bytes to the OS (fsync if asked)."""
        self._check_open()
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._pending = 0

    def counts(self) -> dict[str, int]:
        """Messages recorded so far per key."""
        return dict(self._counts)

    def max_seq(self) -> dict[str, int]:
        """Highest ``seq`` recorded so far per key."""
        return dict(self._max_seq)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def close(self) -> None:
        """Write the summary and footer, and close the file. Idempotent."""
        if self._closed:
            return
        self._writer.finish()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._file.close()
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed")

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- reader -----------------------------------------------------------------------
@dataclass(frozen=True)
class RecordedMessage:
    """One message read back from a recording."""

    topic: str
    message: protocol.Message
    log_time_ns: int
    publish_time_ns: int


class Recording(list[RecordedMessage]):
    """The messages of a recording, in file order, plus what the reader learned.

    truncated: the file ended without a footer (writer killed, or cut).
    tail_error: why reading stopped early, ``None`` for a complete file.
    metadata: MCAP metadata records by name.
    skipped: per topic, messages read but not decoded (not of the ``types`` asked for).
    skipped_last_stamp_ns: the latest ``stamp_ns`` (MCAP ``publish_time``) among them.
    skipped_rig_last_stamp_ns: the same among those on the rig's own streams.
    """

    def __init__(self) -> None:
        super().__init__()
        self.truncated: bool = False
        self.tail_error: str | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.skipped: Counter[str] = Counter()
        self.skipped_last_stamp_ns: int | None = None
        self.skipped_rig_last_stamp_ns: int | None = None

    @property
    def recovered(self) -> int:
        """Number of messages recovered, decoded or skipped."""
        return len(self) + self.skipped.total()

    def counts(self) -> dict[str, int]:
        """Messages per topic, decoded or skipped."""
        return dict(Counter(m.topic for m in self) + self.skipped)

    def last_stamp_ns(self) -> int | None:
        """The latest ``stamp_ns`` of any message recovered, decoded or skipped."""
        stamps = [m.message.stamp_ns for m in self]
        if self.skipped_last_stamp_ns is not None:
            stamps.append(self.skipped_last_stamp_ns)
        return max(stamps) if stamps else None

    def rig_last_stamp_ns(self) -> int | None:
        """The latest stamp on the rig's own clock (:func:`is_rig_message`): what a
        swapped controller writes in its stamps never moves it. Falls back to
        :meth:`last_stamp_ns` for a recording with none of the rig's streams."""
        stamps = [m.message.stamp_ns for m in self
                  if is_rig_message(topic_of_key(m.topic), m.message)]
        if self.skipped_rig_last_stamp_ns is not None:
            stamps.append(self.skipped_rig_last_stamp_ns)
        return max(stamps) if stamps else self.last_stamp_ns()

    def of_type(self, cls: type[protocol.Message]) -> list[RecordedMessage]:
        return [m for m in self if isinstance(m.message, cls)]

    def skip(self, topic: str, publish_time_ns: int) -> None:
        """Count a message of ``topic`` that was read but not decoded, with its stamp."""
        self.skipped[topic] += 1
        last = self.skipped_last_stamp_ns
        if last is None or publish_time_ns > last:
            self.skipped_last_stamp_ns = publish_time_ns
        if is_rig_topic(topic_of_key(topic)):
            last = self.skipped_rig_last_stamp_ns
            if last is None or publish_time_ns > last:
                self.skipped_rig_last_stamp_ns = publish_time_ns

    def only(self, types: Collection[type[protocol.Message]]) -> Recording:
        """What ``read_recording(path, types=types)`` gives of this recording's file:
        the messages of those classes, the others counted in ``skipped``."""
        wanted = frozenset(types)
        out = Recording()
        out.truncated, out.tail_error = self.truncated, self.tail_error
        out.metadata = {k: dict(v) for k, v in self.metadata.items()}
        out.skipped = Counter(self.skipped)
        out.skipped_last_stamp_ns = self.skipped_last_stamp_ns
        out.skipped_rig_last_stamp_ns = self.skipped_rig_last_stamp_ns
        for m in self:
            if type(m.message) in wanted:
                out.append(m)
            else:
                out.skip(m.topic, m.publish_time_ns)
        return out


@dataclass
class _ReadState:
    types: frozenset[type[protocol.Message]] | None = None
    validate: bool = False
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)


def _chunk_records(chunk: Chunk) -> list[Any]:
    # CRC on: a chunk cut short or overwritten must not yield garbage messages.
    return breakup_chunk(chunk, validate_crc=True)


def _iter_records(stream: io.BufferedReader, size: int) -> Iterator[Any]:
    reader = StreamReader(stream, emit_chunks=True, record_size_limit=max(size, 1))
    for rec in reader.records:
        if isinstance(rec, Chunk):
            # Decode the whole chunk before yielding any of it, so a bad chunk
            # contributes nothing rather than a prefix.
            yield from _chunk_records(rec)
        else:
            yield rec


def read_recording(
    path: str | os.PathLike[str],
    *,
    types: Collection[type[protocol.Message]] | None = None,
    validate: bool = False,
) -> Recording:
    """Every message of the MCAP file at ``path``; tolerates a truncated tail.

    The file is read record by record (it needs no summary or footer); at the
    first record that cannot be read, reading stops and the returned
    :class:`Recording` says ``truncated`` and why. ``len(result)`` (or
    ``result.recovered``) is the number of messages recovered.

    types: decode only messages of these classes (the others are skipped,
        which is much faster when ground truth is not needed).
    validate: check every field with its wire type (see :func:`message_from_json`).
    """
    out = Recording()
    state = _ReadState(types=frozenset(types) if types is not None else None,
                       validate=validate)
    size = os.path.getsize(path)
    footer_seen = False
    with open(path, "rb") as f:
        try:
            for rec in _iter_records(f, size):
                _take(rec, state, out)
                if isinstance(rec, Footer):
                    footer_seen = True
        except _DataError:
            raise
        # The torn tail of a killed writer's file is arbitrary bytes, and the
        # mcap reader and decompressors raise a variety of exceptions on it
        # (EndOfFile, struct.error, ZstdError, CRCValidationError, ...): any of
        # them means "the valid prefix ends here".
        except Exception as exc:
            out.tail_error = f"{type(exc).__name__}: {exc}"
    out.truncated = not footer_seen
    if out.truncated and out.tail_error is None:
        out.tail_error = "no footer"
    return out


class _DataError(ValueError):
    """A CRC-valid record whose content is wrong: a writer bug, never tolerated."""


def _take(rec: Any, state: _ReadState, out: Recording) -> None:
    if isinstance(rec, Schema):
        state.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        state.channels[rec.id] = rec
    elif isinstance(rec, Metadata):
        out.metadata[rec.name] = dict(rec.metadata)
    elif isinstance(rec, McapMessage):
        ch = state.channels.get(rec.channel_id)
        if ch is None:
            raise _DataError(f"message on unknown channel {rec.channel_id}")
        schema = state.schemas.get(ch.schema_id)
        cls = BY_SCHEMA_NAME.get(schema.name) if schema is not None else None
        if cls is None:
            raise _DataError(f"channel {ch.topic!r} has no forcehil schema")
        if state.types is not None and cls not in state.types:
            # Counted with its stamp (the writer's publish_time), so a reader that
            # decodes only what it needs still knows what the file holds.
            out.skip(ch.topic, rec.publish_time)
            return
        enc = ENCODINGS.get(ch.message_encoding)
        if enc is None:
            raise _DataError(f"channel {ch.topic!r}: message encoding "
                             f"{ch.message_encoding!r} is not one of {sorted(ENCODINGS)}")
        try:
            msg = enc.decode(cls, rec.data, validate=state.validate)
        except (ValueError, protocol.DecodeError) as exc:
            raise _DataError(f"bad message on {ch.topic!r}: {exc}") from exc
        out.append(RecordedMessage(ch.topic, msg, rec.log_time, rec.publish_time))

