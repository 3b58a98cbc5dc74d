"""A Cyclone DDS (Python `cyclonedds`) ROS 2 peer for the interop tests, on loopback only.

  cyclone_peer.py sub --domain D --count N --timeout S
      subscribes to /chatter (std_msgs/String) and /camera/image_raw (sensor_msgs/Image) as
      ROS 2 does on DDS (topics rt/..., types pkg::msg::dds_::Type_, plain CDR), prints
      one JSON line per message, and exits 0 once N messages of each arrived (1 on timeout).
  cyclone_pub.py pub --domain D --seconds S
      publishes both topics at 10 Hz: String "cyclone <k>", a 4x3 rgb8 Image whose bytes
      are (k + i) % 256 and whose header.stamp is (k, 1000 k).
"""
import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ["CYCLONEDDS_URI"] = "file://" + str(Path(__file__).with_name("cyclonedds.xml"))

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def qos():
    # RustDDS reads plain CDR (XCDR1) only; ROS 2's rmw_cyclonedds uses it too.
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["sub", "pub"])
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--count", type=int, default=5)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    dp = DomainParticipant(a.domain)
    chatter = Topic(dp, "rt/chatter", String)
    image = Topic(dp, "rt/camera/image_raw", Image)
    if a.mode == "sub":
        readers = {"chatter": DataReader(dp, chatter, qos=qos()),
                   "image": DataReader(dp, image, qos=qos())}
        got = {"chatter": 0, "image": 0}
        print(json.dumps({"ready": True}), flush=True)
        deadline = time.time() + a.timeout
        while time.time() < deadline and min(got.values()) < a.count:
            for name, r in readers.items():
                for s in r.take(N=100):
                    if name == "chatter":
                        out = {"topic": "/chatter", "data": s.data}
                    else:
                        out = {"topic": "/camera/image_raw",
                               "stamp": [s.header.stamp.sec, s.header.stamp.nanosec],
                               "frame_id": s.header.frame_id, "height": s.height,
                               "width": s.width, "encoding": s.encoding, "step": s.step,
                               "data": list(s.data)}
                    got[name] += 1
                    print(json.dumps(out), flush=True)
            time.sleep(0.01)
        return 0 if min(got.values()) >= a.count else 1
    wc = DataWriter(dp, chatter, qos=qos())
    wi = DataWriter(dp, image, qos=qos())
    end = time.time() + a.seconds
    k = 0
    while time.time() < end:
        wc.write(String(data=f"cyclone {k}"))
        wi.write(Image(header=Header(stamp=Time(sec=k, nanosec=1000 * k), frame_id="cam"),
                       height=3, width=4, encoding="rgb8", is_bigendian=0, step=12,
                       data=[(k + i) % 256 for i in range(36)]))
        k += 1
        time.sleep(0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
