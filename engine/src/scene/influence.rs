//! Which vertices each joint moves, and which triangles each vertex is in, for one
//! skinned mesh: built once with the character, read by a partial re-pose so that its
//! cost follows the joints that moved rather than the size of the mesh.
//!
//! Enters: a skinned mesh's joints, weights and triangles. Leaves: a [`MeshInfluence`]
//! (two compressed lists).

/// A skinned mesh's joint → vertex and vertex → triangle lists.
///
/// Vertex `v` is listed under joint `j` once when one of its influences names `j` with a
/// weight other than 0 (the test a re-pose applies vertex by vertex); triangle `t` is
/// listed under each of its distinct vertices.
#[derive(Clone, Debug, Default)]
pub struct MeshInfluence {
    joint_start: Vec<u32>,
    joint_vertices: Vec<u32>,
    vertex_start: Vec<u32>,
    vertex_triangles: Vec<u32>,
}

/// `offsets[k]..offsets[k + 1]` of `items` holds key `k`'s entries, in push order.
fn compressed(keys: usize, pairs: &[(u32, u32)]) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; keys + 1];
    for &(k, _) in pairs {
        start[k as usize + 1] += 1;
    }
    for k in 0..keys {
        start[k + 1] += start[k];
    }
    let mut next = start.clone();
    let mut items = vec![0u32; pairs.len()];
    for &(k, item) in pairs {
        items[next[k as usize] as usize] = item;
        next[k as usize] += 1;
    }
    (start, items)
}

impl MeshInfluence {
    /// The lists of a mesh with these influences and triangles. A triangle corner
    /// outside the mesh is left out (validation rejects such meshes before posing).
    pub fn new(joints: &[[u16; 4]], weights: &[[f32; 4]], triangles: &[[u32; 3]]) -> Self {
        let vertex_count = joints.len().min(weights.len());
        let mut by_joint = Vec::with_capacity(vertex_count * 2);
        let mut joint_count = 0usize;
        for (v, (js, ws)) in joints.iter().zip(weights).enumerate() {
            for i in 0..4 {
                let repeated = (0..i).any(|k| ws[k] != 0.0 && js[k] == js[i]);
                if ws[i] != 0.0 && !repeated {
                    by_joint.push((js[i] as u32, v as u32));
                    joint_count = joint_count.max(js[i] as usize + 1);
                }
            }
        }
        let mut by_vertex = Vec::with_capacity(triangles.len() * 3);
        for (t, tri) in triangles.iter().enumerate() {
            for (c, &v) in tri.iter().enumerate() {
                if (v as usize) < vertex_count && !tri[..c].contains(&v) {
                    by_vertex.push((v, t as u32));
                }
            }
        }
        let (joint_start, joint_vertices) = compressed(joint_count, &by_joint);
        let (vertex_start, vertex_triangles) = compressed(vertex_count, &by_vertex);
        MeshInfluence {
            joint_start,
            joint_vertices,
            vertex_start,
            vertex_triangles,
        }
    }

    /// Whether these lists were built for a mesh of this many vertices (a mesh changed
    /// after the character was built is re-posed vertex by vertex instead).
    pub fn fits(&self, vertex_count: usize) -> bool {
        !self.vertex_start.is_empty() && self.vertex_start.len() == vertex_count + 1
    }

    /// The vertices joint `j` moves (none for a joint no influence names).
    #[inline]
    pub fn vertices_of(&self, j: usize) -> &[u32] {
        match (self.joint_start.get(j), self.joint_start.get(j + 1)) {
            (Some(&a), Some(&b)) => &self.joint_vertices[a as usize..b as usize],
            _ => &[],
        }
    }

    /// The triangles vertex `v` is a corner of.
    #[inline]
    pub fn triangles_of(&self, v: usize) -> &[u32] {
        match (self.vertex_start.get(v), self.vertex_start.get(v + 1)) {
            (Some(&a), Some(&b)) => &self.vertex_triangles[a as usize..b as usize],
            _ => &[],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_follow_nonzero_weights_and_distinct_corners() {
        // Vertex 0: joints 2 and 0; vertex 1: joint 2 listed twice (once kept) and a
        // zero weight on 1; vertex 2: joint 1.
        let joints = [[2, 0, 0, 0], [2, 2, 1, 0], [1, 0, 0, 0]];
        let weights = [
            [0.5, 0.5, 0.0, 0.0],
            [0.5, 0.5, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
        ];
        let triangles = [[0, 1, 2], [1, 1, 2], [0, 2, 9]];
        let m = MeshInfluence::new(&joints, &weights, &triangles);
        assert_eq!(m.vertices_of(0), &[0]);
        assert_eq!(m.vertices_of(1), &[2]);
        assert_eq!(m.vertices_of(2), &[0, 1]);
        assert_eq!(m.vertices_of(3), &[] as &[u32]);
        assert_eq!(m.triangles_of(0), &[0, 2]);
        assert_eq!(m.triangles_of(1), &[0, 1]);
        assert_eq!(m.triangles_of(2), &[0, 1, 2]);
        assert_eq!(m.triangles_of(3), &[] as &[u32]);
        assert!(m.fits(3));
        assert!(!m.fits(4));
        assert!(!MeshInfluence::default().fits(0));
    }
}
