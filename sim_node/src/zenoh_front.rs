//! The zenoh front end: publishes the target (a `PointStamped` on `target`, or the swimmer's
//! `TwistStamped` on `target_velocity`: the task's `task_input`) and `joint_states` (with the
//! state's sequence number in the zenoh attachment), takes `<controller>/commands` (whose
//! attachment says which state each answers) and, in `topic` segments, the target a client
//! drags. The clocks are in
//! [`crate::clock`]. Everything arriving from the network goes through the simulator core's
//! checks; a bad sample is counted and logged once per burst, never fatal.

use std::time::Duration;

use anyhow::{bail, Context};
use transport::zenoh::handlers::RingChannel;
use transport::zenoh::qos::CongestionControl;
use transport::zenoh::sample::{Locality, Sample};
use transport::zenoh::{Session, Wait};
use transport::{BurstLog, Origin, Seq};

use msgs::wire;

use crate::clock::{now_nanos, Answer, Incoming, Payload, SimIo};
use crate::sim::{CommandError, Report, Simulator};
use crate::targets::TargetKind;

/// The key expressions the simulator uses.
#[derive(Debug, Clone)]
pub struct Keys {
    pub joint_states: String,
    pub target: String,
    pub commands: String,
}

pub use crate::clock::RunOptions;

/// Commands and dragged targets queued at most (the oldest is dropped beyond).
const COMMAND_SLOTS: usize = 256;
const TARGET_SLOTS: usize = 16;

pub struct Io {
    state_pub: transport::zenoh::pubsub::Publisher<'static>,
    target_pub: transport::zenoh::pubsub::Publisher<'static>,
    commands: transport::zenoh::pubsub::Subscriber<
        transport::zenoh::handlers::RingChannelHandler<Sample>,
    >,
    targets: Option<
        transport::zenoh::pubsub::Subscriber<
            transport::zenoh::handlers::RingChannelHandler<Sample>,
        >,
    >,
    bad_commands: BurstLog,
    bad_targets: BurstLog,
    /// Rides with each state's sequence, so policy_node pins the states to this publisher.
    origin: Origin,
}

impl Io {
    /// Declares the publishers and subscribers on `session`.
    pub async fn new(session: &Session, keys: &Keys, sim: &Simulator) -> anyhow::Result<Io> {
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
        // Bounded handlers that drop the oldest sample when full: a flood never blocks zenoh's
        // receive thread (its default 256-slot channel blocks it).
        let commands = session
            .declare_subscriber(keys.commands.clone())
            .with(RingChannel::new(COMMAND_SLOTS))
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.commands))?;
        let targets = if sim.script().uses_topic() {
            Some(
                session
                    .declare_subscriber(keys.target.clone())
                    .allowed_origin(Locality::Remote)
                    .with(RingChannel::new(TARGET_SLOTS))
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
            origin: Origin::of(session),
        })
    }
}

impl SimIo for Io {
    fn publish(&mut self, sim: &Simulator) -> anyhow::Result<i64> {
        // The target first: a controller then has it when the state arrives.
        if sim.script().at(sim.time()).kind != TargetKind::Topic {
            let target = sim.target_bytes()?;
            self.target_pub
                .put(target)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing the target: {e}"))?;
        }
        let state = wire::encode(&sim.joint_state())?;
        let at = now_nanos();
        self.state_pub
            .put(state)
            .attachment(Seq(sim.steps()).to_attachment_from(self.origin))
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing the joint state: {e}"))?;
        Ok(at)
    }

    fn drain_targets(&mut self, sim: &mut Simulator) {
        let Some(sub) = &self.targets else { return };
        // The task's own message: a PointStamped, or the swimmer's TwistStamped.
        let message = sim.task().task_input.message;
        while let Ok(Some(sample)) = sub.try_recv() {
            let payload = sample.payload().to_bytes();
            let result = message
                .decode(&payload)
                .map_err(|e| e.to_string())
                .and_then(|(value, _)| sim.external_target(value).map_err(|e| e.to_string()));
            if let Err(e) = result {
                self.bad_targets.bad(&e);
            }
        }
    }

    fn try_command(&mut self) -> anyhow::Result<Option<Incoming>> {
        match self.commands.try_recv() {
            Ok(sample) => Ok(sample.map(|s| incoming(&s))),
            Err(e) => bail!("command subscription closed: {e}"),
        }
    }

    async fn next_command(&mut self, wait: Duration) -> anyhow::Result<Option<Incoming>> {
        match tokio::time::timeout(wait, self.commands.recv_async()).await {
            Ok(Ok(sample)) => Ok(Some(incoming(&sample))),
            Ok(Err(e)) => bail!("command subscription closed: {e}"),
            Err(_) => Ok(None),
        }
    }

    fn log_bad_command(&mut self, e: &CommandError) {
        self.bad_commands.bad(e);
    }
}

fn incoming(sample: &Sample) -> Incoming {
    Incoming {
        payload: Payload::Bytes(sample.payload().to_bytes().into_owned()),
        answer: Seq::from_attachment(sample.attachment())
            .map_or(Answer::Untagged, |s| Answer::Seq(s.0)),
    }
}

/// Runs the simulation over `session` until the duration is reached or Ctrl-C, and returns the
/// tracking report.
pub async fn run(
    sim: Simulator,
    session: &Session,
    keys: &Keys,
    options: &RunOptions,
) -> anyhow::Result<Report> {
    let mut io = Io::new(session, keys, &sim).await?;
    crate::clock::run(sim, &mut io, options).await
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
