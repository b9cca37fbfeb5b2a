//! The durable store: every tenant's uploaded assets and scenes on disk, so a restart
//! (`kill -9` included) loses nothing that was acknowledged.
//!
//! Enters: asset bytes with their import metadata, scene definitions (a `SceneSpec` with
//! its assets named by id, copies and updates folded in). Leaves: the same, read back at
//! start-up, each asset checked against its SHA-256.
//!
//! Layout under the data directory:
//!
//! ```text
//! tenants/<tenant>/assets/<sha256>.bin    the uploaded bytes
//! tenants/<tenant>/assets/<sha256>.json   name, format, import options (written last:
//!                                          an asset without it was never acknowledged)
//! tenants/<tenant>/scenes/<scene id>.json the scene's whole definition, assets by id
//! ```
//!
//! Every file is written to a `.tmp` sibling, fsynced, renamed over its name and the
//! directory fsynced, so a crash leaves the old file or the new one, never half of one;
//! stray `.tmp` files are removed at start-up. Plain files were chosen over a database
//! crate: content-addressed blobs plus small atomic logs need nothing more, and the same
//! layout maps one-to-one onto an object store (`object_store`'s local, S3 or GCS
//! backends) for the multi-replica deployment of a later issue.
use super::auth::Tenant;
use super::parse::role;
use super::reply::role_code;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use viswarp_engine::rig::Transform;
use viswarp_engine::scene::library::AssetRecord;
use viswarp_engine::scene::library::{sha256_hex, AssetFormat, ImportOptions};
use viswarp_engine::scene::{CameraDescriptor, NodeOverride, PropSpec, SceneSpec};
use viswarp_engine::trace::{Light, LightKind, Perception};

/// How an asset was uploaded: enough to import it again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AssetMeta {
    pub name: String,
    pub format: String,
    pub unit_scale_m: Option<f32>,
    pub z_up: bool,
    pub sha256: String,
}

impl AssetMeta {
    pub fn new(name: &str, format: AssetFormat, options: ImportOptions, sha256: &str) -> Self {
        AssetMeta {
            name: name.to_owned(),
            format: match format {
                AssetFormat::Glb => "glb",
                AssetFormat::Gltf => "gltf",
                AssetFormat::Bvh => "bvh",
            }
            .to_owned(),
            unit_scale_m: options.unit_scale_m,
            z_up: options.z_up,
            sha256: sha256.to_owned(),
        }
    }

    pub fn format(&self) -> Option<AssetFormat> {
        match self.format.as_str() {
            "glb" => Some(AssetFormat::Glb),
            "gltf" => Some(AssetFormat::Gltf),
            "bvh" => Some(AssetFormat::Bvh),
            _ => None,
        }
    }

    pub fn options(&self) -> ImportOptions {
        ImportOptions {
            unit_scale_m: self.unit_scale_m,
            z_up: self.z_up,
        }
    }
}

/// A transform as stored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredTransform {
    pub translation: [f32; 3],
    /// x, y, z, w.
    pub rotation: [f32; 4],
    pub scale: [f32; 3],
}

impl From<&Transform> for StoredTransform {
    fn from(t: &Transform) -> Self {
        StoredTransform {
            translation: t.translation.to_array(),
            rotation: t.rotation.to_array(),
            scale: t.scale.to_array(),
        }
    }
}

