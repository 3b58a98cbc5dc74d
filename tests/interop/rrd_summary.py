"""Reads an .rrd with rerun's own reader (rerun-sdk, the version the Rust SDK writes) and
prints what it holds as JSON, for the Rust tests to check:

    {"recordings": [application ids], "blueprints": N,
     "entities": {"/path": {"rows": temporal rows, "static_rows": N,
                            "columns": [...], "timelines": [...],
                            "first_stamp": ns, "last_stamp": ns}},
     "values": {"/path|Archetype:component": [row values ordered by stamp]}}

usage: rrd_summary.py FILE.rrd [/path|Archetype:component[#len] ...]
The optional arguments name the columns whose values are printed (keep them small: not
image buffers); with `#len`, each row's length instead (e.g. a cloud's point count)."""

import json
import sys

from rerun.experimental import RrdReader


def main() -> None:
    path = sys.argv[1]
    wanted = {a.removesuffix("#len") for a in sys.argv[2:]}
    lengths = {a.removesuffix("#len") for a in sys.argv[2:] if a.endswith("#len")}
    reader = RrdReader(path)
    out = {
        "recordings": [r.application_id for r in reader.recordings()],
        "blueprints": len(reader.blueprints()),
        "entities": {},
        "values": {},
    }
    rows_by_key: dict[str, list] = {}
    for chunk in reader.stream():
        e = out["entities"].setdefault(
            chunk.entity_path,
            {"rows": 0, "static_rows": 0, "columns": [], "timelines": [],
             "first_stamp": None, "last_stamp": None},
        )
        batch = chunk.to_record_batch()
        names = batch.schema.names
        e["columns"] = sorted(set(e["columns"]) | {n for n in names if ":" in n})
        e["timelines"] = sorted(set(e["timelines"]) | set(chunk.timeline_names))
        if chunk.is_static:
            e["static_rows"] += chunk.num_rows
            stamps = [None] * chunk.num_rows
        else:
            e["rows"] += chunk.num_rows
            stamps = [None] * chunk.num_rows
            if "stamp" in names:
                stamps = [
                    None if s is None else int(s.value if hasattr(s, "value") else s)
                    for s in batch.column("stamp").cast("int64").to_pylist()
                ]
                known = [s for s in stamps if s is not None]
                if known:
                    lo, hi = min(known), max(known)
                    e["first_stamp"] = lo if e["first_stamp"] is None else min(e["first_stamp"], lo)
                    e["last_stamp"] = hi if e["last_stamp"] is None else max(e["last_stamp"], hi)
        for n in names:
            key = f"{chunk.entity_path}|{n}"
            if key in wanted:
                vals = batch.column(n).to_pylist()
                if key in lengths:
                    vals = [None if v is None else len(v) for v in vals]
                rows_by_key.setdefault(key, []).extend(
                    (s if s is not None else -1, v) for s, v in zip(stamps, vals) if v is not None
                )
    for key, rows in rows_by_key.items():
        rows.sort(key=lambda r: r[0])
        name = f"{key}#len" if key in lengths else key
        out["values"][name] = [v for _, v in rows]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
