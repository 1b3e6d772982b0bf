"""Reads an .rrd back with rerun-sdk's own reader and prints what it holds as JSON.

`python rrd_dump.py FILE [--rows-only]` prints `{"entities": {"/path": {"rows": n, "columns": {"Archetype:component":
[value per row, ...]}}}}` over every chunk of the first recording, in file order. Times are integers
(ns); a list value longer than 16 elements is summarised as `{"len": n, "first": [...]}`, so a point
cloud shows its size without printing every point. Used by the end-to-end tests to check the
content of what a process recorded, not only that a file was written.
"""

import json
import sys

import pyarrow as pa
import rerun.experimental as rx


def summarise(value):
    if isinstance(value, list) and len(value) > 16:
        return {"len": len(value), "first": [summarise(v) for v in value[:3]]}
    if isinstance(value, list):
        return [summarise(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


def column_values(column):
    t = column.type
    if pa.types.is_timestamp(t) or pa.types.is_duration(t):
        column = column.cast(pa.int64())
    return column.to_pylist()


def main(path, rows_only=False):
    entities = {}
    for chunk in rx.RrdReader(path).stream():
        entry = entities.setdefault(chunk.entity_path, {"rows": 0, "columns": {}})
        entry["rows"] += chunk.num_rows
        if rows_only:
            continue
        batch = chunk.to_record_batch()
        for name, column in zip(batch.schema.names, batch.columns):
            if name.startswith("rerun.controls"):
                continue
            values = entry["columns"].setdefault(name, [])
            values.extend(summarise(v) for v in column_values(column))
    json.dump({"entities": entities}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1], rows_only="--rows-only" in sys.argv[2:])
