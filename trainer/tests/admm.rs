//! ADMM (Algorithm 1): the dual update is exactly eq. (7), the reconstruction step (6) finds the
//! minimum a brute-force search finds, and on a small problem the primal residual shrinks.
//!
//! The references are written here from the paper's formulas (section III, eqs. 4, 6, 7), not
//! taken from `admm.rs`: eq. (6) as `eq6` below, the terms of eq. (4) as `eq4_terms`, each with
//! `X^L`, `X^R` and `X^λ` kept apart so that a sign or an index slip in the wiring shows. In
//! this implementation every norm is in normalized units (each coordinate divided by its
//! standard deviation σ) and the reconstruction cost is weighted by κ, the weight of R against L
//! in the joint objective (3); the references carry both.

// The references index X^L_t, X^R_t, X^λ_t side by side, as the formulas do.
#![allow(clippy::needless_range_loop)]

use msgs::policy::Policy;
use trainer::admm::{
    admm_weights, dual_update, reconstruct_trial, train_admm, trajectory_problem, AdmmOptions,
    Reconstruction, TrialState,
};
use trainer::task::{Task, TaskKind, H, T};
use trainer::train::{train, Method, TrainOptions};
use trainer::trajopt::{feedback_gains, solve, Problem, SolverOptions};

/// Eq. (6) for one sample, from the paper:
/// `κ/2‖(π(x) − u)/σ_u‖² + ρ/2‖(X^L_t − x + X^λ_t)/σ_x‖² + ρ/2‖(U^L_t − u + U^λ_t)/σ_u‖²`.
struct Eq6<'a> {
    policy: &'a Policy,
    rho: f64,
    kappa: f64,
    sx: &'a [f64],
    su: &'a [f64],
    target: [f64; 3],
    xl: &'a [f64],
    lx: &'a [f64],
    ul: &'a [f64],
    lu: &'a [f64],
}

impl Eq6<'_> {
    fn value(&self, x: &[f64], u: &[f64]) -> f64 {
        let n = u.len();
        let mut pi = vec![0.0; n];
        self.policy
            .evaluator()
            .control(&x[..n], &x[n..], &self.target, &mut pi)
            .unwrap();
        let mut f = 0.0;
        for i in 0..n {
            f += 0.5 * self.kappa * ((pi[i] - u[i]) / self.su[i]).powi(2);
            f += 0.5 * self.rho * ((self.ul[i] - u[i] + self.lu[i]) / self.su[i]).powi(2);
        }
        for k in 0..2 * n {
            f += 0.5 * self.rho * ((self.xl[k] - x[k] + self.lx[k]) / self.sx[k]).powi(2);
        }
        f
    }

    /// The gradient with respect to `(x/σ_x, u/σ_u)`, by central differences.
    fn scaled_gradient(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
        let eps = 1e-5;
        let mut g = Vec::new();
        for k in 0..x.len() + u.len() {
            let (mut xp, mut up, mut xm, mut um) = (x.to_vec(), u.to_vec(), x.to_vec(), u.to_vec());
            if k < x.len() {
                xp[k] += eps * self.sx[k];
                xm[k] -= eps * self.sx[k];
            } else {
                let i = k - x.len();
                up[i] += eps * self.su[i];
                um[i] -= eps * self.su[i];
            }
            g.push((self.value(&xp, &up) - self.value(&xm, &um)) / (2.0 * eps));
        }
        g
    }
}

/// The two ADMM terms of eq. (4), from the paper, summed over a trajectory:
/// `ρ/2 Σ_{t=1..T} ‖(x_t − X^R_t + X^λ_t)/σ_x‖² + ρ/2 Σ_{t=0..T−1} ‖s(u_t − U^R_t + U^λ_t)/σ_u‖²`
/// (the initial state is fixed, so it has no term; `s` is the control scale).
fn eq4_terms(
    s: &TrialState,
    states: &[Vec<f64>],
    controls: &[Vec<f64>],
    rho: f64,
    sx: &[f64],
    su: &[f64],
    control_scale: f64,
) -> f64 {
    let mut f = 0.0;
    for t in 1..states.len() {
        for k in 0..sx.len() {
            f += 0.5 * rho * ((states[t][k] - s.xr[t][k] + s.lx[t][k]) / sx[k]).powi(2);
        }
    }
    for t in 0..controls.len() {
        for i in 0..su.len() {
            f += 0.5
                * rho
                * (control_scale * (controls[t][i] - s.ur[t][i] + s.lu[t][i]) / su[i]).powi(2);
        }
    }
    f
}

