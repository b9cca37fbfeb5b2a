//! Animation clips: keyframed tracks on skeleton joints, sampled into local poses and
//! morph weights.
use super::{MorphWeights, Pose, Transform};
use glam::{Quat, Vec3};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    Linear,
    Step,
}

#[derive(Clone, Debug)]
pub enum TrackValues {
    Translation(Vec<Vec3>),
    Rotation(Vec<Quat>),
    Scale(Vec<Vec3>),
    /// The morph weights of the mesh the joint's node instances: key after key, each
    /// key as many weights as the mesh has targets (`len / times.len()`).
    Weights(Vec<f32>),
}

impl TrackValues {
    /// Values per key: 1, or a weights track's target count.
    pub fn per_key(&self, keys: usize) -> usize {
        match self {
            TrackValues::Weights(w) if keys > 0 => w.len() / keys,
            _ => 1,
        }
    }
}

/// One animated property of one joint. `times` are strictly increasing seconds.
#[derive(Clone, Debug)]
pub struct Track {
    pub joint: usize,
    pub times: Vec<f32>,
    pub values: TrackValues,
    pub interpolation: Interpolation,
}

#[derive(Clone, Debug)]
pub struct Clip {
    pub name: String,
    pub duration: f32,
    pub tracks: Vec<Track>,
}

/// Highest key rate a clip is resampled at, Hz.
pub const MAX_KEY_RATE_HZ: f64 = 240.0;

impl Clip {
    /// The clip's key rate: (keys − 1) / duration of its densest track, at most
    /// [`MAX_KEY_RATE_HZ`]; 30 Hz when no track has two keys or the clip has no
    /// duration. Retargeting keeps it, and it is WarpClip's default output rate.
    pub fn key_rate_hz(&self) -> f64 {
        let keys = self.tracks.iter().map(|t| t.times.len()).max().unwrap_or(0);
        if self.duration > 0.0 && keys > 1 {
            ((keys - 1) as f64 / self.duration as f64).min(MAX_KEY_RATE_HZ)
        } else {
            30.0
        }
    }

    /// Maps a request time to clip time: wrapped into `[0, duration)` when looping,
    /// else clamped to `[0, duration]`.
    pub fn clip_time(&self, t: f32, looping: bool) -> f32 {
        if self.duration <= 0.0 {
            0.0
        } else if looping {
            t.rem_euclid(self.duration)
        } else {
            t.clamp(0.0, self.duration)
        }
    }

    /// Overwrites the animated channels of `locals` with their values at clip time `t`;
    /// channels the clip does not animate keep what `locals` held. Weight tracks are
    /// [`Clip::sample_weights`]'s.
    pub fn sample(&self, t: f32, locals: &mut [Transform]) {
        for track in &self.tracks {
            let (i0, i1, a) = bracket(&track.times, t, track.interpolation);
            let l = &mut locals[track.joint];
            match &track.values {
                TrackValues::Translation(v) => l.translation = v[i0].lerp(v[i1], a),
                TrackValues::Scale(v) => l.scale = v[i0].lerp(v[i1], a),
                TrackValues::Rotation(v) => l.rotation = v[i0].slerp(v[i1], a).normalize(),
                TrackValues::Weights(_) => {}
            }
        }
    }

    /// Sets the weights of every node the clip's weight tracks animate to their values
    /// at clip time `t`; other nodes keep what `weights` held.
    pub fn sample_weights(&self, t: f32, weights: &mut MorphWeights) {
        for track in &self.tracks {
            let TrackValues::Weights(v) = &track.values else {
                continue;
            };
            let n = track.values.per_key(track.times.len());
            let (i0, i1, a) = bracket(&track.times, t, track.interpolation);
            let (k0, k1) = (&v[i0 * n..(i0 + 1) * n], &v[i1 * n..(i1 + 1) * n]);
            for ((w, &x0), &x1) in weights.entry(track.joint, n).iter_mut().zip(k0).zip(k1) {
                *w = x0 + (x1 - x0) * a;
            }
        }
    }

    /// [`Clip::sample`] into `pose.locals` and [`Clip::sample_weights`] into
    /// `pose.morph`.
    pub fn sample_pose(&self, t: f32, pose: &mut Pose) {
        self.sample(t, &mut pose.locals);
        self.sample_weights(t, &mut pose.morph);
    }
}

/// Keys around `t` and the blend factor between them.
fn bracket(times: &[f32], t: f32, interpolation: Interpolation) -> (usize, usize, f32) {
    let last = times.len() - 1;
    if t <= times[0] {
        return (0, 0, 0.0);
    }
    if t >= times[last] {
        return (last, last, 0.0);
    }
    let i1 = times.partition_point(|&k| k <= t);
    let i0 = i1 - 1;
    match interpolation {
        Interpolation::Step => (i0, i0, 0.0),
        Interpolation::Linear => {
            let span = times[i1] - times[i0];
            let a = if span > 0.0 {
                (t - times[i0]) / span
            } else {
                0.0
            };
            (i0, i1, a)
        }
    }
}
