//! The policy network and the tangent-propagation loss of eq. (8), with its exact gradient.
//!
//! Fully connected, softplus hidden units, linear outputs. For each sample the loss is
//! `½‖N(ẑ) − û‖² + (α/2)‖∂N/∂x − K̂‖²_F`, where `∂N/∂x = J_N(ẑ)·G` is the network's Jacobian
//! with respect to the (normalized) robot state, `G` the sample's feature Jacobian and `K̂` the
//! normalized optimal gains. The Jacobian is propagated forward as `D = 2n` tangent columns, and
//! the gradient with respect to the weights comes from back-propagating through both the primal
//! and the tangent pass (Simard et al., tangent propagation).
//!
//! Parameters are one flat vector: for each layer, `W` (`outputs × inputs`, row-major) then `b`.

use rayon::prelude::*;

use super::dataset::Dataset;
use msgs::policy::{sigmoid, softplus};

/// Layer widths, input first: `[n_in, hidden…, n_out]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Architecture {
    pub widths: Vec<usize>,
}

impl Architecture {
    pub fn new(inputs: usize, hidden: &[usize], outputs: usize) -> Self {
        let mut widths = vec![inputs];
        widths.extend_from_slice(hidden);
        widths.push(outputs);
        Architecture { widths }
    }
    pub fn layers(&self) -> usize {
        self.widths.len() - 1
    }
    /// Offset of layer `l`'s weights in the parameter vector (its bias follows them).
    pub fn offset(&self, l: usize) -> usize {
        (0..l)
            .map(|k| self.widths[k + 1] * (self.widths[k] + 1))
            .sum()
    }
    pub fn parameter_count(&self) -> usize {
        self.offset(self.layers())
    }
    /// Glorot-uniform weights and zero biases from a seed.
    pub fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut p = vec![0.0; self.parameter_count()];
        for l in 0..self.layers() {
            let (fi, fo) = (self.widths[l], self.widths[l + 1]);
            let limit = (6.0 / (fi + fo) as f64).sqrt();
            let o = self.offset(l);
            for w in &mut p[o..o + fi * fo] {
                *w = rng.random_range(-limit..limit);
            }
        }
        p
    }
}

/// The two terms of the loss (means over samples).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    /// `½‖N − û‖²`, mean over samples.
    pub control: f64,
    /// `½‖∂N/∂x − K̂‖²`, mean over samples (not multiplied by α).
    pub gains: f64,
}

impl LossTerms {
    pub fn total(&self, alpha: f64) -> f64 {
        self.control + alpha * self.gains
    }
}

/// Per-thread scratch: every buffer a sample needs, allocated once per chunk.
struct Scratch {
    /// Per layer `l = 0..=L`: activations `h_l` (h_0 = input; for the output layer, a_L).
    h: Vec<Vec<f64>>,
    /// Tangents `Ḣ_l` (`width × D`).
    ht: Vec<Vec<f64>>,
    /// Pre-activation tangents `Ȧ_l` of hidden layers, and σ', σ''.
    at: Vec<Vec<f64>>,
    s1: Vec<Vec<f64>>,
    s2: Vec<Vec<f64>>,
    /// Back-propagated errors for the current layer and the one below.
    da: Vec<f64>,
    dat: Vec<f64>,
    dh: Vec<f64>,
    dht: Vec<f64>,
    grad: Vec<f64>,
    terms: LossTerms,
}

impl Scratch {
    fn new(arch: &Architecture, d: usize) -> Self {
        let w = &arch.widths;
        let max = *w.iter().max().expect("widths");
        Scratch {
            h: w.iter().map(|&k| vec![0.0; k]).collect(),
            ht: w.iter().map(|&k| vec![0.0; k * d]).collect(),
            at: w.iter().map(|&k| vec![0.0; k * d]).collect(),
            s1: w.iter().map(|&k| vec![0.0; k]).collect(),
            s2: w.iter().map(|&k| vec![0.0; k]).collect(),
            da: vec![0.0; max],
            dat: vec![0.0; max * d],
            dh: vec![0.0; max],
            dht: vec![0.0; max * d],
            grad: vec![0.0; arch.parameter_count()],
            terms: LossTerms::default(),
        }
    }
}

/// Loss terms and, when `grad` is given, the gradient of `control + α·gains` with respect to
/// the parameters. Parallel over samples (rayon); no allocation per sample.
pub fn loss_and_gradient(
    arch: &Architecture,
    params: &[f64],
    data: &Dataset,
    alpha: f64,
    grad: Option<&mut [f64]>,
) -> LossTerms {
    let n = data.len();
    if n == 0 {
        if let Some(g) = grad {
            g.iter_mut().for_each(|x| *x = 0.0);
        }
        return LossTerms::default();
    }
    let want_grad = grad.is_some();
    let tangents = alpha > 0.0;
    let d = data.tangent_dim();
    // Chunks big enough to amortize the scratch, small enough to balance two to many cores.
    let chunk = (n / (4 * rayon::current_num_threads()).max(1)).clamp(64, 4096);
    let parts: Vec<Scratch> = (0..n)
        .into_par_iter()
        .step_by(chunk)
        .map(|start| {
            let mut s = Scratch::new(arch, d);
            for i in start..(start + chunk).min(n) {
                sample(arch, params, data, i, alpha, tangents, want_grad, &mut s);
            }
            s
        })
        .collect();
    let mut terms = LossTerms::default();
    for p in &parts {
        terms.control += p.terms.control;
        terms.gains += p.terms.gains;
    }
    let inv = 1.0 / n as f64;
    terms.control *= inv;
    terms.gains *= inv;
    if let Some(g) = grad {
        g.iter_mut().for_each(|x| *x = 0.0);
        for p in &parts {
            for (gi, pi) in g.iter_mut().zip(&p.grad) {
                *gi += pi;
            }
        }
        g.iter_mut().for_each(|x| *x *= inv);
    }
    terms
}

