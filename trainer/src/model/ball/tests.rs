use super::*;
use crate::model::chain::{Body, Chain, JointKind, TaskPoint};
use crate::model::forward_mode_vjp;
use crate::rollout;

fn ball() -> Ball {
    Ball::new(BallParams::default()).unwrap()
}

/// A ball on a plane tilted by `alpha` about the y axis: the ground rises towards +x, downhill
/// is `(−cos α, 0, −sin α)`.
fn incline(alpha: f64) -> Ball {
    Ball::new(BallParams {
        ground_normal: [-alpha.sin(), 0.0, alpha.cos()],
        ..BallParams::default()
    })
    .unwrap()
}

fn id(b: &Ball, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; BALL_DOF];
    b.inverse_dynamics(q, v, a, &mut tau);
    tau
}

fn assert_small(x: &[f64], tol: f64, what: &str) {
    for (i, v) in x.iter().enumerate() {
        assert!(
            v.abs() <= tol,
            "{what}: entry {i} = {v:e} (tolerance {tol:e})"
        );
    }
}

/// At rest on flat ground at the contact's rest depth: the normal force is the weight, there
/// is no friction, and no generalized force is needed (the unactuated residuals vanish).
#[test]
fn resting_ball_normal_force_is_the_weight() {
    let b = ball();
    let q = [0.3, -0.2, b.rest_height(), 0.7, 1.9];
    let zero = [0.0; 5];
    let (f, zone) = b.contact_force(&q, &zero, &zero);
    let w = b.params.mass * 9.81;
    println!(
        "resting ball: centre at {:.6} m (radius 0.1), force {f:?} N, weight {w} N",
        q[2]
    );
    assert_eq!(zone, Zone::Stick);
    assert!((f[0] - w).abs() < 1e-12 * w, "{f:?}");
    assert!(f[1].abs() < 1e-12 && f[2].abs() < 1e-12, "{f:?}");
    assert_small(&id(&b, &q, &zero, &zero), 1e-12, "resting residuals");
    // Forward: dropped from 1 cm above the ground it settles at that depth, force = weight.
    let q0 = [0.0, 0.0, b.params.radius + 0.01, 0.0, 0.0];
    let xs = rollout::open_loop(&b, 0.02, &q0, &zero, &vec![vec![0.0; 5]; 150]).unwrap();
    let last = &xs[150];
    assert!(
        (last[2] - b.rest_height()).abs() < 1e-6,
        "settled at {}",
        last[2]
    );
    assert_small(&last[5..], 1e-6, "settled velocity");
    let (f, _) = b.contact_force(&last[..5], &last[5..], &zero);
    assert!((f[0] - w).abs() < 1e-3, "{f:?}");
}

/// Rolling without slip at constant speed (v = r φ̇ along the heading): no friction, the normal
/// force is the weight, and the rolling continues unchanged with no torque.
#[test]
fn rolling_at_constant_speed_needs_no_friction() {
    let b = ball();
    let (psi, speed) = (0.6_f64, 0.8);
    let r = b.params.radius;
    let q = [0.1, 0.2, b.rest_height(), psi, 0.4];
    let v = [speed * psi.cos(), speed * psi.sin(), 0.0, 0.0, speed / r];
    let zero = [0.0; 5];
    let (f, zone) = b.contact_force(&q, &v, &zero);
    assert_eq!(zone, Zone::Stick);
    assert!((f[0] - 9.81).abs() < 1e-12, "{f:?}");
    assert!(f[1].abs() < 1e-12 && f[2].abs() < 1e-12, "{f:?}");
    assert_small(&id(&b, &q, &v, &zero), 1e-12, "rolling residuals");
    // Forward for 2 s: still rolling at the same speed along the same heading.
    let xs = rollout::open_loop(&b, 0.02, &q, &v, &vec![vec![0.0; 5]; 100]).unwrap();
    let last = &xs[100];
    for k in 0..5 {
        assert!(
            (last[5 + k] - v[k]).abs() < 1e-9,
            "velocity {k}: {} vs {}",
            last[5 + k],
            v[k]
        );
    }
    assert!((last[0] - (q[0] + 2.0 * v[0])).abs() < 1e-9);
}

