//! Builds a [`Chain`] from a URDF description.
//!
//! Supported: `revolute`, `continuous` and `prismatic` joints (one coordinate each) and `fixed`
//! joints, whose child links are merged into the moving body they hang from (masses, centres of
//! mass and inertias combined by the parallel-axis theorem). `floating`, `planar` and `spherical`
//! joints are refused with an error. Gravity is `(0, 0, −9.81)` in the root link's frame. Joint
//! `<dynamics damping>` becomes viscous damping; `friction` is not modelled. A missing or
//! non-positive `<limit effort>` (or `velocity`) means no such limit.

use std::collections::HashMap;
use std::path::Path;

use super::chain::{Body, Chain, JointKind, TaskPoint};
use super::scalar::{m_mul_m, m_mul_v, rpy_matrix, v_add, IDENTITY3};

/// Why a robot description could not be turned into a model.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    #[error("cannot read URDF {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid URDF: {0}")]
    Parse(String),
    #[error("URDF has {0} root links (links that are no joint's child); expected exactly one")]
    Roots(usize),
    #[error("joint `{joint}` is of type {kind}, which is not supported (revolute, continuous, prismatic and fixed are)")]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint `{joint}` has a zero axis")]
    ZeroAxis { joint: String },
    #[error("link `{0}` named by a joint does not exist")]
    MissingLink(String),
    #[error("task link `{0}` is not a link of this robot")]
    MissingTaskLink(String),
    #[error("link `{0}` has a negative mass or a non-finite inertial value")]
    BadInertial(String),
}

/// Reads a URDF file; `task_link` is the link whose origin is the task point (hand or tip).
pub fn load_urdf(path: &Path, task_link: &str) -> Result<Chain, UrdfError> {
    let xml = std::fs::read_to_string(path).map_err(|source| UrdfError::Read {
        path: path.display().to_string(),
        source,
    })?;
    load_urdf_str(&xml, task_link)
}

/// A link's frame relative to the moving body it is fixed to.
#[derive(Clone)]
struct Frame {
    body: Option<usize>,
    rot: [[f64; 3]; 3],
    pos: [f64; 3],
}

