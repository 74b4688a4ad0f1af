//! Running a policy: the control and its Jacobian for a state and target, allocation-free.

use std::ops::Deref;

use super::features::FeatureScratch;
use super::gravity::GravityScratch;
use super::Policy;

/// Why an evaluation was refused (the inputs, never the policy: that was validated on load).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("{what} has {got} values, the policy expects {want}")]
    Size {
        what: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{0} is not finite")]
    NonFinite(&'static str),
}

/// `ln(1 + eˣ)`, without overflow.
#[inline]
pub fn softplus(x: f64) -> f64 {
    if x > 30.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// The derivative of softplus, the logistic function.
#[inline]
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Scratch space for evaluating one policy; create it once, call it every control period.
/// `P` is how it holds the policy: a borrow (`Policy::evaluator`) or a shared pointer such as
/// `Arc<Policy>` ([`Evaluator::new`]), so a node can own both and swap them together.
#[derive(Debug, Clone)]
pub struct Evaluator<P: Deref<Target = Policy> + Clone> {
    policy: P,
    /// Normalized inputs.
    z: Vec<f64>,
    /// Per layer: outputs (activated for hidden layers), pre-activations' slopes.
    act: Vec<Vec<f64>>,
    slope: Vec<Vec<f64>>,
    /// Tangents: ∂(normalized input)/∂(q, v) and per layer ∂(layer output)/∂(q, v), row-major
    /// `width × 2n`.
    tz: Vec<f64>,
    tan: Vec<Vec<f64>>,
    fs: FeatureScratch,
    gravity: Option<GravityBuffers>,
    /// Whether the file's holding torque is added to the commands (the default; see
    /// [`Evaluator::leave_out_gravity`]).
    add_gravity: bool,
    /// The target's velocity the next evaluations see ([`Evaluator::set_target_velocity`]).
    target_velocity: [f64; 3],
}

/// The gravity model's positions, torques, Jacobian and scratch.
#[derive(Debug, Clone)]
struct GravityBuffers {
    q: Vec<f64>,
    tau: Vec<f64>,
    jac: Vec<f64>,
    scratch: GravityScratch,
}

impl Policy {
    /// An evaluator borrowing this policy (allocates its buffers once).
    pub fn evaluator(&self) -> Evaluator<&Policy> {
        Evaluator::new(self)
    }
}

impl<P: Deref<Target = Policy> + Clone> Evaluator<P> {
    /// An evaluator holding `policy` (allocates its buffers once).
    pub fn new(policy: P) -> Evaluator<P> {
        let p: &Policy = &policy;
        let d = 2 * p.joints();
        let z = vec![0.0; p.inputs()];
        let act = p.layers.iter().map(|l| vec![0.0; l.outputs]).collect();
        let slope = p.layers.iter().map(|l| vec![0.0; l.outputs]).collect();
        let tz = vec![0.0; p.inputs() * d];
        let tan = p.layers.iter().map(|l| vec![0.0; l.outputs * d]).collect();
        let fs = p.features.scratch();
        let gravity = p.meta.gravity_compensation.as_ref().map(|g| {
            let nb = g.bodies.len();
            GravityBuffers {
                q: vec![0.0; nb],
                tau: vec![0.0; nb],
                jac: vec![0.0; nb * nb],
                scratch: g.scratch(),
            }
        });
        Evaluator {
            policy,
            z,
            act,
            slope,
            tz,
            tan,
            fs,
            gravity,
            add_gravity: true,
            target_velocity: [0.0; 3],
        }
    }

    /// The target's velocity (m/s, in the target's frame) that the following evaluations see,
    /// until it is set again; zero at first: a still target. Only a policy with the
    /// `target_velocity` feature reads it ([`Evaluator::sees_target_velocity`]); an evaluation
    /// refuses a non-finite value.
    pub fn set_target_velocity(&mut self, velocity: [f64; 3]) {
        self.target_velocity = velocity;
    }

    /// Whether the policy reads the target's velocity (its `target_velocity` feature).
    pub fn sees_target_velocity(&self) -> bool {
        self.policy
            .meta
            .features
            .contains(&super::Feature::TargetVelocity)
    }

    /// With `true`, the commands leave out the holding torque of the file's
    /// `gravity_compensation` (and its Jacobian): the network's output alone, for a robot whose
    /// torque interface adds `g(q)` itself (a Franka's does). A policy without the model is
    /// unaffected: its network output carries whatever holding torque it learned, which such a
    /// robot would add a second time (`policy_node` refuses that pairing).
    pub fn leave_out_gravity(&mut self, leave_out: bool) {
        self.add_gravity = !leave_out;
    }

    /// The policy being evaluated.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }
    /// The raw (unclamped) command `u` for joint positions `q` and velocities `v` (in the
    /// policy's `joint_names` order) and `target`.
    pub fn control(
        &mut self,
        q: &[f64],
        v: &[f64],
        target: &[f64; 3],
        u: &mut [f64],
    ) -> Result<(), EvalError> {
        self.run(q, v, target, u, None)
    }

    /// The command and its Jacobian `∂u/∂(q, v)`, row-major `outputs × 2n`.
    pub fn control_and_jacobian(
        &mut self,
        q: &[f64],
        v: &[f64],
        target: &[f64; 3],
        u: &mut [f64],
        jac: &mut [f64],
    ) -> Result<(), EvalError> {
        let want = self.policy.outputs() * 2 * self.policy.joints();
        if jac.len() != want {
            return Err(EvalError::Size {
                what: "the Jacobian buffer",
                got: jac.len(),
                want,
            });
        }
        self.run(q, v, target, u, Some(jac))
    }

    /// Clamps a command to the policy's control limits, in place.
    pub fn clamp(&self, u: &mut [f64]) {
        for (x, l) in u.iter_mut().zip(&self.policy.meta.control_limits) {
            *x = x.clamp(-l, *l);
        }
    }

    fn run(
        &mut self,
        q: &[f64],
        v: &[f64],
        target: &[f64; 3],
        u: &mut [f64],
        jac: Option<&mut [f64]>,
    ) -> Result<(), EvalError> {
        let p = self.policy.clone();
        let p: &Policy = &p;
        let n = p.joints();
        let d = 2 * n;
        let check = |what, got: usize, want| {
            if got == want {
                Ok(())
            } else {
                Err(EvalError::Size { what, got, want })
            }
        };
        check("the joint positions", q.len(), n)?;
        check("the joint velocities", v.len(), n)?;
        check("the command buffer", u.len(), p.outputs())?;
        if !q.iter().all(|x| x.is_finite()) {
            return Err(EvalError::NonFinite("a joint position"));
        }
        if !v.iter().all(|x| x.is_finite()) {
            return Err(EvalError::NonFinite("a joint velocity"));
        }
        if !target.iter().all(|x| x.is_finite()) {
            return Err(EvalError::NonFinite("the target"));
        }
        if !self.target_velocity.iter().all(|x| x.is_finite()) {
            return Err(EvalError::NonFinite("the target velocity"));
        }
        let tangents = jac.is_some();
        let norm = &p.norm;
        let dz = if tangents {
            Some(&mut self.tz[..])
        } else {
            None
        };
        let goal = super::TargetState {
            position: *target,
            velocity: self.target_velocity,
        };
        p.features.eval(q, v, &goal, &mut self.z, dz, &mut self.fs);
        for i in 0..self.z.len() {
            let s = norm.input_std[i];
            self.z[i] = (self.z[i] - norm.input_mean[i]) / s;
            if tangents {
                for c in 0..d {
                    self.tz[i * d + c] /= s;
                }
            }
        }
        // Layers.
        let last = p.layers.len() - 1;
        for (li, layer) in p.layers.iter().enumerate() {
            let (before, after) = self.act.split_at_mut(li);
            let input: &[f64] = if li == 0 { &self.z } else { &before[li - 1] };
            let out = &mut after[0];
            for o in 0..layer.outputs {
                let row = &layer.weight[o * layer.inputs..(o + 1) * layer.inputs];
                let a: f64 = layer.bias[o] + row.iter().zip(input).map(|(w, x)| w * x).sum::<f64>();
                if li == last {
                    out[o] = a;
                    self.slope[li][o] = 1.0;
                } else {
                    out[o] = softplus(a);
                    self.slope[li][o] = sigmoid(a);
                }
            }
            if tangents {
                let (tb, ta) = self.tan.split_at_mut(li);
                let tin: &[f64] = if li == 0 { &self.tz } else { &tb[li - 1] };
                let tout = &mut ta[0];
                for o in 0..layer.outputs {
                    let s = self.slope[li][o];
                    let row = &layer.weight[o * layer.inputs..(o + 1) * layer.inputs];
                    for c in 0..d {
                        let mut acc = 0.0;
                        for (i, w) in row.iter().enumerate() {
                            acc += w * tin[i * d + c];
                        }
                        tout[o * d + c] = s * acc;
                    }
                }
            }
        }
        let y = &self.act[last];
        for o in 0..u.len() {
            u[o] = norm.output_mean[o] + norm.output_std[o] * y[o];
        }
        let mut jac = jac;
        if let Some(jac) = jac.as_deref_mut() {
            let t = &self.tan[last];
            for o in 0..u.len() {
                for c in 0..d {
                    jac[o * d + c] = norm.output_std[o] * t[o * d + c];
                }
            }
        }
        if let (true, Some(model), Some(map), Some(g)) = (
            self.add_gravity,
            p.meta.gravity_compensation.as_ref(),
            p.gravity.as_ref(),
            self.gravity.as_mut(),
        ) {
            for (qb, &i) in g.q.iter_mut().zip(&map.state_index) {
                *qb = q[i];
            }
            let gj = if tangents { Some(&mut g.jac[..]) } else { None };
            model.torques(&g.q, &mut g.tau, gj, &mut g.scratch);
            let nb = g.q.len();
            for (o, &b) in map.command_body.iter().enumerate() {
                u[o] += g.tau[b];
                if let Some(jac) = jac.as_deref_mut() {
                    for (k, &i) in map.state_index.iter().enumerate() {
                        jac[o * d + i] += g.jac[b * nb + k];
                    }
                }
            }
        }
        if !u.iter().all(|x| x.is_finite()) {
            return Err(EvalError::NonFinite("the network output"));
        }
        Ok(())
    }
}
