//! The policy file: round trip, every refusal the loader promises, and the evaluator's
//! Jacobian against finite differences.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, TensorView};

use super::file::{checksum, tensors};
use super::*;

fn rot_z(a: f64) -> [[f64; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// A small arm-like policy: 3 joints, features q, v, task point, target; hidden 5, 4.
pub(crate) fn sample_policy() -> Policy {
    let joints: Vec<String> = ["j0", "j1", "j2"].iter().map(|s| s.to_string()).collect();
    let chain = KinematicChain {
        joints: vec![
            ChainJoint {
                joint: "j0".into(),
                kind: JointType::Revolute,
                axis: [0.0, 0.0, 1.0],
                translation: [0.0, 0.0, 0.1],
                rotation: rot_z(0.3),
            },
            ChainJoint {
                joint: "j2".into(),
                kind: JointType::Revolute,
                axis: [0.0, 1.0, 0.0],
                translation: [0.4, 0.0, 0.0],
                rotation: rot_z(-0.2),
            },
            ChainJoint {
                joint: "j1".into(),
                kind: JointType::Prismatic,
                axis: [1.0, 0.0, 0.0],
                translation: [0.3, 0.1, 0.0],
                rotation: rot_z(0.0),
            },
        ],
        offset: [0.1, 0.0, -0.05],
    };
    let n_in = 3 + 3 + 3 + 3 + 3;
    let sizes = [n_in, 5, 4, 3];
    let mut seed = 1u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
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
        input_mean: (0..n_in).map(|i| 0.1 * i as f64).collect(),
        input_std: (0..n_in).map(|i| 0.5 + 0.1 * i as f64).collect(),
        output_mean: vec![0.2, -0.1, 0.3],
        output_std: vec![2.0, 1.5, 0.7],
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
        features: vec![
            Feature::JointPositions,
            Feature::JointVelocities,
            Feature::TaskPoint,
            Feature::Target,
            Feature::TaskError,
        ],
        activation: Activation::Softplus,
        control_limits: vec![5.0, 6.0, 7.0],
        period: 0.02,
        chain: Some(chain),
        training: Provenance {
            method: "regression-gains".into(),
            hyperparameters: serde_json::json!({"alpha": 1.0}),
            trials: 1,
            samples: 100,
            seed: 0,
            results: serde_json::json!({}),
        },
    };
    Policy::new(meta, layers, norm).unwrap()
}

/// A file from raw parts, for writing files the writer never would.
fn raw_file(
    policy: &Policy,
    edit: impl FnOnce(&mut HashMap<String, String>, &mut Vec<(String, Vec<usize>, Vec<u8>)>),
) -> Vec<u8> {
    let meta_json = serde_json::to_string(policy.meta()).unwrap();
    let mut ts = tensors(policy);
    let mut info = HashMap::new();
    info.insert("format".to_string(), FORMAT.to_string());
    info.insert("format_version".to_string(), FORMAT_VERSION.to_string());
    info.insert("meta".to_string(), meta_json);
    edit(&mut info, &mut ts);
    ts.sort_by(|a, b| a.0.cmp(&b.0));
    if !info.contains_key("checksum") {
        let named: Vec<(String, &[u8])> = ts
            .iter()
            .map(|(n, _, b)| (n.clone(), b.as_slice()))
            .collect();
        let sum = checksum(&info["meta"], &named);
        info.insert("checksum".to_string(), sum);
    }
    let views: Vec<(String, TensorView)> = ts
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                TensorView::new(Dtype::F64, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, Some(info)).unwrap()
}

#[test]
fn round_trip_is_exact() {
    let p = sample_policy();
    let bytes = p.to_bytes().unwrap();
    assert_eq!(Policy::from_bytes(&bytes).unwrap(), p);
    // The writer's own bytes go through the raw path unchanged too.
    assert_eq!(Policy::from_bytes(&raw_file(&p, |_, _| {})).unwrap(), p);
}

/// `p` with its metadata edited, rebuilt through [`Policy::new`].
fn with_meta(p: &Policy, edit: impl FnOnce(&mut PolicyMeta)) -> Result<Policy, PolicyError> {
    let mut meta = p.meta().clone();
    edit(&mut meta);
    Policy::new(meta, p.layers().to_vec(), p.normalization().clone())
}

#[test]
fn task_input_defaults_to_a_point_target_and_a_velocity_target_round_trips() {
    let p = sample_policy();
    // The default is not written: files without the field are read as before, and read the
    // same after.
    assert!(p.meta().task_input.is_default());
    let json = serde_json::to_string(p.meta()).unwrap();
    assert!(!json.contains("task_input"), "{json}");
    assert_eq!(p.meta().task_input.topic, "target");
    assert_eq!(p.meta().task_input.message, TargetMessage::PointStamped);

    let v = with_meta(&p, |m| m.task_input = TaskInput::target_velocity()).unwrap();
    let json = serde_json::to_string(v.meta()).unwrap();
    assert!(
        json.contains(
            r#""task_input":{"topic":"target_velocity","message":"geometry_msgs/msg/TwistStamped"}"#
        ),
        "{json}"
    );
    let back = Policy::from_bytes(&v.to_bytes().unwrap()).unwrap();
    assert_eq!(back, v);
    assert_eq!(back.meta().task_input, TaskInput::target_velocity());
}

#[test]
fn bad_task_inputs_are_refused_by_name() {
    let p = sample_policy();
    let input = |topic: &str, message| TaskInput {
        topic: topic.into(),
        message,
    };
    for (topic, why) in [
        ("", "non-empty relative"),
        ("/target", "non-empty relative"),
        ("goal/", "non-empty relative"),
        ("my target", "only ASCII"),
        ("a//b", "empty token"),
        ("9lives", "start with a digit"),
    ] {
        let e = with_meta(&p, |m| {
            m.task_input = input(topic, TargetMessage::PointStamped)
        })
        .unwrap_err();
        assert!(e.to_string().contains(why), "{topic:?}: {e}");
    }
    // A namespaced relative topic is fine.
    with_meta(&p, |m| {
        m.task_input = input("goals/left", TargetMessage::PointStamped)
    })
    .unwrap();
    // A velocity target has no motion to estimate a velocity of.
    let e = with_meta(&p, |m| {
        m.task_input = TaskInput::target_velocity();
        m.features.push(Feature::TargetVelocity);
    })
    .unwrap_err();
    assert!(e.to_string().contains("target_velocity feature"), "{e}");
    // An unknown message type in a file is refused when the metadata is read.
    let bytes = raw_file(&p, |info, _| {
        let meta = info["meta"].replacen(
            "\"features\"",
            r#""task_input":{"topic":"target","message":"geometry_msgs/msg/PoseStamped"},"features""#,
            1,
        );
        info.insert("meta".into(), meta);
    });
    let e = Policy::from_bytes(&bytes).unwrap_err();
    assert!(e.to_string().contains("PoseStamped"), "{e}");
}

#[test]
fn every_truncation_is_refused_as_truncated() {
    let bytes = sample_policy().to_bytes().unwrap();
    for len in 0..bytes.len() {
        match Policy::from_bytes(&bytes[..len]) {
            Err(PolicyError::Truncated(_)) => {}
            other => panic!("cut at {len} of {}: {other:?}", bytes.len()),
        }
    }
}

#[test]
fn every_flipped_byte_is_refused_and_nothing_panics() {
    let bytes = sample_policy().to_bytes().unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for i in 0..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0x20;
        let r = Policy::from_bytes(&b);
        // A flip in the JSON header may still parse (e.g. change a digit of a shape); a flip
        // in the tensor data always breaks the checksum.
        if i >= 8 + header_len {
            assert!(
                matches!(r, Err(PolicyError::Corrupted(_))),
                "flip at {i}: {r:?}"
            );
        } else if let Ok(p) = r {
            panic!("flip at {i} accepted: {:?}", p.meta().task);
        }
    }
}

