//! Helpers shared by the tests that run the `trainer` binary.

#![allow(dead_code)] // each test binary uses its own subset

use std::path::PathBuf;
use std::process::{Command, Output};

/// The `trainer` binary of this build.
pub fn trainer() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
}

/// Runs a command that must succeed; on failure the assertion shows its stderr.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("the trainer binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A fresh directory for one test's files, unique to this process.
pub fn tmp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trainer-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Solver options tight enough that re-optimized controls are differentiable by central
/// differences (exact Newton, to rounding).
pub fn tight() -> trainer::trajopt::SolverOptions {
    trainer::trajopt::SolverOptions {
        max_iterations: 500,
        relative_decrease: 1e-14,
        gradient_tolerance: 1e-13,
        second_order: trainer::trajopt::SecondOrder::Exact,
        physics_tolerance: 1e-9,
        physics_updates: 400,
        physics_iterations: 500,
        ..trainer::trajopt::SolverOptions::default()
    }
}

/// The gain K_t against the re-optimized first control at each of `times`: the tail problem
/// from step t with the state perturbed by ±δ along each direction (δ = 1e-4 for positions,
/// 1e-3 for velocities), central differences against K_t·e_j. Returns the worst error relative
/// to the difference quotient's norm (at least 1e-3).
pub fn worst_gain_error<M: trainer::model::Model + Clone>(
    p: &trainer::trajopt::Problem<'_, M>,
    s: &trainer::trajopt::Solution,
    gains: &[Vec<Vec<f64>>],
    times: &[usize],
) -> f64 {
    worst_gain_error_at(p, s, gains, times, 1.0)
}

/// [`worst_gain_error`] with both steps δ multiplied by `scale`: the central differences'
/// truncation error falls as `scale²`, an error in the gains does not.
pub fn worst_gain_error_at<M: trainer::model::Model + Clone>(
    p: &trainer::trajopt::Problem<'_, M>,
    s: &trainer::trajopt::Solution,
    gains: &[Vec<Vec<f64>>],
    times: &[usize],
    scale: f64,
) -> f64 {
    let n = p.model.dof();
    let horizon = p.horizon;
    let mut worst: f64 = 0.0;
    for &t in times {
        let x = &s.states[t];
        let reopt = |dx: &[f64]| {
            let mut tail = p.clone();
            tail.horizon = horizon - t;
            tail.q0 = (0..n).map(|i| x[i] + dx[i]).collect();
            tail.v0 = (0..n).map(|i| x[n + i] + dx[n + i]).collect();
            if let Some(physics) = &s.physics {
                // The multipliers `λ = −μ s` warm-started too, at the problem's own weight (the
                // solve updates them to convergence).
                let k = physics.weight / p.physics.weight;
                tail.physics.shift = physics.shift[t..]
                    .iter()
                    .map(|row| row.iter().map(|x| x * k).collect())
                    .collect();
            }
            let warm: Vec<Vec<f64>> = s.q[t + 1..].to_vec();
            let r = trainer::trajopt::solve(&tail, Some(&warm), &tight()).unwrap();
            assert!(
                r.converged,
                "the tail problem from step {t} did not converge"
            );
            r.controls[0].clone()
        };
        for j in 0..2 * n {
            let delta = scale * if j < n { 1e-4 } else { 1e-3 };
            let mut dp = vec![0.0; 2 * n];
            dp[j] = delta;
            let mut dm = vec![0.0; 2 * n];
            dm[j] = -delta;
            let (up, um) = (reopt(&dp), reopt(&dm));
            let fd: Vec<f64> = (0..n).map(|i| (up[i] - um[i]) / (2.0 * delta)).collect();
            let norm = fd.iter().map(|x| x * x).sum::<f64>().sqrt();
            let err = (0..n)
                .map(|i| (gains[t][i][j] - fd[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(err / norm.max(1e-3));
        }
    }
    worst
}
