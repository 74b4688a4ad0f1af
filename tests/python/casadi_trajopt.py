"""Peer baseline for `trainer bench --part trajopt`: the same trajectory problem, solved by
CasADi + IPOPT (exact Hessian) from the same cold start.

Usage: casadi_trajopt.py PROBLEM.json [--reps R]

PROBLEM.json is written by `trainer bench` (schema below). The problem is rebuilt here from the
model's parameters alone: positions q_1 … q_T as unknowns, v_t = (q_t − q_{t−1})/h,
a_t = (q_{t+1} − 2q_t + q_{t−1})/h², controls u_t = RNEA(q_t, v_t, a_t) + D (q_{t+1} − q_t)/h,
and the cost of trainer/src/trajopt/mod.rs (stage_residuals) without ADMM terms:
Σ_t h·w_e‖u_t − g_t‖² + w_l‖hinge(|u_t| − limit)‖² + h·w_task‖p(q_{t+1}) − target‖²
+ h·w_v‖(q_{t+1} − q_t)/h‖², with g_t = RNEA(q_t, 0, 0) when "effort_reference" is "gravity"
(zero when it is "zero"), plus h·w_pl‖hinge(q_{t+1} − upper) + hinge(lower − q_{t+1})‖² (the
joint-position limits), plus w_T‖p(q_T) − target‖² + w_Tv‖(q_T − q_{T−1})/h‖² at the end. The recursive Newton–Euler pass is written from Featherstone's
equations (every body in its own frame), independently of the Rust code.

Prints one JSON line {"solver": "casadi-ipopt", "median_ms" (CPU time of the process per
solve, which waiting for a core on a loaded machine does not inflate), "wall_ms", "iterations",
"cost", "status", "reps"}. Exits 3 if casadi is not installed (the bench then says the part was skipped).

Problem schema: {"h", "horizon", "q0", "v0", "target", "target_velocity" (optional, m/s), "weights": {"task", "effort",
"velocity", "limit", "effort_reference", "terminal", "terminal_velocity", "position_limit"},
"position_limits": [[lower or null, upper or null], …], "gravity", "task_point": {"body", "offset"}, "bodies": [{"parent",
"kind": "revolute"|"prismatic", "axis", "rot_tree", "pos_tree", "mass", "com", "inertia",
"damping", "effort"}], "guess": [[q_1], …, [q_T]]}.
"""

import json
import sys
import time

try:
    import casadi as ca
except ImportError:
    print("casadi is not installed (python3 -m pip install casadi)", file=sys.stderr)
    sys.exit(3)


def rodrigues(axis, angle):
    x, y, z = axis
    s, c = ca.sin(angle), ca.cos(angle)
    t = 1 - c
    return ca.vertcat(
        ca.horzcat(t * x * x + c, t * x * y - s * z, t * x * z + s * y),
        ca.horzcat(t * x * y + s * z, t * y * y + c, t * y * z - s * x),
        ca.horzcat(t * x * z - s * y, t * y * z + s * x, t * z * z + c),
    )


def joint_pose(body, qi):
    """Rotation of the body in its parent, and its origin in parent coordinates."""
    rt = ca.DM(body["rot_tree"])
    axis = body["axis"]
    pt = ca.DM(body["pos_tree"])
    if body["kind"] == "revolute":
        return ca.mtimes(rt, rodrigues(axis, qi)), pt
    return rt, pt + ca.mtimes(rt, ca.DM(axis) * qi)


def rnea(model, q, v, a):
    bodies = model["bodies"]
    n = len(bodies)
    g = ca.DM(model["gravity"])
    w, lv, aw, al, fm, ff, poses = [], [], [], [], [], [], []
    for i, b in enumerate(bodies):
        r, p = joint_pose(b, q[i])
        poses.append((r, p))
        if b["parent"] is None:
            wp, vp, awp, alp = ca.DM.zeros(3), ca.DM.zeros(3), ca.DM.zeros(3), -g
        else:
            k = b["parent"]
            wp, vp, awp, alp = w[k], lv[k], aw[k], al[k]
        rt = r.T
        xw = ca.mtimes(rt, wp)
        xv = ca.mtimes(rt, vp - ca.cross(p, wp))
        xaw = ca.mtimes(rt, awp)
        xal = ca.mtimes(rt, alp - ca.cross(p, awp))
        s = ca.DM(b["axis"])
        if b["kind"] == "revolute":
            wi, vi = xw + s * v[i], xv
            awi = xaw + s * a[i] + ca.cross(wi, s * v[i])
            ali = xal + ca.cross(xv, s * v[i])
        else:
            wi, vi = xw, xv + s * v[i]
            awi = xaw
            ali = xal + s * a[i] + ca.cross(xw, s * v[i])
        m, c, inertia = b["mass"], ca.DM(b["com"]), ca.DM(b["inertia"])

        def inertia_mul(om, lin):
            l = m * (lin + ca.cross(om, c))
            return ca.mtimes(inertia, om) + ca.cross(c, l), l

        ha, hl = inertia_mul(wi, vi)
        ia, il = inertia_mul(awi, ali)
        w.append(wi)
        lv.append(vi)
        aw.append(awi)
        al.append(ali)
        fm.append(ia + ca.cross(wi, ha) + ca.cross(vi, hl))
        ff.append(il + ca.cross(wi, hl))
    tau = [None] * n
    for i in reversed(range(n)):
        b = bodies[i]
        s = ca.DM(b["axis"])
        tau[i] = ca.dot(s, fm[i] if b["kind"] == "revolute" else ff[i])
        if b["parent"] is not None:
            r, p = poses[i]
            fpar = ca.mtimes(r, ff[i])
            k = b["parent"]
            fm[k] = fm[k] + ca.mtimes(r, fm[i]) + ca.cross(p, fpar)
            ff[k] = ff[k] + fpar
    return ca.vertcat(*tau)


