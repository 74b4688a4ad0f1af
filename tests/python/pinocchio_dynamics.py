"""Inverse dynamics and holding torques of a URDF robot by Pinocchio, for comparison with the
trainer's own model (trainer/tests/pinocchio.rs).

Usage: pinocchio_dynamics.py CASES.json

CASES.json: {"urdf": path, "joints": [names, the trainer's coordinates in order],
"locked": {name: position}, "gravity": [gx, gy, gz], "cases": [{"q": [...], "v": [...],
"a": [...]}]}. Every URDF joint that is neither a coordinate nor locked must be fixed. Prints one
JSON line {"tau": [[...], ...], "g": [[...], ...]}: RNEA(q, v, a) and the generalized gravity at q
for each case, in the order of "joints" (the locked joints held still at their positions).
Exits 3 if pinocchio is not installed.
"""

import json
import sys

try:
    import numpy as np
    import pinocchio as pin
except ImportError:
    print("pinocchio is not installed (python3 -m pip install pin)", file=sys.stderr)
    sys.exit(3)


def main():
    spec = json.load(open(sys.argv[1]))
    model = pin.buildModelFromUrdf(spec["urdf"])
    model.gravity.linear = np.array(spec["gravity"], dtype=float)
    data = model.createData()
    index = {}
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        # One coordinate, or a continuous joint's (cos, sin) pair.
        assert joint.nv == 1 and joint.nq in (1, 2), (model.names[jid], joint.nq)
        index[model.names[jid]] = (joint.idx_q, joint.idx_v, joint.nq)
    moving = set(spec["joints"]) | set(spec["locked"])
    assert set(index) <= moving, sorted(set(index) - moving)
    out = {"tau": [], "g": []}
    for case in spec["cases"]:
        q = np.zeros(model.nq)
        v = np.zeros(model.nv)
        a = np.zeros(model.nv)
        def put(name, x):
            iq, _, nq = index[name]
            if nq == 1:
                q[iq] = x
            else:
                q[iq], q[iq + 1] = np.cos(x), np.sin(x)

        for name, x in spec["locked"].items():
            put(name, x)
        for k, name in enumerate(spec["joints"]):
            _, iv, _ = index[name]
            put(name, case["q"][k])
            v[iv] = case["v"][k]
            a[iv] = case["a"][k]
        tau = pin.rnea(model, data, q, v, a)
        g = pin.computeGeneralizedGravity(model, data, q)
        out["tau"].append([float(tau[index[n][1]]) for n in spec["joints"]])
        out["g"].append([float(g[index[n][1]]) for n in spec["joints"]])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