#[test]
fn unknown_version_and_foreign_files_are_refused_by_name() {
    let p = sample_policy();
    let v2 = raw_file(&p, |info, _| {
        info.insert("format_version".into(), "2".into());
    });
    assert!(
        matches!(Policy::from_bytes(&v2), Err(PolicyError::UnsupportedVersion { found, .. }) if found == "2")
    );
    let foreign = raw_file(&p, |info, _| {
        info.insert("format".into(), "pt".into());
    });
    assert!(matches!(
        Policy::from_bytes(&foreign),
        Err(PolicyError::NotAPolicy(_))
    ));
    let no_meta = raw_file(&p, |info, _| {
        info.remove("meta");
        info.insert("checksum".into(), "0".into());
    });
    assert!(matches!(
        Policy::from_bytes(&no_meta),
        Err(PolicyError::NotAPolicy(_))
    ));
}

/// The policy file's numbers bound how the controller behaves: a period of an hour makes the
/// watchdog wait 1.5 h before it stops the torque, 1e20 s overflows a `Duration`, a limit of
/// 1e300 clamps nothing, and a commanded joint listed twice maps one output twice.
#[test]
fn out_of_range_period_and_limits_and_repeated_commands_are_refused() {
    let p = sample_policy();
    let with = |edit: &dyn Fn(&mut PolicyMeta)| {
        let mut meta = p.meta().clone();
        edit(&mut meta);
        Policy::new(meta, p.layers().to_vec(), p.normalization().clone())
    };
    for period in [3600.0, 1e20, f64::INFINITY, f64::NAN, 0.0, -0.01, 1e-9] {
        let e = with(&|m| m.period = period).unwrap_err();
        assert!(
            matches!(&e, PolicyError::Invalid(s) if s.contains("period")),
            "period {period}: {e}"
        );
    }
    for ok in [MIN_PERIOD, 0.001, 0.02, MAX_PERIOD] {
        assert!(with(&|m| m.period = ok).is_ok(), "period {ok}");
    }
    for limit in [1e300, f64::INFINITY, f64::NAN, 0.0, -1.0] {
        let e = with(&|m| m.control_limits[1] = limit).unwrap_err();
        assert!(
            matches!(&e, PolicyError::Invalid(s) if s.contains("control limits")),
            "limit {limit}: {e}"
        );
    }
    let e = with(&|m| m.command_names[2] = m.command_names[0].clone()).unwrap_err();
    assert!(
        matches!(&e, PolicyError::Invalid(s) if s.contains("listed twice")),
        "{e}"
    );
    // The same checks guard files on disk, not only policies built in code.
    let hour = raw_file(&p, |info, _| {
        let mut meta: serde_json::Value = serde_json::from_str(&info["meta"]).unwrap();
        meta["period"] = serde_json::json!(1e20);
        info.insert("meta".into(), meta.to_string());
    });
    assert!(
        matches!(Policy::from_bytes(&hour), Err(PolicyError::Invalid(s)) if s.contains("period")),
        "{:?}",
        Policy::from_bytes(&hour)
    );
}

