//! The ball's rigid contact with Coulomb friction, stepped at the velocity level (Stewart and
//! Trinkle's time stepping, as rapier, MuJoCo and Bullet step contacts), inverted in closed form
//! for the optimizer (decision 029).
//!
//! # The step
//! Over one step of length `h` from `(q, v)` the end velocity is `v⁺ = v + h q̈` with
//! `M q̈ = τ + m g_gen + J(q)ᵀ f`: the contact force `f` acts through the contact Jacobian at the
//! step's start (contact frame `(n, t₁, t₂)`, [`Ball::contact_kinematics`]). Its rows are
//! `J_d = (d, d·c_ψ, d·c_φ)` for each frame axis `d`; the normal row moves the centre only
//! (`n·c_ψ = n·c_φ = 0`), so the Delassus matrix `G = J M⁻¹ Jᵀ` has no normal–tangential block
//! and the two parts of the force are found one after the other:
//! - **normal:** the distance at the step's end, `r⁺ = r + h v⁺_n` (exact: the plane is flat and
//!   the normal row is the centre's), is not negative, the force is not negative, and one of them
//!   is zero: `f_n = max(0, −(r/h + s_n)/(h G_nn))` with `s` the contact velocity of the
//!   contact-free step;
//! - **tangential:** `f_t = argmin_{‖f‖ ≤ μ f_n} ½ h fᵀ G_tt f + fᵀ s_t`, the principle of
//!   maximal dissipation: its optimality conditions are Coulomb's law for the slip at the step's
//!   end `s⁺_t = s_t + h G_tt f_t` (zero inside the disc; opposite the force on its rim). A small
//!   smooth convex problem: a 2×2 solve, and where that lies outside the disc a trust-region
//!   secular equation in one unknown.
//!
//! # The inverse
//! Given the motion `(q, v, q̈)`, the centre's three equations need `f = m (q̈_c − g)`, the force
//! that explains them; it is the contact's if the contact conditions hold. The three unactuated
//! entries of `τ` (world axes) are those conditions as force residuals, in the contact frame
//! before rotating back:
//!
//! ```text
//! ρ_n = f_n − max(0, f_n − κ_n r⁺)                 κ_n = m/h²
//! ρ_t = f_t − Π_{‖·‖ ≤ μ max(f_n, 0)}(f_t − κ_t s⁺_t)   κ_t = m/h
//! ```
//!
//! Both vanish exactly when the step above would have produced this motion (a projection's
//! fixed point is the disc problem's optimality condition for any `κ > 0`), so forward and
//! inverse are one law. Where the ball rolls on the ground (the force inside the cone, the
//! normal force positive) the residuals are `κ_n r⁺` and `κ_t s⁺_t`: smooth and of first order
//! in the positions (`∂ρ/∂q ≈ m/h²`, as a free body's), which is what the soft law's
//! `1/(R_t h²)` was not. The actuated entries are `I q̈ − c·f` with the same `f`.

use super::*;

/// The optimizer's weight of the rigid law's squared residuals (N², per step): they are forces
/// of the order of the ball's weight, like the swimmer's physics residuals at weight 1.
pub const RIGID_PHYSICS_WEIGHT: f64 = 1.0;

impl Ball {
    /// The rigid law's inverse dynamics (module docs): the three contact residuals on the
    /// centre's coordinates (world axes, N), the actuated torques on the heading and spin.
    pub fn rigid_inverse_dynamics<S: Scalar>(
        &self,
        h: f64,
        q: &[S],
        v: &[S],
        a: &[S],
        tau: &mut [S],
    ) {
        let m = self.params.mass;
        let g = self.params.gravity;
        let mu = self.params.contact.friction;
        let vp: [S; BALL_DOF] = std::array::from_fn(|i| v[i] + a[i] * h);
        let zero = [S::zero(); BALL_DOF];
        let k = self.contact_kinematics(q, &vp, &zero);
        let gap = k.dist + k.vel[0] * h;
        let fw: V3<S> = std::array::from_fn(|i| (a[i] - g[i]) * m);
        let [n, t1, t2] = self.frame;
        let f = [c_dot_v(n, fw), c_dot_v(t1, fw), c_dot_v(t2, fw)];
        let (kn, kt) = (m / (h * h), m / h);
        let zn = f[0] - gap * kn;
        let rn = if zn.real() > 0.0 { gap * kn } else { f[0] };
        let radius = if f[0].real() > 0.0 {
            f[0] * mu
        } else {
            S::zero()
        };
        let z = [f[1] - k.vel[1] * kt, f[2] - k.vel[2] * kt];
        let norm2 = z[0] * z[0] + z[1] * z[1];
        let p = if norm2.real() <= radius.real() * radius.real() {
            z
        } else {
            let s = radius / norm2.sqrt();
            [z[0] * s, z[1] * s]
        };
        let rt = [f[1] - p[0], f[2] - p[1]];
        tau[..3].copy_from_slice(&self.to_world([rn, rt[0], rt[1]]));
        tau[3] = a[3] * self.inertia - v_dot(fw, k.columns[0]);
        tau[4] = a[4] * self.inertia - v_dot(fw, k.columns[1]);
    }

    /// The contact force in the contact frame `(f_n, f_t₁, f_t₂)` of one rigid step of length `h`
    /// from `(q, v)` under `tau` (module docs).
    pub fn rigid_contact_force(&self, q: &[f64], v: &[f64], tau: &[f64], h: f64) -> [f64; 3] {
        let zero = [0.0; BALL_DOF];
        self.rigid_step_force(&self.contact_kinematics(q, &zero, &zero), v, tau, h)
    }

