//! A task file's own horizon (`[horizon] h`, `steps`): here the arm at h = 0.01 s over 150
//! steps (1.5 s). The trajectory problem, the gains, the training and the evaluation all use
//! the task's h and T, and the policy's control period is its h.
//!
//! `cargo test -p trainer --test horizon -- --nocapture` prints the figures.

mod common;

use msgs::task_file::TaskSpec;
use trainer::eval::{evaluate, rollout_cost_with};
use trainer::task::{Task, TaskKind};
use trainer::train::{train, Method, TrainOptions};
use trainer::trajopt::{feedback_gains, solve, SolverOptions};

/// The shipped arm task file with `h = 0.01`, `steps = 150`.
fn fine_arm() -> Task {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../tasks");
    let text = std::fs::read_to_string(format!("{root}/arm.toml")).unwrap();
    let text = text
        .replace("h = 0.02", "h = 0.01")
        .replace("steps = 100", "steps = 150");
    // A folder of each call's own: the tests run in parallel in this process, and one removing
    // the folder while the other reads its file made the other fail (CI, stop 24).
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = common::tmp_dir(&format!("horizon-{call}"));
    let path = dir.join("arm_fine.toml");
    std::fs::write(
        &path,
        text.replace("../robots/arm.urdf", &format!("{root}/../robots/arm.urdf")),
    )
    .unwrap();
    let task = Task::from_spec(&TaskSpec::from_path(&path).unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    task
}

#[test]
fn a_task_file_with_h_0_01_and_150_steps_optimizes_with_exact_gains() {
    let task = fine_arm();
    assert_eq!((task.h, task.horizon), (0.01, 150));
    let trial = task.sample_trials(3, 1).pop().unwrap();
    let p = task.problem(&trial);
    assert_eq!((p.h, p.horizon), (0.01, 150));
    let s = solve(&p, None, &SolverOptions::default()).unwrap();
    assert!(s.converged, "{} iterations", s.iterations);
    assert_eq!(s.states.len(), 151);
    assert_eq!(s.controls.len(), 150);
    println!(
        "arm, h = 0.01 s, T = 150: {} iterations, final distance {:.2} mm",
        s.iterations,
        s.task_error * 1e3
    );
    assert!(s.task_error < 0.02, "final distance {} m", s.task_error);
    // The optimal controls played open loop in the task's rollout (its h and T) cost the optimum.
    let (cost, dist) = rollout_cost_with(&task, &trial, |t, _, _, u| {
        u.copy_from_slice(&s.controls[t]);
        Ok(())
    })
    .unwrap();
    println!(
        "open-loop rollout cost {cost:.9e}, optimizer {:.9e}",
        s.cost
    );
    assert!(
        (cost - s.cost).abs() <= 1e-8 * s.cost,
        "{cost} vs {}",
        s.cost
    );
    assert!((dist - s.task_error).abs() < 1e-8);
    // The gains against re-optimization from perturbed states, early, midway and near the end.
    let tight = solve(&p, None, &common::tight()).unwrap();
    assert!(tight.converged);
    let gains = feedback_gains(&p, &tight).unwrap();
    assert_eq!(gains.len(), 150);
    let worst = common::worst_gain_error(&p, &tight, &gains, &[0, 75, 140]);
    println!("gains vs re-optimized controls: worst relative error {worst:e}");
    assert!(worst < 1e-3, "worst relative gain error {worst:e}");
}

#[test]
fn a_policy_trained_at_h_0_01_has_that_period_and_is_evaluated_at_it() {
    let task = fine_arm();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 0,
        hidden: vec![4],
        alpha: 1.0,
        max_iterations: 5,
        closed_loop: Default::default(),
    };
    let (policy, report) = train(&task, &opts).unwrap();
    assert_eq!(report.samples, 3 * 150);
    assert_eq!(policy.meta().period, 0.01);
    let hp = &policy.meta().training.hyperparameters;
    assert_eq!(hp["h"], 0.01);
    assert_eq!(hp["horizon"], 150);
    let eval = evaluate(&task, &policy, 1, 4).unwrap();
    assert!(eval.expected_cost.is_finite() && eval.expected_cost > 0.0);
    // The same policy is refused by the 0.02 s arm: another control period.
    let err = evaluate(&Task::new(TaskKind::Arm).unwrap(), &policy, 1, 4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("period") && err.contains("0.01"), "{err}");
}