#[test]
fn inconsistent_shapes_and_non_finite_weights_are_refused() {
    let p = sample_policy();
    // A layer whose input width does not follow the previous layer.
    let shapes = raw_file(&p, |_, ts| {
        let w = ts.iter_mut().find(|t| t.0 == "layer1.weight").unwrap();
        w.1 = vec![2, 10];
    });
    assert!(
        matches!(Policy::from_bytes(&shapes), Err(PolicyError::Shape(_))),
        "{:?}",
        Policy::from_bytes(&shapes)
    );
    let missing = raw_file(&p, |_, ts| ts.retain(|t| t.0 != "output_std"));
    assert!(
        matches!(Policy::from_bytes(&missing), Err(PolicyError::Shape(m)) if m.contains("output_std"))
    );
    let nan = raw_file(&p, |_, ts| {
        let w = ts.iter_mut().find(|t| t.0 == "layer2.bias").unwrap();
        w.2[..8].copy_from_slice(&f64::NAN.to_le_bytes());
    });
    assert!(matches!(Policy::from_bytes(&nan), Err(PolicyError::NonFinite(t)) if t == "layer2"));
    let inf = raw_file(&p, |_, ts| {
        let w = ts.iter_mut().find(|t| t.0 == "input_mean").unwrap();
        w.2[8..16].copy_from_slice(&f64::INFINITY.to_le_bytes());
    });
    assert!(
        matches!(Policy::from_bytes(&inf), Err(PolicyError::NonFinite(t)) if t == "input_mean")
    );
}

