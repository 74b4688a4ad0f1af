//! ADMM training, Algorithm 1 of the paper (section III, eqs. 4–7): the trajectory optimizer
//! becomes a teacher that adapts to the network.
//!
//! Variables per trial `i`: the optimizer's `X^L, U^L`, the reconstruction `X^R, U^R` and the
//! scaled duals `X^λ, U^λ`; shared: the network `W`. One iteration:
//! 1. (4) every trial's trajectory problem with the terms `ρ/2‖x − (X^R − X^λ)‖²` and
//!    `ρ/2‖u − (U^R − U^λ)‖²`, warm-started from the previous `X^L`;
//! 2. (5) the regression of `W` on `(X^R, U^R)` with the gains of `X^L` (`U_X^R ≈ U_X^L`),
//!    warm-started from the previous `W`;
//! 3. (6) per sample, `min_{x,u} ½‖π(x) − u‖² + ρ/2‖X^L − x + X^λ‖² + ρ/2‖U^L − u + U^λ‖²`;
//! 4. (7) `X^λ += X^L − X^R`, `U^λ += U^L − U^R`; then ρ may change ([`RhoSchedule`]), the
//!    scaled duals rescaled so that the unscaled multipliers `ρX^λ`, `ρU^λ` stay.
//!
//! All norms are in normalized units, each state coordinate and control divided by its standard
//! deviation over the initial trajectories: the same units the regression loss uses, so that ρ is
//! dimensionless and one ρ serves (4) and (6). The control terms of (4) and (6) carry the same
//! extra weight `control_scale`, as do the residuals.
//!
//! The gains taught in (5) are by default the task cost's at `X^L` ([`GainTargets`]): the
//! feedback that is optimal for the task the policy is judged on. Those of problem (4) include
//! the ADMM terms, which outweigh the task's effort term many times, and are far weaker (see
//! `docs/decisions/011-admm-gains-and-rho.md`).

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use msgs::policy::{Policy, TargetState};

use crate::model::Model;
use crate::policy::{build_policy, feature_map};
use crate::regression::{
    fit, fit_normalization, state_std, Architecture, Dataset, FitOptions, LbfgsOptions, RawSample,
};
use crate::task::{Task, Trial};
use crate::train::solve_trials;
use crate::trajopt::{feedback_gains, solve, AdmmTerms, Gains, Physics, Problem, SolverOptions};

/// Hyper-parameters of an ADMM run.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdmmOptions {
    pub trials: usize,
    pub seed: u64,
    pub hidden: Vec<usize>,
    /// α of eq. (8).
    pub alpha: f64,
    /// ρ of eqs. (4)–(6), in normalized units.
    pub rho: f64,
    /// κ, the weight of the reconstruction cost `R` against the task cost `L` in the joint
    /// objective (3): `(1/N) Σ L + κ R`. It enters step (6) only. The paper leaves it implicit in
    /// its units; here `L` is about 4e-4 per step and `R` about 0.3 per sample, so `κ = 1`
    /// would let learnability override the task entirely.
    pub kappa: f64,
    /// Scale of the control term of (4) relative to the state term: ρ_u = ρ·s².
    pub control_scale: f64,
    /// Cap on ADMM iterations (the paper saw at most 15).
    pub iterations: usize,
    /// Stop when the relative changes of `(X^L, U^L)` and of `(X^R, U^R)` in an iteration both
    /// fall below this.
    pub tolerance: f64,
    /// L-BFGS iterations of the first regression, and of each warm-started one.
    pub first_fit_iterations: usize,
    pub fit_iterations: usize,
    /// Which gains the regression (5) is taught.
    pub gains: GainTargets,
    /// What replaces the task-cost gains of a trajectory whose task Hessian at `X^L` is not
    /// positive definite.
    pub gain_fallback: GainFallback,
    /// How ρ changes between iterations.
    pub rho_schedule: RhoSchedule,
    /// The factor τ by which ρ changes (increasing schedule, residual balancing).
    pub rho_factor: f64,
    /// The largest ρ a schedule may reach.
    pub rho_max: f64,
    /// Residual balancing's μ: ρ changes when one residual exceeds μ times the other.
    pub balance_mu: f64,
    /// With K > 0, the network after every regression (the first one included) is rolled out
    /// on K validation trials (drawn with seed `u64::MAX − seed`, apart from training and test
    /// trials) and the best one is returned: a stopping rule that can fall back to
    /// Regression+Gains.
    pub validation_trials: usize,
}

/// The gains `U_X` the regression (5) is taught.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GainTargets {
    /// The gains of the task cost alone at `X^L` (its exact Hessian there).
    Task,
    /// The gains of problem (4), ADMM terms included.
    AdmmProblem,
}

/// The stand-in where the task cost's Hessian at `X^L` is not positive definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GainFallback {
    /// The trajectory's gains of the previous iteration.
    Previous,
    /// The gains of problem (4) at the same solution.
    AdmmProblem,
    /// The task Hessian plus the smallest multiple `τ·W²` of the ADMM terms' curvature (τ from
    /// 1e-8 up by factors of 10) that makes it positive definite: a modified Cholesky
    /// (Nocedal & Wright, algorithm 3.3) in the ADMM weights.
    Shifted,
}

/// ρ between iterations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RhoSchedule {
    Fixed,
    /// `ρ ← min(τρ, ρ_max)` after every iteration.
    Increasing,
    /// Residual balancing (Boyd et al. 2011, §3.4.1): `ρ ← τρ` when the primal residual exceeds
    /// μ times the dual one, `ρ ← ρ/τ` in the opposite case.
    Balanced,
}

