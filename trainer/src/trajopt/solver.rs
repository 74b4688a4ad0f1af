//! Levenberg–Marquardt on the stacked residuals of a [`Problem`].

use super::band::Band;
use super::hinge::{Hinges, Refined};
use super::linearize::Linearization;
use super::{Problem, Solution, MAX_DOF};
use crate::model::Model;

/// Stopping rules and damping of the Levenberg–Marquardt iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Cap on accepted plus rejected steps.
    pub max_iterations: usize,
    /// Converged when an accepted step lowers the objective by less than this fraction of it…
    pub relative_decrease: f64,
    /// …or when the largest gradient entry is below this (times `1 + objective`).
    pub gradient_tolerance: f64,
    /// Initial Marquardt damping, relative to the diagonal of the Gauss–Newton matrix.
    pub initial_damping: f64,
    /// Initial damping of a warm-started solve with [`SecondOrder::Adaptive`]. A warm start is
    /// near its optimum, so it switches to exact Newton after its first (Gauss–Newton) step and
    /// starts with this much smaller damping: from the seed-3 optimum after a 1 cm target move,
    /// 5 iterations against 6 on the arm, 3 against 6 on the N-link arms (exact from the first
    /// step instead: 10 on the arm).
    pub warm_damping: f64,
    /// How the second-order term of the inverse-dynamics residuals is modelled.
    pub second_order: SecondOrder,
    /// Whether each step's model follows a control across its effort limit (`true`, the
    /// default: the limit penalty as the hinge it is, `trajopt/hinge.rs`) or keeps the side the
    /// linearization point is on (`false`: the plain Levenberg–Marquardt model, which crawled
    /// on optima that press a torque onto its limit). Fully actuated models only; a model
    /// with unactuated coordinates always has the plain model.
    pub limit_hinges: bool,
    /// The most multiplier updates of the physics residuals ([`super::Physics`]): after each
    /// Levenberg–Marquardt solve whose largest unactuated force exceeds
    /// [`SolverOptions::physics_tolerance`], the shift moves by the forces and the solve is
    /// repeated from its end. Unused by a fully actuated model.
    pub physics_updates: usize,
    /// The largest generalized force left on an unactuated coordinate that ends the updates
    /// (N or N·m).
    pub physics_tolerance: f64,
    /// The iteration cap of each solve after a multiplier update (the first solve has
    /// [`SolverOptions::max_iterations`]): inexact inner solves and more frequent updates reached
    /// better swimmer optima in fewer iterations than solves run to the cap (`docs/decisions/020-physics-constraints.md`).
    pub physics_iterations: usize,
    /// The factor of the weight in the last solve after the updates (1: none), see
    /// [`GAIN_PHYSICS_FACTOR`], the default.
    pub physics_final_factor: f64,
}

/// The model of `Σ r_i ∇²r_i` for the control residuals (the task residual's is always exact).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SecondOrder {
    /// Leave it out: Gauss–Newton. Cheap per iteration; with the task's velocity regularizer it
    /// converges in about ten iterations on the arm.
    GaussNewton,
    /// Exact (dual numbers through the reverse Newton–Euler sweep): Newton's method. About
    /// three times the cost per iteration, quadratic convergence near the optimum.
    Exact,
    /// Gauss–Newton while far from the optimum (its model is positive semi-definite, so the
    /// damping stays small), then exact Newton from the first step that the Gauss–Newton model
    /// predicted well (gain > 0.75) at a damping at or below `NEWTON_SWITCH_DAMPING` (1e-5); a
    /// warm-started solve takes its first step by Gauss–Newton and every later one by exact
    /// Newton, from [`SolverOptions::warm_damping`]. Gauss–
    /// Newton alone converges only linearly here (the effort residuals are not small at the
    /// optimum): on the arm, 21 iterations against 11.
    ///
    /// With unactuated coordinates (physics residuals), an exact Hessian that does not factor
    /// at the current damping is replaced by that iteration's Gauss–Newton matrix at the same
    /// damping before the damping is raised: the physics residuals' curvature makes the exact
    /// Hessian indefinite over most of a swimmer solve, and raising the damping until it
    /// factors, then lowering it after the step, cycled. On 12 swimmer trials (seed 1): 1.8× less
    /// time, the same optimum on 10, a lower one on 1, and a converged one with gains where the
    /// old rule stopped unconverged without (decision 020). A fully actuated model's solve is
    /// unchanged.
    Adaptive,
}

