//! glTF 2.0 / GLB import into offline asset data.
//!
//! Enters: the bytes of a `.glb` (or self-contained `.gltf`). Leaves: an
//! [`ImportedAsset`] — every node of the default scene as a skeleton joint
//! (parents first), meshes bound to a skin or rigidly to a node with their morph
//! targets (POSITION displacements and default weights), clips (joint and morph-weight
//! tracks) and punctual lights. Nothing here is used per frame; `scene::model` turns it
//! into runtime data.
use crate::error::{EngineError, Result};
use crate::rig::{Clip, Interpolation, MorphTargets, Skeleton, Track, TrackValues, Transform};
use crate::trace::AlbedoTexture;
use crate::trace::MAX_LIGHTS;
use glam::{Mat4, Quat, Vec3};
use gltf::accessor::{DataType, Dimensions};
use std::sync::Arc;

/// Most nodes (joints) in one imported glTF.
pub const MAX_IMPORT_JOINTS: usize = 1024;
/// Longest node, mesh, material, animation or light name inside an asset, bytes.
pub const MAX_IMPORT_NAME_BYTES: usize = 128;
/// Most triangles in one asset after instancing (a mesh used by n nodes counts n times).
pub const MAX_IMPORT_TRIANGLES: usize = 1_000_000;
/// Most pixels of one texture (its header is read before any pixel is decoded).
pub const MAX_TEXTURE_PIXELS: u64 = 4096 * 4096;
/// Most morph targets of one primitive.
pub const MAX_MORPH_TARGETS: usize = 64;
/// Most morph target displacements in one asset after instancing: vertices × targets,
/// summed over every mesh instance (checked before each instance's are read). Each is a
/// stored vector and, while its weight is non-zero, a multiply-add per pose.
pub const MAX_IMPORT_MORPH_DISPLACEMENTS: usize = 4_000_000;

/// How a mesh instance follows the skeleton.
#[derive(Clone, Debug)]
pub enum Binding {
    /// Linear-blend skinned; influences index skeleton joints.
    Skinned {
        joints: Vec<[u16; 4]>,
        weights: Vec<[f32; 4]>,
    },
    /// Rigidly attached to one skeleton joint (the node that instantiates the mesh).
    Rigid { joint: usize },
}

/// One glTF primitive instanced by one node, with positions in the space its binding
/// expects (bind space for skinned, node-local for rigid).
#[derive(Clone, Debug)]
pub struct MeshInstance {
    pub mesh_name: String,
    pub node_name: String,
    /// Part tag from the mesh's `extras.part`, if any.
    pub extras_part: Option<String>,
    pub material_name: String,
    pub positions: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Rec. 709 luminance of the material's linear base colour factor.
    pub albedo: f32,
    /// The base colour texture with its UVs, when the material has one.
    pub texture: Option<MeshTexture>,
    pub binding: Binding,
    /// The primitive's morph targets, when it has any (their displacements are in the
    /// space of `positions`).
    pub morph: Option<MorphTargets>,
    /// Normals, UVs and material as the source has them: not traced, kept so an export
    /// carries the mesh as it came ([`crate::export::gltf`]).
    pub surface: Arc<MeshSurface>,
}

/// What a mesh looks like in its source file, beyond what tracing uses: kept for export.
#[derive(Clone, Debug, Default)]
pub struct MeshSurface {
    /// One normal per vertex (the NORMAL attribute, in the space of the positions), when
    /// the source has a valid one.
    pub normals: Option<Vec<Vec3>>,
    /// One UV per vertex: the base colour texture's set when the material has one, else
    /// TEXCOORD_0, when present and valid.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// The primitive's material (shared by the primitives that use it).
    pub material: Arc<MaterialLook>,
}

/// A glTF metallic-roughness material as imported.
#[derive(Clone, Debug, PartialEq)]
pub struct MaterialLook {
    pub name: String,
    /// Linear RGBA.
    pub base_colour: [f32; 4],
    pub metallic: f32,
    pub roughness: f32,
    pub double_sided: bool,
    /// `OPAQUE`, `MASK` or `BLEND`.
    pub alpha_mode: &'static str,
    pub alpha_cutoff: f32,
    /// The base colour texture's image as encoded in the source (read with the
    /// surface's `uvs`); `None` without one, or when the UVs do not match the vertices.
    pub base_colour_image: Option<Arc<EncodedImage>>,
}

impl Default for MaterialLook {
    /// glTF's default material.
    fn default() -> Self {
        MaterialLook {
            name: String::new(),
            base_colour: [1.0; 4],
            metallic: 1.0,
            roughness: 1.0,
            double_sided: false,
            alpha_mode: "OPAQUE",
            alpha_cutoff: 0.5,
            base_colour_image: None,
        }
    }
}

impl MaterialLook {
    /// A plain grey material of linear luminance `albedo` (for meshes without a source
    /// material: stick figures).
    pub fn grey(name: &str, albedo: f32) -> MaterialLook {
        MaterialLook {
            name: name.to_owned(),
            base_colour: [albedo, albedo, albedo, 1.0],
            metallic: 0.0,
            roughness: 0.8,
            ..MaterialLook::default()
        }
    }
}

/// An image file's bytes (PNG or JPEG) with its MIME type.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedImage {
    pub mime_type: String,
    pub bytes: Vec<u8>,
}

fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Decoded glTF image (sRGB-encoded, 8 bits per channel) times the base colour factor.
fn albedo_texture(image: &gltf::image::Data, factor: [f32; 3]) -> Result<AlbedoTexture> {
    use gltf::image::Format;
    let channels = match image.format {
        Format::R8 => 1,
        Format::R8G8 => 2,
        Format::R8G8B8 => 3,
        Format::R8G8B8A8 => 4,
        other => {
            return Err(import_err(format!(
                "base colour texture format {other:?} is not supported (8-bit only)"
            )))
        }
    };
    let n = image.width as usize * image.height as usize;
    if n == 0 || image.pixels.len() < n * channels {
        return Err(import_err("base colour texture has no pixels"));
    }
    let lut: Vec<f32> = (0..=255u8).map(srgb_to_linear).collect();
    let luminance = image
        .pixels
        .chunks_exact(channels)
        .take(n)
        .map(|px| {
            let (r, g, b) = match channels {
                1 | 2 => (
                    lut[px[0] as usize],
                    lut[px[0] as usize],
                    lut[px[0] as usize],
                ),
                _ => (
                    lut[px[0] as usize],
                    lut[px[1] as usize],
                    lut[px[2] as usize],
                ),
            };
            rec709_luminance([factor[0] * r, factor[1] * g, factor[2] * b])
        })
        .collect();
    Ok(AlbedoTexture {
        width: image.width,
        height: image.height,
        luminance,
    })
}

/// A mesh's base colour texture and per-vertex UVs (TEXCOORD_n of the material).
#[derive(Clone, Debug)]
pub struct MeshTexture {
    pub uvs: Vec<[f32; 2]>,
    pub albedo: Arc<AlbedoTexture>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    Point,
    Directional,
    Spot { inner_cone: f32, outer_cone: f32 },
}

#[derive(Clone, Debug)]
pub struct LightDef {
    pub name: String,
    pub kind: LightKind,
    pub intensity: f32,
    pub color: Vec3,
    /// World position at rest (point, spot).
    pub position: Vec3,
    /// World direction the light travels (directional, spot): the node's −Z.
    pub direction: Vec3,
}

#[derive(Clone, Debug, Default)]
pub struct ImportedAsset {
    pub skeleton: Skeleton,
    /// Inverse bind matrix per skeleton joint (identity for nodes no skin uses).
    pub inverse_bind: Vec<Mat4>,
    /// Skeleton joints that some skin uses, ascending.
    pub skin_joints: Vec<usize>,
    pub meshes: Vec<MeshInstance>,
    pub clips: Vec<Clip>,
    pub lights: Vec<LightDef>,
    /// The default scene's `extras`, raw JSON (`null` when absent).
    pub scene_extras: serde_json::Value,
}

/// Rec. 709 luma of a linear RGB colour.
pub fn rec709_luminance(rgb: [f32; 3]) -> f32 {
    0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
}

fn import_err(msg: impl Into<String>) -> EngineError {
    EngineError::Import(msg.into())
}