impl Default for AdmmOptions {
    fn default() -> Self {
        AdmmOptions {
            trials: 100,
            seed: 0,
            hidden: vec![10, 10],
            alpha: 1.0,
            rho: 0.01,
            kappa: 1e-3,
            control_scale: 1.0,
            iterations: 15,
            tolerance: 1e-3,
            first_fit_iterations: 1000,
            fit_iterations: 100,
            gains: GainTargets::Task,
            gain_fallback: GainFallback::Previous,
            rho_schedule: RhoSchedule::Fixed,
            rho_factor: 2.0,
            rho_max: 1.0,
            balance_mu: 10.0,
            validation_trials: 200,
        }
    }
}

/// One ADMM iteration, as reported and plotted (Fig. 5).
#[derive(Debug, Clone, Serialize)]
pub struct IterationRecord {
    pub iteration: usize,
    /// Mean task cost `L(X^L, U^L)` of the trials.
    pub task_cost: f64,
    /// Mean reconstruction cost per trial, `Σ_t ½‖π(x^L_t) − u^L_t‖²` (normalized units).
    pub reconstruction_cost: f64,
    /// `√(‖X^L − X^R‖² + ‖U^L − U^R‖²)` in the weights of (4) (normalized units, the
    /// controls times `control_scale`), over all samples: Boyd's `‖r‖₂`.
    pub primal_residual: f64,
    /// `ρ·√(‖ΔX^R‖² + ‖ΔU^R‖²)`, the change of `(X^R, U^R)` in this iteration in the same
    /// weights: Boyd's `‖s‖₂`.
    pub dual_residual: f64,
    /// ρ of this iteration's steps (4) and (6).
    pub rho: f64,
    /// Trajectories whose gains came from the fallback: their task Hessian at `X^L` was not
    /// positive definite (with `gains = admm-problem`: problem (4)'s was not, and they kept the
    /// previous iteration's gains).
    pub gain_fallbacks: usize,
    /// Mean over all samples of the first control's row `∂u₀/∂q` of the gains taught, of the
    /// gains of problem (4), and of the task-cost gains (over the trajectories where they exist).
    pub taught_gain_q0: Vec<f64>,
    pub admm_problem_gain_q0: Vec<f64>,
    pub task_gain_q0: Vec<f64>,
    /// Expected cost on the validation trials (`validation_trials > 0`).
    pub validation_cost: Option<f64>,
    /// Trajectory solves of this iteration that hit the iteration cap.
    pub unconverged: usize,
    /// Levenberg–Marquardt iterations of this iteration's solves of (4), all trials together
    /// (multiplier updates included).
    pub solver_iterations: usize,
    /// The largest increase of one trial's task cost in this iteration.
    pub worst_cost_increase: f64,
    /// Relative change of `(X^L, U^L)` or of `(X^R, U^R)` in this iteration, the larger.
    pub change: f64,
    pub trajectory_seconds: f64,
    pub regression_seconds: f64,
    pub reconstruction_seconds: f64,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct AdmmReport {
    pub initial_trajectory_seconds: f64,
    pub first_regression_seconds: f64,
    pub iterations: Vec<IterationRecord>,
    pub converged: bool,
    /// With validation: the iteration whose network is returned (0: the first regression) and
    /// its validation cost.
    pub chosen_iteration: Option<usize>,
    pub first_fit_validation_cost: Option<f64>,
    pub total_seconds: f64,
}

/// Per-trial ADMM state.
#[derive(Debug, Clone)]
pub struct TrialState {
    pub trial: Trial,
    /// `X^L` (T+1 × 2n), `U^L` (T × m), gains of `X^L` (T of m × 2n), and the positions for
    /// warm starts. The controls and gains are the policy's commands only
    /// ([`crate::policy::command_indices`]: every coordinate of an arm, the actuated ones of the
    /// ball and the swimmer): the unactuated coordinates' forces are physics residuals, zero at
    /// every solution, which the network neither outputs nor is asked to match.
    pub xl: Vec<Vec<f64>>,
    pub ul: Vec<Vec<f64>>,
    pub gains: Gains,
    pub q: Vec<Vec<f64>>,
    pub cost: f64,
    /// The multipliers of the physics residuals `X^L` ended with (`None` for a fully actuated
    /// model): the next warm start begins from them ([`Problem::warm_physics`]).
    pub physics: Option<Physics>,
    /// `X^R` (T+1 × 2n), `U^R` (T × m).
    pub xr: Vec<Vec<f64>>,
    pub ur: Vec<Vec<f64>>,
    /// Scaled duals `X^λ`, `U^λ`.
    pub lx: Vec<Vec<f64>>,
    pub lu: Vec<Vec<f64>>,
}

/// Eq. (7): `λ += L − R`, elementwise.
pub fn dual_update(lambda: &mut [Vec<f64>], l: &[Vec<f64>], r: &[Vec<f64>]) {
    for ((lam, a), b) in lambda.iter_mut().zip(l).zip(r) {
        for ((x, ai), bi) in lam.iter_mut().zip(a).zip(b) {
            *x += ai - bi;
        }
    }
}

/// Eq. (6) for one sample, in normalized units: minimizes
/// `κ/2‖(π̄(x) − u)/σ_u‖² + ρ/2‖(c_x − x)/σ_x‖² + ρ_u/2‖(c_u − u)/σ_u‖²`, `ρ_u = ρ·s²`
/// (`s` the control scale, as in (4)), over `(x, u)`, where `c_x = X^L + X^λ`,
/// `c_u = U^L + U^λ` and `π̄` is the policy clamped to its control limits, as it acts in a
/// rollout. For a fixed `x` the best `u` is `(κ π̄(x) + ρ_u c_u)/(κ + ρ_u)`; the remaining
/// problem in `x` is solved by Levenberg–Marquardt with the network's Jacobian (zero in the rows
/// of a saturated control). Returns `(x, u)`.
pub struct Reconstruction<'a> {
    pub policy: &'a Policy,
    pub rho: f64,
    pub kappa: f64,
    pub control_scale: f64,
    pub sx: &'a [f64],
    pub su: &'a [f64],
}

