"""Evaluates a policy file with numpy alone and compares it with the Rust evaluator.

Usage: policy_check.py POLICY.safetensors CASES.json

CASES.json is a list of {"q": [...], "v": [...], "target": [x, y, z], "target_velocity": [vx, vy, vz]
(optional, zero by default), "u": [...], "p": [...]}
where "u" is what the Rust evaluator computed and "p" (optional) the task point the Rust
kinematic chain computed. Prints one JSON line {"cases": N, "max_abs_error": e,
"max_rel_error": r, "points": P, "max_point_error": d, "gravity_compensated": G} and exits 0 if every control matches to
1e-12 (relative to max(1, |u|)) and every task point to 1e-12 m, 1 otherwise. Written from docs/policy-file.md alone: it is the format's second implementation.
"""

import json
import sys

import math

import numpy as np
from safetensors import safe_open


def softplus(x):
    return np.where(x > 30.0, x, np.log1p(np.exp(np.minimum(x, 30.0))))


def axis_angle(axis, angle):
    x, y, z = axis
    s, c = np.sin(angle), np.cos(angle)
    t = 1.0 - c
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )


def task_point(chain, joint_names, q):
    rot = np.eye(3)
    pos = np.zeros(3)
    for j in chain["joints"]:
        qj = q[joint_names.index(j["joint"])]
        pos = pos + rot @ np.array(j["translation"])
        rot = rot @ np.array(j["rotation"])
        axis = np.array(j["axis"])
        if j["type"] == "revolute":
            rot = rot @ axis_angle(axis, qj)
        elif j["type"] == "prismatic":
            pos = pos + (rot @ axis) * qj
        else:
            raise ValueError("unknown joint type " + j["type"])
    return pos + rot @ np.array(chain["offset"])


def frame_rotation(chain, joint_names, q, name):
    """World rotation of the named chain joint's frame after it moves."""
    rot = np.eye(3)
    for j in chain["joints"]:
        rot = rot @ np.array(j["rotation"])
        if j["type"] == "revolute":
            rot = rot @ axis_angle(np.array(j["axis"]), q[joint_names.index(j["joint"])])
        if j["joint"] == name:
            return rot
    raise ValueError("task_error_in names " + name + ", not a chain joint")


def holding_torque(model, joint_names, q):
    """g(q) of the file's gravity_compensation, by the potential energy's gradient written as in
    docs/policy-file.md: subtree masses and mass-weighted centres, then a x (C - M o) per joint.
    Returns {joint name: torque}."""
    bodies = model["bodies"]
    gravity = np.array(model["gravity"])
    rot, pos, origin, axis = [], [], [], []
    mass = [b["mass"] for b in bodies]
    moment = []
    for i, b in enumerate(bodies):
        assert b["parent"] is None or 0 <= b["parent"] < i, b
        if b["parent"] is None:
            r, p = np.eye(3), np.zeros(3)
        else:
            r, p = rot[b["parent"]], pos[b["parent"]]
        qj = q[joint_names.index(b["joint"])]
        o = p + r @ np.array(b["translation"])
        r = r @ np.array(b["rotation"])
        a = r @ np.array(b["axis"])
        if b["type"] == "revolute":
            r = r @ axis_angle(np.array(b["axis"]), qj)
            p = o
        elif b["type"] == "prismatic":
            p = o + a * qj
        else:
            raise ValueError("unknown joint type " + b["type"])
        rot.append(r)
        pos.append(p)
        origin.append(o)
        axis.append(a)
        moment.append(b["mass"] * (p + r @ np.array(b["com"])))
    for i in reversed(range(len(bodies))):
        parent = bodies[i]["parent"]
        if parent is not None:
            mass[parent] += mass[i]
            moment[parent] = moment[parent] + moment[i]
    torque = {}
    for i, b in enumerate(bodies):
        if b["type"] == "revolute":
            w = np.cross(axis[i], moment[i] - mass[i] * origin[i])
        else:
            w = mass[i] * axis[i]
        torque[b["joint"]] = -float(gravity @ w)
    return torque


