//! The ROS 2 front end (ros2-client, pure-Rust DDS): publishes `joint_states`
//! (`sensor_msgs/msg/JointState`, sensor-data QoS) and the target (`target`, a
//! `geometry_msgs/msg/PointStamped`; the swimmer's `target_velocity`, a
//! `geometry_msgs/msg/TwistStamped`: the task's `task_input`), takes `<controller>/commands`
//! (`std_msgs/msg/Float64MultiArray`, reliable) and, in `topic` segments, the target a client
//! sets. The clocks are in [`crate::clock`].
//!
//! For RViz a URDF robot also publishes `/tf` (every link, from the simulator's forward
//! kinematics, with each state), `robot_description` (the URDF, transient local: a late
//! subscriber still gets it) and `target_marker` (the target as a
//! `visualization_msgs/msg/Marker`); see [`crate::rviz`]. The swimmer and the ball, which have
//! no URDF, publish none of them.
//!
//! DDS carries no per-sample attachment, so a lockstep command is matched to its state by the
//! time it was written (the DDS source timestamp): one written before the state was published
//! cannot answer it. Undecodable samples (wrong type on the topic) arrive as the reader's
//! deserialization error and are counted like any other bad command.

use std::time::Duration;

use transport::ros2::{self, Ros2Args};
use transport::ros2_client::{Node, Publisher, Subscription};
use transport::BurstLog;

use msgs::wire::{
    Float64MultiArray, JointState, Marker, PointStamped, StringMsg, TFMessage, TargetMessage,
    TwistStamped,
};
use transport::ros2_client::qos::{Durability, History, QosProfile, WhenFull};

use crate::rviz::{self, TfTree};

use crate::clock::{now_nanos, Answer, Incoming, Payload, RunOptions, SimIo};
use crate::sim::{CommandError, Report, Simulator};
use crate::targets::TargetKind;

pub use transport::ros2::TopicNames as Topics;

/// The simulator's DDS endpoints.
pub struct Io {
    states: Publisher<JointState>,
    targets_out: TargetOut,
    targets_in: Option<TargetIn>,
    commands: Subscription<Float64MultiArray>,
    /// `/tf`, `robot_description` and the marker, for a URDF robot.
    viewers: Option<Viewers>,
    bad_commands: BurstLog,
    bad_targets: BurstLog,
}

/// The target's writer, in the task's message.
enum TargetOut {
    Point(Publisher<PointStamped>),
    Twist(Publisher<TwistStamped>),
}

/// A client's targets, in the task's message.
enum TargetIn {
    Point(Subscription<PointStamped>),
    Twist(Subscription<TwistStamped>),
}

/// What RViz reads of a URDF robot.
struct Viewers {
    tf: Publisher<TFMessage>,
    tree: TfTree,
    marker: Publisher<Marker>,
    /// Kept alive: its transient-local history answers late subscribers.
    _description: Publisher<StringMsg>,
}

impl Io {
    /// Creates the topics and endpoints on `node`.
    pub fn new(
        node: &mut Node,
        args: &Ros2Args,
        topics: &Topics,
        sim: &Simulator,
    ) -> anyhow::Result<Io> {
        let message = sim.task().task_input.message;
        if topics.target_message != message {
            anyhow::bail!(
                "task `{}` publishes its target as {}, the topics name {}",
                sim.task().name,
                message.type_name(),
                topics.target_message.type_name()
            );
        }
        let t = ros2::LoopTopics::new(node, args, topics)?;
        let err = ros2::create_error;
        let targets_in = if sim.script().uses_topic() {
            Some(match message {
                TargetMessage::PointStamped => TargetIn::Point(
                    node.create_subscription(&t.target, None)
                        .map_err(|e| err("target subscription", e))?,
                ),
                TargetMessage::TwistStamped => TargetIn::Twist(
                    node.create_subscription(&t.target, None)
                        .map_err(|e| err("target subscription", e))?,
                ),
            })
        } else {
            None
        };
        let targets_out = match message {
            TargetMessage::PointStamped => TargetOut::Point(
                node.create_publisher(&t.target, None)
                    .map_err(|e| err("target publisher", e))?,
            ),
            TargetMessage::TwistStamped => TargetOut::Twist(
                node.create_publisher(&t.target, None)
                    .map_err(|e| err("target publisher", e))?,
            ),
        };
        let viewers = if !sim.task().has_urdf() {
            None
        } else {
            Some(Viewers::new(node, args, sim)?)
        };
        Ok(Io {
            viewers,
            states: node
                .create_publisher(&t.joint_states, None)
                .map_err(|e| err("state publisher", e))?,
            targets_out,
            targets_in,
            commands: node
                .create_subscription(&t.commands, None)
                .map_err(|e| err("command subscription", e))?,
            bad_commands: BurstLog::new("bad command", Duration::from_secs(2)),
            bad_targets: BurstLog::new("bad target", Duration::from_secs(2)),
        })
    }
}