/// `π̄(x)`, the policy's control clamped to its limits; with `jac`, its Jacobian, the rows of
/// saturated controls zero.
fn clamped_control(
    ev: &mut msgs::policy::Evaluator<&Policy>,
    x: &[f64],
    goal: &TargetState,
    pi: &mut [f64],
    jac: Option<&mut [f64]>,
    clamp: bool,
) -> bool {
    ev.set_target_velocity(goal.velocity);
    let target = &goal.position;
    let n = x.len() / 2;
    let ok = match jac {
        Some(jac) => {
            if ev
                .control_and_jacobian(&x[..n], &x[n..], target, pi, jac)
                .is_err()
            {
                return false;
            }
            let limits = &ev.policy().meta().control_limits;
            for i in 0..pi.len() {
                if clamp && pi[i].abs() > limits[i] {
                    jac[i * 2 * n..(i + 1) * 2 * n].fill(0.0);
                }
            }
            true
        }
        None => ev.control(&x[..n], &x[n..], target, pi).is_ok(),
    };
    if clamp {
        ev.clamp(pi);
    }
    ok
}

impl Reconstruction<'_> {
    fn rho_u(&self) -> f64 {
        self.rho * self.control_scale * self.control_scale
    }

    /// The objective of eq. (6) at `(x, u)`.
    pub fn objective(
        &self,
        goal: &TargetState,
        x: &[f64],
        u: &[f64],
        cx: &[f64],
        cu: &[f64],
    ) -> f64 {
        let m = self.su.len();
        let mut ev = self.policy.evaluator();
        let mut pi = vec![0.0; m];
        if !clamped_control(&mut ev, x, goal, &mut pi, None, true) {
            return f64::INFINITY;
        }
        let mut f = 0.0;
        for i in 0..m {
            f += 0.5 * self.kappa * ((pi[i] - u[i]) / self.su[i]).powi(2)
                + 0.5 * self.rho_u() * ((cu[i] - u[i]) / self.su[i]).powi(2);
        }
        for k in 0..self.sx.len() {
            f += 0.5 * self.rho * ((cx[k] - x[k]) / self.sx[k]).powi(2);
        }
        f
    }

    /// Minimizes eq. (6). The clamp makes the objective flat wherever the policy saturates, so
    /// a descent from the centre `c_x` can stop on such a plateau; the descent is also run on
    /// the smooth, unclamped objective and continued on the clamped one from there, and the
    /// better of the two ends is returned.
    pub fn solve(&self, goal: &TargetState, cx: &[f64], cu: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let m = self.su.len();
        let direct = self.descend(goal, cx, cu, cx, true);
        let smooth = self.descend(goal, cx, cu, cx, false);
        let polished = self.descend(goal, cx, cu, &smooth.0, true);
        let (x, _) = if polished.1 < direct.1 {
            polished
        } else {
            direct
        };
        let mut ev = self.policy.evaluator();
        let mut pi = vec![0.0; m];
        if !clamped_control(&mut ev, &x, goal, &mut pi, None, true) {
            return (cx.to_vec(), cu.to_vec());
        }
        let (kappa, rho_u) = (self.kappa, self.rho_u());
        let u = (0..m)
            .map(|i| (kappa * pi[i] + rho_u * cu[i]) / (kappa + rho_u))
            .collect();
        (x, u)
    }

    /// Levenberg–Marquardt on the reduced objective of (6) in `x` from `x0`, with the policy
    /// clamped or not. Returns the end point and its reduced objective.
    fn descend(
        &self,
        goal: &TargetState,
        cx: &[f64],
        cu: &[f64],
        x0: &[f64],
        clamp: bool,
    ) -> (Vec<f64>, f64) {
        // `m` controls (the policy's commands), `d = 2n` state coordinates.
        let m = self.su.len();
        let d = self.sx.len();
        let rho_u = self.rho_u();
        let kappa = self.kappa;
        let k = (kappa * rho_u / (kappa + rho_u)).sqrt();
        let sr = self.rho.sqrt();
        let mut ev = self.policy.evaluator();
        let mut pi = vec![0.0; m];
        let mut jac = vec![0.0; m * d];
        // Reduced objective ψ(x) = ½‖k(π̄(x) − c_u)/σ_u‖² + ½‖√ρ (x − c_x)/σ_x‖²,
        // k² = κρ_u/(κ+ρ_u).
        let psi = |ev: &mut msgs::policy::Evaluator<&msgs::policy::Policy>,
                   x: &[f64],
                   pi: &mut [f64]|
         -> f64 {
            if !clamped_control(ev, x, goal, pi, None, clamp) {
                return f64::INFINITY;
            }
            let a: f64 = (0..m)
                .map(|i| (k * (pi[i] - cu[i]) / self.su[i]).powi(2))
                .sum();
            let b: f64 = (0..d)
                .map(|j| (sr * (x[j] - cx[j]) / self.sx[j]).powi(2))
                .sum();
            0.5 * (a + b)
        };
        let mut x = x0.to_vec();
        let mut f = psi(&mut ev, &x, &mut pi);
        let mut mu = 1e-6;
        // Gauss–Newton converges only linearly where π cannot reach the centre (a large
        // residual at the minimum): samples far from what the network fits took several hundred
        // iterations to become stationary (30, the first cap, left gradients of 0.1; see the
        // eq. 6 test in tests/admm.rs; 1000 left one sample at 3.9e-4 once the trajectory
        // optima moved by 1e-11). The loop ends as soon as the decrease stalls.
        // Where an output sits on its limit, the clamped Jacobian (zero rows) models only the
        // saturated side of the kink, and a descent direction along the kink can be missed:
        // when no step is accepted there, one more try uses the unclamped Jacobian.
        let mut one_sided = clamp;
        for _ in 0..20000 {
            if !clamped_control(&mut ev, &x, goal, &mut pi, Some(&mut jac), one_sided) {
                break;
            }
            let saturated =
                clamp && (0..m).any(|i| pi[i].abs() >= ev.policy().meta().control_limits[i]);
            if clamp && !one_sided {
                ev.clamp(&mut pi);
            }
            // Normal equations of the two residual blocks, in x's own units.
            let mut a = nalgebra::DMatrix::<f64>::zeros(d, d);
            let mut g = nalgebra::DVector::<f64>::zeros(d);
            for i in 0..m {
                let r = k * (pi[i] - cu[i]) / self.su[i];
                for p in 0..d {
                    let jp = k * jac[i * d + p] / self.su[i];
                    g[p] += jp * r;
                    for q in 0..d {
                        a[(p, q)] += jp * k * jac[i * d + q] / self.su[i];
                    }
                }
            }
            for j in 0..d {
                let w = sr / self.sx[j];
                g[j] += w * w * (x[j] - cx[j]);
                a[(j, j)] += w * w;
            }
            let mut accepted = false;
            for _ in 0..20 {
                let mut m = a.clone();
                for j in 0..d {
                    m[(j, j)] *= 1.0 + mu;
                }
                let Some(ch) = m.cholesky() else {
                    mu *= 10.0;
                    continue;
                };
                let step = ch.solve(&(-&g));
                let xn: Vec<f64> = (0..d).map(|j| x[j] + step[j]).collect();
                let fnew = psi(&mut ev, &xn, &mut pi);
                if fnew < f {
                    let small = f - fnew <= 1e-16 * f.max(1e-300);
                    x = xn;
                    f = fnew;
                    mu = (mu / 10.0).max(1e-12);
                    accepted = !small;
                    break;
                }
                mu *= 10.0;
            }
            if accepted {
                one_sided = clamp;
            } else if one_sided && saturated {
                one_sided = false;
                mu = 1e-6;
            } else {
                break;
            }
        }
        if clamp {
            (x, f)
        } else {
            // The unclamped end's value, measured clamped.
            let mut ev = self.policy.evaluator();
            let fc = {
                let mut pi = vec![0.0; m];
                if clamped_control(&mut ev, &x, goal, &mut pi, None, true) {
                    let a: f64 = (0..m)
                        .map(|i| (k * (pi[i] - cu[i]) / self.su[i]).powi(2))
                        .sum();
                    let b: f64 = (0..d)
                        .map(|j| (sr * (x[j] - cx[j]) / self.sx[j]).powi(2))
                        .sum();
                    0.5 * (a + b)
                } else {
                    f64::INFINITY
                }
            };
            (x, fc)
        }
    }
}

