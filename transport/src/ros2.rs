//! The ROS 2 side of the middleware layer: a DDS participant from command-line options
//! (ros2-client over RustDDS, no ROS installation), topic names resolved and remapped as rcl
//! does it (and handed to ros2-client absolute: see [`Ros2Args::topic_name`]), and the QoS
//! profiles the nodes use.
//!
//! **Loopback by default.** The participant advertises, joins multicast on and sends from
//! 127.0.0.1 only (RustDDS `with_only_networks`), and finds same-host peers by its unicast
//! loopback announcements. RustDDS binds its sockets to `0.0.0.0` whatever it advertises, so
//! each of them also gets a kernel filter that drops datagrams from any source outside
//! 127.0.0.0/8 ([`crate::loopback_filter`]); the node refuses to start if that fails.
//! `--ros-all-interfaces` lifts all of this for a real robot on a network.
//!
//! **QoS** (the choices ROS 2 users expect, see [`sensor_data`], [`commands`], [`target`]).

use std::net::Ipv4Addr;
use std::time::Duration;

use anyhow::{bail, Context as _};
use msgs::topics::{NodeScope, RemapRule};
use msgs::wire::{
    Float64MultiArray, JointState, PointStamped, RosMessage, TargetMessage, TwistStamped,
};
use ros2_client::dds::rustdds::{DomainParticipantBuilder, Topic, TopicDescription as _};
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions};

/// ROS 2 options shared by both nodes' command lines.
#[derive(Debug, Clone, clap::Args)]
pub struct Ros2Args {
    /// ROS 2 domain id (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long = "ros-domain-id", value_name = "ID")]
    pub domain_id: Option<u16>,
    /// ROS 2 node name (default: the program's name).
    #[arg(long = "node-name", value_name = "NAME")]
    pub node_name: Option<String>,
    /// Topic remapping FROM:=TO (repeatable), e.g. joint_states:=/robot/joint_states.
    #[arg(long = "remap", value_name = "FROM:=TO")]
    pub remap: Vec<String>,
    /// Let DDS use every network interface (default: loopback only).
    #[arg(long = "ros-all-interfaces")]
    pub all_interfaces: bool,
}

impl Ros2Args {
    /// The domain id: the option, else `ROS_DOMAIN_ID`, else 0.
    pub fn domain(&self) -> anyhow::Result<u16> {
        let id = match self.domain_id {
            Some(id) => id,
            None => match std::env::var("ROS_DOMAIN_ID") {
                Ok(v) if !v.trim().is_empty() => v
                    .trim()
                    .parse()
                    .with_context(|| format!("ROS_DOMAIN_ID={v:?} is not a domain id"))?,
                _ => 0,
            },
        };
        // RustDDS's port arithmetic (7400 + 250·id + …) overflows above 232.
        if id > 232 {
            bail!("ROS 2 domain id {id} is out of range (0 to 232)");
        }
        Ok(id)
    }