def main():
    path, cases_path = sys.argv[1], sys.argv[2]
    with safe_open(path, framework="np") as f:
        info = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    assert info["format"] == "lfc-policy", info["format"]
    assert info["format_version"] == "1", info["format_version"]
    meta = json.loads(info["meta"])
    names = meta["joint_names"]
    # Optional fields (docs/policy-file.md): locked joints are not policy joints, at finite
    # positions; the task hash is 16 hex digits.
    for name, q in meta.get("locked", {}).items():
        assert name not in names and name not in meta["command_names"], name
        assert math.isfinite(q), (name, q)
    if "task_hash" in meta:
        h = meta["task_hash"]
        assert len(h) == 16 and all(c in "0123456789abcdef" for c in h), h
    # Where the target comes from: absent means a PointStamped on `target`; a TwistStamped
    # carries a velocity target (its linear part is the `target` feature's three numbers).
    task_input = meta.get("task_input", {"topic": "target",
                                         "message": "geometry_msgs/msg/PointStamped"})
    assert task_input["message"] in ("geometry_msgs/msg/PointStamped",
                                     "geometry_msgs/msg/TwistStamped"), task_input
    assert task_input["topic"] and not task_input["topic"].startswith("/"), task_input
    count = sum(1 for k in tensors if k.endswith(".weight"))
    layers = [(tensors[f"layer{i}.weight"], tensors[f"layer{i}.bias"]) for i in range(count)]
    for w, b in layers:
        assert w.dtype == np.float64 and b.dtype == np.float64
    cases = json.load(open(cases_path))
    max_abs = 0.0
    max_rel = 0.0
    points = 0
    max_point = 0.0
    compensated = 0
    for case in cases:
        q = np.array(case["q"])
        v = np.array(case["v"])
        parts = []
        if "p" in case and meta["chain"] is not None:
            hand = task_point(meta["chain"], names, q)
            max_point = max(max_point, float(np.abs(hand - np.array(case["p"])).max()))
            points += 1
        for feat in meta["features"]:
            if feat == "joint_positions":
                parts.append(q)
            elif feat == "joint_velocities":
                parts.append(v)
            elif feat == "task_point":
                parts.append(task_point(meta["chain"], names, q))
            elif feat == "target":
                parts.append(np.array(case["target"]))
            elif feat == "target_velocity":
                parts.append(np.array(case.get("target_velocity", [0.0, 0.0, 0.0])))
            elif feat == "task_error":
                parts.append(task_point(meta["chain"], names, q) - np.array(case["target"]))
            elif isinstance(feat, dict) and list(feat) == ["sin_cos"]:
                for joint in feat["sin_cos"]:
                    angle = q[names.index(joint)]
                    parts.append(np.array([np.sin(angle), np.cos(angle)]))
            elif isinstance(feat, dict) and list(feat) == ["task_error_in"]:
                err = task_point(meta["chain"], names, q) - np.array(case["target"])
                rot = frame_rotation(meta["chain"], names, q, feat["task_error_in"])
                parts.append(rot.T @ err)
            elif isinstance(feat, dict) and list(feat) == ["positions"]:
                parts.append(np.array([q[names.index(joint)] for joint in feat["positions"]]))
            elif isinstance(feat, dict) and list(feat) == ["velocities"]:
                parts.append(np.array([v[names.index(joint)] for joint in feat["velocities"]]))
            elif isinstance(feat, dict) and list(feat) == ["planar_velocity_in"]:
                ix, iy, ih = (names.index(joint) for joint in feat["planar_velocity_in"])
                c, s = np.cos(q[ih]), np.sin(q[ih])
                # R(heading)^T (xdot, ydot): the base's velocity in its own frame.
                rot = np.array([[c, -s], [s, c]])
                parts.append(rot.T @ np.array([v[ix], v[iy]]))
            else:
                raise ValueError("unknown feature " + json.dumps(feat))
        z = (np.concatenate(parts) - tensors["input_mean"]) / tensors["input_std"]
        h = z
        for i, (w, b) in enumerate(layers):
            a = w @ h + b
            h = softplus(a) if i + 1 < len(layers) else a
        u = tensors["output_mean"] + tensors["output_std"] * h
        if meta.get("gravity_compensation") is not None:
            g = holding_torque(meta["gravity_compensation"], names, q)
            u = u + np.array([g[c] for c in meta["command_names"]])
            compensated += 1
        want = np.array(case["u"])
        err = np.abs(u - want)
        max_abs = max(max_abs, float(err.max()))
        max_rel = max(max_rel, float((err / np.maximum(1.0, np.abs(want))).max()))
    print(
        json.dumps(
            {
                "cases": len(cases),
                "max_abs_error": max_abs,
                "max_rel_error": max_rel,
                "points": points,
                "max_point_error": max_point,
                "gravity_compensated": compensated,
                "task_input": task_input,
            }
        )
    )
    sys.exit(0 if max_rel <= 1e-12 and max_point <= 1e-12 else 1)


if __name__ == "__main__":
    main()
