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
//! 4. (7) `X^λ += X^L − X^R`, `U^λ += U^L − U^R`.
//!
//! All norms are in normalized units, each state coordinate and control divided by its standard
//! deviation over the initial trajectories: the same units the regression loss uses, so that ρ is
//! dimensionless and one ρ serves (4) and (6).

use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use msgs::policy::Policy;

use crate::model::Model;
use crate::policy::{build_policy, feature_map};
use crate::regression::{
    fit, fit_normalization, Architecture, Dataset, FitOptions, LbfgsOptions, RawSample,
};
use crate::task::{Task, Trial, H, T};
use crate::train::solve_trials;
use crate::trajopt::{feedback_gains, solve, AdmmTerms, Gains, Problem, SolverOptions};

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
    /// `‖X^L − X^R‖ + ‖U^L − U^R‖` (normalized units, over all samples).
    pub primal_residual: f64,
    /// Trajectory solves of this iteration that hit the iteration cap.
    pub unconverged: usize,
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
    pub total_seconds: f64,
}

/// Per-trial ADMM state.
#[derive(Debug, Clone)]
pub struct TrialState {
    pub trial: Trial,
    /// `X^L` (T+1 × 2n), `U^L` (T × n), gains of `X^L`, and the positions for warm starts.
    pub xl: Vec<Vec<f64>>,
    pub ul: Vec<Vec<f64>>,
    pub gains: Gains,
    pub q: Vec<Vec<f64>>,
    pub cost: f64,
    /// `X^R`, `U^R`.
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
/// `κ/2‖(π(x) − u)/σ_u‖² + ρ/2‖(c_x − x)/σ_x‖² + ρ/2‖(c_u − u)/σ_u‖²` over `(x, u)`, where
/// `c_x = X^L + X^λ`, `c_u = U^L + U^λ`. For a fixed `x` the best `u` is
/// `(κ π(x) + ρ c_u)/(κ + ρ)`; the remaining problem in `x` is solved by Levenberg–Marquardt
/// with the network's Jacobian. Returns `(x, u)`.
pub struct Reconstruction<'a> {
    pub policy: &'a Policy,
    pub rho: f64,
    pub kappa: f64,
    pub sx: &'a [f64],
    pub su: &'a [f64],
}

impl Reconstruction<'_> {
    /// The objective of eq. (6) at `(x, u)`.
    pub fn objective(
        &self,
        target: &[f64; 3],
        x: &[f64],
        u: &[f64],
        cx: &[f64],
        cu: &[f64],
    ) -> f64 {
        let n = self.su.len();
        let mut ev = self.policy.evaluator();
        let mut pi = vec![0.0; n];
        if ev.control(&x[..n], &x[n..], target, &mut pi).is_err() {
            return f64::INFINITY;
        }
        let mut f = 0.0;
        for i in 0..n {
            f += 0.5 * self.kappa * ((pi[i] - u[i]) / self.su[i]).powi(2)
                + 0.5 * self.rho * ((cu[i] - u[i]) / self.su[i]).powi(2);
        }
        for k in 0..2 * n {
            f += 0.5 * self.rho * ((cx[k] - x[k]) / self.sx[k]).powi(2);
        }
        f
    }

    /// Minimizes eq. (6) from `x = c_x`.
    pub fn solve(&self, target: &[f64; 3], cx: &[f64], cu: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = self.su.len();
        let d = 2 * n;
        let rho = self.rho;
        let kappa = self.kappa;
        let k = (kappa * rho / (kappa + rho)).sqrt();
        let sr = rho.sqrt();
        let mut ev = self.policy.evaluator();
        let mut pi = vec![0.0; n];
        let mut jac = vec![0.0; n * d];
        // Reduced objective ψ(x) = ½‖k(π(x) − c_u)/σ_u‖² + ½‖√ρ (x − c_x)/σ_x‖², k² = κρ/(κ+ρ).
        let psi = |ev: &mut msgs::policy::Evaluator<&msgs::policy::Policy>,
                   x: &[f64],
                   pi: &mut [f64]|
         -> f64 {
            if ev.control(&x[..n], &x[n..], target, pi).is_err() {
                return f64::INFINITY;
            }
            let a: f64 = (0..n)
                .map(|i| (k * (pi[i] - cu[i]) / self.su[i]).powi(2))
                .sum();
            let b: f64 = (0..d)
                .map(|j| (sr * (x[j] - cx[j]) / self.sx[j]).powi(2))
                .sum();
            0.5 * (a + b)
        };
        let mut x = cx.to_vec();
        let mut f = psi(&mut ev, &x, &mut pi);
        let mut mu = 1e-6;
        // Gauss–Newton converges only linearly where π cannot reach the centre (a large
        // residual at the minimum): samples far from what the network fits took several hundred
        // iterations to become stationary (30, the first cap, left gradients of 0.1; see the
        // eq. 6 test in tests/admm.rs; 1000 left one sample at 3.9e-4 once the trajectory
        // optima moved by 1e-11). The loop ends as soon as the decrease stalls.
        for _ in 0..20000 {
            if ev
                .control_and_jacobian(&x[..n], &x[n..], target, &mut pi, &mut jac)
                .is_err()
            {
                break;
            }
            // Normal equations of the two residual blocks, in x's own units.
            let mut a = nalgebra::DMatrix::<f64>::zeros(d, d);
            let mut g = nalgebra::DVector::<f64>::zeros(d);
            for i in 0..n {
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
                    let small = f - fnew <= 1e-14 * f.max(1e-300);
                    x = xn;
                    f = fnew;
                    mu = (mu / 10.0).max(1e-12);
                    accepted = !small;
                    break;
                }
                mu *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        if ev.control(&x[..n], &x[n..], target, &mut pi).is_err() {
            return (cx.to_vec(), cu.to_vec());
        }
        let u = (0..n)
            .map(|i| (kappa * pi[i] + rho * cu[i]) / (kappa + rho))
            .collect();
        (x, u)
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
/// `ρ/2‖W_x(x_t − X^R_t + X^λ_t)‖² + ρ/2‖W_u(u_t − U^R_t + U^λ_t)‖²`.
pub fn trajectory_problem<'a>(
    task: &'a Task,
    s: &TrialState,
    rho: f64,
    x_weight: &[f64],
    u_weight: &[f64],
) -> Problem<'a, crate::model::Chain> {
    let minus = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Rows {
        a.iter()
            .zip(b)
            .map(|(a, b)| a.iter().zip(b).map(|(p, q)| p - q).collect())
            .collect()
    };
    let mut p = Problem::for_trial(&task.model, &s.trial, task.weights, H, T);
    p.admm = Some(AdmmTerms {
        rho,
        x_weight: x_weight.to_vec(),
        u_weight: u_weight.to_vec(),
        x_ref: minus(&s.xr, &s.lx),
        u_ref: minus(&s.ur, &s.lu),
    });
    p
}

