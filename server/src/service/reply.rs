//! Engine values → reply messages: SceneInfo and AssetInfo, stage timings, controller
//! diagnostics, perceived-label masks, humanoid role codes. Every RPC replies through
//! these, so each engine type meets its proto message in one place.
use glam::{Quat, Vec3};
use std::sync::Arc;
use viswarp_engine::rig::roles::{Role, RoleMap, Side};
use viswarp_engine::rig::Transform;
use viswarp_engine::rig::{Clip, Skeleton};
use viswarp_engine::scene::library::{AssetFormat, AssetRecord};
use viswarp_engine::scene::Scene;
use viswarp_engine::trace::{Light, LightKind};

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

fn joints(s: &Skeleton) -> Vec<pb::JointInfo> {
    (0..s.len())
        .map(|j| pb::JointInfo {
            name: s.names[j].clone(),
            parent: s.parents[j].map_or(-1, |p| p as i32),
            rest_local: Some(pb_transform(&s.rest[j])),
        })
        .collect()
}

fn clips(clips: &[Clip]) -> Vec<pb::ClipInfo> {
    clips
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

pub fn pb_light(l: &Light) -> pb::Light {
    let kind = match l.kind {
        LightKind::Point { position } => pb::light::Kind::Point(pb::PointLight {
            position: Some(pb_vec3(position)),
        }),
        LightKind::Directional { direction } => {
            pb::light::Kind::Directional(pb::DirectionalLight {
                direction: Some(pb_vec3(direction)),
            })
        }
        LightKind::Spot {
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
}

pub fn scene_info(s: &Scene) -> pb::SceneInfo {
    let spec = &s.spec;
    let cam = &s.default_camera;
    let props = spec
        .props
        .iter()
        .map(|p| pb::PropAttachment {
            asset_id: p.asset.id.clone(),
            joint: p.joint.clone(),
            offset: Some(pb_transform(&p.offset)),
            part: p.part.clone(),
            casts_shadows: true,
        })
        .collect();
    let scene = pb::Scene {
        id: s.id.clone(),
        name: s.name.clone(),
        description: s.description.clone(),
        character_asset_id: spec.character.id.clone(),
        clip_asset_ids: spec.clip_assets.iter().map(|a| a.id.clone()).collect(),
        environment_asset_ids: spec.environments.iter().map(|e| e.id.clone()).collect(),
        props,
        lights: s.lights.iter().map(pb_light).collect(),
        part_tags: spec
            .part_tags
            .iter()
            .map(|(k, v)| pb::PartTag {
                mesh_or_node_name: k.clone(),
                part: v.clone(),
            })
            .collect(),
        perception: Some(pb::PerceptionSettings {
            lighting_enabled: s.perception.lighting_enabled,
            ambient: s.perception.ambient,
            tau: s.perception.tau,
        }),
        character_root: Some(pb_transform(&spec.character_root)),
        default_camera: Some(pb::Camera {
            position: Some(pb_vec3(Vec3::from(cam.position))),
            orientation: Some(pb::camera::Orientation::LookAt(pb::LookAt {
                target: Some(pb_vec3(Vec3::from(cam.target))),
                up: Some(pb_vec3(Vec3::from(cam.up))),
            })),
            fov_y_deg: cam.fov_y_deg,
            width_px: cam.width_px,
            height_px: cam.height_px,
        }),
        ..Default::default()
    };
    let nodes = spec
        .environments
        .iter()
        .flat_map(|e| e.imported.skeleton.names.iter().cloned())
        .collect();
    pb::SceneInfo {
        scene: Some(scene),
        joints: joints(&s.character.skeleton),
        parts: s.parts.clone(),
        clips: clips(&s.clips),
        triangles: Some(pb::TriangleCounts {
            character: s.character.triangle_count() as u64,
            environment: s.environment.len() as u64,
            props: (s.character_triangle_count() - s.character.triangle_count()) as u64,
        }),
        built_in: s.built_in,
        nodes,
        revision: spec.revision,
        roles: role_bindings(s.roles.as_ref(), &s.character.skeleton),
        environment_bounds: s.environment.bounds().map(pb_aabb),
        character_bounds: s.rest_character().bounds().map(pb_aabb),
    }
}

/// An axis-aligned box.
fn pb_aabb((min, max): (Vec3, Vec3)) -> pb::Aabb {
    pb::Aabb {
        min: Some(pb_vec3(min)),
        max: Some(pb_vec3(max)),
    }
}

/// The box around `points`; `None` when there are none.
fn points_aabb(points: &[Vec3]) -> Option<pb::Aabb> {
    let (first, rest) = points.split_first()?;
    let (lo, hi) = rest
        .iter()
        .fold((*first, *first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    Some(pb_aabb((lo, hi)))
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
    let (parts, skinned) = match &a.character {
        Some(ch) => {
            let skinned = ch
                .meshes
                .iter()
                .filter(|m| matches!(m.bind, viswarp_engine::scene::MeshBind::Skinned(_)))
                .map(|m| m.triangles.len() as u64)
                .sum();
            (ch.part_names(), skinned)
        }
        None => (Vec::new(), 0),
    };
    let (joints, clips) = (joints(&a.imported.skeleton), clips(&a.imported.clips));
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
        roles: role_bindings(
            a.character.as_ref().and_then(|c| c.roles.as_ref()),
            &a.imported.skeleton,
        ),
        sha256: a.sha256.clone(),
        bounds: points_aabb(&a.rigid.positions),
        ..Default::default()
    }
}

/// SceneInfo of every scene of `scenes`, in order.
pub fn scene_infos(scenes: &[Arc<Scene>]) -> Vec<pb::SceneInfo> {
    scenes.iter().map(|e| scene_info(e)).collect()
}

/// AssetInfo of every asset of `assets` that `keep` accepts, in order.
pub fn asset_infos(
    assets: &[Arc<AssetRecord>],
    keep: impl Fn(&AssetRecord) -> bool,
) -> Vec<pb::AssetInfo> {
    assets
        .iter()
        .filter(|a| keep(a))
        .map(|a| asset_info(a))
        .collect()
}

/// A role map as bindings, ordered by joint.
fn role_bindings(roles: Option<&RoleMap>, skeleton: &Skeleton) -> Vec<pb::RoleBinding> {
    let Some(roles) = roles else {
        return Vec::new();
    };
    let mut a = roles.assignments();
    a.sort_by_key(|(j, _)| *j);
    a.into_iter()
        .map(|(j, role)| pb::RoleBinding {
            role: role_code(role),
            joint: skeleton.names[j].clone(),
        })
        .collect()
}

/// This frame's perceived-label mask (format: perception.proto) over the scene's part
/// table.
pub fn label_mask(parts: &[viswarp_engine::trace::PartId]) -> Vec<u8> {
    parts
        .iter()
        .map(|&p| {
            if p >= viswarp_engine::trace::PART_FIRST {
                (p - viswarp_engine::trace::PART_FIRST + 1) as u8
            } else {
                0
            }
        })
        .collect()
}

/// The proto enum of a humanoid role.
pub fn role_code(role: Role) -> i32 {
    use pb::HumanoidRole as H;
    use Side::{Left, Right};
    (match role {
        Role::Hips => H::Hips,
        Role::Spine => H::Spine,
        Role::Neck => H::Neck,
        Role::Head => H::Head,
        Role::Clavicle(Left) => H::LeftClavicle,
        Role::UpperArm(Left) => H::LeftUpperArm,
        Role::Forearm(Left) => H::LeftForearm,
        Role::Hand(Left) => H::LeftHand,
        Role::Clavicle(Right) => H::RightClavicle,
        Role::UpperArm(Right) => H::RightUpperArm,
        Role::Forearm(Right) => H::RightForearm,
        Role::Hand(Right) => H::RightHand,
        Role::UpperLeg(Left) => H::LeftUpperLeg,
        Role::LowerLeg(Left) => H::LeftLowerLeg,
        Role::Foot(Left) => H::LeftFoot,
        Role::UpperLeg(Right) => H::RightUpperLeg,
        Role::LowerLeg(Right) => H::RightLowerLeg,
        Role::Foot(Right) => H::RightFoot,
    }) as i32
}

/// The reply's stage timings from a frame's (or a clip's summed) times: the one place
/// the engine's timing fields meet `pb::StageTimings`.
pub fn stage_timings(t: &viswarp_engine::session::FrameTimes) -> pb::StageTimings {
    pb::StageTimings {
        total_ms: t.total_ms,
        pose_ms: t.pose_ms,
        skin_ms: t.skin_ms,
        bvh_ms: t.bvh_ms,
        trace_ms: t.trace_ms,
        features_ms: t.features_ms,
        solve_ms: t.solve_ms,
        evaluations: t.evaluations,
    }
}

/// [`stage_timings`] of one evaluation.
pub fn evaluation_timings(t: &viswarp_engine::eval::StageTimes) -> pb::StageTimings {
    let mut f = viswarp_engine::session::FrameTimes {
        total_ms: t.total_ms,
        evaluations: 1,
        ..Default::default()
    };
    f.add_evaluation(t);
    stage_timings(&f)
}

/// The proto diagnostics of a frame's controller step.
pub fn diagnostics(d: &viswarp_engine::control::Diagnostics, iterations: u32) -> pb::Diagnostics {
    pb::Diagnostics {
        sigma_min: d.sigma_min,
        sigma_max: d.sigma_max,
        rank: d.rank,
        lambda: d.lambda,
        error_capped: d.error_capped,
        step_clamped: d.step_clamped,
        limit_hit_units: d.limit_hit_units.clone(),
        iterations,
        error_norm: d.error_norm,
    }
}

impl super::parse::ResolvedFeature {
    /// This feature's reply value.
    pub fn value(
        &self,
        value: f64,
        perceived_pixels: u64,
        unoccluded_pixels: u64,
    ) -> pb::FeatureValue {
        pb::FeatureValue {
            name: self.name.clone(),
            kind: self.kind,
            parts: self.parts.clone(),
            value,
            perceived_pixels,
            unoccluded_pixels,
        }
    }
}
