//! The paper's rolling ball (section IV-A): a solid sphere on a ground plane with one permanent
//! soft contact ([`SoftContact`]), 5 coordinates and 2 actuators, nonholonomic through friction.
//!
//! Coordinates `q = (x, y, z, ψ, φ)`: the centre (world, unactuated), the heading `ψ` about the
//! vertical (actuated: "turn") and the spin `φ` about the rolling axis `a(ψ) = (−sin ψ, cos ψ, 0)`
//! (actuated: "spin"). The orientation is `R_z(ψ) R_y(φ)`, so the angular velocity is
//! `ω = ψ̇ ẑ + φ̇ a(ψ)`, and positive spin rolls the ball forward along the heading
//! `e(ψ) = (cos ψ, sin ψ, 0)`. A uniform sphere's rotational energy is `½ I ‖ω‖² = ½ I (ψ̇² + φ̇²)`
//! (ẑ ⊥ a), so the mass matrix is the constant `diag(m, m, m, I, I)` with no Coriolis terms, and
//!
//! ```text
//! τ = M q̈ − m g_gen − Jᵀ F(q, q̇, q̈)
//! ```
//!
//! with `J` the Jacobian of the material contact point (`ρ = −r n` from the centre: columns
//! `I₃`, `ẑ × ρ`, `a × ρ`) and `F` the contact force of the soft law for the contact point's
//! motion (`v_c = J q̇`, `a_c = J q̈ + J̇ q̇`, `J̇ q̇ = φ̇ ψ̇ r e × n`). The inverse dynamics are
//! analytic; the forward dynamics solve the same law by Newton's method on its convex
//! potential (module [`super::contact`]). Every number and its reason: `docs/tasks.md`.

use super::contact::{SoftContact, Zone};
use super::scalar::*;
use super::Model;
use nalgebra::{DMatrix, DVector};

/// Number of coordinates.
pub const BALL_DOF: usize = 5;

/// The ball's parameters (`docs/tasks.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct BallParams {
    /// Radius (m).
    pub radius: f64,
    /// Mass (kg).
    pub mass: f64,
    /// Gravity (m/s²).
    pub gravity: [f64; 3],
    /// Unit normal of the ground plane (pointing out of the ground).
    pub ground_normal: [f64; 3],
    /// A point of the ground plane.
    pub ground_point: [f64; 3],
    /// The contact law; its `inv_mass` is replaced by `1/mass`.
    pub contact: SoftContact,
    /// Width `δ` of the contact's activation above the plane (m), see [`Ball::activation`].
    pub activation_width: f64,
    /// Torque limit of the turn actuator (about the vertical, N·m).
    pub turn_effort: f64,
    /// Torque limit of the spin actuator (about the rolling axis, N·m).
    pub spin_effort: f64,
    /// Which contact law the dynamics use, both ways.
    pub law: ContactLaw,
}

/// The ball's contact law. Both are inverted in closed form and run forward as a small convex
/// problem with the same optimality conditions, so the optimizer and the rollouts share one law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ContactLaw {
    /// MuJoCo's soft convex law ([`SoftContact`], scaled by [`Ball::activation`]): the force is
    /// a function of the contact point's motion, stiff in the slip (`1/R_t`). Its optima cannot
    /// be factored for gains in double precision (decision 020).
    Soft,
    /// A rigid contact with Coulomb friction, stepped at the velocity level with step
    /// `time_step` (s): the force is what the unactuated equations need, and the contact
    /// conditions (no penetration at the step's end, no slip inside the cone, slip against the
    /// force on its surface) are the residuals (module `rigid`, decision 029).
    Rigid {
        /// The step the inverse dynamics' end velocity `v + h q̈` is taken over: the optimizer's.
        time_step: f64,
    },
}

