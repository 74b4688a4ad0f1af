//! ADMM (Algorithm 1): the dual update is exactly eq. (7), the reconstruction step (6) finds the
//! minimum a brute-force search finds, and on a small problem the primal residual shrinks.

use trainer::admm::{dual_update, train_admm, AdmmOptions, Reconstruction};
use trainer::task::{Task, TaskKind};
use trainer::train::{train, Method, TrainOptions};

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
    for (rho, kappa) in [(0.2, 1.0), (1.0, 1.0), (0.01, 1e-3)] {
        let rec = Reconstruction {
            policy: &policy,
            rho,
            kappa,
            sx: &sx,
            su: &su,
        };
        let target = [0.3, 0.6, 0.0];
        let (cx, cu) = ([0.4, -0.9], [0.2]);
        let (x, u) = rec.solve(&target, &cx, &cu);
        let f = rec.objective(&target, &x, &u, &cx, &cu);
        // Brute force over x: for each x the best u is found by a 1-D golden-section search
        // (the objective is convex in u), then a fine grid over a wide box around c_x and
        // successively finer grids around the best point.
        let best_u = |xq: &[f64; 2]| -> (f64, f64) {
            let (mut a, mut b) = (cu[0] - 20.0 * su[0], cu[0] + 20.0 * su[0]);
            let g = 0.5 * (5f64.sqrt() - 1.0);
            for _ in 0..50 {
                let (c, d) = (b - g * (b - a), a + g * (b - a));
                if rec.objective(&target, xq, &[c], &cx, &cu)
                    < rec.objective(&target, xq, &[d], &cx, &cu)
                {
                    b = d;
                } else {
                    a = c;
                }
            }
            let uq = 0.5 * (a + b);
            (uq, rec.objective(&target, xq, &[uq], &cx, &cu))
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
