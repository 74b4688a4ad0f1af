//! Limited-memory BFGS with a strong-Wolfe line search (Nocedal & Wright, *Numerical
//! Optimization*, algorithms 7.4, 3.5 and 3.6).
//!
//! Written here rather than taken from `argmin`: the objective is one fused loss-and-gradient
//! call on a plain `Vec<f64>`, and this is the whole of what is needed (about 200 lines with
//! tests), without `argmin`'s generic math traits in the way of the hot loop.

/// Stopping rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfgsOptions {
    /// Number of correction pairs kept.
    pub memory: usize,
    pub max_iterations: usize,
    /// Stop when the largest gradient entry falls below this.
    pub gradient_tolerance: f64,
    /// Stop when an iteration lowers the objective by less than this fraction of it, for
    /// `patience` iterations in a row.
    pub relative_decrease: f64,
    pub patience: usize,
}

impl Default for LbfgsOptions {
    fn default() -> Self {
        LbfgsOptions {
            memory: 10,
            max_iterations: 1000,
            gradient_tolerance: 1e-8,
            relative_decrease: 1e-9,
            patience: 10,
        }
    }
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    Gradient,
    Stalled,
    MaxIterations,
    /// The line search found no point satisfying the Wolfe conditions (round-off level).
    LineSearch,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LbfgsReport {
    pub iterations: usize,
    pub evaluations: usize,
    pub value: f64,
    pub stop: Stop,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimizes `f` from `x` (overwritten with the result). `f(x, g)` returns the value and writes
/// the gradient into `g`.
pub fn minimize<F: FnMut(&[f64], &mut [f64]) -> f64>(
    x: &mut [f64],
    mut f: F,
    opts: &LbfgsOptions,
) -> LbfgsReport {
    let n = x.len();
    let mut g = vec![0.0; n];
    let mut fx = f(x, &mut g);
    let mut evaluations = 1;
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let mut rho: Vec<f64> = Vec::new();
    let mut dir = vec![0.0; n];
    let mut alpha_buf = vec![0.0; opts.memory];
    let mut xn = vec![0.0; n];
    let mut gn = vec![0.0; n];
    let mut stalled = 0;
    let mut iterations = 0;
    let stop = loop {
        if g.iter().fold(0.0_f64, |m, v| m.max(v.abs())) <= opts.gradient_tolerance {
            break Stop::Gradient;
        }
        if iterations >= opts.max_iterations {
            break Stop::MaxIterations;
        }
        iterations += 1;
        // Two-loop recursion: dir = −H g.
        dir.copy_from_slice(&g);
        let k = s_hist.len();
        for i in (0..k).rev() {
            let a = rho[i] * dot(&s_hist[i], &dir);
            alpha_buf[i] = a;
            for (d, y) in dir.iter_mut().zip(&y_hist[i]) {
                *d -= a * y;
            }
        }
        let gamma = if k > 0 {
            dot(&s_hist[k - 1], &y_hist[k - 1]) / dot(&y_hist[k - 1], &y_hist[k - 1])
        } else {
            1.0 / g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300)
        };
        dir.iter_mut().for_each(|d| *d *= gamma);
        for i in 0..k {
            let b = rho[i] * dot(&y_hist[i], &dir);
            for (d, s) in dir.iter_mut().zip(&s_hist[i]) {
                *d += (alpha_buf[i] - b) * s;
            }
        }
        dir.iter_mut().for_each(|d| *d = -*d);
        let mut slope = dot(&g, &dir);
        if slope >= 0.0 {
            // Not a descent direction (stale curvature pairs): restart from steepest descent.
            s_hist.clear();
            y_hist.clear();
            rho.clear();
            let scale = 1.0 / g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
            for (d, gi) in dir.iter_mut().zip(&g) {
                *d = -gi * scale;
            }
            slope = dot(&g, &dir);
        }
        let Some((fnew, evals)) = wolfe(&mut f, x, fx, slope, &dir, &mut xn, &mut gn) else {
            break Stop::LineSearch;
        };
        evaluations += evals;
        // Curvature pair.
        let s: Vec<f64> = xn.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&y, &y).sqrt() * dot(&s, &s).sqrt() {
            if s_hist.len() == opts.memory {
                s_hist.remove(0);
                y_hist.remove(0);
                rho.remove(0);
            }
            s_hist.push(s);
            y_hist.push(y);
            rho.push(1.0 / sy);
        }
        let decrease = fx - fnew;
        x.copy_from_slice(&xn);
        g.copy_from_slice(&gn);
        if decrease <= opts.relative_decrease * fx.abs().max(1e-300) {
            stalled += 1;
            if stalled >= opts.patience {
                fx = fnew;
                break Stop::Stalled;
            }
        } else {
            stalled = 0;
        }
        fx = fnew;
    };
    LbfgsReport {
        iterations,
        evaluations,
        value: fx,
        stop,
    }
}

