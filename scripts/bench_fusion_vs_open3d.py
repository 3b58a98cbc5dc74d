#!/usr/bin/env python3
"""metriscope's surfel_fusion against Open3D's RGB-D pipeline on the same bag.

Open3D: frame-to-frame RGB-D odometry (`compute_rgbd_odometry`, hybrid term) chained into a
trajectory, and TSDF integration of every frame at that pose; the cloud is the TSDF's
extracted points. `ScalableTSDFVolume` extracts no points at all at this scale (0.5–4 mm
voxels over a 60–150 mm scene, Open3D 0.20), so the TSDF is a `UniformTSDFVolume` of 0.5 mm
voxels over the first frame's bounding box plus 20 mm. metriscope: the `surfel_fusion` node offline over the bag
(its last /surfel_cloud). Both get the same depth topic and no kinematics; Open3D's
pinhole model has no distortion, so it gets images and depth undistorted with OpenCV (not
timed). Prints one table: frames per second (Open3D: odometry + integration per frame,
decoding excluded; metriscope: the node's whole run, decoding and bag writing included),
ATE (SE(3) alignment) against /ground_truth/camera_pose, and the cloud's RMSE against the
true surface before and after a rigid ICP registration (`metriscope eval cloud`).

Usage (from the repository root, after `cargo build --release`):
  target/release/metriscope sim --scenario abdomen --seed 5879 --frames 150 \
      --out /tmp/fusion_cmp/seq.mcap
  .venv/bin/python scripts/bench_fusion_vs_open3d.py /tmp/fusion_cmp/seq.mcap \
      /tmp/fusion_cmp/seq.surface.ply [--depth-topic /ground_truth/depth]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
import open3d as o3d
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read_bag(path, depth_topic):
    """Images, depths (m), true camera poses (4x4, base frame) and the camera."""
    images, depths, poses, info = {}, {}, {}, None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
            topics=["/camera/image_raw", depth_topic, "/ground_truth/camera_pose", "/camera/camera_info"]
        ):
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if channel.topic == "/camera/image_raw":
                images[stamp] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
            elif channel.topic == depth_topic:
                if msg.encoding == "32FC1":
                    d = np.frombuffer(msg.data, np.float32).reshape(msg.height, msg.width).copy()
                elif msg.encoding == "16UC1":
                    d = np.frombuffer(msg.data, np.uint16).reshape(msg.height, msg.width) / 1000.0
                else:
                    sys.exit(f"{depth_topic}: encoding {msg.encoding} is not a depth encoding")
                depths[stamp] = d.astype(np.float32)
            elif channel.topic == "/ground_truth/camera_pose":
                p, q = msg.pose.position, msg.pose.orientation
                m = np.eye(4)
                m[:3, :3] = quat_to_matrix(q.w, q.x, q.y, q.z)
                m[:3, 3] = [p.x, p.y, p.z]
                poses[stamp] = m
            elif info is None:
                info = msg
    stamps = sorted(s for s in images if s in depths and s in poses)
    if not stamps or info is None:
        sys.exit(f"{path}: needs /camera/image_raw, {depth_topic}, /ground_truth/camera_pose, /camera/camera_info")
    return stamps, images, depths, poses, info


def quat_to_matrix(w, x, y, z):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def umeyama_se3(src, dst):
    """Rigid motion (R, t) minimising |R src + t - dst|."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((dst - mu_d).T @ (src - mu_s))
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1
    r = u @ s @ vt
    return r, mu_d - r @ mu_s


def ate(est, gt):
    p = np.array([e[:3, 3] for e in est])
    g = np.array([x[:3, 3] for x in gt])
    r, t = umeyama_se3(p, g)
    return float(np.sqrt(np.mean(np.sum((p @ r.T + t - g) ** 2, axis=1))))


def write_ply(path, pts):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o3d.io.write_point_cloud(path, pc)


