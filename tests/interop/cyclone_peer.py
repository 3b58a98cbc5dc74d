"""A Cyclone DDS (Python `cyclonedds`) ROS 2 peer for the interop tests, on loopback only.

  cyclone_peer.py sub --domain D --count N --timeout S
      subscribes to /chatter (std_msgs/String) and /camera/image_raw (sensor_msgs/Image) as
      ROS 2 does on DDS (topics rt/..., types pkg::msg::dds_::Type_, plain CDR), prints
      one JSON line per message, and exits 0 once N messages of each arrived (1 on timeout).
  cyclone_pub.py pub --domain D --seconds S
      publishes both topics at 10 Hz: String "cyclone <k>", a 4x3 rgb8 Image whose bytes
      are (k + i) % 256 and whose header.stamp is (k, 1000 k).
  cyclone_peer.py graph-sub --domain D --count N --timeout S
      an integrator's subscriber to metriscope's two products: /metric_depth
      (sensor_msgs/Image 32FC1, best effort as sensor data) and /surfel_cloud
      (sensor_msgs/PointCloud2, reliable). Decodes each message with numpy and prints one
      JSON line of what it read (stamp, size, NaN count and median of the depth; fields,
      point count and the centroid of the cloud); exits 0 after N depth images and one
      cloud (1 on timeout). It stays subscribed until --timeout or N, so the launch's
      final cloud is caught too when N is large.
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


@dataclass
class PointField(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    name: str
    offset: uint32
    datatype: uint8
    count: uint32


@dataclass
class PointCloud2(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    header: Header
    height: uint32
    width: uint32
    fields: sequence[PointField]
    is_bigendian: bool
    point_step: uint32
    row_step: uint32
    data: sequence[uint8]
    is_dense: bool


def qos():
    # RustDDS reads plain CDR (XCDR1) only; ROS 2's rmw_cyclonedds uses it too.
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def best_effort():
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def graph_sub(dp, count: int, timeout: float) -> int:
    import numpy as np

    depth_r = DataReader(dp, Topic(dp, "rt/metric_depth", Image), qos=best_effort())
    cloud_r = DataReader(dp, Topic(dp, "rt/surfel_cloud", PointCloud2), qos=qos())
    got = {"depth": 0, "cloud": 0}
    print(json.dumps({"ready": True}), flush=True)
    deadline = time.time() + timeout
    while time.time() < deadline and (got["depth"] < count or got["cloud"] < 1):
        for s in depth_r.take(N=100):
            # A writer that leaves shows up as an InvalidSample (no data): skip it.
            if not hasattr(s, "header"):
                continue
            d = np.frombuffer(bytes(s.data), dtype="<f4").reshape(s.height, s.width)
            finite = d[np.isfinite(d)]
            got["depth"] += 1
            print(json.dumps({
                "topic": "/metric_depth",
                "stamp": [s.header.stamp.sec, s.header.stamp.nanosec],
                "frame_id": s.header.frame_id, "height": s.height, "width": s.width,
                "encoding": s.encoding, "nan": int(d.size - finite.size),
                "median": float(np.median(finite)) if finite.size else None,
            }), flush=True)
        for s in cloud_r.take(N=10):
            if not hasattr(s, "header"):
                continue
            names = [f.name for f in s.fields]
            dtype = np.dtype({"names": names, "formats": [
                {7: "<f4", 6: "<u4"}[f.datatype] for f in s.fields],
                "offsets": [f.offset for f in s.fields], "itemsize": s.point_step})
            pts = np.frombuffer(bytes(s.data), dtype=dtype, count=s.width * s.height)
            xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(np.float64)
            got["cloud"] += 1
            print(json.dumps({
                "topic": "/surfel_cloud",
                "stamp": [s.header.stamp.sec, s.header.stamp.nanosec],
                "frame_id": s.header.frame_id, "fields": names, "point_step": s.point_step,
                "points": int(pts.size),
                "centroid": xyz.mean(axis=0).tolist() if pts.size else None,
                "finite": bool(np.isfinite(xyz).all()),
            }), flush=True)
        time.sleep(0.01)
    return 0 if got["depth"] >= count and got["cloud"] >= 1 else 1


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["sub", "pub", "graph-sub"])
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--count", type=int, default=5)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    dp = DomainParticipant(a.domain)
    if a.mode == "graph-sub":
        return graph_sub(dp, a.count, a.timeout)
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
