//! The `sim_node` command: help, and bad arguments as one clear line and a failing exit code;
//! and the network options a user sets on the command line, each observed from outside the
//! process (these open loopback sessions: run them in a private network namespace, as CI does).

use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn sim_node(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim_node"))
        .args(args)
        .output()
        .expect("sim_node runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_names_the_main_options() {
    let (ok, out, _) = sim_node(&["--help"]);
    assert!(ok);
    for flag in [
        "--task",
        "--target",
        "--lockstep",
        "--rate",
        "--duration",
        "--connect",
        "--zenoh-config",
    ] {
        assert!(out.contains(flag), "help lacks {flag}");
    }
}

#[test]
fn bad_arguments_fail_with_one_clear_line() {
    let cases: &[(&[&str], &str)] = &[
        (&["--target", "figure9"], "unknown target"),
        (&["--rate", "0"], "rate must be positive"),
        (&["--physics-dt", "0.5"], "physics step"),
        (&["--task", "nlink", "--links", "0"], "--links"),
        (&["--center", "1,2"], "x,y,z"),
        (
            &["--urdf", "/nonexistent/robot.urdf"],
            "/nonexistent/robot.urdf",
        ),
        (&["--namespace", "a//b"], "namespace"),
        (&["--connect", "nonsense"], "invalid zenoh endpoint"),
        (&["--duration=-1"], "--duration"),
        (&["--initial-pose", "0.1,0.2"], "--initial-pose"),
        (
            &["--task", "swimmer", "--target", "figure8"],
            "target is a velocity",
        ),
        (&["--task", "swimmer", "--web", "127.0.0.1:0"], "no URDF"),
        (
            &["--task", "swimmer", "--urdf", "robots/arm.urdf"],
            "not built from a URDF",
        ),
        (
            &["--task", "swimmer", "--mass-scale", "2"],
            "no URDF masses",
        ),
        (&["--task", "ball", "--target", "drag"], "browser"),
        (&["--task", "ball", "--web", "127.0.0.1:0"], "no URDF"),
        (
            &["--task", "ball", "--urdf", "robots/arm.urdf"],
            "not built from a URDF",
        ),
        (
            &["--task", "ball", "--initial-pose", "0,0"],
            "--initial-pose",
        ),
    ];
    for (args, needle) in cases {
        let (ok, _, err) = sim_node(args);
        assert!(!ok, "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

fn spawn(args: &[&str], env: &[(&str, &str)]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sim_node"))
        .args(args)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sim_node starts")
}

/// Waits for `child` (killing it after `limit`): success, stderr.
fn finish(mut child: Child, limit: Duration) -> (bool, String) {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// A DDS reader of `joint_states` on `domain`, as another ROS 2 node would have.
struct StateReader {
    _context: transport::ros2_client::Context,
    _node: transport::ros2_client::Node,
    states: transport::ros2_client::Subscription<msgs::wire::JointState>,
}

impl StateReader {
    fn new(domain: u16) -> StateReader {
        let args = transport::ros2::Ros2Args {
            domain_id: Some(domain),
            node_name: None,
            remap: vec![],
            all_interfaces: false,
        };
        let context = args.context().unwrap();
        let mut node = args.node(&context, "", "state_reader").unwrap();
        let names = transport::ros2::TopicNames::new(msgs::topics::DEFAULT_CONTROLLER);
        let topics = transport::ros2::LoopTopics::new(&mut node, &args, &names).unwrap();
        let states = node
            .create_subscription(&topics.joint_states, None)
            .unwrap();
        StateReader {
            _context: context,
            _node: node,
            states,
        }
    }

    fn count(&self) -> usize {
        let mut n = 0;
        while let Ok(Some(_)) = self.states.take() {
            n += 1;
        }
        n
    }
}

#[test]
fn ros_domain_id_from_the_environment_is_honoured() {
    // DDS domains are separate port ranges: a reader on the simulator's domain hears its
    // states, a reader on the next domain hears nothing.
    let (ours, other) = (StateReader::new(61), StateReader::new(62));
    let child = spawn(
        &[
            "--transport",
            "ros2",
            "--duration",
            "3",
            "--target",
            "fixed",
        ],
        &[("ROS_DOMAIN_ID", "61")],
    );
    let (mut heard, mut stray) = (0, 0);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        heard += ours.count();
        stray += other.count();
        std::thread::sleep(Duration::from_millis(20));
    }
    let (ok, err) = finish(child, Duration::from_secs(30));
    assert!(ok, "sim_node failed: {err}");
    assert!(heard > 10, "only {heard} states on domain 61");
    assert_eq!(stray, 0, "states leaked to domain 62");
    // A bad value is one clear error.
    let (ok, err) = finish(
        spawn(&["--transport", "ros2"], &[("ROS_DOMAIN_ID", "lots")]),
        Duration::from_secs(30),
    );
    assert!(
        !ok && err.contains("ROS_DOMAIN_ID") && !err.contains("panicked"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zenoh_client_mode_connects_to_a_peer() {
    // A peer listening on loopback; sim_node joins it as a client and its states arrive.
    let port = free_port();
    let mut config = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
    ] {
        config.insert_json5(k, &v).unwrap();
    }
    let peer = zenoh::open(config).await.unwrap();
    let states = peer
        .declare_subscriber(msgs::topics::key_expr("", msgs::topics::JOINT_STATES).unwrap())
        .await
        .unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let args = [
        "--zenoh-mode",
        "client",
        "--connect",
        &endpoint,
        "--duration",
        "2",
        "--target",
        "fixed",
    ];
    let child = spawn(&args, &[]);
    let first = tokio::time::timeout(Duration::from_secs(20), states.recv_async())
        .await
        .expect("a state from the client within 20 s")
        .unwrap();
    assert!(msgs::wire::decode::<msgs::wire::JointState>(&first.payload().to_bytes()).is_ok());
    let (ok, err) = tokio::task::spawn_blocking(move || finish(child, Duration::from_secs(30)))
        .await
        .unwrap();
    assert!(ok, "{err}");
    peer.close().await.unwrap();

    // The mode is really client: with nothing to connect to, a client gives up with an error
    // (a peer would run on alone, waiting for others).
    let nobody = format!("tcp/127.0.0.1:{}", free_port());
    let mut client = args;
    client[3] = &nobody;
    let (ok, err) = finish(spawn(&client, &[]), Duration::from_secs(60));
    assert!(
        !ok && err.contains("opening the zenoh session") && !err.contains("panicked"),
        "a client without a peer: {err}"
    );
    let mut peer_mode = client;
    peer_mode[1] = "peer";
    let (ok, err) = finish(spawn(&peer_mode, &[]), Duration::from_secs(60));
    assert!(ok, "a peer without others runs its duration: {err}");
}
