//! How much of a swimmer optimum is its time step: optimizes `--trials` training trials (seed 0)
//! of the swimmer task at step `--h` (default the task's 0.02 s; the horizon is scaled to keep
//! 2 s) with the velocity regularizer `--velocity-weight` (default the task's), then replays each
//! optimum's controls open loop in the same model at 1 ms steps (each control held for its
//! period) and prints, per trial and on average, the joints' fastest rate, the mean forward
//! speed over the 2 s in the optimizer's model and in the 1 ms replay, and how far apart the
//! two centres of mass end.
//!
//! A large gap means the optimizer's discretization, not the physics, carries the swimmer: the
//! 20 ms step's explicit drag gives fast strokes thrust that finer steps do not (docs/tasks.md,
//! "The swimmer's time step").
//!
//! `cargo run --release -p trainer --example swim_step -- [--trials N] [--h H] [--velocity-weight W]`

mod common;

use trainer::model::Model;

fn main() -> anyhow::Result<()> {
    let args = common::args();
    let usage = "usage: swim_step [--trials N] [--h H] [--velocity-weight W]";
    let mut task = trainer::cli::task_named("swimmer")?;
    let trials = common::flag(&args, "--trials", 6.0)? as usize;
    let h = common::flag(&args, "--h", task.h)?;
    let w = common::flag(&args, "--velocity-weight", task.weights.velocity)?;
    let fine = 1e-3;
    let per_step = (h / fine).round() as usize;
    anyhow::ensure!(
        trials > 0 && w.is_finite() && w >= 0.0 && per_step >= 1,
        "{usage}: at least one trial, a step of at least 1 ms, a weight >= 0"
    );
    anyhow::ensure!(
        ((per_step as f64) * fine - h).abs() < 1e-12,
        "{usage}: the step must be a whole number of milliseconds"
    );
    let seconds = task.h * task.horizon as f64;
    task.horizon = (seconds / h).round() as usize;
    task.h = h;
    task.weights.velocity = w;
    let start = std::time::Instant::now();
    let solved = trainer::train::solve_all(&task, &task.sample_training_trials(0, trials), 0);
    println!(
        "swimmer at h = {h} s (T = {}), velocity weight {w}: {} of {trials} solved in {:.0} s",
        task.horizon,
        solved.solved.len(),
        start.elapsed().as_secs_f64()
    );
    for f in &solved.failed {
        println!("  trial {} failed: {}", f.trial, f.reason);
    }
    let k = solved.solved.len().max(1) as f64;
    let (mut rate_sum, mut gap_sum, mut speed_gap_sum) = (0.0, 0.0, 0.0);
    for (trial, (s, _)) in solved.trials.iter().zip(&solved.solved) {
        let p = |q: &[f64]| task.model.task_point(q);
        let t = s.controls.len();
        let rate = (0..t)
            .flat_map(|i| [3, 4].map(|j| ((s.q[i + 1][j] - s.q[i][j]) / h).abs()))
            .fold(0.0, f64::max);
        let (mut q, mut v) = (trial.q0.clone(), trial.v0.clone());
        for u in &s.controls {
            for _ in 0..per_step {
                (q, v) = trainer::rollout::step(&task.model, fine, &q, &v, u)
                    .ok_or_else(|| anyhow::anyhow!("the 1 ms replay's mass matrix is singular"))?;
            }
        }
        let (p0, coarse, replay) = (p(&trial.q0), p(&s.q[t]), p(&q));
        let speed = |p1: [f64; 3]| (p1[0] - p0[0]) / seconds;
        let gap = ((coarse[0] - replay[0]).powi(2) + (coarse[1] - replay[1]).powi(2)).sqrt();
        println!(
            "  target {:.3} m/s: fastest joint {:.1} rad/s; mean speed {:+.3} m/s in the \
             optimizer's model, {:+.3} in the 1 ms replay; ends {:.1} mm apart",
            trial.target[0],
            rate,
            speed(coarse),
            speed(replay),
            gap * 1e3
        );
        rate_sum += rate / k;
        gap_sum += gap / k;
        speed_gap_sum += (speed(coarse) - speed(replay)).abs() / k;
    }
    println!(
        "mean: fastest joint {rate_sum:.1} rad/s, |speed difference| {speed_gap_sum:.3} m/s, \
         end gap {:.1} mm",
        gap_sum * 1e3
    );
    Ok(())
}
