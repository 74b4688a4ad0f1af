use super::*;
use crate::model::forward_mode_vjp;
use crate::rollout;

/// The swimmer in the current's velocity alone (no body force): the drag-law tests.
fn drag_only() -> Swimmer {
    Swimmer::new(SwimmerParams {
        current_force: [0.0, 0.0],
        ..SwimmerParams::default()
    })
    .unwrap()
}

/// The default swimmer with a current force in both directions, so that the derivative tests
/// cover it whatever the default.
fn swimmer() -> Swimmer {
    Swimmer::new(SwimmerParams {
        current_force: [-0.1, 0.03],
        ..SwimmerParams::default()
    })
    .unwrap()
}

/// A generic state: bent joints, moving in every coordinate.
fn state() -> [Vec<f64>; 4] {
    [
        vec![0.3, -0.2, 0.7, 0.5, -0.8],
        vec![0.15, -0.05, 0.4, -1.1, 0.9],
        vec![0.6, 0.2, -1.3, 2.0, -0.7],
        vec![0.9, -0.4, 1.3, 0.6, -1.7],
    ]
}

fn id(s: &Swimmer, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; SWIMMER_DOF];
    s.inverse_dynamics(q, v, a, &mut tau);
    tau
}

/// A straight swimmer translating through the current: the generalized drag is the sum of the
/// twelve segment forces written out by hand, with no torque (the segments are symmetric).
#[test]
fn straight_swimmer_drag_matches_a_hand_calculation() {
    let s = drag_only();
    let (ft, fn_) = (s.drag.axial_factor(), s.drag.normal_factor());
    let vs2 = 1e-6_f64;
    // Along its axis at 0.2 m/s against a current of −0.1 m/s: u_t = 0.3 m/s on each segment.
    let q = [0.0, 0.0, 0.0, 0.0, 0.0];
    let d = s.generalized_drag(&q, &[0.2, 0.0, 0.0, 0.0, 0.0]);
    let want = -12.0 * ft * 0.3 * (0.09 + vs2).sqrt();
    assert!((d[0] - want).abs() < 1e-12, "{} vs {want}", d[0]);
    for (i, x) in d.iter().enumerate().skip(1) {
        assert!(x.abs() < 1e-12, "coordinate {i}: {x}");
    }
    // Sideways at 0.1 m/s (u = (0.1, 0.1)): normal part on y, axial part on x.
    let d = s.generalized_drag(&q, &[0.0, 0.1, 0.0, 0.0, 0.0]);
    let want_y = -12.0 * fn_ * 0.1 * (0.01 + vs2).sqrt();
    let want_x = -12.0 * ft * 0.1 * (0.01 + vs2).sqrt();
    assert!((d[1] - want_y).abs() < 1e-12, "{} vs {want_y}", d[1]);
    assert!((d[0] - want_x).abs() < 1e-12);
    assert!(d[2].abs() < 1e-12);
    // The joints feel the side force of their own link's four segments, at 0.0375 … 0.2625 m
    // from the joint (sum 0.6 m): front +x of its joint, rear −x.
    let f_seg = -fn_ * 0.1 * (0.01 + vs2).sqrt();
    assert!(
        (d[3] - 0.6 * f_seg).abs() < 1e-12,
        "{} vs {}",
        d[3],
        0.6 * f_seg
    );
    assert!(
        (d[4] + 0.6 * f_seg).abs() < 1e-12,
        "{} vs {}",
        d[4],
        -0.6 * f_seg
    );
    // Turning in place (θ̇ = 1 rad/s) in still water: each segment at distance r from the centre
    // moves at r across its link; torque −Σ n_f r |r|ₛ r.
    let still = Swimmer::new(SwimmerParams {
        current: [0.0, 0.0],
        current_force: [0.0, 0.0],
        ..SwimmerParams::default()
    })
    .unwrap();
    let d = still.generalized_drag(&q, &[0.0, 0.0, 1.0, 0.0, 0.0]);
    let torque: f64 = [
        -0.4125, -0.3375, -0.2625, -0.1875, -0.1125, -0.0375, 0.0375, 0.1125, 0.1875, 0.2625,
        0.3375, 0.4125,
    ]
    .iter()
    .map(|r: &f64| -fn_ * r * (r * r + vs2).sqrt() * r)
    .sum();
    assert!((d[2] - torque).abs() < 1e-12, "{} vs {torque}", d[2]);
    assert!(d[0].abs() < 1e-12 && d[1].abs() < 1e-12);
}

