//! The loss gradient against finite differences, with and without the tangent term, and the
//! fit on a problem with a known answer.

use msgs::policy::{Feature, FeatureMap};

use super::*;

/// A dataset of random states for a 2-joint robot with features q, v and target, and random
/// controls and gains (no need for them to be consistent to check derivatives).
fn random_data(samples: usize, seed: u64) -> (Dataset, FeatureMap) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut r = || rng.random_range(-1.0..1.0);
    let raw: Vec<RawSample> = (0..samples)
        .map(|_| RawSample {
            q: vec![r(), r()],
            v: vec![r(), r()],
            target: [r(), r(), r()],
            target_velocity: [0.0; 3],
            u: vec![r(), r()],
            gain: (0..8).map(|_| r()).collect(),
        })
        .collect();
    let fmap = FeatureMap::new(
        2,
        vec![
            Feature::JointPositions,
            Feature::JointVelocities,
            Feature::Target,
        ],
        None,
        vec![],
    );
    let norm = fit_normalization(&raw, &fmap);
    (Dataset::build(&raw, &fmap, &norm), fmap)
}

/// The network's output at normalized input `z`, written out plainly as a reference.
fn forward(arch: &Architecture, params: &[f64], z: &[f64]) -> Vec<f64> {
    let w = &arch.widths;
    let mut h = z.to_vec();
    for l in 0..arch.layers() {
        let o = arch.offset(l);
        let (fi, fo) = (w[l], w[l + 1]);
        h = (0..fo)
            .map(|r| {
                let a = params[o + fi * fo + r]
                    + (0..fi).map(|c| params[o + r * fi + c] * h[c]).sum::<f64>();
                if l + 1 < arch.layers() {
                    msgs::policy::softplus(a)
                } else {
                    a
                }
            })
            .collect();
    }
    h
}

fn check_gradient(alpha: f64) {
    let (data, fmap) = random_data(37, 3);
    let arch = Architecture::new(fmap.width(), &[6, 5], 2);
    let mut params = arch.initial_parameters(9);
    // Non-zero biases so every path is exercised.
    for (i, p) in params.iter_mut().enumerate() {
        *p += 0.05 * (i as f64).sin();
    }
    let mut g = vec![0.0; params.len()];
    loss_and_gradient(&arch, &params, &data, alpha, Some(&mut g));
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..params.len() {
        let mut a = params.clone();
        a[i] += eps;
        let mut b = params.clone();
        b[i] -= eps;
        let fa = loss_and_gradient(&arch, &a, &data, alpha, None).total(alpha);
        let fb = loss_and_gradient(&arch, &b, &data, alpha, None).total(alpha);
        let fd = (fa - fb) / (2.0 * eps);
        worst = worst.max((g[i] - fd).abs() / (1e-4 + fd.abs()));
    }
    assert!(
        worst < 1e-6,
        "α = {alpha}: worst relative gradient error {worst:e}"
    );
}

#[test]
fn gradient_matches_finite_differences_without_tangent_term() {
    check_gradient(0.0);
}

#[test]
fn gradient_matches_finite_differences_with_tangent_term() {
    check_gradient(0.7);
}

#[test]
fn tangent_term_measures_the_networks_jacobian() {
    // With α > 0 the gain term is ½‖J_N·G − K̂‖²; zero targets make it ½‖J_N·G‖², which must
    // equal the squared Jacobian computed by finite differences of the network output.
    let (data, fmap) = random_data(1, 5);
    let arch = Architecture::new(fmap.width(), &[4], 2);
    let params = arch.initial_parameters(2);
    let terms = loss_and_gradient(&arch, &params, &data, 1.0, None);
    // Recompute from scratch: the network output along each tangent direction.
    let out = |z: &[f64]| forward(&arch, &params, z);
    let z = data.input(0);
    let g = data.input_tangent(0);
    let k = data.gain_target(0);
    let d = data.tangent_dim();
    let eps = 1e-6;
    let mut want = 0.0;
    for c in 0..d {
        let zp: Vec<f64> = (0..z.len()).map(|i| z[i] + eps * g[i * d + c]).collect();
        let zm: Vec<f64> = (0..z.len()).map(|i| z[i] - eps * g[i * d + c]).collect();
        let (a, b) = (out(&zp), out(&zm));
        for o in 0..2 {
            let jd = (a[o] - b[o]) / (2.0 * eps);
            want += 0.5 * (jd - k[o * d + c]).powi(2);
        }
    }
    assert!(
        (terms.gains - want).abs() < 1e-7 * want.max(1.0),
        "{} vs {want}",
        terms.gains
    );
}

#[test]
fn fit_recovers_a_network_that_generated_the_data() {
    // Targets produced by a known network: the fit must drive the loss to round-off.
    let (mut data, fmap) = random_data(200, 11);
    let arch = Architecture::new(fmap.width(), &[5], 2);
    let truth = arch.initial_parameters(1);
    // Overwrite the targets with the true network's outputs (controls only).
    let mut probe = data.clone();
    for i in 0..data.len() {
        let h = forward(&arch, &truth, probe.input(i));
        probe.set_target(i, &h);
    }
    data = probe;
    let mut params = arch.initial_parameters(77);
    let before = loss_and_gradient(&arch, &params, &data, 0.0, None).control;
    let report = fit(
        &arch,
        &mut params,
        &data,
        &FitOptions {
            alpha: 0.0,
            lbfgs: LbfgsOptions {
                max_iterations: 3000,
                ..Default::default()
            },
        },
    );
    assert!(
        report.terms.control < 1e-6 * before,
        "loss {} from {before}: {:?}",
        report.terms.control,
        report.lbfgs
    );
}