/// Held still on an incline (α = 0.2 rad < atan μ) by the spin actuator: the friction is the
/// gravity component along the plane, the normal force the one across it, the holding torque
/// is friction × radius, and nothing else is needed. The soft friction acts through a slow
/// creep `v_s = R_t f_t / b` down the slope (MuJoCo's soft-friction creep), which the state
/// carries.
#[test]
fn on_an_incline_friction_is_the_gravity_component() {
    let alpha = 0.2_f64;
    let b = incline(alpha);
    let (m, g, r) = (b.params.mass, 9.81, b.params.radius);
    let (f_n, f_t) = (m * g * alpha.cos(), m * g * alpha.sin());
    let n = b.frame[0];
    let down = [-alpha.cos(), 0.0, -alpha.sin()];
    let dist = b.contact.rest_distance(f_n);
    let creep = b.contact.friction_compliance() * f_t / b.contact.damping();
    let c = v_scale(n, r + dist);
    let q = [c[0], c[1], c[2], 0.0, 0.3];
    let v = [creep * down[0], 0.0, creep * down[2], 0.0, 0.0];
    let zero = [0.0; 5];
    let fw = b.contact_force_world(&q, &v, &zero);
    let up_slope = -v_dot(fw, down);
    println!(
        "incline {alpha} rad: friction {up_slope:.9} N (m g sin α = {f_t:.9}), normal {:.9} N \
         (m g cos α = {f_n:.9}), creep {creep:.2e} m/s",
        v_dot(fw, n)
    );
    assert!((up_slope - f_t).abs() < 1e-9, "{up_slope} vs {f_t}");
    assert!((v_dot(fw, n) - f_n).abs() < 1e-9);
    // The total contact force cancels gravity exactly.
    for i in 0..3 {
        assert!((fw[i] + m * b.params.gravity[i]).abs() < 1e-9, "{fw:?}");
    }
    let tau = id(&b, &q, &v, &zero);
    assert_small(&tau[..4], 1e-9, "incline residuals");
    assert!(
        (tau[4] - r * f_t).abs() < 1e-9,
        "holding torque {} vs {}",
        tau[4],
        r * f_t
    );
}

/// Rolling freely down the incline: the textbook solid sphere, acceleration 5/7 g sin α and
/// friction 2/7 m g sin α, with zero generalized force on every coordinate.
#[test]
fn free_rolling_down_an_incline_is_five_sevenths_g_sin_alpha() {
    let alpha = 0.2_f64;
    let b = incline(alpha);
    let (m, g, r) = (b.params.mass, 9.81, b.params.radius);
    let f_t = 2.0 / 7.0 * m * g * alpha.sin();
    let acc = 5.0 / 7.0 * g * alpha.sin();
    let n = b.frame[0];
    let down = [-alpha.cos(), 0.0, -alpha.sin()];
    let dist = b.contact.rest_distance(m * g * alpha.cos());
    // A steady slip v_s (down the slope) carries the friction; the spin rate rolls with the
    // rest of the centre's speed. Heading ψ = π: forward (+spin) is downhill.
    let slip = b.contact.friction_compliance() * f_t / b.contact.damping();
    let speed = 0.5;
    let c = v_scale(n, r + dist);
    let q = [c[0], c[1], c[2], std::f64::consts::PI, 0.0];
    // Contact point velocity = centre velocity − r φ̇ (downhill direction) for ψ = π.
    let v = [
        speed * down[0],
        0.0,
        speed * down[2],
        0.0,
        (speed - slip) / r,
    ];
    let a = [acc * down[0], 0.0, acc * down[2], 0.0, acc / r];
    let tau = id(&b, &q, &v, &a);
    let fw = b.contact_force_world(&q, &v, &a);
    println!(
        "free rolling: friction {:.9} N (2/7 m g sin α = {f_t:.9})",
        -v_dot(fw, down)
    );
    assert_small(&tau, 1e-9, "free rolling residuals");
    assert!((-v_dot(fw, down) - f_t).abs() < 1e-9);
    // Forward from rest: the centre accelerates at 5/7 g sin α once the slip has settled.
    let q0 = [c[0], c[1], c[2], std::f64::consts::PI, 0.0];
    let xs = rollout::open_loop(&b, 0.02, &q0, &[0.0; 5], &vec![vec![0.0; 5]; 50]).unwrap();
    let (x1, x2) = (&xs[49], &xs[50]);
    let a_fwd: f64 = (0..3)
        .map(|i| (x2[5 + i] - x1[5 + i]) / 0.02 * down[i])
        .sum();
    println!(
        "forward rollout: acceleration down the slope {a_fwd:.6} m/s² (5/7 g sin α = {acc:.6})"
    );
    assert!(
        (a_fwd - acc).abs() < 1e-6 * acc.max(1.0) + 1e-4,
        "{a_fwd} vs {acc}"
    );
}