    /// A DDS participant as a ros2-client context. Unless `--ros-all-interfaces`, its sockets
    /// take datagrams from loopback senders only.
    pub fn context(&self) -> anyhow::Result<Context> {
        let mut builder = DomainParticipantBuilder::new(self.domain()?);
        if !self.all_interfaces {
            builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let before = (!self.all_interfaces).then(crate::loopback_filter::udp_inodes);
        let participant = builder
            .build()
            .map_err(|e| anyhow::anyhow!("creating the DDS participant: {e:?}"))?;
        let context = Context::from_domain_participant(participant)
            .map_err(|e| anyhow::anyhow!("creating the ROS 2 context: {e:?}"))?;
        if let Some(before) = before {
            let confined = crate::loopback_filter::confine_new_sockets(&before).context(
                "DDS would accept datagrams from any host (use --ros-all-interfaces to run \
                 unconfined)",
            )?;
            let ports: Vec<u16> = confined.iter().map(|s| s.local.port()).collect();
            tracing::info!(
                "DDS: UDP sockets on ports {ports:?} (bound to 0.0.0.0 by RustDDS) take \
                 loopback senders only, through device {}",
                crate::loopback_filter::LOOPBACK_DEVICE
            );
        }
        Ok(context)
    }

    /// A node named by the option (or `default_name`) in `namespace` (`/` when empty), without
    /// rosout or parameter services (neither node has parameters).
    pub fn node(
        &self,
        context: &Context,
        namespace: &str,
        default_name: &str,
    ) -> anyhow::Result<Node> {
        let ns = format!("/{}", namespace.trim_matches('/'));
        let name = self.node_name.as_deref().unwrap_or(default_name);
        let node_name = NodeName::new(&ns, name)
            .map_err(|e| anyhow::anyhow!("node name {ns}/{name}: {e:?}"))?;
        let options = NodeOptions::new()
            .enable_rosout(false)
            .start_parameter_services(false);
        context
            .new_node(node_name, options)
            .map_err(|e| anyhow::anyhow!("creating ROS 2 node {ns}/{name}: {e:?}"))
    }

    /// The remapping rules of `--remap`, parsed.
    pub fn remap_rules(&self) -> anyhow::Result<Vec<RemapRule>> {
        self.remap
            .iter()
            .map(|r| RemapRule::parse(r).with_context(|| format!("--remap {r:?}")))
            .collect()
    }

    /// The fully qualified ROS 2 name of `topic` for `node`, resolved as rcl resolves it
    /// (expanded in the node's namespace, then the first matching `--remap` rule), and the
    /// absolute ros2-client `Name` for it.
    ///
    /// ros2-client 0.12.1 expands a *relative* `Name` itself by writing `rt`, the node's
    /// namespace, and then a `/`: in the root namespace that gives `rt//joint_states`, a topic
    /// no other ROS 2 implementation uses. So the name is resolved here and handed over
    /// absolute, which ros2-client maps to `rt` + the name (`rt/joint_states`).
    pub fn topic_name(&self, node: &Node, topic: &str) -> anyhow::Result<(String, Name)> {
        let scope = node_scope(node)?;
        let full = scope
            .resolve(topic, &self.remap_rules()?)
            .with_context(|| format!("topic {topic:?} of node {}", node.fully_qualified_name()))?;
        Ok((full.clone(), absolute_name(&full)?))
    }
}

/// The name and namespace of a ros2-client node, for name resolution.
pub fn node_scope(node: &Node) -> anyhow::Result<NodeScope> {
    let fqn = node.fully_qualified_name();
    let base = fqn.rsplit('/').next().unwrap_or_default();
    NodeScope::new(node.namespace(), base).with_context(|| format!("node name {fqn:?}"))
}

/// The loop's three topic names (relative ones resolve in the node's namespace) and the
/// target's message type.
#[derive(Debug, Clone)]
pub struct TopicNames {
    pub joint_states: String,
    pub target: String,
    pub target_message: TargetMessage,
    pub commands: String,
}

impl TopicNames {
    /// `joint_states`, `target` (a `PointStamped`), `<controller>/commands`.
    pub fn new(controller: &str) -> TopicNames {
        TopicNames {
            joint_states: msgs::topics::JOINT_STATES.into(),
            target: msgs::topics::TARGET.into(),
            target_message: TargetMessage::PointStamped,
            commands: msgs::topics::commands(controller),
        }
    }

