//! Topic names, relative to a node's namespace (see `DESIGN.md`, "Contracts").
//!
//! Every topic name is built here, never formatted at a call site.

/// Robot state: `sensor_msgs/msg/JointState`, robot → controller.
pub const JOINT_STATES: &str = "joint_states";
/// Task parameter: `geometry_msgs/msg/PointStamped` (the reach target).
pub const TARGET: &str = "target";

/// The controller name the nodes use unless told otherwise: ros2_control's usual name for a
/// forward command controller of joint efforts.
pub const DEFAULT_CONTROLLER: &str = "effort_controller";

/// Request topic of `policy_node`'s policy reload (over zenoh, a queryable; the reply says
/// whether the new file was accepted).
pub const RELOAD: &str = "policy_node/reload";

/// Why a namespace or topic name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid name {name:?}: {why}")]
pub struct NameError {
    pub name: String,
    pub why: &'static str,
}

/// Checks a ROS 2 name (namespace or topic): `/`-separated tokens of ASCII letters, digits and
/// underscores, no token starting with a digit, no empty token inside. A leading or trailing `/`
/// is allowed and ignored. The empty name is the root namespace.
pub fn check_name(name: &str) -> Result<(), NameError> {
    let err = |why| NameError {
        name: name.to_string(),
        why,
    };
    let trimmed = name.trim_matches('/');
    if trimmed.is_empty() {
        return Ok(());
    }
    for token in trimmed.split('/') {
        if token.is_empty() {
            return Err(err("empty token (`//`)"));
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(err("only ASCII letters, digits, `_` and `/` are allowed"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(err("a token may not start with a digit"));
        }
    }
    Ok(())
}

/// The zenoh key expression of `topic` under `namespace`: the ROS 2 name without its leading
/// slash (`/robot1` + `joint_states` → `robot1/joint_states`). This is the one place a key is
/// derived from a topic; both nodes and the tests go through it.
pub fn key_expr(namespace: &str, topic: &str) -> Result<String, NameError> {
    check_name(namespace)?;
    check_name(topic)?;
    let ns = namespace.trim_matches('/');
    let topic = topic.trim_matches('/');
    if topic.is_empty() {
        return Err(NameError {
            name: topic.to_string(),
            why: "a topic name may not be empty",
        });
    }
    Ok(if ns.is_empty() {
        topic.to_string()
    } else {
        format!("{ns}/{topic}")
    })
}

/// Controller output: `std_msgs/msg/Float64MultiArray` on `<controller>/commands`, the topic a
/// ros2_control forward command controller subscribes to.
pub fn commands(controller: &str) -> String {
    format!("{controller}/commands")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_expressions_join_namespace_and_topic() {
        assert_eq!(key_expr("", JOINT_STATES).unwrap(), "joint_states");
        assert_eq!(key_expr("/", TARGET).unwrap(), "target");
        assert_eq!(
            key_expr("/robot1/", &commands(DEFAULT_CONTROLLER)).unwrap(),
            "robot1/effort_controller/commands"
        );
        assert_eq!(key_expr("a/b", "c").unwrap(), "a/b/c");
    }

    #[test]
    fn bad_names_are_refused() {
        for bad in ["a//b", "a b", "robot*", "1robot", "ns/$x", "x/**"] {
            assert!(key_expr(bad, JOINT_STATES).is_err(), "{bad:?} accepted");
            assert!(key_expr("", bad).is_err(), "topic {bad:?} accepted");
        }
        assert!(key_expr("ns", "").is_err());
    }

    #[test]
    fn commands_topic_follows_ros2_control_naming() {
        assert_eq!(
            super::commands("effort_controller"),
            "effort_controller/commands"
        );
    }
}
