//! Soft contact with friction, invertible in closed form: the contact force that best explains
//! a given motion within the friction cone (the paper's "inverse contact dynamics", section I;
//! E. Todorov, *Analytically-invertible dynamics with contacts and constraints*, ICRA 2014; the
//! MuJoCo documentation, chapter "Computation", soft constraints).
//!
//! # The law
//! One contact has a frame `(n, t₁, t₂)` (normal first), a signed distance `r` (negative when
//! penetrating), and the velocity `v_c` and acceleration `a_c` of the body's material contact
//! point in that frame (`a_c = J q̈ + J̇ q̇`). The contact behaves like a critically damped
//! spring in acceleration space: its *reference acceleration* is
//!
//! ```text
//! a_ref = −b v_c − k (r, 0, 0)          b = 2/(d τ_c),  k = 1/(d² τ_c² ζ²)
//! ```
//!
//! (time constant `τ_c`, damping ratio `ζ`, impedance `d ∈ (0, 1)`: MuJoCo's `solref`/`solimp`
//! with a constant impedance). The force is the friction-cone force closest to the one that
//! would make the motion follow the reference, in the metric of the constraint regularizer
//! `R = diag(R_n, R_t, R_t)`:
//!
//! ```text
//! f = argmin_{f ∈ K} ½ (f − z)ᵀ R (f − z),   z = −R⁻¹ (a_c − a_ref),
//! K = { f_n ≥ 0, ‖f_t‖ ≤ μ f_n },           R_n = (1−d)/d · Â,   R_t = R_n / impratio
//! ```
//!
//! (`Â` the effective inverse mass of the contact, `impratio` MuJoCo's ratio of frictional to
//! normal impedance). With `g = R^{½} f` the problem is a Euclidean projection onto the cone of
//! friction `μ' = μ √(R_t/R_n)`, which has a closed form with three zones (inside the cone:
//! sticking, `f = z`; inside the polar cone: separating, `f = 0`; between: sliding, on the cone's
//! surface). So the inverse is analytic, and written over [`Scalar`] its derivatives are exact.
//!
//! # Why this is the inverse of a convex forward problem
//! Write `s(y) = ½ fᵀ R f` with `f = f(y)`, `y = a_c − a_ref`. Then `∇s(y) = −f(y)` (the
//! gradient of half a squared projection onto a convex cone is the projection), and `s` is
//! convex (half a squared distance to the polar cone). The forward dynamics
//! `q̈ = argmin ½ (q̈ − q̈₀)ᵀ M (q̈ − q̈₀) + s(J q̈ + J̇ q̇ − a_ref)` (`M q̈₀ = τ − c`) has the
//! optimality condition `M q̈ + c − Jᵀ f = τ`, which *is* the inverse dynamics: the same law both
//! ways, forward by a few Newton steps on a strictly convex problem, backward in closed form.
//! Where the motion sticks, `a_c = (1−d) a_c⁰ + d a_ref`: MuJoCo's blend of the unconstrained
//! and the reference acceleration.

use super::scalar::Scalar;

/// The parameters of one soft contact (docs/tasks.md, "Rolling ball").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoftContact {
    /// Coefficient of friction `μ`.
    pub friction: f64,
    /// Time constant `τ_c` of the reference spring (s).
    pub timeconst: f64,
    /// Damping ratio `ζ` of the reference spring.
    pub dampratio: f64,
    /// Impedance `d ∈ (0, 1)`: how much of the reference acceleration the motion follows.
    pub impedance: f64,
    /// Frictional over normal impedance (`R_t = R_n / impratio`).
    pub impratio: f64,
    /// Effective inverse mass `Â` of the contact (1/kg): `J M⁻¹ Jᵀ` in the normal direction.
    pub inv_mass: f64,
}

/// Which zone of the cone projection a force came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Zone {
    /// The whole force is inside the cone: the contact sticks.
    Stick,
    /// The force is on the cone's surface: the contact slides.
    Slide,
    /// No force: the contact separates.
    Separate,
}

impl SoftContact {
    /// Damping `b` of the reference acceleration (1/s).
    pub fn damping(&self) -> f64 {
        2.0 / (self.impedance * self.timeconst)
    }

    /// Stiffness `k` of the reference acceleration (1/s²).
    pub fn stiffness(&self) -> f64 {
        let d = self.impedance;
        let t = self.timeconst;
        1.0 / (d * d * t * t * self.dampratio * self.dampratio)
    }

    /// Normal regularizer `R_n` ((m/s²)/N).
    pub fn normal_compliance(&self) -> f64 {
        (1.0 - self.impedance) / self.impedance * self.inv_mass
    }

