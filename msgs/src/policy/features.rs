//! The input features of a policy: the same code builds the training inputs in the trainer
//! and the network inputs on the robot, so the two cannot drift apart.

use super::{Feature, KinematicChain};

/// Computes the raw feature vector `z(q, v, target)` and its Jacobian `∂z/∂(q, v)`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    joints: usize,
    features: Vec<Feature>,
    chain: Option<KinematicChain>,
    /// For each chain joint, its index among the state joints.
    chain_index: Vec<usize>,
    /// For each joint the `sin_cos` and `positions` features name (in feature order), its index
    /// among the state joints ([`super::named_indices`]).
    named: Vec<usize>,
    /// For each `task_error_in` feature (in feature order), the chain position of the joint
    /// whose frame it is expressed in ([`super::frame_indices`]).
    frames: Vec<usize>,
}

/// Buffers for [`FeatureMap::eval`].
#[derive(Debug, Clone)]
pub struct FeatureScratch {
    q: Vec<f64>,
    jac: Vec<[f64; 3]>,
    axes: Vec<[f64; 3]>,
}

impl FeatureMap {
    /// `chain_index[j]` is the state index of chain joint `j`; the chain must be present if a
    /// feature needs it (checked by [`super::Policy::new`]).
    pub fn new(
        joints: usize,
        features: Vec<Feature>,
        chain: Option<KinematicChain>,
        chain_index: Vec<usize>,
    ) -> Self {
        let frames = chain
            .as_ref()
            .and_then(|c| super::frame_indices(&features, c).ok())
            .unwrap_or_default();
        FeatureMap {
            joints,
            features,
            chain,
            chain_index,
            named: Vec::new(),
            frames,
        }
    }

    /// The map of `features` over the state joints `joints`, every index resolved by name: the
    /// chain's joints ([`super::chain_indices`]) and those the `sin_cos` and `positions` features
    /// name ([`super::named_indices`]). The one constructor for features that name joints.
    pub fn for_joints(
        joints: &[String],
        features: Vec<Feature>,
        chain: Option<KinematicChain>,
    ) -> Result<Self, String> {
        let chain_index = super::chain_indices(joints, &features, chain.as_ref())?;
        let named = super::named_indices(joints, &features)?;
        Ok(FeatureMap {
            named,
            ..FeatureMap::new(joints.len(), features, chain, chain_index)
        })
    }

    /// Number of features.
    pub fn width(&self) -> usize {
        self.features.iter().map(|f| f.width(self.joints)).sum()
    }

    pub fn scratch(&self) -> FeatureScratch {
        let nc = self.chain_index.len();
        FeatureScratch {
            q: vec![0.0; nc],
            jac: vec![[0.0; 3]; nc],
            axes: vec![[0.0; 3]; nc],
        }
    }

    /// Writes `z` (length [`FeatureMap::width`]) and, if given, `dz = ∂z/∂(q, v)` (row-major
    /// `width × 2n`, overwritten). Inputs must have been checked for size.
    pub fn eval(
        &self,
        q: &[f64],
        v: &[f64],
        target: &[f64; 3],
        z: &mut [f64],
        mut dz: Option<&mut [f64]>,
        s: &mut FeatureScratch,
    ) {
        let n = self.joints;
        let d = 2 * n;
        if let Some(dz) = dz.as_deref_mut() {
            dz.iter_mut().for_each(|x| *x = 0.0);
        }
        let mut k = 0;
        let mut named = self.named.iter();
        let mut frames = self.frames.iter();
        for f in &self.features {
            match f {
                Feature::JointPositions | Feature::JointVelocities => {
                    let (src, col0) = if *f == Feature::JointPositions {
                        (q, 0)
                    } else {
                        (v, n)
                    };
                    z[k..k + n].copy_from_slice(src);
                    if let Some(dz) = dz.as_deref_mut() {
                        for i in 0..n {
                            dz[(k + i) * d + col0 + i] = 1.0;
                        }
                    }
                }
                Feature::TaskPoint | Feature::TaskError => {
                    let chain = self
                        .chain
                        .as_ref()
                        .expect("validated: task_point and task_error have a chain");
                    for (cq, &i) in s.q.iter_mut().zip(&self.chain_index) {
                        *cq = q[i];
                    }
                    let p = chain.point_and_jacobian(&s.q, &mut s.jac);
                    z[k..k + 3].copy_from_slice(&p);
                    if *f == Feature::TaskError {
                        for c in 0..3 {
                            z[k + c] -= target[c];
                        }
                    }
                    if let Some(dz) = dz.as_deref_mut() {
                        for c in 0..3 {
                            for (j, &i) in self.chain_index.iter().enumerate() {
                                dz[(k + c) * d + i] += s.jac[j][c];
                            }
                        }
                    }
                }
                Feature::TaskErrorIn(_) => {
                    let chain = self
                        .chain
                        .as_ref()
                        .expect("validated: task_error_in has a chain");
                    let &kf = frames
                        .next()
                        .expect("validated: task_error_in names a chain joint");
                    for (cq, &i) in s.q.iter_mut().zip(&self.chain_index) {
                        *cq = q[i];
                    }
                    let p = chain.point_and_jacobian(&s.q, &mut s.jac);
                    let e = [p[0] - target[0], p[1] - target[1], p[2] - target[2]];
                    let r = chain.frame_rotation(&s.q, kf, &mut s.axes);
                    // z = Rᵀ e; ∂z/∂q_j = Rᵀ (∂p/∂q_j − a_j × e) for a revolute j ≤ k (the
                    // frame turns with it), Rᵀ ∂p/∂q_j otherwise.
                    let rt = |x: [f64; 3]| -> [f64; 3] {
                        std::array::from_fn(|c| (0..3).map(|m| r[m][c] * x[m]).sum())
                    };
                    z[k..k + 3].copy_from_slice(&rt(e));
                    if let Some(dz) = dz.as_deref_mut() {
                        for (j, &i) in self.chain_index.iter().enumerate() {
                            let mut col = s.jac[j];
                            if j <= kf && chain.joints[j].kind == super::JointType::Revolute {
                                let a = s.axes[j];
                                let ae = [
                                    a[1] * e[2] - a[2] * e[1],
                                    a[2] * e[0] - a[0] * e[2],
                                    a[0] * e[1] - a[1] * e[0],
                                ];
                                for c in 0..3 {
                                    col[c] -= ae[c];
                                }
                            }
                            let col = rt(col);
                            for c in 0..3 {
                                dz[(k + c) * d + i] += col[c];
                            }
                        }
                    }
                }
                Feature::Target => z[k..k + 3].copy_from_slice(target),
                Feature::SinCos(joints) => {
                    for (j, &i) in named.by_ref().take(joints.len()).enumerate() {
                        let (sn, cs) = q[i].sin_cos();
                        z[k + 2 * j] = sn;
                        z[k + 2 * j + 1] = cs;
                        if let Some(dz) = dz.as_deref_mut() {
                            dz[(k + 2 * j) * d + i] = cs;
                            dz[(k + 2 * j + 1) * d + i] = -sn;
                        }
                    }
                }
                Feature::Positions(joints) => {
                    for (j, &i) in named.by_ref().take(joints.len()).enumerate() {
                        z[k + j] = q[i];
                        if let Some(dz) = dz.as_deref_mut() {
                            dz[(k + j) * d + i] = 1.0;
                        }
                    }
                }
            }
            k += f.width(n);
        }
    }
}