fn extras_json(extras: &gltf::json::Extras) -> serde_json::Value {
    extras
        .as_ref()
        .and_then(|raw| serde_json::from_str(raw.get()).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn finite3(v: [f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Rejects what `gltf` itself would panic on or misreport (its validation indexes
/// POSITION and animation targets unchecked, URIs may hit the file system, a buffer
/// view may run past its buffer) before the real import.
fn precheck(bytes: &[u8]) -> Result<()> {
    let is_glb = bytes.starts_with(b"glTF");
    if is_glb && bytes.len() < 12 {
        return Err(import_err(format!(
            "GLB is truncated: {} bytes, less than the 12-byte header",
            bytes.len()
        )));
    }
    if is_glb {
        let declared = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
        if declared < 12 {
            return Err(import_err(format!(
                "GLB header declares a length of {declared} bytes, less than the header"
            )));
        }
        if declared > bytes.len() {
            return Err(import_err(format!(
                "GLB is truncated: the header declares {declared} bytes but the file has {}",
                bytes.len()
            )));
        }
    }
    let gltf = gltf::Gltf::from_slice_without_validation(bytes)
        .map_err(|e| import_err(format!("glTF: {e}")))?;
    let root = gltf.document.as_json();
    for (i, buffer) in root.buffers.iter().enumerate() {
        match buffer.uri.as_deref() {
            Some(uri) if !uri.starts_with("data:") => {
                return Err(import_err(format!(
                    "buffer {i} refers to external file '{uri}': uploads must be self-contained (GLB or data: URIs)"
                )))
            }
            None if !is_glb || i != 0 => {
                return Err(import_err(format!(
                    "buffer {i} has no URI and is not the GLB's BIN chunk"
                )))
            }
            None if gltf.blob.is_none() && buffer.byte_length.0 > 0 => {
                return Err(import_err(format!(
                    "buffer 0 ({} bytes) is the GLB's BIN chunk, which the file lacks",
                    buffer.byte_length.0
                )))
            }
            _ => {}
        }
    }
    for (i, image) in root.images.iter().enumerate() {
        if let Some(uri) = image.uri.as_deref() {
            let what = if uri.starts_with("data:") {
                "is a data: URI".to_owned()
            } else {
                format!("refers to external file '{uri}'")
            };
            return Err(import_err(format!(
                "image {i} {what}: images must be embedded in a GLB buffer view"
            )));
        }
    }
    // Data-URI buffers that hold an image, decoded once each.
    let mut decoded: Vec<Option<Option<Vec<u8>>>> = vec![None; root.buffers.len()];
    for (i, image) in root.images.iter().enumerate() {
        // `gltf` unwraps these three when it reads an image.
        let Some(view) = image
            .buffer_view
            .and_then(|v| root.buffer_views.get(v.value()))
        else {
            return Err(import_err(format!(
                "image {i} has no buffer view in range (images must be embedded in a buffer view)"
            )));
        };
        if image.mime_type.is_none() {
            return Err(import_err(format!(
                "image {i} has no mimeType (image/png or image/jpeg)"
            )));
        }
        let start = view.byte_offset.map_or(0, |o| o.0) as usize;
        let end = start.saturating_add(view.byte_length.0 as usize);
        let b = view.buffer.value();
        let buffer = match root.buffers.get(b).and_then(|x| x.uri.as_deref()) {
            Some(uri) => match decoded.get_mut(b) {
                Some(slot) => slot.get_or_insert_with(|| data_uri_bytes(uri)).as_deref(),
                None => None,
            },
            None if b == 0 => gltf.blob.as_deref(),
            None => None,
        };
        let bytes = buffer.and_then(|d| d.get(start.min(d.len())..end.min(d.len())));
        if let Some(bytes) = bytes {
            let dims = image::ImageReader::new(std::io::Cursor::new(bytes))
                .with_guessed_format()
                .ok()
                .and_then(|r| r.into_dimensions().ok());
            if let Some((w, h)) = dims {
                if w as u64 * h as u64 > MAX_TEXTURE_PIXELS {
                    return Err(import_err(format!(
                        "image {i} is {w}×{h}: textures hold at most {MAX_TEXTURE_PIXELS} pixels (4096²)"
                    )));
                }
            }
        }
    }
    for (i, view) in root.buffer_views.iter().enumerate() {
        let Some(buffer) = root.buffers.get(view.buffer.value()) else {
            continue; // validation reports the index
        };
        let start = view.byte_offset.map_or(0, |o| o.0);
        match start.checked_add(view.byte_length.0) {
            Some(end) if end <= buffer.byte_length.0 => {}
            _ => {
                return Err(import_err(format!(
                    "buffer view {i} (byte offset {start}, length {}) runs past the end of buffer {} ({} bytes)",
                    view.byte_length.0,
                    view.buffer.value(),
                    buffer.byte_length.0
                )))
            }
        }
    }
    use gltf::json::validation::Checked;
    for (mi, mesh) in root.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            let key = Checked::Valid(gltf::json::mesh::Semantic::Positions);
            if let Some(a) = prim.attributes.get(&key) {
                if a.value() >= root.accessors.len() {
                    return Err(import_err(format!(
                        "mesh '{}' primitive {pi}: POSITION accessor {} is out of range ({} accessors)",
                        mesh.name.clone().unwrap_or_else(|| format!("mesh_{mi}")),
                        a.value(),
                        root.accessors.len()
                    )));
                }
            }
        }
    }
    for (ai, anim) in root.animations.iter().enumerate() {
        for (ci, ch) in anim.channels.iter().enumerate() {
            if ch.target.node.value() >= root.nodes.len() {
                return Err(import_err(format!(
                    "animation {ai} channel {ci}: target node {} is out of range ({} nodes)",
                    ch.target.node.value(),
                    root.nodes.len()
                )));
            }
            if !matches!(ch.target.path, Checked::Valid(_)) {
                return Err(import_err(format!(
                    "animation {ai} channel {ci}: unknown target path"
                )));
            }
        }
    }
    Ok(())
}

/// The bytes of a `data:` URI's payload, parsed as `gltf` parses it (base64 after
/// `;base64,`, else the whole rest); `None` when it is not valid base64 (the import then
/// reports it).
fn data_uri_bytes(uri: &str) -> Option<Vec<u8>> {
    let rest = uri.strip_prefix("data:")?;
    let mut parts = rest.split(";base64,");
    let first = parts.next()?;
    base64::decode(parts.next().unwrap_or(first)).ok()
}

/// Checks that the elements `count` declares lie inside `view`.
fn fits(view: &gltf::buffer::View, offset: usize, count: usize, size: usize) -> Result<(), String> {
    let stride = view.stride().unwrap_or(size);
    if stride < size {
        return Err(format!(
            "byte stride {stride} of buffer view {} is less than its {size}-byte elements",
            view.index()
        ));
    }
    let end = stride
        .checked_mul(count.saturating_sub(1))
        .and_then(|n| n.checked_add(size))
        .and_then(|n| n.checked_add(offset));
    match end {
        Some(end) if end <= view.length() => Ok(()),
        _ => Err(format!(
            "count {count} ({size}-byte elements, stride {stride}, offset {offset}) does not fit buffer view {} ({} bytes)",
            view.index(),
            view.length()
        )),
    }
}

/// Checks that accessor `acc` (read as `what`) holds `dims` of one of `types` and that
/// all it declares lies inside its buffer views, so `gltf`'s reader for it neither
/// panics nor silently yields nothing.
fn check_accessor(
    acc: &gltf::Accessor,
    what: &str,
    dims: gltf::accessor::Dimensions,
    types: &[gltf::accessor::DataType],
) -> Result<()> {
    let fail = |m: String| import_err(format!("accessor {} ({what}): {m}", acc.index()));
    if acc.dimensions() != dims || !types.contains(&acc.data_type()) {
        return Err(fail(format!(
            "is {:?} of {:?}, expected {dims:?} of {types:?}",
            acc.dimensions(),
            acc.data_type()
        )));
    }
    let count = acc.count();
    if count == 0 {
        return Err(fail("count 0".into()));
    }
    if let Some(view) = acc.view() {
        fits(&view, acc.offset(), count, acc.size()).map_err(fail)?;
    }
    if let Some(sparse) = acc.sparse() {
        let n = sparse.count();
        if n == 0 || n > count {
            return Err(fail(format!("sparse count {n} (accessor count {count})")));
        }
        let (ix, vals) = (sparse.indices(), sparse.values());
        fits(&ix.view(), ix.offset(), n, ix.index_type().size())
            .map_err(|m| fail(format!("sparse indices: {m}")))?;
        fits(&vals.view(), vals.offset(), n, acc.size())
            .map_err(|m| fail(format!("sparse values: {m}")))?;
    }
    Ok(())
}

/// Imports a GLB or self-contained glTF from memory.
pub fn import_gltf(bytes: &[u8]) -> Result<ImportedAsset> {
    precheck(bytes)?;
    // The prechecks cover every panic of `gltf` found so far; a new one must not take the
    // server down, so it becomes an import error too.
    let (doc, buffers, images) = std::panic::catch_unwind(|| gltf::import_slice(bytes))
        .map_err(|_| {
            import_err("glTF: the file is malformed in a way the glTF reader cannot handle")
        })?
        .map_err(|e| import_err(format!("glTF: {e}")))?;
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| import_err("the file has no scene"))?;
    let (skeleton, joint_of_node) = read_skeleton(&doc, &scene)?;
    if let Some(long) = doc
        .meshes()
        .filter_map(|m| m.name())
        .chain(doc.materials().filter_map(|m| m.name()))
        .chain(doc.animations().filter_map(|a| a.name()))
        .find(|n| n.len() > MAX_IMPORT_NAME_BYTES)
    {
        return Err(import_err(format!(
            "a name of {} bytes: names inside an asset are at most {MAX_IMPORT_NAME_BYTES} bytes",
            long.len()
        )));
    }
    let (inverse_bind, mut skin_joints) =
        read_skins(&doc, &buffers, &joint_of_node, skeleton.len())?;
    let mut looks = LookCache::new(&doc);
    let mut meshes = Vec::new();
    let mut triangles = 0usize;
    let mut displacements = 0usize;
    // Per joint, the morph target count of the mesh its node instances (weight tracks).
    let mut joint_targets = vec![0usize; skeleton.len()];
    for node in doc.nodes() {
        let Some(mesh) = node.mesh() else { continue };
        let j = joint_of_node[node.index()];
        if j == usize::MAX {
            continue; // not part of the scene
        }
        let skin_map: Option<Vec<usize>> = node
            .skin()
            .map(|s| s.joints().map(|n| joint_of_node[n.index()]).collect());
        let extras_part = extras_json(mesh.extras())
            .get("part")
            .and_then(|p| p.as_str())
            .map(str::to_owned);
        let targets = mesh_morph_targets(&mesh)?;
        let defaults = default_weights(&node, &mesh, targets, &skeleton.names[j])?;
        joint_targets[j] = targets;
        for prim in mesh.primitives() {
            let mut m = read_primitive(
                &mesh,
                &prim,
                &buffers,
                &images,
                skin_map.as_deref(),
                j,
                &mut looks,
            )?;
            m.node_name = skeleton.names[j].clone();
            m.extras_part = extras_part.clone();
            triangles += m.triangles.len();
            if triangles > MAX_IMPORT_TRIANGLES {
                return Err(import_err(format!(
                    "more than {MAX_IMPORT_TRIANGLES} triangles after instancing (mesh '{}' on node '{}')",
                    m.mesh_name, m.node_name
                )));
            }
            if targets > 0 {
                displacements = displacements.saturating_add(m.positions.len() * targets);
                if displacements > MAX_IMPORT_MORPH_DISPLACEMENTS {
                    return Err(import_err(format!(
                        "more than {MAX_IMPORT_MORPH_DISPLACEMENTS} morph target displacements (vertices × targets) after instancing (mesh '{}' on node '{}')",
                        m.mesh_name, m.node_name
                    )));
                }
                m.morph = Some(MorphTargets {
                    node: j,
                    deltas: read_morph_deltas(&prim, &buffers, m.positions.len(), &m.mesh_name)?,
                    defaults: defaults.clone(),
                });
            }
            meshes.push(m);
        }
    }
    let clips = doc
        .animations()
        .enumerate()
        .map(|(ai, anim)| read_clip(ai, &anim, &buffers, &joint_of_node, &joint_targets))
        .collect::<Result<Vec<_>>>()?;
    let lights = read_lights(&doc, &skeleton, &joint_of_node)?;
    skin_joints.sort_unstable();
    skin_joints.dedup();
    Ok(ImportedAsset {
        skeleton,
        inverse_bind,
        skin_joints,
        meshes,
        clips,
        lights,
        scene_extras: extras_json(scene.extras()),
    })
}

/// Every node reachable from the scene roots as a joint, parents first; per glTF node
/// its joint (`usize::MAX` for a node outside the scene).
fn read_skeleton(doc: &gltf::Document, scene: &gltf::Scene) -> Result<(Skeleton, Vec<usize>)> {
    let node_count = doc.nodes().count();
    let mut joint_of_node = vec![usize::MAX; node_count];
    let mut skeleton = Skeleton::default();
    let mut stack: Vec<(gltf::Node, Option<usize>)> =
        scene.nodes().map(|n| (n, None)).collect::<Vec<_>>();
    stack.reverse();
    while let Some((node, parent)) = stack.pop() {
        if joint_of_node[node.index()] != usize::MAX {
            return Err(import_err(format!(
                "node {} is reached twice: the node hierarchy has a cycle or a shared child",
                node.index()
            )));
        }
        let (t, r, s) = node.transform().decomposed();
        if !finite3(t) || !finite3(s) || !r.iter().all(|x| x.is_finite()) {
            return Err(import_err(format!(
                "node {} has a non-finite transform",
                node.index()
            )));
        }
        if Quat::from_array(r).length_squared() < 1e-12 {
            return Err(import_err(format!(
                "node {} has a zero-length rotation quaternion",
                node.index()
            )));
        }
        let j = skeleton.len();
        if j >= MAX_IMPORT_JOINTS {
            return Err(import_err(format!(
                "more than {MAX_IMPORT_JOINTS} nodes in the scene"
            )));
        }
        if node.name().is_some_and(|n| n.len() > MAX_IMPORT_NAME_BYTES) {
            return Err(import_err(format!(
                "node {}: its name has more than {MAX_IMPORT_NAME_BYTES} bytes",
                node.index()
            )));
        }
        joint_of_node[node.index()] = j;
        skeleton.names.push(
            node.name()
                .map_or_else(|| format!("node_{}", node.index()), str::to_owned),
        );
        skeleton.parents.push(parent);
        skeleton.rest.push(Transform {
            translation: Vec3::from(t),
            rotation: Quat::from_array(r).normalize(),
            scale: Vec3::from(s),
        });
        let mut children: Vec<_> = node.children().map(|c| (c, Some(j))).collect();
        children.reverse();
        stack.extend(children);
    }
    Ok((skeleton, joint_of_node))
}

/// Per joint its inverse bind matrix (identity for joints no skin uses), and every
/// joint some skin uses.
fn read_skins(
    doc: &gltf::Document,
    buffers: &[gltf::buffer::Data],
    joint_of_node: &[usize],
    joints: usize,
) -> Result<(Vec<Mat4>, Vec<usize>)> {
    let mut inverse_bind = vec![Mat4::IDENTITY; joints];
    let mut skin_joints = Vec::new();
    for skin in doc.skins() {
        if let Some(acc) = skin.inverse_bind_matrices() {
            let what = format!("inverse bind matrices of skin {}", skin.index());
            check_accessor(&acc, &what, Dimensions::Mat4, &[DataType::F32])?;
        }
        let reader = skin.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let ibms: Vec<Mat4> = match reader.read_inverse_bind_matrices() {
            Some(it) => it.map(|m| Mat4::from_cols_array_2d(&m)).collect(),
            None => vec![Mat4::IDENTITY; skin.joints().count()],
        };
        if let Some(k) = ibms.iter().position(|m| !m.is_finite()) {
            return Err(import_err(format!(
                "skin {}: inverse bind matrix {k} has non-finite values",
                skin.index()
            )));
        }
        for (slot, joint) in skin.joints().enumerate() {
            let j = joint_of_node[joint.index()];
            if j == usize::MAX {
                return Err(import_err(format!(
                    "skin {} joint {} is not in the scene",
                    skin.index(),
                    joint.index()
                )));
            }
            let ibm = *ibms.get(slot).ok_or_else(|| {
                import_err(format!(
                    "skin {} has fewer inverse bind matrices than joints",
                    skin.index()
                ))
            })?;
            inverse_bind[j] = ibm;
            skin_joints.push(j);
        }
    }
    Ok((inverse_bind, skin_joints))
}

/// Checks a primitive's accessor layouts and bounds before any `gltf` reader touches
/// them.
fn check_primitive_accessors(prim: &gltf::Primitive, mesh_label: &str) -> Result<()> {
    let uv_set = prim
        .material()
        .pbr_metallic_roughness()
        .base_color_texture()
        .map(|info| info.tex_coord());
    let attributes = [
        (
            gltf::Semantic::Positions,
            Dimensions::Vec3,
            &[DataType::F32][..],
        ),
        (
            gltf::Semantic::Joints(0),
            Dimensions::Vec4,
            &[DataType::U8, DataType::U16],
        ),
        (
            gltf::Semantic::Weights(0),
            Dimensions::Vec4,
            &[DataType::U8, DataType::U16, DataType::F32],
        ),
    ];
    let uv = uv_set.map(|set| {
        let types = &[DataType::U8, DataType::U16, DataType::F32][..];
        (gltf::Semantic::TexCoords(set), Dimensions::Vec2, types)
    });
    for (semantic, dims, types) in attributes.into_iter().chain(uv) {
        if let Some(acc) = prim.get(&semantic) {
            let what = format!("{} of mesh '{mesh_label}'", semantic.to_string());
            check_accessor(&acc, &what, dims, types)?;
        }
    }
    if let Some(acc) = prim.indices() {
        let what = format!("indices of mesh '{mesh_label}'");
        let types = [DataType::U8, DataType::U16, DataType::U32];
        check_accessor(&acc, &what, Dimensions::Scalar, &types)?;
    }
    Ok(())
}

/// One triangle primitive of `mesh`, instanced by joint `j` (skinned through
/// `skin_map`, the node's skin slots as joints, when it has one). `node_name` and
/// `extras_part` are left for the caller.
fn read_primitive(
    mesh: &gltf::Mesh,
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    images: &[gltf::image::Data],
    skin_map: Option<&[usize]>,
    j: usize,
    looks: &mut LookCache,
) -> Result<MeshInstance> {
    let label = mesh.name().unwrap_or("?");
    if prim.mode() != gltf::mesh::Mode::Triangles {
        return Err(import_err(format!(
            "mesh '{label}': primitive mode {:?} is not supported (triangles only)",
            prim.mode()
        )));
    }
    check_primitive_accessors(prim, label)?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let positions: Vec<Vec3> = reader
        .read_positions()
        .ok_or_else(|| import_err(format!("mesh '{label}' has no POSITION")))?
        .map(Vec3::from)
        .collect();
    if positions.iter().any(|p| !p.is_finite()) {
        return Err(import_err(format!(
            "mesh '{label}' has non-finite positions"
        )));
    }
    let flat: Vec<u32> = match reader.read_indices() {
        Some(ix) => ix.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if !flat.len().is_multiple_of(3) {
        return Err(import_err(format!(
            "mesh '{label}': index count {} is not a multiple of 3",
            flat.len()
        )));
    }
    if let Some(bad) = flat.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(import_err(format!(
            "mesh '{label}': index {bad} out of range (vertex count {})",
            positions.len()
        )));
    }
    let triangles: Vec<[u32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let material = prim.material();
    let base = material.pbr_metallic_roughness().base_color_factor();
    let texture = base_colour_texture(prim, buffers, images, positions.len(), label)?;
    let binding = match (skin_map, reader.read_joints(0), reader.read_weights(0)) {
        (Some(map), Some(js), Some(ws)) => {
            let raw: Vec<[u16; 4]> = js.into_u16().collect();
            let weights: Vec<[f32; 4]> = ws.into_f32().collect();
            skin_binding(&raw, &weights, map, positions.len(), label)?
        }
        _ => Binding::Rigid { joint: j },
    };
    let surface = Arc::new(MeshSurface {
        normals: read_normals(prim, buffers, positions.len()),
        uvs: match &texture {
            Some(t) => Some(t.uvs.clone()),
            None => read_uv0(prim, buffers, positions.len()),
        },
        material: looks.material(&material, buffers, texture.is_some()),
    });
    Ok(MeshInstance {
        mesh_name: mesh
            .name()
            .map_or_else(|| format!("mesh_{}", mesh.index()), str::to_owned),
        node_name: String::new(),
        extras_part: None,
        material_name: material.name().unwrap_or("").to_owned(),
        positions,
        triangles,
        albedo: rec709_luminance([base[0], base[1], base[2]]),
        texture,
        binding,
        morph: None,
        surface,
    })
}

/// The primitive's NORMAL attribute, when it is a valid VEC3 float accessor of one
/// finite normal per vertex (else `None`: a viewer then computes flat normals).
fn read_normals(
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    vertices: usize,
) -> Option<Vec<Vec3>> {
    let acc = prim.get(&gltf::Semantic::Normals)?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    check_accessor(&acc, "NORMAL", Dimensions::Vec3, &[DataType::F32]).ok()?;
    let normals: Vec<Vec3> = reader.read_normals()?.map(Vec3::from).collect();
    (normals.len() == vertices && normals.iter().all(|n| n.is_finite())).then_some(normals)
}

/// The primitive's TEXCOORD_0, when valid (one finite UV per vertex).
fn read_uv0(
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    vertices: usize,
) -> Option<Vec<[f32; 2]>> {
    let acc = prim.get(&gltf::Semantic::TexCoords(0))?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let types = [DataType::U8, DataType::U16, DataType::F32];
    check_accessor(&acc, "TEXCOORD_0", Dimensions::Vec2, &types).ok()?;
    let uvs: Vec<[f32; 2]> = reader.read_tex_coords(0)?.into_f32().collect();
    (uvs.len() == vertices && uvs.iter().flatten().all(|u| u.is_finite())).then_some(uvs)
}

/// Materials and their encoded images, each read once per import and shared by the
/// primitives that use them.
struct LookCache {
    /// Per material index (then the default material), without and with its texture.
    materials: Vec<[Option<Arc<MaterialLook>>; 2]>,
    images: Vec<Option<Option<Arc<EncodedImage>>>>,
}

impl LookCache {
    fn new(doc: &gltf::Document) -> LookCache {
        LookCache {
            materials: vec![[None, None]; doc.materials().len() + 1],
            images: vec![None; doc.images().len()],
        }
    }

    /// `material`'s look; with its base colour image when `textured` (the primitive's
    /// texture was read).
    fn material(
        &mut self,
        material: &gltf::Material,
        buffers: &[gltf::buffer::Data],
        textured: bool,
    ) -> Arc<MaterialLook> {
        let slot = material.index().unwrap_or(self.materials.len() - 1);
        if let Some(m) = &self.materials[slot][textured as usize] {
            return m.clone();
        }
        let pbr = material.pbr_metallic_roughness();
        let image = pbr
            .base_color_texture()
            .filter(|_| textured)
            .and_then(|info| self.image(&info.texture().source(), buffers));
        let (alpha_mode, alpha_cutoff) = match material.alpha_mode() {
            gltf::material::AlphaMode::Opaque => ("OPAQUE", 0.5),
            gltf::material::AlphaMode::Mask => ("MASK", material.alpha_cutoff().unwrap_or(0.5)),
            gltf::material::AlphaMode::Blend => ("BLEND", 0.5),
        };
        let finite_or = |v: f32, d: f32| if v.is_finite() { v } else { d };
        let base = pbr
            .base_color_factor()
            .map(|c| finite_or(c, 1.0).clamp(0.0, 1.0));
        let look = Arc::new(MaterialLook {
            name: material.name().unwrap_or("").to_owned(),
            base_colour: base,
            metallic: finite_or(pbr.metallic_factor(), 1.0).clamp(0.0, 1.0),
            roughness: finite_or(pbr.roughness_factor(), 1.0).clamp(0.0, 1.0),
            double_sided: material.double_sided(),
            alpha_mode,
            alpha_cutoff: finite_or(alpha_cutoff, 0.5).max(0.0),
            base_colour_image: image,
        });
        self.materials[slot][textured as usize] = Some(look.clone());
        look
    }

    /// The encoded bytes of `image` (embedded in a buffer view, as the prechecks
    /// require).
    fn image(
        &mut self,
        image: &gltf::Image,
        buffers: &[gltf::buffer::Data],
    ) -> Option<Arc<EncodedImage>> {
        let slot = self.images.get_mut(image.index())?;
        slot.get_or_insert_with(|| match image.source() {
            gltf::image::Source::View { view, mime_type } => {
                let data = buffers.get(view.buffer().index())?;
                let bytes = data.0.get(view.offset()..view.offset() + view.length())?;
                Some(Arc::new(EncodedImage {
                    mime_type: mime_type.to_owned(),
                    bytes: bytes.to_vec(),
                }))
            }
            gltf::image::Source::Uri { .. } => None,
        })
        .clone()
    }
}

/// The morph target count every primitive of `mesh` shares (0 without targets), at most
/// [`MAX_MORPH_TARGETS`].
fn mesh_morph_targets(mesh: &gltf::Mesh) -> Result<usize> {
    let label = mesh.name().unwrap_or("?");
    let mut count = None;
    for (pi, prim) in mesh.primitives().enumerate() {
        let n = prim.morph_targets().len();
        if n > MAX_MORPH_TARGETS {
            return Err(import_err(format!(
                "mesh '{label}' primitive {pi}: {n} morph targets, at most {MAX_MORPH_TARGETS} per primitive"
            )));
        }
        match count {
            Some(k) if k != n => {
                return Err(import_err(format!(
                    "mesh '{label}': primitive {pi} has {n} morph targets but primitive 0 has {k} (all primitives of a mesh have the same targets)"
                )))
            }
            _ => count = Some(n),
        }
    }
    Ok(count.unwrap_or(0))
}

/// The weights `node` instances its mesh's `targets` morph targets with when no clip
/// sets them: the node's `weights`, else the mesh's, else zeros.
fn default_weights(
    node: &gltf::Node,
    mesh: &gltf::Mesh,
    targets: usize,
    node_name: &str,
) -> Result<Vec<f32>> {
    if targets == 0 {
        return Ok(Vec::new());
    }
    let (weights, whose) = match (node.weights(), mesh.weights()) {
        (Some(w), _) => (w, format!("node '{node_name}'")),
        (None, Some(w)) => (w, format!("mesh '{}'", mesh.name().unwrap_or("?"))),
        (None, None) => return Ok(vec![0.0; targets]),
    };
    if weights.len() != targets || weights.iter().any(|w| !w.is_finite()) {
        return Err(import_err(format!(
            "{whose}: {} default morph weights for {targets} morph target(s) (one finite weight per target)",
            weights.len()
        )));
    }
    Ok(weights.to_vec())
}

/// Per morph target of `prim`, one POSITION displacement per vertex (`vertices` of
/// them; empty for a target without POSITION).
fn read_morph_deltas(
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    vertices: usize,
    label: &str,
) -> Result<Arc<[Vec<Vec3>]>> {
    let mut deltas = Vec::with_capacity(prim.morph_targets().len());
    for (k, target) in prim.morph_targets().enumerate() {
        let Some(acc) = target.positions() else {
            deltas.push(Vec::new());
            continue;
        };
        let what = format!("POSITION of morph target {k} of mesh '{label}'");
        check_accessor(&acc, &what, Dimensions::Vec3, &[DataType::F32])?;
        if acc.count() != vertices {
            return Err(import_err(format!(
                "mesh '{label}': morph target {k} has {} POSITION displacements for {vertices} vertices",
                acc.count()
            )));
        }
        // Not the primitive reader's morph targets: they also open the NORMAL and TANGENT
        // accessors, which nothing has checked.
        let read = gltf::accessor::Iter::<[f32; 3]>::new(acc, |b: gltf::Buffer| {
            buffers.get(b.index()).map(|d| &d.0[..])
        });
        let d: Vec<Vec3> = read.map_or_else(Vec::new, |p| p.map(Vec3::from).collect());
        if d.len() != vertices {
            return Err(import_err(format!(
                "mesh '{label}': the POSITION displacements of morph target {k} could not be read"
            )));
        }
        if d.iter().any(|v| !v.is_finite()) {
            return Err(import_err(format!(
                "mesh '{label}': morph target {k} has non-finite POSITION displacements"
            )));
        }
        deltas.push(d);
    }
    Ok(deltas.into())
}

/// The primitive's base colour texture with one UV per vertex; `None` without one, or
/// when its UVs do not match the vertices (the factor alone then stands).
fn base_colour_texture(
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    images: &[gltf::image::Data],
    vertices: usize,
    label: &str,
) -> Result<Option<MeshTexture>> {
    let pbr = prim.material().pbr_metallic_roughness();
    let Some(info) = pbr.base_color_texture() else {
        return Ok(None);
    };
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let uvs: Option<Vec<[f32; 2]>> = reader
        .read_tex_coords(info.tex_coord())
        .map(|t| t.into_f32().collect());
    let Some(uvs) = uvs.filter(|uvs| uvs.len() == vertices) else {
        return Ok(None);
    };
    let source = info.texture().source().index();
    let image = images.get(source).ok_or_else(|| {
        import_err(format!(
            "mesh '{label}': base colour texture image {source} is missing"
        ))
    })?;
    let base = pbr.base_color_factor();
    Ok(Some(MeshTexture {
        uvs,
        albedo: Arc::new(albedo_texture(image, [base[0], base[1], base[2]])?),
    }))
}

/// Skin influences with skin slots mapped to joints (`map`) and weights normalised to
/// sum 1; one per vertex.
fn skin_binding(
    raw: &[[u16; 4]],
    weights: &[[f32; 4]],
    map: &[usize],
    vertices: usize,
    label: &str,
) -> Result<Binding> {
    if raw.len() != vertices || weights.len() != vertices {
        return Err(import_err(format!(
            "mesh '{label}': JOINTS_0/WEIGHTS_0 count differs from POSITION"
        )));
    }
    let mut joints = Vec::with_capacity(raw.len());
    let mut norm = Vec::with_capacity(raw.len());
    for (js, ws) in raw.iter().zip(weights) {
        let mut out = [0u16; 4];
        for k in 0..4 {
            let slot = js[k] as usize;
            if ws[k] != 0.0 {
                let jj = *map.get(slot).ok_or_else(|| {
                    import_err(format!(
                        "mesh '{label}': joint slot {slot} out of range (skin has {})",
                        map.len()
                    ))
                })?;
                out[k] = jj as u16;
            }
        }
        let sum: f32 = ws.iter().sum();
        if !sum.is_finite() || sum <= 0.0 || ws.iter().any(|w| *w < 0.0) {
            return Err(import_err(format!(
                "mesh '{label}': invalid skin weights {ws:?}"
            )));
        }
        joints.push(out);
        norm.push(ws.map(|w| w / sum));
    }
    Ok(Binding::Skinned {
        joints,
        weights: norm,
    })
}

/// Animation `ai` as a clip of the joints it moves and the morph weights it sets
/// (`joint_targets`: per joint, its mesh's morph target count); channels on nodes outside
/// the scene are skipped.
fn read_clip(
    ai: usize,
    anim: &gltf::Animation,
    buffers: &[gltf::buffer::Data],
    joint_of_node: &[usize],
    joint_targets: &[usize],
) -> Result<Clip> {
    let mut tracks = Vec::new();
    let mut duration = 0.0f32;
    for (ci, ch) in anim.channels().enumerate() {
        let j = joint_of_node[ch.target().node().index()];
        if j == usize::MAX {
            continue;
        }
        if let Some(track) = read_track(ai, ci, &ch, buffers, j, joint_targets[j])? {
            duration = duration.max(*track.times.last().unwrap());
            tracks.push(track);
        }
    }
    let name = anim
        .name()
        .map_or_else(|| format!("animation_{ai}"), str::to_owned);
    Ok(Clip {
        name,
        duration,
        tracks,
    })
}

/// Channel `ci` of animation `ai` as a track of joint `j`, whose mesh has `targets`
/// morph targets (a weights channel sets that many weights per key); `None` when `gltf`
/// finds no output data to read.
fn read_track(
    ai: usize,
    ci: usize,
    ch: &gltf::animation::Channel,
    buffers: &[gltf::buffer::Data],
    j: usize,
    targets: usize,
) -> Result<Option<Track>> {
    use gltf::animation::util::ReadOutputs;
    use gltf::animation::Property;
    let property = ch.target().property();
    let (dims, types): (_, &[DataType]) = match property {
        Property::Translation | Property::Scale => (Dimensions::Vec3, &[DataType::F32]),
        Property::Rotation => (
            Dimensions::Vec4,
            &[
                DataType::F32,
                DataType::I8,
                DataType::U8,
                DataType::I16,
                DataType::U16,
            ],
        ),
        Property::MorphTargetWeights if targets == 0 => {
            return Err(import_err(format!(
                "animation {ai} channel {ci}: animates the morph weights of node {}, which instances no mesh with morph targets",
                ch.target().node().index()
            )))
        }
        // Normalised integers or floats, as glTF allows (`gltf` cannot read others).
        Property::MorphTargetWeights => (
            Dimensions::Scalar,
            &[
                DataType::F32,
                DataType::I8,
                DataType::U8,
                DataType::I16,
                DataType::U16,
            ],
        ),
    };
    let what = format!("input of animation {ai} channel {ci}");
    check_accessor(
        &ch.sampler().input(),
        &what,
        Dimensions::Scalar,
        &[DataType::F32],
    )?;
    let what = format!("{property:?} output of animation {ai} channel {ci}");
    check_accessor(&ch.sampler().output(), &what, dims, types)?;
    let interpolation = match ch.sampler().interpolation() {
        gltf::animation::Interpolation::Step => Interpolation::Step,
        _ => Interpolation::Linear,
    };
    let reader = ch.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let times: Vec<f32> = reader
        .read_inputs()
        .ok_or_else(|| import_err(format!("animation {ai}: channel without input")))?
        .collect();
    if times.is_empty()
        || times.iter().any(|t| !t.is_finite())
        || times.windows(2).any(|w| w[1] < w[0])
    {
        return Err(import_err(format!(
            "animation {ai}: key times must be finite and increasing"
        )));
    }
    let values = match reader.read_outputs() {
        Some(ReadOutputs::Translations(v)) => TrackValues::Translation(v.map(Vec3::from).collect()),
        Some(ReadOutputs::Scales(v)) => TrackValues::Scale(v.map(Vec3::from).collect()),
        Some(ReadOutputs::Rotations(v)) => TrackValues::Rotation(
            v.into_f32()
                .map(|q| Quat::from_array(q).normalize())
                .collect(),
        ),
        Some(ReadOutputs::MorphTargetWeights(v)) => TrackValues::Weights(v.into_f32().collect()),
        _ => return Ok(None),
    };
    let (n, finite) = match &values {
        TrackValues::Translation(v) | TrackValues::Scale(v) => {
            (v.len(), v.iter().all(|x| x.is_finite()))
        }
        // A zero-length key quaternion normalised to NaN above.
        TrackValues::Rotation(v) => (v.len(), v.iter().all(|q| q.is_finite())),
        TrackValues::Weights(v) => {
            let want = times.len().saturating_mul(targets);
            if v.len() != want {
                let cubic =
                    ch.sampler().interpolation() == gltf::animation::Interpolation::CubicSpline;
                return Err(import_err(format!(
                    "animation {ai} channel {ci}: {} keys × {targets} morph target(s) need {want} weights, the output has {}{}",
                    times.len(),
                    v.len(),
                    if cubic { " (cubic-spline tracks are not supported yet)" } else { "" }
                )));
            }
            (times.len(), v.iter().all(|x| x.is_finite()))
        }
    };
    if !finite {
        return Err(import_err(format!(
            "animation {ai} channel {ci}: {property:?} values must be finite (rotations non-zero)"
        )));
    }
    if n != times.len() {
        return Err(import_err(format!(
            "animation {ai}: {} keys but {} values (cubic-spline tracks are not supported yet)",
            times.len(),
            n
        )));
    }
    Ok(Some(Track {
        joint: j,
        times,
        values,
        interpolation,
    }))
}

/// The punctual lights of nodes in the scene, at their rest world placement: at most
/// [`MAX_LIGHTS`], what a scene holds.
fn read_lights(
    doc: &gltf::Document,
    skeleton: &Skeleton,
    joint_of_node: &[usize],
) -> Result<Vec<LightDef>> {
    use gltf::khr_lights_punctual::Kind;
    let mut model = vec![Mat4::IDENTITY; skeleton.len()];
    crate::rig::local_to_model(skeleton, Mat4::IDENTITY, &skeleton.rest, 0, &mut model);
    let mut lights = Vec::new();
    for node in doc.nodes() {
        let Some(light) = node.light() else { continue };
        let j = joint_of_node[node.index()];
        if j == usize::MAX {
            continue;
        }
        let kind = match light.kind() {
            Kind::Point => LightKind::Point,
            Kind::Directional => LightKind::Directional,
            Kind::Spot {
                inner_cone_angle,
                outer_cone_angle,
            } => LightKind::Spot {
                inner_cone: inner_cone_angle,
                outer_cone: outer_cone_angle,
            },
        };
        lights.push(LightDef {
            name: light
                .name()
                .map(str::to_owned)
                .unwrap_or_else(|| skeleton.names[j].clone()),
            kind,
            intensity: light.intensity(),
            color: Vec3::from(light.color()),
            position: model[j].transform_point3(Vec3::ZERO),
            direction: model[j].transform_vector3(Vec3::NEG_Z).normalize_or_zero(),
        });
    }
    if lights.len() > MAX_LIGHTS {
        return Err(import_err(format!(
            "the scene's nodes place {} lights (KHR_lights_punctual); a scene holds at most {MAX_LIGHTS} lights",
            lights.len()
        )));
    }
    Ok(lights)
}