    /// Frictional regularizer `R_t` ((m/s²)/N).
    pub fn friction_compliance(&self) -> f64 {
        self.normal_compliance() / self.impratio
    }

    /// The reference acceleration `a_ref = −b v_c − k (r, 0, 0)` in the contact frame.
    #[inline]
    pub fn reference<S: Scalar>(&self, dist: S, vel: [S; 3]) -> [S; 3] {
        let b = self.damping();
        [
            -(vel[0] * b) - dist * self.stiffness(),
            -(vel[1] * b),
            -(vel[2] * b),
        ]
    }

    /// The contact force `(f_n, f_t₁, f_t₂)` that best explains contact-point acceleration `acc`
    /// at signed distance `dist` and contact-point velocity `vel` (all in the contact frame).
    #[inline]
    pub fn force<S: Scalar>(&self, dist: S, vel: [S; 3], acc: [S; 3]) -> [S; 3] {
        self.force_zone(dist, vel, acc).0
    }

    /// [`SoftContact::force`] and the zone it came from.
    pub fn force_zone<S: Scalar>(&self, dist: S, vel: [S; 3], acc: [S; 3]) -> ([S; 3], Zone) {
        let aref = self.reference(dist, vel);
        let (rn, rt) = (self.normal_compliance(), self.friction_compliance());
        // g = R^{½} z = −R^{−½} (a_c − a_ref), projected onto the cone of friction μ'.
        let (sn, st) = (rn.sqrt(), rt.sqrt());
        let g = [
            -(acc[0] - aref[0]) * (1.0 / sn),
            -(acc[1] - aref[1]) * (1.0 / st),
            -(acc[2] - aref[2]) * (1.0 / st),
        ];
        let mu = self.friction * (rt / rn).sqrt();
        let (p, zone) = project_cone(g, mu);
        (
            [p[0] * (1.0 / sn), p[1] * (1.0 / st), p[2] * (1.0 / st)],
            zone,
        )
    }

    /// `s(y) = ½ fᵀ R f`: the convex potential whose gradient over the contact acceleration is
    /// `−f` (the forward dynamics minimize it, see the module documentation).
    pub fn potential<S: Scalar>(&self, f: [S; 3]) -> S {
        let (rn, rt) = (self.normal_compliance(), self.friction_compliance());
        (f[0] * f[0] * rn + (f[1] * f[1] + f[2] * f[2]) * rt) * 0.5
    }

    /// The signed distance at which the contact carries normal force `fn_` at rest.
    pub fn rest_distance(&self, fn_: f64) -> f64 {
        -fn_ * self.normal_compliance() / self.stiffness()
    }
}