/// Forward dynamics then inverse dynamics give back the generalized forces.
/// The current's body force on a swimmer at rest in still water (no drag): the whole force on
/// the base, no torque about its centre (the segments are symmetric about it), and on each
/// joint the force across its link times the arm of its four segments' midpoints,
/// `0.0375 + 0.1125 + 0.1875 + 0.2625 = 0.6` m, over the twelve segments; turned by 90°, the
/// force along x makes the torques.
#[test]
fn the_current_force_is_spread_over_the_body() {
    let fc = [-0.3, 0.12];
    let s = Swimmer::new(SwimmerParams {
        current: [0.0, 0.0],
        current_force: fc,
        ..SwimmerParams::default()
    })
    .unwrap();
    let rest = [0.0; SWIMMER_DOF];
    let d = s.generalized_drag(&[0.2, -0.1, 0.0, 0.0, 0.0], &rest);
    let arm = 0.6 / 12.0;
    let want = [fc[0], fc[1], 0.0, arm * fc[1], -arm * fc[1]];
    for (i, (g, w)) in d.iter().zip(want).enumerate() {
        assert!((g - w).abs() < 1e-12, "coordinate {i}: {g} vs {w}");
    }
    let d = s.generalized_drag(&[0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0], &rest);
    let want = [fc[0], fc[1], 0.0, -arm * fc[0], arm * fc[0]];
    for (i, (g, w)) in d.iter().zip(want).enumerate() {
        assert!((g - w).abs() < 1e-12, "turned, coordinate {i}: {g} vs {w}");
    }
    // It is what the inverse dynamics must overcome to hold the swimmer still.
    let tau = id(&s, &[0.0; SWIMMER_DOF], &rest, &rest);
    assert!((tau[0] + fc[0]).abs() < 1e-12 && (tau[1] + fc[1]).abs() < 1e-12);
}

