//! How a swimmer policy swims past the training horizon, in the trainer's own model (the
//! evaluation rollout: clamped torques, joints stopped at their range): rollouts of `--seconds`
//! (default 10) from `--trials` evaluation trials (seed 1), each with the target velocity
//! `--target` (m/s, default 0.1), and the same rollouts with no control. Prints, for each whole
//! second, the mean over the trials of `|v − target|`, `v` the centre of mass's mean forward
//! velocity over that second.
//!
//! `cargo run --release -p trainer --example swim_long -- POLICY [--trials N] [--seconds S] [--target V]`

mod common;

use msgs::policy::Policy;
use trainer::model::Model;

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let positional = common::positional(&args);
    let usage = "usage: swim_long POLICY [--trials N] [--seconds S] [--target V]";
    let policy_path = positional.first().ok_or_else(|| anyhow::anyhow!(usage))?;
    let trials = common::flag(&args, "--trials", 20.0)? as usize;
    let seconds = common::flag(&args, "--seconds", 10.0)?;
    let target = common::flag(&args, "--target", 0.1)?;
    anyhow::ensure!(
        trials > 0 && seconds >= 1.0 && target.is_finite(),
        "{usage}: at least one trial and one second, a finite target"
    );
    let task = trainer::cli::task_named("swimmer")?;
    let policy = Policy::read(std::path::Path::new(policy_path))?;
    let per_second = (1.0 / task.h).round() as usize;
    let whole = seconds.floor() as usize;
    let steps = whole * per_second + 1;
    // The mean forward velocity of the centre of mass over each whole second of a rollout.
    let speeds = |states: &[Vec<f64>]| -> Vec<f64> {
        (0..whole)
            .map(|s| {
                let (a, b) = (s * per_second, (s + 1) * per_second);
                let (pa, pb) = (
                    task.model.task_point(&states[a]),
                    task.model.task_point(&states[b]),
                );
                (pb[0] - pa[0]) / (per_second as f64 * task.h)
            })
            .collect()
    };
    let mut errors = [vec![0.0; whole], vec![0.0; whole]];
    for trial in task.sample_trials(1, trials) {
        let trial = trainer::task::Trial {
            target: [target, 0.0, 0.0],
            ..trial
        };
        let policy_states: Vec<Vec<f64>> =
            trainer::closed_loop::rollout_states(&task, &policy, &trial, steps)?
                .into_iter()
                .map(|(q, _)| q)
                .collect();
        let mut still = Vec::with_capacity(steps);
        trainer::eval::rollout_cost_steps(&task, &trial, steps, |_, q, _, u| {
            still.push(q.to_vec());
            u.iter_mut().for_each(|x| *x = 0.0);
            Ok(())
        })?;
        for (k, states) in [policy_states, still].iter().enumerate() {
            anyhow::ensure!(
                states.len() == steps,
                "a rollout left the finite states after {} of {steps} steps",
                states.len()
            );
            for (e, v) in errors[k].iter_mut().zip(speeds(states)) {
                *e += (v - target).abs() / trials as f64;
            }
        }
    }
    let show = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!(
        "swimmer, {trials} trials of seed 1 at target {target} m/s: mean |v - target| (m/s) in \
         seconds 1..{whole}"
    );
    println!("  policy     {}", show(&errors[0]));
    println!("  no control {}", show(&errors[1]));
    Ok(())
}
