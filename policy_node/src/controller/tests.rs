use super::*;
use crate::testing::small_policy;
use msgs::wire::{Header, Time};

fn state(names: &[&str], q: &[f64], v: &[f64]) -> JointState {
    JointState {
        header: Header {
            stamp: Time::default(),
            frame_id: String::new(),
        },
        name: names.iter().map(|s| s.to_string()).collect(),
        position: q.to_vec(),
        velocity: v.to_vec(),
        effort: vec![],
    }
}

fn controller() -> Controller {
    Controller::new(
        small_policy(&["a", "b", "c"], 1),
        ControllerConfig::default(),
    )
    .unwrap()
}

/// The policy's own (clamped) output for q, v in its joint order.
fn reference(c: &Controller, q: &[f64], v: &[f64], target: [f64; 3]) -> Vec<f64> {
    let mut e = c.policy().evaluator();
    let mut u = vec![0.0; 3];
    e.control(q, v, &target, &mut u).unwrap();
    e.clamp(&mut u);
    u
}

#[test]
fn joints_are_matched_by_name_in_any_order() {
    let mut c = controller();
    let t0 = Instant::now();
    c.on_target([0.1, 0.2, 0.3]).unwrap();
    // The state lists the joints as c, a, b.
    c.on_state(
        &state(&["c", "a", "b"], &[0.3, 0.1, 0.2], &[-0.3, -0.1, -0.2]),
        t0,
        Some(7),
    )
    .unwrap();
    let cmd = c.command(t0);
    assert_eq!(cmd.safe, None);
    assert_eq!(cmd.answers, Some(7));
    let want = reference(&c, &[0.1, 0.2, 0.3], &[-0.1, -0.2, -0.3], [0.1, 0.2, 0.3]);
    assert_eq!(cmd.data, want);
    assert!(
        want.iter().any(|u| u.abs() > 1e-6),
        "a trivial policy proves nothing"
    );
}

#[test]
fn commands_are_clamped_and_published_in_the_requested_order() {
    let config = ControllerConfig {
        command_order: Some(vec!["b".into(), "c".into(), "a".into()]),
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(small_policy(&["a", "b", "c"], 1), config).unwrap();
    let t0 = Instant::now();
    c.on_target([5.0, -5.0, 5.0]).unwrap();
    let q = [3.0, -2.0, 4.0];
    c.on_state(&state(&["a", "b", "c"], &q, &[9.0, 9.0, -9.0]), t0, None)
        .unwrap();
    let want = reference(&c, &q, &[9.0, 9.0, -9.0], [5.0, -5.0, 5.0]);
    let cmd = c.command(t0);
    assert_eq!(cmd.data, vec![want[1], want[2], want[0]]);
    assert!(cmd.data.iter().all(|u| u.abs() <= 1.5));
    assert_eq!(c.command_names(), &["b", "c", "a"]);
    let bad = ControllerConfig {
        command_order: Some(vec!["a".into(), "b".into(), "x".into()]),
        ..ControllerConfig::default()
    };
    assert!(Controller::new(small_policy(&["a", "b", "c"], 1), bad).is_err());
}

#[test]
fn bad_states_are_refused_counted_and_change_nothing() {
    let mut c = controller();
    let t0 = Instant::now();
    c.on_target([0.0; 3]).unwrap();
    let good = state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]);
    c.on_state(&good, t0, Some(1)).unwrap();
    let before = c.command(t0).data;

    type Case = (JointState, fn(&InputError) -> bool);
    let cases: Vec<Case> = vec![
        (
            state(&["a", "b"], &[0.1, 0.2], &[0.0, 0.0]),
            |e| matches!(e, InputError::MissingJoint(j) if j == "c"),
        ),
        (
            state(&["a", "b", "c", "gripper"], &[0.0; 4], &[0.0; 4]),
            |e| matches!(e, InputError::UnknownJoint(j) if j == "gripper"),
        ),
        (
            state(&["a", "b", "a"], &[0.0; 3], &[0.0; 3]),
            |e| matches!(e, InputError::DuplicateJoint(j) if j == "a"),
        ),
        (state(&["a", "b", "c"], &[0.0; 2], &[0.0; 3]), |e| {
            matches!(e, InputError::Lengths { .. })
        }),
        (
            state(&["a", "b", "c"], &[0.0, f64::NAN, 0.0], &[0.0; 3]),
            |e| matches!(e, InputError::NonFinite { what: "position", joint, .. } if joint == "b"),
        ),
        (
            state(&["a", "b", "c"], &[0.0; 3], &[f64::INFINITY, 0.0, 0.0]),
            |e| {
                matches!(
                    e,
                    InputError::NonFinite {
                        what: "velocity",
                        ..
                    }
                )
            },
        ),
    ];
    for (msg, check) in &cases {
        let e = c.on_state(msg, t0, Some(99)).unwrap_err();
        assert!(check(&e), "unexpected error {e}");
    }
    assert!(matches!(
        c.on_state_bytes(&[1, 2, 3, 4, 5, 6, 7], t0, Some(99)),
        Err(InputError::Decode { .. })
    ));
    assert!(c.on_target([f64::NAN, 0.0, 0.0]).is_err());
    assert!(c.on_target_bytes(b"garbage!").is_err());
    let k = c.counters();
    assert_eq!(k.bad_states, 7);
    assert_eq!(
        (
            k.missing_joints,
            k.unknown_joints,
            k.duplicate_joints,
            k.wrong_lengths
        ),
        (1, 1, 1, 1)
    );
    assert_eq!(k.non_finite, 3);
    assert_eq!(k.undecodable, 2);
    assert_eq!(k.bad_targets, 2);
    // The good state still stands, with its sequence.
    let after = c.command(t0);
    assert_eq!(after.data, before);
    assert_eq!(after.answers, Some(1));
}