impl Default for BallParams {
    /// The shipped ball's body and actuators (`msgs::robots::BALL`, which sim_node builds
    /// its rapier ball from too) on the soft law.
    fn default() -> Self {
        let b = msgs::robots::BALL;
        BallParams {
            radius: b.radius,
            mass: b.mass,
            gravity: [0.0, 0.0, -9.81],
            ground_normal: [0.0, 0.0, 1.0],
            ground_point: [0.0; 3],
            contact: SoftContact {
                friction: b.friction,
                timeconst: 0.04,
                dampratio: 1.0,
                impedance: 0.9,
                impratio: 10.0,
                inv_mass: 1.0,
            },
            activation_width: 0.005,
            turn_effort: b.turn_effort,
            spin_effort: b.spin_effort,
            law: ContactLaw::Soft,
        }
    }
}

/// Why a ball could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BallError {
    #[error("ball: radius, mass and activation width must be positive")]
    NotPositive,
    #[error("ball: gravity, ground point and effort limits must be finite")]
    NotFinite,
    #[error("ball: ground normal {0:?} is not a unit vector")]
    GroundNormal([f64; 3]),
    #[error("ball: contact needs 0 < impedance < 1, positive timeconst, dampratio and impratio, and a finite friction ≥ 0")]
    Contact,
    #[error("ball: the rigid contact's time step must be positive and finite, not {0}")]
    TimeStep(f64),
}

/// The rolling ball.
#[derive(Debug, Clone)]
pub struct Ball {
    pub params: BallParams,
    pub contact: SoftContact,
    /// Moment of inertia of the solid sphere, `2/5 m r²` (kg·m²).
    pub inertia: f64,
    /// The contact frame: `[n, t₁, t₂]`.
    pub frame: [[f64; 3]; 3],
    names: Vec<String>,
    efforts: Vec<f64>,
    limits: Vec<(f64, f64)>,
}

/// The contact point's state of [`Ball::contact_kinematics`].
#[derive(Debug, Clone, Copy)]
pub struct ContactKinematics<S> {
    /// Signed distance of the sphere from the plane (negative: penetration, m).
    pub dist: S,
    /// Material contact point velocity in the contact frame `(n, t₁, t₂)`.
    pub vel: [S; 3],
    /// Its acceleration `J q̈ + J̇ q̇` in the contact frame.
    pub acc: [S; 3],
    /// `∂v_c/∂ψ̇` and `∂v_c/∂φ̇` (world): the contact Jacobian's angular columns.
    pub columns: [[S; 3]; 2],
}

impl Ball {
    pub fn new(params: BallParams) -> Result<Self, BallError> {
        let n = params.ground_normal;
        let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if !(params.radius > 0.0 && params.mass > 0.0 && params.activation_width > 0.0) {
            return Err(BallError::NotPositive);
        }
        let finite = params
            .gravity
            .iter()
            .chain(&params.ground_point)
            .chain([&params.turn_effort, &params.spin_effort])
            .all(|x| x.is_finite());
        if !finite {
            return Err(BallError::NotFinite);
        }
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-9 {
            return Err(BallError::GroundNormal(n));
        }
        let c = &params.contact;
        let valid = c.impedance > 0.0
            && c.impedance < 1.0
            && c.timeconst > 0.0
            && c.dampratio > 0.0
            && c.impratio > 0.0
            && c.friction >= 0.0
            && c.friction.is_finite();
        if !valid {
            return Err(BallError::Contact);
        }
        if let ContactLaw::Rigid { time_step } = params.law {
            if !(time_step > 0.0 && time_step.is_finite()) {
                return Err(BallError::TimeStep(time_step));
            }
        }
        let contact = SoftContact {
            inv_mass: 1.0 / params.mass,
            ..params.contact
        };
        // t₁ along the world x axis projected into the plane (or y if n ∥ x), t₂ = n × t₁.
        let pick = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let d = v_dot(pick, n);
        let t1 = v_sub(pick, v_scale(n, d));
        let l = v_dot(t1, t1).sqrt();
        let t1 = v_scale(t1, 1.0 / l);
        let t2 = v_cross(n, t1);
        let inf = f64::INFINITY;
        Ok(Ball {
            inertia: 0.4 * params.mass * params.radius * params.radius,
            frame: [n, t1, t2],
            names: msgs::robots::BALL_JOINTS.map(String::from).to_vec(),
            efforts: vec![inf, inf, inf, params.turn_effort, params.spin_effort],
            limits: vec![(f64::NEG_INFINITY, inf); BALL_DOF],
            contact,
            params,
        })
    }

