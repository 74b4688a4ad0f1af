//! The zenoh front end: `joint_states` and the target (`target`, or the topic and message the
//! policy file's `task_input` declares) in, `<controller>/commands` out, a watchdog
//! task, the policy file watched for changes, and (opt-in) a `policy_node/reload` queryable.
//!
//! States and targets are handled in zenoh's sample callbacks, in arrival order: the payload's
//! length is checked before it is copied, it is decoded outside the controller's lock, and the
//! lock is held only to update the controller and compute the command. Commands are published
//! after the lock is released, newest first: a command older than one already sent is dropped,
//! and so is a policy command whose state went stale before it could go out (counted as
//! `late_dropped`). The publisher drops rather than blocks under congestion, so a peer that
//! subscribes and stops reading cannot stall the controller or its watchdog.
//!
//! States are pinned to one publisher, the [`Origin`] their attachment carries after the
//! sequence (states without one count as one anonymous publisher): while the pinned publisher's
//! last valid state is fresh, another publisher's states are refused (counted as
//! `foreign_states`), whatever sequence numbers they carry, and for [`SOURCE_HANDOVER`] after
//! that (a stall of the pinned publisher brings the safe output, not another publisher's
//! states); after that the next valid state's publisher is pinned (a restarted simulator takes
//! over).
//!
//! The watchdog runs on a thread and runtime of its own ([`Dedicated`]: a stalled or busy
//! runtime of the node cannot delay it), wakes at the moment the last state goes stale (not a
//! polling tick later) and reads the timeout and period from the controller at every wake (a hot
//! swap changes them). While the state is missing or stale it publishes the
//! safe output once per control period, marked with the last state's sequence (or [`NO_STATE`]
//! before any), so a lockstep simulator never mistakes it for an answer. Its attachment
//! otherwise carries the answered state's sequence number (see the `transport` crate).
//!
//! Policy files are read and validated off the control path (a blocking task, outside the
//! lock); the lock is taken only for the swap itself.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use transport::zenoh::handlers::RingChannel;
use transport::zenoh::qos::CongestionControl;
use transport::zenoh::sample::Sample;
use transport::zenoh::{Session, Wait};
use transport::{BurstLog, Origin, Seq};

use msgs::policy::{Policy, PolicyError};
use msgs::wire::{self, JointState, TargetMessage};

use crate::controller::{Command, Controller, Counters, InputError, SafeReason};
use crate::output::{lock, SendGate};
use crate::reload::{swap, PolicyWatcher};
use crate::watchdog::{Dedicated, SafeSchedule};

/// The sequence attached to commands sent before any state arrived.
pub const NO_STATE: u64 = u64::MAX;

/// The largest joint-state payload read (a state with [`crate::controller::MAX_STATE_JOINTS`]
/// joints of long names fits); longer ones are refused by their length, before any copy.
pub const MAX_STATE_BYTES: usize = 256 * 1024;
/// The largest target payload read.
pub const MAX_TARGET_BYTES: usize = 4 * 1024;
/// How long the pinned publisher must have been silent (or its states invalid) before another
/// publisher's states are taken: at least this, at least the state timeout.
pub const SOURCE_HANDOVER: Duration = Duration::from_secs(1);
/// Reload requests are served at most this often; others are answered "rate limited".
pub const RELOAD_INTERVAL: Duration = Duration::from_secs(1);

/// The key expressions the node uses.
#[derive(Debug, Clone)]
pub struct Keys {
    pub joint_states: String,
    pub target: String,
    pub commands: String,
    pub reload: String,
}

impl Keys {
    /// The keys of `policy_node` for `policy` in `namespace` with controller `controller`:
    /// `joint_states`, the target on the topic the policy file declares (`target`, or
    /// `target_velocity` for a velocity target), `<controller>/commands` and the reload key.
    pub fn for_policy(
        namespace: &str,
        controller: &str,
        policy: &Policy,
    ) -> Result<Keys, msgs::topics::NameError> {
        let k = |t: &str| msgs::topics::key_expr(namespace, t);
        Ok(Keys {
            joint_states: k(msgs::topics::JOINT_STATES)?,
            target: k(&policy.meta().task_input.topic)?,
            commands: k(&msgs::topics::commands(controller))?,
            reload: k(msgs::topics::RELOAD)?,
        })
    }
}

