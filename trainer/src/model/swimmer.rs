//! The paper's swimmer (section IV-B): three slender links in a horizontal plane, a free planar
//! base and two actuated joints, in water with anisotropic drag and a current against it.
//!
//! Coordinates `q = (x, y, θ, φ_front, φ_rear)`: the middle link's centre and heading (the
//! unactuated floating base: prismatic x, prismatic y, revolute z), then the front joint (at the
//! middle link's front end, `+L/2` along it) and the rear joint (at `−L/2`). The rigid-body part
//! is a [`Chain`] with massless prismatic bodies; the drag of [`SlenderDrag`] enters as an
//! external force, `τ = M q̈ + c − Σ_p J_pᵀ F_p(q, q̇)`, written over [`Scalar`] so that the
//! optimizer's derivatives stay exact. The plane is horizontal and the links neutrally buoyant,
//! so gravity does no work. Every number and its reason: `docs/tasks.md`.

use super::chain::{Body, Chain, JointKind, TaskPoint};
use super::drag::SlenderDrag;
use super::scalar::Scalar;
use super::Model;
use nalgebra::DMatrix;

/// Number of coordinates.
pub const SWIMMER_DOF: usize = 5;

/// The swimmer's parameters (`docs/tasks.md`): geometry, water, current, actuation and drag
/// law, the same type sim_node's rapier swimmer is built from; `SwimmerParams::default()` is
/// the shipped swimmer, `msgs::robots::SWIMMER`.
pub type SwimmerParams = msgs::robots::SwimmerNumbers;

/// The swimmer model.
#[derive(Debug, Clone)]
pub struct Swimmer {
    pub params: SwimmerParams,
    pub drag: SlenderDrag,
    /// Mass of each link (kg): neutrally buoyant, `ρ π d²/4 L`.
    pub link_mass: f64,
    chain: Chain,
    efforts: Vec<f64>,
    limits: Vec<(f64, f64)>,
}

/// Why a swimmer could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SwimmerError {
    #[error("swimmer: link length, diameter, joint effort, joint range, density and drag smoothing speed must be positive and finite, the drag coefficients finite and >= 0, at least one drag segment, the current and its force finite")]
    Invalid,
}

impl Swimmer {
    pub fn new(params: SwimmerParams) -> Result<Self, SwimmerError> {
        let (l, d) = (params.link_length, params.link_diameter);
        let positive = [
            l,
            d,
            params.joint_effort,
            params.joint_range,
            params.density,
            params.smoothing_speed,
        ]
        .iter()
        .all(|x| x.is_finite() && *x > 0.0);
        let coefficients = [params.normal_coefficient, params.axial_coefficient]
            .iter()
            .all(|x| x.is_finite() && *x >= 0.0);
        let finite = params
            .current
            .iter()
            .chain(&params.current_force)
            .all(|x| x.is_finite());
        if !positive || !coefficients || !finite || params.segments == 0 {
            return Err(SwimmerError::Invalid);
        }
        let drag = SlenderDrag {
            density: params.density,
            length: l,
            diameter: d,
            normal_coefficient: params.normal_coefficient,
            axial_coefficient: params.axial_coefficient,
            segments: params.segments,
            smoothing_speed: params.smoothing_speed,
        };
        let m = params.density * std::f64::consts::PI * d * d / 4.0 * l;
        // Solid cylinder about its centre: axial m d²/8, transverse m (L²/12 + d²/16).
        let it = m * (l * l / 12.0 + d * d / 16.0);
        let inertia = [[m * d * d / 8.0, 0.0, 0.0], [0.0, it, 0.0], [0.0, 0.0, it]];
        let id = super::scalar::IDENTITY3;
        let body =
            |joint: &str, parent, kind, axis, pos, mass, com, inertia, effort, limits| Body {
                joint: joint.to_string(),
                parent,
                kind,
                axis,
                rot_tree: id,
                pos_tree: pos,
                mass,
                com,
                inertia,
                damping: 0.0,
                effort,
                limits,
                velocity: f64::INFINITY,
            };
        let free = (f64::NEG_INFINITY, f64::INFINITY);
        let joint = (-params.joint_range, params.joint_range);
        let zero3 = [[0.0; 3]; 3];
        let inf = f64::INFINITY;
        let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let e = params.joint_effort;
        let names = msgs::robots::SWIMMER_JOINTS;
        let bodies = vec![
            body(
                names[0],
                None,
                JointKind::Prismatic,
                x,
                [0.0; 3],
                0.0,
                [0.0; 3],
                zero3,
                inf,
                free,
            ),
            body(
                names[1],
                Some(0),
                JointKind::Prismatic,
                y,
                [0.0; 3],
                0.0,
                [0.0; 3],
                zero3,
                inf,
                free,
            ),
            body(
                names[2],
                Some(1),
                JointKind::Revolute,
                z,
                [0.0; 3],
                m,
                [0.0; 3],
                inertia,
                inf,
                free,
            ),
            body(
                names[3],
                Some(2),
                JointKind::Revolute,
                z,
                [l / 2.0, 0.0, 0.0],
                m,
                [l / 2.0, 0.0, 0.0],
                inertia,
                e,
                joint,
            ),
            body(
                names[4],
                Some(2),
                JointKind::Revolute,
                z,
                [-l / 2.0, 0.0, 0.0],
                m,
                [-l / 2.0, 0.0, 0.0],
                inertia,
                e,
                joint,
            ),
        ];
        let chain = Chain::new(
            "swimmer".to_string(),
            bodies,
            [0.0; 3],
            TaskPoint {
                body: Some(2),
                offset: [0.0; 3],
            },
        );
        let efforts = chain.effort_limits().to_vec();
        let limits = chain.position_limits().to_vec();
        Ok(Swimmer {
            params,
            drag,
            link_mass: m,
            chain,
            efforts,
            limits,
        })
    }