/// Euclidean projection of `z = (z_n, z_t₁, z_t₂)` onto the cone `‖f_t‖ ≤ μ f_n`.
#[inline]
pub fn project_cone<S: Scalar>(z: [S; 3], mu: f64) -> ([S; 3], Zone) {
    let zn = z[0];
    let t2 = z[1] * z[1] + z[2] * z[2];
    let (znr, t2r) = (zn.real(), t2.real());
    if znr >= 0.0 && t2r <= mu * mu * znr * znr {
        return (z, Zone::Stick);
    }
    // Inside the polar cone: μ ‖z_t‖ ≤ −z_n.
    if znr <= 0.0 && mu * mu * t2r <= znr * znr {
        let zero = S::zero();
        return ([zero, zero, zero], Zone::Separate);
    }
    // On the surface: ‖z_t‖ > 0 here (else one of the zones above holds).
    let t = t2.sqrt();
    let fn_ = (zn + t * mu) * (1.0 / (1.0 + mu * mu));
    let scale = fn_ * mu / t;
    ([fn_, z[1] * scale, z[2] * scale], Zone::Slide)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact() -> SoftContact {
        SoftContact {
            friction: 0.8,
            timeconst: 0.04,
            dampratio: 1.0,
            impedance: 0.9,
            impratio: 10.0,
            inv_mass: 1.0,
        }
    }

    /// The projection against its defining property, checked by brute force: the closest
    /// point of the cone (every candidate on a fine grid of the cone is farther away).
    #[test]
    fn cone_projection_is_the_closest_point() {
        let mu = 0.7;
        let cases = [
            [1.0, 0.2, -0.3], // inside
            [-1.0, 0.2, 0.1], // polar cone
            [0.2, 1.5, -0.4], // sliding
            [-0.1, 0.6, 0.5], // sliding, negative normal part
        ];
        let zones = [Zone::Stick, Zone::Separate, Zone::Slide, Zone::Slide];
        for (z, want_zone) in cases.iter().zip(zones) {
            let (p, zone) = project_cone::<f64>(*z, mu);
            assert_eq!(zone, want_zone, "{z:?}");
            assert!(p[0] >= 0.0 && (p[1] * p[1] + p[2] * p[2]).sqrt() <= mu * p[0] + 1e-12);
            let d2 = |f: [f64; 3]| (0..3).map(|i| (f[i] - z[i]).powi(2)).sum::<f64>();
            let best = d2(p);
            for i in 0..=60 {
                let fnn = 3.0 * i as f64 / 60.0;
                for j in 0..=40 {
                    let r = mu * fnn * j as f64 / 40.0;
                    for k in 0..72 {
                        let a = k as f64 * std::f64::consts::PI / 36.0;
                        let cand = [fnn, r * a.cos(), r * a.sin()];
                        assert!(
                            d2(cand) >= best - 1e-12,
                            "{z:?}: {cand:?} closer than {p:?}"
                        );
                    }
                }
            }
        }
    }

    /// `−∂s/∂a_c = f`: the potential's gradient over the contact acceleration (central
    /// differences) is minus the force, in each zone.
    #[test]
    fn potential_gradient_is_minus_the_force() {
        let c = contact();
        let dist: f64 = -0.002;
        let vel: [f64; 3] = [-0.01, 0.05, -0.02];
        for acc in [[-3.0_f64, 0.1, 0.2], [20.0, 1.0, 0.0], [-2.0, 80.0, -30.0]] {
            let f = c.force(dist, vel, acc);
            let eps = 1e-6;
            for k in 0..3 {
                let (mut ap, mut am) = (acc, acc);
                ap[k] += eps;
                am[k] -= eps;
                let sp = c.potential(c.force(dist, vel, ap));
                let sm = c.potential(c.force(dist, vel, am));
                let fd = -(sp - sm) / (2.0 * eps);
                assert!(
                    (fd - f[k]).abs() < 1e-6 * (1.0 + f[k].abs()),
                    "{acc:?} {k}: {fd} vs {}",
                    f[k]
                );
            }
        }
    }

    /// The force's derivatives (dual numbers) against central finite differences, in each zone.
    #[test]
    fn force_derivatives_match_finite_differences() {
        use num_dual::Dual64;
        let c = contact();
        let base = [-0.002, -0.01, 0.05, -0.02];
        for acc in [[-3.0, 0.1, 0.2], [20.0, 1.0, 0.0], [-2.0, 80.0, -30.0]] {
            let y0: Vec<f64> = base.iter().chain(&acc).copied().collect();
            let eval = |y: &[f64]| c.force(y[0], [y[1], y[2], y[3]], [y[4], y[5], y[6]]);
            for d in 0..7 {
                let yd: Vec<Dual64> = y0
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| Dual64::new(x, if i == d { 1.0 } else { 0.0 }))
                    .collect();
                let fd_ = c.force(yd[0], [yd[1], yd[2], yd[3]], [yd[4], yd[5], yd[6]]);
                let eps = 1e-7;
                let (mut yp, mut ym) = (y0.clone(), y0.clone());
                yp[d] += eps;
                ym[d] -= eps;
                let (fp, fm) = (eval(&yp), eval(&ym));
                for k in 0..3 {
                    let fd = (fp[k] - fm[k]) / (2.0 * eps);
                    assert!(
                        (fd_[k].eps - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                        "{acc:?} d{d} f{k}: {} vs {fd}",
                        fd_[k].eps
                    );
                }
            }
        }
    }

    /// Where the contact sticks, the contact acceleration is MuJoCo's blend of the free and
    /// the reference acceleration, `a_c = (1 − d) a_c⁰ + d a_ref`, for a unit point mass
    /// (`Â = 1`, frictional impedance equal to the normal one).
    #[test]
    fn sticking_contact_blends_free_and_reference_acceleration() {
        let c = SoftContact {
            impratio: 1.0,
            ..contact()
        };
        let dist = -0.003;
        let vel = [-0.05, 0.01, 0.0];
        let free = [-9.81, 0.5, 0.0];
        let aref = c.reference(dist, vel);
        let want: Vec<f64> = (0..3)
            .map(|i| (1.0 - c.impedance) * free[i] + c.impedance * aref[i])
            .collect();
        // A unit point mass: a_c = free + f. Check that `want` with its force closes the loop.
        let f = c.force(dist, vel, [want[0], want[1], want[2]]);
        for i in 0..3 {
            assert!(
                (free[i] + f[i] - want[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                free[i] + f[i],
                want[i]
            );
        }
        assert_eq!(
            c.force_zone(dist, vel, [want[0], want[1], want[2]]).1,
            Zone::Stick
        );
    }
}