    /// The contact point's distance, velocity and acceleration (contact frame).
    pub fn contact_kinematics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S]) -> ContactKinematics<S> {
        let r = self.params.radius;
        let [n, t1, t2] = self.frame;
        let (s, c) = q[3].sin_cos();
        let e = [c, s, S::zero()];
        let ax = [-s, c, S::zero()];
        // ρ = −r n; columns ẑ × ρ = −r ẑ × n (constant) and a × ρ = −r a × n.
        let zn = v_cross([0.0, 0.0, 1.0], n);
        let c_psi: V3<S> = v_c([-r * zn[0], -r * zn[1], -r * zn[2]]);
        let c_phi = v_scale(v_cross_c(ax, n), S::c(-r));
        let mut vc = [v[0], v[1], v[2]];
        let mut ac = [a[0], a[1], a[2]];
        vc = v_add(vc, v_add(v_scale(c_psi, v[3]), v_scale(c_phi, v[4])));
        ac = v_add(ac, v_add(v_scale(c_psi, a[3]), v_scale(c_phi, a[4])));
        // J̇ q̇ = φ̇ (ȧ × ρ), ȧ = −ψ̇ e: φ̇ ψ̇ r (e × n).
        ac = v_add(ac, v_scale(v_cross_c(e, n), v[3] * v[4] * r));
        let p = v_sub([q[0], q[1], q[2]], v_c(self.params.ground_point));
        let dist = c_dot_v(n, p) - r;
        let proj = |w: V3<S>| [c_dot_v(n, w), c_dot_v(t1, w), c_dot_v(t2, w)];
        ContactKinematics {
            dist,
            vel: proj(vc),
            acc: proj(ac),
            columns: [c_psi, c_phi],
        }
    }

    /// The contact's activation `w(r)`: 1 in contact (`r ≤ 0`), `exp(−½ (r/δ)²)` above the
    /// plane (`δ` = [`BallParams::activation_width`]). It scales the force and its potential,
    /// which keeps the forward problem convex at every configuration; it bounds how far a
    /// sliding ball can be pushed off the plane (the convex law's separation artifact,
    /// docs/tasks.md) to a few `δ`. Continuously differentiable.
    pub fn activation<S: Scalar>(&self, dist: S) -> S {
        if dist.real() <= 0.0 {
            S::one()
        } else {
            let x = dist * (1.0 / self.params.activation_width);
            (x * x * -0.5).exp()
        }
    }

    /// The soft law's contact force in the contact frame `(f_n, f_t₁, f_t₂)` and the zone of
    /// the cone projection it came from, whatever the ball's law (the rigid law's force is
    /// [`Ball::rigid_contact_force`], of a step).
    pub fn contact_force<S: Scalar>(&self, q: &[S], v: &[S], a: &[S]) -> ([S; 3], Zone) {
        let k = self.contact_kinematics(q, v, a);
        let (f, zone) = self.contact.force_zone(k.dist, k.vel, k.acc);
        let w = self.activation(k.dist);
        ([f[0] * w, f[1] * w, f[2] * w], zone)
    }

    /// The soft law's contact force in world coordinates (N), as [`Ball::contact_force`].
    pub fn contact_force_world<S: Scalar>(&self, q: &[S], v: &[S], a: &[S]) -> [S; 3] {
        self.to_world(self.contact_force(q, v, a).0)
    }

    /// A vector given in the contact frame `(n, t₁, t₂)`, in world coordinates.
    pub fn to_world<S: Scalar>(&self, f: [S; 3]) -> V3<S> {
        let [n, t1, t2] = self.frame;
        v_add(
            c_scale(n, f[0]),
            v_add(c_scale(t1, f[1]), c_scale(t2, f[2])),
        )
    }

    /// Height of the centre above a flat ground at rest: the soft contact's rest depth below the
    /// radius; the radius for the rigid contact.
    pub fn rest_height(&self) -> f64 {
        if let ContactLaw::Rigid { .. } = self.params.law {
            return self.params.radius;
        }
        let g = v_dot(self.params.gravity, self.frame[0]).abs();
        self.params.radius + self.contact.rest_distance(self.params.mass * g)
    }

    /// A trajectory guess without slip for reaching `goal` (x, y) from `q0` at rest in `horizon`
    /// steps: turn in place (first quarter, minimum jerk) to face the goal, or face away from it
    /// and roll backwards when that turn is shorter, then roll there (minimum jerk, second and
    /// third quarter) with the spin matching the distance, then rest. Rows are `q_1 … q_T`.
    /// The optimizer needs it: from a guess that slides the ball, it stops at an unphysical
    /// point (`trainer/tests/physics_trajopt.rs`).
    pub fn no_slip_guess(&self, q0: &[f64], goal: [f64; 2], horizon: usize) -> Vec<Vec<f64>> {
        use std::f64::consts::PI;
        let (dx, dy) = (goal[0] - q0[0], goal[1] - q0[1]);
        let dist = (dx * dx + dy * dy).sqrt();
        let wrap = |a: f64| (a + PI).rem_euclid(2.0 * PI) - PI;
        let forward = wrap(dy.atan2(dx) - q0[3]);
        let backward = wrap(forward + PI);
        let (turn, sign) = if dist < 1e-9 {
            (0.0, 1.0)
        } else if forward.abs() <= backward.abs() {
            (forward, 1.0)
        } else {
            (backward, -1.0)
        };
        let mj = |s: f64| {
            let s = s.clamp(0.0, 1.0);
            s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        };
        let quarter = horizon as f64 / 4.0;
        (1..=horizon)
            .map(|t| {
                let t = t as f64;
                let m = mj((t - quarter) / (2.0 * quarter));
                vec![
                    q0[0] + dx * m,
                    q0[1] + dy * m,
                    q0[2],
                    q0[3] + turn * mj(t / quarter),
                    q0[4] + sign * dist * m / self.params.radius,
                ]
            })
            .collect()
    }

    /// The forward problem's objective `½ aᵀ M a − aᵀ (τ + m g_gen) + s(a)` (its gradient is
    /// `ID(q, v, a) − τ`).
    fn forward_objective(&self, q: &[f64], v: &[f64], a: &[f64], tau: &[f64]) -> f64 {
        let m = self.params.mass;
        let g = self.params.gravity;
        let mut phi = 0.0;
        for i in 0..3 {
            phi += 0.5 * m * a[i] * a[i] - a[i] * (tau[i] + m * g[i]);
        }
        for i in 3..5 {
            phi += 0.5 * self.inertia * a[i] * a[i] - a[i] * tau[i];
        }
        let k = self.contact_kinematics(q, v, a);
        let f = self.contact.force(k.dist, k.vel, k.acc);
        phi + self.activation(k.dist) * self.contact.potential(f)
    }

    /// `∂ID/∂q̈` (symmetric positive definite: `M + Jᵀ ∂(−F)/∂a_c J`) by dual numbers.
    fn acceleration_jacobian(&self, q: &[f64], v: &[f64], a: &[f64]) -> DMatrix<f64> {
        use num_dual::Dual64;
        let n = BALL_DOF;
        let qd: Vec<Dual64> = q.iter().map(|&x| Dual64::from_re(x)).collect();
        let vd: Vec<Dual64> = v.iter().map(|&x| Dual64::from_re(x)).collect();
        let mut ad: Vec<Dual64> = a.iter().map(|&x| Dual64::from_re(x)).collect();
        let mut td = vec![Dual64::from_re(0.0); n];
        let mut h = DMatrix::zeros(n, n);
        for j in 0..n {
            ad[j].eps = 1.0;
            self.inverse_dynamics(&qd, &vd, &ad, &mut td);
            ad[j].eps = 0.0;
            for i in 0..n {
                h[(i, j)] = td[i].eps;
            }
        }
        let ht = h.transpose();
        (h + ht) * 0.5
    }
}

