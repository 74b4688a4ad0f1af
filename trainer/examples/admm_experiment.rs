//! The measurements of `docs/decisions/011-admm-gains-and-rho.md`: ADMM against Regression+Gains on
//! one task, for several training seeds, from one ADMM configuration.
//!
//! ```sh
//! cargo run --release -p trainer --example admm_experiment -- CONFIG.toml \
//!     [--task arm] [--seeds 0,7,13] [--test-trials 1000] [--curve-trials 200] [--test-seed 99] \
//!     [--gain-trials 20] [--optimal-trials 0]
//! ```
//!
//! `CONFIG.toml` holds `AdmmOptions` fields (as `trainer train --method admm --config`); its
//! `seed` is replaced by each of `--seeds`. Regression+Gains is ADMM's first regression (the same
//! trials, initialization and L-BFGS budget as `trainer train --method regression-gains`). For
//! each seed one JSON line goes to stdout: both policies' expected cost and final distance on
//! `--test-trials` fresh trials of `--test-seed`, the expected cost after every ADMM iteration on
//! the first `--curve-trials` of them, every iteration's record, and Fig. 7's gain figure: the
//! mean shoulder gain `∂u₀/∂q₀` along `--gain-trials` optimal test trajectories, optimal and of
//! each network. `--optimal-trials K` first prints the mean cost of the optimal trajectories of
//! the first K test trials (the head-room of any policy). `curve[0]` is Regression+Gains.

use anyhow::{bail, Context, Result};
use msgs::policy::Policy;
use serde_json::json;
use trainer::admm::{train_admm_observed, AdmmOptions, Progress};
use trainer::eval::evaluate;
use trainer::model::Model;
use trainer::task::{Task, TaskKind, H, T};
use trainer::trajopt::{feedback_gains, solve, Problem, SolverOptions};

