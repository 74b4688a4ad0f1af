//! The robustness table of the README (paper IV-C): the shipped arm policy, unaware of any model
//! error, against the simulated arm with its elbow made stiff (a spring toward the initial
//! angle, `sim_node --joint-stiffness elbow_flexion=K`) or its masses scaled
//! (`--mass-scale`). Each row is a lockstep run over zenoh on loopback (policy_node's and
//! sim_node's zenoh front ends in this process) through the same random jumps; it prints reach
//! success (within the reach radius before the next jump) and the mean hand–target distance at
//! the end of each jump.
//!
//!   cargo run --release -p tests --bin robustness -- [--seconds S]
//!
//! Run it inside `unshare -n` with loopback up, like the tests.

use std::time::Duration;

use sim_node::sim::{DragOverrides, ModelError, SimConfig, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{free_port, keys, lockstep_config, run_sim_lockstep, shipped_policy, start_policy};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = match args.iter().position(|a| a == "--seconds") {
        Some(i) => args.get(i + 1).and_then(|s| s.parse().ok()).unwrap_or(40.0),
        None => 40.0,
    };
    let mut rows: Vec<(String, ModelError)> = Vec::new();
    for k in [0.0, 10.0, 20.0, 45.0, 90.0, 180.0, 450.0] {
        rows.push((
            format!("elbow stiffness {k} N·m/rad"),
            ModelError {
                stiffness: vec![("elbow_flexion".into(), k)],
                ..ModelError::default()
            },
        ));
    }
    for s in [0.8, 1.2] {
        rows.push((
            format!("mass × {s}"),
            ModelError {
                mass_scale: s,
                ..ModelError::default()
            },
        ));
    }
    println!("| model error | jumps reached within 5 cm | mean final distance (m) | worst final distance (m) | mean time to reach (s) |");
    println!("|---|---|---|---|---|");
    for (i, (label, error)) in rows.into_iter().enumerate() {
        let port = free_port();
        let (sim_keys, policy_keys) = keys(&format!("robust{i}"));
        let policy = start_policy(
            &shipped_policy(),
            lockstep_config(),
            port,
            policy_keys,
            None,
        )
        .await;
        let config = SimConfig {
            model_error: error,
            ..SimConfig::default()
        };
        let sim = Simulator::new(
            SimTask::arm(),
            config,
            vec![(TargetKind::Jumps, seconds)],
            DragOverrides::default(),
        )?;
        let report =
            run_sim_lockstep(sim, port, sim_keys, seconds, Duration::from_secs(1200)).await?;
        policy.stop().await;
        let seg = &report.segments[0];
        let n = seg.reach_times.len();
        let reached: Vec<f64> = seg.reach_times.iter().flatten().copied().collect();
        let finals = &seg.final_distances;
        let mean = finals.iter().sum::<f64>() / finals.len().max(1) as f64;
        let worst = finals.iter().copied().fold(0.0, f64::max);
        let t = reached.iter().sum::<f64>() / reached.len().max(1) as f64;
        println!(
            "| {label} | {}/{n} | {mean:.3} | {worst:.3} | {} |",
            reached.len(),
            if reached.is_empty() {
                "–".to_string()
            } else {
                format!("{t:.2}")
            }
        );
    }
    Ok(())
}