/// Too steep for the cone (α = 1.2 rad > atan μ), the spin held back by the static holding
/// torque `r μ m g cos α`: the contact slides and the friction saturates at exactly μ times the
/// normal force. It also shows the convex law's known artifact (module `contact`,
/// docs/tasks.md): a sliding contact pushes the ball off the plane; the activation bounds the
/// gap (printed, asserted below 3 cm with up to 11 m/s of slip) and the normal force chatters around
/// the weight's component (its mean over the last second is asserted within 10 %).
#[test]
fn beyond_the_cone_friction_saturates_at_mu_n() {
    let alpha = 1.2_f64;
    let b = incline(alpha);
    let (m, g, r, mu) = (b.params.mass, 9.81, b.params.radius, b.contact.friction);
    let n_force = m * g * alpha.cos();
    let c = v_scale(b.frame[0], r + b.contact.rest_distance(n_force));
    let q0 = [c[0], c[1], c[2], 0.0, 0.0];
    let u = vec![0.0, 0.0, 0.0, 0.0, r * mu * n_force];
    let steps = 100;
    let xs = rollout::open_loop(&b, 0.02, &q0, &[0.0; 5], &vec![u.clone(); steps]).unwrap();
    let (mut gap, mut mean_fn, mut slip) = (0.0_f64, 0.0, 0.0);
    for x in &xs[50..steps] {
        let a = b.forward_dynamics(&x[..5], &x[5..], &u).unwrap();
        let (f, zone) = b.contact_force(&x[..5], &x[5..], &a);
        let k = b.contact_kinematics(&x[..5], &x[5..], &a);
        let ft = (f[1] * f[1] + f[2] * f[2]).sqrt();
        assert_eq!(zone, Zone::Slide);
        assert!((ft - mu * f[0]).abs() < 1e-9 * f[0].max(1.0), "{f:?}");
        gap = gap.max(k.dist);
        mean_fn += f[0] / 50.0;
        slip = (k.vel[1] * k.vel[1] + k.vel[2] * k.vel[2]).sqrt();
    }
    println!(
        "steep incline, seconds 1–2: friction = μ f_n throughout; mean f_n {mean_fn:.4} N \
         (m g cos α {n_force:.4}); largest gap {:.1} mm; slip at 2 s {slip:.2} m/s",
        gap * 1e3
    );
    assert!((mean_fn - n_force).abs() < 0.1 * n_force, "{mean_fn}");
    assert!(gap < 0.03, "gap {gap}");
}

/// States in the sticking, sliding and separated zones. The sticking one rolls (slip 1 mm/s)
/// with the acceleration of the forward dynamics under moderate torques.
fn states() -> Vec<[Vec<f64>; 4]> {
    let b = ball();
    let z = b.rest_height();
    let (psi, speed, r) = (0.7_f64, 0.25, b.params.radius);
    let q_stick = vec![0.2, -0.1, z + 0.0004, psi, 1.1];
    let v_stick = vec![
        speed * psi.cos() + 1e-3,
        speed * psi.sin(),
        -0.01,
        0.9,
        speed / r,
    ];
    let a_stick = b
        .forward_dynamics(&q_stick, &v_stick, &[0.0, 0.0, 0.0, 0.05, 0.1])
        .unwrap();
    vec![
        [q_stick, v_stick, a_stick, vec![0.9, -0.4, 1.3, 0.6, -1.7]],
        // sliding: a fast lateral skid
        [
            vec![0.2, -0.1, z - 0.001, 0.7, 1.1],
            vec![0.3, 2.0, -0.02, 0.9, -3.0],
            vec![0.5, -0.3, 0.2, 1.5, 4.0],
            vec![0.7, 0.4, -1.1, 0.3, 0.8],
        ],
        // above the plane, inside the activation band, falling onto it: a damped, sliding push
        [
            vec![0.2, -0.1, b.params.radius + 0.003, 0.7, 1.1],
            vec![0.3, 0.2, -0.5, 0.9, 2.5],
            vec![0.5, -0.3, -9.0, 1.5, 4.0],
            vec![0.9, -0.4, 1.3, 0.6, -1.7],
        ],
        // separating: lifting off
        [
            vec![0.2, -0.1, z + 0.02, 0.7, 1.1],
            vec![0.3, 0.2, 0.5, 0.9, 2.5],
            vec![0.5, -0.3, -9.0, 1.5, 4.0],
            vec![0.9, -0.4, 1.3, 0.6, -1.7],
        ],
    ]
}

