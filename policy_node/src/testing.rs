//! Small policies for tests (not for control): random weights, the real file format.

use msgs::policy::{
    Activation, Feature, Layer, Normalization, Policy, PolicyMeta, Provenance, TaskInput,
};

/// A policy over joints `names` (reads q, v and the target; commands the same joints), two
/// hidden layers of 6, weights from a fixed pseudo-random stream offset by `seed`; a control
/// period of 20 ms.
pub fn small_policy(names: &[&str], seed: u64) -> Policy {
    small_policy_with_period(names, seed, 0.02)
}

/// [`small_policy`] with a control period of `period` seconds.
pub fn small_policy_with_period(names: &[&str], seed: u64, period: f64) -> Policy {
    small_policy_reading(
        names,
        seed,
        period,
        vec![
            Feature::JointPositions,
            Feature::JointVelocities,
            Feature::Target,
        ],
    )
}

/// [`small_policy_with_period`] reading `features` (which must need no kinematic chain).
pub fn small_policy_reading(
    names: &[&str],
    seed: u64,
    period: f64,
    features: Vec<Feature>,
) -> Policy {
    let joints: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let n = joints.len();
    let n_in: usize = features.iter().map(|f| f.width(n)).sum();
    let sizes = [n_in, 6, 6, n];
    let mut x = 0x2545_F491_4F6C_DD1D ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let layers = sizes
        .windows(2)
        .map(|w| Layer {
            inputs: w[0],
            outputs: w[1],
            weight: (0..w[0] * w[1]).map(|_| rnd()).collect(),
            bias: (0..w[1]).map(|_| rnd()).collect(),
        })
        .collect();
    let norm = Normalization {
        input_mean: vec![0.0; n_in],
        input_std: vec![1.0; n_in],
        output_mean: vec![0.0; n],
        output_std: vec![2.0; n],
    };
    let meta = PolicyMeta {
        locked: Default::default(),
        task_input: Default::default(),
        task_hash: None,
        gravity_compensation: None,
        task: "test".into(),
        robot: "testbot".into(),
        joint_names: joints.clone(),
        command_names: joints,
        features,
        activation: Activation::Softplus,
        control_limits: vec![1.5; n],
        period,
        chain: None,
        training: Provenance {
            method: "test".into(),
            hyperparameters: serde_json::json!({}),
            trials: 0,
            samples: 0,
            seed,
            results: serde_json::json!({}),
        },
    };
    Policy::new(meta, layers, norm).expect("a valid test policy")
}

/// `policy` with its target taken from `input` (a policy file's `task_input`).
pub fn with_task_input(policy: &Policy, input: TaskInput) -> Policy {
    let mut meta = policy.meta().clone();
    meta.task_input = input;
    Policy::new(
        meta,
        policy.layers().to_vec(),
        policy.normalization().clone(),
    )
    .expect("a valid test policy")
}