impl Model for Ball {
    fn dof(&self) -> usize {
        BALL_DOF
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
    fn actuated(&self) -> Vec<bool> {
        vec![false, false, false, true, true]
    }
    /// [`Ball::no_slip_guess`] to the target's `x, y`: from the generic guess, which slides the
    /// centre to the goal without spinning, the optimizer stops at an unphysical point.
    fn initial_guess(&self, q0: &[f64], target: [f64; 3], horizon: usize) -> Option<Vec<Vec<f64>>> {
        Some(self.no_slip_guess(q0, [target[0], target[1]], horizon))
    }

    /// `τ = M q̈ − m g_gen − Jᵀ F(q, q̇, q̈)` for the soft law; for the rigid one
    /// [`Ball::rigid_inverse_dynamics`].
    fn inverse_dynamics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S], tau: &mut [S]) {
        if let ContactLaw::Rigid { time_step } = self.params.law {
            return self.rigid_inverse_dynamics(time_step, q, v, a, tau);
        }
        let m = self.params.mass;
        let g = self.params.gravity;
        let k = self.contact_kinematics(q, v, a);
        let f = self.contact.force(k.dist, k.vel, k.acc);
        let w = self.activation(k.dist);
        let fw = self.to_world([f[0] * w, f[1] * w, f[2] * w]);
        for i in 0..3 {
            tau[i] = (a[i] - g[i]) * m - fw[i];
        }
        tau[3] = a[3] * self.inertia - v_dot(fw, k.columns[0]);
        tau[4] = a[4] * self.inertia - v_dot(fw, k.columns[1]);
    }

    /// For the soft law the trait's default (the acceleration part `(∂τ/∂q̈) w` by one pass is
    /// `wᵀ ∂τ/∂q̈`, since that matrix is symmetric there); the rigid law's `∂τ/∂q̈` is not
    /// symmetric, so all `3n` directions are passed.
    fn inverse_dynamics_vjp<S: Scalar>(
        &self,
        q: &[S],
        v: &[S],
        a: &[S],
        w: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        match self.params.law {
            ContactLaw::Soft => super::forward_mode_vjp(self, q, v, a, w, tau, grad),
            ContactLaw::Rigid { .. } => super::full_forward_mode_vjp(self, q, v, a, w, tau, grad),
        }
    }

    /// The weight of the physics residuals: the default for the soft law; 1 for the rigid law,
    /// whose residuals are forces of the order of the weight (decision 029).
    fn physics_weight(&self) -> f64 {
        match self.params.law {
            ContactLaw::Soft => crate::trajopt::UNACTUATED_WEIGHT,
            ContactLaw::Rigid { .. } => RIGID_PHYSICS_WEIGHT,
        }
    }

    /// The full Hessian: unlike a rigid-body model, the inverse contact dynamics are not affine
    /// in `q̈` (the force depends on the contact acceleration), so the `q̈` blocks are not zero.
    /// Column `d` is the derivative of the gradient along `e_d`, for all `3n` directions.
    fn inverse_dynamics_hessian(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        w: &[f64],
        hess: &mut [f64],
    ) {
        use num_dual::Dual64;
        let n = BALL_DOF;
        let ny = 3 * n;
        let mut yd: Vec<Dual64> = q
            .iter()
            .chain(v)
            .chain(a)
            .map(|&x| Dual64::from_re(x))
            .collect();
        let wd: Vec<Dual64> = w.iter().map(|&x| Dual64::from_re(x)).collect();
        let mut td = vec![Dual64::from_re(0.0); n];
        let mut gd = vec![Dual64::from_re(0.0); ny];
        for d in 0..ny {
            yd[d].eps = 1.0;
            self.inverse_dynamics_vjp(&yd[..n], &yd[n..2 * n], &yd[2 * n..], &wd, &mut td, &mut gd);
            yd[d].eps = 0.0;
            for k in 0..ny {
                hess[k * ny + d] = gd[k].eps;
            }
        }
        for i in 0..ny {
            for j in 0..i {
                let s = 0.5 * (hess[i * ny + j] + hess[j * ny + i]);
                hess[i * ny + j] = s;
                hess[j * ny + i] = s;
            }
        }
    }

    /// The rigid-body mass matrix `diag(m, m, m, I, I)`. With the contact, `∂τ/∂q̈` is
    /// `M + Jᵀ ∂(−F)/∂a_c J` (see [`Model::forward_dynamics_implicit`] here).
    fn mass_matrix(&self, _q: &[f64]) -> DMatrix<f64> {
        let (m, i) = (self.params.mass, self.inertia);
        DMatrix::from_diagonal(&DVector::from_vec(vec![m, m, m, i, i]))
    }

    /// The soft-contact forward dynamics: the acceleration with `ID(q, v, q̈) = τ`, by Newton's
    /// method with a backtracking line search on the strictly convex objective whose gradient
    /// is `ID − τ` (the ball has no joint damping, so `h` does not enter). The rigid law: one
    /// velocity-level step of length `h` ([`Ball::rigid_forward_dynamics`]). `None` if it does not
    /// converge in 100 iterations or the input is not finite.
    fn forward_dynamics_implicit(
        &self,
        q: &[f64],
        v: &[f64],
        tau: &[f64],
        h: f64,
    ) -> Option<Vec<f64>> {
        let n = BALL_DOF;
        if !q.iter().chain(v).chain(tau).all(|x| x.is_finite()) {
            return None;
        }
        if let ContactLaw::Rigid { time_step } = self.params.law {
            // A continuous-time call (h = 0) takes the law's own step.
            let h = if h > 0.0 { h } else { time_step };
            return self.rigid_forward_dynamics(q, v, tau, h);
        }
        // Start from the free acceleration (no contact force).
        let m = self.params.mass;
        let g = self.params.gravity;
        let mut a: Vec<f64> = (0..3)
            .map(|i| tau[i] / m + g[i])
            .chain((3..5).map(|i| tau[i] / self.inertia))
            .collect();
        let scale = 1.0 + tau.iter().fold(m * 9.81, |s, x| s.max(x.abs()));
        let mut r = vec![0.0; n];
        for _ in 0..100 {
            self.inverse_dynamics(q, v, &a, &mut r);
            for i in 0..n {
                r[i] -= tau[i];
            }
            if r.iter().all(|x| x.abs() <= 1e-12 * scale) {
                return Some(a);
            }
            let hm = self.acceleration_jacobian(q, v, &a);
            let step = hm.cholesky()?.solve(&DVector::from_column_slice(&r));
            let phi0 = self.forward_objective(q, v, &a, tau);
            let slope: f64 = -(0..n).map(|i| r[i] * step[i]).sum::<f64>();
            let mut t = 1.0;
            let mut trial = vec![0.0; n];
            let rnorm = r.iter().map(|x| x * x).sum::<f64>();
            let mut rt = vec![0.0; n];
            loop {
                for i in 0..n {
                    trial[i] = a[i] - t * step[i];
                }
                // Armijo on the objective; near the solution, where its decrease drowns in
                // round-off, a step that halves the residual is taken as well.
                self.inverse_dynamics(q, v, &trial, &mut rt);
                let rtnorm = (0..n).map(|i| (rt[i] - tau[i]).powi(2)).sum::<f64>();
                if self.forward_objective(q, v, &trial, tau) <= phi0 + 1e-4 * t * slope
                    || rtnorm <= 0.25 * rnorm
                    || t < 1e-10
                {
                    break;
                }
                t *= 0.5;
            }
            a.copy_from_slice(&trial);
        }
        None
    }

    /// The centre of the ball.
    fn task_point<S: Scalar>(&self, q: &[S]) -> [S; 3] {
        [q[0], q[1], q[2]]
    }
}

mod rigid;
pub use rigid::RIGID_PHYSICS_WEIGHT;

#[cfg(test)]
mod tests;
