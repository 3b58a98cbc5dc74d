"""Independent NumPy implementation of `metriscope eval` for the tests.

usage: eval_reference.py depth PRED_BAG GT_BAG PRED_TOPIC GT_TOPIC MEDIAN(0|1)
       eval_reference.py poses PRED_BAG GT_BAG PRED_TOPIC GT_TOPIC ALIGN(se3|sim3)
       eval_reference.py cloud CLOUD_PLY MESH_PLY ICP_ITERATIONS
       eval_reference.py completeness CLOUD_PLY MESH_PLY SEEN_BAG TAUS_MM FRAME_STRIDE PIXEL_STRIDE CELL_MM
Bags are decoded with mcap-ros2-support; PLYs are parsed here; the lens is undone with
OpenCV. Prints JSON.
"""
import json
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

MIN_MM, MAX_MM = 1e-3, 150.0


def messages(bag, topic):
    out = {}
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, msg in reader.iter_decoded_messages(topics=[topic]):
            out[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg
    return out


def depth_mm(img):
    assert img.encoding == "32FC1"
    a = np.frombuffer(bytes(img.data), dtype="<f4").reshape(img.height, img.step // 4)[:, : img.width]
    a = a.astype(np.float64) * 1000.0
    a[~np.isfinite(a) | (a <= 0)] = np.nan
    return a


def resize(a, h, w):
    """Bilinear with pixel-centre alignment (OpenCV INTER_LINEAR), NaN propagates."""
    H, W = a.shape
    if (H, W) == (h, w):
        return a
    fy = np.clip((np.arange(h) + 0.5) * H / h - 0.5, 0, H - 1)
    fx = np.clip((np.arange(w) + 0.5) * W / w - 0.5, 0, W - 1)
    y0 = np.floor(fy).astype(int)
    x0 = np.floor(fx).astype(int)
    y1 = np.minimum(y0 + 1, H - 1)
    x1 = np.minimum(x0 + 1, W - 1)
    b = (fy - y0)[:, None]
    c = (fx - x0)[None, :]
    top = a[y0][:, x0] * (1 - c) + a[y0][:, x1] * c
    bot = a[y1][:, x0] * (1 - c) + a[y1][:, x1] * c
    return top * (1 - b) + bot * b


def eval_depth(pred_bag, gt_bag, pt, gtt, med):
    pred, gt = messages(pred_bag, pt), messages(gt_bag, gtt)
    rows = []
    for stamp in sorted(gt):
        if stamp not in pred:
            continue
        g = depth_mm(gt[stamp])
        p = resize(depth_mm(pred[stamp]), *g.shape)
        mask = np.isfinite(g) & (g > MIN_MM) & (g <= MAX_MM) & np.isfinite(p) & (p > 0)
        g, p = g[mask], p[mask]
        ratio = np.median(g) / np.median(p) if med else 1.0
        p = np.clip(p * ratio, MIN_MM, MAX_MM)
        thresh = np.maximum(g / p, p / g)
        rows.append([np.mean(np.abs(g - p) / g), np.mean((g - p) ** 2 / g),
                     np.sqrt(np.mean((g - p) ** 2)), np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2)),
                     np.mean(thresh < 1.25), np.mean(thresh < 1.25 ** 2), np.mean(thresh < 1.25 ** 3)])
    m = np.mean(np.array(rows), axis=0)
    return dict(zip(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"], m.tolist()),
                frames=len(rows))


def pose_matrix(msg):
    q = msg.pose.orientation
    x, y, z, w = q.x, q.y, q.z, q.w
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z]
    return T


def umeyama(src, dst, with_scale):
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    sigma = b.T @ a / len(src)
    var = (a ** 2).sum() / len(src)
    U, D, Vt = np.linalg.svd(sigma)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = np.trace(np.diag(D) @ S) / var if with_scale else 1.0
    return R, mu_d - s * R @ mu_s, s


def angle(R):
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return np.arctan2(np.linalg.norm(v), np.trace(R) - 1)


def eval_poses(pred_bag, gt_bag, pt, gtt, align):
    pred, gt = messages(pred_bag, pt), messages(gt_bag, gtt)
    stamps = [s for s in sorted(gt) if s in pred]
    E = [pose_matrix(pred[s]) for s in stamps]
    G = [pose_matrix(gt[s]) for s in stamps]
    p = np.array([e[:3, 3] for e in E])
    g = np.array([x[:3, 3] for x in G])
    R, t, s = umeyama(p, g, align == "sim3")
    ate = np.sqrt(np.mean(np.sum((s * (R @ p.T).T + t - g) ** 2, axis=1)))
    rte, rre = [], []
    for i in range(len(E) - 1):
        dg = np.linalg.inv(G[i]) @ G[i + 1]
        de = np.linalg.inv(E[i]) @ E[i + 1]
        de[:3, 3] *= s
        err = np.linalg.inv(dg) @ de
        rte.append(np.linalg.norm(err[:3, 3]))
        rre.append(angle(err[:3, :3]))
    return dict(ate_rmse_m=ate, rte_m=float(np.mean(rte)), rre_rad=float(np.mean(rre)), scale=s,
                path_length_m=float(np.sum(np.linalg.norm(np.diff(g, axis=0), axis=1))))


def read_ply(path):
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline().decode().strip()
            header.append(line)
            if line == "end_header":
                break
        assert "format binary_little_endian 1.0" in header
        nv = int(next(l for l in header if l.startswith("element vertex")).split()[2])
        nf = int(next((l for l in header if l.startswith("element face")), "element face 0").split()[2])
        props = [l.split()[2] for l in header if l.startswith("property float")]
        verts = np.frombuffer(f.read(nv * 4 * len(props)), dtype="<f4").reshape(nv, len(props))[:, :3]
        faces = np.frombuffer(f.read(nf * 13), dtype=np.dtype([("n", "u1"), ("i", "<u4", 3)]))["i"]
    return verts.astype(np.float64), faces.astype(np.int64)