/// The diagonal weights of the ADMM terms of (4): one over each state coordinate's standard
/// deviation, and `control_scale` over each control's.
pub fn admm_weights(sx: &[f64], su: &[f64], control_scale: f64) -> (Vec<f64>, Vec<f64>) {
    (
        sx.iter().map(|s| 1.0 / s).collect(),
        su.iter().map(|s| control_scale / s).collect(),
    )
}

/// Eq. (4) for one trial: its trajectory problem with the terms
/// `ρ/2‖W_x(x_t − X^R_t + X^λ_t)‖² + ρ/2‖W_u(u_t − U^R_t + U^λ_t)‖²`. `u_weight` and the
/// control rows of `s` are the policy's commands; the problem's terms span every coordinate,
/// with weight zero on an unactuated one (its force is a physics residual, not a command).
/// The physics multipliers start from `X^L`'s ([`TrialState::physics`], decision 031).
pub fn trajectory_problem<'a>(
    task: &'a Task,
    s: &TrialState,
    rho: f64,
    x_weight: &[f64],
    u_weight: &[f64],
) -> Problem<'a, crate::model::TaskModel> {
    let minus = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Rows {
        a.iter()
            .zip(b)
            .map(|(a, b)| a.iter().zip(b).map(|(p, q)| p - q).collect())
            .collect()
    };
    let commands = crate::policy::command_indices(task);
    let n = task.model.dof();
    let mut p = task.problem(&s.trial);
    if let Some(physics) = &s.physics {
        p.warm_physics(physics);
    }
    p.admm = Some(AdmmTerms {
        rho,
        x_weight: x_weight.to_vec(),
        u_weight: scatter(&commands, u_weight, n),
        x_ref: minus(&s.xr, &s.lx),
        u_ref: minus(&s.ur, &s.lu)
            .iter()
            .map(|u| scatter(&commands, u, n))
            .collect(),
    });
    p
}

/// A row of `n` coordinates, `values[k]` at `commands[k]` and zero elsewhere.
fn scatter(commands: &[usize], values: &[f64], n: usize) -> Vec<f64> {
    debug_assert_eq!(commands.len(), values.len());
    let mut out = vec![0.0; n];
    for (&i, &v) in commands.iter().zip(values) {
        out[i] = v;
    }
    out
}

/// The commanded entries of each row of controls.
fn commanded(commands: &[usize], controls: &[Vec<f64>]) -> Rows {
    controls
        .iter()
        .map(|u| commands.iter().map(|&i| u[i]).collect())
        .collect()
}

/// The commanded rows of each step's gains.
fn commanded_gains(commands: &[usize], gains: Gains) -> Gains {
    if commands.len() == gains.first().map_or(0, |k| k.len()) {
        return gains;
    }
    gains
        .into_iter()
        .map(|k| commands.iter().map(|&i| k[i].clone()).collect())
        .collect()
}

