//! The shipped real-robot policies (`policies/ur5.safetensors`, `policies/panda.safetensors`, both
//! with gravity compensation in the file) end to end over zenoh on loopback, in lockstep: `sim_node` sets its robot up from the policy
//! file alone (`SimTask::for_policy`, as `sim_node --policy FILE` does: the compiled-in task file
//! with the policy's hash, its locked joints), `policy_node`'s front end runs the policy, and the
//! hand reaches four random jumps (2.5 s apart) within 5 cm.
//!
//! `cargo test -p tests --test closed_loop_robots -- --nocapture` prints the reports.

use std::time::Duration;

use sim_node::sim::{DragOverrides, SimConfig, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{free_port, keys, lockstep_config, run_sim_lockstep, start_policy};

/// Seconds allowed to come within 5 cm of each jump, and the worst final distance (m) at the
/// end of each 2.5 s jump, set from the measurements printed by this test (see the README's
/// robot table).
struct Bounds {
    reach_time: f64,
    final_distance: f64,
}

/// UR5, measured (debug and release alike: lockstep is deterministic): jumps reached in 0.42,
/// 0.36, 0.38, 0.52 s; final distances 2.0, 3.0, 1.4, 10.2 mm. Bounds about twice those (kept
/// from the policy before gravity compensation, which measured 0.34–0.52 s and 3.2–13.2 mm).
const UR5: Bounds = Bounds {
    reach_time: 1.0,
    final_distance: 0.03,
};

/// Panda, measured: jumps reached in 0.36, 0.50, 0.54, 0.58 s; final distances 8.7, 5.4, 9.2,
/// 11.5 mm. Bounds about twice those.
const PANDA: Bounds = Bounds {
    reach_time: 1.2,
    final_distance: 0.03,
};

async fn reaches_jumps(name: &str, bounds: Bounds) {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../policies/{name}.safetensors"));
    let policy = msgs::policy::Policy::read(&file).expect("the shipped policy loads");
    let task = SimTask::for_policy(policy.meta()).expect("the robot from the policy file");
    assert_eq!(task.name, name);
    let config = SimConfig {
        rate: 1.0 / policy.meta().period,
        ..SimConfig::default()
    };
    let sim = Simulator::new(
        task,
        config,
        vec![(TargetKind::Jumps, 10.0)],
        DragOverrides {
            interval: 2.5,
            ..DragOverrides::default()
        },
    )
    .expect("simulator");
    let port = free_port();
    let (sim_keys, policy_keys) = keys(name);
    let node = start_policy(&file, lockstep_config(), port, policy_keys, None).await;
    let report = run_sim_lockstep(sim, port, sim_keys, 10.0, Duration::from_secs(120))
        .await
        .expect("the closed loop runs to the end");
    let counters = node.stop().await;
    print!("{}", report.to_text());
    let jumps = &report.segments[0];
    println!(
        "{name}: jumps reached in {:?} s, final distances {:?} m, worst from {} s on {:?} m",
        jumps.reach_times,
        jumps.final_distances,
        sim_node::sim::SETTLED_AFTER,
        jumps.settled_max_distances
    );
    assert_eq!(jumps.reach_times.len(), 4);
    for (k, t) in jumps.reach_times.iter().enumerate() {
        let t = t.unwrap_or_else(|| panic!("{name}: jump {k} was not reached within 5 cm"));
        assert!(t <= bounds.reach_time, "{name}: jump {k} took {t:.2} s");
    }
    for (k, d) in jumps.final_distances.iter().enumerate() {
        assert!(
            *d <= bounds.final_distance,
            "{name}: jump {k} ended {d:.4} m from its target"
        );
    }
    assert_eq!(report.commands.rejected(), 0);
    assert_eq!(counters.bad_states, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ur5_reaches_jumps_in_lockstep() {
    reaches_jumps("ur5", UR5).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn panda_reaches_jumps_in_lockstep() {
    reaches_jumps("panda", PANDA).await;
}