/// Parses URDF text; see [`load_urdf`].
pub fn load_urdf_str(xml: &str, task_link: &str) -> Result<Chain, UrdfError> {
    let robot = urdf_rs::read_from_string(xml).map_err(|e| UrdfError::Parse(e.to_string()))?;
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for j in &robot.joints {
        for l in [&j.parent.link, &j.child.link] {
            if !links.contains_key(l.as_str()) {
                return Err(UrdfError::MissingLink(l.clone()));
            }
        }
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !robot.joints.iter().any(|j| j.child.link == *n))
        .collect();
    if roots.len() != 1 {
        return Err(UrdfError::Roots(roots.len()));
    }

    let mut frames: HashMap<String, Frame> = HashMap::new();
    frames.insert(
        roots[0].to_string(),
        Frame {
            body: None,
            rot: IDENTITY3,
            pos: [0.0; 3],
        },
    );
    let mut bodies: Vec<Body> = Vec::new();
    // Breadth-first from the root, so that parents come before children.
    let mut queue = vec![roots[0].to_string()];
    let mut head = 0;
    while head < queue.len() {
        let parent_link = queue[head].clone();
        head += 1;
        let pf = frames[&parent_link].clone();
        for j in robot.joints.iter().filter(|j| j.parent.link == parent_link) {
            let o_rot = rpy_matrix(j.origin.rpy.0);
            let o_pos = j.origin.xyz.0;
            // The joint frame expressed in the parent's body frame.
            let rot = m_mul_m(&pf.rot, &o_rot);
            let pos = v_add(pf.pos, m_mul_v(&pf.rot, o_pos));
            let kind = match j.joint_type {
                urdf_rs::JointType::Fixed => None,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    Some(JointKind::Revolute)
                }
                urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
                ref other => {
                    return Err(UrdfError::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            };
            let child_frame = match kind {
                None => Frame {
                    body: pf.body,
                    rot,
                    pos,
                },
                Some(kind) => {
                    let a = j.axis.xyz.0;
                    let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
                    if norm.is_nan() || norm <= 1e-12 || !norm.is_finite() {
                        return Err(UrdfError::ZeroAxis {
                            joint: j.name.clone(),
                        });
                    }
                    let limits = if j.joint_type == urdf_rs::JointType::Continuous {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (j.limit.lower, j.limit.upper)
                    };
                    let effort = if j.limit.effort > 0.0 {
                        j.limit.effort
                    } else {
                        f64::INFINITY
                    };
                    bodies.push(Body {
                        joint: j.name.clone(),
                        parent: pf.body,
                        kind,
                        axis: [a[0] / norm, a[1] / norm, a[2] / norm],
                        rot_tree: rot,
                        pos_tree: pos,
                        mass: 0.0,
                        com: [0.0; 3],
                        inertia: [[0.0; 3]; 3],
                        damping: j.dynamics.as_ref().map_or(0.0, |d| d.damping),
                        effort,
                        limits,
                        velocity: if j.limit.velocity > 0.0 {
                            j.limit.velocity
                        } else {
                            f64::INFINITY
                        },
                    });
                    Frame {
                        body: Some(bodies.len() - 1),
                        rot: IDENTITY3,
                        pos: [0.0; 3],
                    }
                }
            };
            frames.insert(j.child.link.clone(), child_frame);
            queue.push(j.child.link.clone());
        }
    }

    // Lump each link's inertial into the body it belongs to.
    for link in &robot.links {
        let Some(frame) = frames.get(&link.name) else {
            continue; // unreachable links cannot exist with a single root; keep it total anyway
        };
        let Some(bi) = frame.body else {
            continue; // part of the fixed base
        };
        let ine = &link.inertial;
        let m = ine.mass.value;
        let i = &ine.inertia;
        let vals = [m, i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
        if m < 0.0 || vals.iter().any(|v| !v.is_finite()) {
            return Err(UrdfError::BadInertial(link.name.clone()));
        }
        if m == 0.0 {
            continue;
        }
        let r_in = m_mul_m(&frame.rot, &rpy_matrix(ine.origin.rpy.0));
        let c = v_add(frame.pos, m_mul_v(&frame.rot, ine.origin.xyz.0));
        let i_local = [
            [i.ixx, i.ixy, i.ixz],
            [i.ixy, i.iyy, i.iyz],
            [i.ixz, i.iyz, i.izz],
        ];
        // R I Rᵀ: the link's inertia about its own COM, in body axes.
        let mut i_body = [[0.0; 3]; 3];
        for (a, row) in i_body.iter_mut().enumerate() {
            for (b, x) in row.iter_mut().enumerate() {
                for k in 0..3 {
                    for l in 0..3 {
                        *x += r_in[a][k] * i_local[k][l] * r_in[b][l];
                    }
                }
            }
        }
        add_inertia(&mut bodies[bi], m, c, i_body);
    }

    let tf = frames
        .get(task_link)
        .ok_or_else(|| UrdfError::MissingTaskLink(task_link.to_string()))?;
    let task_point = TaskPoint {
        body: tf.body,
        offset: tf.pos,
    };
    Ok(Chain::new(
        robot.name.clone(),
        bodies,
        [0.0, 0.0, -9.81],
        task_point,
    ))
}

/// Adds a point-mass-plus-inertia `(m, c, i_c)` to a body (parallel-axis theorem).
fn add_inertia(b: &mut Body, m: f64, c: [f64; 3], i_c: [[f64; 3]; 3]) {
    let m0 = b.mass;
    let mt = m0 + m;
    let com: [f64; 3] = std::array::from_fn(|k| (m0 * b.com[k] + m * c[k]) / mt);
    // Shift both inertias to the new COM: I + m (|d|² 1 − d dᵀ).
    let shift = |mass: f64, d: [f64; 3]| -> [[f64; 3]; 3] {
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        std::array::from_fn(|r| {
            std::array::from_fn(|s| mass * ((if r == s { d2 } else { 0.0 }) - d[r] * d[s]))
        })
    };
    let d0: [f64; 3] = std::array::from_fn(|k| b.com[k] - com[k]);
    let d1: [f64; 3] = std::array::from_fn(|k| c[k] - com[k]);
    let s0 = shift(m0, d0);
    let s1 = shift(m, d1);
    for r in 0..3 {
        for s in 0..3 {
            b.inertia[r][s] += s0[r][s] + i_c[r][s] + s1[r][s];
        }
    }
    b.mass = mt;
    b.com = com;
}
