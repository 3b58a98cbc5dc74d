"""Decodes a bag that metriscope wrote with two independent readers, Python `rosbags` and
`mcap` + `mcap-ros2-support`, and checks every /sample/<key> message against samples.py.

usage: check_bag.py BAG    (a .mcap file or a rosbag2 directory)
Prints one line per check and exits non-zero on any mismatch.
"""
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from samples import plain, samples, typestore


def mcap_files(path: Path):
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path]


def compare(reader, expected, seen):
    """Prints one line per expected topic; returns the number of mismatches."""
    failures = 0
    for topic, (typename, value) in expected.items():
        got = seen.get(topic)
        if got is None:
            print(f"FAIL {reader}: {topic} missing")
            failures += 1
        elif got != (typename, value):
            print(f"FAIL {reader}: {topic}: {got} != {(typename, value)}")
            failures += 1
        else:
            print(f"ok {reader} {topic}")
    return failures


def main() -> int:
    bag = Path(sys.argv[1])
    ts = typestore()
    expected = {f"/sample/{k}": (t, plain(m)) for k, (t, m) in samples(ts).items()}
    failures = 0

    # 1. mcap + mcap-ros2-support: decodes with the schema text stored in the bag.
    seen = {}
    for f in mcap_files(bag):
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            if header.profile != "ros2":
                print(f"FAIL mcap: profile {header.profile!r}")
                failures += 1
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                    print(f"FAIL mcap: {channel.topic} encodings {schema.encoding}/{channel.message_encoding}")
                    failures += 1
                if "offered_qos_profiles" not in channel.metadata:
                    print(f"FAIL mcap: {channel.topic} has no offered_qos_profiles")
                    failures += 1
                seen[channel.topic] = (schema.name, plain(decoded))
    failures += compare("mcap_ros2", expected, seen)

    # 2. rosbags: its own CDR decoder, types registered from the bag's schema text.
    seen = {}
    with AnyReader([bag], default_typestore=ts) as reader:
        for conn, _t, raw in reader.messages():
            seen[conn.topic] = (conn.msgtype, plain(reader.deserialize(raw, conn.msgtype)))
    failures += compare("rosbags", expected, seen)
    print(f"{failures} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
