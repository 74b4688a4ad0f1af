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

/// [`step`] with the joints stopped at `bounds` (their position limits: the mechanical stops that
/// rapier's joint limits and a real arm have), then the joint speeds saturated at `vmax` (the
/// drives' speed limits; where a speed saturates, the position moves with the saturated speed).
/// Continuous joints have infinite bounds and never stop. A step that meets no stop is [`step`]
/// bit for bit.
///
/// A stop is an inelastic constraint of the step (`stop_at_limits`): the joints that the free
/// step would carry past a limit land on it, through constraint torques that act through the
/// mass matrix on every joint, as a rigid-body simulator's joint limit does. Zeroing the stopped
/// joint's speed alone would not conserve the momentum the other joints share with it: driven
/// into the arm's elbow stop, that left the trainer 3 rad away from rapier within 1.5 s.
pub fn step_saturated<M: Model>(
    model: &M,
    h: f64,
    q: &[f64],
    v: &[f64],
    u: &[f64],
    vmax: &[f64],
    bounds: &[(f64, f64)],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let (mut q1, mut v1) = step(model, h, q, v, u)?;
    stop_at_limits(model, h, q, &mut q1, &mut v1, bounds)?;
    for i in 0..q1.len() {
        if v1[i].abs() > vmax[i] {
            v1[i] = v1[i].clamp(-vmax[i], vmax[i]);
            q1[i] = (q[i] + h * v1[i]).clamp(bounds[i].0, bounds[i].1);
        }
    }
    Some((q1, v1))
}

/// Which stop a constrained joint is on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stop {
    Lower,
    Upper,
}

