"""OpenCV's answers for the camera-model test (libs/camera/tests/opencv.rs).

Reads one JSON request on stdin: {"cameras": [{"width", "height", "k": [9], "d": [5 or 8],
"points": [[x, y, z], ...], "pixels": [[u, v], ...]}]}. Writes, per camera:
- "projected": cv2.projectPoints of the points (no rotation or translation);
- "undistorted": cv2.undistortPointsIter of the pixels (normalised coordinates), run to
  convergence (100 iterations, eps 1e-14) instead of the default 5 iterations;
- "map": cv2.initUndistortRectifyMap (new K = K, CV_32FC1) at a few output pixels, as
  [u, v, map_x, map_y].
"""
import json
import sys

import cv2
import numpy as np

req = json.load(sys.stdin)
out = []
for cam in req["cameras"]:
    k = np.array(cam["k"], dtype=np.float64).reshape(3, 3)
    d = np.array(cam["d"], dtype=np.float64)
    pts = np.array(cam["points"], dtype=np.float64).reshape(-1, 1, 3)
    projected, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, d)
    pix = np.array(cam["pixels"], dtype=np.float64).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    und = cv2.undistortPointsIter(pix, k, d, None, None, criteria)
    w, h = cam["width"], cam["height"]
    mx, my = cv2.initUndistortRectifyMap(k, d, None, k, (w, h), cv2.CV_32FC1)
    samples = []
    for v in range(0, h, max(1, h // 7)):
        for u in range(0, w, max(1, w // 9)):
            samples.append([u, v, float(mx[v, u]), float(my[v, u])])
    out.append(
        {
            "projected": projected.reshape(-1, 2).tolist(),
            "undistorted": und.reshape(-1, 2).tolist(),
            "map": samples,
        }
    )
json.dump({"cameras": out}, sys.stdout)
