//! Workspace-level integration tests live in `tests/tests/`; this library holds what they share:
//! loopback zenoh sessions on free ports, the shipped policy, and the two nodes wired together
//! in one process (each with its own zenoh session, talking over TCP on 127.0.0.1).

use std::future::Future;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::time::Duration;

use policy_node::controller::{Controller, ControllerConfig, Counters};
use policy_node::reload::PolicyWatcher;
use sim_node::sim::{Report, Simulator};
use transport::zenoh::{self, Session};

/// The arm's joints, in URDF order.
pub const ARM_JOINTS: [&str; 4] = [
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
];

/// This process's resident memory, KiB (`VmRSS` of /proc/self/status).
pub fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/self/status")
}

/// A joint state as a robot would publish it (no efforts).
pub fn joint_state(names: &[&str], q: &[f64], v: &[f64]) -> msgs::wire::JointState {
    msgs::wire::JointState {
        header: msgs::wire::Header::default(),
        name: names.iter().map(|s| s.to_string()).collect(),
        position: q.to_vec(),
        velocity: v.to_vec(),
        effort: vec![],
    }
}

/// A target message at `p`.
pub fn target(p: [f64; 3]) -> msgs::wire::PointStamped {
    msgs::wire::PointStamped {
        header: msgs::wire::Header::default(),
        point: msgs::wire::Point::from_array(p),
    }
}

/// The arm simulator the closed-loop tests use: a slow drag (10 s a lap), a jump every 2.5 s.
pub fn arm_sim(segments: Vec<(sim_node::targets::TargetKind, f64)>) -> Simulator {
    arm_sim_jumping_every(segments, 2.5)
}

/// `task`'s simulator at 50 Hz (the shipped policies' period) starting at rest in `pose`, with
/// `segments` and the drag settings `drag`.
pub fn sim_at_50hz(
    mut task: sim_node::sim::SimTask,
    pose: &[f64],
    segments: Vec<(sim_node::targets::TargetKind, f64)>,
    drag: sim_node::sim::DragOverrides,
) -> Simulator {
    task.initial_pose = pose.to_vec();
    let config = sim_node::sim::SimConfig {
        rate: 50.0,
        ..sim_node::sim::SimConfig::default()
    };
    Simulator::new(task, config, segments, drag).expect("the simulator builds")
}

/// [`arm_sim`] with a jump every `interval` seconds.
pub fn arm_sim_jumping_every(
    segments: Vec<(sim_node::targets::TargetKind, f64)>,
    interval: f64,
) -> Simulator {
    Simulator::new(
        sim_node::sim::SimTask::arm(),
        sim_node::sim::SimConfig::default(),
        segments,
        sim_node::sim::DragOverrides {
            period: 10.0,
            interval,
            ..sim_node::sim::DragOverrides::default()
        },
    )
    .expect("arm simulator")
}

/// The controller settings of the lockstep tests: the watchdog only matters when states stop;
/// under a loaded test machine a slow simulator must not look like a dead robot.
pub fn lockstep_config() -> ControllerConfig {
    ControllerConfig {
        timeout: Some(Duration::from_secs(2)),
        ..ControllerConfig::default()
    }
}

/// The policy the project ships (`policies/arm.safetensors`).
pub fn shipped_policy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/arm.safetensors")
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A zenoh peer on loopback only: no multicast scouting, explicit endpoints.
pub async fn session(listen: Option<u16>, connect: Option<u16>) -> Session {
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set(&mut config, "mode", "\"peer\"".into());
    set(&mut config, "scouting/multicast/enabled", "false".into());
    let listen = listen.map_or("tcp/127.0.0.1:0".to_string(), |p| {
        format!("tcp/127.0.0.1:{p}")
    });
    set(&mut config, "listen/endpoints", format!("[\"{listen}\"]"));
    if let Some(p) = connect {
        set(
            &mut config,
            "connect/endpoints",
            format!("[\"tcp/127.0.0.1:{p}\"]"),
        );
    }
    zenoh::open(config)
        .await
        .expect("zenoh session on loopback")
}

/// Key expressions of both nodes under one namespace.
pub fn keys(namespace: &str) -> (sim_node::zenoh_front::Keys, policy_node::zenoh_front::Keys) {
    let k = |t: &str| msgs::topics::key_expr(namespace, t).unwrap();
    let commands = k(&msgs::topics::commands(msgs::topics::DEFAULT_CONTROLLER));
    (
        sim_node::zenoh_front::Keys {
            joint_states: k(msgs::topics::JOINT_STATES),
            target: k(msgs::topics::TARGET),
            commands: commands.clone(),
        },
        policy_node::zenoh_front::Keys {
            joint_states: k(msgs::topics::JOINT_STATES),
            target: k(msgs::topics::TARGET),
            commands,
            reload: k(msgs::topics::RELOAD),
        },
    )
}

/// A running policy node: stop it to get its counters.
pub struct PolicyTask {
    stop: tokio::sync::oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<anyhow::Result<Counters>>,
    pub session: Session,
}

