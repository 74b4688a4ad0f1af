//! The `trainer` command line. `main` parses and calls [`run`]; tests call [`run`] too.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde::Serialize;

use crate::model::Model;
use crate::task::{Task, TaskKind};
use crate::trajopt::{feedback_gains, solve, SolverOptions};
use msgs::task_file::TaskSpec;

/// Learns neural-network feedback controllers from trajectory optimization
/// (Mordatch & Todorov, RSS 2014).
#[derive(Debug, Parser)]
#[command(name = "trainer", version)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per process: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Solve one trajectory-optimization problem and compute its feedback gains.
    Optimize(OptimizeArgs),
    /// Train a policy network from optimized trajectories and write the policy file.
    Train(TrainArgs),
    /// Roll a policy out from fresh random trials and print its expected cost.
    Eval(EvalArgs),
    /// Train Regression, Regression+Gains and ADMM on the same data and write a report
    /// (paper section V): Markdown, JSON, and plots as SVG and PNG.
    Compare(CompareArgs),
    /// Time the trajectory optimizer and the gains; prints medians.
    Bench(crate::bench::BenchArgs),
}

/// Which regression method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodName {
    /// Fit the optimal controls only (α = 0).
    Regression,
    /// Fit the optimal controls and feedback gains (tangent propagation).
    RegressionGains,
    /// Algorithm 1: trajectory optimization and regression coupled by ADMM.
    Admm,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub task: TaskArgs,
    /// Training method.
    #[arg(long, value_enum, default_value_t = MethodName::RegressionGains)]
    pub method: MethodName,
    /// Number of training trials (each gives T = 100 samples) [default: the task's, 100].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Seed of the training trials and of the network's initial weights [default: the task's, 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Hidden layer widths, comma separated [default: the task's, 10,10].
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Weight α of the gain term of eq. (8) (regression-gains only) [default: the task's, 1].
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Cap on L-BFGS iterations (for ADMM: of the first regression) [default: the task's, 1000].
    #[arg(long)]
    pub max_iterations: Option<usize>,
    /// Regression samples from the first K steps of each trajectory only (1 to T) [default: the
    /// task's `training.sample_steps`, else all T].
    #[arg(long, value_name = "K")]
    pub sample_steps: Option<usize>,
    /// Closed-loop rounds after the regression (regression, regression-gains): roll the policy
    /// out from the training trials, re-optimize trajectories from states it visits (some with
    /// a fresh target), add them to the data and refit [default: the task's
    /// `training.closed_loop_rounds`, else 0].
    #[arg(long, value_name = "K")]
    pub closed_loop_rounds: Option<usize>,
    /// Closed loop: start states taken from each training trial's rollout per round.
    #[arg(long, default_value_t = crate::closed_loop::ClosedLoopOptions::default().starts)]
    pub closed_loop_starts: usize,
    /// Closed loop: fraction of the new trials given a fresh target (a target jump).
    #[arg(long, default_value_t = crate::closed_loop::ClosedLoopOptions::default().retarget)]
    pub closed_loop_retarget: f64,
    /// Closed loop: steps of each rollout [default: 2 × the horizon].
    #[arg(long)]
    pub closed_loop_rollout_steps: Option<usize>,
    /// Closed loop: warm-started L-BFGS iterations of each round's refit.
    #[arg(long, default_value_t = crate::closed_loop::ClosedLoopOptions::default().fit_iterations)]
    pub closed_loop_fit_iterations: usize,
    /// Closed loop: validation trials (seed 2^64 − 1 − seed) on which the best round, plain
    /// training included, is chosen (0: keep the last round).
    #[arg(long, default_value_t = crate::closed_loop::ClosedLoopOptions::default().validation_trials)]
    pub closed_loop_validation: usize,
    /// Closed loop, failure mining: also take start states from the K rollouts, of
    /// --closed-loop-mine-pool fresh trials, that end farthest from their targets (0: off).
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub closed_loop_mine: usize,
    /// Closed loop, failure mining: the fresh trials rolled out and ranked each round.
    #[arg(long, value_name = "N", default_value_t = 10000)]
    pub closed_loop_mine_pool: usize,
    /// ADMM: ρ of eqs. (4)–(6), in units of the standard deviations of states and controls
    /// [default: the task's, 0.01].
    #[arg(long)]
    pub rho: Option<f64>,
    /// ADMM: κ, the weight of the reconstruction cost against the task cost in eq. (3)
    /// [default: the task's, 1e-3].
    #[arg(long)]
    pub kappa: Option<f64>,
    /// ADMM: scale of the control terms of (4) against the state terms (ρ_u = ρ·s²)
    /// [default: the task's, 1].
    #[arg(long)]
    pub control_scale: Option<f64>,
    /// ADMM: cap on iterations [default: the task's, 15].
    #[arg(long)]
    pub admm_iterations: Option<usize>,
    /// ADMM: L-BFGS iterations of each warm-started regression [default: the task's, 100].
    #[arg(long)]
    pub fit_iterations: Option<usize>,
    /// ADMM: read the hyper-parameters (trials, seed, hidden, alpha, rho, kappa, control_scale, iterations,
    /// tolerance, first_fit_iterations, fit_iterations) from this TOML file instead of the flags.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Where to write the policy file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// After training, roll the policy out on this many fresh test trials (seed 1) and print
    /// its expected cost, as `trainer eval` would (0 to skip).
    #[arg(long, default_value_t = 0)]
    pub eval_trials: usize,
    /// Print the training report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Keep every training trial's optimal trajectory and gains in this directory, and take
    /// them from it when a later run solves the same problem (same task, model, cost, solver
    /// options and trial): another network, features or α then skips the trajectory
    /// optimization. Keyed by the problem, not the optimizer's code (docs/decisions/025).
    #[arg(long, value_name = "DIR")]
    pub trajectories: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// `arm` (or any shipped task name or task file): performance, small dataset, timing,
    /// Fig. 5 and 7. `nlink`: the same for `--links N`, or without it the scaling table over
    /// N = 2, 5, 10.
    #[arg(long, default_value = "arm")]
    pub task: String,
    /// Number of links of the nlink arm (without it, `--task nlink` runs N = 2, 5, 10).
    #[arg(long, value_name = "N")]
    pub links: Option<usize>,
    /// Where to write the report.
    #[arg(long, value_name = "DIR", default_value = "report")]
    pub report: PathBuf,
    /// Training trials of the normal dataset.
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Training trials of the small dataset (V-B).
    #[arg(long, default_value_t = 10)]
    pub small_trials: usize,
    /// Test trials of every evaluation.
    #[arg(long, default_value_t = 1000)]
    pub test_trials: usize,
    /// Seed of the training trials; the test trials use seed + 1.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rounds of the fourth method, Regression+Gains with the optimizer as a teacher in the
    /// closed loop (0 leaves it out).
    #[arg(long, default_value_t = 2)]
    pub closed_loop_rounds: usize,
    /// Keep the training trials' optimal trajectories in this directory and take them from it
    /// (as `train --trajectories`): the methods, ADMM's first step and the same-time run then
    /// share one optimization of each trial, and a rerun none. The timing table's trajectory
    /// optimization then counts only the trials solved in this run.
    #[arg(long, value_name = "DIR")]
    pub trajectories: Option<PathBuf>,
    /// Hidden layer widths of every method's network, comma separated [default: the paper's
    /// 10,10 (section IV-E), not the task's]
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Weight α of the gain term of eq. (8) for Regression+Gains and ADMM [default: the
    /// paper's 1, not the task's]
    #[arg(long)]
    pub alpha: Option<f64>,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The policy file to evaluate.
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// The task to evaluate on (a shipped name or a task file); default: the task the policy
    /// file names, which must then be a shipped one.
    #[arg(long, value_name = "TASK")]
    pub task: Option<String>,
    /// Number of test trials.
    #[arg(long, default_value_t = 1000)]
    pub trials: usize,
    /// Seed of the test trials (training uses 0 by default, so the default test set is fresh).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the result as JSON (`expected_cost`, `task_error`, `trials`, …).
    #[arg(long)]
    pub json: bool,
}

/// The task flags shared by every subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct TaskArgs {
    /// The task: `arm` (3D humanoid arm, 4 DOF), `nlink` (planar arm of --links links), `ball`
    /// and `swimmer` (the paper's sections IV-A, IV-B), another
    /// shipped task (`nlink2`, `nlink5`, `nlink10`, …: `tasks/*.toml`, compiled in), or a task
    /// file `FILE.toml` (docs/task-file.md).
    #[arg(long, default_value = "arm", value_name = "NAME|FILE.toml")]
    pub task: String,
    /// Number of links of the nlink arm (1 to 50; files for 2, 5 and 10 are shipped).
    #[arg(long, value_name = "N")]
    pub links: Option<usize>,
    /// Read the robot from this URDF file instead of the shipped one (same joints expected).
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
}

impl TaskArgs {
    /// Builds the task these flags describe.
    pub fn task(&self) -> Result<Task> {
        let kind = match (self.task.as_str(), self.links) {
            ("arm", None) => TaskKind::Arm,
            ("arm" | "ball" | "swimmer", Some(_)) => bail!("--links applies to --task nlink only"),
            (own @ ("ball" | "swimmer"), None) => {
                if self.urdf.is_some() {
                    bail!("--urdf applies to --task arm and nlink only (the {own} is the trainer's own model)");
                }
                if own == "ball" {
                    TaskKind::Ball
                } else {
                    TaskKind::Swimmer
                }
            }
            ("nlink", links) => TaskKind::Nlink {
                links: links.unwrap_or(5),
            },
            (name, links) => {
                if links.is_some() {
                    bail!("--links applies to --task nlink only");
                }
                if self.urdf.is_some() {
                    bail!(
                        "--urdf applies to --task arm and nlink only (a task file names its robot)"
                    );
                }
                return task_named(name);
            }
        };
        let task = match &self.urdf {
            None => Task::new(kind)?,
            Some(path) => {
                let xml = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read URDF {}", path.display()))?;
                Task::with_urdf(kind, &xml).with_context(|| format!("robot {}", path.display()))?
            }
        };
        Ok(task)
    }
}

/// A task by shipped name (`nlink5`, `panda`, …) or task-file path (anything ending in `.toml`
/// or containing a path separator). `arm` and `nlink` are the built-in tasks.
pub fn task_named(name: &str) -> Result<Task> {
    if name == "arm" {
        return Ok(Task::new(TaskKind::Arm)?);
    }
    if name == "ball" {
        return Ok(Task::new(TaskKind::Ball)?);
    }
    if name == "swimmer" {
        return Ok(Task::new(TaskKind::Swimmer)?);
    }
    if name.ends_with(".toml") || name.contains(std::path::MAIN_SEPARATOR) || name.contains('/') {
        return Ok(
            match msgs::task_file::AnyTaskSpec::from_path(std::path::Path::new(name))? {
                msgs::task_file::AnyTaskSpec::Robot(spec) => Task::from_spec(&spec)?,
                msgs::task_file::AnyTaskSpec::Model(spec) => Task::from_model_spec(&spec)?,
            },
        );
    }
    match TaskSpec::shipped(name) {
        Some(spec) => Ok(Task::from_spec(&spec?)?),
        None => bail!(
            "unknown task `{name}`: give arm, nlink (with --links), a shipped task ({}) or a task file FILE.toml",
            msgs::task_file::SHIPPED.map(|(n, _)| n).join(", ")
        ),
    }
}

#[derive(Debug, clap::Args)]
pub struct OptimizeArgs {
    #[command(flatten)]
    pub task: TaskArgs,
    /// Seed of the random initial pose and target.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the trajectory (states, controls, gains) to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print the summary as one JSON object instead of a sentence.
    #[arg(long)]
    pub json: bool,
}

/// The one-line summary of `trainer optimize`.
#[derive(Debug, Serialize)]
pub struct OptimizeSummary {
    pub task: String,
    pub seed: u64,
    pub cost: f64,
    pub task_error: f64,
    pub iterations: usize,
    pub converged: bool,
    /// Wall time of the solve plus the gains.
    pub seconds: f64,
}

/// The trajectory file written by `trainer optimize --out`.
#[derive(Debug, Serialize)]
pub struct TrajectoryFile {
    pub task: String,
    pub seed: u64,
    pub h: f64,
    pub joint_names: Vec<String>,
    /// Joints held fixed during the optimization (joint name → position, rad or m): with the
    /// robot file, what an outside tool needs to rebuild the exact robot that was optimized.
    pub locked: std::collections::BTreeMap<String, f64>,
    pub target: [f64; 3],
    /// The target's velocity (m/s; absent for a still target): at step `t` it is at
    /// `target + t·h·target_velocity`.
    #[serde(skip_serializing_if = "crate::task::is_still")]
    pub target_velocity: [f64; 3],
    /// `T+1` rows: joint positions then joint velocities.
    pub states: Vec<Vec<f64>>,
    /// `T` rows of joint torques.
    pub controls: Vec<Vec<f64>>,
    /// `T` matrices `∂u_t/∂x_t` of controls × state dimension.
    pub gains: Vec<Vec<Vec<f64>>>,
    pub cost: f64,
    pub task_error: f64,
    pub iterations: usize,
    pub converged: bool,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Optimize(args) => optimize(args),
        Command::Train(args) => train(args),
        Command::Eval(args) => eval(args),
        Command::Compare(args) => compare(args),
        Command::Bench(args) => crate::bench::run(args),
    }
}

