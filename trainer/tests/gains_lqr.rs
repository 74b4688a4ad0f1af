//! On a linear system with a quadratic cost, the gains from the optimizer's KKT system must equal
//! the exact finite-horizon discrete LQR gains of a Riccati recursion written here independently:
//! with the effort measured from zero or from the holding torque `g(q) = K q` (a cross term of
//! the LQR cost), with terminal position and velocity costs, with and without the ADMM terms.

use nalgebra::{DMatrix, DVector};
use trainer::model::LinearModel;
use trainer::task::{CostWeights, EffortReference};
use trainer::trajopt::{feedback_gains, solve, AdmmTerms, Physics, Problem, SolverOptions};

fn model() -> LinearModel {
    // Two coupled masses with springs and dampers; task point (q0 + 0.5 q1, q1, 0).
    LinearModel::new(
        vec![vec![2.0, 0.3], vec![0.3, 1.0]],
        vec![vec![0.4, -0.1], vec![-0.1, 0.2]],
        vec![vec![3.0, -1.0], vec![-1.0, 2.0]],
        [vec![1.0, 0.5], vec![0.0, 1.0], vec![0.0, 0.0]],
    )
}

/// Discrete dynamics of the semi-implicit Euler step: x' = A x + B u, x = (q, v).
fn discrete(m: &LinearModel, h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = m.m.len();
    let mm = DMatrix::from_fn(n, n, |i, j| m.m[i][j]);
    let dd = DMatrix::from_fn(n, n, |i, j| m.d[i][j]);
    let kk = DMatrix::from_fn(n, n, |i, j| m.k[i][j]);
    let mi = mm.try_inverse().unwrap();
    let i = DMatrix::<f64>::identity(n, n);
    // v' = v + h M⁻¹(u − D v − K q);  q' = q + h v'.
    let avq = -(&mi * &kk) * h;
    let avv = &i - (&mi * &dd) * h;
    let bv = &mi * h;
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    let mut b = DMatrix::zeros(2 * n, n);
    a.view_mut((n, 0), (n, n)).copy_from(&avq);
    a.view_mut((n, n), (n, n)).copy_from(&avv);
    a.view_mut((0, 0), (n, n)).copy_from(&(&i + &avq * h));
    a.view_mut((0, n), (n, n)).copy_from(&(&avv * h));
    b.view_mut((n, 0), (n, n)).copy_from(&bv);
    b.view_mut((0, 0), (n, n)).copy_from(&(&bv * h));
    (a, b)
}

/// LQR gains for `Σ_{t<T} (x_tᵀQx_t + u_tᵀRu_t + 2x_tᵀN u_t) + x_Tᵀ Q_T x_T`: `u_t = −K_t x_t`.
fn riccati(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    (q, r, n): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
    q_final: &DMatrix<f64>,
    horizon: usize,
) -> Vec<DMatrix<f64>> {
    let mut p = q_final.clone();
    let mut ks = vec![DMatrix::zeros(0, 0); horizon];
    for t in (0..horizon).rev() {
        let s = r + b.transpose() * &p * b;
        let k = s.try_inverse().unwrap() * (b.transpose() * &p * a + n.transpose());
        p = q + a.transpose() * &p * a - (a.transpose() * &p * b + n) * &k;
        ks[t] = k;
    }
    ks
}

/// The cost terms one check turns on.
#[derive(Clone, Copy)]
struct Terms {
    rho: f64,
    reference: EffortReference,
    velocity: f64,
    terminal: f64,
    terminal_velocity: f64,
    posture: f64,
}

const PLAIN: Terms = Terms {
    rho: 0.0,
    reference: EffortReference::Zero,
    velocity: 0.0,
    terminal: 0.0,
    terminal_velocity: 0.0,
    posture: 0.0,
};

