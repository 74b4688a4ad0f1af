//! The swimmer (paper section IV-B) through the optimizer: its physics residuals met by the
//! method of multipliers, its velocity task, and gains that are the derivative of the
//! re-optimized controls (decision 020).

mod common;

use trainer::model::Model;
use trainer::task::{Task, TaskKind};
use trainer::trajopt::{solve, SolverOptions};

/// A short swimmer problem (0.6 s) of one trial: a stroke starts within it. Without the
/// joint-range term (decision 026): these tests check the physics constraints and their gains,
/// and the range term's kink at ±1.75 rad stalled the constrained re-optimization of the gain
/// check (1319 iterations, 2.6e-8 N left against its 1e-9 tolerance, measured before the drag
/// term); the range is checked by its own test below.
fn short_task() -> Task {
    let mut task = Task::new(TaskKind::Swimmer).unwrap();
    task.horizon = 30;
    task.weights.position_limit = 0.0;
    task
}

#[test]
fn swimmer_physics_vanish_and_gains_match_reoptimization() {
    let task = short_task();
    let trial = task.sample_trials(2, 1).pop().unwrap();
    let p = task.problem(&trial);
    let opts = common::tight();
    let t0 = std::time::Instant::now();
    let s = solve(&p, None, &opts).unwrap();
    println!(
        "swimmer, T = 30: cost {:.4e}, velocity error {:.4} m/s, {} iterations, converged {}, \
         largest unactuated force {:.2e} N, {:.1} s",
        s.cost,
        s.task_error,
        s.iterations,
        s.converged,
        s.physics_residual,
        t0.elapsed().as_secs_f64()
    );
    assert!(s.converged);
    assert!(s.physics_residual <= 1e-9, "{}", s.physics_residual);
    // The plain penalty (no multiplier updates) leaves forces unexplained.
    let penalty = solve(
        &p,
        None,
        &SolverOptions {
            physics_updates: 0,
            physics_final_factor: 1.0,
            ..opts
        },
    )
    .unwrap();
    println!(
        "the penalty alone: largest unactuated force {:.2e} N",
        penalty.physics_residual
    );
    assert!(penalty.physics_residual > 1e4 * s.physics_residual.max(1e-12));
    // The gains are the exact derivative of their objective's minimizer... The perturbations are
    // a tenth of the default (1e-5 rad, 1e-4 rad/s): the drag's smoothed `|u|·u` bends within
    // 1 mm/s of zero relative speed, and 1e-3 m/s steps across that bend put the central
    // differences' own error at 2.3e-2 on step 20 (3.5e-4 at a tenth: the error falls as the
    // step's square, the differences', not the gains').
    let scale = 0.1;
    for t in [0, 10, 20] {
        let e = common::worst_against(&p, &s, t, scale, true);
        println!("step {t}: gains against re-optimization with the multipliers held: {e:.2e}");
        assert!(e < 1e-3, "step {t}: {e}");
    }
    // ...and near the constrained one's, by O(1/μ') (decision 020).
    for t in [0, 10, 20] {
        let e = common::worst_against(&p, &s, t, scale, false);
        println!("step {t}: gains against constrained re-optimization: {e:.2e}");
        assert!(e < 5e-3, "step {t}: {e}");
    }
    // A warm start from the optimum with its multipliers stays there in a few iterations;
    // from the positions alone the first solve leaves the constraints and the updates find
    // the multipliers again (decision 031).
    let mut warm = p.clone();
    warm.warm_physics(s.physics.as_ref().expect("an underactuated solve"));
    let again = solve(&warm, Some(&s.q[1..]), &opts).unwrap();
    let positions_only = solve(&p, Some(&s.q[1..]), &opts).unwrap();
    println!(
        "warm from the optimum: {} iterations with its multipliers (cost {:.10e}), {} without \
         (cost {:.10e})",
        again.iterations, again.cost, positions_only.iterations, positions_only.cost
    );
    assert!(again.converged && again.physics_residual <= 1e-9);
    assert!(
        (again.cost - s.cost).abs() <= 1e-8 * s.cost,
        "{} vs {}",
        again.cost,
        s.cost
    );
    assert!(again.iterations <= 10, "{} iterations", again.iterations);
    assert!(positions_only.iterations > again.iterations);
}