/// The damping at or below which [`SecondOrder::Adaptive`] switches to exact Newton.
pub const NEWTON_SWITCH_DAMPING: f64 = 1e-5;

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            max_iterations: 200,
            relative_decrease: 1e-10,
            gradient_tolerance: 1e-10,
            initial_damping: 1e-4,
            warm_damping: 1e-8,
            second_order: SecondOrder::Adaptive,
            limit_hinges: true,
            physics_updates: 100,
            physics_tolerance: 1e-6,
            physics_iterations: 30,
            physics_final_factor: GAIN_PHYSICS_FACTOR,
        }
    }
}

/// Why a problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("invalid problem: {0}")]
    Invalid(String),
    #[error("the objective is not finite at the initial guess")]
    NotFinite,
}

impl<M: Model> Problem<'_, M> {
    /// Checks sizes, finiteness and signs; every solve starts with it.
    pub fn validate(&self) -> Result<(), SolveError> {
        let n = self.dof();
        let bad = |s: String| Err(SolveError::Invalid(s));
        if n == 0 || n > MAX_DOF {
            return bad(format!(
                "model has {n} coordinates (1 to {MAX_DOF} supported)"
            ));
        }
        if self.horizon == 0 {
            return bad("horizon must be at least one step".into());
        }
        if !(self.h > 0.0 && self.h.is_finite()) {
            return bad(format!(
                "time step must be positive and finite (got {})",
                self.h
            ));
        }
        if self.q0.len() != n || self.v0.len() != n {
            return bad(format!(
                "initial state has {} positions and {} velocities; the model has {n} coordinates",
                self.q0.len(),
                self.v0.len()
            ));
        }
        let finite = self
            .q0
            .iter()
            .chain(&self.v0)
            .chain(&self.target)
            .chain(&self.target_velocity)
            .all(|x| x.is_finite());
        if !finite {
            return bad("initial state or target is not finite".into());
        }
        let w = &self.weights;
        let all = [w.task, w.effort, w.velocity, w.limit];
        if w.effort.is_nan() || w.effort <= 0.0 || all.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return bad(format!(
                "weights must be finite and ≥ 0, effort > 0 (got {w:?})"
            ));
        }
        if !(w.posture.is_finite() && w.posture >= 0.0) {
            return bad(format!(
                "the posture weight must be finite and ≥ 0 (got {})",
                w.posture
            ));
        }
        if !(w.drag.is_finite() && w.drag >= 0.0) {
            return bad(format!(
                "the drag weight must be finite and ≥ 0 (got {})",
                w.drag
            ));
        }
        if w.drag > 0.0 && self.model.drag_force_count() == 0 {
            return bad("a drag weight needs a model with drag forces (the swimmer's)".into());
        }
        if w.posture > 0.0 {
            match &self.posture {
                Some(r) if r.len() == n && r.iter().all(|x| x.is_finite()) => {}
                _ => {
                    return bad(format!(
                        "a posture weight needs a reference of {n} finite positions \
                         (`Task::problem` sets the middle of the trial ranges)"
                    ))
                }
            }
        }
        let ph = &self.physics;
        if !(ph.weight > 0.0 && ph.weight.is_finite()) {
            return bad(format!(
                "the physics weight must be positive and finite (got {})",
                ph.weight
            ));
        }
        if !ph.shift.is_empty()
            && (ph.shift.len() != self.horizon
                || ph
                    .shift
                    .iter()
                    .any(|r| r.len() != n || r.iter().any(|x| !x.is_finite())))
        {
            return bad(format!(
                "the physics shift must be empty or {} finite rows of {n}",
                self.horizon
            ));
        }
        if let Some(ad) = &self.admm {
            if !(ad.rho >= 0.0 && ad.rho.is_finite()) {
                return bad(format!("ADMM ρ must be finite and ≥ 0 (got {})", ad.rho));
            }
            if ad.x_ref.len() != self.horizon + 1 || ad.x_ref.iter().any(|x| x.len() != 2 * n) {
                return bad(format!(
                    "ADMM state reference must be {} rows of {}",
                    self.horizon + 1,
                    2 * n
                ));
            }
            if ad.u_ref.len() != self.horizon || ad.u_ref.iter().any(|u| u.len() != n) {
                return bad(format!(
                    "ADMM control reference must be {} rows of {n}",
                    self.horizon
                ));
            }
            if ad.x_weight.len() != 2 * n || ad.u_weight.len() != n {
                return bad(format!(
                    "ADMM weights must be {} state and {n} control weights",
                    2 * n
                ));
            }
            let weights_ok = ad
                .x_weight
                .iter()
                .chain(&ad.u_weight)
                .all(|w| w.is_finite() && *w >= 0.0);
            if !weights_ok {
                return bad("ADMM weights must be finite and ≥ 0".into());
            }
            if ad
                .x_ref
                .iter()
                .chain(&ad.u_ref)
                .flatten()
                .any(|x| !x.is_finite())
            {
                return bad("ADMM references are not finite".into());
            }
        }
        Ok(())
    }
}

