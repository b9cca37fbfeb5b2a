//! Linear blend skinning.
use glam::{Mat4, Vec3, Vec3A, Vec4};
use rayon::prelude::*;

/// A mesh bound to skeleton joints: bind-pose positions plus up to four joint
/// influences per vertex. Influences index the skeleton directly (the importer maps
/// glTF skin-joint slots to skeleton joints).
#[derive(Clone, Debug, Default)]
pub struct SkinnedMesh {
    pub positions: Vec<Vec3>,
    pub joints: Vec<[u16; 4]>,
    pub weights: Vec<[f32; 4]>,
}

/// Writes `Σ w_i · skin[j_i] · p` for every vertex into `out`. `skin[j]` is
/// `model[j] * inverse_bind[j]` for skeleton joint `j`.
///
/// # Panics
/// When `out` is shorter than the mesh, or an influence names a joint outside `skin`.
pub fn skin_positions(mesh: &SkinnedMesh, skin: &[Mat4], out: &mut [Vec3]) {
    skin_positions_of(mesh, &mesh.positions, skin, out);
}

/// [`skin_positions`] of other bind-space positions with the mesh's influences (its
/// morphed positions).
///
/// # Panics
/// When `out` or `bind` is shorter than the mesh, or an influence names a joint outside
/// `skin`.
pub fn skin_positions_of(mesh: &SkinnedMesh, bind: &[Vec3], skin: &[Mat4], out: &mut [Vec3]) {
    skin_all(mesh, bind, skin, out, Vec4::truncate);
}

/// Vertex `v` of [`skin_positions`] alone (partial re-skinning uses the same arithmetic,
/// so its vertices are bit-identical).
#[inline]
pub fn skin_vertex(mesh: &SkinnedMesh, skin: &[Mat4], v: usize) -> Vec3 {
    skin_vertex_of(mesh, mesh.positions[v], skin, v)
}

/// Bind-space point `p` skinned with vertex `v`'s influences.
#[inline]
pub fn skin_vertex_of(mesh: &SkinnedMesh, p: Vec3, skin: &[Mat4], v: usize) -> Vec3 {
    blend(mesh, p, skin, v).truncate()
}

/// [`skin_vertex_of`] in a 16-byte lane (the same bits in x, y, z): what a triangle is
/// made of without a conversion.
#[inline]
pub fn skin_vertex_a_of(mesh: &SkinnedMesh, p: Vec3, skin: &[Mat4], v: usize) -> Vec3A {
    Vec3A::from_vec4(blend(mesh, p, skin, v))
}

/// [`skin_positions_of`] into 16-byte lanes ([`skin_vertex_a_of`] for every vertex).
///
/// # Panics
/// As [`skin_positions_of`].
pub fn skin_positions_a_of(mesh: &SkinnedMesh, bind: &[Vec3], skin: &[Mat4], out: &mut [Vec3A]) {
    skin_all(mesh, bind, skin, out, Vec3A::from_vec4);
}

/// Every vertex blended, in parallel chunks, and stored through `lane`.
fn skin_all<T: Send>(
    mesh: &SkinnedMesh,
    bind: &[Vec3],
    skin: &[Mat4],
    out: &mut [T],
    lane: fn(Vec4) -> T,
) {
    assert!(out.len() >= mesh.positions.len() && bind.len() >= mesh.positions.len());
    const CHUNK: usize = 2048;
    out[..mesh.positions.len()]
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            for (i, o) in chunk.iter_mut().enumerate() {
                let v = c * CHUNK + i;
                *o = lane(blend(mesh, bind[v], skin, v));
            }
        });
}

/// `Σ w_k · (skin_k · p)` over vertex `v`'s influences, in four lanes (w unused).
#[inline]
fn blend(mesh: &SkinnedMesh, p: Vec3, skin: &[Mat4], v: usize) -> Vec4 {
    let js = mesh.joints[v];
    let ws = mesh.weights[v];
    // Σ w_k · (skin_k · p) with `Mat4::transform_point3`'s operations in its order, kept
    // in four lanes instead of narrowed to three per influence: each lane is the same
    // IEEE f32 arithmetic (no fused operations), so the bits are those of the scalar sum.
    let (x, y, z) = (Vec4::splat(p.x), Vec4::splat(p.y), Vec4::splat(p.z));
    let mut acc = Vec4::ZERO;
    for k in 0..4 {
        if ws[k] != 0.0 {
            let m = &skin[js[k] as usize];
            let t = m.w_axis + (m.z_axis * z + (m.y_axis * y + m.x_axis * x));
            acc += t * ws[k];
        }
    }
    acc
}
