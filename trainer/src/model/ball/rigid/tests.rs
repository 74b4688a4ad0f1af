//! The rigid law against closed forms (rest, rolling, the incline, the cone), its inverse
//! against its forward step in every zone, its derivatives against finite differences, and the
//! disc problem against brute force.

use super::super::*;
use super::disc_minimizer;
use crate::rollout;

const H: f64 = 0.02;

fn rigid(normal: [f64; 3]) -> Ball {
    Ball::new(BallParams {
        ground_normal: normal,
        law: ContactLaw::Rigid { time_step: H },
        ..BallParams::default()
    })
    .unwrap()
}

fn flat() -> Ball {
    rigid([0.0, 0.0, 1.0])
}

/// A plane tilted by `alpha` about the y axis: it rises towards +x, downhill is
/// `(−cos α, 0, −sin α)`.
fn incline(alpha: f64) -> Ball {
    rigid([-alpha.sin(), 0.0, alpha.cos()])
}

fn id(b: &Ball, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; BALL_DOF];
    b.inverse_dynamics(q, v, a, &mut tau);
    tau
}

/// At rest on flat ground: the normal force is the weight, no friction, no acceleration, and
/// the inverse needs no force anywhere. Dropped from 1 cm it lands and stays, at the radius.
#[test]
fn resting_ball_normal_force_is_the_weight() {
    let b = flat();
    let w = b.params.mass * 9.81;
    let q = [0.3, -0.2, b.params.radius, 0.7, 1.9];
    let zero = [0.0; 5];
    let f = b.rigid_contact_force(&q, &zero, &zero, H);
    assert!(
        (f[0] - w).abs() < 1e-12 * w && f[1] == 0.0 && f[2] == 0.0,
        "{f:?}"
    );
    let a = b.forward_dynamics_implicit(&q, &zero, &zero, H).unwrap();
    assert!(a.iter().all(|x| x.abs() < 1e-12), "{a:?}");
    assert!(id(&b, &q, &zero, &zero).iter().all(|x| x.abs() < 1e-12));
    assert_eq!(b.rest_height(), b.params.radius);
    let q0 = [0.0, 0.0, b.params.radius + 0.01, 0.0, 0.0];
    let xs = rollout::open_loop(&b, H, &q0, &zero, &vec![vec![0.0; 5]; 50]).unwrap();
    for x in &xs[10..] {
        assert!((x[2] - b.params.radius).abs() < 1e-12, "{}", x[2]);
        assert!(x[7].abs() < 1e-12, "bounced: {}", x[7]);
    }
}

/// Rolling at constant speed along the heading: no friction, the speed unchanged, and the
/// contact point at rest.
#[test]
fn rolling_at_constant_speed_needs_no_friction() {
    let b = flat();
    let (psi, speed, r) = (0.7_f64, 0.4, b.params.radius);
    let q = [0.1, 0.2, r, psi, 0.3];
    let v = [speed * psi.cos(), speed * psi.sin(), 0.0, 0.0, speed / r];
    let zero = [0.0; 5];
    let k = b.contact_kinematics(&q, &v, &zero);
    assert!(
        k.vel.iter().all(|x| x.abs() < 1e-15),
        "not rolling: {:?}",
        k.vel
    );
    let f = b.rigid_contact_force(&q, &v, &zero, H);
    assert!((f[0] - 9.81).abs() < 1e-12 && f[1].abs() < 1e-12 && f[2].abs() < 1e-12);
    let a = b.forward_dynamics_implicit(&q, &v, &zero, H).unwrap();
    assert!(a.iter().all(|x| x.abs() < 1e-12), "{a:?}");
}

