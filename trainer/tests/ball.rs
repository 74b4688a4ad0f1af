//! The rolling ball (paper section IV-A) through the optimizer with the rigid contact law
//! (decision 029): the contact conditions met by the method of multipliers, the optimum a motion
//! the forward step reproduces from its actuated torques alone, inside the friction cone, and
//! gains that are the derivative of the re-optimized controls.

mod common;

use trainer::rollout;
use trainer::task::{Task, TaskKind};
use trainer::trajopt::{solve, SolverOptions};

#[test]
fn ball_contact_conditions_vanish_and_gains_match_reoptimization() {
    // The task's own 2 s horizon: in 0.6 or 1 s the reach is out of the torque limits' range,
    // the optimum slides, and its solve did not converge (cost 165 and 35 against 0.21).
    let task = Task::new(TaskKind::Ball).unwrap();
    // The rigid law's inverse steps over the optimizer's step.
    let b = task.model.as_ball().expect("the ball task's model");
    assert_eq!(
        b.params.law,
        trainer::model::ContactLaw::Rigid { time_step: task.h }
    );
    let trial = task.sample_trials(2, 1).pop().unwrap();
    let p = task.problem(&trial);
    let opts = common::tight();
    let s = solve(&p, None, &opts).unwrap();
    println!(
        "ball, T = 100: cost {:.4e}, final distance {:.4} m, {} iterations, converged {}, largest \
         contact residual {:.2e} N",
        s.cost, s.task_error, s.iterations, s.converged, s.physics_residual,
    );
    assert!(s.converged);
    // Measured 1.65e-12 N.
    assert!(s.physics_residual <= 1e-10, "{}", s.physics_residual);
    // The ball moved (not a trivial optimum at rest).
    let moved = (0..2)
        .map(|i| (s.states[100][i] - s.states[0][i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved > 0.01, "moved {moved} m");
    // The forward step from the actuated torques alone, nothing on the centre, reproduces the
    // optimized motion; the force stays inside the friction cone with the normal force the
    // weight (the rolling ball neither slides nor lifts off).
    let controls: Vec<Vec<f64>> = s
        .controls
        .iter()
        .map(|u| vec![0.0, 0.0, 0.0, u[3], u[4]])
        .collect();
    let xs = rollout::open_loop(b, task.h, &p.q0, &p.v0, &controls).unwrap();
    let gap = (0..=100)
        .flat_map(|t| (0..5).map(move |i| (t, i)))
        .map(|(t, i)| (xs[t][i] - s.states[t][i]).abs())
        .fold(0.0, f64::max);
    let mut ratio = 0.0_f64;
    for (t, u) in controls.iter().enumerate() {
        let f = b.rigid_contact_force(&xs[t][..5], &xs[t][5..], u, task.h);
        assert!(
            (f[0] - 9.81 * b.params.mass).abs() < 1e-6,
            "step {t}: {f:?}"
        );
        ratio = ratio.max(f[1].hypot(f[2]) / (b.params.contact.friction * f[0]));
    }
    println!("rollout of the actuated torques: {gap:.2e} from the optimum; friction at most {ratio:.3} of the cone");
    // Measured: 3.0e-13, and 0.384 of the cone.
    assert!(gap < 1e-9, "{gap}");
    assert!(ratio < 0.5, "{ratio}");
    // The gains are the exact derivative of their objective's minimizer...
    for t in [0, 40, 80] {
        let e = common::worst_against(&p, &s, t, 1.0, true);
        println!("step {t}: gains against re-optimization with the multipliers held: {e:.2e}");
        // Measured 3.6e-6, 5.9e-6, 8.6e-6.
        assert!(e < 1e-4, "step {t}: {e}");
    }
    // ...and near the constrained one's, by O(1/μ') (decision 020).
    for t in [0, 40, 80] {
        let e = common::worst_against(&p, &s, t, 1.0, false);
        println!("step {t}: gains against constrained re-optimization: {e:.2e}");
        // Measured 7.7e-4, 9.8e-6, 8.7e-6.
        assert!(e < 5e-3, "step {t}: {e}");
    }
}

/// Every trial of a small sweep converges with its contact conditions met and has gains: what
/// the soft law could not give (decision 020: 0 of 10).
#[test]
fn ball_optima_converge_with_gains() {
    let task = Task::new(TaskKind::Ball).unwrap();
    let opts = SolverOptions::default();
    let mut worst = 0.0_f64;
    for trial in task.sample_trials(5, 6) {
        let p = task.problem(&trial);
        let s = solve(&p, None, &opts).unwrap();
        let gains = trainer::trajopt::feedback_gains(&p, &s);
        println!(
            "cost {:.4e}, final distance {:.1} mm, {} iterations, residual {:.1e} N, gains {}",
            s.cost,
            s.task_error * 1e3,
            s.iterations,
            s.physics_residual,
            gains.is_ok()
        );
        // Measured at most 2.7e-11 N.
        assert!(
            s.converged && s.physics_residual <= 1e-9,
            "{}",
            s.physics_residual
        );
        assert!(gains.is_ok(), "{:?}", gains.err());
        worst = worst.max(s.task_error);
    }
    assert!(worst < 0.05, "worst final distance {worst} m");
}
