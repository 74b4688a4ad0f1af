//! A fixed-base rigid-body tree and its recursive Newton–Euler inverse dynamics.
//!
//! Spatial-vector formulation (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 5) written
//! with plain 3-vectors: every body carries its angular and linear parts in its own frame.

use std::cell::RefCell;

use num_dual::Dual64;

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

    /// The task point and the columns `jac[j] = ∂p/∂q_j` of its Jacobian in closed form:
    /// `ω_j × (p − o_j)` for a revolute joint on the path from the base to the task body,
    /// `a_j` for a prismatic one (`ω_j`, `a_j` the world joint axis, `o_j` the joint origin),
    /// zero off the path. Also returns the world axis of each joint on the path.
    pub fn task_point_columns(
        &self,
        q: &[f64],
        jac: &mut [[f64; 3]],
    ) -> ([f64; 3], Vec<Option<[f64; 3]>>) {
        let n = self.bodies.len();
        let mut axes = vec![None; n];
        jac.iter_mut().for_each(|c| *c = [0.0; 3]);
        let Some(body) = self.task_point.body else {
            return (self.task_point.offset, axes);
        };
        let poses = self.body_poses(q);
        let (rb, pb) = &poses[body];
        let p = v_add(*pb, m_mul_v(rb, self.task_point.offset));
        let mut i = Some(body);
        while let Some(bi) = i {
            let (r, o) = &poses[bi];
            let axis = m_mul_v(r, self.bodies[bi].axis);
            axes[bi] = Some(axis);
            jac[bi] = match self.bodies[bi].kind {
                JointKind::Revolute => v_cross(axis, v_sub(p, *o)),
                JointKind::Prismatic => axis,
            };
            i = self.bodies[bi].parent;
        }
        (p, axes)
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

    fn inverse_dynamics_vjp<S: Scalar>(
        &self,
        q: &[S],
        v: &[S],
        a: &[S],
        w: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        self.inverse_dynamics_adjoint(q, v, a, w, tau, grad);
    }

    fn inverse_dynamics_jacobian(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        tau: &mut [f64],
        jac: &mut [f64],
    ) {
        // The joint transforms (and their sines and cosines) once for all n sweeps.
        let n = self.bodies.len();
        JACOBIAN_SCRATCH.with_borrow_mut(|JacobianScratch { poses, fwd, st }| {
            poses.clear();
            poses.extend((0..n).map(|i| self.joint_transform(i, q[i])));
            // The forward sweep (velocities, accelerations, forces) once too: only λ depends
            // on w.
            fwd.clear();
            for i in 0..n {
                let body = self.adjoint_forward_body(
                    self.gravity,
                    fwd,
                    i,
                    poses[i],
                    None,
                    v[i],
                    None,
                    a[i],
                );
                fwd.push(body);
            }
            st.clone_from(fwd);
            for i in 0..n {
                // The λ pass rewrites every field the sweep back changes but the accumulated
                // force `bl`, which restarts from the body's own force.
                for (s, f) in st.iter_mut().zip(fwd.iter()) {
                    s.bl = f.bl;
                }
                for k in 0..n {
                    self.adjoint_lambda(st, k, if k == i { 1.0 } else { 0.0 });
                }
                let row = &mut jac[i * 3 * n..(i + 1) * 3 * n];
                self.adjoint_backward(st, v, tau, row);
            }
        });
    }

    fn inverse_dynamics_hessian(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        w: &[f64],
        hess: &mut [f64],
    ) {
        self.hessian_in_gravity(self.gravity, q, v, a, w, hess);
    }

    /// One sweep instead of two where the effort is measured around `g(q)` with the same
    /// weights: `wᵀID(q, v, a) − wgᵀg(q) = wᵀID₀(q, v, a) + (w − wg)ᵀg(q)`, `ID₀` the inverse
    /// dynamics without gravity (gravity enters the recursion only as the base's
    /// acceleration, linearly). The second term only where `w ≠ wg` (a limit, ADMM term or
    /// unactuated coordinate).
    #[allow(clippy::too_many_arguments)]
    fn inverse_dynamics_hessian_referenced(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        w: &[f64],
        wg: &[f64],
        hess: &mut [f64],
        work: &mut [f64],
    ) {
        self.hessian_in_gravity([0.0; 3], q, v, a, w, hess);
        let n = self.bodies.len();
        if w.iter().zip(wg).all(|(a, b)| a == b) {
            return;
        }
        let d: Vec<f64> = w.iter().zip(wg).map(|(a, b)| a - b).collect();
        let zero = vec![0.0; n];
        self.hessian_in_gravity(self.gravity, q, &zero, &zero, &d, work);
        let ny = 3 * n;
        for r in 0..n {
            for c in 0..n {
                hess[r * ny + c] += work[r * ny + c];
            }
        }
    }

    /// The reverse sweep of [`Chain::inverse_dynamics_adjoint`] at rest: with `q̇ = q̈ = 0`
    /// every body's velocity, `v̄` and the `v`-terms vanish, so a row is the `λ` pass and the
    /// `λ̄`, `ā` adjoints back, over the gravity accelerations `X a_parent` computed once.
    fn gravity_jacobian(&self, q: &[f64], g: &mut [f64], jac: &mut [f64]) {
        let n = self.bodies.len();
        debug_assert!(q.len() == n && g.len() == n && jac.len() == n * n);
        let z6 = [v_zero::<f64>(), v_zero()];
        let grav = self.gravity;
        // Forward, once: pose, X a_parent (= the body's acceleration at rest) and f = I a.
        let mut poses: Vec<(M3<f64>, V3<f64>)> = Vec::with_capacity(n);
        let mut acc: Vec<[V3<f64>; 2]> = Vec::with_capacity(n);
        let mut force: Vec<[V3<f64>; 2]> = Vec::with_capacity(n);
        for i in 0..n {
            let (r, p) = self.joint_transform(i, q[i]);
            let ap = match self.bodies[i].parent {
                None => [v_zero(), [-grav[0], -grav[1], -grav[2]]],
                Some(pi) => acc[pi],
            };
            let xa = Self::motion_in(&r, p, ap);
            let (ia, il) = self.spatial_inertia_mul(i, xa[0], xa[1]);
            poses.push((r, p));
            acc.push(xa);
            force.push([ia, il]);
        }
        let (mut xl, mut lam) = (vec![z6; n], vec![z6; n]);
        let (mut bl, mut ba) = (vec![z6; n], vec![z6; n]);
        for row in 0..n {
            // λ of the joint rates e_row: zero outside the subtree of `row`.
            for i in 0..n {
                let lp = self.bodies[i].parent.map_or(z6, |pi| lam[pi]);
                let (r, p) = &poses[i];
                xl[i] = Self::motion_in(r, *p, lp);
                lam[i] = add6(
                    xl[i],
                    self.joint_motion(i, if i == row { 1.0 } else { 0.0 }),
                );
                let (la, ll) = self.spatial_inertia_mul(i, lam[i][0], lam[i][1]);
                ba[i] = [la, ll];
                bl[i] = force[i];
            }
            for i in (0..n).rev() {
                g[i] = self.joint_project(i, bl[i]);
                let unit = self.joint_motion(i, 1.0);
                jac[row * n + i] =
                    dot6(cross_m(acc[i], unit), ba[i]) + dot6(cross_m(xl[i], unit), bl[i]);
                if let Some(pi) = self.bodies[i].parent {
                    let (r, p) = &poses[i];
                    let (tl, ta) = (Self::force_out(r, *p, bl[i]), Self::force_out(r, *p, ba[i]));
                    bl[pi] = add6(bl[pi], tl);
                    ba[pi] = add6(ba[pi], ta);
                }
            }
        }
    }

    fn task_jacobian(&self, q: &[f64], jac: &mut [[f64; 3]]) -> [f64; 3] {
        let (p, _) = self.task_point_columns(q, jac);
        p
    }

    fn task_hessian_weighted(&self, q: &[f64], c: [f64; 3], hess: &mut [f64]) {
        let n = self.bodies.len();
        let mut jac = vec![[0.0; 3]; n];
        let (_, axes) = self.task_point_columns(q, &mut jac);
        hess.iter_mut().for_each(|x| *x = 0.0);
        // ∂J_j/∂q_i for i an ancestor of j (or j itself) on the path: a revolute joint i turns
        // everything after it, ω_i × J_j; a prismatic one changes no direction or lever arm.
        // The path is in topological order, so "ancestor" is "smaller index".
        for i in 0..n {
            let Some(wi) = axes[i] else { continue };
            if self.bodies[i].kind != JointKind::Revolute {
                continue;
            }
            for j in i..n {
                if axes[j].is_none() {
                    continue;
                }
                let s = v_dot(v_cross(wi, jac[j]), c);
                hess[i * n + j] = s;
                hess[j * n + i] = s;
            }
        }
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

/// Per-body state of the adjoint Newton–Euler pass: the forward quantities it needs, then the
/// adjoints accumulated from the children.
#[derive(Clone, Copy)]
struct AdjBody<S> {
    r: M3<S>,
    p: V3<S>,
    /// The same transform as real numbers, used instead of `r`, `p` when `real_pose` (their
    /// dual parts are zero: a real × dual product is cheaper than a dual × dual one and equal).
    rc: M3<f64>,
    pc: V3<f64>,
    real_pose: bool,
    /// The joint rate as a real number, where its dual part is zero.
    v_real: Option<f64>,
    /// `X v_parent`, `X a_parent`, `X λ_parent`: the parent's motions in this body's frame.
    xv: [V3<S>; 2],
    xa: [V3<S>; 2],
    xl: [V3<S>; 2],
    /// Spatial velocity and the virtual velocity `λ` (joint rates `w`) of the body.
    vel: [V3<S>; 2],
    /// Spatial acceleration.
    acc: [V3<S>; 2],
    /// `I v`.
    hv: [V3<S>; 2],
    lam: [V3<S>; 2],
    /// Adjoints of `λ` (= the accumulated body force), of the acceleration and of the velocity.
    bl: [V3<S>; 2],
    ba: [V3<S>; 2],
    bv: [V3<S>; 2],
}

/// The buffers of [`Model::inverse_dynamics_jacobian`], kept per thread (it runs once per
/// stage and linearization).
#[derive(Default)]
struct JacobianScratch {
    poses: Vec<(M3<f64>, V3<f64>)>,
    fwd: Vec<AdjBody<f64>>,
    st: Vec<AdjBody<f64>>,
}

/// The buffers of [`Model::inverse_dynamics_hessian`], kept per thread.
#[derive(Default)]
struct HessianScratch {
    vd: Vec<Dual64>,
    ad: Vec<Dual64>,
    wd: Vec<Dual64>,
    real: Vec<(M3<f64>, V3<f64>)>,
    base: Vec<AdjBody<Dual64>>,
    st: Vec<AdjBody<Dual64>>,
    subtree: Vec<bool>,
    dirty: Vec<bool>,
    td: Vec<Dual64>,
    gd: Vec<Dual64>,
}

thread_local! {
    static JACOBIAN_SCRATCH: RefCell<JacobianScratch> = RefCell::default();
    static HESSIAN_SCRATCH: RefCell<HessianScratch> = RefCell::default();
}

/// `(ω, v) ×m (ω', v') = (ω × ω', ω × v' + v × ω')`.
#[inline(always)]
fn cross_m<S: Scalar>(a: [V3<S>; 2], b: [V3<S>; 2]) -> [V3<S>; 2] {
    [
        v_cross(a[0], b[0]),
        v_add(v_cross(a[0], b[1]), v_cross(a[1], b[0])),
    ]
}

/// `(ω, v) ×* (n, f) = (ω × n + v × f, ω × f)`.
#[inline(always)]
fn cross_f<S: Scalar>(a: [V3<S>; 2], b: [V3<S>; 2]) -> [V3<S>; 2] {
    [
        v_add(v_cross(a[0], b[0]), v_cross(a[1], b[1])),
        v_cross(a[0], b[1]),
    ]
}

#[inline(always)]
fn dot6<S: Scalar>(a: [V3<S>; 2], b: [V3<S>; 2]) -> S {
    v_dot(a[0], b[0]) + v_dot(a[1], b[1])
}

#[inline(always)]
fn add6<S: Scalar>(a: [V3<S>; 2], b: [V3<S>; 2]) -> [V3<S>; 2] {
    [v_add(a[0], b[0]), v_add(a[1], b[1])]
}

impl Chain {
    /// The joint's motion subspace `S` (a constant unit motion in the body frame) times `x`.
    #[inline(always)]
    fn joint_motion<S: Scalar>(&self, i: usize, x: S) -> [V3<S>; 2] {
        let b = &self.bodies[i];
        match b.kind {
            JointKind::Revolute => [c_scale(b.axis, x), v_zero()],
            JointKind::Prismatic => [v_zero(), c_scale(b.axis, x)],
        }
    }

    /// `Sᵀ m` for the joint of body `i`.
    #[inline(always)]
    fn joint_project<S: Scalar>(&self, i: usize, m: [V3<S>; 2]) -> S {
        let b = &self.bodies[i];
        match b.kind {
            JointKind::Revolute => c_dot_v(b.axis, m[0]),
            JointKind::Prismatic => c_dot_v(b.axis, m[1]),
        }
    }

    /// The motion transform into body `i`: `(Rᵀω, Rᵀ(v − p × ω))`.
    #[inline(always)]
    fn motion_in<S: Scalar>(r: &M3<S>, p: V3<S>, m: [V3<S>; 2]) -> [V3<S>; 2] {
        [
            m_tmul_v(r, m[0]),
            m_tmul_v(r, v_sub(m[1], v_cross(p, m[0]))),
        ]
    }

    /// [`Chain::motion_in`] for a real transform.
    #[inline(always)]
    fn motion_in_c<S: Scalar>(r: &M3<f64>, p: V3<f64>, m: [V3<S>; 2]) -> [V3<S>; 2] {
        [
            cm_tmul_v(r, m[0]),
            cm_tmul_v(r, v_sub(m[1], c_cross_v(p, m[0]))),
        ]
    }

    /// [`Chain::force_out`] for a real transform.
    #[inline(always)]
    fn force_out_c<S: Scalar>(r: &M3<f64>, p: V3<f64>, f: [V3<S>; 2]) -> [V3<S>; 2] {
        let rf = cm_mul_v(r, f[1]);
        [v_add(cm_mul_v(r, f[0]), c_cross_v(p, rf)), rf]
    }

    /// The motion transform into the body of `s`.
    #[inline(always)]
    fn body_motion_in<S: Scalar>(s: &AdjBody<S>, m: [V3<S>; 2]) -> [V3<S>; 2] {
        if s.real_pose {
            Self::motion_in_c(&s.rc, s.pc, m)
        } else {
            Self::motion_in(&s.r, s.p, m)
        }
    }

    /// The force transform from the body of `s` to its parent.
    #[inline(always)]
    fn body_force_out<S: Scalar>(s: &AdjBody<S>, f: [V3<S>; 2]) -> [V3<S>; 2] {
        if s.real_pose {
            Self::force_out_c(&s.rc, s.pc, f)
        } else {
            Self::force_out(&s.r, s.p, f)
        }
    }

    /// `(x ×m S_i) · b` for the unit joint motion `S_i`: `(x_ω × a)·b_ω + (x_v × a)·b_v` for a
    /// revolute axis `a`, `(x_ω × a)·b_v` for a prismatic one (the terms with the zero half of
    /// `S_i` left out).
    #[inline(always)]
    fn unit_cross_dot<S: Scalar>(&self, i: usize, x: [V3<S>; 2], b: [V3<S>; 2]) -> S {
        let axis = self.bodies[i].axis;
        match self.bodies[i].kind {
            JointKind::Revolute => {
                v_dot(v_cross_c(x[0], axis), b[0]) + v_dot(v_cross_c(x[1], axis), b[1])
            }
            JointKind::Prismatic => v_dot(v_cross_c(x[0], axis), b[1]),
        }
    }

    /// `x ×m (S_i q̇_i)`, without the products with the zero half of the joint motion; with
    /// `real`, the joint rate's value as a real number (its dual part zero).
    #[inline(always)]
    fn cross_joint_motion<S: Scalar>(
        &self,
        i: usize,
        x: [V3<S>; 2],
        qd: S,
        real: Option<f64>,
    ) -> [V3<S>; 2] {
        let b = &self.bodies[i];
        let cross = |y: V3<S>| match real {
            Some(r) => v_cross_c(y, [r * b.axis[0], r * b.axis[1], r * b.axis[2]]),
            None => v_cross(y, c_scale(b.axis, qd)),
        };
        match b.kind {
            JointKind::Revolute => [cross(x[0]), cross(x[1])],
            JointKind::Prismatic => [v_zero(), cross(x[0])],
        }
    }

    /// `(S_i q̇_i) ×* f`, the same way.
    #[inline(always)]
    fn joint_motion_cross_f<S: Scalar>(
        &self,
        i: usize,
        qd: S,
        real: Option<f64>,
        f: [V3<S>; 2],
    ) -> [V3<S>; 2] {
        let b = &self.bodies[i];
        let cross = |y: V3<S>| match real {
            Some(r) => c_cross_v([r * b.axis[0], r * b.axis[1], r * b.axis[2]], y),
            None => v_cross(c_scale(b.axis, qd), y),
        };
        match b.kind {
            JointKind::Revolute => [cross(f[0]), cross(f[1])],
            JointKind::Prismatic => [cross(f[1]), v_zero()],
        }
    }

    /// Its transpose, the force transform to the parent: `(R n + p × R f, R f)`.
    #[inline(always)]
    fn force_out<S: Scalar>(r: &M3<S>, p: V3<S>, f: [V3<S>; 2]) -> [V3<S>; 2] {
        let rf = m_mul_v(r, f[1]);
        [v_add(m_mul_v(r, f[0]), v_cross(p, rf)), rf]
    }

    /// Reverse-mode Newton–Euler: `τ = ID(q, v, a)` and the gradient of `wᵀτ` with respect to
    /// `(q, v, a)`, in one forward and one backward sweep.
    ///
    /// It rests on the virtual-power identity `wᵀτ = Σ_i λ_i · f_i`, where `f_i = I_i a_i +
    /// v_i ×* I_i v_i` is the net force on body `i` and `λ_i` is the velocity body `i` would have
    /// with joint rates `w`. Every body quantity is a transform of its parent's plus a joint term,
    /// `m_i = X_i(q_i) m_p + …`, and `∂(X_i m)/∂q_i = (X_i m) ×m S_i`, so the adjoints run back
    /// down the tree like forces (`Xᵀ`, the force transform) and the gradient entries are local:
    /// `∂/∂q_i = Σ_m ((X_i m_p) ×m S_i) · m̄_i` over `m ∈ {v, a, λ}`,
    /// `∂/∂q̇_i = Sᵀ v̄_i + (v_i ×m S_i) · ā_i`, `∂/∂q̈_i = Sᵀ ā_i`, with
    /// `λ̄ = f + Σ_children Xᵀ λ̄` (so `τ_i = Sᵀ λ̄_i`), `ā = I λ + Σ Xᵀ ā`,
    /// `v̄ = −λ ×* (I v) − I (v ×m λ) + (S q̇) ×* ā + Σ Xᵀ v̄`.
    /// (Carpentier & Mansard, RSS 2018, differentiate the same recursion in forward form.)
    ///
    /// Generic over the scalar, so dual numbers through it give second derivatives.
    #[allow(clippy::too_many_arguments)]
    pub fn inverse_dynamics_adjoint<S: Scalar>(
        &self,
        q: &[S],
        v: &[S],
        a: &[S],
        w: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        let n = self.bodies.len();
        let poses: Vec<(M3<S>, V3<S>)> = (0..n).map(|i| self.joint_transform(i, q[i])).collect();
        self.adjoint_sweep(&poses, v, a, w, tau, grad);
    }

    /// [`Chain::inverse_dynamics_adjoint`] from the joint transforms `poses[i] = (R_i, p_i)`.
    fn adjoint_sweep<S: Scalar>(
        &self,
        poses: &[(M3<S>, V3<S>)],
        v: &[S],
        a: &[S],
        w: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        let mut st = self.adjoint_forward(poses, v, a);
        for i in 0..st.len() {
            self.adjoint_lambda(&mut st, i, w[i]);
        }
        self.adjoint_backward(&mut st, v, tau, grad);
    }

    /// The part of the sweep that does not depend on `w`: velocities, accelerations and body
    /// forces (in the `bl` slots), and `I v`.
    fn adjoint_forward<S: Scalar>(
        &self,
        poses: &[(M3<S>, V3<S>)],
        v: &[S],
        a: &[S],
    ) -> Vec<AdjBody<S>> {
        let n = self.bodies.len();
        let mut st: Vec<AdjBody<S>> = Vec::with_capacity(n);
        for i in 0..n {
            let body =
                self.adjoint_forward_body(self.gravity, &st, i, poses[i], None, v[i], None, a[i]);
            st.push(body);
        }
        st
    }

    /// [`Model::inverse_dynamics_hessian`] with the base accelerating at `−gravity` (the
    /// chain's own gravity, or none).
    fn hessian_in_gravity(
        &self,
        gravity: [f64; 3],
        q: &[f64],
        v: &[f64],
        a: &[f64],
        w: &[f64],
        hess: &mut [f64],
    ) {
        let n = self.bodies.len();
        HESSIAN_SCRATCH.with_borrow_mut(|sc| {
            let HessianScratch {
                vd,
                ad,
                wd,
                real,
                base,
                st,
                subtree,
                dirty,
                td,
                gd,
            } = sc;
            let lift = |x: &[f64], out: &mut Vec<Dual64>| {
                out.clear();
                out.extend(x.iter().map(|&x| Dual64::from_re(x)));
            };
            lift(v, vd);
            lift(a, ad);
            lift(w, wd);
            // The forward and λ passes without a direction, once: along the direction of q_j
            // or q̇_j only the bodies at and after j (its subtree) change, so each direction
            // redoes those, from this state, and then the whole sweep back. Every transform but
            // a moving joint's is real: the sweeps use these.
            real.clear();
            real.extend((0..n).map(|i| self.joint_transform(i, q[i])));
            let lifted =
                |i: usize| -> (M3<Dual64>, V3<Dual64>) { (m_c(&real[i].0), v_c(real[i].1)) };
            base.clear();
            for i in 0..n {
                let body = self.adjoint_forward_body(
                    gravity,
                    base,
                    i,
                    lifted(i),
                    Some(&real[i]),
                    vd[i],
                    Some(v[i]),
                    ad[i],
                );
                base.push(body);
            }
            for i in 0..n {
                self.adjoint_lambda(base, i, wd[i]);
            }
            st.clone_from(base);
            subtree.clear();
            subtree.resize(n, false);
            // Bodies whose whole state the last direction changed (its subtree).
            dirty.clear();
            dirty.resize(n, false);
            td.clear();
            td.resize(n, Dual64::from_re(0.0));
            gd.clear();
            gd.resize(3 * n, Dual64::from_re(0.0));
            hess.iter_mut().for_each(|x| *x = 0.0);
            for d in 0..2 * n {
                let j = d % n;
                let pose_j = if d < n {
                    self.joint_transform(j, Dual64::new(q[j], 1.0))
                } else {
                    vd[j].eps = 1.0;
                    lifted(j)
                };
                for i in 0..n {
                    subtree[i] = i == j
                        || (i > j
                            && self.bodies[i]
                                .parent
                                .is_some_and(|pi| pi >= j && subtree[pi]));
                }
                // Back to the shared state: the sweep back changed the adjoints of every body,
                // the last direction the whole state of its subtree; this direction's subtree
                // is redone whole below.
                for i in 0..n {
                    let (s, b) = (&mut st[i], &base[i]);
                    if !subtree[i] {
                        if dirty[i] {
                            *s = *b;
                        } else {
                            (s.bl, s.ba, s.bv) = (b.bl, b.ba, b.bv);
                        }
                    }
                    dirty[i] = subtree[i];
                }
                for i in j..n {
                    if subtree[i] {
                        let (pose, re) = if i == j && d < n {
                            (pose_j, None)
                        } else {
                            (lifted(i), Some(&real[i]))
                        };
                        let vr = (d < n || i != j).then_some(v[i]);
                        st[i] =
                            self.adjoint_forward_body(gravity, st, i, pose, re, vd[i], vr, ad[i]);
                        if d < n {
                            self.adjoint_lambda(st, i, wd[i]);
                        } else {
                            // λ depends on the positions and w only: along q̇_j it and I λ are
                            // the shared state's; the v̄ seed (through the velocity) is not.
                            let (s, b) = (&mut st[i], &base[i]);
                            (s.xl, s.lam, s.ba) = (b.xl, b.lam, b.ba);
                            self.adjoint_v_seed(s, i);
                        }
                    }
                }
                // Column d needs the gradient's entries d.. only (the others are its
                // mirror, written by earlier columns).
                self.adjoint_backward_from(st, vd, td, gd, d);
                vd[j].eps = 0.0;
                super::hessian_column(n, d, gd, hess);
            }
        });
    }

    /// Body `i` of [`Chain::adjoint_forward`], from its parent's entry in `st`. `real`: the
    /// transform `(r, p)` as real numbers, where its dual part is zero (the sweep then uses real
    /// × dual products); `vi_real`: the joint rate likewise.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn adjoint_forward_body<S: Scalar>(
        &self,
        gravity: [f64; 3],
        st: &[AdjBody<S>],
        i: usize,
        (r, p): (M3<S>, V3<S>),
        real: Option<&(M3<f64>, V3<f64>)>,
        vi: S,
        vi_real: Option<f64>,
        ai: S,
    ) -> AdjBody<S> {
        let z6 = [v_zero::<S>(), v_zero()];
        let (vp, ap) = match self.bodies[i].parent {
            None => {
                let g = gravity;
                (z6, [v_zero(), v_c([-g[0], -g[1], -g[2]])])
            }
            Some(pi) => (st[pi].vel, st[pi].acc),
        };
        let (xv, xa) = match real {
            Some((rc, pc)) => (
                Self::motion_in_c(rc, *pc, vp),
                Self::motion_in_c(rc, *pc, ap),
            ),
            None => (Self::motion_in(&r, p, vp), Self::motion_in(&r, p, ap)),
        };
        let sv = self.joint_motion(i, vi);
        let vel = add6(xv, sv);
        let acc = add6(
            add6(xa, self.joint_motion(i, ai)),
            self.cross_joint_motion(i, vel, vi, vi_real),
        );
        // f = I a + v ×* (I v): the body's own force, the seed of λ̄.
        let (ha, hl) = self.spatial_inertia_mul(i, vel[0], vel[1]);
        let (ia, il) = self.spatial_inertia_mul(i, acc[0], acc[1]);
        let f = add6([ia, il], cross_f(vel, [ha, hl]));
        let (rc, pc) = real.copied().unwrap_or(([[0.0; 3]; 3], [0.0; 3]));
        AdjBody {
            r,
            p,
            rc,
            pc,
            real_pose: real.is_some(),
            v_real: vi_real,
            xv,
            xa,
            xl: z6,
            vel,
            acc,
            hv: [ha, hl],
            lam: z6,
            bl: f,
            ba: z6,
            bv: z6,
        }
    }

    /// `λ_i` of joint rate `wi` (root to leaves: the parent's must be done) and the seeds of
    /// `ā_i` and `v̄_i`.
    #[inline(always)]
    fn adjoint_lambda<S: Scalar>(&self, st: &mut [AdjBody<S>], i: usize, wi: S) {
        let lp = match self.bodies[i].parent {
            None => [v_zero::<S>(), v_zero()],
            Some(pi) => st[pi].lam,
        };
        let s = &mut st[i];
        let xl = Self::body_motion_in(s, lp);
        let lam = add6(xl, self.joint_motion(i, wi));
        // ā seed: I λ. v̄ seed: see `adjoint_v_seed`.
        let (la, ll) = self.spatial_inertia_mul(i, lam[0], lam[1]);
        s.xl = xl;
        s.lam = lam;
        s.ba = [la, ll];
        self.adjoint_v_seed(s, i);
    }

    /// The seed of `v̄_i` from the body's velocity and `λ_i`: `−λ ×* (I v) − I (v ×m λ)`;
    /// `(S q̇) ×* ā` is added once `ā` is complete.
    #[inline(always)]
    fn adjoint_v_seed<S: Scalar>(&self, s: &mut AdjBody<S>, i: usize) {
        let vl = cross_m(s.vel, s.lam);
        let (ma, ml) = self.spatial_inertia_mul(i, vl[0], vl[1]);
        let c = cross_f(s.lam, s.hv);
        s.bv = [
            v_sub(v_sub(v_zero(), c[0]), ma),
            v_sub(v_sub(v_zero(), c[1]), ml),
        ];
    }

    /// The adjoints leaves to root, after the forward and `λ` passes; writes `τ` and the
    /// gradient.
    fn adjoint_backward<S: Scalar>(
        &self,
        st: &mut [AdjBody<S>],
        v: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        self.adjoint_backward_from(st, v, tau, grad, 0);
    }

    /// [`Chain::adjoint_backward`] for the gradient entries `first..3n` only (the others are
    /// left as they were). From a velocity entry on (`first ≥ n`) neither `τ`, the position
    /// entries nor the force adjoint `λ̄` are needed, and the entries of body `i` depend only on
    /// its subtree (later bodies), so the sweep back stops at body `first − n`.
    fn adjoint_backward_from<S: Scalar>(
        &self,
        st: &mut [AdjBody<S>],
        v: &[S],
        tau: &mut [S],
        grad: &mut [S],
        first: usize,
    ) {
        let n = self.bodies.len();
        debug_assert!(grad.len() == 3 * n && tau.len() == n && st.len() == n);
        let forces = first < n;
        let lo = first.saturating_sub(n).min(n);
        for i in (lo..n).rev() {
            let s = &st[i];
            // The (S q̇) ×* ā term of v̄, now that ā is complete.
            let bv = add6(s.bv, self.joint_motion_cross_f(i, v[i], s.v_real, s.ba));
            let (bl, ba) = (s.bl, s.ba);
            grad[2 * n + i] = self.joint_project(i, ba);
            if n + i >= first {
                grad[n + i] = self.joint_project(i, bv) + self.unit_cross_dot(i, s.vel, ba);
            }
            if forces {
                tau[i] = self.joint_project(i, bl);
                if i >= first {
                    grad[i] = self.unit_cross_dot(i, s.xv, bv)
                        + self.unit_cross_dot(i, s.xa, ba)
                        + self.unit_cross_dot(i, s.xl, bl);
                }
            }
            if let Some(pi) = self.bodies[i].parent.filter(|&pi| pi >= lo) {
                let (ta, tv) = (Self::body_force_out(s, ba), Self::body_force_out(s, bv));
                let tl = forces.then(|| Self::body_force_out(s, bl));
                let parent = &mut st[pi];
                if let Some(tl) = tl {
                    parent.bl = add6(parent.bl, tl);
                }
                parent.ba = add6(parent.ba, ta);
                parent.bv = add6(parent.bv, tv);
            }
            st[i].bv = bv;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::forward_mode_vjp;
    use num_dual::{Dual64, HyperDual64};

    /// A branching tree with a prismatic joint, rotated joint frames and offset centres of mass:
    /// every case of the reverse sweep.
    pub(super) fn tree() -> Chain {
        let body = |parent, kind, axis: [f64; 3], rpy, pos, mass, com| Body {
            joint: format!("j{mass}"),
            parent,
            kind,
            axis,
            rot_tree: rpy_matrix(rpy),
            pos_tree: pos,
            mass,
            com,
            inertia: [[0.3, 0.01, 0.02], [0.01, 0.2, -0.03], [0.02, -0.03, 0.25]],
            damping: 0.0,
            effort: 10.0,
            limits: (-3.0, 3.0),
            velocity: 5.0,
        };
        let s = 1.0 / 3f64.sqrt();
        let bodies = vec![
            body(
                None,
                JointKind::Revolute,
                [0.0, 0.0, 1.0],
                [0.1, -0.2, 0.3],
                [0.0, 0.0, 0.1],
                1.5,
                [0.1, 0.0, 0.2],
            ),
            body(
                Some(0),
                JointKind::Prismatic,
                [s, s, s],
                [0.4, 0.0, -0.1],
                [0.2, 0.1, 0.0],
                0.7,
                [0.0, 0.1, -0.1],
            ),
            body(
                Some(1),
                JointKind::Revolute,
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.3],
                0.9,
                [0.05, 0.0, 0.15],
            ),
            body(
                Some(0),
                JointKind::Revolute,
                [1.0, 0.0, 0.0],
                [-0.3, 0.2, 0.0],
                [0.0, 0.2, 0.0],
                0.5,
                [0.0, 0.1, 0.0],
            ),
            body(
                Some(3),
                JointKind::Prismatic,
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 0.0],
                [0.1, 0.0, 0.0],
                0.3,
                [0.0, 0.0, 0.05],
            ),
        ];
        Chain::new(
            "tree".into(),
            bodies,
            [0.0, -1.0, -9.81],
            TaskPoint {
                body: Some(2),
                offset: [0.0, 0.0, 0.2],
            },
        )
    }

    fn state(n: usize) -> [Vec<f64>; 4] {
        let f = |k: f64| {
            (0..n)
                .map(|i| (k * (i as f64 + 1.0)).sin())
                .collect::<Vec<_>>()
        };
        [f(0.7), f(1.3), f(2.1), f(0.4)]
    }

    fn grad(c: &Chain, q: &[f64], v: &[f64], a: &[f64], w: &[f64]) -> Vec<f64> {
        let n = c.dof();
        let (mut tau, mut g) = (vec![0.0; n], vec![0.0; 3 * n]);
        c.inverse_dynamics_vjp(q, v, a, w, &mut tau, &mut g);
        g
    }

    fn chains() -> Vec<Chain> {
        let arm = crate::task::Task::new(crate::task::TaskKind::Arm)
            .unwrap()
            .model
            .as_chain()
            .unwrap()
            .clone();
        vec![tree(), arm]
    }

    #[test]
    fn reverse_sweep_matches_forward_mode_duals() {
        for c in chains() {
            let n = c.dof();
            let [q, v, a, w] = state(n);
            let (mut tau, mut want_tau, mut want) = (vec![0.0; n], vec![0.0; n], vec![0.0; 3 * n]);
            let mut got = vec![0.0; 3 * n];
            c.inverse_dynamics_adjoint(&q, &v, &a, &w, &mut tau, &mut got);
            forward_mode_vjp(&c, &q, &v, &a, &w, &mut want_tau, &mut want);
            let scale = want.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            for k in 0..3 * n {
                assert!(
                    (got[k] - want[k]).abs() <= 1e-10 * scale,
                    "{}: entry {k}: {} vs {}",
                    c.name,
                    got[k],
                    want[k]
                );
            }
            for i in 0..n {
                assert!((tau[i] - want_tau[i]).abs() <= 1e-12 * (1.0 + want_tau[i].abs()));
            }
        }
    }

    #[test]
    fn reverse_sweep_matches_finite_differences() {
        for c in chains() {
            let n = c.dof();
            let [q, v, a, w] = state(n);
            let got = grad(&c, &q, &v, &a, &w);
            let f = |y: &[f64]| {
                let mut tau = vec![0.0; n];
                c.inverse_dynamics(&y[..n], &y[n..2 * n], &y[2 * n..], &mut tau);
                tau.iter().zip(&w).map(|(t, w)| t * w).sum::<f64>()
            };
            let y: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
            let eps = 1e-6;
            for k in 0..3 * n {
                let (mut p, mut m) = (y.clone(), y.clone());
                p[k] += eps;
                m[k] -= eps;
                let fd = (f(&p) - f(&m)) / (2.0 * eps);
                assert!(
                    (got[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{}: entry {k}: {} vs fd {fd}",
                    c.name,
                    got[k]
                );
            }
        }
    }

    /// `gravity_jacobian`: the torques equal `ID(q, 0, 0)`, the Jacobian the trait's default
    /// (the full reverse sweep at rest) and central finite differences of `ID(q, 0, 0)`.
    #[test]
    fn gravity_jacobian_matches_the_full_sweep_and_finite_differences() {
        for c in chains() {
            let n = c.dof();
            let [q, ..] = state(n);
            let zero = vec![0.0; n];
            let (mut g, mut jac) = (vec![f64::NAN; n], vec![f64::NAN; n * n]);
            c.gravity_jacobian(&q, &mut g, &mut jac);
            let mut want_g = vec![0.0; n];
            c.inverse_dynamics(&q, &zero, &zero, &mut want_g);
            let (mut tau, mut full) = (vec![0.0; n], vec![0.0; 3 * n * n]);
            c.inverse_dynamics_jacobian(&q, &zero, &zero, &mut tau, &mut full);
            let scale = full.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            let eps = 1e-6;
            for i in 0..n {
                assert!((g[i] - want_g[i]).abs() <= 1e-12 * (1.0 + want_g[i].abs()));
                for k in 0..n {
                    let got = jac[i * n + k];
                    let want = full[i * 3 * n + k];
                    assert!(
                        (got - want).abs() <= 1e-12 * scale,
                        "{}: ∂g_{i}/∂q_{k}: {got} vs full sweep {want}",
                        c.name
                    );
                    let (mut qp, mut qm) = (q.clone(), q.clone());
                    qp[k] += eps;
                    qm[k] -= eps;
                    let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
                    c.inverse_dynamics(&qp, &zero, &zero, &mut gp);
                    c.inverse_dynamics(&qm, &zero, &zero, &mut gm);
                    let fd = (gp[i] - gm[i]) / (2.0 * eps);
                    assert!(
                        (got - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{}: ∂g_{i}/∂q_{k}: {got} vs fd {fd}",
                        c.name
                    );
                }
            }
            // Gravity matters here: the Jacobian is not trivially zero.
            assert!(jac.iter().any(|x| x.abs() > 1e-3), "{}", c.name);
        }
    }

    /// The Hessian with the transforms shared across directions equals hyper-dual numbers
    /// through the plain inverse dynamics, entry by entry.
    #[test]
    fn inverse_dynamics_hessian_matches_hyper_duals() {
        for c in chains() {
            let n = c.dof();
            let [q, v, a, w] = state(n);
            let mut got = vec![f64::NAN; 9 * n * n];
            c.inverse_dynamics_hessian(&q, &v, &a, &w, &mut got);
            let y: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
            let mut scale: f64 = 0.0;
            let mut worst: f64 = 0.0;
            for d in 0..3 * n {
                for k in 0..3 * n {
                    let mut yh: Vec<HyperDual64> =
                        y.iter().map(|&x| HyperDual64::from_re(x)).collect();
                    yh[k].eps1 = 1.0;
                    yh[d].eps2 = 1.0;
                    let mut th = vec![HyperDual64::from_re(0.0); n];
                    c.inverse_dynamics(&yh[..n], &yh[n..2 * n], &yh[2 * n..], &mut th);
                    let want: f64 = th.iter().zip(&w).map(|(t, w)| t.eps1eps2 * w).sum();
                    scale = scale.max(want.abs());
                    worst = worst.max((got[k * 3 * n + d] - want).abs());
                }
            }
            assert!(scale > 1.0, "{}: Hessian too small to check", c.name);
            assert!(
                worst <= 1e-10 * scale,
                "{}: worst {worst:e} of {scale:e}",
                c.name
            );
        }
    }

    /// Dual numbers through the reverse sweep (forward over reverse) give the Hessian of `wᵀID`
    /// that hyper-dual numbers through the plain inverse dynamics give.
    #[test]
    fn forward_over_reverse_hessian_matches_hyper_duals() {
        for c in chains() {
            let n = c.dof();
            let [q, v, a, w] = state(n);
            let y: Vec<f64> = q.iter().chain(&v).chain(&a).copied().collect();
            let wd: Vec<Dual64> = w.iter().map(|&x| Dual64::from_re(x)).collect();
            let mut scale: f64 = 0.0;
            let mut worst: f64 = 0.0;
            for d in 0..3 * n {
                let mut yd: Vec<Dual64> = y.iter().map(|&x| Dual64::from_re(x)).collect();
                yd[d].eps = 1.0;
                let (mut td, mut gd) = (
                    vec![Dual64::from_re(0.0); n],
                    vec![Dual64::from_re(0.0); 3 * n],
                );
                c.inverse_dynamics_adjoint(
                    &yd[..n],
                    &yd[n..2 * n],
                    &yd[2 * n..],
                    &wd,
                    &mut td,
                    &mut gd,
                );
                for k in 0..3 * n {
                    let mut yh: Vec<HyperDual64> =
                        y.iter().map(|&x| HyperDual64::from_re(x)).collect();
                    yh[k].eps1 = 1.0;
                    yh[d].eps2 = 1.0;
                    let mut th = vec![HyperDual64::from_re(0.0); n];
                    c.inverse_dynamics(&yh[..n], &yh[n..2 * n], &yh[2 * n..], &mut th);
                    let want: f64 = th.iter().zip(&w).map(|(t, w)| t.eps1eps2 * w).sum();
                    scale = scale.max(want.abs());
                    worst = worst.max((gd[k].eps - want).abs());
                }
            }
            assert!(scale > 1.0, "{}: Hessian too small to check", c.name);
            assert!(
                worst <= 1e-10 * scale,
                "{}: worst {worst:e} of {scale:e}",
                c.name
            );
        }
    }
}

#[cfg(test)]
mod task_point_tests {
    use super::*;
    use num_dual::{Dual64, HyperDual64};

    fn chains() -> Vec<Chain> {
        let arm = crate::task::Task::new(crate::task::TaskKind::Arm)
            .unwrap()
            .model
            .as_chain()
            .unwrap()
            .clone();
        let nlink = crate::task::Task::new(crate::task::TaskKind::Nlink { links: 5 })
            .unwrap()
            .model
            .as_chain()
            .unwrap()
            .clone();
        vec![super::tests::tree(), arm, nlink]
    }

    /// The closed-form task-point Jacobian and weighted Hessian equal dual and hyper-dual
    /// passes through the generic forward kinematics, and finite differences.
    #[test]
    fn closed_form_task_derivatives_match_duals_and_finite_differences() {
        for c in chains() {
            let n = c.dof();
            let q: Vec<f64> = (0..n).map(|i| (0.9 * i as f64 + 0.3).sin()).collect();
            let w = [0.7, -1.3, 0.4];
            let mut jac = vec![[0.0; 3]; n];
            let p = c.task_jacobian(&q, &mut jac);
            let mut hess = vec![0.0; n * n];
            c.task_hessian_weighted(&q, w, &mut hess);
            let p0 = c.task_point(&q);
            for k in 0..3 {
                assert!((p[k] - p0[k]).abs() < 1e-14);
            }
            let eps = 1e-6;
            for j in 0..n {
                let mut qd: Vec<Dual64> = q.iter().map(|&x| Dual64::from_re(x)).collect();
                qd[j].eps = 1.0;
                let pd = c.task_point(&qd);
                let (mut qp, mut qm) = (q.clone(), q.clone());
                qp[j] += eps;
                qm[j] -= eps;
                let (pp, pm) = (c.task_point(&qp), c.task_point(&qm));
                for k in 0..3 {
                    assert!(
                        (jac[j][k] - pd[k].eps).abs() < 1e-12,
                        "{} J[{j}][{k}]",
                        c.name
                    );
                    let fd = (pp[k] - pm[k]) / (2.0 * eps);
                    assert!(
                        (jac[j][k] - fd).abs() < 1e-7,
                        "{} J[{j}][{k}] vs fd",
                        c.name
                    );
                }
                for i in 0..n {
                    let mut qh: Vec<HyperDual64> =
                        q.iter().map(|&x| HyperDual64::from_re(x)).collect();
                    qh[i].eps1 = 1.0;
                    qh[j].eps2 = 1.0;
                    let ph = c.task_point(&qh);
                    let want: f64 = (0..3).map(|k| w[k] * ph[k].eps1eps2).sum();
                    assert!(
                        (hess[i * n + j] - want).abs() < 1e-12,
                        "{} H[{i}][{j}]: {} vs {want}",
                        c.name,
                        hess[i * n + j]
                    );
                }
                // Finite differences of the weighted Jacobian column j.
                let (mut jp, mut jm) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n]);
                c.task_jacobian(&qp, &mut jp);
                c.task_jacobian(&qm, &mut jm);
                for i in 0..n {
                    let fd: f64 = (0..3)
                        .map(|k| w[k] * (jp[i][k] - jm[i][k]) / (2.0 * eps))
                        .sum();
                    assert!(
                        (hess[i * n + j] - fd).abs() < 1e-7,
                        "{} H[{i}][{j}] vs fd",
                        c.name
                    );
                }
            }
        }
    }
}
