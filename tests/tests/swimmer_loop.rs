//! The shipped swimmer policy (`policies/swimmer.safetensors`) driving sim_node's rapier swimmer:
//!
//! - in-process against the trainer's own rollout of the same policy from the same trial: the
//!   two simulators (rapier at 1 ms, the trainer's semi-implicit 20 ms step) swim alike;
//! - over zenoh in lockstep, the product end to end (`policy_node`'s zenoh front end, the target
//!   velocity a `TwistStamped` on `target_velocity`): the swimmer holds the velocities it is
//!   given far better than with no control, strokes, and every command is accepted.
//!
//! `cargo test --release -p tests --test swimmer_loop -- --nocapture` prints the reports.

use std::path::{Path, PathBuf};
use std::time::Duration;

use msgs::policy::Policy;
use sim_node::sim::{DragOverrides, Report, SimTask, Simulator};
use sim_node::targets::TargetKind;
use tests::{free_port, lockstep_config, run_sim_lockstep, start_policy};
use trainer::model::Model;

fn swimmer_policy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/swimmer.safetensors")
}

/// The swimmer's simulator at 50 Hz (the policy's period) with `segments`, jumps every
/// `interval` seconds, a fixed target at `center`, starting in `pose`.
fn swimmer_sim(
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
    tests::sim_at_50hz(SimTask::swimmer(), pose, segments, drag)
}

/// Runs `sim` for `steps` control periods with the commands of `control(q, v, target)`.
fn drive(
    sim: &mut Simulator,
    steps: usize,
    mut control: impl FnMut(&[f64], &[f64], [f64; 3]) -> Vec<f64>,
) {
    for _ in 0..steps {
        let u = control(&sim.positions(), &sim.velocities(), sim.target_point());
        sim.command_values(&u)
            .expect("a finite command of two values");
        sim.advance();
    }
}

/// The forward-velocity error `|v̄ − target|` of the centre of mass over the last `window`
/// control periods of `com` (its positions at each period).
fn final_error(com: &[[f64; 3]], window: usize, h: f64, target: f64) -> f64 {
    let (a, b) = (com[com.len() - 1 - window], com[com.len() - 1]);
    ((b[0] - a[0]) / (window as f64 * h) - target).abs()
}

/// The same policy from the same trials, in rapier (sim_node's core, 1 ms steps) and in the
/// trainer's model (its 20 ms evaluation step): the closed loop amplifies the two simulators'
/// small differences (the same torques give the same motion to 5e-3, `ball_swimmer_fidelity`),
/// so their paths part within the 2 s horizon, by up to 0.3 m. What must agree is how well the
/// policy swims: its velocity error at the end of the horizon, over the trials, against no
/// control's.
#[test]
fn rapier_swims_the_policy_about_as_well_as_the_trainer() {
    let policy = Policy::read(&swimmer_policy()).expect("the shipped swimmer policy");
    let task = trainer::cli::task_named("swimmer").unwrap();
    let steps = task.horizon;
    // The last 0.5 s: a whole stroke or two.
    let window = 25;
    let trials = task.sample_trials(7, 12);
    let (mut trainer_err, mut rapier_err, mut still_err) = (0.0, 0.0, 0.0);
    for trial in &trials {
        let speed = trial.target[0];
        let trial = trainer::task::Trial {
            target: [speed, 0.0, 0.0],
            ..trial.clone()
        };
        let states =
            trainer::closed_loop::rollout_states(&task, &policy, &trial, steps + 1).unwrap();
        assert_eq!(
            states.len(),
            steps + 1,
            "the trainer's rollout stays finite"
        );
        let com: Vec<[f64; 3]> = states
            .iter()
            .map(|(q, _)| task.model.task_point(q))
            .collect();
        let e_trainer = final_error(&com, window, task.h, speed);

        let run = |with_policy: bool| -> f64 {
            let mut sim = swimmer_sim(
                vec![(TargetKind::Fixed, 10.0)],
                5.0,
                trial.target,
                &trial.q0,
            );
            let mut ev = policy.evaluator();
            let mut com = vec![sim.hand()];
            for _ in 0..steps {
                drive(&mut sim, 1, |q, v, t| {
                    let mut u = vec![0.0; 2];
                    if with_policy {
                        ev.control(q, v, &t, &mut u).unwrap();
                        ev.clamp(&mut u);
                    }
                    u
                });
                com.push(sim.hand());
            }
            final_error(&com, window, task.h, speed)
        };
        let (e_rapier, e_still) = (run(true), run(false));
        println!(
            "target {speed:.3} m/s, heading {:+.2} rad: final velocity error trainer {:.3}, \
             rapier {:.3}, rapier with no control {:.3} m/s",
            trial.q0[2], e_trainer, e_rapier, e_still
        );
        trainer_err += e_trainer / trials.len() as f64;
        rapier_err += e_rapier / trials.len() as f64;
        still_err += e_still / trials.len() as f64;
    }
    println!(
        "mean over {} trials: trainer {trainer_err:.3}, rapier {rapier_err:.3}, rapier with no \
         control {still_err:.3} m/s",
        trials.len()
    );
    assert!(
        rapier_err < 0.5 * still_err && (rapier_err - trainer_err).abs() < 0.05,
        "trainer {trainer_err}, rapier {rapier_err}, no control {still_err}"
    );
}

