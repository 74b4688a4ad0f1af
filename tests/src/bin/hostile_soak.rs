//! Soak of policy_node's zenoh front end at 1 kHz with a misbehaving peer beside a good one
//! (issue 18). Prints figures, asserts nothing (machines are noisy).
//!
//! `cargo run --release -p tests --bin hostile_soak -- [--seconds 60]` (600 for the full soak;
//! run it inside `unshare -n` with loopback up, like the tests).
//!
//! - The good peer publishes the target and a state with sequence k every millisecond, on a
//!   thread sleeping to absolute deadlines, and records when the command answering k arrives.
//! - The good peer's states carry its origin (its session's zenoh id) after the sequence, as
//!   sim_node's do.
//! - The bad peer, on its own session, sends at 200 Hz a rotation of empty states, states
//!   lacking a joint, NaN states, undecodable bytes, valid-looking states with an old sequence,
//!   with a sequence far ahead of the good peer's and with its own origin (a second publisher
//!   trying to interleave or to lock the first out), a 1 MiB state of 43k names once a second,
//!   and wildcard queries on the reload key.
//! - `--no-bad-peer`: the same without the bad peer, the baseline on the same machine.
//! - Printed: states sent, commands answered on time (< 1 ms, the next state), late, missing;
//!   answer latency p50/p99/max; any policy command answering a bad state (must be 0); RSS of
//!   this process (node and both peers) every `--every` seconds; the node's counters.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use msgs::wire::{self, JointState};
use tests::{free_port, joint_state, keys, session, shipped_policy, start_policy, target};
use transport::zenoh::Wait;
use transport::{Origin, Seq};

#[derive(Parser)]
struct Cli {
    /// Length of the soak.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Seconds between RSS samples.
    #[arg(long, default_value_t = 10.0)]
    every: f64,
    /// Without the bad peer: the baseline on the same machine.
    #[arg(long)]
    no_bad_peer: bool,
}

fn rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