#[test]
fn test_states_cover_the_three_zones() {
    let b = ball();
    let zones: Vec<Zone> = states()
        .iter()
        .map(|[q, v, a, _]| b.contact_force(q, v, a).1)
        .collect();
    assert_eq!(
        zones,
        vec![Zone::Stick, Zone::Slide, Zone::Slide, Zone::Separate]
    );
    // The third is in the activation band, with a force.
    let [q, v, a, _] = &states()[2];
    let k = b.contact_kinematics(q, v, a);
    assert!(k.dist > 0.0 && b.activation(k.dist) < 1.0 && b.contact_force(q, v, a).0[0] > 1.0);
}

/// The vector–Jacobian product (forward-mode duals) against central finite differences of the
/// inverse contact dynamics, in each zone.
#[test]
fn inverse_contact_dynamics_derivatives_match_finite_differences() {
    let b = ball();
    let n = BALL_DOF;
    for [q, v, a, w] in states() {
        let (mut tau, mut got) = (vec![0.0; n], vec![0.0; 3 * n]);
        b.inverse_dynamics_vjp(&q, &v, &a, &w, &mut tau, &mut got);
        let eps = 1e-7;
        for k in 0..3 * n {
            let mut y: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
            y[k] += eps;
            let tp = id(&b, &y[..n], &y[n..2 * n], &y[2 * n..]);
            y[k] -= 2.0 * eps;
            let tm = id(&b, &y[..n], &y[n..2 * n], &y[2 * n..]);
            let fd: f64 = (0..n).map(|i| w[i] * (tp[i] - tm[i]) / (2.0 * eps)).sum();
            assert!(
                (got[k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "entry {k}: {} vs fd {fd}",
                got[k]
            );
        }
        // The Jacobian too (n unit weights).
        let mut jac = vec![0.0; n * 3 * n];
        b.inverse_dynamics_jacobian(&q, &v, &a, &mut tau, &mut jac);
        let mut want = vec![0.0; 3 * n];
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            forward_mode_vjp(&b, &q, &v, &a, &e, &mut tau, &mut want);
            for k in 0..3 * n {
                assert!((jac[i * 3 * n + k] - want[k]).abs() < 1e-12 * (1.0 + want[k].abs()));
            }
        }
    }
}

/// The full Hessian (with its nonzero acceleration blocks) against central differences of
/// the gradient, in each zone.
#[test]
fn inverse_contact_dynamics_hessian_matches_finite_differences() {
    let b = ball();
    let n = BALL_DOF;
    let ny = 3 * n;
    let mut nonzero_aa = false;
    for [q, v, a, w] in states() {
        let mut hess = vec![0.0; ny * ny];
        b.inverse_dynamics_hessian(&q, &v, &a, &w, &mut hess);
        let grad = |y: &[f64]| {
            let (mut t, mut g) = (vec![0.0; n], vec![0.0; ny]);
            b.inverse_dynamics_vjp(&y[..n], &y[n..2 * n], &y[2 * n..], &w, &mut t, &mut g);
            g
        };
        let y0: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
        let eps = 1e-6;
        for d in 0..ny {
            let mut y = y0.clone();
            y[d] += eps;
            let gp = grad(&y);
            y[d] -= 2.0 * eps;
            let gm = grad(&y);
            for k in 0..ny {
                let fd = (gp[k] - gm[k]) / (2.0 * eps);
                let h = hess[k * ny + d];
                assert!(
                    (h - fd).abs() < 1e-4 * (1.0 + fd.abs()),
                    "({k}, {d}): {h} vs fd {fd}"
                );
                if k >= 2 * n && d >= 2 * n && h.abs() > 1e-3 {
                    nonzero_aa = true;
                }
            }
        }
    }
    assert!(
        nonzero_aa,
        "the sliding zone has a curved acceleration block"
    );
}

/// Forward dynamics (Newton on the soft-contact law) then inverse dynamics give back the
/// generalized forces, in each zone.
#[test]
fn inverse_of_forward_contact_dynamics_is_identity() {
    let b = ball();
    for [q, v, _, _] in states() {
        for tau in [
            vec![0.0; 5],
            vec![0.0, 0.0, 0.0, 0.08, -0.4],
            vec![1.0, -2.0, 3.0, -0.1, 0.5],
        ] {
            let a = b.forward_dynamics(&q, &v, &tau).expect("converges");
            let back = id(&b, &q, &v, &a);
            for i in 0..5 {
                assert!(
                    (back[i] - tau[i]).abs() < 1e-10,
                    "{i}: {} vs {}",
                    back[i],
                    tau[i]
                );
            }
        }
    }
    // Non-finite input is refused, not iterated on.
    assert!(b
        .forward_dynamics(&[f64::NAN; 5], &[0.0; 5], &[0.0; 5])
        .is_none());
}

/// Lifted off the ground (contact separated), the ball's inverse dynamics equal a rigid-body
/// chain's built independently: prismatic x, y, z, heading about z, spin about the heading
/// frame's y axis, the sphere on the last body.
#[test]
fn rigid_part_matches_a_newton_euler_chain() {
    let b = ball();
    let id3 = crate::model::scalar::IDENTITY3;
    let m = b.params.mass;
    let i = b.inertia;
    let body = |name: &str, parent, kind, axis, mass, inertia| Body {
        joint: name.to_string(),
        parent,
        kind,
        axis,
        rot_tree: id3,
        pos_tree: [0.0; 3],
        mass,
        com: [0.0; 3],
        inertia,
        damping: 0.0,
        effort: f64::INFINITY,
        limits: (f64::NEG_INFINITY, f64::INFINITY),
        velocity: f64::INFINITY,
    };
    let z3 = [[0.0; 3]; 3];
    let sphere = [[i, 0.0, 0.0], [0.0, i, 0.0], [0.0, 0.0, i]];
    let chain = Chain::new(
        "ball".into(),
        vec![
            body("x", None, JointKind::Prismatic, [1.0, 0.0, 0.0], 0.0, z3),
            body("y", Some(0), JointKind::Prismatic, [0.0, 1.0, 0.0], 0.0, z3),
            body("z", Some(1), JointKind::Prismatic, [0.0, 0.0, 1.0], 0.0, z3),
            body(
                "heading",
                Some(2),
                JointKind::Revolute,
                [0.0, 0.0, 1.0],
                0.0,
                z3,
            ),
            body(
                "spin",
                Some(3),
                JointKind::Revolute,
                [0.0, 1.0, 0.0],
                m,
                sphere,
            ),
        ],
        [0.0, 0.0, -9.81],
        TaskPoint {
            body: Some(4),
            offset: [0.0; 3],
        },
    );
    let q = [0.2, -0.1, 5.0, 0.7, 1.1];
    for (v, a) in [
        ([0.3, 0.2, 0.5, 0.9, 2.5], [0.5, -0.3, -9.0, 1.5, 4.0]),
        ([-1.0, 0.7, 0.1, -2.0, 0.3], [0.1, 0.2, -3.0, -0.5, 0.7]),
    ] {
        assert_eq!(b.contact_force(&q, &v, &a).1, Zone::Separate);
        let got = id(&b, &q, &v, &a);
        let mut want = vec![0.0; 5];
        chain.inverse_dynamics(&q, &v, &a, &mut want);
        for k in 0..5 {
            assert!(
                (got[k] - want[k]).abs() < 1e-12,
                "{k}: {} vs {}",
                got[k],
                want[k]
            );
        }
    }
}

/// Nonholonomic through friction: a ball rolling forward and turned by the heading actuator
/// ends up rolling along its new heading (the sideways slip is killed by friction).
#[test]
fn turning_redirects_the_rolling_ball() {
    let b = ball();
    let r = b.params.radius;
    let q0 = [0.0, 0.0, b.rest_height(), 0.0, 0.0];
    let v0 = [0.5, 0.0, 0.0, 0.0, 0.5 / r];
    let steps = 100;
    // Turn left for 0.5 s, then hold the heading rate at zero.
    let (mut q, mut v) = (q0.to_vec(), v0.to_vec());
    let mut gap = 0.0_f64;
    for t in 0..steps {
        let turn = if t < 25 { 0.02 } else { -0.05 * v[3] };
        let (q1, v1) = rollout::step(&b, 0.02, &q, &v, &[0.0, 0.0, 0.0, turn, 0.0]).unwrap();
        q = q1;
        v = v1;
        gap = gap.max((q[2] - b.rest_height()).abs());
    }
    println!("largest height change while turning: {:.3e} m", gap);
    assert!(gap < 1e-3, "{gap}");
    let psi = q[3];
    let heading = [psi.cos(), psi.sin()];
    let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
    let along = (v[0] * heading[0] + v[1] * heading[1]) / speed;
    println!("after the turn: heading {psi:.4} rad, speed {speed:.4} m/s, cos(velocity, heading) {along:.8}");
    assert!(psi > 0.5, "turned {psi}");
    assert!(along > 0.9999, "velocity not along the heading: {along}");
    assert!(v[1] > 0.1, "moving left: {v:?}");
}

/// The no-slip guess starts at `q0`, ends at the goal at rest, and never slips: along it the
/// contact point's velocity (finite differences of the guess) stays at zero.
#[test]
fn no_slip_guess_rolls_without_slipping() {
    let b = ball();
    let r = b.params.radius;
    let z = b.rest_height();
    for (q0, goal) in [
        ([0.5, -0.3, z, 0.3, 0.0], [0.0, 0.0]),
        ([-0.4, 0.2, z, 0.2, 1.0], [0.3, 0.1]), // behind: rolls backwards
        ([0.1, 0.1, z, -2.0, 0.0], [0.1, 0.1]), // already there
    ] {
        let g = b.no_slip_guess(&q0, goal, 100);
        assert_eq!(g.len(), 100);
        let last = &g[99];
        assert!((last[0] - goal[0]).abs() < 1e-12 && (last[1] - goal[1]).abs() < 1e-12);
        let mut prev = q0.to_vec();
        let mut turned = 0.0_f64;
        for q in &g {
            let v: Vec<f64> = (0..5).map(|i| (q[i] - prev[i]) / 0.02).collect();
            // Slip of the midpoint configuration: ẋ − r φ̇ e(ψ).
            let psi = 0.5 * (q[3] + prev[3]);
            let slip = [v[0] - r * v[4] * psi.cos(), v[1] - r * v[4] * psi.sin()];
            // The turn and the roll never overlap, so the heading is constant while rolling.
            assert!(
                slip[0].abs() < 1e-9 && slip[1].abs() < 1e-9,
                "{q:?}: slip {slip:?}"
            );
            turned = turned.max((q[3] - q0[3]).abs());
            prev = q.clone();
        }
        assert!(
            turned <= std::f64::consts::FRAC_PI_2 + 1e-12,
            "turned {turned}"
        );
    }
}

#[test]
fn bad_parameters_are_refused() {
    let bad = |p: BallParams| Ball::new(p).unwrap_err();
    assert_eq!(
        bad(BallParams {
            radius: 0.0,
            ..BallParams::default()
        }),
        BallError::NotPositive
    );
    assert_eq!(
        bad(BallParams {
            mass: f64::NAN,
            ..BallParams::default()
        }),
        BallError::NotPositive
    );
    assert!(matches!(
        bad(BallParams {
            ground_normal: [0.0, 0.0, 2.0],
            ..BallParams::default()
        }),
        BallError::GroundNormal(_)
    ));
    assert!(matches!(
        bad(BallParams {
            ground_normal: [f64::NAN, 0.0, 1.0],
            ..BallParams::default()
        }),
        BallError::GroundNormal(_)
    ));
    assert_eq!(
        bad(BallParams {
            gravity: [0.0, 0.0, f64::INFINITY],
            ..BallParams::default()
        }),
        BallError::NotFinite
    );
    let mut c = BallParams::default().contact;
    c.impedance = 1.0;
    assert_eq!(
        bad(BallParams {
            contact: c,
            ..BallParams::default()
        }),
        BallError::Contact
    );
}
