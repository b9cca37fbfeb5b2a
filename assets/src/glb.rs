//! A minimal glTF 2.0 binary (GLB) writer: one embedded BIN buffer, one
//! buffer view per accessor, canonical JSON (see [`crate::json`]).

use crate::json::{arr, num, to_canonical};
use crate::mesh::Mesh;
use glam::{Mat4, Vec3};
use serde_json::{json, Map, Value};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

/// Skinning attributes of a primitive.
pub struct SkinAttrs<'a> {
    pub joints: &'a [[u16; 4]],
    pub weights: &'a [[f32; 4]],
}

/// Accumulates a glTF document and its binary buffer.
#[derive(Default)]
pub struct Doc {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
    pub nodes: Vec<Value>,
    meshes: Vec<Value>,
    materials: Vec<Value>,
    pub skins: Vec<Value>,
    pub animations: Vec<Value>,
    lights: Vec<Value>,
}

impl Doc {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(
        &mut self,
        view: usize,
        ctype: u32,
        count: usize,
        ty: &str,
        minmax: Option<(Value, Value)>,
    ) -> usize {
        let mut a = json!({"bufferView": view, "componentType": ctype, "count": count, "type": ty});
        if let Some((lo, hi)) = minmax {
            a["min"] = lo;
            a["max"] = hi;
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn f32_bytes(xs: impl IntoIterator<Item = f32>) -> Vec<u8> {
        xs.into_iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    pub fn vec3(&mut self, data: &[Vec3], minmax: bool, vertex: bool) -> usize {
        let bytes = Self::f32_bytes(data.iter().flat_map(|v| v.to_array()));
        let view = self.view(&bytes, vertex.then_some(ARRAY_BUFFER));
        let mm = minmax.then(|| {
            let mut lo = Vec3::splat(f32::INFINITY);
            let mut hi = Vec3::splat(f32::NEG_INFINITY);
            for v in data {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
            (arr(&lo.to_array()), arr(&hi.to_array()))
        });
        self.accessor(view, FLOAT, data.len(), "VEC3", mm)
    }

    pub fn vec4(&mut self, data: &[[f32; 4]], vertex: bool) -> usize {
        let bytes = Self::f32_bytes(data.iter().flatten().copied());
        let view = self.view(&bytes, vertex.then_some(ARRAY_BUFFER));
        self.accessor(view, FLOAT, data.len(), "VEC4", None)
    }

    pub fn scalar_f32(&mut self, data: &[f32]) -> usize {
        let bytes = Self::f32_bytes(data.iter().copied());
        let view = self.view(&bytes, None);
        let lo = data.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        self.accessor(
            view,
            FLOAT,
            data.len(),
            "SCALAR",
            Some((json!([num(lo)]), json!([num(hi)]))),
        )
    }

    pub fn mat4(&mut self, data: &[Mat4]) -> usize {
        let bytes = Self::f32_bytes(data.iter().flat_map(|m| m.to_cols_array()));
        let view = self.view(&bytes, None);
        self.accessor(view, FLOAT, data.len(), "MAT4", None)
    }

    fn joints(&mut self, data: &[[u16; 4]]) -> usize {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|j| j.to_le_bytes())
            .collect();
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        self.accessor(view, UNSIGNED_SHORT, data.len(), "VEC4", None)
    }

    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessor(view, UNSIGNED_INT, data.len(), "SCALAR", None)
    }

    /// A named PBR material (metallic 0, roughness 0.8).
    pub fn material(&mut self, name: &str, rgb: [f32; 3], double_sided: bool) -> usize {
        self.materials.push(json!({
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": arr(&[rgb[0], rgb[1], rgb[2], 1.0]),
                "metallicFactor": 0.0,
                "roughnessFactor": 0.8
            },
            "doubleSided": double_sided
        }));
        self.materials.len() - 1
    }

    /// A mesh with one triangle primitive; `part` goes to the mesh extras.
    pub fn mesh(
        &mut self,
        name: &str,
        part: Option<&str>,
        m: &Mesh,
        material: usize,
        skin: Option<SkinAttrs>,
    ) -> usize {
        let pos = self.vec3(&m.positions, true, true);
        let nrm = self.vec3(&m.normals, false, true);
        let mut attrs = Map::new();
        attrs.insert("POSITION".into(), json!(pos));
        attrs.insert("NORMAL".into(), json!(nrm));
        if let Some(s) = skin {
            assert_eq!(s.joints.len(), m.positions.len());
            assert_eq!(s.weights.len(), m.positions.len());
            let j = self.joints(s.joints);
            let w = self.vec4(s.weights, true);
            attrs.insert("JOINTS_0".into(), json!(j));
            attrs.insert("WEIGHTS_0".into(), json!(w));
        }
        let idx = self.indices(&m.indices);
        let mut mesh = json!({
            "name": name,
            "primitives": [{"attributes": Value::Object(attrs), "indices": idx, "material": material, "mode": 4}]
        });
        if let Some(p) = part {
            mesh["extras"] = json!({ "part": p });
        }
        self.meshes.push(mesh);
        self.meshes.len() - 1
    }

    pub fn node(&mut self, node: Value) -> usize {
        self.nodes.push(node);
        self.nodes.len() - 1
    }

    /// A KHR_lights_punctual light; returns the light index.
    pub fn light(&mut self, light: Value) -> usize {
        self.lights.push(light);
        self.lights.len() - 1
    }

    /// Serializes the document with one scene holding `roots`.
    pub fn finish(
        mut self,
        scene_name: &str,
        roots: &[usize],
        scene_extras: Option<Value>,
    ) -> Vec<u8> {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let mut scene = json!({"name": scene_name, "nodes": roots});
        if let Some(e) = scene_extras {
            scene["extras"] = e;
        }
        let mut root = json!({
            "asset": {"version": "2.0", "generator": "viswarp-assets (deterministic; cargo run -p viswarp-assets)"},
            "scene": 0,
            "scenes": [scene],
            "nodes": self.nodes,
            "meshes": self.meshes,
            "materials": self.materials,
            "accessors": self.accessors,
            "bufferViews": self.views,
            "buffers": [{"byteLength": self.bin.len()}]
        });
        if !self.skins.is_empty() {
            root["skins"] = Value::Array(self.skins);
        }
        if !self.animations.is_empty() {
            root["animations"] = Value::Array(self.animations);
        }
        if !self.lights.is_empty() {
            root["extensionsUsed"] = json!(["KHR_lights_punctual"]);
            root["extensions"] = json!({"KHR_lights_punctual": {"lights": self.lights}});
        }
        write_glb(to_canonical(&root).as_bytes(), &self.bin)
    }
}

/// Assembles a GLB container from the JSON text and the binary buffer.
pub fn write_glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let mut j = json.to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + if b.is_empty() { 0 } else { 8 + b.len() };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    if !b.is_empty() {
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&b);
    }
    out
}
