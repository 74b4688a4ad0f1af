//! Locally optimal feedback gains from direct trajectory optimization (paper section III-B).
//!
//! Hold the state at step `t` fixed at `c` and let the rest of the trajectory re-optimize: with
//! the local quadratic model `½ zᵀ A z + zᵀ b` of the objective at the optimum (its exact
//! Hessian, including the second-order terms of the inverse dynamics, so that the gains are the
//! true derivative of the re-optimized controls), the KKT system of that equality-constrained QP gives
//! `∂z*/∂c = −A_zz⁻¹ A_zc`, where `z = (q_{t+1} … q_T)` are the positions after `t` and
//! `c = (q_{t−1}, q_t)` are fixed by `x_t = (q_t, v_t)` (since `q_{t−1} = q_t − h v_t`).
//! Eliminating the fixed block this way is the paper's block inverse with `E` the selector of the
//! fixed state. The gain is then `∂u_t/∂x_t = ∂g/∂c·∂c/∂x + ∂g/∂q_{t+1}·∂q*_{t+1}/∂x` with `g` the
//! inverse dynamics.
//!
//! All `T` tails `A_zz` are trailing blocks of one banded matrix, so one Cholesky factorization
//! of the matrix in reverse order holds the factors of every tail at once (the leading block of a
//! Cholesky factor is the factor of the leading block). Each gain then needs only the last two
//! block rows of its tail's factor: all `T` gains cost `O(T·n³)`, like a Riccati recursion.

use super::band::NotPositiveDefinite;
use super::linearize::Linearization;
use super::{Problem, Solution};
use crate::model::Model;

/// Gains `K_t = ∂u_t/∂x_t`, `T` matrices of `n × 2n` (columns: positions, then velocities).
pub type Gains = Vec<Vec<Vec<f64>>>;

/// The problem whose Hessian gives a solution's gains: the problem with the physics terms the
/// solve ended on ([`Solution::physics`]: the augmented Lagrangian's weight and shift at its
/// multipliers); the problem itself for a fully actuated model.
pub fn gains_problem<'a, M: Model>(
    problem: &Problem<'a, M>,
    solution: &Solution,
) -> Problem<'a, M> {
    let mut p = problem.clone();
    if let Some(physics) = &solution.physics {
        p.physics = physics.clone();
    }
    p
}

/// Feedback gains of every step of a solved trajectory.
///
/// Fails if the Hessian at the solution is not positive definite: the solution is not a strict
/// local minimum (for example, the solve did not converge).
pub fn feedback_gains<M: Model>(
    problem: &Problem<'_, M>,
    solution: &Solution,
) -> Result<Gains, NotPositiveDefinite> {
    // The objective the solve ended on (a copy only where it has physics terms of its own).
    let own = solution
        .physics
        .as_ref()
        .map(|_| gains_problem(problem, solution));
    let problem = own.as_ref().unwrap_or(problem);
    let n = problem.dof();
    let horizon = problem.horizon;
    let h = problem.h;
    let nz = 3 * n;
    let qe = problem.extend(&solution.q[1..]);
    let mut lin = Linearization::new(n, problem.residual_count(), horizon);
    problem.linearize(&qe, true, &mut lin);
    problem.add_effort_newton_terms(&qe, &mut lin);
    let size = horizon * n;
    let mut rev = lin.hess.trailing(2 * n).reversed();
    rev.cholesky()?;
    // Reversed index of element k of q_j (j ≥ 1).
    let ridx = |j: usize, k: usize| size - 1 - ((j - 1) * n + k);
    // Extended index of element k of q_j (j ≥ −1), shifted by one block.
    let eidx = |j1: usize, k: usize| j1 * n + k; // j1 = j + 1

    let mut gains = Vec::with_capacity(horizon);
    let cols = 2 * n;
    let mut b = vec![0.0; 2 * n * cols];
    let mut x = vec![0.0; n * cols];
    for t in 0..horizon {
        let p = (horizon - t) * n;
        let nb = (horizon - t).min(2);
        let s = p - nb * n;
        // Right-hand side −A_zc over the rows of q_{t+1}, q_{t+2}, columns (q_{t−1}, q_t).
        b.iter_mut().for_each(|v| *v = 0.0);
        for jb in 0..nb {
            let j = t + 1 + jb;
            for k in 0..n {
                let row = ridx(j, k) - s;
                for c in 0..cols {
                    // Column c is element c of the extended blocks t, t+1: q_{t−1}, q_t.
                    b[row * cols + c] = -lin.hess.get(eidx(j + 1, k), t * n + c);
                }
            }
        }
        // Forward substitution on the nonzero tail of the rhs.
        for i in s..p {
            let lii = rev.l(i, i);
            for c in 0..cols {
                let mut v = b[(i - s) * cols + c];
                for j in s..i {
                    v -= rev.l(i, j) * b[(j - s) * cols + c];
                }
                b[(i - s) * cols + c] = v / lii;
            }
        }
        // Back substitution, only for the last n rows: q_{t+1}.
        for i in (p - n..p).rev() {
            let lii = rev.l(i, i);
            for c in 0..cols {
                let mut v = b[(i - s) * cols + c];
                for j in (i + 1)..p {
                    v -= rev.l(j, i) * x[(j - (p - n)) * cols + c];
                }
                x[(i - (p - n)) * cols + c] = v / lii;
            }
        }
        // dq_{t+1}/dc, n × 2n: element k of q_{t+1} sits at reversed index p − 1 − k.
        let dq = |k: usize, c: usize| x[(p - 1 - k - (p - n)) * cols + c];
        let g = &lin.du[t * n * nz..(t + 1) * n * nz];
        let mut k_t = vec![vec![0.0; 2 * n]; n];
        for (i, row) in k_t.iter_mut().enumerate() {
            // du/dc = G_c + G_{q_{t+1}} · dq_{t+1}/dc.
            let mut duc = vec![0.0; cols];
            for (c, d) in duc.iter_mut().enumerate() {
                let mut v = g[i * nz + c];
                for k in 0..n {
                    v += g[i * nz + 2 * n + k] * dq(k, c);
                }
                *d = v;
            }
            for l in 0..n {
                // c = (q_{t−1}, q_t) with q_{t−1} = q_t − h v_t.
                row[l] = duc[l] + duc[n + l];
                row[n + l] = -h * duc[l];
            }
        }
        gains.push(k_t);
    }
    Ok(gains)
}