/// Solves a trajectory problem by Levenberg–Marquardt.
///
/// `warm` is an initial guess for `q_1 … q_T` (a previous solution); without it the guess of
/// [`Problem::initial_guess`] is used. The multipliers of the physics residuals start from
/// `problem.physics` (a previous solution's: [`Problem::warm_physics`]; none: zero). The
/// result reports whether the convergence test was met within the iteration cap; a solution
/// that did not converge is still the best point found.
///
/// With unactuated coordinates the physics residuals are constraints, met by the method of
/// multipliers ([`super::Physics`]): up to [`SolverOptions::physics_updates`] more solves, each
/// warm-started from the last, until no unactuated force exceeds
/// [`SolverOptions::physics_tolerance`]. `iterations` counts them all; `converged` is the last
/// solve's test and the force tolerance together.
pub fn solve<M: Model>(
    problem: &Problem<'_, M>,
    warm: Option<&[Vec<f64>]>,
    options: &SolverOptions,
) -> Result<Solution, SolveError> {
    let k = options.physics_final_factor;
    if !(k >= 1.0 && k.is_finite()) {
        return Err(SolveError::Invalid(format!(
            "the physics' final weight factor must be finite and ≥ 1 (got {k})"
        )));
    }
    let mut sol = solve_penalized(problem, warm, options)?;
    let actuated = problem.model.actuated();
    if actuated.iter().all(|&a| a) {
        return Ok(sol);
    }
    let n = problem.dof();
    let mut p = problem.clone();
    if p.physics.shift.is_empty() {
        p.physics.shift = vec![vec![0.0; n]; p.horizon];
    }
    // Every solve after the first: warm-started, capped at `physics_iterations`.
    let inner = SolverOptions {
        max_iterations: options.physics_iterations,
        ..*options
    };
    let mut iterations = sol.iterations;
    let mut updates = 0;
    while sol.physics_residual > options.physics_tolerance && updates < options.physics_updates {
        updates += 1;
        for (s, u) in p.physics.shift.iter_mut().zip(&sol.controls) {
            for i in (0..n).filter(|&i| !actuated[i]) {
                s[i] -= u[i];
            }
        }
        sol = solve_penalized(&p, Some(&sol.q[1..]), &inner)?;
        iterations += sol.iterations;
    }
    // A last solve with the weight raised by GAIN_PHYSICS_FACTOR at the same multipliers
    // (`λ = −μ s` kept): the gains are this objective's, and the augmented Lagrangian's
    // sensitivity differs from the constrained one's by O(1/μ).
    if k != 1.0 {
        p.physics.weight *= k;
        for row in &mut p.physics.shift {
            row.iter_mut().for_each(|x| *x /= k);
        }
        sol = solve_penalized(&p, Some(&sol.q[1..]), &inner)?;
        iterations += sol.iterations;
    }
    sol.iterations = iterations;
    sol.converged &= sol.physics_residual <= options.physics_tolerance;
    Ok(sol)
}

