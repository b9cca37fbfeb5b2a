//! Triangle-mesh primitive builders (surfaces of revolution, ellipsoids,
//! capsules, boxes, quads). All output is plain `Vec3`/`u32` data.

use glam::Vec3;
use std::f32::consts::PI;

/// An indexed triangle mesh with per-vertex normals.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub indices: Vec<u32>,
}

impl Mesh {
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Appends `other`, re-basing its indices.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.indices.extend(other.indices.iter().map(|i| i + base));
    }

    /// Area-weighted smooth vertex normals from the triangles.
    fn compute_normals(&mut self) {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for t in self.indices.chunks_exact(3) {
            let (a, b, c) = (t[0] as usize, t[1] as usize, t[2] as usize);
            let fnorm = (self.positions[b] - self.positions[a])
                .cross(self.positions[c] - self.positions[a]);
            n[a] += fnorm;
            n[b] += fnorm;
            n[c] += fnorm;
        }
        self.normals = n.into_iter().map(|v| v.normalize_or(Vec3::Y)).collect();
    }

    pub fn min_max(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for p in &self.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        (lo, hi)
    }
}

/// One profile station of a surface of revolution: axial coordinate `s`,
/// radius `ru` along the `u` axis and `rv` along `v = axis × u`.
/// A station with both radii zero is a pole (one vertex).
#[derive(Clone, Copy, Debug)]
pub struct Station {
    pub s: f32,
    pub ru: f32,
    pub rv: f32,
}

pub const fn st(s: f32, ru: f32, rv: f32) -> Station {
    Station { s, ru, rv }
}

/// Surface of revolution (elliptic cross-sections) around `axis` through
/// `origin`. Stations must have increasing `s`. Outward-facing (CCW) triangles.
pub fn lathe(origin: Vec3, axis: Vec3, u: Vec3, profile: &[Station], segments: usize) -> Mesh {
    let axis = axis.normalize();
    let u = (u - axis * axis.dot(u)).normalize();
    let v = axis.cross(u);
    let mut m = Mesh::default();
    // ring_start[i] = first vertex index of station i; pole stations have one vertex.
    let mut rings: Vec<(u32, bool)> = Vec::with_capacity(profile.len());
    for stn in profile {
        let c = origin + axis * stn.s;
        let start = m.positions.len() as u32;
        let pole = stn.ru == 0.0 && stn.rv == 0.0;
        if pole {
            m.positions.push(c);
        } else {
            for k in 0..segments {
                let phi = 2.0 * PI * k as f32 / segments as f32;
                m.positions
                    .push(c + u * (stn.ru * phi.cos()) + v * (stn.rv * phi.sin()));
            }
        }
        rings.push((start, pole));
    }
    let n = segments as u32;
    for w in rings.windows(2) {
        let (a0, apole) = w[0];
        let (b0, bpole) = w[1];
        for k in 0..n {
            let k1 = (k + 1) % n;
            match (apole, bpole) {
                (true, true) => {}
                (true, false) => m.indices.extend([a0, b0 + k1, b0 + k]),
                (false, true) => m.indices.extend([a0 + k, a0 + k1, b0]),
                (false, false) => {
                    m.indices
                        .extend([a0 + k, a0 + k1, b0 + k1, a0 + k, b0 + k1, b0 + k])
                }
            }
        }
    }
    m.compute_normals();
    m
}

/// Piecewise-cubic (Hermite, finite-difference tangents, flat at the ends)
/// resampling of key stations into `body` intervals, plus elliptic end caps of
/// depth `cap0` / `cap1` with `cap_rings` rings each (0 depth: open end).
pub fn smooth_profile(
    keys: &[Station],
    body: usize,
    cap0: f32,
    cap1: f32,
    cap_rings: usize,
) -> Vec<Station> {
    assert!(keys.len() >= 2);
    let interp = |s: f32| -> Station {
        let last = keys.len() - 1;
        let mut i = 0;
        while i < last - 1 && s > keys[i + 1].s {
            i += 1;
        }
        let (k0, k1) = (keys[i], keys[i + 1]);
        let tan = |j: usize, sel: fn(&Station) -> f32| -> f32 {
            if j == 0 || j == last {
                0.0
            } else {
                (sel(&keys[j + 1]) - sel(&keys[j - 1])) / (keys[j + 1].s - keys[j - 1].s)
            }
        };
        let h = k1.s - k0.s;
        let t = ((s - k0.s) / h).clamp(0.0, 1.0);
        let (t2, t3) = (t * t, t * t * t);
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = t3 - 2.0 * t2 + t;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = t3 - t2;
        let f = |sel: fn(&Station) -> f32| {
            h00 * sel(&k0) + h10 * h * tan(i, sel) + h01 * sel(&k1) + h11 * h * tan(i + 1, sel)
        };
        Station {
            s,
            ru: f(|k| k.ru),
            rv: f(|k| k.rv),
        }
    };
    let (s0, s1) = (keys[0].s, keys[keys.len() - 1].s);
    let mut out = Vec::new();
    if cap0 > 0.0 {
        let k = keys[0];
        for j in 0..cap_rings {
            let th = 0.5 * PI * j as f32 / cap_rings as f32;
            out.push(Station {
                s: s0 - cap0 * th.cos(),
                ru: k.ru * th.sin(),
                rv: k.rv * th.sin(),
            });
        }
    }
    for j in 0..=body {
        out.push(interp(s0 + (s1 - s0) * j as f32 / body as f32));
    }
    if cap1 > 0.0 {
        let k = keys[keys.len() - 1];
        for j in 1..=cap_rings {
            let th = 0.5 * PI * j as f32 / cap_rings as f32;
            out.push(Station {
                s: s1 + cap1 * th.sin(),
                ru: k.ru * th.cos(),
                rv: k.rv * th.cos(),
            });
        }
        // the last station (th = pi/2) has zero radii: a pole
        let l = out.len() - 1;
        out[l].ru = 0.0;
        out[l].rv = 0.0;
    }
    out
}

