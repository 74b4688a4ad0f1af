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
        let rt: M3<S> = m_c(&b.rot_tree);
        let pt: V3<S> = v_c(b.pos_tree);
        match b.kind {
            JointKind::Revolute => (m_mul_m(&rt, &axis_angle(b.axis, q)), pt),
            JointKind::Prismatic => {
                let d = m_mul_v(&rt, v_scale(v_c(b.axis), q));
                (rt, v_add(pt, d))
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

    fn joint_damping(&self, i: usize) -> f64 {
        self.bodies[i].damping
    }

    /// Recursive Newton–Euler: τ = M(q) q̈ + c(q, q̇) + g(q).
    fn inverse_dynamics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S], tau: &mut [S]) {
        let n = self.bodies.len();
        debug_assert!(q.len() == n && v.len() == n && a.len() == n && tau.len() == n);
        // Per body: rotation parent→body (E = Rᵀ), body origin in parent coordinates,
        // spatial velocity (w, vl), spatial acceleration (al, aa), spatial force (fn_, ff).
        let mut xe: Vec<M3<S>> = Vec::with_capacity(n);
        let mut xr: Vec<V3<S>> = Vec::with_capacity(n);
        let mut w: Vec<V3<S>> = Vec::with_capacity(n);
        let mut vl: Vec<V3<S>> = Vec::with_capacity(n);
        let mut aw: Vec<V3<S>> = Vec::with_capacity(n);
        let mut al: Vec<V3<S>> = Vec::with_capacity(n);
        let mut fm: Vec<V3<S>> = Vec::with_capacity(n);
        let mut ff: Vec<V3<S>> = Vec::with_capacity(n);
        // The base accelerates upward at g: gravity acts on every body through the recursion.
        let base_acc: V3<S> = v_c([-self.gravity[0], -self.gravity[1], -self.gravity[2]]);

        for i in 0..n {
            let b = &self.bodies[i];
            let (r, p) = self.joint_transform(i, q[i]);
            // E = Rᵀ maps parent coordinates to body coordinates.
            let e = [
                [r[0][0], r[1][0], r[2][0]],
                [r[0][1], r[1][1], r[2][1]],
                [r[0][2], r[1][2], r[2][2]],
            ];
            let (wp, vp, awp, alp) = match b.parent {
                None => (v_zero(), v_zero(), v_zero(), base_acc),
                Some(pi) => (w[pi], vl[pi], aw[pi], al[pi]),
            };
            // Motion transform X = [E 0; −E r× E].
            let xw = m_mul_v(&e, wp);
            let xv = m_mul_v(&e, v_sub(vp, v_cross(p, wp)));
            let xaw = m_mul_v(&e, awp);
            let xal = m_mul_v(&e, v_sub(alp, v_cross(p, awp)));
            let axis: V3<S> = v_c(b.axis);
            // Joint motion S q̇ and S q̈.
            let (sw, sv, sdw, sdv) = match b.kind {
                JointKind::Revolute => {
                    (v_scale(axis, v[i]), v_zero(), v_scale(axis, a[i]), v_zero())
                }
                JointKind::Prismatic => {
                    (v_zero(), v_scale(axis, v[i]), v_zero(), v_scale(axis, a[i]))
                }
            };
            let wi = v_add(xw, sw);
            let vi = v_add(xv, sv);
            // a_i = X a_p + S q̈ + v_i ×m (S q̇), with (ω, v) ×m (ω', v') = (ω×ω', ω×v' + v×ω').
            let awi = v_add(v_add(xaw, sdw), v_cross(wi, sw));
            let ali = v_add(v_add(xal, sdv), v_add(v_cross(wi, sv), v_cross(vi, sw)));
            // f = I a + v ×* (I v).
            let (ha, hl) = self.spatial_inertia_mul(i, wi, vi);
            let (ia, il) = self.spatial_inertia_mul(i, awi, ali);
            let fmi = v_add(ia, v_add(v_cross(wi, ha), v_cross(vi, hl)));
            let ffi = v_add(il, v_cross(wi, hl));
            xe.push(e);
            xr.push(p);
            w.push(wi);
            vl.push(vi);
            aw.push(awi);
            al.push(ali);
            fm.push(fmi);
            ff.push(ffi);
        }
        for i in (0..n).rev() {
            let b = &self.bodies[i];
            let axis: V3<S> = v_c(b.axis);
            let t = match b.kind {
                JointKind::Revolute => v_dot(axis, fm[i]),
                JointKind::Prismatic => v_dot(axis, ff[i]),
            };
            tau[i] = t;
            if let Some(pi) = b.parent {
                // Force transform to the parent: f_p = Eᵀ f, n_p = Eᵀ n + r × (Eᵀ f).
                let fpar = m_tmul_v(&xe[i], ff[i]);
                let npar = v_add(m_tmul_v(&xe[i], fm[i]), v_cross(xr[i], fpar));
                fm[pi] = v_add(fm[pi], npar);
                ff[pi] = v_add(ff[pi], fpar);
            }
        }
    }
}

impl Chain {
    /// Spatial inertia times a spatial motion vector `(ω, v)` of body `i`:
    /// `(I_c ω + c × m(v + ω × c), m(v + ω × c))`.
    #[inline(always)]
    fn spatial_inertia_mul<S: Scalar>(&self, i: usize, w: V3<S>, v: V3<S>) -> (V3<S>, V3<S>) {
        let b = &self.bodies[i];
        let c: V3<S> = v_c(b.com);
        let m = S::c(b.mass);
        let lin = v_scale(v_add(v, v_cross(w, c)), m);
        let ang = v_add(m_mul_v(&m_c(&b.inertia), w), v_cross(c, lin));
        (ang, lin)
    }
}
