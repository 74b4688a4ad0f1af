//! Topic names, relative to a node's namespace (see `DESIGN.md`, "Contracts").
//!
//! Every topic name is built here, never formatted at a call site.

/// Robot state: `sensor_msgs/msg/JointState`, robot → controller.
pub const JOINT_STATES: &str = "joint_states";
/// Task parameter: `geometry_msgs/msg/PointStamped` (the reach target).
pub const TARGET: &str = "target";
/// Task parameter: `geometry_msgs/msg/TwistStamped` (a target velocity, its linear part: the
/// swimmer's).
pub const TARGET_VELOCITY: &str = "target_velocity";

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

/// The longest fully qualified topic name rmw accepts (`RMW_TOPIC_MAX_NAME_LENGTH`: the RTPS
/// limit of 255 characters less 8 reserved for the `rt/`, `rq/`, `rr/` prefixes and suffixes).
pub const MAX_TOPIC_NAME_LENGTH: usize = 247;

/// The DDS topic prefix of ROS 2 topics ("Topic and Service name mapping to DDS").
pub const DDS_TOPIC_PREFIX: &str = "rt";

fn name_error(name: &str, why: &'static str) -> NameError {
    NameError {
        name: name.to_string(),
        why,
    }
}

/// Checks one `/`-separated token of a ROS 2 name: ASCII letters, digits, `_`, not starting with
/// a digit, no repeated `_` (the design article's rule, which ros2-client also enforces).
fn check_token(name: &str, token: &str) -> Result<(), NameError> {
    if token.is_empty() {
        return Err(name_error(name, "empty token (`//`, or a trailing `/`)"));
    }
    if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(name_error(
            name,
            "only ASCII letters, digits, `_` and `/` are allowed",
        ));
    }
    if token.starts_with(|c: char| c.is_ascii_digit()) {
        return Err(name_error(name, "a token may not start with a digit"));
    }
    if token.contains("__") {
        return Err(name_error(
            name,
            "repeated underscores (`__`) are not allowed",
        ));
    }
    Ok(())
}

/// Checks a fully qualified topic name (what `rmw_validate_full_topic_name` accepts): absolute,
/// no trailing `/`, valid tokens, at most [`MAX_TOPIC_NAME_LENGTH`] characters.
pub fn check_fully_qualified(name: &str) -> Result<(), NameError> {
    let Some(rest) = name.strip_prefix('/') else {
        return Err(name_error(name, "a fully qualified name starts with `/`"));
    };
    if rest.is_empty() {
        return Err(name_error(name, "a topic name may not be empty"));
    }
    if name.len() > MAX_TOPIC_NAME_LENGTH {
        return Err(name_error(name, "longer than 247 characters"));
    }
    rest.split('/').try_for_each(|t| check_token(name, t))
}

/// The node a name is resolved for: its base name and its namespace (`/` for the root, else
/// `/a/b` without a trailing slash, as `ros2-client`'s `NodeName` holds it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeScope {
    pub name: String,
    pub namespace: String,
}

impl NodeScope {
    /// `namespace` may be given with or without slashes (`robot1`, `/robot1/`, ``, `/`).
    pub fn new(namespace: &str, name: &str) -> Result<NodeScope, NameError> {
        check_name(namespace)?;
        check_token(name, name)?;
        let ns = namespace.trim_matches('/');
        ns.split('/')
            .filter(|t| !t.is_empty())
            .try_for_each(|t| check_token(namespace, t))?;
        Ok(NodeScope {
            name: name.to_string(),
            namespace: format!("/{ns}"),
        })
    }

    /// The node's fully qualified name: `/node` in the root namespace, else `/ns/node`.
    pub fn fully_qualified_name(&self) -> String {
        match self.namespace.as_str() {
            "/" => format!("/{}", self.name),
            ns => format!("{ns}/{}", self.name),
        }
    }