/// How much stiffer the physics residuals are in the solve's last step than in its multiplier
/// updates ([`solve`]). The augmented Lagrangian's minimizer with its multipliers held moves
/// off the constraints under a perturbation, so the gains, its sensitivity, differ from the
/// constrained one's by `O(1/μ)`: on a swimmer trajectory (`trainer/tests/swimmer.rs`) the worst
/// relative error against constrained re-optimization at steps 0, 10, 20 was 6.4e-3, 3.4e-2,
/// 5.2e-2 at the swimmer's `μ` = 1 and 6.4e-5, 3.5e-4, 5.8e-4 at 100 (decision 020).
pub const GAIN_PHYSICS_FACTOR: f64 = 100.0;

/// One Levenberg–Marquardt solve of the problem's objective as it stands (physics shift fixed).
fn solve_penalized<M: Model>(
    problem: &Problem<'_, M>,
    warm: Option<&[Vec<f64>]>,
    options: &SolverOptions,
) -> Result<Solution, SolveError> {
    problem.validate()?;
    let n = problem.dof();
    let horizon = problem.horizon;
    let init: Vec<Vec<f64>> = match warm {
        Some(w) => {
            let ok = w.len() == horizon
                && w.iter()
                    .all(|q| q.len() == n && q.iter().all(|x| x.is_finite()));
            if !ok {
                return Err(SolveError::Invalid(format!(
                    "warm start must be {horizon} finite rows of {n} positions (q_1 … q_T)"
                )));
            }
            w.to_vec()
        }
        None => problem.initial_guess(),
    };
    let m = problem.residual_count();
    let mut exact = options.second_order == SecondOrder::Exact;
    let fallback = options.second_order == SecondOrder::Adaptive && !problem.model.fully_actuated();
    let mut linearizer = Linearizer {
        problem,
        gauss_newton: fallback.then(|| Band::zeros((horizon + 2) * n, 3 * n - 1)),
        gauss_newton_current: false,
    };
    let mut qe = problem.extend(&init);
    let mut lin = Linearization::new(n, m, horizon);
    let mut trial = Linearization::new(n, m, horizon);
    linearizer.run(&qe, &mut lin, exact);
    if !lin.objective().is_finite() {
        return Err(SolveError::NotFinite);
    }
    if warm.is_some() && options.second_order == SecondOrder::Adaptive {
        // The first step from a warm start is Gauss–Newton, every trial point after it exact.
        exact = true;
    }
    let off = 2 * n; // the first unknown, q_1, in the extended vector
    let mut mu = if warm.is_some() && options.second_order == SecondOrder::Adaptive {
        options.warm_damping
    } else {
        options.initial_damping
    };
    let mut nu = 2.0;
    let mut converged = false;
    let mut iterations = 0;
    let mut step = vec![0.0; horizon * n];
    let mut hstep = vec![0.0; horizon * n];
    let mut qn = qe.clone();
    // The Hessian of the unknowns and its damped factor, reused by every iteration.
    let mut hu = Band::zeros(horizon * n, lin.hess.kd);
    let mut a = hu.clone();
    let mut hinges = Hinges::new(
        horizon,
        problem.weights.limit,
        problem.model.effort_limits(),
    )
    // Fully actuated models only: with physics residuals (the swimmer) one constrained
    // re-optimization of its gain test stalled at 3.7e-8 N of unactuated force against a
    // tolerance of 1e-9 after 400 multiplier updates, its inner solves ending where no damped
    // step descends; with the plain model it meets the tolerance (decision 009, fourth round).
    .filter(|_| options.limit_hinges && problem.model.fully_actuated());
    while iterations < options.max_iterations {
        let f = lin.objective();
        let grad = &lin.grad[off..];
        let ginf = grad.iter().fold(0.0_f64, |m, g| m.max(g.abs()));
        if ginf <= options.gradient_tolerance * (1.0 + f) {
            converged = true;
            break;
        }
        iterations += 1;
        // `hu` and its damped factor `a` from a Hessian over all blocks.
        let factor = |full: &Band, hu: &mut Band, a: &mut Band, mu: f64| {
            full.trailing_into(off, hu);
            a.copy_from(hu);
            a.damp(mu, 1e-12);
            a.cholesky().is_ok()
        };
        let mut factored = factor(&lin.hess, &mut hu, &mut a, mu);
        if !factored {
            // With physics residuals: the Gauss–Newton matrix of the same linearization at the
            // same damping (`SecondOrder::Adaptive`); the step's predicted decrease is then that
            // model's.
            if let Some(gn) = linearizer.gauss_newton() {
                factored = factor(gn, &mut hu, &mut a, mu);
            }
        }
        if !factored {
            // Only possible with the exact Hessian away from a minimum: damp more.
            mu = (mu * nu).max(1e-12);
            nu *= 2.0;
            continue;
        }
        a.solve_negated(grad, &mut step);
        // The linearization's own step again, from its Hessian (hinges are on for fully actuated
        // models only, which never take the Gauss–Newton fallback above).
        let plain_step = |hu: &mut Band, a: &mut Band, step: &mut [f64]| {
            factor(&lin.hess, hu, a, mu);
            a.solve_negated(grad, step);
        };
        // The effort limits as hinges in the step's model (`hinge.rs`): where the step moves a
        // control across its limit, the model follows it there and the step is solved again.
        let mut moved = false;
        let mut passes = 0;
        if let Some(hg) = hinges.as_mut() {
            match hg.refine(&lin, grad, mu, &mut hu, &mut a, &mut step) {
                Refined::Same => {}
                Refined::Moved(k) => (moved, passes) = (true, k),
                Refined::NotPositiveDefinite => {
                    // Removing a hinge can leave the exact Hessian indefinite: the
                    // linearization's own step instead.
                    plain_step(&mut hu, &mut a, &mut step);
                }
            }
        }
        let model_gradient = match &hinges {
            Some(hg) if moved => hg.gradient(),
            _ => grad,
        };
        let mut predicted = predicted_decrease(&hu, model_gradient, &step, &mut hstep);
        if moved {
            if let Some(hg) = hinges.as_mut() {
                predicted -= hg.model_correction(&lin, &step);
            }
            if predicted.is_nan() || predicted <= 0.0 {
                // The passes stopped at their cap on a step the piecewise model does not
                // expect to descend (not seen on 300 arm trials): the plain step instead.
                plain_step(&mut hu, &mut a, &mut step);
                predicted = predicted_decrease(&hu, grad, &step, &mut hstep);
                moved = false;
            }
        }
        for (i, s) in step.iter().enumerate() {
            qn[off + i] = qe[off + i] + s;
        }
        // The residuals alone decide the step; the derivatives (most of an iteration's cost)
        // are computed only at an accepted point that is not the last.
        problem.linearize(&qn, false, &mut trial);
        let fnew = trial.objective();
        tracing::trace!(
            iterations,
            mu,
            exact,
            f,
            predicted,
            fnew,
            hinges_moved = moved,
            hinge_passes = passes,
            "trajectory solver step"
        );
        if fnew.is_finite() && fnew < f {
            let gain = (f - fnew) / predicted.max(f64::MIN_POSITIVE);
            std::mem::swap(&mut qe, &mut qn);
            std::mem::swap(&mut lin, &mut trial);
            // Trust the model more when it predicted well. The damping is relative to the
            // diagonal, which the stiff effort terms make large, so it must be able to fall by
            // orders of magnitude within a few steps.
            if options.second_order == SecondOrder::Adaptive
                && !exact
                && gain > 0.75
                && mu <= NEWTON_SWITCH_DAMPING
            {
                exact = true;
            }
            if gain > 0.75 {
                mu /= 10.0;
            } else if gain < 0.25 {
                mu *= 2.0;
            }
            nu = 2.0;
            if f - fnew <= options.relative_decrease * f {
                converged = true;
                break;
            }
            linearizer.run(&qe, &mut lin, exact);
        } else {
            mu = (mu * nu).max(1e-12);
            nu *= 2.0;
            if mu > 1e16 {
                // No descent at machine precision along any damped direction: a minimum.
                converged = true;
                break;
            }
        }
    }
    Ok(problem.solution_at(&qe, &lin, iterations, converged))
}

