//! On a linear system with a quadratic cost, the gains from the optimizer's KKT system must equal
//! the exact finite-horizon discrete LQR gains of a Riccati recursion written here independently.

use nalgebra::{DMatrix, DVector};
use trainer::model::LinearModel;
use trainer::task::CostWeights;
use trainer::trajopt::{feedback_gains, solve, AdmmTerms, Problem, SolverOptions};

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

/// LQR gains for Σ_{t<T} (xᵀQx + uᵀRu) + x_Tᵀ Q_T x_T: u_t = −K_t x_t.
fn riccati(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    horizon: usize,
) -> Vec<DMatrix<f64>> {
    let mut p = q.clone();
    let mut ks = vec![DMatrix::zeros(0, 0); horizon];
    for t in (0..horizon).rev() {
        let s = r + b.transpose() * &p * b;
        let k = s.try_inverse().unwrap() * b.transpose() * &p * a;
        p = q + a.transpose() * &p * (a - b * &k);
        ks[t] = k;
    }
    ks
}

fn check(rho: f64) {
    let m = model();
    let n = 2;
    let h = 0.02;
    let horizon = 40;
    let weights = CostWeights {
        task: 3.0,
        effort: 0.05,
        velocity: 0.0,
        limit: 0.0,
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
        weights,
        admm,
    };
    let sol = solve(&problem, None, &SolverOptions::default()).unwrap();
    assert!(sol.converged);
    let gains = feedback_gains(&problem, &sol).unwrap();

    // Cost in LQR form: task h·w·|C q|², effort h·w_u·|u|², ADMM ρ/2 on x and u.
    let c = DMatrix::from_fn(3, n, |i, j| m.c[i][j]);
    let mut q = DMatrix::zeros(2 * n, 2 * n);
    q.view_mut((0, 0), (n, n))
        .copy_from(&(c.transpose() * &c * (h * weights.task)));
    for i in 0..2 * n {
        q[(i, i)] += rho / 2.0 * wx[i] * wx[i];
    }
    let mut r = DMatrix::identity(n, n) * (h * weights.effort);
    for i in 0..n {
        r[(i, i)] += rho / 2.0 * wu[i] * wu[i];
    }
    let (a, b) = discrete(&m, h);
    let lqr = riccati(&a, &b, &q, &r, horizon);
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
    println!("ρ = {rho}: worst relative gain error against Riccati {worst:e}");
    assert!(
        worst < 1e-6,
        "ρ = {rho}: worst relative gain error {worst:e}"
    );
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
    check(0.0);
}

#[test]
fn kkt_gains_equal_riccati_lqr_gains_with_admm_terms() {
    check(0.7);
}
