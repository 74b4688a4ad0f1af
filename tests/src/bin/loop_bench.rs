//! Benchmarks of the deployed loop, printing medians (never asserted: machines are noisy).
//!
//! `cargo run --release -p tests --bin loop_bench -- [--part all|sim|lockstep|latency|eval]`
//!
//! - `sim`: real-time factor of the arm simulation alone (the core, no network).
//! - `lockstep`: the same in lockstep over zenoh loopback against a trivial controller (a
//!   subscriber that answers every state with zero torque).
//! - `latency`: a state published at 1 kHz for `--seconds`, time until the command answering
//!   it arrives, through policy_node's real front end with the shipped arm policy; beside it,
//!   in the same run, a raw zenoh ping-pong with the same payload sizes (the echo side answers
//!   each state with a pre-encoded command). p50, p99, max, missed cycles.
//! - `latency-ros2`: the same over ROS 2 (RustDDS) against a raw ros2-client ping-pong, and then
//!   policy_node against an independent robot, a Cyclone DDS peer in Python
//!   (`tests/python/ros2_peer.py bench`, needs `pip install cyclonedds`), which sends one state at
//!   a time (at most 1 kHz) and times state → command itself.
//! - `eval`: the network evaluation alone (features, normalization, layers, clamp).
//!
//! Run it inside a private network namespace like the tests (`unshare -n`, loopback up).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Parser;
use msgs::policy::Policy;
use msgs::wire::{self, Float64MultiArray, Header, JointState, Time};
use policy_node::controller::ControllerConfig;
use sim_node::sim::{DragOverrides, SimConfig, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{free_port, keys, session, shipped_policy, start_policy};
use transport::zenoh::sample::Sample;
use transport::zenoh::Session;
use transport::Seq;

#[derive(Parser)]
struct Cli {
    #[arg(long, default_value = "all", value_parser = ["all", "sim", "lockstep", "latency", "latency-ros2", "eval"])]
    part: String,
    /// Seconds of the latency run (at 1 kHz).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Repetitions of the real-time-factor runs.
    #[arg(long, default_value_t = 5)]
    reps: usize,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn arm_sim(rate: f64) -> Simulator {
    Simulator::new(
        SimTask::arm(),
        SimConfig {
            rate,
            ..SimConfig::default()
        },
        vec![(TargetKind::Figure8, 1e9)],
        DragOverrides::default(),
    )
    .expect("arm simulator")
}

fn bench_sim(reps: usize) {
    let seconds = 10.0;
    let mut rtf = Vec::new();
    for _ in 0..reps {
        let mut sim = arm_sim(50.0);
        let steps = (seconds / sim.period()).round() as usize;
        let t0 = Instant::now();
        for k in 0..steps {
            let u = [0.5 * (k as f64 * 0.01).sin(), 0.0, 0.0, 0.0];
            sim.command_values(&u).unwrap();
            sim.advance();
        }
        rtf.push(seconds / t0.elapsed().as_secs_f64());
    }
    println!(
        "sim alone: arm, 1 ms physics, 50 Hz control: real-time factor median {:.0}x over {reps} runs of {seconds} s",
        median(&mut rtf)
    );
}

async fn bench_lockstep(reps: usize) {
    let seconds = 4.0;
    let mut rtf = Vec::new();
    for rep in 0..reps {
        let port = free_port();
        let (sim_keys, _) = keys(&format!("bench{rep}"));
        // The trivial controller: answer each state with zero torque, tagged with its sequence.
        let controller = session(Some(port), None).await;
        let zero = wire::encode(&Float64MultiArray::vector("joints", vec![0.0; 4])).unwrap();
        let publisher = controller
            .declare_publisher(sim_keys.commands.clone())
            .express(true)
            .await
            .unwrap();
        let publisher = Arc::new(publisher);
        let p = publisher.clone();
        let _sub = controller
            .declare_subscriber(sim_keys.joint_states.clone())
            .callback(move |s: Sample| {
                let seq = Seq::from_attachment(s.attachment()).unwrap_or(Seq(0));
                use transport::zenoh::Wait;
                let _ = p.put(zero.clone()).attachment(seq.to_attachment()).wait();
            })
            .await
            .unwrap();
        let sim = arm_sim(50.0);
        let t0 = Instant::now();
        tests::run_sim_lockstep(sim, port, sim_keys, seconds, Duration::from_secs(60))
            .await
            .expect("lockstep run");
        rtf.push(seconds / t0.elapsed().as_secs_f64());
        controller.close().await.ok();
    }
    println!(
        "sim in lockstep over zenoh loopback, trivial controller: real-time factor median {:.1}x over {reps} runs of {seconds} s (50 Hz)",
        median(&mut rtf)
    );
}

/// Publishes the arm state at 1 kHz on `key_state` (and the target once), and records when
/// the answer tagged with each sequence arrives on `key_cmd`.
async fn ping(
    robot: &Session,
    key_state: &str,
    key_target: &str,
    key_cmd: &str,
    seconds: f64,
) -> (Vec<f64>, usize, usize) {
    let n = (seconds * 1000.0) as usize;
    let sent: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; n]));
    let got: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; n]));
    let g = got.clone();
    let _sub = robot
        .declare_subscriber(key_cmd.to_string())
        .callback(move |s: Sample| {
            let now = Instant::now();
            if let Some(Seq(k)) = Seq::from_attachment(s.attachment()) {
                if let Some(slot) = g.lock().unwrap().get_mut(k as usize) {
                    slot.get_or_insert(now);
                }
            }
        })
        .await
        .unwrap();
    let target = wire::encode(&tests::target([0.25, 0.0, -0.3])).unwrap();
    let names = tests::ARM_JOINTS;
    let state_pub = robot
        .declare_publisher(key_state.to_string())
        .express(true)
        .await
        .unwrap();
    // Warm up: let the node see the target and a few states.
    for k in 0..50u64 {
        robot.put(key_target, target.clone()).await.unwrap();
        let js = arm_state(&names, k);
        state_pub
            .put(wire::encode(&js).unwrap())
            .attachment(Seq(u64::MAX - 1).to_attachment())
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let mut ticker = tokio::time::interval(Duration::from_millis(1));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    for k in 0..n {
        ticker.tick().await;
        let js = arm_state(&names, k as u64);
        let payload = wire::encode(&js).unwrap();
        sent.lock().unwrap()[k] = Some(Instant::now());
        state_pub
            .put(payload)
            .attachment(Seq(k as u64).to_attachment())
            .await
            .unwrap();
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let sent = sent.lock().unwrap();
    let got = got.lock().unwrap();
    let mut lat = Vec::new();
    let mut missed = 0;
    for k in 0..n {
        match (sent[k], got[k]) {
            (Some(s), Some(g)) => {
                let d = g.duration_since(s).as_secs_f64();
                if d > 1e-3 {
                    missed += 1;
                }
                lat.push(d);
            }
            _ => missed += 1,
        }
    }
    lat.sort_by(|a, b| a.total_cmp(b));
    (lat, missed, n)
}

fn arm_state(names: &[&str], k: u64) -> JointState {
    let t = k as f64 * 1e-3;
    JointState {
        header: Header {
            stamp: Time::from_secs(t),
            frame_id: String::new(),
        },
        name: names.iter().map(|s| s.to_string()).collect(),
        position: vec![0.6 + 0.1 * t.sin(), 0.5, 0.0, 1.0],
        velocity: vec![0.1 * t.cos(), 0.0, 0.0, 0.0],
        effort: vec![0.0; 4],
    }
}

fn print_latency(what: &str, lat: &[f64], missed: usize, n: usize) -> f64 {
    let us = |x: f64| x * 1e6;
    let p50 = percentile(lat, 0.5);
    println!(
        "{what}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; missed cycles (no answer within 1 ms) {missed} of {n}",
        us(p50),
        us(percentile(lat, 0.99)),
        us(*lat.last().unwrap_or(&f64::NAN)),
    );
    p50
}

async fn bench_latency(seconds: f64) {
    let payload_state = wire::encode(&arm_state(
        &[
            "shoulder_flexion",
            "shoulder_abduction",
            "shoulder_rotation",
            "elbow_flexion",
        ],
        0,
    ))
    .unwrap()
    .len();
    let command = wire::encode(&Float64MultiArray::vector("joints", vec![0.1; 4])).unwrap();
    println!(
        "latency, 1 kHz for {seconds} s over zenoh TCP loopback: state payload {payload_state} B, command payload {} B",
        command.len()
    );

    // Baseline: raw ping-pong, the echo answering with a pre-encoded command of the same size.
    let port = free_port();
    let (_, k) = keys("raw");
    let echo = session(Some(port), None).await;
    let echo_pub = Arc::new(
        echo.declare_publisher(k.commands.clone())
            .express(true)
            .await
            .unwrap(),
    );
    let p = echo_pub.clone();
    let _echo_sub = echo
        .declare_subscriber(k.joint_states.clone())
        .callback(move |s: Sample| {
            use transport::zenoh::Wait;
            let seq = Seq::from_attachment(s.attachment()).unwrap_or(Seq(0));
            let _ = p
                .put(command.clone())
                .attachment(seq.to_attachment())
                .wait();
        })
        .await
        .unwrap();
    let robot = session(None, Some(port)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (lat, missed, n) = ping(&robot, &k.joint_states, &k.target, &k.commands, seconds).await;
    let raw = print_latency("  raw zenoh ping-pong", &lat, missed, n);
    robot.close().await.ok();
    echo.close().await.ok();

    // The node: policy_node's front end with the shipped policy.
    let port = free_port();
    let (_, k) = keys("node");
    let node = start_policy(
        &shipped_policy(),
        ControllerConfig::default(),
        port,
        k.clone(),
        None,
    )
    .await;
    let robot = session(None, Some(port)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (lat, missed, n) = ping(&robot, &k.joint_states, &k.target, &k.commands, seconds).await;
    let with_node = print_latency("  through policy_node", &lat, missed, n);
    robot.close().await.ok();
    let counters = node.stop().await;
    println!(
        "  policy_node adds {:+.0}% to the raw p50 round trip ({} states, {} bad)",
        100.0 * (with_node / raw - 1.0),
        counters.states,
        counters.bad_states
    );
}

mod ros2_bench {
    use super::*;
    use futures::StreamExt;
    use transport::ros2::{self, Ros2Args};
    use transport::ros2_client::{Context, Node, Publisher, Subscription};

    pub fn args(domain: u16) -> Ros2Args {
        Ros2Args {
            domain_id: Some(domain),
            node_name: None,
            remap: vec![],
            all_interfaces: false,
        }
    }

    pub struct Ends {
        pub _context: Context,
        pub _node: Node,
        pub states: Publisher<JointState>,
        pub targets: Publisher<msgs::wire::PointStamped>,
        pub commands_in: Subscription<Float64MultiArray>,
    }

    pub fn robot(domain: u16) -> Ends {
        let a = args(domain);
        let context = a.context().unwrap();
        let mut node = a.node(&context, "", "bench_robot").unwrap();
        let t = ros2::LoopTopics::new(&mut node, &a, &ros2::TopicNames::new("effort_controller"))
            .unwrap();
        Ends {
            states: node.create_publisher(&t.joint_states, None).unwrap(),
            targets: node.create_publisher(&t.target, None).unwrap(),
            commands_in: node.create_subscription(&t.commands, None).unwrap(),
            _node: node,
            _context: context,
        }
    }

    /// The raw baseline: answers each state with a pre-built command of the node's size.
    pub fn echo(domain: u16) -> (Context, Node, tokio::task::JoinHandle<()>) {
        let a = args(domain);
        let context = a.context().unwrap();
        let mut node = a.node(&context, "", "bench_echo").unwrap();
        let t = ros2::LoopTopics::new(&mut node, &a, &ros2::TopicNames::new("effort_controller"))
            .unwrap();
        let sub: Subscription<JointState> =
            node.create_subscription(&t.joint_states, None).unwrap();
        let publisher: Publisher<Float64MultiArray> =
            node.create_publisher(&t.commands, None).unwrap();
        let task = tokio::spawn(async move {
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(item) = stream.next().await {
                if let Ok((js, _)) = item {
                    // The state's index rides in the first value (same payload size).
                    let k = (js.header.stamp.as_secs() * 1000.0).round();
                    let command = Float64MultiArray::vector("joints", vec![k, 0.1, 0.1, 0.1]);
                    let _ = publisher.async_publish(command).await;
                }
            }
        });
        (context, node, task)
    }

    /// Publishes states at 1 kHz; `identify` says which state a command answers (DDS carries no
    /// sequence: the echo writes the index into the first value, the node's answers are matched
    /// against the policy's own output for each state).
    pub async fn ping(
        ends: &Ends,
        seconds: f64,
        identify: impl Fn(&[f64]) -> Option<usize>,
    ) -> (Vec<f64>, usize, usize) {
        let n = (seconds * 1000.0) as usize;
        for k in 0..100u64 {
            let _ = ends.targets.publish(tests::target([0.25, 0.0, -0.3]));
            let _ = ends.states.publish(arm_state(&tests::ARM_JOINTS, k));
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        while let Ok(Some(_)) = ends.commands_in.take() {}
        let sent: Arc<Mutex<Vec<Instant>>> = Arc::new(Mutex::new(Vec::with_capacity(n)));
        let got: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; n]));
        let (s2, g2) = (sent.clone(), got.clone());
        let sub = &ends.commands_in;
        let receiver = async {
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(item) = stream.next().await {
                if let Ok((cmd, _)) = item {
                    let now = Instant::now();
                    if let Some(k) = identify(&cmd.data) {
                        if let Some(slot) = g2.lock().unwrap().get_mut(k) {
                            slot.get_or_insert(now);
                        }
                    }
                }
            }
        };
        let sender = async {
            let mut ticker = tokio::time::interval(Duration::from_millis(1));
            ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            for k in 0..n {
                ticker.tick().await;
                let js = arm_state(&tests::ARM_JOINTS, k as u64);
                s2.lock().unwrap().push(Instant::now());
                let _ = ends.states.publish(js);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        tokio::select! {
            _ = receiver => {}
            _ = sender => {}
        }
        let sent = sent.lock().unwrap();
        let got = got.lock().unwrap();
        let mut lat = Vec::new();
        let mut missed = 0;
        for (s, r) in sent.iter().zip(got.iter()) {
            match r {
                Some(r) => {
                    let d = r.duration_since(*s).as_secs_f64();
                    missed += (d > 1e-3) as usize;
                    lat.push(d);
                }
                None => missed += 1,
            }
        }
        lat.sort_by(|a, b| a.total_cmp(b));
        (lat, missed, sent.len())
    }
}

async fn bench_latency_ros2(seconds: f64) {
    println!("latency, 1 kHz for {seconds} s over ROS 2 (RustDDS, UDP on loopback): JointState (sensor-data QoS) → Float64MultiArray (reliable)");
    let (_c, _n, echo) = ros2_bench::echo(61);
    let robot = ros2_bench::robot(61);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (lat, missed, n) =
        ros2_bench::ping(&robot, seconds, |u| u.first().map(|k| *k as usize)).await;
    let raw = print_latency("  raw ros2-client ping-pong", &lat, missed, n);
    echo.abort();
    drop(robot);

    let a = ros2_bench::args(62);
    let context = a.context().unwrap();
    let mut node = a.node(&context, "", "policy_node").unwrap();
    let topics = transport::ros2::TopicNames::new("effort_controller");
    let endpoints = policy_node::ros2_front::Endpoints::new(&mut node, &a, &topics).unwrap();
    let mut watcher = policy_node::reload::PolicyWatcher::new(&shipped_policy());
    let controller = policy_node::controller::Controller::new(
        watcher.load().unwrap(),
        ControllerConfig::default(),
    )
    .unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        policy_node::ros2_front::run(controller, watcher, endpoints, None, async move {
            let _ = rx.await;
        })
        .await
    });
    // The policy's command for every state the robot will send, to recognize the answers.
    let policy = Policy::read(&shipped_policy()).unwrap();
    let mut e = policy.evaluator();
    let mut expected = std::collections::HashMap::new();
    for k in 0..(seconds * 1000.0) as usize {
        let js = arm_state(&tests::ARM_JOINTS, k as u64);
        let mut u = [0.0; 4];
        e.control(&js.position, &js.velocity, &[0.25, 0.0, -0.3], &mut u)
            .unwrap();
        e.clamp(&mut u);
        expected.insert(u.map(f64::to_bits), k);
    }
    let robot = ros2_bench::robot(62);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (lat, missed, n) = ros2_bench::ping(&robot, seconds, |u| {
        let key: [u64; 4] = u
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
            .try_into()
            .ok()?;
        expected.get(&key).copied()
    })
    .await;
    let with_node = print_latency("  through policy_node", &lat, missed, n);
    let _ = tx.send(());
    let counters = task.await.unwrap().unwrap();
    println!(
        "  policy_node adds {:+.0}% to the raw p50 round trip ({} states, {} bad)",
        100.0 * (with_node / raw - 1.0),
        counters.states,
        counters.bad_states
    );
    cyclone_robot(63, seconds).await;
}

/// policy_node against the independent ROS 2 peer (Cyclone DDS from Python,
/// `tests/python/ros2_peer.py bench`) as the robot: one state at a time, at most 1 kHz, the peer
/// timing state → command itself.
async fn cyclone_robot(domain: u16, seconds: f64) {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("python/ros2_peer.py");
    let ready = std::process::Command::new("python3")
        .args(["-c", "import cyclonedds.domain"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        println!("  Cyclone DDS robot: skipped (python3 -m pip install cyclonedds)");
        return;
    }
    let a = ros2_bench::args(domain);
    let context = a.context().unwrap();
    let mut node = a.node(&context, "", "policy_node").unwrap();
    let topics = transport::ros2::TopicNames::new("effort_controller");
    let endpoints = policy_node::ros2_front::Endpoints::new(&mut node, &a, &topics).unwrap();
    let mut watcher = policy_node::reload::PolicyWatcher::new(&shipped_policy());
    let controller = policy_node::controller::Controller::new(
        watcher.load().unwrap(),
        ControllerConfig::default(),
    )
    .unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        policy_node::ros2_front::run(controller, watcher, endpoints, None, async move {
            let _ = rx.await;
        })
        .await
    });
    let count = ((seconds * 1000.0) as usize).to_string();
    let out = tokio::task::spawn_blocking(move || {
        std::process::Command::new("python3")
            .arg(script)
            .args(["bench", "--domain", &domain.to_string(), "--rate", "1000"])
            .args(["--count", &count])
            .stderr(std::process::Stdio::inherit())
            .output()
    })
    .await
    .unwrap()
    .expect("python3 runs");
    let _ = tx.send(());
    let counters = task.await.unwrap().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let Ok(r) = serde_json::from_str::<serde_json::Value>(text.trim()) else {
        println!(
            "  Cyclone DDS robot: the peer failed ({}): {text}",
            out.status
        );
        return;
    };
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "  Cyclone DDS robot (Python, ping-pong ≤ 1 kHz) through policy_node: p50 {:.0} µs, p99 \
         {:.0} µs, max {:.0} µs; {} of {} answered ({} states, {} bad at the node)",
        f("p50_us"),
        f("p99_us"),
        f("max_us"),
        r["answered"],
        r["sent"],
        counters.states,
        counters.bad_states
    );
}

