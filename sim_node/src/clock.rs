//! The two clocks, written once over [`SimIo`], the little a front end must provide (publish
//! target and state, drain dragged targets, receive commands). zenoh and ROS 2 differ only in
//! how a command says which state it answers: a sequence number in the zenoh attachment, or,
//! over DDS, which has no attachment, the time it was written.
//!
//! - **Lockstep**: leftover commands are discarded (stale); publish the target, then the state;
//!   wait for the command answering *this* state (same sequence; or, untagged, written after the
//!   state was published; answers to older states are counted stale); republish every
//!   `republish` while waiting, fail after `timeout`; then advance one control period.
//! - **Real time**: on a thread sleeping to absolute deadlines (tokio's millisecond timer wheel
//!   bunches ticks at 1 kHz), step the physics with the wall clock; apply each command at the
//!   first physics step after it arrives; publish the state each control period; count periods
//!   without a command (missing) and commands answering an older state (late).

use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use anyhow::bail;
use tokio::time::Instant;

use crate::sim::{CommandError, Report, Simulator};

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

/// Which state a command answers, as far as its transport can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// The sequence number of the state (zenoh attachment).
    Seq(u64),
    /// Written at this time, in nanoseconds since the Unix epoch (DDS source timestamp).
    SentAt(i64),
    /// Nothing known (a client that tags nothing).
    Untagged,
}

/// A command as it arrived.
#[derive(Debug, Clone)]
pub struct Incoming {
    pub payload: Payload,
    pub answer: Answer,
}

/// A command's content.
#[derive(Debug, Clone)]
pub enum Payload {
    /// Serialized `Float64MultiArray` (zenoh).
    Bytes(Vec<u8>),
    /// Already decoded (DDS): the `data` field.
    Values(Vec<f64>),
    /// The transport could not decode it.
    Undecodable(String),
}

/// What a front end provides to the clocks.
pub trait SimIo {
    /// Publishes the target (unless a client drags it) and then the state; returns when it was
    /// published, in nanoseconds since the Unix epoch.
    fn publish(&mut self, sim: &Simulator) -> anyhow::Result<i64>;
    /// Applies every target a client published since the last call.
    fn drain_targets(&mut self, sim: &mut Simulator);
    /// A command that has already arrived, if any (non-blocking).
    fn try_command(&mut self) -> anyhow::Result<Option<Incoming>>;
    /// The next command, waiting at most `wait` (`None` on timeout).
    fn next_command(
        &mut self,
        wait: Duration,
    ) -> impl Future<Output = anyhow::Result<Option<Incoming>>>;
    /// Logs a refused command (once per burst).
    fn log_bad_command(&mut self, e: &CommandError);
}

/// Nanoseconds since the Unix epoch, now.
pub fn now_nanos() -> i64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// Hands a command to the simulator; false when it was refused.
fn apply(sim: &mut Simulator, io: &mut impl SimIo, payload: &Payload) -> bool {
    let result = match payload {
        Payload::Bytes(b) => sim.command_bytes(b),
        Payload::Values(v) => sim.command_values(v),
        Payload::Undecodable(why) => {
            sim.note_undecodable();
            tracing::debug!("undecodable command: {why}");
            Err(CommandError::Transport(why.clone()))
        }
    };
    match result {
        Ok(()) => true,
        Err(e) => {
            io.log_bad_command(&e);
            false
        }
    }
}

fn done(sim: &Simulator, options: &RunOptions) -> bool {
    options
        .duration
        .is_some_and(|d| sim.time() >= d - 0.5 * sim.period())
}

/// Runs the simulation until the duration is reached or Ctrl-C, and returns the report.
pub async fn run(
    mut sim: Simulator,
    io: &mut impl SimIo,
    options: &RunOptions,
) -> anyhow::Result<Report> {
    let result = if options.lockstep {
        let interrupted = tokio::signal::ctrl_c();
        tokio::pin!(interrupted);
        tokio::select! {
            r = lockstep(&mut sim, io, options) => r,
            _ = &mut interrupted => Ok(()),
        }
    } else {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let watcher = tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            flag.store(true, Ordering::Relaxed);
        });
        let r = tokio::task::block_in_place(|| real_time(&mut sim, io, options, &stop));
        watcher.abort();
        r
    };
    result.map(|_| sim.report())
}

async fn lockstep(
    sim: &mut Simulator,
    io: &mut impl SimIo,
    options: &RunOptions,
) -> anyhow::Result<()> {
    while !done(sim, options) {
        io.drain_targets(sim);
        // Whatever is still queued answers an older state (a republished one, or a safe output).
        while io.try_command()?.is_some() {
            sim.note_stale();
        }
        let published = io.publish(sim)?;
        let seq = sim.steps();
        let deadline = Instant::now() + options.timeout;
        loop {
            let wait = options
                .republish
                .min(deadline.saturating_duration_since(Instant::now()));
            match io.next_command(wait).await? {
                Some(incoming) => {
                    let tagged = match incoming.answer {
                        Answer::Seq(s) if s != seq => {
                            // Older: a stale answer. Newer: another simulator on the same
                            // topics; refused rather than mixing two loops.
                            sim.note_stale();
                            continue;
                        }
                        Answer::SentAt(t) if t < published => {
                            sim.note_stale();
                            continue;
                        }
                        Answer::Seq(_) => true,
                        Answer::SentAt(_) | Answer::Untagged => false,
                    };
                    // A valid command answers; so does a bad one tagged by the controller
                    // itself (the held command then applies). An untagged bad one is someone
                    // else's garbage: counted, and the wait goes on.
                    if apply(sim, io, &incoming.payload) || tagged {
                        break;
                    }
                }
                None if Instant::now() >= deadline => bail!(
                    "lockstep: no command for state {seq} (t = {:.3} s) within {:?}; is \
                     policy_node running and connected?",
                    sim.time(),
                    options.timeout
                ),
                None => {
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
    io: &mut impl SimIo,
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
        while let Some(incoming) = io.try_command()? {
            if let Answer::Seq(s) = incoming.answer {
                if s < sim.steps() {
                    sim.note_late();
                }
            }
            let _ = apply(sim, io, &incoming.payload);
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
