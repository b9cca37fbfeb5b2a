//! The step plan: per character and unit set, what each unit's joints can move —
//! vertices, triangles (as BVH slots), BVH nodes — bound to the template BVH.
use crate::rig::{UnitDof, WarpUnit};
use crate::scene::{MeshBind, Scene};
use crate::trace::{BitSet, PartId, RefitPlan, RefitScratch, TriangleSet};
use std::sync::Arc;

/// Where a character triangle's corners come from: a mesh's vertices (their indices
/// kept here, so a move reads no mesh), or a prop's triangle.
#[derive(Clone, Copy, Debug)]
pub(super) enum Corners {
    Mesh { mesh: u32, corners: [u32; 3] },
    Prop { prop: u32, tri: u32 },
}

/// What one unit's joints can move.
#[derive(Debug, Default)]
pub(super) struct Footprint {
    /// Partial forward kinematics starts here.
    pub(super) from: usize,
    /// Joints whose model matrix the unit changes.
    pub(super) joints: Vec<usize>,
    /// Per character mesh, the vertices that follow those joints.
    pub(super) vertices: Vec<Vec<u32>>,
    /// Props attached below the unit.
    pub(super) props: Vec<u32>,
    /// Moved triangles: index among the character's triangles (mesh after mesh, then
    /// props) and corners.
    pub(super) inputs: Vec<(u32, Corners)>,
    /// Moved triangles by BVH slot of the bound template, with their corners.
    pub(super) triangles: Vec<(u32, Corners)>,
    /// `triangles` of each character mesh, `(slot, corners)` in slot order: what a
    /// move rewrites, one mesh's vertices at a time.
    pub(super) mesh_triangles: Vec<Vec<(u32, [u32; 3])>>,
    /// `triangles` of props, `(slot, prop, triangle)` in slot order.
    pub(super) prop_triangles: Vec<(u32, u32, u32)>,
    /// The BVH slots of `triangles`.
    pub(super) moved: BitSet,
    /// BVH leaves holding a moved slot.
    pub(super) leaves: Vec<u32>,
    /// Inner nodes above `leaves`, children before parents.
    pub(super) inner: Vec<u32>,
    /// `leaves` and `inner` as a set: the subtrees a ray must search for the moved
    /// triangles.
    pub(super) nodes: BitSet,
    /// Scratch space of [`StepPlan::union_into`] writing into this footprint.
    refit: RefitScratch,
}

impl Footprint {
    /// Makes this footprint equal to `other`, reusing its buffers.
    pub(super) fn copy_from(&mut self, other: &Footprint) {
        self.from = other.from;
        self.joints.clone_from(&other.joints);
        self.vertices.resize_with(other.vertices.len(), Vec::new);
        for (d, s) in self.vertices.iter_mut().zip(&other.vertices) {
            d.clone_from(s);
        }
        self.props.clone_from(&other.props);
        self.inputs.clone_from(&other.inputs);
        self.triangles.clone_from(&other.triangles);
        self.mesh_triangles
            .resize_with(other.mesh_triangles.len(), Vec::new);
        for (d, s) in self.mesh_triangles.iter_mut().zip(&other.mesh_triangles) {
            d.clone_from(s);
        }
        self.prop_triangles.clone_from(&other.prop_triangles);
        self.moved.copy_from(&other.moved);
        self.leaves.clone_from(&other.leaves);
        self.inner.clone_from(&other.inner);
        self.nodes.copy_from(&other.nodes);
    }

    #[inline]
    pub(super) fn moves_slot(&self, slot: u32) -> bool {
        self.moved.contains(slot as usize)
    }

    /// Fills `mesh_triangles` and `prop_triangles` from `triangles`.
    fn group_triangles(&mut self, meshes: usize) {
        self.mesh_triangles.resize_with(meshes, Vec::new);
        self.mesh_triangles.iter_mut().for_each(Vec::clear);
        self.prop_triangles.clear();
        for &(slot, c) in &self.triangles {
            match c {
                Corners::Mesh { mesh, corners } => {
                    self.mesh_triangles[mesh as usize].push((slot, corners))
                }
                Corners::Prop { prop, tri } => self.prop_triangles.push((slot, prop, tri)),
            }
        }
    }
}

/// Per scene character and unit set: each unit's footprint (what its joints move), bound to the BVH
/// topology the step evaluator refits. Built once, re-bound when that BVH is rebuilt.
pub struct StepPlan {
    pub(super) footprints: Vec<Footprint>,
    /// The units, the ones moving most triangles first (units on the same joints stay
    /// side by side): the order their moves are dealt to workers in, so that the last
    /// ones left are the cheapest.
    pub(super) by_cost: Vec<usize>,
    /// Per unit, the first unit on the same joints (itself when none before it is): a
    /// footprint is a function of its joints, so such units share what is derived from it.
    pub(super) same_joints: Vec<usize>,
    /// Held, so that its address cannot be reused by another character.
    pub(super) character: Arc<crate::scene::CharacterModel>,
    pub(super) prop_joints: Vec<usize>,
    /// The scene's part ids of the character's and the props' triangles: the template
    /// and the workers' copies carry them.
    pub(super) parts: (Vec<PartId>, Vec<PartId>),
    pub(super) unit_dofs: Vec<Vec<(usize, bool)>>,
    /// The template topology ([`TriangleSet::topology`]) the slots refer to (0 =
    /// unbound).
    pub(super) bound_to: u64,
    /// The bound template's BVH topology (its nodes' depths order the union's refit).
    topology: Arc<RefitPlan>,
    /// Triangles (BVH slots) of the bound template.
    slots: usize,
}

