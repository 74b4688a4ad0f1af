//! `trainer bench`: medians of the optimizer's hot paths, single-threaded.
//!
//! For each task it times, on the same trial every repetition: a cold solve (from the
//! inverse-kinematics guess), a warm-started solve after the target moves by 1 cm, and the
//! feedback gains of the solved trajectory.

use std::time::Instant;

use anyhow::{bail, Result};

use crate::task::{Task, TaskKind, H, T};
use crate::trajopt::{feedback_gains, solve, Problem, SolverOptions};

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Repetitions of each measurement (the median is printed).
    #[arg(long, default_value_t = 15)]
    pub reps: usize,
    /// Trial seed of the timed problems.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also solve this many different trials per task once each and summarize them
    /// (0 to skip).
    #[arg(long, default_value_t = 20)]
    pub sweep: usize,
    /// Which part to time.
    #[arg(long, value_enum, default_value_t = Part::All)]
    pub part: Part,
    /// Time these tasks (shipped names or task files, comma separated) instead of arm, nlink2,
    /// nlink5 and nlink10.
    #[arg(long, value_delimiter = ',', value_name = "NAME|FILE.toml")]
    pub task: Vec<String>,
}

/// The tasks `--task` names, or the default four.
fn tasks(args: &BenchArgs) -> Result<Vec<Task>> {
    if args.task.is_empty() {
        TASKS.iter().map(|&k| Ok(Task::new(k)?)).collect()
    } else {
        args.task
            .iter()
            .map(|n| crate::cli::task_named(n))
            .collect()
    }
}

/// The parts `trainer bench` can time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    All,
    /// Trajectory optimization and gains.
    Trajopt,
    /// One loss-and-gradient evaluation of the policy regression.
    Regression,
}

/// The tasks every trajectory benchmark covers.
const TASKS: [TaskKind; 4] = [
    TaskKind::Arm,
    TaskKind::Nlink { links: 2 },
    TaskKind::Nlink { links: 5 },
    TaskKind::Nlink { links: 10 },
];

/// Median and iteration count of one measured operation.
struct Timing {
    median_ms: f64,
    iterations: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn time<F: FnMut() -> Result<usize>>(reps: usize, mut f: F) -> Result<Timing> {
    let mut samples = Vec::with_capacity(reps);
    let mut iterations = 0;
    for _ in 0..reps {
        let start = Instant::now();
        iterations = f()?;
        samples.push(start.elapsed().as_secs_f64() * 1e3);
    }
    Ok(Timing {
        median_ms: median(samples),
        iterations,
    })
}

pub fn run(args: BenchArgs) -> Result<()> {
    if args.reps == 0 {
        bail!("--reps must be at least 1");
    }
    if args.part != Part::Regression {
        trajopt(&args)?;
    }
    if args.part != Part::Trajopt {
        regression(args.reps)?;
    }
    Ok(())
}

/// One loss-and-gradient evaluation over the arm's 100-trial dataset (10,000 samples) with the
/// default network, with and without the tangent term, on one thread and on all.
fn regression(reps: usize) -> Result<()> {
    use crate::policy::feature_map;
    use crate::regression::{fit_normalization, loss_and_gradient, Architecture, Dataset};
    use crate::train::{samples, solve_trials};
    let task = Task::new(TaskKind::Arm)?;
    let trials = task.sample_trials(0, 100);
    let solved = solve_trials(&task, &trials)?;
    let raw = samples(&trials, &solved);
    let fmap = feature_map(&task);
    let norm = fit_normalization(&raw, &fmap);
    let data = Dataset::build(&raw, &fmap, &norm);
    let arch = Architecture::new(fmap.width(), &[10, 10], 4);
    let params = arch.initial_parameters(0);
    let mut grad = vec![0.0; params.len()];
    let all = rayon::current_num_threads();
    println!(
        "\npolicy regression, arm, {} samples, network {:?} ({} parameters), median of {reps}",
        data.len(),
        arch.widths,
        params.len()
    );
    println!(
        "{:<26} {:>12} {:>14}",
        "loss + gradient",
        "1 thread",
        format!("{all} threads")
    );
    for (label, alpha) in [("controls only (α = 0)", 0.0), ("with gains (α = 1)", 1.0)] {
        let mut cells = Vec::new();
        for threads in [1, all] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?;
            let t = pool.install(|| {
                time(reps, || {
                    loss_and_gradient(&arch, &params, &data, alpha, Some(&mut grad));
                    Ok(0)
                })
            })?;
            cells.push(t.median_ms);
        }
        println!("{label:<26} {:>9.2} ms {:>11.2} ms", cells[0], cells[1]);
    }
    Ok(())
}

