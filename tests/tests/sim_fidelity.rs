//! The "reality gap": the same torque sequence, applied open loop from the same start to the
//! trainer's forward model and to the rapier robot, and how far their joint angles drift apart.
//!
//! Two comparisons:
//! - *physics check*: the trainer's model stepped at rapier's step. Both integrate the same
//!   rigid-body dynamics with first-order methods, so their difference must shrink in proportion
//!   to the step: at 1 ms and at 0.25 ms it must fall about fourfold. A wrong axis, frame,
//!   inertia rotation, damping or actuation would leave a gap that does not shrink.
//! - *reality gap*: the trainer's model at its own h = 20 ms (what the optimizer and the policy
//!   were trained with) against rapier at 1 ms, the figure the closing note reports.
//!
//! Both run on the shipped descriptions and on `tests/data/arm_rotated.urdf`, the arm re-described
//! with rotated link frames (non-zero joint and inertial `rpy`, non-principal axes, inertia
//! tensors with products of inertia): rapier's frames must handle rotations as the trainer does.
//!
//! `cargo test -p tests --test sim_fidelity -- --nocapture` prints the divergences.

use msgs::robot::RobotDescription;
use msgs::robots;
use msgs::task_file::TaskSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim_node::robot::{Robot, RobotOptions};
use trainer::model::Model;
use trainer::rollout;
use trainer::task::{Task, TaskKind};

const CONTROL_H: f64 = 0.02;
const SIM_DT: f64 = 0.001;
/// A four times finer step for the convergence check.
const FINE_DT: f64 = 0.00025;

