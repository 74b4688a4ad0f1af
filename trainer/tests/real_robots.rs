//! The shipped real robots (`tasks/panda.toml`: Franka Panda, 7 actuated joints, fingers locked;
//! `tasks/ur5.toml`: UR5, 6): the optimizer converges on 20 trials with gains, and the gains
//! predict the controls of re-optimization from perturbed states (as for the arm in
//! `trajopt.rs`).
//!
//! `cargo test -p trainer --release --test real_robots -- --nocapture` prints the figures.

mod common;

use msgs::task_file::TaskSpec;
use trainer::model::Model;
use trainer::task::Task;
use trainer::trajopt::{feedback_gains, solve, SolverOptions};

fn shipped(name: &str) -> Task {
    Task::from_spec(&TaskSpec::shipped(name).unwrap().unwrap()).unwrap()
}

#[test]
fn panda_and_ur5_load_with_their_actuated_joints() {
    let panda = shipped("panda");
    assert_eq!(panda.model.dof(), 7);
    assert_eq!(panda.model.joint_names()[6], "panda_joint7");
    assert_eq!(panda.locked.len(), 2);
    let ur5 = shipped("ur5");
    assert_eq!(ur5.model.dof(), 6);
    assert_eq!(
        ur5.model.effort_limits(),
        [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
    );
}

#[test]
fn optimizer_converges_on_20_trials_with_gains() {
    for name in ["panda", "ur5"] {
        let task = shipped(name);
        let mut dist = Vec::new();
        let mut its = 0;
        for (k, trial) in task.sample_trials(0, 20).iter().enumerate() {
            let p = task.problem(trial);
            let s = solve(&p, None, &SolverOptions::default()).unwrap();
            assert!(
                s.converged,
                "{name} trial {k}: not converged in {} iterations",
                s.iterations
            );
            feedback_gains(&p, &s).unwrap_or_else(|e| panic!("{name} trial {k}: gains: {e}"));
            // Within the effort limits up to the soft penalty's slack.
            for u in &s.controls {
                for (x, lim) in u.iter().zip(task.model.effort_limits()) {
                    assert!(
                        x.abs() <= 1.05 * lim,
                        "{name} trial {k}: torque {x} over {lim}"
                    );
                }
            }
            dist.push(s.task_error);
            its += s.iterations;
        }
        let mean = dist.iter().sum::<f64>() / dist.len() as f64;
        let max = dist.iter().copied().fold(0.0, f64::max);
        println!(
            "{name}: 20 trials converged, {:.1} iterations on average, final distance mean {:.1} mm, worst {:.1} mm",
            its as f64 / 20.0,
            mean * 1e3,
            max * 1e3
        );
    }
}

use common::tight;

/// The gain K_t against central differences of the re-optimized first control, ±δ along each
/// state direction, at four times along one trajectory.
#[test]
fn gains_predict_the_reoptimized_control() {
    for name in ["panda", "ur5"] {
        let task = shipped(name);
        let trial = task.sample_trials(2, 1).pop().unwrap();
        let p = task.problem(&trial);
        let s = solve(&p, None, &tight()).unwrap();
        assert!(s.converged, "{name}");
        let gains = feedback_gains(&p, &s).unwrap();
        // Steps 4δ (4e-4 rad, 4e-3 rad/s): on these arms the re-optimized controls carry
        // rounding noise that dominates the central differences at δ (measured: δ/4 gives
        // 1.5e-2 and 1.7e-2, δ 3.7e-3 and 1.3e-2, 4δ 1.8e-4 and 3.5e-4 for panda and ur5), so the
        // larger step is the sharper check.
        let worst = common::worst_gain_error_at(&p, &s, &gains, &[0, 50, 95], 4.0);
        println!(
            "{name} gains vs re-optimized controls (steps 4δ): worst relative error {worst:e}"
        );
        assert!(worst < 1e-3, "{name}: worst relative gain error {worst:e}");
    }
}