fn trajopt(args: &BenchArgs) -> Result<()> {
    println!(
        "trajectory optimization, T = {T}, h = {H} s, one thread, median of {} runs (seed {})",
        args.reps, args.seed
    );
    println!(
        "{:<8} {:>16} {:>20} {:>10} {:>18}",
        "task", "cold solve (its)", "warm +1 cm (its)", "gains", "cold solve + gains"
    );
    for task in tasks(args)? {
        let trial = task.sample_trials(args.seed, 1).pop().expect("one trial");
        let problem = Problem::for_trial(&task.model, &trial, task.weights, H, T);
        let options = SolverOptions::default();
        let solution = solve(&problem, None, &options)?;
        let cold = time(
            args.reps,
            || Ok(solve(&problem, None, &options)?.iterations),
        )?;
        let mut moved = problem.clone();
        moved.target[0] += 0.01;
        let warm = time(args.reps, || {
            Ok(solve(&moved, Some(&solution.q[1..]), &options)?.iterations)
        })?;
        let gains = time(args.reps, || {
            feedback_gains(&problem, &solution)?;
            Ok(0)
        })?;
        let both = time(args.reps, || {
            let s = solve(&problem, None, &options)?;
            feedback_gains(&problem, &s)?;
            Ok(s.iterations)
        })?;
        println!(
            "{:<8} {:>10.2} ms ({:>2}) {:>13.2} ms ({:>2}) {:>7.2} ms {:>15.2} ms",
            task.name,
            cold.median_ms,
            cold.iterations,
            warm.median_ms,
            warm.iterations,
            gains.median_ms,
            both.median_ms
        );
    }
    if args.sweep > 0 {
        sweep(args, args.sweep)?;
    }
    Ok(())
}

/// Cold solve plus gains on `count` different trials per task: the spread over problems.
fn sweep(args: &BenchArgs, count: usize) -> Result<()> {
    println!("\ncold solve + gains over {count} trials (the first {count} of seed 0), one thread");
    println!(
        "{:<8} {:>10} {:>10} {:>10} {:>10} {:>14} {:>14}",
        "task", "median ms", "max ms", "mean its", "max its", "mean dist mm", "max dist mm"
    );
    for task in tasks(args)? {
        let options = SolverOptions::default();
        let (mut ms, mut its, mut dist) = (Vec::new(), Vec::new(), Vec::new());
        for trial in task.sample_trials(0, count) {
            let problem = Problem::for_trial(&task.model, &trial, task.weights, H, T);
            let start = Instant::now();
            let s = solve(&problem, None, &options)?;
            feedback_gains(&problem, &s)?;
            ms.push(start.elapsed().as_secs_f64() * 1e3);
            its.push(s.iterations as f64);
            dist.push(s.task_error * 1e3);
        }
        let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:<8} {:>10.2} {:>10.2} {:>10.1} {:>10.0} {:>14.2} {:>14.2}",
            task.name,
            median(ms.clone()),
            max(&ms),
            mean(&its),
            max(&its),
            mean(&dist),
            max(&dist)
        );
    }
    Ok(())
}