#[test]
fn extra_joints_are_accepted_when_allowed() {
    let config = ControllerConfig {
        allow_extra_joints: true,
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(small_policy(&["a", "b", "c"], 1), config).unwrap();
    let t0 = Instant::now();
    c.on_target([0.0; 3]).unwrap();
    c.on_state(
        &state(
            &["gripper", "c", "b", "a"],
            &[9.0, 0.3, 0.2, 0.1],
            &[f64::NAN, 0.0, 0.0, 0.0],
        ),
        t0,
        None,
    )
    .unwrap();
    let cmd = c.command(t0);
    assert_eq!(cmd.safe, None);
    assert_eq!(
        cmd.data,
        reference(&c, &[0.1, 0.2, 0.3], &[0.0; 3], [0.0; 3])
    );
}

#[test]
fn watchdog_commands_the_safe_output_and_recovers() {
    let mut c = controller();
    let t0 = Instant::now();
    assert_eq!(c.command(t0).safe, Some(SafeReason::NoState));
    let good = state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]);
    c.on_state(&good, t0, None).unwrap();
    assert_eq!(c.command(t0).safe, Some(SafeReason::NoTarget));
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    let live = c.command(t0);
    assert_eq!(live.safe, None);
    // Default timeout: 1.5 periods of the policy (30 ms).
    assert_eq!(c.timeout(), Duration::from_millis(30));
    let late = t0 + Duration::from_millis(31);
    let safe = c.command(late);
    assert_eq!(safe.safe, Some(SafeReason::StaleState));
    assert_eq!(safe.data, vec![0.0; 3]);
    assert_eq!(c.safe_reason(), Some(SafeReason::StaleState));
    // A fresh state brings the policy back.
    c.on_state(&good, late, None).unwrap();
    let back = c.command(late);
    assert_eq!(back.safe, None);
    assert_eq!(back.data, live.data);
    assert_eq!(c.counters().safe_commands, 3);
}

