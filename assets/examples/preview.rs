//! Debug preview: rasterises the posed character (and the tablet) to PPM files.
//! `cargo run -p viswarp-assets --example preview -- OUTDIR`

use glam::{Mat4, Vec3};
use viswarp_assets::character;
use viswarp_assets::props::{tablet_offset, TABLET_SIZE};
use viswarp_assets::skeleton::HAND_R;

struct Img {
    w: usize,
    h: usize,
    rgb: Vec<[u8; 3]>,
    z: Vec<f32>,
}

fn render(img: &mut Img, eye: Vec3, target: Vec3, fov: f32, tris: &[([Vec3; 3], [f32; 3])]) {
    let f = (target - eye).normalize();
    let r = f.cross(Vec3::Y).normalize();
    let u = r.cross(f);
    let th = (fov.to_radians() * 0.5).tan();
    let aspect = img.w as f32 / img.h as f32;
    let light = Vec3::new(0.4, 0.8, 0.6).normalize();
    for (t, c) in tris {
        let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
        let shade = 0.25 + 0.75 * n.dot(light).abs();
        let col = [
            (c[0] * shade * 255.0) as u8,
            (c[1] * shade * 255.0) as u8,
            (c[2] * shade * 255.0) as u8,
        ];
        let mut s = [Vec3::ZERO; 3];
        for k in 0..3 {
            let d = t[k] - eye;
            let z = d.dot(f);
            if z <= 0.01 {
                return;
            }
            let x = d.dot(r) / (z * th * aspect);
            let y = d.dot(u) / (z * th);
            s[k] = Vec3::new(
                (x + 1.0) * 0.5 * img.w as f32,
                (1.0 - y) * 0.5 * img.h as f32,
                z,
            );
        }
        let (x0, x1) = (
            s.iter().map(|p| p.x).fold(f32::MAX, f32::min).max(0.0) as usize,
            s.iter()
                .map(|p| p.x)
                .fold(f32::MIN, f32::max)
                .min(img.w as f32 - 1.0) as usize,
        );
        let (y0, y1) = (
            s.iter().map(|p| p.y).fold(f32::MAX, f32::min).max(0.0) as usize,
            s.iter()
                .map(|p| p.y)
                .fold(f32::MIN, f32::max)
                .min(img.h as f32 - 1.0) as usize,
        );
        let area = (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[2].x - s[0].x) * (s[1].y - s[0].y);
        if area.abs() < 1e-9 {
            continue;
        }
        for py in y0..=y1 {
            for px in x0..=x1 {
                let (qx, qy) = (px as f32 + 0.5, py as f32 + 0.5);
                let e = |a: Vec3, b: Vec3| (b.x - a.x) * (qy - a.y) - (qx - a.x) * (b.y - a.y);
                let (w0, w1, w2) = (
                    e(s[1], s[2]) / area,
                    e(s[2], s[0]) / area,
                    e(s[0], s[1]) / area,
                );
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * s[0].z + w1 * s[1].z + w2 * s[2].z;
                let i = py * img.w + px;
                if z < img.z[i] {
                    img.z[i] = z;
                    img.rgb[i] = col;
                }
            }
        }
    }
}

fn main() {
    let out = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "/tmp/viswarp_preview".into()),
    );
    std::fs::create_dir_all(&out).unwrap();
    let ch = character::build();
    let mats = [
        character::SKIN_RGB,
        character::SHIRT_RGB,
        character::TROUSERS_RGB,
    ];
    let mut shots: Vec<(String, Option<&str>, f32)> = vec![("rest".into(), None, 0.0)];
    for (c, t) in [
        ("wave_right", 0.5),
        ("wave_both", 0.3),
        ("talk", 1.0),
        ("show_object", 1.5),
        ("crouch", 1.5),
    ] {
        shots.push((c.to_string(), Some(c), t));
    }
    let (cw, chh) = (240usize, 320usize);
    let cols = shots.len();
    let mut sheet = vec![[255u8; 3]; cols * cw * 3 * chh];
    for (col, (_name, clip, t)) in shots.into_iter().enumerate() {
        let pose = match clip {
            None => ch.skeleton.rest_pose(),
            Some(c) => ch
                .clips
                .iter()
                .find(|x| x.name == c)
                .unwrap()
                .pose(&ch.skeleton, t),
        };
        let mut tris = vec![];
        for p in &ch.parts {
            let v = ch.skinned(p.tag, &pose);
            for i in p.mesh.indices.chunks_exact(3) {
                tris.push((
                    [v[i[0] as usize], v[i[1] as usize], v[i[2] as usize]],
                    mats[p.material],
                ));
            }
        }
        if clip == Some("show_object") {
            let (tt, rr) = tablet_offset(&ch.skeleton);
            let m = ch.skeleton.globals(&pose)[HAND_R] * Mat4::from_rotation_translation(rr, tt);
            let b = viswarp_assets::mesh::aabb(
                Vec3::new(-TABLET_SIZE.x * 0.5, 0.0, 0.0),
                Vec3::new(TABLET_SIZE.x * 0.5, TABLET_SIZE.y, TABLET_SIZE.z),
            );
            for i in b.indices.chunks_exact(3) {
                let v = |k: usize| m.transform_point3(b.positions[i[k] as usize]);
                tris.push(([v(0), v(1), v(2)], [0.1, 0.1, 0.12]));
            }
        }
        for (row, (_view, eye)) in [
            ("front", Vec3::new(0.0, 1.5, 3.2)),
            ("side", Vec3::new(3.2, 1.2, 0.3)),
            ("top", Vec3::new(0.4, 4.0, 1.2)),
        ]
        .into_iter()
        .enumerate()
        {
            let mut img = Img {
                w: 240,
                h: 320,
                rgb: vec![[235, 235, 235]; 240 * 320],
                z: vec![f32::MAX; 240 * 320],
            };
            render(&mut img, eye, Vec3::new(0.0, 1.0, 0.0), 45.0, &tris);
            for y in 0..chh {
                for x in 0..cw {
                    sheet[(row * chh + y) * cols * cw + col * cw + x] = img.rgb[y * cw + x];
                }
            }
        }
    }
    let path = out.join("sheet.png");
    std::fs::write(&path, png(cols * cw, 3 * chh, &sheet)).unwrap();
    println!("{}", path.display());
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Minimal PNG encoder (stored deflate blocks).
fn png(w: usize, h: usize, rgb: &[[u8; 3]]) -> Vec<u8> {
    let mut raw = Vec::new();
    for y in 0..h {
        raw.push(0u8);
        for x in 0..w {
            raw.extend_from_slice(&rgb[y * w + x]);
        }
    }
    let mut z = vec![0x78u8, 0x01];
    let chunks: Vec<&[u8]> = raw.chunks(65535).collect();
    for (i, c) in chunks.iter().enumerate() {
        z.push((i == chunks.len() - 1) as u8);
        z.extend_from_slice(&(c.len() as u16).to_le_bytes());
        z.extend_from_slice(&(!(c.len() as u16)).to_le_bytes());
        z.extend_from_slice(c);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &x in &raw {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    z.extend_from_slice(&((b << 16) | a).to_be_bytes());
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |ty: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut td = ty.to_vec();
        td.extend_from_slice(data);
        out.extend_from_slice(&td);
        out.extend_from_slice(&crc32(&td).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&(w as u32).to_be_bytes());
    ihdr.extend_from_slice(&(h as u32).to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &z);
    chunk(b"IEND", &[]);
    out
}