/// Eq. (6) for every sample of one trial: `(X^R_t, U^R_t)` from the centres `X^L_t + X^λ_t`,
/// `U^L_t + U^λ_t`; the final state, which has no control, is its centre exactly.
/// `h` is the task's step, which places a moving target.
pub fn reconstruct_trial(rec: &Reconstruction, s: &mut TrialState, h: f64) {
    let plus = |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(a, b)| a + b).collect() };
    let last = s.xr.len() - 1;
    for t in 0..s.ur.len() {
        let cx = plus(&s.xl[t], &s.lx[t]);
        let cu = plus(&s.ul[t], &s.lu[t]);
        let (x, u) = rec.solve(&s.trial.goal_at(h, t), &cx, &cu);
        s.xr[t] = x;
        s.ur[t] = u;
    }
    s.xr[last] = plus(&s.xl[last], &s.lx[last]);
}

/// Rows of states or controls.
type Rows = Vec<Vec<f64>>;

/// One trial's result of step (4).
struct Solved {
    xl: Rows,
    ul: Rows,
    q: Rows,
    physics: Option<Physics>,
    gains: Gains,
    cost: f64,
    converged: bool,
    iterations: usize,
    /// The task Hessian at `X^L` was not positive definite.
    fell_back: bool,
    /// Row `∂u₀/∂q` summed over the steps: of problem (4)'s gains, and of the task's (if any).
    admm_q0: Vec<f64>,
    task_q0: Option<Vec<f64>>,
}

/// `Σ_t K_t[0][..n]`.
fn sum_q0(g: &Gains, n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n];
    for k in g {
        for (o, v) in out.iter_mut().zip(&k[0][..n]) {
            *o += v;
        }
    }
    out
}

/// What [`gain_targets`] returns: the gains, whether they came from the fallback, and
/// `Σ_t ∂u₀/∂q` of problem (4)'s gains and of the task's (if its Hessian is positive definite).
pub type GainChoice = (Gains, bool, Vec<f64>, Option<Vec<f64>>);

/// The gains the regression (5) is taught for one solved trajectory problem `p` (eq. 4) of
/// state `s`, with the figures of [`IterationRecord`]: the rows of the policy's commands.
pub fn gain_targets(
    task: &Task,
    s: &TrialState,
    p: &Problem<'_, crate::model::TaskModel>,
    sol: &crate::trajopt::Solution,
    opts: &AdmmOptions,
) -> anyhow::Result<GainChoice> {
    let n = task.model.dof();
    let commands = crate::policy::command_indices(task);
    // Problem (4)'s own Hessian can be indefinite too where a torque presses on its limit (the
    // swimmer's optima do, decision 020): its gains are then the trajectory's previous ones.
    let (admm, admm_failed) = match feedback_gains(p, sol) {
        Ok(g) => (commanded_gains(&commands, g), false),
        Err(_) => (s.gains.clone(), true),
    };
    let plain = task.problem(&s.trial);
    let task_gains = feedback_gains(&plain, sol)
        .ok()
        .map(|g| commanded_gains(&commands, g));
    let (admm_q0, task_q0) = (sum_q0(&admm, n), task_gains.as_ref().map(|g| sum_q0(g, n)));
    let (gains, fell_back) = match (opts.gains, task_gains) {
        (GainTargets::AdmmProblem, _) => (admm, admm_failed),
        (GainTargets::Task, Some(g)) => (g, false),
        (GainTargets::Task, None) => {
            let g = match opts.gain_fallback {
                GainFallback::Previous => s.gains.clone(),
                GainFallback::AdmmProblem => admm,
                GainFallback::Shifted => shifted_gains(task, s, sol, p)
                    .map(|g| commanded_gains(&commands, g))
                    .unwrap_or(admm),
            };
            (g, true)
        }
    };
    Ok((gains, fell_back, admm_q0, task_q0))
}

/// The task-cost gains at `sol` with the Hessian shifted by the smallest `τ·(ADMM terms'
/// curvature)` in 1e-8, 1e-7, … up to the ρ of `p` that makes it positive definite. The ADMM
/// terms are centred on the solution itself, so they add curvature and nothing else.
fn shifted_gains(
    task: &Task,
    s: &TrialState,
    sol: &crate::trajopt::Solution,
    p: &Problem<'_, crate::model::TaskModel>,
) -> Option<Gains> {
    let ad = p.admm.as_ref()?;
    let mut tau = 1e-8;
    while tau < ad.rho {
        let mut shifted = task.problem(&s.trial);
        shifted.admm = Some(AdmmTerms {
            rho: tau,
            x_weight: ad.x_weight.clone(),
            u_weight: ad.u_weight.clone(),
            x_ref: sol.states.clone(),
            u_ref: sol.controls.clone(),
        });
        if let Ok(g) = feedback_gains(&shifted, sol) {
            return Some(g);
        }
        tau *= 10.0;
    }
    None
}

/// The dataset of the regression (5): inputs `X^R`, targets `U^R`, the gains of `X^L`, in
/// units of `norm` and of the state deviations `state_std`, both fixed over the run (the
/// initial trajectories'), so that the loss's weighting does not drift as `X^R` moves. Under
/// the task's gravity compensation the targets are less `g` and `∂g/∂q`
/// ([`crate::train::subtract_feedforward`]): the network is the policy's part after `g(q)`.
pub fn regression_dataset(
    task: &Task,
    states: &[TrialState],
    fmap: &msgs::policy::FeatureMap,
    norm: &msgs::policy::Normalization,
    state_std: &[f64],
) -> Dataset {
    Dataset::build_with_state_std(&network_samples(task, states), fmap, norm, state_std)
}

/// [`reconstruction_samples`] less the task's feedforward: what the network fits.
fn network_samples(task: &Task, states: &[TrialState]) -> Vec<RawSample> {
    let mut raw = reconstruction_samples(states, task.h);
    let commands = crate::policy::command_indices(task);
    crate::train::subtract_feedforward(task, &commands, &mut raw);
    raw
}

