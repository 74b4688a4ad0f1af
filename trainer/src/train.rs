//! The training pipeline of the two regression methods of section V-A: solve the trials'
//! trajectory problems, collect controls and gains, fit the network, pack the policy.

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::closed_loop::{mined_trials, round_trials, ClosedLoopOptions, RoundRecord};
use crate::eval::{validation_cost, validation_trials};
use crate::model::Model;
use crate::policy::{build_policy, command_indices, feature_map};
use crate::regression::{
    fit, fit_normalization, state_std, Architecture, Dataset, FitOptions, FitReport, LbfgsOptions,
    RawSample,
};
use crate::task::{Task, Trial};
use crate::trajopt::{feedback_gains, solve, Gains, Solution, SolverOptions};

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
    /// The optimizer as a teacher in the closed loop ([`crate::closed_loop`]); `rounds = 0`
    /// (the default) is plain training.
    pub closed_loop: ClosedLoopOptions,
}

/// Times and figures of a training run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// Training trials drawn (failed ones included).
    pub trials: usize,
    pub samples: usize,
    pub unconverged_trajectories: usize,
    /// Trials skipped because their trajectory or its gains could not be computed (absent from
    /// the policy metadata when none failed, so files written before the field read the same).
    #[serde(skip_serializing_if = "is_zero")]
    pub failed_trials: usize,
    /// Which trials were skipped, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failed: Vec<FailedTrial>,
    pub trajectory_seconds: f64,
    pub regression_seconds: f64,
    pub lbfgs_iterations: usize,
    /// The loss terms of the returned network on the data it was fitted to (with closed-loop
    /// rounds: the chosen round's).
    pub control_loss: f64,
    pub gain_loss: f64,
    pub mean_trajectory_cost: f64,
    /// The closed-loop rounds (absent without them, so files written before read the same).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub closed_loop: Vec<RoundRecord>,
    /// With closed-loop validation: the round whose network is returned (0: plain training).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chosen_round: Option<usize>,
    /// With closed-loop validation: the plain-trained network's validation cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plain_validation_cost: Option<f64>,
    /// With `--trajectories DIR`: how many trials (closed-loop rounds' included) came from the
    /// cache and how many were solved; `trajectory_seconds` then counts only the lookups and
    /// the solves. Absent without a cache.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory_cache: Option<crate::trajectory_cache::CacheCounts>,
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

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The largest fraction of a run's training trials that may fail (their trajectory problem
/// refused, or the Hessian at its solution not positive definite, so no gains) before the run
/// fails: up to 5 % are skipped with a warning and counted in the report (`failed_trials`).
pub const MAX_FAILED_FRACTION: f64 = 0.05;

/// A training trial that was skipped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailedTrial {
    /// Its index among the run's trials (the `seed`'s draws, from 0).
    pub trial: usize,
    /// The solver's or the gains' error.
    pub reason: String,
}

/// The trials of a run that solved, with their trajectories and gains, and those that failed.
#[derive(Debug, Clone)]
pub struct SolvedTrials {
    /// The trials that solved, in their original order.
    pub trials: Vec<Trial>,
    /// Their optimal trajectories and gains, in the same order.
    pub solved: Vec<(Solution, Gains)>,
    /// The trials that failed, in index order.
    pub failed: Vec<FailedTrial>,
}

/// Solves one trial and computes its gains, or takes both from the task's trajectory cache.
fn solve_one(task: &Task, trial: &Trial) -> Result<(Solution, Gains), String> {
    match &task.trajectory_cache {
        Some(cache) => cache.get_or_solve(task, trial, || solve_fresh(task, trial)),
        None => solve_fresh(task, trial),
    }
}

fn solve_fresh(task: &Task, trial: &Trial) -> Result<(Solution, Gains), String> {
    let p = task.problem(trial);
    let s = solve(&p, None, &SolverOptions::default()).map_err(|e| format!("solver: {e}"))?;
    let g = feedback_gains(&p, &s).map_err(|e| format!("gains: {e}"))?;
    Ok((s, g))
}

