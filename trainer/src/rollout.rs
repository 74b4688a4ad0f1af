//! Forward simulation in the trainer's own model: the semi-implicit Euler step that the
//! optimizer's finite differences invert exactly.
//!
//! `q̈_t = M(q_t)⁻¹ (u_t − ID(q_t, v_t, 0))`, `v_{t+1} = v_t + h q̈_t`, `q_{t+1} = q_t + h v_{t+1}`.

use crate::model::Model;

/// One step from `(q, v)` under generalized force `u`. `None` if the mass matrix is singular.
pub fn step<M: Model>(
    model: &M,
    h: f64,
    q: &[f64],
    v: &[f64],
    u: &[f64],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let a = model.forward_dynamics(q, v, u)?;
    let v1: Vec<f64> = v.iter().zip(&a).map(|(v, a)| v + h * a).collect();
    let q1: Vec<f64> = q.iter().zip(&v1).map(|(q, v)| q + h * v).collect();
    Some((q1, v1))
}

/// States `x_0 … x_T` (each `(q, v)`) under an open-loop control sequence.
pub fn open_loop<M: Model>(
    model: &M,
    h: f64,
    q0: &[f64],
    v0: &[f64],
    controls: &[Vec<f64>],
) -> Option<Vec<Vec<f64>>> {
    let mut q = q0.to_vec();
    let mut v = v0.to_vec();
    let mut out = Vec::with_capacity(controls.len() + 1);
    let push = |q: &[f64], v: &[f64], out: &mut Vec<Vec<f64>>| {
        let mut x = q.to_vec();
        x.extend_from_slice(v);
        out.push(x);
    };
    push(&q, &v, &mut out);
    for u in controls {
        let (q1, v1) = step(model, h, &q, &v, u)?;
        q = q1;
        v = v1;
        push(&q, &v, &mut out);
    }
    Some(out)
}
