//! The trajectory optimizer against an independent implementation of the same problem:
//! CasADi + IPOPT with its exact Hessian (`tests/python/casadi_trajopt.py`, which rebuilds the
//! arm from the model's parameters with its own Newton–Euler pass). Both start from the same
//! cold guess; the optimal costs must agree. Needs `python3 -m pip install casadi`; without it
//! the test says it was skipped, unless `CI` is set, when it fails.

use std::process::Command;

/// The JSON lines `trainer bench --part trajopt --json` prints for one seed.
fn bench(seed: u64, extra: &[&str]) -> Vec<serde_json::Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "bench", "--part", "trajopt", "--json", "--reps", "1", "--sweep", "0",
        ])
        .args(["--seed", &seed.to_string()])
        .args(extra)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("trainer runs");
    assert!(
        out.status.success(),
        "trainer bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8 output")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l:?}: {e}")))
        .collect()
}

/// The peer's line of a bench run, or `None` (after saying so) where casadi is missing outside
/// CI.
fn peer_line(lines: &[serde_json::Value], test: &str) -> Option<serde_json::Value> {
    let peer = lines
        .iter()
        .find(|v| v.get("peer").is_some())
        .expect("the bench prints a peer line");
    if let Some(why) = peer.get("skipped") {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install casadi (python3 -m pip install casadi): {why}"
        );
        println!("SKIPPED {test}: {why}");
        return None;
    }
    Some(peer.clone())
}

/// A target that moves during the trial: the peer places it itself from the problem's
/// `target_velocity` (`target + (t+1)·h·v` against `p(q_{t+1})`), and both reach one optimum.
#[test]
fn ipopt_reaches_the_same_optimum_for_a_moving_target() {
    let lines = bench(1, &["--task", "arm", "--target-velocity", "0.0,0.06,-0.04"]);
    let Some(peer) = peer_line(&lines, "ipopt_reaches_the_same_optimum_for_a_moving_target") else {
        return;
    };
    assert_eq!(peer["status"].as_str(), Some("Solve_Succeeded"), "{peer}");
    let ours = peer["our_cost"].as_f64().expect("our cost");
    let theirs = peer["cost"].as_f64().expect("IPOPT's cost");
    let rel = (ours - theirs).abs() / ours.abs();
    println!("moving target: ours {ours:.12e}, IPOPT {theirs:.12e}, relative {rel:.1e}");
    assert!(rel < 1e-8, "ours {ours}, IPOPT {theirs}");
    // The still problem of the same trial costs something else: the motion reached both.
    let still = bench(
        1,
        &["--task", "arm", "--target-velocity", "0,0,0", "--no-peer"],
    );
    let still_cost = still[0]["cost"].as_f64().expect("cost");
    assert!(
        (still_cost - ours).abs() > 1e-3 * ours,
        "{still_cost} vs {ours}"
    );
}

#[test]
fn ipopt_reaches_the_same_arm_optimum() {
    for seed in [0, 3] {
        let lines = bench(seed, &[]);
        let Some(peer) = peer_line(&lines, "ipopt_reaches_the_same_arm_optimum") else {
            return;
        };
        assert_eq!(
            peer["status"].as_str(),
            Some("Solve_Succeeded"),
            "seed {seed}: {peer}"
        );
        let ours = peer["our_cost"].as_f64().expect("our cost");
        let theirs = peer["cost"].as_f64().expect("IPOPT's cost");
        let rel = (ours - theirs).abs() / ours.abs();
        println!("seed {seed}: ours {ours:.12e}, IPOPT {theirs:.12e}, relative {rel:.1e}");
        // Both solve to their own tolerances; 1e-8 relative leaves room for IPOPT's stopping
        // rule and still tells two different problems (or a local optimum) apart.
        assert!(rel < 1e-8, "seed {seed}: ours {ours}, IPOPT {theirs}");
        // Every task's line is there too, each with a converged cold solve.
        for task in ["arm", "nlink2", "nlink5", "nlink10"] {
            let line = lines
                .iter()
                .find(|v| v["task"] == task && v.get("peer").is_none())
                .unwrap_or_else(|| panic!("no line for {task}"));
            assert!(
                line["cold_iterations"].as_u64().is_some_and(|n| n > 0),
                "{line}"
            );
        }
    }
}
