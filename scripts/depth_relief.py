#!/usr/bin/env python3
"""Relief of a relative depth stream against ground truth (README, "Depth network"): per
frame, the least-squares slope of log(pred) against log(GT) over pixels with GT (1 = relief
right, < 1 = flattened, < 0 = near and far swapped); and, on the same frames, the
median-scaled Abs Rel of the prediction and of a flat (constant) depth, so that a flat
answer can never look good. Prints the median slope and the mean Abs Rel of both.

    .venv/bin/python scripts/depth_relief.py OUT.mcap BAG.mcap [--pred-topic /depth/relative]

Both topics must be 32FC1 images with matching stamps (mono_depth output, simulator bags).
"""
import argparse
import sys

import numpy as np
from mcap_ros2.reader import read_ros2_messages


def frames(path, topic):
    out = {}
    for m in read_ros2_messages(path, topics=[topic]):
        img = m.ros_msg
        if img.encoding != "32FC1":
            sys.exit(f"{path}: {topic} is {img.encoding}, expected 32FC1")
        a = np.frombuffer(bytes(img.data), dtype=np.float32).reshape(img.height, img.step // 4)
        out[img.header.stamp.sec * 10**9 + img.header.stamp.nanosec] = a[:, : img.width]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("pred")
    ap.add_argument("gt")
    ap.add_argument("--pred-topic", default="/depth/relative")
    ap.add_argument("--gt-topic", default="/ground_truth/depth")
    a = ap.parse_args()
    pred, gt = frames(a.pred, a.pred_topic), frames(a.gt, a.gt_topic)
    slopes, abs_rel, flat = [], [], []
    for stamp, p in pred.items():
        if stamp not in gt:
            continue
        g = gt[stamp]
        m = np.isfinite(g) & (g > 0) & np.isfinite(p) & (p > 0)
        lg, lp = np.log(g[m]), np.log(p[m])
        slopes.append(np.polyfit(lg - lg.mean(), lp - lp.mean(), 1)[0])
        gm, pm = g[m].astype(np.float64), p[m].astype(np.float64)
        scaled = pm * np.median(gm) / np.median(pm)
        abs_rel.append(np.mean(np.abs(scaled - gm) / gm))
        flat.append(np.mean(np.abs(np.median(gm) - gm) / gm))
    if not slopes:
        sys.exit("no frames with matching stamps")
    print(f"{len(slopes)} frames: log-log slope median {np.median(slopes):.3f} "
          f"(min {min(slopes):.3f}, max {max(slopes):.3f}); median-scaled Abs Rel "
          f"{np.mean(abs_rel):.4f}, flat depth {np.mean(flat):.4f} "
          f"({np.mean(abs_rel) / np.mean(flat):.2f} x flat)")


if __name__ == "__main__":
    main()