/// Solves every trial (in parallel) and computes its gains. A trial that fails is skipped with
/// a warning naming it (`seed` is only named in the warning); the run fails if more than
/// [`MAX_FAILED_FRACTION`] of the trials (or all of them) fail.
pub fn solve_trials(task: &Task, trials: &[Trial], seed: u64) -> anyhow::Result<SolvedTrials> {
    let out = solve_all(task, trials, seed);
    check_failures(trials.len(), &out.failed, task.max_failed_fraction)?;
    Ok(out)
}

/// [`solve_trials`] without the failure limit: every trial that fails is skipped and named.
pub fn solve_all(task: &Task, trials: &[Trial], seed: u64) -> SolvedTrials {
    let results: Vec<_> = trials.par_iter().map(|t| solve_one(task, t)).collect();
    let mut out = SolvedTrials {
        trials: Vec::with_capacity(trials.len()),
        solved: Vec::with_capacity(trials.len()),
        failed: Vec::new(),
    };
    for (i, (trial, result)) in trials.iter().zip(results).enumerate() {
        match result {
            Ok(s) => {
                out.trials.push(trial.clone());
                out.solved.push(s);
            }
            Err(reason) => {
                tracing::warn!(
                    trial = i,
                    seed,
                    %reason,
                    "training trial {i} of seed {seed} skipped: {reason}"
                );
                out.failed.push(FailedTrial { trial: i, reason });
            }
        }
    }
    out
}

/// Fails if more than `fraction` ([`Task::max_failed_fraction`], by default
/// [`MAX_FAILED_FRACTION`]) of `total` trials (or every one) failed.
pub fn check_failures(total: usize, failed: &[FailedTrial], fraction: f64) -> anyhow::Result<()> {
    let n = failed.len();
    if n == 0 {
        return Ok(());
    }
    if n == total || n as f64 > fraction * total as f64 {
        let first = &failed[0];
        anyhow::bail!(
            "{n} of {total} training trials failed (more than {:.0} % may be skipped); the first, trial {}: {}",
            fraction * 100.0,
            first.trial,
            first.reason
        );
    }
    Ok(())
}

/// The training samples of solved trials: every step's state, target, control and gain, of
/// the commanded coordinates `commands` ([`crate::policy::command_indices`]) only.
pub fn samples(
    trials: &[Trial],
    solved: &[(Solution, Gains)],
    commands: &[usize],
    h: f64,
) -> Vec<RawSample> {
    samples_until(trials, solved, commands, h, usize::MAX)
}

/// [`samples`] from the first `steps` steps of each trajectory only (the task file's
/// `training.sample_steps`). `h` is the step, which places a moving target.
pub fn samples_until(
    trials: &[Trial],
    solved: &[(Solution, Gains)],
    commands: &[usize],
    h: f64,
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
                target: trial.target_at(h, t),
                target_velocity: trial.target_velocity,
                u: commands.iter().map(|&i| s.controls[t][i]).collect(),
                gain: commands
                    .iter()
                    .flat_map(|&i| gains[t][i].iter().copied())
                    .collect(),
            });
        }
    }
    out
}

/// Turns samples of the task's optimal controls and gains into what the network must learn
/// when the policy adds the holding torque `g(q)` ([`Task::gravity_compensation`]): each
/// commanded control less `g`, each gain row's position columns less `∂g/∂q`. Nothing happens
/// for a task without gravity compensation. `commands` as in [`samples`].
pub fn subtract_feedforward(task: &Task, commands: &[usize], raw: &mut [RawSample]) {
    if !task.gravity_compensation {
        return;
    }
    let n = task.model.dof();
    let (mut g, mut jac) = (vec![0.0; n], vec![0.0; n * n]);
    for r in raw.iter_mut() {
        task.model.gravity_jacobian(&r.q, &mut g, &mut jac);
        for (o, &i) in commands.iter().enumerate() {
            r.u[o] -= g[i];
            for j in 0..n {
                r.gain[o * 2 * n + j] -= jac[i * n + j];
            }
        }
    }
}

