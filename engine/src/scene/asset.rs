//! One imported asset as the library keeps it: its content id, format, the imported
//! data, and its two baked forms (character, rigid).
use super::character::{CharacterModel, MeshBind};
use super::import::{Binding, ImportedAsset};
use super::static_model::{StaticModel, TriangleTexture};
use crate::rig::{Clip, TrackValues};
use crate::trace::AlbedoTexture;
use sha2::{Digest, Sha256};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AssetFormat {
    Glb,
    Gltf,
    Bvh,
}

/// One imported asset. Its id is `sha256:<hex of the bytes>`, or `builtin:<file name>`
/// for the embedded built-ins.
pub struct AssetRecord {
    pub id: String,
    /// Hex SHA-256 of the bytes.
    pub sha256: String,
    pub name: String,
    pub format: AssetFormat,
    pub size_bytes: u64,
    pub built_in: bool,
    pub imported: Arc<ImportedAsset>,
    /// The asset as a character (skeleton + meshes), when it has meshes.
    pub character: Option<Arc<CharacterModel>>,
    /// The asset baked rigidly at rest (for environments and props).
    pub rigid: Arc<StaticModel>,
}

impl AssetRecord {
    pub fn triangle_count(&self) -> usize {
        self.rigid.triangles.len()
    }

    /// About how many bytes of memory the parsed asset holds: its geometry, skins,
    /// textures (each shared texture once) and clips, in all three forms. An estimate
    /// for cache budgets, within a small factor of the allocator's figure.
    pub fn resident_bytes(&self) -> u64 {
        use std::mem::size_of;
        let mut textures: Vec<*const AlbedoTexture> = Vec::new();
        let mut texture = |t: &Arc<AlbedoTexture>| {
            let p = Arc::as_ptr(t);
            if textures.contains(&p) {
                0
            } else {
                textures.push(p);
                t.luminance.len() * size_of::<f32>()
            }
        };
        let clips = |clips: &[Clip]| -> usize {
            clips
                .iter()
                .flat_map(|c| &c.tracks)
                .map(|t| {
                    let value = match &t.values {
                        TrackValues::Rotation(_) => size_of::<glam::Quat>(),
                        _ => size_of::<glam::Vec3>(),
                    };
                    t.times.len() * (size_of::<f32>() + value)
                })
                .sum()
        };
        let vertex = size_of::<glam::Vec3>();
        let influence = size_of::<[u16; 4]>() + size_of::<[f32; 4]>();
        let triangle = size_of::<[u32; 3]>();
        let uv = size_of::<[f32; 2]>();
        let mut n = 0usize;
        let a = &self.imported;
        // Morph displacements are shared (Arc) between the imported and character forms.
        let mut morphs: Vec<*const [Vec<glam::Vec3>]> = Vec::new();
        let mut morph = |m: &Option<crate::rig::MorphTargets>| match m {
            Some(t) if !morphs.contains(&Arc::as_ptr(&t.deltas)) => {
                morphs.push(Arc::as_ptr(&t.deltas));
                t.deltas.iter().map(|d| d.len() * vertex).sum::<usize>()
            }
            _ => 0,
        };
        for m in &a.meshes {
            n += m.positions.len() * vertex + m.triangles.len() * triangle + morph(&m.morph);
            if let Binding::Skinned { joints, .. } = &m.binding {
                n += joints.len() * influence;
            }
            if let Some(t) = &m.texture {
                n += t.uvs.len() * uv + texture(&t.albedo);
            }
        }
        n += clips(&a.clips) + a.skeleton.len() * (size_of::<glam::Mat4>() + 64);
        if let Some(c) = &self.character {
            for m in &c.meshes {
                n += m.vertex_count() * vertex + m.triangles.len() * (triangle + size_of::<u16>());
                if let MeshBind::Skinned(s) = &m.bind {
                    n += s.joints.len() * influence;
                }
                if let Some(t) = &m.texture {
                    n += t.uvs.len() * uv + texture(&t.albedo);
                }
            }
            n += clips(&c.clips);
        }
        let r = &self.rigid;
        n += r.positions.len() * vertex
            + r.triangles.len() * (triangle + size_of::<f32>())
            + r.texture.len() * size_of::<Option<TriangleTexture>>();
        for (t, _) in r.texture.iter().flatten() {
            n += texture(t);
        }
        (n + self.name.len() + 256) as u64
    }
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
