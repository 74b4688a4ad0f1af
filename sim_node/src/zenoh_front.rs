//! The zenoh front end: publishes `target` and `joint_states`, takes `<controller>/commands`
//! (and, in `topic` segments, the `target` a client drags), under one of two clocks.
//!
//! - **Lockstep**: publish the target, then the state with its sequence number; wait for the
//!   command that answers *this* state (its attachment carries the same sequence; a command with
//!   none is taken as the answer if it is valid; answers to older states are counted stale and
//!   dropped); then advance one control period. The state is republished every `republish` while waiting, so
//!   the loop starts by itself whichever node comes up first, and the run fails with a clear
//!   error after `timeout` without an answer. Nothing depends on machine speed.
//! - **Real time**: the physics steps with the wall clock (a thread sleeping to absolute
//!   deadlines); a command is applied at the first physics step after it arrives and held; the
//!   state is published every control period.
//!   Periods without a new command are counted missing, commands computed from an older state
//!   than the last published one are counted late.
//!
//! Everything arriving from the network goes through the simulator core's checks; a bad sample
//! is counted and logged once per burst, never fatal.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use tokio::time::Instant;
use transport::zenoh::qos::CongestionControl;
use transport::zenoh::sample::{Locality, Sample};
use transport::zenoh::{Session, Wait};
use transport::{BurstLog, Seq};

use msgs::wire::{self, PointStamped};

use crate::sim::{Report, Simulator};
use crate::targets::TargetKind;

/// The key expressions the simulator uses.
#[derive(Debug, Clone)]
pub struct Keys {
    pub joint_states: String,
    pub target: String,
    pub commands: String,
}

/// How the front end runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub lockstep: bool,
    /// Stop after this much simulated time; `None`: until interrupted.
    pub duration: Option<f64>,
    /// Lockstep: give up after this long without an answer.
    pub timeout: Duration,
    /// Lockstep: republish the waiting state this often.
    pub republish: Duration,
}

struct Io {
    state_pub: transport::zenoh::pubsub::Publisher<'static>,
    target_pub: transport::zenoh::pubsub::Publisher<'static>,
    commands: transport::zenoh::pubsub::Subscriber<
        transport::zenoh::handlers::FifoChannelHandler<Sample>,
    >,
    targets: Option<
        transport::zenoh::pubsub::Subscriber<
            transport::zenoh::handlers::FifoChannelHandler<Sample>,
        >,
    >,
    bad_commands: BurstLog,
    bad_targets: BurstLog,
}

impl Io {
    async fn new(session: &Session, keys: &Keys, sim: &Simulator) -> anyhow::Result<Io> {
        let publisher = |key: String| async move {
            session
                .declare_publisher(key.clone())
                // Never drop a state or target to congestion: lockstep would stall on it.
                .congestion_control(CongestionControl::Block)
                .express(true)
                .await
                .map_err(|e| anyhow::anyhow!("declaring publisher on {key}: {e}"))
        };
        let state_pub = publisher(keys.joint_states.clone()).await?;
        let target_pub = publisher(keys.target.clone()).await?;
        let commands = session
            .declare_subscriber(keys.commands.clone())
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.commands))?;
        let targets = if sim.script().uses_topic() {
            Some(
                session
                    .declare_subscriber(keys.target.clone())
                    .allowed_origin(Locality::Remote)
                    .await
                    .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.target))?,
            )
        } else {
            None
        };
        Ok(Io {
            state_pub,
            target_pub,
            commands,
            targets,
            bad_commands: BurstLog::new("bad command", Duration::from_secs(2)),
            bad_targets: BurstLog::new("bad target", Duration::from_secs(2)),
        })
    }

    fn publish(&self, sim: &Simulator) -> anyhow::Result<()> {
        // The target first: a controller then has it when the state arrives.
        if sim.script().at(sim.time()).kind != TargetKind::Topic {
            let target = wire::encode(&sim.target())?;
            self.target_pub
                .put(target)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing the target: {e}"))?;
        }
        let state = wire::encode(&sim.joint_state())?;
        self.state_pub
            .put(state)
            .attachment(Seq(sim.steps()).to_attachment())
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing the joint state: {e}"))?;
        Ok(())
    }

    /// Applies every target a client published since the last call.
    fn drain_targets(&mut self, sim: &mut Simulator) {
        let Some(sub) = &self.targets else { return };
        while let Ok(Some(sample)) = sub.try_recv() {
            let payload = sample.payload().to_bytes();
            let result = wire::decode::<PointStamped>(&payload)
                .map_err(|e| e.to_string())
                .and_then(|m| {
                    sim.external_target(m.point.to_array())
                        .map_err(|e| e.to_string())
                });
            if let Err(e) = result {
                self.bad_targets.bad(&e);
            }
        }
    }

    /// Hands a command to the simulator; false when it was refused.
    fn apply(&mut self, sim: &mut Simulator, sample: &Sample) -> bool {
        let payload = sample.payload().to_bytes();
        match sim.command_bytes(&payload) {
            Ok(()) => true,
            Err(e) => {
                self.bad_commands.bad(&e);
                false
            }
        }
    }
}