/// `√(Σ ‖W_x(X^L − X^R)‖² + ‖W_u(U^L − U^R)‖²)` over the trials: the primal residual in the
/// weights of (4) ([`admm_weights`]).
pub fn primal_residual(states: &[TrialState], x_weight: &[f64], u_weight: &[f64]) -> f64 {
    states
        .iter()
        .map(|s| weighted_sq(&s.xl, &s.xr, x_weight) + weighted_sq(&s.ul, &s.ur, u_weight))
        .sum::<f64>()
        .sqrt()
}

/// `ρ` after an iteration with primal and dual residuals `r`, `s`.
pub fn next_rho(opts: &AdmmOptions, rho: f64, r: f64, s: f64) -> f64 {
    let tau = opts.rho_factor;
    match opts.rho_schedule {
        RhoSchedule::Fixed => rho,
        RhoSchedule::Increasing => (rho * tau).min(opts.rho_max),
        RhoSchedule::Balanced if r > opts.balance_mu * s => (rho * tau).min(opts.rho_max),
        RhoSchedule::Balanced if s > opts.balance_mu * r => rho / tau,
        RhoSchedule::Balanced => rho,
    }
}

/// Rescales the scaled duals for a change of ρ from `old` to `new`: the multipliers
/// `y = ρλ` stay, so `λ ← λ·old/new` (Boyd et al. 2011, §3.4.1).
pub fn rescale_duals(s: &mut TrialState, old: f64, new: f64) {
    let f = old / new;
    for row in s.lx.iter_mut().chain(s.lu.iter_mut()) {
        row.iter_mut().for_each(|x| *x *= f);
    }
}

/// Samples from the trials' states: inputs `X^R`, targets `U^R`, gains of `X^L`; `h` places a
/// moving target.
fn reconstruction_samples(states: &[TrialState], h: f64) -> Vec<RawSample> {
    let mut out = Vec::with_capacity(states.iter().map(|s| s.ur.len()).sum());
    for s in states {
        let n = s.trial.q0.len();
        for t in 0..s.ur.len() {
            out.push(RawSample {
                q: s.xr[t][..n].to_vec(),
                v: s.xr[t][n..].to_vec(),
                target: s.trial.target_at(h, t),
                target_velocity: s.trial.target_velocity,
                u: s.ur[t].clone(),
                gain: s.gains[t].iter().flatten().copied().collect(),
            });
        }
    }
    out
}

/// `Σ ‖(a − b)/scale‖²` over rows.
fn norm2(a: &[Vec<f64>], b: &[Vec<f64>], scale: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            x.iter()
                .zip(y)
                .zip(scale)
                .map(|((p, q), s)| ((p - q) / s).powi(2))
                .sum::<f64>()
        })
        .sum()
}

/// `Σ ‖a/scale‖²` over rows.
fn sq_norm(a: &[Vec<f64>], scale: &[f64]) -> f64 {
    a.iter()
        .map(|x| {
            x.iter()
                .zip(scale)
                .map(|(p, s)| (p / s).powi(2))
                .sum::<f64>()
        })
        .sum()
}

/// `Σ ‖(a − b)·w‖²` over rows.
fn weighted_sq(a: &[Vec<f64>], b: &[Vec<f64>], w: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            x.iter()
                .zip(y)
                .zip(w)
                .map(|((p, q), w)| ((p - q) * w).powi(2))
                .sum::<f64>()
        })
        .sum()
}

/// What [`train_admm_observed`] shows its observer.
pub enum Progress<'a> {
    /// The first regression, on the plain optima: the Regression+Gains policy.
    FirstFit(&'a Policy),
    /// An iteration, and the network after its regression (5).
    Iteration(&'a IterationRecord, &'a Policy),
}

/// Trains a policy by ADMM. `progress` is called after every iteration.
pub fn train_admm(
    task: &Task,
    opts: &AdmmOptions,
    mut progress: impl FnMut(&IterationRecord),
) -> anyhow::Result<(Policy, AdmmReport)> {
    train_admm_observed(task, opts, |p| {
        if let Progress::Iteration(r, _) = p {
            progress(r)
        }
    })
}

