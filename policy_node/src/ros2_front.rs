//! The ROS 2 front end (ros2-client, pure-Rust DDS): the same controller core as over zenoh,
//! reading what ros2_control's joint_state_broadcaster publishes (`sensor_msgs/msg/JointState`
//! on `joint_states`, sensor-data QoS) and writing what a forward command controller takes
//! (`std_msgs/msg/Float64MultiArray` on `<controller>/commands`, reliable).
//!
//! One task takes states and targets (the select is biased so a target and a state that are
//! both waiting are taken target first); a state's age counts from when RustDDS received it
//! (its reception stamp), so states that queued while the task was stalled are stale, not fresh; the controller sits behind a mutex held only for an
//! update, and commands are published after it is released. The watchdog runs on a thread and
//! single-threaded runtime of its own ([`Dedicated`]), so neither a stream of states, nor a slow
//! message, nor a busy runtime can delay its timer; it wakes at the moment the last valid state
//! goes stale (the timeout, 1.5 periods by default, after it: not a polling tick later) and reads
//! the timeout and period from the controller at every wake (a swap changes them). While the
//! state is missing or stale it publishes the safe output once per control period. A policy command whose state went stale
//! before it could go out is dropped (counted as `late_dropped`), and an older command never
//! follows a newer one. DDS has no per-sample attachment, so commands carry no sequence: a
//! lockstep simulator pairs them by time (see `sim_node::ros2_front`). States are pinned to one
//! publisher (its DDS GID): another publisher's states are refused while the pinned one is
//! fresh and for `SOURCE_HANDOVER` (1 s) after. Reload: the policy file is watched as over
//! zenoh, read off the control path (no reload service: ROS 2 services would need a custom
//! interface package).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use transport::ros2::{self, Ros2Args};
use transport::ros2_client::{Gid, Node, Publisher, ReadError, Subscription};
use transport::BurstLog;

use msgs::wire::{Float64MultiArray, JointState, PointStamped, TargetMessage, TwistStamped};

use crate::controller::{Command, Controller, Counters};
use crate::output::{lock, SendGate};
use crate::reload::{swap, PolicyWatcher};
use crate::watchdog::{Dedicated, SafeSchedule};

pub use transport::ros2::TopicNames as Topics;

/// The topics of `policy_node` for `policy` with controller `controller`: `joint_states`,
/// `<controller>/commands`, and the target on the topic and message the policy file declares.
pub fn topics_for(controller: &str, policy: &msgs::policy::Policy) -> Topics {
    let input = &policy.meta().task_input;
    Topics::new(controller).with_target(&input.topic, input.message)
}

/// The target subscription, of the message the policy declares.
enum Targets {
    Point(Subscription<PointStamped>),
    Twist(Subscription<TwistStamped>),
}

/// A target as the controller takes it: the three numbers and the stamp (s).
type TargetItem = Result<([f64; 3], f64), ReadError>;

impl Targets {
    fn message(&self) -> TargetMessage {
        match self {
            Targets::Point(_) => TargetMessage::PointStamped,
            Targets::Twist(_) => TargetMessage::TwistStamped,
        }
    }

    /// The targets as they arrive, each message reduced to what the policy reads.
    fn stream(&self) -> std::pin::Pin<Box<dyn futures::Stream<Item = TargetItem> + Send + '_>> {
        match self {
            Targets::Point(s) => {
                Box::pin(s.async_stream().map(|r| r.map(|(m, _)| m.target_value())))
            }
            Targets::Twist(s) => {
                Box::pin(s.async_stream().map(|r| r.map(|(m, _)| m.target_value())))
            }
        }
    }
}