/// Front-end settings.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// How often to look at the policy file; `None`: never.
    pub watch: Option<Duration>,
    /// Serve reload requests on the reload key (off by default: any peer that can reach the
    /// node could otherwise trigger reloads). Only a query on exactly that key is served.
    pub reload_query: bool,
}

/// The command publisher: newest command wins, stale policy commands are dropped
/// ([`SendGate`], held while publishing so that the order is kept).
struct Output {
    publisher: transport::zenoh::pubsub::Publisher<'static>,
    gate: Mutex<SendGate>,
    error: Mutex<Option<String>>,
}

impl Output {
    /// Publishes `command` unless a newer one already went out, or, for a policy command,
    /// unless `fresh_until` has passed.
    fn send(&self, command: &Command, fresh_until: Option<Instant>) {
        let mut gate = lock(&self.gate);
        if !gate.admit(command, fresh_until, Instant::now()) {
            return;
        }
        if let Err(e) = publish(&self.publisher, command) {
            *lock(&self.error) = Some(e.to_string());
        }
    }

    fn take_error(&self) -> Option<String> {
        lock(&self.error).take()
    }
}

/// Publishes a command from any thread (zenoh's synchronous put: no executor needed).
fn publish(
    publisher: &transport::zenoh::pubsub::Publisher<'static>,
    command: &Command,
) -> anyhow::Result<()> {
    let payload = wire::encode(&Controller::message(command))?;
    let seq = Seq(command.answers.unwrap_or(NO_STATE));
    publisher
        .put(payload)
        .attachment(seq.to_attachment())
        .wait()
        .map_err(|e| anyhow::anyhow!("publishing a command: {e}"))
}

/// What the sample callbacks and the tasks share.
struct Shared {
    controller: Controller,
    bad_states: BurstLog,
    bad_targets: BurstLog,
    was_safe: Option<SafeReason>,
    /// The publisher the states are pinned to (`None`: states without an origin), and when its
    /// last valid state arrived.
    source: Option<(Option<Origin>, Instant)>,
}

/// A state payload, checked by length and decoded, outside the lock.
fn decode_state(sample: &Sample) -> Result<JointState, InputError> {
    let payload = sample.payload();
    if payload.len() > MAX_STATE_BYTES {
        return Err(InputError::TooLarge(payload.len()));
    }
    wire::decode::<JointState>(&payload.to_bytes()).map_err(|error| InputError::Decode {
        what: "joint state",
        error,
    })
}

/// Handles one state sample: update and command under the lock, publish after it.
fn on_state_sample(shared: &Mutex<Shared>, output: &Output, sample: &Sample) {
    let received = Instant::now();
    let (seq, origin) = match Seq::read_attachment(sample.attachment()) {
        Some((seq, origin)) => (Some(seq.0), origin),
        None => (None, None),
    };
    let decoded = decode_state(sample);
    let out = {
        let mut sh = lock(shared);
        let sh = &mut *sh;
        let timeout = sh.controller.timeout();
        let foreign = sh.source.is_some_and(|(pinned, at)| {
            pinned != origin
                && received.saturating_duration_since(at) <= timeout.max(SOURCE_HANDOVER)
        });
        let result = match decoded {
            Ok(msg) if foreign => Err(sh.controller.on_foreign_state(&msg)),
            Ok(msg) => sh
                .controller
                .on_state(&msg, received, seq)
                .inspect(|()| sh.source = Some((origin, received))),
            Err(InputError::TooLarge(len)) => Err(sh.controller.refuse_oversized_state(len)),
            Err(e) => {
                sh.controller.refuse_undecodable_state();
                Err(e)
            }
        };
        match result {
            Ok(()) => {
                // Judged now, after any wait for the lock, not when the sample came in.
                let command = sh.controller.command(Instant::now());
                note_mode(&mut sh.was_safe, command.safe);
                let fresh_until = command.safe.is_none().then(|| received + timeout);
                Some((command, fresh_until))
            }
            Err(e) => {
                sh.bad_states.bad(&e);
                None
            }
        }
    };
    if let Some((command, fresh_until)) = out {
        output.send(&command, fresh_until);
    }
}

