//! Animation clips: keyframed tracks on skeleton joints, sampled into local poses.
use super::Transform;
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

impl Clip {
    /// The clip's key rate: from its first track with two keys, at most 240 Hz; 30 Hz
    /// when no track has two keys. Retargeting and export keep it.
    pub fn key_rate_hz(&self) -> f32 {
        self.tracks
            .iter()
            .find(|t| t.times.len() > 1)
            .map(|t| 1.0 / (t.times[1] - t.times[0]).max(1.0 / 240.0))
            .unwrap_or(30.0)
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
    /// channels the clip does not animate keep what `locals` held.
    pub fn sample(&self, t: f32, locals: &mut [Transform]) {
        for track in &self.tracks {
            let (i0, i1, a) = bracket(&track.times, t, track.interpolation);
            let l = &mut locals[track.joint];
            match &track.values {
                TrackValues::Translation(v) => l.translation = v[i0].lerp(v[i1], a),
                TrackValues::Scale(v) => l.scale = v[i0].lerp(v[i1], a),
                TrackValues::Rotation(v) => l.rotation = v[i0].slerp(v[i1], a).normalize(),
            }
        }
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
