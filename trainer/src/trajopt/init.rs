//! The cold-start guess: a minimum-jerk reach from the initial pose to an inverse-kinematics
//! solution for the target, then rest there.
//!
//! Starting from "stay where you are" the optimizer has to discover the reach through a long,
//! curved valley (the arm's redundant self-motion); from this guess it starts near the optimum.

use num_dual::Dual64;

use super::{Problem, MAX_DOF};
use crate::model::Model;

/// Fraction of the horizon the guessed reach takes.
const REACH_FRACTION: f64 = 0.5;

/// Damped least-squares inverse kinematics: `min ‖p(q) − target‖² + λ‖q − q0‖²` over positions
/// within the joint limits.
pub fn inverse_kinematics<M: Model>(model: &M, q0: &[f64], target: [f64; 3]) -> Vec<f64> {
    let n = model.dof();
    let lambda = 1e-4;
    let limits = model.position_limits();
    let mut q = q0.to_vec();
    let mut qd = [Dual64::from_re(0.0); MAX_DOF];
    for _ in 0..50 {
        let mut jac = vec![[0.0; 3]; n];
        let mut p = [0.0; 3];
        for d in 0..n {
            for (a, x) in qd.iter_mut().zip(&q) {
                *a = Dual64::from_re(*x);
            }
            qd[d].eps = 1.0;
            let pd = model.task_point(&qd[..n]);
            for k in 0..3 {
                jac[d][k] = pd[k].eps;
                p[k] = pd[k].re;
            }
        }
        let e: Vec<f64> = (0..3).map(|k| p[k] - target[k]).collect();
        if e.iter().map(|x| x * x).sum::<f64>() < 1e-16 {
            break;
        }
        // (JᵀJ + λI) dq = −Jᵀe − λ(q − q0)
        let a = nalgebra::DMatrix::from_fn(n, n, |i, j| {
            (0..3).map(|k| jac[i][k] * jac[j][k]).sum::<f64>() + if i == j { lambda } else { 0.0 }
        });
        let b = nalgebra::DVector::from_fn(n, |i, _| {
            -(0..3).map(|k| jac[i][k] * e[k]).sum::<f64>() - lambda * (q[i] - q0[i])
        });
        let Some(chol) = a.cholesky() else { break };
        let dq = chol.solve(&b);
        for i in 0..n {
            let (lo, hi) = limits[i];
            q[i] = (q[i] + dq[i].clamp(-0.5, 0.5)).clamp(lo, hi);
        }
    }
    q
}

impl<M: Model> Problem<'_, M> {
    /// `q_1 … q_T` of the cold-start guess: the model's own ([`Model::initial_guess`]) or
    /// inverse kinematics and a minimum-jerk reach.
    pub fn initial_guess(&self) -> Vec<Vec<f64>> {
        if let Some(guess) = self
            .model
            .initial_guess(&self.q0, self.target, self.horizon)
        {
            return guess;
        }
        // A moving target: reach for where it is at the end.
        let goal = inverse_kinematics(self.model, &self.q0, self.target_at(self.horizon));
        let reach = (self.horizon as f64 * REACH_FRACTION).max(1.0);
        (1..=self.horizon)
            .map(|t| {
                let tau = (t as f64 / reach).min(1.0);
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                self.q0
                    .iter()
                    .zip(&goal)
                    .map(|(a, b)| a + s * (b - a))
                    .collect()
            })
            .collect()
    }
}
