//! The zenoh front end: `joint_states` and `target` in, `<controller>/commands` out, a watchdog
//! timer, the policy file watched for changes, and a `policy_node/reload` queryable.
//!
//! States and targets are handled in zenoh's sample callbacks, in arrival order; a task runs the
//! watchdog, the file watch and reload requests. Both take the controller's lock for a whole
//! update, so a policy swap always falls between two control updates. A command is computed and
//! published as soon as a valid state arrives; its attachment carries the state's sequence number
//! (see the `transport` crate). While the state is missing or stale, the
//! watchdog publishes the safe output once per control period, marked with the last state's
//! sequence (or [`NO_STATE`] before any), so a lockstep simulator never mistakes it for an answer.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use transport::zenoh::qos::CongestionControl;
use transport::zenoh::sample::Sample;
use transport::zenoh::{Session, Wait};
use transport::{BurstLog, Seq};

use msgs::wire;

use crate::controller::{Command, Controller, Counters, SafeReason};
use crate::reload::PolicyWatcher;

/// The sequence attached to commands sent before any state arrived.
pub const NO_STATE: u64 = u64::MAX;

/// The key expressions the node uses.
#[derive(Debug, Clone)]
pub struct Keys {
    pub joint_states: String,
    pub target: String,
    pub commands: String,
    pub reload: String,
}

/// Front-end settings.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// How often to look at the policy file; `None`: never (reload on request only).
    pub watch: Option<Duration>,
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

fn reload(
    controller: &mut Controller,
    watcher: &mut PolicyWatcher,
    why: &str,
) -> Result<(), String> {
    let result = swap(controller, watcher.load());
    match &result {
        Ok(()) => tracing::info!("policy reloaded from {} ({why})", watcher.path().display()),
        Err(e) => tracing::error!(
            "policy {} refused ({why}), the running policy continues: {e}",
            watcher.path().display()
        ),
    }
    result
}

/// What the sample callbacks and the task share.
struct Shared {
    controller: Controller,
    bad_states: BurstLog,
    bad_targets: BurstLog,
    was_safe: Option<SafeReason>,
    /// A publication that failed inside a callback (reported by the task).
    publish_error: Option<String>,
}

fn lock(shared: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    // A panic while holding the lock cannot leave the controller half-updated in a way that
    // matters more than stopping the robot would: keep serving.
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Runs the controller until `stop` completes, and returns its counters.
///
/// States and targets are handled in zenoh's sample callbacks, in arrival order (so a target
/// published before a state is always taken first) and without a hop through a channel to a
/// task: the command goes out from the thread that received the state. The controller sits
/// behind a mutex shared with the task that runs the watchdog, the file watch and reload
/// requests, so a policy swap still falls between two control updates.
pub async fn run(
    controller: Controller,
    mut watcher: PolicyWatcher,
    session: &Session,
    keys: &Keys,
    options: &RunOptions,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Counters> {
    let commands = Arc::new(
        session
            .declare_publisher(keys.commands.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("declaring publisher on {}: {e}", keys.commands))?,
    );
    let period = Duration::from_secs_f64(controller.policy().meta().period);
    let timeout = controller.timeout();
    let shared = Arc::new(Mutex::new(Shared {
        controller,
        bad_states: BurstLog::new("bad joint state", Duration::from_secs(2)),
        bad_targets: BurstLog::new("bad target", Duration::from_secs(2)),
        was_safe: Some(SafeReason::NoState),
        publish_error: None,
    }));

    let (s, p) = (shared.clone(), commands.clone());
    let _states = session
        .declare_subscriber(keys.joint_states.clone())
        .callback(move |sample: Sample| {
            let now = Instant::now();
            let seq = Seq::from_attachment(sample.attachment()).map(|s| s.0);
            let mut sh = lock(&s);
            let sh = &mut *sh;
            match sh
                .controller
                .on_state_bytes(&sample.payload().to_bytes(), now, seq)
            {
                Ok(()) => {
                    let command = sh.controller.command(now);
                    note_mode(&mut sh.was_safe, command.safe);
                    if let Err(e) = publish(&p, &command) {
                        sh.publish_error = Some(e.to_string());
                    }
                }
                Err(e) => {
                    sh.bad_states.bad(&e);
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.joint_states))?;
    let s = shared.clone();
    let _targets = session
        .declare_subscriber(keys.target.clone())
        .callback(move |sample: Sample| {
            let mut sh = lock(&s);
            let sh = &mut *sh;
            if let Err(e) = sh.controller.on_target_bytes(&sample.payload().to_bytes()) {
                sh.bad_targets.bad(&e);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.target))?;
    let reloads = session
        .declare_queryable(keys.reload.clone())
        .await
        .map_err(|e| anyhow::anyhow!("declaring queryable {}: {e}", keys.reload))?;

    let mut watchdog = tokio::time::interval((timeout / 4).max(Duration::from_millis(1)));
    watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut watch = tokio::time::interval(options.watch.unwrap_or(Duration::from_secs(3600)));
    watch.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(stop);
    let mut last_safe_publish: Option<Instant> = None;
    let started = Instant::now();

    loop {
        tokio::select! {
            _ = watchdog.tick() => {
                let now = Instant::now();
                let mut sh = lock(&shared);
                let sh = &mut *sh;
                if let Some(e) = sh.publish_error.take() {
                    anyhow::bail!("publishing a command: {e}");
                }
                if sh.controller.check(now).is_some() {
                    // Once per control period while unable to run; the first one at once.
                    let due = last_safe_publish.is_none_or(|t| now.duration_since(t) >= period);
                    // Give a starting system one timeout to deliver its first state.
                    let starting = now.duration_since(started) < timeout;
                    if due && !starting {
                        let command = sh.controller.command(now);
                        note_mode(&mut sh.was_safe, command.safe);
                        publish(&commands, &command)?;
                        last_safe_publish = Some(now);
                    }
                } else {
                    last_safe_publish = None;
                }
            }
            _ = watch.tick(), if options.watch.is_some() => {
                if let Some(result) = watcher.poll() {
                    match swap(&mut lock(&shared).controller, result) {
                        Ok(()) => tracing::info!("policy file changed: reloaded {}", watcher.path().display()),
                        Err(e) => tracing::error!(
                            "policy file changed but was refused, the running policy continues: {e}"
                        ),
                    }
                }
            }
            query = reloads.recv_async() => {
                let query = query.map_err(|e| anyhow::anyhow!("reload queryable closed: {e}"))?;
                let outcome = reload(&mut lock(&shared).controller, &mut watcher, "requested");
                let reply = match outcome {
                    Ok(()) => serde_json::json!({"ok": true, "policy": watcher.path()}),
                    Err(e) => serde_json::json!({"ok": false, "error": e}),
                };
                if let Err(e) = query.reply(query.key_expr().clone(), reply.to_string()).await {
                    tracing::warn!("could not answer a reload request: {e}");
                }
            }
            _ = &mut stop => break,
        }
    }
    let counters = lock(&shared).controller.counters().clone();
    Ok(counters)
}

/// Swaps in a freshly read policy, counting a refusal whichever check failed.
fn swap(
    controller: &mut Controller,
    read: Result<msgs::policy::Policy, msgs::policy::PolicyError>,
) -> Result<(), String> {
    match read {
        Ok(policy) => controller.swap_policy(policy).map_err(|e| e.to_string()),
        Err(e) => {
            controller.refuse_reload();
            Err(e.to_string())
        }
    }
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