/// What of a unit's degree of freedom a plan depends on: its joint, and whether it
/// moves it at all.
#[inline]
fn dof_key(d: &UnitDof) -> (usize, bool) {
    (d.joint, d.weight != 0.0)
}

fn unit_key(units: &[WarpUnit]) -> Vec<Vec<(usize, bool)>> {
    units
        .iter()
        .map(|u| u.dofs.iter().map(dof_key).collect())
        .collect()
}

impl StepPlan {
    /// Finds what each unit moves on `scene`'s character (unbound: call
    /// `StepPlan::bind` before use).
    pub fn new(scene: &Scene, units: &[WarpUnit]) -> StepPlan {
        let character = &scene.character;
        let skel = &character.skeleton;
        let footprints: Vec<Footprint> = units
            .iter()
            .map(|unit| {
                let mut moved_joint = vec![false; skel.len()];
                for d in unit.dofs.iter().filter(|d| d.weight != 0.0) {
                    for (j, m) in moved_joint.iter_mut().enumerate() {
                        if j == d.joint || skel.is_descendant(j, d.joint) {
                            *m = true;
                        }
                    }
                }
                let joints: Vec<usize> = (0..skel.len()).filter(|&j| moved_joint[j]).collect();
                let mut fp = Footprint {
                    from: unit.first_joint().min(skel.len()),
                    ..Footprint::default()
                };
                if joints.is_empty() {
                    fp.vertices = vec![Vec::new(); character.meshes.len()];
                    return fp;
                }
                let mut input = 0u32;
                for (mi, mesh) in character.meshes.iter().enumerate() {
                    let moved_vertex: Vec<bool> = match &mesh.bind {
                        MeshBind::Skinned(s) => s
                            .joints
                            .iter()
                            .zip(&s.weights)
                            .map(|(js, ws)| {
                                (0..4).any(|k| ws[k] != 0.0 && moved_joint[js[k] as usize])
                            })
                            .collect(),
                        MeshBind::Rigid { joint, positions } => {
                            vec![moved_joint[*joint]; positions.len()]
                        }
                    };
                    fp.vertices.push(
                        (0..moved_vertex.len() as u32)
                            .filter(|&v| moved_vertex[v as usize])
                            .collect(),
                    );
                    for (t, tri) in mesh.triangles.iter().enumerate() {
                        if tri.iter().any(|&v| moved_vertex[v as usize]) {
                            fp.inputs.push((
                                input + t as u32,
                                Corners::Mesh {
                                    mesh: mi as u32,
                                    corners: *tri,
                                },
                            ));
                        }
                    }
                    input += mesh.triangles.len() as u32;
                }
                for (pi, prop) in scene.props.iter().enumerate() {
                    let n = prop.model.triangles.len() as u32;
                    if moved_joint[prop.joint] {
                        fp.props.push(pi as u32);
                        for t in 0..n {
                            fp.inputs.push((
                                input + t,
                                Corners::Prop {
                                    prop: pi as u32,
                                    tri: t,
                                },
                            ));
                        }
                    }
                    input += n;
                }
                fp.joints = joints;
                fp
            })
            .collect();
        let same_joints = (0..footprints.len())
            .map(|k| {
                (0..k)
                    .find(|&e| footprints[e].joints == footprints[k].joints)
                    .unwrap_or(k)
            })
            .collect();
        StepPlan {
            by_cost: (0..footprints.len()).collect(),
            same_joints,
            footprints,
            character: scene.character.clone(),
            prop_joints: scene.props.iter().map(|p| p.joint).collect(),
            parts: {
                let (t, p) = scene.character_parts();
                (t.to_vec(), p.to_vec())
            },
            unit_dofs: unit_key(units),
            bound_to: 0,
            topology: Arc::default(),
            slots: 0,
        }
    }

