//! The deployed controller: loads a policy file, reads the robot's joint states and the task
//! target, publishes torque commands.
//!
//! - [`controller`]: the transport-free core (inputs checked by name, watchdog, hot swap);
//! - [`reload`]: watching the policy file and validating replacements;
//! - [`zenoh_front`]: the zenoh front end.

pub mod controller;
pub mod reload;
pub mod ros2_front;
#[doc(hidden)]
pub mod testing;
pub mod zenoh_front;
