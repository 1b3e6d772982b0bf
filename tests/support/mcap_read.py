"""Reads a softjig bag with PyPI's `mcap` reader only (no softjig code): every channel with its
schema and message count (the summary's statistics and a count of what iterates), and the last
message of each small topic decoded by the channel's schema alone (the wire layout JSON).
Prints JSON on stdout. Usage: mcap_read.py BAG"""
import json
import math
import struct
import sys

from mcap.reader import make_reader

FORMATS = {"u8": "B", "bool": "?", "u16": "H", "u32": "I", "i32": "i", "u64": "Q",
           "i64": "q", "f32": "f", "f64": "d"}


def decode(ty, b, off=0):
    kind = ty["kind"]
    if kind == "primitive":
        v = struct.unpack_from("<" + FORMATS[ty["name"]], b, off)[0]
        return None if isinstance(v, float) and not math.isfinite(v) else v
    if kind == "array":
        el = ty["element"]
        return [decode(el, b, off + i * el["size"]) for i in range(ty["len"])]
    if kind == "text":
        n = min(struct.unpack_from("<I", b, off)[0], ty["capacity"])
        return b[off + 4:off + 4 + n].decode("utf-8", "replace")
    if kind == "enum":
        v = int.from_bytes(b[off:off + ty["size"]], "little", signed=True)
        return {value: name for name, value in ty["variants"]}.get(v, v)
    if kind == "struct":
        return {f["name"]: decode(f["type"], b, off + f["offset"]) for f in ty["fields"]}
    raise ValueError("unknown kind " + kind)


def main():
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            channels[ch.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": ch.message_encoding,
                "statistics": summary.statistics.channel_message_counts.get(cid, 0),
                "iterated": 0,
            }
        last = {}
        for schema, channel, message in reader.iter_messages():
            channels[channel.topic]["iterated"] += 1
            last[channel.topic] = (json.loads(schema.data), message.data)
    decoded = {topic: decode(layout, data) for topic, (layout, data) in last.items()
               if layout["kind"] != "slice_with_header"}
    print(json.dumps({"channels": channels, "last": decoded}))


if __name__ == "__main__":
    main()