const Q: [f64; 4] = [0.6, 0.5, 0.0, 1.0];
/// The good peer's sequence numbers start here; the bad peer's are below it or at [`AHEAD`] and
/// beyond.
const GOOD_START: u64 = 1_000_000;
const AHEAD: u64 = 1 << 62;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let cli = Cli::parse();
    let port = free_port();
    let (_, k) = keys("soak");
    let config = policy_node::controller::ControllerConfig::default();
    let node = start_policy(&shipped_policy(), config, port, k.clone(), None).await;
    let good = session(None, Some(port)).await;
    let bad = session(None, Some(port)).await;
    let steps = (cli.seconds * 1000.0) as usize;
    let epoch = Instant::now();
    // Arrival of the command answering state i (ns since epoch; 0: none).
    let arrivals: Arc<Vec<AtomicU64>> = Arc::new((0..steps).map(|_| AtomicU64::new(0)).collect());
    let sent: Arc<Vec<AtomicU64>> = Arc::new((0..steps).map(|_| AtomicU64::new(0)).collect());
    let bad_answers = Arc::new(AtomicU64::new(0));
    // Bad answers count while the good peer's states are live (before its first one, or once
    // it stops, a valid state from anyone is rightly taken).
    let live = Arc::new(AtomicBool::new(false));
    let (a, b, l) = (arrivals.clone(), bad_answers.clone(), live.clone());
    let _sub = good
        .declare_subscriber(k.commands.clone())
        .callback(move |s| {
            let Some(seq) = Seq::from_attachment(s.attachment()) else {
                return;
            };
            if seq.0 == u64::MAX {
                return; // a safe output before any state
            }
            if seq.0 < GOOD_START || seq.0 >= AHEAD {
                if l.load(Ordering::Relaxed) {
                    b.fetch_add(1, Ordering::Relaxed);
                }
                return;
            }
            let i = (seq.0 - GOOD_START) as usize;
            if let Some(slot) = a.get(i) {
                let t = epoch.elapsed().as_nanos() as u64;
                let _ = slot.compare_exchange(0, t.max(1), Ordering::Relaxed, Ordering::Relaxed);
            }
        })
        .await
        .unwrap();
    // Let the sessions connect.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let stop = Arc::new(AtomicBool::new(false));
    let bad_thread = {
        let (bad, k, stop, live) = (bad.clone(), k.clone(), stop.clone(), live.clone());
        let no_bad_peer = cli.no_bad_peer;
        std::thread::spawn(move || {
            while !live.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
            }
            if no_bad_peer {
                return 0;
            }
            let names: Vec<String> = (0..43_000).map(|i| format!("j{i}")).collect();
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            let z = vec![0.0; refs.len()];
            let huge = wire::encode(&joint_state(&refs, &z, &z)).unwrap();
            let payloads = [
                wire::encode(&JointState::default()).unwrap(),
                wire::encode(&joint_state(&tests::ARM_JOINTS[..3], &[0.0; 3], &[0.0; 3])).unwrap(),
                wire::encode(&joint_state(
                    &tests::ARM_JOINTS,
                    &[f64::NAN, 0.0, 0.0, 0.0],
                    &[0.0; 4],
                ))
                .unwrap(),
                vec![0xff; 37],
                wire::encode(&joint_state(&tests::ARM_JOINTS, &[0.0; 4], &[0.0; 4])).unwrap(),
                wire::encode(&joint_state(&tests::ARM_JOINTS, &[0.0; 4], &[0.0; 4])).unwrap(),
            ];
            let bad_origin = Origin::of(&bad);
            let mut i = 0u64;
            let mut sent = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let p = &payloads[(i % payloads.len() as u64) as usize];
                // The last payload, valid, goes out numbered far ahead with the bad peer's own
                // origin; the others with an old sequence and no origin.
                let attachment = if (i % payloads.len() as u64) as usize == payloads.len() - 1 {
                    Seq(AHEAD + i).to_attachment_from(bad_origin)
                } else {
                    Seq(i % 1000).to_attachment()
                };
                let _ = bad
                    .put(&k.joint_states, p.clone())
                    .attachment(attachment)
                    .wait();
                if i.is_multiple_of(200) {
                    let _ = bad.put(&k.joint_states, huge.clone()).wait();
                    let _ = bad.get("soak/**").timeout(Duration::from_millis(10)).wait();
                }
                i += 1;
                sent += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            sent
        })
    };
    let good_thread = {
        let (good, k, sent, live) = (good.clone(), k.clone(), sent.clone(), live.clone());
        std::thread::spawn(move || {
            let origin = Origin::of(&good);
            let target = wire::encode(&target([0.25, 0.0, -0.3])).unwrap();
            let state = wire::encode(&joint_state(&tests::ARM_JOINTS, &Q, &[0.0; 4])).unwrap();
            let start = Instant::now();
            for i in 0..steps {
                let due = start + Duration::from_micros(1000 * i as u64);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
                let _ = good.put(&k.target, target.clone()).wait();
                sent[i].store(epoch.elapsed().as_nanos() as u64, Ordering::Relaxed);
                let _ = good
                    .put(&k.joint_states, state.clone())
                    .attachment(Seq(GOOD_START + i as u64).to_attachment_from(origin))
                    .wait();
                if i == 100 {
                    live.store(true, Ordering::Relaxed);
                }
            }
            live.store(false, Ordering::Relaxed);
        })
    };
    let t0 = Instant::now();
    println!("t_s rss_mib");
    println!("{:.0} {:.1}", 0.0, rss_mib());
    let mut rss = vec![rss_mib()];
    while !good_thread.is_finished() {
        tokio::time::sleep(Duration::from_millis(100)).await;
        if t0.elapsed().as_secs_f64() >= rss.len() as f64 * cli.every {
            let r = rss_mib();
            println!("{:.0} {r:.1}", t0.elapsed().as_secs_f64());
            rss.push(r);
        }
    }
    good_thread.join().unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    stop.store(true, Ordering::Relaxed);
    let bad_sent = bad_thread.join().unwrap();
    let counters = node.stop().await;

    let (mut on_time, mut late, mut missing) = (0, 0, 0);
    let mut lat = Vec::with_capacity(steps);
    for i in 0..steps {
        let (s, a) = (
            sent[i].load(Ordering::Relaxed),
            arrivals[i].load(Ordering::Relaxed),
        );
        if a == 0 {
            missing += 1;
            continue;
        }
        let l = (a.saturating_sub(s)) as f64 / 1e6;
        lat.push(l);
        if l < 1.0 {
            on_time += 1;
        } else {
            late += 1;
        }
    }
    lat.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{} s at 1 kHz: {steps} states, {on_time} answered within 1 ms, {late} late, {missing} missing",
        cli.seconds
    );
    println!(
        "answer latency ms: p50 {:.3}, p99 {:.3}, max {:.3}",
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "bad peer: {bad_sent} bad states sent; commands answering a bad state: {}",
        bad_answers.load(Ordering::Relaxed)
    );
    println!(
        "RSS MiB: start {:.1}, end {:.1}, max {:.1}",
        rss[0],
        rss_mib(),
        rss.iter().copied().fold(f64::NAN, f64::max)
    );
    println!(
        "node counters: {}",
        serde_json::to_string(&counters).unwrap()
    );
}
