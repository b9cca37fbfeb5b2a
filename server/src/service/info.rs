//! Engine data → the descriptive proto messages (SceneInfo, AssetInfo).
use super::state::{SceneEntry, State};
use crate::rig::Transform;
use crate::scene::library::{AssetFormat, AssetRecord};
use crate::scene::CharacterModel;
use glam::{Quat, Vec3};
use viswarp_proto::v1 as pb;

pub fn pb_vec3(v: Vec3) -> pb::Vec3 {
    pb::Vec3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn pb_quat(q: Quat) -> pb::Quat {
    pb::Quat {
        x: q.x,
        y: q.y,
        z: q.z,
        w: q.w,
    }
}

fn pb_transform(t: &Transform) -> pb::Transform {
    pb::Transform {
        translation: Some(pb_vec3(t.translation)),
        rotation: Some(pb_quat(t.rotation)),
        scale: Some(pb_vec3(t.scale)),
    }
}

fn joints(ch: &CharacterModel) -> Vec<pb::JointInfo> {
    let s = &ch.skeleton;
    (0..s.len())
        .map(|j| pb::JointInfo {
            name: s.names[j].clone(),
            parent: s.parents[j].map_or(-1, |p| p as i32),
            rest_local: Some(pb_transform(&s.rest[j])),
        })
        .collect()
}

fn clips(ch: &CharacterModel) -> Vec<pb::ClipInfo> {
    ch.clips
        .iter()
        .map(|c| {
            let frames = c.tracks.iter().map(|t| t.times.len()).max().unwrap_or(0);
            pb::ClipInfo {
                name: c.name.clone(),
                duration_s: c.duration,
                frame_count: frames as u32,
                frame_rate_hz: if c.duration > 0.0 && frames > 1 {
                    (frames - 1) as f32 / c.duration
                } else {
                    0.0
                },
            }
        })
        .collect()
}

pub fn scene_info(e: &SceneEntry) -> pb::SceneInfo {
    let s = &e.scene;
    let d = &e.descriptor;
    let cam = &d.observer;
    let lights = s
        .lights
        .iter()
        .map(|l| {
            use crate::trace::LightKind as K;
            let kind = match l.kind {
                K::Point { position } => pb::light::Kind::Point(pb::PointLight {
                    position: Some(pb_vec3(position)),
                }),
                K::Directional { direction } => {
                    pb::light::Kind::Directional(pb::DirectionalLight {
                        direction: Some(pb_vec3(direction)),
                    })
                }
                K::Spot {
                    position,
                    direction,
                    inner_cone,
                    outer_cone,
                } => pb::light::Kind::Spot(pb::SpotLight {
                    position: Some(pb_vec3(position)),
                    direction: Some(pb_vec3(direction)),
                    inner_cone_deg: inner_cone.to_degrees(),
                    outer_cone_deg: outer_cone.to_degrees(),
                }),
            };
            pb::Light {
                name: l.name.clone(),
                kind: Some(kind),
                intensity: l.intensity,
                color: Some(pb::Vec3 {
                    x: 1.0,
                    y: 1.0,
                    z: 1.0,
                }),
                casts_shadows: Some(l.casts_shadows),
            }
        })
        .collect();
    let props = d
        .props
        .iter()
        .zip(&e.prop_asset_ids)
        .map(|(p, id)| pb::PropAttachment {
            asset_id: id.clone(),
            joint: p.joint.clone(),
            offset: Some(pb::Transform {
                translation: Some(pb_vec3(Vec3::from(p.translation))),
                rotation: Some(pb_quat(Quat::from_array(p.rotation))),
                scale: None,
            }),
            part: p.part.clone(),
            casts_shadows: true,
        })
        .collect();
    let scene = pb::Scene {
        id: s.id.clone(),
        name: s.name.clone(),
        description: s.description.clone(),
        character_asset_id: e.character_asset_id.clone(),
        environment_asset_ids: e.environment_asset_ids.clone(),
        props,
        lights,
        perception: Some(pb::PerceptionSettings {
            lighting_enabled: s.perception.lighting_enabled,
            ambient: s.perception.ambient,
            tau: s.perception.tau,
        }),
        character_root: Some(pb::Transform {
            translation: Some(pb_vec3(Vec3::from(d.character_transform.translation))),
            rotation: Some(pb_quat(Quat::from_array(d.character_transform.rotation))),
            scale: None,
        }),
        default_camera: Some(pb::Camera {
            position: Some(pb_vec3(Vec3::from(cam.position))),
            orientation: Some(pb::camera::Orientation::LookAt(pb::LookAt {
                target: Some(pb_vec3(Vec3::from(cam.target))),
                up: Some(pb_vec3(Vec3::from(cam.up))),
            })),
            fov_y_deg: cam.fov_y_deg,
            width_px: super::DEFAULT_RASTER,
            height_px: super::DEFAULT_RASTER,
        }),
        ..Default::default()
    };
    pb::SceneInfo {
        scene: Some(scene),
        joints: joints(&s.character),
        parts: s.parts.clone(),
        clips: clips(&s.character),
        triangles: Some(pb::TriangleCounts {
            character: s.character.triangle_count() as u64,
            environment: s.environment.len() as u64,
            props: (s.character_triangle_count() - s.character.triangle_count()) as u64,
        }),
        built_in: s.built_in,
        nodes: Vec::new(),
        ..Default::default()
    }
}

/// The proto enum value of an asset format.
pub fn format_code(f: AssetFormat) -> i32 {
    (match f {
        AssetFormat::Glb => pb::AssetFormat::Glb,
        AssetFormat::Gltf => pb::AssetFormat::Gltf,
        AssetFormat::Bvh => pb::AssetFormat::Bvh,
    }) as i32
}

pub fn asset_info(a: &AssetRecord) -> pb::AssetInfo {
    let format = format_code(a.format);
    let (joints, parts, clips, skinned) = match &a.character {
        Some(ch) => {
            let skinned = ch
                .meshes
                .iter()
                .filter(|m| matches!(m.bind, crate::scene::MeshBind::Skinned(_)))
                .map(|m| m.triangles.len() as u64)
                .sum();
            (joints(ch), ch.part_names(), clips(ch), skinned)
        }
        None => (Vec::new(), Vec::new(), Vec::new(), 0),
    };
    pb::AssetInfo {
        id: a.id.clone(),
        name: a.name.clone(),
        format,
        size_bytes: a.size_bytes,
        joints,
        parts,
        clips,
        triangle_count: a.triangle_count() as u64,
        skinned_triangle_count: skinned,
        built_in: a.built_in,
        nodes: a.imported.skeleton.names.clone(),
        sha256: a.sha256.clone(),
        ..Default::default()
    }
}

/// SceneInfo of every stored scene that `keep` accepts, in store order.
pub fn scene_infos(state: &State, keep: impl Fn(&SceneEntry) -> bool) -> Vec<pb::SceneInfo> {
    let scenes = state.scenes.read().expect("scene lock");
    scenes
        .iter()
        .filter(|e| keep(e))
        .map(|e| scene_info(e))
        .collect()
}

/// AssetInfo of every stored asset that `keep` accepts, in store order.
pub fn asset_infos(state: &State, keep: impl Fn(&AssetRecord) -> bool) -> Vec<pb::AssetInfo> {
    let lib = state.assets.read().expect("asset lock");
    lib.assets
        .iter()
        .filter(|a| keep(a))
        .map(|a| asset_info(a))
        .collect()
}