def task_point(model, q):
    tp = model["task_point"]
    x = ca.DM(tp["offset"])
    i = tp["body"]
    while i is not None:
        r, p = joint_pose(model["bodies"][i], q[i])
        x = p + ca.mtimes(r, x)
        i = model["bodies"][i]["parent"]
    return x


def build(model):
    n = len(model["bodies"])
    h, horizon = model["h"], model["horizon"]
    wt = model["weights"]
    q0 = ca.DM(model["q0"])
    qm1 = q0 - h * ca.DM(model["v0"])
    target = ca.DM(model["target"])
    # A moving target is at target + t·h·velocity when the robot is at q_t.
    target_velocity = ca.DM(model.get("target_velocity", [0.0, 0.0, 0.0]))
    damping = ca.DM([b["damping"] for b in model["bodies"]])
    limit = ca.DM([b["effort"] for b in model["bodies"]])
    gravity_referenced = wt.get("effort_reference", "zero") == "gravity"
    bounds = model.get("position_limits") or [[None, None]] * n
    lower = ca.DM([-ca.inf if lo is None else lo for lo, _ in bounds])
    upper = ca.DM([ca.inf if hi is None else hi for _, hi in bounds])
    w_pl = wt.get("position_limit", 0.0)
    zero = ca.DM.zeros(n)
    x = ca.SX.sym("q", n * horizon)
    qs = [qm1, q0] + [x[t * n : (t + 1) * n] for t in range(horizon)]
    cost = 0
    for t in range(horizon):
        qm, q, qp = qs[t], qs[t + 1], qs[t + 2]
        v = (q - qm) / h
        a = (qp - 2 * q + qm) / (h * h)
        u = rnea(model, q, v, a) + damping * (qp - q) / h
        over = ca.fmax(u - limit, 0) + ca.fmin(u + limit, 0)
        e = task_point(model, qp) - (target + (t + 1) * h * target_velocity)
        vel = (qp - q) / h
        hold = rnea(model, q, zero, zero) if gravity_referenced else zero
        cost += (
            h * wt["effort"] * ca.sumsqr(u - hold)
            + wt["limit"] * ca.sumsqr(over)
            + h * wt["task"] * ca.sumsqr(e)
            + h * wt["velocity"] * ca.sumsqr(vel)
        )
        if w_pl > 0:
            outside = ca.fmax(qp - upper, 0) + ca.fmin(qp - lower, 0)
            cost += h * w_pl * ca.sumsqr(outside)
        if t + 1 == horizon:
            cost += wt.get("terminal", 0.0) * ca.sumsqr(e)
            cost += wt.get("terminal_velocity", 0.0) * ca.sumsqr(vel)
    return x, cost


def median(v):
    v = sorted(v)
    k = len(v)
    return v[k // 2] if k % 2 else 0.5 * (v[k // 2 - 1] + v[k // 2])


def main():
    args = sys.argv[1:]
    if not args:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    reps = 5
    if "--reps" in args:
        k = args.index("--reps")
        reps = int(args[k + 1])
        del args[k : k + 2]
    with open(args[0]) as f:
        model = json.load(f)
    x, cost = build(model)
    solver = ca.nlpsol(
        "trajopt",
        "ipopt",
        {"x": x, "f": cost},
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"},
    )
    guess = [v for row in model["guess"] for v in row]
    cpu, wall, result, stats = [], [], None, None
    for _ in range(max(reps, 1)):
        start, c0 = time.perf_counter(), time.process_time()
        result = solver(x0=guess)
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - start) * 1e3)
        stats = solver.stats()
    print(
        json.dumps(
            {
                "solver": "casadi-ipopt",
                "median_ms": median(cpu),
                "wall_ms": median(wall),
                "iterations": stats["iter_count"],
                "cost": float(result["f"]),
                "status": stats["return_status"],
                "reps": reps,
            }
        )
    )


if __name__ == "__main__":
    main()
