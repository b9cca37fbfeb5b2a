//! One imported asset as the library keeps it: its content id, format, the imported
//! data, and its two baked forms (character, rigid).
use super::character::CharacterModel;
use super::import::ImportedAsset;
use super::static_model::StaticModel;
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
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