fn done(sim: &Simulator, options: &RunOptions) -> bool {
    options
        .duration
        .is_some_and(|d| sim.time() >= d - 0.5 * sim.period())
}

/// Runs the simulation over `session` until the duration is reached or Ctrl-C, and returns the
/// tracking report.
pub async fn run(
    mut sim: Simulator,
    session: &Session,
    keys: &Keys,
    options: &RunOptions,
) -> anyhow::Result<Report> {
    let mut io = Io::new(session, keys, &sim).await?;
    let interrupted = tokio::signal::ctrl_c();
    tokio::pin!(interrupted);
    let result = if options.lockstep {
        tokio::select! {
            r = lockstep(&mut sim, &mut io, options) => r,
            _ = &mut interrupted => Ok(()),
        }
    } else {
        // The real-time clock runs on this thread, blocking: tokio's timers tick in whole
        // milliseconds and bunch up, which at 1 kHz made a third of the periods end before their
        // command could arrive. A plain thread sleeping to absolute deadlines keeps the period.
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let watcher = tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            flag.store(true, Ordering::Relaxed);
        });
        let r = tokio::task::block_in_place(|| real_time(&mut sim, &mut io, options, &stop));
        watcher.abort();
        r
    };
    result.map(|_| sim.report())
}

async fn lockstep(sim: &mut Simulator, io: &mut Io, options: &RunOptions) -> anyhow::Result<()> {
    while !done(sim, options) {
        io.drain_targets(sim);
        io.publish(sim)?;
        let seq = Seq(sim.steps());
        let deadline = Instant::now() + options.timeout;
        loop {
            let wait = options
                .republish
                .min(deadline.saturating_duration_since(Instant::now()));
            match tokio::time::timeout(wait, io.commands.recv_async()).await {
                Ok(Ok(sample)) => match Seq::from_attachment(sample.attachment()) {
                    Some(s) if s < seq => sim.note_stale(),
                    Some(s) if s > seq => {
                        // An answer to a state not yet published: another simulator is on the
                        // same keys. Refuse it rather than mix two loops.
                        sim.note_stale();
                    }
                    tagged => {
                        // A valid command answers; so does a bad one from the controller itself
                        // (the held command then applies). An untagged bad sample is someone
                        // else's garbage: counted, and the wait goes on.
                        if io.apply(sim, &sample) || tagged.is_some() {
                            break;
                        }
                    }
                },
                Ok(Err(e)) => bail!("command subscription closed: {e}"),
                Err(_) if Instant::now() >= deadline => bail!(
                    "lockstep: no command for state {} (t = {:.3} s) within {:?}; is policy_node \
                     running and connected?",
                    seq.0,
                    sim.time(),
                    options.timeout
                ),
                Err(_) => {
                    io.drain_targets(sim);
                    io.publish(sim)?;
                }
            }
        }
        sim.advance();
    }
    Ok(())
}

fn real_time(
    sim: &mut Simulator,
    io: &mut Io,
    options: &RunOptions,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let dt = Duration::from_secs_f64(sim.physics_dt());
    io.publish(sim)?;
    let mut got_any = false;
    let mut got_this_period = false;
    let start = std::time::Instant::now();
    let mut step: u32 = 0;
    while !done(sim, options) && !stop.load(Ordering::Relaxed) {
        // Sleep to the absolute deadline of this physics step; behind schedule (a loaded
        // machine), no sleep: simulated time catches up with wall time.
        step += 1;
        let deadline = start + dt * step;
        let now = std::time::Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        io.drain_targets(sim);
        while let Ok(Some(sample)) = io.commands.try_recv() {
            if let Some(s) = Seq::from_attachment(sample.attachment()) {
                if s.0 < sim.steps() {
                    sim.note_late();
                }
            }
            let _ = io.apply(sim, &sample);
            got_any = true;
            got_this_period = true;
        }
        if sim.substep() {
            if got_any && !got_this_period {
                sim.note_missing();
            }
            got_this_period = false;
            io.publish(sim)?;
        }
    }
    Ok(())
}

/// Parses `x,y,z`.
pub fn parse_point(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected x,y,z in metres, got {s:?}"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("expected three finite numbers x,y,z, got {s:?}")),
    }
}

/// Writes the report as JSON.
pub fn write_report(path: &std::path::Path, report: &Report) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(report)?;
    std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))
}
