//! `policy_node --robot-compensates-gravity` (`ControllerConfig::robot_compensates_gravity`):
//! a robot whose torque interface adds the holding torque itself (a Franka's does) gets the
//! shipped Panda policy's commands without it. The difference from the default commands is
//! checked against the holding torque of the trainer's recursive Newton–Euler inverse dynamics,
//! `ID(q, 0, 0)` (itself checked against Pinocchio in `trainer/tests/pinocchio.rs`), not the
//! policy file's own gravity model. A policy without a gravity model is refused, at start and on
//! reload, because the robot would add its learned holding torque a second time.

use std::path::Path;
use std::time::Instant;

use msgs::policy::Policy;
use msgs::wire::{Header, JointState, Time};
use policy_node::controller::{Controller, ControllerConfig};
use trainer::model::Model;
use trainer::task::Task;

fn state(names: &[String], q: &[f64]) -> JointState {
    JointState {
        header: Header {
            stamp: Time::default(),
            frame_id: String::new(),
        },
        name: names.to_vec(),
        position: q.to_vec(),
        velocity: vec![0.0; q.len()],
        effort: vec![],
    }
}

/// The command of a fresh controller for one state and target.
fn command(policy: &Policy, config: &ControllerConfig, q: &[f64], target: [f64; 3]) -> Vec<f64> {
    let mut c = Controller::new(policy.clone(), config.clone()).unwrap();
    let now = Instant::now();
    c.on_target(target).unwrap();
    c.on_state(&state(&policy.meta().joint_names, q), now, None)
        .unwrap();
    let cmd = c.command(now);
    assert_eq!(cmd.safe, None);
    cmd.data
}

fn shipped_panda() -> (Policy, Task) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let policy = Policy::read(Path::new(&format!("{root}/policies/panda.safetensors"))).unwrap();
    assert!(
        policy.meta().gravity_compensation.is_some(),
        "the shipped Panda policy compensates gravity"
    );
    let spec = msgs::task_file::TaskSpec::shipped("panda")
        .unwrap()
        .unwrap();
    (policy, Task::from_spec(&spec).unwrap())
}

#[test]
fn a_robot_that_compensates_gravity_gets_the_commands_without_the_holding_torque() {
    let (policy, task) = shipped_panda();
    let model_names = task.model.joint_names().to_vec();
    assert_eq!(policy.meta().joint_names, model_names);
    let limits = policy.meta().control_limits.clone();
    let plain = ControllerConfig::default();
    let compensating = ControllerConfig {
        robot_compensates_gravity: true,
        ..ControllerConfig::default()
    };
    let (mut compared, mut largest) = (0, 0.0f64);
    for trial in task.sample_trials(3, 40) {
        let with = command(&policy, &plain, &trial.q0, trial.target);
        let without = command(&policy, &compensating, &trial.q0, trial.target);
        // A clamped command says nothing about the difference.
        let inside = |u: &[f64]| u.iter().zip(&limits).all(|(u, l)| u.abs() < 0.99 * l);
        if !(inside(&with) && inside(&without)) {
            continue;
        }
        let zero = vec![0.0; model_names.len()];
        let mut g = vec![0.0; model_names.len()];
        task.model.inverse_dynamics(&trial.q0, &zero, &zero, &mut g);
        for (k, name) in policy.meta().command_names.iter().enumerate() {
            let i = model_names.iter().position(|n| n == name).unwrap();
            let diff = with[k] - without[k];
            assert!(
                (diff - g[i]).abs() < 1e-9 * (1.0 + g[i].abs()),
                "{name}: commands differ by {diff}, the holding torque is {}",
                g[i]
            );
            largest = largest.max(g[i].abs());
        }
        compared += 1;
    }
    println!("{compared} of 40 states compared; largest holding torque {largest:.1} N·m");
    assert!(compared >= 30, "only {compared} of 40 states unclamped");
    assert!(largest > 10.0, "a real holding torque: {largest} N·m");
}

#[test]
fn a_policy_without_a_gravity_model_is_refused_on_a_robot_that_compensates_gravity() {
    let (panda, _) = shipped_panda();
    let mut meta = panda.meta().clone();
    meta.gravity_compensation = None;
    let learned =
        Policy::new(meta, panda.layers().to_vec(), panda.normalization().clone()).unwrap();
    let compensating = ControllerConfig {
        robot_compensates_gravity: true,
        ..ControllerConfig::default()
    };
    let e = Controller::new(learned.clone(), compensating.clone())
        .err()
        .expect("refused at start");
    assert!(
        e.to_string().contains("no gravity_compensation model"),
        "{e}"
    );
    // Without the flag the same policy runs (the robot is assumed to add nothing).
    Controller::new(learned.clone(), ControllerConfig::default()).unwrap();
    // On reload: refused, the running policy kept.
    let mut c = Controller::new(panda.clone(), compensating).unwrap();
    let e = c.swap_policy(learned).unwrap_err();
    assert!(
        e.to_string().contains("no gravity_compensation model"),
        "{e}"
    );
    assert_eq!(c.counters().refused_reloads, 1);
    assert!(c.policy().meta().gravity_compensation.is_some());
}
