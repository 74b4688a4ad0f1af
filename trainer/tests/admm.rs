//! ADMM (Algorithm 1): the dual update is exactly eq. (7), the reconstruction step (6) finds the
//! minimum a brute-force search finds, and on a small problem the primal residual shrinks.
//!
//! The references are written here from the paper's formulas (section III, eqs. 4, 6, 7), not
//! taken from `admm.rs`: eq. (6) as `eq6` below, the terms of eq. (4) as `eq4_terms`, each with
//! `X^L`, `X^R` and `X^λ` kept apart so that a sign or an index slip in the wiring shows. In
//! this implementation every norm is in normalized units (each coordinate divided by its
//! standard deviation σ), the control terms of (4) and (6) both carry the control scale `s`,
//! the policy in (6) is clamped to its limits as in a rollout, and the reconstruction cost is
//! weighted by κ, the weight of R against L in the joint objective (3); the references carry
//! all of these.

// The references index X^L_t, X^R_t, X^λ_t side by side, as the formulas do.
#![allow(clippy::needless_range_loop)]

use msgs::policy::Policy;
use trainer::admm::{
    admm_weights, dual_update, gain_targets, next_rho, primal_residual, reconstruct_trial,
    regression_dataset, rescale_duals, train_admm, trajectory_problem, AdmmOptions, GainTargets,
    Reconstruction, RhoSchedule, TrialState,
};
use trainer::model::Model;
use trainer::policy::command_indices;
use trainer::task::{Task, TaskKind, H, T};
use trainer::train::{train, Method, TrainOptions};
use trainer::trajopt::{feedback_gains, solve, Problem, SolverOptions};

/// Eq. (6) for one sample, from the paper:
/// `κ/2‖(π̄(x) − u)/σ_u‖² + ρ/2‖(X^L_t − x + X^λ_t)/σ_x‖² + ρ/2‖s(U^L_t − u + U^λ_t)/σ_u‖²`,
/// `π̄` the policy clamped to its limits, `s` the control scale of (4).
struct Eq6<'a> {
    policy: &'a Policy,
    rho: f64,
    kappa: f64,
    control_scale: f64,
    sx: &'a [f64],
    su: &'a [f64],
    target: [f64; 3],
    xl: &'a [f64],
    lx: &'a [f64],
    ul: &'a [f64],
    lu: &'a [f64],
}

