//! The closed-loop teacher (`trainer::closed_loop`): the new trials start where the policy's own
//! rollout went, their trajectories and gains are those of the optimizer from there, the data
//! grows by them, and validation keeps the best round.

mod common;

use common::{run_ok, tmp_dir, trainer};

use trainer::closed_loop::{
    mined_trials, mining_pool, rollout_states, round_trials, ClosedLoopOptions,
};
use trainer::eval::mean_cost;
use trainer::task::{Task, TaskKind, Trial};
use trainer::train::{train, Method, TrainOptions};
use trainer::trajopt::{feedback_gains, solve};

/// A small arm run: few trials, a small network, short fits.
fn small(rounds: usize, validation_trials: usize) -> TrainOptions {
    TrainOptions {
        method: Method::RegressionGains,
        trials: 6,
        seed: 3,
        hidden: vec![6],
        alpha: 1.0,
        max_iterations: 40,
        closed_loop: ClosedLoopOptions {
            rounds,
            starts: 2,
            retarget: 0.5,
            rollout_steps: 0,
            fit_iterations: 15,
            validation_trials,
            mine: 0,
            mine_pool: 0,
        },
    }
}

fn same(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y)
}

#[test]
fn round_trials_start_on_the_policys_own_rollout_and_retarget_as_asked() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let (policy, _) = train(&task, &small(0, 0)).unwrap();
    // Still targets (a moving one starts where it has gone: the next test).
    let trials: Vec<_> = task
        .sample_trials(3, 6)
        .into_iter()
        .map(|t| Trial::still(t.q0, t.v0, t.target))
        .collect();
    let steps = 2 * task.horizon;
    let rollouts: Vec<_> = trials
        .iter()
        .map(|t| rollout_states(&task, &policy, t, steps).unwrap())
        .collect();
    for r in &rollouts {
        assert_eq!(r.len(), steps, "one state per step before its control");
    }
    let mut opts = small(1, 0).closed_loop;
    opts.starts = 3;
    for (retarget, expect_same) in [(0.0, true), (1.0, false)] {
        opts.retarget = retarget;
        let (new, retargeted) = round_trials(&task, &policy, &trials, &opts, 3, 1).unwrap();
        assert_eq!(new.len(), 3 * trials.len());
        assert_eq!(retargeted, if expect_same { 0 } else { new.len() });
        let again = round_trials(&task, &policy, &trials, &opts, 3, 1)
            .unwrap()
            .0;
        assert_eq!(new, again, "deterministic for (seed, round)");
        let other = round_trials(&task, &policy, &trials, &opts, 3, 2)
            .unwrap()
            .0;
        assert_ne!(new, other, "another round draws other starts");
        for (k, t) in new.iter().enumerate() {
            let i = k / 3;
            let on_rollout = rollouts[i]
                .iter()
                .skip(1)
                .any(|(q, v)| same(q, &t.q0) && same(v, &t.v0));
            assert!(
                on_rollout,
                "start {k} is not a state of trial {i}'s rollout"
            );
            assert_eq!(t.target == trials[i].target, expect_same, "start {k}");
        }
        // Starts are taken from a moving arm, not only from rest.
        assert!(new
            .iter()
            .any(|t| t.v0.iter().map(|x| x.abs()).sum::<f64>() > 1e-3));
    }
}