def closest_points(P, A, B, C):
    """For every point, the closest point over all triangles (brute force, Ericson 5.1.5)."""
    out = np.empty_like(P)
    for k, p in enumerate(P):
        ab, ac, ap = B - A, C - A, p - A
        d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
        bp = p - B
        d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
        cp = p - C
        d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
        vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = 1.0 / (va + vb + vc)
            q = A + ab * (vb * denom)[:, None] + ac * (vc * denom)[:, None]
            e_bc = B + (C - B) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
            e_ac = A + ac * (d2 / (d2 - d6))[:, None]
            e_ab = A + ab * (d1 / (d1 - d3))[:, None]
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        q[m] = e_bc[m]
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        q[m] = e_ac[m]
        m = (d6 >= 0) & (d5 <= d6)
        q[m] = C[m]
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        q[m] = e_ab[m]
        m = (d3 >= 0) & (d4 <= d3)
        q[m] = B[m]
        m = (d1 <= 0) & (d2 <= 0)
        q[m] = A[m]
        d = np.sum((q - p) ** 2, axis=1)
        out[k] = q[np.argmin(d)]
    return out


def eval_cloud(cloud_ply, mesh_ply, iterations):
    P, _ = read_ply(cloud_ply)
    V, F = read_ply(mesh_ply)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    d0 = np.linalg.norm(closest_points(P, A, B, C) - P, axis=1)
    moved, last = P.copy(), np.inf
    for _ in range(iterations):
        targets = closest_points(moved, A, B, C)
        rmse = np.sqrt(np.mean(np.sum((moved - targets) ** 2, axis=1)))
        if last - rmse < 1e-12:
            break
        last = rmse
        R, t, _s = umeyama(moved, targets, False)
        moved = (R @ moved.T).T + t
    d1 = np.linalg.norm(closest_points(moved, A, B, C) - moved, axis=1)
    stats = lambda d: dict(rmse_m=float(np.sqrt(np.mean(d ** 2))), mean_m=float(np.mean(d)),
                           median_m=float(np.median(d)))
    return dict(unregistered=stats(d0), registered=stats(d1))


def seen_surface(bag, frame_stride, pixel_stride, cell_mm):
    """Every frame_stride-th true depth frame back-projected through its true pose, every
    pixel_stride-th pixel, thinned to the first point per cube of cell_mm."""
    import cv2

    info = messages(bag, "/camera/camera_info")
    ci = info[sorted(info)[0]]
    K = np.array(ci.k, dtype=np.float64).reshape(3, 3)
    D = np.array(ci.d, dtype=np.float64)
    poses = messages(bag, "/ground_truth/camera_pose")
    depths = messages(bag, "/ground_truth/depth")
    pts, frames = [], 0
    for i, stamp in enumerate(sorted(depths)):
        if i % frame_stride or stamp not in poses:
            continue
        d = depth_mm(depths[stamp])[::pixel_stride, ::pixel_stride] / 1000.0
        v, u = np.mgrid[0:depths[stamp].height:pixel_stride, 0:depths[stamp].width:pixel_stride]
        ok = np.isfinite(d) & (d > 0)
        uv = np.stack([u[ok], v[ok]], axis=1).astype(np.float64).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
        xy = cv2.undistortPointsIter(uv, K, D, None, None, crit).reshape(-1, 2)
        cam = np.stack([xy[:, 0] * d[ok], xy[:, 1] * d[ok], d[ok]], axis=1)
        T = pose_matrix(poses[stamp])
        pts.append((T[:3, :3] @ cam.T).T + T[:3, 3])
        frames += 1
    P = np.concatenate(pts)
    keys = np.floor(P / (cell_mm * 1e-3)).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return P[np.sort(first)], frames


def eval_completeness(cloud_ply, mesh_ply, bag, taus_mm, frame_stride, pixel_stride, cell_mm):
    P, _ = read_ply(cloud_ply)
    V, F = read_ply(mesh_ply)
    d = np.linalg.norm(closest_points(P, V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]) - P, axis=1)
    S, frames = seen_surface(bag, frame_stride, pixel_stride, cell_mm)
    # Each seen point's nearest map point (brute force, in blocks).
    nearest = np.concatenate([np.sqrt(np.min(((S[i:i + 512, None, :] - P[None]) ** 2).sum(2), axis=1))
                              for i in range(0, len(S), 512)])
    rows = []
    for t in taus_mm:
        tau = t * 1e-3
        prec, rec = float(np.mean(d <= tau)), float(np.mean(nearest <= tau))
        f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
        rows.append(dict(tau_m=tau, precision=prec, recall=rec, f_score=f))
    return dict(seen_frames=frames, seen_points=len(S), unregistered=rows)


if __name__ == "__main__":
    kind = sys.argv[1]
    if kind == "depth":
        r = eval_depth(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5], sys.argv[6] == "1")
    elif kind == "poses":
        r = eval_poses(*sys.argv[2:7])
    elif kind == "completeness":
        r = eval_completeness(sys.argv[2], sys.argv[3], sys.argv[4],
                              [float(t) for t in sys.argv[5].split(",")], int(sys.argv[6]),
                              int(sys.argv[7]), float(sys.argv[8]))
    else:
        r = eval_cloud(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    print(json.dumps(r, default=float))
