"""Writes a rosbag2 bag (directory, MCAP storage) with Python `rosbags`: every sample of
samples.py on /sample/<key>, three times each at 10 ms spacing.

usage: write_bag.py OUT_DIR    (must not exist)
"""
import sys
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from samples import samples, typestore


def main() -> int:
    out = Path(sys.argv[1])
    ts = typestore()
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for key, (typename, _msg) in samples(ts).items():
            conns[key] = writer.add_connection(f"/sample/{key}", typename, typestore=ts)
        t0 = 1_700_000_000_000_000_000
        for i in range(3):
            for j, (key, (typename, msg)) in enumerate(samples(ts).items()):
                writer.write(conns[key], t0 + i * 10_000_000 + j, ts.serialize_cdr(msg, typename))
    return 0


if __name__ == "__main__":
    sys.exit(main())
