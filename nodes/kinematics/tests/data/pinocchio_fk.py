"""Reference FK with pinocchio (PyPI `pin`), mimic joints handled by pinocchio itself.

stdin: {"urdf": PATH, "links": [names], "configs": [{joint: value} over actuated joints]}
stdout: {"poses": [[[x, y, z, qx, qy, qz, qw] per link] per config]}, every pose of a link
in the URDF's root link frame (pinocchio's world).
"""
import json
import sys

import numpy as np
import pinocchio as pin

req = json.load(sys.stdin)
model = pin.buildModelFromUrdf(req["urdf"], mimic=True)
data = model.createData()
frames = []
for name in req["links"]:
    fid = model.getFrameId(name, pin.FrameType.BODY)
    if fid >= model.nframes:
        sys.exit(f"pinocchio has no body frame {name}")
    frames.append(fid)
out = []
for cfg in req["configs"]:
    q = pin.neutral(model)
    for name, value in cfg.items():
        jid = model.getJointId(name)
        if jid >= model.njoints:
            sys.exit(f"pinocchio has no joint {name}")
        j = model.joints[jid]
        if j.nq == 2:  # continuous joint: (cos, sin)
            q[j.idx_q] = np.cos(value)
            q[j.idx_q + 1] = np.sin(value)
        else:
            q[j.idx_q] = value
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    row = []
    for fid in frames:
        m = data.oMf[fid]
        quat = pin.Quaternion(m.rotation).coeffs()  # x, y, z, w
        row.append([float(v) for v in m.translation] + [float(v) for v in quat])
    out.append(row)
json.dump({"poses": out}, sys.stdout)