/// Mean `∂u₀/∂q₀` along optimal test trajectories: the optimum's, and each policy's at the
/// same states.
fn shoulder_gains(task: &Task, policies: &[&Policy], seed: u64, count: usize) -> Result<Vec<f64>> {
    let n = task.model.dof();
    let mut sums = vec![0.0; 1 + policies.len()];
    let mut jac = vec![0.0; n * 2 * n];
    let mut u = vec![0.0; n];
    for trial in task.sample_trials(seed, count) {
        let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
        let s = solve(&p, None, &SolverOptions::default())?;
        let g = feedback_gains(&p, &s)?;
        for (k_t, x) in g.iter().zip(&s.states) {
            sums[0] += k_t[0][0];
            for (k, pol) in policies.iter().enumerate() {
                pol.evaluator().control_and_jacobian(
                    &x[..n],
                    &x[n..],
                    &trial.target,
                    &mut u,
                    &mut jac,
                )?;
                sums[1 + k] += jac[0];
            }
        }
    }
    Ok(sums.iter().map(|x| x / (count * T) as f64).collect())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(config) = args.first() else {
        bail!("usage: admm_experiment CONFIG.toml [--task arm|nlinkN] [--seeds 0,7,13] [--test-trials N] [--curve-trials N] [--test-seed S] [--gain-trials N]");
    };
    let mut opts: AdmmOptions = toml::from_str(
        &std::fs::read_to_string(config).with_context(|| format!("cannot read {config}"))?,
    )
    .with_context(|| format!("invalid config {config}"))?;
    let flag = |name: &str, default: &str| -> String {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| default.to_string())
    };
    let kind = match flag("--task", "arm").as_str() {
        "arm" => TaskKind::Arm,
        other => match other.strip_prefix("nlink") {
            Some(n) => TaskKind::Nlink { links: n.parse()? },
            None => bail!("unknown task {other}"),
        },
    };
    let seeds: Vec<u64> = flag("--seeds", "0,7,13")
        .split(',')
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    let test_trials: usize = flag("--test-trials", "1000").parse()?;
    let curve_trials: usize = flag("--curve-trials", "200").parse()?;
    let test_seed: u64 = flag("--test-seed", "99").parse()?;
    let gain_trials: usize = flag("--gain-trials", "20").parse()?;
    let optimal_trials: usize = flag("--optimal-trials", "0").parse()?;
    let task = Task::new(kind)?;
    if optimal_trials > 0 {
        // The head-room: the optimal trajectories' mean cost on the first test trials (what a
        // policy that reproduced the optimizer exactly would score) beside the policies' there.
        let mut sum = 0.0;
        for trial in task.sample_trials(test_seed, optimal_trials) {
            let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
            sum += solve(&p, None, &SolverOptions::default())?.cost;
        }
        let mean = sum / optimal_trials as f64;
        eprintln!(
            "optimal trajectories: mean cost {mean:.4e} on the first {optimal_trials} test trials"
        );
        println!(
            "{}",
            json!({ "optimal_trials": optimal_trials, "optimal_cost": mean })
        );
    }
    for seed in seeds {
        opts.seed = seed;
        let mut first = None;
        let mut curve = Vec::new();
        let mut records = Vec::new();
        let mut eval_error = None;
        let (admm, report) = train_admm_observed(&task, &opts, |p| match p {
            Progress::FirstFit(pol) => {
                match evaluate(&task, pol, test_seed, curve_trials) {
                    Ok(e) => curve.push(e.expected_cost),
                    Err(e) => eval_error = Some(e),
                }
                first = Some(pol.clone())
            }
            Progress::Iteration(r, pol) => {
                match evaluate(&task, pol, test_seed, curve_trials) {
                    Ok(e) => curve.push(e.expected_cost),
                    Err(e) => eval_error = Some(e),
                }
                records.push(serde_json::to_value(r).unwrap_or_default());
                eprintln!(
                    "seed {seed} iteration {}: L {:.4e} R {:.3e} primal {:.3e} dual {:.3e} ρ {:.3e} fallbacks {} taught ∂u0/∂q {:.2?} (4) {:.2?} task {:.2?}; test cost ({curve_trials}) {:.4e}",
                    r.iteration, r.task_cost, r.reconstruction_cost, r.primal_residual, r.dual_residual, r.rho,
                    r.gain_fallbacks, r.taught_gain_q0, r.admm_problem_gain_q0, r.task_gain_q0,
                    curve.last().copied().unwrap_or(f64::NAN)
                );
            }
        })?;
        if let Some(e) = eval_error {
            return Err(e);
        }
        let rg = first.context("no first fit")?;
        let e_rg = evaluate(&task, &rg, test_seed, test_trials)?;
        let e_admm = evaluate(&task, &admm, test_seed, test_trials)?;
        let gains = shoulder_gains(&task, &[&rg, &admm], test_seed, gain_trials)?;
        let line = json!({
            "task": kind.name(), "seed": seed, "test_seed": test_seed, "test_trials": test_trials,
            "regression_gains": { "expected_cost": e_rg.expected_cost, "task_error": e_rg.task_error },
            "admm": { "expected_cost": e_admm.expected_cost, "task_error": e_admm.task_error },
            "ratio": e_admm.expected_cost / e_rg.expected_cost,
            "curve_trials": curve_trials, "curve": curve,
            "shoulder_gain": { "optimal": gains[0], "regression_gains": gains[1], "admm": gains[2] },
            "seconds": { "initial_trajectories": report.initial_trajectory_seconds,
                         "first_regression": report.first_regression_seconds, "admm_total": report.total_seconds },
            "chosen_iteration": report.chosen_iteration,
            "first_fit_validation_cost": report.first_fit_validation_cost,
            "iterations": records,
        });
        eprintln!(
            "seed {seed}: Regression+Gains {:.4e}, ADMM {:.4e} (ratio {:.3}); shoulder gain optimal {:.2}, R+G {:.2}, ADMM {:.2}; {:.0} s",
            e_rg.expected_cost, e_admm.expected_cost, e_admm.expected_cost / e_rg.expected_cost,
            gains[0], gains[1], gains[2], report.total_seconds
        );
        println!("{line}");
    }
    Ok(())
}
