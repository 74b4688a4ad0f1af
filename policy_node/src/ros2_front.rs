//! The ROS 2 front end (ros2-client, pure-Rust DDS): the same controller core as over zenoh,
//! reading what ros2_control's joint_state_broadcaster publishes (`sensor_msgs/msg/JointState`
//! on `joint_states`, sensor-data QoS) and writing what a forward command controller takes
//! (`std_msgs/msg/Float64MultiArray` on `<controller>/commands`, reliable).
//!
//! One task owns the controller; the select is biased so a target and a state that are both
//! waiting are taken target first. DDS has no per-sample attachment, so commands carry no
//! sequence: a lockstep simulator pairs them by time (see `sim_node::ros2_front`). The watchdog
//! publishes the safe output once per control period while the state is missing or stale.
//! Reload: the policy file is watched as over zenoh (no reload service: ROS 2 services would
//! need a custom interface package).

use std::time::{Duration, Instant};

use futures::StreamExt;
use transport::ros2::{self, Ros2Args};
use transport::ros2_client::{Node, Publisher, ReadError, Subscription};
use transport::BurstLog;

use msgs::wire::{Float64MultiArray, JointState, PointStamped};

use crate::controller::{Controller, Counters};
use crate::reload::PolicyWatcher;

pub use transport::ros2::TopicNames as Topics;

/// The node's DDS endpoints.
pub struct Endpoints {
    states: Subscription<JointState>,
    targets: Subscription<PointStamped>,
    commands: Publisher<Float64MultiArray>,
}

impl Endpoints {
    /// Creates the topics, the two subscriptions and the command publisher on `node`.
    pub fn new(node: &mut Node, args: &Ros2Args, topics: &Topics) -> anyhow::Result<Endpoints> {
        let t = ros2::LoopTopics::new(node, args, topics)?;
        let err = ros2::create_error;
        Ok(Endpoints {
            states: node
                .create_subscription(&t.joint_states, None)
                .map_err(|e| err("joint state subscription", e))?,
            targets: node
                .create_subscription(&t.target, None)
                .map_err(|e| err("target subscription", e))?,
            commands: node
                .create_publisher(&t.commands, None)
                .map_err(|e| err("command publisher", e))?,
        })
    }
}

async fn publish(
    p: &Publisher<Float64MultiArray>,
    c: &crate::controller::Command,
) -> anyhow::Result<()> {
    p.async_publish(Controller::message(c))
        .await
        .map_err(|e| anyhow::anyhow!("publishing a command: {e:?}"))
}

/// Runs the controller over ROS 2 until `stop` completes, and returns its counters.
pub async fn run(
    mut controller: Controller,
    mut watcher: PolicyWatcher,
    endpoints: Endpoints,
    watch: Option<Duration>,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Counters> {
    let period = Duration::from_secs_f64(controller.policy().meta().period);
    let timeout = controller.timeout();
    let mut states = std::pin::pin!(endpoints.states.async_stream());
    let mut targets = std::pin::pin!(endpoints.targets.async_stream());
    let mut watchdog = tokio::time::interval((timeout / 4).max(Duration::from_millis(1)));
    watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut file_watch = tokio::time::interval(watch.unwrap_or(Duration::from_secs(3600)));
    file_watch.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(stop);
    let mut bad_states = BurstLog::new("bad joint state", Duration::from_secs(2));
    let mut bad_targets = BurstLog::new("bad target", Duration::from_secs(2));
    let mut last_safe: Option<Instant> = None;
    let started = Instant::now();
    loop {
        tokio::select! {
            biased;
            item = targets.next() => match item {
                Some(Ok((msg, _))) => {
                    if let Err(e) = controller.on_target(msg.point.to_array()) {
                        bad_targets.bad(&e);
                    }
                }
                Some(Err(e)) => {
                    controller.refuse_undecodable_target();
                    bad_targets.bad(&read_error(&e));
                }
                None => anyhow::bail!("target subscription closed"),
            },
            item = states.next() => match item {
                Some(Ok((msg, _))) => {
                    let now = Instant::now();
                    match controller.on_state(&msg, now, None) {
                        Ok(()) => publish(&endpoints.commands, &controller.command(now)).await?,
                        Err(e) => { bad_states.bad(&e); }
                    }
                }
                Some(Err(e)) => {
                    controller.refuse_undecodable_state();
                    bad_states.bad(&read_error(&e));
                }
                None => anyhow::bail!("joint state subscription closed"),
            },
            _ = watchdog.tick() => {
                let now = Instant::now();
                if controller.check(now).is_some() {
                    let due = last_safe.is_none_or(|t| now.duration_since(t) >= period);
                    if due && now.duration_since(started) >= timeout {
                        publish(&endpoints.commands, &controller.command(now)).await?;
                        last_safe = Some(now);
                    }
                } else {
                    last_safe = None;
                }
            }
            _ = file_watch.tick(), if watch.is_some() => {
                if let Some(result) = watcher.poll() {
                    let outcome = match result {
                        Ok(p) => controller.swap_policy(p).map_err(|e| e.to_string()),
                        Err(e) => {
                            controller.refuse_reload();
                            Err(e.to_string())
                        }
                    };
                    match outcome {
                        Ok(()) => tracing::info!("policy file changed: reloaded {}", watcher.path().display()),
                        Err(e) => tracing::error!("policy file changed but was refused, the running policy continues: {e}"),
                    }
                }
            }
            _ = &mut stop => break,
        }
    }
    Ok(controller.counters().clone())
}

fn read_error(e: &ReadError) -> String {
    format!("undecodable sample: {e:?}")
}
