//! The policy network and the tangent-propagation loss of eq. (8), with its exact gradient.
//!
//! Fully connected, softplus hidden units, linear outputs. For each sample the loss is
//! `½‖N(ẑ) − û‖² + (α/2)‖∂N/∂x − K̂‖²_F`, where `∂N/∂x = J_N(ẑ)·G` is the network's Jacobian
//! with respect to the (normalized) robot state, `G` the sample's feature Jacobian and `K̂` the
//! normalized optimal gains. The Jacobian is propagated forward as `D = 2n` tangent columns, and
//! the gradient with respect to the weights comes from back-propagating through both the primal
//! and the tangent pass (Simard et al., tangent propagation).
//!
//! Per sample and layer: forward `a_l = W_l h_{l−1} + b_l`, `h_l = softplus(a_l)`,
//! `Ȧ_l = W_l Ḣ_{l−1}`, `Ḣ_l = σ(a_l) ⊙ Ȧ_l`; backward, with `δa`, `δȦ` the errors at layer `l`:
//! `∂W_l += δa h_{l−1}ᵀ + δȦ Ḣ_{l−1}ᵀ`, `δḢ = W_lᵀ δȦ`, `δȦ_{l−1} = σ ⊙ δḢ`,
//! `δa_{l−1} = σ ⊙ W_lᵀ δa + σ(1 − σ) ⊙ Σ_d δḢ_d ⊙ Ȧ_{l−1,d}`.
//!
//! Parameters are one flat vector: for each layer, `W` (`outputs × inputs`, row-major) then `b`.

use nalgebra::{DMatrix, DMatrixView};
use rayon::prelude::*;

use super::dataset::Dataset;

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

/// Samples per block: each block's layers are evaluated as matrix products.
const BLOCK: usize = 128;
/// Runs of blocks evaluated in parallel (each with its own scratch): the most threads used.
const RUNS: usize = 4;

/// Per-task scratch: the block matrices, allocated once per rayon job, reused for every block.
/// Layouts are column-major (nalgebra): activations `B × width` (a row per sample), tangents
/// `(B·D) × width` (a row per sample and tangent direction, direction fastest).
struct Scratch {
    /// Per layer `l = 0..=L`: `h_l` (`h_0` = inputs; for the output layer, `a_L`).
    h: Vec<DMatrix<f64>>,
    /// Tangents `Ḣ_l`.
    ht: Vec<DMatrix<f64>>,
    /// Pre-activation tangents `Ȧ_l`, and σ'(a_l), σ''(a_l) of hidden layers.
    at: Vec<DMatrix<f64>>,
    s1: Vec<DMatrix<f64>>,
    s2: Vec<DMatrix<f64>>,
    /// Errors back-propagated to layer `l`'s pre-activations, and their tangents.
    da: Vec<DMatrix<f64>>,
    dat: Vec<DMatrix<f64>>,
    /// `W_l` as an `outputs × inputs` column-major matrix (the parameters hold `W_lᵀ` so).
    w: Vec<DMatrix<f64>>,
    grad: Vec<f64>,
    terms: LossTerms,
}

impl Scratch {
    fn new(arch: &Architecture, params: &[f64], d: usize) -> Self {
        let w = &arch.widths;
        let mats = |rows: usize| {
            w.iter()
                .map(|&k| DMatrix::zeros(rows, k))
                .collect::<Vec<_>>()
        };
        Scratch {
            h: mats(BLOCK),
            ht: mats(BLOCK * d),
            at: mats(BLOCK * d),
            s1: mats(BLOCK),
            s2: mats(BLOCK),
            da: mats(BLOCK),
            dat: mats(BLOCK * d),
            w: (0..arch.layers())
                .map(|l| weight_t(arch, params, l).transpose())
                .collect(),
            grad: vec![0.0; arch.parameter_count()],
            terms: LossTerms::default(),
        }
    }
}

/// `W_lᵀ` (`inputs × outputs`): the row-major `W_l` of the parameter vector read column-major.
fn weight_t<'a>(arch: &Architecture, params: &'a [f64], l: usize) -> DMatrixView<'a, f64> {
    let (fi, fo) = (arch.widths[l], arch.widths[l + 1]);
    let o = arch.offset(l);
    DMatrixView::from_slice(&params[o..o + fi * fo], fi, fo)
}

