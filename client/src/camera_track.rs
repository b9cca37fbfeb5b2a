//! Camera tracks from small JSON or TOML files: keyframes of position and look-at
//! target over time, linearly interpolated (the same rule WarpClip applies to a
//! `CameraTrack`: position, target and field of view lerped, end keys held).
//!
//! In: file text such as
//!
//! ```toml
//! fov_y_deg = 50          # optional; default: the scene camera's (or 50)
//! width_px = 96           # optional raster; default: the scene camera's
//! height_px = 96
//! [[keys]]
//! time_s = 0.0
//! position = [0.0, 1.5, 3.2]
//! target = [0.0, 1.2, 0.0]
//! [[keys]]
//! time_s = 2.0
//! position = [2.8, 1.5, 1.6]
//! target = [0.0, 1.2, 0.0]
//! fov_y_deg = 40          # optional per key
//! ```
//!
//! or the same structure in JSON. Out: a validated [`CameraTrack`] that gives a
//! `pb::Camera` at any time and converts into a `pb::CameraTrack`.
use std::path::Path;

use serde::Deserialize;

use crate::builders::vec3;
use crate::error::{ClientError, Result};
use crate::pb;

/// One keyframe.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraKeyframe {
    /// Time on the clip's timeline, seconds.
    pub time_s: f32,
    /// Camera position, world metres.
    pub position: [f32; 3],
    /// Look-at target, world metres.
    pub target: [f32; 3],
    /// Full vertical field of view, degrees (default: the track's).
    #[serde(default)]
    pub fov_y_deg: Option<f32>,
}

/// A camera track file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraTrackFile {
    /// Default field of view, degrees.
    #[serde(default)]
    pub fov_y_deg: Option<f32>,
    /// Raster width, px.
    #[serde(default)]
    pub width_px: Option<u32>,
    /// Raster height, px.
    #[serde(default)]
    pub height_px: Option<u32>,
    /// Up hint (default +Y).
    #[serde(default)]
    pub up: Option<[f32; 3]>,
    /// Keyframes, strictly increasing in time.
    pub keys: Vec<CameraKeyframe>,
}

/// A validated track with every key's field of view and the raster resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraTrack {
    keys: Vec<(f32, [f32; 3], [f32; 3], f32)>,
    up: Option<[f32; 3]>,
    /// Raster width, px.
    pub width_px: u32,
    /// Raster height, px.
    pub height_px: u32,
}

fn finite3(v: &[f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn lerp3(a: &[f32; 3], b: &[f32; 3], u: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * u,
        a[1] + (b[1] - a[1]) * u,
        a[2] + (b[2] - a[2]) * u,
    ]
}

impl CameraTrackFile {
    /// Parses JSON text.
    pub fn from_json(text: &str) -> Result<CameraTrackFile> {
        serde_json::from_str(text)
            .map_err(|e| ClientError::Input(format!("camera track JSON: {e}")))
    }

    /// Parses TOML text.
    pub fn from_toml(text: &str) -> Result<CameraTrackFile> {
        toml::from_str(text).map_err(|e| ClientError::Input(format!("camera track TOML: {e}")))
    }

    /// Reads a `.json` or `.toml` file.
    pub fn load(path: &Path) -> Result<CameraTrackFile> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ClientError::Input(format!("reading {}: {e}", path.display())))?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let r = match ext.as_str() {
            "json" => CameraTrackFile::from_json(&text),
            "toml" => CameraTrackFile::from_toml(&text),
            _ => Err(ClientError::Input(
                "expected a .json or .toml file".to_string(),
            )),
        };
        r.map_err(|e| ClientError::Input(format!("{}: {e}", path.display())))
    }

    /// Validates the keys and resolves defaults: `fov_y_deg` and the raster from the
    /// file, else from `fallback` (typically the scene's default camera: its fov and
    /// raster), else 50° and 128 × 128.
    pub fn resolve(&self, fallback: Option<&pb::Camera>) -> Result<CameraTrack> {
        let bad = |m: String| Err(ClientError::Input(format!("camera track: {m}")));
        if self.keys.is_empty() {
            return bad("keys: at least one key is required".into());
        }
        let fov = self
            .fov_y_deg
            .or(fallback.map(|c| c.fov_y_deg))
            .unwrap_or(50.0);
        let w = self
            .width_px
            .or(fallback.map(|c| c.width_px))
            .unwrap_or(128);
        let h = self
            .height_px
            .or(fallback.map(|c| c.height_px))
            .unwrap_or(128);
        if !(1..=1024).contains(&w) || !(1..=1024).contains(&h) {
            return bad(format!("raster {w}x{h}: each side must lie in 1..=1024"));
        }
        if let Some(up) = &self.up {
            if !finite3(up) || up.iter().all(|x| *x == 0.0) {
                return bad(format!("up {up:?} must be finite and non-zero"));
            }
        }
        let mut keys: Vec<(f32, [f32; 3], [f32; 3], f32)> = Vec::with_capacity(self.keys.len());
        for (i, k) in self.keys.iter().enumerate() {
            let f = k.fov_y_deg.unwrap_or(fov);
            if !k.time_s.is_finite() || k.time_s < 0.0 {
                return bad(format!(
                    "keys[{i}].time_s = {} must be finite and ≥ 0",
                    k.time_s
                ));
            }
            if let Some((t, ..)) = keys.last() {
                if k.time_s <= *t {
                    return bad(format!(
                        "keys[{i}].time_s = {} must be greater than the previous key's {t}",
                        k.time_s
                    ));
                }
            }
            if !finite3(&k.position) || !finite3(&k.target) {
                return bad(format!("keys[{i}]: position and target must be finite"));
            }
            if k.position == k.target {
                return bad(format!("keys[{i}]: position equals target"));
            }
            if !(f > 0.0 && f <= 179.0) {
                return bad(format!("keys[{i}].fov_y_deg = {f} must lie in (0, 179]"));
            }
            keys.push((k.time_s, k.position, k.target, f));
        }
        Ok(CameraTrack {
            keys,
            up: self.up,
            width_px: w,
            height_px: h,
        })
    }
}

