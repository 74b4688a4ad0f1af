//! The closed loop of `closed_loop_zenoh.rs` over ROS 2 (ros2-client, pure-Rust DDS): each node
//! has its own DDS participant, confined to loopback, on a domain of its own per test; lockstep,
//! same bounds. `cargo test -p tests --test closed_loop_ros2 -- --nocapture` prints the reports.

use std::time::{Duration, Instant};

use msgs::wire::{Float64MultiArray, JointState, PointStamped};
use policy_node::controller::ControllerConfig;
use sim_node::clock::RunOptions;
use sim_node::sim::{Report, Simulator};
use sim_node::targets::TargetKind;
use tests::{
    arm_sim, check_jumps, joint_state, lockstep_config, ros2_args, ros2_topics, shipped_policy,
    target, with_limit, Ros2PolicyTask, ARM_JOINTS,
};
use transport::ros2::{self, Ros2Args};
use transport::ros2_client::{Context, Node};

const DRAG_MEAN: f64 = 0.01;
const DRAG_WORST: f64 = 0.03;
const REACH_TIME: f64 = 2.0;

fn args(domain: u16) -> Ros2Args {
    ros2_args(domain)
}

fn topics() -> ros2::TopicNames {
    ros2_topics()
}

/// The shipped policy over ROS 2 on `domain`, root namespace.
fn start_policy(domain: u16, config: ControllerConfig) -> Ros2PolicyTask {
    Ros2PolicyTask::start(&args(domain), "", &shipped_policy(), config, None)
}

async fn run_sim(domain: u16, sim: Simulator, seconds: f64) -> Report {
    run_sim_republishing(domain, sim, seconds, Duration::from_millis(50)).await
}

