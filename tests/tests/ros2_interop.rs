//! Our ROS 2 front ends against an independent DDS implementation: a ROS 2 peer on Eclipse
//! Cyclone DDS (`tests/python/ros2_peer.py`, the `cyclonedds` Python binding, message types
//! declared there from the `.msg` files with rmw's DDS type names), on loopback, one ROS 2 domain
//! per test. The nodes run in this process exactly as their `main` builds them from the command
//! line (`--transport ros2` options parsed by the same clap arguments).
//!
//! 1. the peer is the robot: states and a target in, commands out, equal to 1e-12 to
//!    `msgs::policy`'s evaluation of the same state; root and nested namespace, the peer's state
//!    writer reliable and best effort;
//! 2. the peer is the controller: `sim_node` in lockstep publishes states the peer decodes, and
//!    applies the peer's commands (replayed here on a second simulator, bit for bit);
//! 3. bad states from the peer are counted, nothing panics, the loop recovers;
//! 4. the ROS 2 graph: the peer reads both nodes' names and namespaces from `ros_discovery_info`
//!    and maps our DDS writers and readers to them, as `ros2 node list` and `ros2 topic info -v`
//!    do.
//!
//! Without `python3` and `cyclonedds` (`pip install cyclonedds`) the suite says it was skipped
//! and passes; under CI (`CI` set) that is a failure. `cargo test -p tests --test ros2_interop
//! -- --nocapture` prints the figures.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use clap::Parser;
use policy_node::controller::ControllerConfig;
use serde::Deserialize;
use sim_node::clock::RunOptions;
use sim_node::sim::{Report, Simulator};
use sim_node::targets::TargetKind;
use tests::{arm_sim, shipped_policy, with_limit, Ros2PolicyTask, ARM_JOINTS};
use transport::ros2::{self, Ros2Args};
use transport::ZenohArgs;

/// The ROS 2 part of either node's command line.
#[derive(Parser)]
struct NodeCli {
    #[command(flatten)]
    zenoh: ZenohArgs,
    #[command(flatten)]
    ros2: Ros2Args,
}

fn cli(line: &[&str]) -> NodeCli {
    NodeCli::parse_from(std::iter::once("node").chain(line.iter().copied()))
}

fn peer_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/ros2_peer.py")
}

/// Whether the peer can run; if not, says so (and fails under CI).
fn peer_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import cyclonedds.domain"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install the Python package cyclonedds (the ROS 2 interop suite needs it)"
        );
        // Straight to stderr, past the test harness's capture: a skip must be seen.
        let _ = writeln!(
            std::io::stderr(),
            "skipped: the ROS 2 interop suite needs python3 with cyclonedds \
             (python3 -m pip install cyclonedds)"
        );
    }
    ok
}

/// Runs the peer in `mode` with `args` (blocking, in a thread) and parses its JSON answer.
async fn peer<T: for<'de> Deserialize<'de> + Send + 'static>(mode: &str, args: Vec<String>) -> T {
    let mut cmd = Command::new("python3");
    cmd.arg(peer_script())
        .arg(mode)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let out = tokio::task::spawn_blocking(move || cmd.output())
        .await
        .unwrap()
        .expect("python3 runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "ros2_peer.py {mode} failed ({}): {text}",
        out.status
    );
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("ros2_peer.py {mode}: {e}: {text}"))
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// `policy_node --transport ros2` in this process, from its command line (the same calls as
/// its `main`). The watchdog must not interleave safe commands with the answers being compared:
/// the peer sends one state at a time and waits for its answer, possibly slowly under load.
fn start_policy(line: &[&str]) -> Ros2PolicyTask {
    start_policy_file(line, &shipped_policy())
}

/// [`start_policy`] running the policy file `file`.
fn start_policy_file(line: &[&str], file: &Path) -> Ros2PolicyTask {
    let cli = cli(line);
    let config = ControllerConfig {
        timeout: Some(Duration::from_secs(600)),
        ..ControllerConfig::default()
    };
    Ros2PolicyTask::start(&cli.ros2, &cli.zenoh.namespace, file, config, None)
}

#[derive(Deserialize)]
struct Pair {
    q: Vec<f64>,
    v: Vec<f64>,
    u: Option<Vec<f64>>,
}

