//! The training pipeline of the two regression methods of section V-A: solve the trials'
//! trajectory problems, collect controls and gains, fit the network, pack the policy.

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::model::Model;
use crate::policy::{build_policy, feature_map};
use crate::regression::{
    fit, fit_normalization, Architecture, Dataset, FitOptions, FitReport, LbfgsOptions, RawSample,
};
use crate::task::{Task, Trial, H, T};
use crate::trajopt::{feedback_gains, solve, Gains, Problem, Solution, SolverOptions};

/// The regression methods (ADMM is the paper's third).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Controls only (α = 0).
    Regression,
    /// Controls and gains (tangent propagation).
    RegressionGains,
}

impl Method {
    pub fn name(&self) -> &'static str {
        match self {
            Method::Regression => "regression",
            Method::RegressionGains => "regression-gains",
        }
    }
}

/// Hyper-parameters of a training run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainOptions {
    pub method: Method,
    pub trials: usize,
    pub seed: u64,
    pub hidden: Vec<usize>,
    /// α of eq. (8) for `regression-gains`.
    pub alpha: f64,
    pub max_iterations: usize,
}

/// Times and figures of a training run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    pub trials: usize,
    pub samples: usize,
    pub unconverged_trajectories: usize,
    pub trajectory_seconds: f64,
    pub regression_seconds: f64,
    pub lbfgs_iterations: usize,
    pub control_loss: f64,
    pub gain_loss: f64,
    pub mean_trajectory_cost: f64,
}

/// The checks every training method shares: some trials, positive layer widths, α ≥ 0.
pub fn check_network_options(trials: usize, hidden: &[usize], alpha: f64) -> anyhow::Result<()> {
    anyhow::ensure!(trials > 0, "at least one training trial is needed");
    anyhow::ensure!(
        hidden.iter().all(|&h| h > 0),
        "hidden layer widths must be positive"
    );
    anyhow::ensure!(
        alpha.is_finite() && alpha >= 0.0,
        "α must be finite and ≥ 0"
    );
    Ok(())
}

/// Solves every trial (in parallel) and computes its gains.
pub fn solve_trials(task: &Task, trials: &[Trial]) -> anyhow::Result<Vec<(Solution, Gains)>> {
    trials
        .par_iter()
        .map(|trial| {
            let p = Problem::for_trial(&task.model, trial, task.weights, H, T);
            let s = solve(&p, None, &SolverOptions::default())?;
            let g = feedback_gains(&p, &s)?;
            Ok((s, g))
        })
        .collect()
}

/// The training samples of solved trials: every step's state, target, control and gain.
pub fn samples(trials: &[Trial], solved: &[(Solution, Gains)]) -> Vec<RawSample> {
    samples_until(trials, solved, usize::MAX)
}

/// [`samples`] from the first `steps` steps of each trajectory only (the task file's
/// `training.sample_steps`).
pub fn samples_until(
    trials: &[Trial],
    solved: &[(Solution, Gains)],
    steps: usize,
) -> Vec<RawSample> {
    let mut out = Vec::new();
    for (trial, (s, gains)) in trials.iter().zip(solved) {
        let n = trial.q0.len();
        for t in 0..s.controls.len().min(steps) {
            let x = &s.states[t];
            out.push(RawSample {
                q: x[..n].to_vec(),
                v: x[n..].to_vec(),
                target: trial.target,
                u: s.controls[t].clone(),
                gain: gains[t].iter().flatten().copied().collect(),
            });
        }
    }
    out
}

/// Trains a policy with one of the regression methods.
pub fn train(
    task: &Task,
    opts: &TrainOptions,
) -> anyhow::Result<(msgs::policy::Policy, TrainReport)> {
    check_network_options(opts.trials, &opts.hidden, opts.alpha)?;
    let trials = task.sample_trials(opts.seed, opts.trials);
    let start = Instant::now();
    let solved = solve_trials(task, &trials)?;
    let trajectory_seconds = start.elapsed().as_secs_f64();
    tracing::info!(
        trials = opts.trials,
        seconds = trajectory_seconds,
        "trajectories optimized"
    );
    let raw = samples_until(
        &trials,
        &solved,
        task.training.sample_steps.unwrap_or(usize::MAX),
    );
    let fmap = feature_map(task);
    let norm = fit_normalization(&raw, &fmap);
    let data = Dataset::build(&raw, &fmap, &norm);
    let arch = Architecture::new(fmap.width(), &opts.hidden, task.model.joint_names().len());
    let mut params = arch.initial_parameters(opts.seed);
    let alpha = match opts.method {
        Method::Regression => 0.0,
        Method::RegressionGains => opts.alpha,
    };
    let fit_opts = FitOptions {
        alpha,
        lbfgs: LbfgsOptions {
            max_iterations: opts.max_iterations,
            ..LbfgsOptions::default()
        },
    };
    let report: FitReport = fit(&arch, &mut params, &data, &fit_opts);
    tracing::info!(
        iterations = report.lbfgs.iterations,
        control_loss = report.terms.control,
        gain_loss = report.terms.gains,
        seconds = report.seconds,
        stop = ?report.lbfgs.stop,
        "network fitted"
    );
    let mean_cost = solved.iter().map(|(s, _)| s.cost).sum::<f64>() / solved.len() as f64;
    let unconverged = solved.iter().filter(|(s, _)| !s.converged).count();
    let train_report = TrainReport {
        trials: opts.trials,
        samples: data.len(),
        unconverged_trajectories: unconverged,
        trajectory_seconds,
        regression_seconds: report.seconds,
        lbfgs_iterations: report.lbfgs.iterations,
        control_loss: report.terms.control,
        gain_loss: report.terms.gains,
        mean_trajectory_cost: mean_cost,
    };
    let mut hyperparameters = serde_json::json!({
        "alpha": alpha,
        "hidden": opts.hidden,
        "max_iterations": opts.max_iterations,
        "h": H,
        "horizon": T,
        "weights": task.weights,
    });
    if let Some(k) = task.training.sample_steps {
        hyperparameters["sample_steps"] = k.into();
    }
    let provenance = msgs::policy::Provenance {
        method: opts.method.name().to_string(),
        hyperparameters,
        trials: opts.trials,
        samples: data.len(),
        seed: opts.seed,
        results: serde_json::to_value(&train_report)?,
    };
    let policy = build_policy(task, &arch, &params, norm, provenance)?;
    Ok((policy, train_report))
}
