//! Policy regression (paper section III-C, eq. 8): fit one small network to the optimal
//! controls and, with tangent propagation, to the optimal feedback gains.

pub mod dataset;
pub mod lbfgs;
pub mod network;

use std::time::Instant;

pub use dataset::{fit_normalization, state_std, Dataset, RawSample};
pub use lbfgs::{LbfgsOptions, LbfgsReport, Stop};
pub use network::{loss_and_gradient, Architecture, LossTerms};

/// How to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Weight α of the gain term of eq. (8); 0 fits the controls only.
    pub alpha: f64,
    pub lbfgs: LbfgsOptions,
}

/// What the fit did.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    pub terms: LossTerms,
    pub lbfgs: LbfgsReport,
    pub seconds: f64,
}

/// Fits the network to the dataset by L-BFGS, starting from `params` (a fresh initialization,
/// or the previous network to warm-start), which are overwritten.
pub fn fit(
    arch: &Architecture,
    params: &mut [f64],
    data: &Dataset,
    opts: &FitOptions,
) -> FitReport {
    let start = Instant::now();
    let alpha = opts.alpha;
    let report = lbfgs::minimize(
        params,
        |p, g| loss_and_gradient(arch, p, data, alpha, Some(g)).total(alpha),
        &opts.lbfgs,
    );
    // Always report both terms, including the gain error of a controls-only fit.
    let terms = loss_and_gradient(arch, params, data, 1.0, None);
    FitReport {
        terms,
        lbfgs: report,
        seconds: start.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests;
