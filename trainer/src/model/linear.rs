//! A linear mechanical system `M q̈ + D q̇ + K q = τ` with task point `C q`.
//!
//! Its discretized dynamics are linear and its cost quadratic, so the trajectory optimizer solves
//! it exactly in one Gauss–Newton step and its gains must equal the discrete LQR gains: the model
//! exists to check the optimizer and the gain computation against closed forms.

use super::scalar::Scalar;
use super::Model;

/// `M q̈ + D q̇ + K q = τ`, task point `C q` (C is 3 × n).
#[derive(Debug, Clone)]
pub struct LinearModel {
    pub m: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
    pub k: Vec<Vec<f64>>,
    pub c: [Vec<f64>; 3],
    names: Vec<String>,
    efforts: Vec<f64>,
    limits: Vec<(f64, f64)>,
}

impl LinearModel {
    /// `m`, `d`, `k` are n × n (m symmetric positive definite), `c` is 3 × n.
    pub fn new(m: Vec<Vec<f64>>, d: Vec<Vec<f64>>, k: Vec<Vec<f64>>, c: [Vec<f64>; 3]) -> Self {
        let n = m.len();
        LinearModel {
            m,
            d,
            k,
            c,
            names: (0..n).map(|i| format!("q{i}")).collect(),
            efforts: vec![f64::INFINITY; n],
            limits: vec![(f64::NEG_INFINITY, f64::INFINITY); n],
        }
    }
}

impl Model for LinearModel {
    fn dof(&self) -> usize {
        self.m.len()
    }
    fn joint_names(&self) -> &[String] {
        &self.names
    }
    fn effort_limits(&self) -> &[f64] {
        &self.efforts
    }
    fn position_limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    fn inverse_dynamics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S], tau: &mut [S]) {
        for (i, t) in tau.iter_mut().enumerate() {
            let mut s = S::zero();
            for j in 0..q.len() {
                s += a[j] * self.m[i][j] + v[j] * self.d[i][j] + q[j] * self.k[i][j];
            }
            *t = s;
        }
    }
    fn task_point<S: Scalar>(&self, q: &[S]) -> [S; 3] {
        std::array::from_fn(|r| {
            let mut s = S::zero();
            for (j, qj) in q.iter().enumerate() {
                s += *qj * self.c[r][j];
            }
            s
        })
    }
}