    /// The rigid-body part (no drag): a fixed-base chain with the floating base as joints.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Heading, centre, and the world point each link turns about (for the Jacobian columns of
    /// its own joint) of the three links: middle, front, rear.
    fn links<S: Scalar>(&self, q: &[S]) -> [(S, [S; 2], [S; 2]); 3] {
        let h = self.params.link_length * 0.5;
        let c0 = [q[0], q[1]];
        let (s0, k0) = q[2].sin_cos();
        let a1 = q[2] + q[3];
        let a2 = q[2] + q[4];
        let (s1, k1) = a1.sin_cos();
        let (s2, k2) = a2.sin_cos();
        let j1 = [c0[0] + k0 * h, c0[1] + s0 * h];
        let j2 = [c0[0] - k0 * h, c0[1] - s0 * h];
        let c1 = [j1[0] + k1 * h, j1[1] + s1 * h];
        let c2 = [j2[0] - k2 * h, j2[1] - s2 * h];
        [(q[2], c0, c0), (a1, c1, j1), (a2, c2, j2)]
    }

    /// Every drag segment: link index, world midpoint, its velocity, the link axis and the
    /// force on it, in the order links (middle, front, rear) × segments (rear to front end).
    pub fn drag_segments<S: Scalar>(&self, q: &[S], v: &[S]) -> Vec<DragSegment<S>> {
        let links = self.links(q);
        let mut out = Vec::with_capacity(3 * self.drag.segments);
        for (k, &(angle, centre, pivot)) in links.iter().enumerate() {
            let (s, c) = angle.sin_cos();
            let e = [c, s];
            // The rear link extends backwards from its joint: its segments run from the joint
            // (offset +L/2 from its centre along e) outwards, which `midpoints` covers either way.
            for off in self.drag.midpoints() {
                let p = [centre[0] + e[0] * off, centre[1] + e[1] * off];
                let cols = self.columns(k, p, pivot, q);
                let mut pdot = [S::zero(); 2];
                for (col, &vi) in cols.iter().zip(v) {
                    pdot[0] += col[0] * vi;
                    pdot[1] += col[1] * vi;
                }
                let force = self.drag.segment_force(e, pdot, self.params.current);
                out.push(DragSegment {
                    link: k,
                    point: p,
                    velocity: pdot,
                    axis: e,
                    force,
                    columns: cols,
                });
            }
        }
        out
    }

    /// `∂p/∂q_j` of a point `p` on link `k`: `(1,0)`, `(0,1)`, `ẑ × (p − c_0)` for the base, and
    /// `ẑ × (p − joint)` for the link's own joint.
    fn columns<S: Scalar>(&self, k: usize, p: [S; 2], pivot: [S; 2], q: &[S]) -> [[S; 2]; 5] {
        let z = S::zero();
        let perp = |o: [S; 2]| [-(p[1] - o[1]), p[0] - o[0]];
        let mut cols = [
            [S::one(), z],
            [z, S::one()],
            perp([q[0], q[1]]),
            [z, z],
            [z, z],
        ];
        if k > 0 {
            cols[2 + k] = perp(pivot);
        }
        cols
    }

    /// The generalized force of the water, `Q = Σ_p J_pᵀ (F_p + F_c / 3K)` (N on x, y; N·m on
    /// the angles): each segment's drag `F_p` and its share of the current's body force `F_c`
    /// ([`SwimmerParams::current_force`]).
    pub fn generalized_drag<S: Scalar>(&self, q: &[S], v: &[S]) -> [S; SWIMMER_DOF] {
        let mut out = [S::zero(); SWIMMER_DOF];
        let segments = self.drag_segments(q, v);
        let share = 1.0 / segments.len() as f64;
        let fc = self.params.current_force.map(|f| f * share);
        for seg in segments {
            let f = [seg.force[0] + fc[0], seg.force[1] + fc[1]];
            for (o, col) in out.iter_mut().zip(&seg.columns) {
                *o += col[0] * f[0] + col[1] * f[1];
            }
        }
        out
    }