    /// [`Ball::rigid_contact_force`] from the contact's kinematics at `q` (its distance and the
    /// Jacobian's angular columns; no velocity), which the step's acceleration needs too.
    fn rigid_step_force(
        &self,
        k: &ContactKinematics<f64>,
        v: &[f64],
        tau: &[f64],
        h: f64,
    ) -> [f64; 3] {
        let m = self.params.mass;
        let g = self.params.gravity;
        let inv_m = [
            1.0 / m,
            1.0 / m,
            1.0 / m,
            1.0 / self.inertia,
            1.0 / self.inertia,
        ];
        let free: [f64; BALL_DOF] = std::array::from_fn(|i| {
            let gravity = if i < 3 { m * g[i] } else { 0.0 };
            v[i] + h * inv_m[i] * (tau[i] + gravity)
        });
        // The rows of the contact Jacobian in the contact frame, 3 × 5.
        let [c_psi, c_phi] = k.columns;
        let rows = self
            .frame
            .map(|d| [d[0], d[1], d[2], v_dot(d, c_psi), v_dot(d, c_phi)]);
        let s: [f64; 3] = rows.map(|r| (0..BALL_DOF).map(|i| r[i] * free[i]).sum());
        let gmat = |a: usize, b: usize| -> f64 {
            (0..BALL_DOF)
                .map(|i| rows[a][i] * inv_m[i] * rows[b][i])
                .sum()
        };
        let fn_ = (-(k.dist / h + s[0]) / (h * gmat(0, 0))).max(0.0);
        // The normal force's share of the tangential slip (zero for a plane, kept general).
        let st = [s[1] + h * gmat(1, 0) * fn_, s[2] + h * gmat(2, 0) * fn_];
        let a = [
            [h * gmat(1, 1), h * gmat(1, 2)],
            [h * gmat(2, 1), h * gmat(2, 2)],
        ];
        let ft = disc_minimizer(a, st, self.params.contact.friction * fn_);
        [fn_, ft[0], ft[1]]
    }

    /// One rigid step's acceleration `(v⁺ − v)/h` (module docs). `None` if the input is not
    /// finite.
    pub fn rigid_forward_dynamics(
        &self,
        q: &[f64],
        v: &[f64],
        tau: &[f64],
        h: f64,
    ) -> Option<Vec<f64>> {
        let zero = [0.0; BALL_DOF];
        let k = self.contact_kinematics(q, &zero, &zero);
        let fw = self.to_world(self.rigid_step_force(&k, v, tau, h));
        let m = self.params.mass;
        let g = self.params.gravity;
        let mut a: Vec<f64> = (0..3).map(|i| (tau[i] + fw[i]) / m + g[i]).collect();
        a.push((tau[3] + v_dot(fw, k.columns[0])) / self.inertia);
        a.push((tau[4] + v_dot(fw, k.columns[1])) / self.inertia);
        a.iter().all(|x| x.is_finite()).then_some(a)
    }
}

/// `argmin_{‖f‖ ≤ R} ½ fᵀ A f + fᵀ b` for a symmetric positive definite 2×2 `A`: the free
/// minimizer `−A⁻¹ b` where it lies in the disc, else `−(A + λ I)⁻¹ b` on its rim, with `λ > 0`
/// from Newton's method on the secular equation `1/‖f(λ)‖ = 1/R` (Moré and Sorensen: concave
/// and increasing in `λ`, so Newton from `λ = 0` rises monotonically to the root).
pub fn disc_minimizer(a: [[f64; 2]; 2], b: [f64; 2], radius: f64) -> [f64; 2] {
    let solve = |l: f64| -> [f64; 2] {
        let (p, q, r) = (a[0][0] + l, a[0][1], a[1][1] + l);
        let det = p * r - q * q;
        [-(r * b[0] - q * b[1]) / det, -(p * b[1] - q * b[0]) / det]
    };
    let free = solve(0.0);
    let norm = |f: [f64; 2]| (f[0] * f[0] + f[1] * f[1]).sqrt();
    if norm(free) <= radius {
        return free;
    }
    if radius <= 0.0 {
        return [0.0; 2];
    }
    // The symmetric A = Q diag(e) Qᵀ; in its eigenbasis ‖f(λ)‖² = Σ c_i²/(e_i + λ)².
    let (p, q, r) = (a[0][0], a[0][1], a[1][1]);
    let mean = 0.5 * (p + r);
    let half = (0.25 * (p - r) * (p - r) + q * q).sqrt();
    let e = [mean - half, mean + half];
    let angle = 0.5 * (2.0 * q).atan2(p - r);
    let (sn, cs) = angle.sin_cos();
    // The larger eigenvalue's vector is (cos, sin).
    let c = [-sn * b[0] + cs * b[1], cs * b[0] + sn * b[1]];
    let mut l = 0.0_f64;
    for _ in 0..100 {
        let n2: f64 = (0..2).map(|i| c[i] * c[i] / (e[i] + l).powi(2)).sum();
        let d_n2: f64 = (0..2)
            .map(|i| -2.0 * c[i] * c[i] / (e[i] + l).powi(3))
            .sum();
        let nrm = n2.sqrt();
        let phi = 1.0 / nrm - 1.0 / radius;
        // d(1/‖f‖)/dλ = −½ ‖f‖⁻³ d‖f‖²/dλ.
        let dphi = -0.5 * d_n2 / (n2 * nrm);
        let step = phi / dphi;
        l -= step;
        if step.abs() <= 1e-15 * (1.0 + l.abs()) {
            break;
        }
    }
    let f = solve(l);
    // On the rim to round-off; scaled onto it so that the force never leaves the cone.
    let s = radius / norm(f);
    [f[0] * s, f[1] * s]
}

#[cfg(test)]
mod tests;
