//! The `trainer` command line as a user runs it.

mod common;

use common::{run_ok, tmp_dir, trainer};

#[test]
fn optimize_json_summary_has_the_documented_fields() {
    let out = run_ok(trainer().args(["optimize", "--task", "arm", "--seed", "3", "--json"]));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "one line: {text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in ["cost", "task_error", "iterations", "seconds"] {
        assert!(v[key].is_number(), "missing {key}: {v}");
    }
    assert!(v["cost"].as_f64().unwrap() > 0.0);
    assert!(v["task_error"].as_f64().unwrap() < 0.05);
    assert_eq!(v["converged"], true);
}

#[test]
fn optimize_out_writes_states_controls_and_gains_of_the_documented_shapes() {
    let dir = tmp_dir("cli");
    let path = dir.join("traj.json");
    run_ok(
        trainer()
            .args(["optimize", "--task", "nlink", "--links", "5", "--out"])
            .arg(&path),
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(v["h"], 0.02);
    let states = v["states"].as_array().unwrap();
    let controls = v["controls"].as_array().unwrap();
    let gains = v["gains"].as_array().unwrap();
    assert_eq!(states.len(), 101);
    assert!(states.iter().all(|s| s.as_array().unwrap().len() == 10));
    assert_eq!(controls.len(), 100);
    assert!(controls.iter().all(|u| u.as_array().unwrap().len() == 5));
    assert_eq!(gains.len(), 100);
    for k in gains {
        let rows = k.as_array().unwrap();
        assert_eq!(rows.len(), 5);
        assert!(rows.iter().all(|r| r.as_array().unwrap().len() == 10));
    }
    assert_eq!(v["joint_names"].as_array().unwrap().len(), 5);
    std::fs::remove_dir_all(&dir).ok();
}

/// Bad arguments: one clear line on stderr and a non-zero exit, never a panic.
#[test]
fn bad_arguments_give_one_clear_line_and_fail() {
    let dir = tmp_dir("cli-bad");
    // A ball task file with an impossible number.
    let bad_ball = dir.join("bad_ball.toml");
    std::fs::write(
        &bad_ball,
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../tasks/ball.toml"))
            .unwrap()
            .replace("radius = 0.1", "radius = -0.1"),
    )
    .unwrap();
    let broken = dir.join("broken.urdf");
    std::fs::write(&broken, "<robot name=\"x\"><link name=\"a\"></robot").unwrap();
    let missing = dir.join("missing.urdf");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["optimize".into(), "--task".into(), "walker".into()],
            "walker",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "0".into(),
            ],
            "at least 1 link",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "-3".into(),
            ],
            "-3",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "arm".into(),
                "--links".into(),
                "3".into(),
            ],
            "--links",
        ),
        (
            vec![
                "optimize".into(),
                "--urdf".into(),
                missing.display().to_string(),
            ],
            "cannot read URDF",
        ),
        (
            vec![
                "optimize".into(),
                "--urdf".into(),
                broken.display().to_string(),
            ],
            "invalid URDF",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "nlink".into(),
                "--links".into(),
                "3".into(),
                "--urdf".into(),
                "robots/arm.urdf".into(),
            ],
            "task link `tip`",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "swimmer".into(),
                "--links".into(),
                "3".into(),
            ],
            "--links",
        ),
        (
            vec![
                "optimize".into(),
                "--task".into(),
                "ball".into(),
                "--urdf".into(),
                "robots/arm.urdf".into(),
            ],
            "the ball is the trainer's own model",
        ),
        (
            vec![
                "train".into(),
                "--task".into(),
                bad_ball.display().to_string(),
                "--out".into(),
                dir.join("x.safetensors").display().to_string(),
            ],
            "model.radius: -0.1 must be positive",
        ),
        (
            vec![
                "compare".into(),
                "--task".into(),
                "nlink2".into(),
                "--hidden".into(),
                "10,0".into(),
            ],
            "hidden layer widths must be positive",
        ),
        (
            vec![
                "compare".into(),
                "--task".into(),
                "nlink2".into(),
                "--alpha=-1".into(),
            ],
            "α must be finite and ≥ 0",
        ),
    ];
    for (args, needle) in cases {
        let out = trainer()
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line:\n{err}"
        );
        assert!(err.contains(needle), "{args:?}: `{needle}` not in: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The trajectory file of `optimize --task arm --seed 3` with extra arguments.
fn arm_trajectory(dir: &std::path::Path, tag: &str, extra: &[&str]) -> serde_json::Value {
    let path = dir.join(format!("{tag}.json"));
    run_ok(
        trainer()
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .args(["optimize", "--task", "arm", "--seed", "3"])
            .args(extra)
            .arg("--out")
            .arg(&path),
    );
    serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap()
}

fn rows(v: &serde_json::Value, key: &str) -> Vec<Vec<f64>> {
    v[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

/// `--urdf FILE` is read and used: the shipped file given by path is the built-in robot bit for
/// bit; the arm re-described with rotated frames is the same robot, so the same optimum; a
/// heavier forearm is another robot, so another optimum.
#[test]
fn urdf_by_path_is_read_and_used() {
    let dir = tmp_dir("cli-urdf");
    let builtin = arm_trajectory(&dir, "builtin", &[]);
    let by_path = arm_trajectory(&dir, "by-path", &["--urdf", "robots/arm.urdf"]);
    for key in ["states", "controls", "gains", "cost", "iterations"] {
        assert_eq!(
            builtin[key], by_path[key],
            "{key} differs with --urdf robots/arm.urdf"
        );
    }
    let rotated = arm_trajectory(&dir, "rotated", &["--urdf", "tests/data/arm_rotated.urdf"]);
    assert_eq!(rotated["converged"], true);
    let (c0, c1) = (
        builtin["cost"].as_f64().unwrap(),
        rotated["cost"].as_f64().unwrap(),
    );
    assert!((c0 - c1).abs() < 1e-8 * c0, "cost {c0} vs {c1}");
    for key in ["states", "controls"] {
        let (a, b) = (rows(&builtin, key), rows(&rotated, key));
        let worst = a
            .iter()
            .flatten()
            .zip(b.iter().flatten())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "{key} of the rotated arm differ by {worst}");
    }
    let arm = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/arm.urdf"))
        .unwrap();
    let heavy = arm.replace("<mass value=\"1.2\"/>", "<mass value=\"2.4\"/>");
    assert_ne!(heavy, arm);
    let heavy_path = dir.join("heavy.urdf");
    std::fs::write(&heavy_path, heavy).unwrap();
    let heavy = arm_trajectory(&dir, "heavy", &["--urdf", heavy_path.to_str().unwrap()]);
    let c2 = heavy["cost"].as_f64().unwrap();
    assert!(
        (c2 - c0).abs() > 1e-3 * c0,
        "a heavier forearm left the cost at {c2} ({c0})"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `train --method admm --config FILE` takes every hyper-parameter from the file: the policy is
/// bit for bit the one the library trains with those options (not with the flags' values, which
/// are given too and differ), and its provenance records them.
#[test]
fn admm_config_file_fields_take_effect() {
    use trainer::admm::{train_admm, AdmmOptions};
    use trainer::task::{Task, TaskKind};
    let dir = tmp_dir("cli-admm-config");
    let config = dir.join("admm.toml");
    std::fs::write(
        &config,
        "trials = 2\nseed = 7\nhidden = [5]\nalpha = 0.5\nrho = 0.05\nkappa = 0.01\n\
         control_scale = 0.5\niterations = 2\ntolerance = 0.0\nfirst_fit_iterations = 20\n\
         fit_iterations = 7\ngains = \"admm-problem\"\ngain_fallback = \"shifted\"\n\
         rho_schedule = \"balanced\"\nrho_factor = 3.0\nrho_max = 0.5\nbalance_mu = 2.0\nvalidation_trials = 3\n",
    )
    .unwrap();
    let out = dir.join("admm.safetensors");
    let run = run_ok(
        trainer()
            .args([
                "train", "--task", "nlink", "--links", "2", "--method", "admm",
            ])
            .args([
                "--trials", "3", "--seed", "1", "--hidden", "4,4", "--rho", "0.2",
            ])
            .arg("--config")
            .arg(&config)
            .arg("--json")
            .arg("--out")
            .arg(&out),
    );
    let report: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&run.stdout).trim()).unwrap();
    assert_eq!(report["iterations"].as_array().unwrap().len(), 2);
    let cli = msgs::policy::Policy::read(&out).unwrap();
    let t = &cli.meta().training;
    assert_eq!((t.trials, t.seed, t.samples), (2, 7, 200));
    let hp = &t.hyperparameters;
    for (key, want) in [
        ("alpha", 0.5),
        ("rho", 0.05),
        ("kappa", 0.01),
        ("control_scale", 0.5),
        ("tolerance", 0.0),
        ("rho_factor", 3.0),
        ("rho_max", 0.5),
        ("balance_mu", 2.0),
    ] {
        assert_eq!(hp[key].as_f64(), Some(want), "{key}: {hp}");
    }
    assert_eq!(hp["hidden"], serde_json::json!([5]));
    assert_eq!(hp["iterations"], 2);
    assert_eq!(
        (&hp["gains"], &hp["gain_fallback"], &hp["rho_schedule"]),
        (
            &serde_json::json!("admm-problem"),
            &serde_json::json!("shifted"),
            &serde_json::json!("balanced")
        )
    );
    let opts = AdmmOptions {
        trials: 2,
        seed: 7,
        hidden: vec![5],
        alpha: 0.5,
        rho: 0.05,
        kappa: 0.01,
        control_scale: 0.5,
        iterations: 2,
        tolerance: 0.0,
        first_fit_iterations: 20,
        fit_iterations: 7,
        gains: trainer::admm::GainTargets::AdmmProblem,
        gain_fallback: trainer::admm::GainFallback::Shifted,
        rho_schedule: trainer::admm::RhoSchedule::Balanced,
        rho_factor: 3.0,
        rho_max: 0.5,
        balance_mu: 2.0,
        validation_trials: 3,
    };
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let (lib, _) = train_admm(&task, &opts, |_| {}).unwrap();
    assert_eq!(
        cli.layers(),
        lib.layers(),
        "the file's options were not all used"
    );
    // One L-BFGS iteration fewer in the warm-started fits is another network. Without the
    // validation rule, so that the last iterate is returned (with it, the first regression,
    // which the fits do not touch, may be the best).
    let last = AdmmOptions {
        validation_trials: 0,
        ..opts.clone()
    };
    let (all, _) = train_admm(&task, &last, |_| {}).unwrap();
    let (fewer, _) = train_admm(
        &task,
        &AdmmOptions {
            fit_iterations: 6,
            ..last.clone()
        },
        |_| {},
    )
    .unwrap();
    assert_ne!(fewer.layers(), all.layers());
    // An unknown or mistyped field is refused by name, on one line.
    std::fs::write(&config, "trials = 2\nrhoo = 0.05\n").unwrap();
    let bad = trainer()
        .args([
            "train", "--task", "nlink", "--links", "2", "--method", "admm",
        ])
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        err.contains("invalid config") && err.contains("rhoo"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `--links` goes up to 50, as documented: the command line's `--links 50` builds the generated
/// 50-link arm, whose trajectory problem the optimizer solves (on a 10-step horizon: the full
/// 100-step `trainer optimize --links 50` takes minutes in the test profile); 51 is refused by
/// the binary with the limit named, on one line.
#[test]
fn fifty_links_work_and_fifty_one_are_refused() {
    use clap::Parser;
    use trainer::cli::{Cli, Command};
    use trainer::model::Model;
    use trainer::task::H;
    use trainer::trajopt::{solve, Problem, SolverOptions};
    let cli =
        Cli::try_parse_from(["trainer", "optimize", "--task", "nlink", "--links", "50"]).unwrap();
    let Command::Optimize(args) = cli.command else {
        panic!("not optimize")
    };
    let task = args.task.task().unwrap();
    assert_eq!(task.name, "nlink50");
    assert_eq!(task.model.dof(), 50);
    let trial = task.sample_trials(0, 1).remove(0);
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, 10);
    let sol = solve(&p, None, &SolverOptions::default()).unwrap();
    println!(
        "nlink50, 10 steps: cost {:.4e} in {} iterations, converged {}",
        sol.cost, sol.iterations, sol.converged
    );
    assert!(sol.converged && sol.cost.is_finite());
    assert_eq!(sol.states.len(), 11);
    assert!(sol.states.iter().all(|x| x.len() == 100));

    let bad = trainer()
        .args(["optimize", "--task", "nlink", "--links", "51"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.contains("at most 50 links") && err.contains("51"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// `train --trajectories DIR` twice: the second run solves nothing, says so, and trains the
/// same network (same losses, same evaluation to the last digit).
#[test]
fn train_with_a_trajectory_cache_solves_each_trial_once() {
    let dir = tmp_dir("cli-cache");
    let cache = dir.join("trajectories");
    let train = |out: &str, json: bool| {
        let mut cmd = trainer();
        cmd.args([
            "train",
            "--task",
            "nlink2",
            "--trials",
            "5",
            "--max-iterations",
            "40",
            "--trajectories",
        ])
        .arg(&cache)
        .arg("--out")
        .arg(dir.join(out));
        if json {
            cmd.arg("--json");
        }
        String::from_utf8(run_ok(&mut cmd).stdout).unwrap()
    };
    let first = train("a.safetensors", false);
    assert!(
        first.contains("0 trials from it, 5 solved and stored"),
        "{first}"
    );
    let second: serde_json::Value = serde_json::from_str(&train("b.safetensors", true)).unwrap();
    assert_eq!(second["trajectory_cache"]["hits"], 5, "{second}");
    assert_eq!(second["trajectory_cache"]["misses"], 0, "{second}");
    let eval = |p: &str| {
        run_ok(
            trainer()
                .args(["eval", "--trials", "10", "--json", "--policy"])
                .arg(dir.join(p)),
        )
        .stdout
    };
    assert_eq!(eval("a.safetensors"), eval("b.safetensors"));
    std::fs::remove_dir_all(&dir).ok();
}