/// [`train_admm`], showing `observe` every network on the way.
pub fn train_admm_observed(
    task: &Task,
    opts: &AdmmOptions,
    mut observe: impl FnMut(Progress<'_>),
) -> anyhow::Result<(Policy, AdmmReport)> {
    crate::train::check_network_options(opts.trials, &opts.hidden, opts.alpha)?;
    anyhow::ensure!(
        opts.kappa.is_finite() && opts.kappa > 0.0,
        "κ must be positive and finite"
    );
    anyhow::ensure!(
        opts.control_scale.is_finite() && opts.control_scale >= 0.0,
        "the control scale must be finite and ≥ 0"
    );
    anyhow::ensure!(
        opts.rho.is_finite() && opts.rho > 0.0,
        "ρ must be positive and finite"
    );
    anyhow::ensure!(
        opts.rho_factor.is_finite() && opts.rho_factor >= 1.0,
        "the ρ factor must be finite and ≥ 1"
    );
    anyhow::ensure!(
        opts.rho_max.is_finite() && opts.rho_max >= opts.rho,
        "ρ_max must be finite and ≥ ρ"
    );
    anyhow::ensure!(
        opts.balance_mu.is_finite() && opts.balance_mu >= 1.0,
        "μ of residual balancing must be finite and ≥ 1"
    );
    crate::policy::task_gravity_model(task)?;
    let start = Instant::now();
    let n = task.model.dof();
    let commands = crate::policy::command_indices(task);
    let m = commands.len();
    let trials = task.sample_training_trials(opts.seed, opts.trials);
    // Line 2: X^R, U^R from plain trajectory optimization.
    let t0 = Instant::now();
    let solved = solve_trials(task, &trials, opts.seed)?;
    let initial_trajectory_seconds = t0.elapsed().as_secs_f64();
    let mut states: Vec<TrialState> = solved
        .trials
        .iter()
        .zip(solved.solved)
        .map(|(trial, (s, g))| TrialState {
            trial: trial.clone(),
            xr: s.states.clone(),
            ur: commanded(&commands, &s.controls),
            lx: vec![vec![0.0; 2 * n]; task.horizon + 1],
            lu: vec![vec![0.0; m]; task.horizon],
            xl: s.states,
            ul: commanded(&commands, &s.controls),
            gains: commanded_gains(&commands, g),
            q: s.q,
            cost: s.cost,
            physics: s.physics,
        })
        .collect();
    // Trials that failed (at most `Task::max_failed_fraction`) are left out of the whole run.
    let kept = states.len();
    let fmap = feature_map(task);
    // Every scale of the run comes from the initial trajectories and stays. The weights of (4)
    // are in the controls' own spread, the network's normalization in its targets' (the two
    // differ only where the policy compensates gravity).
    let su = fit_normalization(&reconstruction_samples(&states, task.h), &fmap).output_std;
    let raw = network_samples(task, &states);
    let norm = fit_normalization(&raw, &fmap);
    let sx = state_std(&raw);
    let arch = Architecture::new(fmap.width(), &opts.hidden, m);
    let mut params = arch.initial_parameters(opts.seed);
    let fit_with = |params: &mut Vec<f64>, states: &[TrialState], iterations: usize| {
        let data = regression_dataset(task, states, &fmap, &norm, &sx);
        let fo = FitOptions {
            alpha: opts.alpha,
            lbfgs: LbfgsOptions {
                max_iterations: iterations,
                ..LbfgsOptions::default()
            },
        };
        fit(&arch, params, &data, &fo)
    };
    let provenance = |records: &[IterationRecord]| msgs::policy::Provenance {
        method: "admm".into(),
        hyperparameters: serde_json::json!({
            "alpha": opts.alpha, "rho": opts.rho, "kappa": opts.kappa, "control_scale": opts.control_scale,
            "hidden": opts.hidden, "iterations": opts.iterations,
            "tolerance": opts.tolerance, "h": task.h, "horizon": task.horizon, "weights": task.weights,
            "first_fit_iterations": opts.first_fit_iterations, "fit_iterations": opts.fit_iterations,
            "gains": opts.gains, "gain_fallback": opts.gain_fallback,
            "rho_schedule": opts.rho_schedule, "rho_factor": opts.rho_factor,
            "rho_max": opts.rho_max, "balance_mu": opts.balance_mu,
            "validation_trials": opts.validation_trials,
        }),
        trials: opts.trials,
        samples: kept * task.horizon,
        seed: opts.seed,
        results: serde_json::json!({ "iterations": records }),
    };
    // The first regression: this is Regression+Gains.
    let t0 = Instant::now();
    fit_with(&mut params, &states, opts.first_fit_iterations);
    let first_regression_seconds = t0.elapsed().as_secs_f64();
    let first = build_policy(task, &arch, &params, norm.clone(), provenance(&[]))?;
    let validation = crate::eval::validation_trials(task, opts.seed, opts.validation_trials);
    let validate = |policy: &Policy| crate::eval::validation_cost(task, policy, &validation);
    let first_fit_validation_cost = validate(&first)?;
    // The best network so far by validation cost: (cost, iteration, parameters).
    let mut best = first_fit_validation_cost.map(|c| (c, 0, params.clone()));
    observe(Progress::FirstFit(&first));
    let mut records = Vec::new();
    let mut converged = false;
    let (x_weight, u_weight) = admm_weights(&sx, &su, opts.control_scale);
    let mut rho = opts.rho;
    for iteration in 1..=opts.iterations {
        // Line 4, eq. (4): the trajectory problems, warm-started.
        let t0 = Instant::now();
        let updated: Vec<anyhow::Result<Solved>> = states
            .par_iter()
            .map(|s| {
                let p = trajectory_problem(task, s, rho, &x_weight, &u_weight);
                let sol = solve(&p, Some(&s.q[1..]), &SolverOptions::default())?;
                let (gains, fell_back, admm_q0, task_q0) = gain_targets(task, s, &p, &sol, opts)?;
                Ok(Solved {
                    ul: commanded(&commands, &sol.controls),
                    xl: sol.states,
                    q: sol.q,
                    physics: sol.physics,
                    gains,
                    cost: sol.cost,
                    converged: sol.converged,
                    iterations: sol.iterations,
                    fell_back,
                    admm_q0,
                    task_q0,
                })
            })
            .collect();
        let (mut change_num, mut change_den) = (0.0, 0.0);
        let (mut unconverged, mut worst_cost_increase) = (0, f64::NEG_INFINITY);
        let mut solver_iterations = 0;
        let mut gain_fallbacks = 0;
        let (mut admm_q0, mut task_q0, mut task_count) = (vec![0.0; n], vec![0.0; n], 0);
        for (s, r) in states.iter_mut().zip(updated) {
            let r = r?;
            unconverged += usize::from(!r.converged);
            solver_iterations += r.iterations;
            gain_fallbacks += usize::from(r.fell_back);
            worst_cost_increase = worst_cost_increase.max(r.cost - s.cost);
            change_num += norm2(&r.xl, &s.xl, &sx) + norm2(&r.ul, &s.ul, &su);
            change_den += sq_norm(&r.xl, &sx) + sq_norm(&r.ul, &su);
            for i in 0..n {
                admm_q0[i] += r.admm_q0[i];
            }
            if let Some(t) = &r.task_q0 {
                task_count += 1;
                for i in 0..n {
                    task_q0[i] += t[i];
                }
            }
            s.xl = r.xl;
            s.ul = r.ul;
            s.q = r.q;
            s.physics = r.physics;
            s.gains = r.gains;
            s.cost = r.cost;
        }
        let samples = (states.len() * task.horizon) as f64;
        let taught_gain_q0: Vec<f64> = states
            .iter()
            .map(|s| sum_q0(&s.gains, n))
            .fold(vec![0.0; n], |a, b| {
                a.iter().zip(&b).map(|(x, y)| x + y).collect()
            })
            .iter()
            .map(|x| x / samples)
            .collect();
        admm_q0.iter_mut().for_each(|x| *x /= samples);
        task_q0
            .iter_mut()
            .for_each(|x| *x /= (task_count.max(1) * task.horizon) as f64);
        let trajectory_seconds = t0.elapsed().as_secs_f64();
        // Line 5, eq. (5): the regression on X^R, U^R, warm-started.
        let t0 = Instant::now();
        fit_with(&mut params, &states, opts.fit_iterations);
        let regression_seconds = t0.elapsed().as_secs_f64();
        let policy = build_policy(task, &arch, &params, norm.clone(), provenance(&records))?;
        let validation_cost = validate(&policy)?;
        if let (Some(c), Some(b)) = (validation_cost, best.as_mut()) {
            if c < b.0 {
                *b = (c, iteration, params.clone());
            }
        }
        // Line 6, eq. (6): per-sample reconstruction.
        let t0 = Instant::now();
        let previous_r: Vec<(Rows, Rows)> = states
            .iter()
            .map(|s| (s.xr.clone(), s.ur.clone()))
            .collect();
        let rec = Reconstruction {
            policy: &policy,
            rho,
            kappa: opts.kappa,
            control_scale: opts.control_scale,
            sx: &sx,
            su: &su,
        };
        states
            .par_iter_mut()
            .for_each(|s| reconstruct_trial(&rec, s, task.h));
        let reconstruction_seconds = t0.elapsed().as_secs_f64();
        let (mut rchange_num, mut rchange_den, mut dual) = (0.0, 0.0, 0.0);
        for (s, (xr, ur)) in states.iter().zip(&previous_r) {
            rchange_num += norm2(&s.xr, xr, &sx) + norm2(&s.ur, ur, &su);
            rchange_den += sq_norm(xr, &sx) + sq_norm(ur, &su);
            dual += weighted_sq(&s.xr, xr, &x_weight) + weighted_sq(&s.ur, ur, &u_weight);
        }
        let dual_residual = rho * dual.sqrt();
        let primal_residual = primal_residual(&states, &x_weight, &u_weight);
        // Line 7, eq. (7): the dual update, and the figures of this iteration.
        let mut reconstruction_cost = 0.0;
        let mut ev = policy.evaluator();
        let mut pi = vec![0.0; m];
        for s in states.iter_mut() {
            for t in 0..task.horizon {
                let goal = s.trial.goal_at(task.h, t);
                ev.set_target_velocity(goal.velocity);
                ev.control(&s.xl[t][..n], &s.xl[t][n..], &goal.position, &mut pi)?;
                ev.clamp(&mut pi);
                reconstruction_cost += (0..m)
                    .map(|i| 0.5 * ((pi[i] - s.ul[t][i]) / su[i]).powi(2))
                    .sum::<f64>();
            }
            dual_update(&mut s.lx, &s.xl, &s.xr);
            dual_update(&mut s.lu, &s.ul, &s.ur);
        }
        let k = states.len() as f64;
        // The larger of the relative changes of (X^L, U^L) and of (X^R, U^R).
        let change = (change_num / change_den.max(1e-300))
            .sqrt()
            .max((rchange_num / rchange_den.max(1e-300)).sqrt());
        let record = IterationRecord {
            iteration,
            task_cost: states.iter().map(|s| s.cost).sum::<f64>() / k,
            reconstruction_cost: reconstruction_cost / k,
            primal_residual,
            dual_residual,
            rho,
            gain_fallbacks,
            taught_gain_q0,
            admm_problem_gain_q0: admm_q0,
            task_gain_q0: task_q0,
            validation_cost,
            unconverged,
            solver_iterations,
            worst_cost_increase,
            change,
            trajectory_seconds,
            regression_seconds,
            reconstruction_seconds,
        };
        tracing::info!(
            iteration,
            task_cost = record.task_cost,
            reconstruction_cost = record.reconstruction_cost,
            primal_residual = record.primal_residual,
            dual_residual = record.dual_residual,
            rho = record.rho,
            change = record.change,
            unconverged = record.unconverged,
            gain_fallbacks = record.gain_fallbacks,
            "ADMM iteration"
        );
        observe(Progress::Iteration(&record, &policy));
        records.push(record);
        if change < opts.tolerance {
            converged = true;
            break;
        }
        // ρ for the next iteration; the scaled duals follow it.
        let new_rho = next_rho(opts, rho, primal_residual, dual_residual);
        if new_rho != rho {
            for s in states.iter_mut() {
                rescale_duals(s, rho, new_rho);
            }
            rho = new_rho;
        }
    }
    let chosen_iteration = best.as_ref().map(|b| b.1);
    if let Some((_, _, p)) = best {
        params = p;
    }
    let policy = build_policy(task, &arch, &params, norm, provenance(&records))?;
    Ok((
        policy,
        AdmmReport {
            initial_trajectory_seconds,
            first_regression_seconds,
            iterations: records,
            converged,
            chosen_iteration,
            first_fit_validation_cost,
            total_seconds: start.elapsed().as_secs_f64(),
        },
    ))
}