/// The node's DDS endpoints.
pub struct Endpoints {
    states: Subscription<JointState>,
    targets: Targets,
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
            targets: match topics.target_message {
                TargetMessage::PointStamped => Targets::Point(
                    node.create_subscription(&t.target, None)
                        .map_err(|e| err("target subscription", e))?,
                ),
                TargetMessage::TwistStamped => Targets::Twist(
                    node.create_subscription(&t.target, None)
                        .map_err(|e| err("target subscription", e))?,
                ),
            },
            commands: node
                .create_publisher(&t.commands, None)
                .map_err(|e| err("command publisher", e))?,
        })
    }
}

/// The command publisher: commands go out in the order they were computed (a newer one
/// already sent means an older one is dropped), a policy command only while its state is fresh.
struct Output {
    publisher: Publisher<Float64MultiArray>,
    /// Held (an async lock) while publishing, so that the order is kept.
    gate: tokio::sync::Mutex<SendGate>,
}

impl Output {
    async fn send(&self, command: &Command, fresh_until: Option<Instant>) -> anyhow::Result<()> {
        let mut gate = self.gate.lock().await;
        if !gate.admit(command, fresh_until, Instant::now()) {
            return Ok(());
        }
        self.publisher
            .async_publish(Controller::message(command))
            .await
            .map_err(|e| anyhow::anyhow!("publishing a command: {e:?}"))
    }
}

/// While the state is missing or stale, the safe output once per control period
/// ([`SafeSchedule`]).
async fn watchdog(shared: Arc<Mutex<Controller>>, output: Arc<Output>) -> anyhow::Result<()> {
    let mut schedule = SafeSchedule::new(&lock(&shared), Instant::now());
    let mut wake = Instant::now();
    loop {
        tokio::time::sleep_until(wake.into()).await;
        let out = {
            let mut sh = lock(&shared);
            let (command, next) = schedule.on_tick(&mut sh, Instant::now());
            wake = next;
            command
        };
        if let Some(command) = out {
            output.send(&command, None).await?;
        }
    }
}

