//! The warped animation of a `WarpClipResponse.gltf`, as explicit poses.
//!
//! In: the GLB bytes WarpClip returns (one node per joint, one animation with LINEAR
//! samplers all keyed at the same times). Out: per key, a `pb::JointPose` with every
//! joint's local rotation and the root joint's translation, ready for Render or
//! EstimateFeatures (so a client can show or re-measure the warped motion frame by
//! frame without re-importing it as a clip asset).
use crate::error::{ClientError, Result};
use crate::pb;

/// A warped animation read from a GLB.
#[derive(Clone, Debug)]
pub struct WarpedAnimation {
    /// The animation's name (`<clip>_warped`).
    pub name: String,
    /// Key times, seconds.
    pub times: Vec<f32>,
    /// Joint name and its local rotation (x, y, z, w) per key.
    rotations: Vec<(String, Vec<[f32; 4]>)>,
    /// The local translation per key of the top-most joint whose translation is
    /// animated (away from its rest value), sent as `JointPose.root_translation`.
    root_translation: Option<Vec<[f32; 3]>>,
    /// Further joints with animated translations: a `JointPose` carries one root
    /// translation only, so poses built here keep their rest translation.
    pub unsupported_translations: Vec<String>,
}

fn bad(m: impl std::fmt::Display) -> ClientError {
    ClientError::Input(format!("warped GLB: {m}"))
}

impl WarpedAnimation {
    /// Reads the first animation of `glb`.
    pub fn from_glb(glb: &[u8]) -> Result<WarpedAnimation> {
        let g = gltf::Gltf::from_slice(glb).map_err(bad)?;
        let blob = g.blob.as_deref();
        let doc = &g.document;
        let anim = doc.animations().next().ok_or_else(|| bad("no animation"))?;
        let mut times: Option<Vec<f32>> = None;
        let mut rotations = Vec::new();
        // (node index, name, keys) of translation channels that leave the rest value.
        let mut moving: Vec<(usize, String, Vec<[f32; 3]>)> = Vec::new();
        for ch in anim.channels() {
            let node = ch.target().node();
            let name = node
                .name()
                .map(str::to_string)
                .unwrap_or_else(|| format!("node_{}", node.index()));
            let reader = ch.reader(|b| match b.source() {
                gltf::buffer::Source::Bin => blob,
                gltf::buffer::Source::Uri(_) => None,
            });
            let input: Vec<f32> = reader
                .read_inputs()
                .ok_or_else(|| bad(format!("channel of {name}: no key times")))?
                .collect();
            match &times {
                None => times = Some(input),
                Some(t) if *t != input => {
                    return Err(bad(format!(
                        "channel of {name} is keyed at other times than the first channel"
                    )))
                }
                Some(_) => {}
            }
            use gltf::animation::util::ReadOutputs;
            match reader.read_outputs() {
                Some(ReadOutputs::Rotations(r)) => {
                    rotations.push((name, r.into_f32().collect::<Vec<[f32; 4]>>()))
                }
                Some(ReadOutputs::Translations(t)) => {
                    let keys: Vec<[f32; 3]> = t.collect();
                    let rest = node.transform().decomposed().0;
                    let moves = keys
                        .iter()
                        .any(|k| k.iter().zip(&rest).any(|(a, b)| (a - b).abs() > 1e-6));
                    if moves {
                        moving.push((node.index(), name, keys));
                    }
                }
                Some(_) => {}
                None => return Err(bad(format!("channel of {name}: no outputs"))),
            }
        }
        let times = times.ok_or_else(|| bad("the animation has no channels"))?;
        let n = times.len();
        // The top-most moving joint carries the root translation (a root-motion `hips`
        // under a static `character` node); any other moving one cannot be expressed.
        let mut parent = vec![None; doc.nodes().len()];
        for node in doc.nodes() {
            for c in node.children() {
                parent[c.index()] = Some(node.index());
            }
        }
        let depth = |mut i: usize| {
            let mut d = 0;
            while let Some(p) = parent[i] {
                i = p;
                d += 1;
            }
            d
        };
        moving.sort_by_key(|(i, ..)| depth(*i));
        let mut moving = moving.into_iter();
        let root_translation = moving.next().map(|(_, _, keys)| keys);
        let unsupported: Vec<String> = moving.map(|(_, name, _)| name).collect();
        if rotations.iter().any(|(_, r)| r.len() != n)
            || root_translation.as_ref().is_some_and(|t| t.len() != n)
        {
            return Err(bad("a channel's output count differs from its key count"));
        }
        Ok(WarpedAnimation {
            name: anim.name().unwrap_or("").to_string(),
            times,
            rotations,
            root_translation,
            unsupported_translations: unsupported,
        })
    }

    /// Number of keys.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are no keys.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Joints with a rotation channel.
    pub fn joints(&self) -> impl Iterator<Item = &str> {
        self.rotations.iter().map(|(n, _)| n.as_str())
    }

    /// The key nearest to `time_s`.
    pub fn nearest_key(&self, time_s: f32) -> usize {
        (0..self.len())
            .min_by(|&a, &b| {
                (self.times[a] - time_s)
                    .abs()
                    .total_cmp(&(self.times[b] - time_s).abs())
            })
            .unwrap_or(0)
    }

    /// Every joint's local rotation (and the root translation) at key `key`.
    pub fn joint_pose(&self, key: usize) -> pb::JointPose {
        pb::JointPose {
            rotations: self
                .rotations
                .iter()
                .map(|(joint, r)| {
                    let q = r[key];
                    pb::JointRotation {
                        joint: joint.clone(),
                        rotation: Some(pb::Quat {
                            x: q[0],
                            y: q[1],
                            z: q[2],
                            w: q[3],
                        }),
                    }
                })
                .collect(),
            root_translation: self
                .root_translation
                .as_ref()
                .map(|t| crate::builders::vec3(t[key])),
        }
    }

    /// [`WarpedAnimation::joint_pose`] as a `Pose`.
    pub fn pose(&self, key: usize) -> pb::Pose {
        pb::Pose {
            source: Some(pb::pose::Source::Joints(self.joint_pose(key))),
        }
    }
}