#[test]
fn policy_for_another_robot_is_refused() {
    let p = sample_policy();
    let ok: Vec<String> = ["j2", "extra", "j0", "j1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert!(p.check_robot(&ok).is_ok());
    let other: Vec<String> = ["j0", "j1", "elbow"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    assert!(matches!(p.check_robot(&other), Err(PolicyError::WrongRobot(m)) if m.contains("j2")));
}

/// `(q, v)` moved by `±eps` in coordinate `c` of `(q, v)`: `[q⁺, v⁺, q⁻, v⁻]`.
fn perturbed(q: [f64; 3], v: [f64; 3], c: usize, eps: f64) -> [[f64; 3]; 4] {
    let (mut qp, mut vp, mut qm, mut vm) = (q, v, q, v);
    if c < 3 {
        qp[c] += eps;
        qm[c] -= eps;
    } else {
        vp[c - 3] += eps;
        vm[c - 3] -= eps;
    }
    [qp, vp, qm, vm]
}

/// `jac` (row-major `3 × 6`) is `∂u/∂(q, v)` of a 3-joint, 3-command policy at `(q, v, target)`,
/// against central differences of its control.
fn assert_jacobian_matches_finite_differences(
    ev: &mut Evaluator<&Policy>,
    q: [f64; 3],
    v: [f64; 3],
    target: [f64; 3],
    jac: &[f64; 18],
) {
    let eps = 1e-6;
    for c in 0..6 {
        let [qp, vp, qm, vm] = perturbed(q, v, c, eps);
        let (mut up, mut um) = ([0.0; 3], [0.0; 3]);
        ev.control(&qp, &vp, &target, &mut up).unwrap();
        ev.control(&qm, &vm, &target, &mut um).unwrap();
        for o in 0..3 {
            let fd = (up[o] - um[o]) / (2.0 * eps);
            assert!(
                (jac[o * 6 + c] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                "∂u{o}/∂x{c}: {} vs {fd}",
                jac[o * 6 + c]
            );
        }
    }
}

#[test]
fn evaluator_jacobian_matches_finite_differences() {
    let p = sample_policy();
    let mut ev = p.evaluator();
    let q = [0.3, -0.2, 0.7];
    let v = [0.5, 1.1, -0.4];
    let target = [0.2, 0.4, -0.1];
    let mut u = [0.0; 3];
    let mut jac = [0.0; 18];
    ev.control_and_jacobian(&q, &v, &target, &mut u, &mut jac)
        .unwrap();
    let mut u2 = [0.0; 3];
    ev.control(&q, &v, &target, &mut u2).unwrap();
    assert_eq!(u, u2);
    assert_jacobian_matches_finite_differences(&mut ev, q, v, target, &jac);
}

/// `task_error` is the task point minus the target, with the task point's Jacobian.
#[test]
fn task_error_feature_is_the_task_point_minus_the_target() {
    let p = sample_policy();
    let chain = p.meta().chain.clone().unwrap();
    let fmap = FeatureMap::new(
        3,
        vec![Feature::TaskPoint, Feature::Target, Feature::TaskError],
        Some(chain),
        vec![0, 1, 2],
    );
    let (q, v, target) = ([0.3, -0.2, 0.7], [0.5, 1.1, -0.4], [0.2, 0.4, -0.1]);
    let (z, dz) = eval_at(&fmap, q, v, target);
    for c in 0..3 {
        assert!((z[6 + c] - (z[c] - target[c])).abs() < 1e-15);
        assert_eq!(z[3 + c], target[c]);
        for k in 0..6 {
            assert_eq!(dz[(6 + c) * 6 + k], dz[c * 6 + k]);
        }
    }
    assert!(
        dz[..18].iter().any(|x| x.abs() > 0.1),
        "the Jacobian is not trivial"
    );
}

#[test]
fn kinematic_chain_jacobian_matches_finite_differences() {
    let chain = sample_policy().meta().chain.clone().unwrap();
    let q = [0.4, -1.1, 0.25];
    let mut jac = [[0.0; 3]; 3];
    chain.point_and_jacobian(&q, &mut jac);
    let eps = 1e-6;
    let mut scratch = [[0.0; 3]; 3];
    for j in 0..3 {
        let (mut qp, mut qm) = (q, q);
        qp[j] += eps;
        qm[j] -= eps;
        let a = chain.point_and_jacobian(&qp, &mut scratch);
        let b = chain.point_and_jacobian(&qm, &mut scratch);
        for k in 0..3 {
            let fd = (a[k] - b[k]) / (2.0 * eps);
            assert!((jac[j][k] - fd).abs() < 1e-8, "∂p{k}/∂q{j}");
        }
    }
}

#[test]
fn evaluator_refuses_wrong_sizes_and_non_finite_inputs() {
    let p = sample_policy();
    let mut ev = p.evaluator();
    let mut u = [0.0; 3];
    assert!(matches!(
        ev.control(&[0.0; 2], &[0.0; 3], &[0.0; 3], &mut u),
        Err(EvalError::Size { .. })
    ));
    assert!(matches!(
        ev.control(&[0.0; 3], &[0.0; 3], &[0.0; 3], &mut [0.0; 4]),
        Err(EvalError::Size { .. })
    ));
    assert!(matches!(
        ev.control(&[0.0, f64::NAN, 0.0], &[0.0; 3], &[0.0; 3], &mut u),
        Err(EvalError::NonFinite(_))
    ));
    assert!(matches!(
        ev.control(&[0.0; 3], &[0.0; 3], &[0.0, f64::INFINITY, 0.0], &mut u),
        Err(EvalError::NonFinite(_))
    ));
    let mut big = [0.0; 3];
    ev.control(&[0.1; 3], &[0.0; 3], &[0.0; 3], &mut big)
        .unwrap();
    let mut c = [100.0, -100.0, 1.0];
    ev.clamp(&mut c);
    assert_eq!(c, [5.0, -6.0, 1.0]);
}

/// `target_velocity` is the velocity the evaluator was told, with no state Jacobian; it survives
/// a file round trip; a policy without it ignores it; a non-finite one is refused.
#[test]
fn target_velocity_feature_reads_what_the_evaluator_is_told() {
    let features = vec![
        Feature::JointPositions,
        Feature::JointVelocities,
        Feature::TaskPoint,
        Feature::Target,
        Feature::TargetVelocity,
    ];
    let p = named_feature_policy(features.clone()).unwrap();
    let back = Policy::from_bytes(&p.to_bytes().unwrap()).unwrap();
    assert_eq!(back.meta().features, features);
    let chain = p.meta().chain.clone().unwrap();
    let fmap = FeatureMap::new(3, features, Some(chain), vec![0, 1, 2]);
    let mut s = fmap.scratch();
    let (q, v, target, tv) = (
        [0.3, -0.2, 0.7],
        [0.5, 1.1, -0.4],
        [0.2, 0.4, -0.1],
        [0.05, -0.1, 0.02],
    );
    let width = fmap.width();
    assert_eq!(width, 15);
    let mut z = vec![0.0; width];
    let mut dz = vec![0.0; width * 6];
    fmap.eval(
        &q,
        &v,
        &TargetState {
            position: target,
            velocity: tv,
        },
        &mut z,
        Some(&mut dz),
        &mut s,
    );
    assert_eq!(z[12..15], tv);
    assert!(dz[12 * 6..].iter().all(|x| *x == 0.0));
    assert!(feature_jacobian_error(&fmap, q, v, target, &dz, &mut s) < 1e-7);

    let mut ev = p.evaluator();
    assert!(ev.sees_target_velocity());
    let (mut still, mut moving) = ([0.0; 2], [0.0; 2]);
    ev.control(&q, &v, &target, &mut still).unwrap();
    ev.set_target_velocity(tv);
    ev.control(&q, &v, &target, &mut moving).unwrap();
    assert_ne!(still, moving, "the velocity reaches the network");
    ev.set_target_velocity([0.0, f64::NAN, 0.0]);
    assert_eq!(
        ev.control(&q, &v, &target, &mut moving),
        Err(EvalError::NonFinite("the target velocity"))
    );
    let plain = sample_policy();
    let mut ev = plain.evaluator();
    assert!(!ev.sees_target_velocity());
    let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
    ev.control(&q, &v, &target, &mut a).unwrap();
    ev.set_target_velocity(tv);
    ev.control(&q, &v, &target, &mut b).unwrap();
    assert_eq!(a, b);
}

/// A policy of the sample's network on other features and commands: `j1` unactuated.
fn named_feature_policy(features: Vec<Feature>) -> Result<Policy, PolicyError> {
    let p = sample_policy();
    let mut meta = p.meta().clone();
    meta.features = features;
    meta.command_names = vec!["j2".into(), "j0".into()];
    meta.control_limits = vec![5.0, 6.0];
    let n = meta.joint_names.len();
    let n_in: usize = meta.features.iter().map(|f| f.width(n)).sum();
    let sizes = [n_in, 4, 2];
    let layers = sizes
        .windows(2)
        .map(|w| Layer {
            inputs: w[0],
            outputs: w[1],
            weight: (0..w[0] * w[1]).map(|k| 0.1 * (k as f64).sin()).collect(),
            bias: (0..w[1]).map(|k| 0.05 * k as f64).collect(),
        })
        .collect();
    let norm = Normalization {
        input_mean: vec![0.1; n_in],
        input_std: vec![0.8; n_in],
        output_mean: vec![0.2, -0.1],
        output_std: vec![2.0, 1.5],
    };
    Policy::new(meta, layers, norm)
}

/// The features `z` and their Jacobian `dz` (row-major `width × 6`) of the three-joint sample
/// robot at `(q, v)` with a still target.
fn eval_at(fmap: &FeatureMap, q: [f64; 3], v: [f64; 3], target: [f64; 3]) -> (Vec<f64>, Vec<f64>) {
    let width = fmap.width();
    let (mut z, mut dz) = (vec![0.0; width], vec![0.0; width * 6]);
    let mut s = fmap.scratch();
    fmap.eval(
        &q,
        &v,
        &TargetState::still(target),
        &mut z,
        Some(&mut dz),
        &mut s,
    );
    (z, dz)
}

/// The largest difference between a feature map's Jacobian `dz` (row-major `width × 6`) at
/// `(q, v)` and central finite differences, for the three-joint sample robot.
fn feature_jacobian_error(
    fmap: &FeatureMap,
    q: [f64; 3],
    v: [f64; 3],
    target: [f64; 3],
    dz: &[f64],
    s: &mut FeatureScratch,
) -> f64 {
    let width = fmap.width();
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    for c in 0..6 {
        let [qp, vp, qm, vm] = perturbed(q, v, c, eps);
        let (mut za, mut zb) = (vec![0.0; width], vec![0.0; width]);
        fmap.eval(&qp, &vp, &TargetState::still(target), &mut za, None, s);
        fmap.eval(&qm, &vm, &TargetState::still(target), &mut zb, None, s);
        for k in 0..width {
            worst = worst.max((dz[k * 6 + c] - (za[k] - zb[k]) / (2.0 * eps)).abs());
        }
    }
    worst
}

/// Checks a named-feature policy's Jacobian `dz` at `(q, v)` against finite differences and
/// that its features survive a file round trip; returns them as the file's JSON.
fn jacobian_ok_and_round_trip(
    p: &Policy,
    q: [f64; 3],
    v: [f64; 3],
    target: [f64; 3],
    dz: &[f64],
    features: &[Feature],
) -> String {
    let fmap = p.feature_map();
    let worst = feature_jacobian_error(fmap, q, v, target, dz, &mut fmap.scratch());
    assert!(worst < 1e-8, "feature Jacobian off by {worst:e}");
    let back = Policy::from_bytes(&p.to_bytes().unwrap()).unwrap();
    assert_eq!(back.meta().features, features);
    serde_json::to_string(&back.meta().features).unwrap()
}

/// `sin_cos` and `positions` name their joints: values, Jacobian against finite differences,
/// a file round trip of the named form, and the refusals of unknown or missing joints.
#[test]
fn named_joint_features_evaluate_round_trip_and_refuse_unknown_joints() {
    let features = vec![
        Feature::SinCos(vec!["j2".into(), "j0".into()]),
        Feature::Positions(vec!["j1".into()]),
        Feature::JointVelocities,
        Feature::TaskError,
    ];
    let p = named_feature_policy(features.clone()).unwrap();
    assert_eq!(p.outputs(), 2);
    let fmap = p.feature_map();
    assert_eq!(fmap.width(), 4 + 1 + 3 + 3);
    let (q, v, target) = ([0.3, -0.2, 0.7], [0.5, 1.1, -0.4], [0.2, 0.4, -0.1]);
    let (z, dz) = eval_at(fmap, q, v, target);
    let want = [0.7f64.sin(), 0.7f64.cos(), 0.3f64.sin(), 0.3f64.cos(), -0.2];
    for (k, w) in want.iter().enumerate() {
        assert!((z[k] - w).abs() < 1e-15, "z[{k}] = {} against {w}", z[k]);
    }
    assert_eq!(&z[5..8], &v);
    let text = jacobian_ok_and_round_trip(&p, q, v, target, &dz, &features);
    assert!(
        text.contains(r#"{"sin_cos":["j2","j0"]}"#) && text.contains(r#"{"positions":["j1"]}"#),
        "{text}"
    );
    for (bad, why) in [
        (
            Feature::SinCos(vec!["elbow".into()]),
            "`elbow` is not an input joint",
        ),
        (Feature::Positions(vec![]), "names no joint"),
    ] {
        let e = named_feature_policy(vec![bad, Feature::Target]).unwrap_err();
        assert!(e.to_string().contains(why), "{e}");
    }
}

/// `velocities` and `planar_velocity_in`: the named joints' rates, and the velocity of the
/// joints named `[x, y, heading]` in the heading's frame, `R(θ)ᵀ (ẋ, ẏ)` (here j0, j2 as the
/// translations and j1 as the heading, whatever the sample robot's own joints are): values
/// against the rotation written out, the Jacobian against finite differences, the speed kept,
/// the named form round-trips, and a list of two joints is refused.
#[test]
fn planar_velocity_in_its_heading_frame_and_named_velocities() {
    let features = vec![
        Feature::PlanarVelocityIn(vec!["j0".into(), "j2".into(), "j1".into()]),
        Feature::Velocities(vec!["j1".into()]),
        Feature::Target,
    ];
    let p = named_feature_policy(features.clone()).unwrap();
    let fmap = p.feature_map();
    assert_eq!(fmap.width(), 2 + 1 + 3);
    let (q, v, target) = ([0.3, 2.4, 0.7], [0.5, 1.1, -0.4], [0.2, 0.4, -0.1]);
    let (z, dz) = eval_at(fmap, q, v, target);
    let th: f64 = 2.4;
    let forward = th.cos() * 0.5 + th.sin() * -0.4;
    let side = -th.sin() * 0.5 + th.cos() * -0.4;
    assert!(
        (z[0] - forward).abs() < 1e-15 && (z[1] - side).abs() < 1e-15,
        "{z:?}"
    );
    assert!((z[0].hypot(z[1]) - 0.5f64.hypot(-0.4)).abs() < 1e-15);
    assert_eq!(z[2], 1.1);
    let text = jacobian_ok_and_round_trip(&p, q, v, target, &dz, &features);
    assert!(
        text.contains(r#"{"planar_velocity_in":["j0","j2","j1"]}"#)
            && text.contains(r#"{"velocities":["j1"]}"#),
        "{text}"
    );
    let e = named_feature_policy(vec![
        Feature::PlanarVelocityIn(vec!["j0".into(), "j1".into()]),
        Feature::Target,
    ])
    .unwrap_err();
    assert!(e.to_string().contains("not 3 (x, y, heading)"), "{e}");
}

/// `task_error_in`: the task error in a chain joint's frame after it moves. In the base's frame
/// (a revolute z joint placed at `rot_z(0.3)`) it is `Rz(0.3 + q₀)ᵀ (p − target)` of the plain
/// `task_error`; every frame keeps its length; the Jacobian matches finite differences for a
/// frame after two revolute joints and one after a revolute and before a prismatic joint; the
/// named form round-trips, and a joint off the chain is refused.
#[test]
fn task_error_in_a_joint_frame_is_the_rotated_error_with_its_jacobian() {
    let features = vec![
        Feature::TaskErrorIn("j2".into()),
        Feature::TaskErrorIn("j0".into()),
        Feature::TaskErrorIn("j1".into()),
        Feature::TaskError,
        Feature::JointVelocities,
    ];
    let p = named_feature_policy(features.clone()).unwrap();
    let fmap = p.feature_map();
    assert_eq!(fmap.width(), 15);
    let (q, v, target) = ([0.3, -0.2, 0.7], [0.5, 1.1, -0.4], [0.2, 0.4, -0.1]);
    let (z, dz) = eval_at(fmap, q, v, target);
    let e = [z[9], z[10], z[11]];
    let norm = |x: &[f64]| x.iter().map(|a| a * a).sum::<f64>().sqrt();
    for k in 0..3 {
        let len = norm(&z[3 * k..3 * k + 3]);
        assert!(
            (len - norm(&e)).abs() < 1e-14,
            "frame {k}: |z| {len} against |e| {}",
            norm(&e)
        );
    }
    let (sn, cs) = (0.3 + q[0]).sin_cos();
    let base = [cs * e[0] + sn * e[1], -sn * e[0] + cs * e[1], e[2]];
    for c in 0..3 {
        assert!(
            (z[3 + c] - base[c]).abs() < 1e-14,
            "base frame {c}: {} against {}",
            z[3 + c],
            base[c]
        );
    }
    let text = jacobian_ok_and_round_trip(&p, q, v, target, &dz, &features);
    assert!(text.contains(r#"{"task_error_in":"j2"}"#), "{text}");
    let e = named_feature_policy(vec![Feature::TaskErrorIn("elbow".into())]).unwrap_err();
    assert!(
        e.to_string()
            .contains("`elbow`, which is not a chain joint"),
        "{e}"
    );
}

/// A branching tree: j0 (revolute, z) carries j2 (revolute, y) and, on a second branch, j1
/// (prismatic); every body with a mass and an off-axis centre, gravity tilted off −z.
fn sample_gravity() -> GravityModel {
    let body = |joint: &str, kind, parent, axis, translation, rotation, mass, com| GravityBody {
        joint: joint.into(),
        kind,
        parent,
        axis,
        translation,
        rotation,
        mass,
        com,
    };
    let s = 1.0 / 2f64.sqrt();
    GravityModel {
        gravity: [0.4, -0.3, -9.81],
        bodies: vec![
            body(
                "j0",
                JointType::Revolute,
                None,
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 0.1],
                rot_z(0.3),
                2.0,
                [0.05, 0.02, 0.1],
            ),
            body(
                "j2",
                JointType::Revolute,
                Some(0),
                [0.0, 1.0, 0.0],
                [0.4, 0.0, 0.0],
                rot_z(-0.2),
                1.5,
                [0.2, 0.01, -0.03],
            ),
            body(
                "j1",
                JointType::Prismatic,
                Some(0),
                [s, 0.0, s],
                [0.1, 0.2, 0.0],
                rot_z(0.7),
                0.7,
                [0.0, 0.1, 0.05],
            ),
            body(
                "tip",
                JointType::Revolute,
                Some(1),
                [1.0, 0.0, 0.0],
                [0.3, 0.0, 0.0],
                rot_z(0.1),
                0.4,
                [0.1, 0.05, 0.0],
            ),
        ],
    }
}

/// The potential energy `−Σ m γ·c` of the tree at `q`, walked without the module's code.
fn potential(model: &GravityModel, q: &[f64]) -> f64 {
    let mut frames: Vec<([[f64; 3]; 3], [f64; 3])> = Vec::new();
    let mut v = 0.0;
    for (i, b) in model.bodies.iter().enumerate() {
        let (r, p) = match b.parent {
            None => (
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [0.0; 3],
            ),
            Some(k) => frames[k],
        };
        let mv = |m: &[[f64; 3]; 3], x: [f64; 3]| -> [f64; 3] {
            std::array::from_fn(|a| (0..3).map(|k| m[a][k] * x[k]).sum())
        };
        let mm = |a: &[[f64; 3]; 3], c: &[[f64; 3]; 3]| -> [[f64; 3]; 3] {
            std::array::from_fn(|x| {
                std::array::from_fn(|y| (0..3).map(|k| a[x][k] * c[k][y]).sum())
            })
        };
        let t = mv(&r, b.translation);
        let mut pos = [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
        let mut rot = mm(&r, &b.rotation);
        match b.kind {
            JointType::Revolute => {
                // Rodrigues' formula, written out again.
                let [x, y, z] = b.axis;
                let k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]];
                let k2 = mm(&k, &k);
                let (s, c) = q[i].sin_cos();
                let rj: [[f64; 3]; 3] = std::array::from_fn(|a| {
                    std::array::from_fn(|e| {
                        f64::from(u8::from(a == e)) + s * k[a][e] + (1.0 - c) * k2[a][e]
                    })
                });
                rot = mm(&rot, &rj);
            }
            JointType::Prismatic => {
                let a = mv(&rot, b.axis);
                pos = [
                    pos[0] + a[0] * q[i],
                    pos[1] + a[1] * q[i],
                    pos[2] + a[2] * q[i],
                ];
            }
        }
        let c = mv(&rot, b.com);
        let g = model.gravity;
        v -= b.mass * (g[0] * (pos[0] + c[0]) + g[1] * (pos[1] + c[1]) + g[2] * (pos[2] + c[2]));
        frames.push((rot, pos));
    }
    v
}

/// The holding torque is the gradient of the potential energy, its Jacobian the gradient of
/// the torque (both by central differences), and the Jacobian is symmetric.
#[test]
fn gravity_torques_and_jacobian_match_finite_differences_of_the_potential() {
    let model = sample_gravity();
    model.validate().unwrap();
    let mut s = model.scratch();
    let n = model.bodies.len();
    for q in [[0.3, -0.2, 0.15, 0.7], [-1.2, 2.0, -0.4, -2.5], [0.0; 4]] {
        let mut tau = vec![0.0; n];
        let mut jac = vec![0.0; n * n];
        model.torques(&q, &mut tau, Some(&mut jac), &mut s);
        let eps = 1e-5;
        for j in 0..n {
            let (mut qp, mut qm) = (q, q);
            qp[j] += eps;
            qm[j] -= eps;
            let fd = (potential(&model, &qp) - potential(&model, &qm)) / (2.0 * eps);
            assert!((tau[j] - fd).abs() < 1e-8, "g{j}: {} vs {fd}", tau[j]);
            let (mut tp, mut tm) = (vec![0.0; n], vec![0.0; n]);
            model.torques(&qp, &mut tp, None, &mut s);
            model.torques(&qm, &mut tm, None, &mut s);
            for i in 0..n {
                let fd = (tp[i] - tm[i]) / (2.0 * eps);
                assert!(
                    (jac[i * n + j] - fd).abs() < 1e-7,
                    "∂g{i}/∂q{j}: {} vs {fd}",
                    jac[i * n + j]
                );
                assert_eq!(jac[i * n + j], jac[j * n + i]);
            }
        }
    }
}

/// One horizontal link of mass m, centre L out along x, about a y axis under −z gravity:
/// holding it takes −m·g·L (a positive angle lowers it), and the Jacobian is m·g·L·sin q.
#[test]
fn gravity_torque_of_one_link_is_the_closed_form() {
    let (m, l, g) = (2.5, 0.4, 9.81);
    let model = GravityModel {
        gravity: [0.0, 0.0, -g],
        bodies: vec![GravityBody {
            joint: "j".into(),
            kind: JointType::Revolute,
            parent: None,
            axis: [0.0, 1.0, 0.0],
            translation: [0.0; 3],
            rotation: rot_z(0.0),
            mass: m,
            com: [l, 0.0, 0.0],
        }],
    };
    let mut s = model.scratch();
    for q in [0.0, 0.6, -1.3] {
        let (mut tau, mut jac) = ([0.0], [0.0]);
        model.torques(&[q], &mut tau, Some(&mut jac), &mut s);
        assert!(
            (tau[0] - (-m * g * l * f64::cos(q))).abs() < 1e-12,
            "{q}: {}",
            tau[0]
        );
        assert!(
            (jac[0] - m * g * l * f64::sin(q)).abs() < 1e-12,
            "{q}: {}",
            jac[0]
        );
    }
}

/// A policy with gravity compensation commands the network's output plus `g(q)` on each
/// commanded joint, its Jacobian matches finite differences, it survives a file round trip,
/// and bad models are refused by name.
#[test]
fn gravity_compensation_adds_the_holding_torque_and_bad_models_are_refused() {
    let plain = sample_policy();
    let mut meta = plain.meta().clone();
    let mut model = sample_gravity();
    model.bodies.truncate(3);
    meta.gravity_compensation = Some(model.clone());
    let p = Policy::new(
        meta.clone(),
        plain.layers().to_vec(),
        plain.normalization().clone(),
    )
    .unwrap();
    let back = Policy::from_bytes(&p.to_bytes().unwrap()).unwrap();
    assert_eq!(back, p);
    let q = [0.3, -0.2, 0.7];
    let v = [0.5, 1.1, -0.4];
    let target = [0.2, 0.4, -0.1];
    let (mut u0, mut u) = ([0.0; 3], [0.0; 3]);
    plain.evaluator().control(&q, &v, &target, &mut u0).unwrap();
    let mut ev = p.evaluator();
    let mut jac = [0.0; 18];
    ev.control_and_jacobian(&q, &v, &target, &mut u, &mut jac)
        .unwrap();
    // Body order j0, j2, j1: each body's position is its joint's.
    let qb = [q[0], q[2], q[1]];
    let mut tau = [0.0; 3];
    model.torques(&qb, &mut tau, None, &mut model.scratch());
    for (o, b) in [(0, 0), (1, 2), (2, 1)] {
        assert!((u[o] - u0[o] - tau[b]).abs() < 1e-12, "command {o}");
        assert!(
            tau[b].abs() > 0.1,
            "a real torque on command {o}: {}",
            tau[b]
        );
    }
    assert_jacobian_matches_finite_differences(&mut ev, q, v, target, &jac);
    // Left out (a robot that compensates gravity itself): exactly the file without the model,
    // control and Jacobian, and back in when asked.
    let (mut u_plain, mut jac_plain, mut u_out, mut jac_out) =
        ([0.0; 3], [0.0; 18], [0.0; 3], [0.0; 18]);
    plain
        .evaluator()
        .control_and_jacobian(&q, &v, &target, &mut u_plain, &mut jac_plain)
        .unwrap();
    ev.leave_out_gravity(true);
    ev.control_and_jacobian(&q, &v, &target, &mut u_out, &mut jac_out)
        .unwrap();
    assert_eq!((u_out, jac_out), (u_plain, jac_plain));
    ev.leave_out_gravity(false);
    ev.control(&q, &v, &target, &mut u_out).unwrap();
    assert_eq!(u_out, u);
    let refused = |edit: &dyn Fn(&mut GravityModel), why: &str| {
        let mut m = meta.clone();
        let mut g = model.clone();
        edit(&mut g);
        m.gravity_compensation = Some(g);
        let got = Policy::new(m, plain.layers().to_vec(), plain.normalization().clone());
        match got {
            Err(PolicyError::Invalid(msg)) => assert!(msg.contains(why), "{msg} lacks {why}"),
            other => panic!("accepted or wrong error for {why}: {other:?}"),
        }
    };
    refused(
        &|g| g.bodies[1].joint = "nope".into(),
        "`nope` is not an input joint",
    );
    refused(
        &|g| g.bodies.truncate(2),
        "no body for commanded joint `j1`",
    );
    refused(&|g| g.bodies[1].parent = Some(2), "does not come before");
    refused(&|g| g.bodies[2].axis = [1.0, 1.0, 0.0], "non-unit axis");
    refused(&|g| g.bodies[0].mass = -1.0, "mass -1");
    refused(&|g| g.bodies[0].com[1] = f64::NAN, "non-finite");
    refused(&|g| g.gravity[2] = f64::INFINITY, "gravity is not finite");
    refused(&|g| g.bodies[2].joint = "j0".into(), "listed twice");
    refused(&|g| g.bodies.clear(), "no bodies");
}
