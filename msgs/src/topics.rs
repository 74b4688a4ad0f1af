//! Topic names, relative to a node's namespace (see `DESIGN.md`, "Contracts").
//!
//! Every topic name is built here, never formatted at a call site.

/// Robot state: `sensor_msgs/msg/JointState`, robot → controller.
pub const JOINT_STATES: &str = "joint_states";
/// Task parameter: `geometry_msgs/msg/PointStamped` (the reach target).
pub const TARGET: &str = "target";

/// Controller output: `std_msgs/msg/Float64MultiArray` on `<controller>/commands`, the topic a
/// ros2_control forward command controller subscribes to.
pub fn commands(controller: &str) -> String {
    format!("{controller}/commands")
}

#[cfg(test)]
mod tests {
    #[test]
    fn commands_topic_follows_ros2_control_naming() {
        assert_eq!(
            super::commands("effort_controller"),
            "effort_controller/commands"
        );
    }
}