/// Held on an incline by the spin actuator: friction is the gravity component along the slope,
/// the normal force the one across it; the holding torque is `r m g sin α`.
#[test]
fn on_an_incline_friction_is_the_gravity_component() {
    let alpha = 0.2_f64;
    let b = incline(alpha);
    let (m, g, r) = (b.params.mass, 9.81, b.params.radius);
    let (f_n, f_t) = (m * g * alpha.cos(), m * g * alpha.sin());
    let n = b.frame[0];
    let down = [-alpha.cos(), 0.0, -alpha.sin()];
    let c = v_scale(n, r);
    let q = [c[0], c[1], c[2], 0.0, 0.3];
    let zero = [0.0; 5];
    let tau = id(&b, &q, &zero, &zero);
    assert!(tau[..4].iter().all(|x| x.abs() < 1e-12), "{tau:?}");
    assert!(
        (tau[4].abs() - r * f_t).abs() < 1e-12,
        "holding torque {}",
        tau[4]
    );
    let fw = b.to_world(b.rigid_contact_force(&q, &zero, &tau, H));
    println!(
        "rigid incline {alpha} rad: friction {:.12} N (m g sin α = {f_t:.12}), normal {:.12} N \
         (m g cos α = {f_n:.12})",
        -v_dot(fw, down),
        v_dot(fw, n)
    );
    assert!((-v_dot(fw, down) - f_t).abs() < 1e-12);
    assert!((v_dot(fw, n) - f_n).abs() < 1e-12);
    let a = b.forward_dynamics_implicit(&q, &zero, &tau, H).unwrap();
    assert!(a.iter().all(|x| x.abs() < 1e-12), "held still: {a:?}");
}

/// Free on the incline: the textbook solid sphere, `5/7 g sin α` down the slope with friction
/// `2/7 m g sin α`, exactly at every step (the sticking step is linear).
#[test]
fn free_rolling_down_an_incline_is_five_sevenths_g_sin_alpha() {
    let alpha = 0.3_f64;
    let b = incline(alpha);
    let down = [-alpha.cos(), 0.0, -alpha.sin()];
    let c = v_scale(b.frame[0], b.params.radius);
    let q0 = [c[0], c[1], c[2], 0.0, 0.0];
    let xs = rollout::open_loop(&b, H, &q0, &[0.0; 5], &vec![vec![0.0; 5]; 50]).unwrap();
    let want = 5.0 / 7.0 * 9.81 * alpha.sin();
    for (t, x) in xs.iter().enumerate() {
        let speed = v_dot([x[5], x[6], x[7]], down);
        assert!(
            (speed - want * H * t as f64).abs() < 1e-11,
            "step {t}: {speed}"
        );
        let k = b.contact_kinematics(&x[..5], &x[5..], &[0.0; 5]);
        assert!(k.dist.abs() < 1e-12 && k.vel.iter().all(|s| s.abs() < 1e-11));
    }
    let f = b.rigid_contact_force(&xs[10][..5], &xs[10][5..], &[0.0; 5], H);
    let ft = (f[1] * f[1] + f[2] * f[2]).sqrt();
    assert!((ft - 2.0 / 7.0 * 9.81 * alpha.sin()).abs() < 1e-12, "{f:?}");
}

/// Past the cone: a spin torque larger than friction can pass spins the ball in place
/// while it slides; the friction is `μ f_n`, against the slip.
#[test]
fn beyond_the_cone_friction_saturates_at_mu_n() {
    let b = flat();
    let q = [0.0, 0.0, b.params.radius, 0.4, 0.0];
    let mut tau = [0.0; 5];
    tau[4] = 5.0;
    let f = b.rigid_contact_force(&q, &[0.0; 5], &tau, H);
    let ft = (f[1] * f[1] + f[2] * f[2]).sqrt();
    assert!((f[0] - 9.81).abs() < 1e-12);
    assert!(
        (ft - b.params.contact.friction * f[0]).abs() < 1e-12,
        "{f:?}"
    );
    let a = b.forward_dynamics_implicit(&q, &[0.0; 5], &tau, H).unwrap();
    let v: Vec<f64> = a.iter().map(|x| x * H).collect();
    let k = b.contact_kinematics(&q, &v, &[0.0; 5]);
    // The slip at the step's end points against the friction force.
    let cos = (k.vel[1] * f[1] + k.vel[2] * f[2]) / (ft * (k.vel[1].hypot(k.vel[2])));
    assert!(cos < -1.0 + 1e-12, "slip not against the force: {cos}");
}

