"""Writes arm_rotated.urdf: robots/arm.urdf re-described with every link frame rotated.

Usage: python3 tests/data/arm_rotated.py [robots/arm.urdf] > tests/data/arm_rotated.urdf

Each link L of the arm gets a new frame F'_L = F_L * R_L: the same origin, turned by a constant
rotation R_L (the root `torso` keeps its frame, because gravity is given in it). The physics is
unchanged when every number is re-expressed in the new frames:

- joint P -> C, originally at (R_o, p_o) with axis a: origin rotation R_P^T R_o R_C, origin
  translation R_P^T p_o, axis R_C^T a (the joint still turns about the same world line, by q);
- inertial of L, originally at (R_i, c) with tensor I about the COM: origin c' = R_L^T c, and
  an inertial frame turned by yet another rotation Q_L (so that the tensor has products of
  inertia): frame rotation F = R_L^T R_i Q_L and tensor I' = F^T (R_L^T R_i I R_i^T R_L) F, so
  that F I' F^T is the old tensor seen from the new link axes.

Joint names, limits, damping, masses are untouched, so the joint coordinates mean the same: the
mass matrix, the inverse dynamics and the hand point at any q are those of the original arm.
trainer/tests/rotated.rs checks that numerically; tests/tests/sim_fidelity.rs and
tests/tests/policy_python.rs run rapier and the Python policy check on it.
"""

import math
import sys
import xml.etree.ElementTree as ET

import numpy as np

ORIGINAL = "robots/arm.urdf"

# rpy of R_L (the new link frame in the old) and of Q_L (the inertial frame's extra turn).
LINK_TURN = {
    "torso": (0.0, 0.0, 0.0),
    "shoulder_gimbal1": (0.4, -0.9, 1.3),
    "shoulder_gimbal2": (-1.2, 0.35, -0.7),
    "upper_arm": (2.1, 0.6, -2.5),
    "forearm": (-0.5, -1.3, 0.8),
    "hand": (1.0, 0.2, 3.0),
    "hand_tip": (0.7, -0.4, 0.1),
}
INERTIAL_TURN = {
    "shoulder_gimbal1": (0.3, 0.2, 0.1),
    "shoulder_gimbal2": (-0.6, 1.1, 0.4),
    "upper_arm": (0.25, 0.5, -0.75),
    "forearm": (1.4, -0.3, 2.2),
    "hand": (-0.9, 0.8, -1.6),
}


def rpy_matrix(rpy):
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_rpy(m):
    """The inverse of rpy_matrix away from pitch = ±π/2."""
    pitch = -math.asin(max(-1.0, min(1.0, m[2, 0])))
    roll = math.atan2(m[2, 1], m[2, 2])
    yaw = math.atan2(m[1, 0], m[0, 0])
    back = rpy_matrix((roll, pitch, yaw))
    assert np.abs(back - m).max() < 1e-14, "rpy round trip"
    return roll, pitch, yaw


def numbers(v):
    return " ".join(repr(float(x)) for x in v)


def vec(text):
    return np.array([float(x) for x in text.split()])


def origin_of(el):
    o = el.find("origin")
    if o is None:
        return np.eye(3), np.zeros(3)
    return rpy_matrix(vec(o.get("rpy", "0 0 0"))), vec(o.get("xyz", "0 0 0"))


def set_origin(el, rot, xyz):
    o = el.find("origin")
    if o is None:
        o = ET.SubElement(el, "origin")
    o.set("xyz", numbers(xyz))
    o.set("rpy", numbers(matrix_rpy(rot)))


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else ORIGINAL
    tree = ET.parse(path)
    robot = tree.getroot()
    turn = {name: rpy_matrix(rpy) for name, rpy in LINK_TURN.items()}
    for joint in robot.findall("joint"):
        parent = joint.find("parent").get("link")
        child = joint.find("child").get("link")
        r_o, p_o = origin_of(joint)
        rp, rc = turn[parent], turn[child]
        set_origin(joint, rp.T @ r_o @ rc, rp.T @ p_o)
        axis = joint.find("axis")
        if axis is not None:
            axis.set("xyz", numbers(rc.T @ vec(axis.get("xyz"))))
    for link in robot.findall("link"):
        rl = turn[link.get("name")]
        inertial = link.find("inertial")
        if inertial is not None:
            r_i, c = origin_of(inertial)
            el = inertial.find("inertia")
            keys = ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]
            ixx, ixy, ixz, iyy, iyz, izz = (float(el.get(k)) for k in keys)
            tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            in_link = r_i @ tensor @ r_i.T  # about the COM, in the old link axes
            frame = rl.T @ r_i @ rpy_matrix(INERTIAL_TURN[link.get("name")])
            frame = rpy_matrix(matrix_rpy(frame))  # exactly what a reader will rebuild
            new = frame.T @ (rl.T @ in_link @ rl) @ frame
            new = 0.5 * (new + new.T)
            set_origin(inertial, frame, rl.T @ c)
            values = [new[0, 0], new[0, 1], new[0, 2], new[1, 1], new[1, 2], new[2, 2]]
            for k, x in zip(keys, values):
                el.set(k, repr(float(x)))
        for visual in link.findall("visual"):
            r_v, p_v = origin_of(visual)
            set_origin(visual, rl.T @ r_v, rl.T @ p_v)
    robot.insert(
        0,
        ET.Comment(
            " robots/arm.urdf with every link frame turned by a constant rotation and every "
            "joint origin, axis, inertial frame and tensor re-expressed to match: the same robot, "
            "for the tests of rotation handling. Generated by tests/data/arm_rotated.py; do not "
            "edit. "
        ),
    )
    ET.indent(tree, "  ")
    sys.stdout.write('<?xml version="1.0"?>\n')
    sys.stdout.write(ET.tostring(robot, encoding="unicode"))
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