/// Ellipsoid with semi-axes `r` (along x, y, z of the frame `u`×`up`), `rings`
/// latitude bands and `segments` longitudes; `up` is the polar axis.
pub fn ellipsoid(
    center: Vec3,
    up: Vec3,
    u: Vec3,
    r_up: f32,
    r_u: f32,
    r_v: f32,
    segments: usize,
    rings: usize,
) -> Mesh {
    let prof: Vec<Station> = (0..=rings)
        .map(|j| {
            let th = PI * j as f32 / rings as f32;
            let (ru, rv) = if j == 0 || j == rings {
                (0.0, 0.0)
            } else {
                (r_u * th.sin(), r_v * th.sin())
            };
            Station {
                s: -r_up * th.cos(),
                ru,
                rv,
            }
        })
        .collect();
    lathe(center, up, u, &prof, segments)
}

/// Axis-aligned-in-frame box: centre, half extents along the frame axes
/// (x = `ax`, y = `ay`, z = ax × ay), flat normals, 12 triangles.
pub fn cuboid_frame(center: Vec3, half: Vec3, ax: Vec3, ay: Vec3) -> Mesh {
    let ax = ax.normalize();
    let ay = (ay - ax * ax.dot(ay)).normalize();
    let az = ax.cross(ay);
    let axes = [ax * half.x, ay * half.y, az * half.z];
    let mut m = Mesh::default();
    // faces: (normal axis index, sign)
    for (i, sign) in [
        (0usize, 1.0f32),
        (0, -1.0),
        (1, 1.0),
        (1, -1.0),
        (2, 1.0),
        (2, -1.0),
    ] {
        let n = axes[i] * sign;
        let a = axes[(i + 1) % 3] * sign;
        let b = axes[(i + 2) % 3];
        let base = m.positions.len() as u32;
        // a × b points along n (for sign=+1: e_{i+1} × e_{i+2} = e_i; sign=-1 flips a)
        for (x, y) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            m.positions.push(center + n + a * x + b * y);
            m.normals.push(n.normalize());
        }
        m.indices
            .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }
    m
}

/// World-axis-aligned box from min/max corners.
pub fn aabb(lo: Vec3, hi: Vec3) -> Mesh {
    cuboid_frame((lo + hi) * 0.5, (hi - lo) * 0.5, Vec3::X, Vec3::Y)
}

/// A rectangle (two triangles) with corner `o` and edges `a`, `b`; normal a × b.
pub fn quad(o: Vec3, a: Vec3, b: Vec3) -> Mesh {
    let n = a.cross(b).normalize();
    Mesh {
        positions: vec![o, o + a, o + a + b, o + b],
        normals: vec![n; 4],
        indices: vec![0, 1, 2, 0, 2, 3],
    }
}

/// A round capsule-ish tube between `a` and `b` with radii `ra`, `rb`.
pub fn tube(a: Vec3, b: Vec3, ra: f32, rb: f32, segments: usize) -> Mesh {
    let axis = b - a;
    let len = axis.length();
    let dir = axis / len;
    let u = if dir.y.abs() < 0.9 { Vec3::Y } else { Vec3::Z };
    let keys = [st(0.0, ra, ra), st(len, rb, rb)];
    let prof = smooth_profile(&keys, 2, ra, rb, 3);
    lathe(a, dir, u, &prof, segments)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_normals_point_outward() {
        let m = ellipsoid(
            Vec3::new(1.0, 2.0, 3.0),
            Vec3::Y,
            Vec3::Z,
            0.3,
            0.2,
            0.1,
            16,
            12,
        );
        for t in m.indices.chunks_exact(3) {
            let p = [
                m.positions[t[0] as usize],
                m.positions[t[1] as usize],
                m.positions[t[2] as usize],
            ];
            let fnorm = (p[1] - p[0]).cross(p[2] - p[0]);
            let c = (p[0] + p[1] + p[2]) / 3.0 - Vec3::new(1.0, 2.0, 3.0);
            assert!(fnorm.dot(c) > 0.0);
        }
    }

    #[test]
    fn box_normals_point_outward() {
        let m = aabb(Vec3::ZERO, Vec3::new(1.0, 2.0, 3.0));
        for t in m.indices.chunks_exact(3) {
            let p = [
                m.positions[t[0] as usize],
                m.positions[t[1] as usize],
                m.positions[t[2] as usize],
            ];
            let fnorm = (p[1] - p[0]).cross(p[2] - p[0]);
            let c = (p[0] + p[1] + p[2]) / 3.0 - Vec3::new(0.5, 1.0, 1.5);
            assert!(fnorm.dot(c) > 0.0);
            assert!(fnorm.normalize().dot(m.normals[t[0] as usize]) > 0.999);
        }
    }
}
