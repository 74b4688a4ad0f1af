//! Gravity compensation in the policy file: the file's gravity model is the trainer's model at
//! rest, and a policy trained with it commands `g(q)` plus its network.

use msgs::task_file::TaskSpec;
use trainer::model::{Model, TaskModel};
use trainer::policy::gravity_model;
use trainer::task::{Task, TaskKind};

fn shipped(name: &str) -> Task {
    Task::from_spec(&TaskSpec::shipped(name).unwrap().unwrap()).unwrap()
}

/// The file's gravity model gives the chain's own holding torque and its Jacobian (the
/// inverse dynamics at rest, by a different algorithm) on the arm, the Panda (fingers locked
/// and merged into the hand) and the UR5, at poses across their trial ranges.
#[test]
fn the_files_gravity_model_is_the_chains_inverse_dynamics_at_rest() {
    let tasks = [
        Task::new(TaskKind::Arm).unwrap(),
        shipped("panda"),
        shipped("ur5"),
    ];
    for task in &tasks {
        let TaskModel::Chain(chain) = &task.model else {
            panic!("{} is a chain", task.name)
        };
        let model = gravity_model(chain);
        model.validate().unwrap();
        let n = chain.dof();
        let mut s = model.scratch();
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for trial in task.sample_trials(5, 20) {
            let q = &trial.q0;
            let (mut g, mut jac) = (vec![0.0; n], vec![0.0; n * n]);
            chain.gravity_jacobian(q, &mut g, &mut jac);
            let (mut tau, mut tj) = (vec![0.0; n], vec![0.0; n * n]);
            model.torques(q, &mut tau, Some(&mut tj), &mut s);
            for i in 0..n {
                worst.0 = worst.0.max(g[i].abs());
                worst.1 = worst.1.max((tau[i] - g[i]).abs());
                for j in 0..n {
                    worst.2 = worst.2.max((tj[i * n + j] - jac[i * n + j]).abs());
                }
            }
        }
        println!(
            "{}: largest holding torque {:.3} N·m, torque gap {:.2e}, Jacobian gap {:.2e}",
            task.name, worst.0, worst.1, worst.2
        );
        assert!(worst.0 > 1.0, "{}: a real load", task.name);
        assert!(
            worst.1 < 1e-10 && worst.2 < 1e-10,
            "{}: {worst:?}",
            task.name
        );
    }
}

/// The samples the network learns under gravity compensation are the optimal controls and gains
/// less `g(q)` and `∂g/∂q` (exactly: adding them back gives the optimum), the velocity columns
/// untouched; a trained policy (Regression+Gains and ADMM) carries the chain's gravity model and
/// commands `g(q)` plus its network.
#[test]
fn training_under_gravity_compensation_learns_the_rest_of_the_control() {
    use trainer::policy::command_indices;
    use trainer::train::{
        samples, solve_trials, subtract_feedforward, train, Method, TrainOptions,
    };
    let mut task = shipped("ur5");
    // The shipped UR5 compensates gravity: first without, then with.
    assert!(task.gravity_compensation);
    task.gravity_compensation = false;
    let n = task.model.dof();
    let trials = task.sample_trials(2, 3);
    let solved = solve_trials(&task, &trials, 2).unwrap();
    let commands = command_indices(&task);
    let raw = samples(&solved.trials, &solved.solved, &commands, task.h);
    let mut rest = raw.clone();
    subtract_feedforward(&task, &commands, &mut rest);
    assert_eq!(rest, raw, "nothing subtracted without the option");
    task.gravity_compensation = true;
    subtract_feedforward(&task, &commands, &mut rest);
    let (mut g, mut jac) = (vec![0.0; n], vec![0.0; n * n]);
    let mut largest = 0.0f64;
    for (r, s) in rest.iter().zip(&raw) {
        task.model.gravity_jacobian(&s.q, &mut g, &mut jac);
        for o in 0..n {
            assert!((r.u[o] + g[o] - s.u[o]).abs() < 1e-12);
            largest = largest.max(g[o].abs());
            for c in 0..2 * n {
                let back = if c < n { jac[o * n + c] } else { 0.0 };
                assert!((r.gain[o * 2 * n + c] + back - s.gain[o * 2 * n + c]).abs() < 1e-12);
            }
        }
    }
    assert!(largest > 10.0, "the UR5 holds real torques: {largest}");
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 2,
        hidden: vec![6, 6],
        alpha: 1.0,
        max_iterations: 20,
        closed_loop: Default::default(),
    };
    let (policy, _) = train(&task, &opts).unwrap();
    let TaskModel::Chain(chain) = &task.model else {
        unreachable!()
    };
    assert_eq!(
        policy.meta().gravity_compensation.as_ref(),
        Some(&gravity_model(chain))
    );
    // The network alone: the same file without the compensation.
    let mut meta = policy.meta().clone();
    meta.gravity_compensation = None;
    let bare = msgs::policy::Policy::new(
        meta,
        policy.layers().to_vec(),
        policy.normalization().clone(),
    )
    .unwrap();
    let s = &raw[17];
    let (mut u, mut u_net) = (vec![0.0; n], vec![0.0; n]);
    policy
        .evaluator()
        .control(&s.q, &s.v, &s.target, &mut u)
        .unwrap();
    bare.evaluator()
        .control(&s.q, &s.v, &s.target, &mut u_net)
        .unwrap();
    task.model.gravity_jacobian(&s.q, &mut g, &mut jac);
    for o in 0..n {
        assert!((u[o] - u_net[o] - g[o]).abs() < 1e-9, "command {o}");
    }
    // ADMM fits the same part of the control: its policy carries the model too, and its
    // regression's targets are the reconstructed controls less g.
    let admm_opts = trainer::admm::AdmmOptions {
        trials: 3,
        seed: 2,
        hidden: vec![6, 6],
        iterations: 1,
        first_fit_iterations: 20,
        fit_iterations: 10,
        validation_trials: 3,
        ..trainer::admm::AdmmOptions::default()
    };
    let (admm, report) = trainer::admm::train_admm(&task, &admm_opts, |_| {}).unwrap();
    assert_eq!(
        admm.meta().gravity_compensation.as_ref(),
        Some(&gravity_model(chain))
    );
    assert!(!report.iterations.is_empty());
}