#[test]
fn hold_keeps_the_last_policy_command() {
    let config = ControllerConfig {
        safe_output: SafeOutput::Hold,
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(small_policy(&["a", "b", "c"], 1), config).unwrap();
    let t0 = Instant::now();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    c.on_state(
        &state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]),
        t0,
        None,
    )
    .unwrap();
    let live = c.command(t0);
    // Stale after 30 ms; held until 30 ms + `hold_for` (500 ms), then zero.
    let held = c.command(t0 + Duration::from_millis(400));
    assert_eq!(held.safe, Some(SafeReason::StaleState));
    assert_eq!(held.data, live.data);
    assert!(live.data.iter().any(|u| *u != 0.0));
    let later = c.command(t0 + Duration::from_millis(600));
    assert_eq!(later.safe, Some(SafeReason::StaleState));
    assert_eq!(later.data, vec![0.0; 3], "hold is bounded");
}

/// Hold is bounded even when nothing asked for a command while the state went stale: the
/// hold time runs from when the state passed its timeout, not from the first safe command.
#[test]
fn hold_counts_from_when_the_state_went_stale() {
    let config = ControllerConfig {
        safe_output: SafeOutput::Hold,
        hold_for: Duration::from_millis(100),
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(small_policy(&["a", "b", "c"], 1), config).unwrap();
    let t0 = Instant::now();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    c.on_state(
        &state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]),
        t0,
        None,
    )
    .unwrap();
    assert_eq!(c.command(t0).safe, None);
    let first_safe = c.command(t0 + Duration::from_secs(5));
    assert_eq!(first_safe.data, vec![0.0; 3]);
}

/// Defect: an empty joint state (or one without every joint) ran the policy on an invented
/// all-zero pose, because the name map was only rebuilt when the name list changed, and at
/// start both lists are empty.
#[test]
fn a_state_without_every_policy_joint_is_refused_at_start() {
    let mut c = controller();
    let t0 = Instant::now();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    for _ in 0..3 {
        let e = c.on_state(&state(&[], &[], &[]), t0, None).unwrap_err();
        assert!(matches!(e, InputError::MissingJoint(_)), "{e}");
        let cmd = c.command(t0);
        assert_eq!(cmd.safe, Some(SafeReason::NoState));
        assert_eq!(cmd.data, vec![0.0; 3]);
    }
    let e = c
        .on_state(&state(&["a", "b"], &[0.1, 0.2], &[0.0; 2]), t0, None)
        .unwrap_err();
    assert_eq!(e, InputError::MissingJoint("c".into()));
    assert_eq!(c.command(t0).safe, Some(SafeReason::NoState));
    assert_eq!(c.counters().missing_joints, 4);
    assert_eq!(c.counters().states, 0);
}

/// A policy reading joints `joints`, commanding `commands` (one linear layer).
fn policy_reading(joints: &[&str], commands: &[&str]) -> Policy {
    let base = small_policy(commands, 1);
    let mut meta = base.meta().clone();
    meta.joint_names = joints.iter().map(|s| s.to_string()).collect();
    let (n, m) = (joints.len(), commands.len());
    let n_in = 2 * n + 3;
    let layer = msgs::policy::Layer {
        inputs: n_in,
        outputs: m,
        weight: (0..n_in * m).map(|i| 0.1 + 0.01 * i as f64).collect(),
        bias: vec![0.5; m],
    };
    let norm = msgs::policy::Normalization {
        input_mean: vec![0.0; n_in],
        input_std: vec![1.0; n_in],
        output_mean: vec![0.0; m],
        output_std: vec![1.0; m],
    };
    Policy::new(meta, vec![layer], norm).unwrap()
}