def eval_cloud(ply, mesh):
    with tempfile.NamedTemporaryFile(suffix=".json") as j:
        r = subprocess.run(
            [os.path.join(ROOT, "target/release/metriscope"), "eval", "cloud", ply, mesh, "--json", j.name],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        if r.returncode != 0:
            sys.exit(f"metriscope eval cloud {ply}: {r.stderr.strip()}")
        r = json.load(open(j.name))
    return r["unregistered_rmse_mm"], r["registered_rmse_mm"]


def run_open3d(stamps, images, depths, info):
    k = np.array(info.k).reshape(3, 3)
    dist = np.array(info.d)
    w, h = info.width, info.height
    m1, m2 = cv2.initUndistortRectifyMap(k, dist, None, k, (w, h), cv2.CV_32FC1)
    intr = o3d.camera.PinholeCameraIntrinsic(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    # Odometry works on intensity images, integration on colour ones.
    frames, color_frames = [], []
    for s in stamps:
        rgb = np.ascontiguousarray(cv2.remap(images[s], m1, m2, cv2.INTER_LINEAR))
        d = cv2.remap(np.nan_to_num(depths[s], nan=0.0), m1, m2, cv2.INTER_NEAREST)
        for gray, out in ((True, frames), (False, color_frames)):
            out.append(o3d.geometry.RGBDImage.create_from_color_and_depth(
                o3d.geometry.Image(rgb), o3d.geometry.Image(d),
                depth_scale=1.0, depth_trunc=0.3, convert_rgb_to_intensity=gray))
    # Scene-scaled settings: 0.5 mm voxels, 2 mm truncation, 2 mm depth difference gate
    # (Open3D's defaults are for metre-scale rooms).
    option = o3d.pipelines.odometry.OdometryOption(depth_diff_max=0.002, depth_min=0.001, depth_max=0.3)
    first = np.asarray(o3d.geometry.PointCloud.create_from_rgbd_image(color_frames[0], intr).points)
    lo, hi = first.min(0) - 0.02, first.max(0) + 0.02
    voxel = 0.0005
    length = float((hi - lo).max())
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length=length, resolution=int(np.ceil(length / voxel)), sdf_trunc=0.002,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8, origin=lo.reshape(3, 1))
    pose = np.eye(4)
    poses = []
    start = time.perf_counter()
    for i, f in enumerate(frames):
        if i > 0:
            ok, t, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
                f, frames[i - 1], intr, np.eye(4),
                o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm(), option)
            # t maps the current camera's points into the previous camera's.
            if ok:
                pose = pose @ t
        poses.append(pose.copy())
        volume.integrate(color_frames[i], intr, np.linalg.inv(pose))
    seconds = time.perf_counter() - start
    cloud = np.asarray(volume.extract_point_cloud().points)
    return poses, cloud, seconds


def run_metriscope(bag, depth_topic, workdir):
    out = os.path.join(workdir, "fused.mcap")
    cmd = [os.path.join(ROOT, "target/release/surfel_fusion"), "--input", bag, "--output", out,
           "--ros-args", "--params-file", os.path.join(ROOT, "launch_configs/surfel_fusion.params.yaml"),
           "-p", "use_kinematics:=false", "-r", f"/metric_depth:={depth_topic}"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    poses, cloud = {}, None
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages(topics=["/fusion/pose", "/surfel_cloud"]):
            if channel.topic == "/fusion/pose":
                p, q = msg.pose.position, msg.pose.orientation
                m = np.eye(4)
                m[:3, :3] = quat_to_matrix(q.w, q.x, q.y, q.z)
                m[:3, 3] = [p.x, p.y, p.z]
                poses[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = m
            else:
                cloud = msg
    step = cloud.point_step
    raw = np.frombuffer(bytes(cloud.data), np.uint8).reshape(-1, step)
    pts = raw[:, :12].copy().view(np.float32).reshape(-1, 3).astype(np.float64)
    return poses, pts, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bag")
    ap.add_argument("mesh")
    ap.add_argument("--depth-topic", default="/ground_truth/depth")
    a = ap.parse_args()
    stamps, images, depths, truth, info = read_bag(a.bag, a.depth_topic)
    first = truth[stamps[0]]
    gt = [np.linalg.inv(first) @ truth[s] for s in stamps]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        o3d_poses, o3d_cloud, o3d_s = run_open3d(stamps, images, depths, info)
        world = o3d_cloud @ first[:3, :3].T + first[:3, 3]
        write_ply(os.path.join(tmp, "open3d.ply"), world)
        raw, reg = eval_cloud(os.path.join(tmp, "open3d.ply"), a.mesh)
        rows.append(("Open3D RGB-D odometry + UniformTSDF (0.5 mm)", len(stamps) / o3d_s, ate(o3d_poses, gt), raw, reg, len(o3d_cloud)))
        ms_poses, ms_cloud, ms_s = run_metriscope(a.bag, a.depth_topic, tmp)
        est = [ms_poses[s] for s in stamps]
        world = ms_cloud @ first[:3, :3].T + first[:3, 3]
        write_ply(os.path.join(tmp, "metriscope.ply"), world)
        raw, reg = eval_cloud(os.path.join(tmp, "metriscope.ply"), a.mesh)
        rows.append(("metriscope surfel_fusion", len(stamps) / ms_s, ate(est, gt), raw, reg, len(ms_cloud)))
    print(f"{len(stamps)} frames of {a.bag}, depth {a.depth_topic}")
    print("| pipeline | fps | ATE mm | cloud RMSE mm | after rigid ICP mm | points |")
    print("|---|---|---|---|---|---|")
    for name, fps, e, raw, reg, n in rows:
        print(f"| {name} | {fps:.1f} | {e * 1e3:.3f} | {raw:.3f} | {reg:.3f} | {n} |")


if __name__ == "__main__":
    main()
