//! The product end to end over zenoh on loopback: the shipped arm policy in `policy_node`'s
//! front end, the rapier arm in `sim_node`'s, each with its own zenoh session over TCP on
//! 127.0.0.1 (multicast scouting off), in lockstep so nothing depends on machine speed.
//!
//! `cargo test -p tests --test closed_loop_zenoh -- --nocapture` prints the tracking reports.

use std::time::{Duration, Instant};

use msgs::policy::{Layer, Policy};
use msgs::wire::{self, Float64MultiArray, JointState, Point, PointStamped};
use policy_node::controller::{ControllerConfig, Counters};
use sim_node::sim::{DragOverrides, Report, SimConfig, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{
    arm_sim, free_port, joint_state, keys, lockstep_config, run_sim_lockstep, session,
    shipped_policy, start_policy, target, ARM_JOINTS,
};
use transport::Seq;

/// Hand–target distance bounds for the slow figure-eight (10 cm half-width, 10 s a lap, i.e.
/// up to about 8 cm/s), and the time allowed to reach each jump (within 5 cm).
const DRAG_MEAN: f64 = 0.04;
const DRAG_WORST: f64 = 0.08;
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
    let jumps = &report.segments[1];
    assert_eq!(jumps.reach_times.len(), 4);
    for (k, t) in jumps.reach_times.iter().enumerate() {
        let t = t.unwrap_or_else(|| panic!("jump {k} never reached within 5 cm"));
        assert!(t <= REACH_TIME, "jump {k} took {t:.2} s");
    }
    // Every state got exactly its own answer.
    assert_eq!(report.commands.accepted, 1000);
    assert_eq!(report.commands.rejected(), 0);
    assert_eq!(counters.bad_states, 0);
    assert!(counters.states >= 1000);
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hot_reload_swaps_mid_run_and_refuses_a_corrupt_file() {
    let dir = std::env::temp_dir().join(format!("hot-reload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("arm.safetensors");
    let original = Policy::read(&shipped_policy()).unwrap();
    original.write(&file).unwrap();

    let port = free_port();
    let (sim_keys, policy_keys) = keys("reload");
    let policy = start_policy(
        &file,
        lockstep_config(),
        port,
        policy_keys.clone(),
        Some(Duration::from_millis(50)),
    )
    .await;
    let client = session(None, Some(port)).await;
    let sim = arm_sim(vec![(TargetKind::Figure8, 12.0)]);
    let loop_task = tokio::spawn(run_sim_lockstep(
        sim,
        port,
        sim_keys,
        12.0,
        Duration::from_secs(120),
    ));

    // Mid-run: a new policy replaces the file atomically; the watcher swaps it in.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let tmp = dir.join("arm.tmp");
    nudged(&original, 0.05).write(&tmp).unwrap();
    std::fs::rename(&tmp, &file).unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Then a corrupt file, and an explicit reload request: refused, the old policy runs on.
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    bytes[n - 9] ^= 0x5a;
    std::fs::write(&tmp, &bytes).unwrap();
    std::fs::rename(&tmp, &file).unwrap();
    let answer = policy_node::zenoh_front::request_reload(
        &client,
        &policy_keys.reload,
        Duration::from_secs(10),
    )
    .await
    .expect("the node answers reload requests");
    let answer: serde_json::Value = serde_json::from_str(&answer).unwrap();
    assert_eq!(answer["ok"], false, "{answer}");
    assert!(
        answer["error"].as_str().unwrap().contains("corrupt"),
        "{answer}"
    );

    let report = loop_task
        .await
        .unwrap()
        .expect("the loop ran through the swaps");
    let counters = policy.stop().await;
    client.close().await.ok();
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    assert!(counters.reloads >= 1, "the new file was swapped in");
    assert!(
        counters.refused_reloads >= 1,
        "the corrupt file was refused"
    );
    // No command was missed: every state was answered by the policy.
    assert_eq!(report.steps, 600);
    assert_eq!(report.commands.accepted, 600);
    let drag = &report.segments[0];
    assert!(drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_runs_are_identical() {
    let mut reports = Vec::new();
    for run in 0..2 {
        let sim = arm_sim(vec![(TargetKind::Figure8, 3.0), (TargetKind::Jumps, 3.0)]);
        let (report, _) = lockstep_loop(&format!("same{run}"), sim, 6.0).await;
        reports.push(serde_json::to_string(&report).unwrap());
    }
    assert_eq!(reports[0], reports[1], "lockstep must not depend on timing");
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
    assert!(
        seg.mean_distance < DRAG_MEAN && seg.max_distance < 0.15,
        "following the client's target: mean {:.3}, worst {:.3}",
        seg.mean_distance,
        seg.max_distance
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_loop_runs_at_one_kilohertz() {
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_time_mode_holds_commands_and_counts() {
    // Real time depends on the machine, so only what must hold on any machine is checked: the
    // run ends on time, the policy's commands arrive and are applied, the arm stays on target.
    let port = free_port();
    let (sim_keys, policy_keys) = keys("rt");
    let policy = start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys,
        None,
    )
    .await;
    let session = session(None, Some(port)).await;
    let options = sim_node::zenoh_front::RunOptions {
        lockstep: false,
        duration: Some(3.0),
        timeout: Duration::from_secs(10),
        republish: Duration::from_millis(50),
    };
    let sim = arm_sim(vec![(TargetKind::Figure8, 3.0)]);
    let report = tests::with_limit(
        Duration::from_secs(60),
        sim_node::zenoh_front::run(sim, &session, &sim_keys, &options),
    )
    .await
    .unwrap();
    policy.stop().await;
    session.close().await.ok();
    print!("{}", report.to_text());
    assert_eq!(report.steps, 150);
    assert!(report.commands.accepted > 75, "{:?}", report.commands);
    assert!(report.segments[0].mean_distance < 0.1);
}
