//! The reality gap of the paper's ball and swimmer: the same controls, open loop from the same
//! start, in the trainer's forward model (`trainer::model::{Ball, Swimmer}`, `rollout::step`)
//! and in rapier (`sim_node::{ball, swimmer}`), and how far their coordinates drift apart.
//!
//! As in `sim_fidelity.rs`:
//! - *physics check*: the trainer stepped at rapier's step. Where both integrate the same
//!   dynamics with first-order methods (the swimmer with its drag; the ball in free flight, which
//!   checks the 5-coordinate multibody and its actuation), the difference must fall about
//!   fourfold from 1 ms to 0.25 ms;
//! - *reality gap*: the trainer at its own h = 20 ms against rapier at 1 ms, printed and bounded.
//!   For the ball on the ground the contact laws differ (the trainer's soft contact, rapier's
//!   rigid contact), so there is only the gap, at 1 ms and at 20 ms.
//!
//! `cargo test -p tests --test ball_swimmer_fidelity -- --nocapture` prints the divergences.

use sim_node::ball::{BallSpec, RapierBall};
use sim_node::swimmer::{DragLaw, RapierSwimmer, SwimmerSpec};
use trainer::model::{Ball, BallParams, Model, Swimmer, SwimmerParams};
use trainer::rollout;

const CONTROL_H: f64 = 0.02;

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn rapier_swimmer(s: &Swimmer, dt: f64) -> RapierSwimmer {
    let d = &s.drag;
    RapierSwimmer::new(
        SwimmerSpec {
            link_length: s.params.link_length,
            link_diameter: s.params.link_diameter,
            current: s.params.current,
            drag: DragLaw {
                density: d.density,
                normal_coefficient: d.normal_coefficient,
                axial_coefficient: d.axial_coefficient,
                segments: d.segments,
                smoothing_speed: d.smoothing_speed,
            },
        },
        dt,
    )
    .expect("the swimmer builds in rapier")
}

/// Smooth joint torques (N·m), held for 20 ms: a travelling wave of 0.15 N·m at 1 Hz.
fn swimmer_torque(k: usize) -> [f64; 2] {
    let w = 2.0 * std::f64::consts::PI * k as f64 * CONTROL_H;
    [0.15 * w.sin(), -0.15 * (w - 1.2).sin()]
}

/// Max coordinate difference (m or rad) over 2 s between rapier at `dt` and the trainer at
/// `dt` (first) and at 20 ms (second).
fn swimmer_divergence(dt: f64) -> (f64, f64) {
    let s = Swimmer::new(SwimmerParams::default());
    let mut r = rapier_swimmer(&s, dt);
    let q0 = vec![0.1, -0.05, 0.3, 0.4, -0.3];
    let v0 = vec![0.0; 5];
    r.set_state(&q0, &v0).unwrap();
    assert!(max_abs_diff(&r.positions(), &q0) < 1e-12);
    let substeps = (CONTROL_H / dt).round() as usize;
    let (mut qf, mut vf) = (q0.clone(), v0.clone());
    let (mut qc, mut vc) = (q0.clone(), v0.clone());
    let (mut fine, mut coarse) = (0.0_f64, 0.0_f64);
    for k in 0..100 {
        let [a, b] = swimmer_torque(k);
        let u = [0.0, 0.0, 0.0, a, b];
        r.set_torques(a, b);
        for _ in 0..substeps {
            r.step();
            (qf, vf) = rollout::step(&s, dt, &qf, &vf, &u).unwrap();
        }
        (qc, vc) = rollout::step(&s, CONTROL_H, &qc, &vc, &u).unwrap();
        let q = r.positions();
        fine = fine.max(max_abs_diff(&q, &qf));
        coarse = coarse.max(max_abs_diff(&q, &qc));
    }
    let travelled = max_abs_diff(&qf[..2], &q0[..2]);
    println!("swimmer at {dt} s: moved {travelled:.3} m; final q {qf:?}");
    (fine, coarse)
}

#[test]
fn swimmer_in_rapier_matches_the_trainer() {
    let (f1, c1) = swimmer_divergence(1e-3);
    let (f4, _) = swimmer_divergence(2.5e-4);
    println!(
        "swimmer, max coordinate divergence over 2 s: same step 1 ms {f1:.2e}, 0.25 ms {f4:.2e}; \
         reality gap (rapier 1 ms vs trainer 20 ms) {c1:.2e}"
    );
    assert!(f1 < 5e-3, "same-step divergence {f1}");
    assert!(
        f4 < 0.35 * f1,
        "divergence {f1} at 1 ms only fell to {f4} at 0.25 ms: not the same physics"
    );
    assert!(c1 < 0.05, "reality gap {c1}");
}