/// A two-link trial in the middle of an ADMM run: `X^L, U^L` the plain optimum, and made-up
/// `X^R, U^R` near it and duals `X^λ, U^λ`, all different, so that a swapped or sign-flipped
/// term gives another answer.
fn made_up_state(task: &Task) -> TrialState {
    let trial = task.sample_trials(8, 1).remove(0);
    let p = Problem::for_trial(&task.model, &trial, task.weights, H, T);
    let sol = solve(&p, None, &SolverOptions::default()).unwrap();
    let gains = feedback_gains(&p, &sol).unwrap();
    let wave = |rows: &[Vec<f64>], a: f64, f: f64| -> Vec<Vec<f64>> {
        rows.iter()
            .enumerate()
            .map(|(t, r)| {
                (0..r.len())
                    .map(|k| a * (f * t as f64 + 1.3 * k as f64).sin())
                    .collect()
            })
            .collect()
    };
    let add = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Vec<Vec<f64>> {
        a.iter()
            .zip(b)
            .map(|(a, b)| a.iter().zip(b).map(|(p, q)| p + q).collect())
            .collect()
    };
    let xr = add(&sol.states, &wave(&sol.states, 0.08, 0.21));
    let ur = add(&sol.controls, &wave(&sol.controls, 0.3, 0.17));
    TrialState {
        lx: wave(&sol.states, 0.05, 0.33),
        lu: wave(&sol.controls, 0.2, 0.29),
        xr,
        ur,
        xl: sol.states,
        ul: sol.controls,
        gains,
        q: sol.q,
        cost: sol.cost,
        trial,
    }
}

fn small_policy(task: &Task) -> Policy {
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 2,
        hidden: vec![6],
        alpha: 1.0,
        max_iterations: 50,
    };
    train(task, &opts).unwrap().0
}

#[test]
fn trajectory_step_adds_the_terms_of_eq_4() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let s = made_up_state(&task);
    let (sx, su) = ([0.7, 1.1, 2.3, 1.9], [0.9, 0.4]);
    let (rho, control_scale) = (0.3, 0.6);
    let (xw, uw) = admm_weights(&sx, &su, control_scale);
    let p = trajectory_problem(&task, &s, rho, &xw, &uw);
    let sol = solve(&p, Some(&s.q[1..]), &SolverOptions::default()).unwrap();
    assert!(sol.converged);
    // The solver's objective is the task cost plus exactly the paper's terms, at its optimum…
    let want = eq4_terms(&s, &sol.states, &sol.controls, rho, &sx, &su, control_scale);
    let got = sol.objective - sol.cost;
    println!("eq. (4) terms: solver {got:.12e}, paper {want:.12e}");
    assert!(
        (got - want).abs() < 1e-10 * want,
        "ADMM terms {got} vs eq. (4) {want}"
    );
    // …and the terms pulled the trajectory towards X^R − X^λ: they are smaller than at the
    // plain optimum X^L, and the task cost is higher.
    let at_plain = eq4_terms(&s, &s.xl, &s.ul, rho, &sx, &su, control_scale);
    assert!(want < 0.9 * at_plain, "{want} vs {at_plain} at X^L");
    assert!(sol.cost > s.cost);
}