impl From<StoredTransform> for Transform {
    fn from(t: StoredTransform) -> Self {
        Transform {
            translation: Vec3::from(t.translation),
            rotation: Quat::from_array(t.rotation),
            scale: Vec3::from(t.scale),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredProp {
    pub asset: String,
    pub joint: String,
    pub offset: StoredTransform,
    pub part: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StoredLightKind {
    Point {
        position: [f32; 3],
    },
    Directional {
        direction: [f32; 3],
    },
    Spot {
        position: [f32; 3],
        direction: [f32; 3],
        inner_cone: f32,
        outer_cone: f32,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredLight {
    pub name: String,
    pub kind: StoredLightKind,
    pub intensity: f32,
    pub casts_shadows: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredNode {
    pub node: String,
    pub transform: Option<StoredTransform>,
    pub hidden: bool,
}

/// A scene's whole definition as stored: its `SceneSpec` with assets named by id, so a
/// restart rebuilds exactly the scene that was acknowledged (copies and updates are
/// already folded in).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredScene {
    pub id: String,
    pub name: String,
    pub description: String,
    pub character: String,
    pub environments: Vec<String>,
    pub character_root: StoredTransform,
    pub props: Vec<StoredProp>,
    pub lights: Vec<StoredLight>,
    pub part_tags: Vec<(String, String)>,
    pub lighting_enabled: bool,
    pub ambient: f32,
    pub tau: f32,
    pub default_camera: CameraDescriptor,
    pub node_overrides: Vec<StoredNode>,
    pub clip_assets: Vec<String>,
    /// Role (its `HumanoidRole` proto code) → joint name.
    pub role_overrides: Vec<(i32, String)>,
    pub revision: u64,
    /// Nanoseconds since the epoch at creation: the listing order after a restart.
    pub created_ns: u128,
}

impl StoredScene {
    pub fn of(spec: &SceneSpec, created_ns: u128) -> StoredScene {
        StoredScene {
            id: spec.id.clone(),
            name: spec.name.clone(),
            description: spec.description.clone(),
            character: spec.character.id.clone(),
            environments: spec.environments.iter().map(|a| a.id.clone()).collect(),
            character_root: (&spec.character_root).into(),
            props: spec
                .props
                .iter()
                .map(|p| StoredProp {
                    asset: p.asset.id.clone(),
                    joint: p.joint.clone(),
                    offset: (&p.offset).into(),
                    part: p.part.clone(),
                })
                .collect(),
            lights: spec
                .lights
                .iter()
                .map(|l| StoredLight {
                    name: l.name.clone(),
                    kind: match l.kind {
                        LightKind::Point { position } => StoredLightKind::Point {
                            position: position.to_array(),
                        },
                        LightKind::Directional { direction } => StoredLightKind::Directional {
                            direction: direction.to_array(),
                        },
                        LightKind::Spot {
                            position,
                            direction,
                            inner_cone,
                            outer_cone,
                        } => StoredLightKind::Spot {
                            position: position.to_array(),
                            direction: direction.to_array(),
                            inner_cone,
                            outer_cone,
                        },
                    },
                    intensity: l.intensity,
                    casts_shadows: l.casts_shadows,
                })
                .collect(),
            part_tags: spec.part_tags.clone(),
            lighting_enabled: spec.perception.lighting_enabled,
            ambient: spec.perception.ambient,
            tau: spec.perception.tau,
            default_camera: spec.default_camera.clone(),
            node_overrides: spec
                .node_overrides
                .iter()
                .map(|o| StoredNode {
                    node: o.node.clone(),
                    transform: o.transform.as_ref().map(Into::into),
                    hidden: o.hidden,
                })
                .collect(),
            clip_assets: spec.clip_assets.iter().map(|a| a.id.clone()).collect(),
            role_overrides: spec
                .role_overrides
                .iter()
                .map(|(r, j)| (role_code(*r), j.clone()))
                .collect(),
            revision: spec.revision,
            created_ns,
        }
    }

    /// The `SceneSpec` again, its assets found by `asset`.
    pub fn resolve(
        &self,
        asset: impl Fn(&str) -> Option<Arc<AssetRecord>>,
    ) -> Result<SceneSpec, String> {
        let get = |id: &str| {
            asset(id).ok_or_else(|| format!("scene '{}': asset '{id}' is missing", self.id))
        };
        let roles = self
            .role_overrides
            .iter()
            .map(|(code, j)| {
                role(*code, "role")
                    .map(|r| (r, j.clone()))
                    .map_err(|e| e.message().to_owned())
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(SceneSpec {
            id: self.id.clone(),
            name: self.name.clone(),
            description: self.description.clone(),
            built_in: false,
            character: get(&self.character)?,
            environments: self
                .environments
                .iter()
                .map(|a| get(a))
                .collect::<Result<_, _>>()?,
            character_root: self.character_root.into(),
            props: self
                .props
                .iter()
                .map(|p| {
                    Ok(PropSpec {
                        asset: get(&p.asset)?,
                        joint: p.joint.clone(),
                        offset: p.offset.into(),
                        part: p.part.clone(),
                    })
                })
                .collect::<Result<_, String>>()?,
            lights: self
                .lights
                .iter()
                .map(|l| Light {
                    name: l.name.clone(),
                    kind: match l.kind {
                        StoredLightKind::Point { position } => LightKind::Point {
                            position: position.into(),
                        },
                        StoredLightKind::Directional { direction } => LightKind::Directional {
                            direction: direction.into(),
                        },
                        StoredLightKind::Spot {
                            position,
                            direction,
                            inner_cone,
                            outer_cone,
                        } => LightKind::Spot {
                            position: position.into(),
                            direction: direction.into(),
                            inner_cone,
                            outer_cone,
                        },
                    },
                    intensity: l.intensity,
                    casts_shadows: l.casts_shadows,
                })
                .collect(),
            part_tags: self.part_tags.clone(),
            perception: Perception {
                lighting_enabled: self.lighting_enabled,
                ambient: self.ambient,
                tau: self.tau,
            },
            default_camera: self.default_camera.clone(),
            node_overrides: self
                .node_overrides
                .iter()
                .map(|o| NodeOverride {
                    node: o.node.clone(),
                    transform: o.transform.map(Into::into),
                    hidden: o.hidden,
                })
                .collect(),
            clip_assets: self
                .clip_assets
                .iter()
                .map(|a| get(a))
                .collect::<Result<_, _>>()?,
            role_overrides: roles,
            revision: self.revision,
        })
    }
}

/// One tenant's stored things, as read at start-up.
#[derive(Debug, Default)]
pub struct TenantRecords {
    /// Asset metadata; [`Store::read_asset`] reads the bytes, one asset at a time.
    pub assets: Vec<AssetMeta>,
    /// Scene definitions in creation order.
    pub scenes: Vec<StoredScene>,
}

/// What [`Store::load`] found.
#[derive(Debug, Default)]
pub struct Loaded {
    pub tenants: Vec<(Tenant, TenantRecords)>,
    /// Items left out, with why (unreadable metadata or scene files).
    pub skipped: Vec<String>,
}

/// The data directory.
#[derive(Debug)]
pub struct Store {
    root: PathBuf,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = path.parent().expect("store paths have a parent");
    fs::create_dir_all(dir)?;
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    fs::rename(&tmp, path)?;
    File::open(dir)?.sync_all()
}

fn remove(path: &Path) -> io::Result<()> {
    match fs::remove_file(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
        _ => {
            if let Some(dir) = path.parent() {
                File::open(dir)?.sync_all()?;
            }
            Ok(())
        }
    }
}

impl Store {
    /// Opens (creating) the data directory and removes what a crash left half-written.
    pub fn open(root: &Path) -> io::Result<Store> {
        fs::create_dir_all(root.join("tenants"))?;
        let store = Store {
            root: root.to_path_buf(),
        };
        for (_, dir) in store.tenant_dirs()? {
            for sub in ["assets", "scenes"] {
                let Ok(rd) = fs::read_dir(dir.join(sub)) else {
                    continue;
                };
                for e in rd.flatten() {
                    if e.path().extension().is_some_and(|x| x == "tmp") {
                        fs::remove_file(e.path())?;
                    }
                }
            }
        }
        Ok(store)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn tenant_dir(&self, t: &Tenant) -> PathBuf {
        // Tenant names are [A-Za-z0-9_.-] and never `.` or `..` (see auth).
        self.root.join("tenants").join(t.name())
    }

    fn tenant_dirs(&self) -> io::Result<Vec<(Tenant, PathBuf)>> {
        let mut out = Vec::new();
        for e in fs::read_dir(self.root.join("tenants"))?.flatten() {
            if let Some(name) = e.file_name().to_str() {
                if e.path().is_dir() {
                    out.push((Tenant::new(name), e.path()));
                }
            }
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    fn asset_paths(&self, t: &Tenant, sha: &str) -> (PathBuf, PathBuf) {
        let dir = self.tenant_dir(t).join("assets");
        (
            dir.join(format!("{sha}.bin")),
            dir.join(format!("{sha}.json")),
        )
    }

    /// Stores an asset: its bytes, then its metadata (the commit point).
    pub fn put_asset(&self, t: &Tenant, meta: &AssetMeta, bytes: &[u8]) -> io::Result<()> {
        let (bin, json) = self.asset_paths(t, &meta.sha256);
        write_atomic(&bin, bytes)?;
        let m = serde_json::to_vec_pretty(meta).map_err(io::Error::other)?;
        write_atomic(&json, &m)
    }

    /// An asset's bytes; `InvalidData` when they no longer hash to their name.
    pub fn read_asset(&self, t: &Tenant, sha: &str) -> io::Result<Vec<u8>> {
        let bytes = fs::read(self.asset_paths(t, sha).0)?;
        if sha256_hex(&bytes) != sha {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "the stored bytes no longer match their SHA-256",
            ));
        }
        Ok(bytes)
    }

    pub fn remove_asset(&self, t: &Tenant, sha: &str) -> io::Result<()> {
        let (bin, json) = self.asset_paths(t, sha);
        remove(&json)?;
        remove(&bin)
    }

    fn scene_path(&self, t: &Tenant, id: &str) -> PathBuf {
        self.tenant_dir(t).join("scenes").join(format!("{id}.json"))
    }

    pub fn put_scene(&self, t: &Tenant, scene: &StoredScene) -> io::Result<()> {
        let bytes = serde_json::to_vec_pretty(scene).map_err(io::Error::other)?;
        write_atomic(&self.scene_path(t, &scene.id), &bytes)
    }

    pub fn remove_scene(&self, t: &Tenant, id: &str) -> io::Result<()> {
        remove(&self.scene_path(t, id))
    }

    /// Everything stored, per tenant: asset metadata (an asset's bytes are read and
    /// checked by [`Store::read_asset`]) and scene definitions.
    pub fn load(&self) -> io::Result<Loaded> {
        let mut out = Vec::new();
        let mut skipped = Vec::new();
        for (tenant, dir) in self.tenant_dirs()? {
            let mut rec = TenantRecords::default();
            if let Ok(rd) = fs::read_dir(dir.join("assets")) {
                let mut metas: Vec<PathBuf> = rd
                    .flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "json"))
                    .collect();
                metas.sort();
                for m in metas {
                    let meta: AssetMeta = match fs::read(&m)
                        .ok()
                        .and_then(|b| serde_json::from_slice(&b).ok())
                    {
                        Some(meta) => meta,
                        None => {
                            skipped.push(format!("{}: unreadable metadata", m.display()));
                            continue;
                        }
                    };
                    rec.assets.push(meta);
                }
            }
            if let Ok(rd) = fs::read_dir(dir.join("scenes")) {
                for p in rd
                    .flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "json"))
                {
                    match fs::read(&p).map(|b| serde_json::from_slice::<StoredScene>(&b)) {
                        Ok(Ok(scene)) => rec.scenes.push(scene),
                        Ok(Err(e)) => skipped.push(format!("{}: {e}", p.display())),
                        Err(e) => skipped.push(format!("{}: {e}", p.display())),
                    }
                }
                rec.scenes.sort_by_key(|s| s.created_ns);
            }
            out.push((tenant, rec));
        }
        Ok(Loaded {
            tenants: out,
            skipped,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_are_whole_and_hashes_checked() {
        let dir = std::env::temp_dir().join(format!("viswarp-store-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let store = Store::open(&dir).unwrap();
        let t = Tenant::new("alice");
        let meta = AssetMeta::new(
            "a.bvh",
            AssetFormat::Bvh,
            ImportOptions::default(),
            &sha256_hex(b"abc"),
        );
        store.put_asset(&t, &meta, b"abc").unwrap();
        // A crash mid-write leaves a .tmp file: removed at the next open, never loaded.
        fs::create_dir_all(dir.join("tenants/alice/scenes")).unwrap();
        fs::write(dir.join("tenants/alice/scenes/half.json.tmp"), b"{").unwrap();
        let store = Store::open(&dir).unwrap();
        let Loaded { tenants, skipped } = store.load().unwrap();
        assert!(skipped.is_empty(), "{skipped:?}");
        assert_eq!(tenants.len(), 1);
        assert_eq!(tenants[0].1.assets, vec![meta.clone()]);
        assert_eq!(store.read_asset(&t, &meta.sha256).unwrap(), b"abc");
        assert!(!dir.join("tenants/alice/scenes/half.json.tmp").exists());
        // Bytes that no longer match their hash are not read back.
        let bin = dir.join(format!("tenants/alice/assets/{}.bin", sha256_hex(b"abc")));
        fs::write(bin, b"abd").unwrap();
        let e = store.read_asset(&t, &meta.sha256).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        let _ = fs::remove_dir_all(&dir);
    }
}