impl PolicyTask {
    pub async fn stop(self) -> Counters {
        self.stop_within(Duration::from_secs(10)).await
    }

    /// [`PolicyTask::stop`], waiting up to `limit` for the node to finish.
    pub async fn stop_within(self, limit: Duration) -> Counters {
        let _ = self.stop.send(());
        let counters = tokio::time::timeout(limit, self.handle)
            .await
            .expect("policy node stops")
            .expect("policy task joined")
            .expect("policy node ran without error");
        self.session.close().await.ok();
        counters
    }
}

/// Starts a policy node on its own session listening on `port`.
pub async fn start_policy(
    policy_file: &Path,
    config: ControllerConfig,
    port: u16,
    keys: policy_node::zenoh_front::Keys,
    watch: Option<Duration>,
) -> PolicyTask {
    // The reload queryable is opt-in; the tests exercise it.
    let options = policy_node::zenoh_front::RunOptions {
        watch,
        reload_query: true,
    };
    start_policy_on(
        policy_file,
        config,
        session(Some(port), None).await,
        keys,
        options,
    )
    .await
}

/// Starts a policy node on `session` (which it closes when stopped) with `options`.
pub async fn start_policy_on(
    policy_file: &Path,
    config: ControllerConfig,
    session: Session,
    keys: policy_node::zenoh_front::Keys,
    options: policy_node::zenoh_front::RunOptions,
) -> PolicyTask {
    let mut watcher = PolicyWatcher::new(policy_file);
    let policy = watcher.load().expect("policy loads");
    let controller = Controller::new(policy, config).expect("controller");
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let s = session.clone();
    let handle = tokio::spawn(async move {
        let stop = async move {
            let _ = rx.await;
        };
        policy_node::zenoh_front::run(controller, watcher, &s, &keys, &options, stop).await
    });
    PolicyTask {
        stop: tx,
        handle,
        session,
    }
}

/// ROS 2 options for a test on its own `domain`: loopback only, default node name, no remaps.
pub fn ros2_args(domain: u16) -> transport::ros2::Ros2Args {
    transport::ros2::Ros2Args {
        domain_id: Some(domain),
        node_name: None,
        remap: vec![],
        all_interfaces: false,
    }
}

/// The loop's ROS 2 topic names with the default controller.
pub fn ros2_topics() -> transport::ros2::TopicNames {
    transport::ros2::TopicNames::new(msgs::topics::DEFAULT_CONTROLLER)
}

/// A policy node over ROS 2 in this process, through the same calls as `policy_node
/// --transport ros2`'s `main`: its own DDS participant and node, the default topics but the
/// target's, which are the policy file's (`ros2_front::topics_for`). Stop it to get its counters.
pub struct Ros2PolicyTask {
    stop: tokio::sync::oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<anyhow::Result<Counters>>,
    pub node: transport::ros2_client::Node,
    _context: transport::ros2_client::Context,
}

impl Ros2PolicyTask {
    /// Starts `policy_node` (node name from `args`, else `policy_node`) in `namespace` on a
    /// tokio runtime, watching `policy_file` every `watch` if given.
    pub fn start(
        args: &transport::ros2::Ros2Args,
        namespace: &str,
        policy_file: &Path,
        config: ControllerConfig,
        watch: Option<Duration>,
    ) -> Ros2PolicyTask {
        let context = args.context().expect("DDS participant");
        let mut node = args
            .node(&context, namespace, "policy_node")
            .expect("ROS 2 node");
        let mut watcher = PolicyWatcher::new(policy_file);
        let policy = watcher.load().expect("policy loads");
        // The target's topic and message are the policy's, as in `main`.
        let topics = policy_node::ros2_front::topics_for(msgs::topics::DEFAULT_CONTROLLER, &policy);
        let endpoints = policy_node::ros2_front::Endpoints::new(&mut node, args, &topics)
            .expect("policy node endpoints");
        let controller = Controller::new(policy, config).expect("controller");
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let handle = tokio::spawn(async move {
            let stop = async move {
                let _ = rx.await;
            };
            policy_node::ros2_front::run(controller, watcher, endpoints, watch, stop).await
        });
        Ros2PolicyTask {
            stop: tx,
            handle,
            node,
            _context: context,
        }
    }

    pub async fn stop(self) -> Counters {
        let _ = self.stop.send(());
        tokio::time::timeout(Duration::from_secs(20), self.handle)
            .await
            .expect("policy node stops")
            .expect("policy node did not panic")
            .expect("policy node ran without error")
    }
}

/// Runs `sim` in lockstep over its own session connected to `port`, bounded by `limit` of wall
/// time so a broken loop fails instead of hanging.
pub async fn run_sim_lockstep(
    sim: Simulator,
    port: u16,
    keys: sim_node::zenoh_front::Keys,
    duration: f64,
    limit: Duration,
) -> anyhow::Result<Report> {
    let session = session(None, Some(port)).await;
    let options = sim_node::zenoh_front::RunOptions {
        lockstep: true,
        duration: Some(duration),
        timeout: Duration::from_secs(20),
        republish: Duration::from_millis(50),
    };
    let result = with_limit(
        limit,
        sim_node::zenoh_front::run(sim, &session, &keys, &options),
    )
    .await;
    session.close().await.ok();
    result
}