fn train(args: TrainArgs) -> Result<()> {
    if args.method == MethodName::Admm {
        return train_admm(args);
    }
    if args.config.is_some() {
        bail!("--config applies to --method admm only");
    }
    if args.closed_loop_rollout_steps == Some(0) {
        bail!("--closed-loop-rollout-steps must be at least 1");
    }
    let mut task = args.task.task()?;
    task.trajectory_cache = open_cache(args.trajectories.as_deref())?;
    if let Some(k) = args.sample_steps {
        if !(1..=task.horizon).contains(&k) {
            bail!("--sample-steps {k}: must be in 1..={}", task.horizon);
        }
        task.training.sample_steps = Some(k);
    }
    let d = task.training;
    let opts = crate::train::TrainOptions {
        method: match args.method {
            MethodName::Regression => crate::train::Method::Regression,
            MethodName::RegressionGains | MethodName::Admm => crate::train::Method::RegressionGains,
        },
        trials: args.trials.unwrap_or(d.trials),
        seed: args.seed.unwrap_or(d.seed),
        hidden: args.hidden.clone().unwrap_or_else(|| task.hidden.clone()),
        alpha: args.alpha.unwrap_or(d.alpha),
        max_iterations: args.max_iterations.unwrap_or(d.max_iterations),
        closed_loop: crate::closed_loop::ClosedLoopOptions {
            rounds: args.closed_loop_rounds.unwrap_or(d.closed_loop_rounds),
            starts: args.closed_loop_starts,
            retarget: args.closed_loop_retarget,
            rollout_steps: args.closed_loop_rollout_steps.unwrap_or(0),
            fit_iterations: args.closed_loop_fit_iterations,
            validation_trials: args.closed_loop_validation,
            mine: args.closed_loop_mine,
            mine_pool: if args.closed_loop_mine > 0 {
                args.closed_loop_mine_pool
            } else {
                0
            },
        },
    };
    let (policy, report) = crate::train::train(&task, &opts)?;
    policy
        .write(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} {}: {} trials ({} samples) optimized in {:.1} s, network fitted in {:.1} s ({} L-BFGS iterations); control loss {:.3e}, gain loss {:.3e}; wrote {}",
            task.name,
            opts.method.name(),
            report.trials,
            report.samples,
            report.trajectory_seconds,
            report.regression_seconds,
            report.lbfgs_iterations,
            report.control_loss,
            report.gain_loss,
            args.out.display()
        );
        for r in &report.closed_loop {
            println!(
                "closed-loop round {}: {} trials from the policy's states ({} with a new target, {} skipped), {} samples; refit {:.1} s, control loss {:.3e}, gain loss {:.3e}{}",
                r.round,
                r.new_trials,
                r.retargeted,
                r.failed,
                r.samples,
                r.regression_seconds,
                r.control_loss,
                r.gain_loss,
                r.validation_cost
                    .map(|c| format!(", validation cost {c:.4e}"))
                    .unwrap_or_default()
            );
        }
        if let Some(r) = report.chosen_round {
            println!(
                "closed loop: the network of round {r} is kept (lowest validation cost; plain training, round 0: {:.4e})",
                report.plain_validation_cost.unwrap_or(f64::NAN)
            );
        }
        if report.failed_trials > 0 {
            println!(
                "{} of {} training trials skipped (at most {:.0} % may be): {}",
                report.failed_trials,
                report.trials,
                task.max_failed_fraction * 100.0,
                report
                    .failed
                    .iter()
                    .map(|f| format!("trial {}: {}", f.trial, f.reason))
                    .collect::<Vec<_>>()
                    .join("; ")
            );
        }
    }
    if !args.json {
        print_cache(&task);
    }
    if args.eval_trials > 0 {
        let eval = crate::eval::evaluate(&task, &policy, 1, args.eval_trials)?;
        print_eval(&task, &policy, &eval, args.json)?;
    }
    Ok(())
}