/// A swimmer policy from a few short trajectories: it commands the two joints only (the base's
/// forces are physics, not commands), its rollouts in the trainer's model put zero force on the
/// base and clamp the joints to 4 N·m, and its evaluation is finite.
#[test]
fn swimmer_policy_commands_its_joints_and_evaluates() {
    use trainer::policy::TaskController;
    use trainer::train::{train, Method, TrainOptions};
    let task = short_task();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 4,
        seed: 1,
        hidden: vec![10, 10],
        alpha: 1.0,
        max_iterations: 100,
        closed_loop: Default::default(),
    };
    let (policy, report) = train(&task, &opts).unwrap();
    println!(
        "4 trials: {} failed, {} samples, control loss {:.3e}, gain loss {:.3e}",
        report.failed_trials, report.samples, report.control_loss, report.gain_loss
    );
    let meta = policy.meta();
    assert_eq!(meta.command_names, task.model.joint_names()[3..].to_vec());
    assert_eq!(meta.control_limits, vec![4.0, 4.0]);
    // Its target is a velocity, read on the robot from a TwistStamped on `target_velocity`.
    assert_eq!(meta.task_input, msgs::policy::TaskInput::target_velocity());
    let back = msgs::policy::Policy::from_bytes(&policy.to_bytes().unwrap()).unwrap();
    assert_eq!(back.meta().features, task.features);
    // Commands are matched to the task by name: a command on the base is refused.
    let mut wrong = meta.clone();
    wrong.command_names[0] = task.model.joint_names()[0].clone();
    let wrong = msgs::policy::Policy::new(
        wrong,
        policy.layers().to_vec(),
        policy.normalization().clone(),
    )
    .unwrap();
    let e = TaskController::new(&task, &wrong).err().expect("refused");
    assert!(e.to_string().contains("does not actuate"), "{e}");
    let mut ctl = TaskController::new(&task, &policy).unwrap();
    let mut u = vec![f64::NAN; 5];
    for k in 0..20 {
        let a = k as f64;
        let q = [
            0.3 * a,
            -0.1 * a,
            (0.7 * a).sin() * 3.0,
            (1.3 * a).cos(),
            (0.4 * a).sin(),
        ];
        let v = [0.1, -0.05, 0.5 * (a).cos(), 2.0 * (a).sin(), -1.5];
        ctl.control(&q, &v, &[0.1, 0.0, 0.0], &mut u).unwrap();
        assert_eq!(&u[..3], &[0.0, 0.0, 0.0], "no force on the base");
        assert!(u[3..].iter().all(|x| x.abs() <= 4.0), "{u:?}");
    }
    let eval = trainer::eval::evaluate(&task, &policy, 99, 10).unwrap();
    println!(
        "eval over 10 trials: expected cost {:.3e}, mean final velocity error {:.3} m/s",
        eval.expected_cost, eval.task_error
    );
    assert!(eval.expected_cost.is_finite() && eval.task_error.is_finite());
}