/// The same defect after a swap whose re-read of the last state failed: the name map was left
/// empty and matched an empty state.
#[test]
fn a_state_without_every_policy_joint_is_refused_after_a_swap() {
    let mut c = Controller::new(
        policy_reading(&["a", "b", "c"], &["a", "b", "c"]),
        ControllerConfig::default(),
    )
    .unwrap();
    let t0 = Instant::now();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    c.on_state(
        &state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]),
        t0,
        None,
    )
    .unwrap();
    assert_eq!(c.command(t0).safe, None);
    // The new policy also reads joint d, which the last state lacks: it waits for a state.
    c.swap_policy(policy_reading(&["a", "b", "c", "d"], &["a", "b", "c"]))
        .unwrap();
    assert_eq!(c.command(t0).safe, Some(SafeReason::NoState));
    let e = c.on_state(&state(&[], &[], &[]), t0, None).unwrap_err();
    assert!(matches!(e, InputError::MissingJoint(_)), "{e}");
    let cmd = c.command(t0);
    assert_eq!(cmd.safe, Some(SafeReason::NoState));
    assert_eq!(cmd.data, vec![0.0; 3]);
    // A state with every joint runs it.
    c.on_state(
        &state(&["d", "a", "b", "c"], &[0.4, 0.1, 0.2, 0.3], &[0.0; 4]),
        t0,
        None,
    )
    .unwrap();
    assert_eq!(c.command(t0).safe, None);
}