/// A target, decoded (outside the lock) as `message`, the running policy's: the node's life
/// long, since a reload that changes it is refused.
fn on_target_sample(shared: &Mutex<Shared>, message: TargetMessage, sample: &Sample) {
    let payload = sample.payload();
    let decoded = (payload.len() <= MAX_TARGET_BYTES).then(|| message.decode(&payload.to_bytes()));
    let mut sh = lock(shared);
    let sh = &mut *sh;
    let result = match decoded {
        Some(Ok((p, stamp))) => sh.controller.on_target_value(p, stamp, Instant::now()),
        Some(Err(error)) => {
            sh.controller.refuse_undecodable_target();
            Err(InputError::Decode {
                what: "target",
                error,
            })
        }
        None => {
            sh.controller.refuse_undecodable_target();
            Err(InputError::TooLarge(payload.len()))
        }
    };
    if let Err(e) = result {
        sh.bad_targets.bad(&e);
    }
}

/// The watchdog: while the state is missing or stale, the safe output once per control period
/// ([`SafeSchedule`]: timeout and period read at every wake, so a swap updates them).
async fn watchdog(shared: Arc<Mutex<Shared>>, output: Arc<Output>) -> anyhow::Result<()> {
    let mut schedule = SafeSchedule::new(&lock(&shared).controller, Instant::now());
    let mut wake = Instant::now();
    loop {
        tokio::time::sleep_until(wake.into()).await;
        if let Some(e) = output.take_error() {
            anyhow::bail!("publishing a command: {e}");
        }
        let out = {
            let mut sh = lock(&shared);
            let sh = &mut *sh;
            let (command, next) = schedule.on_tick(&mut sh.controller, Instant::now());
            wake = next;
            if let Some(c) = &command {
                note_mode(&mut sh.was_safe, c.safe);
            }
            command
        };
        if let Some(command) = out {
            output.send(&command, None);
        }
    }
}

