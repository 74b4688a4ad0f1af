//! Where a policy's misses are, against where the optimal reaches end: over the test trials of
//! `--seed` (default 1, `trainer eval`'s), how many optima end with a joint more than
//! `--outside` rad (default 0.05) past the task's trial ranges (the box the initial poses and
//! the targets' poses are drawn from), and how many of `POLICY`'s rollouts (those of `trainer
//! eval`, joint stops included) end more than `--far` mm (default 20) from the target, with
//! the miss rate of each group (decision 024).
//!
//! `cargo run --release -p trainer --example ranges -- POLICY [TASK] [--seed S] [--trials N]
//! [--far MM] [--outside RAD]`

mod common;

use msgs::policy::Policy;
use trainer::trajopt::{solve, SolverOptions};

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let positional = common::positional(&args);
    let policy_path = positional.first().ok_or_else(|| {
        anyhow::anyhow!(
            "usage: ranges POLICY [TASK] [--seed S] [--trials N] [--far MM] [--outside RAD]"
        )
    })?;
    let task = trainer::cli::task_named(positional.get(1).copied().unwrap_or("arm"))?;
    let policy = Policy::read(std::path::Path::new(policy_path))?;
    let seed = common::flag(&args, "--seed", 1.0)? as u64;
    let trials = common::flag(&args, "--trials", 1000.0)? as usize;
    let far = common::flag(&args, "--far", 20.0)? * 1e-3;
    let margin = common::flag(&args, "--outside", 0.05)?;
    let ranges = &task.init_range;
    let n = ranges.len();
    // (trials, misses) with the optimum's end outside the ranges, and inside.
    let (mut outside, mut inside) = ((0, 0), (0, 0));
    let mut misses = Vec::new();
    for (k, trial) in task.sample_trials(seed, trials).into_iter().enumerate() {
        let s = solve(&task.problem(&trial), None, &SolverOptions::default())?;
        let end = &s.states.last().expect("a solved trajectory has states")[..n];
        let past = common::outside(end, ranges);
        let (_, distance) = trainer::eval::rollout_cost(&task, &policy, &trial)?;
        let missed = distance > far;
        let group = if past > margin {
            &mut outside
        } else {
            &mut inside
        };
        group.0 += 1;
        group.1 += usize::from(missed);
        if missed {
            misses.push((k, distance, past));
        }
    }
    let rate = |(t, m): (usize, usize)| 100.0 * m as f64 / t.max(1) as f64;
    println!(
        "{trials} test trials of {} (seed {seed}): {} optima end more than {margin} rad outside \
         the trial ranges; {} rollouts end over {:.0} mm away, {} of them with the optimum \
         outside; miss rate {:.2} % outside, {:.2} % inside",
        task.name,
        outside.0,
        misses.len(),
        far * 1e3,
        outside.1,
        rate(outside),
        rate(inside)
    );
    for (k, distance, past) in misses {
        println!(
            "  trial {k}: {:.1} mm; the optimum ends {past:.2} rad outside the ranges",
            distance * 1e3
        );
    }
    Ok(())
}