    /// The target on `topic` as `message` (a policy file's `task_input`).
    pub fn with_target(mut self, topic: &str, message: TargetMessage) -> TopicNames {
        self.target = topic.into();
        self.target_message = message;
        self
    }
}

/// The loop's three topics on one node, each with its message type and QoS.
pub struct LoopTopics {
    pub joint_states: Topic,
    pub target: Topic,
    pub commands: Topic,
}

impl LoopTopics {
    pub fn new(node: &mut Node, args: &Ros2Args, names: &TopicNames) -> anyhow::Result<LoopTopics> {
        Ok(LoopTopics {
            joint_states: create_topic(
                node,
                args,
                &names.joint_states,
                type_name::<JointState>(),
                sensor_data(),
            )?,
            target: create_topic(
                node,
                args,
                &names.target,
                target_type_name(names.target_message),
                target(),
            )?,
            commands: create_topic(
                node,
                args,
                &names.commands,
                type_name::<Float64MultiArray>(),
                commands(),
            )?,
        })
    }
}

/// The DDS topic for `name` (resolved with [`Ros2Args::topic_name`]) on `node`, checked to carry
/// exactly the DDS name rcl gives it: `rt` + the fully qualified name.
pub fn create_topic(
    node: &mut Node,
    args: &Ros2Args,
    name: &str,
    ty: MessageTypeName,
    qos: QosProfile,
) -> anyhow::Result<Topic> {
    let (full, name) = args.topic_name(node, name)?;
    let topic = node
        .create_topic(&name, ty, &qos)
        .map_err(|e| anyhow::anyhow!("creating topic {full}: {e:?}"))?;
    let want = msgs::topics::dds_topic_name(&full)?;
    let got = topic.name();
    if got != want {
        bail!("ros2-client named topic {full} {got:?} on DDS, not {want:?}");
    }
    tracing::debug!("ROS 2 topic {full} is DDS topic {got}");
    Ok(topic)
}

/// An endpoint-creation error with what was being created.
pub fn create_error(what: &str, e: impl std::fmt::Debug) -> anyhow::Error {
    anyhow::anyhow!("creating the {what}: {e:?}")
}

/// A fully qualified name (`/a/b/c`) as an absolute ros2-client `Name`.
pub fn absolute_name(full: &str) -> anyhow::Result<Name> {
    msgs::topics::check_fully_qualified(full).context("topic name")?;
    let (ns, base) = full.rsplit_once('/').unwrap_or(("", full));
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow::anyhow!("topic name {full:?}: {e:?}"))
}

/// The ROS 2 type name of a message, as `MessageTypeName` (`sensor_msgs/msg/JointState` →
/// DDS type `sensor_msgs::msg::dds_::JointState_`).
pub fn type_name<T: RosMessage>() -> MessageTypeName {
    let package = T::TYPE_NAME.split('/').next().unwrap_or_default();
    let name = T::TYPE_NAME.rsplit('/').next().unwrap_or_default();
    MessageTypeName::new(package, name)
}

/// The ROS 2 type name of a target message.
pub fn target_type_name(message: TargetMessage) -> MessageTypeName {
    match message {
        TargetMessage::PointStamped => type_name::<PointStamped>(),
        TargetMessage::TwistStamped => type_name::<TwistStamped>(),
    }
}