impl Viewers {
    fn new(node: &mut Node, args: &Ros2Args, sim: &Simulator) -> anyhow::Result<Viewers> {
        let err = ros2::create_error;
        let reliable = |depth, durability| {
            QosProfile::default()
                .reliability_reliable(WhenFull::Wait(Duration::from_millis(10)))
                .durability(durability)
                .history(History::KeepLast { depth })
        };
        let tf_topic = ros2::create_topic(
            node,
            args,
            "/tf",
            ros2::type_name::<TFMessage>(),
            reliable(100, Durability::Volatile),
        )?;
        let description_topic = ros2::create_topic(
            node,
            args,
            "robot_description",
            ros2::type_name::<StringMsg>(),
            reliable(1, Durability::TransientLocal),
        )?;
        let marker_topic = ros2::create_topic(
            node,
            args,
            "target_marker",
            ros2::type_name::<Marker>(),
            reliable(1, Durability::Volatile),
        )?;
        let tree = TfTree::of(sim)?;
        let description: Publisher<StringMsg> = node
            .create_publisher(&description_topic, None)
            .map_err(|e| err("robot_description publisher", e))?;
        description
            .publish(tree.description())
            .map_err(|e| anyhow::anyhow!("publishing robot_description: {e:?}"))?;
        Ok(Viewers {
            tf: node
                .create_publisher(&tf_topic, None)
                .map_err(|e| err("tf publisher", e))?,
            marker: node
                .create_publisher(&marker_topic, None)
                .map_err(|e| err("marker publisher", e))?,
            tree,
            _description: description,
        })
    }
}

type Taken = Result<
    (Float64MultiArray, transport::ros2_client::MessageInfo),
    transport::ros2_client::ReadError,
>;

fn incoming(taken: Taken) -> Incoming {
    match taken {
        Ok((msg, info)) => Incoming {
            payload: Payload::Values(msg.data),
            answer: info
                .source_timestamp()
                .map_or(Answer::Untagged, |t| Answer::SentAt(t.to_nanos())),
        },
        Err(e) => Incoming {
            payload: Payload::Undecodable(format!("{e:?}")),
            answer: Answer::Untagged,
        },
    }
}

/// A sample that failed to deserialize is one bad command (the reader has moved past it); any
/// other read error means the reader is gone.
fn checked(e: transport::ros2_client::ReadError) -> anyhow::Result<Incoming> {
    match e {
        transport::ros2_client::ReadError::Deserialization { .. } => Ok(incoming(Err(e))),
        other => anyhow::bail!("reading commands: {other:?}"),
    }
}

impl SimIo for Io {
    fn publish(&mut self, sim: &Simulator) -> anyhow::Result<i64> {
        if sim.script().at(sim.time()).kind != TargetKind::Topic {
            let failed = |e: &dyn std::fmt::Debug| anyhow::anyhow!("publishing the target: {e:?}");
            match &self.targets_out {
                TargetOut::Point(p) => p.publish(sim.target()).map_err(|e| failed(&e))?,
                TargetOut::Twist(p) => p
                    .publish(TwistStamped::from_target(
                        sim.target_header(),
                        sim.target_point(),
                    ))
                    .map_err(|e| failed(&e))?,
            }
        }
        let at = now_nanos();
        self.states
            .publish(sim.joint_state())
            .map_err(|e| anyhow::anyhow!("publishing the joint state: {e:?}"))?;
        // For viewers, after the state: a slow RViz never delays the loop's own messages.
        if let Some(v) = &self.viewers {
            v.tf.publish(v.tree.transforms(sim))
                .map_err(|e| anyhow::anyhow!("publishing /tf: {e:?}"))?;
            v.marker
                .publish(rviz::target_marker(sim))
                .map_err(|e| anyhow::anyhow!("publishing the target marker: {e:?}"))?;
        }
        Ok(at)
    }

    fn drain_targets(&mut self, sim: &mut Simulator) {
        let Some(sub) = &self.targets_in else { return };
        loop {
            // Both as the three numbers the task reads (`target_value`), the stamp unused.
            let taken = match sub {
                TargetIn::Point(s) => s.take().map(|m| m.map(|(m, _)| m.target_value().0)),
                TargetIn::Twist(s) => s.take().map(|m| m.map(|(m, _)| m.target_value().0)),
            };
            match taken {
                Ok(Some(value)) => {
                    if let Err(e) = sim.external_target(value) {
                        self.bad_targets.bad(&e);
                    }
                }
                Ok(None) => break,
                Err(e @ transport::ros2_client::ReadError::Deserialization { .. }) => {
                    self.bad_targets.bad(&format!("undecodable target: {e:?}"));
                }
                Err(e) => {
                    self.bad_targets
                        .bad(&format!("target reader failed: {e:?}"));
                    break;
                }
            }
        }
    }

    fn try_command(&mut self) -> anyhow::Result<Option<Incoming>> {
        match self.commands.take() {
            Ok(Some(t)) => Ok(Some(incoming(Ok(t)))),
            Ok(None) => Ok(None),
            Err(e) => checked(e).map(Some),
        }
    }

    async fn next_command(&mut self, wait: Duration) -> anyhow::Result<Option<Incoming>> {
        match tokio::time::timeout(wait, self.commands.async_take()).await {
            Ok(Ok(t)) => Ok(Some(incoming(Ok(t)))),
            Ok(Err(e)) => checked(e).map(Some),
            Err(_) => Ok(None),
        }
    }

    fn log_bad_command(&mut self, e: &CommandError) {
        self.bad_commands.bad(e);
    }
}

/// Runs the simulation over ROS 2 until the duration is reached or Ctrl-C.
pub async fn run(sim: Simulator, mut io: Io, options: &RunOptions) -> anyhow::Result<Report> {
    run_borrowed(sim, &mut io, options).await
}

/// [`run`] on a borrowed [`Io`], which outlives the run: its writers, the transient-local
/// `robot_description` among them, stay matched (and keep serving late subscribers) until the
/// caller drops it.
pub async fn run_borrowed(
    sim: Simulator,
    io: &mut Io,
    options: &RunOptions,
) -> anyhow::Result<Report> {
    crate::clock::run(sim, io, options).await
}