fn bench_eval() {
    let policy = Policy::read(&shipped_policy()).expect("shipped policy");
    let mut e = policy.evaluator();
    let q = [0.6, 0.5, 0.0, 1.0];
    let v = [0.1, 0.0, -0.1, 0.2];
    let target = [0.25, 0.0, -0.3];
    let mut u = [0.0; 4];
    let mut per_call = Vec::new();
    for _ in 0..15 {
        let reps = 100_000;
        let t0 = Instant::now();
        for k in 0..reps {
            let mut qk = q;
            qk[0] += k as f64 * 1e-9;
            e.control(std::hint::black_box(&qk), &v, &target, &mut u)
                .unwrap();
            e.clamp(&mut u);
            std::hint::black_box(&u);
        }
        per_call.push(t0.elapsed().as_secs_f64() / reps as f64);
    }
    println!(
        "network evaluation (arm policy, layer widths {:?}, with forward kinematics of the hand): median {:.2} µs per call",
        policy.layers().iter().map(|l| l.outputs).collect::<Vec<_>>(),
        median(&mut per_call) * 1e6
    );
}

#[tokio::main]
async fn main() {
    let cli = Cli::parse();
    let all = cli.part == "all";
    if all || cli.part == "eval" {
        bench_eval();
    }
    if all || cli.part == "sim" {
        bench_sim(cli.reps);
    }
    if all || cli.part == "lockstep" {
        bench_lockstep(cli.reps).await;
    }
    if all || cli.part == "latency" {
        bench_latency(cli.seconds).await;
    }
    if all || cli.part == "latency-ros2" {
        bench_latency_ros2(cli.seconds).await;
    }
}