/// The mean velocity error after start-up in a `report`'s only segment.
fn settled_error(report: &Report) -> f64 {
    let seg = &report.segments[0];
    let xs: Vec<f64> = seg
        .settled_mean_distances
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    assert!(!xs.is_empty(), "no judged target velocity: {seg:?}");
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_swimmer_holds_target_velocities_over_zenoh_in_lockstep() {
    let (seconds, interval) = (30.0, 5.0);
    let segments = || vec![(TargetKind::Jumps, seconds)];
    let pose = [0.0; 5];
    let center = [0.1, 0.0, 0.0];

    // No control, in-process: the current pushes the swimmer back.
    let mut still = swimmer_sim(segments(), interval, center, &pose);
    drive(&mut still, (seconds * 50.0) as usize, |_, _, _| {
        vec![0.0; 2]
    });
    let still = still.report();
    print!("no control:\n{}", still.to_text());

    let (keys, sim_keys) = tests::zenoh_keys_for("swim", &swimmer_policy());
    assert_eq!(keys.target, "swim/target_velocity");
    let port = free_port();
    let node = start_policy(&swimmer_policy(), lockstep_config(), port, keys, None).await;
    let sim = swimmer_sim(segments(), interval, center, &pose);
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
    assert_eq!(report.tracked, sim_node::sim::VELOCITY_TRACKED);

    let (policy_error, still_error) = (settled_error(&report), settled_error(&still));
    let mean_velocity = |r: &Report| r.segments[0].mean_velocity_error.unwrap();
    println!(
        "mean velocity's error from the mean target after start-up: policy {:.3} m/s, no control \
         {:.3} m/s",
        mean_velocity(&report),
        mean_velocity(&still)
    );
    // Measured: 0.100 against 0.967 (0.113 before the drag penalty). The swimmer holds its place against the current far
    // better than it makes the target speed (docs/tasks.md, "Swimmer").
    assert!(mean_velocity(&report) < 0.3 * mean_velocity(&still));
    println!(
        "velocity error after start-up, mean over the target velocities: policy {:.3} m/s, no \
         control {:.3} m/s",
        policy_error, still_error
    );
    // Measured (policies/swimmer.safetensors, jumps of seed 1): policy 0.115, no control 0.945
    // (it drifts back with the current at about 1 m/s).
    assert!(
        policy_error < 0.5 * still_error && policy_error < 0.2,
        "policy {policy_error} m/s against no control {still_error} m/s"
    );
    let strokes = report
        .strokes
        .as_ref()
        .expect("the swimmer's stroke report");
    let still_strokes = still.strokes.as_ref().unwrap();
    assert_eq!(still_strokes.count, 0, "a swimmer at rest does not stroke");
    let period = strokes.median_period.expect("at least two strokes");
    // About 28 s after start-up: 27 strokes, median period 0.93 s (51 at 0.46 s before the
    // drag penalty).
    assert!(
        strokes.count >= 20 && (0.1..2.0).contains(&period),
        "{strokes:?}"
    );
}

/// A client sets the swimmer's target velocity: a `TwistStamped` on `target_velocity`, heard by
/// both the simulator (which measures against it) and policy_node (which swims to it). The
/// client answers each state with the velocity for its stamp, 0 m/s for the first 3 s, then
/// 0.12 m/s, so what it sends does not depend on timing (whether policy_node has it before the
/// same state may; the bounds allow for that).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_sets_the_swimmers_target_velocity() {
    use msgs::wire::{JointState, TargetMessage};
    let (keys, sim_keys) = tests::zenoh_keys_for("swimset", &swimmer_policy());
    let port = free_port();
    let node = start_policy(
        &swimmer_policy(),
        lockstep_config(),
        port,
        keys.clone(),
        None,
    )
    .await;
    let client = tests::session(None, Some(port)).await;
    let (c, key) = (client.clone(), keys.target.clone());
    let _setter = client
        .declare_subscriber(&keys.joint_states)
        .callback(move |sample| {
            let Ok(js) = msgs::wire::decode::<JointState>(&sample.payload().to_bytes()) else {
                return;
            };
            let v = if js.header.stamp.as_secs() < 3.0 {
                0.0
            } else {
                0.12
            };
            let twist = TargetMessage::TwistStamped
                .encode(js.header.clone(), [v, 0.0, 0.0])
                .unwrap();
            use transport::zenoh::Wait;
            let _ = c.put(&key, twist).wait();
        })
        .await
        .unwrap();
    let sim = swimmer_sim(vec![(TargetKind::Topic, 10.0)], 5.0, [0.0; 3], &[0.0; 5]);
    let report = run_sim_lockstep(sim, port, sim_keys, 10.0, Duration::from_secs(120))
        .await
        .unwrap();
    let counters = node.stop().await;
    client.close().await.ok();
    print!("{}", report.to_text());
    println!("policy_node counters: {counters:?}");
    assert_eq!(
        report.final_target,
        [0.12, 0.0, 0.0],
        "the client's velocity reached the simulator"
    );
    assert_eq!(counters.bad_targets, 0);
    assert!(counters.targets > 0);
    assert_eq!(report.commands.accepted, 500);
    // It swims forward against the current instead of drifting back at about 1 m/s.
    let v = report.segments[0].mean_velocity_error.unwrap();
    assert!(v < 0.3, "mean velocity {v} m/s from the client's targets");
}

