//! Static environments (GLB each) with KHR_lights_punctual lights.

use crate::character::Character;
use crate::glb::Doc;
use crate::json::arr;
use crate::mesh::{aabb, ellipsoid, lathe, quad, smooth_profile, st, tube, Mesh};
use crate::skeleton::HAND_R;
use glam::{Quat, Vec3};
use serde_json::json;

/// The default observer camera.
pub const CAMERA_POS: Vec3 = Vec3::new(0.0, 1.5, 3.2);
pub const CAMERA_TARGET: Vec3 = Vec3::new(0.0, 1.25, 0.0);
pub const PILLAR_HALF: Vec3 = Vec3::new(0.175, 1.3, 0.175);
/// Time in `wave_right` at which the pillar is placed against the hand.
pub const PILLAR_TIME: f32 = 0.5;

struct Env {
    doc: Doc,
    roots: Vec<usize>,
}

impl Env {
    fn new() -> Self {
        Env {
            doc: Doc::default(),
            roots: vec![],
        }
    }
    fn mat(&mut self, name: &str, rgb: [f32; 3]) -> usize {
        self.doc.material(name, rgb, true)
    }
    fn add(&mut self, name: &str, mesh: &Mesh, mat: usize) {
        let m = self.doc.mesh(name, None, mesh, mat, None);
        let n = self.doc.node(json!({"name": name, "mesh": m}));
        self.roots.push(n);
    }
    fn directional(&mut self, name: &str, dir: Vec3, intensity: f32) {
        let l = self.doc.light(json!({"name": name, "type": "directional", "color": [1.0, 1.0, 1.0], "intensity": arr(&[intensity])[0]}));
        // a directional light shines along its node's local -Z
        let q = Quat::from_rotation_arc(Vec3::NEG_Z, dir.normalize()).normalize();
        let n = self.doc.node(json!({
            "name": name,
            "rotation": arr(&[q.x, q.y, q.z, q.w]),
            "extensions": {"KHR_lights_punctual": {"light": l}}
        }));
        self.roots.push(n);
    }
    fn point(&mut self, name: &str, pos: Vec3, intensity: f32) {
        let l = self.doc.light(json!({"name": name, "type": "point", "color": [1.0, 1.0, 1.0], "intensity": arr(&[intensity])[0]}));
        let n = self.doc.node(json!({
            "name": name,
            "translation": arr(&pos.to_array()),
            "extensions": {"KHR_lights_punctual": {"light": l}}
        }));
        self.roots.push(n);
    }
    fn finish(self, name: &str) -> Vec<u8> {
        self.doc.finish(name, &self.roots, None)
    }
}