/// `−(2 gᵀδ + δᵀ H δ)`: the decrease of the quadratic model `f + 2 gᵀδ + δᵀ H δ` along `δ`
/// (`hd` receives `H δ`).
fn predicted_decrease(h: &Band, g: &[f64], step: &[f64], hd: &mut [f64]) -> f64 {
    h.mul_vec(step, hd);
    let gs: f64 = step.iter().zip(g).map(|(s, g)| s * g).sum();
    let shs: f64 = step.iter().zip(hd.iter()).map(|(s, h)| s * h).sum();
    -(2.0 * gs + shs)
}

/// Full linearizations of one solve: Gauss–Newton, plus the exact Newton terms where asked.
struct Linearizer<'p, 'a, M: Model> {
    problem: &'p Problem<'a, M>,
    /// The Gauss–Newton matrix of the last exact linearization, for an exact Hessian that does
    /// not factor (models with physics residuals only: see [`SecondOrder::Adaptive`]).
    gauss_newton: Option<Band>,
    /// Whether `gauss_newton` belongs to the last linearization.
    gauss_newton_current: bool,
}

impl<M: Model> Linearizer<'_, '_, M> {
    fn run(&mut self, qe: &[f64], lin: &mut Linearization, exact: bool) {
        self.problem.linearize(qe, true, lin);
        self.gauss_newton_current = false;
        if exact {
            if let Some(gn) = &mut self.gauss_newton {
                gn.copy_from(&lin.hess);
                self.gauss_newton_current = true;
            }
            self.problem.add_effort_newton_terms(qe, lin);
        }
    }

