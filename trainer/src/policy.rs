//! From a trained network to the policy file of `msgs`: features, kinematics, normalization and
//! provenance.

use msgs::policy::{
    chain_indices, Activation, ChainJoint, FeatureMap, JointType, KinematicChain, Layer,
    Normalization, Policy, PolicyError, PolicyMeta, Provenance,
};

use crate::model::{Chain, JointKind, Model};
use crate::regression::Architecture;
use crate::task::Task;

/// The serial chain from the base to the task point, in the file's form.
pub fn kinematic_chain(chain: &Chain) -> KinematicChain {
    let mut path = Vec::new();
    let mut body = chain.task_point.body;
    while let Some(b) = body {
        path.push(b);
        body = chain.bodies[b].parent;
    }
    path.reverse();
    KinematicChain {
        joints: path
            .iter()
            .map(|&b| {
                let body = &chain.bodies[b];
                ChainJoint {
                    joint: body.joint.clone(),
                    kind: match body.kind {
                        JointKind::Revolute => JointType::Revolute,
                        JointKind::Prismatic => JointType::Prismatic,
                    },
                    axis: body.axis,
                    translation: body.pos_tree,
                    rotation: body.rot_tree,
                }
            })
            .collect(),
        offset: chain.task_point.offset,
    }
}

/// The feature map of a task's policy.
pub fn feature_map(task: &Task) -> FeatureMap {
    let names = task.model.joint_names();
    let chain = kinematic_chain(&task.model);
    let index = chain_indices(names, &task.features, Some(&chain))
        .expect("the chain's joints are the model's");
    FeatureMap::new(names.len(), task.features.clone(), Some(chain), index)
}

/// Packs a trained network into a validated policy.
pub fn build_policy(
    task: &Task,
    arch: &Architecture,
    params: &[f64],
    norm: Normalization,
    training: Provenance,
) -> Result<Policy, PolicyError> {
    let names = task.model.joint_names().to_vec();
    let layers = (0..arch.layers())
        .map(|l| {
            let (fi, fo) = (arch.widths[l], arch.widths[l + 1]);
            let o = arch.offset(l);
            Layer {
                inputs: fi,
                outputs: fo,
                weight: params[o..o + fi * fo].to_vec(),
                bias: params[o + fi * fo..o + fi * fo + fo].to_vec(),
            }
        })
        .collect();
    let meta = PolicyMeta {
        task: task.name.clone(),
        robot: task.model.name.clone(),
        joint_names: names.clone(),
        command_names: names,
        features: task.features.clone(),
        activation: Activation::Softplus,
        control_limits: task.model.effort_limits().to_vec(),
        period: task.h,
        chain: Some(kinematic_chain(&task.model)),
        training,
        locked: task.locked.clone(),
        task_hash: task.file_hash.clone(),
    };
    Policy::new(meta, layers, norm)
}
