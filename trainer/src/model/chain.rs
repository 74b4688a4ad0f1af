//! A fixed-base rigid-body tree and its recursive Newton–Euler inverse dynamics.
//!
//! Spatial-vector formulation (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 5) written
//! with plain 3-vectors: every body carries its angular and linear parts in its own frame.

use super::scalar::*;
use super::Model;

/// How a body moves relative to its parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis` (URDF `revolute` and `continuous`).
    Revolute,
    /// Translation along `axis` (URDF `prismatic`).
    Prismatic,
}

/// One moving body with the joint that connects it to its parent.
#[derive(Debug, Clone)]
pub struct Body {
    /// Name of the joint (a URDF joint name).
    pub joint: String,
    /// Parent body, `None` for a body attached to the fixed base.
    pub parent: Option<usize>,
    pub kind: JointKind,
    /// Unit joint axis in the joint (= body) frame.
    pub axis: [f64; 3],
    /// Orientation of the joint frame in the parent body frame at `q = 0`.
    pub rot_tree: [[f64; 3]; 3],
    /// Origin of the joint frame in the parent body frame.
    pub pos_tree: [f64; 3],
    /// Mass (kg) of the body and every link fixed to it.
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: [f64; 3],
    /// Rotational inertia about the centre of mass, in the body frame.
    pub inertia: [[f64; 3]; 3],
    /// Viscous joint damping (N·m·s/rad or N·s/m).
    pub damping: f64,
    /// Effort limit (N·m or N).
    pub effort: f64,
    /// Position limits.
    pub limits: (f64, f64),
    /// Speed limit (rad/s or m/s).
    pub velocity: f64,
}

/// A point rigidly attached to one body (or to the base), e.g. the hand.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskPoint {
    /// Body the point is fixed to; `None` for the base.
    pub body: Option<usize>,
    /// Position in that body's frame.
    pub offset: [f64; 3],
}

/// A fixed-base tree of rigid bodies, in topological order (a parent comes before its children).
#[derive(Debug, Clone)]
pub struct Chain {
    pub name: String,
    pub bodies: Vec<Body>,
    /// Gravity in the base frame (m/s²).
    pub gravity: [f64; 3],
    /// The point the task cares about (the hand or the tip).
    pub task_point: TaskPoint,
    names: Vec<String>,
    efforts: Vec<f64>,
    limits: Vec<(f64, f64)>,
}

impl Chain {
    /// Builds a chain; bodies must be in topological order.
    pub fn new(name: String, bodies: Vec<Body>, gravity: [f64; 3], task_point: TaskPoint) -> Self {
        let names = bodies.iter().map(|b| b.joint.clone()).collect();
        let efforts = bodies.iter().map(|b| b.effort).collect();
        let limits = bodies.iter().map(|b| b.limits).collect();
        Chain {
            name,
            bodies,
            gravity,
            task_point,
            names,
            efforts,
            limits,
        }
    }

    /// Orientation and origin of body `i`'s frame in its parent's frame at joint value `q`.
    #[inline]
    fn joint_transform<S: Scalar>(&self, i: usize, q: S) -> (M3<S>, V3<S>) {
        let b = &self.bodies[i];
        let pt: V3<S> = v_c(b.pos_tree);
        let identity = b.rot_tree == IDENTITY3;
        match b.kind {
            JointKind::Revolute => {
                let rj = axis_angle(b.axis, q);
                if identity {
                    (rj, pt)
                } else {
                    (cm_mul_m(&b.rot_tree, &rj), pt)
                }
            }
            JointKind::Prismatic => {
                let d = c_scale(b.axis, q);
                let d = if identity {
                    d
                } else {
                    cm_mul_v(&b.rot_tree, d)
                };
                (m_c(&b.rot_tree), v_add(pt, d))
            }
        }
    }

    /// World orientation and position of every body frame.
    pub fn body_poses<S: Scalar>(&self, q: &[S]) -> Vec<(M3<S>, V3<S>)> {
        let mut poses: Vec<(M3<S>, V3<S>)> = Vec::with_capacity(self.bodies.len());
        for (i, b) in self.bodies.iter().enumerate() {
            let (r, p) = self.joint_transform(i, q[i]);
            let pose = match b.parent {
                None => (r, p),
                Some(pi) => {
                    let (rp, pp) = &poses[pi];
                    (m_mul_m(rp, &r), v_add(*pp, m_mul_v(rp, p)))
                }
            };
            poses.push(pose);
        }
        poses
    }

    /// World position of a point fixed to a body.
    pub fn point_position<S: Scalar>(&self, q: &[S], point: &TaskPoint) -> V3<S> {
        let Some(body) = point.body else {
            return v_c(point.offset);
        };
        // Walk from the body up to the root, transforming the point into each parent frame.
        let mut x: V3<S> = v_c(point.offset);
        let mut i = Some(body);
        while let Some(bi) = i {
            let (r, p) = self.joint_transform(bi, q[bi]);
            x = v_add(p, m_mul_v(&r, x));
            i = self.bodies[bi].parent;
        }
        x
    }
}

impl Model for Chain {
    fn dof(&self) -> usize {
        self.bodies.len()
    }

    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn effort_limits(&self) -> &[f64] {
        &self.efforts
    }

    fn position_limits(&self) -> &[(f64, f64)] {
        &self.limits
    }