/// Floor 10 × 10 m, back and side walls at ±5 m (3 m high), two lights.
fn open_room(e: &mut Env) {
    let floor = e.mat("floor", [0.6, 0.6, 0.62]);
    let wall = e.mat("wall", [0.8, 0.8, 0.8]);
    e.add(
        "floor",
        &quad(
            Vec3::new(-5.0, 0.0, 5.0),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -10.0),
        ),
        floor,
    );
    e.add(
        "wall_back",
        &quad(
            Vec3::new(-5.0, 0.0, -5.0),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(0.0, 3.0, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_left",
        &quad(
            Vec3::new(5.0, 0.0, -5.0),
            Vec3::new(0.0, 0.0, 10.0),
            Vec3::new(0.0, 3.0, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_right",
        &quad(
            Vec3::new(-5.0, 0.0, -5.0),
            Vec3::new(0.0, 3.0, 0.0),
            Vec3::new(0.0, 0.0, 10.0),
        ),
        wall,
    );
    e.directional("sun", Vec3::new(0.3, -1.0, -0.6), 2.5);
    e.point("fill", Vec3::new(0.5, 2.6, 2.2), 8.0);
}

pub fn open_room_glb() -> Vec<u8> {
    let mut e = Env::new();
    open_room(&mut e);
    e.finish("open_room")
}

/// Whether the segment a→b meets the box [lo, hi] (slab test).
pub fn segment_hits_box(a: Vec3, b: Vec3, lo: Vec3, hi: Vec3) -> bool {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Fraction of `points` hidden from the camera by the box.
pub fn occluded_fraction(points: &[Vec3], lo: Vec3, hi: Vec3) -> f32 {
    let hidden = points
        .iter()
        .filter(|p| segment_hits_box(CAMERA_POS, **p, lo, hi))
        .count();
    hidden as f32 / points.len() as f32
}

/// The raised right hand's centre in `wave_right` at [`PILLAR_TIME`].
pub fn wave_right_hand_centre(ch: &Character) -> Vec3 {
    let clip = ch
        .clips
        .iter()
        .find(|c| c.name == "wave_right")
        .expect("wave_right");
    let pb = clip.builder(&ch.skeleton, PILLAR_TIME);
    pb.pos(HAND_R) + pb.dir(HAND_R) * 0.085
}

/// The pillar box (min, max): centred on the camera→hand line ~1.4 m from the
/// camera, then shifted outwards (away from the head) until it hides half of
/// the right hand's vertices at wave_right t = 0.5 s. Rounded to millimetres.
pub fn pillar_box(ch: &Character) -> (Vec3, Vec3) {
    let clip = ch
        .clips
        .iter()
        .find(|c| c.name == "wave_right")
        .expect("wave_right");
    let pose = clip.pose(&ch.skeleton, PILLAR_TIME);
    let verts = ch.skinned("hand_r", &pose);
    let hand = wave_right_hand_centre(ch);
    let dir = (hand - CAMERA_POS).normalize();
    let on_line = CAMERA_POS + dir * 1.4;
    let mut perp = Vec3::new(dir.z, 0.0, -dir.x).normalize();
    if perp.x > 0.0 {
        perp = -perp; // outwards = the character's right = -X
    }
    let bx = |shift: f32| {
        let c = on_line + perp * shift;
        let c = Vec3::new(
            (c.x * 1000.0).round() / 1000.0,
            PILLAR_HALF.y,
            (c.z * 1000.0).round() / 1000.0,
        );
        (c - PILLAR_HALF, c + PILLAR_HALF)
    };
    let (mut lo, mut hi) = (0.0f32, 2.0 * PILLAR_HALF.x);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        let (a, b) = bx(mid);
        if occluded_fraction(&verts, a, b) > 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    bx(0.5 * (lo + hi))
}

pub fn pillar_glb(ch: &Character) -> Vec<u8> {
    let mut e = Env::new();
    open_room(&mut e);
    let m = e.mat("pillar", [0.7, 0.68, 0.64]);
    let (lo, hi) = pillar_box(ch);
    e.add("pillar", &aabb(lo, hi), m);
    e.finish("pillar")
}

/// 12 bars, 4 cm square, 12 cm centre spacing, 2 m tall, at z = 1.0.
pub fn fence_glb() -> Vec<u8> {
    let mut e = Env::new();
    open_room(&mut e);
    let m = e.mat("fence", [0.30, 0.27, 0.24]);
    let mut fence = Mesh::default();
    for i in 0..12 {
        let x = (i as f32 - 5.5) * 0.12;
        fence.append(&aabb(
            Vec3::new(x - 0.02, 0.0, 0.98),
            Vec3::new(x + 0.02, 2.0, 1.02),
        ));
    }
    e.add("fence", &fence, m);
    e.finish("fence")
}

/// Closed 5 × 3 × 5 m room (x ∈ [-2.5, 2.5], z ∈ [-1.5, 3.5]) lit by one lamp.
pub fn dim_room_glb() -> Vec<u8> {
    let mut e = Env::new();
    let floor = e.mat("floor_dark", [0.22, 0.20, 0.18]);
    let wall = e.mat("wall_dark", [0.30, 0.28, 0.26]);
    let ceil = e.mat("ceiling_dark", [0.25, 0.25, 0.25]);
    let (x0, x1, z0, z1, h) = (-2.5f32, 2.5f32, -1.5f32, 3.5f32, 3.0f32);
    let (w, d) = (x1 - x0, z1 - z0);
    e.add(
        "floor",
        &quad(
            Vec3::new(x0, 0.0, z1),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -d),
        ),
        floor,
    );
    e.add(
        "ceiling",
        &quad(
            Vec3::new(x0, h, z0),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, 0.0, d),
        ),
        ceil,
    );
    e.add(
        "wall_back",
        &quad(
            Vec3::new(x0, 0.0, z0),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, h, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_front",
        &quad(
            Vec3::new(x0, 0.0, z1),
            Vec3::new(0.0, h, 0.0),
            Vec3::new(w, 0.0, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_left",
        &quad(
            Vec3::new(x1, 0.0, z0),
            Vec3::new(0.0, 0.0, d),
            Vec3::new(0.0, h, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_right",
        &quad(
            Vec3::new(x0, 0.0, z0),
            Vec3::new(0.0, h, 0.0),
            Vec3::new(0.0, 0.0, d),
        ),
        wall,
    );
    e.point("lamp", Vec3::new(1.2, 2.2, 0.8), 3.0);
    e.finish("dim_room")
}

/// A desk: top 1.4 × 0.7 at 0.75 m, a front (customer side) panel and two side panels.
fn desk(cx: f32, cz: f32) -> Mesh {
    let (hx, hz) = (0.7f32, 0.35f32);
    let mut m = Mesh::default();
    m.append(&aabb(
        Vec3::new(cx - hx, 0.71, cz - hz),
        Vec3::new(cx + hx, 0.75, cz + hz),
    ));
    m.append(&aabb(
        Vec3::new(cx - hx + 0.02, 0.05, cz + hz - 0.04),
        Vec3::new(cx + hx - 0.02, 0.71, cz + hz - 0.02),
    ));
    for sx in [-1.0f32, 1.0] {
        let x = cx + sx * (hx - 0.03);
        m.append(&aabb(
            Vec3::new(x - 0.02, 0.0, cz - hz + 0.02),
            Vec3::new(x + 0.02, 0.71, cz + hz - 0.02),
        ));
    }
    m
}

/// A simple static ~1.7 m humanoid standing at (x, 0, z).
fn figure(x: f32, z: f32) -> Mesh {
    let mut m = Mesh::default();
    for sx in [-1.0f32, 1.0] {
        m.append(&tube(
            Vec3::new(x + 0.09 * sx, 0.92, z),
            Vec3::new(x + 0.09 * sx, 0.05, z),
            0.075,
            0.05,
            10,
        ));
        m.append(&tube(
            Vec3::new(x + 0.21 * sx, 1.40, z),
            Vec3::new(x + 0.27 * sx, 0.85, z),
            0.05,
            0.04,
            8,
        ));
    }
    let keys = [
        st(0.85, 0.11, 0.17),
        st(1.20, 0.10, 0.15),
        st(1.42, 0.11, 0.18),
    ];
    let prof = smooth_profile(&keys, 6, 0.04, 0.06, 3);
    m.append(&lathe(Vec3::new(x, 0.0, z), Vec3::Y, Vec3::Z, &prof, 12));
    m.append(&tube(
        Vec3::new(x, 1.42, z),
        Vec3::new(x, 1.56, z),
        0.05,
        0.05,
        8,
    ));
    m.append(&ellipsoid(
        Vec3::new(x, 1.595, z),
        Vec3::Y,
        Vec3::Z,
        0.105,
        0.095,
        0.08,
        12,
        8,
    ));
    m
}

/// Figures standing in the customer space (x, z, colour).
pub const FIGURES: [(f32, f32, [f32; 3]); 3] = [
    (-0.45, 1.7, [0.55, 0.25, 0.20]),
    (0.40, 2.05, [0.25, 0.45, 0.30]),
    (1.35, 1.55, [0.45, 0.40, 0.55]),
];

/// Office: a row of three desks in front of the clerk (z ≈ 0.6), three
/// standing figures between the desks and the camera, walls, two lights.
pub fn office_glb() -> Vec<u8> {
    let mut e = Env::new();
    let floor = e.mat("floor", [0.55, 0.50, 0.45]);
    let wall = e.mat("wall", [0.85, 0.83, 0.78]);
    let wood = e.mat("desk", [0.55, 0.40, 0.25]);
    let (x0, x1, z0, z1, h) = (-4.0f32, 4.0f32, -2.5f32, 5.5f32, 3.0f32);
    let (w, d) = (x1 - x0, z1 - z0);
    e.add(
        "floor",
        &quad(
            Vec3::new(x0, 0.0, z1),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -d),
        ),
        floor,
    );
    e.add(
        "wall_back",
        &quad(
            Vec3::new(x0, 0.0, z0),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, h, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_left",
        &quad(
            Vec3::new(x1, 0.0, z0),
            Vec3::new(0.0, 0.0, d),
            Vec3::new(0.0, h, 0.0),
        ),
        wall,
    );
    e.add(
        "wall_right",
        &quad(
            Vec3::new(x0, 0.0, z0),
            Vec3::new(0.0, h, 0.0),
            Vec3::new(0.0, 0.0, d),
        ),
        wall,
    );
    for (i, cx) in [-1.45f32, 0.0, 1.45].into_iter().enumerate() {
        e.add(&format!("desk_{i}"), &desk(cx, 0.6), wood);
    }
    for (i, (x, z, rgb)) in FIGURES.into_iter().enumerate() {
        let m = e.mat(&format!("figure_{i}"), rgb);
        e.add(&format!("figure_{i}"), &figure(x, z), m);
    }
    e.directional("sun", Vec3::new(-0.2, -1.0, -0.5), 2.0);
    e.point("ceiling_lamp", Vec3::new(0.0, 2.8, 1.2), 6.0);
    e.finish("office")
}