/// The same loop over ROS 2 (each node its own DDS participant on loopback, domain 80): sim_node
/// publishes the target velocity as a `TwistStamped` on `target_velocity`, policy_node reads it
/// there. Bounds, not the zenoh run's state hash:
/// lockstep over DDS pairs commands with states by write time and is not bit-reproducible
/// with a changing target (decision 008).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_swimmer_holds_target_velocities_over_ros2() {
    let seconds = 10.0;
    let segments = || vec![(TargetKind::Jumps, seconds)];
    let (pose, center) = ([0.0; 5], [0.1, 0.0, 0.0]);

    let sim = swimmer_sim(segments(), 5.0, center, &pose);
    let (over_ros2, counters) = tests::run_ros2_lockstep(80, &swimmer_policy(), sim, seconds).await;
    assert_eq!(
        msgs::policy::Policy::read(&swimmer_policy())
            .unwrap()
            .meta()
            .task_input
            .topic,
        "target_velocity"
    );
    assert_eq!(over_ros2.commands.accepted, 500, "{:?}", over_ros2.commands);
    assert_eq!(counters.bad_targets, 0);
    assert!(counters.targets >= 500, "{counters:?}");

    // Measured: 0.099 m/s, as over zenoh; no control drifts back at about 1 m/s.
    let v = over_ros2.segments[0].mean_velocity_error.unwrap();
    assert!(v < 0.3, "mean velocity {v} m/s from the targets");
    assert!(over_ros2.strokes.as_ref().unwrap().count >= 5);
}
