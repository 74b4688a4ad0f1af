//! `trainer bench`: medians of the optimizer's hot paths, single-threaded.
//!
//! For each task it times, on the same trial every repetition: a cold solve (from the
//! inverse-kinematics guess), a warm-started solve after the target moves by 1 cm, and the
//! feedback gains of the solved trajectory.

use std::time::Instant;

use anyhow::{bail, Result};

use crate::task::{Task, TaskKind};
use crate::trajopt::{feedback_gains, solve, Phase, PhaseBench, Problem, SolverOptions};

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
    /// Print the trajectory figures as JSON lines (one object per task, then the peer baseline)
    /// instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Skip the peer baseline (CasADi + IPOPT on the same arm problem, through `python3`).
    #[arg(long)]
    pub no_peer: bool,
    /// The peer baseline's script.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python/casadi_trajopt.py"))]
    pub peer_script: std::path::PathBuf,
    /// Time these tasks (shipped names or task files, comma separated) instead of arm, nlink2,
    /// nlink5 and nlink10.
    #[arg(long, value_delimiter = ',', value_name = "NAME|FILE.toml")]
    pub task: Vec<String>,
    /// Move each timed trial's target at this velocity (m/s, `vx,vy,vz`): the trajectory
    /// figures and the peer baseline of a moving target.
    #[arg(long, value_delimiter = ',', value_name = "VX,VY,VZ")]
    pub target_velocity: Option<Vec<f64>>,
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
    /// Wall-clock median.
    median_ms: f64,
    /// Median of the CPU time this thread ran (`CLOCK_THREAD_CPUTIME_ID`), which time
    /// spent waiting for a core on a loaded machine does not inflate; the wall-clock figure where
    /// that file is missing.
    cpu_ms: f64,
    iterations: usize,
}

/// CPU time this thread has run, in nanoseconds (`CLOCK_THREAD_CPUTIME_ID`, Linux); `None`
/// elsewhere.
#[cfg(target_os = "linux")]
fn thread_cpu_ns() -> Option<u64> {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: clock_gettime writes one timespec (two 64-bit fields on 64-bit Linux) into `ts`.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then(|| ts.sec as u64 * 1_000_000_000 + ts.nsec as u64)
}