/// Joint states: the sensor-data profile ROS 2 uses for sensors (`rmw_qos_profile_sensor_data`:
/// best effort, volatile, keep last 5). A late state is worth nothing; the next one replaces it.
/// It also matches joint_state_broadcaster's reliable publisher (a best-effort reader matches a
/// reliable writer).
pub fn sensor_data() -> QosProfile {
    QosProfile::default()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

/// Commands: reliable, volatile, keep last 10, as forward command controllers subscribe with
/// (`rclcpp::SystemDefaultsQoS`); a writer waits at most 10 ms for room, less than a period.
pub fn commands() -> QosProfile {
    QosProfile::default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(10)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// The target: reliable, keep last 1 (only the latest matters, but it must not be lost: a
/// dragged target may be published only when it moves).
pub fn target() -> QosProfile {
    QosProfile::default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(10)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_the_rmw_names() {
        assert_eq!(
            type_name::<JointState>().dds_msg_type(),
            "sensor_msgs::msg::dds_::JointState_"
        );
        assert_eq!(
            type_name::<PointStamped>().dds_msg_type(),
            "geometry_msgs::msg::dds_::PointStamped_"
        );
        assert_eq!(
            type_name::<Float64MultiArray>().dds_msg_type(),
            "std_msgs::msg::dds_::Float64MultiArray_"
        );
        assert_eq!(
            target_type_name(TargetMessage::TwistStamped).dds_msg_type(),
            "geometry_msgs::msg::dds_::TwistStamped_"
        );
        assert_eq!(
            target_type_name(TargetMessage::PointStamped).dds_msg_type(),
            "geometry_msgs::msg::dds_::PointStamped_"
        );
    }

    fn args(remap: &[&str]) -> Ros2Args {
        Ros2Args {
            domain_id: Some(3),
            node_name: None,
            remap: remap.iter().map(|s| s.to_string()).collect(),
            all_interfaces: false,
        }
    }

    #[test]
    fn remap_rules_parse_and_bad_ones_are_refused() {
        let a = args(&["joint_states:=/robot/joint_states", "policy_node:target:=t"]);
        let rules = a.remap_rules().unwrap();
        assert_eq!(rules[0].to, "/robot/joint_states");
        assert_eq!(rules[1].node.as_deref(), Some("policy_node"));
        let e = args(&["nonsense"]).remap_rules().unwrap_err();
        assert!(format!("{e:#}").contains("--remap"), "{e:#}");
        assert!(absolute_name("a//b").is_err());
        assert!(absolute_name("relative").is_err());
        assert_eq!(absolute_name("/a/b/c").unwrap().to_string(), "/a/b/c");
        assert_eq!(a.domain().unwrap(), 3);
        let mut bad = args(&[]);
        bad.domain_id = Some(250);
        assert!(bad.domain().is_err());
    }

    /// Every case of the naming table through a real ros2-client node: the DDS topic name
    /// ros2-client creates is `rt` + the fully qualified name (before the fix, a relative name
    /// in the root namespace became `rt//joint_states`). Opens a DDS participant: run inside a
    /// private network namespace, as CI does.
    #[test]
    fn dds_topic_names_are_the_ones_rcl_produces() {
        let context = args(&[]).context().unwrap();
        for (name, ns, node_name, remap, want) in msgs::topics::RESOLUTION_CASES {
            let mut a = args(remap);
            a.node_name = Some(node_name.to_string());
            let mut node = a.node(&context, ns, "unused").unwrap();
            let topic = create_topic(
                &mut node,
                &a,
                name,
                type_name::<JointState>(),
                sensor_data(),
            )
            .unwrap_or_else(|e| panic!("{name:?} in {ns:?} with {remap:?}: {e:#}"));
            assert_eq!(
                topic.name(),
                format!("rt{want}"),
                "{name:?} in {ns:?} ({node_name}) with {remap:?}"
            );
        }
        // The loop's own topics in the root namespace, as both nodes create them (another
        // participant: the table above used other types on some of these names).
        let a = args(&[]);
        let context = a.context().unwrap();
        let mut node = a.node(&context, "", "policy_node").unwrap();
        let t = LoopTopics::new(&mut node, &a, &TopicNames::new("effort_controller")).unwrap();
        assert_eq!(t.joint_states.name(), "rt/joint_states");
        assert_eq!(t.target.name(), "rt/target");
        assert_eq!(t.commands.name(), "rt/effort_controller/commands");
        let mut node = a.node(&context, "robot1", "sim_node").unwrap();
        let t = LoopTopics::new(&mut node, &a, &TopicNames::new("effort_controller")).unwrap();
        assert_eq!(t.joint_states.name(), "rt/robot1/joint_states");
        assert_eq!(t.commands.name(), "rt/robot1/effort_controller/commands");
        // ros2-client's own mapping of a relative name in the root namespace, which the
        // resolution above avoids: if this ever changes, the workaround can go.
        let relative = Name::new("", "joint_states").unwrap();
        let raw = a
            .node(&context, "/", "raw")
            .unwrap()
            .create_topic(&relative, type_name::<JointState>(), &sensor_data())
            .unwrap();
        assert_eq!(raw.name(), "rt//joint_states");
    }

    #[test]
    fn qos_profiles_are_the_documented_ones() {
        assert_eq!(sensor_data().reliability, Reliability::BestEffort);
        assert_eq!(sensor_data().history, History::KeepLast { depth: 5 });
        assert!(matches!(
            commands().reliability,
            Reliability::Reliable { .. }
        ));
        assert_eq!(target().history, History::KeepLast { depth: 1 });
    }
}
