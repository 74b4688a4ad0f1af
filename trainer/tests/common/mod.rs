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
    let mut worst: f64 = 0.0;
    for &t in times {
        for (j, fd) in reoptimized_columns(p, s, t, scale, &tight())
            .iter()
            .enumerate()
        {
            let norm = fd.iter().map(|x| x * x).sum::<f64>().sqrt();
            let err = fd
                .iter()
                .enumerate()
                .map(|(i, f)| (gains[t][i][j] - f).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(err / norm.max(1e-3));
        }
    }
    worst
}

/// For each state direction `j`, the central difference of the first control of `base`'s tail
/// from step `t`, re-solved with `opts` (warm-started from `s`) from `x_t ± δ e_j` (δ =
/// `scale`·1e-4 for positions, `scale`·1e-3 for velocities): the column `j` the gain `K_t` must
/// match. With physics terms, the solution's multipliers `λ = −μ s` warm-start the tail too, at
/// `base`'s weight. The tail's target starts where `base`'s is at step `t`.
pub fn reoptimized_columns<M: trainer::model::Model + Clone>(
    base: &trainer::trajopt::Problem<'_, M>,
    s: &trainer::trajopt::Solution,
    t: usize,
    scale: f64,
    opts: &trainer::trajopt::SolverOptions,
) -> Vec<Vec<f64>> {
    let n = base.model.dof();
    let x = &s.states[t];
    let reopt = |dx: &[f64]| {
        let mut tail = base.clone();
        tail.horizon = base.horizon - t;
        // A moving target has moved on by step t.
        tail.target = base.target_at(t);
        tail.q0 = (0..n).map(|i| x[i] + dx[i]).collect();
        tail.v0 = (0..n).map(|i| x[n + i] + dx[n + i]).collect();
        if let Some(physics) = &s.physics {
            tail.warm_physics(&trainer::trajopt::Physics {
                weight: physics.weight,
                shift: physics.shift[t..].to_vec(),
            });
        }
        let r = trainer::trajopt::solve(&tail, Some(&s.q[t + 1..]), opts).unwrap();
        assert!(
            r.converged,
            "the tail problem from step {t} did not converge: {} iterations, force {:e}",
            r.iterations, r.physics_residual
        );
        r.controls[0].clone()
    };
    (0..2 * n)
        .map(|j| {
            let delta = scale * if j < n { 1e-4 } else { 1e-3 };
            let mut dp = vec![0.0; 2 * n];
            dp[j] = delta;
            let dm: Vec<f64> = dp.iter().map(|x| -x).collect();
            let (up, um) = (reopt(&dp), reopt(&dm));
            (0..n).map(|i| (up[i] - um[i]) / (2.0 * delta)).collect()
        })
        .collect()
}

/// The gains at step `t` against central differences of the first control of the tail problem
/// of `p` re-solved from perturbed states, with the physics shift of the gains' objective held
/// (`held`: no multiplier updates, so the gains' own derivative) or with the constraints met
/// (multiplier updates): the worst column's error relative to the largest column.
pub fn worst_against(
    p: &trainer::trajopt::Problem<'_, impl trainer::model::Model + Clone>,
    s: &trainer::trajopt::Solution,
    t: usize,
    scale_delta: f64,
    held: bool,
) -> f64 {
    let gains = trainer::trajopt::feedback_gains(p, s).unwrap();
    let g = trainer::trajopt::gains_problem(p, s);
    let (base, opts) = if held {
        // The shift held: no multiplier update, and no force tolerance in the convergence test.
        let opts = trainer::trajopt::SolverOptions {
            physics_updates: 0,
            physics_tolerance: f64::INFINITY,
            physics_final_factor: 1.0,
            ..tight()
        };
        (&g, opts)
    } else {
        // The constraints met: multiplier updates at the problem's own weight.
        let opts = trainer::trajopt::SolverOptions {
            physics_final_factor: 1.0,
            ..tight()
        };
        (p, opts)
    };
    let columns = reoptimized_columns(base, s, t, scale_delta, &opts);
    // Columns of a floating base's translations are zero where nothing depends on where it is
    // (the swimmer, the ball): the errors are relative to the largest column's norm, not each
    // column's.
    let scale = columns
        .iter()
        .map(|fd| fd.iter().map(|x| x * x).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    let worst = columns
        .iter()
        .enumerate()
        .map(|(j, fd)| {
            fd.iter()
                .enumerate()
                .map(|(i, f)| (gains[t][i][j] - f).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max);
    worst / scale
}

/// A task file's refusal `msg` of case `what` (the file at `path`): one line, starting with the
/// file, naming `field` and saying `needle`.
pub fn assert_refusal(what: &str, msg: &str, path: &std::path::Path, field: &str, needle: &str) {
    println!("{what}: {msg}");
    assert!(!msg.contains('\n'), "{what}: not one line: {msg}");
    assert!(
        msg.starts_with(&format!("{}: ", path.display())),
        "{what}: no file: {msg}"
    );
    assert!(msg.contains(field), "{what}: no field `{field}`: {msg}");
    assert!(msg.contains(needle), "{what}: no `{needle}`: {msg}");
}