    /// Centre of mass in the plane.
    pub fn centre_of_mass<S: Scalar>(&self, q: &[S]) -> [S; 2] {
        let links = self.links(q);
        let third = 1.0 / 3.0;
        [
            (links[0].1[0] + links[1].1[0] + links[2].1[0]) * third,
            (links[0].1[1] + links[1].1[1] + links[2].1[1]) * third,
        ]
    }
}

/// One drag segment of [`Swimmer::drag_segments`].
#[derive(Debug, Clone, Copy)]
pub struct DragSegment<S> {
    pub link: usize,
    pub point: [S; 2],
    pub velocity: [S; 2],
    pub axis: [S; 2],
    /// Force of the water on the segment (N).
    pub force: [S; 2],
    /// `∂point/∂q_j`.
    pub columns: [[S; 2]; SWIMMER_DOF],
}

impl Model for Swimmer {
    fn dof(&self) -> usize {
        SWIMMER_DOF
    }
    fn joint_names(&self) -> &[String] {
        self.chain.joint_names()
    }
    fn effort_limits(&self) -> &[f64] {
        &self.efforts
    }
    fn position_limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    /// `μ = 1` (N⁻² per step): the default 1e4 made the Hessian's condition about 1e14
    /// (`∂F/∂q ≈ m/h²`), and no gains could be factored at the solutions; with 1 and the
    /// multiplier updates the forces end below 1e-6 N (`docs/decisions/020-physics-constraints.md`).
    fn physics_weight(&self) -> f64 {
        1.0
    }
    fn actuated(&self) -> Vec<bool> {
        vec![false, false, false, true, true]
    }

    /// `τ = M q̈ + c − Q_drag(q, q̇)`.
    fn inverse_dynamics<S: Scalar>(&self, q: &[S], v: &[S], a: &[S], tau: &mut [S]) {
        self.chain.inverse_dynamics(q, v, a, tau);
        let drag = self.generalized_drag(q, v);
        for (t, d) in tau.iter_mut().zip(drag) {
            *t -= d;
        }
    }

    /// The chain's reverse sweep for the rigid bodies, forward-mode duals for the drag (a
    /// function of `(q, q̇)` only: `2n` passes).
    fn inverse_dynamics_vjp<S: Scalar>(
        &self,
        q: &[S],
        v: &[S],
        a: &[S],
        w: &[S],
        tau: &mut [S],
        grad: &mut [S],
    ) {
        use num_dual::Dual;
        let n = SWIMMER_DOF;
        self.chain.inverse_dynamics_vjp(q, v, a, w, tau, grad);
        let lift = |x: &[S]| -> Vec<Dual<S>> { x.iter().map(|&x| Dual::from_re(x)).collect() };
        let (mut qd, mut vd) = (lift(q), lift(v));
        let wq = |d: &[Dual<S>; SWIMMER_DOF]| -> S {
            d.iter()
                .zip(w)
                .fold(S::zero(), |acc, (x, &wi)| acc + x.eps * wi)
        };
        for d in 0..n {
            qd[d].eps = S::one();
            grad[d] -= wq(&self.generalized_drag(&qd, &vd));
            qd[d].eps = S::zero();
            vd[d].eps = S::one();
            grad[n + d] -= wq(&self.generalized_drag(&qd, &vd));
            vd[d].eps = S::zero();
        }
        let drag = self.generalized_drag(q, v);
        for (t, d) in tau.iter_mut().zip(drag) {
            *t -= d;
        }
    }

    /// Two numbers per drag segment (links × segments, the order of
    /// [`Swimmer::drag_segments`]).
    fn drag_force_count(&self) -> usize {
        2 * 3 * self.drag.segments
    }

    /// Each segment's drag `F_s / √ℓ_s`, x then y (the current's body force is no drag: it
    /// stays out).
    fn drag_forces<S: Scalar>(&self, q: &[S], v: &[S], out: &mut [S]) {
        let k = 1.0 / self.drag.segment_length().sqrt();
        for (seg, o) in self.drag_segments(q, v).iter().zip(out.chunks_exact_mut(2)) {
            o[0] = seg.force[0] * k;
            o[1] = seg.force[1] * k;
        }
    }

    /// The rigid-body mass matrix (the drag does not depend on `q̈`).
    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        self.chain.mass_matrix(q)
    }

    /// The centre of mass (z = 0): its velocity is the swimming speed the task asks for.
    fn task_point<S: Scalar>(&self, q: &[S]) -> [S; 3] {
        let c = self.centre_of_mass(q);
        [c[0], c[1], S::zero()]
    }
}

#[cfg(test)]
mod tests;
