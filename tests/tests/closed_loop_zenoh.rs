//! The product end to end over zenoh on loopback: the shipped arm policy in `policy_node`'s
//! front end, the rapier arm in `sim_node`'s, each with its own zenoh session over TCP on
//! 127.0.0.1 (multicast scouting off), in lockstep so nothing depends on machine speed.
//!
//! `cargo test -p tests --test closed_loop_zenoh -- --nocapture` prints the tracking reports.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use msgs::policy::{Layer, Policy};
use msgs::wire::{self, Float64MultiArray, JointState, Point, PointStamped};
use policy_node::controller::{ControllerConfig, Counters};
use sim_node::sim::{DragOverrides, Report, SimConfig, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{
    arm_sim, arm_sim_jumping_every, check_jumps, free_port, joint_state, keys, lockstep_config,
    run_sim_lockstep, session, shipped_policy, start_policy, target, ARM_JOINTS,
};
use transport::Seq;

/// Hand–target distance bounds for the slow figure-eight (10 cm half-width, 10 s a lap, i.e.
/// up to about 8 cm/s), and the time allowed to reach each jump (within 5 cm).
const DRAG_MEAN: f64 = 0.01;
const DRAG_WORST: f64 = 0.03;
const REACH_TIME: f64 = 2.0;

/// The shipped policy and `sim` in lockstep for `seconds`, under namespace `ns`.
async fn lockstep_loop(ns: &str, sim: Simulator, seconds: f64) -> (Report, Counters) {
    let port = free_port();
    let (sim_keys, policy_keys) = keys(ns);
    let policy = start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys,
        None,
    )
    .await;
    let report = run_sim_lockstep(sim, port, sim_keys, seconds, Duration::from_secs(120))
        .await
        .expect("the closed loop runs to the end");
    (report, policy.stop().await)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arm_follows_a_dragged_target_and_reaches_jumps_in_lockstep() {
    let sim = arm_sim(vec![(TargetKind::Figure8, 10.0), (TargetKind::Jumps, 10.0)]);
    let (report, counters) = lockstep_loop("loop", sim, 20.0).await;
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");

    assert_eq!(report.steps, 1000);
    let drag = &report.segments[0];
    assert!(
        drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST,
        "figure-eight tracking: mean {:.3} m, worst {:.3} m",
        drag.mean_distance,
        drag.max_distance
    );
    check_jumps(&report.segments[1], REACH_TIME);
    // Every state was answered by the policy, and each answer applied once (a spare answer to a
    // republished state, on a slow machine, is counted stale and discarded, so `stale` is not
    // asserted: it depends on timing).
    assert_eq!(report.commands.accepted, 1000);
    assert_eq!(report.commands.rejected(), 0);
    assert_eq!(counters.bad_states, 0);
    assert!(counters.states >= 1000);
}

/// Issue 17: at rest after each reach, with no drift and no limit cycle, through holds of 11.5 s,
/// far past the 2 s horizon of the training trajectories. `hold_motions` is how far the hand
/// still moved from 5 s after each jump to the next, whatever its offset from the target.
/// Measured on the four jumps: reached in 0.20–0.34 s, motion 0.23–2.48 mm, final distances
/// 0.4–6.2 mm (over eight jumps, `sim_node --task arm --target jumps:92 --jump-interval 11.5
/// --lockstep`: motion up to 4.8 mm, final distances up to 7.1 mm). A policy that drifts or
/// cycles by a centimetre in those 6.5 s fails.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arm_holds_still_after_each_reach_in_lockstep() {
    let sim = arm_sim_jumping_every(vec![(TargetKind::Jumps, 46.0)], 11.5);
    let (report, _) = lockstep_loop("hold", sim, 46.0).await;
    print!("{}", report.to_text());
    let jumps = &report.segments[0];
    assert_eq!(jumps.hold_motions.len(), 4, "{jumps:?}");
    for k in 0..4 {
        let t = jumps.reach_times[k].unwrap_or_else(|| panic!("jump {k} was not reached"));
        assert!(t <= REACH_TIME, "jump {k} took {t:.2} s");
        let (moved, last) = (jumps.hold_motions[k], jumps.final_distances[k]);
        assert!(
            moved.is_finite() && moved < 0.01,
            "jump {k}: the hand moved {moved:.4} m while holding"
        );
        assert!(last < 0.01, "jump {k} ended {last:.4} m from its target");
    }
    assert_eq!(report.commands.accepted, 2300);
    assert_eq!(report.commands.rejected(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_on_every_topic_is_counted_and_the_loop_keeps_going() {
    let port = free_port();
    let (sim_keys, policy_keys) = keys("bad");
    let policy = start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys.clone(),
        None,
    )
    .await;
    // A faulty third node floods every topic with garbage while the loop runs.
    let vandal = session(None, Some(port)).await;
    let k = policy_keys.clone();
    let vandal_session = vandal.clone();
    let flood = tokio::spawn(async move {
        let arm = ARM_JOINTS;
        let bad_states = [
            b"\x00\x01\x00\x00garbage".to_vec(),
            vec![0xff; 3],
            wire::encode(&joint_state(&arm, &[0.1, f64::NAN, 0.0, 0.5], &[0.0; 4])).unwrap(),
            wire::encode(&joint_state(
                &["elbow", "wrist", "thumb", "pinky"],
                &[0.0; 4],
                &[0.0; 4],
            ))
            .unwrap(),
            wire::encode(&joint_state(&arm[..3], &[0.0; 3], &[0.0; 3])).unwrap(),
            wire::encode(&joint_state(
                &[arm[0], arm[1], arm[2], arm[3], "gripper"],
                &[0.0; 5],
                &[0.0; 5],
            ))
            .unwrap(),
        ];
        let bad_targets = [
            vec![1, 2, 3],
            wire::encode(&target([f64::INFINITY, 0.0, 0.0])).unwrap(),
        ];
        let bad_commands = [
            b"\x00\x01\x00\x00\xff\xff\xff\xff".to_vec(),
            wire::encode(&Float64MultiArray::vector("joints", vec![1.0, 2.0])).unwrap(),
            wire::encode(&Float64MultiArray::vector(
                "joints",
                vec![0.0, f64::NAN, 0.0, 0.0],
            ))
            .unwrap(),
        ];
        for round in 0..40 {
            for p in &bad_states {
                vandal_session
                    .put(&k.joint_states, p.clone())
                    .await
                    .unwrap();
            }
            for p in &bad_targets {
                vandal_session.put(&k.target, p.clone()).await.unwrap();
            }
            for p in &bad_commands {
                vandal_session.put(&k.commands, p.clone()).await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(if round < 5 { 5 } else { 20 })).await;
        }
    });
    let sim = arm_sim(vec![(TargetKind::Figure8, 8.0)]);
    let report = run_sim_lockstep(sim, port, sim_keys, 8.0, Duration::from_secs(120))
        .await
        .expect("the loop survives the garbage");
    flood.await.unwrap();
    let counters = policy.stop().await;
    vandal.close().await.ok();
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");

    assert_eq!(report.steps, 400);
    assert!(counters.undecodable > 0 && counters.non_finite > 0);
    assert!(counters.missing_joints > 0 && counters.unknown_joints > 0);
    assert!(counters.bad_targets > 0);
    assert!(
        report.commands.undecodable > 0,
        "garbage commands reached the simulator"
    );
    assert!(report.commands.wrong_length > 0 && report.commands.non_finite > 0);
    // The policy kept control: good tracking despite the flood.
    let drag = &report.segments[0];
    assert!(
        drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST,
        "tracking under garbage: mean {:.3}, worst {:.3}",
        drag.mean_distance,
        drag.max_distance
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchdog_commands_zero_when_state_stops_and_recovers() {
    // Here the test is the robot: it publishes states at 50 Hz, pauses, and resumes.
    let port = free_port();
    let (_, policy_keys) = keys("dog");
    let policy = start_policy(
        &shipped_policy(),
        ControllerConfig::default(),
        port,
        policy_keys.clone(),
        None,
    )
    .await;
    let robot = session(None, Some(port)).await;
    let commands = robot
        .declare_subscriber(&policy_keys.commands)
        .await
        .unwrap();
    let target = wire::encode(&target([0.25, 0.0, -0.3])).unwrap();
    let state = wire::encode(&joint_state(&ARM_JOINTS, &[0.6, 0.5, 0.0, 1.0], &[0.0; 4])).unwrap();
    // Wait until the node hears us (the first commands answer states).
    let period = Duration::from_millis(20);
    let mut seq = 0u64;
    let publish = |seq: u64| {
        let robot = robot.clone();
        let state = state.clone();
        let target = target.clone();
        let key_s = policy_keys.joint_states.clone();
        let key_t = policy_keys.target.clone();
        async move {
            robot.put(&key_t, target).await.unwrap();
            robot
                .put(&key_s, state)
                .attachment(Seq(seq).to_attachment())
                .await
                .unwrap();
        }
    };
    // Phase 1: live. Publish until an answer to a state arrives, then for 0.4 s more.
    let live_until = loop {
        publish(seq).await;
        seq += 1;
        tokio::time::sleep(period).await;
        let mut answered = false;
        while let Ok(Some(s)) = commands.try_recv() {
            answered |= Seq::from_attachment(s.attachment()).is_some_and(|s| s.0 < seq);
        }
        if answered {
            break Instant::now() + Duration::from_millis(400);
        }
        assert!(seq < 500, "policy_node never answered");
    };
    let mut live = Vec::new();
    let mut last_state = Instant::now();
    while Instant::now() < live_until {
        publish(seq).await;
        last_state = Instant::now();
        seq += 1;
        tokio::time::sleep(period).await;
        while let Ok(Some(s)) = commands.try_recv() {
            live.push(
                wire::decode::<Float64MultiArray>(&s.payload().to_bytes())
                    .unwrap()
                    .data,
            );
        }
    }
    assert!(
        live.iter().any(|u| u.iter().any(|x| *x != 0.0)),
        "the policy was running"
    );
    // Phase 2: the robot goes silent.
    let silent_at = last_state;
    let mut first_safe = None;
    while Instant::now() < silent_at + Duration::from_millis(500) {
        if let Ok(Ok(s)) = tokio::time::timeout(period, commands.recv_async()).await {
            let u = wire::decode::<Float64MultiArray>(&s.payload().to_bytes())
                .unwrap()
                .data;
            if u.iter().all(|x| *x == 0.0) && first_safe.is_none() {
                first_safe = Some(silent_at.elapsed());
            }
        }
    }
    let delay = first_safe.expect("a safe (zero) command after the state stopped");
    println!("first safe command {delay:?} after the last state (timeout 30 ms, period 20 ms)");
    // Not a timing assertion (the machine may be loaded): the bound that matters, two control
    // periods, is checked deterministically in the controller's own tests; this only catches a
    // watchdog that never fires in time at all.
    assert!(
        delay < Duration::from_millis(400),
        "safe output only after {delay:?}"
    );
    // Phase 3: the robot is back; the policy resumes by itself.
    let mut resumed = false;
    for _ in 0..50 {
        publish(seq).await;
        seq += 1;
        tokio::time::sleep(period).await;
        while let Ok(Some(s)) = commands.try_recv() {
            let u = wire::decode::<Float64MultiArray>(&s.payload().to_bytes())
                .unwrap()
                .data;
            resumed |= u.iter().any(|x| *x != 0.0);
        }
        if resumed {
            break;
        }
    }
    assert!(resumed, "the policy did not resume when state returned");
    let counters = policy.stop().await;
    robot.close().await.ok();
    assert!(counters.safe_commands > 0);
}

/// The shipped policy with every output bias nudged: a different, still valid controller.
fn nudged(policy: &Policy, by: f64) -> Policy {
    let mut layers: Vec<Layer> = policy.layers().to_vec();
    let last = layers.last_mut().unwrap();
    last.bias.iter_mut().for_each(|b| *b += by);
    Policy::new(
        policy.meta().clone(),
        layers,
        policy.normalization().clone(),
    )
    .unwrap()
}

/// The policy's command for one state, target and target velocity, as the node computes it:
/// the evaluator's output clamped to the policy's control limits.
fn evaluate(
    policy: &Policy,
    q: &[f64],
    v: &[f64],
    target: &[f64; 3],
    target_velocity: [f64; 3],
) -> Vec<f64> {
    let mut u = vec![0.0; policy.outputs()];
    let mut eval = policy.evaluator();
    eval.set_target_velocity(target_velocity);
    eval.control(q, v, target, &mut u).expect("evaluates");
    eval.clamp(&mut u);
    u
}

/// Whether `u` is `policy`'s command for the state: with the target velocity the relay
/// estimated as the node does (`policy_node::target_velocity`, from the same stamped targets in
/// the same order), or with zero, which the node reads once its last target is older than
/// `MAX_GAP` by its own clock (the relay holds answers back for up to 200 ms).
/// `Some(true)` where it matched with a non-zero estimate.
fn answers(policy: &Policy, u: &[f64], seen: &Seen) -> Option<bool> {
    let (q, v, target, _, velocity) = seen;
    [*velocity, [0.0; 3]]
        .iter()
        .position(|&w| u == evaluate(policy, q, v, target, w).as_slice())
        .map(|k| k == 0 && *velocity != [0.0; 3])
}

/// Which policy a command came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    Old,
    New,
    Neither,
}

/// Where the hot-reload test's relay is, set by simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The original file: every answer is forwarded.
    Before,
    /// The new file is in place; answers of the old policy are held back (the simulator
    /// republishes the state) until the watcher has swapped.
    AwaitNew,
    New,
    /// The corrupt file is in place: answers are held back for many watch periods, so the
    /// watcher has certainly looked at it before the loop goes on.
    Corrupt(Instant),
    AfterCorrupt,
}

/// A state as the relay saw it: position, velocity, the target of that state, simulated time,
/// and the target velocity estimated from the targets before it.
type Seen = (Vec<f64>, Vec<f64>, [f64; 3], f64, [f64; 3]);

/// What the relay saw and did.
#[derive(Default)]
struct Relay {
    /// Per state sequence: position, velocity, the target of that state, and simulated time.
    states: std::collections::HashMap<u64, Seen>,
    /// Per state: the torque the simulator reported applying while publishing it.
    efforts: std::collections::HashMap<u64, Vec<f64>>,
    target: [f64; 3],
    /// The node's estimator, fed the targets the relay forwards.
    target_velocity: policy_node::target_velocity::TargetVelocity,
    /// Every command forwarded to the simulator: the state it answers, where it came from.
    forwarded: Vec<(u64, Vec<f64>, Source)>,
    held_back: u64,
    /// Commands that matched a policy with a non-zero target velocity estimate.
    moving_answers: usize,
    switched_at: Option<f64>,
    corrupt_written: bool,
    errors: Vec<String>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hot_reload_swaps_mid_run_and_refuses_a_corrupt_file() {
    const SWAP_AT: f64 = 2.0;
    const CORRUPT_AT: f64 = 4.0;
    const SECONDS: f64 = 8.0;
    const WATCH: Duration = Duration::from_millis(20);
    let dir = std::env::temp_dir().join(format!("hot-reload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("arm.safetensors");
    let old = Policy::read(&shipped_policy()).unwrap();
    old.write(&file).unwrap();
    let new = nudged(&old, 0.05);

    // The test sits between the two nodes (simulator on namespace `reload_sim`, policy on
    // `reload_pol`), relaying target, state and command; it replaces the policy file at
    // simulated times, and checks every command against both policies.
    let port = free_port();
    let (sim_keys, _) = keys("reload_sim");
    let (_, policy_keys) = keys("reload_pol");
    let policy = start_policy(
        &file,
        lockstep_config(),
        port,
        policy_keys.clone(),
        Some(WATCH),
    )
    .await;
    let relay = Arc::new(Mutex::new((Relay::default(), Phase::Before)));
    let client = session(None, Some(port)).await;
    use transport::zenoh::Wait;

    let (r, c, key) = (relay.clone(), client.clone(), policy_keys.target.clone());
    let _targets = client
        .declare_subscriber(&sim_keys.target)
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if let Ok(p) = wire::decode::<PointStamped>(&bytes) {
                let relay = &mut r.lock().unwrap().0;
                relay.target = p.point.to_array();
                relay.target_velocity.update(
                    relay.target,
                    p.header.stamp.as_secs(),
                    Instant::now(),
                );
            }
            let _ = c.put(&key, bytes.into_owned()).wait();
        })
        .await
        .unwrap();

    let (r, c, key) = (
        relay.clone(),
        client.clone(),
        policy_keys.joint_states.clone(),
    );
    let (file_s, dir_s, new_s) = (file.clone(), dir.clone(), new.clone());
    let _states = client
        .declare_subscriber(&sim_keys.joint_states)
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let (Some(seq), Ok(js)) = (
                Seq::from_attachment(sample.attachment()),
                wire::decode::<JointState>(&bytes),
            ) else {
                return;
            };
            let t = js.header.stamp.as_secs();
            {
                let mut guard = r.lock().unwrap();
                let (relay, phase) = &mut *guard;
                let target = relay.target;
                let velocity = relay.target_velocity.at(Instant::now());
                relay
                    .states
                    .insert(seq.0, (js.position, js.velocity, target, t, velocity));
                relay.efforts.insert(seq.0, js.effort);
                let tmp = dir_s.join("arm.tmp");
                if *phase == Phase::Before && t >= SWAP_AT {
                    // A new policy replaces the file atomically.
                    new_s.write(&tmp).unwrap();
                    std::fs::rename(&tmp, &file_s).unwrap();
                    *phase = Phase::AwaitNew;
                } else if *phase == Phase::New && t >= CORRUPT_AT {
                    // Then a corrupt one (one flipped byte in the tensor data).
                    let mut b = std::fs::read(&file_s).unwrap();
                    let n = b.len();
                    b[n - 9] ^= 0x5a;
                    std::fs::write(&tmp, &b).unwrap();
                    std::fs::rename(&tmp, &file_s).unwrap();
                    relay.corrupt_written = true;
                    *phase = Phase::Corrupt(Instant::now());
                }
            }
            let _ = c
                .put(&key, bytes.into_owned())
                .attachment(seq.to_attachment())
                .wait();
        })
        .await
        .unwrap();

    let (r, c, key) = (relay.clone(), client.clone(), sim_keys.commands.clone());
    let (old_c, new_c) = (old.clone(), new.clone());
    let _commands = client
        .declare_subscriber(&policy_keys.commands)
        .callback(move |sample| {
            let Some(seq) = Seq::from_attachment(sample.attachment()) else {
                return;
            };
            if seq.0 == policy_node::zenoh_front::NO_STATE {
                return; // the watchdog's safe output before the first state
            }
            let mut guard = r.lock().unwrap();
            let (relay, phase) = &mut *guard;
            let Some(seen) = relay.states.get(&seq.0).cloned() else {
                relay
                    .errors
                    .push(format!("a command for unknown state {}", seq.0));
                return;
            };
            let u = match wire::decode::<Float64MultiArray>(&sample.payload().to_bytes()) {
                Ok(m) => m.data,
                Err(e) => {
                    relay.errors.push(format!("state {}: {e}", seq.0));
                    return;
                }
            };
            let t = seen.3;
            let (old_match, new_match) = (answers(&old_c, &u, &seen), answers(&new_c, &u, &seen));
            relay.moving_answers += usize::from(old_match.or(new_match) == Some(true));
            let source = if old_match.is_some() {
                Source::Old
            } else if new_match.is_some() {
                Source::New
            } else {
                Source::Neither
            };
            let forward = match *phase {
                Phase::Before | Phase::New | Phase::AfterCorrupt => true,
                Phase::AwaitNew if source == Source::New => {
                    relay.switched_at = Some(t);
                    *phase = Phase::New;
                    true
                }
                Phase::AwaitNew => false,
                Phase::Corrupt(at) if at.elapsed() >= 10 * WATCH => {
                    *phase = Phase::AfterCorrupt;
                    true
                }
                Phase::Corrupt(_) => false,
            };
            if !forward {
                relay.held_back += 1;
                return;
            }
            relay.forwarded.push((seq.0, u.clone(), source));
            let payload = wire::encode(&Float64MultiArray::vector("joints", u)).unwrap();
            let _ = c.put(&key, payload).attachment(seq.to_attachment()).wait();
        })
        .await
        .unwrap();

    let sim = arm_sim(vec![(TargetKind::Figure8, SECONDS)]);
    let report = run_sim_lockstep(sim, port, sim_keys, SECONDS, Duration::from_secs(120))
        .await
        .expect("the loop ran through the swaps");
    let counters = policy.stop().await;
    client.close().await.ok();
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    let (relay, phase) = &*relay.lock().unwrap();
    println!(
        "swapped at t = {:?} s; {} answers held back",
        relay.switched_at, relay.held_back
    );
    assert!(relay.errors.is_empty(), "{:?}", relay.errors);
    assert_eq!(
        *phase,
        Phase::AfterCorrupt,
        "the run ended before the last phase"
    );
    let switched = relay.switched_at.expect("the new policy took over");
    assert!(switched >= SWAP_AT);
    assert!(relay.corrupt_written);

    // One command per step, each from the old policy before the swap and from the new one
    // after it, also after the corrupt file: computed from the very state and target it
    // answers, bit for bit. And it is what the simulator applied. (On a slow machine a state
    // may be republished and answered twice: the spare answer is forwarded too, and the
    // simulator discards it as stale.)
    assert_eq!(report.steps, 400);
    assert_eq!(report.commands.accepted, 400);
    let mut next = 0;
    for (seq, u, source) in &relay.forwarded {
        assert!(
            *seq == next || *seq + 1 == next,
            "state {seq} answered after {next}"
        );
        next = seq + 1;
        let t = relay.states[seq].3;
        let want = if t < switched {
            Source::Old
        } else {
            Source::New
        };
        assert_eq!(*source, want, "state {seq} at t = {t:.2} s");
        if *seq + 1 < report.steps {
            assert_eq!(&relay.efforts[&(seq + 1)], u, "applied in step {seq}");
        }
    }
    assert_eq!(next, 400, "every state answered");
    // The figure-eight moves the target: the node's velocity estimate was in the commands.
    println!("{} answers with the target moving", relay.moving_answers);
    assert!(relay.moving_answers > 300, "{}", relay.moving_answers);
    assert_eq!(counters.reloads, 1, "the new file was swapped in once");
    assert_eq!(counters.refused_reloads, 1, "the corrupt file was refused");
    let drag = &report.segments[0];
    assert!(drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_runs_are_identical() {
    // The physics only: timing counters (`stale`) may differ between runs on a loaded machine.
    let mut runs = Vec::new();
    for run in 0..2 {
        let sim = arm_sim(vec![(TargetKind::Figure8, 3.0), (TargetKind::Jumps, 3.0)]);
        let (report, _) = lockstep_loop(&format!("same{run}"), sim, 6.0).await;
        println!("run {run}: {:?}", report.commands);
        runs.push(tests::physics(&report));
    }
    assert_eq!(runs[0]["steps"], 300);
    assert_eq!(runs[0]["accepted"], 300);
    assert_eq!(runs[0], runs[1], "lockstep must not depend on timing");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_drags_the_target_over_the_topic() {
    let port = free_port();
    let (sim_keys, policy_keys) = keys("drag");
    let policy = start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys.clone(),
        None,
    )
    .await;
    // A person's drag, replayed in simulated time so the test is deterministic: on each joint
    // state the client publishes the target for that state's time stamp, sliding 10 cm along
    // y over 2 s, then resting.
    let hand = arm_sim(vec![(TargetKind::Fixed, 1.0)]).hand();
    let client = session(None, Some(port)).await;
    let key = policy_keys.target.clone();
    let c = client.clone();
    let _drag = client
        .declare_subscriber(&policy_keys.joint_states)
        .callback(move |sample| {
            let Ok(js) = wire::decode::<JointState>(&sample.payload().to_bytes()) else {
                return;
            };
            let s = (js.header.stamp.as_secs() / 2.0).min(1.0);
            let p = PointStamped {
                header: js.header.clone(),
                point: Point {
                    x: hand[0],
                    y: hand[1] + 0.1 * s,
                    z: hand[2],
                },
            };
            use transport::zenoh::Wait;
            let _ = c.put(&key, wire::encode(&p).unwrap()).wait();
        })
        .await
        .unwrap();
    let sim = arm_sim(vec![(TargetKind::Topic, 4.0)]);
    let report = run_sim_lockstep(sim, port, sim_keys, 4.0, Duration::from_secs(120))
        .await
        .unwrap();
    let counters = policy.stop().await;
    client.close().await.ok();
    print!("{}", report.to_text());
    // The simulator tracked the client's target (its report measures the distance to it), and
    // the hand followed it.
    let seg = &report.segments[0];
    assert!(counters.targets > 0);
    let moved = report.final_target[1] - hand[1];
    assert!(
        (moved - 0.1).abs() < 1e-9,
        "the client's drag reached the simulator: {moved}"
    );
    let gap: f64 = (0..3)
        .map(|i| (report.final_hand[i] - report.final_target[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        gap < 0.03,
        "the hand ended {gap:.3} m from the dragged target"
    );
    // A hand that never moved would be 0.1 min(t/2, 1) from the target at time t: over the
    // steps the statistics count (after the 1 s settle), the followed hand must be much closer
    // on average and closer at worst.
    let still: Vec<f64> = (50..=200)
        .map(|n| 0.1 * (n as f64 * 0.02 / 2.0).min(1.0))
        .collect();
    let still_mean = still.iter().sum::<f64>() / still.len() as f64;
    let still_max = still.iter().copied().fold(0.0, f64::max);
    println!(
        "still hand: mean {still_mean:.3} m, worst {still_max:.3} m; followed: mean {:.3} m, \
         worst {:.3} m",
        seg.mean_distance, seg.max_distance
    );
    assert!(
        seg.mean_distance < 0.25 * still_mean && seg.max_distance < 0.3 * still_max,
        "following the client's target: mean {:.3}, worst {:.3}; a still hand: mean {:.3}, \
         worst {:.3}",
        seg.mean_distance,
        seg.max_distance,
        still_mean,
        still_max
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_kilohertz_control_rate_tracks_in_lockstep() {
    // A 1 kHz control period (one physics step per command) in simulated time; how fast the
    // loop runs on this machine is measured by `loop_bench`, not here.
    let sim = Simulator::new(
        SimTask::arm(),
        SimConfig {
            rate: 1000.0,
            ..SimConfig::default()
        },
        vec![(TargetKind::Figure8, 3.0)],
        DragOverrides {
            period: 10.0,
            ..DragOverrides::default()
        },
    )
    .unwrap();
    assert_eq!(sim.substeps(), 1);
    let (report, _) = lockstep_loop("khz", sim, 3.0).await;
    print!("{}", report.to_text());
    assert_eq!(report.steps, 3000);
    assert_eq!(report.commands.accepted, 3000);
    let seg = &report.segments[0];
    assert!(seg.mean_distance < DRAG_MEAN && seg.max_distance < DRAG_WORST);
}

/// A state's sequence number and the torque it says was applied.
type Published = (u64, Vec<f64>);

/// The torque a fake controller answers state `seq` with: distinct for each answer, small
/// enough never to be clamped.
fn fake_torque(seq: u64) -> Vec<f64> {
    vec![1e-3 * (seq + 1) as f64, 0.0, 0.0, 0.0]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_time_mode_holds_commands_and_counts() {
    // The test is a controller that answers only the even states, each with its own torque.
    // In real time the simulator must then find about every other period without a command
    // (missing) and hold the last torque through it; and simulated time may not run ahead of
    // the wall clock. Only what holds on any machine, however loaded, is asserted.
    let port = free_port();
    let (sim_keys, _) = keys("rt");
    let listener = session(Some(port), None).await;
    let seen: Arc<Mutex<Vec<Published>>> = Arc::default();
    let (log, s, key) = (seen.clone(), listener.clone(), sim_keys.commands.clone());
    let _controller = listener
        .declare_subscriber(&sim_keys.joint_states)
        .callback(move |sample| {
            let (Some(seq), Ok(js)) = (
                Seq::from_attachment(sample.attachment()),
                wire::decode::<JointState>(&sample.payload().to_bytes()),
            ) else {
                return;
            };
            log.lock().unwrap().push((seq.0, js.effort));
            if seq.0 % 2 == 0 {
                let u = Float64MultiArray::vector("joints", fake_torque(seq.0));
                use transport::zenoh::Wait;
                let _ = s
                    .put(&key, wire::encode(&u).unwrap())
                    .attachment(seq.to_attachment())
                    .wait();
            }
        })
        .await
        .unwrap();
    let session = session(None, Some(port)).await;
    let options = sim_node::zenoh_front::RunOptions {
        lockstep: false,
        duration: Some(3.0),
        timeout: Duration::from_secs(10),
        republish: Duration::from_millis(50),
    };
    let sim = arm_sim(vec![(TargetKind::Fixed, 3.0)]);
    let period = sim.period();
    let started = Instant::now();
    let report = tests::with_limit(
        Duration::from_secs(60),
        sim_node::zenoh_front::run(sim, &session, &sim_keys, &options),
    )
    .await
    .unwrap();
    let wall = started.elapsed().as_secs_f64();
    session.close().await.ok();
    listener.close().await.ok();
    print!("{}", report.to_text());
    assert_eq!(report.steps, 150);
    assert!(
        wall >= report.seconds - period,
        "{:.3} s simulated in {wall:.3} s of wall time",
        report.seconds
    );

    // The states as published (each carries the torque applied in the period before it).
    let mut states = seen.lock().unwrap().clone();
    states.sort_by_key(|(seq, _)| *seq);
    states.dedup_by_key(|(seq, _)| *seq);
    let answered = states.iter().filter(|(seq, _)| seq % 2 == 0).count() as u64;
    let c = &report.commands;
    assert!(
        c.accepted <= answered && c.accepted + 1 >= answered,
        "{answered} answers sent, {c:?}"
    );
    // The first state showing a torque ends the period in which the first answer arrived.
    let first = states
        .iter()
        .position(|(_, e)| e.iter().any(|x| *x != 0.0))
        .expect("a torque was applied") as u64;
    let counted = report.steps - first;
    // Each period after the first answer's either got a command or is missing; with one
    // command per two states, at least about half are missing.
    assert!(
        c.missing + (c.accepted - 1) >= counted,
        "{counted} periods counted, {c:?}"
    );
    assert!(
        (c.missing as f64) < 0.75 * counted as f64,
        "too many missing: {counted} periods counted, {c:?}"
    );
    // Every applied torque is one the controller sent, never an older one after a newer, and
    // in the periods without a command the last torque was held.
    let mut last = 0u64;
    let mut held = 0u64;
    for w in states[first as usize..].windows(2) {
        let (seq, effort) = &w[1];
        let k = (0..*seq)
            .step_by(2)
            .find(|k| fake_torque(*k) == *effort)
            .unwrap_or_else(|| panic!("state {seq}: {effort:?} is no torque sent before it"));
        assert!(
            k >= last,
            "state {seq} applies answer {k} after answer {last}"
        );
        last = k;
        held += (w[0].1 == w[1].1) as u64;
    }
    assert!(
        held as f64 >= 0.3 * counted as f64,
        "held in only {held} of {counted} periods"
    );
    assert!(held <= c.missing + 1, "held {held}, {c:?}");
}

/// A velocity target over zenoh: a policy that declares `geometry_msgs/msg/TwistStamped` on
/// `target_velocity` (as a swimmer policy does) listens there and not on `target`, and its
/// commands are the policy evaluated on the twist's linear part.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_velocity_target_arrives_as_a_twist_on_its_own_topic() {
    use msgs::policy::TaskInput;
    use msgs::wire::{Header, TargetMessage};
    let dir = std::env::temp_dir().join(format!("zenoh-twist-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("twist.safetensors");
    let policy = policy_node::testing::with_task_input(
        &policy_node::testing::small_policy(&ARM_JOINTS, 7),
        TaskInput::target_velocity(),
    );
    policy.write(&file).unwrap();
    let keys = policy_node::zenoh_front::Keys::for_policy(
        "twist",
        msgs::topics::DEFAULT_CONTROLLER,
        &policy,
    )
    .unwrap();
    assert_eq!(keys.target, "twist/target_velocity");
    let port = free_port();
    let config = ControllerConfig {
        timeout: Some(Duration::from_secs(600)),
        ..ControllerConfig::default()
    };
    let node = start_policy(&file, config, port, keys.clone(), None).await;
    let robot = session(None, Some(port)).await;
    let commands = robot.declare_subscriber(&keys.commands).await.unwrap();
    let velocity = [0.1, 0.0, 0.0];
    let twist = TargetMessage::TwistStamped
        .encode(Header::default(), velocity)
        .unwrap();
    // A point on the reach topic: a velocity policy must not hear it.
    let point = TargetMessage::PointStamped
        .encode(Header::default(), [1.0, 1.0, 1.0])
        .unwrap();
    let (q, v) = ([0.6, 0.5, 0.0, 1.0], [0.1, -0.2, 0.0, 0.3]);
    let state = wire::encode(&joint_state(&ARM_JOINTS, &q, &v)).unwrap();
    let (mut seq, mut twists) = (0u64, 0u64);
    let answer = loop {
        robot.put("twist/target", point.clone()).await.unwrap();
        robot.put(&keys.target, twist.clone()).await.unwrap();
        twists += 1;
        robot
            .put(&keys.joint_states, state.clone())
            .attachment(Seq(seq).to_attachment())
            .await
            .unwrap();
        seq += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
        let mut got = None;
        while let Ok(Some(s)) = commands.try_recv() {
            if Seq::from_attachment(s.attachment()).is_some_and(|s| s.0 < seq) {
                got = Some(
                    wire::decode::<Float64MultiArray>(&s.payload().to_bytes())
                        .unwrap()
                        .data,
                );
            }
        }
        if let Some(u) = got {
            break u;
        }
        assert!(seq < 500, "policy_node never answered");
    };
    let counters = node.stop().await;
    robot.close().await.ok();
    std::fs::remove_dir_all(&dir).ok();
    let eval = |target: [f64; 3]| {
        let mut ev = policy.evaluator();
        let mut u = vec![0.0; 4];
        ev.control(&q, &v, &target, &mut u).unwrap();
        ev.clamp(&mut u);
        u
    };
    println!("velocity target over zenoh: command {answer:?}; counters {counters:?}");
    assert_eq!(answer, eval(velocity));
    assert_ne!(answer, eval([1.0, 1.0, 1.0]), "the point must not be read");
    assert!((1..=twists).contains(&counters.targets), "{counters:?}");
    assert_eq!(counters.bad_targets, 0);
}