/// Strong-Wolfe line search along `dir` from `x` (value `f0`, slope `d0 < 0`). On success,
/// `xn`, `gn` hold the accepted point and gradient; returns its value and the evaluations.
fn wolfe<F: FnMut(&[f64], &mut [f64]) -> f64>(
    f: &mut F,
    x: &[f64],
    f0: f64,
    d0: f64,
    dir: &[f64],
    xn: &mut [f64],
    gn: &mut [f64],
) -> Option<(f64, usize)> {
    const C1: f64 = 1e-4;
    const C2: f64 = 0.9;
    let mut evals = 0;
    let mut eval = |a: f64, xn: &mut [f64], gn: &mut [f64]| {
        for i in 0..x.len() {
            xn[i] = x[i] + a * dir[i];
        }
        let v = f(xn, gn);
        (v, dot(gn, dir))
    };
    let (mut a_lo, mut f_lo, mut d_lo) = (0.0, f0, d0);
    let mut a = 1.0;
    let mut a_hi = f64::INFINITY;
    let (mut f_hi, mut d_hi) = (f64::NAN, f64::NAN);
    for _ in 0..40 {
        let (fa, da) = eval(a, xn, gn);
        evals += 1;
        if !fa.is_finite() || fa > f0 + C1 * a * d0 || (a_hi.is_finite() && fa >= f_lo) {
            a_hi = a;
            f_hi = fa;
            d_hi = da;
        } else {
            if da.abs() <= -C2 * d0 {
                return Some((fa, evals));
            }
            // The minimum lies between a and a_lo when the slope points back towards a_lo
            // (before a bracket exists, a_hi = ∞ and this means da ≥ 0).
            let back = if a_hi.is_finite() {
                da * (a_hi - a_lo) >= 0.0
            } else {
                da >= 0.0
            };
            if back {
                a_hi = a_lo;
                f_hi = f_lo;
                d_hi = d_lo;
            }
            a_lo = a;
            f_lo = fa;
            d_lo = da;
        }
        a = if a_hi.is_finite() {
            // Cubic interpolation between lo and hi, kept well inside the bracket.
            let cubic = cubic_min(a_lo, f_lo, d_lo, a_hi, f_hi, d_hi);
            let (lo, hi) = if a_lo < a_hi {
                (a_lo, a_hi)
            } else {
                (a_hi, a_lo)
            };
            let w = hi - lo;
            match cubic {
                Some(c) if c > lo + 0.1 * w && c < hi - 0.1 * w => c,
                _ => 0.5 * (lo + hi),
            }
        } else {
            a * 2.0
        };
        if a_hi.is_finite() && (a_hi - a_lo).abs() < 1e-16 * a_lo.abs().max(1.0) {
            break;
        }
    }
    // Accept the best sufficient-decrease point if the curvature condition never held.
    if a_lo > 0.0 {
        let (fa, _) = eval(a_lo, xn, gn);
        return Some((fa, evals + 1));
    }
    None
}

/// Minimizer of the cubic through (a, fa, da) and (b, fb, db), if it exists.
fn cubic_min(a: f64, fa: f64, da: f64, b: f64, fb: f64, db: f64) -> Option<f64> {
    if !fb.is_finite() || !db.is_finite() {
        return None;
    }
    let d1 = da + db - 3.0 * (fa - fb) / (a - b);
    let disc = d1 * d1 - da * db;
    if disc < 0.0 {
        return None;
    }
    let d2 = (b - a).signum() * disc.sqrt();
    let t = b - (b - a) * (db + d2 - d1) / (db - da + 2.0 * d2);
    t.is_finite().then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimizes_rosenbrock_to_its_known_minimum() {
        let mut x = vec![-1.2, 1.0, -1.2, 1.0];
        let f = |x: &[f64], g: &mut [f64]| {
            let mut v = 0.0;
            g.iter_mut().for_each(|x| *x = 0.0);
            for i in 0..x.len() - 1 {
                let a = x[i + 1] - x[i] * x[i];
                let b = 1.0 - x[i];
                v += 100.0 * a * a + b * b;
                g[i] += -400.0 * x[i] * a - 2.0 * b;
                g[i + 1] += 200.0 * a;
            }
            v
        };
        let r = minimize(
            &mut x,
            f,
            &LbfgsOptions {
                max_iterations: 500,
                ..Default::default()
            },
        );
        assert_eq!(r.stop, Stop::Gradient, "{r:?}");
        for xi in &x {
            assert!((xi - 1.0).abs() < 1e-6, "{x:?}");
        }
        assert!(r.iterations < 200, "{r:?}");
    }

    #[test]
    fn solves_a_badly_scaled_quadratic() {
        // Curvatures spread over three decades.
        let n = 30;
        let diag: Vec<f64> = (0..n)
            .map(|i| 10f64.powf(3.0 * i as f64 / (n - 1) as f64))
            .collect();
        let mut x = vec![1.0; n];
        let f = |x: &[f64], g: &mut [f64]| {
            let mut v = 0.0;
            for i in 0..x.len() {
                g[i] = diag[i] * (x[i] - i as f64);
                v += 0.5 * diag[i] * (x[i] - i as f64).powi(2);
            }
            v
        };
        let r = minimize(
            &mut x,
            f,
            &LbfgsOptions {
                gradient_tolerance: 1e-9,
                ..Default::default()
            },
        );
        assert_eq!(r.stop, Stop::Gradient, "{r:?}");
        for (i, xi) in x.iter().enumerate() {
            assert!((xi - i as f64).abs() < 1e-6, "x[{i}] = {xi}");
        }
    }
}