fn ball_spec(b: &Ball, ground: bool) -> BallSpec {
    BallSpec {
        radius: b.params.radius,
        mass: b.params.mass,
        friction: b.contact.friction,
        gravity: b.params.gravity,
        ground,
    }
}

/// Turn and spin torques (N·m), held for 20 ms: roll forward, turn left, brake.
fn ball_torque(k: usize) -> [f64; 2] {
    let t = k as f64 * CONTROL_H;
    let turn = if t < 0.6 {
        0.004
    } else if t < 1.2 {
        -0.004
    } else {
        0.0
    };
    let spin = if t < 1.0 { 0.2 } else { -0.1 };
    [turn, spin]
}

/// Max coordinate difference over 2 s between rapier at `dt` and the trainer at `dt` and at
/// 20 ms, from `q0` at rest; `ground: false` is free flight.
fn ball_divergence(dt: f64, ground: bool) -> (f64, f64, Vec<f64>, Vec<f64>) {
    let b = Ball::new(BallParams::default()).unwrap();
    let mut r = RapierBall::new(&ball_spec(&b, ground), dt).expect("the ball builds in rapier");
    let z0 = if ground { b.rest_height() } else { 50.0 };
    let q0 = vec![0.2, -0.1, z0, 0.4, 0.0];
    let v0 = vec![0.0; 5];
    // rapier's rigid contact rests at zero depth, the trainer's soft one 1.4 mm deep.
    let rz = if ground { b.params.radius } else { z0 };
    r.set_state(&[q0[0], q0[1], rz, q0[3], q0[4]], &v0).unwrap();
    let substeps = (CONTROL_H / dt).round() as usize;
    let (mut qf, mut vf) = (q0.clone(), v0.clone());
    let (mut qc, mut vc) = (q0.clone(), v0.clone());
    let (mut fine, mut coarse) = (0.0_f64, 0.0_f64);
    // On the ground, compare x, y and the angles; the height differs by the rest depth.
    let compared: Vec<usize> = if ground {
        vec![0, 1, 3, 4]
    } else {
        vec![0, 1, 2, 3, 4]
    };
    let pick = |q: &[f64]| -> Vec<f64> { compared.iter().map(|&i| q[i]).collect() };
    for k in 0..100 {
        let [turn, spin] = ball_torque(k);
        let u = [0.0, 0.0, 0.0, turn, spin];
        r.set_torques(turn, spin);
        for _ in 0..substeps {
            r.step();
            (qf, vf) = rollout::step(&b, dt, &qf, &vf, &u).unwrap();
        }
        (qc, vc) = rollout::step(&b, CONTROL_H, &qc, &vc, &u).unwrap();
        let q = r.positions();
        fine = fine.max(max_abs_diff(&pick(&q), &pick(&qf)));
        coarse = coarse.max(max_abs_diff(&pick(&q), &pick(&qc)));
    }
    (fine, coarse, r.positions(), qf)
}

#[test]
fn ball_in_free_flight_matches_the_trainer() {
    let (f1, c1, _, _) = ball_divergence(1e-3, false);
    let (f4, _, _, _) = ball_divergence(2.5e-4, false);
    println!(
        "ball in free flight, max coordinate divergence over 2 s: same step 1 ms {f1:.2e}, \
         0.25 ms {f4:.2e}; trainer at 20 ms {c1:.2e}"
    );
    assert!(f1 < 5e-3, "same-step divergence {f1}");
    assert!(
        f4 < 0.35 * f1,
        "divergence {f1} at 1 ms only fell to {f4} at 0.25 ms: not the same physics"
    );
}

#[test]
fn ball_on_the_ground_matches_the_trainer() {
    let (f1, c1, qr, qt) = ball_divergence(1e-3, true);
    println!(
        "ball on the ground, max divergence of x, y, heading, spin over 2 s: trainer at 1 ms \
         {f1:.2e}, at 20 ms {c1:.2e} (m or rad); final rapier {qr:?}, trainer {qt:?}"
    );
    // It has rolled about a metre and turned: the comparison is not trivial.
    assert!(max_abs_diff(&qt[..2], &[0.2, -0.1]) > 0.3, "{qt:?}");
    assert!(f1 < 0.05 && c1 < 0.05, "gap {f1}, {c1}");
}
