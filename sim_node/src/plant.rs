//! What the simulator core drives: a URDF robot ([`crate::robot`]) or the paper's swimmer
//! ([`crate::swimmer`]), behind one type. The core sees the same few things of either: the
//! coordinates it publishes, the joints it commands (all of a robot's; the swimmer's two, not
//! its free base), their effort limits, one physics step, and the task point (the hand, or the
//! swimmer's centre of mass).

use crate::robot::{Robot, RobotError};
use crate::swimmer::{RapierSwimmer, SwimmerSpec};

/// Which system a task simulates.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantKind {
    /// The task's URDF robot, every joint actuated.
    Urdf,
    /// The swimmer (no URDF): its coordinates are `msgs::robots::SWIMMER_JOINTS`, its two
    /// joints are commanded, and its task is a forward velocity.
    Swimmer {
        spec: SwimmerSpec,
        /// Forward speeds (m/s) random jump targets are drawn from: the policy's training
        /// targets.
        speeds: (f64, f64),
    },
}

/// The system being simulated.
pub(crate) enum Plant {
    Robot(Robot),
    Swimmer(RapierSwimmer),
}

impl Plant {
    /// The published coordinates' names.
    pub fn state_names(&self) -> Vec<String> {
        match self {
            Plant::Robot(r) => r.joint_names(),
            Plant::Swimmer(_) => msgs::robots::SWIMMER_JOINTS.map(String::from).to_vec(),
        }
    }

    /// Where each commanded joint is among the published coordinates.
    pub fn actuated(&self) -> Vec<usize> {
        match self {
            Plant::Robot(r) => (0..r.joints().len()).collect(),
            Plant::Swimmer(_) => {
                (msgs::robots::SWIMMER_BASE_DOF..msgs::robots::SWIMMER_JOINTS.len()).collect()
            }
        }
    }

    /// Each commanded joint's effort limit (N·m or N).
    pub fn efforts(&self) -> Vec<f64> {
        match self {
            Plant::Robot(r) => r.joints().iter().map(|j| j.effort).collect(),
            Plant::Swimmer(_) => vec![msgs::robots::SWIMMER.joint_effort; 2],
        }
    }

    pub fn positions(&self) -> Vec<f64> {
        match self {
            Plant::Robot(r) => r.positions(),
            Plant::Swimmer(s) => s.positions(),
        }
    }

    pub fn velocities(&self) -> Vec<f64> {
        match self {
            Plant::Robot(r) => r.velocities(),
            Plant::Swimmer(s) => s.velocities(),
        }
    }

    pub fn set_state(&mut self, q: &[f64], v: &[f64]) -> Result<(), RobotError> {
        match self {
            Plant::Robot(r) => r.set_state(q, v),
            Plant::Swimmer(s) => s.set_state(q, v).ok_or(RobotError::WrongLength {
                want: msgs::robots::SWIMMER_JOINTS.len(),
                got: q.len().min(v.len()),
            }),
        }
    }

    /// The commanded joints' torques, held until the next call.
    pub fn set_torques(&mut self, tau: &[f64]) -> Result<(), RobotError> {
        match self {
            Plant::Robot(r) => r.set_torques(tau),
            Plant::Swimmer(s) => match tau {
                [front, rear] => {
                    s.set_torques(*front, *rear);
                    Ok(())
                }
                _ => Err(RobotError::WrongLength {
                    want: 2,
                    got: tau.len(),
                }),
            },
        }
    }

    pub fn step(&mut self) {
        match self {
            Plant::Robot(r) => r.step(),
            Plant::Swimmer(s) => s.step(),
        }
    }

    /// The task point (m): a point fixed to a robot link, or the swimmer's centre of mass.
    pub fn point(&self, link: &str, offset: [f64; 3]) -> Result<[f64; 3], RobotError> {
        match self {
            Plant::Robot(r) => r.point(link, offset),
            Plant::Swimmer(s) => Ok(s.centre_of_mass()),
        }
    }

    /// The URDF robot, for what only it has (frames, mass and damping scales).
    pub fn robot(&self) -> Option<&Robot> {
        match self {
            Plant::Robot(r) => Some(r),
            Plant::Swimmer(_) => None,
        }
    }

    pub fn robot_mut(&mut self) -> Option<&mut Robot> {
        match self {
            Plant::Robot(r) => Some(r),
            Plant::Swimmer(_) => None,
        }
    }
}