/// Failure mining: the mined starts are states of the pool rollouts that end farthest from their
/// targets, `starts` from each of the `mine` worst, with their own targets; off, there are none.
#[test]
fn mined_trials_start_on_the_worst_rollouts_of_the_pool() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let (policy, _) = train(&task, &small(0, 0)).unwrap();
    let mut opts = small(1, 0).closed_loop;
    assert!(mined_trials(&task, &policy, &opts, 3, 1)
        .unwrap()
        .is_empty());
    opts.mine = 3;
    opts.mine_pool = 2;
    assert!(opts.check().is_err(), "more mined than the pool holds");
    opts.mine_pool = 12;
    opts.check().unwrap();
    let steps = opts.rollout_len(task.horizon);
    let pool = mining_pool(&task, &opts, 3, 1);
    assert_eq!(pool.len(), 12);
    assert!(
        !task.sample_trials(3, 12).contains(&pool[0]),
        "the pool is apart from the training trials"
    );
    let rollouts: Vec<_> = pool
        .iter()
        .map(|t| rollout_states(&task, &policy, t, steps).unwrap())
        .collect();
    // The end distance of each pool rollout, from its last state after its last control.
    let ends: Vec<f64> = pool
        .iter()
        .map(|t| {
            let mut ctl = trainer::policy::TaskController::new(&task, &policy).unwrap();
            trainer::eval::rollout_cost_steps(&task, t, steps, |k, q, v, u| {
                ctl.control_at(t, task.h, k, q, v, u)?;
                Ok(())
            })
            .unwrap()
            .1
        })
        .collect();
    let mut order: Vec<usize> = (0..pool.len()).collect();
    order.sort_by(|&a, &b| ends[b].total_cmp(&ends[a]).then(a.cmp(&b)));
    let worst = &order[..3];
    let mined = mined_trials(&task, &policy, &opts, 3, 1).unwrap();
    assert_eq!(mined.len(), 3 * opts.starts);
    assert_eq!(mined, mined_trials(&task, &policy, &opts, 3, 1).unwrap());
    for (k, t) in mined.iter().enumerate() {
        let i = worst[k / opts.starts];
        let step = rollouts[i]
            .iter()
            .position(|(q, v)| same(q, &t.q0) && same(v, &t.v0))
            .unwrap_or_else(|| panic!("mined start {k} is not on pool rollout {i}"));
        assert!(step > 0);
        assert_eq!(t.target, pool[i].target_at(task.h, step));
        assert_eq!(t.target_velocity, pool[i].target_velocity);
    }
    println!("pool end distances {ends:?}, the worst three {worst:?}");
}

/// A moving target: a start taken at step `t` of the rollout keeps the target's velocity and
/// starts from where the target is at `t` (the rollout moved it as the optimizer would).
#[test]
fn round_trials_of_a_moving_target_start_where_it_has_gone() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let (policy, _) = train(&task, &small(0, 0)).unwrap();
    let mut trials = task.sample_trials(3, 4);
    for (i, t) in trials.iter_mut().enumerate() {
        t.target_velocity = [0.02 * i as f64, -0.05, 0.03];
    }
    let mut opts = small(1, 0).closed_loop;
    opts.retarget = 0.0;
    let (new, _) = round_trials(&task, &policy, &trials, &opts, 3, 1).unwrap();
    assert_eq!(new.len(), 2 * trials.len());
    for (k, t) in new.iter().enumerate() {
        let trial = &trials[k / 2];
        let states = rollout_states(&task, &policy, trial, opts.rollout_len(task.horizon)).unwrap();
        let step = states
            .iter()
            .position(|(q, v)| same(q, &t.q0) && same(v, &t.v0))
            .expect("a state of the rollout");
        assert!(step > 0);
        assert_eq!(t.target_velocity, trial.target_velocity);
        assert_eq!(
            t.target,
            trial.target_at(task.h, step),
            "start {k} at step {step}"
        );
    }
}

/// The gains of a trajectory that starts from a moving state of the policy's rollout, against
/// the first control re-optimized from perturbed states (central differences).
#[test]
fn gains_from_a_moving_start_predict_the_reoptimized_control() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let (policy, _) = train(&task, &small(0, 0)).unwrap();
    let trial = task.sample_trials(5, 1).pop().unwrap();
    let states = rollout_states(&task, &policy, &trial, task.horizon).unwrap();
    // The fastest state of the rollout.
    let (q0, v0) = states
        .iter()
        .max_by(|a, b| {
            let s = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>();
            s(&a.1).total_cmp(&s(&b.1))
        })
        .unwrap()
        .clone();
    let speed = v0.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!(speed > 0.1, "the rollout never moved ({speed} rad/s)");
    let moving = Trial::still(q0, v0, task.sample_trials(6, 1)[0].target);
    let p = task.problem(&moving);
    let s = solve(&p, None, &common::tight()).unwrap();
    assert!(s.converged);
    let gains = feedback_gains(&p, &s).unwrap();
    let worst = common::worst_gain_error(&p, &s, &gains, &[0, 30]);
    println!("moving start ({speed:.2} rad/s): worst relative gain error {worst:e}");
    assert!(worst < 1e-3, "worst relative gain error {worst:e}");
}

