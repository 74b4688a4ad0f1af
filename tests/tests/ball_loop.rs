//! The shipped ball policy (`policies/ball.safetensors`) driving sim_node's rapier ball:
//!
//! - in-process against the trainer's own rollout of the same policy from the same trials (the
//!   trainer's rigid contact at 20 ms, rapier's at 1 ms): the ball reaches its goals alike;
//! - over zenoh in lockstep, the product end to end (`policy_node`'s zenoh front end, the goal a
//!   `PointStamped` on `target`): random goals, and a goal dragged around a circle on the
//!   ground; every command accepted.
//!
//! `cargo test --release -p tests --test ball_loop -- --nocapture` prints the reports.

use std::path::{Path, PathBuf};
use std::time::Duration;

use msgs::policy::Policy;
use sim_node::sim::{DragOverrides, Report, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{free_port, lockstep_config, run_sim_lockstep, start_policy};
use trainer::model::Model;

fn ball_policy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/ball.safetensors")
}

/// The ball's simulator at 50 Hz (the policy's period) with `segments`, goals every `interval`
/// seconds, a fixed goal or drag centre at `center`, starting in `pose`.
fn ball_sim(
    segments: Vec<(TargetKind, f64)>,
    interval: f64,
    center: [f64; 3],
    pose: &[f64],
) -> Simulator {
    let drag = DragOverrides {
        center: Some(center),
        interval,
        ..DragOverrides::default()
    };
    tests::sim_at_50hz(SimTask::ball(), pose, segments, drag)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    0.5 * (x[(n - 1) / 2] + x[n / 2])
}

/// The same policy from the same trials in rapier (sim_node's core) and in the trainer's model
/// (`trainer eval`'s rollout, 20 ms steps). The closed loop amplifies the simulators' small
/// differences (the same torques roll the ball alike to 12 mm over 2 s at those steps,
/// `ball_swimmer_fidelity`), so single paths may part; what must agree is how close the policy gets: the median final distance
/// after the 2 s horizon, against the initial one.
#[test]
fn rapier_rolls_the_policy_about_as_well_as_the_trainer() {
    let policy = Policy::read(&ball_policy()).expect("the shipped ball policy");
    let task = trainer::cli::task_named("ball").unwrap();
    let steps = task.horizon;
    let trials = task.sample_trials(7, 16);
    let (mut tr, mut ra, mut start) = (Vec::new(), Vec::new(), Vec::new());
    for trial in &trials {
        let states =
            trainer::closed_loop::rollout_states(&task, &policy, trial, steps + 1).unwrap();
        assert_eq!(
            states.len(),
            steps + 1,
            "the trainer's rollout stays finite"
        );
        let end = task.model.task_point(&states[steps].0);
        let e_trainer = distance(end, trial.target);

        let mut sim = ball_sim(
            vec![(TargetKind::Fixed, 10.0)],
            4.0,
            trial.target,
            &trial.q0,
        );
        let mut ev = policy.evaluator();
        for _ in 0..steps {
            let mut u = vec![0.0; 2];
            ev.control(
                &sim.positions(),
                &sim.velocities(),
                &sim.target_point(),
                &mut u,
            )
            .unwrap();
            ev.clamp(&mut u);
            sim.command_values(&u).unwrap();
            sim.advance();
        }
        let e_rapier = distance(sim.hand(), trial.target);
        let e_start = distance(task.model.task_point(&trial.q0), trial.target);
        println!(
            "goal {:.2} m away: final distance trainer {:.1} mm, rapier {:.1} mm",
            e_start,
            e_trainer * 1e3,
            e_rapier * 1e3
        );
        tr.push(e_trainer);
        ra.push(e_rapier);
        start.push(e_start);
    }
    let (tr, ra, start) = (median(tr), median(ra), median(start));
    println!(
        "median over {} trials: trainer {:.1} mm, rapier {:.1} mm, from {:.0} mm",
        trials.len(),
        tr * 1e3,
        ra * 1e3,
        start * 1e3
    );
    // Measured: trainer 6.4 mm, rapier 11.2 mm, from 782 mm. The Regression policy of the
    // same trajectories, 4.4 mm in the trainer, is 28.9 mm in rapier (decision 029): the gains
    // are what carries the policy across the two simulators.
    assert!(
        ra < 0.1 * start && tr < 0.1 * start,
        "trainer {tr}, rapier {ra}, start {start}"
    );
    assert!((ra - tr).abs() < 0.015, "trainer {tr} m, rapier {ra} m");
}

/// The ball at rest at the origin, random goals every `interval` seconds for `seconds`.
fn random_goals(seconds: f64, interval: f64) -> Simulator {
    let r = msgs::robots::BALL.radius;
    let pose = [0.0, 0.0, r, 0.0, 0.0];
    ball_sim(
        vec![(TargetKind::Jumps, seconds)],
        interval,
        [0.0, 0.0, r],
        &pose,
    )
}

