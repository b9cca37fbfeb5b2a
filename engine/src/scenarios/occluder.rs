//! Occluders the mocap suite places on the observer's line of sight, written as GLB
//! environment assets and imported like any upload.
//!
//! Enters: the kind of occluder, where the controlled part is (its mean position and
//! extent over the window, seen from the camera), the camera and the character's
//! height. Leaves: the GLB bytes of one node named [`NODE`] holding boxes facing the
//! camera.
use glam::{Quat, Vec3};

/// The occluder's node name (hide it with a node override to see the scene without it).
pub const NODE: &str = "occluder";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Occluder {
    /// No occluder.
    None,
    /// A vertical box over the part's mean position, a little narrower than the part's
    /// sideways swing, floor to above the head.
    Pillar,
    /// Vertical bars across the part's swing, bars a third of the gap between them.
    Fence,
    /// A wall across the view from the floor up to the part's mean height.
    HalfWall,
}

impl Occluder {
    pub fn label(self) -> &'static str {
        match self {
            Occluder::None => "none",
            Occluder::Pillar => "pillar",
            Occluder::Fence => "fence",
            Occluder::HalfWall => "half wall",
        }
    }
}

/// Where the part is, as the occluder needs it.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// The part's mean world position over the window.
    pub centre: Vec3,
    /// Its sideways swing (extent along the camera's right axis), metres.
    pub swing: f32,
    /// The smallest distance from the camera to the part over the window, metres.
    pub nearest: f32,
    pub camera: Vec3,
    /// The floor height and the character's height, metres.
    pub floor: f32,
    pub height: f32,
}

/// The occluder's boxes (centre, half extents in the camera-facing frame).
fn boxes(kind: Occluder, p: &Placement) -> (Quat, Vec<(Vec3, Vec3)>) {
    let to_cam = Vec3::new(p.camera.x - p.centre.x, 0.0, p.camera.z - p.centre.z);
    let d = to_cam.normalize_or(Vec3::Z);
    let yaw = d.x.atan2(d.z);
    let rot = Quat::from_rotation_y(yaw);
    let s = p.height / 1.75;
    // In front of the part's nearest approach, on the line of sight to its centre.
    let ahead = (p.camera - p.centre).length() - p.nearest + 0.12 * s;
    let at = p.centre + (p.camera - p.centre).normalize_or(Vec3::Z) * ahead;
    let base = p.floor - 0.02;
    let thick = 0.03 * s;
    let out = match kind {
        Occluder::None => Vec::new(),
        Occluder::Pillar => {
            let half_w = (0.3 * p.swing).clamp(0.05 * s, 0.2 * s);
            let top = p.floor + 1.3 * p.height;
            vec![(
                Vec3::new(at.x, 0.5 * (base + top), at.z),
                Vec3::new(half_w, 0.5 * (top - base), thick),
            )]
        }
        Occluder::Fence => {
            let span = (p.swing + 0.4 * s).max(0.6 * s);
            let pitch = 0.09 * s;
            let bar = pitch / 3.0;
            let top = p.floor + 1.3 * p.height;
            let n = (span / pitch).ceil() as i32;
            let right = rot * Vec3::X;
            (-n / 2..=n / 2)
                .map(|i| {
                    let c = at + right * (i as f32 * pitch);
                    (
                        Vec3::new(c.x, 0.5 * (base + top), c.z),
                        Vec3::new(0.5 * bar, 0.5 * (top - base), thick),
                    )
                })
                .collect()
        }
        Occluder::HalfWall => {
            let top = p.centre.y;
            vec![(
                Vec3::new(at.x, 0.5 * (base + top), at.z),
                Vec3::new(0.8 * p.height, 0.5 * (top - base), thick),
            )]
        }
    };
    (rot, out)
}

/// The occluder as a GLB with one node [`NODE`] (grey, double-sided); `None` for
/// [`Occluder::None`].
pub fn glb(kind: Occluder, p: &Placement) -> Option<Vec<u8>> {
    let (rot, boxes) = boxes(kind, p);
    if boxes.is_empty() {
        return None;
    }
    let mut positions: Vec<Vec3> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    const FACES: [[usize; 4]; 6] = [
        [0, 1, 3, 2],
        [4, 6, 7, 5],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 5, 7, 3],
    ];
    for (c, h) in boxes {
        let first = positions.len() as u32;
        for k in 0..8 {
            let sx = if k & 4 != 0 { 1.0 } else { -1.0 };
            let sy = if k & 2 != 0 { 1.0 } else { -1.0 };
            let sz = if k & 1 != 0 { 1.0 } else { -1.0 };
            let local = Vec3::new(sx * h.x, sy * h.y, sz * h.z);
            // Vertical boxes: the rotation about +Y keeps y, so the centre's y holds.
            positions.push(c + rot * local);
        }
        for f in FACES {
            for t in [[f[0], f[1], f[2]], [f[0], f[2], f[3]]] {
                indices.extend(t.iter().map(|&v| first + v as u32));
            }
        }
    }
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for p in &positions {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let mut bin: Vec<u8> = Vec::new();
    for p in &positions {
        for v in p.to_array() {
            bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    let pos_len = bin.len();
    for i in &indices {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let idx_len = bin.len() - pos_len;
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": "viswarp-scenarios"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": NODE, "mesh": 0}],
        "meshes": [{"name": NODE, "primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"name": NODE, "pbrMetallicRoughness": {"baseColorFactor": [0.7, 0.7, 0.72, 1.0]}, "doubleSided": true}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": pos_len, "target": 34962},
            {"buffer": 0, "byteOffset": pos_len, "byteLength": idx_len, "target": 34963}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": positions.len(), "type": "VEC3",
             "min": lo.to_array(), "max": hi.to_array()},
            {"bufferView": 1, "componentType": 5125, "count": indices.len(), "type": "SCALAR"}
        ]
    });
    let json = serde_json::to_vec(&json).expect("serialisable");
    Some(viswarp_assets::glb::write_glb(&json, &bin))
}