/// Defect: 43k distinct names were checked pairwise for duplicates (seconds under the lock).
/// A state longer than any robot's is refused before any name is compared.
#[test]
fn a_state_with_too_many_names_is_refused_before_matching() {
    let config = ControllerConfig {
        allow_extra_joints: true,
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(small_policy(&["a", "b", "c"], 1), config).unwrap();
    let t0 = Instant::now();
    let names: Vec<String> = (0..43_000).map(|i| format!("j{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let zeros = vec![0.0; names.len()];
    let e = c
        .on_state(&state(&refs, &zeros, &zeros), t0, None)
        .unwrap_err();
    assert_eq!(e, InputError::TooManyJoints(43_000));
    assert_eq!(c.counters().too_many_joints, 1);
    // Extra joints up to the bound are still matched (with a set, not pairwise).
    let mut names: Vec<String> = (0..MAX_STATE_JOINTS - 3).map(|i| format!("j{i}")).collect();
    names.extend(["c", "a", "b"].map(String::from));
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut q = vec![0.0; names.len()];
    q[MAX_STATE_JOINTS - 2] = 0.5;
    c.on_state(&state(&refs, &q, &vec![0.0; names.len()]), t0, None)
        .unwrap();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    let want = reference(&c, &[0.5, 0.0, 0.0], &[0.0; 3], [0.2, 0.0, 0.1]);
    assert_eq!(c.command(t0).data, want);
}

/// States from two publishers cannot interleave: an older sequence number is refused while the
/// newer state is fresh; a repeat is taken (a republished state); once the source has gone
/// stale a restarted one (sequence from 0) takes over.
#[test]
fn an_older_sequence_is_refused_while_the_newer_state_is_fresh() {
    let mut c = controller();
    let t0 = Instant::now();
    let good = state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]);
    c.on_state(&good, t0, Some(10)).unwrap();
    let e = c.on_state(&good, t0, Some(3)).unwrap_err();
    assert_eq!(e, InputError::OutOfOrder { seq: 3, last: 10 });
    assert_eq!(c.counters().out_of_order, 1);
    c.on_state(&good, t0, Some(10)).unwrap();
    c.on_state(&good, t0, Some(11)).unwrap();
    let later = t0 + Duration::from_millis(31);
    c.on_state(&good, later, Some(0)).unwrap();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    assert_eq!(c.command(later).answers, Some(0));
}

#[test]
fn hot_swap_runs_the_new_policy_on_the_next_command() {
    let mut c = controller();
    let t0 = Instant::now();
    c.on_target([0.2, 0.0, 0.1]).unwrap();
    c.on_state(
        &state(&["b", "c", "a"], &[0.2, 0.3, 0.1], &[0.0; 3]),
        t0,
        Some(4),
    )
    .unwrap();
    let old = c.command(t0);
    let new_policy = small_policy(&["a", "b", "c"], 2);
    c.swap_policy(new_policy).unwrap();
    let new = c.command(t0);
    assert_eq!(new.safe, None, "no command is missed across a swap");
    assert_eq!(new.answers, Some(4));
    assert_eq!(
        new.data,
        reference(&c, &[0.1, 0.2, 0.3], &[0.0; 3], [0.2, 0.0, 0.1])
    );
    assert_ne!(new.data, old.data);
    // A policy for other joints is refused and the running one keeps going.
    let err = c
        .swap_policy(small_policy(&["a", "b", "x"], 3))
        .unwrap_err();
    assert!(matches!(err, ReloadError::Commands { .. }), "{err}");
    assert_eq!(c.command(t0).data, new.data);
    assert_eq!((c.counters().reloads, c.counters().refused_reloads), (1, 1));
}

/// Defect 6, the rest: with `max_stamp_skew` a state stamped too far from this node's clock
/// (queued or replayed long ago, or from a clock that is off) is refused and counted; within
/// the bound, either way, it is taken. Off by default: stamps are not read at all.
#[test]
fn states_stamped_too_far_from_this_clock_are_refused_when_asked() {
    let wall = std::time::UNIX_EPOCH + Duration::from_secs(1_800_000_000);
    let at = |offset_ms: i64| {
        let t = if offset_ms >= 0 {
            wall + Duration::from_millis(offset_ms as u64)
        } else {
            wall - Duration::from_millis((-offset_ms) as u64)
        };
        let d = t.duration_since(std::time::UNIX_EPOCH).unwrap();
        Time {
            sec: d.as_secs() as i32,
            nanosec: d.subsec_nanos(),
        }
    };
    let off = controller();
    assert!(
        off.check_stamp(&Time::default(), wall).is_ok(),
        "off by default"
    );
    let c = Controller::new(
        small_policy(&["a", "b", "c"], 1),
        ControllerConfig {
            max_stamp_skew: Some(Duration::from_millis(100)),
            ..ControllerConfig::default()
        },
    )
    .unwrap();
    for ms in [-100, -99, 0, 50, 100] {
        assert!(c.check_stamp(&at(ms), wall).is_ok(), "{ms} ms");
    }
    for (ms, ahead) in [(-101, false), (-4200, false), (101, true), (60_000, true)] {
        match c.check_stamp(&at(ms), wall) {
            Err(InputError::Stamp {
                skew,
                ahead: a,
                max,
            }) => {
                assert_eq!(skew, Duration::from_millis(ms.unsigned_abs()), "{ms} ms");
                assert_eq!((a, max), (ahead, Duration::from_millis(100)));
            }
            other => panic!("{ms} ms: {other:?}"),
        }
    }
    // Before the epoch and the zero stamp many publishers leave: far behind.
    let negative = Time {
        sec: -5,
        nanosec: 0,
    };
    assert!(matches!(
        c.check_stamp(&negative, wall),
        Err(InputError::Stamp { ahead: false, .. })
    ));

    // Through on_state, against the real clock: a zero stamp is refused and counted, a state
    // stamped now runs the policy.
    let mut c = c;
    let t0 = Instant::now();
    c.on_target([0.1, 0.2, 0.3]).unwrap();
    let mut msg = state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]);
    let e = c.on_state(&msg, t0, Some(1)).unwrap_err();
    assert!(e.to_string().contains("behind this node's clock"), "{e}");
    assert_eq!(c.counters().bad_stamps, 1);
    assert_eq!(c.command(t0).safe, Some(SafeReason::NoState));
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    msg.header.stamp = Time {
        sec: now.as_secs() as i32,
        nanosec: now.subsec_nanos(),
    };
    c.on_state(&msg, t0, Some(2)).unwrap();
    assert_eq!(c.command(t0).safe, None);
    assert_eq!(c.counters().bad_stamps, 1);
}

