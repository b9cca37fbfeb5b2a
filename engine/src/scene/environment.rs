//! The static environment: every environment asset's meshes baked into world space,
//! node overrides applied (moved or hidden nodes), and one BVH built over them.
use super::asset::AssetRecord;
use super::import::Binding;
use super::spec::NodeOverride;
use super::static_model::{push_triangles, world_positions};
use crate::error::{EngineError, InputPath, Result};
use crate::rig::local_to_model;
use crate::trace::{TriangleSet, TriangleSetBuilder, PART_ENVIRONMENT};
use glam::Mat4;
use std::sync::Arc;

/// Bakes every environment asset's meshes into world space, with node overrides
/// applied, and builds the BVH. An unknown or ambiguous node `k` is reported at
/// `node_at(k)`.
pub(super) fn bake_environment(
    envs: &[Arc<AssetRecord>],
    overrides: &[NodeOverride],
    node_at: &dyn Fn(usize) -> InputPath,
) -> Result<TriangleSet> {
    // Resolve each override to (asset, joint); names must be unique across assets.
    let mut targets = Vec::with_capacity(overrides.len());
    for (k, o) in overrides.iter().enumerate() {
        let hits: Vec<(usize, usize)> = envs
            .iter()
            .enumerate()
            .flat_map(|(a, e)| {
                let names = &e.imported.skeleton.names;
                names
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| **n == o.node)
                    .map(move |(j, _)| (a, j))
            })
            .collect();
        match hits.as_slice() {
            [one] => targets.push(*one),
            [] => {
                return Err(EngineError::invalid(
                    node_at(k),
                    format!("unknown environment node '{}'", o.node),
                ))
            }
            _ => {
                return Err(EngineError::invalid(
                    node_at(k),
                    format!(
                        "node name '{}' is ambiguous across the scene's environment assets",
                        o.node
                    ),
                ))
            }
        }
    }
    let mut out = TriangleSetBuilder::default();
    for (a, env) in envs.iter().enumerate() {
        let asset = &env.imported;
        let skel = &asset.skeleton;
        let mut locals = skel.rest.clone();
        let mut hidden = vec![false; skel.len()];
        for (o, &(ta, j)) in overrides.iter().zip(&targets) {
            if ta == a {
                if let Some(t) = o.transform {
                    locals[j] = t;
                }
                hidden[j] = o.hidden;
            }
        }
        for j in 0..skel.len() {
            if let Some(p) = skel.parents[j] {
                hidden[j] |= hidden[p];
            }
        }
        let mut model = vec![Mat4::IDENTITY; skel.len()];
        local_to_model(skel, Mat4::IDENTITY, &locals, 0, &mut model);
        for m in &asset.meshes {
            let joint = match m.binding {
                Binding::Rigid { joint } => joint,
                // A skinned mesh is as hidden as the node that instantiates it.
                Binding::Skinned { .. } => skel.find(&m.node_name).unwrap_or(0),
            };
            if hidden[joint] {
                continue;
            }
            let world = world_positions(asset, &model, m);
            push_triangles(
                &mut out,
                &world,
                &m.triangles,
                m.texture.as_ref(),
                m.albedo,
                |_| PART_ENVIRONMENT,
            );
        }
    }
    Ok(out.build())
}