    /// Expands a topic name to its fully qualified form, as `rcl_expand_topic_name` does:
    /// `~` is the node's fully qualified name (a private name, `~` or `~/rest`), and a
    /// relative name is put in the node's namespace (`joint_states` in `/` → `/joint_states`, in `/robot1` →
    /// `/robot1/joint_states`). The result is checked with [`check_fully_qualified`].
    pub fn expand(&self, topic: &str) -> Result<String, NameError> {
        if topic.is_empty() {
            return Err(name_error(topic, "a topic name may not be empty"));
        }
        if topic.contains(['{', '}']) {
            return Err(name_error(
                topic,
                "substitutions ({node}, {ns}) are not supported: write the name out",
            ));
        }
        if topic.chars().skip(1).any(|c| c == '~') {
            return Err(name_error(topic, "`~` is allowed only at the start"));
        }
        let full = match topic.strip_prefix('~') {
            Some(rest) if rest.is_empty() || rest.starts_with('/') => {
                format!("{}{rest}", self.fully_qualified_name())
            }
            Some(_) => {
                return Err(name_error(
                    topic,
                    "`~` must be followed by `/` or end the name",
                ));
            }
            None if topic.starts_with('/') => topic.to_string(),
            None if self.namespace == "/" => format!("/{topic}"),
            None => format!("{}/{topic}", self.namespace),
        };
        check_fully_qualified(&full)?;
        Ok(full)
    }

    /// The fully qualified name of `topic` after the remapping `rules`, as rcl resolves it:
    /// the name is expanded; each rule that applies to this node (no node prefix, or this
    /// node's name) has its `from` expanded the same way and, if equal, its `to` expanded
    /// gives the result; the first matching rule wins (`rcl_remap_topic_name`).
    pub fn resolve(&self, topic: &str, rules: &[RemapRule]) -> Result<String, NameError> {
        let full = self.expand(topic)?;
        for rule in rules {
            if rule.node.as_ref().is_some_and(|n| *n != self.name) {
                continue;
            }
            if self.expand(&rule.from)? == full {
                return self.expand(&rule.to);
            }
        }
        Ok(full)
    }
}

/// The DDS topic of a fully qualified ROS 2 topic name: `rt` + the name
/// (`/joint_states` → `rt/joint_states`).
pub fn dds_topic_name(fully_qualified: &str) -> Result<String, NameError> {
    check_fully_qualified(fully_qualified)?;
    Ok(format!("{DDS_TOPIC_PREFIX}{fully_qualified}"))
}

/// A remapping rule `FROM:=TO` or `NODE:FROM:=TO` (applies only to the node named `NODE`), as on
/// a ROS 2 command line after `-r`. Names are checked when the rule is used, against the node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemapRule {
    pub node: Option<String>,
    pub from: String,
    pub to: String,
}

impl RemapRule {
    pub fn parse(rule: &str) -> Result<RemapRule, NameError> {
        let Some((lhs, to)) = rule.split_once(":=") else {
            return Err(name_error(rule, "a remapping rule is FROM:=TO"));
        };
        let (node, from) = match lhs.split_once(':') {
            Some((node, from)) => {
                check_token(rule, node)?;
                (Some(node.to_string()), from)
            }
            None => (None, lhs),
        };
        if from.starts_with("__") {
            return Err(name_error(
                rule,
                "__node, __ns and other special rules are not supported here: use --node-name \
                 and --namespace",
            ));
        }
        if from.is_empty() || to.is_empty() {
            return Err(name_error(
                rule,
                "both sides of a remapping rule must be names",
            ));
        }
        Ok(RemapRule {
            node,
            from: from.to_string(),
            to: to.to_string(),
        })
    }
}

