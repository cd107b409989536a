"""Digest of a recording, message by message, to check two runs are bit-identical.

Reads ``recording.mcap`` with the ``mcap`` stream reader (raw records: no decoding,
so the JSON payload bytes themselves are compared, i.e. every float's bits via its
shortest ``repr``) and writes one line per message: topic, log time, publish time,
sequence and the SHA-256 of the payload; plus a line per schema and channel.

    .venv/bin/python benchmarks/recording_digest.py OUT/recording.mcap > a.txt
    .venv/bin/python benchmarks/recording_digest.py --compare a.txt OUT2/recording.mcap

``--compare`` prints the first differing message (decoded) and exits 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Iterator
from pathlib import Path

from mcap.records import Channel, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader

__all__ = ["digest_lines", "main"]


def digest_lines(path: Path) -> Iterator[str]:
    topics: dict[int, str] = {}
    with open(path, "rb") as f:
        for rec in StreamReader(f, skip_magic=False).records:
            if isinstance(rec, Schema):
                yield f"schema {rec.id} {rec.name} {hashlib.sha256(rec.data).hexdigest()}"
            elif isinstance(rec, Channel):
                topics[rec.id] = rec.topic
                yield f"channel {rec.id} {rec.topic} {rec.schema_id} {sorted(rec.metadata.items())}"
            elif isinstance(rec, McapMessage):
                yield (f"msg {topics[rec.channel_id]} {rec.log_time} {rec.publish_time} "
                       f"{rec.sequence} {hashlib.sha256(rec.data).hexdigest()}")


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--compare", type=Path, default=None, metavar="DIGEST")
    a = ap.parse_args()
    lines = list(digest_lines(a.recording))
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
