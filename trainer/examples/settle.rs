//! How soon the optimal trajectories settle: for each trial of the evaluation seed, the largest
//! hand–target distance from `--from` seconds (default 1.5 s) to the end of the horizon, over the
//! optimal trajectory itself. What a policy could at best do on the same reaches, and so the
//! bound the optimizer's cost puts on "within 1 cm after 1.5 s".
//!
//! `cargo run --release -p trainer --example settle -- [TASK] [--trials N] [--from S]`

mod common;

use trainer::model::Model;
use trainer::trajopt::{solve, SolverOptions};

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let task_name = common::positional(&args).first().copied().unwrap_or("arm");
    let task = trainer::cli::task_named(task_name)?;
    let trials = common::flag(&args, "--trials", 200.0)? as usize;
    let from = common::flag(&args, "--from", 1.5)?;
    let first = (from / task.h).round() as usize;
    let mut worst = Vec::new();
    for trial in task.sample_trials(1, trials) {
        let p = task.problem(&trial);
        let s = solve(&p, None, &SolverOptions::default())?;
        let w = (first..=task.horizon)
            .map(|t| {
                let hand = task.model.task_point(&s.q[t]);
                let target = trial.target_at(task.h, t);
                (0..3)
                    .map(|k| (hand[k] - target[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max);
        worst.push(w);
    }
    worst.sort_by(f64::total_cmp);
    let q = |f: f64| worst[((worst.len() - 1) as f64 * f).round() as usize] * 1e3;
    let over = worst.iter().filter(|&&w| w > 0.01).count();
    println!(
        "{task_name}: optimal trajectories of {trials} trials (seed 1), worst distance from {from} s \
         to {} s: median {:.2} mm, 90th percentile {:.2}, 99th {:.2}, worst {:.2}; {over} over 1 cm",
        task.horizon as f64 * task.h,
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0)
    );
    Ok(())
}