/// Smooth torques of a few N·m per joint, different frequency and phase on each, held for 20 ms.
fn torque(t_step: usize, joint: usize, amplitude: f64) -> f64 {
    let t = t_step as f64 * CONTROL_H;
    let f = 0.7 + 0.45 * joint as f64;
    amplitude * (2.0 * std::f64::consts::PI * f * t + 0.9 * joint as f64).sin()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

struct Divergence {
    /// (time, max joint-angle difference) against the trainer at 1 ms and at 20 ms.
    fine: Vec<(f64, f64)>,
    coarse: Vec<(f64, f64)>,
}

fn compare(
    task: &Task,
    desc: &RobotDescription,
    q0: &[f64],
    amplitude: f64,
    seconds: f64,
    sim_dt: f64,
    hold: bool,
) -> Divergence {
    let model = &task.model;
    let n = model.dof();
    let options = RobotOptions {
        limits: false,
        ..RobotOptions::default()
    };
    let mut robot =
        Robot::from_description(desc, sim_dt, &options).expect("URDF loads into rapier");
    assert_eq!(robot.joint_names(), model.joint_names());
    robot.set_state(q0, &vec![0.0; n]).unwrap();
    let diff = max_abs_diff(&robot.positions(), q0);
    assert!(diff < 1e-12, "set_state put the robot {diff} rad off");

    let substeps = (CONTROL_H / sim_dt).round() as usize;
    let (mut qf, mut vf) = (q0.to_vec(), vec![0.0; n]);
    let (mut qc, mut vc) = (q0.to_vec(), vec![0.0; n]);
    let mut out = Divergence {
        fine: vec![],
        coarse: vec![],
    };
    let steps = (seconds / CONTROL_H).round() as usize;
    for k in 0..steps {
        let mut u: Vec<f64> = (0..n).map(|j| torque(k, j, amplitude)).collect();
        if hold {
            // Plus the gravity torques at the (fine) trainer's pose, the same numbers for both
            // models: a heavy arm would otherwise fall away in the first half second.
            let mut g = vec![0.0; n];
            model.inverse_dynamics(&qf, &vec![0.0; n], &vec![0.0; n], &mut g);
            for (x, gj) in u.iter_mut().zip(&g) {
                *x += gj;
            }
        }
        robot.set_torques(&u).unwrap();
        for _ in 0..substeps {
            robot.step();
            (qf, vf) = rollout::step(model, sim_dt, &qf, &vf, &u).expect("regular mass matrix");
        }
        // The trainer's model at 20 ms may blow up where the robot is stiff (the Panda's light
        // wrist): from then on the reality gap is infinite.
        match rollout::step(model, CONTROL_H, &qc, &vc, &u) {
            Some(x) if x.0.iter().all(|v| v.is_finite()) => (qc, vc) = x,
            _ => qc = vec![f64::INFINITY; n],
        }
        let t = (k + 1) as f64 * CONTROL_H;
        let q = robot.positions();
        out.fine.push((t, max_abs_diff(&q, &qf)));
        out.coarse.push((t, max_abs_diff(&q, &qc)));
    }
    // The tool point agrees too (same kinematics).
    let p_sim = robot.point(task.task_link(), [0.0; 3]).unwrap();
    let p_model = model.task_point(&robot.positions());
    let dp = max_abs_diff(&p_sim, &p_model);
    assert!(
        dp < 1e-9,
        "task point differs by {dp} m at the same joint angles"
    );
    out
}

fn at(series: &[(f64, f64)], t: f64) -> f64 {
    series
        .iter()
        .find(|(s, _)| (s - t).abs() < 1e-9)
        .map(|(_, d)| *d)
        .expect("time in series")
}

/// Runs both comparisons, prints them, checks first-order convergence and bounds the gap.
fn check(name: &str, task: &Task, xml: &str, q0: &[f64], amplitude: f64, gap: (f64, f64)) {
    let desc = RobotDescription::from_urdf(xml).unwrap();
    check_desc(name, task, &desc, q0, amplitude, gap);
}

/// [`check`] on a description (a task file's, locked joints applied).
fn check_desc(
    name: &str,
    task: &Task,
    desc: &RobotDescription,
    q0: &[f64],
    amplitude: f64,
    gap: (f64, f64),
) {
    let hold = task.model.dof() > 5;
    let d = compare(task, desc, q0, amplitude, 2.0, SIM_DT, hold);
    let fine = compare(task, desc, q0, amplitude, 2.0, FINE_DT, hold);
    let (f05, f2) = (at(&d.fine, 0.5), at(&d.fine, 2.0));
    let (g05, g2) = (at(&fine.fine, 0.5), at(&fine.fine, 2.0));
    let (c05, c2) = (at(&d.coarse, 0.5), at(&d.coarse, 2.0));
    println!(
        "{name}: max joint-angle divergence after 0.5 s / 2 s. Same step, 1 ms: {f05:.2e} / \
         {f2:.2e} rad; 0.25 ms: {g05:.2e} / {g2:.2e} rad. Reality gap, rapier at 1 ms vs the \
         trainer at h = 20 ms: {c05:.2e} / {c2:.2e} rad"
    );
    assert!(
        f05 < 5e-3 && f2 < 5e-3,
        "{name}: same-step divergence {f05}, {f2}"
    );
    for (coarse, finer) in [(f05, g05), (f2, g2)] {
        assert!(
            finer < 0.35 * coarse,
            "{name}: divergence {coarse} at 1 ms only fell to {finer} at 0.25 ms: not the same physics"
        );
    }
    assert!(
        c05 < gap.0 && c2 < gap.1,
        "{name}: reality gap {c05}, {c2} above {gap:?}"
    );
}

/// The physics check of [`check`] only (the same step, first-order convergence), over 0.5 s:
/// for robots whose coarse 20 ms model is not a usable reference (it blows up on the Panda) and
/// whose motion becomes chaotic later (the Panda diverges by 0.7 rad by 2 s at either step).
fn check_physics(
    name: &str,
    task: &Task,
    desc: &RobotDescription,
    q0: &[f64],
    amplitude: f64,
    ratio: f64,
) {
    let hold = task.model.dof() > 5;
    let d = compare(task, desc, q0, amplitude, 0.5, SIM_DT, hold);
    let fine = compare(task, desc, q0, amplitude, 0.5, FINE_DT, hold);
    let (f05, f2) = (at(&d.fine, 0.3), at(&d.fine, 0.5));
    let (g05, g2) = (at(&fine.fine, 0.3), at(&fine.fine, 0.5));
    let (c05, c2) = (at(&d.coarse, 0.3), at(&d.coarse, 0.5));
    println!(
        "{name}: max joint-angle divergence after 0.3 s / 0.5 s. Same step, 1 ms: {f05:.2e} / \
         {f2:.2e} rad; 0.25 ms: {g05:.2e} / {g2:.2e} rad. Reality gap, rapier at 1 ms vs the \
         trainer at h = 20 ms: {c05:.2e} / {c2:.2e} rad"
    );
    assert!(
        f05 < 5e-3 && f2 < 5e-3,
        "{name}: same-step divergence {f05}, {f2}"
    );
    for (coarse, finer) in [(f05, g05), (f2, g2)] {
        assert!(
            finer < ratio * coarse,
            "{name}: divergence {coarse} at 1 ms only fell to {finer} at 0.25 ms: not the same physics"
        );
    }
}

#[test]
fn arm_open_loop_matches_the_trainer_model() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let q0: Vec<f64> = robots::ARM_POSE_RANGES
        .iter()
        .map(|(lo, hi)| 0.5 * (lo + hi))
        .collect();
    check("arm", &task, robots::ARM_URDF, &q0, 3.0, (0.03, 0.05));
}

