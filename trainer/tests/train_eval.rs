//! `trainer train` and `trainer eval` end to end, on small problems: the policy file is written
//! and readable, evaluation is reproducible from its seed, a broken file is refused, and on the
//! arm the gains make the learned controller better (paper section V-A, at reduced size).

mod common;

use common::{run_ok, tmp_dir, trainer};

use trainer::eval::evaluate;
use trainer::task::{Task, TaskKind};
use trainer::train::{train, Method, TrainOptions};

fn tmp(name: &str) -> std::path::PathBuf {
    tmp_dir("train").join(name)
}

#[test]
fn train_writes_a_policy_that_eval_reads_reproducibly() {
    let file = tmp("nlink2.safetensors");
    let out = run_ok(
        trainer()
            .args([
                "train",
                "--task",
                "nlink",
                "--links",
                "2",
                "--trials",
                "6",
                "--max-iterations",
                "60",
                "--json",
                "--out",
            ])
            .arg(&file),
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["samples"], 600);
    assert!(report["control_loss"].as_f64().unwrap().is_finite());
    let policy = msgs::policy::Policy::read(&file).unwrap();
    assert_eq!(policy.meta().task, "nlink2");
    assert_eq!(policy.meta().training.method, "regression-gains");
    assert_eq!(policy.meta().joint_names, ["joint0", "joint1"]);
    let eval = |seed: &str| {
        let out = run_ok(
            trainer()
                .args([
                    "eval", "--trials", "20", "--json", "--seed", seed, "--policy",
                ])
                .arg(&file),
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let (a, b, c) = (eval("3"), eval("3"), eval("4"));
    for key in ["expected_cost", "task_error", "trials"] {
        assert!(a[key].is_number(), "{key} missing: {a}");
    }
    assert_eq!(a, b, "same seed, same numbers");
    assert_ne!(
        a["expected_cost"], c["expected_cost"],
        "another seed, other trials"
    );
}

#[test]
fn eval_refuses_a_corrupted_policy_file_with_one_line() {
    let file = tmp("corrupt.safetensors");
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = TrainOptions {
        method: Method::Regression,
        trials: 2,
        seed: 1,
        hidden: vec![4],
        alpha: 0.0,
        max_iterations: 5,
        closed_loop: Default::default(),
    };
    let (policy, _) = train(&task, &opts).unwrap();
    let mut bytes = policy.to_bytes().unwrap();
    let last = bytes.len() - 3;
    bytes[last] ^= 1;
    std::fs::write(&file, &bytes).unwrap();
    let out = trainer()
        .args(["eval", "--policy"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("corrupted"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let out = trainer()
        .args(["eval", "--policy"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("truncated"));
}

/// Section V-A at reduced size (40 training trials, 300 test trials): fitting the gains too
/// must give a lower expected cost than fitting the controls alone. The full-size comparison
/// (100 trials, 1000 test trials) is in the closing note of the regression issue.
#[test]
fn on_the_arm_regression_with_gains_beats_plain_regression() {
    let task = Task::new(TaskKind::Arm).unwrap();
    let run = |method, alpha| {
        let opts = TrainOptions {
            method,
            trials: 40,
            seed: 0,
            hidden: vec![10, 10],
            alpha,
            max_iterations: 400,
            closed_loop: Default::default(),
        };
        let (policy, _) = train(&task, &opts).unwrap();
        evaluate(&task, &policy, 1, 300).unwrap()
    };
    let plain = run(Method::Regression, 0.0);
    let gains = run(Method::RegressionGains, 1.0);
    println!("regression {plain:?}\nregression-gains {gains:?}");
    assert!(
        gains.expected_cost < plain.expected_cost,
        "regression-gains {} ≥ regression {}",
        gains.expected_cost,
        plain.expected_cost
    );
}

/// Training is reproducible from its seed, bit for bit, whatever the number of threads.
#[test]
fn training_is_bitwise_reproducible_across_thread_counts() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 10,
        seed: 4,
        hidden: vec![6, 6],
        alpha: 1.0,
        max_iterations: 80,
        closed_loop: Default::default(),
    };
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| train(&task, &opts).unwrap().0)
    };
    let (a, b, c) = (run(1), run(2), run(2));
    assert_eq!(a.layers(), b.layers(), "1 vs 2 threads");
    assert_eq!(b.layers(), c.layers(), "two runs on 2 threads");
    assert_eq!(a.normalization(), b.normalization());
}

/// A training run survives a trial that fails (here: one whose target is not finite, which the
/// solver refuses, deterministically): the trial is skipped, named and counted in the report and
/// in the policy's metadata; more than 5 % failing fails the run, naming the first.
#[test]
fn a_failed_training_trial_is_skipped_and_counted_up_to_five_percent() {
    use trainer::train::{train_on_trials, MAX_FAILED_FRACTION};
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 20,
        seed: 0,
        hidden: vec![4],
        alpha: 1.0,
        max_iterations: 5,
        closed_loop: Default::default(),
    };
    let mut trials = task.sample_trials(0, 20);
    trials[7].target[1] = f64::NAN;
    let (policy, report) = train_on_trials(&task, &opts, &trials).unwrap();
    assert_eq!(report.trials, 20);
    assert_eq!(report.failed_trials, 1);
    assert_eq!(report.failed.len(), 1);
    assert_eq!(report.failed[0].trial, 7);
    assert!(
        report.failed[0].reason.starts_with("solver: ")
            && report.failed[0].reason.contains("not finite"),
        "{:?}",
        report.failed[0]
    );
    assert_eq!(
        report.samples,
        19 * 100,
        "the failed trial gives no samples"
    );
    let results = &policy.meta().training.results;
    assert_eq!(results["failed_trials"], 1, "{results}");
    assert_eq!(results["failed"][0]["trial"], 7, "{results}");
    assert_eq!(policy.meta().training.trials, 20);

    // The same trials without the bad one: the report has no failure fields at all.
    let (policy, report) = train_on_trials(&task, &opts, &task.sample_trials(0, 20)).unwrap();
    assert_eq!(report.failed_trials, 0);
    let results = &policy.meta().training.results;
    assert!(results.get("failed_trials").is_none(), "{results}");
    assert!(results.get("failed").is_none(), "{results}");

    // 2 of 20 is 10 %: over the limit, the run fails and says why.
    const { assert!(2.0 > MAX_FAILED_FRACTION * 20.0) };
    trials[12].q0[0] = f64::INFINITY;
    let err = train_on_trials(&task, &opts, &trials)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("2 of 20 training trials failed") && err.contains("trial 7"),
        "{err}"
    );
}