/// `run_sim`, republishing an unanswered state every `republish`.
async fn run_sim_republishing(
    domain: u16,
    sim: Simulator,
    seconds: f64,
    republish: Duration,
) -> Report {
    let a = args(domain);
    let context = a.context().unwrap();
    let mut node = a.node(&context, "", "sim_node").unwrap();
    let io = sim_node::ros2_front::Io::new(&mut node, &a, &topics(), &sim).unwrap();
    let options = RunOptions {
        lockstep: true,
        duration: Some(seconds),
        timeout: Duration::from_secs(20),
        republish,
    };
    with_limit(
        Duration::from_secs(120),
        sim_node::ros2_front::run(sim, io, &options),
    )
    .await
    .expect("the closed loop over ROS 2 runs to the end")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arm_follows_a_dragged_target_and_reaches_jumps_over_ros2() {
    let policy = start_policy(41, lockstep_config());
    let sim = arm_sim(vec![(TargetKind::Figure8, 10.0), (TargetKind::Jumps, 10.0)]);
    let report = run_sim(41, sim, 20.0).await;
    let counters = policy.stop().await;
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    assert_eq!(report.steps, 1000);
    let drag = &report.segments[0];
    assert!(
        drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST,
        "figure-eight over ROS 2: mean {:.3} m, worst {:.3} m",
        drag.mean_distance,
        drag.max_distance
    );
    check_jumps(&report.segments[1], REACH_TIME);
    assert_eq!(report.commands.rejected(), 0);
    assert_eq!(counters.bad_states, 0);
}

/// A third participant on the same domain with publishers on the loop's topics.
struct Robot {
    _context: Context,
    _node: Node,
    states: transport::ros2_client::Publisher<JointState>,
    garbage_states: transport::ros2_client::Publisher<Garbage>,
    targets: transport::ros2_client::Publisher<PointStamped>,
    commands: transport::ros2_client::Publisher<Float64MultiArray>,
    garbage_commands: transport::ros2_client::Publisher<Garbage>,
    heard: transport::ros2_client::Subscription<Float64MultiArray>,
}

/// A struct that is not the topic's type: readers fail to deserialize it.
#[derive(serde::Serialize, serde::Deserialize)]
struct Garbage {
    x: u8,
}

impl Robot {
    fn new(domain: u16) -> Robot {
        let a = args(domain);
        let context = a.context().unwrap();
        let mut node = a.node(&context, "", "test_robot").unwrap();
        let t = ros2::LoopTopics::new(&mut node, &a, &topics()).unwrap();
        Robot {
            states: node.create_publisher(&t.joint_states, None).unwrap(),
            garbage_states: node.create_publisher(&t.joint_states, None).unwrap(),
            targets: node.create_publisher(&t.target, None).unwrap(),
            commands: node.create_publisher(&t.commands, None).unwrap(),
            garbage_commands: node.create_publisher(&t.commands, None).unwrap(),
            heard: node.create_subscription(&t.commands, None).unwrap(),
            _node: node,
            _context: context,
        }
    }

    fn drain_heard(&self) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        while let Ok(Some((m, _))) = self.heard.take() {
            out.push(m.data);
        }
        out
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_over_ros2_is_counted_and_the_loop_keeps_going() {
    let policy = start_policy(42, lockstep_config());
    let vandal = Robot::new(42);
    // The vandal writes all through the run, not for a fixed time from its start: how soon the
    // participants discover each other depends on the machine's load (a 0.6 s flood once ended
    // before the simulator had matched the vandal's command writers).
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let running = done.clone();
    let flood = tokio::spawn(async move {
        while !running.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = vandal.garbage_states.publish(Garbage { x: 7 });
            let _ = vandal.states.publish(joint_state(
                &ARM_JOINTS,
                &[0.1, f64::NAN, 0.0, 0.5],
                &[0.0; 4],
            ));
            let _ = vandal.states.publish(joint_state(
                &["elbow", "wrist", "a", "b"],
                &[0.0; 4],
                &[0.0; 4],
            ));
            let _ = vandal.targets.publish(target([f64::NAN, 0.0, 0.0]));
            let _ = vandal
                .commands
                .publish(Float64MultiArray::vector("joints", vec![1.0, 2.0]));
            let _ = vandal.commands.publish(Float64MultiArray::vector(
                "joints",
                vec![0.0, f64::NAN, 0.0, 0.0],
            ));
            let _ = vandal.garbage_commands.publish(Garbage { x: 9 });
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        vandal
    });
    let sim = arm_sim(vec![(TargetKind::Figure8, 8.0)]);
    let report = run_sim(42, sim, 8.0).await;
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let _vandal = flood.await.unwrap();
    let counters = policy.stop().await;
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    assert_eq!(report.steps, 400);
    assert!(counters.undecodable > 0 && counters.non_finite > 0 && counters.missing_joints > 0);
    assert!(counters.bad_targets > 0);
    assert!(
        report.commands.rejected() > 0,
        "bad commands reached the simulator"
    );
    let drag = &report.segments[0];
    assert!(drag.mean_distance < DRAG_MEAN && drag.max_distance < DRAG_WORST);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchdog_over_ros2_commands_zero_and_recovers() {
    let policy = start_policy(43, ControllerConfig::default());
    let robot = Robot::new(43);
    let state = joint_state(&ARM_JOINTS, &[0.6, 0.5, 0.0, 1.0], &[0.0; 4]);
    let period = Duration::from_millis(20);
    let publish = |r: &Robot| {
        let _ = r.targets.publish(target([0.25, 0.0, -0.3]));
        let _ = r.states.publish(state.clone());
    };
    // Live until the policy answers with a non-zero command (discovery takes ~0.1 s).
    let mut live = false;
    for _ in 0..300 {
        publish(&robot);
        tokio::time::sleep(period).await;
        live |= robot
            .drain_heard()
            .iter()
            .any(|u| u.iter().any(|x| *x != 0.0));
        if live {
            break;
        }
    }
    assert!(live, "the policy never ran over ROS 2");
    let mut last_state = Instant::now();
    for _ in 0..10 {
        publish(&robot);
        last_state = Instant::now();
        tokio::time::sleep(period).await;
    }
    let _ = robot.drain_heard();
    // Silence: a zero command must come.
    let silent = last_state;
    let mut first_zero = None;
    while silent.elapsed() < Duration::from_millis(500) && first_zero.is_none() {
        tokio::time::sleep(Duration::from_millis(2)).await;
        if robot
            .drain_heard()
            .iter()
            .any(|u| u.iter().all(|x| *x == 0.0))
        {
            first_zero = Some(silent.elapsed());
        }
    }
    let delay = first_zero.expect("a safe (zero) command after the state stopped");
    println!("first safe command {delay:?} after the last state over ROS 2");
    assert!(delay < Duration::from_millis(400));
    // Back: the policy resumes.
    let mut resumed = false;
    for _ in 0..50 {
        publish(&robot);
        tokio::time::sleep(period).await;
        resumed |= robot
            .drain_heard()
            .iter()
            .any(|u| u.iter().any(|x| *x != 0.0));
        if resumed {
            break;
        }
    }
    assert!(resumed, "the policy did not resume");
    let counters = policy.stop().await;
    assert!(counters.safe_commands > 0);
}

/// The scenario both transports run: a reach to a fixed point 9 cm from the starting hand,
/// held for 6 s (see the next test for why the target does not move).
fn scenario() -> Simulator {
    let start = arm_sim(vec![(TargetKind::Fixed, 1.0)]).hand();
    Simulator::new(
        sim_node::sim::SimTask::arm(),
        sim_node::sim::SimConfig::default(),
        vec![(TargetKind::Fixed, 6.0)],
        sim_node::sim::DragOverrides {
            center: Some([start[0], start[1] + 0.08, start[2] + 0.04]),
            ..sim_node::sim::DragOverrides::default()
        },
    )
    .unwrap()
}

/// Runs `sim` in lockstep on `domain` (republishing every `republish`) after giving the policy
/// node the scenario's target and first state through the simulator's own writers, until it
/// has answered them with policy torque.
///
/// Over DDS the simulator's first target can be lost: discovery may match its state writer
/// with the policy's reader before its target writer, and the first state is then answered
/// with the safe output (no target yet), which a lockstep simulator pairing by write time
/// takes as the answer. Seen under load in about 1 run in 20 (`safe_commands: 1`,
/// `targets: 299`); zenoh keeps the order of one session's samples and never showed it.
///
/// The priming goes through the simulator's own writers (not a second participant's, as it
/// used to): the policy pins states to their writer, and the first state of a new writer can
/// also be lost before discovery matched it; either way, with a primer of its own, the
/// simulator's state 0 went unanswered until its republish (2 s), while the primer's last
/// state went stale after the timeout (2 s): the watchdog's safe output, written after state 0,
/// was taken as its answer. A watchdog polling every quarter timeout (500 ms) fired after the
/// republish most of the time; one waking at the stale deadline always fired first, and the
/// runs differed every time (`safe_commands: 1`). The primer's answers are now to the very
/// state and target of step 0, so even a late one is the command step 0 gets.
async fn run_sim_primed(domain: u16, sim: Simulator, seconds: f64, republish: Duration) -> Report {
    use sim_node::clock::SimIo;
    let a = args(domain);
    let context = a.context().unwrap();
    let mut node = a.node(&context, "", "sim_node").unwrap();
    let mut io = sim_node::ros2_front::Io::new(&mut node, &a, &topics(), &sim).unwrap();
    let mut live = false;
    for _ in 0..300 {
        io.publish(&sim).unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        while let Some(incoming) = io.try_command().unwrap() {
            if let sim_node::clock::Payload::Values(u) = incoming.payload {
                live |= u.iter().any(|x| *x != 0.0);
            }
        }
        if live {
            break;
        }
    }
    assert!(live, "the policy node on domain {domain} never answered");
    let options = RunOptions {
        lockstep: true,
        duration: Some(seconds),
        timeout: Duration::from_secs(20),
        republish,
    };
    with_limit(
        Duration::from_secs(120),
        sim_node::ros2_front::run(sim, io, &options),
    )
    .await
    .expect("the closed loop over ROS 2 runs to the end")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_gives_the_same_physics_over_ros2_and_zenoh() {
    // Lockstep makes the loop a function of its inputs: twice over ROS 2 (each on a fresh
    // domain) and once over zenoh, the same scenario takes the same path, bit for bit.
    //
    // Over DDS a command is paired with its state by write time, which is not always right,
    // so two known ways the ROS 2 loop departs from determinism are kept out of this test
    // (seen under load with two CPU hogs; zenoh pairs by sequence number and never showed
    // either):
    // - The target is fixed: with a moving one, runs differed now and then (2 in 50) with
    //   every counter equal, consistent with the policy taking a state before the same step's
    //   target (two DDS readers, no order between them).
    // - States are republished after 2 s, not 50 ms: when a slow answer makes the simulator
    //   republish a state, the policy answers both copies; if the second answer is written
    //   after the next state was published, it is taken as that state's answer (1 in 50,
    //   `stale: 1`).
    let mut runs = Vec::new();
    for domain in [44, 45] {
        let policy = start_policy(domain, lockstep_config());
        let report = run_sim_primed(domain, scenario(), 6.0, Duration::from_secs(2)).await;
        let counters = policy.stop().await;
        println!(
            "ROS 2, domain {domain}: {:?}\n  {counters:?}",
            report.commands
        );
        runs.push(("ROS 2", tests::physics(&report)));
    }
    let port = tests::free_port();
    let (sim_keys, policy_keys) = tests::keys("compare");
    let policy = tests::start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys,
        None,
    )
    .await;
    let report = tests::run_sim_lockstep(scenario(), port, sim_keys, 6.0, Duration::from_secs(120))
        .await
        .expect("the loop over zenoh runs to the end");
    policy.stop().await;
    print!("zenoh: {}", report.to_text());
    runs.push(("zenoh", tests::physics(&report)));
    assert_eq!(runs[0].1["steps"], 300);
    assert_eq!(runs[0].1["accepted"], 300);
    // The arm really moved: it reached the target 9 cm away.
    let gap: f64 = (0..3)
        .map(|i| (report.final_hand[i] - report.final_target[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(gap < 0.03, "the hand ended {gap:.3} m from the target");
    for (name, physics) in &runs[1..] {
        assert_eq!(&runs[0].1, physics, "ROS 2 and {name} differ");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reliable_state_writer_reaches_the_best_effort_reader() {
    // policy_node reads joint states best effort (sensor data QoS); a robot whose broadcaster
    // writes them reliable (ROS 2's default QoS) must still be heard: DDS matches a reliable
    // writer with a best-effort reader, never the other way round.
    let policy = start_policy(46, lockstep_config());
    let a = args(46);
    let context = a.context().unwrap();
    let mut node = a.node(&context, "", "reliable_robot").unwrap();
    let t = ros2::LoopTopics::new(&mut node, &a, &topics()).unwrap();
    let states: transport::ros2_client::Publisher<JointState> = node
        .create_publisher(&t.joint_states, Some(ros2::commands()))
        .unwrap();
    let targets: transport::ros2_client::Publisher<PointStamped> =
        node.create_publisher(&t.target, None).unwrap();
    let heard: transport::ros2_client::Subscription<Float64MultiArray> =
        node.create_subscription(&t.commands, None).unwrap();
    let mut answered = false;
    for _ in 0..300 {
        let _ = targets.publish(target([0.25, 0.0, -0.3]));
        let _ = states.publish(joint_state(&ARM_JOINTS, &[0.6, 0.5, 0.0, 1.0], &[0.0; 4]));
        tokio::time::sleep(Duration::from_millis(20)).await;
        while let Ok(Some((m, _))) = heard.take() {
            answered |= m.data.iter().any(|x| *x != 0.0);
        }
        if answered {
            break;
        }
    }
    let counters = policy.stop().await;
    assert!(answered, "no answer to reliably written states");
    assert!(
        counters.states > 0 && counters.bad_states == 0,
        "{counters:?}"
    );
}
