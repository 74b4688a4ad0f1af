//! The effort-limit penalty as the hinge it is, inside the solver's step model.
//!
//! The limit residual of control `u_{t,i}` is `√w_lim · (u − ū)` beyond the limit `±ū` and zero
//! inside it, so the objective's curvature along `u` jumps there by `w_lim / (h · w_effort)`
//! (about 5·10⁵ on the arm). A linearization sees only the side it stands on: from inside, the
//! (Gauss–)Newton step runs through the limit as if it were not there, the trial point is far
//! worse than predicted, and the damping climbs; from outside, the model holds `u` near `ū` from
//! both sides. An optimum that presses a torque onto its limit then took hundreds of iterations
//! (arm, task weight 2: 3 of 60 seeds at the 200-iteration cap).
//!
//! [`Hinges`] keeps, for each control, the side of the limit the step's model puts it on. The
//! model is the linearization's quadratic with the hinge of every control replaced by
//! `w_lim · max(0, |u + ∂u·δ| − ū)²` (`u` linear in the step, as in Gauss–Newton): a convex
//! piecewise quadratic in `δ`. Its minimizer is found by active-set iterations (a semismooth
//! Newton method): solve with the hinges of the current sides as quadratics, move each control
//! to the side its predicted value lies on, and repeat until no side changes. A step whose
//! predicted controls all stay on their sides is the linearization's own step, bit for bit.

use super::band::Band;
use super::linearize::Linearization;

/// How [`Hinges::refine`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Refined {
    /// No predicted control crossed a limit: the step is the linearization's own.
    Same,
    /// The sides moved; the step minimizes the model after this many passes.
    Moved(usize),
    /// A model with a hinge removed did not factor; `hu` and `a` are no longer the
    /// linearization's and the caller must factor and solve again.
    NotPositiveDefinite,
}

/// The sides of the effort limits in one solver iteration's step model.
pub(crate) struct Hinges {
    /// `w_lim`, the limit residual's weight squared.
    weight: f64,
    /// `ū` of each of the model's `n` coordinates.
    limits: Vec<f64>,
    /// −1, 0, +1 for each of the `T·n` controls: below `−ū`, inside, above `ū`; at the
    /// linearization point and in the model.
    side_at_point: Vec<i8>,
    side: Vec<i8>,
    /// `∂u·δ` of every control for the last step.
    du_step: Vec<f64>,
    /// The model's gradient over the unknowns, after [`Hinges::refine`] moved a side.
    gradient: Vec<f64>,
    /// The diagonal the damping is relative to: the linearization's own model's.
    damping_diagonal: Vec<f64>,
}

/// The most active-set passes of one step; the last model's step is taken if the sides still
/// move. On the arm's 100-trial sweep (`trainer bench --part trajopt --sweep 100`, 951 steps)
/// 36 steps needed any, at most 5.
pub(crate) const MAX_PASSES: usize = 12;

impl Hinges {
    /// The hinges of `horizon` stages of controls with the effort limits `limits` (one per
    /// coordinate). `None` where no control has a finite limit with a positive weight (nothing
    /// to model).
    pub(crate) fn new(horizon: usize, weight: f64, limits: &[f64]) -> Option<Self> {
        if weight.is_nan() || weight <= 0.0 || !limits.iter().any(|l| l.is_finite()) {
            return None;
        }
        let count = horizon * limits.len();
        Some(Hinges {
            weight,
            limits: limits.to_vec(),
            side_at_point: vec![0; count],
            side: vec![0; count],
            du_step: vec![0.0; count],
            gradient: vec![0.0; count],
            damping_diagonal: vec![0.0; count],
        })
    }

    /// The model's coordinates `n`.
    fn dof(&self) -> usize {
        self.limits.len()
    }

    /// The gradient of the model the last [`Hinges::refine`] ended with, where it moved a side.
    pub(crate) fn gradient(&self) -> &[f64] {
        &self.gradient
    }

    fn side_of(&self, i: usize, u: f64) -> i8 {
        let l = self.limits[i];
        if u > l {
            1
        } else if u < -l {
            -1
        } else {
            0
        }
    }

    /// Starts a step's model at the linearization point: each control on the side it is on
    /// (the linearization's own residuals, which hold exactly those hinges).
    pub(crate) fn start(&mut self, lin: &Linearization) {
        let n = self.dof();
        for k in 0..self.side.len() {
            let s = self.side_of(k % n, lin.u[k]);
            self.side_at_point[k] = s;
            self.side[k] = s;
        }
    }