#[test]
fn reconstruction_step_minimizes_eq_6_at_every_sample() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let policy = small_policy(&task);
    let mut s = made_up_state(&task);
    let before = s.clone();
    let (sx, su) = ([0.7, 1.1, 2.3, 1.9], [0.9, 0.4]);
    let (rho, kappa) = (0.5, 2.0);
    let rec = Reconstruction {
        policy: &policy,
        rho,
        kappa,
        sx: &sx,
        su: &su,
    };
    reconstruct_trial(&rec, &mut s);
    // The duals, X^L and U^L are inputs only.
    assert_eq!(
        (&s.xl, &s.ul, &s.lx, &s.lu),
        (&before.xl, &before.ul, &before.lx, &before.lu)
    );
    let (mut worst, mut start): (f64, f64) = (0.0, 0.0);
    for t in 0..T {
        let eq6 = Eq6 {
            policy: &policy,
            rho,
            kappa,
            sx: &sx,
            su: &su,
            target: s.trial.target,
            xl: &s.xl[t],
            lx: &s.lx[t],
            ul: &s.ul[t],
            lu: &s.lu[t],
        };
        let g = eq6.scaled_gradient(&s.xr[t], &s.ur[t]);
        worst = worst.max(g.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
        // For scale: the gradient at the centre, where the solver starts.
        let cx: Vec<f64> = (0..4).map(|k| s.xl[t][k] + s.lx[t][k]).collect();
        let cu: Vec<f64> = (0..2).map(|i| s.ul[t][i] + s.lu[t][i]).collect();
        let g0 = eq6.scaled_gradient(&cx, &cu);
        start = start.max(g0.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
        // A minimum, not a saddle: small moves in any of a few directions raise it.
        let f = eq6.value(&s.xr[t], &s.ur[t]);
        for d in 0..6 {
            let dir: Vec<f64> = (0..6).map(|k| 1e-3 * ((d * 7 + k) as f64).sin()).collect();
            let x: Vec<f64> = (0..4).map(|k| s.xr[t][k] + dir[k] * sx[k]).collect();
            let u: Vec<f64> = (0..2).map(|i| s.ur[t][i] + dir[4 + i] * su[i]).collect();
            assert!(eq6.value(&x, &u) > f, "t = {t}: not a minimum");
        }
    }
    println!(
        "eq. (6): largest scaled gradient at the reconstruction {worst:.2e}, at the centres \
         {start:.2e}"
    );
    // (With the solver capped at 30 Levenberg–Marquardt iterations, as it first was, sample 14
    // was left at a gradient of 0.11; at 200, of 3.7e-3.)
    assert!(
        start > 0.1,
        "the centres are already near the minimum: {start}"
    );
    assert!(
        worst < 1e-5,
        "eq. (6) is not stationary at the reconstruction: {worst:e}"
    );
    // The final state has no control: the minimum of its state term alone, X^L_T + X^λ_T.
    let want: Vec<f64> = (0..4).map(|k| s.xl[T][k] + s.lx[T][k]).collect();
    assert_eq!(s.xr[T], want);
}

#[test]
fn dual_update_is_eq_7() {
    let mut lambda = vec![vec![0.5, -1.0], vec![2.0, 0.25]];
    let l = vec![vec![1.0, 2.0], vec![3.0, -4.0]];
    let r = vec![vec![0.75, 2.5], vec![-1.0, -4.0]];
    dual_update(&mut lambda, &l, &r);
    // λ + (L − R), element by element.
    assert_eq!(lambda, vec![vec![0.75, -1.5], vec![6.0, 0.25]]);
}

#[test]
fn reconstruction_step_matches_brute_force_minimization() {
    // A one-link arm: x = (q, v) and u are three numbers, so a grid search is exhaustive.
    let task = Task::new(TaskKind::Nlink { links: 1 }).unwrap();
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 2,
        hidden: vec![6],
        alpha: 1.0,
        max_iterations: 50,
    };
    let (policy, _) = train(&task, &opts).unwrap();
    let (sx, su) = ([0.8, 1.7], [8.0]);
    // X^L, X^λ, U^L, U^λ of one sample; the solver is given the centres X^L + X^λ, U^L + U^λ.
    let (xl, lx, ul, lu) = ([0.5, -0.6], [-0.1, -0.3], [0.35], [-0.15]);
    for (rho, kappa) in [(0.2, 1.0), (1.0, 1.0), (0.01, 1e-3)] {
        let rec = Reconstruction {
            policy: &policy,
            rho,
            kappa,
            sx: &sx,
            su: &su,
        };
        let target = [0.3, 0.6, 0.0];
        let cx = [xl[0] + lx[0], xl[1] + lx[1]];
        let cu = [ul[0] + lu[0]];
        let (x, u) = rec.solve(&target, &cx, &cu);
        let eq6 = Eq6 {
            policy: &policy,
            rho,
            kappa,
            sx: &sx,
            su: &su,
            target,
            xl: &xl,
            lx: &lx,
            ul: &ul,
            lu: &lu,
        };
        let objective = |x: &[f64], u: &[f64]| eq6.value(x, u);
        let f = objective(&x, &u);
        // Brute force over x: for each x the best u is found by a 1-D golden-section search
        // (the objective is convex in u), then a fine grid over a wide box around c_x and
        // successively finer grids around the best point.
        let best_u = |xq: &[f64; 2]| -> (f64, f64) {
            let (mut a, mut b) = (cu[0] - 20.0 * su[0], cu[0] + 20.0 * su[0]);
            let g = 0.5 * (5f64.sqrt() - 1.0);
            for _ in 0..50 {
                let (c, d) = (b - g * (b - a), a + g * (b - a));
                if objective(xq, &[c]) < objective(xq, &[d]) {
                    b = d;
                } else {
                    a = c;
                }
            }
            let uq = 0.5 * (a + b);
            (uq, objective(xq, &[uq]))
        };
        let mut best = ([cx[0], cx[1]], cu[0]);
        let mut fbest = f64::INFINITY;
        let mut centre = cx;
        let mut width = [4.0 * sx[0], 4.0 * sx[1]];
        for level in 0..10 {
            let k: i32 = if level == 0 { 50 } else { 10 };
            for i in -k..=k {
                for j in -k..=k {
                    let xq = [
                        centre[0] + width[0] * i as f64 / k as f64,
                        centre[1] + width[1] * j as f64 / k as f64,
                    ];
                    let (uq, fq) = best_u(&xq);
                    if fq < fbest {
                        fbest = fq;
                        best = (xq, uq);
                    }
                }
            }
            centre = best.0;
            width = width.map(|w| w * 2.0 / k as f64);
        }
        println!("ρ = {rho}: solver {f:.12e} at {x:?}, brute force {fbest:.12e} at {best:?}");
        assert!(
            (f - fbest).abs() <= 1e-9 * fbest.abs().max(1e-3),
            "ρ = {rho}: solver {f} vs brute force {fbest}"
        );
        for (a, b) in x.iter().zip(best.0) {
            assert!((a - b).abs() < 1e-5, "ρ = {rho}: x {x:?} vs {best:?}");
        }
        assert!((u[0] - best.1).abs() < 1e-5);
    }
}

#[test]
fn primal_residual_shrinks_over_the_iterations() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = AdmmOptions {
        trials: 4,
        seed: 3,
        hidden: vec![8],
        alpha: 1.0,
        rho: 0.1,
        kappa: 1e-3,
        control_scale: 1.0,
        iterations: 6,
        tolerance: 0.0,
        first_fit_iterations: 150,
        fit_iterations: 60,
    };
    let (policy, report) = train_admm(&task, &opts, |_| {}).unwrap();
    let r: Vec<f64> = report
        .iterations
        .iter()
        .map(|i| i.primal_residual)
        .collect();
    println!("primal residuals {r:?}");
    assert_eq!(r.len(), 6);
    assert!(r[5] < 0.5 * r[0], "primal residual did not shrink: {r:?}");
    assert_eq!(policy.meta().training.method, "admm");
    // Reproducible from the seed, bit for bit.
    let (again, report2) = train_admm(&task, &opts, |_| {}).unwrap();
    let r2: Vec<f64> = report2
        .iterations
        .iter()
        .map(|i| i.primal_residual)
        .collect();
    assert_eq!(r, r2);
    assert_eq!(policy.layers(), again.layers());
}