#[test]
fn gains_that_are_a_networks_own_jacobian_cost_nothing() {
    // A known network π in robot units (normalization included) on the arm's features, whose
    // hand-point feature goes through the kinematic chain. Samples whose controls are π(x) and
    // whose gains are π's raw Jacobian ∂π/∂(q, v) (finite differences of the policy file's
    // evaluator, in robot units): at π's own parameters both loss terms must vanish, whatever
    // the state and output deviations the dataset normalizes the gains with.
    use crate::task::{Task, TaskKind};
    use rand::{Rng, SeedableRng};
    let mut task = Task::new(TaskKind::Arm).unwrap();
    // The network alone: with the holding torque added, the policy's Jacobian is the network's
    // plus ∂g/∂q, which the training samples carry only after `subtract_feedforward`.
    task.gravity_compensation = false;
    let fmap = crate::policy::feature_map(&task);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let mut raw: Vec<RawSample> = (0..80)
        .map(|_| RawSample {
            q: task
                .init_range
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..=hi))
                .collect(),
            v: (0..4).map(|_| rng.random_range(-3.0..3.0)).collect(),
            target: [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.6..0.0),
            ],
            target_velocity: [0.0; 3],
            u: vec![0.0; 4],
            gain: vec![0.0; 32],
        })
        .collect();
    // Inputs normalized by the samples' own statistics; outputs by chosen, unequal ones.
    let mut norm = fit_normalization(&raw, &fmap);
    norm.output_mean = vec![1.5, -2.0, 0.5, 3.0];
    norm.output_std = vec![4.0, 0.5, 2.0, 7.0];
    let arch = Architecture::new(fmap.width(), &[7, 5], 4);
    let mut params = arch.initial_parameters(4);
    for (i, p) in params.iter_mut().enumerate() {
        *p += 0.1 * (0.7 * i as f64).cos();
    }
    let provenance = msgs::policy::Provenance {
        method: "test".into(),
        hyperparameters: serde_json::json!({}),
        trials: 0,
        samples: raw.len(),
        seed: 0,
        results: serde_json::json!({}),
    };
    let policy =
        crate::policy::build_policy(&task, &arch, &params, norm.clone(), provenance).unwrap();
    let mut ev = policy.evaluator();
    let eps = 1e-6;
    for r in raw.iter_mut() {
        ev.control(&r.q, &r.v, &r.target, &mut r.u).unwrap();
        for c in 0..8 {
            let (mut q, mut v) = (r.q.clone(), r.v.clone());
            let (mut up, mut um) = (vec![0.0; 4], vec![0.0; 4]);
            let x = if c < 4 { &mut q[c] } else { &mut v[c - 4] };
            *x += eps;
            ev.control(&q, &v, &r.target, &mut up).unwrap();
            let x = if c < 4 { &mut q[c] } else { &mut v[c - 4] };
            *x -= 2.0 * eps;
            ev.control(&q, &v, &r.target, &mut um).unwrap();
            for o in 0..4 {
                r.gain[o * 8 + c] = (up[o] - um[o]) / (2.0 * eps);
            }
        }
    }
    let data = Dataset::build(&raw, &fmap, &norm);
    // The state deviations differ from one (and from each other), so they are really used.
    assert!(data.state_std.iter().all(|s| (s - 1.0).abs() > 0.05));
    let terms = loss_and_gradient(&arch, &params, &data, 1.0, None);
    // Scale: the gain loss with every gain target zero, i.e. half the normalized Jacobian².
    let mut zero = raw.clone();
    zero.iter_mut().for_each(|r| r.gain.fill(0.0));
    let scale = loss_and_gradient(
        &arch,
        &params,
        &Dataset::build(&zero, &fmap, &norm),
        1.0,
        None,
    )
    .gains;
    println!(
        "control loss {:.2e}, gain loss {:.2e} (zero gains: {scale:.2e})",
        terms.control, terms.gains
    );
    assert!(scale > 1e-2, "the network is nearly flat: {scale}");
    assert!(terms.control < 1e-25, "control loss {}", terms.control);
    assert!(
        terms.gains < 1e-14 * scale,
        "gain loss {} at the network's own Jacobian",
        terms.gains
    );
    // One per cent off in the gains is plainly visible: the test can fail.
    let mut off = raw.clone();
    off.iter_mut()
        .for_each(|r| r.gain.iter_mut().for_each(|g| *g *= 1.01));
    let off = loss_and_gradient(
        &arch,
        &params,
        &Dataset::build(&off, &fmap, &norm),
        1.0,
        None,
    );
    assert!(off.gains > 1e-5 * scale, "{} vs {scale}", off.gains);
}