fn open_cache(
    dir: Option<&std::path::Path>,
) -> Result<Option<crate::trajectory_cache::TrajectoryCache>> {
    dir.map(crate::trajectory_cache::TrajectoryCache::open)
        .transpose()
}

/// The line that says how many trials a trajectory cache answered.
fn print_cache(task: &Task) {
    if let Some(c) = &task.trajectory_cache {
        let n = c.counts();
        println!(
            "trajectory cache {}: {} trials from it, {} solved and stored",
            c.dir().display(),
            n.hits,
            n.misses
        );
    }
}

fn train_admm(args: TrainArgs) -> Result<()> {
    if args.closed_loop_rounds.is_some_and(|k| k > 0) {
        bail!("--closed-loop-rounds applies to --method regression and regression-gains (ADMM has its own iterations)");
    }
    let mut task = args.task.task()?;
    task.trajectory_cache = open_cache(args.trajectories.as_deref())?;
    let opts = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str::<crate::admm::AdmmOptions>(&text)
                .with_context(|| format!("invalid config {}", path.display()))?
        }
        None => {
            let d = task.training;
            crate::admm::AdmmOptions {
                trials: args.trials.unwrap_or(d.trials),
                seed: args.seed.unwrap_or(d.seed),
                hidden: args.hidden.clone().unwrap_or_else(|| task.hidden.clone()),
                alpha: args.alpha.unwrap_or(d.alpha),
                rho: args.rho.unwrap_or(d.rho),
                kappa: args.kappa.unwrap_or(d.kappa),
                control_scale: args.control_scale.unwrap_or(d.control_scale),
                iterations: args.admm_iterations.unwrap_or(d.admm_iterations),
                first_fit_iterations: args.max_iterations.unwrap_or(d.max_iterations),
                fit_iterations: args.fit_iterations.unwrap_or(d.fit_iterations),
                ..Default::default()
            }
        }
    };
    let json = args.json;
    // A progress bar on a terminal; a plain line per iteration otherwise (logs, CI).
    let bar = indicatif::ProgressBar::new(opts.iterations as u64);
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    if tty && !json {
        bar.set_style(
            indicatif::ProgressStyle::with_template("ADMM {bar:30} {pos}/{len} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_message("optimizing the initial trajectories and the first regression");
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let (policy, report) = crate::admm::train_admm(&task, &opts, |r| {
        bar.inc(1);
        bar.set_message(format!(
            "L {:.3e}, R {:.3e}, primal {:.2e} ({:.1} s + {:.1} s + {:.2} s)",
            r.task_cost,
            r.reconstruction_cost,
            r.primal_residual,
            r.trajectory_seconds,
            r.regression_seconds,
            r.reconstruction_seconds
        ));
        if !json && !tty {
            eprintln!(
                "ADMM iteration {:>2}: task cost {:.4e}, reconstruction cost {:.4e}, primal residual {:.3e}, change {:.2e}, {} unconverged, worst trial cost increase {:.2e} ({:.1} s trajectories, {:.1} s regression, {:.2} s reconstruction)",
                r.iteration, r.task_cost, r.reconstruction_cost, r.primal_residual, r.change, r.unconverged, r.worst_cost_increase,
                r.trajectory_seconds, r.regression_seconds, r.reconstruction_seconds
            );
        }
    })?;
    bar.finish_and_clear();
    policy
        .write(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} admm: {} iterations{} in {:.1} s; wrote {}",
            task.name,
            report.iterations.len(),
            if report.converged { " (converged)" } else { "" },
            report.total_seconds,
            args.out.display()
        );
    }
    if !args.json {
        print_cache(&task);
    }
    if args.eval_trials > 0 {
        let eval = crate::eval::evaluate(&task, &policy, 1, args.eval_trials)?;
        print_eval(&task, &policy, &eval, json)?;
    }
    Ok(())
}