    fn task_point<S: Scalar>(&self, q: &[S]) -> [S; 3] {
        self.point_position(q, &self.task_point)
    }

    fn velocity_limits(&self) -> Vec<f64> {
        self.bodies.iter().map(|b| b.velocity).collect()
    }

    fn joint_damping(&self, i: usize) -> f64 {
        self.bodies[i].damping
    }

    /// Recursive Newton–Euler: τ = M(q) q̈ + c(q, q̇) + g(q).
    fn inverse_dynamics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S], tau: &mut [S]) {
        let n = self.bodies.len();
        debug_assert!(q.len() == n && v.len() == n && a.len() == n && tau.len() == n);
        // The base accelerates upward at g: gravity acts on every body through the recursion.
        let base_acc: V3<S> = v_c([-self.gravity[0], -self.gravity[1], -self.gravity[2]]);
        // One allocation per call; every entry is written before it is read.
        let mut st: Vec<RneaBody<S>> = Vec::with_capacity(n);
        for i in 0..n {
            let b = &self.bodies[i];
            // R: body orientation in the parent, p: body origin in parent coordinates.
            let (r, p) = self.joint_transform(i, q[i]);
            let (wp, vp, awp, alp) = match b.parent {
                None => (v_zero(), v_zero(), v_zero(), base_acc),
                Some(pi) => {
                    let s = &st[pi];
                    (s.w, s.v, s.aw, s.al)
                }
            };
            // Motion transform to the body: ω' = Rᵀω, v' = Rᵀ(v − p × ω).
            let xw = m_tmul_v(&r, wp);
            let xv = m_tmul_v(&r, v_sub(vp, v_cross(p, wp)));
            let xaw = m_tmul_v(&r, awp);
            let xal = m_tmul_v(&r, v_sub(alp, v_cross(p, awp)));
            // Joint motion S q̇ and S q̈, and a_i = X a_p + S q̈ + v_i ×m (S q̇) with
            // (ω, v) ×m (ω', v') = (ω × ω', ω × v' + v × ω').
            let (wi, vi, awi, ali) = match b.kind {
                JointKind::Revolute => {
                    let sw = c_scale(b.axis, v[i]);
                    let wi = v_add(xw, sw);
                    let awi = v_add(v_add(xaw, c_scale(b.axis, a[i])), v_cross(wi, sw));
                    let ali = v_add(xal, v_cross(xv, sw));
                    (wi, xv, awi, ali)
                }
                JointKind::Prismatic => {
                    let sv = c_scale(b.axis, v[i]);
                    let vi = v_add(xv, sv);
                    let ali = v_add(v_add(xal, c_scale(b.axis, a[i])), v_cross(xw, sv));
                    (xw, vi, xaw, ali)
                }
            };
            // f = I a + v ×* (I v).
            let (ha, hl) = self.spatial_inertia_mul(i, wi, vi);
            let (ia, il) = self.spatial_inertia_mul(i, awi, ali);
            let fm = v_add(ia, v_add(v_cross(wi, ha), v_cross(vi, hl)));
            let ff = v_add(il, v_cross(wi, hl));
            st.push(RneaBody {
                r,
                p,
                w: wi,
                v: vi,
                aw: awi,
                al: ali,
                fm,
                ff,
            });
        }
        for i in (0..n).rev() {
            let b = &self.bodies[i];
            let (fm, ff) = (st[i].fm, st[i].ff);
            tau[i] = match b.kind {
                JointKind::Revolute => c_dot_v(b.axis, fm),
                JointKind::Prismatic => c_dot_v(b.axis, ff),
            };
            if let Some(pi) = b.parent {
                // Force transform to the parent: f_p = R f, n_p = R n + p × (R f).
                let fpar = m_mul_v(&st[i].r, ff);
                let npar = v_add(m_mul_v(&st[i].r, fm), v_cross(st[i].p, fpar));
                let parent = &mut st[pi];
                parent.fm = v_add(parent.fm, npar);
                parent.ff = v_add(parent.ff, fpar);
            }
        }
    }
}

/// Per-body state of one Newton–Euler pass, in the body's frame.
struct RneaBody<S> {
    /// Orientation of the body in its parent.
    r: M3<S>,
    /// Origin of the body in parent coordinates.
    p: V3<S>,
    /// Spatial velocity (angular, linear).
    w: V3<S>,
    v: V3<S>,
    /// Spatial acceleration (angular, linear).
    aw: V3<S>,
    al: V3<S>,
    /// Spatial force (moment, force), accumulated from the children.
    fm: V3<S>,
    ff: V3<S>,
}

impl Chain {
    /// Spatial inertia times a spatial motion vector `(ω, v)` of body `i`:
    /// `(I_c ω + c × m(v + ω × c), m(v + ω × c))`.
    #[inline(always)]
    fn spatial_inertia_mul<S: Scalar>(&self, i: usize, w: V3<S>, v: V3<S>) -> (V3<S>, V3<S>) {
        let b = &self.bodies[i];
        let vc = v_add(v, v_cross_c(w, b.com));
        let lin = [vc[0] * b.mass, vc[1] * b.mass, vc[2] * b.mass];
        let ang = v_add(cm_mul_v(&b.inertia, w), c_cross_v(b.com, lin));
        (ang, lin)
    }
}
