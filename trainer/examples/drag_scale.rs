//! The swimmer's drag-force penalty at several weights (decision 032): each of the first four
//! training trials of seed 0 solved with `cost.drag` set to each weight given, and what the
//! optimum then does: its cost and the drag term's share, the final velocity error, the
//! integral `∫Σ_s ‖F_s‖²/ℓ_s dt` of the segments' drag, the largest `‖F_s‖/√ℓ_s`, the effort.
//!
//! `cargo run --release -p trainer --example drag_scale -- 0 0.003 0.01 0.03 0.3`

use rayon::prelude::*;
use trainer::model::Model;
use trainer::task::{Task, TaskKind};
use trainer::trajopt::{solve, SolverOptions};

struct Row {
    cost: f64,
    converged: bool,
    iterations: usize,
    velocity_error: f64,
    drag: f64,
    effort: f64,
    peak: f64,
}

fn main() -> anyhow::Result<()> {
    let weights: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("weights are numbers: {e}"))?;
    anyhow::ensure!(!weights.is_empty(), "give the drag weights to try");
    let base = Task::new(TaskKind::Swimmer)?;
    let trials = base.sample_training_trials(0, 4);
    // Job `i·W + k`: trial `i` at weight `k`.
    let jobs: Vec<(usize, f64)> = (0..trials.len())
        .flat_map(|i| weights.iter().map(move |&w| (i, w)))
        .collect();
    let rows: Vec<Row> = jobs
        .par_iter()
        .map(|&(i, w)| {
            let mut task = base.clone();
            task.weights.drag = w;
            let p = task.problem(&trials[i]);
            let s = solve(&p, None, &SolverOptions::default())?;
            let n = task.model.dof();
            let mut f = vec![0.0; task.model.drag_force_count()];
            let (mut drag, mut effort, mut peak) = (0.0, 0.0, 0.0f64);
            for t in 0..p.horizon {
                let x = &s.states[t];
                task.model.drag_forces(&x[..n], &x[n..], &mut f);
                drag += p.h * f.iter().map(|v| v * v).sum::<f64>();
                for c in f.chunks(2) {
                    peak = peak.max(c[0].hypot(c[1]));
                }
                effort += p.h * s.controls[t].iter().map(|u| u * u).sum::<f64>();
            }
            Ok::<_, anyhow::Error>(Row {
                cost: s.cost,
                converged: s.converged,
                iterations: s.iterations,
                velocity_error: s.task_error,
                drag,
                effort,
                peak,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    println!("| cost.drag | mean optimal cost (its drag part) | mean final velocity error (m/s) | mean ∫Σ‖F‖²/ℓ | largest ‖F‖/√ℓ, mean (max) | mean ∫‖u‖² | converged | mean iterations |");
    println!("|---|---|---|---|---|---|---|---|");
    for (k, &w) in weights.iter().enumerate() {
        let mine: Vec<&Row> = rows.iter().skip(k).step_by(weights.len()).collect();
        let m =
            |f: &dyn Fn(&Row) -> f64| mine.iter().map(|r| f(r)).sum::<f64>() / mine.len() as f64;
        let worst = mine.iter().map(|r| r.peak).fold(0.0, f64::max);
        println!(
            "| {w} | {:.3} ({:.2}) | {:.3} | {:.1} | {:.1} ({worst:.1}) | {:.3} | {} of {} | {:.0} |",
            m(&|r| r.cost),
            w * m(&|r| r.drag),
            m(&|r| r.velocity_error),
            m(&|r| r.drag),
            m(&|r| r.peak),
            m(&|r| r.effort),
            mine.iter().filter(|r| r.converged).count(),
            mine.len(),
            m(&|r| r.iterations as f64),
        );
    }
    Ok(())
}