#[test]
fn inverse_of_forward_dynamics_is_identity() {
    let s = swimmer();
    let [q, v, _, _] = state();
    for tau in [
        vec![0.0; 5],
        vec![0.0, 0.0, 0.0, 1.5, -0.7],
        vec![0.3, -0.2, 0.1, -2.0, 2.0],
    ] {
        let a = s
            .forward_dynamics(&q, &v, &tau)
            .expect("mass matrix positive definite");
        let back = id(&s, &q, &v, &a);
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

/// The vector–Jacobian product (reverse Newton–Euler + dual drag) against forward-mode duals
/// through the generic inverse dynamics and against central finite differences.
#[test]
fn inverse_dynamics_derivatives_match_duals_and_finite_differences() {
    let s = swimmer();
    let [q, v, a, w] = state();
    let n = SWIMMER_DOF;
    let (mut tau, mut got) = (vec![0.0; n], vec![0.0; 3 * n]);
    s.inverse_dynamics_vjp(&q, &v, &a, &w, &mut tau, &mut got);
    let (mut tau2, mut duals) = (vec![0.0; n], vec![0.0; 3 * n]);
    forward_mode_vjp(&s, &q, &v, &a, &w, &mut tau2, &mut duals);
    let plain = id(&s, &q, &v, &a);
    let eps = 1e-6;
    for k in 0..3 * n {
        let mut y: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
        y[k] += eps;
        let tp = id(&s, &y[..n], &y[n..2 * n], &y[2 * n..]);
        y[k] -= 2.0 * eps;
        let tm = id(&s, &y[..n], &y[n..2 * n], &y[2 * n..]);
        let fd: f64 = (0..n).map(|i| w[i] * (tp[i] - tm[i]) / (2.0 * eps)).sum();
        assert!(
            (got[k] - duals[k]).abs() < 1e-10 * (1.0 + duals[k].abs()),
            "entry {k}"
        );
        assert!(
            (got[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "entry {k}: {} vs fd {fd}",
            got[k]
        );
    }
    for i in 0..n {
        assert!((tau[i] - plain[i]).abs() < 1e-12);
    }
    // The drag actually contributes to the velocity derivatives (the test is not the chain's).
    let mut rigid = vec![0.0; 3 * n];
    s.chain()
        .inverse_dynamics_vjp(&q, &v, &a, &w, &mut tau2, &mut rigid);
    assert!((n..2 * n).any(|k| (rigid[k] - got[k]).abs() > 1e-2));
}

/// The exact Hessian of `wᵀ ID` against central differences of the gradient.
#[test]
fn inverse_dynamics_hessian_matches_finite_differences() {
    let s = swimmer();
    let [q, v, a, w] = state();
    let n = SWIMMER_DOF;
    let ny = 3 * n;
    let mut hess = vec![0.0; ny * ny];
    s.inverse_dynamics_hessian(&q, &v, &a, &w, &mut hess);
    let grad = |y: &[f64]| {
        let (mut t, mut g) = (vec![0.0; n], vec![0.0; ny]);
        s.inverse_dynamics_vjp(&y[..n], &y[n..2 * n], &y[2 * n..], &w, &mut t, &mut g);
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
                (h - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "({k}, {d}): {h} vs fd {fd}"
            );
        }
    }
}

fn com_velocity(s: &Swimmer, h: f64, x0: &[f64], x1: &[f64]) -> [f64; 2] {
    let c0 = s.centre_of_mass(&x0[..5]);
    let c1 = s.centre_of_mass(&x1[..5]);
    [(c1[0] - c0[0]) / h, (c1[1] - c0[1]) / h]
}

/// With no torque, a swimmer at rest across the current is carried along with it: its centre
/// of mass accelerates along the current and approaches the current's speed from below.
#[test]
fn passive_swimmer_drifts_with_the_current() {
    let s = drag_only();
    let h = 0.02;
    let steps = 500;
    for q0 in [
        vec![0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0],
        vec![0.2, 0.1, 1.2, 0.6, -0.4],
    ] {
        let xs =
            rollout::open_loop(&s, h, &q0, &[0.0; 5], &vec![vec![0.0; 5]; steps]).expect("rollout");
        let mut last = 0.0;
        for t in 0..steps {
            let vel = com_velocity(&s, h, &xs[t], &xs[t + 1]);
            // Moving with the flow (−x), never faster than it, and speeding up.
            assert!(
                vel[0] <= 1e-12 && vel[0] >= -0.1 - 1e-9,
                "step {t}: {vel:?}"
            );
            assert!(
                vel[0] <= last + 1e-9,
                "step {t}: slowed down {} -> {}",
                last,
                vel[0]
            );
            last = vel[0];
        }
        let vel = com_velocity(&s, h, &xs[steps - 1], &xs[steps]);
        println!("passive swimmer from {q0:?}: centre-of-mass velocity after 10 s {vel:?} m/s (current −0.1)");
        assert!(vel[0] < -0.08, "{vel:?}");
        assert!(vel[1].abs() < 0.02, "{vel:?}");
    }
}

/// A PD controller tracking a travelling wave of the body's lateral displacement: the head
/// swings as `A sin(ωt)` (`φ_front = A sin(ωt)`), the tail as `A sin(ωt − tail_lag)` (the rear
/// link points backwards, so `φ_rear = −A sin(ωt − tail_lag)`). Returns the states and the
/// largest torque used.
fn pd_stroke(s: &Swimmer, amplitude: f64, tail_lag: f64, steps: usize) -> (Vec<Vec<f64>>, f64) {
    let h = 0.02;
    let omega = 2.0 * std::f64::consts::PI; // 1 Hz
    let (kp, kd) = (2.0, 0.05);
    let (mut q, mut v) = (vec![0.0; 5], vec![0.0; 5]);
    let mut xs = vec![[q.clone(), v.clone()].concat()];
    let mut umax = 0.0_f64;
    for t in 0..steps {
        let w = omega * t as f64 * h;
        let refs = [amplitude * w.sin(), -amplitude * (w - tail_lag).sin()];
        let rates = [
            amplitude * omega * w.cos(),
            -amplitude * omega * (w - tail_lag).cos(),
        ];
        let mut u = vec![0.0; 5];
        for j in 0..2 {
            u[3 + j] = kp * (refs[j] - q[3 + j]) + kd * (rates[j] - v[3 + j]);
            umax = umax.max(u[3 + j].abs());
        }
        let (q1, v1) = rollout::step(s, h, &q, &v, &u).expect("stroke step");
        q = q1;
        v = v1;
        xs.push([q.clone(), v.clone()].concat());
    }
    (xs, umax)
}

/// Mean centre-of-mass velocity over the last four periods of a [`pd_stroke`], along the mean
/// heading of the middle link (forward) and across it.
fn stroke_speed(s: &Swimmer, amplitude: f64, tail_lag: f64) -> ([f64; 2], f64) {
    let (steps, window, h) = (600, 200, 0.02);
    let (xs, umax) = pd_stroke(s, amplitude, tail_lag, steps);
    let c0 = s.centre_of_mass(&xs[steps - window][..5]);
    let c1 = s.centre_of_mass(&xs[steps][..5]);
    let th = (steps - window..steps).map(|t| xs[t][2]).sum::<f64>() / window as f64;
    let d = [
        (c1[0] - c0[0]) / (window as f64 * h),
        (c1[1] - c0[1]) / (window as f64 * h),
    ];
    let (sn, cs) = th.sin_cos();
    ([d[0] * cs + d[1] * sn, -d[0] * sn + d[1] * cs], umax)
}

/// Undulation propels: a wave travelling head to tail swims forward, the mirrored wave (tail
/// to head) backward at the same speed, a standing wave (head and tail in phase) nowhere; the
/// current (−0.1 m/s) takes its speed off the stroke.
#[test]
fn undulation_produces_net_forward_thrust() {
    let still = Swimmer::new(SwimmerParams {
        current: [0.0, 0.0],
        current_force: [0.0, 0.0],
        ..SwimmerParams::default()
    })
    .unwrap();
    let lag = std::f64::consts::FRAC_PI_2;
    let (fwd, umax) = stroke_speed(&still, 0.6, lag);
    let (back, _) = stroke_speed(&still, 0.6, -lag);
    let (standing, _) = stroke_speed(&still, 0.6, 0.0);
    let (in_current, _) = stroke_speed(&drag_only(), 0.6, lag);
    println!(
        "stroke ±0.6 rad at 1 Hz (peak torque {umax:.2} N·m), still water: head-to-tail wave \
         {fwd:?} m/s (forward, sideways), tail-to-head {back:?}, standing {standing:?}; \
         against the −0.1 m/s current: {in_current:?}"
    );
    assert!(fwd[0] > 0.1, "{fwd:?}");
    assert!(back[0] < -0.1, "{back:?}");
    assert!(
        (fwd[0] + back[0]).abs() < 0.05 * fwd[0],
        "{fwd:?} vs {back:?}"
    );
    assert!(standing[0].abs() < 0.1 * fwd[0], "{standing:?}");
    assert!(fwd[1].abs() < 0.1 * fwd[0], "{fwd:?}");
    // Drag is a function of the velocity relative to the water: the stroke's speed through
    // the water is about the same, so over ground it loses about the current's 0.1 m/s.
    let loss = fwd[0] - in_current[0];
    assert!((loss - 0.1).abs() < 0.02, "{fwd:?} vs {in_current:?}");
    assert!(umax <= SwimmerParams::default().joint_effort, "{umax}");
}

/// The shipped swimmer in still water (no current, no current force) with `k` drag segments
/// per link.
fn still_water(k: usize) -> Swimmer {
    let mut s = Swimmer::new(SwimmerParams {
        current: [0.0, 0.0],
        current_force: [0.0, 0.0],
        ..SwimmerParams::default()
    })
    .unwrap();
    s.drag.segments = k;
    s
}

/// The segment count resolves the drag of the turning links: the stroke's speed with the
/// shipped 4 segments per link is within 5 % of 16 segments (printed: 1, 2, 4, 8, 16).
#[test]
fn drag_segments_resolve_the_stroke() {
    let lag = std::f64::consts::FRAC_PI_2;
    let speed = |k: usize| stroke_speed(&still_water(k), 0.6, lag).0[0];
    let speeds: Vec<(usize, f64)> = [1, 2, 4, 8, 16].iter().map(|&k| (k, speed(k))).collect();
    println!("stroke speed by segments per link: {speeds:?}");
    let fine = speeds[4].1;
    assert!((speeds[2].1 - fine).abs() < 0.05 * fine, "{speeds:?}");
}

#[test]
fn bad_parameters_are_refused() {
    for p in [
        SwimmerParams {
            link_length: 0.0,
            ..SwimmerParams::default()
        },
        SwimmerParams {
            link_diameter: f64::NAN,
            ..SwimmerParams::default()
        },
        SwimmerParams {
            joint_effort: -1.0,
            ..SwimmerParams::default()
        },
        SwimmerParams {
            current: [f64::INFINITY, 0.0],
            ..SwimmerParams::default()
        },
        SwimmerParams {
            current_force: [0.0, f64::NAN],
            ..SwimmerParams::default()
        },
    ] {
        assert_eq!(Swimmer::new(p).unwrap_err(), SwimmerError::Invalid);
    }
}

/// The cost's drag measure `Σ_s ‖F_s‖²/ℓ_s` ([`Model::drag_forces`]) is an integral over the
/// body's length. A straight swimmer moving crosswise at `u` in still water measures exactly
/// `3L (½ρC_n d)² u² (u² + v_s²)`, whatever the number of segments. A turning, bending one
/// measures with 4 segments per link 5.9 % less than with 64: the midpoint rule on an
/// integrand quartic in a speed that grows along each turning link (bounded here by 10 %).
#[test]
fn the_cost_drag_measure_is_a_length_integral() {
    let measure = |s: &Swimmer, q: &[f64], v: &[f64]| {
        let mut f = vec![0.0; s.drag_force_count()];
        assert_eq!(f.len(), 6 * s.drag.segments);
        s.drag_forces(q, v, &mut f);
        f.iter().map(|x| x * x).sum::<f64>()
    };
    let u = 0.2;
    let p = SwimmerParams::default();
    let c = 0.5 * p.density * p.normal_coefficient * p.link_diameter;
    let want = 3.0 * p.link_length * c * c * u * u * (u * u + p.smoothing_speed.powi(2));
    for k in [1, 4, 64] {
        let got = measure(&still_water(k), &[0.0; 5], &[0.0, u, 0.0, 0.0, 0.0]);
        assert!(
            (got - want).abs() < 1e-12 * want,
            "{k} segments: {got} against {want}"
        );
    }
    let (q, v) = ([0.1, -0.2, 0.4, 0.9, -0.7], [0.05, 0.1, 0.6, -2.0, 1.5]);
    let coarse = measure(&still_water(4), &q, &v);
    let fine = measure(&still_water(64), &q, &v);
    println!("a bending stroke: {coarse:.5} with 4 segments per link, {fine:.5} with 64");
    assert!(
        (coarse - fine).abs() < 0.1 * fine,
        "{coarse} against {fine}"
    );
}
