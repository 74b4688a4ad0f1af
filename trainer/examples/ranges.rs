//! Where a policy's misses are, against where the optimal reaches end: over the test trials of
//! `--seed` (default 1, `trainer eval`'s), how many optima end with a joint more than
//! `--outside` rad (default 0.05) past the task's trial ranges (the box the initial poses and
//! the targets' poses are drawn from), and how many of `POLICY`'s rollouts (those of `trainer
//! eval`, joint stops included) end more than `--far` mm (default 20) from the target, with
//! the miss rate of each group (decision 024).
//!
//! `cargo run --release -p trainer --example ranges -- POLICY [TASK] [--seed S] [--trials N]
//! [--far MM] [--outside RAD]`

use msgs::policy::Policy;
use trainer::trajopt::{solve, SolverOptions};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str, default: f64| -> anyhow::Result<f64> {
        match args.iter().position(|a| a == name) {
            Some(k) => Ok(args
                .get(k + 1)
                .ok_or_else(|| anyhow::anyhow!("{name} needs a value"))?
                .parse()?),
            None => Ok(default),
        }
    };
    let positional: Vec<&String> = args
        .iter()
        .enumerate()
        .filter(|(k, a)| !a.starts_with("--") && (*k == 0 || !args[k - 1].starts_with("--")))
        .map(|(_, a)| a)
        .collect();
    let policy_path = positional.first().ok_or_else(|| {
        anyhow::anyhow!(
            "usage: ranges POLICY [TASK] [--seed S] [--trials N] [--far MM] [--outside RAD]"
        )
    })?;
    let task = trainer::cli::task_named(positional.get(1).map_or("arm", |s| s.as_str()))?;
    let policy = Policy::read(std::path::Path::new(policy_path.as_str()))?;
    let seed = flag("--seed", 1.0)? as u64;
    let trials = flag("--trials", 1000.0)? as usize;
    let far = flag("--far", 20.0)? * 1e-3;
    let margin = flag("--outside", 0.05)?;
    let ranges = &task.init_range;
    let n = ranges.len();
    // (trials, misses) with the optimum's end outside the ranges, and inside.
    let (mut outside, mut inside) = ((0, 0), (0, 0));
    let mut misses = Vec::new();
    for (k, trial) in task.sample_trials(seed, trials).into_iter().enumerate() {
        let s = solve(&task.problem(&trial), None, &SolverOptions::default())?;
        let end = &s.states.last().expect("a solved trajectory has states")[..n];
        let past = (0..n)
            .map(|i| (ranges[i].0 - end[i]).max(end[i] - ranges[i].1).max(0.0))
            .fold(0.0, f64::max);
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