    /// The last linearization's Gauss–Newton matrix, if it was exact and one is kept.
    fn gauss_newton(&self) -> Option<&Band> {
        self.gauss_newton
            .as_ref()
            .filter(|_| self.gauss_newton_current)
    }
}

/// One piece of a solver iteration, timed on its own by `trainer bench` (the profile of an
/// iteration: where its time goes, against the limits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    /// `T` inverse dynamics (one per stage, `f64`): the unit the derivative passes are
    /// measured in.
    InverseDynamics,
    /// `T` inverse-dynamics Jacobians `∂ID/∂(q, q̇, q̈)` (`Model::inverse_dynamics_jacobian`).
    Jacobians,
    /// `T` gravity Jacobians `∂g/∂q` (`Model::gravity_jacobian`).
    GravityJacobians,
    /// Residuals and objective only: what a trial point costs before it is accepted.
    Residuals,
    /// Residuals, the stage Jacobians and the Gauss–Newton matrix and gradient.
    GaussNewton,
    /// The exact second-order terms of the inverse dynamics and of the drag rows (the Newton
    /// iteration's extra).
    NewtonTerms,
    /// Copy, damping and banded Cholesky of the trailing `T·n` unknowns.
    Factorization,
    /// Forward and back substitution with that factor.
    Substitution,
}