fn compare(args: CompareArgs) -> Result<()> {
    let paper = crate::admm::AdmmOptions::default();
    let admm = crate::admm::AdmmOptions {
        hidden: args.hidden.unwrap_or_else(|| paper.hidden.clone()),
        alpha: args.alpha.unwrap_or(paper.alpha),
        ..paper
    };
    crate::train::check_network_options(args.trials, &admm.hidden, admm.alpha)?;
    let opts = crate::compare::CompareOptions {
        trials: args.trials,
        small_trials: args.small_trials,
        test_trials: args.test_trials,
        seed: args.seed,
        admm,
        max_iterations: 1000,
        closed_loop_rounds: args.closed_loop_rounds,
    };
    match (args.task.as_str(), args.links) {
        ("nlink", None) => {
            if args.trajectories.is_some() {
                bail!(
                    "--trajectories applies to one task (the scaling runs three: give --links N)"
                );
            }
            let rows = crate::compare::scaling(&[2, 5, 10], &opts, &args.report)?;
            for (n, r) in rows {
                println!(
                    "nlink{n}: task error regression {:.3e}, regression-gains {:.3e}, admm {:.3e}",
                    r[0].task_error, r[1].task_error, r[2].task_error
                );
            }
        }
        (task, links) => {
            let mut task = TaskArgs {
                task: task.to_string(),
                links,
                urdf: None,
            }
            .task()?;
            task.trajectory_cache = open_cache(args.trajectories.as_deref())?;
            let report = crate::compare::compare_task(&task, &opts, &args.report)?;
            for m in &report.performance {
                println!(
                    "{}: expected cost {:.4e} ({} trials)",
                    m.method, m.expected_cost, m.trials
                );
            }
            for c in &report.claims {
                println!("{c}");
            }
            print_cache(&task);
        }
    }
    println!("wrote the report to {}", args.report.display());
    Ok(())
}

