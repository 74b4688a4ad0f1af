//! The policy node under broken and hostile peers (issue 18): each case replays one attack on
//! loopback and checks the node's contract: no torque from invented or stale input, a safe
//! output soon after the last valid fresh state (generous bounds: the machine is shared), memory
//! bounded, no panic. The node runs in this process, on its own zenoh session (or DDS
//! participant); the stalled peer of the congestion case is a second process (this test binary
//! re-run as a helper) stopped with SIGSTOP, as in the reproduction.
//!
//! `cargo test -p tests --test hostile_peer -- --nocapture` prints what each case measured.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use msgs::policy::Policy;
use msgs::wire::{self, Float64MultiArray, JointState};
use policy_node::controller::{ControllerConfig, Counters};
use policy_node::zenoh_front::{self, RunOptions};
use tests::{free_port, joint_state, keys, rss_kib, session, shipped_policy, target, ARM_JOINTS};
use transport::zenoh::{self, Session};
use transport::{Origin, Seq};

/// One command as a peer heard it.
#[derive(Debug, Clone)]
struct Heard {
    at: Instant,
    data: Vec<f64>,
    /// The sequence of the state the command answers (its attachment).
    answers: Option<u64>,
}

impl Heard {
    fn is_zero(&self) -> bool {
        self.data.iter().all(|x| *x == 0.0)
    }
}

type Log = Arc<Mutex<Vec<Heard>>>;

/// A zenoh peer on loopback with extra settings (`key`, JSON5 value).
async fn session_with(
    listen: Option<u16>,
    connect: Option<u16>,
    extra: &[(&str, &str)],
) -> Session {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: &str| c.insert_json5(k, v).unwrap();
    set("mode", "\"peer\"");
    set("scouting/multicast/enabled", "false");
    let listen = listen.map_or("tcp/127.0.0.1:0".into(), |p| format!("tcp/127.0.0.1:{p}"));
    set("listen/endpoints", &format!("[\"{listen}\"]"));
    if let Some(p) = connect {
        set("connect/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]"));
    }
    for (k, v) in extra {
        set(k, v);
    }
    zenoh::open(c).await.expect("zenoh session on loopback")
}

/// A policy node in this process on a session the test chooses (`tests::start_policy_on`).
struct Node(tests::PolicyTask);

impl Node {
    async fn start(
        policy_file: &std::path::Path,
        config: ControllerConfig,
        session: Session,
        keys: zenoh_front::Keys,
        options: RunOptions,
    ) -> Node {
        Node(tests::start_policy_on(policy_file, config, session, keys, options).await)
    }

    async fn stop(self) -> Counters {
        self.0.stop_within(Duration::from_secs(20)).await
    }
}

/// Every command on `key`, as `peer` hears it.
async fn listen_commands(peer: &Session, key: &str) -> (zenoh::pubsub::Subscriber<()>, Log) {
    let log: Log = Arc::default();
    let l = log.clone();
    let sub = peer
        .declare_subscriber(key.to_string())
        .callback(move |s| {
            let data = wire::decode::<Float64MultiArray>(&s.payload().to_bytes())
                .map(|m| m.data)
                .unwrap_or_default();
            l.lock().unwrap().push(Heard {
                at: Instant::now(),
                data,
                answers: Seq::from_attachment(s.attachment()).map(|s| s.0),
            });
        })
        .await
        .unwrap();
    (sub, log)
}

fn config(timeout_ms: u64) -> ControllerConfig {
    ControllerConfig {
        timeout: Some(Duration::from_millis(timeout_ms)),
        ..ControllerConfig::default()
    }
}

const GOOD_Q: [f64; 4] = [0.6, 0.5, 0.0, 1.0];

/// Publishes the target and a good state with sequence `seq` (and the peer's origin, as
/// sim_node does).
async fn good(peer: &Session, k: &zenoh_front::Keys, seq: u64) {
    peer.put(&k.target, wire::encode(&target([0.25, 0.0, -0.3])).unwrap())
        .await
        .unwrap();
    peer.put(
        &k.joint_states,
        wire::encode(&joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4])).unwrap(),
    )
    .attachment(Seq(seq).to_attachment_from(Origin::of(peer)))
    .await
    .unwrap();
}

/// Publishes good states until the node answers one with a non-zero command.
async fn until_live(peer: &Session, k: &zenoh_front::Keys, log: &Log, seq: &mut u64) {
    for _ in 0..1000 {
        good(peer, k, *seq).await;
        *seq += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
        if log.lock().unwrap().iter().any(|h| !h.is_zero()) {
            return;
        }
    }
    panic!("the policy never ran on good states");
}

