//! The "no control" row of a task's table V-A: the expected cost and mean final task error of
//! zero commands over `trainer eval`'s test trials (seed 1), rolled out as `trainer eval` rolls
//! out a policy (`eval::rollout_cost_with`). For the swimmer it is what the current does to a
//! swimmer that does not swim.
//!
//! `cargo run --release -p trainer --example no_control -- TASK [--trials N]`

mod common;

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let positional = common::positional(&args);
    let usage = "usage: no_control TASK [--trials N]";
    let name = positional.first().ok_or_else(|| anyhow::anyhow!(usage))?;
    let count = common::flag(&args, "--trials", 1000.0)? as usize;
    anyhow::ensure!(count > 0, "{usage}: at least one trial");
    let task = trainer::cli::task_named(name)?;
    let trials = task.sample_trials(1, count);
    let (mut cost, mut error) = (0.0, 0.0);
    for trial in &trials {
        let (c, e) = trainer::eval::rollout_cost_with(&task, trial, |_, _, _, u| {
            u.fill(0.0);
            Ok(())
        })?;
        cost += c;
        error += e;
    }
    let n = count as f64;
    println!(
        "{name}, no control, {count} test trials (seed 1): expected cost {:.4}, mean final task error {:.4}",
        cost / n,
        error / n
    );
    Ok(())
}