    /// Whether any side of the model differs from the linearization point's.
    pub(crate) fn moved(&self) -> bool {
        self.side != self.side_at_point
    }

    /// From `step`, the linearization's own step (`a`, the factor of `hu` damped by `mu`, solved
    /// against the gradient `grad`), the minimizer of the model with the hinges: passes of
    /// [`Hinges::update`], each followed by a new factor and solve, until no side moves or
    /// [`MAX_PASSES`]. The damping stays that of the linearization's own model (its diagonal),
    /// so every pass minimizes one fixed piecewise quadratic: a damping that followed the hinges'
    /// share of the diagonal pulled the controls back inside, and the sides cycled. Where the
    /// sides moved, `hu` and [`Hinges::gradient`] are the last model's Hessian and gradient.
    pub(crate) fn refine(
        &mut self,
        lin: &Linearization,
        grad: &[f64],
        mu: f64,
        hu: &mut Band,
        a: &mut Band,
        step: &mut [f64],
    ) -> Refined {
        self.start(lin);
        hu.diagonal_into(&mut self.damping_diagonal);
        // Out of `self` while `update` changes it.
        let mut gradient = std::mem::take(&mut self.gradient);
        gradient.copy_from_slice(grad);
        let mut passes = 0;
        let mut factored = true;
        while passes < MAX_PASSES && self.update(lin, step, hu, &mut gradient) {
            passes += 1;
            a.copy_from(hu);
            a.damp_by(mu, &self.damping_diagonal, 1e-12);
            if a.cholesky().is_err() {
                factored = false;
                break;
            }
            a.solve_negated(&gradient, step);
        }
        self.gradient = gradient;
        if !factored {
            Refined::NotPositiveDefinite
        } else if self.moved() {
            Refined::Moved(passes)
        } else {
            Refined::Same
        }
    }

    /// `∂u·δ` for the step `δ` of the unknowns `q_1 … q_T`.
    fn predict(&mut self, lin: &Linearization, step: &[f64]) {
        let n = self.dof();
        let nz = 3 * n;
        for t in 0..self.side.len() / n {
            for i in 0..n {
                let row = &lin.du[(t * n + i) * nz..(t * n + i + 1) * nz];
                // z = (q_{t−1}, q_t, q_{t+1}) is extended blocks t, t+1, t+2; unknown index
                // t·n + a − 2n (q_{−1} and q_0 are fixed).
                let mut d = 0.0;
                for (a, ra) in row.iter().enumerate() {
                    if let Some(j) = (t * n + a).checked_sub(2 * n) {
                        d += ra * step[j];
                    }
                }
                self.du_step[t * n + i] = d;
            }
        }
    }

    /// Moves every control to the side its predicted value lies on, changing the model (`hu`,
    /// the Hessian of the unknowns, and `grad`, their gradient) by the hinges that switch.
    /// Returns whether any moved.
    pub(crate) fn update(
        &mut self,
        lin: &Linearization,
        step: &[f64],
        hu: &mut Band,
        grad: &mut [f64],
    ) -> bool {
        self.predict(lin, step);
        let n = self.dof();
        let nz = 3 * n;
        let mut moved = false;
        for k in 0..self.side.len() {
            let (t, i) = (k / n, k % n);
            let new = self.side_of(i, lin.u[k] + self.du_step[k]);
            let old = self.side[k];
            if new == old {
                continue;
            }
            moved = true;
            self.side[k] = new;
            let row = &lin.du[k * nz..(k + 1) * nz];
            for (side, sign) in [(old, -1.0), (new, 1.0)] {
                if side == 0 {
                    continue;
                }
                // w (u + ∂u·δ − s ū)²: gradient w (u − s ū) ∂u, Hessian w ∂uᵀ∂u.
                let c = sign * self.weight;
                let gi = c * (lin.u[k] - f64::from(side) * self.limits[i]);
                for a in 0..nz {
                    let Some(ja) = (t * n + a).checked_sub(2 * n) else {
                        continue;
                    };
                    grad[ja] += gi * row[a];
                    let ca = c * row[a];
                    if ca == 0.0 {
                        continue;
                    }
                    for b in 0..=a {
                        if let Some(jb) = (t * n + b).checked_sub(2 * n) {
                            hu.add_lower(ja, jb, ca * row[b]);
                        }
                    }
                }
            }
        }
        moved
    }

