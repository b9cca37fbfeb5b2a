//! Morph targets: per-vertex displacements a mesh blends by weight before it is
//! skinned (or placed by its joint, when rigid).
//!
//! Enters: a mesh's base positions (bind space, or joint-local for a rigid mesh), its
//! [`MorphTargets`] and the [`MorphWeights`] of a pose (a clip's weight tracks at one
//! time; a node without an entry keeps its mesh's default weights). Leaves: the morphed
//! positions `base + Σ wᵢ·Δᵢ`, or nothing when no weight is active (the base stands).
use glam::Vec3;
use std::sync::Arc;

/// The morph targets of one mesh instance.
#[derive(Clone, Debug)]
pub struct MorphTargets {
    /// The skeleton joint of the node that instances the mesh: weight tracks and
    /// [`MorphWeights`] name it.
    pub node: usize,
    /// Per target, one POSITION displacement per vertex; empty for a target without
    /// POSITION (it moves nothing). Shared by the imported asset and its character.
    pub deltas: Arc<[Vec<Vec3>]>,
    /// The weights when no clip sets them: the node's `weights`, else the mesh's, else 0.
    pub defaults: Vec<f32>,
}

impl MorphTargets {
    pub fn len(&self) -> usize {
        self.deltas.len()
    }

    pub fn is_empty(&self) -> bool {
        self.deltas.is_empty()
    }

    /// The weights `pose` gives this mesh: its node's entry, else the defaults.
    pub fn weights<'a>(&'a self, pose: &'a MorphWeights) -> &'a [f32] {
        pose.get(self.node).unwrap_or(&self.defaults)
    }

    /// `base + Σ wᵢ·Δᵢ` over the targets with a non-zero weight under `pose`, in target
    /// order; `None` when there is none (the positions are `base`, bit for bit).
    pub fn apply(&self, base: &[Vec3], pose: &MorphWeights) -> Option<Vec<Vec3>> {
        let mut active = self
            .weights(pose)
            .iter()
            .zip(self.deltas.iter())
            .filter(|(w, d)| **w != 0.0 && d.len() == base.len())
            .peekable();
        active.peek()?;
        let mut out = base.to_vec();
        for (&w, d) in active {
            for (o, d) in out.iter_mut().zip(d) {
                *o += w * *d;
            }
        }
        Some(out)
    }
}

/// Morph weights of some nodes (by skeleton joint), as a clip holds them at one time.
/// A node without an entry keeps its mesh's default weights, so the empty value (the
/// default, which allocates nothing) leaves every mesh at its defaults.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MorphWeights {
    nodes: Vec<(usize, Vec<f32>)>,
}

static DEFAULT_WEIGHTS: MorphWeights = MorphWeights::new();

impl MorphWeights {
    pub const fn new() -> MorphWeights {
        MorphWeights { nodes: Vec::new() }
    }

    /// The empty weights (every mesh at its defaults), borrowed for any lifetime.
    pub fn defaults() -> &'static MorphWeights {
        &DEFAULT_WEIGHTS
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The weights of node `node`, when set.
    pub fn get(&self, node: usize) -> Option<&[f32]> {
        self.nodes
            .iter()
            .find(|(n, _)| *n == node)
            .map(|(_, w)| &w[..])
    }

    /// The `targets` weights of node `node`, to write (created as zeros, or resized).
    pub fn entry(&mut self, node: usize, targets: usize) -> &mut [f32] {
        let k = match self.nodes.iter().position(|(n, _)| *n == node) {
            Some(k) => k,
            None => {
                self.nodes.push((node, Vec::new()));
                self.nodes.len() - 1
            }
        };
        let w = &mut self.nodes[k].1;
        w.resize(targets, 0.0);
        w
    }

    /// Sets node `node`'s weights.
    pub fn set(&mut self, node: usize, weights: &[f32]) {
        self.entry(node, weights.len()).copy_from_slice(weights);
    }

    /// Every node's weights, in the order they were first set.
    pub fn iter(&self) -> impl Iterator<Item = (usize, &[f32])> {
        self.nodes.iter().map(|(n, w)| (*n, &w[..]))
    }
}
