//! Trajectory optimization on the real tasks: it converges, the forward model reproduces what it
//! optimized, warm starts work, bad problems are refused, and the feedback gains predict how the
//! re-optimized controls change when the state is perturbed.

mod common;

use trainer::model::Model;
use trainer::rollout::open_loop;
use trainer::task::{Task, TaskKind, H, T};
use trainer::trajopt::{feedback_gains, solve, Problem, SecondOrder, SolveError, SolverOptions};

use common::tight;

#[test]
fn arm_and_nlink_solves_converge_and_reach() {
    for (kind, count) in [
        (TaskKind::Arm, 8),
        (TaskKind::Nlink { links: 2 }, 4),
        (TaskKind::Nlink { links: 5 }, 3),
    ] {
        let task = Task::new(kind).unwrap();
        for trial in task.sample_trials(11, count) {
            let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
            let s = solve(&p, None, &SolverOptions::default()).unwrap();
            assert!(s.converged, "{} did not converge", kind.name());
            assert!(
                s.task_error < 0.05,
                "{}: final distance {} m",
                kind.name(),
                s.task_error
            );
            assert_eq!(s.states.len(), T + 1);
            assert_eq!(s.controls.len(), T);
        }
    }
}

#[test]
fn rolling_the_optimized_controls_forward_reproduces_the_optimized_states() {
    for kind in [TaskKind::Arm, TaskKind::Nlink { links: 5 }] {
        let task = Task::new(kind).unwrap();
        let trial = task.sample_trials(3, 1).pop().unwrap();
        let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
        let s = solve(&p, None, &SolverOptions::default()).unwrap();
        let rolled = open_loop(&task.model, H, &trial.q0, &trial.v0, &s.controls).unwrap();
        let mut worst: f64 = 0.0;
        for (a, b) in rolled.iter().zip(&s.states) {
            let norm = b.iter().map(|x| x * x).sum::<f64>().sqrt().max(1.0);
            let diff = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(diff / norm);
        }
        println!(
            "{}: rollout deviates from the optimized states by {worst:e} (relative)",
            kind.name()
        );
        assert!(
            worst < 1e-8,
            "{}: rollout deviates by {worst:e} relative",
            kind.name()
        );
    }
}

#[test]
fn warm_start_from_the_solution_stops_at_once_and_a_nearby_problem_is_cheaper_warm() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let o = SolverOptions::default();
    // Over 8 trials: from its own optimum a solve stops at once; after the target moves 1 cm
    // (as in `trainer bench`) a warm start reaches the cold solve's optimum in fewer iterations
    // in total. (Per trial it need not: with the precise cost the cold start, IK and a
    // minimum-jerk reach, is close to an optimum that arrives, and on seed 1 a 1 cm move took
    // 11 iterations warm against 10 cold.)
    let weights = task.weights;
    let (mut warm_its, mut cold_its) = (0, 0);
    for trial in task.sample_trials(1, 8) {
        let mut p = Problem::for_trial(&task.model, &trial, weights, H, T);
        let cold = solve(&p, None, &o).unwrap();
        let again = solve(&p, Some(&cold.q[1..]), &o).unwrap();
        assert!(
            again.iterations <= 2,
            "{} iterations from the optimum",
            again.iterations
        );
        assert!((again.cost - cold.cost).abs() <= 1e-8 * cold.cost);
        p.target[1] += 0.01;
        let warm = solve(&p, Some(&cold.q[1..]), &o).unwrap();
        let cold2 = solve(&p, None, &o).unwrap();
        assert!(warm.converged && cold2.converged);
        assert!(
            (warm.cost - cold2.cost).abs() < 1e-6 * cold2.cost,
            "{} vs {}",
            warm.cost,
            cold2.cost
        );
        warm_its += warm.iterations;
        cold_its += cold2.iterations;
    }
    println!("after a 1 cm move, 8 trials: {warm_its} iterations warm, {cold_its} cold");
    assert!(warm_its < cold_its, "warm {warm_its} cold {cold_its}");
}