/// Runs the controller until `stop` completes, and returns its counters.
pub async fn run(
    controller: Controller,
    mut watcher: PolicyWatcher,
    session: &Session,
    keys: &Keys,
    options: &RunOptions,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Counters> {
    let publisher = session
        .declare_publisher(keys.commands.clone())
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .await
        .map_err(|e| anyhow::anyhow!("declaring publisher on {}: {e}", keys.commands))?;
    let output = Arc::new(Output {
        publisher,
        gate: Mutex::new(SendGate::default()),
        error: Mutex::new(None),
    });
    let shared = Arc::new(Mutex::new(Shared {
        controller,
        bad_states: BurstLog::new("bad joint state", Duration::from_secs(2)),
        bad_targets: BurstLog::new("bad target", Duration::from_secs(2)),
        was_safe: Some(SafeReason::NoState),
        source: None,
    }));

    let (s, o) = (shared.clone(), output.clone());
    let _states = session
        .declare_subscriber(keys.joint_states.clone())
        .callback(move |sample: Sample| on_state_sample(&s, &o, &sample))
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.joint_states))?;
    let s = shared.clone();
    let message = lock(&shared).controller.task_input().message;
    let _targets = session
        .declare_subscriber(keys.target.clone())
        .callback(move |sample: Sample| on_target_sample(&s, message, &sample))
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.target))?;
    let reloads = if options.reload_query {
        Some(
            session
                .declare_queryable(keys.reload.clone())
                .with(RingChannel::new(4))
                .await
                .map_err(|e| anyhow::anyhow!("declaring queryable {}: {e}", keys.reload))?,
        )
    } else {
        None
    };

    let (s, o) = (shared.clone(), output.clone());
    let mut dog = Dedicated::spawn("policy-watchdog", move || watchdog(s, o))?;
    let mut watch = tokio::time::interval(options.watch.unwrap_or(Duration::from_secs(3600)));
    watch.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(stop);
    let mut last_reload: Option<Instant> = None;
    let mut foreign_queries = BurstLog::new("reload query on another key", Duration::from_secs(10));
    let mut reload_log = BurstLog::new("reload request", Duration::from_secs(10));

    let result = loop {
        let next_query = async {
            match &reloads {
                Some(q) => q.recv_async().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            ended = &mut dog.ended => {
                break match ended {
                    Ok(Err(e)) => Err(e),
                    Ok(Ok(())) => Err(anyhow::anyhow!("the watchdog stopped")),
                    Err(_) => Err(anyhow::anyhow!("the watchdog's thread failed")),
                };
            }
            _ = watch.tick(), if options.watch.is_some() => {
                let (w, read) = watcher.poll_off_thread().await?;
                watcher = w;
                if let Some(read) = read {
                    match swap(&mut lock(&shared).controller, read) {
                        Ok(()) => tracing::info!("policy file changed: reloaded {}", watcher.path().display()),
                        Err(e) => tracing::error!(
                            "policy file changed but was refused, the running policy continues: {e}"
                        ),
                    }
                }
            }
            query = next_query => {
                let query = match query {
                    Ok(q) => q,
                    Err(e) => break Err(anyhow::anyhow!("reload queryable closed: {e}")),
                };
                if query.key_expr().as_str() != keys.reload {
                    // A wildcard (`**`, `policy_node/*`) is not a request to reload.
                    foreign_queries.bad(&query.key_expr());
                    continue;
                }
                let now = Instant::now();
                let reply = if last_reload.is_some_and(|t| now.duration_since(t) < RELOAD_INTERVAL) {
                    reload_log.bad(&"rate limited");
                    serde_json::json!({"ok": false, "error": format!(
                        "rate limited: at most one reload every {RELOAD_INTERVAL:?}")})
                } else {
                    last_reload = Some(now);
                    watcher.mark_loaded();
                    let path = watcher.path().to_path_buf();
                    let read = tokio::task::spawn_blocking(move || Policy::read(&path))
                        .await
                        .unwrap_or_else(|e| Err(PolicyError::Invalid(format!("reading failed: {e}"))));
                    // The reply names the file, not where it lives.
                    let name = watcher
                        .path()
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    let full = watcher.path().display().to_string();
                    match swap(&mut lock(&shared).controller, read) {
                        Ok(()) => {
                            tracing::info!("policy reloaded from {} (requested)", watcher.path().display());
                            serde_json::json!({"ok": true, "policy": name})
                        }
                        Err(e) => {
                            tracing::error!(
                                "policy {} refused (requested), the running policy continues: {e}",
                                watcher.path().display()
                            );
                            serde_json::json!({"ok": false, "error": e.replace(&full, &name)})
                        }
                    }
                };
                if let Err(e) = query.reply(query.key_expr().clone(), reply.to_string()).await {
                    tracing::warn!("could not answer a reload request: {e}");
                }
            }
            _ = &mut stop => break Ok(()),
        }
    };
    drop(dog);
    result?;
    let mut counters = lock(&shared).controller.counters().clone();
    counters.late_dropped += lock(&output.gate).late();
    Ok(counters)
}

fn note_mode(was: &mut Option<SafeReason>, now: Option<SafeReason>) {
    if *was != now {
        match now {
            Some(reason) => tracing::warn!("commanding the safe output: {reason:?}"),
            None => tracing::info!("running the policy"),
        }
        *was = now;
    }
}

/// Asks a running policy_node to reload its policy file; returns its JSON answer.
pub async fn request_reload(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> anyhow::Result<String> {
    let replies = session
        .get(key)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("reload request on {key}: {e}"))?;
    let reply = tokio::time::timeout(timeout, replies.recv_async())
        .await
        .context("no answer to the reload request")?
        .map_err(|_| anyhow::anyhow!("no policy_node answered on {key}"))?;
    let sample = reply
        .into_result()
        .map_err(|e| anyhow::anyhow!("reload failed: {:?}", e.payload().try_to_string()))?;
    Ok(sample.payload().try_to_string()?.into_owned())
}
