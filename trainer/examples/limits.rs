//! How far optimal trajectories and policy rollouts leave the URDF position limits: over the
//! evaluation trials (seed 1), how many optima (the optimizer has no hard stops, only the
//! `cost.position_limit` term) and how many rollouts of `POLICY` without stops pass a limit by
//! more than a milliradian, and by how much at worst; and how many rollouts with the stops of
//! `trainer eval` (and rapier) end a step on one.
//!
//! `cargo run --release -p trainer --example limits -- POLICY [TASK] [--trials N]`

mod common;

use msgs::policy::Policy;
use trainer::model::Model;
use trainer::rollout::step_saturated;
use trainer::trajopt::{solve, SolverOptions};

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let trials = common::flag(&args, "--trials", 300.0)? as usize;
    let positional = common::positional(&args);
    let policy_path = positional
        .first()
        .ok_or_else(|| anyhow::anyhow!("usage: limits POLICY [TASK] [--trials N]"))?;
    let task = trainer::cli::task_named(positional.get(1).copied().unwrap_or("arm"))?;
    let policy = Policy::read(std::path::Path::new(policy_path))?;
    let model = &task.model;
    let n = model.dof();
    let bounds = model.position_limits();
    let vmax = model.velocity_limits();
    let outside = |q: &[f64]| common::outside(q, bounds);
    let free = vec![(f64::NEG_INFINITY, f64::INFINITY); n];
    let (mut opt_worst, mut pol_worst, mut opt_count, mut pol_count) = (0.0f64, 0.0f64, 0, 0);
    let mut stopped = 0;
    for trial in task.sample_trials(1, trials) {
        let p = task.problem(&trial);
        let s = solve(&p, None, &SolverOptions::default())?;
        let o = s
            .states
            .iter()
            .map(|x| outside(&x[..n]))
            .fold(0.0, f64::max);
        opt_count += usize::from(o > 1e-3);
        opt_worst = opt_worst.max(o);
        let mut worst: f64 = 0.0;
        let mut on_stop = false;
        for (stops, bounds) in [(false, &free[..]), (true, bounds)] {
            let mut ev = policy.evaluator();
            let (mut q, mut v) = (trial.q0.clone(), trial.v0.clone());
            let mut u = vec![0.0; n];
            for _ in 0..p.horizon {
                ev.control(&q, &v, &trial.target, &mut u)?;
                ev.clamp(&mut u);
                (q, v) = step_saturated(model, p.h, &q, &v, &u, &vmax, bounds)
                    .ok_or_else(|| anyhow::anyhow!("singular mass matrix"))?;
                if stops {
                    on_stop |= (0..n).any(|i| q[i] == bounds[i].0 || q[i] == bounds[i].1);
                } else {
                    worst = worst.max(outside(&q));
                }
            }
        }
        stopped += usize::from(on_stop);
        pol_count += usize::from(worst > 1e-3);
        pol_worst = pol_worst.max(worst);
    }
    println!(
        "{trials} trials of {} (position-limit weight {}): optima past a limit by over 1 mrad: \
         {opt_count}, worst {opt_worst:.3} rad; policy rollouts without stops: \
         {pol_count}, worst {pol_worst:.3} rad; with stops, rollouts that reach one: {stopped}",
        task.name, task.weights.position_limit
    );
    Ok(())
}