#[test]
fn rounds_add_the_new_trajectories_and_validation_keeps_the_best_round() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let (_, plain) = train(&task, &small(0, 0)).unwrap();
    assert!(plain.closed_loop.is_empty() && plain.chosen_round.is_none());
    let (policy, report) = train(&task, &small(2, 8)).unwrap();
    assert_eq!(report.closed_loop.len(), 2);
    let t = task.horizon;
    let mut samples = plain.samples;
    for r in &report.closed_loop {
        assert_eq!(r.new_trials, 12, "2 starts from each of 6 trials");
        samples += (r.new_trials - r.failed) * t;
        assert_eq!(r.samples, samples, "round {}", r.round);
        assert!(r.control_loss.is_finite() && r.gain_loss.is_finite());
    }
    assert_eq!(report.samples, samples);
    // Round 0 is the plain fit: the same network, so the same validation cost.
    let validation = task.sample_trials(u64::MAX - 3, 8);
    let (plain_policy, _) = train(&task, &small(0, 0)).unwrap();
    let plain_cost = mean_cost(&task, &plain_policy, &validation).unwrap();
    assert_eq!(report.plain_validation_cost, Some(plain_cost));
    let costs: Vec<f64> = std::iter::once(plain_cost)
        .chain(
            report
                .closed_loop
                .iter()
                .map(|r| r.validation_cost.unwrap()),
        )
        .collect();
    let chosen = report.chosen_round.expect("validation chooses a round");
    let best = costs.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(costs[chosen], best, "round {chosen} of {costs:?}");
    // The policy returned is the chosen round's network.
    assert_eq!(mean_cost(&task, &policy, &validation).unwrap(), best);
    let hp = &policy.meta().training.hyperparameters;
    assert_eq!(hp["closed_loop"]["rounds"], 2);
}

#[test]
fn bad_closed_loop_options_are_refused_with_a_reason() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    for (edit, expect) in [
        (
            (|o: &mut ClosedLoopOptions| o.retarget = 1.5) as fn(&mut ClosedLoopOptions),
            "retarget",
        ),
        (|o| o.retarget = f64::NAN, "retarget"),
        (|o| o.starts = 0, "start state"),
        (|o| o.fit_iterations = 0, "L-BFGS"),
    ] {
        let mut opts = small(1, 0);
        edit(&mut opts.closed_loop);
        let err = train(&task, &opts).unwrap_err().to_string();
        assert!(err.contains(expect), "{err}");
    }
    let out = trainer()
        .args([
            "train",
            "--task",
            "arm",
            "--method",
            "admm",
            "--closed-loop-rounds",
            "2",
            "--out",
        ])
        .arg(tmp_dir("closed_loop").join("x.safetensors"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--closed-loop-rounds applies to"), "{err}");
}

#[test]
fn the_cli_runs_rounds_from_the_flag_and_from_the_task_file() {
    let dir = tmp_dir("closed_loop_cli");
    let file = dir.join("p.safetensors");
    // `trainer train --task TASK EXTRA…` on a small run without validation: its JSON report.
    let train = |task: &str, extra: &[&str]| -> serde_json::Value {
        let out = run_ok(
            trainer()
                .args(["train", "--task", task])
                .args(extra)
                .args(["--trials", "4", "--max-iterations", "20"])
                .args([
                    "--closed-loop-fit-iterations",
                    "5",
                    "--closed-loop-validation",
                    "0",
                ])
                .args(["--json", "--out"])
                .arg(&file),
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let report = train("nlink", &["--links", "2", "--closed-loop-rounds", "1"]);
    assert_eq!(
        report["closed_loop"].as_array().unwrap().len(),
        1,
        "{report}"
    );
    assert!(
        report.get("chosen_round").is_none(),
        "no validation: {report}"
    );
    // The task file's `training.closed_loop_rounds` is the default.
    let tasks = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tasks"));
    let urdf = tasks.join("../robots/nlink_2.urdf").display().to_string();
    let toml = std::fs::read_to_string(tasks.join("nlink2.toml"))
        .unwrap()
        .replace("../robots/nlink_2.urdf", &urdf)
        + "\n[training]\nclosed_loop_rounds = 1\n";
    let task_file = dir.join("nlink2_closed_loop.toml");
    std::fs::write(&task_file, &toml).unwrap();
    let report = train(task_file.to_str().unwrap(), &[]);
    assert_eq!(
        report["closed_loop"].as_array().unwrap().len(),
        1,
        "{report}"
    );
}