fn print_eval(
    task: &Task,
    policy: &msgs::policy::Policy,
    report: &crate::eval::EvalReport,
    json: bool,
) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(report)?);
        return Ok(());
    }
    let (what, unit, mut over) = if task.weights.task_term == crate::task::TaskTerm::Velocity {
        ("final velocity error", "mm/s", String::new())
    } else {
        (
            "final distance",
            "mm",
            format!("; {} over 5 cm", report.over_5cm),
        )
    };
    if report.diverged > 0 {
        over += &format!(
            "; {} of {} rollouts diverged (their state is not finite)",
            report.diverged, report.trials
        );
    }
    println!(
        "{} ({}): expected cost {:.4e} over {} test trials, mean {what} {:.2} {unit} (median {:.2}, 99th percentile {:.2}, worst {:.2} {unit}{over})",
        policy.meta().task,
        policy.meta().training.method,
        report.expected_cost,
        report.trials,
        report.task_error * 1e3,
        report.median_task_error * 1e3,
        report.p99_task_error * 1e3,
        report.worst_task_error * 1e3,
    );
    Ok(())
}

fn eval(args: EvalArgs) -> Result<()> {
    let policy = msgs::policy::Policy::read(&args.policy)?;
    let task = match &args.task {
        Some(name) => task_named(name)?,
        None => {
            let name = &policy.meta().task;
            match task_kind_of(name) {
                Ok(kind) => Task::new(kind)?,
                Err(e) => match TaskSpec::shipped(name) {
                    Some(spec) => Task::from_spec(&spec?)?,
                    None => return Err(e),
                },
            }
        }
    };
    let report = crate::eval::evaluate(&task, &policy, args.seed, args.trials)?;
    print_eval(&task, &policy, &report, args.json)
}

