//! The policy file is loadable outside Rust: Python (`safetensors` + `numpy`, installed by
//! `.ci/run`) evaluates a trained arm policy from the file alone and must match the Rust
//! evaluator to 1e-12 on random states and targets, and put the hand (the kinematic chain the file
//! carries) where the Rust chain does, to 1e-12 m. Twice: for the shipped arm, whose chain is all
//! identity rotations and principal axes, and for a policy trained on
//! `tests/data/arm_rotated.urdf`, the same arm with rotated frames.
//!
//! Without those packages the test says so and passes locally; under CI (`CI` set) their absence
//! is a failure.

use std::process::Command;

use rand::{Rng, SeedableRng};
use trainer::task::{Task, TaskKind};
use trainer::train::{train, Method, TrainOptions};

fn python_ready() -> bool {
    Command::new("python3")
        .args(["-c", "import numpy, safetensors"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// Writes `cases` beside the policy `file` in `dir`, runs the Python checker on both and returns
/// its report (it must succeed).
fn python_report(
    dir: &std::path::Path,
    file: &std::path::Path,
    cases: &[serde_json::Value],
) -> serde_json::Value {
    let cases_file = dir.join("cases.json");
    std::fs::write(&cases_file, serde_json::to_string(cases).unwrap()).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/python/policy_check.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(file)
        .arg(&cases_file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("python: {stdout}");
    assert!(
        out.status.success(),
        "python disagrees: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap()
}

#[test]
fn python_evaluates_the_policy_file_like_rust() {
    check(&Task::new(TaskKind::Arm).unwrap(), "arm");
}

#[test]
fn python_evaluates_a_policy_for_the_rotated_arm_like_rust() {
    let xml = include_str!("../data/arm_rotated.urdf");
    let task = Task::with_urdf(TaskKind::Arm, xml).unwrap();
    let chain = trainer::policy::model_chain(&task.model).expect("the arm has a chain");
    let rotated = chain.joints.iter().all(|j| {
        (0..3)
            .any(|r| (0..3).any(|c| (j.rotation[r][c] - f64::from(u8::from(r == c))).abs() > 1e-3))
    });
    assert!(rotated, "the rotated arm's chain has an identity rotation");
    check(&task, "arm-rotated");
}

/// The task error in joint frames (`task_error_in`), on the rotated arm: in the base joint's
/// frame and in the frame after the third joint, with the base angle left out of the inputs.
#[test]
fn python_evaluates_the_task_error_in_joint_frames_like_rust() {
    use msgs::policy::Feature;
    let xml = include_str!("../data/arm_rotated.urdf");
    let mut task = Task::with_urdf(TaskKind::Arm, xml).unwrap();
    let names = trainer::model::Model::joint_names(&task.model).to_vec();
    task.features = vec![
        Feature::Positions(names[1..].to_vec()),
        Feature::JointVelocities,
        Feature::TaskErrorIn(names[0].clone()),
        Feature::TaskErrorIn(names[2].clone()),
    ];
    check(&task, "arm-frames");
}

/// The target's velocity as an input (`target_velocity`), trained on moving targets.
#[test]
fn python_evaluates_a_policy_that_reads_the_target_velocity_like_rust() {
    use msgs::policy::Feature;
    let mut task = Task::new(TaskKind::Arm).unwrap();
    task.target_motion.speed = 0.1;
    task.target_motion.fraction = 0.5;
    task.features.push(Feature::TargetVelocity);
    check(&task, "arm-moving");
}

/// Trains a small policy for `task`, writes it, and has Python evaluate it on 200 cases (each
/// with a target velocity, which a policy without the feature ignores).
fn check(task: &Task, tag: &str) {
    if !python_or_skip("python_evaluates_the_policy_file_like_rust") {
        return;
    }
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 4,
        seed: 5,
        hidden: vec![10, 10],
        alpha: 1.0,
        max_iterations: 30,
        closed_loop: Default::default(),
    };
    let (policy, _) = train(task, &opts).unwrap();
    let dir = std::env::temp_dir().join(format!("policy-python-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("arm.safetensors");
    policy.write(&file).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut ev = policy.evaluator();
    let chain = policy
        .meta()
        .chain
        .clone()
        .expect("an arm policy carries its chain");
    let mut jac = vec![[0.0; 3]; 4];
    let mut cases = Vec::new();
    for _ in 0..200 {
        let q: Vec<f64> = (0..4).map(|_| rng.random_range(-1.5..1.5)).collect();
        let v: Vec<f64> = (0..4).map(|_| rng.random_range(-3.0..3.0)).collect();
        let target = [
            rng.random_range(-0.6..0.6),
            rng.random_range(-0.6..0.6),
            rng.random_range(-0.6..0.2),
        ];
        let target_velocity = [
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
        ];
        ev.set_target_velocity(target_velocity);
        let mut u = vec![0.0; 4];
        ev.control(&q, &v, &target, &mut u).unwrap();
        // The hand as the Rust chain puts it (the chain's joints are the policy's, in order).
        let p = chain.point_and_jacobian(&q, &mut jac);
        let p_trainer = trainer::model::Model::task_point(&task.model, &q);
        assert!((0..3).all(|k| (p[k] - p_trainer[k]).abs() < 1e-12));
        cases.push(serde_json::json!({
            "q": q, "v": v, "target": target, "target_velocity": target_velocity, "u": u, "p": p
        }));
    }
    let report = python_report(&dir, &file, &cases);
    assert_eq!(report["cases"], 200);
    assert!(report["max_rel_error"].as_f64().unwrap() <= 1e-12);
    assert_eq!(report["points"], 200, "python compared the hand points");
    assert!(report["max_point_error"].as_f64().unwrap() <= 1e-12);
    std::fs::remove_dir_all(&dir).ok();
}

/// Whether Python can run the checker; without it, a test says it was skipped (and fails under
/// CI, where nothing may be skipped).
fn python_or_skip(test: &str) -> bool {
    if python_ready() {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "CI must install the Python packages numpy and safetensors"
    );
    println!("SKIPPED {test}: python3 with numpy and safetensors not found");
    false
}

/// A policy file for `task` with a seeded untrained network of `hidden` widths, a made-up input
/// normalization (`0.05·k`, `0.5 + 0.1·k` for input `k`) and the given output normalization,
/// written into a fresh directory; returns the policy, the directory and the file.
fn untrained_policy(
    task: &Task,
    hidden: &[usize],
    output_mean: Vec<f64>,
    output_std: Vec<f64>,
    tag: &str,
) -> (msgs::policy::Policy, std::path::PathBuf, std::path::PathBuf) {
    use msgs::policy::{Normalization, Provenance};
    use trainer::policy::{build_policy, feature_map};
    use trainer::regression::Architecture;
    let fmap = feature_map(task);
    let arch = Architecture::new(fmap.width(), hidden, output_mean.len());
    let params = arch.initial_parameters(3);
    let w = fmap.width();
    let norm = Normalization {
        input_mean: (0..w).map(|k| 0.05 * k as f64).collect(),
        input_std: (0..w).map(|k| 0.5 + 0.1 * k as f64).collect(),
        output_mean,
        output_std,
    };
    let provenance = Provenance {
        method: "none".into(),
        hyperparameters: serde_json::Value::Null,
        trials: 0,
        samples: 0,
        seed: 3,
        results: serde_json::Value::Null,
    };
    let policy = build_policy(task, &arch, &params, norm, provenance).unwrap();
    let dir = std::env::temp_dir().join(format!("policy-python-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{tag}.safetensors"));
    policy.write(&file).unwrap();
    (policy, dir, file)
}

/// The swimmer's policy file: its features name joints (`sin_cos` of the heading, `positions`
/// of the two joints), it has no kinematic chain, and it commands two of its five coordinates.
/// A network with seeded initial weights and a made-up normalization, evaluated by Python from
/// the file alone.
#[test]
fn python_evaluates_a_swimmer_policy_with_named_features_like_rust() {
    if !python_or_skip("python_evaluates_a_swimmer_policy") {
        return;
    }
    let task = Task::new(TaskKind::Swimmer).unwrap();
    let (policy, dir, file) =
        untrained_policy(&task, &[8, 6], vec![0.1, -0.2], vec![1.5, 0.7], "swimmer");
    let meta = policy.meta();
    assert!(meta.chain.is_none());
    assert_eq!(meta.command_names, meta.joint_names[3..].to_vec());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut ev = policy.evaluator();
    let cases: Vec<serde_json::Value> = (0..200)
        .map(|_| {
            let q: Vec<f64> = (0..5).map(|_| rng.random_range(-4.0..4.0)).collect();
            let v: Vec<f64> = (0..5).map(|_| rng.random_range(-2.0..2.0)).collect();
            let target = [rng.random_range(0.0..0.2), 0.0, 0.0];
            let mut u = vec![0.0; 2];
            ev.control(&q, &v, &target, &mut u).unwrap();
            serde_json::json!({"q": q, "v": v, "target": target, "u": u})
        })
        .collect();
    let report = python_report(&dir, &file, &cases);
    assert_eq!(report["cases"], 200);
    assert!(report["max_rel_error"].as_f64().unwrap() <= 1e-12);
    // Its target is a velocity: the twist on `target_velocity`, as read from the file by Python.
    assert_eq!(
        report["task_input"],
        serde_json::json!({"topic": "target_velocity", "message": "geometry_msgs/msg/TwistStamped"})
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A Panda policy with gravity compensation: Python adds the holding torque of the file's tree
/// of bodies (its own implementation of `docs/policy-file.md`) and must match the Rust
/// evaluator to 1e-12 at random poses, where that torque is tens of newton-metres.
#[test]
fn python_adds_the_gravity_compensation_like_rust() {
    if !python_or_skip("python_adds_the_gravity_compensation") {
        return;
    }
    let spec = msgs::task_file::TaskSpec::shipped("panda")
        .unwrap()
        .unwrap();
    let task = Task::from_spec(&spec).unwrap();
    assert!(
        task.gravity_compensation,
        "the shipped Panda task compensates gravity"
    );
    let (policy, dir, file) = untrained_policy(&task, &[8, 6], vec![0.0; 7], vec![0.5; 7], "panda");
    assert!(policy.meta().gravity_compensation.is_some());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut ev = policy.evaluator();
    let mut largest = 0.0f64;
    let cases: Vec<serde_json::Value> = (0..200)
        .map(|_| {
            let q: Vec<f64> = (0..7).map(|_| rng.random_range(-2.0..2.0)).collect();
            let v: Vec<f64> = (0..7).map(|_| rng.random_range(-1.0..1.0)).collect();
            let target = [rng.random_range(0.2..0.6), 0.0, rng.random_range(0.2..0.6)];
            let mut u = vec![0.0; 7];
            ev.control(&q, &v, &target, &mut u).unwrap();
            largest = u.iter().fold(largest, |m, x| m.max(x.abs()));
            serde_json::json!({"q": q, "v": v, "target": target, "u": u})
        })
        .collect();
    assert!(
        largest > 10.0,
        "the holding torque is in the commands: {largest}"
    );
    let report = python_report(&dir, &file, &cases);
    assert_eq!(report["cases"], 200);
    assert_eq!(report["gravity_compensated"], 200);
    assert!(report["max_rel_error"].as_f64().unwrap() <= 1e-12);
    std::fs::remove_dir_all(&dir).ok();
}