/// What a task's network fits from solved trials: the [`samples_until`] of the task's commanded
/// coordinates and its `training.sample_steps`, less the task's feedforward
/// ([`subtract_feedforward`]). The one place every regression (training, its closed-loop rounds,
/// compare) takes its samples from.
pub fn task_samples(task: &Task, trials: &[Trial], solved: &[(Solution, Gains)]) -> Vec<RawSample> {
    let commands = command_indices(task);
    let steps = task.training.sample_steps.unwrap_or(usize::MAX);
    let mut raw = samples_until(trials, solved, &commands, task.h, steps);
    subtract_feedforward(task, &commands, &mut raw);
    raw
}

/// Trains a policy with one of the regression methods.
pub fn train(
    task: &Task,
    opts: &TrainOptions,
) -> anyhow::Result<(msgs::policy::Policy, TrainReport)> {
    let trials = task.sample_training_trials(opts.seed, opts.trials);
    train_on_trials(task, opts, &trials)
}

/// [`train`] on the given trials instead of `opts.trials` drawn from `opts.seed` (which still
/// seeds the initial weights): a test can hand it a trial that fails.
pub fn train_on_trials(
    task: &Task,
    opts: &TrainOptions,
    trials: &[Trial],
) -> anyhow::Result<(msgs::policy::Policy, TrainReport)> {
    check_network_options(trials.len(), &opts.hidden, opts.alpha)?;
    opts.closed_loop.check()?;
    // A task whose policy cannot be built fails before the trajectories are optimized.
    crate::policy::task_gravity_model(task)?;
    let start = Instant::now();
    let SolvedTrials {
        trials,
        solved,
        failed,
    } = solve_trials(task, trials, opts.seed)?;
    let trajectory_seconds = start.elapsed().as_secs_f64();
    tracing::info!(
        trials = solved.len(),
        failed = failed.len(),
        seconds = trajectory_seconds,
        "trajectories optimized"
    );
    let commands = command_indices(task);
    let mut raw = task_samples(task, &trials, &solved);
    let fmap = feature_map(task);
    let norm = fit_normalization(&raw, &fmap);
    // The gain loss's state deviations are the first data's, kept for every refit.
    let sx = state_std(&raw);
    let data = Dataset::build_with_state_std(&raw, &fmap, &norm, &sx);
    let arch = Architecture::new(fmap.width(), &opts.hidden, commands.len());
    let mut params = arch.initial_parameters(opts.seed);
    let alpha = match opts.method {
        Method::Regression => 0.0,
        Method::RegressionGains => opts.alpha,
    };
    let fit_opts = |max_iterations| FitOptions {
        alpha,
        lbfgs: LbfgsOptions {
            max_iterations,
            ..LbfgsOptions::default()
        },
    };
    let mut report: FitReport = fit(&arch, &mut params, &data, &fit_opts(opts.max_iterations));
    tracing::info!(
        iterations = report.lbfgs.iterations,
        control_loss = report.terms.control,
        gain_loss = report.terms.gains,
        seconds = report.seconds,
        stop = ?report.lbfgs.stop,
        "network fitted"
    );
    let mut regression_seconds = report.seconds;
    let mut lbfgs_iterations = report.lbfgs.iterations;
    let mut samples = data.len();
    drop(data);
    // The closed-loop rounds.
    let cl = &opts.closed_loop;
    let mut rounds = Vec::new();
    let mut chosen_round = None;
    let mut plain_validation_cost = None;
    let mut trajectory_seconds = trajectory_seconds;
    if cl.rounds > 0 {
        let scratch = |params: &[f64]| {
            build_policy(
                task,
                &arch,
                params,
                norm.clone(),
                msgs::policy::Provenance {
                    method: opts.method.name().to_string(),
                    hyperparameters: serde_json::Value::Null,
                    trials: trials.len(),
                    samples: 0,
                    seed: opts.seed,
                    results: serde_json::Value::Null,
                },
            )
        };
        let validation = validation_trials(task, opts.seed, cl.validation_trials);
        let validate = |policy: &msgs::policy::Policy| validation_cost(task, policy, &validation);
        let mut policy = scratch(&params)?;
        plain_validation_cost = validate(&policy)?;
        // The best network so far by validation cost: (cost, round, parameters, its loss terms).
        let mut best = plain_validation_cost.map(|c| (c, 0, params.clone(), report.terms));
        for round in 1..=cl.rounds {
            let t0 = std::time::Instant::now();
            let (mut new, retargeted) = round_trials(task, &policy, &trials, cl, opts.seed, round)?;
            let mined = mined_trials(task, &policy, cl, opts.seed, round)?;
            let mined_count = mined.len();
            new.extend(mined);
            let got = solve_all(task, &new, opts.seed);
            anyhow::ensure!(
                !got.solved.is_empty() || new.is_empty(),
                "closed-loop round {round}: none of the {} trials from the policy's states solved; the first: {}",
                new.len(),
                got.failed.first().map_or("", |f| f.reason.as_str())
            );
            let seconds = t0.elapsed().as_secs_f64();
            trajectory_seconds += seconds;
            raw.extend(task_samples(task, &got.trials, &got.solved));
            let data = Dataset::build_with_state_std(&raw, &fmap, &norm, &sx);
            report = fit(&arch, &mut params, &data, &fit_opts(cl.fit_iterations));
            regression_seconds += report.seconds;
            lbfgs_iterations += report.lbfgs.iterations;
            samples = data.len();
            drop(data);
            policy = scratch(&params)?;
            let validation_cost = validate(&policy)?;
            if let (Some(c), Some(b)) = (validation_cost, best.as_mut()) {
                if c < b.0 {
                    *b = (c, round, params.clone(), report.terms);
                }
            }
            let record = RoundRecord {
                round,
                new_trials: new.len(),
                failed: got.failed.len(),
                retargeted,
                mined: mined_count,
                samples,
                trajectory_seconds: seconds,
                regression_seconds: report.seconds,
                lbfgs_iterations: report.lbfgs.iterations,
                control_loss: report.terms.control,
                gain_loss: report.terms.gains,
                validation_cost,
            };
            tracing::info!(
                round,
                new_trials = record.new_trials,
                failed = record.failed,
                samples,
                control_loss = record.control_loss,
                gain_loss = record.gain_loss,
                validation_cost = ?validation_cost,
                "closed-loop round"
            );
            rounds.push(record);
        }
        if let Some((_, round, p, terms)) = best {
            chosen_round = Some(round);
            params = p;
            report.terms = terms;
        }
    }
    let mean_trajectory_cost =
        solved.iter().map(|(s, _)| s.cost).sum::<f64>() / solved.len() as f64;
    let unconverged = solved.iter().filter(|(s, _)| !s.converged).count();
    let train_report = TrainReport {
        trials: trials.len() + failed.len(),
        samples,
        unconverged_trajectories: unconverged,
        failed_trials: failed.len(),
        failed,
        trajectory_seconds,
        regression_seconds,
        lbfgs_iterations,
        control_loss: report.terms.control,
        gain_loss: report.terms.gains,
        mean_trajectory_cost,
        closed_loop: rounds,
        chosen_round,
        plain_validation_cost,
        trajectory_cache: task.trajectory_cache.as_ref().map(|c| c.counts()),
    };
    let mut hyperparameters = serde_json::json!({
        "alpha": alpha,
        "hidden": opts.hidden,
        "max_iterations": opts.max_iterations,
        "h": task.h,
        "horizon": task.horizon,
        "weights": task.weights,
    });
    if let Some(k) = task.training.sample_steps {
        hyperparameters["sample_steps"] = k.into();
    }
    if task.training.widen_ranges > 0.0 {
        hyperparameters["widen_ranges"] = task.training.widen_ranges.into();
    }
    if cl.rounds > 0 {
        hyperparameters["closed_loop"] = serde_json::to_value(cl)?;
    }
    let provenance = msgs::policy::Provenance {
        method: opts.method.name().to_string(),
        hyperparameters,
        trials: train_report.trials,
        samples,
        seed: opts.seed,
        results: serde_json::to_value(&train_report)?,
    };
    let policy = build_policy(task, &arch, &params, norm, provenance)?;
    Ok((policy, train_report))
}
