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
use trainer::model::{Ball, BallParams, ContactLaw, Model, Swimmer, SwimmerParams};
use trainer::rollout;

const CONTROL_H: f64 = 0.02;

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn rapier_swimmer(s: &Swimmer, dt: f64, drag: bool) -> RapierSwimmer {
    let d = &s.drag;
    RapierSwimmer::new(
        SwimmerSpec {
            link_length: s.params.link_length,
            link_diameter: s.params.link_diameter,
            current: s.params.current,
            // The water's forces are what is compared: without drag, without the current's too.
            current_force: if drag {
                s.params.current_force
            } else {
                [0.0; 2]
            },
            drag: DragLaw {
                density: d.density,
                normal_coefficient: if drag { d.normal_coefficient } else { 0.0 },
                axial_coefficient: if drag { d.axial_coefficient } else { 0.0 },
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
fn swimmer_divergence(dt: f64, rapier_drag: bool) -> (f64, f64) {
    let s = Swimmer::new(SwimmerParams::default()).unwrap();
    let mut r = rapier_swimmer(&s, dt, rapier_drag);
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

/// sim_node's shipped swimmer (what `sim_node --task swimmer` simulates) is the trainer's, number
/// for number: both read `msgs::robots::SWIMMER`, and the fidelity runs below build rapier's from
/// the trainer's model.
#[test]
fn sim_nodes_shipped_swimmer_is_the_trainers() {
    let trainer = Swimmer::new(SwimmerParams::default()).unwrap();
    let d = &trainer.drag;
    let from_trainer = SwimmerSpec {
        link_length: trainer.params.link_length,
        link_diameter: trainer.params.link_diameter,
        current: trainer.params.current,
        current_force: trainer.params.current_force,
        drag: DragLaw {
            density: d.density,
            normal_coefficient: d.normal_coefficient,
            axial_coefficient: d.axial_coefficient,
            segments: d.segments,
            smoothing_speed: d.smoothing_speed,
        },
    };
    assert_eq!(SwimmerSpec::shipped(), from_trainer);
    assert_eq!(
        trainer.params.joint_effort,
        msgs::robots::SWIMMER.joint_effort
    );
    let names: Vec<&str> = trainer.joint_names().iter().map(String::as_str).collect();
    assert_eq!(names, msgs::robots::SWIMMER_JOINTS);
}

#[test]
fn swimmer_in_rapier_matches_the_trainer() {
    let (f1, c1) = swimmer_divergence(1e-3, true);
    let (f4, _) = swimmer_divergence(2.5e-4, true);
    // The negative control: rapier without the drag is far off (the drag is what is compared).
    let (dry, _) = swimmer_divergence(1e-3, false);
    println!("swimmer without drag in rapier: divergence {dry:.2e}");
    assert!(dry > 20.0 * f1, "{dry} vs {f1}");
    println!(
        "swimmer, max coordinate divergence over 2 s: same step 1 ms {f1:.2e}, 0.25 ms {f4:.2e}; \
         reality gap (rapier 1 ms vs trainer 20 ms) {c1:.2e}"
    );
    // Measured: 5.45e-3 at 1 ms, 1.36e-3 at 0.25 ms, 0.183 against the 20 ms trainer (the front
    // joint swings to 2.4 rad open loop; the current's force carries the swimmer back).
    assert!(f1 < 1e-2, "same-step divergence {f1}");
    assert!(
        f4 < 0.35 * f1,
        "divergence {f1} at 1 ms only fell to {f4} at 0.25 ms: not the same physics"
    );
    assert!(c1 < 0.3, "reality gap {c1}");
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

/// The largest difference of each coordinate over 2 s between rapier at `dt` and the trainer
/// at `dt` (first) and at 20 ms (second), from rest; `ground: false` is free flight. Also the
/// trainer's final state at `dt`.
fn ball_divergence(dt: f64, ground: bool) -> ([f64; 5], [f64; 5], Vec<f64>) {
    ball_divergence_with(dt, ground, ContactLaw::Soft)
}

/// [`ball_divergence`] with the trainer's ball on contact law `law`.
fn ball_divergence_with(dt: f64, ground: bool, law: ContactLaw) -> ([f64; 5], [f64; 5], Vec<f64>) {
    let b = Ball::new(BallParams {
        law,
        ..BallParams::default()
    })
    .unwrap();
    let mut r = RapierBall::new(&ball_spec(&b, ground), dt).expect("the ball builds in rapier");
    let z0 = if ground { b.rest_height() } else { 50.0 };
    let q0 = vec![0.2, -0.1, z0, 0.4, 0.0];
    let v0 = vec![0.0; 5];
    // rapier's rigid contact rests at (about) zero depth, the trainer's soft one 1.4 mm deep
    // (its rigid one at zero).
    let rz = if ground { b.params.radius } else { z0 };
    r.set_state(&[q0[0], q0[1], rz, q0[3], q0[4]], &v0).unwrap();
    let substeps = (CONTROL_H / dt).round() as usize;
    let (mut qf, mut vf) = (q0.clone(), v0.clone());
    let (mut qc, mut vc) = (q0.clone(), v0.clone());
    let (mut fine, mut coarse) = ([0.0_f64; 5], [0.0_f64; 5]);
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
        for i in 0..5 {
            fine[i] = fine[i].max((q[i] - qf[i]).abs());
            coarse[i] = coarse[i].max((q[i] - qc[i]).abs());
        }
    }
    (fine, coarse, qf)
}

fn largest(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(*v))
}

#[test]
fn ball_in_free_flight_matches_the_trainer() {
    let (f1, c1, _) = ball_divergence(1e-3, false);
    let (f4, _, _) = ball_divergence(2.5e-4, false);
    let (f1, f4) = (largest(&f1), largest(&f4));
    println!(
        "ball in free flight (falling 20 m, turning and spinning), max coordinate divergence \
         over 2 s: same step 1 ms {f1:.2e}, 0.25 ms {f4:.2e}; trainer at 20 ms {:.2e}",
        largest(&c1)
    );
    assert!(f1 < 0.03, "same-step divergence {f1}");
    assert!(
        f4 < 0.35 * f1,
        "divergence {f1} at 1 ms only fell to {f4} at 0.25 ms: not the same physics"
    );
}

/// Rolling about 1.9 m and turning on the ground: rapier's rigid contact against the trainer's
/// soft law. The height differs by the soft contact's rest depth (1.4 mm) and is not compared.
#[test]
fn ball_on_the_ground_matches_the_trainer() {
    let (f1, c1, qt) = ball_divergence(1e-3, true);
    println!(
        "ball on the ground, largest divergence over 2 s of (x, y, z, heading, spin), rapier at \
         1 ms against the trainer at 1 ms {f1:.5?}, at 20 ms {c1:.5?}; trainer ends at {qt:.3?}"
    );
    assert!(max_abs_diff(&qt[..2], &[0.2, -0.1]) > 1.0, "{qt:?}");
    assert!((qt[3] - 0.4).abs() > 0.3, "it turned: {qt:?}");
    // Measured at 1 ms / 20 ms: x, y 0.76 mm / 12 mm, heading 0.23 / 5.9 mrad, spin 3.3 mrad /
    // 0.135 rad (of 17.9 rad rolled).
    assert!(
        f1[0].max(f1[1]) < 3e-3 && c1[0].max(c1[1]) < 0.03,
        "position gap {f1:?} {c1:?}"
    );
    assert!(f1[3] < 2e-3 && c1[3] < 0.02, "heading gap {f1:?} {c1:?}");
    assert!(f1[4] < 0.02 && c1[4] < 0.3, "spin gap {f1:?} {c1:?}");
}

/// The same roll against the trainer's rigid law (the ball task's, decision 029), stepped at
/// the same 1 ms as rapier and at the task's 20 ms: both are rigid contacts with Coulomb
/// friction, so the height agrees too.
#[test]
fn rigid_ball_on_the_ground_matches_rapier() {
    // The forward step takes its length from the rollout; the law's own step is the inverse's.
    let law = ContactLaw::Rigid {
        time_step: CONTROL_H,
    };
    let (f1, c1, qt) = ball_divergence_with(1e-3, true, law);
    let (soft, _, _) = ball_divergence(1e-3, true);
    println!(
        "rigid ball on the ground, largest divergence over 2 s of (x, y, z, heading, spin), \
         rapier at 1 ms against the trainer's rigid law at 1 ms {f1:.6?}, at 20 ms {c1:.5?} \
         (the soft law at 1 ms: {soft:.5?}); trainer ends at {qt:.3?}"
    );
    assert!(max_abs_diff(&qt[..2], &[0.2, -0.1]) > 1.0, "{qt:?}");
    // Measured at 1 ms: x, y 0.59 / 0.61 mm (the soft law 0.41 / 0.76), height 0.07 mm (the
    // soft law's rest depth: 1.4 mm), heading 0.23 mrad, spin 5.5 mrad; at 20 ms x, y 12 mm,
    // spin 0.127 rad of 17.9.
    assert!(
        f1[2] < 2e-4 && f1[2] < 0.2 * soft[2],
        "height gap {f1:?}, soft {soft:?}"
    );
    assert!(
        f1[0].max(f1[1]) < 1e-3 && c1[0].max(c1[1]) < 0.03,
        "position gap {f1:?} {c1:?}"
    );
    assert!(f1[3] < 2e-3 && c1[3] < 0.02, "heading gap {f1:?} {c1:?}");
    assert!(f1[4] < 0.02 && c1[4] < 0.3, "spin gap {f1:?} {c1:?}");
}
