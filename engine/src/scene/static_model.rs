//! Rigid geometry baked into one space (environments, props) and the triangle rules
//! shared with the character.
use super::import::{
    Binding, ImportedAsset, LightKind as ImportedLightKind, MeshInstance, MeshTexture,
};
use crate::rig::{local_to_model, skin_positions, MorphWeights, SkinnedMesh};
use crate::trace::{AlbedoTexture, Light, LightKind, PartId, TriangleSetBuilder};
use glam::{Mat4, Vec2, Vec3, Vec3A};
use obvhs::triangle::Triangle;
use std::sync::Arc;

/// Rigid geometry baked into one space (an environment in world space, a prop in its
/// attachment space), with its lights.
#[derive(Clone, Debug, Default)]
pub struct StaticModel {
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    pub albedo: Vec<f32>,
    /// Per triangle, its base colour texture and vertex UVs, if textured.
    pub texture: Vec<Option<TriangleTexture>>,
    pub lights: Vec<Light>,
}

/// A triangle's base colour texture and the UVs of its three vertices.
pub type TriangleTexture = (Arc<AlbedoTexture>, [Vec2; 3]);

/// Adds a mesh's triangles over vertex positions `world`; `part(t)` is triangle t's part.
pub(super) fn push_triangles<V: Copy + Into<Vec3A>>(
    out: &mut TriangleSetBuilder,
    world: &[V],
    triangles: &[[u32; 3]],
    texture: Option<&MeshTexture>,
    albedo: f32,
    part: impl Fn(usize) -> PartId,
) {
    for (k, t) in triangles.iter().enumerate() {
        let tex = triangle_texture(texture, t);
        out.push(
            triangle_over(world, t),
            part(k),
            albedo,
            tex.as_ref().map(|(a, uv)| (a, *uv)),
        );
    }
}

/// The texture and UVs of triangle `t` of a mesh, if it is textured.
fn triangle_texture(tex: Option<&MeshTexture>, t: &[u32; 3]) -> Option<TriangleTexture> {
    tex.map(|m| (m.albedo.clone(), t.map(|i| Vec2::from(m.uvs[i as usize]))))
}

/// A mesh's vertices in the asset's world space for joint matrices `model`, morphed by
/// its default weights: rigid meshes follow their joint, skinned ones are skinned (at
/// rest, their bind pose).
pub(super) fn world_positions(
    asset: &ImportedAsset,
    model: &[Mat4],
    mesh: &MeshInstance,
) -> Vec<Vec3> {
    let morphed = mesh
        .morph
        .as_ref()
        .and_then(|m| m.apply(&mesh.positions, MorphWeights::defaults()));
    let positions = morphed.as_deref().unwrap_or(&mesh.positions);
    match &mesh.binding {
        Binding::Rigid { joint } => positions
            .iter()
            .map(|p| model[*joint].transform_point3(*p))
            .collect(),
        Binding::Skinned { joints, weights } => {
            let skin: Vec<Mat4> = model
                .iter()
                .zip(&asset.inverse_bind)
                .map(|(m, ib)| *m * *ib)
                .collect();
            let skinned = SkinnedMesh {
                positions: positions.to_vec(),
                joints: joints.clone(),
                weights: weights.clone(),
            };
            let mut out = vec![Vec3::ZERO; positions.len()];
            skin_positions(&skinned, &skin, &mut out);
            out
        }
    }
}

impl StaticModel {
    /// Bakes every mesh at its rest placement (skinned meshes skinned at rest).
    pub fn from_imported(asset: &ImportedAsset) -> StaticModel {
        let mut model = vec![Mat4::IDENTITY; asset.skeleton.len()];
        local_to_model(
            &asset.skeleton,
            Mat4::IDENTITY,
            &asset.skeleton.rest,
            0,
            &mut model,
        );
        let mut out = StaticModel::default();
        for m in &asset.meshes {
            let base = out.positions.len() as u32;
            out.positions.extend(world_positions(asset, &model, m));
            out.triangles
                .extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
            out.albedo
                .extend(std::iter::repeat_n(m.albedo, m.triangles.len()));
            out.texture.extend(
                m.triangles
                    .iter()
                    .map(|t| triangle_texture(m.texture.as_ref(), t)),
            );
        }
        out.lights = asset
            .lights
            .iter()
            .map(|l| Light {
                name: l.name.clone(),
                intensity: l.intensity * super::import::rec709_luminance(l.color.to_array()),
                casts_shadows: true,
                kind: match l.kind {
                    ImportedLightKind::Point => LightKind::Point {
                        position: l.position,
                    },
                    ImportedLightKind::Directional => LightKind::Directional {
                        direction: l.direction,
                    },
                    ImportedLightKind::Spot {
                        inner_cone,
                        outer_cone,
                    } => LightKind::Spot {
                        position: l.position,
                        direction: l.direction,
                        inner_cone,
                        outer_cone,
                    },
                },
            })
            .collect();
        out
    }

    /// Triangle `k` transformed by `xf`.
    #[inline]
    pub fn triangle(&self, xf: Mat4, k: usize) -> Triangle {
        let t = self.triangles[k];
        let v = |i: u32| Vec3A::from(xf.transform_point3(self.positions[i as usize]));
        Triangle {
            v0: v(t[0]),
            v1: v(t[1]),
            v2: v(t[2]),
        }
    }

    /// Adds the model's triangles, transformed by `xf`, as part `part`.
    pub(super) fn push_into(&self, xf: Mat4, part: PartId, out: &mut TriangleSetBuilder) {
        for k in 0..self.triangles.len() {
            let tex = self.texture[k].as_ref().map(|(a, uv)| (a, *uv));
            out.push(self.triangle(xf, k), part, self.albedo[k], tex);
        }
    }
}

/// The triangle over vertex positions `world` (one rule for every character triangle).
#[inline]
pub fn triangle_over<V: Copy + Into<Vec3A>>(world: &[V], t: &[u32; 3]) -> Triangle {
    let v = |i: u32| world[i as usize].into();
    Triangle {
        v0: v(t[0]),
        v1: v(t[1]),
        v2: v(t[2]),
    }
}