/// (input name, node namespace, node name, remapping rules) → fully qualified name. The cases
/// follow the ROS 2 design articles "Topic and Service name mapping to DDS" (its expansion
/// table: node `my_node` in `/my_ns`) and "Remapping Names" (first match wins, both sides
/// expanded in the node's namespace, node-specific rules). Walked by the tests here and by
/// `transport::ros2`'s test of the DDS names ros2-client creates.
#[doc(hidden)]
pub const RESOLUTION_CASES: &[(&str, &str, &str, &[&str], &str)] = &[
    // the bug of issue 11: relative names in the root namespace
    ("joint_states", "", "policy_node", &[], "/joint_states"),
    ("target", "/", "policy_node", &[], "/target"),
    (
        "effort_controller/commands",
        "",
        "policy_node",
        &[],
        "/effort_controller/commands",
    ),
    // nested namespaces
    (
        "joint_states",
        "robot1",
        "sim_node",
        &[],
        "/robot1/joint_states",
    ),
    (
        "effort_controller/commands",
        "/a/b/",
        "sim_node",
        &[],
        "/a/b/effort_controller/commands",
    ),
    // absolute names ignore the namespace
    ("/joint_states", "robot1", "n", &[], "/joint_states"),
    ("/x/target", "", "n", &[], "/x/target"),
    // the design article's table (node my_node in /my_ns)
    ("ping", "/my_ns", "my_node", &[], "/my_ns/ping"),
    ("/ping", "/my_ns", "my_node", &[], "/ping"),
    ("~", "/my_ns", "my_node", &[], "/my_ns/my_node"),
    ("~/ping", "/my_ns", "my_node", &[], "/my_ns/my_node/ping"),
    ("~/ping", "", "my_node", &[], "/my_node/ping"),
    // remapping: relative rule in the root namespace
    (
        "joint_states",
        "",
        "policy_node",
        &["joint_states:=/robot/joint_states"],
        "/robot/joint_states",
    ),
    // the rule's FROM given absolute matches the expanded name
    (
        "joint_states",
        "",
        "policy_node",
        &["/joint_states:=states"],
        "/states",
    ),
    // both sides expand in the node's namespace
    (
        "joint_states",
        "robot1",
        "policy_node",
        &["joint_states:=states"],
        "/robot1/states",
    ),
    // an absolute FROM outside the namespace does not match
    (
        "joint_states",
        "robot1",
        "policy_node",
        &["/joint_states:=/other"],
        "/robot1/joint_states",
    ),
    (
        "joint_states",
        "robot1",
        "policy_node",
        &["/robot1/joint_states:=/other"],
        "/other",
    ),
    // first matching rule wins, rules are not chained
    ("target", "", "n", &["target:=a", "target:=b", "a:=c"], "/a"),
    // node-specific rules
    (
        "target",
        "",
        "policy_node",
        &["sim_node:target:=/wrong", "policy_node:target:=/right"],
        "/right",
    ),
    // private replacement
    (
        "effort_controller/commands",
        "/arm",
        "policy_node",
        &["effort_controller/commands:=~/out"],
        "/arm/policy_node/out",
    ),
    // a rule for another topic leaves the name alone
    ("target", "", "n", &["joint_states:=/js"], "/target"),
];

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

    fn scope(ns: &str, node: &str) -> NodeScope {
        NodeScope::new(ns, node).unwrap()
    }

    fn rules(r: &[&str]) -> Vec<RemapRule> {
        r.iter().map(|r| RemapRule::parse(r).unwrap()).collect()
    }

    #[test]
    fn names_resolve_as_rcl_resolves_them() {
        for (name, ns, node, remap, want) in RESOLUTION_CASES {
            let got = scope(ns, node).resolve(name, &rules(remap)).unwrap();
            assert_eq!(got, *want, "{name:?} in {ns:?} ({node}) with {remap:?}");
            assert_eq!(
                dds_topic_name(&got).unwrap(),
                format!("rt{want}"),
                "one slash after rt"
            );
        }
    }

    #[test]
    fn node_scope_normalizes_namespaces() {
        assert_eq!(scope("", "n").namespace, "/");
        assert_eq!(scope("/", "n").namespace, "/");
        assert_eq!(scope("a/b/", "n").namespace, "/a/b");
        assert_eq!(scope("/a", "n").fully_qualified_name(), "/a/n");
        assert_eq!(scope("", "n").fully_qualified_name(), "/n");
        assert!(NodeScope::new("a//b", "n").is_err());
        assert!(NodeScope::new("a", "1n").is_err());
        assert!(NodeScope::new("a", "n/m").is_err());
    }

    #[test]
    fn bad_topic_names_and_rules_are_refused() {
        let s = scope("/ns", "node");
        for bad in [
            "", "/", "a//b", "a/", "1a", "a b", "~x", "a/~", "{node}/x", "a__b", "ä",
        ] {
            assert!(s.expand(bad).is_err(), "{bad:?} accepted");
        }
        assert!(s.expand(&"a".repeat(300)).is_err());
        for bad in ["nonsense", "a:=", ":=b", "__ns:=/x", "__node:=x", "1n:a:=b"] {
            assert!(RemapRule::parse(bad).is_err(), "rule {bad:?} accepted");
        }
        // a rule whose replacement is invalid is refused when it matches
        assert!(s.resolve("a", &rules(&["a:=b//c"])).is_err());
        assert!(dds_topic_name("relative").is_err());
    }
}