/// States in every zone of the law, each with the torques that produced it and a weight vector.
fn states() -> Vec<(Ball, [Vec<f64>; 4])> {
    let b = flat();
    let r = b.params.radius;
    let slope = incline(0.25);
    let cs = v_scale(slope.frame[0], r);
    vec![
        // rolling and turning, moderate torques: sticking
        (
            b.clone(),
            [
                vec![0.2, -0.1, r, 0.7, 1.1],
                vec![0.25 * 0.7f64.cos(), 0.25 * 0.7f64.sin(), 0.0, 0.9, 2.5],
                vec![0.0, 0.0, 0.0, 0.05, 0.1],
                vec![0.9, -0.4, 1.3, 0.6, -1.7],
            ],
        ),
        // a fast lateral skid: sliding
        (
            b.clone(),
            [
                vec![0.2, -0.1, r, 0.7, 1.1],
                vec![0.3, 2.0, 0.0, 0.9, -3.0],
                vec![0.0, 0.0, 0.0, -0.1, 0.4],
                vec![0.7, 0.4, -1.1, 0.3, 0.8],
            ],
        ),
        // above the plane and falling, not reaching it this step: separated
        (
            b.clone(),
            [
                vec![0.2, -0.1, r + 0.05, 0.7, 1.1],
                vec![0.3, 0.2, -0.5, 0.9, 2.5],
                vec![0.0, 0.0, 0.0, 0.05, 0.1],
                vec![0.9, -0.4, 1.3, 0.6, -1.7],
            ],
        ),
        // landing within the step, and a slope with a push: sticking on an incline
        (
            b,
            [
                vec![0.2, -0.1, r + 0.004, 0.7, 1.1],
                vec![0.1, 0.0, -0.4, 0.3, 1.0],
                vec![0.0, 0.0, 0.0, 0.02, -0.05],
                vec![0.9, -0.4, 1.3, 0.6, -1.7],
            ],
        ),
        (
            slope,
            [
                vec![cs[0], cs[1], cs[2], 0.3, 0.0],
                vec![0.1, 0.05, 0.0, 0.2, 0.5],
                vec![0.0, 0.0, 0.0, 0.03, 0.2],
                vec![0.9, -0.4, 1.3, 0.6, -1.7],
            ],
        ),
    ]
}

/// The zones the states exercise: the forward step's force.
#[test]
fn test_states_cover_the_zones() {
    let zone = |b: &Ball, q: &[f64], v: &[f64], tau: &[f64]| {
        let f = b.rigid_contact_force(q, v, tau, H);
        let ft = f[1].hypot(f[2]);
        if f[0] == 0.0 {
            "separate"
        } else if (ft - b.params.contact.friction * f[0]).abs() < 1e-9 {
            "slide"
        } else {
            "stick"
        }
    };
    let got: Vec<&str> = states()
        .iter()
        .map(|(b, [q, v, tau, _])| zone(b, q, v, tau))
        .collect();
    assert_eq!(got, ["stick", "slide", "separate", "stick", "stick"]);
}

