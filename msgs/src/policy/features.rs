//! The input features of a policy: the same code builds the training inputs in the trainer
//! and the network inputs on the robot, so the two cannot drift apart.

use super::{Feature, KinematicChain};

/// Computes the raw feature vector `z(q, v, target, target velocity)` and its Jacobian
/// `∂z/∂(q, v)`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    joints: usize,
    features: Vec<Feature>,
    chain: Option<KinematicChain>,
    /// For each chain joint, its index among the state joints.
    chain_index: Vec<usize>,
    /// For each joint the `sin_cos`, `positions`, `velocities` and `planar_velocity_in`
    /// features name (in feature order), its index
    /// among the state joints ([`super::named_indices`]).
    named: Vec<usize>,
    /// For each `task_error_in` feature (in feature order), the chain position of the joint
    /// whose frame it is expressed in ([`super::frame_indices`]).
    frames: Vec<usize>,
}

/// Where the target is and how fast it moves (m, m/s): what the `target`, `target_velocity`
/// and task-error features read.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetState {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
}

impl TargetState {
    /// A target that stays at `position`.
    pub fn still(position: [f64; 3]) -> TargetState {
        TargetState {
            position,
            velocity: [0.0; 3],
        }
    }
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
    /// feature needs it (checked by [`super::Policy::new`]). Features that name joints
    /// (`sin_cos`, `positions`, `task_error_in`) need [`FeatureMap::for_joints`].
    pub fn new(
        joints: usize,
        features: Vec<Feature>,
        chain: Option<KinematicChain>,
        chain_index: Vec<usize>,
    ) -> Self {
        FeatureMap {
            joints,
            features,
            chain,
            chain_index,
            named: Vec::new(),
            frames: Vec::new(),
        }
    }

    /// The map of `features` over the state joints `joints`, every index resolved by name: the
    /// chain's joints ([`super::chain_indices`]), those the `sin_cos` and `positions` features
    /// name ([`super::named_indices`]) and the frames of `task_error_in`
    /// ([`super::frame_indices`]). The one constructor for features that name joints.
    pub fn for_joints(
        joints: &[String],
        features: Vec<Feature>,
        chain: Option<KinematicChain>,
    ) -> Result<Self, String> {
        let chain_index = super::chain_indices(joints, &features, chain.as_ref())?;
        let named = super::named_indices(joints, &features)?;
        let frames = match &chain {
            Some(c) => super::frame_indices(&features, c)?,
            None => Vec::new(),
        };
        Ok(FeatureMap {
            named,
            frames,
            ..FeatureMap::new(joints.len(), features, chain, chain_index)
        })
    }

    /// The task point at `q` by the chain's forward kinematics, its Jacobian in `s.jac`:
    /// computed on the first call of an evaluation (`fk` empty) and reused by every other
    /// feature that needs it.
    fn task_point<'a>(
        &'a self,
        q: &[f64],
        s: &mut FeatureScratch,
        fk: &mut Option<[f64; 3]>,
    ) -> (&'a KinematicChain, [f64; 3]) {
        let chain = self
            .chain
            .as_ref()
            .expect("validated: task_point, task_error and task_error_in have a chain");
        let p = *fk.get_or_insert_with(|| {
            for (cq, &i) in s.q.iter_mut().zip(&self.chain_index) {
                *cq = q[i];
            }
            chain.point_and_jacobian(&s.q, &mut s.jac)
        });
        (chain, p)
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
        goal: &TargetState,
        z: &mut [f64],
        mut dz: Option<&mut [f64]>,
        s: &mut FeatureScratch,
    ) {
        let (target, target_velocity) = (&goal.position, &goal.velocity);
        let n = self.joints;
        let d = 2 * n;
        if let Some(dz) = dz.as_deref_mut() {
            dz.iter_mut().for_each(|x| *x = 0.0);
        }
        let mut k = 0;
        let mut named = self.named.iter();
        let mut frames = self.frames.iter();
        let mut fk = None;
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
                    let (_, p) = self.task_point(q, s, &mut fk);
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
                    let (chain, p) = self.task_point(q, s, &mut fk);
                    let e = [p[0] - target[0], p[1] - target[1], p[2] - target[2]];
                    let &kf = frames
                        .next()
                        .expect("validated: task_error_in names a chain joint");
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
                Feature::TargetVelocity => z[k..k + 3].copy_from_slice(target_velocity),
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
                Feature::Positions(joints) | Feature::Velocities(joints) => {
                    let (src, col0) = if matches!(f, Feature::Positions(_)) {
                        (q, 0)
                    } else {
                        (v, n)
                    };
                    for (j, &i) in named.by_ref().take(joints.len()).enumerate() {
                        z[k + j] = src[i];
                        if let Some(dz) = dz.as_deref_mut() {
                            dz[(k + j) * d + col0 + i] = 1.0;
                        }
                    }
                }
                Feature::PlanarVelocityIn(_) => {
                    let [ix, iy, ih] =
                        [(); 3].map(|()| *named.next().expect("validated: three joints"));
                    let (sn, cs) = q[ih].sin_cos();
                    let (vx, vy) = (v[ix], v[iy]);
                    // z = R(θ)ᵀ (ẋ, ẏ); ∂z/∂θ = (z₁, −z₀).
                    let forward = cs * vx + sn * vy;
                    let side = -sn * vx + cs * vy;
                    z[k] = forward;
                    z[k + 1] = side;
                    if let Some(dz) = dz.as_deref_mut() {
                        dz[k * d + ih] += side;
                        dz[k * d + n + ix] += cs;
                        dz[k * d + n + iy] += sn;
                        dz[(k + 1) * d + ih] -= forward;
                        dz[(k + 1) * d + n + ix] -= sn;
                        dz[(k + 1) * d + n + iy] += cs;
                    }
                }
            }
            k += f.width(n);
        }
    }
}