impl CameraTrack {
    /// Keys in time order: (time_s, position, target, fov_y_deg).
    pub fn keys(&self) -> &[(f32, [f32; 3], [f32; 3], f32)] {
        &self.keys
    }

    fn camera(&self, position: [f32; 3], target: [f32; 3], fov: f32) -> pb::Camera {
        pb::Camera {
            position: Some(vec3(position)),
            orientation: Some(pb::camera::Orientation::LookAt(pb::LookAt {
                target: Some(vec3(target)),
                up: self.up.map(vec3),
            })),
            fov_y_deg: fov,
            width_px: self.width_px,
            height_px: self.height_px,
        }
    }

    /// The camera at `time_s`: keys lerped, the first / last key held outside.
    pub fn camera_at(&self, time_s: f32) -> pb::Camera {
        let k = &self.keys;
        let i = k.partition_point(|key| key.0 <= time_s);
        let (p, t, f) = if i == 0 {
            (k[0].1, k[0].2, k[0].3)
        } else if i == k.len() {
            let l = &k[k.len() - 1];
            (l.1, l.2, l.3)
        } else {
            let (a, b) = (&k[i - 1], &k[i]);
            let u = (time_s - a.0) / (b.0 - a.0);
            (
                lerp3(&a.1, &b.1, u),
                lerp3(&a.2, &b.2, u),
                a.3 + (b.3 - a.3) * u,
            )
        };
        self.camera(p, t, f)
    }

    /// The track as WarpClip's `CameraTrack` (the server interpolates it the same way).
    pub fn to_proto(&self) -> pb::CameraTrack {
        pb::CameraTrack {
            keys: self
                .keys
                .iter()
                .map(|(t, p, q, f)| pb::CameraKey {
                    time_s: *t,
                    camera: Some(self.camera(*p, *q, *f)),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML: &str = r#"
fov_y_deg = 50
width_px = 96
height_px = 64
[[keys]]
time_s = 0.0
position = [0.0, 1.5, 3.0]
target = [0.0, 1.0, 0.0]
[[keys]]
time_s = 2.0
position = [2.0, 1.5, 1.0]
target = [0.0, 1.0, 0.0]
fov_y_deg = 30
"#;

    fn pos(c: &pb::Camera) -> [f32; 3] {
        let p = c.position.unwrap();
        [p.x, p.y, p.z]
    }

    #[test]
    fn toml_and_json_tracks_interpolate_linearly_and_hold_the_ends() {
        let track = CameraTrackFile::from_toml(TOML)
            .unwrap()
            .resolve(None)
            .unwrap();
        assert_eq!((track.width_px, track.height_px), (96, 64));
        let mid = track.camera_at(0.5);
        assert_eq!(pos(&mid), [0.5, 1.5, 2.5]);
        assert_eq!(mid.fov_y_deg, 45.0);
        assert_eq!(pos(&track.camera_at(-1.0)), [0.0, 1.5, 3.0]);
        assert_eq!(pos(&track.camera_at(9.0)), [2.0, 1.5, 1.0]);
        assert_eq!(track.camera_at(9.0).fov_y_deg, 30.0);
        let proto = track.to_proto();
        assert_eq!(proto.keys.len(), 2);
        assert_eq!(proto.keys[1].time_s, 2.0);
        assert_eq!(proto.keys[1].camera.as_ref().unwrap().width_px, 96);

        let json = r#"{"keys": [{"time_s": 1, "position": [1, 2, 3], "target": [0, 1, 0]}]}"#;
        let scene = crate::camera_look_at([0.0, 1.5, 3.0], [0.0, 1.0, 0.0], 40.0, 32, 48);
        let t = CameraTrackFile::from_json(json)
            .unwrap()
            .resolve(Some(&scene))
            .unwrap();
        assert_eq!((t.width_px, t.height_px), (32, 48));
        let c = t.camera_at(0.0);
        assert_eq!((pos(&c), c.fov_y_deg), ([1.0, 2.0, 3.0], 40.0));
    }

    #[test]
    fn bad_tracks_name_the_key() {
        let cases = [
            (r#"{"keys": []}"#, "at least one key"),
            (
                r#"{"keys": [{"time_s": 1, "position": [0,1,2], "target": [0,0,0]}, {"time_s": 1, "position": [0,1,2], "target": [0,0,0]}]}"#,
                "keys[1].time_s",
            ),
            (
                r#"{"keys": [{"time_s": 0, "position": [0,1,2], "target": [0,1,2]}]}"#,
                "keys[0]: position equals target",
            ),
            (
                r#"{"width_px": 2000, "keys": [{"time_s": 0, "position": [0,1,2], "target": [0,0,0]}]}"#,
                "1..=1024",
            ),
            (
                r#"{"keys": [{"time_s": 0, "position": [0,1,2], "target": [0,0,0], "fov_y_deg": 200}]}"#,
                "keys[0].fov_y_deg",
            ),
        ];
        for (json, says) in cases {
            let e = CameraTrackFile::from_json(json)
                .unwrap()
                .resolve(None)
                .unwrap_err();
            assert!(e.to_string().contains(says), "{json}: {e}");
        }
        let e = CameraTrackFile::from_json(r#"{"keys": [], "fov": 3}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
    }
}
