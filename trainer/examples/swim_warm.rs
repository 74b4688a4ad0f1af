//! What a warm start of an underactuated model needs: optimizes `--trials` training trials
//! (seed 0) of the swimmer task cold, then warm-starts each from its own optimum twice, from
//! the positions alone and from the positions with the physics multipliers
//! (`Problem::warm_physics`), and prints iterations, cost, the largest unactuated force and the
//! time of each solve (decision 031).
//!
//! `cargo run --release -p trainer --example swim_warm -- [--trials N]`

mod common;

use trainer::trajopt::{solve, SolverOptions};

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let task = trainer::cli::task_named("swimmer")?;
    let trials = common::flag(&args, "--trials", 2.0)? as usize;
    anyhow::ensure!(trials > 0, "usage: swim_warm [--trials N], N at least 1");
    let options = SolverOptions::default();
    for (i, trial) in task.sample_training_trials(0, trials).iter().enumerate() {
        let p = task.problem(trial);
        let start = std::time::Instant::now();
        let cold = solve(&p, None, &options)?;
        let line = |what: &str, s: &trainer::trajopt::Solution, seconds: f64| {
            println!(
                "trial {i}, {what}: {} iterations, converged {}, cost {:.8e}, force {:.1e} N, {seconds:.2} s",
                s.iterations, s.converged, s.cost, s.physics_residual
            )
        };
        line("cold", &cold, start.elapsed().as_secs_f64());
        let physics = cold
            .physics
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("the swimmer's solution has multipliers"))?;
        for with_multipliers in [false, true] {
            let mut warm = p.clone();
            if with_multipliers {
                warm.warm_physics(physics);
            }
            let start = std::time::Instant::now();
            let s = solve(&warm, Some(&cold.q[1..]), &options)?;
            let what = if with_multipliers {
                "warm, positions and multipliers"
            } else {
                "warm, positions only"
            };
            line(what, &s, start.elapsed().as_secs_f64());
        }
    }
    Ok(())
}