/// Optima that press a torque onto its effort limit, where the limit penalty `w·(|u| − ū)²` has
/// its kink: arm seeds 2, 4 and 18 (the shoulder rotation at 30 N·m, the shoulder abduction or
/// flexion at 60 N·m). With the step model that keeps each control on the side of its limit the
/// linearization stands on (`limit_hinges: false`), all three stopped unconverged at the
/// 200-iteration cap, 12 %, 5 % and 0.5 % above the optimum (seed 2 without positive definite
/// gains); with the hinges in the model (`trajopt/hinge.rs`) they converge in 17, 15 and 11.
#[test]
fn optima_on_an_effort_limit_converge_with_gains() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let limits = task.model.effort_limits().to_vec();
    let plain_options = SolverOptions {
        limit_hinges: false,
        ..SolverOptions::default()
    };
    for seed in [2, 4, 18] {
        let trial = task.sample_trials(seed, 1).pop().unwrap();
        let p = task.problem(&trial);
        let s = solve(&p, None, &SolverOptions::default()).unwrap();
        assert!(
            s.converged && s.iterations <= 40,
            "seed {seed}: {} iterations, converged {}",
            s.iterations,
            s.converged
        );
        // The optimum is on a limit: the largest torque within 1e-3 of its limit, relative.
        let pressed = s
            .controls
            .iter()
            .flat_map(|u| u.iter().zip(&limits).map(|(u, l)| (u.abs() - l) / l))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            pressed.abs() < 1e-3,
            "seed {seed}: largest torque {pressed:+e} of its limit beyond it"
        );
        feedback_gains(&p, &s).unwrap_or_else(|e| panic!("seed {seed}: no gains: {e}"));
        let plain = solve(&p, None, &plain_options).unwrap();
        println!(
            "seed {seed}: {} iterations, cost {:.10e}; without the hinges {} iterations, \
             cost {:.10e}, converged {}",
            s.iterations, s.cost, plain.iterations, plain.cost, plain.converged
        );
        assert!(
            s.cost <= plain.cost * (1.0 + 1e-9),
            "seed {seed}: {} against {} without the hinges",
            s.cost,
            plain.cost
        );
    }
}

#[test]
fn invalid_problems_are_refused_with_a_reason() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let trial = task.sample_trials(0, 1).pop().unwrap();
    let base = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let o = SolverOptions::default();
    let mut p = base.clone();
    p.target[2] = f64::NAN;
    assert!(matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("not finite")));
    let mut p = base.clone();
    p.q0.pop();
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("coordinates"))
    );
    let mut p = base.clone();
    p.weights.effort = 0.0;
    assert!(matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("effort")));
    let p = base.clone();
    let short = vec![vec![0.0; 4]; T - 1];
    assert!(
        matches!(solve(&p, Some(&short), &o), Err(SolveError::Invalid(m)) if m.contains("warm start"))
    );
    let mut p = base.clone();
    p.physics.weight = f64::INFINITY;
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("physics weight"))
    );
    let mut p = base.clone();
    p.physics.shift = vec![vec![0.0; 4]; T - 1];
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("physics shift"))
    );
    let mut p = base.clone();
    p.weights.posture = 0.1;
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("posture weight needs a reference"))
    );
    p.posture = Some(vec![0.0; 3]);
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("posture weight needs a reference"))
    );
    p.weights.posture = f64::NAN;
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("posture weight must be"))
    );
    // The arm moves in no fluid: a drag weight is refused, as is a non-finite one.
    let mut p = base.clone();
    p.weights.drag = 0.5;
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("drag weight needs a model with drag"))
    );
    p.weights.drag = f64::INFINITY;
    assert!(
        matches!(solve(&p, None, &o), Err(SolveError::Invalid(m)) if m.contains("drag weight must be"))
    );
    let p = base.clone();
    let bad = SolverOptions {
        physics_final_factor: 0.5,
        ..o
    };
    assert!(
        matches!(solve(&p, None, &bad), Err(SolveError::Invalid(m)) if m.contains("final weight factor"))
    );
}

/// The gain K_t predicts the first control of the problem re-optimized from a perturbed state
/// x_t + δ: central differences over ±δ along each state direction, against K_t·e_j.
#[test]
fn arm_gains_predict_the_reoptimized_control() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let trial = task.sample_trials(3, 1).pop().unwrap();
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let s = solve(&p, None, &tight()).unwrap();
    assert!(s.converged);
    let gains = feedback_gains(&p, &s).unwrap();
    let worst = common::worst_gain_error(&p, &s, &gains, &[0, 25, 60, 95]);
    println!("arm gains vs re-optimized controls: worst relative error {worst:e}");
    assert!(worst < 1e-3, "worst relative gain error {worst:e}");
}