    /// What the piecewise model predicts beyond the quadratic one the step was solved with, for
    /// the same step: `Σ_k hinge_k(δ) − hinge_k(0) − [quadratic of k's model side](δ) + [same](0)`
    /// over every control. Zero (and not computed) where no side moved.
    pub(crate) fn model_correction(&mut self, lin: &Linearization, step: &[f64]) -> f64 {
        self.predict(lin, step);
        let n = self.dof();
        let mut c = 0.0;
        for k in 0..self.side.len() {
            let i = k % n;
            let (u, d) = (lin.u[k], self.du_step[k]);
            let quad = |side: i8, x: f64| {
                if side == 0 {
                    0.0
                } else {
                    let e = x - f64::from(side) * self.limits[i];
                    self.weight * e * e
                }
            };
            let hinge = |x: f64| quad(self.side_of(i, x), x);
            let s = self.side[k];
            c += hinge(u + d) - hinge(u) - (quad(s, u + d) - quad(s, u));
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const N: usize = 2;
    const T: usize = 4;
    const W: f64 = 0.7;
    const LIMITS: [f64; N] = [1.0, 2.0];

    /// A synthetic step model: a hinge-free quadratic `2 g_Bᵀδ + δᵀ H_B δ` over the `T·n`
    /// unknowns, and controls `u + J δ` with random rows `J`, some beyond their limits at `δ = 0`.
    struct Setup {
        lin: Linearization,
        /// The rows of every control over the unknowns, dense (`T·n × T·n`).
        j: DMatrix<f64>,
        hb: DMatrix<f64>,
        gb: DVector<f64>,
    }

    fn setup(seed: u64) -> Setup {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nu = T * N;
        let nz = 3 * N;
        let mut lin = Linearization::new(N, 1, T);
        let mut j = DMatrix::zeros(nu, nu);
        for t in 0..T {
            for i in 0..N {
                let k = t * N + i;
                // Controls around their limits: inside, just inside, beyond on either side.
                lin.u[k] = LIMITS[i] * rng.random_range(-1.3..1.3);
                for a in 0..nz {
                    let v = rng.random_range(-1.0..1.0);
                    lin.du[k * nz + a] = v;
                    if let Some(col) = (t * N + a).checked_sub(2 * N) {
                        j[(k, col)] = v;
                    }
                }
            }
        }
        // Banded like the solver's (half-bandwidth 3n − 1): B upper with 3 diagonals.
        let b = DMatrix::from_fn(nu, nu, |r, c| {
            if c >= r && c <= r + 2 {
                rng.random_range(-0.5..0.5)
            } else {
                0.0
            }
        });
        let hb = b.transpose() * &b + DMatrix::identity(nu, nu) * 0.1;
        let gb = DVector::from_fn(nu, |_, _| rng.random_range(-3.0..3.0));
        Setup { lin, j, hb, gb }
    }

    fn hinge(i: usize, x: f64) -> f64 {
        let e = (x.abs() - LIMITS[i]).max(0.0);
        W * e * e
    }

    impl Setup {
        /// The piecewise model `2 g_Bᵀδ + δᵀ H_B δ + Σ_k w·max(0, |u_k + J_k δ| − ū)²`.
        fn truth(&self, d: &DVector<f64>) -> f64 {
            let uk = &self.j * d;
            2.0 * self.gb.dot(d)
                + d.dot(&(&self.hb * d))
                + (0..T * N)
                    .map(|k| hinge(k % N, self.lin.u[k] + uk[k]))
                    .sum::<f64>()
        }

        /// The linearization's own model at δ = 0: the hinges beyond their limits there as
        /// quadratics (what `linearize` assembles), as the band and gradient the solver gets.
        fn linearized(&self) -> (Band, Vec<f64>) {
            let nu = T * N;
            let (mut h, mut g) = (self.hb.clone(), self.gb.clone());
            for k in 0..nu {
                let (u, l) = (self.lin.u[k], LIMITS[k % N]);
                let e = if u > l {
                    u - l
                } else if u < -l {
                    u + l
                } else {
                    continue;
                };
                let row = self.j.row(k).transpose();
                h += &row * row.transpose() * W;
                g += &row * (W * e);
            }
            let mut band = Band::zeros(nu, 3 * N - 1);
            for r in 0..nu {
                for c in r.saturating_sub(3 * N - 1)..=r {
                    band.add_lower(r, c, h[(r, c)]);
                }
            }
            (band, g.iter().copied().collect())
        }
    }

    fn hinges() -> Hinges {
        Hinges::new(T, W, &LIMITS).unwrap()
    }

    /// The model the solver uses for a step — the quadratic of the sides `update` chose, plus
    /// `model_correction` — is the piecewise model, for any step, whatever sides were chosen.
    #[test]
    fn the_corrected_model_is_the_piecewise_model() {
        let mut checked_moves = 0;
        for seed in 0..20 {
            let s = setup(seed);
            let (band0, g0) = s.linearized();
            let nu = T * N;
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let zero = DVector::zeros(nu);
            for _ in 0..5 {
                let (mut hu, mut g) = (band0.clone(), g0.clone());
                let mut hg = hinges();
                hg.start(&s.lin);
                // Sides from one step, the model evaluated at another.
                let d1: Vec<f64> = (0..nu).map(|_| rng.random_range(-1.0..1.0)).collect();
                hg.update(&s.lin, &d1, &mut hu, &mut g);
                if hg.moved() {
                    checked_moves += 1;
                }
                let d2 = DVector::from_fn(nu, |_, _| rng.random_range(-1.0..1.0));
                let mut hd = vec![0.0; nu];
                hu.mul_vec(d2.as_slice(), &mut hd);
                let quad: f64 = (0..nu).map(|i| 2.0 * g[i] * d2[i] + d2[i] * hd[i]).sum();
                let predicted = -quad - hg.model_correction(&s.lin, d2.as_slice());
                let want = s.truth(&zero) - s.truth(&d2);
                assert!(
                    (predicted - want).abs() <= 1e-10 * (1.0 + want.abs()),
                    "seed {seed}: predicted decrease {predicted} against {want}"
                );
            }
        }
        assert!(
            checked_moves > 50,
            "only {checked_moves} of 100 moved a side"
        );
    }

    /// `refine` ends at the minimizer of the damped piecewise model: its gradient
    /// `2 g_B + 2 H_B δ + Σ 2w·(|u_k + J_k δ| − ū)₊·sign·J_k + 2μ·D δ` vanishes (D the diagonal of
    /// the linearization's own model), which the linearization's step alone does not.
    #[test]
    fn refine_reaches_the_minimizer_of_the_piecewise_model() {
        let mut moved = 0;
        for seed in 0..20 {
            let s = setup(seed);
            let nu = T * N;
            let (mut hu, grad) = s.linearized();
            let mu = 1e-3;
            let mut diag = vec![0.0; nu];
            hu.diagonal_into(&mut diag);
            let mut a = hu.clone();
            a.damp(mu, 1e-12);
            a.cholesky().unwrap();
            let mut step: Vec<f64> = grad.iter().map(|g| -g).collect();
            a.solve(&mut step);
            let gradient = |d: &DVector<f64>| {
                let uk = &s.j * d;
                let mut r = (&s.gb + &s.hb * d) * 2.0;
                for k in 0..nu {
                    let (x, l) = (s.lin.u[k] + uk[k], LIMITS[k % N]);
                    let e = if x > l {
                        x - l
                    } else if x < -l {
                        x + l
                    } else {
                        0.0
                    };
                    r += s.j.row(k).transpose() * (2.0 * W * e);
                }
                for i in 0..nu {
                    r[i] += 2.0 * mu * diag[i].max(1e-12) * d[i];
                }
                r.amax()
            };
            let plain = gradient(&DVector::from_column_slice(&step));
            let mut hg = hinges();
            let end = hg.refine(&s.lin, &grad, mu, &mut hu, &mut a, &mut step);
            assert_eq!(
                hg.damping_diagonal, diag,
                "the damping's diagonal is the linearization's"
            );
            let refined = gradient(&DVector::from_column_slice(&step));
            match end {
                Refined::Moved(passes) => {
                    moved += 1;
                    assert!(passes < MAX_PASSES, "seed {seed}: {passes} passes");
                    assert!(
                        refined <= 1e-9 * (1.0 + s.gb.amax()),
                        "seed {seed}: gradient {refined} after {passes} passes (plain step {plain})"
                    );
                    assert!(
                        plain > 1e3 * refined,
                        "seed {seed}: {plain} against {refined}"
                    );
                }
                Refined::Same => assert!(plain <= 1e-9 * (1.0 + s.gb.amax()), "seed {seed}"),
                Refined::NotPositiveDefinite => panic!("seed {seed}: H_B is positive definite"),
            }
        }
        assert!(moved >= 15, "only {moved} of 20 steps crossed a limit");
    }

    #[test]
    fn no_finite_limit_or_no_weight_means_no_hinges() {
        assert!(Hinges::new(T, 0.0, &LIMITS).is_none());
        assert!(Hinges::new(T, W, &[f64::INFINITY; N]).is_none());
        assert!(Hinges::new(T, f64::NAN, &LIMITS).is_none());
    }
}