/// Eq. (6) for every sample of one trial: `(X^R_t, U^R_t)` from the centres `X^L_t + X^λ_t`,
/// `U^L_t + U^λ_t`; the final state, which has no control, is its centre exactly.
pub fn reconstruct_trial(rec: &Reconstruction, s: &mut TrialState) {
    let plus = |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(a, b)| a + b).collect() };
    let last = s.xr.len() - 1;
    for t in 0..s.ur.len() {
        let cx = plus(&s.xl[t], &s.lx[t]);
        let cu = plus(&s.ul[t], &s.lu[t]);
        let (x, u) = rec.solve(&s.trial.target, &cx, &cu);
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
    gains: Gains,
    cost: f64,
    converged: bool,
}

/// Samples from the trials' states: inputs `X^R`, targets `U^R`, gains of `X^L`.
fn reconstruction_samples(states: &[TrialState]) -> Vec<RawSample> {
    let mut out = Vec::with_capacity(states.len() * T);
    for s in states {
        let n = s.trial.q0.len();
        for t in 0..s.ur.len() {
            out.push(RawSample {
                q: s.xr[t][..n].to_vec(),
                v: s.xr[t][n..].to_vec(),
                target: s.trial.target,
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

/// Trains a policy by ADMM. `progress` is called after every iteration.
pub fn train_admm(
    task: &Task,
    opts: &AdmmOptions,
    mut progress: impl FnMut(&IterationRecord),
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
    let start = Instant::now();
    let n = task.model.dof();
    let trials = task.sample_trials(opts.seed, opts.trials);
    // Line 2: X^R, U^R from plain trajectory optimization.
    let t0 = Instant::now();
    let solved = solve_trials(task, &trials)?;
    let initial_trajectory_seconds = t0.elapsed().as_secs_f64();
    let mut states: Vec<TrialState> = trials
        .iter()
        .zip(solved)
        .map(|(trial, (s, g))| TrialState {
            trial: trial.clone(),
            xr: s.states.clone(),
            ur: s.controls.clone(),
            lx: vec![vec![0.0; 2 * n]; T + 1],
            lu: vec![vec![0.0; n]; T],
            xl: s.states,
            ul: s.controls,
            gains: g,
            q: s.q,
            cost: s.cost,
        })
        .collect();
    let fmap = feature_map(task);
    let raw = reconstruction_samples(&states);
    let norm = fit_normalization(&raw, &fmap);
    let sx = Dataset::build(&raw, &fmap, &norm).state_std;
    let su = norm.output_std.clone();
    let arch = Architecture::new(fmap.width(), &opts.hidden, n);
    let mut params = arch.initial_parameters(opts.seed);
    let fit_with = |params: &mut Vec<f64>, states: &[TrialState], iterations: usize| {
        let data = Dataset::build(&reconstruction_samples(states), &fmap, &norm);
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
            "tolerance": opts.tolerance, "h": H, "horizon": T, "weights": task.weights,
        }),
        trials: opts.trials,
        samples: opts.trials * T,
        seed: opts.seed,
        results: serde_json::json!({ "iterations": records }),
    };
    // The first regression: this is Regression+Gains.
    let t0 = Instant::now();
    fit_with(&mut params, &states, opts.first_fit_iterations);
    let first_regression_seconds = t0.elapsed().as_secs_f64();
    let mut records = Vec::new();
    let mut converged = false;
    let (x_weight, u_weight) = admm_weights(&sx, &su, opts.control_scale);
    for iteration in 1..=opts.iterations {
        // Line 4, eq. (4): the trajectory problems, warm-started.
        let t0 = Instant::now();
        let updated: Vec<anyhow::Result<Solved>> = states
            .par_iter()
            .map(|s| {
                let p = trajectory_problem(task, s, opts.rho, &x_weight, &u_weight);
                let sol = solve(&p, Some(&s.q[1..]), &SolverOptions::default())?;
                // The gains of problem (4) itself, ADMM terms included (`U_X^L` of the paper).
                // Gains of the task cost alone at X^L were tried: the arm policy came out worse
                // (expected cost 0.073 against 0.062).
                let g = feedback_gains(&p, &sol)?;
                Ok(Solved {
                    xl: sol.states,
                    ul: sol.controls,
                    q: sol.q,
                    gains: g,
                    cost: sol.cost,
                    converged: sol.converged,
                })
            })
            .collect();
        let (mut change_num, mut change_den) = (0.0, 0.0);
        let (mut unconverged, mut worst_cost_increase) = (0, f64::NEG_INFINITY);
        for (s, r) in states.iter_mut().zip(updated) {
            let Solved {
                xl,
                ul,
                q,
                gains: g,
                cost,
                converged,
            } = r?;
            unconverged += usize::from(!converged);
            worst_cost_increase = worst_cost_increase.max(cost - s.cost);
            change_num += norm2(&xl, &s.xl, &sx) + norm2(&ul, &s.ul, &su);
            change_den += sq_norm(&xl, &sx) + sq_norm(&ul, &su);
            s.xl = xl;
            s.ul = ul;
            s.q = q;
            s.gains = g;
            s.cost = cost;
        }
        let trajectory_seconds = t0.elapsed().as_secs_f64();
        // Line 5, eq. (5): the regression on X^R, U^R, warm-started.
        let t0 = Instant::now();
        fit_with(&mut params, &states, opts.fit_iterations);
        let regression_seconds = t0.elapsed().as_secs_f64();
        let policy = build_policy(task, &arch, &params, norm.clone(), provenance(&records))?;
        // Line 6, eq. (6): per-sample reconstruction.
        let t0 = Instant::now();
        let previous_r: Vec<(Rows, Rows)> = states
            .iter()
            .map(|s| (s.xr.clone(), s.ur.clone()))
            .collect();
        let rec = Reconstruction {
            policy: &policy,
            rho: opts.rho,
            kappa: opts.kappa,
            sx: &sx,
            su: &su,
        };
        states
            .par_iter_mut()
            .for_each(|s| reconstruct_trial(&rec, s));
        let reconstruction_seconds = t0.elapsed().as_secs_f64();
        let (mut rchange_num, mut rchange_den) = (0.0, 0.0);
        for (s, (xr, ur)) in states.iter().zip(&previous_r) {
            rchange_num += norm2(&s.xr, xr, &sx) + norm2(&s.ur, ur, &su);
            rchange_den += sq_norm(xr, &sx) + sq_norm(ur, &su);
        }
        // Line 7, eq. (7): the dual update, and the figures of this iteration.
        let mut primal = 0.0;
        let mut reconstruction_cost = 0.0;
        let mut ev = policy.evaluator();
        let mut pi = vec![0.0; n];
        for s in states.iter_mut() {
            primal += norm2(&s.xl, &s.xr, &sx) + norm2(&s.ul, &s.ur, &su);
            for t in 0..T {
                ev.control(&s.xl[t][..n], &s.xl[t][n..], &s.trial.target, &mut pi)?;
                reconstruction_cost += (0..n)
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
            primal_residual: primal.sqrt(),
            unconverged,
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
            change = record.change,
            unconverged = record.unconverged,
            "ADMM iteration"
        );
        progress(&record);
        records.push(record);
        if change < opts.tolerance {
            converged = true;
            break;
        }
    }
    let policy = build_policy(task, &arch, &params, norm, provenance(&records))?;
    Ok((
        policy,
        AdmmReport {
            initial_trajectory_seconds,
            first_regression_seconds,
            iterations: records,
            converged,
            total_seconds: start.elapsed().as_secs_f64(),
        },
    ))
}