/// The default solve stops at the optimum a tightly converged exact-Newton solve finds, to the
/// accuracy the gains need: same cost to 1e-12, gains to 1e-7 of their largest entry. (Gauss–
/// Newton alone, the default before the adaptive switch, stopped in the arm's flat valley with
/// states 2.5e-5 rad off and gains 1e-5 off on this trial.)
#[test]
fn default_solve_reaches_the_tight_optimum_and_its_gains() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let trial = task.sample_trials(3, 1).pop().unwrap();
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let tight = solve(&p, None, &tight()).unwrap();
    for (label, options) in [
        ("adaptive", SolverOptions::default()),
        (
            "gauss-newton",
            SolverOptions {
                second_order: SecondOrder::GaussNewton,
                ..SolverOptions::default()
            },
        ),
    ] {
        let s = solve(&p, None, &options).unwrap();
        let (ka, kb) = (
            feedback_gains(&p, &tight).unwrap(),
            feedback_gains(&p, &s).unwrap(),
        );
        let flat =
            |k: &Vec<Vec<Vec<f64>>>| k.iter().flatten().flatten().copied().collect::<Vec<_>>();
        let (fa, fb) = (flat(&ka), flat(&kb));
        let scale = fa.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let diff = fa
            .iter()
            .zip(&fb)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        let dcost = (s.cost - tight.cost).abs() / tight.cost;
        println!(
            "{label}: {} iterations, cost {dcost:.1e} off, gains {:.1e} off",
            s.iterations,
            diff / scale
        );
        if label == "adaptive" {
            assert!(dcost < 1e-12, "cost {dcost:e} off the tight optimum");
            assert!(diff < 1e-7 * scale, "gains {:e} off", diff / scale);
        }
        // Gauss–Newton alone is printed for comparison, not asserted: with the plain effort
        // term it stopped with gains 1e-5 off, with the effort around the holding torque (the
        // residuals are small at an optimum that reaches) 1.1e-7 off on this trial.
    }
}

/// A target moving at a constant velocity: the optimum catches it and moves with it, a little
/// behind (the velocity and terminal-velocity terms price the motion: 1.1–2.8 mm from 0.8 s on,
/// on this trial at 7 cm/s with the arm's task weight of 2, 9–12 mm at a weight of 1 on another
/// trial; a reach to where the target started would end 14 cm away), the task's rollout of the optimal controls costs the
/// optimum (the evaluation moves the target as the optimizer did), and the gains predict the
/// re-optimized controls.
#[test]
fn a_moving_target_is_caught_and_followed() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let mut trial = task.sample_trials(1, 1).pop().unwrap();
    trial.target_velocity = [0.0, 0.06, -0.04];
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let s = solve(&p, None, &tight()).unwrap();
    assert!(s.converged);
    let end = trial.target_at(H, T);
    assert_eq!(end, p.target_at(T));
    let hand = |t: usize| task.model.task_point(&s.q[t]);
    let d = (0..3)
        .map(|k| (hand(T)[k] - end[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let still = solve(
        &Problem::for_trial(&task.model, &trial_still(&trial), task.weights, H, T),
        None,
        &tight(),
    )
    .unwrap();
    let speed: [f64; 3] = std::array::from_fn(|k| (hand(T)[k] - hand(T - 10)[k]) / (10.0 * H));
    for t in (40..=T).step_by(10) {
        let e = trial.target_at(H, t);
        let d = (0..3)
            .map(|k| (hand(t)[k] - e[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        println!("step {t}: {:.2} mm", d * 1e3);
    }
    println!(
        "moving target: final distance {:.2} mm (still target: {:.2} mm), hand velocity over the last 0.2 s {speed:.4?} m/s",
        d * 1e3,
        still.task_error * 1e3
    );
    assert!(
        (s.task_error - d).abs() < 1e-12,
        "task_error is measured at the moved target"
    );
    let travelled = (T as f64 * H)
        * trial
            .target_velocity
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt();
    assert!(d < 0.02 && d < 0.15 * travelled, "final distance {d} m");
    for k in 0..3 {
        assert!(
            (speed[k] - trial.target_velocity[k]).abs() < 0.015,
            "the hand moves at {speed:?}, the target at {:?}",
            trial.target_velocity
        );
    }
    let (cost, dist) = trainer::eval::rollout_cost_with(&task, &trial, |t, _, _, u| {
        u.copy_from_slice(&s.controls[t]);
        Ok(())
    })
    .unwrap();
    assert!(
        (cost - s.cost).abs() <= 1e-8 * s.cost,
        "{cost} vs {}",
        s.cost
    );
    assert!((dist - s.task_error).abs() < 1e-8);
    let gains = feedback_gains(&p, &s).unwrap();
    let worst = common::worst_gain_error(&p, &s, &gains, &[0, 40, 90]);
    println!("moving target: gains vs re-optimized controls, worst relative error {worst:e}");
    assert!(worst < 1e-3, "worst relative gain error {worst:e}");
}

fn trial_still(t: &trainer::task::Trial) -> trainer::task::Trial {
    trainer::task::Trial::still(t.q0.clone(), t.v0.clone(), t.target)
}