#[test]
fn nlink_open_loop_matches_the_trainer_model() {
    for links in [2, 5] {
        let task = Task::new(TaskKind::Nlink { links }).unwrap();
        let xml = robots::nlink_urdf_text(links);
        let q0: Vec<f64> = (0..links).map(|i| 0.3 - 0.1 * i as f64).collect();
        check(&format!("nlink{links}"), &task, &xml, &q0, 0.3, (0.05, 0.1));
    }
}

/// A task file's robot with a locked joint: the arm with its elbow locked at 1.0 rad, the
/// trainer's chain (elbow a fixed joint) against rapier's (a fixed multibody joint).
#[test]
fn locked_joint_open_loop_matches_the_trainer_model() {
    let tasks = concat!(env!("CARGO_MANIFEST_DIR"), "/../tasks");
    let text = std::fs::read_to_string(format!("{tasks}/arm.toml"))
        .unwrap()
        .replace(
            "actuated = [\"shoulder_flexion\", \"shoulder_abduction\", \"shoulder_rotation\", \"elbow_flexion\"]",
            "locked.elbow_flexion = 1.0",
        )
        .replace("ranges.elbow_flexion = [0.2, 1.8]\n", "");
    let spec = TaskSpec::parse(&text, "arm_locked.toml", "arm_locked", |_| {
        Ok(robots::ARM_URDF.to_string())
    })
    .unwrap();
    let task = Task::from_spec(&spec).unwrap();
    assert_eq!(task.model.dof(), 3);
    check_desc(
        "arm, elbow locked",
        &task,
        &spec.robot,
        &spec.initial_pose,
        3.0,
        (0.03, 0.05),
    );
}

/// The shipped real robots: rapier against the trainer under the same torques, from the
/// task's start pose (the Panda with its fingers locked), with the trainer's gravity torques
/// added to the test torques (the same numbers for both models).
#[test]
fn panda_and_ur5_open_loop_match_the_trainer_model() {
    // The divergence must shrink with the step: fourfold (0.35) on the UR5; on the Panda it
    // fell 2.1× by 0.3 s and 3.0× by 0.5 s (measured; its light, barely damped wrist), so 0.6
    // there. A wrong frame, inertia or actuation leaves a gap that does not shrink at all.
    for (name, ratio) in [("ur5", 0.35), ("panda", 0.6)] {
        let spec = TaskSpec::shipped(name).unwrap().unwrap();
        let task = Task::from_spec(&spec).unwrap();
        check_physics(name, &task, &spec.robot, &spec.initial_pose, 0.2, ratio);
    }
}

/// The arm re-described with rotated frames (see `tests/data/arm_rotated.py`).
const ROTATED: &str = include_str!("../data/arm_rotated.urdf");

fn mid_pose() -> Vec<f64> {
    robots::ARM_POSE_RANGES
        .iter()
        .map(|(lo, hi)| 0.5 * (lo + hi))
        .collect()
}

#[test]
fn rotated_arm_open_loop_matches_the_trainer_model() {
    // The trainer's model of the rotated file against rapier's, with the arm's bounds.
    let task = Task::with_urdf(TaskKind::Arm, ROTATED).unwrap();
    check(
        "arm_rotated",
        &task,
        ROTATED,
        &mid_pose(),
        3.0,
        (0.03, 0.05),
    );
}

