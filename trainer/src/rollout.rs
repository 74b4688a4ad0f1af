//! Forward simulation in the trainer's own model: the semi-implicit Euler step that the
//! optimizer's finite differences invert exactly.
//!
//! `(M(q_t) + h D) q̈_t = u_t − ID(q_t, v_t, 0) − D v_t`, `v_{t+1} = v_t + h q̈_t`,
//! `q_{t+1} = q_t + h v_{t+1}`.
//!
//! The joint damping `D` acts on the end velocity `v_{t+1}` (implicitly): light distal links
//! have tiny inertias, and an explicit damping term `h·D/I > 2` would make the step unstable
//! (it did, on the 5- and 10-link arms). The optimizer's controls are
//! `u_t = ID(q_t, v_t, a_t) + D v_{t+1}`, so this step is their exact inverse.

use crate::model::Model;

/// One step from `(q, v)` under generalized force `u`. `None` if the mass matrix is singular.
pub fn step<M: Model>(
    model: &M,
    h: f64,
    q: &[f64],
    v: &[f64],
    u: &[f64],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let a = model.forward_dynamics_implicit(q, v, u, h)?;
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

/// [`step`], then the joint speeds saturated at `vmax` (the drives' speed limits); where a speed
/// saturates, the position moves with the saturated speed.
pub fn step_saturated<M: Model>(
    model: &M,
    h: f64,
    q: &[f64],
    v: &[f64],
    u: &[f64],
    vmax: &[f64],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let (mut q1, mut v1) = step(model, h, q, v, u)?;
    for i in 0..q1.len() {
        if v1[i].abs() > vmax[i] {
            v1[i] = v1[i].clamp(-vmax[i], vmax[i]);
            q1[i] = q[i] + h * v1[i];
        }
    }
    Some((q1, v1))
}