/// What a lockstep run did physically, with nothing that depends on timing: the chained hash
/// of every step's state, the segments' tracking statistics, where hand and target ended, the
/// steps and accepted commands. Left out: `missing`, `late`, `stale` (a reply slower than the
/// republish interval is answered twice; the spare answer is discarded as stale).
pub fn physics(report: &Report) -> serde_json::Value {
    serde_json::json!({
        "state_hash": report.state_hash,
        "steps": report.steps,
        "segments": report.segments,
        "final_hand": report.final_hand,
        "final_target": report.final_target,
        "accepted": report.commands.accepted,
        "rejected": report.commands.rejected(),
    })
}

/// `fut`, or an error after `limit`.
/// Both nodes' zenoh keys under `namespace` for a policy file: policy_node's from the policy
/// (its target on the topic the file declares), sim_node's the same.
pub fn zenoh_keys_for(
    namespace: &str,
    policy_file: &Path,
) -> (policy_node::zenoh_front::Keys, sim_node::zenoh_front::Keys) {
    let policy = msgs::policy::Policy::read(policy_file).unwrap();
    let keys = policy_node::zenoh_front::Keys::for_policy(
        namespace,
        msgs::topics::DEFAULT_CONTROLLER,
        &policy,
    )
    .unwrap();
    let sim_keys = sim_node::zenoh_front::Keys {
        joint_states: keys.joint_states.clone(),
        target: keys.target.clone(),
        commands: keys.commands.clone(),
    };
    (keys, sim_keys)
}

/// A policy file's loop over ROS 2 in lockstep: policy_node (its own DDS participant on
/// loopback, domain `domain`) and sim_node's ROS 2 front end with `sim`, on the policy's topics,
/// for `seconds`; the report and policy_node's counters. Bounds, not a state hash: lockstep
/// over DDS pairs commands with states by write time (decision 008).
pub async fn run_ros2_lockstep(
    domain: u16,
    policy_file: &Path,
    sim: Simulator,
    seconds: f64,
) -> (Report, Counters) {
    let args = ros2_args(domain);
    let node = Ros2PolicyTask::start(&args, "", policy_file, lockstep_config(), None);
    let context = args.context().unwrap();
    let mut sim_ros = args.node(&context, "", "sim_node").unwrap();
    let policy = msgs::policy::Policy::read(policy_file).unwrap();
    let topics = policy_node::ros2_front::topics_for(msgs::topics::DEFAULT_CONTROLLER, &policy);
    assert_eq!(
        topics.target,
        policy.meta().task_input.topic,
        "the target on the policy's topic"
    );
    let io = sim_node::ros2_front::Io::new(&mut sim_ros, &args, &topics, &sim).unwrap();
    let options = sim_node::clock::RunOptions {
        lockstep: true,
        duration: Some(seconds),
        timeout: Duration::from_secs(20),
        republish: Duration::from_millis(50),
    };
    let report = with_limit(
        Duration::from_secs(120),
        sim_node::ros2_front::run(sim, io, &options),
    )
    .await
    .expect("the loop over ROS 2 runs to the end");
    let counters = node.stop().await;
    print!("over ROS 2:\n{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    (report, counters)
}

pub async fn with_limit<T>(
    limit: Duration,
    fut: impl Future<Output = anyhow::Result<T>>,
) -> anyhow::Result<T> {
    tokio::time::timeout(limit, fut)
        .await
        .map_err(|_| anyhow::anyhow!("no result within {limit:?}"))?
}

/// The shipped arm policy's contract on the four lockstep jumps of the closed-loop tests (issue
/// 17's goals): every jump reached within 5 cm in `reach_time`, and held within 1 cm from 1.5 s
/// after it until the next. (Measured with the precise-cost policy: reached in 0.22–0.34 s,
/// final distances 1.0–4.5 mm; the policy before it ended one jump at 7.6 cm.)
pub fn check_jumps(jumps: &sim_node::sim::SegmentReport, reach_time: f64) {
    assert_eq!(jumps.reach_times.len(), 4);
    println!(
        "jumps: reached in {:?} s, final distances {:?} m, worst from {} s on {:?} m",
        jumps.reach_times,
        jumps.final_distances,
        sim_node::sim::SETTLED_AFTER,
        jumps.settled_max_distances
    );
    for (k, t) in jumps.reach_times.iter().enumerate() {
        let t = t.unwrap_or_else(|| panic!("jump {k} was not reached within 5 cm"));
        assert!(t <= reach_time, "jump {k} took {t:.2} s");
    }
    for (k, d) in jumps.settled_max_distances.iter().enumerate() {
        assert!(
            *d < 0.01,
            "jump {k} strayed {d:.4} m from its target while holding"
        );
    }
}