/// One sample's loss, accumulated into the scratch (and its gradient, with `want_grad`).
#[allow(clippy::too_many_arguments)]
#[inline]
fn sample(
    arch: &Architecture,
    params: &[f64],
    data: &Dataset,
    idx: usize,
    alpha: f64,
    tangents: bool,
    want_grad: bool,
    s: &mut Scratch,
) {
    let w = &arch.widths;
    let nl = arch.layers();
    let d = data.tangent_dim();
    s.h[0].copy_from_slice(data.input(idx));
    if tangents {
        s.ht[0].copy_from_slice(data.input_tangent(idx));
    }
    // Forward.
    for l in 1..=nl {
        let (fi, fo) = (w[l - 1], w[l]);
        let o = arch.offset(l - 1);
        let wm = &params[o..o + fi * fo];
        let b = &params[o + fi * fo..o + fi * fo + fo];
        let (lo, hi) = s.h.split_at_mut(l);
        let (input, out) = (&lo[l - 1], &mut hi[0]);
        for r in 0..fo {
            let row = &wm[r * fi..(r + 1) * fi];
            let mut a = b[r];
            for c in 0..fi {
                a += row[c] * input[c];
            }
            if l < nl {
                let sg = sigmoid(a);
                s.s1[l][r] = sg;
                s.s2[l][r] = sg * (1.0 - sg);
                out[r] = softplus(a);
            } else {
                out[r] = a;
            }
        }
        if tangents {
            let (lo, hi) = s.ht.split_at_mut(l);
            let (tin, tout) = (&lo[l - 1], &mut hi[0]);
            let at = &mut s.at[l];
            for r in 0..fo {
                let row = &wm[r * fi..(r + 1) * fi];
                let acc = &mut at[r * d..(r + 1) * d];
                acc.iter_mut().for_each(|x| *x = 0.0);
                for c in 0..fi {
                    let wrc = row[c];
                    let t = &tin[c * d..(c + 1) * d];
                    for k in 0..d {
                        acc[k] += wrc * t[k];
                    }
                }
                let scale = if l < nl { s.s1[l][r] } else { 1.0 };
                for k in 0..d {
                    tout[r * d + k] = scale * acc[k];
                }
            }
        }
    }
    // Output errors.
    let no = w[nl];
    let y = data.target(idx);
    let mut lc = 0.0;
    for r in 0..no {
        let e = s.h[nl][r] - y[r];
        s.da[r] = e;
        lc += 0.5 * e * e;
    }
    s.terms.control += lc;
    if tangents {
        let k = data.gain_target(idx);
        let mut lg = 0.0;
        for i in 0..no * d {
            let e = s.ht[nl][i] - k[i];
            s.dat[i] = alpha * e;
            lg += 0.5 * e * e;
        }
        s.terms.gains += lg;
    }
    if !want_grad {
        return;
    }
    // Backward through layers L … 1.
    for l in (1..=nl).rev() {
        let (fi, fo) = (w[l - 1], w[l]);
        let o = arch.offset(l - 1);
        let wm = &params[o..o + fi * fo];
        let (gw, gb) = s.grad[o..o + fi * fo + fo].split_at_mut(fi * fo);
        let hin = &s.h[l - 1];
        for r in 0..fo {
            let dar = s.da[r];
            gb[r] += dar;
            let grow = &mut gw[r * fi..(r + 1) * fi];
            for c in 0..fi {
                grow[c] += dar * hin[c];
            }
            if tangents {
                let dat = &s.dat[r * d..(r + 1) * d];
                let tin = &s.ht[l - 1];
                for c in 0..fi {
                    let t = &tin[c * d..(c + 1) * d];
                    let mut acc = 0.0;
                    for k in 0..d {
                        acc += dat[k] * t[k];
                    }
                    grow[c] += acc;
                }
            }
        }
        if l == 1 {
            break;
        }
        // δh = Wᵀ δa, δḢ = Wᵀ δȦ, then through the softplus of layer l − 1.
        for c in 0..fi {
            s.dh[c] = 0.0;
        }
        if tangents {
            s.dht[..fi * d].iter_mut().for_each(|x| *x = 0.0);
        }
        for r in 0..fo {
            let row = &wm[r * fi..(r + 1) * fi];
            let dar = s.da[r];
            for c in 0..fi {
                s.dh[c] += row[c] * dar;
            }
            if tangents {
                for c in 0..fi {
                    let wrc = row[c];
                    for k in 0..d {
                        s.dht[c * d + k] += wrc * s.dat[r * d + k];
                    }
                }
            }
        }
        let lb = l - 1;
        for c in 0..fi {
            let mut da = s.s1[lb][c] * s.dh[c];
            if tangents {
                let mut cross = 0.0;
                for k in 0..d {
                    let g = s.dht[c * d + k];
                    cross += g * s.at[lb][c * d + k];
                    s.dat[c * d + k] = s.s1[lb][c] * g;
                }
                da += s.s2[lb][c] * cross;
            }
            s.da[c] = da;
        }
    }
}