/// The state [`Phase`]s run on: one linearization of a problem at a point.
pub(crate) struct PhaseBench<'p, 'a, M: Model> {
    problem: &'p Problem<'a, M>,
    qe: Vec<f64>,
    lin: Linearization,
    work: Linearization,
    factor: Band,
    rhs: Vec<f64>,
}

impl<'p, 'a, M: Model> PhaseBench<'p, 'a, M> {
    /// At `q` (`q_1 … q_T`), with the exact Hessian (positive definite at an optimum).
    pub(crate) fn new(problem: &'p Problem<'a, M>, q: &[Vec<f64>]) -> Self {
        let n = problem.dof();
        let m = problem.residual_count();
        let qe = problem.extend(q);
        let mut lin = Linearization::new(n, m, problem.horizon);
        problem.linearize(&qe, true, &mut lin);
        problem.add_effort_newton_terms(&qe, &mut lin);
        let factor = lin.hess.trailing(2 * n);
        let rhs = lin.grad[2 * n..].to_vec();
        PhaseBench {
            problem,
            qe,
            work: Linearization::new(n, m, problem.horizon),
            lin,
            factor,
            rhs,
        }
    }

    /// Runs `phase` once.
    pub(crate) fn run(&mut self, phase: Phase) {
        let p = self.problem;
        let n = p.dof();
        match phase {
            Phase::InverseDynamics => {
                let mut u = [0.0; MAX_DOF];
                for t in 0..p.horizon {
                    let z = &self.qe[t * n..(t + 3) * n];
                    p.stage_control(&z[..n], &z[n..2 * n], &z[2 * n..], &mut u[..n]);
                }
                std::hint::black_box(&u);
            }
            Phase::Jacobians | Phase::GravityJacobians => {
                let (mut tau, mut v, mut a) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
                let mut jac = vec![0.0; 3 * n * n];
                for t in 0..p.horizon {
                    let z = &self.qe[t * n..(t + 3) * n];
                    let q = &z[n..2 * n];
                    if phase == Phase::GravityJacobians {
                        p.model
                            .gravity_jacobian(q, &mut tau[..n], &mut jac[..n * n]);
                    } else {
                        for i in 0..n {
                            v[i] = (z[n + i] - z[i]) / p.h;
                            a[i] = (z[2 * n + i] - 2.0 * z[n + i] + z[i]) / (p.h * p.h);
                        }
                        p.model.inverse_dynamics_jacobian(
                            q,
                            &v[..n],
                            &a[..n],
                            &mut tau[..n],
                            &mut jac,
                        );
                    }
                }
                std::hint::black_box(&jac);
            }
            Phase::Residuals => p.linearize(&self.qe, false, &mut self.work),
            Phase::GaussNewton => p.linearize(&self.qe, true, &mut self.work),
            Phase::NewtonTerms => p.add_effort_newton_terms(&self.qe, &mut self.work),
            Phase::Factorization => {
                self.lin.hess.trailing_into(2 * n, &mut self.factor);
                self.factor.damp(1e-8, 1e-12);
                // At an optimum whose gains exist the Hessian is positive definite; if not, the
                // factorization stops at the failing pivot, and the timing says so much less.
                let _ = self.factor.cholesky();
            }
            Phase::Substitution => {
                self.rhs.copy_from_slice(&self.lin.grad[2 * n..]);
                self.factor.solve(&mut self.rhs);
                std::hint::black_box(&self.rhs);
            }
        }
    }
}