#[derive(Deserialize)]
struct RobotRun {
    target: [f64; 3],
    pairs: Vec<Pair>,
    #[serde(default)]
    topics: std::collections::BTreeMap<String, String>,
    #[serde(default)]
    answered_bad: std::collections::BTreeMap<String, u64>,
}

/// Answered pairs, and the largest difference from the Rust evaluator over them.
fn agreement(run: &RobotRun) -> (usize, f64) {
    agreement_with(run, &shipped_policy())
}

/// [`agreement`] with the policy file `file`.
fn agreement_with(run: &RobotRun, file: &Path) -> (usize, f64) {
    let policy = msgs::policy::Policy::read(file).unwrap();
    let mut ev = policy.evaluator();
    let (mut answered, mut worst) = (0, 0.0f64);
    for p in &run.pairs {
        let Some(u) = &p.u else { continue };
        answered += 1;
        let mut want = vec![0.0; 4];
        ev.control(&p.q, &p.v, &run.target, &mut want).unwrap();
        ev.clamp(&mut want);
        assert_eq!(u.len(), want.len());
        for (a, b) in u.iter().zip(&want) {
            worst = worst.max((a - b).abs());
        }
    }
    (answered, worst)
}

async fn robot_case(domain: u16, namespace: &str, reliability: &str) {
    if !peer_ready() {
        return;
    }
    let d = domain.to_string();
    let node = start_policy(&["--ros-domain-id", &d, "--namespace", namespace]);
    let run: RobotRun = peer(
        "robot",
        strings(&[
            "--domain",
            &d,
            "--namespace",
            namespace,
            "--reliability",
            reliability,
            "--count",
            "200",
        ]),
    )
    .await;
    let counters = node.stop().await;
    let (answered, worst) = agreement(&run);
    println!(
        "robot peer on Cyclone DDS, namespace {namespace:?}, state writer {reliability}: {answered}/{} \
         states answered, max |u - msgs::policy| = {worst:.1e}; policy_node counters {counters:?}",
        run.pairs.len()
    );
    assert_eq!(run.pairs.len(), 200);
    // Best effort may lose a sample on a loaded machine; the peer then times out on that one.
    assert!(answered >= 190, "only {answered}/200 states answered");
    assert!(
        worst <= 1e-12,
        "commands differ from the policy by {worst:e}"
    );
    assert_eq!(counters.bad_states, 0);
    assert!(counters.targets >= 1);
}

