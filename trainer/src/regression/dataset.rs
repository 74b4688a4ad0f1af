//! Training samples for the regression: states, targets, optimal controls and gains, turned
//! into normalized network inputs and outputs (paper section III-C).
//!
//! Normalization: every input feature and every output is shifted by its mean and divided by its
//! standard deviation over the dataset (a deviation below 1e-8, a constant feature such as the
//! planar arm's height, is replaced by 1). The gains are transformed to match, in units of one
//! standard deviation of each state coordinate: with `σ_x` the deviation of each state
//! coordinate, the tangent target is `K̂ = diag(1/σ_u)·K·diag(σ_x)` and the input tangent
//! `G = diag(1/σ_z)·(∂z/∂x)·diag(σ_x)`, so that `J_N·G = diag(1/σ_u)·(∂u/∂x)·diag(σ_x)` is what
//! the network's Jacobian is compared with. That makes α dimensionless.

use msgs::policy::{FeatureMap, Normalization};

/// One training sample in robot units.
#[derive(Debug, Clone, PartialEq)]
pub struct RawSample {
    pub q: Vec<f64>,
    pub v: Vec<f64>,
    pub target: [f64; 3],
    /// The target's velocity at this sample (zero for a still target).
    pub target_velocity: [f64; 3],
    /// Optimal control.
    pub u: Vec<f64>,
    /// Optimal gain `∂u/∂(q, v)`, row-major `controls × 2n`.
    pub gain: Vec<f64>,
}

impl RawSample {
    /// The target as the features read it.
    pub fn goal(&self) -> msgs::policy::TargetState {
        msgs::policy::TargetState {
            position: self.target,
            velocity: self.target_velocity,
        }
    }
}

/// Normalized samples, stored flat for the loss kernel.
#[derive(Debug, Clone)]
pub struct Dataset {
    n_in: usize,
    n_out: usize,
    d: usize,
    inputs: Vec<f64>,
    input_tangents: Vec<f64>,
    targets: Vec<f64>,
    gain_targets: Vec<f64>,
    /// Standard deviation of each state coordinate (q then v).
    pub state_std: Vec<f64>,
}

fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count().max(1) as f64;
    let mean = values.clone().sum::<f64>() / n;
    let var = values.map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let std = var.sqrt();
    (mean, if std > 1e-8 { std } else { 1.0 })
}

/// Mean and deviation of every feature and output over the samples.
pub fn fit_normalization(raw: &[RawSample], fmap: &FeatureMap) -> Normalization {
    let w = fmap.width();
    let mut s = fmap.scratch();
    let mut z = vec![0.0; w * raw.len()];
    for (i, r) in raw.iter().enumerate() {
        fmap.eval(
            &r.q,
            &r.v,
            &r.goal(),
            &mut z[i * w..(i + 1) * w],
            None,
            &mut s,
        );
    }
    let (input_mean, input_std) = (0..w)
        .map(|k| mean_std(z.iter().skip(k).step_by(w).copied()))
        .unzip();
    let m = raw.first().map_or(0, |r| r.u.len());
    let (output_mean, output_std) = (0..m).map(|k| mean_std(raw.iter().map(|r| r.u[k]))).unzip();
    Normalization {
        input_mean,
        input_std,
        output_mean,
        output_std,
    }
}

/// Standard deviation of each state coordinate (q then v) over the samples.
pub fn state_std(raw: &[RawSample]) -> Vec<f64> {
    let nx = raw.first().map_or(0, |r| r.q.len());
    (0..2 * nx)
        .map(|c| {
            mean_std(
                raw.iter()
                    .map(|r| if c < nx { r.q[c] } else { r.v[c - nx] }),
            )
            .1
        })
        .collect()
}

impl Dataset {
    /// Normalizes the samples with `norm` (from [`fit_normalization`] on the same or other
    /// samples), the gains in units of the state deviations of these samples
    /// ([`state_std`]).
    pub fn build(raw: &[RawSample], fmap: &FeatureMap, norm: &Normalization) -> Dataset {
        Self::build_with_state_std(raw, fmap, norm, &state_std(raw))
    }

    /// [`Dataset::build`] with the state deviations given, not measured on `raw`: a caller that
    /// refits on moving samples (ADMM's `X^R`) keeps the gain loss's weighting fixed this way.
    pub fn build_with_state_std(
        raw: &[RawSample],
        fmap: &FeatureMap,
        norm: &Normalization,
        state_std: &[f64],
    ) -> Dataset {
        let n_in = fmap.width();
        let n_out = norm.output_mean.len();
        let nx = raw.first().map_or(0, |r| r.q.len());
        let d = 2 * nx;
        assert_eq!(state_std.len(), d, "one deviation per state coordinate");
        let state_std = state_std.to_vec();
        let mut ds = Dataset {
            n_in,
            n_out,
            d,
            inputs: vec![0.0; raw.len() * n_in],
            input_tangents: vec![0.0; raw.len() * n_in * d],
            targets: vec![0.0; raw.len() * n_out],
            gain_targets: vec![0.0; raw.len() * n_out * d],
            state_std,
        };
        let mut s = fmap.scratch();
        let mut dz = vec![0.0; n_in * d];
        for (i, r) in raw.iter().enumerate() {
            let z = &mut ds.inputs[i * n_in..(i + 1) * n_in];
            fmap.eval(&r.q, &r.v, &r.goal(), z, Some(&mut dz), &mut s);
            for k in 0..n_in {
                z[k] = (z[k] - norm.input_mean[k]) / norm.input_std[k];
            }
            let g = &mut ds.input_tangents[i * n_in * d..(i + 1) * n_in * d];
            for k in 0..n_in {
                for c in 0..d {
                    g[k * d + c] = dz[k * d + c] * ds.state_std[c] / norm.input_std[k];
                }
            }
            for o in 0..n_out {
                ds.targets[i * n_out + o] = (r.u[o] - norm.output_mean[o]) / norm.output_std[o];
                for c in 0..d {
                    ds.gain_targets[(i * n_out + o) * d + c] =
                        r.gain[o * d + c] * ds.state_std[c] / norm.output_std[o];
                }
            }
        }
        ds
    }

    pub fn len(&self) -> usize {
        self.inputs.len() / self.n_in.max(1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn inputs(&self) -> usize {
        self.n_in
    }
    pub fn outputs(&self) -> usize {
        self.n_out
    }
    /// Number of tangent directions, `2n`.
    pub fn tangent_dim(&self) -> usize {
        self.d
    }
    pub fn input(&self, i: usize) -> &[f64] {
        &self.inputs[i * self.n_in..(i + 1) * self.n_in]
    }
    pub fn input_tangent(&self, i: usize) -> &[f64] {
        let s = self.n_in * self.d;
        &self.input_tangents[i * s..(i + 1) * s]
    }
    pub fn target(&self, i: usize) -> &[f64] {
        &self.targets[i * self.n_out..(i + 1) * self.n_out]
    }
    /// Replaces sample `i`'s (normalized) control target.
    pub fn set_target(&mut self, i: usize, u: &[f64]) {
        self.targets[i * self.n_out..(i + 1) * self.n_out].copy_from_slice(u);
    }
    pub fn gain_target(&self, i: usize) -> &[f64] {
        let s = self.n_out * self.d;
        &self.gain_targets[i * s..(i + 1) * s]
    }
}