impl Eq6<'_> {
    /// `x` the state (`2n`), `u` the policy's commands (`m`, fewer on an underactuated task).
    fn value(&self, x: &[f64], u: &[f64]) -> f64 {
        let (n, m) = (x.len() / 2, u.len());
        let mut pi = vec![0.0; m];
        self.policy
            .evaluator()
            .control(&x[..n], &x[n..], &self.target, &mut pi)
            .unwrap();
        let limits = &self.policy.meta().control_limits;
        let mut f = 0.0;
        for i in 0..m {
            let pi = pi[i].clamp(-limits[i], limits[i]);
            let s = self.control_scale;
            f += 0.5 * self.kappa * ((pi - u[i]) / self.su[i]).powi(2);
            f += 0.5 * self.rho * (s * (self.ul[i] - u[i] + self.lu[i]) / self.su[i]).powi(2);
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

/// A trial in the middle of an ADMM run: `X^L, U^L` the plain optimum, and made-up `X^R, U^R`
/// near it and duals `X^λ, U^λ`, all different, so that a swapped or sign-flipped term gives
/// another answer. The controls and gains are the policy's commands (all of a two-link arm's
/// coordinates, the ball's turn and spin).
fn made_up_state(task: &Task) -> TrialState {
    let trial = task.sample_trials(8, 1).remove(0);
    let p = task.problem(&trial);
    let sol = solve(&p, None, &SolverOptions::default()).unwrap();
    assert!(sol.converged);
    let commands = command_indices(task);
    let gains: Vec<Vec<Vec<f64>>> = feedback_gains(&p, &sol)
        .unwrap()
        .into_iter()
        .map(|k| commands.iter().map(|&i| k[i].clone()).collect())
        .collect();
    let controls: Vec<Vec<f64>> = sol
        .controls
        .iter()
        .map(|u| commands.iter().map(|&i| u[i]).collect())
        .collect();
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
    let ur = add(&controls, &wave(&controls, 0.3, 0.17));
    TrialState {
        lx: wave(&sol.states, 0.05, 0.33),
        lu: wave(&controls, 0.2, 0.29),
        xr,
        ur,
        xl: sol.states,
        ul: controls,
        gains,
        q: sol.q,
        cost: sol.cost,
        physics: sol.physics,
        trial,
    }
}

/// The two-link arm's deviations (`σ_x`, `σ_u`) for the tests of one trial.
const NLINK2_SX: [f64; 4] = [0.7, 1.1, 2.3, 1.9];
const NLINK2_SU: [f64; 2] = [0.9, 0.4];

/// Deviations for the ball's 10 state coordinates and 2 commands.
fn ball_deviations() -> (Vec<f64>, Vec<f64>) {
    (
        (0..10).map(|k| 0.3 + 0.13 * k as f64).collect(),
        vec![0.8, 1.3],
    )
}

fn small_policy(task: &Task) -> Policy {
    let opts = TrainOptions {
        method: Method::RegressionGains,
        trials: 3,
        seed: 2,
        hidden: vec![6],
        alpha: 1.0,
        max_iterations: 50,
        closed_loop: Default::default(),
    };
    train(task, &opts).unwrap().0
}

#[test]
fn trajectory_step_adds_the_terms_of_eq_4() {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let s = made_up_state(&task);
    let (sx, su) = (NLINK2_SX, NLINK2_SU);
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
    // Control scale 1, as the defaults.
    reconstruction_minimizes_eq_6(1.0);
}

#[test]
fn reconstruction_step_weighs_controls_by_the_control_scale_of_eq_4() {
    // The control term of (6) carries the same scale as that of (4): one scaled dual, one
    // penalty. (Before, (6) ignored the scale: with s = 0.4 its u was the s = 1 answer, and this
    // reference's gradient at it was far from zero.)
    reconstruction_minimizes_eq_6(0.4);
}

fn reconstruction_minimizes_eq_6(control_scale: f64) {
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    reconstruction_minimizes_eq_6_on(&task, &NLINK2_SX, &NLINK2_SU, control_scale, T / 2);
}

/// Eq. (6) at every sample of a made-up trial of `task`; the gradient is checked at the samples
/// where no command saturates, at least `smooth` of them.
fn reconstruction_minimizes_eq_6_on(
    task: &Task,
    sx: &[f64],
    su: &[f64],
    control_scale: f64,
    smooth: usize,
) {
    // `d` state coordinates, `m` commands.
    let (d, m) = (sx.len(), su.len());
    let policy = small_policy(task);
    let mut s = made_up_state(task);
    // A moving target: each sample's reconstruction is against where the target is then.
    s.trial.target_velocity = [0.05, -0.08, 0.0];
    let before = s.clone();
    let (rho, kappa) = (0.5, 2.0);
    let rec = Reconstruction {
        policy: &policy,
        rho,
        kappa,
        control_scale,
        sx,
        su,
    };
    reconstruct_trial(&rec, &mut s, H);
    // The duals, X^L and U^L are inputs only.
    assert_eq!(
        (&s.xl, &s.ul, &s.lx, &s.lu),
        (&before.xl, &before.ul, &before.lx, &before.lu)
    );
    let (mut worst, mut start): (f64, f64) = (0.0, 0.0);
    let mut saturated = 0;
    for t in 0..T {
        let eq6 = Eq6 {
            policy: &policy,
            rho,
            kappa,
            control_scale,
            sx,
            su,
            target: s.trial.target_at(H, t),
            xl: &s.xl[t],
            lx: &s.lx[t],
            ul: &s.ul[t],
            lu: &s.lu[t],
        };
        // Where the clamp is active the objective has a kink (the minimum may sit on it), and
        // a difference quotient is no gradient: those samples get the minimum check only.
        let mut raw = vec![0.0; m];
        policy
            .evaluator()
            .control(
                &s.xr[t][..d / 2],
                &s.xr[t][d / 2..],
                &s.trial.target_at(H, t),
                &mut raw,
            )
            .unwrap();
        let limits = &policy.meta().control_limits;
        let near_kink = (0..m).any(|i| raw[i].abs() > limits[i] * (1.0 - 1e-3));
        saturated += usize::from(near_kink);
        if !near_kink {
            let g = eq6.scaled_gradient(&s.xr[t], &s.ur[t]);
            worst = worst.max(g.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
        }
        // For scale: the gradient at the centre, where the solver starts.
        let cx: Vec<f64> = (0..d).map(|k| s.xl[t][k] + s.lx[t][k]).collect();
        let cu: Vec<f64> = (0..m).map(|i| s.ul[t][i] + s.lu[t][i]).collect();
        let g0 = eq6.scaled_gradient(&cx, &cu);
        start = start.max(g0.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
        // A minimum, not a saddle: small moves in any of a few directions raise it. On a kink
        // the solver's one-sided Gauss–Newton models can stop short of the minimum along the
        // kink itself (seen once: 1.4e-5 of the objective, control scale 0.4, t = 1), so there
        // the check allows 1e-4 of the objective; off the kinks it is strict.
        let f = eq6.value(&s.xr[t], &s.ur[t]);
        let slack = if near_kink { 1e-4 * f } else { 0.0 };
        for e in 0..6 {
            let dir: Vec<f64> = (0..d + m)
                .map(|k| 1e-3 * ((e * 7 + k) as f64).sin())
                .collect();
            let x: Vec<f64> = (0..d).map(|k| s.xr[t][k] + dir[k] * sx[k]).collect();
            let u: Vec<f64> = (0..m).map(|i| s.ur[t][i] + dir[d + i] * su[i]).collect();
            let moved = eq6.value(&x, &u);
            assert!(moved > f - slack, "t = {t}: not a minimum ({moved} vs {f})");
        }
    }
    println!(
        "eq. (6): largest scaled gradient at the reconstruction {worst:.2e}, at the centres \
         {start:.2e}; {saturated} of {T} samples at a saturated control"
    );
    assert!(
        T - saturated >= smooth,
        "too few smooth samples: {saturated}"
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
    let want: Vec<f64> = (0..d).map(|k| s.xl[T][k] + s.lx[T][k]).collect();
    assert_eq!(s.xr[T], want);
}

#[test]
fn trajectory_step_on_the_ball_penalizes_its_commands_only() {
    // The ball's centre (x, y, z) is unactuated: problem (4)'s control terms are the turn's
    // and the spin's; the centre's generalized forces stay physics residuals, met at the
    // solution. Its objective is then the task cost, the paper's terms over the commands, and
    // the augmented Lagrangian's physics terms `μ‖F_t − s_t‖²` of the unactuated coordinates.
    let task = Task::ball().unwrap();
    let s = made_up_state(&task);
    let commands = command_indices(&task);
    assert_eq!(commands, [3, 4]);
    assert_eq!(s.ul[0].len(), 2);
    let (sx, su) = ball_deviations();
    let (rho, control_scale) = (0.3, 0.6);
    let (xw, uw) = admm_weights(&sx, &su, control_scale);
    let p = trajectory_problem(&task, &s, rho, &xw, &uw);
    let terms = p.admm.as_ref().unwrap();
    assert_eq!(terms.u_weight, [0.0, 0.0, 0.0, uw[0], uw[1]]);
    // The step starts from X^L's multipliers, at the model's weight (decision 031).
    let carried = s.physics.as_ref().expect("X^L's multipliers");
    assert_eq!(p.physics, carried.at_weight(task.model.physics_weight()));
    assert!(p.physics.shift.iter().flatten().any(|&x| x != 0.0));
    let sol = solve(&p, Some(&s.q[1..]), &SolverOptions::default()).unwrap();
    assert!(sol.converged);
    assert!(
        sol.physics_residual < 1e-6,
        "unactuated force {} N left",
        sol.physics_residual
    );
    let physics = sol.physics.as_ref().expect("an underactuated solve");
    let actuated = task.model.actuated();
    let mut penalty = 0.0;
    for (t, u) in sol.controls.iter().enumerate() {
        for i in (0..5).filter(|&i| !actuated[i]) {
            let shift = physics.shift.get(t).map_or(0.0, |r| r[i]);
            penalty += physics.weight * (u[i] - shift).powi(2);
        }
    }
    let commanded: Vec<Vec<f64>> = sol
        .controls
        .iter()
        .map(|u| commands.iter().map(|&i| u[i]).collect())
        .collect();
    let want = eq4_terms(&s, &sol.states, &commanded, rho, &sx, &su, control_scale);
    let got = sol.objective - sol.cost - penalty;
    println!("eq. (4) terms on the ball: solver {got:.12e}, paper {want:.12e}");
    assert!(
        (got - want).abs() < 1e-9 * want,
        "ADMM terms {got} vs eq. (4) {want}"
    );
    // The terms pulled the trajectory towards X^R − X^λ, though the contact holds the height
    // and ties the velocities to the rolling, so less than on the free arm: measured 2.56
    // against 2.67 at X^L.
    let at_plain = eq4_terms(&s, &s.xl, &s.ul, rho, &sx, &su, control_scale);
    assert!(want < 0.99 * at_plain, "{want} vs {at_plain} at X^L");
    assert!(sol.cost > s.cost);
    // The gains taught are the commands' rows of the gains at the solution: those of problem
    // (4) here (the task cost's Hessian alone is not positive definite at a solution pulled
    // this far, ρ = 0.3, towards made-up references).
    let opts = AdmmOptions {
        gains: GainTargets::AdmmProblem,
        ..AdmmOptions::default()
    };
    let (taught, _, _, _) = gain_targets(&task, &s, &p, &sol, &opts).unwrap();
    let full = feedback_gains(&p, &sol).unwrap();
    assert_eq!(taught.len(), T);
    for (k, f) in taught.iter().zip(&full) {
        assert_eq!(k.len(), 2);
        assert_eq!(k[0], f[3]);
        assert_eq!(k[1], f[4]);
    }
}

#[test]
fn reconstruction_on_the_ball_minimizes_eq_6_over_its_commands() {
    // Two commands against ten state coordinates: (6)'s control terms are the policy's outputs.
    // The ball's torques are small (the turn's limit 0.1 N·m), and this small policy saturates
    // one at 66 of the 100 samples: the gradient is checked at the other 34.
    let (sx, su) = ball_deviations();
    reconstruction_minimizes_eq_6_on(&Task::ball().unwrap(), &sx, &su, 0.7, T / 4);
}

/// A short ADMM run end to end on an underactuated task: three trials, a 6-unit network and
/// `iterations` iterations (no stopping rule, no validation).
fn short_run(seed: u64, iterations: usize) -> AdmmOptions {
    AdmmOptions {
        trials: 3,
        seed,
        hidden: vec![6],
        iterations,
        tolerance: 0.0,
        first_fit_iterations: 100,
        fit_iterations: 30,
        validation_trials: 0,
        ..AdmmOptions::default()
    }
}

/// Every iteration of a [`short_run`] ran, each problem (4) converged, and the primal residual
/// is a finite, positive number.
fn assert_iterations_ran(report: &trainer::admm::AdmmReport, opts: &AdmmOptions) {
    assert_eq!(report.iterations.len(), opts.iterations);
    for it in &report.iterations {
        assert_eq!(it.unconverged, 0, "{it:?}");
        assert!(it.primal_residual.is_finite() && it.primal_residual > 0.0);
    }
}

#[test]
fn admm_trains_the_ball() {
    // ADMM end to end on an underactuated task with contact: the policy commands the turn and
    // the spin, every problem (4) converges with its physics residuals met, and the run is
    // reproducible bit for bit.
    let task = Task::ball().unwrap();
    let opts = short_run(5, 2);
    let (policy, report) = train_admm(&task, &opts, |_| {}).unwrap();
    assert_iterations_ran(&report, &opts);
    for it in &report.iterations {
        assert!(it.reconstruction_cost.is_finite());
        assert_eq!(it.task_gain_q0.len(), 5);
    }
    assert_eq!(policy.meta().command_names, msgs::robots::BALL_JOINTS[3..]);
    let e = trainer::eval::evaluate(&task, &policy, 1, 4).unwrap();
    assert!(e.expected_cost.is_finite());
    let (again, _) = train_admm(&task, &opts, |_| {}).unwrap();
    assert_eq!(policy.layers(), again.layers());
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
        closed_loop: Default::default(),
    };
    let (policy, _) = train(&task, &opts).unwrap();
    let (sx, su) = ([0.8, 1.7], [8.0]);
    // X^L, X^λ, U^L, U^λ of one sample; the solver is given the centres X^L + X^λ, U^L + U^λ.
    let (xl, lx, ul, lu) = ([0.5, -0.6], [-0.1, -0.3], [0.35], [-0.15]);
    for (rho, kappa, control_scale) in [(0.2, 1.0, 1.0), (1.0, 1.0, 0.5), (0.01, 1e-3, 1.0)] {
        let rec = Reconstruction {
            policy: &policy,
            rho,
            kappa,
            control_scale,
            sx: &sx,
            su: &su,
        };
        let target = [0.3, 0.6, 0.0];
        let cx = [xl[0] + lx[0], xl[1] + lx[1]];
        let cu = [ul[0] + lu[0]];
        let (x, u) = rec.solve(&msgs::policy::TargetState::still(target), &cx, &cu);
        let eq6 = Eq6 {
            policy: &policy,
            rho,
            kappa,
            control_scale,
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
        // The mechanics of ADMM with the gains of (4): with the task-cost gains (the default)
        // this 8-unit network cannot follow the stiffer targets and the residual does not
        // shrink within six iterations (measured 0.86, 0.76, 0.78, 0.85, 1.25, 0.86; on the arm
        // it falls 10.0 → 1.8 in ten, docs/decisions/011-admm-gains-and-rho.md).
        gains: GainTargets::AdmmProblem,
        ..AdmmOptions::default()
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

#[test]
fn reconstruction_uses_the_clamped_policy_as_rollouts_do() {
    // A policy whose first output is far beyond its control limit everywhere near the sample:
    // clamped, it is the limit, flat, so (6) puts x at its centre and u at
    // (κ·limit + ρ_u c_u)/(κ + ρ_u) exactly. (Before, (6) used the unclamped π: u came out
    // (κ·π + ρ_u c_u)/(κ + ρ_u), beyond what the policy can ever command.)
    let task = Task::new(TaskKind::Nlink { links: 1 }).unwrap();
    let trained = small_policy(&task);
    let limit = trained.meta().control_limits[0];
    let mut layers = trained.layers().to_vec();
    let last = layers.last_mut().unwrap();
    last.bias[0] += 1e3 * limit / trained.normalization().output_std[0];
    let policy = Policy::new(
        trained.meta().clone(),
        layers,
        trained.normalization().clone(),
    )
    .unwrap();
    let (sx, su) = ([0.8, 1.7], [8.0]);
    let (rho, kappa, control_scale) = (0.2, 1.0, 0.7);
    let rec = Reconstruction {
        policy: &policy,
        rho,
        kappa,
        control_scale,
        sx: &sx,
        su: &su,
    };
    let target = [0.3, 0.6, 0.0];
    let (cx, cu) = ([0.4, -0.9], [0.2]);
    let mut raw = [0.0];
    policy
        .evaluator()
        .control(&cx[..1], &cx[1..], &target, &mut raw)
        .unwrap();
    assert!(
        raw[0] > 10.0 * limit,
        "the policy does not saturate: {raw:?}"
    );
    let (x, u) = rec.solve(&msgs::policy::TargetState::still(target), &cx, &cu);
    let rho_u = rho * control_scale * control_scale;
    let want = (kappa * limit + rho_u * cu[0]) / (kappa + rho_u);
    println!("clamped eq. (6): u {} (want {want}), x {x:?}", u[0]);
    assert_eq!(x, cx.to_vec());
    assert!(
        (u[0] - want).abs() < 1e-12 * want.abs(),
        "{} vs {want}",
        u[0]
    );
}

#[test]
fn gain_targets_are_the_task_cost_gains_at_x_l() {
    // The gains taught in (5) are those of the task cost alone at the solution of (4), not of
    // problem (4) itself: with ρ = 0.01 (the default) in normalized units, the ADMM terms add
    // curvature that weakens the re-optimized feedback. (Before, (5) was taught problem (4)'s.)
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let s = made_up_state(&task);
    let (sx, su) = (NLINK2_SX, NLINK2_SU);
    let (xw, uw) = admm_weights(&sx, &su, 1.0);
    let p = trajectory_problem(&task, &s, 0.01, &xw, &uw);
    let sol = solve(&p, Some(&s.q[1..]), &SolverOptions::default()).unwrap();
    let opts = AdmmOptions::default();
    assert_eq!(opts.gains, GainTargets::Task);
    let (taught, fell_back, admm_q0, task_q0) = gain_targets(&task, &s, &p, &sol, &opts).unwrap();
    let plain = Problem::for_trial(&task.model, &s.trial, task.weights, H, T);
    let want = feedback_gains(&plain, &sol).expect("the task Hessian is positive definite here");
    assert!(!fell_back);
    assert_eq!(taught, want);
    let of_4 = feedback_gains(&p, &sol).unwrap();
    let mean = |v: &[f64]| v.iter().map(|x| x / T as f64).collect::<Vec<_>>();
    println!(
        "mean ∂u₀/∂q: task cost {:?}, problem (4) {:?}",
        mean(task_q0.as_ref().unwrap()),
        mean(&admm_q0)
    );
    // The two differ, and the ADMM terms weaken the shoulder's position feedback.
    assert!(task_q0.unwrap()[0].abs() > 1.5 * admm_q0[0].abs());
    assert_ne!(taught, of_4);
    let with_admm_gains = AdmmOptions {
        gains: GainTargets::AdmmProblem,
        ..opts
    };
    assert_eq!(
        gain_targets(&task, &s, &p, &sol, &with_admm_gains)
            .unwrap()
            .0,
        of_4
    );
}

#[test]
fn regression_dataset_keeps_the_initial_state_scaling() {
    // The gain targets are in units of the state deviations σ_x: K̂ = K·diag(σ_x)/σ_u. ADMM fixes
    // σ_x at the initial trajectories'; refitting on moved X^R must not change it. (Before,
    // every fit measured σ_x anew on the current X^R, and the gain loss's weighting drifted.)
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let mut s = made_up_state(&task);
    let fmap = trainer::policy::feature_map(&task);
    let raw0: Vec<_> = trainer::train::samples(
        std::slice::from_ref(&s.trial),
        &[(
            solve(
                &Problem::for_trial(&task.model, &s.trial, task.weights, H, T),
                None,
                &SolverOptions::default(),
            )
            .unwrap(),
            s.gains.clone(),
        )],
        &trainer::policy::command_indices(&task),
        H,
    );
    let norm = trainer::regression::fit_normalization(&raw0, &fmap);
    let sx0 = trainer::regression::state_std(&raw0);
    // X^R moves: velocities doubled.
    for x in s.xr.iter_mut() {
        for v in &mut x[2..] {
            *v *= 2.0;
        }
    }
    let data = regression_dataset(&task, std::slice::from_ref(&s), &fmap, &norm, &sx0);
    let d = 4;
    let mut measured_anew = false;
    for i in 0..T {
        for o in 0..2 {
            for c in 0..d {
                let want = s.gains[i][o][c] * sx0[c] / norm.output_std[o];
                let got = data.gain_target(i)[o * d + c];
                assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-12));
            }
        }
    }
    let moved: Vec<_> = (0..T)
        .map(|t| trainer::regression::RawSample {
            q: s.xr[t][..2].to_vec(),
            v: s.xr[t][2..].to_vec(),
            target: s.trial.target,
            target_velocity: [0.0; 3],
            u: s.ur[t].clone(),
            gain: s.gains[t].iter().flatten().copied().collect(),
        })
        .collect();
    let anew = trainer::regression::state_std(&moved);
    for c in 2..d {
        measured_anew |= (anew[c] - sx0[c]).abs() > 0.1 * sx0[c];
    }
    assert!(measured_anew, "moving X^R did not change its deviations");
}

#[test]
fn primal_residual_is_the_two_norm_in_the_weights_of_eq_4() {
    // Boyd's ‖r‖₂ = √(Σ‖(X^L − X^R)/σ_x‖² + ‖s(U^L − U^R)/σ_u‖²), the weights of (4). (Before,
    // it ignored the control scale, and the documentation said ‖ΔX‖ + ‖ΔU‖.)
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let s = made_up_state(&task);
    let (sx, su) = (NLINK2_SX, NLINK2_SU);
    let control_scale = 0.6;
    let (xw, uw) = admm_weights(&sx, &su, control_scale);
    let (mut dx, mut du) = (0.0, 0.0);
    for t in 0..=T {
        for k in 0..4 {
            dx += ((s.xl[t][k] - s.xr[t][k]) / sx[k]).powi(2);
        }
    }
    for t in 0..T {
        for i in 0..2 {
            du += (control_scale * (s.ul[t][i] - s.ur[t][i]) / su[i]).powi(2);
        }
    }
    let got = primal_residual(std::slice::from_ref(&s), &xw, &uw);
    let want = (dx + du).sqrt();
    println!(
        "primal residual {got}, reference {want}, ‖ΔX‖ + ‖ΔU‖ {}",
        dx.sqrt() + du.sqrt()
    );
    assert!((got - want).abs() < 1e-12 * want);
    assert!((got - (dx.sqrt() + du.sqrt())).abs() > 1e-3 * want);
}

#[test]
fn rho_schedules_and_dual_rescaling() {
    let balanced = AdmmOptions {
        rho_schedule: RhoSchedule::Balanced,
        rho_factor: 2.0,
        balance_mu: 10.0,
        rho_max: 1.0,
        ..AdmmOptions::default()
    };
    // Boyd et al. 2011, eq. (3.13): ρτ if ‖r‖ > μ‖s‖, ρ/τ if ‖s‖ > μ‖r‖, else ρ.
    assert_eq!(next_rho(&balanced, 0.01, 11.0, 1.0), 0.02);
    assert_eq!(next_rho(&balanced, 0.01, 1.0, 11.0), 0.005);
    assert_eq!(next_rho(&balanced, 0.01, 9.0, 1.0), 0.01);
    assert_eq!(next_rho(&balanced, 0.8, 11.0, 1.0), 1.0);
    let increasing = AdmmOptions {
        rho_schedule: RhoSchedule::Increasing,
        rho_factor: 1.5,
        rho_max: 0.1,
        ..AdmmOptions::default()
    };
    assert_eq!(next_rho(&increasing, 0.01, 0.0, 1.0), 0.015);
    assert_eq!(next_rho(&increasing, 0.09, 1.0, 0.0), 0.1);
    assert_eq!(next_rho(&AdmmOptions::default(), 0.01, 1e9, 0.0), 0.01);
    // Rescaling keeps the unscaled multipliers ρ·λ.
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let mut s = made_up_state(&task);
    let before = (s.lx.clone(), s.lu.clone());
    rescale_duals(&mut s, 0.01, 0.04);
    for (a, b) in s.lx.iter().flatten().zip(before.0.iter().flatten()) {
        assert!((0.04 * a - 0.01 * b).abs() <= 1e-15 * b.abs().max(1e-300));
    }
    for (a, b) in s.lu.iter().flatten().zip(before.1.iter().flatten()) {
        assert!((0.04 * a - 0.01 * b).abs() <= 1e-15 * b.abs().max(1e-300));
    }
}

#[test]
fn residual_balancing_changes_rho_in_a_run() {
    // On a small problem with a large ρ the dual residual dominates and balancing lowers ρ; the
    // records carry each iteration's ρ and both residuals.
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = AdmmOptions {
        trials: 3,
        seed: 3,
        hidden: vec![6],
        rho: 0.1,
        iterations: 4,
        tolerance: 0.0,
        first_fit_iterations: 100,
        fit_iterations: 40,
        rho_schedule: RhoSchedule::Balanced,
        rho_factor: 2.0,
        balance_mu: 2.0,
        ..AdmmOptions::default()
    };
    let (_, report) = train_admm(&task, &opts, |_| {}).unwrap();
    let its = &report.iterations;
    println!(
        "ρ, primal, dual: {:?}",
        its.iter()
            .map(|r| (r.rho, r.primal_residual, r.dual_residual))
            .collect::<Vec<_>>()
    );
    for w in its.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let want = if a.primal_residual > 2.0 * a.dual_residual {
            (a.rho * 2.0).min(opts.rho_max)
        } else if a.dual_residual > 2.0 * a.primal_residual {
            a.rho / 2.0
        } else {
            a.rho
        };
        assert_eq!(b.rho, want);
    }
    assert!(
        its.iter().any(|r| r.rho != opts.rho),
        "ρ never changed: the test shows nothing"
    );
}

#[test]
fn validation_returns_the_best_network_seen() {
    // The stopping rule: with validation trials, the returned network is the one (first
    // regression included) with the lowest expected cost on them, and its cost there is the
    // recorded minimum.
    let task = Task::new(TaskKind::Nlink { links: 2 }).unwrap();
    let opts = AdmmOptions {
        trials: 3,
        seed: 5,
        hidden: vec![6],
        iterations: 3,
        tolerance: 0.0,
        first_fit_iterations: 60,
        fit_iterations: 20,
        validation_trials: 6,
        ..AdmmOptions::default()
    };
    let (policy, report) = train_admm(&task, &opts, |_| {}).unwrap();
    let mut costs = vec![report.first_fit_validation_cost.unwrap()];
    costs.extend(report.iterations.iter().map(|r| r.validation_cost.unwrap()));
    let best = (0..costs.len())
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .unwrap();
    println!(
        "validation costs {costs:?}, chosen {:?}",
        report.chosen_iteration
    );
    assert_eq!(report.chosen_iteration, Some(best));
    let trials = task.sample_trials(u64::MAX - opts.seed, opts.validation_trials);
    let mean = trials
        .iter()
        .map(|t| trainer::eval::rollout_cost(&task, &policy, t).unwrap().0)
        .sum::<f64>()
        / trials.len() as f64;
    assert_eq!(mean, costs[best]);
    // Without validation nothing is chosen and the last network is returned.
    let plain = AdmmOptions {
        validation_trials: 0,
        ..opts
    };
    let (_, r) = train_admm(&task, &plain, |_| {}).unwrap();
    assert_eq!(
        (r.chosen_iteration, r.first_fit_validation_cost),
        (None, None)
    );
}

/// ADMM on the swimmer (0.6 s trials): every problem (4) converges with its physics met, and
/// each solve of (4) starts from the multipliers `X^L` ended with (decision 031). The first
/// iteration's problems are their optima's own (`X^R = X^L`, no duals), so with the multipliers
/// they stop at once: 2.7 solver iterations per trial, against 30.3 with the carrying removed
/// from `trajectory_problem`. On these short trials the later iterations differ less (17.7 and
/// 20.3 against 27.7 and 28.0); `trainer/tests/swimmer.rs` measures the gap on one trial.
#[test]
fn admm_on_the_swimmer_starts_each_solve_from_the_last_multipliers() {
    let mut task = Task::swimmer().unwrap();
    task.horizon = 30;
    let opts = short_run(0, 3);
    let (policy, report) = train_admm(&task, &opts, |_| {}).unwrap();
    assert_iterations_ran(&report, &opts);
    for it in &report.iterations {
        let per_solve = it.solver_iterations as f64 / opts.trials as f64;
        println!(
            "iteration {}: {per_solve:.1} solver iterations per trial, primal residual {:.3}",
            it.iteration, it.primal_residual
        );
        assert!(per_solve <= 60.0, "iteration {}: {per_solve}", it.iteration);
    }
    let first = report.iterations[0].solver_iterations as f64 / opts.trials as f64;
    assert!(
        first <= 10.0,
        "{first} solver iterations per trial in iteration 1"
    );
    assert_eq!(policy.meta().command_names, ["front_joint", "rear_joint"]);
}