/// The task a policy file names.
fn task_kind_of(name: &str) -> Result<TaskKind> {
    if name == "arm" {
        return Ok(TaskKind::Arm);
    }
    if name == "ball" {
        return Ok(TaskKind::Ball);
    }
    if name == "swimmer" {
        return Ok(TaskKind::Swimmer);
    }
    if let Some(n) = name.strip_prefix("nlink") {
        if let Ok(links) = n.parse() {
            return Ok(TaskKind::Nlink { links });
        }
    }
    bail!("the policy is for task `{name}`, which is not shipped with this trainer: give its task file with --task FILE.toml")
}

fn optimize(args: OptimizeArgs) -> Result<()> {
    let task = args.task.task()?;
    let trial = task
        .sample_trials(args.seed, 1)
        .pop()
        .context("no trial sampled")?;
    let problem = task.problem(&trial);
    let start = Instant::now();
    let sol = solve(&problem, None, &SolverOptions::default())?;
    let gains = feedback_gains(&problem, &sol).with_context(|| {
        format!(
            "the gains of the optimal trajectory (cost {:.4e}, {} iterations, converged {})",
            sol.cost, sol.iterations, sol.converged
        )
    })?;
    let seconds = start.elapsed().as_secs_f64();
    let summary = OptimizeSummary {
        task: task.name,
        seed: args.seed,
        cost: sol.cost,
        task_error: sol.task_error,
        iterations: sol.iterations,
        converged: sol.converged,
        seconds,
    };
    if let Some(path) = &args.out {
        let file = TrajectoryFile {
            task: summary.task.clone(),
            seed: args.seed,
            h: task.h,
            joint_names: task.model.joint_names().to_vec(),
            locked: task.locked.clone(),
            target: trial.target,
            target_velocity: trial.target_velocity,
            states: sol.states.clone(),
            controls: sol.controls.clone(),
            gains,
            cost: sol.cost,
            task_error: sol.task_error,
            iterations: sol.iterations,
            converged: sol.converged,
        };
        let text = serde_json::to_string(&file)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let (what, unit) = if task.weights.task_term == crate::task::TaskTerm::Velocity {
            ("final velocity error", "mm/s")
        } else {
            ("final hand–target distance", "mm")
        };
        println!(
            "{} seed {}: cost {:.4e}, {what} {:.2} {unit}, {} iterations{}, {:.1} ms",
            summary.task,
            summary.seed,
            summary.cost,
            summary.task_error * 1e3,
            summary.iterations,
            if summary.converged {
                ""
            } else {
                " (not converged)"
            },
            seconds * 1e3
        );
    }
    Ok(())
}