/// Loss terms and, when `grad` is given, the gradient of `control + α·gains` with respect to
/// the parameters. Blocks of samples are evaluated as matrix products (BLAS-like kernels of
/// `matrixmultiply` through nalgebra), blocks in parallel (rayon); nothing is allocated per
/// sample or per block.
pub fn loss_and_gradient(
    arch: &Architecture,
    params: &[f64],
    data: &Dataset,
    alpha: f64,
    grad: Option<&mut [f64]>,
) -> LossTerms {
    let n = data.len();
    let want_grad = grad.is_some();
    let tangents = alpha > 0.0;
    let d = data.tangent_dim();
    let blocks = n.div_ceil(BLOCK);
    // A fixed partition of the blocks into contiguous runs, each summed in order, and the runs
    // summed in order: the result is bit-for-bit the same whatever the thread count or the
    // scheduling (a `fold` would split where work-stealing happens to, and the floating-point
    // sums, and so the whole L-BFGS path, would differ from run to run).
    let runs = blocks.clamp(1, RUNS);
    let per_run = blocks.div_ceil(runs);
    let parts: Vec<Scratch> = (0..runs)
        .into_par_iter()
        .map(|run| {
            let mut s = Scratch::new(arch, params, d);
            for b in run * per_run..((run + 1) * per_run).min(blocks) {
                let start = b * BLOCK;
                block(
                    arch,
                    params,
                    data,
                    start,
                    (start + BLOCK).min(n),
                    alpha,
                    tangents,
                    want_grad,
                    &mut s,
                );
            }
            s
        })
        .collect();
    let mut terms = LossTerms::default();
    for p in &parts {
        terms.control += p.terms.control;
        terms.gains += p.terms.gains;
    }
    let inv = if n > 0 { 1.0 / n as f64 } else { 0.0 };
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

/// `C += Aᵀ B` over the first `rows` rows of column-major `A` (`rows × m`) and `B` (`rows × n`),
/// into column-major `C` (`m × n`): the transpose is a stride, not a copy.
fn gemm_tn(a: &DMatrix<f64>, b: &DMatrix<f64>, rows: usize, c: &mut [f64]) {
    let (m, n) = (a.ncols(), b.ncols());
    let (lda, ldb) = (a.nrows() as isize, b.nrows() as isize);
    debug_assert_eq!(c.len(), m * n);
    // SAFETY: the slices hold `lda·m`, `ldb·n` and `m·n` elements and the strides stay inside
    // them: Aᵀ is m × rows with row stride lda and column stride 1, B is rows × n with column
    // stride ldb, C is m × n column-major.
    unsafe {
        matrixmultiply::dgemm(
            m,
            rows,
            n,
            1.0,
            a.as_ptr(),
            lda,
            1,
            b.as_ptr(),
            1,
            ldb,
            1.0,
            c.as_mut_ptr(),
            1,
            m as isize,
        );
    }
}

/// Softplus, its slope σ and curvature σ(1 − σ), from one exponential.
#[inline]
fn softplus_parts(a: f64) -> (f64, f64, f64) {
    let e = (-a.abs()).exp();
    let sp = a.max(0.0) + e.ln_1p();
    let sg = if a >= 0.0 {
        1.0 / (1.0 + e)
    } else {
        e / (1.0 + e)
    };
    (sp, sg, sg * (1.0 - sg))
}

/// Loss (and gradient) of samples `start..end` (at most [`BLOCK`]), accumulated into `s`.
#[allow(clippy::too_many_arguments)]
fn block(
    arch: &Architecture,
    params: &[f64],
    data: &Dataset,
    start: usize,
    end: usize,
    alpha: f64,
    tangents: bool,
    want_grad: bool,
    s: &mut Scratch,
) {
    let w = &arch.widths;
    let nl = arch.layers();
    let d = data.tangent_dim();
    let b = end - start;
    let bd = b * d;
    // Inputs and input tangents; rows past `b` stay zero and contribute nothing.
    for (r, i) in (start..end).enumerate() {
        let z = data.input(i);
        for c in 0..w[0] {
            s.h[0][(r, c)] = z[c];
        }
        if tangents {
            let g = data.input_tangent(i);
            for c in 0..w[0] {
                for k in 0..d {
                    s.ht[0][(r * d + k, c)] = g[c * d + k];
                }
            }
        }
    }
    // Forward: a_l = h_{l−1} W_lᵀ + b_l, Ȧ_l = Ḣ_{l−1} W_lᵀ.
    for l in 1..=nl {
        let wt = weight_t(arch, params, l - 1);
        let o = arch.offset(l - 1) + w[l - 1] * w[l];
        let bias = &params[o..o + w[l]];
        let (lo, hi) = s.h.split_at_mut(l);
        let (hin, hout) = (&lo[l - 1], &mut hi[0]);
        hout.rows_mut(0, b).gemm(1.0, &hin.rows(0, b), &wt, 0.0);
        if tangents {
            let (lo, _) = s.ht.split_at(l);
            s.at[l]
                .rows_mut(0, bd)
                .gemm(1.0, &lo[l - 1].rows(0, bd), &wt, 0.0);
        }
        let rows = hout.nrows();
        for c in 0..w[l] {
            let hc = &mut hout.as_mut_slice()[c * rows..c * rows + b];
            if l < nl {
                let s1c = &mut s.s1[l].as_mut_slice()[c * rows..c * rows + b];
                let s2c = &mut s.s2[l].as_mut_slice()[c * rows..c * rows + b];
                for r in 0..b {
                    let (sp, sg, cv) = softplus_parts(hc[r] + bias[c]);
                    hc[r] = sp;
                    s1c[r] = sg;
                    s2c[r] = cv;
                }
            } else {
                for x in hc.iter_mut() {
                    *x += bias[c];
                }
            }
        }
        if tangents {
            let trows = s.at[l].nrows();
            let (at, ht) = (&s.at[l], &mut s.ht[l]);
            for c in 0..w[l] {
                let atc = &at.as_slice()[c * trows..c * trows + bd];
                let htc = &mut ht.as_mut_slice()[c * trows..c * trows + bd];
                if l < nl {
                    let s1c = &s.s1[l].as_slice()[c * rows..c * rows + b];
                    for (r, sg) in s1c.iter().enumerate() {
                        for k in 0..d {
                            htc[r * d + k] = sg * atc[r * d + k];
                        }
                    }
                } else {
                    htc.copy_from_slice(atc);
                }
            }
        }
    }
    // Output errors.
    let no = w[nl];
    for (r, i) in (start..end).enumerate() {
        let y = data.target(i);
        for c in 0..no {
            let e = s.h[nl][(r, c)] - y[c];
            s.da[nl][(r, c)] = e;
            s.terms.control += 0.5 * e * e;
        }
        if tangents {
            let kt = data.gain_target(i);
            for c in 0..no {
                for k in 0..d {
                    let e = s.ht[nl][(r * d + k, c)] - kt[c * d + k];
                    s.dat[nl][(r * d + k, c)] = alpha * e;
                    s.terms.gains += 0.5 * e * e;
                }
            }
        }
    }
    if !want_grad {
        return;
    }
    // Backward.
    for l in (1..=nl).rev() {
        let (fi, fo) = (w[l - 1], w[l]);
        let o = arch.offset(l - 1);
        {
            // ∂/∂W_lᵀ = h_{l−1}ᵀ δa_l + Ḣ_{l−1}ᵀ δȦ_l; ∂/∂b_l = Σ_rows δa_l.
            let (gw, gb) = s.grad[o..o + fi * fo + fo].split_at_mut(fi * fo);
            gemm_tn(&s.h[l - 1], &s.da[l], b, gw);
            if tangents {
                gemm_tn(&s.ht[l - 1], &s.dat[l], bd, gw);
            }
            for c in 0..fo {
                gb[c] += s.da[l].column(c).rows(0, b).sum();
            }
        }
        if l == 1 {
            break;
        }
        // δh_{l−1} = δa_l W_l, δḢ_{l−1} = δȦ_l W_l, then through the softplus of layer l − 1.
        let lb = l - 1;
        let (dlo, dhi) = s.da.split_at_mut(l);
        dlo[lb]
            .rows_mut(0, b)
            .gemm(1.0, &dhi[0].rows(0, b), &s.w[l - 1], 0.0);
        if tangents {
            let (tlo, thi) = s.dat.split_at_mut(l);
            tlo[lb]
                .rows_mut(0, bd)
                .gemm(1.0, &thi[0].rows(0, bd), &s.w[l - 1], 0.0);
        }
        let rows = s.da[lb].nrows();
        let trows = s.dat[lb].nrows();
        for c in 0..fi {
            let s1c = &s.s1[lb].as_slice()[c * rows..c * rows + b];
            let s2c = &s.s2[lb].as_slice()[c * rows..c * rows + b];
            let dac = &mut s.da[lb].as_mut_slice()[c * rows..c * rows + b];
            if tangents {
                let atc = &s.at[lb].as_slice()[c * trows..c * trows + bd];
                let datc = &mut s.dat[lb].as_mut_slice()[c * trows..c * trows + bd];
                for r in 0..b {
                    let sg = s1c[r];
                    let mut cross = 0.0;
                    for k in 0..d {
                        let i = r * d + k;
                        cross += datc[i] * atc[i];
                        datc[i] *= sg;
                    }
                    dac[r] = sg * dac[r] + s2c[r] * cross;
                }
            } else {
                for r in 0..b {
                    dac[r] *= s1c[r];
                }
            }
        }
    }
}