/// The stops as constraints of one semi-implicit step from `q` whose free result is
/// `(q1, v1)`: joints in the active set `A` end exactly on their limit `b`,
/// `v1_A = (b_A − q_A)/h`, through a constraint impulse `Eλ` in the step's own metric
/// `M + hD` ([`Model::implicit_mass_matrix`]), so that
/// `v1 = v1_free + (M + hD)⁻¹ E λ`. A stop only pushes (λ ≥ 0 on a lower stop, ≤ 0 on an upper):
/// a joint whose impulse would pull is released, a joint the corrected step carries past its own
/// limit is added, and the small system is solved again (at most `n + 1` times; the positions are
/// clamped at the end whatever happens). Nothing is computed where no joint leaves its limits.
fn stop_at_limits<M: Model>(
    model: &M,
    h: f64,
    q: &[f64],
    q1: &mut [f64],
    v1: &mut [f64],
    bounds: &[(f64, f64)],
) -> Option<()> {
    use nalgebra::{DMatrix, DVector};
    let n = q.len();
    let side = |i: usize, x: f64| {
        if x < bounds[i].0 {
            Some(Stop::Lower)
        } else if x > bounds[i].1 {
            Some(Stop::Upper)
        } else {
            None
        }
    };
    let mut active: Vec<(usize, Stop)> = (0..n)
        .filter_map(|i| side(i, q1[i]).map(|s| (i, s)))
        .collect();
    if active.is_empty() {
        return Some(());
    }
    let metric = model.implicit_mass_matrix(q, h).cholesky()?;
    let free = v1.to_vec();
    let mut v = free.clone();
    for _ in 0..=n {
        let k = active.len();
        // Columns (M + hD)⁻¹ e_j of the active joints.
        let cols: Vec<DVector<f64>> = active
            .iter()
            .map(|&(j, _)| metric.solve(&DVector::from_fn(n, |r, _| f64::from(r == j))))
            .collect();
        let s = DMatrix::from_fn(k, k, |r, c| cols[c][active[r].0]);
        let rhs = DVector::from_fn(k, |r, _| {
            let (j, stop) = active[r];
            let b = if stop == Stop::Lower {
                bounds[j].0
            } else {
                bounds[j].1
            };
            (b - q[j]) / h - free[j]
        });
        let lambda = s.cholesky()?.solve(&rhs);
        v.copy_from_slice(&free);
        for (c, col) in cols.iter().enumerate() {
            for i in 0..n {
                v[i] += lambda[c] * col[i];
            }
        }
        let pulling: Vec<usize> = (0..k)
            .filter(|&c| match active[c].1 {
                Stop::Lower => lambda[c] < 0.0,
                Stop::Upper => lambda[c] > 0.0,
            })
            .collect();
        let entering: Vec<(usize, Stop)> = (0..n)
            .filter(|i| active.iter().all(|&(j, _)| j != *i))
            .filter_map(|i| side(i, q[i] + h * v[i]).map(|s| (i, s)))
            .collect();
        if pulling.is_empty() && entering.is_empty() {
            break;
        }
        // Release the joint whose stop pulls hardest, admit the joints newly past a limit.
        if let Some(&c) = pulling
            .iter()
            .max_by(|&&a, &&b| lambda[a].abs().total_cmp(&lambda[b].abs()))
        {
            active.remove(c);
        }
        active.extend(entering);
        if active.is_empty() {
            v.copy_from_slice(&free);
            break;
        }
    }
    for i in 0..n {
        v1[i] = v[i];
        q1[i] = (q[i] + h * v[i]).clamp(bounds[i].0, bounds[i].1);
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::LinearModel;

    /// Masses on no springs: `M q̈ = u` with the given `M`.
    fn masses(m: Vec<Vec<f64>>) -> LinearModel {
        let n = m.len();
        let zero = vec![vec![0.0; n]; n];
        let c = [vec![1.0; n], vec![0.0; n], vec![0.0; n]];
        LinearModel::new(m, zero.clone(), zero, c)
    }

    #[test]
    fn a_joint_that_runs_into_its_stop_lands_on_it_and_stays_until_pulled_off() {
        let m = masses(vec![vec![1.0, 0.0], vec![0.0, 1.0]]);
        let h = 0.1;
        let vmax = [f64::INFINITY; 2];
        let bounds = [(-1.0, 1.0), (f64::NEG_INFINITY, f64::INFINITY)];
        // Joint 0 at 0.95 moving out at 1 rad/s would pass 1.0 in one step: it lands on the stop
        // (moving the 0.05 rad left); joint 1 has no limits and moves freely.
        let step1 = |q: &[f64], v: &[f64], u: &[f64]| {
            step_saturated(&m, h, q, v, u, &vmax, &bounds).unwrap()
        };
        let (q, v) = step1(&[0.95, 0.95], &[1.0, 1.0], &[0.0, 0.0]);
        assert_eq!(q, vec![1.0, 0.95 + h * 1.0]);
        assert!((v[0] - 0.5).abs() < 1e-12 && v[1] == 1.0, "{v:?}");
        // Pushed into the stop it rests there; pulled back it leaves with the step's speed.
        let (q, v) = step1(&q, &v, &[5.0, 0.0]);
        assert_eq!((q[0], v[0]), (1.0, 0.0));
        let (q2, v2) = step1(&q, &v, &[-5.0, 0.0]);
        assert!((v2[0] + 0.5).abs() < 1e-15 && (q2[0] - 0.95).abs() < 1e-15);
        // The lower stop alike; a move inside the limits is the plain step, bit for bit.
        let (q3, v3) = step1(&[-0.99, 0.0], &[-1.0, 0.0], &[0.0; 2]);
        assert_eq!(q3[0], -1.0);
        assert!((v3[0] + 0.1).abs() < 1e-12, "{v3:?}");
        let plain = step(&m, h, &[0.2, 0.3], &[0.1, -0.1], &[0.5, 0.5]).unwrap();
        assert_eq!(plain, step1(&[0.2, 0.3], &[0.1, -0.1], &[0.5, 0.5]));
    }

    /// Coupled masses: the stop's impulse acts along the stopped joint only (`M Δv = e_0 λ`), so
    /// the other joints keep their share of the momentum.
    #[test]
    fn a_stop_pushes_through_the_mass_matrix() {
        let mm = vec![
            vec![2.0, 0.6, 0.1],
            vec![0.6, 1.5, 0.4],
            vec![0.1, 0.4, 1.0],
        ];
        let m = masses(mm.clone());
        let h = 0.02;
        let vmax = [f64::INFINITY; 3];
        let bounds = [(-0.5, 0.5), (-0.5, 0.5), (-0.5, 0.5)];
        let (q, v, u) = ([0.49, 0.0, 0.1], [1.0, -0.5, 0.3], [0.0, 2.0, -1.0]);
        let (qf, vf) = step(&m, h, &q, &v, &u).unwrap();
        assert!(qf[0] > 0.5 && qf[1].abs() < 0.5 && qf[2].abs() < 0.5);
        let (qs, vs) = step_saturated(&m, h, &q, &v, &u, &vmax, &bounds).unwrap();
        assert_eq!(qs[0], 0.5);
        assert!((vs[0] - (0.5 - 0.49) / h).abs() < 1e-12);
        let dv: Vec<f64> = (0..3).map(|i| vs[i] - vf[i]).collect();
        let impulse: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| mm[i][j] * dv[j]).sum())
            .collect();
        assert!(impulse[0] < 0.0, "the upper stop pushes down: {impulse:?}");
        assert!(
            impulse[1].abs() < 1e-12 && impulse[2].abs() < 1e-12,
            "{impulse:?}"
        );
        for i in 1..3 {
            assert!((qs[i] - (q[i] + h * vs[i])).abs() < 1e-15);
        }
    }

    /// Two joints past their upper stops in the free step, coupled so that stopping the first
    /// carries the second back inside: holding both on their stops would need the second stop to
    /// pull, so it is released and only the first is constrained.
    #[test]
    fn a_stop_that_would_have_to_pull_is_released() {
        let mm = vec![vec![1.0, -0.8], vec![-0.8, 1.0]];
        let m = masses(mm.clone());
        let h = 0.1;
        let bounds = [(-0.5, 0.5), (-0.5, 0.5)];
        let (q, v, u) = ([0.45, 0.49], [1.0, 0.15], [0.0, 0.0]);
        let (qf, _) = step(&m, h, &q, &v, &u).unwrap();
        assert!(qf[0] > 0.5 && qf[1] > 0.5, "both past their stops: {qf:?}");
        let (qs, vs) = step_saturated(&m, h, &q, &v, &u, &[f64::INFINITY; 2], &bounds).unwrap();
        assert_eq!(qs[0], 0.5);
        assert!(
            qs[1] < 0.5 - 1e-3,
            "the second joint is carried back inside: {qs:?}"
        );
        let impulse: Vec<f64> = (0..2)
            .map(|i| (0..2).map(|j| mm[i][j] * (vs[j] - v[j])).sum())
            .collect();
        assert!(impulse[0] < 0.0 && impulse[1].abs() < 1e-12, "{impulse:?}");
    }
}