/// A robot that publishes a joint the policy assumes locked: taken at the locked position (and
/// not an unknown joint), refused with a message naming both positions beyond the tolerance.
#[test]
fn a_locked_joint_at_another_position_is_refused() {
    let p = small_policy(&["a", "b", "c"], 1);
    let mut meta = p.meta().clone();
    meta.locked.insert("finger".into(), 0.02);
    let p = Policy::new(meta, p.layers().to_vec(), p.normalization().clone()).unwrap();
    let mut c = Controller::new(p, ControllerConfig::default()).unwrap();
    let now = Instant::now();
    let names = ["a", "b", "c", "finger"];
    let ok = state(&names, &[0.1, 0.2, 0.3, 0.0205], &[0.0; 4]);
    c.on_state(&ok, now, Some(1)).unwrap();
    let bad = state(&names, &[0.1, 0.2, 0.3, 0.04], &[0.0; 4]);
    let e = c.on_state(&bad, now, Some(2)).unwrap_err();
    let msg = e.to_string();
    println!("{msg}");
    assert!(matches!(e, InputError::LockedJoint { .. }), "{e:?}");
    assert!(
        msg.contains("\"finger\"") && msg.contains("0.04") && msg.contains("0.02"),
        "{msg}"
    );
    // Without the locked joint in the message, the state is taken (the simulator publishes only
    // the actuated joints).
    c.on_state(
        &state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]),
        now,
        Some(3),
    )
    .unwrap();
}

/// A target at `p` stamped `stamp` seconds.
fn stamped(p: [f64; 3], stamp: f64) -> PointStamped {
    PointStamped {
        header: Header {
            stamp: Time::from_secs(stamp),
            frame_id: "world".into(),
        },
        point: msgs::wire::Point::from_array(p),
    }
}

/// A policy that reads the target's velocity gets the estimate from the targets' stamps: a
/// target moving at a constant velocity is answered with the policy's output for that velocity,
/// a jump with its output for a still target; a policy without the feature is unaffected.
#[test]
fn the_target_velocity_is_estimated_from_the_stamps() {
    use crate::target_velocity::JUMP_SPEED;
    let features = vec![
        msgs::policy::Feature::JointPositions,
        msgs::policy::Feature::JointVelocities,
        msgs::policy::Feature::Target,
        msgs::policy::Feature::TargetVelocity,
    ];
    let policy = crate::testing::small_policy_reading(&["a", "b", "c"], 3, 0.02, features);
    let mut c = Controller::new(policy, ControllerConfig::default()).unwrap();
    let (q, v) = ([0.1, 0.2, 0.3], [0.0; 3]);
    let out = |c: &Controller, target: [f64; 3], vel: [f64; 3]| {
        let mut e = c.policy().evaluator();
        e.set_target_velocity(vel);
        let mut u = vec![0.0; 3];
        e.control(&q, &v, &target, &mut u).unwrap();
        e.clamp(&mut u);
        u
    };
    let vel = [0.08, -0.05, 0.02];
    let t0 = Instant::now();
    let mut p = [0.0; 3];
    for k in 0..60 {
        let stamp = 10.0 + 0.02 * k as f64;
        p = std::array::from_fn(|i| 0.2 + vel[i] * stamp);
        c.on_target_msg(&stamped(p, stamp), t0).unwrap();
    }
    c.on_state(&state(&["a", "b", "c"], &q, &v), t0, Some(1))
        .unwrap();
    let moving = c.command(t0);
    assert_eq!(moving.safe, None);
    let want = out(&c, p, vel);
    for (a, b) in moving.data.iter().zip(&want) {
        assert!((a - b).abs() < 1e-6, "{:?} vs {want:?}", moving.data);
    }
    let still = out(&c, p, [0.0; 3]);
    assert!(
        still.iter().zip(&want).any(|(a, b)| (a - b).abs() > 1e-3),
        "the velocity must change the command for the test to show anything"
    );
    // A jump: a still target from then on.
    let jump = [p[0] + JUMP_SPEED * 0.05, p[1], p[2]];
    let msg = stamped(jump, 10.0 + 0.02 * 60.0);
    c.on_target_msg(&msg, t0).unwrap();
    assert_eq!(c.command(t0).data, out(&c, jump, [0.0; 3]));
    // The plain policy's command does not depend on it.
    let mut plain = controller();
    plain.on_target_msg(&msg, t0).unwrap();
    plain
        .on_state(&state(&["a", "b", "c"], &q, &v), t0, Some(1))
        .unwrap();
    assert_eq!(plain.command(t0).data, reference(&plain, &q, &v, jump));
}

