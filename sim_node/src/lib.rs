//! The stand-in robot: a rapier simulation of a URDF robot that publishes joint states, obeys
//! torque commands and moves the reach target the way a person would drag it.
//!
//! - [`robot`]: URDF → rapier multibody, exact joint torques, damping, limits;
//! - [`targets`]: target sources (fixed, circle, figure-eight, random jumps, external);
//! - [`sim`]: the simulator core, a plain struct with no network: commands in (validated,
//!   counted, held between control updates), state and target out, tracking statistics;
//! - [`zenoh_front`]: the zenoh front end with its lockstep and real-time clocks.

pub mod robot;
pub mod sim;
pub mod targets;
pub mod zenoh_front;