/// Runs the controller over ROS 2 until `stop` completes, and returns its counters.
pub async fn run(
    controller: Controller,
    mut watcher: PolicyWatcher,
    endpoints: Endpoints,
    watch: Option<Duration>,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Counters> {
    let Endpoints {
        states,
        targets,
        commands,
    } = endpoints;
    // Values, not bytes, reach the controller: a subscription of another message than the
    // policy's would be read as if it were the policy's.
    let want = controller.task_input().message;
    anyhow::ensure!(
        targets.message() == want,
        "the target subscription carries {}, the policy takes its target as {want} \
         (endpoints made with `topics_for` the policy)",
        targets.message()
    );
    let shared = Arc::new(Mutex::new(controller));
    let output = Arc::new(Output {
        publisher: commands,
        gate: tokio::sync::Mutex::new(SendGate::default()),
    });
    let (s, o) = (shared.clone(), output.clone());
    let mut dog = Dedicated::spawn("policy-watchdog", move || watchdog(s, o))?;
    let mut states = std::pin::pin!(states.async_stream());
    let mut targets = targets.stream();
    let mut file_watch = tokio::time::interval(watch.unwrap_or(Duration::from_secs(3600)));
    file_watch.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(stop);
    let mut bad_states = BurstLog::new("bad joint state", Duration::from_secs(2));
    let mut bad_targets = BurstLog::new("bad target", Duration::from_secs(2));
    // The publisher the states are pinned to, and when it last sent a valid one.
    let mut source: Option<(Gid, Instant)> = None;
    let result: anyhow::Result<()> = loop {
        tokio::select! {
            biased;
            ended = &mut dog.ended => break match ended {
                Ok(Err(e)) => Err(e),
                Ok(Ok(())) => Err(anyhow::anyhow!("the watchdog stopped")),
                Err(_) => Err(anyhow::anyhow!("the watchdog's thread failed")),
            },
            item = targets.next() => match item {
                Some(Ok((p, stamp))) => {
                    let mut sh = lock(&shared);
                    if let Err(e) = sh.on_target_value(p, stamp, Instant::now()) {
                        bad_targets.bad(&e);
                    }
                }
                Some(Err(e)) => {
                    lock(&shared).refuse_undecodable_target();
                    bad_targets.bad(&read_error(&e));
                }
                None => break Err(anyhow::anyhow!("target subscription closed")),
            },
            item = states.next() => match item {
                Some(Ok((msg, info))) => {
                    let received = arrival(
                        info.received_timestamp().map(|t| t.to_nanos()),
                        Instant::now(),
                        wall_nanos(),
                    );
                    let gid = info.publisher_gid();
                    let out = {
                        let mut sh = lock(&shared);
                        let timeout = sh.timeout();
                        let pinned = source.is_some_and(|(g, at)| {
                            g != gid
                                && received.saturating_duration_since(at)
                                    <= timeout.max(crate::zenoh_front::SOURCE_HANDOVER)
                        });
                        let result = if pinned {
                            Err(sh.on_foreign_state(&msg))
                        } else {
                            sh.on_state(&msg, received, None)
                        };
                        match result {
                            Ok(()) => {
                                source = Some((gid, received));
                                let command = sh.command(Instant::now());
                                let fresh = command.safe.is_none().then(|| received + timeout);
                                Some((command, fresh))
                            }
                            Err(e) => {
                                bad_states.bad(&e);
                                None
                            }
                        }
                    };
                    if let Some((command, fresh)) = out {
                        if let Err(e) = output.send(&command, fresh).await {
                            break Err(e);
                        }
                    }
                }
                Some(Err(e)) => {
                    lock(&shared).refuse_undecodable_state();
                    bad_states.bad(&read_error(&e));
                }
                None => break Err(anyhow::anyhow!("joint state subscription closed")),
            },
            _ = file_watch.tick(), if watch.is_some() => {
                let read = match watcher.poll_off_thread().await {
                    Ok((w, read)) => {
                        watcher = w;
                        read
                    }
                    Err(e) => break Err(e),
                };
                if let Some(result) = read {
                    let outcome = swap(&mut lock(&shared), result);
                    match outcome {
                        Ok(()) => tracing::info!("policy file changed: reloaded {}", watcher.path().display()),
                        Err(e) => tracing::error!("policy file changed but was refused, the running policy continues: {e}"),
                    }
                }
            }
            _ = &mut stop => break Ok(()),
        }
    };
    drop(dog);
    result?;
    let mut counters = lock(&shared).counters().clone();
    counters.late_dropped += output.gate.lock().await.late();
    Ok(counters)
}

/// Nanoseconds since the Unix epoch (the clock of RustDDS's reception stamps).
fn wall_nanos() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// When a state arrived, on the monotonic clock: RustDDS stamps each sample with the wall clock
/// as its own event loop receives it, so a state that waited in the reader's queue while this
/// task was stalled is judged by its real age, not by when the task got to it (issue 18, defect
/// 6: after a stall, queued states up to 4.2 s old commanded torque as if fresh). `now` and
/// `wall` are the two clocks read together; a stamp from the future (the wall clock stepped) or
/// none counts as now, an older one as that much before now.
fn arrival(received: Option<i64>, now: Instant, wall: i64) -> Instant {
    match received {
        Some(t) if t < wall => {
            let age = Duration::from_nanos((wall - t) as u64);
            now.checked_sub(age).unwrap_or(now)
        }
        _ => now,
    }
}

fn read_error(e: &ReadError) -> String {
    format!("undecodable sample: {e:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_as_old_as_its_reception_stamp_says() {
        let now = Instant::now();
        let wall = 1_800_000_000_000_000_000;
        let ms = 1_000_000;
        assert_eq!(arrival(None, now, wall), now);
        assert_eq!(arrival(Some(wall), now, wall), now);
        assert_eq!(
            arrival(Some(wall - 4200 * ms), now, wall),
            now - Duration::from_millis(4200)
        );
        // A stamp from the future: now, not later.
        assert_eq!(arrival(Some(wall + 50 * ms), now, wall), now);
    }
}