/// Defect 1: an empty `JointState` (and one lacking a joint) plus a target made the node run the
/// policy on an invented all-zero pose, e.g. [28.0, 8.8, −1.8, 16.6] N·m, counted as valid.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn empty_and_partial_states_command_no_torque() {
    let port = free_port();
    let (_, k) = keys("empty");
    let node = Node::start(
        &shipped_policy(),
        config(100),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let empty = wire::encode(&JointState::default()).unwrap();
    let partial = wire::encode(&joint_state(&ARM_JOINTS[..3], &[0.0; 3], &[0.0; 3])).unwrap();
    for i in 0..300u64 {
        peer.put(&k.target, wire::encode(&target([0.25, 0.0, -0.3])).unwrap())
            .await
            .unwrap();
        let payload = if i % 2 == 0 { &empty } else { &partial };
        peer.put(&k.joint_states, payload.clone())
            .attachment(Seq(i).to_attachment())
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let heard_bad = log.lock().unwrap().clone();
    // The same peer and listener do hear policy torque once a real state comes.
    let mut seq = 1000;
    until_live(&peer, &k, &log, &mut seq).await;
    let counters = node.stop().await;
    println!("counters {counters:?}; {} commands heard", heard_bad.len());
    assert!(counters.missing_joints > 0, "the bad states arrived");
    assert!(!heard_bad.is_empty(), "the node's safe outputs were heard");
    assert!(
        heard_bad.iter().all(Heard::is_zero),
        "torque from an invented pose: {:?}",
        heard_bad.iter().find(|h| !h.is_zero())
    );
    assert!(counters.states >= 1);
}

/// Defect 2 and the size cap: a 1 MiB state of 43k distinct names held the controller's lock
/// for seconds (pairwise duplicate check), so no command and no safe output went out. Now the
/// payload is refused by its length, outside the lock, and the watchdog keeps its period.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_huge_state_neither_stalls_the_watchdog_nor_grows_memory() {
    let port = free_port();
    let (_, k) = keys("huge");
    let node = Node::start(
        &shipped_policy(),
        config(50),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let names: Vec<String> = (0..43_000).map(|i| format!("j{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let zeros = vec![0.0; names.len()];
    let huge = wire::encode(&joint_state(&refs, &zeros, &zeros)).unwrap();
    assert!(huge.len() > 1_000_000);
    // A smaller flood of names that still fits the payload cap: refused by count.
    let names: Vec<String> = (0..5000).map(|i| format!("k{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let zeros = vec![0.0; names.len()];
    let many = wire::encode(&joint_state(&refs, &zeros, &zeros)).unwrap();
    let rss_before = rss_kib();
    // The last policy command answers the last valid state: time it from there.
    let last_good = log
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|h| !h.is_zero())
        .map(|h| h.at)
        .unwrap();
    for i in 0..20 {
        let payload = if i % 2 == 0 { &huge } else { &many };
        peer.put(&k.joint_states, payload.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let rss_after = rss_kib();
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > last_good)
        .cloned()
        .collect();
    let counters = node.stop().await;
    println!(
        "counters {counters:?}; RSS {rss_before} → {rss_after} KiB; {} commands after the last good state",
        heard.len()
    );
    assert!(counters.too_large >= 1 && counters.too_many_joints >= 1);
    let first_safe = heard
        .iter()
        .find(|h| h.is_zero())
        .expect("a safe output after the last good state");
    let delay = first_safe.at - last_good;
    println!("first safe output {delay:?} after the last policy command (timeout 50 ms)");
    assert!(
        delay < Duration::from_secs(1),
        "first safe output after {delay:?}"
    );
    let gaps: Vec<Duration> = heard.windows(2).map(|w| w[1].at - w[0].at).collect();
    let worst = gaps.iter().max().copied().unwrap_or_default();
    println!("{} safe outputs, worst gap {worst:?}", heard.len());
    assert!(heard.len() >= 10, "the watchdog kept publishing");
    assert!(
        worst < Duration::from_secs(1),
        "the watchdog stalled for {worst:?}"
    );
    assert!(
        rss_after < rss_before + 200 * 1024,
        "RSS grew from {rss_before} to {rss_after} KiB"
    );
}

/// The contract over zenoh, as `ros2::a_safe_output_within_two_periods_of_the_last_valid_state_over_ros2`
/// asserts it over DDS: a safe output within two control periods of the last valid fresh state
/// while a second session floods bad states (empty, NaN, 5,000 names, a 1 MiB state, old
/// sequence numbers), and no policy torque after it. Zenoh samples carry no source timestamp
/// here, so the delay runs from just before the last good state was put to the command's
/// arrival at the peer (an over-estimate). The bound is on the median of ten silences (two
/// periods), every one within 20 periods; the order assertions hold under any load.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_safe_output_within_two_periods_of_the_last_valid_state() {
    let period_s = Policy::read(&shipped_policy()).unwrap().meta().period;
    let period = Duration::from_secs_f64(period_s);
    let port = free_port();
    let (_, k) = keys("contract");
    let node = Node::start(
        &shipped_policy(),
        ControllerConfig::default(),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let bad = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let flood = |n: usize| {
        let names: Vec<String> = (0..n).map(|i| format!("k{i}")).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let zeros = vec![0.0; n];
        wire::encode(&joint_state(&refs, &zeros, &zeros)).unwrap()
    };
    let (many, huge) = (flood(5000), flood(43_000));
    let empty = wire::encode(&JointState::default()).unwrap();
    let nan = wire::encode(&joint_state(&ARM_JOINTS, &[f64::NAN; 4], &[0.0; 4])).unwrap();
    let old = wire::encode(&joint_state(&ARM_JOINTS, &[0.0; 4], &[0.0; 4])).unwrap();
    let mut delays = Vec::new();
    for silence in 0..10 {
        let mut last_good = Instant::now();
        for _ in 0..10 {
            last_good = Instant::now();
            good(&peer, &k, seq).await;
            seq += 1;
            tokio::time::sleep(period).await;
        }
        let flood_until = Instant::now() + 10 * period;
        for payload in [&many, &huge] {
            bad.put(&k.joint_states, payload.clone()).await.unwrap();
        }
        while Instant::now() < flood_until {
            for payload in [&empty, &nan, &old] {
                bad.put(&k.joint_states, payload.clone())
                    .attachment(Seq(0).to_attachment_from(Origin::of(&bad)))
                    .await
                    .unwrap();
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        tokio::time::sleep(10 * period).await;
        let heard: Vec<Heard> = log
            .lock()
            .unwrap()
            .iter()
            .filter(|h| h.at > last_good)
            .cloned()
            .collect();
        let first_safe = heard
            .iter()
            .position(Heard::is_zero)
            .unwrap_or_else(|| panic!("silence {silence}: no safe output: {heard:?}"));
        assert!(
            heard[first_safe..].iter().all(Heard::is_zero),
            "silence {silence}: policy torque after the safe output: {heard:?}"
        );
        delays.push((heard[first_safe].at - last_good).as_secs_f64() / period_s);
    }
    let counters = node.stop().await;
    println!(
        "first safe output after the last good state, in periods of {:.0} ms: {delays:.2?}; \
         counters {counters:?}",
        period_s * 1e3
    );
    assert!(counters.too_large > 0 && counters.too_many_joints > 0 && counters.bad_states > 0);
    let mut sorted = delays.clone();
    sorted.sort_by(f64::total_cmp);
    let median = (sorted[4] + sorted[5]) / 2.0;
    assert!(
        median <= 2.0,
        "median first safe output {median:.2} periods after the last good state"
    );
    assert!(
        sorted[9] <= 20.0,
        "a safe output only {:.2} periods after the last good state",
        sorted[9]
    );
}

/// Defect 5, its last part: the front ends read the period once, so a hot swap never updated
/// the watchdog (a policy of period 3600 s kept the torque on for 5400 s after the states
/// stopped). Swapped from the shipped 20 ms policy to one of 100 ms (timeout 150 ms), the node
/// must wait the new timeout: no safe output within three old timeouts (90 ms) of the last good
/// state (load can only delay a safe output, so this cannot fail spuriously), then one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_swapped_policys_period_sets_the_watchdog() {
    let dir = temp_dir("swap-period");
    let file = dir.join("arm.safetensors");
    Policy::read(&shipped_policy())
        .unwrap()
        .write(&file)
        .unwrap();
    let port = free_port();
    let (_, k) = keys("swapperiod");
    let node = Node::start(
        &file,
        ControllerConfig::default(),
        session(Some(port), None).await,
        k.clone(),
        RunOptions {
            watch: Some(Duration::from_millis(20)),
            reload_query: false,
        },
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let before = log
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|h| !h.is_zero())
        .unwrap()
        .data
        .clone();
    let slow = {
        let v = variant_policy();
        let mut meta = v.meta().clone();
        meta.period = 0.1;
        Policy::new(meta, v.layers().to_vec(), v.normalization().clone()).unwrap()
    };
    slow.write(&file).unwrap();
    // Good states until the new policy answers (its commands differ).
    let mut swapped = false;
    for _ in 0..400 {
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
        let heard = log.lock().unwrap();
        if heard
            .iter()
            .rev()
            .take(3)
            .any(|h| !h.is_zero() && h.data != before)
        {
            swapped = true;
            break;
        }
    }
    assert!(swapped, "the new policy never answered");
    let mut last_good = Instant::now();
    for _ in 0..5 {
        last_good = Instant::now();
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(600)).await;
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > last_good)
        .cloned()
        .collect();
    let counters = node.stop().await;
    std::fs::remove_dir_all(&dir).ok();
    let first_safe = heard
        .iter()
        .find(|h| h.is_zero())
        .expect("a safe output after the states stopped");
    let delay = first_safe.at - last_good;
    println!(
        "first safe output {delay:?} after the last good state (new timeout 150 ms); {counters:?}"
    );
    assert_eq!(counters.reloads, 1);
    assert!(
        delay > Duration::from_millis(90),
        "the watchdog kept the old period's timeout: safe output after {delay:?}"
    );
}

/// Defect 6, the optional part: with `--max-stamp-skew`, states stamped long ago (4.2 s, as a
/// queue after a stall delivered them in the issue) command no torque, while the same states
/// stamped now do.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn old_stamps_command_no_torque_with_a_skew_bound() {
    let port = free_port();
    let (_, k) = keys("stamps");
    let node = Node::start(
        &shipped_policy(),
        ControllerConfig {
            max_stamp_skew: Some(Duration::from_millis(500)),
            ..config(100)
        },
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let stamped = |ago: Duration| {
        let t = std::time::SystemTime::now() - ago;
        let d = t.duration_since(std::time::UNIX_EPOCH).unwrap();
        let mut msg = joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]);
        msg.header.stamp = msgs::wire::Time {
            sec: d.as_secs() as i32,
            nanosec: d.subsec_nanos(),
        };
        wire::encode(&msg).unwrap()
    };
    let put = |payload: Vec<u8>, seq: u64| {
        let peer = &peer;
        let k = &k;
        async move {
            peer.put(&k.target, wire::encode(&target([0.25, 0.0, -0.3])).unwrap())
                .await
                .unwrap();
            peer.put(&k.joint_states, payload)
                .attachment(Seq(seq).to_attachment_from(Origin::of(peer)))
                .await
                .unwrap();
        }
    };
    for seq in 0..200 {
        put(stamped(Duration::from_millis(4200)), seq).await;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let old: Vec<Heard> = log.lock().unwrap().clone();
    let mut live = false;
    for seq in 200..1200 {
        put(stamped(Duration::ZERO), seq).await;
        tokio::time::sleep(Duration::from_millis(5)).await;
        if log.lock().unwrap().iter().any(|h| !h.is_zero()) {
            live = true;
            break;
        }
    }
    let counters = node.stop().await;
    println!("{} commands during old stamps; {counters:?}", old.len());
    assert!(counters.bad_stamps > 0, "the old stamps arrived");
    assert!(!old.is_empty(), "safe outputs were heard meanwhile");
    assert!(
        old.iter().all(Heard::is_zero),
        "torque from a state stamped 4.2 s ago"
    );
    assert!(live, "states stamped now run the policy");
}

/// Hardening: `--safe-output hold` held the last torque forever. Now it holds it for
/// `hold_for` after the state went stale, then commands zero: after the states stop, the
/// commands are the held policy command, then zeros, and never torque again (order only).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn held_torque_ends_in_zero() {
    let port = free_port();
    let (_, k) = keys("hold");
    let node = Node::start(
        &shipped_policy(),
        ControllerConfig {
            safe_output: policy_node::controller::SafeOutput::Hold,
            hold_for: Duration::from_millis(200),
            ..config(50)
        },
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let last_good = Instant::now();
    good(&peer, &k, seq).await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > last_good)
        .cloned()
        .collect();
    let counters = node.stop().await;
    let last_policy = heard.iter().find(|h| h.answers == Some(seq)).cloned();
    let first_zero = heard
        .iter()
        .position(Heard::is_zero)
        .unwrap_or_else(|| panic!("the torque was held for ever: {heard:?}"));
    println!(
        "{} commands after the last state, the first zero at {:?}; {counters:?}",
        heard.len(),
        heard[first_zero].at - last_good
    );
    let held = &heard[..first_zero];
    assert!(
        held.len() >= 2
            && held
                .iter()
                .all(|h| Some(&h.data) == last_policy.as_ref().map(|h| &h.data)),
        "before the zeros, the last policy command held: {heard:?}"
    );
    assert!(
        heard[first_zero..].iter().all(Heard::is_zero),
        "torque again after the zeros: {heard:?}"
    );
}

/// Defect 9: with `--zenoh-config` a file of just `{}` made the node listen on `tcp/*` and
/// scout by multicast, also with `--listen`. The node's session made from such a file exactly
/// as `--zenoh-config FILE --listen tcp/127.0.0.1:PORT` makes it: the kernel shows its TCP
/// listener on 127.0.0.1 only and no socket on zenoh's scouting port 7446; a peer runs the
/// loop through it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_config_file_of_braces_keeps_the_node_on_loopback() {
    let dir = temp_dir("braces");
    let file = dir.join("zenoh.json5");
    std::fs::write(&file, "{}").unwrap();
    let port = free_port();
    let args = transport::ZenohArgs {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        connect: vec![],
        config: Some(file.clone()),
        mode: None,
        namespace: String::new(),
    };
    // The node's defaults, as `policy_node` passes them.
    let defaults = [transport::DEFAULT_POLICY_ENDPOINT];
    let zconfig = args
        .config(&defaults, &[])
        .expect("the node takes the file");
    println!("{}", transport::ZenohArgs::describe(&zconfig));
    let (_, k) = keys("braces");
    let node = Node::start(
        &shipped_policy(),
        config(100),
        zenoh::open(zconfig).await.unwrap(),
        k.clone(),
        RunOptions::default(),
    )
    .await;
    // Local addresses of the kernel's sockets on `port` (TCP listening) and 7446 (UDP).
    let table = |name: &str, want_port: u16, listening: bool| -> Vec<String> {
        let text = std::fs::read_to_string(format!("/proc/net/{name}")).unwrap_or_default();
        text.lines()
            .skip(1)
            .filter_map(|line| {
                let cols: Vec<&str> = line.split_whitespace().collect();
                let (addr, p) = cols.get(1)?.split_once(':')?;
                let p = u16::from_str_radix(p, 16).ok()?;
                let state = cols.get(3)?;
                (p == want_port && (!listening || *state == "0A")).then(|| addr.to_string())
            })
            .collect()
    };
    let v4 = table("tcp", port, true);
    let v6 = table("tcp6", port, true);
    let scouting: Vec<String> = table("udp", 7446, false)
        .into_iter()
        .chain(table("udp6", 7446, false))
        .collect();
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    node.stop().await;
    println!("listening on {port}: {v4:?} {v6:?}; on 7446: {scouting:?}");
    assert_eq!(
        v4,
        vec!["0100007F".to_string()],
        "IPv4 listener on 127.0.0.1 only"
    );
    assert!(v6.is_empty(), "an IPv6 listener on {port}: {v6:?}");
    assert!(scouting.is_empty(), "a scouting socket: {scouting:?}");
    // The same file without `--listen`: the default endpoint, 127.0.0.1:7447, not `tcp/*`.
    let args = transport::ZenohArgs {
        listen: vec![],
        ..args
    };
    let session = zenoh::open(args.config(&defaults, &[]).unwrap())
        .await
        .unwrap();
    let (v4, v6) = (table("tcp", 7447, true), table("tcp6", 7447, true));
    session.close().await.ok();
    std::fs::remove_dir_all(&dir).ok();
    println!("without --listen, listening on 7447: {v4:?} {v6:?}");
    assert_eq!(
        v4,
        vec!["0100007F".to_string()],
        "IPv4 listener on 127.0.0.1 only"
    );
    assert!(v6.is_empty(), "an IPv6 listener on 7447: {v6:?}");
}

/// Hardening: zenoh reassembled messages of any size (a 300 MiB payload peaked at 615 MB)
/// before the node could look at the length. The node's session, made as `policy_node` makes
/// it, caps reassembly at 2 MiB (`transport::MAX_MESSAGE_SIZE`): a 300 KiB state still reaches
/// the node and is refused by its length (`too_large`), an 8 MiB one never reaches it at all,
/// and good states go on being answered. The control: with the cap raised to 16 MiB by a
/// config file, the 8 MiB state does reach the node (`too_large` 2), so the count means
/// something.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_over_the_cap_never_reaches_the_node() {
    let dir = temp_dir("cap");
    let raised = dir.join("raised.json5");
    std::fs::write(
        &raised,
        "{ transport: { link: { rx: { max_message_size: 16777216 } } } }",
    )
    .unwrap();
    for (file, want) in [(None, 1), (Some(raised.clone()), 2)] {
        let port = free_port();
        let args = transport::ZenohArgs {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            connect: vec![],
            config: file,
            mode: None,
            namespace: String::new(),
        };
        let zconfig = args
            .config(&[transport::DEFAULT_POLICY_ENDPOINT], &[])
            .unwrap();
        let (_, k) = keys("cap");
        let node = Node::start(
            &shipped_policy(),
            config(100),
            zenoh::open(zconfig).await.unwrap(),
            k.clone(),
            RunOptions::default(),
        )
        .await;
        let peer = session(None, Some(port)).await;
        let bad = session(None, Some(port)).await;
        let (_sub, log) = listen_commands(&peer, &k.commands).await;
        let mut seq = 0;
        until_live(&peer, &k, &log, &mut seq).await;
        bad.put(&k.joint_states, vec![0u8; 300 * 1024])
            .await
            .unwrap();
        let _ = bad.put(&k.joint_states, vec![0u8; 8 << 20]).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        log.lock().unwrap().clear();
        until_live(&peer, &k, &log, &mut seq).await;
        let counters = node.stop().await;
        println!("cap raised: {}; {counters:?}", want == 2);
        assert_eq!(
            counters.too_large, want,
            "the 300 KiB state is refused by the node; the 8 MiB one reaches it only with the \
             cap raised"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Hardening: the reload queryable had zenoh's default handler (256 slots, blocking when full),
/// so a flood of queries could stall zenoh's receive thread, and with it the states. Now it is
/// a 4-slot ring served off the control path: 3,000 exact-key queries sent without waiting,
/// while the good peer goes on, neither stop the answers to its states nor reload more than
/// the rate limit allows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_reload_queries_does_not_stall_the_states() {
    let port = free_port();
    let (_, k) = keys("qflood");
    let node = Node::start(
        &shipped_policy(),
        config(2000),
        session(Some(port), None).await,
        k.clone(),
        RunOptions {
            watch: None,
            reload_query: true,
        },
    )
    .await;
    let peer = session(None, Some(port)).await;
    let bad = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let first = seq;
    let flood = {
        let (bad, key) = (bad.clone(), k.reload.clone());
        tokio::spawn(async move {
            let mut pending = Vec::new();
            for _ in 0..3000 {
                pending.push(bad.get(&key).timeout(Duration::from_secs(5)).await.unwrap());
            }
            pending
        })
    };
    let started = Instant::now();
    for _ in 0..200 {
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let elapsed = started.elapsed();
    let pending = flood.await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let answered: std::collections::HashSet<u64> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| !h.is_zero())
        .filter_map(|h| h.answers)
        .filter(|a| (first..seq).contains(a))
        .collect();
    drop(pending);
    let counters = node.stop().await;
    println!(
        "{} of {} states answered during 3,000 reload queries ({elapsed:?}); {counters:?}",
        answered.len(),
        seq - first
    );
    assert!(
        answered.len() as u64 >= (seq - first) * 3 / 4,
        "states went unanswered during the flood"
    );
    let allowed = elapsed.as_secs() + 2;
    assert!(
        counters.reloads <= allowed,
        "{} reloads in {elapsed:?}",
        counters.reloads
    );
}

/// Sequence order (hardening, states from one publisher): a replayed older state of the same
/// publisher, while the newer one is fresh, is refused (`out_of_order`) and never answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replayed_older_state_is_never_answered() {
    let port = free_port();
    let (_, k) = keys("replay");
    let node = Node::start(
        &shipped_policy(),
        config(2000),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 100;
    until_live(&peer, &k, &log, &mut seq).await;
    // Replays of states 0..50 (another pose), between good ones.
    let other = wire::encode(&joint_state(&ARM_JOINTS, &[0.0, -0.4, 0.3, 0.2], &[0.0; 4])).unwrap();
    for old in 0..50u64 {
        peer.put(&k.joint_states, other.clone())
            .attachment(Seq(old).to_attachment_from(Origin::of(&peer)))
            .await
            .unwrap();
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let heard = log.lock().unwrap().clone();
    let counters = node.stop().await;
    println!("{counters:?}");
    assert_eq!(counters.out_of_order, 50, "every replay refused");
    assert!(
        heard.iter().all(|h| h.answers.is_none_or(|a| a >= 100)),
        "a replayed state was answered"
    );
}

/// `file`'s policy with its metadata edited by `edit` and the checksum recomputed, written from
/// the format (docs/policy-file.md: safetensors, `__metadata__.meta` the metadata as JSON,
/// `checksum` the FNV-1a 64 of that JSON followed by every tensor's bytes in name order), so
/// that only the edited value can make the node refuse it.
fn edited_policy(file: &std::path::Path, edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let bytes = std::fs::read(file).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let meta_json = header["__metadata__"]["meta"].as_str().unwrap().to_string();
    let mut meta: serde_json::Value = serde_json::from_str(&meta_json).unwrap();
    edit(&mut meta);
    let meta_json = meta.to_string();
    let mut names: Vec<String> = header
        .as_object()
        .unwrap()
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect();
    names.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut feed = |b: &[u8]| {
        for x in b {
            h ^= u64::from(*x);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    feed(meta_json.as_bytes());
    for name in &names {
        let off = &header[name]["data_offsets"];
        let (a, b) = (off[0].as_u64().unwrap(), off[1].as_u64().unwrap());
        feed(&data[a as usize..b as usize]);
    }
    header["__metadata__"]["meta"] = serde_json::Value::String(meta_json);
    header["__metadata__"]["checksum"] = serde_json::Value::String(format!("{h:016x}"));
    let mut head = header.to_string().into_bytes();
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = (head.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&head);
    out.extend_from_slice(data);
    out
}

/// Defect 5: a policy file's period had no upper bound (3600 s hot-swapped: the torque stayed
/// on for 5400 s after the states stopped; 1e20 s: a panic in the swap, exit 101), and limits of
/// 1e300 and a commanded joint listed twice were taken. Each such file, swapped in under a
/// running node (the file watch), is refused and the running policy and its timeout continue:
/// after the states stop, the safe output still comes (within 20 periods, not 5400 s) and the
/// node ends without error. The control: the same file rewritten unchanged by the same editor
/// is swapped in (`reloads` 1), so the refusals are the values'.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn policy_files_with_unbounded_numbers_are_refused_under_a_running_node() {
    let dir = temp_dir("unbounded");
    let file = dir.join("arm.safetensors");
    Policy::read(&shipped_policy())
        .unwrap()
        .write(&file)
        .unwrap();
    let port = free_port();
    let (_, k) = keys("unbounded");
    let node = Node::start(
        &file,
        ControllerConfig::default(),
        session(Some(port), None).await,
        k.clone(),
        RunOptions {
            watch: Some(Duration::from_millis(20)),
            reload_query: false,
        },
    )
    .await;
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let edits: Vec<(&str, Edit)> = vec![
        ("unchanged", Box::new(|_| {})),
        (
            "period 3600",
            Box::new(|m| m["period"] = serde_json::json!(3600.0)),
        ),
        (
            "period 1e20",
            Box::new(|m| m["period"] = serde_json::json!(1e20)),
        ),
        (
            "limit 1e300",
            Box::new(|m| m["control_limits"][0] = serde_json::json!(1e300)),
        ),
        (
            "a command listed twice",
            Box::new(|m| m["command_names"][1] = m["command_names"][0].clone()),
        ),
    ];
    for (what, edit) in &edits {
        let bytes = edited_policy(&file, edit);
        // Replaced atomically, as the README asks.
        let tmp = dir.join("next.tmp");
        std::fs::write(&tmp, bytes).unwrap();
        std::fs::rename(&tmp, &file).unwrap();
        println!("wrote {what}");
        for _ in 0..50 {
            good(&peer, &k, seq).await;
            seq += 1;
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    let last_good = Instant::now();
    good(&peer, &k, seq).await;
    tokio::time::sleep(Duration::from_millis(600)).await;
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > last_good)
        .cloned()
        .collect();
    let counters = node.stop().await;
    std::fs::remove_dir_all(&dir).ok();
    println!("{counters:?}");
    assert_eq!(counters.reloads, 1, "the unchanged rewrite was swapped in");
    assert_eq!(
        counters.refused_reloads, 4,
        "the four unbounded files were refused"
    );
    let safe = heard
        .iter()
        .find(|h| h.is_zero())
        .expect("a safe output after the states stopped");
    assert!(
        safe.at - last_good < Duration::from_millis(400),
        "the timeout grew: safe output after {:?}",
        safe.at - last_good
    );
}

/// Hardening (the watchdog's own task and a deadline it cannot miss), over zenoh: the node's
/// runtime is stalled (its only worker blocked for 500 ms) while zenoh's callbacks still take
/// and answer the states; the states then stop. The safe output must come while the runtime is
/// still stalled (the watchdog runs on a thread and runtime of its own); a watchdog task on the
/// node's runtime would wait for the end of the stall. Order only: a safe output heard after
/// the last good state and before the stall ended.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_safe_output_comes_while_the_nodes_runtime_is_stalled() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let port = free_port();
    let (_, k) = keys("stall");
    let node_session = session(Some(port), None).await;
    let kk = k.clone();
    let node = rt
        .spawn(async move {
            Node::start(
                &shipped_policy(),
                ControllerConfig::default(),
                node_session,
                kk,
                RunOptions::default(),
            )
            .await
        })
        .await
        .unwrap();
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    let (started_tx, started) = std::sync::mpsc::channel();
    let stall = rt.spawn(async move {
        started_tx.send(()).unwrap();
        std::thread::sleep(Duration::from_millis(500));
    });
    started.recv_timeout(Duration::from_secs(10)).unwrap();
    let stall_began = Instant::now();
    // Good states during the stall: zenoh's callbacks answer them.
    let mut last_good = Instant::now();
    for _ in 0..5 {
        last_good = Instant::now();
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    stall.await.unwrap();
    let stall_ended = Instant::now();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > stall_began)
        .cloned()
        .collect();
    let counters = node.stop().await;
    rt.shutdown_background();
    let answered = heard.iter().filter(|h| !h.is_zero()).count();
    let safe = heard
        .iter()
        .find(|h| h.is_zero() && h.at > last_good)
        .map(|h| h.at);
    println!(
        "stall {:?}; {answered} states answered during it; first safe output {:?} after the \
         last good state; {counters:?}",
        stall_ended - stall_began,
        safe.map(|t| t - last_good)
    );
    assert!(answered >= 3, "zenoh's callbacks answered during the stall");
    let safe = safe.expect("a safe output after the last good state");
    assert!(
        safe < stall_ended,
        "the safe output waited for the stalled runtime: {:?} after the last good state, the \
         stall ended {:?} after it",
        safe - last_good,
        stall_ended - last_good
    );
}

/// States from several publishers over zenoh: the soak showed a second publisher's
/// valid-looking states answered, and a sequence number far ahead let a second publisher lock
/// the first one out (its states were then "older"). States are pinned to the first
/// publisher's origin while its states are fresh; once it has been silent for
/// `SOURCE_HANDOVER` (1 s), another one takes over.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_publisher_cannot_interleave_its_states() {
    let port = free_port();
    let (_, k) = keys("twopub");
    let node = Node::start(
        &shipped_policy(),
        config(100),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let first = session(None, Some(port)).await;
    let second = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&first, &k.commands).await;
    let mut seq = 0;
    until_live(&first, &k, &log, &mut seq).await;
    // The second publisher: a valid state of another pose, numbered far ahead, with its own
    // origin, without an origin, and without any attachment.
    const AHEAD: u64 = 1 << 62;
    let other = wire::encode(&joint_state(&ARM_JOINTS, &[0.0, -0.4, 0.3, 0.2], &[0.0; 4])).unwrap();
    let both_start = Instant::now();
    let mut i = 0u64;
    while both_start.elapsed() < Duration::from_secs(2) {
        good(&first, &k, seq).await;
        seq += 1;
        let put = second.put(&k.joint_states, other.clone());
        let put = match i % 3 {
            0 => put.attachment(Seq(AHEAD + i).to_attachment_from(Origin::of(&second))),
            1 => put.attachment(Seq(AHEAD + i).to_attachment()),
            _ => put,
        };
        put.await.unwrap();
        i += 1;
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    let both_end = Instant::now();
    let second_sent = i;
    // The first publisher stops; the second one's states are taken once the first is stale.
    let mut took_over = false;
    for _ in 0..500 {
        second
            .put(&k.joint_states, other.clone())
            .attachment(Seq(AHEAD + i).to_attachment_from(Origin::of(&second)))
            .await
            .unwrap();
        i += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
        took_over = log
            .lock()
            .unwrap()
            .iter()
            .any(|h| h.at > both_end && h.answers >= Some(AHEAD) && !h.is_zero());
        if took_over {
            break;
        }
    }
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > both_start && h.at <= both_end)
        .cloned()
        .collect();
    let counters = node.stop().await;
    let answered_first = heard
        .iter()
        .filter(|h| !h.is_zero() && h.answers < Some(AHEAD))
        .count();
    let answered_second: Vec<&Heard> = heard
        .iter()
        .filter(|h| h.answers >= Some(AHEAD) && h.answers != Some(u64::MAX))
        .collect();
    let unnumbered = heard.iter().filter(|h| h.answers == Some(u64::MAX)).count();
    println!(
        "{seq} states from the first publisher, {second_sent} from the second; while both published: \
         {answered_first} answers to the first, {} to the second, {unnumbered} unnumbered; \
         counters {counters:?}",
        answered_second.len()
    );
    assert!(
        answered_second.is_empty() && unnumbered == 0,
        "the second publisher's states were answered: {:?}",
        answered_second.first()
    );
    assert!(
        answered_first > 100,
        "the first publisher's states kept being answered"
    );
    assert!(
        counters.foreign_states >= second_sent / 2,
        "the second publisher's states were refused"
    );
    assert_eq!(
        counters.out_of_order, 0,
        "nothing locked the first publisher out"
    );
    assert!(
        took_over,
        "a second publisher takes over once the first one is stale"
    );
}

/// Hardening: sim_node's subscribers. zenoh's default handler is a 256-slot channel that blocks
/// the receive path of the link when full, so a peer flooding the dragged-target topic faster
/// than the simulator steps would also hold back the commands behind it on the same link. The
/// simulator's handlers are rings that drop the oldest sample instead: 10,000 targets queued
/// while the simulator does not read, then one command on the same link, and the command still
/// arrives; what is left of the flood is its newest end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_targets_does_not_hold_back_the_simulators_commands() {
    use sim_node::clock::SimIo;
    let port = free_port();
    let (sim_keys, _) = keys("simflood");
    let mut sim = tests::arm_sim(vec![(sim_node::targets::TargetKind::Topic, 4.0)]);
    let sim_session = session(Some(port), None).await;
    let mut io = sim_node::zenoh_front::Io::new(&sim_session, &sim_keys, &sim)
        .await
        .unwrap();
    let peer = session(None, Some(port)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    const FLOOD: usize = 10_000;
    let point = |i: usize| [0.2 + 1e-6 * i as f64, 0.05, -0.3];
    for i in 0..FLOOD {
        peer.put(&sim_keys.target, wire::encode(&target(point(i))).unwrap())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .unwrap();
    }
    let command = Float64MultiArray {
        data: vec![0.5; 4],
        ..Float64MultiArray::default()
    };
    peer.put(&sim_keys.commands, wire::encode(&command).unwrap())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let arrived = io.next_command(Duration::from_secs(10)).await.unwrap();
    io.drain_targets(&mut sim);
    let last = sim.target_point();
    peer.close().await.ok();
    sim_session.close().await.ok();
    println!(
        "after {FLOOD} targets: command arrived {}; the simulator's target {last:?}",
        arrived.is_some()
    );
    assert!(
        arrived.is_some(),
        "the command queued behind the flood never arrived"
    );
    assert_eq!(last, point(FLOOD - 1), "the newest target is kept");
}

/// The helper process of the congestion case: a peer that subscribes to the commands on a
/// tiny receive buffer and is then stopped with SIGSTOP by the test. Does nothing unless run
/// by [`a_stopped_subscriber_does_not_stop_the_commands`].
#[test]
#[ignore = "run as a helper process by a_stopped_subscriber_does_not_stop_the_commands"]
fn stalled_peer_helper() {
    let (Ok(port), Ok(key)) = (
        std::env::var("HOSTILE_PEER_PORT"),
        std::env::var("HOSTILE_PEER_KEY"),
    ) else {
        return;
    };
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async move {
        let port: u16 = port.parse().unwrap();
        let peer = session_with(
            None,
            Some(port),
            &[("transport/link/tcp/so_rcvbuf", "4096")],
        )
        .await;
        let _sub = peer.declare_subscriber(key).callback(|_| {}).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        println!("HOSTILE_PEER_READY");
        tokio::time::sleep(Duration::from_secs(120)).await;
    });
}

/// Runs this test binary's ignored helper test `name` (exact path) as a second process with
/// `env`, and returns once it has printed `HOSTILE_PEER_READY`.
async fn start_helper(name: &str, env: &[(&str, String)]) -> std::process::Child {
    let mut helper = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", name, "--ignored", "--nocapture"])
        .envs(env.iter().map(|(k, v)| (*k, v.as_str())))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = helper.stdout.take().unwrap();
    let ready = tokio::task::spawn_blocking(move || {
        std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .any(|l| l.contains("HOSTILE_PEER_READY"))
    })
    .await
    .unwrap();
    assert!(ready, "the helper process {name} started");
    helper
}

fn signal(pid: u32, sig: &str) {
    let ok = std::process::Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig} {pid}");
}

/// Defect 3: publishing blocked while holding the controller's lock. A peer that subscribes
/// to the commands and stops reading (SIGSTOP) stopped every command and safe output for 5 s.
/// The node's send buffer is made small here so that the stopped peer's link fills in
/// milliseconds instead of megabytes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_subscriber_does_not_stop_the_commands() {
    let port = free_port();
    let (_, k) = keys("stalled");
    let node_session = session_with(
        Some(port),
        None,
        &[("transport/link/tcp/so_sndbuf", "4096")],
    )
    .await;
    let node = Node::start(
        &shipped_policy(),
        config(100),
        node_session,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let mut helper = start_helper(
        "stalled_peer_helper",
        &[
            ("HOSTILE_PEER_PORT", port.to_string()),
            ("HOSTILE_PEER_KEY", k.commands.clone()),
        ],
    )
    .await;
    let pid = helper.id();
    let peer = session(None, Some(port)).await;
    let (_sub, log) = listen_commands(&peer, &k.commands).await;
    let mut seq = 0;
    until_live(&peer, &k, &log, &mut seq).await;
    signal(pid, "-STOP");
    let flood_start = Instant::now();
    while flood_start.elapsed() < Duration::from_secs(4) {
        good(&peer, &k, seq).await;
        seq += 1;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let last_good = Instant::now();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let heard: Vec<Heard> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|h| h.at > flood_start)
        .cloned()
        .collect();
    signal(pid, "-CONT");
    let _ = helper.kill();
    let _ = helper.wait();
    let counters = node.stop().await;
    let gaps: Vec<Duration> = heard.windows(2).map(|w| w[1].at - w[0].at).collect();
    let worst = gaps.iter().max().copied().unwrap_or_default();
    let answers = heard.iter().filter(|h| !h.is_zero()).count();
    let long: Vec<(f64, Duration)> = heard
        .windows(2)
        .filter(|w| w[1].at - w[0].at > Duration::from_millis(40))
        .map(|w| ((w[0].at - flood_start).as_secs_f64(), w[1].at - w[0].at))
        .collect();
    println!(
        "{} states sent, {} commands heard ({answers} policy), worst gap {worst:?}, gaps over two \
         control periods (s into the flood, length): {long:?}; counters {counters:?}",
        seq,
        heard.len()
    );
    assert!(answers > 100, "policy commands kept flowing");
    assert!(
        worst < Duration::from_secs(1),
        "commands stopped for {worst:?}"
    );
    let safe = heard
        .iter()
        .find(|h| h.at > last_good && h.is_zero())
        .expect("a safe output after the flood");
    assert!(safe.at - last_good < Duration::from_secs(1));
}

/// Defect 7: any peer could trigger a reload, wildcard queries did it, and the reply gave the
/// file's absolute path. Now the queryable is opt-in, serves only its exact key, at most once a
/// second, and names only the file. (Also the test-honesty item: a reload by query succeeds.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reload_queries_are_opt_in_exact_and_rate_limited() {
    let port = free_port();
    let (_, k) = keys("reloadq");
    let node = Node::start(
        &shipped_policy(),
        config(2000),
        session(Some(port), None).await,
        k.clone(),
        RunOptions {
            watch: None,
            reload_query: true,
        },
    )
    .await;
    let peer = session(None, Some(port)).await;
    // Let the peers connect: the exact key answers once they have.
    tokio::time::sleep(Duration::from_millis(300)).await;
    for wildcard in ["**", "reloadq/policy_node/*", "reloadq/**"] {
        let replies = peer
            .get(wildcard)
            .timeout(Duration::from_millis(500))
            .await
            .unwrap();
        let mut n = 0;
        while let Ok(r) = replies.recv_async().await {
            n += 1;
            println!(
                "{wildcard}: {:?}",
                r.result().map(|s| s.payload().try_to_string().ok())
            );
        }
        assert_eq!(n, 0, "a wildcard query {wildcard:?} was answered");
    }
    let mut answer = None;
    for _ in 0..20 {
        match zenoh_front::request_reload(&peer, &k.reload, Duration::from_millis(500)).await {
            Ok(a) => {
                answer = Some(a);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    let answer: serde_json::Value = serde_json::from_str(&answer.expect("an answer")).unwrap();
    println!("reload answer {answer}");
    assert_eq!(answer["ok"], true, "{answer}");
    assert_eq!(
        answer["policy"], "arm.safetensors",
        "no directory in the reply"
    );
    let again = zenoh_front::request_reload(&peer, &k.reload, Duration::from_secs(2))
        .await
        .unwrap();
    assert!(again.contains("rate limited"), "{again}");
    let counters = node.stop().await;
    assert_eq!(counters.reloads, 1, "only the exact request reloaded");
    assert_eq!(counters.refused_reloads, 0);

    // Without the option there is no queryable at all.
    let port = free_port();
    let node = Node::start(
        &shipped_policy(),
        config(2000),
        session(Some(port), None).await,
        k.clone(),
        RunOptions::default(),
    )
    .await;
    let peer = session(None, Some(port)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let refused = zenoh_front::request_reload(&peer, &k.reload, Duration::from_millis(700)).await;
    assert!(refused.is_err(), "{refused:?}");
    assert_eq!(node.stop().await.reloads, 0);
}

/// A copy of the shipped policy with a different last-layer bias: same joints, other torques.
fn variant_policy() -> Policy {
    let p = Policy::read(&shipped_policy()).unwrap();
    let mut layers = p.layers().to_vec();
    for b in &mut layers.last_mut().unwrap().bias {
        *b += 0.5;
    }
    Policy::new(p.meta().clone(), layers, p.normalization().clone()).unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hostile-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

mod ros2 {
    use super::*;
    use tests::Ros2PolicyTask;
    use transport::ros2::{self, Ros2Args};
    use transport::ros2_client::{Context, Node as RosNode, Publisher, Subscription};

    fn args(domain: u16) -> Ros2Args {
        tests::ros2_args(domain)
    }

    fn topics() -> ros2::TopicNames {
        tests::ros2_topics()
    }

    /// `file` over ROS 2 on `domain`, root namespace, watched every `watch` if given.
    fn start_policy(
        domain: u16,
        file: &std::path::Path,
        watch: Option<Duration>,
    ) -> Ros2PolicyTask {
        Ros2PolicyTask::start(&args(domain), "", file, config(2000), watch)
    }

    /// A peer with two state publishers (two DDS writers), a target publisher and an ear on
    /// the commands.
    struct Peer {
        _context: Context,
        _node: RosNode,
        states: Publisher<JointState>,
        other_states: Publisher<JointState>,
        targets: Publisher<msgs::wire::PointStamped>,
        heard: Subscription<Float64MultiArray>,
    }

    impl Peer {
        fn new(domain: u16) -> Peer {
            let a = args(domain);
            let context = a.context().unwrap();
            let mut node = a.node(&context, "", "hostile_peer").unwrap();
            let t = ros2::LoopTopics::new(&mut node, &a, &topics()).unwrap();
            Peer {
                states: node.create_publisher(&t.joint_states, None).unwrap(),
                other_states: node.create_publisher(&t.joint_states, None).unwrap(),
                targets: node.create_publisher(&t.target, None).unwrap(),
                heard: node.create_subscription(&t.commands, None).unwrap(),
                _node: node,
                _context: context,
            }
        }

        fn drain(&self) -> Vec<Vec<f64>> {
            let mut out = Vec::new();
            while let Ok(Some((m, _))) = self.heard.take() {
                out.push(m.data);
            }
            out
        }

        /// Good states until a non-zero command comes back; returns it.
        async fn until_live(&self) -> Vec<f64> {
            for _ in 0..500 {
                let _ = self.targets.publish(target([0.25, 0.0, -0.3]));
                let _ = self
                    .states
                    .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
                tokio::time::sleep(Duration::from_millis(10)).await;
                if let Some(u) = self
                    .drain()
                    .into_iter()
                    .rev()
                    .find(|u| u.iter().any(|x| *x != 0.0))
                {
                    return u;
                }
            }
            panic!("the policy never ran over ROS 2");
        }
    }

    /// Defect 1 over ROS 2, and states from a second publisher while the first is fresh.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn empty_states_and_a_second_publisher_over_ros2() {
        let node = start_policy(61, &shipped_policy(), None);
        let peer = Peer::new(61);
        // Empty states and a target, long enough for discovery.
        let start = Instant::now();
        let mut bad = Vec::new();
        while start.elapsed() < Duration::from_secs(3) {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer.states.publish(JointState::default());
            tokio::time::sleep(Duration::from_millis(10)).await;
            bad.extend(peer.drain());
        }
        peer.until_live().await;
        // The second writer's states (another pose) while the first keeps publishing.
        for _ in 0..100 {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer
                .states
                .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
            let _ = peer
                .other_states
                .publish(joint_state(&ARM_JOINTS, &[0.0; 4], &[0.0; 4]));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let counters = node.stop().await;
        println!(
            "counters {counters:?}; {} commands during empty states",
            bad.len()
        );
        assert!(counters.missing_joints > 0, "the empty states arrived");
        assert!(
            bad.iter().all(|u| u.iter().all(|x| *x == 0.0)),
            "torque from an empty state: {:?}",
            bad.iter().find(|u| u.iter().any(|x| *x != 0.0))
        );
        assert!(counters.foreign_states > 0, "the second writer was refused");
    }

    /// Nanoseconds since the Unix epoch, the clock of DDS source timestamps.
    fn now_nanos() -> i64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i64
    }

    /// The contract (issue 18, Figures; hardening: the watchdog in its own task with a deadline
    /// it cannot miss): a safe output within two control periods of the last valid fresh state,
    /// also while another writer floods the node with bad states (empty, NaN, 5,000 names) and
    /// nothing from after the safe output is policy torque.
    ///
    /// Measured without the peer's own delays: from just before the last good state was written
    /// to the DDS source timestamp of the first safe command (written by the node's writer, the
    /// same host clock). Ten silences; the bound is on their median (two periods, 40 ms for the
    /// shipped policy's 20 ms; the schedule itself puts the first safe output one timeout, 1.5
    /// periods, after the state, with the exact deadline tested in `policy_node::watchdog`), so
    /// that one descheduling of a loaded machine cannot fail it, and every silence must get a
    /// safe output within 20 periods (a starved or polling watchdog: 39.6 ms median before, a
    /// 5 s stall in the issue). The order assertions hold under any load.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_safe_output_within_two_periods_of_the_last_valid_state_over_ros2() {
        const DOMAIN: u16 = 64;
        let period_s = Policy::read(&shipped_policy()).unwrap().meta().period;
        let period = Duration::from_secs_f64(period_s);
        let node = Ros2PolicyTask::start(
            &args(DOMAIN),
            "",
            &shipped_policy(),
            ControllerConfig::default(),
            None,
        );
        let peer = Peer::new(DOMAIN);
        peer.until_live().await;
        let names: Vec<String> = (0..5000).map(|i| format!("k{i}")).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let zeros = vec![0.0; names.len()];
        let many = joint_state(&refs, &zeros, &zeros);
        let nan = joint_state(&ARM_JOINTS, &[f64::NAN; 4], &[0.0; 4]);
        let take = |peer: &Peer| {
            let mut out = Vec::new();
            while let Ok(Some((m, info))) = peer.heard.take() {
                let at = info.source_timestamp().map(|t| t.to_nanos());
                out.push((at.expect("a source timestamp"), m.data));
            }
            out
        };
        let mut delays = Vec::new();
        for silence in 0..10 {
            let mut last_good = 0;
            for _ in 0..10 {
                let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
                last_good = now_nanos();
                let _ = peer
                    .states
                    .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
                tokio::time::sleep(period).await;
            }
            let live = take(&peer);
            assert!(
                live.iter().any(|(_, u)| u.iter().any(|x| *x != 0.0)),
                "silence {silence}: the policy was running before it"
            );
            // The good writer is silent; the other one floods for 10 periods.
            let flood_until = Instant::now() + 10 * period;
            let _ = peer.other_states.publish(many.clone());
            while Instant::now() < flood_until {
                let _ = peer.other_states.publish(JointState::default());
                let _ = peer.other_states.publish(nan.clone());
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            tokio::time::sleep(10 * period).await;
            let heard: Vec<(i64, Vec<f64>)> = take(&peer)
                .into_iter()
                .chain(live.into_iter())
                .filter(|(at, _)| *at > last_good)
                .collect();
            let mut heard = heard;
            heard.sort_by_key(|(at, _)| *at);
            let first_safe = heard
                .iter()
                .position(|(_, u)| u.iter().all(|x| *x == 0.0))
                .unwrap_or_else(|| panic!("silence {silence}: no safe output: {heard:?}"));
            assert!(
                heard[first_safe..]
                    .iter()
                    .all(|(_, u)| u.iter().all(|x| *x == 0.0)),
                "silence {silence}: policy torque after the safe output: {heard:?}"
            );
            let delay = (heard[first_safe].0 - last_good) as f64 * 1e-9 / period_s;
            delays.push(delay);
        }
        let counters = node.stop().await;
        println!(
            "first safe output after the last good state, in periods of {:.0} ms: {delays:.2?}; \
             counters {counters:?}",
            period_s * 1e3
        );
        assert!(
            counters.missing_joints > 0 && counters.non_finite > 0 && counters.too_many_joints > 0,
            "the flood arrived and was refused for what it is"
        );
        let mut sorted = delays.clone();
        sorted.sort_by(f64::total_cmp);
        let median = (sorted[4] + sorted[5]) / 2.0;
        assert!(
            median <= 2.0,
            "median first safe output {median:.2} periods after the last good state"
        );
        assert!(
            sorted[9] <= 20.0,
            "a safe output only {:.2} periods after the last good state",
            sorted[9]
        );
    }

    /// Defect 6 over ROS 2, and the watchdog's own thread: the node's runtime is stalled for
    /// 400 ms (its only worker blocked) while the peer goes on publishing good states for the
    /// first 100 ms of it. During the stall the watchdog, on its thread, commands the safe
    /// output; after it, the states that queued meanwhile (300 ms old and more, against a 30 ms
    /// timeout) command no torque: their age counts from when RustDDS received them, not from
    /// when the stalled task got to them. Order only: no policy command written after the stall
    /// began (+50 ms for one in flight), and safe ones written during it.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn states_queued_during_a_stall_command_no_torque_over_ros2() {
        const DOMAIN: u16 = 65;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let node = {
            let _entered = rt.enter();
            Ros2PolicyTask::start(
                &args(DOMAIN),
                "",
                &shipped_policy(),
                ControllerConfig::default(),
                None,
            )
        };
        let peer = Peer::new(DOMAIN);
        peer.until_live().await;
        for _ in 0..20 {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer
                .states
                .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let stall_start = now_nanos();
        let stall = rt.spawn(async { std::thread::sleep(Duration::from_millis(400)) });
        let until = Instant::now() + Duration::from_millis(100);
        while Instant::now() < until {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer
                .states
                .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        stall.await.unwrap();
        let stall_end = now_nanos();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut heard = Vec::new();
        while let Ok(Some((m, info))) = peer.heard.take() {
            let at = info.source_timestamp().map(|t| t.to_nanos()).unwrap();
            heard.push((at, m.data));
        }
        let counters = node.stop().await;
        rt.shutdown_background();
        let torque_after: Vec<&(i64, Vec<f64>)> = heard
            .iter()
            .filter(|(at, u)| *at > stall_start + 50_000_000 && u.iter().any(|x| *x != 0.0))
            .collect();
        let safe_during = heard
            .iter()
            .filter(|(at, u)| (stall_start..stall_end).contains(at) && u.iter().all(|x| *x == 0.0))
            .count();
        println!(
            "{} commands; {safe_during} safe ones during the stall; {} with torque after it \
             began; {counters:?}",
            heard.len(),
            torque_after.len()
        );
        assert!(
            torque_after.is_empty(),
            "torque from states that queued during the stall: {torque_after:?}"
        );
        assert!(safe_during >= 3, "the watchdog ran during the stall");
        assert!(
            counters.states > 20,
            "the queued states were taken: {counters:?}"
        );
    }

    /// The helper process of the ROS 2 congestion case: a participant whose reliable reader
    /// of the commands is then stopped with SIGSTOP by the test, so it acknowledges nothing
    /// more. Does nothing unless run by
    /// [`a_stopped_subscriber_does_not_stop_the_commands_over_ros2`].
    #[test]
    #[ignore = "run as a helper process by a_stopped_subscriber_does_not_stop_the_commands_over_ros2"]
    fn stalled_ros2_peer_helper() {
        let Ok(domain) = std::env::var("HOSTILE_ROS2_DOMAIN") else {
            return;
        };
        let a = args(domain.parse().unwrap());
        let context = a.context().unwrap();
        let mut node = a.node(&context, "", "stalled_peer").unwrap();
        let t = ros2::LoopTopics::new(&mut node, &a, &topics()).unwrap();
        let _heard: Subscription<Float64MultiArray> =
            node.create_subscription(&t.commands, None).unwrap();
        // Long enough for discovery and the reliable match on loopback.
        std::thread::sleep(Duration::from_millis(1500));
        println!("HOSTILE_PEER_READY");
        std::thread::sleep(Duration::from_secs(120));
    }

    /// Defect 3 over ROS 2: a peer whose reliable command reader stops (SIGSTOP) must not stop
    /// the commands or the safe output. The commands are reliable with keep-last 10, so the
    /// writer may resend to the stopped reader but never waits for it. Commands are timed by
    /// their DDS source stamps, read by a second, healthy peer throughout.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_stopped_subscriber_does_not_stop_the_commands_over_ros2() {
        const DOMAIN: u16 = 67;
        let node = Ros2PolicyTask::start(&args(DOMAIN), "", &shipped_policy(), config(100), None);
        let mut helper = start_helper(
            "ros2::stalled_ros2_peer_helper",
            &[("HOSTILE_ROS2_DOMAIN", DOMAIN.to_string())],
        )
        .await;
        let pid = helper.id();
        let peer = Peer::new(DOMAIN);
        peer.until_live().await;
        signal(pid, "-STOP");
        let mut heard: Vec<(i64, Vec<f64>)> = Vec::new();
        let take = |heard: &mut Vec<(i64, Vec<f64>)>| {
            while let Ok(Some((m, info))) = peer.heard.take() {
                let at = info.source_timestamp().map(|t| t.to_nanos()).unwrap();
                heard.push((at, m.data));
            }
        };
        let flood_start = now_nanos();
        let started = Instant::now();
        let mut sent = 0;
        while started.elapsed() < Duration::from_secs(4) {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer
                .states
                .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
            sent += 1;
            tokio::time::sleep(Duration::from_millis(2)).await;
            take(&mut heard);
        }
        let last_good = now_nanos();
        for _ in 0..50 {
            tokio::time::sleep(Duration::from_millis(10)).await;
            take(&mut heard);
        }
        signal(pid, "-CONT");
        let _ = helper.kill();
        let _ = helper.wait();
        let counters = node.stop().await;
        heard.retain(|(at, _)| *at > flood_start);
        heard.sort_by_key(|(at, _)| *at);
        let gaps: Vec<i64> = heard.windows(2).map(|w| w[1].0 - w[0].0).collect();
        let worst_ms = gaps.iter().max().copied().unwrap_or(i64::MAX) as f64 / 1e6;
        let answers = heard
            .iter()
            .filter(|(at, u)| *at < last_good && u.iter().any(|x| *x != 0.0))
            .count();
        let safe_after = heard
            .iter()
            .find(|(at, u)| *at > last_good && u.iter().all(|x| *x == 0.0))
            .map(|(at, _)| (at - last_good) as f64 / 1e6);
        println!(
            "{sent} states sent, {} commands heard ({answers} policy), worst gap {worst_ms:.1} \
             ms, first safe output {safe_after:?} ms after the last good state; {counters:?}",
            heard.len()
        );
        assert!(answers > 100, "policy commands kept flowing");
        assert!(worst_ms < 1000.0, "commands stopped for {worst_ms:.1} ms");
        let safe_after = safe_after.expect("a safe output after the flood");
        assert!(safe_after < 1000.0, "{safe_after} ms");
    }

    /// The test-honesty item: a policy file changed under a running node is swapped in over
    /// ROS 2 (the file watch; ROS 2 has no reload query), and the commands change.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_changed_policy_file_is_swapped_in_over_ros2() {
        let dir = temp_dir("ros2-reload");
        let file = dir.join("arm.safetensors");
        Policy::read(&shipped_policy())
            .unwrap()
            .write(&file)
            .unwrap();
        let node = start_policy(62, &file, Some(Duration::from_millis(50)));
        let peer = Peer::new(62);
        let before = peer.until_live().await;
        variant_policy().write(&file).unwrap();
        let mut after = None;
        for _ in 0..300 {
            let _ = peer.targets.publish(target([0.25, 0.0, -0.3]));
            let _ = peer
                .states
                .publish(joint_state(&ARM_JOINTS, &GOOD_Q, &[0.0; 4]));
            tokio::time::sleep(Duration::from_millis(10)).await;
            if let Some(u) = peer
                .drain()
                .into_iter()
                .rev()
                .find(|u| *u != before && u.iter().any(|x| *x != 0.0))
            {
                after = Some(u);
                break;
            }
        }
        let counters = node.stop().await;
        std::fs::remove_dir_all(&dir).ok();
        let after = after.expect("commands from the new policy");
        println!("before {before:?}, after {after:?}; counters {counters:?}");
        assert_eq!(counters.reloads, 1);
        assert_ne!(after, before);
    }
}

/// Defect 8: TLS links and authentication were compiled out (a `tls/` endpoint failed at start,
/// `transport.auth.usrpwd` was silently ignored and a client without credentials reloaded the
/// policy). The node is configured here exactly as `--zenoh-config FILE` configures it
/// ([`transport::ZenohArgs`]); certificates are made for each run by
/// `tests/certs/make-test-certs.sh` (openssl), nothing secret is committed.
mod secure {
    use super::*;
    use std::path::Path;
    use transport::ZenohArgs;

    /// A fresh set of test certificates (see the script for what each file is).
    fn certs(name: &str) -> PathBuf {
        let dir = temp_dir(name);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("certs/make-test-certs.sh");
        let out = std::process::Command::new("bash")
            .arg(&script)
            .arg(&dir)
            .output()
            .expect("bash runs the certificate script");
        assert!(
            out.status.success(),
            "{} failed (needs openssl): {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    }

    fn path(dir: &Path, file: &str) -> String {
        dir.join(file).to_str().unwrap().to_string()
    }

    /// The node's session from a zenoh config file, through the node's own option handling.
    async fn node_session(file: &Path) -> (Session, String) {
        let args = ZenohArgs {
            listen: vec![],
            connect: vec![],
            config: Some(file.to_path_buf()),
            mode: None,
            namespace: String::new(),
        };
        let config = args.config(&[], &[]).expect("the node takes the config");
        let line = ZenohArgs::describe(&config);
        (zenoh::open(config).await.expect("the node's session"), line)
    }

    /// A zenoh client of the node at `endpoint` with extra settings; an error when it cannot
    /// open a session with the node (a client gives up after its connect timeout).
    async fn client(endpoint: &str, extra: &[(&str, String)]) -> zenoh::Result<Session> {
        let mut c = zenoh::Config::default();
        let mut set = |k: &str, v: &str| c.insert_json5(k, v).unwrap();
        set("mode", "\"client\"");
        set("scouting/multicast/enabled", "false");
        set("connect/endpoints", &format!("[\"{endpoint}\"]"));
        set("connect/timeout_ms", "2000");
        set("connect/exit_on_failure", "true");
        for (k, v) in extra {
            set(k, v);
        }
        zenoh::open(c).await
    }

    fn json(v: &str) -> String {
        serde_json::to_string(v).unwrap()
    }

    /// A TLS link between the node and a client carries the loop; a client that does not trust
    /// the node's certificate authority, and a plain TCP client, get no session.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_tls_link_carries_the_loop_and_plain_or_untrusting_clients_get_nothing() {
        let dir = certs("tls");
        let port = free_port();
        let (_, k) = keys("tls");
        let file = dir.join("node.json5");
        std::fs::write(
            &file,
            serde_json::json!({
                "listen": { "endpoints": [format!("tls/127.0.0.1:{port}")] },
                "transport": { "link": { "tls": {
                    "listen_certificate": path(&dir, "server.pem"),
                    "listen_private_key": path(&dir, "server.key"),
                } } }
            })
            .to_string(),
        )
        .unwrap();
        let (session, line) = node_session(&file).await;
        println!("node: {line}");
        assert!(line.contains("encrypted (TLS)"), "{line}");
        let node = Node::start(
            &shipped_policy(),
            config(200),
            session,
            k.clone(),
            RunOptions::default(),
        )
        .await;
        let tls = format!("tls/127.0.0.1:{port}");
        let untrusting = client(
            &tls,
            &[(
                "transport/link/tls/root_ca_certificate",
                json(&path(&dir, "rogue-ca.pem")),
            )],
        )
        .await;
        println!(
            "client trusting another CA: {:?}",
            untrusting.as_ref().err()
        );
        assert!(
            untrusting.is_err(),
            "a session over an untrusted certificate"
        );
        let plain = client(&format!("tcp/127.0.0.1:{port}"), &[]).await;
        println!("plain TCP client: {:?}", plain.as_ref().err());
        assert!(plain.is_err(), "a plain TCP session to the TLS port");
        let good = client(
            &tls,
            &[(
                "transport/link/tls/root_ca_certificate",
                json(&path(&dir, "ca.pem")),
            )],
        )
        .await
        .expect("a TLS session for a client trusting the node's CA");
        let (_sub, log) = listen_commands(&good, &k.commands).await;
        let mut seq = 0;
        until_live(&good, &k, &log, &mut seq).await;
        let counters = node.stop().await;
        good.close().await.ok();
        println!("counters {counters:?}");
        assert!(counters.states >= 1 && counters.commands > counters.safe_commands);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// User/password authentication: a client without credentials, or with a wrong password,
    /// gets no session (so it cannot subscribe, publish states or ask for a reload); the right
    /// credentials run the loop and reload the policy.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn without_the_right_password_a_client_can_neither_listen_nor_command_nor_reload() {
        let dir = temp_dir("usrpwd");
        std::fs::write(dir.join("users.txt"), "sim_node:correct-horse\n").unwrap();
        let port = free_port();
        let (_, k) = keys("usrpwd");
        let file = dir.join("node.json5");
        std::fs::write(
            &file,
            serde_json::json!({
                "listen": { "endpoints": [format!("tcp/127.0.0.1:{port}")] },
                "transport": { "auth": { "usrpwd": {
                    "dictionary_file": path(&dir, "users.txt"),
                } } }
            })
            .to_string(),
        )
        .unwrap();
        let (session, line) = node_session(&file).await;
        println!("node: {line}");
        assert!(line.contains("authenticated by user/password"), "{line}");
        let node = Node::start(
            &shipped_policy(),
            config(200),
            session,
            k.clone(),
            RunOptions {
                watch: None,
                reload_query: true,
            },
        )
        .await;
        let tcp = format!("tcp/127.0.0.1:{port}");
        let creds = |user: &str, password: &str| {
            vec![
                ("transport/auth/usrpwd/user", json(user)),
                ("transport/auth/usrpwd/password", json(password)),
            ]
        };
        let anonymous = client(&tcp, &[]).await;
        println!("no credentials: {:?}", anonymous.as_ref().err());
        assert!(anonymous.is_err(), "a session without credentials");
        let wrong = client(&tcp, &creds("sim_node", "wrong")).await;
        println!("wrong password: {:?}", wrong.as_ref().err());
        assert!(wrong.is_err(), "a session with a wrong password");
        let stranger = client(&tcp, &creds("someone", "correct-horse")).await;
        assert!(stranger.is_err(), "a session for an unknown user");
        let good = client(&tcp, &creds("sim_node", "correct-horse"))
            .await
            .expect("a session with the right credentials");
        let (_sub, log) = listen_commands(&good, &k.commands).await;
        let mut seq = 0;
        until_live(&good, &k, &log, &mut seq).await;
        let answer = zenoh_front::request_reload(&good, &k.reload, Duration::from_secs(5))
            .await
            .expect("an authenticated reload request is answered");
        assert!(answer.contains("\"ok\":true"), "{answer}");
        let counters = node.stop().await;
        good.close().await.ok();
        println!("counters {counters:?}");
        assert_eq!(counters.reloads, 1);
        assert!(counters.commands > counters.safe_commands);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// States from a peer that is let in but must not drive the robot: with user/password
    /// authentication, zenoh's access control on the node keeps an authenticated `monitor`
    /// from putting states and targets (it still hears the commands), while `sim_node`'s
    /// states run the policy. The defence the README names against a peer that could copy the
    /// first publisher's origin.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn access_control_keeps_an_authenticated_monitor_off_the_states() {
        let dir = temp_dir("acl");
        std::fs::write(
            dir.join("users.txt"),
            "sim_node:correct-horse\nmonitor:battery-staple\n",
        )
        .unwrap();
        let port = free_port();
        let (_, k) = keys("acl");
        let file = dir.join("node.json5");
        std::fs::write(
            &file,
            serde_json::json!({
                "listen": { "endpoints": [format!("tcp/127.0.0.1:{port}")] },
                "transport": { "auth": { "usrpwd": {
                    "dictionary_file": path(&dir, "users.txt"),
                } } },
                "access_control": {
                    "enabled": true,
                    "default_permission": "allow",
                    "rules": [{
                        "id": "no-driving",
                        "messages": ["put"],
                        "flows": ["ingress"],
                        "permission": "deny",
                        "key_exprs": [k.joint_states.clone(), k.target.clone()],
                    }],
                    "subjects": [{ "id": "monitors", "usernames": ["monitor"] }],
                    "policies": [{ "rules": ["no-driving"], "subjects": ["monitors"] }],
                },
            })
            .to_string(),
        )
        .unwrap();
        let (session, _) = node_session(&file).await;
        let node = Node::start(
            &shipped_policy(),
            config(200),
            session,
            k.clone(),
            RunOptions::default(),
        )
        .await;
        let tcp = format!("tcp/127.0.0.1:{port}");
        let login = |user: &str, password: &str| {
            vec![
                ("transport/auth/usrpwd/user", json(user)),
                ("transport/auth/usrpwd/password", json(password)),
            ]
        };
        let monitor = client(&tcp, &login("monitor", "battery-staple"))
            .await
            .expect("the monitor is let in");
        let (_msub, monitor_heard) = listen_commands(&monitor, &k.commands).await;
        // The monitor's valid states and targets, for a second: none reaches the controller.
        let start = Instant::now();
        let mut seq = 0;
        while start.elapsed() < Duration::from_secs(1) {
            good(&monitor, &k, seq).await;
            seq += 1;
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let heard_then = monitor_heard.lock().unwrap().clone();
        let sim = client(&tcp, &login("sim_node", "correct-horse"))
            .await
            .expect("sim_node is let in");
        let (_sub, log) = listen_commands(&sim, &k.commands).await;
        until_live(&sim, &k, &log, &mut seq).await;
        let counters = node.stop().await;
        monitor.close().await.ok();
        sim.close().await.ok();
        println!(
            "{seq} states sent; the monitor heard {} commands while it published, counters \
             {counters:?}",
            heard_then.len()
        );
        assert!(!heard_then.is_empty(), "the monitor hears the commands");
        assert!(
            heard_then.iter().all(Heard::is_zero),
            "the monitor's states drove the policy"
        );
        assert!(
            monitor_heard.lock().unwrap().iter().any(|h| !h.is_zero()),
            "and it hears the policy once sim_node drives it"
        );
        assert!(counters.commands > counters.safe_commands);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Mutual TLS: the node takes only clients whose certificate its CA signed.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn mutual_tls_refuses_clients_without_a_certificate_from_the_nodes_ca() {
        let dir = certs("mtls");
        let port = free_port();
        let (_, k) = keys("mtls");
        let file = dir.join("node.json5");
        std::fs::write(
            &file,
            serde_json::json!({
                "listen": { "endpoints": [format!("tls/127.0.0.1:{port}")] },
                "transport": { "link": { "tls": {
                    "listen_certificate": path(&dir, "server.pem"),
                    "listen_private_key": path(&dir, "server.key"),
                    "root_ca_certificate": path(&dir, "ca.pem"),
                    "enable_mtls": true,
                } } }
            })
            .to_string(),
        )
        .unwrap();
        let (session, line) = node_session(&file).await;
        println!("node: {line}");
        assert!(line.contains("client certificate (mutual TLS)"), "{line}");
        let node = Node::start(
            &shipped_policy(),
            config(200),
            session,
            k.clone(),
            RunOptions::default(),
        )
        .await;
        let tls = format!("tls/127.0.0.1:{port}");
        let ca = (
            "transport/link/tls/root_ca_certificate",
            json(&path(&dir, "ca.pem")),
        );
        // A client presents its certificate only with enable_mtls set too.
        let with_cert = |name: &str| {
            vec![
                ca.clone(),
                ("transport/link/tls/enable_mtls", "true".to_string()),
                (
                    "transport/link/tls/connect_certificate",
                    json(&path(&dir, &format!("{name}.pem"))),
                ),
                (
                    "transport/link/tls/connect_private_key",
                    json(&path(&dir, &format!("{name}.key"))),
                ),
            ]
        };
        let none = client(&tls, std::slice::from_ref(&ca)).await;
        println!("no client certificate: {:?}", none.as_ref().err());
        assert!(none.is_err(), "a session without a client certificate");
        let rogue = client(&tls, &with_cert("rogue")).await;
        println!("certificate from another CA: {:?}", rogue.as_ref().err());
        assert!(rogue.is_err(), "a session with a rogue certificate");
        let good = client(&tls, &with_cert("client"))
            .await
            .expect("a session with a certificate from the node's CA");
        let (_sub, log) = listen_commands(&good, &k.commands).await;
        let mut seq = 0;
        until_live(&good, &k, &log, &mut seq).await;
        let counters = node.stop().await;
        good.close().await.ok();
        assert!(counters.commands > counters.safe_commands);
        std::fs::remove_dir_all(&dir).ok();
    }
}