/// The forward step then the inverse give back the torques, and zero on the centre's
/// coordinates, in every zone; non-finite input is refused.
#[test]
fn inverse_of_forward_step_is_identity() {
    for (b, [q, v, tau, _]) in states() {
        let a = b.forward_dynamics_implicit(&q, &v, &tau, H).unwrap();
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
    let b = flat();
    assert!(b
        .forward_dynamics_implicit(&[f64::NAN; 5], &[0.0; 5], &[0.0; 5], H)
        .is_none());
    assert!(b
        .forward_dynamics_implicit(
            &[0.0; 5],
            &[0.0; 5],
            &[0.0, 0.0, 0.0, f64::INFINITY, 0.0],
            H
        )
        .is_none());
}

/// The vector–Jacobian product and the Hessian against central finite differences, near the
/// states of every zone. The accelerations are the forward step's moved by a fixed offset: a
/// free flight's own has `f = 0` exactly, the apex of the cone, where the friction's radius
/// `μ max(f_n, 0)` has only one-sided derivatives; the offset pulls the separated state's
/// normal force below zero, strictly inside its zone.
#[test]
fn rigid_law_derivatives_match_finite_differences() {
    let n = BALL_DOF;
    let ny = 3 * n;
    let offset = [0.3, -0.2, -0.5, 0.4, -0.6];
    for (b, [q, v, tau, w]) in states() {
        let a: Vec<f64> = b
            .forward_dynamics_implicit(&q, &v, &tau, H)
            .unwrap()
            .iter()
            .zip(offset)
            .map(|(a, d)| a + d)
            .collect();
        let y0: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
        let wtau = |y: &[f64]| -> f64 {
            let t = id(&b, &y[..n], &y[n..2 * n], &y[2 * n..]);
            (0..n).map(|i| w[i] * t[i]).sum()
        };
        let grad = |y: &[f64]| {
            let (mut t, mut g) = (vec![0.0; n], vec![0.0; ny]);
            b.inverse_dynamics_vjp(&y[..n], &y[n..2 * n], &y[2 * n..], &w, &mut t, &mut g);
            g
        };
        let g0 = grad(&y0);
        let mut hess = vec![0.0; ny * ny];
        b.inverse_dynamics_hessian(&q, &v, &a, &w, &mut hess);
        for d in 0..ny {
            let eps = 1e-6 * (1.0 + y0[d].abs());
            let mut y = y0.clone();
            y[d] += eps;
            let (fp, gp) = (wtau(&y), grad(&y));
            y[d] -= 2.0 * eps;
            let (fm, gm) = (wtau(&y), grad(&y));
            let fd = (fp - fm) / (2.0 * eps);
            assert!(
                (g0[d] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "grad {d}: {} vs {fd}",
                g0[d]
            );
            for k in 0..ny {
                let fd = (gp[k] - gm[k]) / (2.0 * eps);
                let h = hess[k * ny + d];
                assert!(
                    (h - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                    "({k}, {d}): {h} vs fd {fd}"
                );
            }
        }
    }
}

/// The disc problem against a brute-force search over the disc (polar grid, then a finer one
/// around the best point), for random positive definite matrices and both zones.
#[test]
fn disc_minimizer_is_the_constrained_minimum() {
    let mut seed = 7_u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut rims = 0;
    for _ in 0..40 {
        let (p, q, r) = (rnd(), rnd(), rnd());
        let a = [
            [1.0 + p * p + 0.5 * q.abs(), 0.5 * q],
            [0.5 * q, 0.2 + r * r + 0.5 * q.abs()],
        ];
        let b = [3.0 * rnd(), 3.0 * rnd()];
        let radius = 0.5 + rnd().abs();
        let obj = |f: [f64; 2]| {
            0.5 * (a[0][0] * f[0] * f[0] + 2.0 * a[0][1] * f[0] * f[1] + a[1][1] * f[1] * f[1])
                + b[0] * f[0]
                + b[1] * f[1]
        };
        let got = disc_minimizer(a, b, radius);
        assert!(got[0].hypot(got[1]) <= radius * (1.0 + 1e-14));
        let (mut best, mut at) = (f64::INFINITY, [0.0; 2]);
        let (mut c, mut span) = ([0.0; 2], radius);
        for _ in 0..6 {
            for i in 0..=60 {
                for j in 0..=60 {
                    let f = [
                        c[0] + span * (i as f64 / 30.0 - 1.0),
                        c[1] + span * (j as f64 / 30.0 - 1.0),
                    ];
                    let nrm = f[0].hypot(f[1]);
                    let f = if nrm > radius {
                        [f[0] * radius / nrm, f[1] * radius / nrm]
                    } else {
                        f
                    };
                    if obj(f) < best {
                        best = obj(f);
                        at = f;
                    }
                }
            }
            c = at;
            span /= 10.0;
        }
        assert!(
            obj(got) <= best + 1e-10,
            "{} vs brute force {best}",
            obj(got)
        );
        if got[0].hypot(got[1]) > radius * (1.0 - 1e-12) {
            rims += 1;
        }
    }
    assert!(
        rims > 5 && rims < 35,
        "both zones exercised: {rims} of 40 on the rim"
    );
    // A zero radius is no force.
    assert_eq!(
        disc_minimizer([[1.0, 0.0], [0.0, 1.0]], [1.0, 1.0], 0.0),
        [0.0; 2]
    );
}

/// A bad time step, or an infinite friction, is refused.
#[test]
fn bad_time_step_is_refused() {
    let mut p = BallParams::default();
    p.contact.friction = f64::INFINITY;
    assert_eq!(Ball::new(p).unwrap_err(), BallError::Contact);
    for h in [0.0, -0.02, f64::NAN, f64::INFINITY] {
        let e = Ball::new(BallParams {
            law: ContactLaw::Rigid { time_step: h },
            ..BallParams::default()
        })
        .unwrap_err();
        assert!(matches!(e, BallError::TimeStep(_)), "{e}");
    }
}