/// The swimmer's optima keep its joints inside their ±1.75 rad range (the position-limit term
/// of its cost), so the rollout of `trainer eval`, which stops the joints there as rapier's
/// limits would, replays them: the optimal controls played open loop through the eval rollout
/// cost what the optimizer says they cost. Without the term, 57 of 95 training optima bent a
/// joint past the range, to over 3 rad (the links folded over each other), and the replay of
/// training trial 2 of seed 0 fell from +0.115 to −0.05 m/s within 0.5 s: no policy could
/// follow such data (decision 026); trial 1's optimum cost 0.105 and its replay 0.369, with a
/// joint at 3.0 rad. The penalty is soft: an optimum may end a few milliradians past the range
/// (1.7522 and 1.7622 rad for these two with the drag penalty of decision 032; 1.7507 and
/// 1.7600 without it), where the stop then takes the joint's speed, so the replay matches in
/// cost (within 0.14 % and 4.1 % here: 1.3854 against 1.3873, 3.3202 against 3.4568; 0.02 % and
/// 0.44 % without the drag penalty), not to rounding.
#[test]
fn swimmer_optima_stay_in_the_joint_range_and_replay_in_the_eval_rollout() {
    let task = Task::new(TaskKind::Swimmer).unwrap();
    assert!(task.weights.position_limit > 0.0);
    let n = task.model.dof();
    // Training trials 1 and 2 of seed 0: both bent the front joint to 2.8–3.1 rad before.
    for trial in &task.sample_training_trials(0, 3)[1..] {
        let p = task.problem(trial);
        let s = solve(&p, None, &SolverOptions::default()).unwrap();
        assert!(s.converged);
        let worst = s
            .states
            .iter()
            .flat_map(|x| x[3..n].iter())
            .fold(0.0f64, |m, q| m.max(q.abs()));
        let (replayed, _) = trainer::eval::rollout_cost_with(&task, trial, |t, _, _, u| {
            u.copy_from_slice(&s.controls[t]);
            Ok(())
        })
        .unwrap();
        println!(
            "cost {:.4e}, replayed {replayed:.4e}, final velocity error {:.4} m/s, largest joint \
             angle {worst:.4} rad",
            s.cost, s.task_error
        );
        assert!(worst <= 1.77, "a joint at {worst} rad");
        assert!(
            (replayed - s.cost).abs() <= 0.15 * s.cost,
            "the replay costs {replayed}, the optimum {}",
            s.cost
        );
    }
}

/// The rollout of `trainer eval` charges the drag term as the optimizer does: the same controls
/// (a stroke of both joints) rolled out with and without a drag weight cost apart by
/// `h·w·Σ_t Σ_s ‖F_s(q_t, q̇_t)‖²/ℓ_s`, summed here from the segments' own forces along the
/// rollout (the optimizer's side of the same sum is checked in the unit test
/// `velocity_task_drag_and_shifted_physics_derivatives_match_finite_differences`).
#[test]
fn the_eval_rollout_charges_the_drag_forces() {
    let mut task = Task::new(TaskKind::Swimmer).unwrap();
    task.weights.drag = 0.0;
    let trainer::model::TaskModel::Swimmer(sw) = task.model.clone() else {
        unreachable!()
    };
    let trial = &task.sample_trials(3, 1)[0];
    let stroke = |t: usize, u: &mut [f64]| {
        let s = t as f64 * task.h;
        u.fill(0.0);
        u[3] = 0.8 * (6.0 * s).sin();
        u[4] = -0.8 * (6.0 * s + 1.0).sin();
    };
    let mut states = Vec::new();
    let (dry, _) = trainer::eval::rollout_cost_with(&task, trial, |t, q, v, u| {
        states.push((q.to_vec(), v.to_vec()));
        stroke(t, u);
        Ok(())
    })
    .unwrap();
    let w = 2.5;
    let mut wet_task = task.clone();
    wet_task.weights.drag = w;
    let (wet, _) = trainer::eval::rollout_cost_with(&wet_task, trial, |t, _, _, u| {
        stroke(t, u);
        Ok(())
    })
    .unwrap();
    let ell = sw.drag.segment_length();
    let want: f64 = states
        .iter()
        .map(|(q, v)| {
            let f2: f64 = sw
                .drag_segments(q, v)
                .iter()
                .map(|s| (s.force[0].powi(2) + s.force[1].powi(2)) / ell)
                .sum();
            task.h * w * f2
        })
        .sum();
    println!("without drag term {dry:.6e}, with {wet:.6e}, the term by hand {want:.6e}");
    assert_eq!(states.len(), task.horizon);
    assert!(
        want > 0.01 * dry,
        "the drag term {want} is too small to be checked"
    );
    assert!(
        ((wet - dry) - want).abs() <= 1e-10 * want,
        "the rollout's drag term {} against {want} by hand",
        wet - dry
    );
}
