"""The sample values of msgs/src/samples.rs, built with Python `rosbags` types.

Interop tests compare what metriscope writes or sends against these, and what Python writes
or sends is compared by the Rust side against its own copy of the same values.
"""
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

ROOT = Path(__file__).resolve().parents[2]


def typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(
        (ROOT / "msgs/msg/ScaleEstimate.msg").read_text(), "metriscope_msgs/msg/ScaleEstimate"))
    return ts


def samples(ts):
    """key -> (type name, message)."""
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    Quat = T["geometry_msgs/msg/Quaternion"]
    Vec3 = T["geometry_msgs/msg/Vector3"]
    h = Header(stamp=Time(sec=1700000000, nanosec=123456789), frame_id="camera_optical_frame")
    ts_msg = T["geometry_msgs/msg/TransformStamped"](
        header=Header(stamp=Time(sec=7, nanosec=8), frame_id="base_link"),
        child_frame_id="yaw_link",
        transform=T["geometry_msgs/msg/Transform"](
            translation=Vec3(x=1.0, y=2.0, z=3.0), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
    pf = T["sensor_msgs/msg/PointField"]
    point = T["geometry_msgs/msg/Point"](x=1.5, y=-2.25, z=1e-9)
    vec3 = Vec3(x=-0.0, y=sys.float_info.max, z=sys.float_info.min)
    quat = Quat(x=0.5, y=-0.5, z=0.5, w=-0.5)
    return {
        "time": ("builtin_interfaces/msg/Time", Time(sec=-3, nanosec=4000000)),
        "header": ("std_msgs/msg/Header", h),
        "region_of_interest": ("sensor_msgs/msg/RegionOfInterest",
                               T["sensor_msgs/msg/RegionOfInterest"](
                                   x_offset=10, y_offset=20, height=30, width=40,
                                   do_rectify=False)),
        "point_field": ("sensor_msgs/msg/PointField",
                        pf(name="normal_x", offset=12, datatype=8, count=3)),
        "point": ("geometry_msgs/msg/Point", point),
        "vector3": ("geometry_msgs/msg/Vector3", vec3),
        "quaternion": ("geometry_msgs/msg/Quaternion", quat),
        "pose": ("geometry_msgs/msg/Pose",
                 T["geometry_msgs/msg/Pose"](position=point, orientation=quat)),
        "transform": ("geometry_msgs/msg/Transform",
                      T["geometry_msgs/msg/Transform"](translation=vec3, rotation=quat)),
        "string": ("std_msgs/msg/String", T["std_msgs/msg/String"](data="hello metriscope")),
        "image": ("sensor_msgs/msg/Image", T["sensor_msgs/msg/Image"](
            header=h, height=2, width=3, encoding="rgb8", is_bigendian=0, step=9,
            data=np.arange(18, dtype=np.uint8))),
        "camera_info": ("sensor_msgs/msg/CameraInfo", T["sensor_msgs/msg/CameraInfo"](
            header=h, height=256, width=320, distortion_model="plumb_bob",
            d=np.array([0.1, -0.2, 0.001, 0.002, 0.0]),
            k=np.array([300.0, 0, 160, 0, 301, 128, 0, 0, 1]),
            r=np.array([1.0, 0, 0, 0, 1, 0, 0, 0, 1]),
            p=np.array([300.0, 0, 160, 0, 0, 301, 128, 0, 0, 0, 1, 0]),
            binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=1, y_offset=2, height=3, width=4, do_rectify=True))),
        "joint_state": ("sensor_msgs/msg/JointState", T["sensor_msgs/msg/JointState"](
            header=Header(stamp=Time(sec=5, nanosec=6), frame_id=""),
            name=["yaw", "pitch", "insertion", "roll"],
            position=np.array([0.1, -0.2, 0.05, 0.3]),
            velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))),
        "point_cloud2": ("sensor_msgs/msg/PointCloud2", T["sensor_msgs/msg/PointCloud2"](
            header=h, height=1, width=1,
            fields=[pf(name="x", offset=0, datatype=7, count=1),
                    pf(name="rgb", offset=4, datatype=7, count=1)],
            is_bigendian=False, point_step=8, row_step=8,
            data=np.array([0, 0, 128, 63, 1, 2, 3, 255], dtype=np.uint8), is_dense=True)),
        "pose_stamped": ("geometry_msgs/msg/PoseStamped", T["geometry_msgs/msg/PoseStamped"](
            header=h, pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.01, y=-0.02, z=0.03),
                orientation=Quat(x=0.0, y=0.0, z=0.7071067811865476, w=0.7071067811865476)))),
        "transform_stamped": ("geometry_msgs/msg/TransformStamped", ts_msg),
        "tf_message": ("tf2_msgs/msg/TFMessage", T["tf2_msgs/msg/TFMessage"](transforms=[ts_msg])),
        "clock": ("rosgraph_msgs/msg/Clock", T["rosgraph_msgs/msg/Clock"](
            clock=Time(sec=42, nanosec=999999999))),
        "scale_estimate": ("metriscope_msgs/msg/ScaleEstimate",
                           T["metriscope_msgs/msg/ScaleEstimate"](
                               header=h, raw_ratio=0.5, scale=0.25, window=15, confidence=0.75,
                               valid=True)),
    }


def plain(v):
    """A message (rosbags dataclass, mcap_ros2 object, numpy array) as plain Python values."""
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    if isinstance(v, np.generic):
        return v.item()
    fields = getattr(v, "__dataclass_fields__", None)
    if fields is not None:
        # Field names are lower case in ROS; upper-case names are constants (PointField).
        names = [n for n in fields if n != "__msgtype__" and not n.isupper()]
    else:
        names = [n for n in getattr(v, "__slots__", []) if not n.startswith("_") and not n.isupper()]
    return {n: plain(getattr(v, n)) for n in names}
