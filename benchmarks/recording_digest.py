"""Digest of a recording, message by message, to check two runs are bit-identical.

Reads ``recording.mcap`` with ``read_recording`` (every message decoded to its
protocol dataclass) and writes one line per message: topic, log time, publish
time and the SHA-256 of the message's ``repr``, sorted, (every field; a float's ``repr``
is its shortest round-trip form, so equal digests mean equal bits); plus a line
per schema name and channel. It digests what was recorded, not how: a protobuf
and a JSON recording of the same run give the same lines.

    .venv/bin/python benchmarks/recording_digest.py OUT/recording.mcap > a.txt
    .venv/bin/python benchmarks/recording_digest.py --compare a.txt OUT2/recording.mcap

``--compare`` prints the first differing line and exits 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from services.recorder.mcap_writer import read_recording

__all__ = ["digest_lines", "main"]


def digest_lines(path: Path, *, stats: bool = True) -> Iterator[str]:
    schemas: dict[int, str] = {}
    with open(path, "rb") as f:
        for rec in StreamReader(f, skip_magic=False).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
                yield f"schema {rec.name}"
            elif isinstance(rec, Channel):
                yield (f"channel {rec.topic} {schemas.get(rec.schema_id)} "
                       f"{sorted(rec.metadata.items())}")
    got = read_recording(path)
    # Sorted: over Zenoh (lockstep) the recorder gets the publishers' messages of an
    # instant in whatever order they arrive; what they are is what counts.
    yield from sorted(f"msg {m.topic} {m.log_time_ns} {m.publish_time_ns} "
                      f"{hashlib.sha256(repr(m.message).encode()).hexdigest()}" for m in got
                      if stats or "/stats/" not in m.topic)
    yield f"end truncated={got.truncated}"


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--compare", type=Path, default=None, metavar="DIGEST")
    ap.add_argument("--no-stats", action="store_true",
                    help="leave out ServiceStats: outside in-process they carry wall-clock "
                    "figures (busy and wait times), different in every run")
    a = ap.parse_args()
    lines = list(digest_lines(a.recording, stats=not a.no_stats))
    if a.compare is None:
        sys.stdout.write("\n".join(lines) + "\n")
        return 0
    ref = a.compare.read_text().splitlines()
    for i, (x, y) in enumerate(zip(ref, lines, strict=False)):
        if x != y:
            print(f"line {i}: reference\n  {x}\nthis run\n  {y}")
            return 1
    if len(ref) != len(lines):
        print(f"length differs: reference {len(ref)} lines, this run {len(lines)}")
        return 1
    print(f"identical: {len(lines)} records ({sum(s.startswith('msg') for s in lines)} messages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
