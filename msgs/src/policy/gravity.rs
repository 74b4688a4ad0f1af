//! Gravity compensation carried in a policy file: the command is the network's output plus the
//! holding torque `g(q)` of a tree of rigid bodies, so that the network learns only what moves
//! the robot and not the large, pose-dependent torque that holds it up.
//!
//! `g(q) = ∂V/∂q` with `V = −Σ_k m_k γ·c_k` (γ the gravity vector, `c_k` body `k`'s centre of
//! mass): the generalized force that holds the robot still, equal to the inverse dynamics at
//! rest. With `M_i`, `C_i` the mass and the mass-weighted centre (`Σ m_k c_k`) of the subtree
//! below joint `i`, `a_i` its world axis and `o_i` its world origin,
//! `w_i = a_i × (C_i − M_i o_i)` for a revolute joint and `M_i a_i` for a prismatic one, and
//! `g_i = −γ·w_i`. The Jacobian in closed form: for `j` on the path from the base to `i`
//! (itself included), `∂g_i/∂q_j = −γ·(a_j × w_i)` if `j` is revolute and 0 if prismatic (the
//! subtree turns, or slides, as one); `∂g_j/∂q_i` is the same number (the Hessian of `V` is
//! symmetric); every other entry is 0.

use serde::{Deserialize, Serialize};

use super::kinematics::{axis_angle, frame_error, mat_mul, mat_vec, JointType};

/// The most bodies a gravity model may have.
pub const MAX_GRAVITY_BODIES: usize = 1024;

/// One body of the tree: the joint that moves it, where that joint sits in its parent body, and
/// the body's mass and centre of mass (every link rigidly fixed to it included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GravityBody {
    /// The joint that moves this body; its position is the state entry of this name.
    pub joint: String,
    #[serde(rename = "type")]
    pub kind: JointType,
    /// Index of the parent body in `bodies` (earlier in the list), `None` for the fixed base.
    pub parent: Option<usize>,
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Joint frame origin in the parent body's frame.
    pub translation: [f64; 3],
    /// Joint frame orientation in the parent body's frame (row-major rotation matrix).
    pub rotation: [[f64; 3]; 3],
    /// Mass (kg), at least 0.
    pub mass: f64,
    /// Centre of mass in the body frame (the joint frame after the joint's motion).
    pub com: [f64; 3],
}

/// A tree of rigid bodies under gravity, parents before children.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GravityModel {
    /// Gravity in the base frame (m/s²), e.g. `[0, 0, −9.81]`.
    pub gravity: [f64; 3],
    pub bodies: Vec<GravityBody>,
}

