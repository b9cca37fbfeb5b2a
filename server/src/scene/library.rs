//! Imported assets keyed by content id, and scene assembly from descriptors.
use super::import::{import_gltf, ImportedAsset};
use super::{builtin, CharacterModel, Scene, SceneDescriptor, StaticModel};
use crate::error::{EngineError, Result};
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
    pub imported: ImportedAsset,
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

/// Imports a glTF/GLB asset.
pub fn import_asset(name: &str, bytes: &[u8], built_in: bool) -> Result<AssetRecord> {
    let imported = import_gltf(bytes)?;
    let character = if imported.meshes.is_empty() {
        None
    } else {
        Some(Arc::new(CharacterModel::from_imported(&imported)?))
    };
    let rigid = Arc::new(StaticModel::from_imported(&imported));
    let format = if bytes.starts_with(b"glTF") {
        AssetFormat::Glb
    } else {
        AssetFormat::Gltf
    };
    let sha256 = sha256_hex(bytes);
    Ok(AssetRecord {
        id: if built_in {
            format!("builtin:{name}")
        } else {
            format!("sha256:{sha256}")
        },
        sha256,
        name: name.to_owned(),
        format,
        size_bytes: bytes.len() as u64,
        built_in,
        imported,
        character,
        rigid,
    })
}

/// Assets by id, with lookup by id or (for built-ins) file name.
#[derive(Default)]
pub struct AssetLibrary {
    pub assets: Vec<Arc<AssetRecord>>,
}

impl AssetLibrary {
    pub fn get(&self, key: &str) -> Option<&Arc<AssetRecord>> {
        self.assets
            .iter()
            .find(|a| a.id == key || (a.built_in && a.name == key))
    }

    pub fn insert(&mut self, record: AssetRecord) -> Arc<AssetRecord> {
        if let Some(existing) = self.assets.iter().find(|a| a.id == record.id) {
            return existing.clone();
        }
        let rec = Arc::new(record);
        self.assets.push(rec.clone());
        rec
    }

    /// Assembles a scene from a descriptor whose asset fields name library entries.
    pub fn build_scene(&self, id: String, built_in: bool, desc: &SceneDescriptor) -> Result<Scene> {
        let lookup = |field: &str, key: &str| {
            self.get(key).cloned().ok_or_else(|| {
                EngineError::not_found(field.to_owned(), format!("unknown asset '{key}'"))
            })
        };
        let character = lookup("character", &desc.character)?
            .character
            .clone()
            .ok_or_else(|| {
                EngineError::invalid(
                    "character",
                    format!("asset '{}' has no meshes", desc.character),
                )
            })?;
        let environment = match &desc.environment {
            Some(e) => Some(lookup("environment", e)?),
            None => None,
        };
        Scene::build(
            id,
            built_in,
            desc,
            character,
            environment.as_ref().map(|e| &*e.rigid),
            |key| Ok(lookup("props.asset", key)?.rigid.clone()),
        )
    }

    /// Imports the embedded built-in assets and assembles the built-in scenes.
    pub fn with_builtins() -> Result<(AssetLibrary, Vec<Scene>)> {
        let mut lib = AssetLibrary::default();
        for f in builtin::FILES {
            let rec = import_asset(f.name, f.bytes, true)
                .map_err(|e| EngineError::Import(format!("built-in {}: {e}", f.name)))?;
            lib.insert(rec);
        }
        let descs: Vec<SceneDescriptor> = serde_json::from_str(builtin::SCENES_JSON)
            .map_err(|e| EngineError::Import(format!("built-in scenes.json: {e}")))?;
        let scenes = descs
            .iter()
            .map(|d| lib.build_scene(d.name.clone(), true, d))
            .collect::<Result<Vec<_>>>()?;
        Ok((lib, scenes))
    }
}