#[cfg(not(target_os = "linux"))]
fn thread_cpu_ns() -> Option<u64> {
    None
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
    let mut cpu = Vec::with_capacity(reps);
    let mut iterations = 0;
    for _ in 0..reps {
        let start = Instant::now();
        let c0 = thread_cpu_ns();
        iterations = f()?;
        let wall = start.elapsed().as_secs_f64() * 1e3;
        samples.push(wall);
        cpu.push(match (c0, thread_cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
            _ => wall,
        });
    }
    Ok(Timing {
        median_ms: median(samples),
        cpu_ms: median(cpu),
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
    let solved = solve_trials(&task, &trials, 0)?;
    let raw = samples(
        &solved.trials,
        &solved.solved,
        &crate::policy::command_indices(&task),
        task.h,
    );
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
    if !args.json {
        println!(
            "trajectory optimization (each task's T and h; the built-in tasks' T = {}, h = {} s), one thread, median of {} runs (seed {})",
            crate::task::T,
            crate::task::H,
            args.reps, args.seed
        );
        println!(
            "CPU time of the timing thread (wall clock in brackets where it differs by > 20 %)"
        );
        println!(
            "{:<8} {:>16} {:>20} {:>10} {:>18}",
            "task", "cold solve (its)", "warm +1 cm (its)", "gains", "cold solve + gains"
        );
    }
    let mut arm_cost = None;
    let mut profiles = Vec::new();
    for task in tasks(args)? {
        let mut trial = task.sample_trials(args.seed, 1).pop().expect("one trial");
        if let Some(v) = &args.target_velocity {
            let &[x, y, z] = v.as_slice() else {
                bail!(
                    "--target-velocity takes three values, vx,vy,vz (got {})",
                    v.len()
                );
            };
            trial.target_velocity = [x, y, z];
        }
        let problem = task.problem(&trial);
        let options = SolverOptions::default();
        let solution = solve(&problem, None, &options)?;
        let cold = time(
            args.reps,
            || Ok(solve(&problem, None, &options)?.iterations),
        )?;
        let mut moved = problem.clone();
        moved.target[0] += 0.01;
        // An underactuated model's warm start keeps the multipliers too (decision 031).
        if let Some(physics) = &solution.physics {
            moved.warm_physics(physics);
        }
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
        if task.name == "arm" {
            arm_cost = Some((task.clone(), trial.clone(), solution.cost));
        }
        let phases = phases(args.reps, &problem, &solution)?;
        profiles.push((task.name.clone(), phases.clone()));
        if args.json {
            let line = serde_json::json!({
                "task": task.name,
                "seed": args.seed,
                "reps": args.reps,
                "cold_ms": cold.cpu_ms,
                "cold_iterations": cold.iterations,
                "warm_ms": warm.cpu_ms,
                "warm_iterations": warm.iterations,
                "gains_ms": gains.cpu_ms,
                "cold_plus_gains_ms": both.cpu_ms,
                "wall_ms": {
                    "cold": cold.median_ms,
                    "warm": warm.median_ms,
                    "gains": gains.median_ms,
                    "cold_plus_gains": both.median_ms,
                },
                "cost": solution.cost,
                "phase_ms": phases.json(),
                "factorization_multiply_adds": phases.factor_madds,
            });
            println!("{line}");
        } else {
            let wall = [&cold, &warm, &gains, &both]
                .iter()
                .filter(|t| (t.median_ms - t.cpu_ms).abs() > 0.2 * t.cpu_ms)
                .map(|t| format!("{:.2}", t.median_ms))
                .collect::<Vec<_>>();
            println!(
                "{:<8} {:>10.2} ms ({:>2}) {:>13.2} ms ({:>2}) {:>7.2} ms {:>15.2} ms{}",
                task.name,
                cold.cpu_ms,
                cold.iterations,
                warm.cpu_ms,
                warm.iterations,
                gains.cpu_ms,
                both.cpu_ms,
                if wall.is_empty() {
                    String::new()
                } else {
                    format!("  [wall {}]", wall.join(", "))
                }
            );
        }
    }
    if !args.json {
        println!(
            "\none iteration's pieces at the optimum, CPU ms per call (median of {}): inverse \
             dynamics of all T stages (f64), their Jacobians ∂ID/∂(q, q̇, q̈), their gravity \
             Jacobians ∂g/∂q, residuals only (a trial point), Gauss–Newton \
             linearization (Jacobians, JᵀJ), exact Newton terms, factorization (copy, damp, \
             banded Cholesky), substitution; the factorization's multiply–adds and rate",
            args.reps
        );
        println!(
            "{:<8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>12} {:>8}",
            "task",
            "ID",
            "ID jac",
            "g jac",
            "resid",
            "GN lin",
            "Newton",
            "factor",
            "subst",
            "factor madd",
            "Gmadd/s"
        );
        for (name, p) in &profiles {
            let cells: String = p.ms.iter().map(|ms| format!(" {ms:>7.3}")).collect();
            println!(
                "{:<8}{cells} {:>12} {:>8.2}",
                name,
                p.factor_madds,
                p.factor_madds as f64 / (p.ms[6] * 1e6)
            );
        }
    }
    if !args.no_peer {
        if let Some((task, trial, cost)) = arm_cost {
            peer(args, &task, &trial, cost)?;
        }
    }
    if args.sweep > 0 && !args.json {
        sweep(args, args.sweep)?;
    }
    Ok(())
}

/// CPU medians of one solver iteration's pieces ([`Phase`]) at a solution.
#[derive(Clone)]
struct Phases {
    ms: [f64; 8],
    /// Multiply–adds of one banded Cholesky of the `N = T·n` unknowns with half-bandwidth
    /// `kd = 3n − 1`: `N·kd(kd+1)/2` (the band fully used; the first rows have less).
    factor_madds: u64,
}

const PHASES: [(Phase, &str); 8] = [
    (Phase::InverseDynamics, "inverse_dynamics"),
    (Phase::Jacobians, "id_jacobians"),
    (Phase::GravityJacobians, "gravity_jacobians"),
    (Phase::Residuals, "residuals"),
    (Phase::GaussNewton, "gauss_newton"),
    (Phase::NewtonTerms, "newton_terms"),
    (Phase::Factorization, "factorization"),
    (Phase::Substitution, "substitution"),
];

impl Phases {
    fn json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for ((_, name), ms) in PHASES.iter().zip(self.ms) {
            m.insert(name.to_string(), ms.into());
        }
        m.into()
    }
}

fn phases<M: crate::model::Model>(
    reps: usize,
    problem: &Problem<'_, M>,
    solution: &crate::trajopt::Solution,
) -> Result<Phases> {
    let mut bench = PhaseBench::new(problem, &solution.q[1..]);
    let mut ms = [0.0; 8];
    for (k, (phase, _)) in PHASES.iter().enumerate() {
        ms[k] = time(reps, || {
            bench.run(*phase);
            Ok(0)
        })?
        .cpu_ms;
    }
    let n = problem.dof() as u64;
    let (big_n, kd) = (problem.horizon as u64 * n, 3 * n - 1);
    Ok(Phases {
        ms,
        factor_madds: big_n * kd * (kd + 1) / 2,
    })
}

/// The arm problem of `trial` as the peer script reads it: the model's parameters, the cost,
/// the discretization and our cold-start guess.
fn peer_problem(
    task: &Task,
    m: &crate::model::Chain,
    trial: &crate::task::Trial,
) -> serde_json::Value {
    use crate::model::JointKind;
    let problem = task.problem(trial);
    let bodies: Vec<serde_json::Value> = m
        .bodies
        .iter()
        .map(|b| {
            serde_json::json!({
                "parent": b.parent,
                "kind": match b.kind {
                    JointKind::Revolute => "revolute",
                    JointKind::Prismatic => "prismatic",
                },
                "axis": b.axis,
                "rot_tree": b.rot_tree,
                "pos_tree": b.pos_tree,
                "mass": b.mass,
                "com": b.com,
                "inertia": b.inertia,
                "damping": b.damping,
                "effort": b.effort,
            })
        })
        .collect();
    serde_json::json!({
        "h": task.h,
        "horizon": task.horizon,
        "q0": trial.q0,
        "v0": trial.v0,
        "target": trial.target,
        "target_velocity": trial.target_velocity,
        "weights": {
            "task": task.weights.task,
            "effort": task.weights.effort,
            "velocity": task.weights.velocity,
            "limit": task.weights.limit,
            "effort_reference": task.weights.effort_reference,
            "terminal": task.weights.terminal,
            "terminal_velocity": task.weights.terminal_velocity,
            "position_limit": task.weights.position_limit,
        },
        // [lower, upper] per coordinate; an unbounded side is null.
        "position_limits": crate::model::Model::position_limits(m).iter().map(|(lo, hi)| {
            let side = |x: f64| x.is_finite().then_some(x);
            serde_json::json!([side(*lo), side(*hi)])
        }).collect::<Vec<_>>(),
        "gravity": m.gravity,
        "task_point": { "body": m.task_point.body, "offset": m.task_point.offset },
        "bodies": bodies,
        "guess": problem.initial_guess(),
    })
}

/// Runs the peer baseline on the arm problem and prints its time and cost beside ours; says
/// that it was skipped when `python3` or `casadi` is missing.
fn peer(args: &BenchArgs, task: &Task, trial: &crate::task::Trial, our_cost: f64) -> Result<()> {
    let skipped = |why: String| {
        if args.json {
            println!(
                "{}",
                serde_json::json!({ "peer": "casadi-ipopt", "skipped": why })
            );
        } else {
            println!("\npeer baseline (CasADi + IPOPT, arm) skipped: {why}");
        }
    };
    if !args.peer_script.is_file() {
        skipped(format!("no script at {}", args.peer_script.display()));
        return Ok(());
    }
    let Some(chain) = task.model.as_chain() else {
        skipped(format!(
            "the peer script models URDF chains, not the {}",
            task.model.name()
        ));
        return Ok(());
    };
    let path = std::env::temp_dir().join(format!("trainer-bench-peer-{}.json", std::process::id()));
    std::fs::write(&path, peer_problem(task, chain, trial).to_string())?;
    let out = std::process::Command::new("python3")
        .arg(&args.peer_script)
        .arg(&path)
        .arg("--reps")
        .arg(args.reps.to_string())
        .env("OMP_NUM_THREADS", "1")
        .output();
    let _ = std::fs::remove_file(&path);
    let out = match out {
        Ok(o) => o,
        Err(e) => {
            skipped(format!("cannot run python3: {e}"));
            return Ok(());
        }
    };
    if out.status.code() == Some(3) {
        skipped(String::from_utf8_lossy(&out.stderr).trim().to_string());
        return Ok(());
    }
    if !out.status.success() {
        bail!(
            "peer baseline failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| anyhow::anyhow!("peer baseline printed {line:?}: {e}"))?;
    let peer_cost = v["cost"].as_f64().unwrap_or(f64::NAN);
    let rel = (peer_cost - our_cost).abs() / our_cost.abs().max(f64::MIN_POSITIVE);
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "peer": "casadi-ipopt",
                "task": "arm",
                "cold_ms": v["median_ms"],
                "wall_ms": v["wall_ms"],
                "iterations": v["iterations"],
                "status": v["status"],
                "cost": peer_cost,
                "our_cost": our_cost,
                "relative_cost_difference": rel,
            })
        );
    } else {
        println!(
            "\npeer baseline, arm (seed {}), CasADi + IPOPT exact Hessian, same cold start: \
             {:.2} ms CPU ({} its, {}), cost {peer_cost:.12e}; ours {our_cost:.12e} (relative \
             difference {rel:.1e})",
            args.seed,
            v["median_ms"].as_f64().unwrap_or(f64::NAN),
            v["iterations"],
            v["status"].as_str().unwrap_or("?"),
        );
    }
    Ok(())
}