/// Buffers for [`GravityModel::torques`]: one allocation, reused every control period.
#[derive(Debug, Clone)]
pub struct GravityScratch {
    rot: Vec<[[f64; 3]; 3]>,
    pos: Vec<[f64; 3]>,
    origin: Vec<[f64; 3]>,
    axis: Vec<[f64; 3]>,
    mass: Vec<f64>,
    moment: Vec<[f64; 3]>,
    w: Vec<[f64; 3]>,
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl GravityModel {
    /// Checks the tree: parents before children, unique joint names, unit axes, finite numbers,
    /// masses at least 0.
    pub fn validate(&self) -> Result<(), String> {
        if self.bodies.is_empty() {
            return Err("gravity compensation has no bodies".into());
        }
        if self.bodies.len() > MAX_GRAVITY_BODIES {
            return Err(format!(
                "gravity compensation has {} bodies, at most {MAX_GRAVITY_BODIES} are allowed",
                self.bodies.len()
            ));
        }
        if !self.gravity.iter().all(|x| x.is_finite()) {
            return Err("gravity compensation: gravity is not finite".into());
        }
        let mut seen = std::collections::HashSet::new();
        for (i, b) in self.bodies.iter().enumerate() {
            let name = &b.joint;
            if name.is_empty() || !seen.insert(name) {
                return Err(format!(
                    "gravity compensation: joint `{name}` is empty or listed twice"
                ));
            }
            if let Some(p) = b.parent {
                if p >= i {
                    return Err(format!(
                        "gravity compensation: the parent of `{name}` ({p}) does not come before it ({i})"
                    ));
                }
            }
            if let Some(why) = frame_error(&b.axis, &b.translation, &b.rotation) {
                return Err(format!("gravity compensation: joint `{name}` has {why}"));
            }
            if !b.com.iter().all(|x| x.is_finite()) {
                return Err(format!(
                    "gravity compensation: body of `{name}` has a non-finite centre of mass"
                ));
            }
            if !(b.mass.is_finite() && b.mass >= 0.0) {
                return Err(format!(
                    "gravity compensation: body of `{name}` has mass {}, not a finite number at least 0",
                    b.mass
                ));
            }
        }
        Ok(())
    }

    /// Buffers for [`GravityModel::torques`].
    pub fn scratch(&self) -> GravityScratch {
        let n = self.bodies.len();
        GravityScratch {
            rot: vec![[[0.0; 3]; 3]; n],
            pos: vec![[0.0; 3]; n],
            origin: vec![[0.0; 3]; n],
            axis: vec![[0.0; 3]; n],
            mass: vec![0.0; n],
            moment: vec![[0.0; 3]; n],
            w: vec![[0.0; 3]; n],
        }
    }

    /// The holding torque `g(q)` (`q` one position per body, in body order) into `tau` and, if
    /// given, its Jacobian `∂g/∂q` into `jac` (row-major `n × n`, overwritten). Allocation-free;
    /// sizes must match the model (checked by the caller).
    pub fn torques(
        &self,
        q: &[f64],
        tau: &mut [f64],
        jac: Option<&mut [f64]>,
        s: &mut GravityScratch,
    ) {
        let n = self.bodies.len();
        debug_assert!(q.len() == n && tau.len() == n);
        // Forward: world frames, joint origins and axes, each body's centre of mass.
        for (i, b) in self.bodies.iter().enumerate() {
            let (parent_rot, parent_pos) = match b.parent {
                None => (
                    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                    [0.0; 3],
                ),
                Some(p) => (s.rot[p], s.pos[p]),
            };
            let t = mat_vec(&parent_rot, b.translation);
            let o = [
                parent_pos[0] + t[0],
                parent_pos[1] + t[1],
                parent_pos[2] + t[2],
            ];
            let joint_rot = mat_mul(&parent_rot, &b.rotation);
            let a = mat_vec(&joint_rot, b.axis);
            let (rot, pos) = match b.kind {
                JointType::Revolute => (mat_mul(&joint_rot, &axis_angle(b.axis, q[i])), o),
                JointType::Prismatic => (
                    joint_rot,
                    [o[0] + a[0] * q[i], o[1] + a[1] * q[i], o[2] + a[2] * q[i]],
                ),
            };
            s.rot[i] = rot;
            s.origin[i] = o;
            s.axis[i] = a;
            s.pos[i] = pos;
            let c = mat_vec(&rot, b.com);
            s.mass[i] = b.mass;
            s.moment[i] = [
                b.mass * (pos[0] + c[0]),
                b.mass * (pos[1] + c[1]),
                b.mass * (pos[2] + c[2]),
            ];
        }
        // Backward: subtree masses and mass-weighted centres.
        for i in (0..n).rev() {
            if let Some(p) = self.bodies[i].parent {
                s.mass[p] += s.mass[i];
                let m = s.moment[i];
                s.moment[p] = [
                    s.moment[p][0] + m[0],
                    s.moment[p][1] + m[1],
                    s.moment[p][2] + m[2],
                ];
            }
        }
        let gamma = self.gravity;
        for i in 0..n {
            let (m, c, o, a) = (s.mass[i], s.moment[i], s.origin[i], s.axis[i]);
            s.w[i] = match self.bodies[i].kind {
                JointType::Revolute => {
                    cross(a, [c[0] - m * o[0], c[1] - m * o[1], c[2] - m * o[2]])
                }
                JointType::Prismatic => [m * a[0], m * a[1], m * a[2]],
            };
            tau[i] = -dot(gamma, s.w[i]);
        }
        if let Some(jac) = jac {
            debug_assert_eq!(jac.len(), n * n);
            jac.iter_mut().for_each(|x| *x = 0.0);
            for i in 0..n {
                let mut j = Some(i);
                while let Some(k) = j {
                    if self.bodies[k].kind == JointType::Revolute {
                        let d = -dot(gamma, cross(s.axis[k], s.w[i]));
                        jac[i * n + k] = d;
                        jac[k * n + i] = d;
                    }
                    j = self.bodies[k].parent;
                }
            }
        }
    }
}