#[test]
fn rotated_arm_in_rapier_is_the_arm_in_rapier() {
    // rapier on the two descriptions, under the same torques from the same state: the same
    // joint trajectory, up to the round-off of the re-expressed numbers; and at random joint
    // values rapier's hand point is the trainer's and the policy file chain's.
    let arm = Task::new(TaskKind::Arm).unwrap();
    let options = RobotOptions {
        limits: false,
        ..RobotOptions::default()
    };
    let mut a = Robot::from_urdf(robots::ARM_URDF, SIM_DT, &options).unwrap();
    let mut r = Robot::from_urdf(ROTATED, SIM_DT, &options).unwrap();
    assert_eq!(a.joint_names(), r.joint_names());
    let chain =
        trainer::policy::model_chain(&Task::with_urdf(TaskKind::Arm, ROTATED).unwrap().model)
            .expect("the arm has a chain");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut jac = vec![[0.0; 3]; 4];
    for _ in 0..100 {
        let q: Vec<f64> = arm
            .model
            .position_limits()
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect();
        let v: Vec<f64> = (0..4).map(|_| rng.random_range(-3.0..3.0)).collect();
        r.set_state(&q, &v).unwrap();
        let p_sim = r.point(robots::ARM_TASK_LINK, [0.0; 3]).unwrap();
        let p_trainer = arm.model.task_point(&q);
        let p_chain = chain.point_and_jacobian(&q, &mut jac);
        assert!(
            max_abs_diff(&p_sim, &p_trainer) < 1e-12 && max_abs_diff(&p_chain, &p_trainer) < 1e-12,
            "q {q:?}: rapier {p_sim:?}, chain {p_chain:?}, trainer {p_trainer:?}"
        );
    }
    let q0 = mid_pose();
    a.set_state(&q0, &[0.0; 4]).unwrap();
    r.set_state(&q0, &[0.0; 4]).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..100 {
        let u: Vec<f64> = (0..4).map(|j| torque(k, j, 3.0)).collect();
        a.set_torques(&u).unwrap();
        r.set_torques(&u).unwrap();
        for _ in 0..20 {
            a.step();
            r.step();
        }
        worst = worst
            .max(max_abs_diff(&a.positions(), &r.positions()))
            .max(1e-3 * max_abs_diff(&a.velocities(), &r.velocities()));
    }
    println!("rapier, arm against rotated arm over 2 s: worst joint difference {worst:.2e} rad");
    assert!(
        worst < 1e-8,
        "rapier on the rotated arm drifted {worst} rad from the arm"
    );
}

/// The joint stops of the trainer's evaluation step (`rollout::step_saturated`, what `trainer
/// eval` and the closed-loop rounds roll out in) against rapier's joint limits: the arm's elbow
/// driven into its lower stop (0 rad) for a second, then pulled off it, under the same torques
/// (the trainer's holding torques plus the test torques) at the same 1 ms step. Without the stops
/// the trainer's elbow hyperextends; with them both elbows rest on the stop and leave it
/// together.
#[test]
fn a_joint_driven_into_its_stop_stops_where_rapier_stops_it() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let model = &task.model;
    let n = model.dof();
    let mut robot = Robot::from_urdf(robots::ARM_URDF, SIM_DT, &RobotOptions::default()).unwrap();
    let mut q0 = mid_pose();
    q0[3] = 0.3;
    robot.set_state(&q0, &[0.0; 4]).unwrap();
    let bounds = model.position_limits().to_vec();
    let free = vec![(f64::NEG_INFINITY, f64::INFINITY); n];
    let vmax = vec![f64::INFINITY; n];
    let (mut q, mut v) = (q0.clone(), vec![0.0; n]);
    let (mut qf, mut vf) = (q0.clone(), vec![0.0; n]);
    let (mut worst, mut lowest_free, mut at_stop) = (0.0f64, f64::INFINITY, (0.0, 0.0));
    let steps = (1.5 / SIM_DT).round() as usize;
    for k in 0..steps {
        let t = k as f64 * SIM_DT;
        let mut u = vec![0.0; n];
        model.inverse_dynamics(&q, &vec![0.0; n], &vec![0.0; n], &mut u);
        u[3] += if t < 1.0 { -3.0 } else { 3.0 };
        robot.set_torques(&u).unwrap();
        robot.step();
        (q, v) = rollout::step_saturated(model, SIM_DT, &q, &v, &u, &vmax, &bounds).unwrap();
        (qf, vf) = rollout::step_saturated(model, SIM_DT, &qf, &vf, &u, &vmax, &free).unwrap();
        lowest_free = lowest_free.min(qf[3]);
        let p = robot.positions();
        worst = worst.max(max_abs_diff(&p, &q));
        if k + 1 == (1.0 / SIM_DT).round() as usize {
            at_stop = (p[3], q[3]);
        }
    }
    let p = robot.positions();
    println!(
        "elbow into its stop: rapier {:.4} rad, trainer {:.4} rad after 1 s (without stops the \
         trainer reaches {lowest_free:.2}); after 0.5 s pulled off: rapier {:.4}, trainer {:.4}; \
         worst joint-angle difference {worst:.2e} rad",
        at_stop.0, at_stop.1, p[3], q[3]
    );
    assert!(
        lowest_free < -0.3,
        "the test torque must drive the elbow well past its stop"
    );
    assert_eq!(at_stop.1, 0.0, "the trainer's elbow rests on its stop");
    assert!(
        at_stop.0.abs() < 5e-3,
        "rapier's elbow at {} rad",
        at_stop.0
    );
    assert!(p[3] > 0.1 && q[3] > 0.1, "both elbows leave the stop");
    assert!(worst < 5e-3, "rapier and the trainer differ by {worst} rad");
}
