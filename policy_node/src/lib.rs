//! The deployed controller: loads a policy file, reads the robot's joint states and the task
//! target, publishes torque commands.
//!
//! - [`controller`]: the transport-free core (inputs checked by name, watchdog, hot swap);
//! - [`reload`]: watching the policy file and validating replacements;
//! - [`output`]: newest command first, stale ones dropped; the shared lock;
//! - [`watchdog`]: when the safe output is due (both front ends' watchdog tasks);
//! - [`zenoh_front`], [`ros2_front`]: the zenoh and ROS 2 front ends.

pub mod controller;
pub mod output;
pub mod reload;
pub mod ros2_front;
pub mod target_velocity;
#[doc(hidden)]
pub mod testing;
pub mod watchdog;
pub mod zenoh_front;