fn check(terms: Terms) {
    let rho = terms.rho;
    let m = model();
    let n = 2;
    let h = 0.02;
    let horizon = 40;
    let weights = CostWeights {
        task: 3.0,
        effort: 0.05,
        velocity: terms.velocity,
        limit: 0.0,
        effort_reference: terms.reference,
        terminal: terms.terminal,
        terminal_velocity: terms.terminal_velocity,
        position_limit: 0.0,
        posture: terms.posture,
        drag: 0.0,
        task_term: trainer::task::TaskTerm::Position,
    };
    // Weights w_x, w_u: the ADMM terms are ρ/2‖W(x − x̄)‖², so Q gains ρ/2·W_x² and R ρ/2·W_u².
    let (wx, wu) = ([1.0, 0.5, 2.0, 1.5], [0.7, 1.3]);
    let admm = (rho > 0.0).then(|| AdmmTerms {
        rho,
        x_weight: wx.to_vec(),
        u_weight: wu.to_vec(),
        x_ref: (0..=horizon)
            .map(|t| vec![0.1 * t as f64, -0.2, 0.3, 0.05])
            .collect(),
        u_ref: (0..horizon).map(|t| vec![0.5, -0.01 * t as f64]).collect(),
    });
    let problem = Problem {
        model: &m,
        h,
        horizon,
        q0: vec![0.3, -0.4],
        v0: vec![0.5, 0.2],
        target: [0.2, -0.1, 0.0],
        target_velocity: [0.0; 3],
        weights,
        admm,
        physics: Physics::of(&m),
        // The posture's reference moves the optimum, not the gains.
        posture: Some(vec![0.25, -0.15]),
    };
    let sol = solve(&problem, None, &SolverOptions::default()).unwrap();
    assert!(sol.converged);
    let gains = feedback_gains(&problem, &sol).unwrap();

    // Cost in LQR form: task h·w·|C q|², velocity h·w_v·|v|², ADMM ρ/2 on x and u; effort
    // h·w_e·|u − G x|² with G = (K, 0) when it is measured from the holding torque K q, that is
    // xᵀ GᵀR_e G x + uᵀR_e u − 2 xᵀ GᵀR_e u; the terminal terms join Q at x_T.
    let c = DMatrix::from_fn(3, n, |i, j| m.c[i][j]);
    let mut q = DMatrix::zeros(2 * n, 2 * n);
    q.view_mut((0, 0), (n, n))
        .copy_from(&(c.transpose() * &c * (h * weights.task)));
    for i in 0..2 * n {
        q[(i, i)] += rho / 2.0 * wx[i] * wx[i];
        if i >= n {
            q[(i, i)] += h * weights.velocity;
        } else {
            q[(i, i)] += h * weights.posture;
        }
    }
    let mut q_final = q.clone();
    let top = c.transpose() * &c * weights.terminal;
    for i in 0..n {
        for j in 0..n {
            q_final[(i, j)] += top[(i, j)];
        }
    }
    for i in n..2 * n {
        q_final[(i, i)] += weights.terminal_velocity;
    }
    let r_effort = DMatrix::identity(n, n) * (h * weights.effort);
    let mut r = r_effort.clone();
    for i in 0..n {
        r[(i, i)] += rho / 2.0 * wu[i] * wu[i];
    }
    let mut g = DMatrix::zeros(n, 2 * n);
    if terms.reference == EffortReference::Gravity {
        g.view_mut((0, 0), (n, n))
            .copy_from(&DMatrix::from_fn(n, n, |i, j| m.k[i][j]));
    }
    let q_stage = &q + g.transpose() * &r_effort * &g;
    let cross = -(g.transpose() * &r_effort);
    let (a, b) = discrete(&m, h);
    let lqr = riccati(&a, &b, (&q_stage, &r, &cross), &q_final, horizon);
    let mut worst: f64 = 0.0;
    for t in 0..horizon {
        for i in 0..n {
            for j in 0..2 * n {
                let want = -lqr[t][(i, j)];
                let got = gains[t][i][j];
                worst = worst.max((got - want).abs() / (1.0 + want.abs()));
            }
        }
    }
    let what = format!(
        "ρ = {rho}, effort from {:?}, terminal {} / {}, posture {}",
        terms.reference, terms.terminal, terms.terminal_velocity, terms.posture
    );
    println!("{what}: worst relative gain error against Riccati {worst:e}");
    assert!(worst < 1e-6, "{what}: worst relative gain error {worst:e}");
    // The closed-loop prediction also holds: rolling the open-loop controls through (A, B)
    // reproduces the optimizer's states.
    let mut x = DVector::from_vec(sol.states[0].clone());
    for t in 0..horizon {
        let u = DVector::from_vec(sol.controls[t].clone());
        x = &a * &x + &b * u;
        for k in 0..2 * n {
            assert!((x[k] - sol.states[t + 1][k]).abs() < 1e-9, "state {t} {k}");
        }
    }
}

#[test]
fn kkt_gains_equal_riccati_lqr_gains() {
    check(PLAIN);
}

#[test]
fn kkt_gains_equal_riccati_lqr_gains_with_admm_terms() {
    check(Terms { rho: 0.7, ..PLAIN });
}

/// The precise-reach terms: effort measured from the holding torque, joint-velocity and terminal
/// costs, alone and with the ADMM terms.
#[test]
fn kkt_gains_equal_riccati_lqr_gains_with_holding_torque_and_terminal_costs() {
    let precise = Terms {
        rho: 0.0,
        reference: EffortReference::Gravity,
        velocity: 0.4,
        terminal: 20.0,
        terminal_velocity: 0.3,
        posture: 0.0,
    };
    check(precise);
    // The posture term (a redundant arm's restoring force) on top.
    check(Terms {
        posture: 0.6,
        ..precise
    });
    check(Terms {
        rho: 0.7,
        ..precise
    });
}

/// The Riccati reference distinguishes the two effort references on this system (its K is not
/// zero), so the test above could fail.
#[test]
fn the_holding_torque_changes_the_gains_here() {
    let m = model();
    let gains = |reference| {
        let problem = Problem {
            model: &m,
            h: 0.02,
            horizon: 40,
            q0: vec![0.3, -0.4],
            v0: vec![0.5, 0.2],
            target: [0.2, -0.1, 0.0],
            target_velocity: [0.0; 3],
            weights: CostWeights {
                task: 3.0,
                effort: 0.05,
                velocity: 0.0,
                limit: 0.0,
                effort_reference: reference,
                terminal: 0.0,
                terminal_velocity: 0.0,
                position_limit: 0.0,
                posture: 0.0,
                drag: 0.0,
                task_term: trainer::task::TaskTerm::Position,
            },
            admm: None,
            physics: Physics::of(&m),
            posture: None,
        };
        let sol = solve(&problem, None, &SolverOptions::default()).unwrap();
        feedback_gains(&problem, &sol).unwrap()
    };
    let (zero, held) = (
        gains(EffortReference::Zero),
        gains(EffortReference::Gravity),
    );
    let diff = (0..40)
        .flat_map(|t| (0..2).flat_map(move |i| (0..4).map(move |j| (t, i, j))))
        .map(|(t, i, j)| (zero[t][i][j] - held[t][i][j]).abs())
        .fold(0.0, f64::max);
    assert!(diff > 0.1, "largest gain difference {diff:e}");
}
