#!/usr/bin/env python3
"""Reads an MCAP file that storey wrote with Foxglove's own reader (PyPI `mcap`) and prints
what it found as one JSON object, for storey's tests (crates/storey/tests/cli_bag.rs):

    python3 scripts/check_mcap.py FILE.mcap [--stream]

* `channels`: topic -> {schema, schema_encoding, message_encoding};
* `messages`: topic -> message count, read through the summary's indexes (SeekingReader);
* `statistics`: the summary's per-channel counts, by topic;
* `first_points`: the first three points (x, y, z) of the first foxglove.PointCloud message;
* with `--stream`: the file is read front to back (NonSeekingReader-style StreamReader,
  no summary), counting messages until the data ends; a file cut off mid-write gives the
  messages of its complete chunks and `error` says where reading stopped.
"""

import base64
import json
import struct
import sys

from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader


def first_points(data):
    m = json.loads(data)
    raw = base64.b64decode(m["data"])
    stride = m["point_stride"]
    offsets = {f["name"]: f["offset"] for f in m["fields"]}
    return [[struct.unpack_from("<f", raw, i * stride + offsets[k])[0] for k in "xyz"] for i in range(3)]


def seeking(path):
    out = {"channels": {}, "messages": {}, "statistics": {}, "first_points": None}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for cid, ch in summary.channels.items():
            s = summary.schemas.get(ch.schema_id)
            out["channels"][ch.topic] = {
                "schema": s.name if s else None,
                "schema_encoding": s.encoding if s else None,
                "message_encoding": ch.message_encoding,
            }
            if summary.statistics:
                out["statistics"][ch.topic] = summary.statistics.channel_message_counts.get(cid, 0)
        for schema, channel, message in reader.iter_messages():
            out["messages"][channel.topic] = out["messages"].get(channel.topic, 0) + 1
            if out["first_points"] is None and schema.name == "foxglove.PointCloud":
                out["first_points"] = first_points(message.data)
    return out


def streaming(path):
    out = {"messages": {}, "error": None}
    channels = {}
    try:
        with open(path, "rb") as f:
            for r in StreamReader(f).records:
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    t = channels.get(r.channel_id, "?")
                    out["messages"][t] = out["messages"].get(t, 0) + 1
    except Exception as e:  # the end of a cut-off file
        out["error"] = f"{type(e).__name__}: {e}"
    return out


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    path = sys.argv[1]
    print(json.dumps(streaming(path) if "--stream" in sys.argv[2:] else seeking(path)))


if __name__ == "__main__":
    main()