    /// Maps every footprint onto the slots and nodes of `template`'s BVH (its slot map
    /// and its topology's leaves, parents and depths, computed once per build).
    pub(super) fn bind(&mut self, template: &TriangleSet) {
        let n_slots = template.order.len();
        // Every build fills the slot map, and refits keep it.
        let slot_of: &[u32] = &template.slot_of;
        debug_assert_eq!(slot_of.len(), n_slots);
        let topology = template.topology_plan();
        let (leaf_of, nodes) = (topology.leaf_of_slot(), topology.parent().len());
        let mut scratch = RefitScratch::default();
        for fp in &mut self.footprints {
            fp.triangles.clear();
            fp.triangles.extend(
                fp.inputs
                    .iter()
                    .filter(|(i, _)| (*i as usize) < n_slots)
                    .map(|&(i, c)| (slot_of[i as usize], c)),
            );
            // Slot order: rewriting and restoring triangles then walks memory forward.
            fp.triangles.sort_unstable_by_key(|&(slot, _)| slot);
            fp.group_triangles(self.character.meshes.len());
            fp.moved.reset(n_slots);
            fp.nodes.reset(nodes);
            fp.leaves.clear();
            for &(slot, _) in &fp.triangles {
                fp.moved.insert(slot);
                if let Some(&leaf) = leaf_of.get(slot as usize) {
                    if !fp.nodes.contains(leaf as usize) {
                        fp.nodes.insert(leaf);
                        fp.leaves.push(leaf);
                    }
                }
            }
            fp.inner.clear();
            fp.inner
                .extend_from_slice(topology.inner_above(fp.leaves.iter().copied(), &mut scratch));
            for &i in &fp.inner {
                fp.nodes.insert(i);
            }
        }
        self.by_cost.clear();
        self.by_cost.extend(0..self.footprints.len());
        let fps = &self.footprints;
        self.by_cost
            .sort_by_key(|&k| std::cmp::Reverse(fps[k].triangles.len()));
        self.bound_to = template.topology;
        self.slots = n_slots;
        self.topology = topology;
    }

    /// Writes into `out` what the units `ks` move together: the union of their
    /// footprints (bound: call after [`StepPlan::bind`]). `out` is reused buffer by
    /// buffer, so a warm one allocates nothing.
    pub(super) fn union_into(&self, ks: &[usize], out: &mut Footprint) {
        // A footprint is a function of its joints: when one unit's joints contain every
        // other's (a limb chain's units do), the union is that unit's footprint.
        let subset = |a: &[usize], b: &[usize]| {
            let mut j = 0;
            a.iter().all(|x| {
                while j < b.len() && b[j] < *x {
                    j += 1;
                }
                j < b.len() && b[j] == *x
            })
        };
        let widest = ks.iter().copied().find(|&w| {
            let wide = &self.footprints[w].joints;
            ks.iter()
                .all(|&k| k == w || subset(&self.footprints[k].joints, wide))
        });
        if let Some(w) = widest {
            out.copy_from(&self.footprints[w]);
            out.from = ks
                .iter()
                .map(|&k| self.footprints[k].from)
                .min()
                .unwrap_or(out.from);
            return;
        }
        let meshes = self.character.meshes.len();
        out.from = usize::MAX;
        out.joints.clear();
        out.vertices.resize_with(meshes, Vec::new);
        out.vertices.iter_mut().for_each(Vec::clear);
        out.props.clear();
        out.inputs.clear();
        out.triangles.clear();
        out.leaves.clear();
        out.inner.clear();
        out.moved.reset(self.slots);
        out.nodes.reset(self.topology.parent().len());
        for &k in ks {
            let fp = &self.footprints[k];
            out.from = out.from.min(fp.from);
            out.joints.extend_from_slice(&fp.joints);
            for (dst, src) in out.vertices.iter_mut().zip(&fp.vertices) {
                dst.extend_from_slice(src);
            }
            out.props.extend_from_slice(&fp.props);
            out.moved.union_with(&fp.moved);
            out.leaves.extend_from_slice(&fp.leaves);
            out.nodes.union_with(&fp.nodes);
        }
        let sort_dedup = |v: &mut Vec<u32>| {
            v.sort_unstable();
            v.dedup();
        };
        out.joints.sort_unstable();
        out.joints.dedup();
        out.vertices.iter_mut().for_each(sort_dedup);
        sort_dedup(&mut out.props);
        sort_dedup(&mut out.leaves);
        let inner = self
            .topology
            .inner_above(out.leaves.iter().copied(), &mut out.refit);
        out.inner.extend_from_slice(inner);
        // The moved slots in slot order, with their corners: merged from the units'
        // lists (each sorted by slot), duplicates dropped.
        for &k in ks {
            out.triangles
                .extend_from_slice(&self.footprints[k].triangles);
        }
        out.triangles.sort_unstable_by_key(|&(slot, _)| slot);
        out.triangles.dedup_by_key(|&mut (slot, _)| slot);
        out.group_triangles(meshes);
        if out.from == usize::MAX {
            out.from = self.character.skeleton.len();
        }
    }

    /// Whether this plan was built for `scene`'s character, props and part ids and for
    /// `units`.
    pub fn fits(&self, scene: &Scene, units: &[WarpUnit]) -> bool {
        let (t, p) = scene.character_parts();
        Arc::ptr_eq(&self.character, &scene.character)
            && self.parts.0 == t
            && self.parts.1 == p
            && self.prop_joints.len() == scene.props.len()
            && self
                .prop_joints
                .iter()
                .zip(&scene.props)
                .all(|(&j, p)| j == p.joint)
            && self.unit_dofs.len() == units.len()
            && self.unit_dofs.iter().zip(units).all(|(key, unit)| {
                key.len() == unit.dofs.len()
                    && key.iter().zip(&unit.dofs).all(|(&k, d)| k == dof_key(d))
            })
    }
}