/// `--trajectories DIR`: the second run takes every trial from the directory and gets the same
/// trajectories and gains, bit for bit, as solving them; a changed problem, a corrupt entry or
/// an entry of the wrong shape is solved again.
#[test]
fn the_trajectory_cache_returns_exactly_what_solving_gives() {
    use trainer::train::solve_all;
    use trainer::trajectory_cache::{CacheCounts, TrajectoryCache};
    let dir = tmp_dir("traj-cache").join("cache");
    std::fs::remove_dir_all(&dir).ok();
    let plain = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let trials = plain.sample_training_trials(5, 4);
    let solved = solve_all(&plain, &trials, 5);
    assert_eq!(solved.solved.len(), 4);
    let cached_task = |task: &Task| {
        let mut t = task.clone();
        t.trajectory_cache = Some(TrajectoryCache::open(&dir).unwrap());
        t
    };
    let counts = |t: &Task| t.trajectory_cache.as_ref().unwrap().counts();

    let first = cached_task(&plain);
    assert_eq!(solve_all(&first, &trials, 5).solved, solved.solved);
    assert_eq!(counts(&first), CacheCounts { hits: 0, misses: 4 });
    let files = || {
        let mut f: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        f.sort();
        f
    };
    assert_eq!(files().len(), 4, "one file per trial, no temporary left");

    let second = cached_task(&plain);
    assert_eq!(solve_all(&second, &trials, 5).solved, solved.solved);
    assert_eq!(counts(&second), CacheCounts { hits: 4, misses: 0 });

    // Another cost weight is another problem: solved (and stored beside the first).
    let mut heavier = plain.clone();
    heavier.weights.effort *= 2.0;
    let heavier = cached_task(&heavier);
    let other = solve_all(&heavier, &trials[..1], 5);
    assert_eq!(counts(&heavier), CacheCounts { hits: 0, misses: 1 });
    assert_ne!(other.solved[0].0.cost, solved.solved[0].0.cost);
    assert_eq!(files().len(), 5);

    // A corrupt entry and one with a state row missing: warned about, solved again, repaired.
    let entries = files();
    std::fs::write(&entries[0], "{\"context\": ").unwrap();
    let text = std::fs::read_to_string(&entries[1]).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let states = v["result"]["Ok"][0]["states"].as_array_mut().unwrap();
    states.pop();
    std::fs::write(&entries[1], v.to_string()).unwrap();
    let third = cached_task(&plain);
    assert_eq!(solve_all(&third, &trials, 5).solved, solved.solved);
    let n = counts(&third);
    assert_eq!(n.hits + n.misses, 4);
    assert!(n.misses >= 1 && n.misses <= 2, "{n:?}");
    let fourth = cached_task(&plain);
    assert_eq!(solve_all(&fourth, &trials, 5).solved, solved.solved);
    assert_eq!(counts(&fourth), CacheCounts { hits: 4, misses: 0 });

    // A failure is kept as one, and a trial the JSON cannot hold (NaN) bypasses the cache.
    let cache = TrajectoryCache::open(&dir).unwrap();
    let mut odd = trials[0].clone();
    odd.q0[0] += 0.25;
    cache.put(&plain, &odd, &Err("solver: test".into()));
    assert_eq!(cache.get(&plain, &odd), Some(Err("solver: test".into())));
    let mut bad = trials[0].clone();
    bad.target[0] = f64::NAN;
    let nan = cached_task(&plain);
    let got = solve_all(&nan, &[bad], 5);
    assert_eq!(got.failed.len(), 1);
    assert_eq!(counts(&nan), CacheCounts { hits: 0, misses: 0 });
    std::fs::remove_dir_all(&dir).ok();
}