/// A velocity target (a `TwistStamped` on `target_velocity`, the swimmer's): the policy reads
/// the twist's linear part; a `PointStamped`, garbage or a non-finite velocity is refused and
/// counted; a reload that would move the target to another topic or message is refused.
#[test]
fn a_velocity_target_is_read_from_its_twist_and_only_from_it() {
    use crate::testing::with_task_input;
    use msgs::policy::TaskInput;
    use msgs::wire::TargetMessage;
    let twist_policy = |seed| {
        with_task_input(
            &small_policy(&["a", "b", "c"], seed),
            TaskInput::target_velocity(),
        )
    };
    let mut c = Controller::new(twist_policy(1), ControllerConfig::default()).unwrap();
    assert_eq!(c.task_input(), &TaskInput::target_velocity());
    let header = Header {
        stamp: Time::from_secs(2.0),
        frame_id: "world".into(),
    };
    let twist = TargetMessage::TwistStamped
        .encode(header.clone(), [0.12, -0.01, 0.0])
        .unwrap();
    c.on_target_bytes(&twist).unwrap();
    let t0 = Instant::now();
    c.on_state(
        &state(&["a", "b", "c"], &[0.1, 0.2, 0.3], &[0.0; 3]),
        t0,
        Some(1),
    )
    .unwrap();
    let cmd = c.command(t0);
    assert_eq!(cmd.safe, None);
    let want = reference(&c, &[0.1, 0.2, 0.3], &[0.0; 3], [0.12, -0.01, 0.0]);
    assert_eq!(cmd.data, want);
    assert_ne!(
        want,
        reference(&c, &[0.1, 0.2, 0.3], &[0.0; 3], [0.0; 3]),
        "the target must change the command for this test to mean anything"
    );

    // A point on the velocity topic does not decode as a twist: refused, the velocity held.
    let point = TargetMessage::PointStamped
        .encode(header.clone(), [1.0, 1.0, 1.0])
        .unwrap();
    let e = c.on_target_bytes(&point).unwrap_err();
    assert!(matches!(e, InputError::Decode { .. }), "{e}");
    let e = c
        .on_target_bytes(
            &TargetMessage::TwistStamped
                .encode(header, [f64::NAN, 0.0, 0.0])
                .unwrap(),
        )
        .unwrap_err();
    assert!(
        matches!(e, InputError::NonFiniteTarget { axis: 'x', .. }),
        "{e}"
    );
    // A decoded point is refused by its type too.
    let e = c
        .on_target_msg(
            &PointStamped {
                header: Header::default(),
                point: msgs::wire::Point::from_array([1.0; 3]),
            },
            t0,
        )
        .unwrap_err();
    assert!(matches!(e, InputError::TargetMessage { .. }), "{e}");
    assert_eq!(c.command(t0).data, want);
    assert_eq!((c.counters().targets, c.counters().bad_targets), (1, 3));

    // The same policy reading a point is refused on reload, and the running one goes on.
    let err = c
        .swap_policy(small_policy(&["a", "b", "c"], 2))
        .unwrap_err();
    assert!(matches!(err, ReloadError::TaskInput { .. }), "{err}");
    assert!(err.to_string().contains("target_velocity"), "{err}");
    c.swap_policy(twist_policy(2)).unwrap();
    assert_eq!(
        c.command(t0).data,
        reference(&c, &[0.1, 0.2, 0.3], &[0.0; 3], [0.12, -0.01, 0.0])
    );
}