/// A velocity target from Cyclone: a policy declaring `geometry_msgs/msg/TwistStamped` on
/// `target_velocity` (as a swimmer policy does) subscribes there under rmw's type name, and its
/// commands are the policy evaluated on the twist's linear part.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_velocity_target() {
    if !peer_ready() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("ros2-twist-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("twist.safetensors");
    let policy = policy_node::testing::with_task_input(
        &policy_node::testing::small_policy(&ARM_JOINTS, 5),
        msgs::policy::TaskInput::target_velocity(),
    );
    policy.write(&file).unwrap();
    let node = start_policy_file(&["--ros-domain-id", "70"], &file);
    let run: RobotRun = peer(
        "robot",
        strings(&["--domain", "70", "--target-velocity", "--count", "50"]),
    )
    .await;
    let counters = node.stop().await;
    let (answered, worst) = agreement_with(&run, &file);
    // Read as anything else (a zero target, the twist's angular part), the commands differ.
    let zero = RobotRun {
        target: [0.0; 3],
        pairs: run
            .pairs
            .iter()
            .map(|p| Pair {
                q: p.q.clone(),
                v: p.v.clone(),
                u: p.u.clone(),
            })
            .collect(),
        topics: Default::default(),
        answered_bad: Default::default(),
    };
    let (_, off) = agreement_with(&zero, &file);
    assert!(
        off > 1e-3,
        "the target changes the commands by only {off:e}"
    );
    std::fs::remove_dir_all(&dir).ok();
    println!(
        "velocity target from Cyclone DDS on {:?}: {answered}/{} answered, max |u - msgs::policy| \
         = {worst:.1e}; counters {counters:?}",
        run.topics.get("target"),
        run.pairs.len()
    );
    assert_eq!(
        run.topics.get("target").map(String::as_str),
        Some("rt/target_velocity")
    );
    assert_eq!(run.pairs.len(), 50);
    assert!(answered >= 45, "only {answered}/50 states answered");
    assert!(
        worst <= 1e-12,
        "commands differ from the policy by {worst:e}"
    );
    assert_eq!((counters.bad_states, counters.bad_targets), (0, 0));
    assert!(counters.targets >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_root_namespace_best_effort() {
    robot_case(61, "", "best_effort").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_root_namespace_reliable() {
    robot_case(62, "", "reliable").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_nested_namespace_best_effort() {
    robot_case(63, "robot1/left_arm", "best_effort").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_nested_namespace_reliable() {
    robot_case(64, "/robot1", "reliable").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_remapped_topics() {
    if !peer_ready() {
        return;
    }
    // The peer publishes in /fleet; our node sits in the root namespace and is remapped there.
    let node = start_policy(&[
        "--ros-domain-id",
        "65",
        "--remap",
        "joint_states:=/fleet/joint_states",
        "--remap",
        "/target:=fleet/target",
        "--remap",
        "policy_node:effort_controller/commands:=/fleet/effort_controller/commands",
    ]);
    let run: RobotRun = peer(
        "robot",
        strings(&["--domain", "65", "--namespace", "fleet", "--count", "50"]),
    )
    .await;
    let counters = node.stop().await;
    let (answered, worst) = agreement(&run);
    println!(
        "robot peer in /fleet, policy_node remapped from /: {answered}/{} answered, max diff \
         {worst:.1e}",
        run.pairs.len()
    );
    assert!(answered >= 45, "only {answered}/50 states answered");
    assert!(worst <= 1e-12);
    assert_eq!(counters.bad_states, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_robot_bad_states_are_counted_and_the_loop_recovers() {
    if !peer_ready() {
        return;
    }
    let node = start_policy(&["--ros-domain-id", "66"]);
    let run: RobotRun = peer("bad", strings(&["--domain", "66", "--count", "30"])).await;
    let counters = node.stop().await;
    let (answered, worst) = agreement(&run);
    println!(
        "bad input from the Cyclone peer: {counters:?}; bad states answered {:?}; afterwards \
         {answered}/{} good states answered, max diff {worst:.1e}",
        run.answered_bad,
        run.pairs.len()
    );
    // Each kind of bad state was sent 30 times, 20 ms apart, best effort: each must be
    // refused and counted (allowing for a rare lost sample).
    assert!(counters.non_finite >= 54, "{counters:?}");
    assert!(counters.unknown_joints >= 27, "{counters:?}");
    assert!(counters.missing_joints >= 54, "{counters:?}");
    assert!(counters.wrong_lengths >= 54, "{counters:?}");
    assert!(counters.bad_targets >= 1, "the NaN target was not counted");
    // A refused state is not answered (the watchdog is far away in this test).
    assert!(
        run.answered_bad.values().all(|&n| n == 0),
        "{:?}",
        run.answered_bad
    );
    assert!(answered >= 28, "the loop did not recover: {answered}/30");
    assert!(worst <= 1e-12);
}

#[derive(Deserialize)]
struct SeenState {
    stamp: [i64; 2],
    name: Vec<String>,
    position: Vec<f64>,
    velocity: Vec<f64>,
    effort: Vec<f64>,
    u: Vec<f64>,
}

#[derive(Deserialize)]
struct ControllerRun {
    states: Vec<SeenState>,
    bad_sent: u64,
    /// The swimmer's case: the target velocities the peer decoded.
    targets: Vec<[f64; 3]>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_controller_drives_sim_node() {
    let Some((report, run)) = controller_case(67, 0, false).await else {
        return;
    };
    assert_eq!(run.bad_sent, 0);
    assert_eq!(report.commands.rejected(), 0);
}

/// sim_node's swimmer over ROS 2 with the Cyclone peer as its controller: the peer decodes the
/// five coordinates and the `TwistStamped` target velocities on `target_velocity`, and its
/// two-torque commands drive the swimmer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_controller_drives_sim_nodes_swimmer() {
    let Some((report, run)) = controller_case(71, 0, true).await else {
        return;
    };
    assert_eq!(report.commands.rejected(), 0);
    // Jumps every 0.5 s over 2 s: four target velocities, each decoded by Cyclone as published.
    let mut script = swimmer_sim(2.0);
    let mut want: Vec<[f64; 3]> = Vec::new();
    for _ in 0..100 {
        let t = script.target_point();
        if want.last() != Some(&t) {
            want.push(t);
        }
        script.advance();
    }
    assert_eq!(want.len(), 4, "{want:?}");
    let mut seen: Vec<[f64; 3]> = Vec::new();
    for t in &run.targets {
        if seen.last() != Some(t) {
            seen.push(*t);
        }
    }
    println!("target velocities decoded by Cyclone: {seen:?}; published: {want:?}");
    assert!(!seen.is_empty());
    assert!(
        seen.iter().all(|t| want.contains(t)),
        "Cyclone decoded {seen:?}, sim_node published {want:?}"
    );
    assert!(seen.len() >= 3, "{seen:?}");
}

/// The swimmer in sim_node, random target velocities every 0.5 s for `seconds`.
fn swimmer_sim(seconds: f64) -> Simulator {
    let drag = sim_node::sim::DragOverrides {
        interval: 0.5,
        ..Default::default()
    };
    Simulator::new(
        sim_node::sim::SimTask::swimmer(),
        sim_node::sim::SimConfig::default(),
        vec![(TargetKind::Jumps, seconds)],
        drag,
    )
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_controller_bad_commands_are_counted_and_the_loop_goes_on() {
    let Some((report, run)) = controller_case(69, 10, false).await else {
        return;
    };
    // Every tenth state: a NaN command and a short one before the good one.
    println!("bad commands sent by the Cyclone peer: {}", run.bad_sent);
    assert_eq!(run.bad_sent, 20);
    assert_eq!(report.commands.non_finite, 10);
    assert_eq!(report.commands.wrong_length, 10);
    assert_eq!(report.commands.rejected(), 20);
}

/// sim_node in lockstep with the Cyclone peer as its controller (the arm, or with `swimmer` the
/// swimmer and its velocity targets); checks what the peer decoded against a replay of the
/// peer's commands, and returns the report (None: skipped).
async fn controller_case(
    domain: u16,
    bad_every: u32,
    swimmer: bool,
) -> Option<(Report, ControllerRun)> {
    if !peer_ready() {
        return None;
    }
    let seconds = 2.0;
    let d = domain.to_string();
    let every = bad_every.to_string();
    let mut peer_args = vec!["--domain", &d, "--seconds", "60", "--bad-every", &every];
    if swimmer {
        peer_args.push("--target-velocity");
    }
    let peer_run = tokio::spawn(peer::<ControllerRun>("controller", strings(&peer_args)));
    let new_sim = || {
        if swimmer {
            swimmer_sim(seconds)
        } else {
            arm_sim(vec![(TargetKind::Fixed, seconds)])
        }
    };
    let (names, n_commands): (Vec<&str>, usize) = if swimmer {
        (msgs::robots::SWIMMER_JOINTS.to_vec(), 2)
    } else {
        (ARM_JOINTS.to_vec(), 4)
    };
    let cli = cli(&["--ros-domain-id", &d]);
    let context = cli.ros2.context().unwrap();
    let mut node = cli
        .ros2
        .node(&context, &cli.zenoh.namespace, "sim_node")
        .unwrap();
    let sim = new_sim();
    let input = &sim.task().task_input;
    let topics = ros2::TopicNames::new(msgs::topics::DEFAULT_CONTROLLER)
        .with_target(&input.topic, input.message);
    let io = sim_node::ros2_front::Io::new(&mut node, &cli.ros2, &topics, &sim).unwrap();
    let options = RunOptions {
        lockstep: true,
        duration: Some(seconds),
        timeout: Duration::from_secs(30),
        republish: Duration::from_millis(50),
    };
    let report: Report = with_limit(
        Duration::from_secs(120),
        sim_node::ros2_front::run(sim, io, &options),
    )
    .await
    .expect("sim_node runs in lockstep with the Cyclone controller");
    let run = peer_run.await.unwrap();
    drop(node);

    // Replay the peer's commands on a second simulator: every state the peer decoded must be
    // the simulator's state at that step, and each state's efforts the previous command.
    let mut replay = new_sim();
    let mut still = new_sim();
    let steps = report.steps as usize;
    assert!(
        run.states.len() >= steps,
        "{} of {steps} states seen",
        run.states.len()
    );
    let mut worst = 0.0f64;
    let mut previous: Option<Vec<f64>> = None;
    for (k, s) in run.states.iter().take(steps).enumerate() {
        let want = replay.joint_state();
        assert_eq!(
            [
                i64::from(want.header.stamp.sec),
                i64::from(want.header.stamp.nanosec)
            ],
            s.stamp,
            "state {k}: stamps"
        );
        assert_eq!(s.name, names, "state {k}: joint names");
        for (a, b) in s
            .position
            .iter()
            .chain(&s.velocity)
            .zip(want.position.iter().chain(&want.velocity))
        {
            worst = worst.max((a - b).abs());
        }
        if let Some(u) = &previous {
            assert_eq!(
                &s.effort, u,
                "state {k}: the effort is the last command applied"
            );
        }
        replay.command_values(&s.u).unwrap();
        previous = Some(replay.joint_state().effort);
        replay.advance();
        still.command_values(&vec![0.0; n_commands]).unwrap();
        still.advance();
    }
    let moved = replay
        .positions()
        .iter()
        .zip(still.positions())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "Cyclone controller drove sim_node ({}): {steps} steps, {} states decoded, max |state - \
         replay| = {worst:.1e}, {moved:.3} (rad or m) away from the uncommanded one; commands \
         {:?}",
        sim_name(swimmer),
        run.states.len(),
        report.commands
    );
    assert_eq!(report.steps, 100);
    assert!(
        worst <= 1e-12,
        "decoded states differ from the simulator by {worst:e}"
    );
    assert!(
        moved > 0.05,
        "the robot did not move as commanded ({moved})"
    );
    Some((report, run))
}

fn sim_name(swimmer: bool) -> &'static str {
    if swimmer {
        "swimmer"
    } else {
        "arm"
    }
}

#[derive(Deserialize, Debug)]
struct GraphNode {
    participant_is_dds_participant: bool,
    namespace: String,
    name: String,
    writers: Vec<String>,
    readers: Vec<String>,
}

#[derive(Deserialize)]
struct Graph {
    nodes: Vec<GraphNode>,
    gid_length: usize,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyclone_reads_our_nodes_from_ros_discovery_info() {
    if !peer_ready() {
        return;
    }
    let policy = start_policy(&["--ros-domain-id", "68", "--namespace", "robot1"]);
    let cli = cli(&["--ros-domain-id", "68", "--node-name", "arm_sim"]);
    let context = cli.ros2.context().unwrap();
    let mut sim_node = cli.ros2.node(&context, "", "sim_node").unwrap();
    let sim = arm_sim(vec![(TargetKind::Fixed, 1.0)]);
    let topics = ros2::TopicNames::new(msgs::topics::DEFAULT_CONTROLLER);
    let _io = sim_node::ros2_front::Io::new(&mut sim_node, &cli.ros2, &topics, &sim).unwrap();
    let graph: Graph = peer(
        "graph",
        strings(&[
            "--domain",
            "68",
            "--seconds",
            "20",
            "--expect",
            "/robot1/policy_node",
            "--expect",
            "/arm_sim",
            "--gid-length",
            &transport::ros2_client::gid::GID_LENGTH.to_string(),
        ]),
    )
    .await;
    let ours = policy.node.fully_qualified_name();
    let _ = policy.stop().await;
    println!(
        "ros_discovery_info as Cyclone reads it (Gid of {} bytes): {:#?}",
        graph.gid_length, graph.nodes
    );
    assert_eq!(ours, "/robot1/policy_node");
    let find = |ns: &str, name: &str| {
        graph
            .nodes
            .iter()
            .find(|n| n.namespace == ns && n.name == name)
            .unwrap_or_else(|| panic!("node {ns} {name} not announced: {:?}", graph.nodes))
    };
    let p = find("/robot1", "policy_node");
    assert!(p.participant_is_dds_participant, "{p:?}");
    assert!(
        p.writers
            .contains(&"rt/robot1/effort_controller/commands".to_string()),
        "{p:?}"
    );
    assert!(
        p.readers.contains(&"rt/robot1/joint_states".to_string()),
        "{p:?}"
    );
    assert!(p.readers.contains(&"rt/robot1/target".to_string()), "{p:?}");
    let s = find("/", "arm_sim");
    assert!(s.participant_is_dds_participant, "{s:?}");
    assert!(s.writers.contains(&"rt/joint_states".to_string()), "{s:?}");
    assert!(s.writers.contains(&"rt/target".to_string()), "{s:?}");
    assert!(
        s.readers
            .contains(&"rt/effort_controller/commands".to_string()),
        "{s:?}"
    );
}