/// Runs `sim` over zenoh in lockstep against policy_node for `seconds`, checks that every
/// command was accepted and every goal heard, and returns the report.
async fn over_zenoh(namespace: &str, sim: Simulator, seconds: f64) -> Report {
    let (keys, sim_keys) = tests::zenoh_keys_for(namespace, &ball_policy());
    assert_eq!(keys.target, format!("{namespace}/target"));
    let port = free_port();
    let node = start_policy(&ball_policy(), lockstep_config(), port, keys, None).await;
    let report = run_sim_lockstep(sim, port, sim_keys, seconds, Duration::from_secs(180))
        .await
        .expect("the closed loop runs to the end");
    let counters = node.stop().await;
    print!("policy over zenoh:\n{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    let steps = (seconds * 50.0) as u64;
    assert_eq!(report.steps, steps);
    assert_eq!(report.commands.accepted, steps, "{:?}", report.commands);
    assert_eq!(report.commands.rejected(), 0);
    assert_eq!(counters.bad_targets, 0, "{counters:?}");
    assert!(counters.targets >= steps, "{counters:?}");
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ball_reaches_random_goals_over_zenoh_in_lockstep() {
    let (seconds, interval) = (40.0, 4.0);
    let sim = random_goals(seconds, interval);
    let report = over_zenoh("roll", sim, seconds).await;
    let seg = &report.segments[0];
    let reached = seg.reach_times.iter().filter(|t| t.is_some()).count();
    let finals = seg.final_distances.clone();
    let mean_final = finals.iter().sum::<f64>() / finals.len() as f64;
    println!(
        "{} goals, {reached} reached within 5 cm; final distances {:.0?} mm (mean {:.1} mm)",
        finals.len(),
        finals.iter().map(|d| d * 1e3).collect::<Vec<_>>(),
        mean_final * 1e3
    );
    assert_eq!(finals.len(), 10);
    // Measured: 10 of 10 within 5 cm (in 0.72–1.98 s), final distances 1–26 mm, mean 7.3 mm.
    // Each goal lies up to 1.4 m from the last; with no control the ball would stay put.
    assert!(reached >= 9, "{reached} of 10 goals reached");
    assert!(median(finals) < 0.02, "median final distance");
}

/// A goal dragged around a circle of 0.3 m on the ground, one lap in 20 s (9 cm/s): the
/// policy, trained on still goals, follows it; the distance after the 2 s start-up is bounded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ball_follows_a_dragged_goal_over_zenoh() {
    let seconds = 30.0;
    let r = msgs::robots::BALL.radius;
    let pose = [0.0, 0.0, r, 0.0, 0.0];
    let drag = DragOverrides {
        center: Some([0.0, 0.0, r]),
        period: 20.0,
        ..DragOverrides::default()
    };
    let sim = tests::sim_at_50hz(
        SimTask::ball(),
        &pose,
        vec![(TargetKind::Circle, seconds)],
        drag,
    );
    let report = over_zenoh("drag", sim, seconds).await;
    let seg = &report.segments[0];
    println!(
        "dragged goal: mean distance {:.1} mm, worst {:.1} mm after start-up",
        seg.mean_distance * 1e3,
        seg.max_distance * 1e3
    );
    // Measured: mean 50 mm, worst 89 mm (the goal moves at 9 cm/s; the policy trails it).
    assert!(
        seg.mean_distance < 0.08 && seg.max_distance < 0.15,
        "{seg:?}"
    );
}

/// The same random goals over ROS 2 (each node its own DDS participant on loopback, domain 81):
/// sim_node publishes the goal as a `PointStamped` on `target`, as a robot's, but no `/tf`,
/// `robot_description` or markers (the ball has no URDF). Bounds, not the zenoh run's numbers:
/// lockstep over DDS pairs commands with states by write time (decision 008).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ball_reaches_random_goals_over_ros2() {
    let (seconds, interval) = (12.0, 4.0);
    let sim = random_goals(seconds, interval);
    let (over_ros2, counters) = tests::run_ros2_lockstep(81, &ball_policy(), sim, seconds).await;
    assert_eq!(
        Policy::read(&ball_policy())
            .unwrap()
            .meta()
            .task_input
            .topic,
        "target"
    );
    assert_eq!(over_ros2.commands.accepted, 600, "{:?}", over_ros2.commands);
    assert_eq!(counters.bad_targets, 0);
    assert!(counters.targets >= 600, "{counters:?}");
    let seg = &over_ros2.segments[0];
    let reached = seg.reach_times.iter().filter(|t| t.is_some()).count();
    assert_eq!(seg.final_distances.len(), 3);
    assert!(reached >= 2, "{reached} of 3 goals reached: {seg:?}");
}
