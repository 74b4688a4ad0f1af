//! How a policy holds after it reaches, in the trainer's own model: rollouts of `--seconds`
//! (default 11.5 s, the closed-loop hold check's jump interval) from the evaluation trials,
//! printing the final distance at the training horizon (2 s for the built-in tasks) and at the end, and the worst
//! distance from 1.5 s on.
//!
//! `cargo run --release -p trainer --example hold -- POLICY [TASK] [--trials N] [--seconds S]`

mod common;

use msgs::policy::Policy;
use trainer::model::Model;
use trainer::rollout::step_saturated;

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let positional = common::positional(&args);
    let policy_path = positional
        .first()
        .ok_or_else(|| anyhow::anyhow!("usage: hold POLICY [TASK] [--trials N] [--seconds S]"))?;
    let task_name = positional.get(1).copied().unwrap_or("arm");
    let trials = common::flag(&args, "--trials", 200.0)? as usize;
    let seconds = common::flag(&args, "--seconds", 11.5)?;
    let task = trainer::cli::task_named(task_name)?;
    let policy = Policy::read(std::path::Path::new(policy_path))?;
    let model = &task.model;
    let n = model.dof();
    // The task's time step, which is the policy's control period.
    let h = task.h;
    let steps = (seconds / h).round() as usize;
    let vmax = model.velocity_limits();
    let (mut at2, mut end, mut held) = (Vec::new(), Vec::new(), Vec::new());
    // Holds of still targets: a moving trial's target is held where it starts (the policy's
    // target velocity stays zero).
    for trial in task.sample_trials(1, trials) {
        let mut ev = policy.evaluator();
        let (mut q, mut v) = (trial.q0.clone(), trial.v0.clone());
        let mut u = vec![0.0; n];
        let mut worst: f64 = 0.0;
        for k in 1..=steps {
            ev.control(&q, &v, &trial.target, &mut u)?;
            ev.clamp(&mut u);
            (q, v) = step_saturated(model, h, &q, &v, &u, &vmax, model.position_limits())
                .ok_or_else(|| anyhow::anyhow!("singular mass matrix"))?;
            let p = model.task_point(&q);
            let d = (0..3)
                .map(|i| (p[i] - trial.target[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            if k == task.horizon {
                at2.push(d);
            }
            if k as f64 * h >= 1.5 - 1e-9 {
                worst = worst.max(d);
            }
            if k == steps {
                end.push(d);
            }
        }
        held.push(worst);
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        format!(
            "mean {:.2} mm, median {:.2}, 90th percentile {:.2}, worst {:.2}",
            mean * 1e3,
            v[v.len() / 2] * 1e3,
            v[(v.len() * 9) / 10] * 1e3,
            v[v.len() - 1] * 1e3
        )
    };
    println!("{trials} trials, {seconds} s each, in the trainer's model:");
    println!("  distance at 2 s:        {}", stats(&mut at2));
    println!("  distance at the end:    {}", stats(&mut end));
    println!("  worst from 1.5 s on:    {}", stats(&mut held));
    Ok(())
}
