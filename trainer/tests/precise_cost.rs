//! The precise-reach cost (issue 17): the effort measured around the holding torque
//! `g(q) = ID(q, 0, 0)` and the terminal position and velocity terms.
//!
//! - `trainer eval`'s rollout cost is the optimizer's objective: the optimal controls played open
//!   loop through the forward model cost what the optimizer says they cost.
//! - The gains of the new terms are the derivatives of the re-optimized controls.
//! - The optimal arm trajectories arrive: millimetres from the target, at rest, where the plain
//!   effort term stops centimetres short (gravity sag).

mod common;

use trainer::eval::rollout_cost_with;
use trainer::model::Model;
use trainer::task::{EffortReference, Task, TaskKind, H, T};
use trainer::trajopt::{feedback_gains, solve, Problem, SolverOptions};

/// The arm with every precise-reach term on (the shipped weights, whatever they are, plus
/// terminal terms large enough to matter).
fn precise_arm() -> Task {
    let mut task = Task::new(TaskKind::Arm).unwrap();
    task.weights.effort_reference = EffortReference::Gravity;
    task.weights.terminal = 1.0;
    task.weights.terminal_velocity = 0.01;
    task
}

#[test]
fn eval_rollout_cost_of_the_optimal_controls_is_the_optimal_cost() {
    for task in [precise_arm(), Task::new(TaskKind::Arm).unwrap()] {
        for trial in task.sample_trials(11, 3) {
            let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
            let s = solve(&p, None, &SolverOptions::default()).unwrap();
            assert!(s.converged);
            let (cost, dist) = rollout_cost_with(&task, &trial, |t, _, _, u| {
                u.copy_from_slice(&s.controls[t]);
                Ok(())
            })
            .unwrap();
            let rel = (cost - s.cost).abs() / s.cost;
            println!(
                "{:?}: rollout {cost:.9e}, optimizer {:.9e} ({rel:e}); distance {:.3} mm vs {:.3} mm",
                task.weights,
                s.cost,
                dist * 1e3,
                s.task_error * 1e3
            );
            assert!(rel < 1e-9, "rollout cost {cost} vs optimizer {}", s.cost);
            assert!((dist - s.task_error).abs() < 1e-9);
        }
    }
}

#[test]
fn gains_of_the_precise_cost_predict_the_reoptimized_controls() {
    let task = precise_arm();
    let trial = task.sample_trials(3, 1).pop().unwrap();
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let s = solve(&p, None, &common::tight()).unwrap();
    assert!(s.converged);
    let gains = feedback_gains(&p, &s).unwrap();
    // The last step is where the terminal terms act directly.
    let worst = common::worst_gain_error(&p, &s, &gains, &[0, 40, 90, 99]);
    println!("precise arm gains vs re-optimized controls: worst relative error {worst:e}");
    assert!(worst < 1e-3, "worst relative gain error {worst:e}");
}

/// Over 20 trials the shipped arm task's optimal trajectories end within millimetres of the
/// target and nearly at rest; the same trials with the effort measured from zero end
/// centimetres short. (The 100-trial figure is in `trainer bench --sweep 100 --task arm`.)
#[test]
fn shipped_arm_optima_arrive_where_the_plain_effort_sags() {
    let task = Task::new(TaskKind::Arm).unwrap();
    assert!(task.weights.gravity_referenced());
    let mut plain = task.clone();
    plain.weights.effort_reference = EffortReference::Zero;
    plain.weights.terminal = 0.0;
    plain.weights.terminal_velocity = 0.0;
    let trials = task.sample_trials(0, 20);
    let stats = |task: &Task| {
        let (mut sum, mut worst, mut speed) = (0.0, 0.0_f64, 0.0_f64);
        for trial in &trials {
            let p = Problem::for_trial(&task.model, trial, task.weights, H, T);
            let s = solve(&p, None, &SolverOptions::default()).unwrap();
            assert!(s.converged);
            sum += s.task_error;
            worst = worst.max(s.task_error);
            let n = task.model.dof();
            let v = &s.states[T][n..];
            speed = speed.max(v.iter().map(|x| x * x).sum::<f64>().sqrt());
        }
        (sum / trials.len() as f64, worst, speed)
    };
    let (mean, worst, speed) = stats(&task);
    let (plain_mean, _, _) = stats(&plain);
    println!(
        "arm optima over 20 trials: mean {:.2} mm, worst {:.2} mm, final speed ≤ {speed:.4} rad/s; \
         effort from zero: mean {:.2} mm",
        mean * 1e3,
        worst * 1e3,
        plain_mean * 1e3
    );
    assert!(mean < 3e-3, "mean final distance {:.2} mm", mean * 1e3);
    // Measured: mean 2.08 mm, worst 15.6 mm (one trial whose optimum, with the terminal terms,
    // arrives late; without them the worst of these 20 was 9.8 mm and the mean 2.7 mm).
    assert!(worst < 2e-2, "worst final distance {:.2} mm", worst * 1e3);
    assert!(speed < 0.05, "final joint speed {speed} rad/s");
    assert!(
        plain_mean > 10.0 * mean,
        "the plain effort sags only {plain_mean}"
    );
}