/// Cold solve plus gains on `count` different trials per task: the spread over problems.
fn sweep(args: &BenchArgs, count: usize) -> Result<()> {
    println!("\ncold solve + gains over {count} trials (the first {count} of seed 0), one thread");
    println!(
        "{:<8} {:>10} {:>10} {:>10} {:>10} {:>14} {:>14} {:>12} {:>9}",
        "task",
        "median ms",
        "max ms",
        "mean its",
        "max its",
        "mean dist mm",
        "max dist mm",
        "unconverged",
        "no gains"
    );
    for task in tasks(args)? {
        let options = SolverOptions::default();
        let (mut ms, mut its, mut dist) = (Vec::new(), Vec::new(), Vec::new());
        // Solves stopped at the iteration cap, and optima whose gains do not exist (their
        // Hessian is not positive definite; training skips these): counted, not fatal.
        let (mut unconverged, mut no_gains) = (0, 0);
        for (k, trial) in task.sample_trials(0, count).into_iter().enumerate() {
            let problem = task.problem(&trial);
            let start = Instant::now();
            let c0 = thread_cpu_ns();
            let s = solve(&problem, None, &options)?;
            unconverged += usize::from(!s.converged);
            if let Err(e) = feedback_gains(&problem, &s) {
                no_gains += 1;
                tracing::warn!(
                    "{} sweep trial {k}: gains: {e} ({} iterations, converged {})",
                    task.name,
                    s.iterations,
                    s.converged
                );
            }
            let wall = start.elapsed().as_secs_f64() * 1e3;
            ms.push(match (c0, thread_cpu_ns()) {
                (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
                _ => wall,
            });
            its.push(s.iterations as f64);
            dist.push(s.task_error * 1e3);
            tracing::debug!(
                task = %task.name,
                trial = k,
                cost = s.cost,
                iterations = s.iterations,
                converged = s.converged,
                task_error = s.task_error,
                "sweep trial"
            );
        }
        let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:<8} {:>10.2} {:>10.2} {:>10.1} {:>10.0} {:>14.2} {:>14.2} {:>12} {:>9}",
            task.name,
            median(ms.clone()),
            max(&ms),
            mean(&its),
            max(&its),
            mean(&dist),
            max(&dist),
            unconverged,
            no_gains
        );
    }
    Ok(())
}
