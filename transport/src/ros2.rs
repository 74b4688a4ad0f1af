//! The ROS 2 side of the middleware layer: a DDS participant from command-line options
//! (ros2-client over RustDDS, no ROS installation), topic names with remapping, and the QoS
//! profiles the nodes use.
//!
//! **Loopback by default.** The participant advertises, joins multicast on and sends from
//! 127.0.0.1 only (RustDDS `with_only_networks`), and finds same-host peers by its unicast
//! loopback announcements. `--ros-all-interfaces` lifts that for a real robot on a network.
//!
//! **QoS** (the choices ROS 2 users expect, see [`sensor_data`], [`commands`], [`target`]).

use std::net::Ipv4Addr;
use std::time::Duration;

use anyhow::{bail, Context as _};
use msgs::wire::{Float64MultiArray, JointState, PointStamped, RosMessage};
use ros2_client::dds::rustdds::{DomainParticipantBuilder, Topic};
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

    /// A DDS participant as a ros2-client context.
    pub fn context(&self) -> anyhow::Result<Context> {
        let mut builder = DomainParticipantBuilder::new(self.domain()?);
        if !self.all_interfaces {
            builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let participant = builder
            .build()
            .map_err(|e| anyhow::anyhow!("creating the DDS participant: {e:?}"))?;
        Context::from_domain_participant(participant)
            .map_err(|e| anyhow::anyhow!("creating the ROS 2 context: {e:?}"))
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

    /// The ROS 2 name of `topic` (relative names resolve in the node's namespace), after
    /// remapping.
    pub fn topic_name(&self, topic: &str) -> anyhow::Result<Name> {
        let mut resolved = topic.to_string();
        for rule in &self.remap {
            let Some((from, to)) = rule.split_once(":=") else {
                bail!("--remap {rule:?}: expected FROM:=TO");
            };
            if from.trim_matches('/') == topic.trim_matches('/') {
                resolved = to.to_string();
            }
        }
        parse_name(&resolved)
    }
}

/// The loop's three topic names (relative ones resolve in the node's namespace).
#[derive(Debug, Clone)]
pub struct TopicNames {
    pub joint_states: String,
    pub target: String,
    pub commands: String,
}

impl TopicNames {
    /// `joint_states`, `target`, `<controller>/commands`.
    pub fn new(controller: &str) -> TopicNames {
        TopicNames {
            joint_states: msgs::topics::JOINT_STATES.into(),
            target: msgs::topics::TARGET.into(),
            commands: msgs::topics::commands(controller),
        }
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
        let topic = |node: &mut Node, name: &str, ty, qos| {
            let name = args.topic_name(name)?;
            node.create_topic(&name, ty, &qos)
                .map_err(|e| anyhow::anyhow!("creating topic {name}: {e:?}"))
        };
        Ok(LoopTopics {
            joint_states: topic(
                node,
                &names.joint_states,
                type_name::<JointState>(),
                sensor_data(),
            )?,
            target: topic(node, &names.target, type_name::<PointStamped>(), target())?,
            commands: topic(
                node,
                &names.commands,
                type_name::<Float64MultiArray>(),
                commands(),
            )?,
        })
    }
}

/// An endpoint-creation error with what was being created.
pub fn create_error(what: &str, e: impl std::fmt::Debug) -> anyhow::Error {
    anyhow::anyhow!("creating the {what}: {e:?}")
}

/// `a/b/c` (relative) or `/a/b/c` (absolute) as a ros2-client name.
pub fn parse_name(name: &str) -> anyhow::Result<Name> {
    msgs::topics::check_name(name).context("topic name")?;
    let absolute = name.starts_with('/');
    let trimmed = name.trim_matches('/');
    let (ns, base) = match trimmed.rsplit_once('/') {
        Some((ns, base)) => (ns, base),
        None => ("", trimmed),
    };
    let ns = match (absolute, ns.is_empty()) {
        (true, true) => "/".to_string(),
        (true, false) => format!("/{ns}"),
        (false, _) => ns.to_string(),
    };
    Name::new(&ns, base).map_err(|e| anyhow::anyhow!("topic name {name:?}: {e:?}"))
}

/// The ROS 2 type name of a message, as `MessageTypeName` (`sensor_msgs/msg/JointState` →
/// DDS type `sensor_msgs::msg::dds_::JointState_`).
pub fn type_name<T: RosMessage>() -> MessageTypeName {
    let package = T::TYPE_NAME.split('/').next().unwrap_or_default();
    let name = T::TYPE_NAME.rsplit('/').next().unwrap_or_default();
    MessageTypeName::new(package, name)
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
    fn names_resolve_and_remap() {
        let a = args(&["joint_states:=/robot/joint_states"]);
        assert_eq!(
            a.topic_name("joint_states").unwrap().to_string(),
            "/robot/joint_states"
        );
        assert!(!a.topic_name("target").unwrap().is_absolute());
        let n = a.topic_name("effort_controller/commands").unwrap();
        assert_eq!(n.to_string(), "effort_controller/commands");
        assert!(args(&["nonsense"]).topic_name("target").is_err());
        assert!(parse_name("a//b").is_err());
        assert_eq!(a.domain().unwrap(), 3);
        let mut bad = args(&[]);
        bad.domain_id = Some(250);
        assert!(bad.domain().is_err());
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
